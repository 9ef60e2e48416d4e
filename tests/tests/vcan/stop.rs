//! Every way out of a run with CAN ESCs ends in the stop sequence: zero
//! throttle for at least 300 ms, then ArmingStatus DISARMED and
//! SafetyState SAFETY_ON. Checked in the bridge's own `--can-log` (which
//! holds every frame it sent) and in `candump -L` (an independent observer, which in
//! the emulated VM loses a few percent of the frames, so only what
//! survives is asserted), for the run's end, Ctrl-C, SIGTERM, the launcher
//! killed, the controller killed or stalled (SIGSTOP), the plant or the
//! disturbance killed, and an ESC going offline. When the bridge itself is
//! killed, the ESCs' own command timeout stops the motors, as the emulator
//! shows. Where a rig process is at
//! fault, the launcher's error line names it and its tick, and no process or
//! file of the rig is left.

use std::path::Path;
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use esc_bridge::bridge::MIN_ZERO_US;
use esc_bridge::dronecan::{ArmingStatus, SafetyState};
use rig_tests::launcher::error_line;
use rig_tests::{
    remove_rig_files, rig_binary, rig_files_left, scenario_path, scratch_dir, unique_rig_id,
};

use crate::node_services::{Reaped, wait_for_line};
use crate::{
    BRIDGE_NODE_ID, BusCensus, Capture, Log, VM_PERIOD_US, census, interface, read_log,
    require_bus, serial,
};

/// A command the bridge sent, decoded.
#[derive(Clone, Debug, PartialEq)]
pub(crate) enum Sent {
    Raw(Vec<i16>),
    Rpm(Vec<i32>),
    Arming(u8),
    Safety(u8),
}

/// The stop sequence as a log shows it.
#[derive(Debug)]
pub(crate) struct StopSeen {
    /// All-zero RawCommands of the stop.
    pub(crate) zeros: usize,
    /// From the first to the last of them, s.
    pub(crate) zero_span_s: f64,
    /// The first of them, s (the log's clock).
    pub(crate) first_zero_s: f64,
    /// ArmingStatus DISARMED after them.
    pub(crate) disarmed: usize,
    /// SafetyState SAFETY_ON after them.
    pub(crate) safety_on: usize,
}

/// Reads the stop sequence off `census`: it starts at RawCommand number
/// `start` (the bridge's log: after the run's ticks), or, where frames may
/// be missing (candump), after the last RawCommand that is not all zero.
/// Fails on anything out of order: a non-zero command or an arming message
/// after the stop began, a RawCommand after the disarm.
pub(crate) fn stop_seen(census: &BusCensus, start: Option<usize>) -> StopSeen {
    let raw_positions: Vec<usize> = census
        .commands
        .iter()
        .enumerate()
        .filter(|(_, (_, sent))| matches!(sent, Sent::Raw(_) | Sent::Rpm(_)))
        .map(|(position, _)| position)
        .collect();
    let first = match start {
        Some(count) => *raw_positions.get(count).unwrap_or_else(|| {
            panic!(
                "only {} RawCommands, no stop after {count}",
                raw_positions.len()
            )
        }),
        None => {
            let last_moving = census.commands.iter().rposition(|(_, sent)| match sent {
                Sent::Raw(slots) => slots.iter().any(|slot| *slot != 0),
                Sent::Rpm(slots) => slots.iter().any(|slot| *slot != 0),
                _ => false,
            });
            let after = last_moving.map_or(0, |position| position + 1);
            *raw_positions
                .iter()
                .find(|position| **position >= after)
                .unwrap_or_else(|| panic!("no zero RawCommand after the last non-zero one"))
        }
    };
    let first_time_s = census.commands[first].0;
    let mut seen = StopSeen {
        zeros: 0,
        zero_span_s: 0.0,
        first_zero_s: first_time_s,
        disarmed: 0,
        safety_on: 0,
    };
    for (position, (time_s, sent)) in census.commands.iter().enumerate().skip(first) {
        let context = || format!("command {position} at {time_s:.4} s: {sent:?} ({seen:?})");
        match sent {
            Sent::Raw(_) | Sent::Rpm(_) => {
                let zero = match sent {
                    Sent::Raw(slots) => slots.iter().all(|slot| *slot == 0),
                    Sent::Rpm(slots) => slots.iter().all(|slot| *slot == 0),
                    _ => false,
                };
                assert!(zero, "{}", context());
                assert_eq!(seen.disarmed + seen.safety_on, 0, "{}", context());
                seen.zeros += 1;
                seen.zero_span_s = time_s - first_time_s;
            }
            Sent::Arming(status) => {
                assert_eq!(*status, ArmingStatus::DISARMED, "{}", context());
                seen.disarmed += 1;
            }
            Sent::Safety(status) => {
                assert_eq!(*status, SafetyState::SAFETY_ON, "{}", context());
                seen.safety_on += 1;
            }
        }
    }
    seen
}

/// The stop sequence as the bridge's own log must show it (it loses
/// nothing): zeros for at least 300 ms, then three disarms.
pub(crate) fn assert_full_stop(seen: &StopSeen, what: &str) {
    assert!(
        seen.zeros >= 2 && seen.zero_span_s >= MIN_ZERO_US as f64 * 1e-6,
        "{what}: zeros for less than 300 ms: {seen:?}"
    );
    assert_eq!((seen.disarmed, seen.safety_on), (3, 3), "{what}: {seen:?}");
}

/// What candump (`log`) must still show of it: zeros for most of the
/// 300 ms, and all six disarm frames but for what candump reported it lost
/// from the first zero it saw on. It falls behind in the emulated VM: once
/// it saw 2 of the 6 disarm frames and 139 zeros of about 250, once none of
/// the disarms, having lost the frames around them.
pub(crate) fn assert_stop_on_bus(seen: &StopSeen, log: &Log, what: &str) {
    assert!(
        seen.zero_span_s >= 0.25,
        "{what}: candump saw zeros for less than 250 ms: {seen:?}"
    );
    let disarms = (seen.disarmed + seen.safety_on) as u64;
    let dropped = log.dropped_since(seen.first_zero_s);
    assert!(
        disarms + dropped >= 2 * u64::from(esc_bridge::bridge::DISARM_REPEATS),
        "{what}: candump saw {disarms} disarm frames and dropped only {dropped} from the stop's first zero on: {seen:?}"
    );
}

/// The flights' peer timeout: the VM stalls for tens of ms, so it is
/// raised, but a killed peer or ESC is still found within seconds.
const PEER_TIMEOUT_MS: u64 = 2000;

/// What the VM may add to a detection bound. On the host a death is
/// found within 100 ms of wall time (`tests/faults.rs`); the VM runs
/// 16–25× slower, and here a kill was found 43–465 ms after the signal and
/// a stall 363 ms after the peer timeout.
const VM_DETECTION_SLACK: Duration = Duration::from_millis(1500);

/// How a run is made to end.
#[derive(Clone, Copy, Debug)]
enum WayOut {
    /// Ctrl-C reaches the launcher.
    Interrupt,
    /// SIGTERM reaches the launcher.
    Terminate,
    /// The launcher is killed (SIGKILL): the kernel tells the bridge.
    LauncherKilled,
    /// The controller is killed: the bridge's input falls silent.
    ControllerSilent,
    /// `esc-sim` is killed: its ESCs go offline.
    EscOffline,
    /// The plant is killed: the launcher sees it die.
    PlantKilled,
    /// The disturbance is killed: the plant's input falls silent.
    DisturbanceKilled,
    /// The controller is stopped (SIGSTOP) and never continued: a stall,
    /// not a death, so only its silence tells.
    ControllerStalled,
    /// The bridge itself is killed: nobody commands zero, and the ESCs'
    /// own command timeout must stop the motors.
    BridgeKilled,
}

impl WayOut {
    /// The process whose fault ends the run, as the launcher's error line
    /// names it.
    fn culprit(self) -> Option<&'static str> {
        match self {
            WayOut::ControllerSilent | WayOut::ControllerStalled => Some("controller-proc"),
            WayOut::PlantKilled => Some("plant-proc"),
            WayOut::DisturbanceKilled => Some("disturbance-proc"),
            WayOut::BridgeKilled => Some("esc-bridge"),
            WayOut::Interrupt | WayOut::Terminate | WayOut::LauncherKilled | WayOut::EscOffline => {
                None
            }
        }
    }
}

/// The launcher's diagnosis in `out/failure.json` came after the signal
/// sent at `signalled_ns` (CLOCK_MONOTONIC) and within `timeout` (zero for
/// a death, which the launcher sees at once) + [`VM_DETECTION_SLACK`].
pub(crate) fn assert_detected_within(out: &Path, signalled_ns: u64, timeout: Duration, what: &str) {
    let failure: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("failure.json")).unwrap()).unwrap();
    let detected_ns = failure["detected_monotonic_ns"].as_u64().unwrap();
    let detection = Duration::from_nanos(detected_ns.saturating_sub(signalled_ns));
    let bound = timeout + VM_DETECTION_SLACK;
    assert!(
        detected_ns >= signalled_ns && detection <= bound,
        "{what}: detected {detection:?} after the signal, bound {bound:?}"
    );
    eprintln!(
        "{what}: detected {:.0} ms after the signal",
        detection.as_secs_f64() * 1e3
    );
}

/// The pid of `launcher`'s child running `name`.
pub(crate) fn child_pid(launcher: u32, name: &str) -> i32 {
    for entry in std::fs::read_dir("/proc").unwrap().flatten() {
        let Ok(pid) = entry.file_name().to_string_lossy().parse::<i32>() else {
            continue;
        };
        let Ok(stat) = std::fs::read_to_string(format!("/proc/{pid}/stat")) else {
            continue;
        };
        // "pid (comm) state ppid …"; comm is at most 15 bytes.
        let Some((comm, rest)) = stat
            .split_once(" (")
            .and_then(|(_, rest)| rest.rsplit_once(") "))
        else {
            continue;
        };
        let ppid = rest
            .split_whitespace()
            .nth(1)
            .and_then(|ppid| ppid.parse::<u32>().ok());
        if ppid == Some(launcher) && name.starts_with(comm) {
            return pid;
        }
    }
    panic!("no {name} under launcher {launcher}");
}

pub(crate) fn signal(pid: i32, signal: i32) {
    // SAFETY: signalling a process of this test.
    assert_eq!(unsafe { libc::kill(pid, signal) }, 0, "kill {pid} {signal}");
}

/// Waits for `child` to exit, at most `limit`.
pub(crate) fn wait_exit(child: &mut Child, limit: Duration) -> std::process::ExitStatus {
    let deadline = Instant::now() + limit;
    loop {
        if let Some(status) = child.try_wait().unwrap() {
            return status;
        }
        assert!(Instant::now() < deadline, "still running after {limit:?}");
        std::thread::sleep(Duration::from_millis(20));
    }
}

fn way_out(way: WayOut) {
    let _serial = serial();
    require_bus();
    let name = format!("{way:?}").to_lowercase();
    let rig_id = unique_rig_id(&format!("vcan_stop_{name}"));
    let dir = scratch_dir(&format!("vcan-stop-{name}"));
    let out = dir.join("run");
    let bridge_log = dir.join("bridge-can.log");
    let capture = Capture::start(&dir.join("candump.log"));
    let period_us = VM_PERIOD_US.to_string();
    let scenario = scenario_path("hover-pulse");
    let iface = interface();
    let mut launcher = Reaped::new(
        Command::new(rig_binary())
            .args([
                "run",
                scenario.to_str().unwrap(),
                "--out",
                out.to_str().unwrap(),
                "--rig-id",
                &rig_id,
                "--can",
                &iface,
                "--ready-timeout-s",
                "25",
                "--mode",
                "realtime",
                "--period-us",
                &period_us,
                "--duration-s",
                "60",
                "--peer-timeout-ms",
                &PEER_TIMEOUT_MS.to_string(),
                "--esc-offline-ms",
                "1000",
                "--spin-us",
                "0",
                "--can-log",
                bridge_log.to_str().unwrap(),
            ])
            .stdout(Stdio::null())
            .stderr(Stdio::from(
                std::fs::File::create(dir.join("rig.stderr")).unwrap(),
            ))
            .spawn()
            .unwrap(),
    );
    let esc_sim_log = out.join("logs/esc-sim.log");
    // Spooled up means tick 0 is next; a second of flight more.
    wait_for_line(
        &out.join("logs/esc-bridge.log"),
        "esc-bridge: spooled up",
        launcher.child(),
        Duration::from_secs(60),
    );
    std::thread::sleep(Duration::from_secs(1));
    let launcher_pid = launcher.child().id();
    let bridge_pid = child_pid(launcher_pid, "esc-bridge");
    let rig_pids: Vec<i32> = ["plant-proc", "disturbance-proc", "controller-proc"]
        .iter()
        .map(|name| child_pid(launcher_pid, name))
        .collect();
    let signalled_ns = rig_tests::launcher::monotonic_ns();
    match way {
        WayOut::Interrupt => signal(launcher_pid as i32, libc::SIGINT),
        WayOut::Terminate => signal(launcher_pid as i32, libc::SIGTERM),
        WayOut::LauncherKilled => signal(launcher_pid as i32, libc::SIGKILL),
        WayOut::ControllerSilent => {
            signal(child_pid(launcher_pid, "controller-proc"), libc::SIGKILL)
        }
        WayOut::EscOffline => signal(child_pid(launcher_pid, "esc-sim"), libc::SIGKILL),
        WayOut::PlantKilled => signal(child_pid(launcher_pid, "plant-proc"), libc::SIGKILL),
        WayOut::DisturbanceKilled => {
            signal(child_pid(launcher_pid, "disturbance-proc"), libc::SIGKILL)
        }
        WayOut::ControllerStalled => {
            signal(child_pid(launcher_pid, "controller-proc"), libc::SIGSTOP)
        }
        WayOut::BridgeKilled => signal(bridge_pid, libc::SIGKILL),
    }
    let status = wait_exit(launcher.child(), Duration::from_secs(30));
    // The bridge outlives a killed launcher by its stop sequence, no more.
    let bridge_gone = Instant::now() + Duration::from_secs(5);
    while Path::new(&format!("/proc/{bridge_pid}")).exists() {
        assert!(
            Instant::now() < bridge_gone,
            "esc-bridge {bridge_pid} still running 5 s after the launcher"
        );
        std::thread::sleep(Duration::from_millis(20));
    }
    // No process of the rig is left, the stalled one included.
    for pid in &rig_pids {
        assert!(
            !Path::new(&format!("/proc/{pid}")).exists()
                || std::fs::read_to_string(format!("/proc/{pid}/stat"))
                    .is_ok_and(|stat| stat.contains(") Z ")),
            "{way:?}: rig process {pid} still running after the launcher"
        );
    }
    // Nor any of its files, but after a killed launcher (the next run of
    // the id clears those).
    if !matches!(way, WayOut::LauncherKilled) {
        let files = rig_files_left(&rig_id);
        assert!(files.is_empty(), "{way:?}: left behind: {files:?}");
    }
    let capture = capture.finish();
    remove_rig_files(&rig_id);
    let stderr = std::fs::read_to_string(dir.join("rig.stderr")).unwrap();
    use std::os::unix::process::ExitStatusExt;
    match way {
        // 128 + the signal, as a shell reports it.
        WayOut::Interrupt => {
            assert_eq!(status.code(), Some(130), "{way:?}: {status}\n{stderr}")
        }
        WayOut::Terminate => {
            assert_eq!(status.code(), Some(143), "{way:?}: {status}\n{stderr}")
        }
        WayOut::LauncherKilled => assert_eq!(status.signal(), Some(libc::SIGKILL)),
        WayOut::ControllerSilent
        | WayOut::EscOffline
        | WayOut::PlantKilled
        | WayOut::DisturbanceKilled
        | WayOut::ControllerStalled
        | WayOut::BridgeKilled => {
            assert_eq!(status.code(), Some(4), "{way:?}: {status}\n{stderr}")
        }
    }
    if let Some(culprit) = way.culprit() {
        // One error line names the process and the tick.
        let line = error_line(&stderr);
        assert!(
            line.contains(culprit) && line.contains("tick"),
            "{way:?}: the error line does not name {culprit} and its tick: {line}"
        );
        // Found at once when it died, within the peer timeout when it
        // stalled.
        let timeout = match way {
            WayOut::ControllerStalled => Duration::from_millis(PEER_TIMEOUT_MS),
            _ => Duration::ZERO,
        };
        assert_detected_within(&out, signalled_ns, timeout, &format!("{way:?}"));
    }
    if matches!(way, WayOut::EscOffline) {
        assert!(stderr.contains("offline"), "{stderr}");
    }
    if matches!(way, WayOut::BridgeKilled) {
        assert_escs_timed_out(&capture, &esc_sim_log);
        return;
    }
    let bridge_text = std::fs::read_to_string(out.join("logs/esc-bridge.log")).unwrap_or_default();
    assert!(
        bridge_text.contains("esc-bridge: ESCs disarmed"),
        "{way:?}:\n{bridge_text}"
    );

    // The bridge's own frames are all in its log, whatever it lost of the
    // ESCs' answers on a full receive queue (marked there, and excused only
    // in what it received).
    let logged = read_log(&bridge_log);
    let from_bridge = stop_seen(&census(&logged.sent_by(BRIDGE_NODE_ID)), None);
    assert_full_stop(&from_bridge, &format!("{way:?}, the bridge's log"));
    let on_bus_log = capture.sent_by(BRIDGE_NODE_ID);
    let on_bus = stop_seen(&census(&on_bus_log), None);
    assert_stop_on_bus(&on_bus, &on_bus_log, &format!("{way:?}, candump"));
    eprintln!("{way:?}: bridge log {from_bridge:?}; candump {on_bus:?}");
    // The emulated ESCs saw it, where they outlived the run's end.
    if !matches!(way, WayOut::EscOffline | WayOut::LauncherKilled) {
        let esc_sim = std::fs::read_to_string(&esc_sim_log).unwrap();
        assert!(esc_sim.contains("esc-sim: disarmed"), "{way:?}:\n{esc_sim}");
    }
}

/// The bridge died mid-flight: its last command on the bus is not zero,
/// and the emulated ESCs' own command timeout stopped the motors, as real
/// ones do, before esc-sim exited.
fn assert_escs_timed_out(capture: &Log, esc_sim_log: &Path) {
    let from_bridge = census(&capture.sent_by(BRIDGE_NODE_ID));
    let last = from_bridge
        .commands
        .iter()
        .rev()
        .find(|(_, sent)| matches!(sent, Sent::Raw(_) | Sent::Rpm(_)));
    assert!(
        matches!(last, Some((_, Sent::Raw(slots))) if slots.iter().any(|slot| *slot != 0)),
        "the killed bridge's last command on the bus: {last:?}"
    );
    // In the VM the timeout (1 s of wall time at its period) usually comes
    // before the launcher's stop; where the stop comes first, esc-sim says
    // so and holds the command until the timeout all the same.
    let esc_sim = std::fs::read_to_string(esc_sim_log).unwrap();
    let timed_out = format!(
        "esc-sim: no RawCommand for {} ms",
        esc_bridge::setup::emulator_defaults::COMMAND_TIMEOUT_MS
    );
    assert!(
        esc_sim.contains(&timed_out),
        "no {timed_out:?} in:\n{esc_sim}"
    );
    assert!(!esc_sim.contains("commands still arriving"), "{esc_sim}");
    eprintln!(
        "BridgeKilled: the command timed out {} the launcher's stop",
        if esc_sim.contains("holding it until the command timeout") {
            "after"
        } else {
            "before"
        }
    );
}

#[test]
fn issue_15_vcan_ctrl_c_holds_zero_then_disarms() {
    way_out(WayOut::Interrupt);
}

#[test]
fn issue_15_vcan_sigterm_holds_zero_then_disarms() {
    way_out(WayOut::Terminate);
}

#[test]
fn issue_15_vcan_a_killed_launcher_still_holds_zero_then_disarms() {
    way_out(WayOut::LauncherKilled);
}

#[test]
fn issue_15_vcan_a_silent_controller_holds_zero_then_disarms() {
    way_out(WayOut::ControllerSilent);
}

#[test]
fn issue_15_vcan_an_offline_esc_holds_zero_then_disarms() {
    way_out(WayOut::EscOffline);
}

#[test]
fn issue_16_vcan_a_killed_plant_is_named_and_the_escs_held_at_zero_then_disarmed() {
    way_out(WayOut::PlantKilled);
}

#[test]
fn issue_16_vcan_a_killed_disturbance_is_named_and_the_escs_held_at_zero_then_disarmed() {
    way_out(WayOut::DisturbanceKilled);
}

#[test]
fn issue_16_vcan_a_stalled_controller_is_named_and_the_escs_held_at_zero_then_disarmed() {
    way_out(WayOut::ControllerStalled);
}

#[test]
fn issue_16_vcan_a_killed_bridge_is_named_and_the_escs_own_timeout_stops_the_motors() {
    way_out(WayOut::BridgeKilled);
}

/// `ip link set IFACE up|down`.
fn set_link(iface: &str, state: &str) {
    let status = Command::new("ip")
        .args(["link", "set", iface, state])
        .status()
        .unwrap_or_else(|error| panic!("cannot run ip: {error}"));
    assert!(status.success(), "ip link set {iface} {state}: {status}");
}

/// Brings the interface back up however the test ends: the tests after
/// it need the bus.
struct LinkBackUp(String);

impl Drop for LinkBackUp {
    fn drop(&mut self) {
        let _ = Command::new("ip")
            .args(["link", "set", &self.0, "up"])
            .status();
    }
}

/// A realtime run of hover-pulse on the emulator, 60 s long, waited for
/// until a second after the spool-up: the launcher, and the run's folder.
fn flying_run(dir: &Path, rig_id: &str) -> (Reaped, std::path::PathBuf) {
    let flight = spooled_up_run(
        dir,
        rig_id,
        &[
            "--duration-s",
            "60",
            "--peer-timeout-ms",
            "2000",
            "--esc-offline-ms",
            "1000",
        ],
    );
    std::thread::sleep(Duration::from_secs(1));
    flight
}

/// A realtime run of hover-pulse on the emulator at [`VM_PERIOD_US`] with
/// `options` (its duration and timeouts), waited for until the bridge
/// spooled up: the launcher, and the run's folder. Its stdout and stderr go
/// to `dir/rig.stdout` and `dir/rig.stderr`.
pub(crate) fn spooled_up_run(
    dir: &Path,
    rig_id: &str,
    options: &[&str],
) -> (Reaped, std::path::PathBuf) {
    let out = dir.join("run");
    let period_us = VM_PERIOD_US.to_string();
    let scenario = scenario_path("hover-pulse");
    let iface = interface();
    let log = |name: &str| Stdio::from(std::fs::File::create(dir.join(name)).unwrap());
    let mut launcher = Reaped::new(
        Command::new(rig_binary())
            .args(["run", scenario.to_str().unwrap()])
            .args(["--out", out.to_str().unwrap(), "--rig-id", rig_id])
            .args(["--can", &iface, "--ready-timeout-s", "25"])
            .args(["--mode", "realtime", "--period-us", &period_us])
            .args(options)
            .args(["--spin-us", "0"])
            .stdout(log("rig.stdout"))
            .stderr(log("rig.stderr"))
            .spawn()
            .unwrap(),
    );
    wait_for_line(
        &out.join("logs/esc-bridge.log"),
        "esc-bridge: spooled up",
        launcher.child(),
        Duration::from_secs(60),
    );
    (launcher, out)
}

#[test]
fn issue_15_vcan_an_interface_going_down_mid_run_is_named_and_the_stop_still_tried() {
    let _serial = serial();
    require_bus();
    let rig_id = unique_rig_id("vcan_link_down");
    let dir = scratch_dir("vcan-link-down");
    let iface = interface();
    let (mut launcher, out) = flying_run(&dir, &rig_id);
    let bridge_pid = child_pid(launcher.child().id(), "esc-bridge");
    let _back_up = LinkBackUp(iface.clone());
    set_link(&iface, "down");
    let status = wait_exit(launcher.child(), Duration::from_secs(30));
    set_link(&iface, "up");
    assert!(
        !Path::new(&format!("/proc/{bridge_pid}")).exists(),
        "esc-bridge {bridge_pid} outlived the launcher"
    );
    remove_rig_files(&rig_id);
    let stderr = std::fs::read_to_string(dir.join("rig.stderr")).unwrap();
    assert_eq!(status.code(), Some(4), "{status}\n{stderr}");
    let down = format!("CAN interface {iface} is down");
    assert!(stderr.contains(&down), "`{down}` not in:\n{stderr}");
    // The bridge names it, and still tried the whole stop sequence: every
    // step refused by a bus that is down.
    let bridge_text = std::fs::read_to_string(out.join("logs/esc-bridge.log")).unwrap();
    assert!(bridge_text.contains(&down), "{bridge_text}");
    assert!(
        bridge_text.contains("steps of the stop sequence were refused by the bus"),
        "{bridge_text}"
    );
    let _ = std::fs::remove_dir_all(dir);
}

#[test]
fn issue_15_vcan_a_bus_off_error_frame_stops_the_run_with_its_cause() {
    let _serial = serial();
    require_bus();
    let rig_id = unique_rig_id("vcan_bus_off");
    let dir = scratch_dir("vcan-bus-off");
    let (mut launcher, out) = flying_run(&dir, &rig_id);
    // vcan has no controller: cansend writes the error frame a controller
    // would (CAN_ERR_FLAG | CAN_ERR_BUSOFF), and the kernel delivers it to
    // every socket that asked for error frames.
    let sent = Command::new("cansend")
        .args([interface().as_str(), "20000040#0000000000000000"])
        .status()
        .expect("run cansend");
    assert!(sent.success(), "cansend: {sent}");
    let status = wait_exit(launcher.child(), Duration::from_secs(30));
    remove_rig_files(&rig_id);
    let stderr = std::fs::read_to_string(dir.join("rig.stderr")).unwrap();
    assert_eq!(status.code(), Some(4), "{status}\n{stderr}");
    let cause =
        "CAN controller error: bus-off: the controller saw too many errors and left the bus";
    assert!(stderr.contains(cause), "`{cause}` not in:\n{stderr}");
    let bridge_text = std::fs::read_to_string(out.join("logs/esc-bridge.log")).unwrap();
    assert!(
        bridge_text.contains("esc-bridge: ESCs disarmed"),
        "{bridge_text}"
    );
    let _ = std::fs::remove_dir_all(dir);
}
