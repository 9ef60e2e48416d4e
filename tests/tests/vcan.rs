//! The rig through a real (virtual) CAN bus: `esc-bridge --can` against
//! `esc-sim` on vcan, checked against the run without CAN, with can-utils
//! (`candump`, `cansend`, `cangen`) as independent tools on the bus.
//!
//! These tests need a `vcan0` interface (override: `QUADRIG_CAN_IFACE`) and
//! can-utils. They are compiled only with `--features vcan` and run by
//! `scripts/test.sh` through `scripts/with-vcan.sh`, which uses the host's
//! vcan where it exists and otherwise boots a VM with a kernel that has it.
//! Without vcan they fail: they never skip.
//!
//! One rig at a time (a mutex): they share the bus.

use std::io::BufRead;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Output, Stdio};
use std::time::{Duration, Instant};

use esc_bridge::dronecan::{
    ArmingStatus, CanFrame, CanId, EscStatus, EscStatusExtended, GetNodeInfoRequest, Message,
    NodeId, NodeStatus, Priority, RawCommand, Receiver, RpmCommand, SafetyState, ServicePayload,
    Transmitter, parse_candump_line,
};
use esc_bridge::link::{CanBus, Received};
use esc_bridge::socketcan_bus::SocketCanBus;
use rig_tests::{
    remove_rig_files, rig_binary, rig_run, scenario_path, scratch_dir, sim_telemetry, unique_rig_id,
};

static SERIAL: std::sync::Mutex<()> = std::sync::Mutex::new(());

fn serial() -> std::sync::MutexGuard<'static, ()> {
    SERIAL
        .lock()
        .unwrap_or_else(std::sync::PoisonError::into_inner)
}

#[path = "vcan/bench_tools.rs"]
mod bench_tools;
#[path = "vcan/flood.rs"]
mod flood;
#[path = "vcan/lockstep_faults.rs"]
mod lockstep_faults;
#[path = "vcan/node_services.rs"]
mod node_services;
#[path = "vcan/prearm.rs"]
mod prearm;
#[path = "vcan/stop.rs"]
mod stop;

fn interface() -> String {
    std::env::var("QUADRIG_CAN_IFACE").unwrap_or_else(|_| "vcan0".to_string())
}

/// Fails loudly when the bus is not there (never a skip).
fn require_bus() {
    let iface = interface();
    if let Err(error) = SocketCanBus::open(&iface) {
        panic!(
            "vcan test needs CAN interface {iface}: {error}. Run the vcan tests with scripts/test.sh \
             (it boots a VM when this kernel has no vcan), or create it: \
             sudo modprobe vcan && sudo ip link add dev {iface} type vcan && sudo ip link set up {iface}"
        );
    }
    for tool in ["candump", "cansend", "cangen"] {
        let found = Command::new(tool)
            .arg("-h")
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .status()
            .is_ok();
        assert!(found, "{tool} not found: install can-utils");
    }
}

fn assert_success(output: &Output, what: &str) {
    assert!(
        output.status.success(),
        "{what} failed ({:?}):\n{}\n{}",
        output.status,
        String::from_utf8_lossy(&output.stdout),
        String::from_utf8_lossy(&output.stderr)
    );
}

fn run_can(scenario: &Path, out: &Path, rig_id: &str, extra: &[&str]) -> Output {
    let iface = interface();
    let mut args = vec![
        "--can",
        &iface,
        // Starting five processes from a 9p root in an emulated VM is slow.
        "--ready-timeout-s",
        "25",
    ];
    args.extend_from_slice(extra);
    let output = rig_run(scenario, out, rig_id, &args);
    remove_rig_files(rig_id);
    output
}

fn timing(out: &Path) -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(out.join("timing.json")).unwrap()).unwrap()
}

/// `candump -L` on the bus for the duration of a closure.
struct Capture {
    child: Child,
    path: PathBuf,
}

impl Capture {
    fn start(path: &Path) -> Self {
        Self::of(path, interface())
    }

    /// Only the frames node `node` sends (a kernel filter on the CAN id's
    /// low 7 bits, which [`MARKER_ID`] also passes for node 127): the
    /// capture of one tool on a bus whose ESCs keep reporting.
    fn of_node(path: &Path, node: u8) -> Self {
        assert_eq!(MARKER_ID & 0x7F, u32::from(node), "the marker must pass");
        Self::of(path, format!("{},{node:08X}:0000007F", interface()))
    }

    /// candump on `spec` (`<interface>[,filter]`).
    fn of(path: &Path, spec: String) -> Self {
        let file = std::fs::File::create(path).unwrap();
        let child = Command::new("candump")
            // A big socket buffer, and drop monitoring: a candump that fell
            // behind says so instead of silently missing frames.
            .args(["-L", "-d", "-r", "16777216", &spec])
            .stdout(Stdio::from(file))
            .stderr(Stdio::null())
            .spawn()
            .expect("start candump");
        // candump needs a moment to bind before frames are sent.
        std::thread::sleep(Duration::from_millis(500));
        Self {
            child,
            path: path.to_path_buf(),
        }
    }

    /// Lets candump drain its backlog (in the emulated VM it lags far
    /// behind the bus): waits until its log stops growing for 3 s, sends
    /// [`MARKER_ID`] so candump reports any frames it dropped since the
    /// last one it read (it learns of drops only with the next frame),
    /// waits again, then stops it (SIGINT flushes its output).
    fn finish(mut self) -> Log {
        let deadline = Instant::now() + Duration::from_secs(300);
        let size = |path: &Path| std::fs::metadata(path).map_or(0, |meta| meta.len());
        let wait_for_quiet = || {
            let mut last = (size(&self.path), Instant::now());
            while last.1.elapsed() < Duration::from_secs(3) {
                assert!(
                    Instant::now() < deadline,
                    "candump still writing after 300 s"
                );
                std::thread::sleep(Duration::from_millis(100));
                let now = size(&self.path);
                if now != last.0 {
                    last = (now, Instant::now());
                }
            }
        };
        wait_for_quiet();
        let marker = format!("{MARKER_ID:08X}#00");
        let sent = Command::new("cansend")
            .args([interface().as_str(), marker.as_str()])
            .status()
            .expect("run cansend");
        assert!(sent.success(), "cansend {marker}: {sent}");
        wait_for_quiet();
        // SAFETY: signalling our own child.
        unsafe {
            libc::kill(self.child.id() as i32, libc::SIGINT);
        }
        let _ = self.child.wait();
        read_log(&self.path)
    }
}

/// The end-of-capture marker [`Capture::finish`] sends (29-bit id, not a
/// DroneCAN frame of the rig): [`read_log`] leaves it out of the frames.
const MARKER_ID: u32 = 0x1FFF_FFFF;

/// A `candump -L` log: its frames, and how many frames candump reported
/// it dropped itself (`-d`: it fell behind the bus) before each frame. The
/// bridge's `--can-log` marks its own receive-queue drops the same way.
pub(crate) struct Log {
    frames: Vec<CanFrame>,
    /// Each frame's time stamp, s.
    times_s: Vec<f64>,
    /// `dropped_before[i]`: frames candump lost just before `frames[i]`.
    dropped_before: Vec<u64>,
    /// Frames lost after the last frame of the run (reported with the
    /// marker, or on a last line of its own).
    dropped_at_end: u64,
}

impl Log {
    fn dropped(&self) -> u64 {
        self.dropped_before.iter().sum::<u64>() + self.dropped_at_end
    }

    /// Frames lost from `time_s` on: those reported with a frame stamped
    /// then or later (they were lost since the frame before it), and at
    /// the end.
    fn dropped_since(&self, time_s: f64) -> u64 {
        self.times_s
            .iter()
            .zip(&self.dropped_before)
            .filter(|(stamp, _)| **stamp >= time_s)
            .map(|(_, dropped)| dropped)
            .sum::<u64>()
            + self.dropped_at_end
    }

    /// Only the frames node `node` sent (the source is a CAN id's low 7
    /// bits), each drop carried to the next frame kept: the bridge's own
    /// transfers, without the ESCs' telemetry that a realtime log may join
    /// mid-transfer.
    fn sent_by(&self, node: u8) -> Log {
        let mut kept = Log {
            frames: Vec::new(),
            times_s: Vec::new(),
            dropped_before: Vec::new(),
            dropped_at_end: self.dropped_at_end,
        };
        let mut pending = 0;
        for (index, frame) in self.frames.iter().enumerate() {
            pending += self.dropped_before[index];
            if frame.id() & 0x7F == u32::from(node) {
                kept.frames.push(*frame);
                kept.times_s.push(self.times_s[index]);
                kept.dropped_before.push(pending);
                pending = 0;
            }
        }
        kept.dropped_at_end += pending;
        kept
    }
}

/// The bridge's node ID in these tests (`rig run`'s default).
const BRIDGE_NODE_ID: u8 = 10;

fn read_log(path: &Path) -> Log {
    let file = std::fs::File::open(path).unwrap();
    let mut log = Log {
        frames: Vec::new(),
        times_s: Vec::new(),
        dropped_before: Vec::new(),
        dropped_at_end: 0,
    };
    let mut pending_drops = 0;
    for line in std::io::BufReader::new(file).lines() {
        let line = line.unwrap();
        // "DROPCOUNT: dropped 1 CAN frame on 'vcan0' socket (total drops 1)"
        if let Some(count) = esc_bridge::link::parse_drop_line(&line) {
            let count =
                count.unwrap_or_else(|| panic!("{}: bad drop line {line:?}", path.display()));
            pending_drops += count;
            continue;
        }
        let (time_s, _, frame) = parse_candump_line(&line).unwrap_or_else(|error| {
            panic!("{}: bad candump line {line:?}: {error}", path.display())
        });
        if frame.id() == MARKER_ID {
            log.dropped_at_end += pending_drops;
        } else {
            log.frames.push(frame);
            log.times_s.push(time_s);
            log.dropped_before.push(pending_drops);
        }
        pending_drops = 0;
    }
    log.dropped_at_end += pending_drops;
    log
}

/// Decodes every transfer on the bus; any frame that is not part of a
/// well-formed DroneCAN transfer of the rig's types fails the test. The
/// one service is GetNodeInfo (the bridge asks each node before a realtime
/// run), counted by frame.
#[derive(Default)]
struct BusCensus {
    node_info_frames: usize,
    raw_commands: Vec<Vec<i16>>,
    /// RawCommand, ArmingStatus and SafetyState in bus order, with the
    /// time stamp of each transfer's last frame.
    commands: Vec<(f64, stop::Sent)>,
    status: usize,
    /// esc.StatusExtended transfers.
    extended: usize,
    /// RPMCommand set-points, in bus order.
    rpm_commands: Vec<Vec<i32>>,
    node_status: usize,
    /// Every NodeStatus's uptime, in bus order.
    uptimes_s: Vec<u32>,
    safety: usize,
    arming: usize,
}

fn census(log: &Log) -> BusCensus {
    let receiver = || {
        Receiver::new(&[
            (RawCommand::DATA_TYPE_ID, RawCommand::SIGNATURE),
            (EscStatus::DATA_TYPE_ID, EscStatus::SIGNATURE),
            (
                EscStatusExtended::DATA_TYPE_ID,
                EscStatusExtended::SIGNATURE,
            ),
            (RpmCommand::DATA_TYPE_ID, RpmCommand::SIGNATURE),
            (NodeStatus::DATA_TYPE_ID, NodeStatus::SIGNATURE),
            (SafetyState::DATA_TYPE_ID, SafetyState::SIGNATURE),
            (ArmingStatus::DATA_TYPE_ID, ArmingStatus::SIGNATURE),
        ])
    };
    let mut rx = receiver();
    let mut census = BusCensus::default();
    // After a frame candump lost, the rest of the transfer it belonged to
    // cannot reassemble: tolerate that many continuation errors, no more.
    let mut excused = 0;
    for (index, frame) in log.frames.iter().enumerate() {
        if log.dropped_before[index] > 0 {
            rx = receiver();
            excused = 8 * log.dropped_before[index];
        }
        if let Ok(CanId::Service {
            service_type_id: GetNodeInfoRequest::SERVICE_TYPE_ID,
            ..
        }) = CanId::from_raw(frame.id())
        {
            census.node_info_frames += 1;
            continue;
        }
        let transfer = match rx.accept(frame, index as u64) {
            Ok(transfer) => transfer,
            Err(_) if excused > 0 => {
                excused -= 1;
                continue;
            }
            Err(error) => panic!("frame {index} {frame:?} malformed: {error}"),
        };
        let Some(transfer) = transfer else { continue };
        let payload = transfer.payload();
        let time_s = log.times_s[index];
        match transfer.data_type_id() {
            Some(RawCommand::DATA_TYPE_ID) => {
                let slots = RawCommand::decode(payload).unwrap().commands().to_vec();
                census
                    .commands
                    .push((time_s, stop::Sent::Raw(slots.clone())));
                census.raw_commands.push(slots);
            }
            Some(EscStatus::DATA_TYPE_ID) => {
                EscStatus::decode(payload).unwrap();
                census.status += 1;
            }
            Some(EscStatusExtended::DATA_TYPE_ID) => {
                EscStatusExtended::decode(payload).unwrap();
                census.extended += 1;
            }
            Some(RpmCommand::DATA_TYPE_ID) => {
                let slots = RpmCommand::decode(payload).unwrap().rpm().to_vec();
                census
                    .commands
                    .push((time_s, stop::Sent::Rpm(slots.clone())));
                census.rpm_commands.push(slots);
            }
            Some(NodeStatus::DATA_TYPE_ID) => {
                census
                    .uptimes_s
                    .push(NodeStatus::decode(payload).unwrap().uptime_s);
                census.node_status += 1;
            }
            Some(SafetyState::DATA_TYPE_ID) => {
                let status = SafetyState::decode(payload).unwrap().status;
                census.commands.push((time_s, stop::Sent::Safety(status)));
                census.safety += 1;
            }
            Some(ArmingStatus::DATA_TYPE_ID) => {
                let status = ArmingStatus::decode(payload).unwrap().status;
                census.commands.push((time_s, stop::Sent::Arming(status)));
                census.arming += 1;
            }
            other => panic!("unexpected data type {other:?}"),
        }
    }
    census
}

fn lockstep_matches_run_without_can(name: &str, duration_s: &str, limits: &[&str]) {
    let _serial = serial();
    require_bus();
    let rig_id = unique_rig_id(&format!("vcan_{}", name.replace('-', "_")));
    let dir = scratch_dir(&format!("vcan-lockstep-{name}"));
    let scenario = scenario_path(name);
    let expected = sim_telemetry(&scenario, &dir.join("sim"), &["--duration-s", duration_s]);
    let out = dir.join("can");
    let capture = Capture::start(&dir.join("candump.log"));
    let bridge_log = dir.join("bridge-can.log");
    let output = run_can(
        &scenario,
        &out,
        &rig_id,
        &[
            "--mode",
            "lockstep",
            "--duration-s",
            duration_s,
            "--can-log",
            bridge_log.to_str().unwrap(),
        ]
        .into_iter()
        .chain(limits.iter().copied())
        .collect::<Vec<_>>(),
    );
    let capture = capture.finish();
    assert_success(&output, "rig run --can");
    let telemetry = std::fs::read(out.join("telemetry.csv")).unwrap();
    assert!(
        telemetry == expected,
        "{name}: lockstep through CAN differs from the run without CAN"
    );

    let timing = timing(&out);
    let ticks = timing["ticks"].as_u64().unwrap();
    // No process allocates in its tick loop in steady state, the bridge
    // speaking DroneCAN and logging every frame included.
    for process in timing["processes"].as_array().unwrap() {
        assert_eq!(process["loop_allocations"].as_u64(), Some(0), "{process}");
    }
    let link = &timing["esc_link"];
    assert_eq!(link["status_received"].as_u64(), Some(4 * ticks), "{link}");
    // In lockstep the ESCs speak only when commanded and the bridge waits
    // for every answer, so nothing can be lost or joined mid-transfer.
    for counter in [
        "crc_errors",
        "malformed_frames",
        "out_of_sequence_frames",
        "rx_overflow_frames",
        "unexpected_frames",
        "send_errors",
    ] {
        assert_eq!(link[counter].as_u64(), Some(0), "{counter}: {link}");
    }

    // The bridge's --can-log: exactly one RawCommand per tick, then the stop
    // sequence (zeros for 300 ms, three disarms), and the 4 Status
    // answering each command of the ticks (those answering the stop's
    // zeros may come after the bridge stopped listening, or be lost on its
    // full receive queue while it stops: the VM can stall it for longer
    // than the queue lasts; the log marks each loss where it happened).
    let logged = read_log(&bridge_log);
    let census_log = census(&logged);
    let summary = |census: &BusCensus| {
        format!(
            "{} RawCommand, {} esc.Status, {} NodeStatus, {} SafetyState, {} ArmingStatus",
            census.raw_commands.len(),
            census.status,
            census.node_status,
            census.safety,
            census.arming
        )
    };
    let stopped = stop::stop_seen(&census_log, Some(ticks as usize));
    stop::assert_full_stop(&stopped, "end of the run, the bridge's log");
    assert_eq!(
        logged.dropped(),
        logged.dropped_since(stopped.first_zero_s),
        "the bridge lost frames before its stop sequence"
    );
    eprintln!(
        "{name}: the bridge lost {} frames on its receive queue during the stop",
        logged.dropped()
    );
    let stop_zeros = stopped.zeros as u64;
    assert_eq!(
        census_log.raw_commands.len() as u64,
        ticks + stop_zeros,
        "{}",
        summary(&census_log)
    );
    assert!(
        census_log.status as u64 >= 4 * ticks
            && census_log.status as u64 <= 4 * (ticks + stop_zeros),
        "{}",
        summary(&census_log)
    );
    assert!(
        census_log.raw_commands[..ticks as usize]
            .iter()
            .any(|cmd| cmd.iter().all(|c| *c > 0))
    );
    assert!(census_log.safety >= 2 && census_log.arming >= 2);
    assert!(census_log.node_status >= 1);

    // candump, an independent observer on the bus, sees only well-formed
    // transfers: the same, with the ESCs' answers to every zero of the stop,
    // minus what candump reports it dropped itself (in the emulated VM it
    // can fall behind; each lost frame costs at most one transfer).
    let census_bus = census(&capture);
    let dropped = capture.dropped();
    stop::assert_stop_on_bus(
        &stop::stop_seen(&census_bus, None),
        &capture,
        "end of the run, candump",
    );
    let expected_commands = ticks + stop_zeros;
    let expected_status = 4 * (ticks + stop_zeros);
    assert!(
        census_bus.raw_commands.len() as u64 + dropped >= expected_commands
            && census_bus.raw_commands.len() as u64 <= expected_commands,
        "candump: {} ({dropped} dropped by candump)",
        summary(&census_bus)
    );
    assert!(
        census_bus.status as u64 + dropped >= expected_status
            && census_bus.status as u64 <= expected_status,
        "candump: {} ({dropped} dropped by candump)",
        summary(&census_bus)
    );
    // In the emulated VM candump (it formats every frame as text) cannot
    // keep up with ~5000 frames/s and loses around a tenth, which it
    // reports; the check is meaningful as long as it saw most of the bus.
    assert!(
        dropped * 2 <= capture.frames.len() as u64,
        "candump dropped {dropped} frames and saw only {}",
        capture.frames.len()
    );

    // Every frame in --can-log was on the bus.
    let mut on_bus: std::collections::HashMap<(u32, Vec<u8>), i64> = Default::default();
    for frame in &capture.frames {
        *on_bus
            .entry((frame.id(), frame.data().to_vec()))
            .or_default() += 1;
    }
    let mut missing_from_capture = 0;
    for frame in &logged.frames {
        let count = on_bus
            .entry((frame.id(), frame.data().to_vec()))
            .or_default();
        *count -= 1;
        if *count < 0 {
            missing_from_capture += 1;
        }
    }
    assert!(
        missing_from_capture <= dropped,
        "{missing_from_capture} frames of --can-log not seen by candump ({dropped} dropped)"
    );
}

#[test]
fn issue_4_vcan_lockstep_hover_pulse_is_bit_identical_to_the_run_without_can() {
    // The default throttle limits never bind in hover-pulse (the largest
    // step between two ticks is ~11 of the 164 counts allowed).
    lockstep_matches_run_without_can("hover-pulse", "6", &[]);
}

#[test]
fn issue_4_vcan_lockstep_helix_is_bit_identical_to_the_run_without_can() {
    // Helix's controllers step the throttle by up to 39 % in one tick, so
    // the default slew limit binds; the run without CAN has no limit, and
    // 100 % per tick (the largest limit) never binds.
    lockstep_matches_run_without_can("helix", "6", &["--throttle-slew-pct-per-s", "100000"]);
}

/// Wall-clock µs per 1 ms tick in the realtime vcan tests.
///
/// The emulated VM (QEMU without KVM, 2 vCPUs for six processes) cannot
/// hold 1 kHz: measured there, the CAN path alone adds 1.7 ms per tick in
/// lockstep, and a realtime run at real time fell behind from the first
/// tick (5900 of 6000 ticks missed, the plant 2 s late by the end, helix
/// 15.7 m off). At 5 ms per tick the same run misses about 3 % of its
/// deadlines, and tracks as in lockstep.
const VM_PERIOD_US: u64 = 5000;

/// Wall-clock µs per 1 ms tick of the realtime flights ([`vm_flight_args`]),
/// whose result must match the in-process run: the slowest period the rig
/// takes. On a slower day of the same VM the 5 ms period was not enough
/// (2026-12-25: hover-pulse missed 4300 of 6000 plant deadlines, its
/// commands went stale and it touched down at 5.7 s; helix missed 2154).
/// At 10 ms the same day the plant missed 193 (hover-pulse) and 420 (helix),
/// and both flew within 5.3 mm of the in-process RMSE.
const FLIGHT_PERIOD_US: u64 = 10_000;

/// The realtime run in `out` flew as the in-process run in `sim`: no
/// touchdown, and each axis's position RMSE within `tolerance_m` of it.
/// The ESCs report on their own clock (status up to 20 ms old) and a VM
/// stall delays some ticks, so the telemetry is not identical. Measured in
/// the VM at [`FLIGHT_PERIOD_US`], the RMSE differed by at most 1.1 mm
/// (helix) and 5.3 mm (hover-pulse's z); the flights take 2 cm, about four times
/// the largest, so that a day with twice the misses still passes and a
/// loop that is not closed through CAN (metres off) or runs on stale
/// feedback throughout (centimetres) does not.
pub(crate) fn assert_flies_as_in_process(out: &Path, sim: &Path, what: &str, tolerance_m: f64) {
    let metrics = |dir: &Path| -> serde_json::Value {
        serde_json::from_str(&std::fs::read_to_string(dir.join("metrics.json")).unwrap()).unwrap()
    };
    let (realtime, reference) = (metrics(out), metrics(sim));
    assert!(
        realtime["touchdown"].is_null(),
        "{what}: touched down in realtime through CAN: {}",
        realtime["touchdown"]
    );
    for axis in ["x", "y", "z"] {
        let got = realtime[axis]["rmse_m"].as_f64().unwrap();
        let expected = reference[axis]["rmse_m"].as_f64().unwrap();
        eprintln!("{what}: {axis} RMSE {got:.4} m in realtime, {expected:.4} m in-process");
        assert!(
            (got - expected).abs() < tolerance_m,
            "{what}: {axis} RMSE {got} m through CAN in realtime (in-process: {expected} m)"
        );
    }
}

/// No ESC telemetry of the run in `out` (its `esc_link` counters `link`)
/// was lost beyond the frames the kernel dropped on either side: a frame
/// lost to the bridge's receive-queue overflow loses at most one esc.Status
/// transfer; a frame esc-sim's transmit queue refused ends that tick's
/// batch, at most one transfer of each of the 4 ESCs.
pub(crate) fn assert_no_status_lost_beyond_drops(out: &Path, link: &serde_json::Value) {
    let missed = link["status_missed"].as_u64().unwrap();
    let overflowed = link["rx_overflow_frames"].as_u64().unwrap();
    let refused = std::fs::read_to_string(out.join("logs/esc-sim.log"))
        .unwrap()
        .lines()
        .filter(|line| line.starts_with("esc-sim: warning: frame dropped"))
        .count() as u64;
    assert!(
        missed <= overflowed + 4 * refused,
        "{missed} esc.Status missed with {overflowed} frames lost to overflow, {refused} refused to esc-sim: {link}"
    );
}

/// A realtime flight's options on the VM: its slowed clock (`period_us`,
/// [`FLIGHT_PERIOD_US`] unless ESCs already run on another), 6 s of flight.
/// The emulated VM stalls for tens of ms at a time, so the detection limits
/// for a dead peer or ESC are raised, and no time is spent spinning (2
/// emulated cores for 6 processes). Misses are counted, not asserted: the
/// flights are about the CAN path in realtime, not the VM's timing.
pub(crate) fn vm_flight_args(period_us: u64) -> Vec<String> {
    [
        "--mode",
        "realtime",
        "--period-us",
        &period_us.to_string(),
        "--duration-s",
        "6",
        "--peer-timeout-ms",
        "5000",
        "--esc-offline-ms",
        "5000",
        "--spin-us",
        "0",
    ]
    .iter()
    .map(ToString::to_string)
    .collect()
}

fn realtime_flies(name: &str) {
    let _serial = serial();
    require_bus();
    let rig_id = unique_rig_id(&format!("vcan_rt_{}", name.replace('-', "_")));
    let dir = scratch_dir(&format!("vcan-realtime-{name}"));
    let scenario = scenario_path(name);
    sim_telemetry(&scenario, &dir.join("sim"), &["--duration-s", "6"]);
    let out = dir.join("can");
    let mut args = vm_flight_args(FLIGHT_PERIOD_US);
    args.extend([
        "--can-log".to_string(),
        dir.join("bridge-can.log").display().to_string(),
    ]);
    let args: Vec<&str> = args.iter().map(String::as_str).collect();
    let output = run_can(&scenario, &out, &rig_id, &args);
    assert_success(&output, "rig run --can --mode realtime");
    // Bus load at 1 Mbit/s of what the bridge saw (RawCommand at 1 kHz,
    // Status at 50 Hz per ESC, heartbeats): within the 40 % budget even
    // with worst-case bit stuffing. The log's time stamps are wall time, so
    // the load of the slowed run is scaled back to real time.
    let log = read_log(&dir.join("bridge-can.log"));
    let frames: Vec<(f64, CanFrame)> = log.times_s.iter().copied().zip(log.frames).collect();
    let load = esc_bridge::busload::bus_load(&frames, 1e6).expect("frames");
    let slowdown = FLIGHT_PERIOD_US as f64 / 1000.0;
    let (exact, worst_case) = (load.exact * slowdown, load.worst_case * slowdown);
    eprintln!(
        "{name}: bus load at 1 Mbit/s at real time: {:.1} % exact, {:.1} % worst case ({} frames in {:.2} s wall)",
        100.0 * exact,
        100.0 * worst_case,
        load.frames,
        load.duration_s
    );
    assert!(worst_case <= 0.40, "{load:?} ×{slowdown}");
    assert_flies_as_in_process(&out, &dir.join("sim"), name, 0.02);
    let timing = timing(&out);
    let link = &timing["esc_link"];
    // esc.Status at 50 Hz per ESC over the run's 6 s at least (the bridge
    // also counts what the ESCs sent while the rig was starting).
    let status = link["status_received"].as_u64().unwrap();
    assert!(status >= 4 * 50 * 5, "{status} esc.Status in 6 s: {link}");
    for counter in [
        "crc_errors",
        "malformed_frames",
        "unexpected_frames",
        "send_errors",
    ] {
        assert_eq!(link[counter].as_u64(), Some(0), "{counter}: {link}");
    }
    // In realtime the ESCs send Status on their own clock, so the bridge
    // may open its socket in the middle of an ESC's 3-frame transfer (at
    // most 2 orphaned continuation frames per ESC), and a VM stall can
    // overflow its receive queue (each lost frame orphans at most the 2
    // frames after it). Anything beyond that is a bridge or emulator bug
    // (issue 4 CI: 2 such frames were once counted as malformed).
    let out_of_sequence = link["out_of_sequence_frames"].as_u64().unwrap();
    let overflowed = link["rx_overflow_frames"].as_u64().unwrap();
    assert!(
        out_of_sequence <= 2 * 4 + 2 * overflowed,
        "{out_of_sequence} frames out of sequence with {overflowed} lost to overflow: {link}"
    );
    assert_no_status_lost_beyond_drops(&out, link);
    // Paced on the slowed period: tick 5999 cannot be released before
    // 5999 periods after tick 0, and the emulated ESCs keep the same clock.
    assert_eq!(
        timing["period_us"].as_u64(),
        Some(FLIGHT_PERIOD_US),
        "{timing}"
    );
    let wall_s = timing["wall_s"].as_f64().unwrap();
    assert!(
        wall_s >= 5999.0 * FLIGHT_PERIOD_US as f64 * 1e-6,
        "{wall_s} s wall"
    );
    let esc_sim = std::fs::read_to_string(out.join("logs/esc-sim.log")).unwrap();
    assert!(
        esc_sim.contains(&format!(
            "realtime mode, slowed (a 1 ms tick every {FLIGHT_PERIOD_US} µs)"
        )),
        "{esc_sim}"
    );
    // Before tick 0 the bridge listened and found each motor's ESC.
    let bridge_text = std::fs::read_to_string(out.join("logs/esc-bridge.log")).unwrap();
    for motor in 0..4 {
        let line = format!(
            "esc-bridge: motor {}: ESC index {motor} on node {} ({})",
            motor + 1,
            20 + motor,
            String::from_utf8_lossy(esc_bridge::emulator::EMULATED_NODE_NAME)
        );
        assert!(
            bridge_text.contains(&line),
            "`{line}` not in:\n{bridge_text}"
        );
    }
    assert!(
        bridge_text.contains("esc-bridge: pre-arm checks passed"),
        "{bridge_text}"
    );
    // Then it spooled the motors up from rest to hover before tick 0.
    assert!(
        bridge_text.contains("esc-bridge: spooled up: motors at 707."),
        "{bridge_text}"
    );
    // The run's end: zeros for 300 ms, then disarmed, as the ESCs saw it.
    let bridge_log = read_log(&dir.join("bridge-can.log")).sent_by(BRIDGE_NODE_ID);
    let sent = census(&bridge_log);
    // Its GetNodeInfo requests, one frame each, one per ESC at least.
    assert!(sent.node_info_frames >= 4, "{}", sent.node_info_frames);
    // One node from the bring-up through the spool-up to the end: its
    // uptime never goes back (a monitor would take that for a restart).
    assert!(
        sent.uptimes_s.windows(2).all(|pair| pair[0] <= pair[1]),
        "{:?}",
        sent.uptimes_s
    );
    let stopped = stop::stop_seen(&sent, None);
    stop::assert_full_stop(&stopped, &format!("{name}: end of the realtime run"));
    assert!(esc_sim.contains("esc-sim: disarmed"), "{esc_sim}");
}

#[test]
fn issue_4_vcan_realtime_hover_pulse_flies_through_can() {
    realtime_flies("hover-pulse");
}

#[test]
fn issue_15_vcan_rpm_command_flies_and_status_extended_reaches_the_bridge() {
    let _serial = serial();
    require_bus();
    let rig_id = unique_rig_id("vcan_rpm");
    let dir = scratch_dir("vcan-rpm");
    let scenario = scenario_path("hover-pulse");
    sim_telemetry(&scenario, &dir.join("sim"), &["--duration-s", "6"]);
    let out = dir.join("can");
    let log = dir.join("bridge-can.log");
    let mut args = vm_flight_args(FLIGHT_PERIOD_US);
    args.extend(
        ["--esc-command", "rpm", "--can-log", log.to_str().unwrap()].map(ToString::to_string),
    );
    let args: Vec<&str> = args.iter().map(String::as_str).collect();
    let output = run_can(&scenario, &out, &rig_id, &args);
    assert_success(&output, "rig run --can --esc-command rpm");
    // The emulated ESCs follow the set-point in closed loop, as the
    // simulated bank does: within the RawCommand flights' 2 cm.
    assert_flies_as_in_process(&out, &dir.join("sim"), "rpm", 0.02);
    let logged = read_log(&log);
    let sent = census(&logged.sent_by(BRIDGE_NODE_ID));
    // Only RPMCommand, at hover about 6752 rpm (707 rad/s), the stop too.
    assert!(
        sent.raw_commands.is_empty(),
        "{} RawCommands",
        sent.raw_commands.len()
    );
    assert!(
        sent.rpm_commands.len() > 1000,
        "{}",
        sent.rpm_commands.len()
    );
    let hover_rpm = sent
        .rpm_commands
        .iter()
        .filter(|slots| slots.len() == 4 && slots.iter().all(|rpm| (6000..7500).contains(rpm)));
    assert!(hover_rpm.count() > 500);
    stop::assert_full_stop(&stop::stop_seen(&sent, None), "the rpm run's end");
    // The ESCs' StatusExtended (one frame) came after every 5th Status
    // (three frames), as the bridge received them.
    let frames_of = |data_type: u16| {
        logged
            .frames
            .iter()
            .filter(|frame| {
                matches!(CanId::from_raw(frame.id()),
                    Ok(CanId::Message { data_type_id, .. }) if data_type_id == data_type)
            })
            .count()
    };
    let (extended, status) = (
        frames_of(EscStatusExtended::DATA_TYPE_ID),
        frames_of(EscStatus::DATA_TYPE_ID) / 3,
    );
    assert!(
        extended > 0 && extended.abs_diff(status / 5) <= 8,
        "{extended} StatusExtended for {status} Status"
    );
    let _ = std::fs::remove_dir_all(dir);
}

#[test]
fn issue_4_vcan_realtime_helix_flies_through_can() {
    realtime_flies("helix");
}

/// Frames of one transfer as `cansend` arguments.
fn cansend(frame: &CanFrame) {
    let data: String = frame
        .data()
        .iter()
        .map(|byte| format!("{byte:02X}"))
        .collect();
    let status = Command::new("cansend")
        .args([interface(), format!("{:08X}#{data}", frame.id())])
        .status()
        .expect("cansend");
    assert!(status.success(), "cansend failed");
}

fn cansend_raw(spec: &str) {
    let status = Command::new("cansend")
        .args([interface().as_str(), spec])
        .status()
        .expect("cansend");
    assert!(status.success(), "cansend {spec} failed");
}

#[test]
fn issue_4_vcan_garbage_and_bad_crc_are_counted_and_lockstep_stays_identical() {
    let _serial = serial();
    require_bus();
    let name = "hover-pulse";
    let rig_id = unique_rig_id("vcan_garbage");
    let dir = scratch_dir("vcan-garbage");
    let scenario = scenario_path(name);
    let expected = sim_telemetry(&scenario, &dir.join("sim"), &["--duration-s", "4"]);
    let out = dir.join("can");

    // An esc.Status from a stranger (node 99) whose transfer CRC is wrong,
    // a continuation frame with no start, a start frame too short for its
    // CRC, a standard-id frame, and
    // random-length random-data frames from cangen. None of them may disturb the ESCs' own
    // transfers (other source node ids), so lockstep stays bit-identical.
    let mut stranger = Transmitter::new(NodeId::new(99).unwrap());
    let status = EscStatus {
        error_count: 0,
        voltage_v: 16.0,
        current_a: 1.0,
        temperature_k: 300.0,
        rpm: 4000,
        power_rating_pct: 50,
        esc_index: 0,
    };
    let mut bad_crc: Vec<CanFrame> = stranger
        .broadcast(&status, Priority::new(24).unwrap())
        .unwrap()
        .as_slice()
        .to_vec();
    let first = bad_crc[0];
    let mut data = first.data().to_vec();
    data[0] ^= 0xFF; // the CRC's low byte
    bad_crc[0] = CanFrame::new(first.id(), &data).unwrap();
    let orphan = bad_crc[1];
    // A start frame too short to hold the transfer CRC (SOT, not EOT), from
    // node 98 so that no earlier frame of node 99 shares its reassembly slot
    // (the source node id is the CAN id's low 7 bits).
    let short_start = CanFrame::new((first.id() & !0x7F) | 98, &[0x12, 0x80]).unwrap();

    let running = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(true));
    let injector = std::thread::spawn({
        let running = running.clone();
        move || {
            let mut rounds = 0;
            // Inject for as long as the rig runs (its processes take a few
            // seconds to start in the VM).
            while running.load(std::sync::atomic::Ordering::SeqCst) {
                for frame in &bad_crc {
                    cansend(frame);
                }
                cansend(&orphan);
                cansend(&short_start);
                cansend_raw("123#DEADBEEF");
                let status = Command::new("cangen")
                    .args([
                        interface().as_str(),
                        "-e",
                        "-g",
                        "1",
                        "-n",
                        "20",
                        "-I",
                        // Priority 24, vendor data type 20500 (unused by
                        // anyone here), node 99: never a command or Status.
                        "18501463",
                        "-L",
                        "r",
                        "-D",
                        "r",
                    ])
                    .status()
                    .expect("cangen");
                assert!(status.success(), "cangen failed");
                rounds += 1;
                std::thread::sleep(Duration::from_millis(50));
            }
            rounds
        }
    });
    let output = run_can(
        &scenario,
        &out,
        &rig_id,
        &["--mode", "lockstep", "--duration-s", "4"],
    );
    running.store(false, std::sync::atomic::Ordering::SeqCst);
    let rounds: u32 = injector.join().unwrap();
    assert!(rounds > 0);
    assert_success(&output, "rig run --can with garbage on the bus");
    let telemetry = std::fs::read(out.join("telemetry.csv")).unwrap();
    assert!(
        telemetry == expected,
        "garbage on the bus changed the lockstep run"
    );
    let link = &timing(&out)["esc_link"];
    for counter in [
        "crc_errors",
        "malformed_frames",
        "out_of_sequence_frames",
        "unexpected_frames",
    ] {
        assert!(
            link[counter].as_u64().unwrap() >= 1,
            "{counter} not counted: {link}"
        );
    }
}

/// Decoded esc.Status from the bus, with the time each arrived.
fn collect_status(
    bus: &mut SocketCanBus,
    receiver: &mut Receiver,
    until: Instant,
    log: &mut Vec<(Instant, EscStatus)>,
) {
    let started = Instant::now();
    while Instant::now() < until {
        let Some(Received::Frame(frame)) = bus.receive(Duration::from_millis(2)).unwrap() else {
            continue;
        };
        let now_us = started.elapsed().as_micros() as u64;
        if let Ok(Some(transfer)) = receiver.accept(&frame, now_us)
            && transfer.data_type_id() == Some(EscStatus::DATA_TYPE_ID)
        {
            log.push((
                Instant::now(),
                EscStatus::decode(transfer.payload()).unwrap(),
            ));
        }
    }
}

#[test]
fn issue_4_vcan_esc_command_timeout_stops_the_motors() {
    let _serial = serial();
    require_bus();
    let dir = scratch_dir("vcan-timeout");
    let mut emulator = Command::new(rig_binary())
        .args([
            "esc-sim",
            scenario_path("hover-pulse").to_str().unwrap(),
            "--can",
            &interface(),
            "--mode",
            "realtime",
            "--status-rate-hz",
            "200",
            "--duration-s",
            "20",
            "--out",
            dir.to_str().unwrap(),
        ])
        .stderr(Stdio::from(
            std::fs::File::create(dir.join("esc-sim.log")).unwrap(),
        ))
        .spawn()
        .expect("start esc-sim");
    // Only talk to it once it listens (start-up is slow in the VM).
    let ready_deadline = Instant::now() + Duration::from_secs(60);
    while !std::fs::read_to_string(dir.join("esc-sim.log"))
        .unwrap_or_default()
        .contains("esc-sim: ready")
    {
        assert!(
            Instant::now() < ready_deadline,
            "esc-sim did not start within 60 s"
        );
        assert!(emulator.try_wait().unwrap().is_none(), "esc-sim exited");
        std::thread::sleep(Duration::from_millis(50));
    }

    let mut bus = SocketCanBus::open(&interface()).unwrap();
    let mut receiver = Receiver::new(&[(EscStatus::DATA_TYPE_ID, EscStatus::SIGNATURE)]);
    let mut controller = Transmitter::new(NodeId::new(10).unwrap());
    let send = |bus: &mut SocketCanBus, frames: &[CanFrame]| {
        for frame in frames {
            bus.send(frame).unwrap();
        }
    };
    let arming_priority = Priority::new(16).unwrap();

    // Arm and command ~4000/8191 at ~200 Hz for 0.5 s, then go silent.
    let mut log = Vec::new();
    let command = RawCommand::new(&[4000, 4000, 4000, 4000]).unwrap();
    let started = Instant::now();
    while started.elapsed() < Duration::from_millis(500) {
        let frames = controller
            .broadcast(
                &SafetyState {
                    status: SafetyState::SAFETY_OFF,
                },
                arming_priority,
            )
            .unwrap();
        send(&mut bus, frames.as_slice());
        let frames = controller
            .broadcast(
                &ArmingStatus {
                    status: ArmingStatus::FULLY_ARMED,
                },
                arming_priority,
            )
            .unwrap();
        send(&mut bus, frames.as_slice());
        let frames = controller
            .broadcast(&command, Priority::new(7).unwrap())
            .unwrap();
        send(&mut bus, frames.as_slice());
        collect_status(
            &mut bus,
            &mut receiver,
            Instant::now() + Duration::from_millis(5),
            &mut log,
        );
    }
    let last_command = Instant::now();
    collect_status(
        &mut bus,
        &mut receiver,
        last_command + Duration::from_millis(700),
        &mut log,
    );
    let _ = emulator.kill();
    let _ = emulator.wait();

    let commanded_rpm = esc_bridge::speed_to_rpm(esc_bridge::raw_to_speed(4000, 0.0, 1000.0));
    let near = |status: &EscStatus| (status.rpm - commanded_rpm).abs() < commanded_rpm / 20;
    let before: Vec<_> = log.iter().filter(|(at, _)| *at < last_command).collect();
    assert!(
        before.iter().any(|(_, status)| near(status)),
        "motors never reached the commanded speed: {:?}",
        before.last()
    );
    // Held for the 200 ms timeout: nothing below half the commanded speed
    // within 150 ms of the last command, then stopped. The times are when
    // this thread read each status, never before the emulator sent it, so
    // an early stop cannot look late; but a VM stall of this thread (tens to
    // hundreds of ms) can push every status of the window past it, so the
    // window may be empty, and the emulator's own log says when its
    // timeout fired.
    let spinning = |status: &EscStatus| status.rpm > commanded_rpm / 2;
    let held: Vec<_> = log
        .iter()
        .filter(|(at, _)| *at > last_command && *at < last_command + Duration::from_millis(150))
        .map(|(at, status)| (at.duration_since(last_command).as_millis(), status.rpm))
        .collect();
    assert!(
        held.iter().all(|(_, rpm)| *rpm > commanded_rpm / 2),
        "command not held for the timeout (ms after the last command, rpm): {held:?}"
    );
    let stopped_after = log
        .iter()
        .find(|(at, status)| *at > last_command && !spinning(status))
        .map(|(at, _)| at.duration_since(last_command));
    assert!(
        stopped_after.is_some_and(|after| after >= Duration::from_millis(150)),
        "stopped after {stopped_after:?}"
    );
    // Stopped afterwards, and the timeout is counted as an ESC error.
    let (_, last) = log.last().unwrap();
    assert_eq!(
        last.rpm, 0,
        "motor still turning after the command timeout: {last:?}"
    );
    assert!(last.error_count >= 1, "{last:?}");
    let text = std::fs::read_to_string(dir.join("esc-sim.log")).unwrap();
    assert!(
        text.contains("esc-sim: no RawCommand for 200 ms"),
        "the emulator's timeout is not 200 ms: {text}"
    );
}

#[test]
fn issue_4_vcan_a_missing_esc_stops_the_run_naming_its_motor() {
    let _serial = serial();
    require_bus();
    let rig_id = unique_rig_id("vcan_missing");
    let dir = scratch_dir("vcan-missing");
    // Motor 4 on ESC index 4, which no emulated ESC has (they are 0..=3).
    let started = Instant::now();
    let output = run_can(
        &scenario_path("hover-pulse"),
        &dir.join("can"),
        &rig_id,
        &[
            "--mode",
            "lockstep",
            "--duration-s",
            "2",
            "--esc-map",
            "0,1,2,4",
            "--timeout-ms",
            "1000",
        ],
    );
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert_eq!(output.status.code(), Some(4), "{stderr}");
    assert!(
        stderr.contains("ESC of motor 4 (ESC index 4) sent no esc.Status"),
        "{stderr}"
    );
    assert!(stderr.contains("esc-bridge failed at tick 0"), "{stderr}");
    // Bounded: the 1 s timeout plus start-up and shutdown.
    assert!(
        started.elapsed() < Duration::from_secs(120),
        "{:?}",
        started.elapsed()
    );
}

#[test]
fn issue_4_vcan_receive_queue_overflow_is_counted_not_lost() {
    // A reader that falls behind: 3000 frames arrive while it is not
    // reading, far more than a socket's default receive buffer holds. Every
    // frame is either received or counted by the kernel (SO_RXQ_OVFL), and
    // the counter must have seen the overflow.
    let _serial = serial();
    require_bus();
    const SENT: u64 = 3000;
    let mut reader = SocketCanBus::open(&interface()).unwrap();
    let mut writer = SocketCanBus::open(&interface()).unwrap();
    // Vendor data type 20500 from node 98: nobody else on the bus listens.
    let id = 24 << 24 | 20500 << 8 | 98;
    for index in 0..SENT {
        let frame = CanFrame::new(id, &[(index % 256) as u8, 0xC0]).unwrap();
        writer.send(&frame).unwrap();
    }
    let mut received = 0u64;
    while let Some(frame) = reader.receive(Duration::from_millis(200)).unwrap() {
        if let Received::Frame(frame) = frame
            && frame.id() == id
        {
            received += 1;
        }
    }
    // The kernel reports its drop count with the frames queued after a
    // drop: one more frame brings the news.
    let marker = CanFrame::new(id, &[0xFF, 0xFF, 0xC0]).unwrap();
    writer.send(&marker).unwrap();
    assert_eq!(
        reader.receive(Duration::from_secs(2)).unwrap(),
        Some(Received::Frame(marker))
    );
    let dropped = reader.rx_overflow_frames();
    assert!(dropped > 0, "no overflow counted, {received} received");
    assert_eq!(
        received + dropped,
        SENT,
        "{received} received + {dropped} dropped"
    );
}
