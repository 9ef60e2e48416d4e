//! The fault matrix's lockstep half through CAN (the realtime half is
//! [`crate::stop`]): processes stopped with SIGSTOP and continued within
//! the lockstep timeout leave the run bit-identical to the run without CAN;
//! a killed plant or a stalled controller is named with its tick, within
//! its bound, and the bridge still commands zero for 300 ms and disarms, as
//! its own log and candump show.

use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use rig_tests::launcher::error_line;
use rig_tests::{
    remove_rig_files, rig_binary, rig_files_left, scenario_path, scratch_dir, sim_telemetry,
    unique_rig_id,
};

use crate::node_services::Reaped;
use crate::stop::{
    assert_detected_within, assert_full_stop, assert_stop_on_bus, child_pid, signal, stop_seen,
    wait_exit,
};
use crate::{BRIDGE_NODE_ID, Capture, census, interface, read_log, require_bus, serial};

/// The lockstep `--timeout-ms` of these runs: a VM stall is hundreds of
/// ms at most, a hold below is [`HOLD`].
const LOCKSTEP_TIMEOUT_MS: u64 = 5000;

/// Each SIGSTOP's length before its SIGCONT: a tenth of the timeout.
const HOLD: Duration = Duration::from_millis(500);

/// Simulated seconds: about 40 s of wall time in the VM (the CAN path adds
/// about 2 ms a tick there), room for the holds.
const FLIGHT_S: &str = "20";

/// A lockstep hover-pulse through CAN, waited for until the bridge's
/// `--can-log` shows it commanding (it is written in blocks as it goes):
/// the launcher, the run's folder, and the bridge's log.
fn lockstep_run(dir: &Path, rig_id: &str) -> (Reaped, PathBuf, PathBuf) {
    let out = dir.join("run");
    let can_log = dir.join("bridge-can.log");
    let scenario = scenario_path("hover-pulse");
    let log = |name: &str| Stdio::from(std::fs::File::create(dir.join(name)).unwrap());
    let mut launcher = Reaped::new(
        Command::new(rig_binary())
            .args(["run", scenario.to_str().unwrap()])
            .args(["--out", out.to_str().unwrap(), "--rig-id", rig_id])
            .args(["--can", &interface(), "--ready-timeout-s", "25"])
            .args(["--mode", "lockstep", "--duration-s", FLIGHT_S])
            .args(["--timeout-ms", &LOCKSTEP_TIMEOUT_MS.to_string()])
            .args(["--can-log", can_log.to_str().unwrap()])
            .stdout(log("rig.stdout"))
            .stderr(log("rig.stderr"))
            .spawn()
            .unwrap(),
    );
    let deadline = Instant::now() + Duration::from_secs(120);
    while std::fs::metadata(&can_log).map_or(0, |meta| meta.len()) < 64 * 1024 {
        if let Some(status) = launcher.child().try_wait().unwrap() {
            panic!("the run ended ({status}) before its bridge commanded");
        }
        assert!(Instant::now() < deadline, "the bridge never commanded");
        std::thread::sleep(Duration::from_millis(50));
    }
    (launcher, out, can_log)
}

#[test]
fn issue_16_vcan_lockstep_processes_stopped_and_continued_leave_the_run_unchanged() {
    let _serial = serial();
    require_bus();
    let rig_id = unique_rig_id("vcan_lockstep_cont");
    let dir = scratch_dir("vcan-lockstep-cont");
    let scenario = scenario_path("hover-pulse");
    let expected = sim_telemetry(&scenario, &dir.join("sim"), &["--duration-s", FLIGHT_S]);
    let (mut launcher, out, _) = lockstep_run(&dir, &rig_id);
    let launcher_pid = launcher.child().id();
    // Every process of the tick chain, and the ESCs.
    for name in [
        "controller-proc",
        "esc-bridge",
        "esc-sim",
        "plant-proc",
        "disturbance-proc",
    ] {
        let pid = child_pid(launcher_pid, name);
        signal(pid, libc::SIGSTOP);
        std::thread::sleep(HOLD);
        signal(pid, libc::SIGCONT);
        std::thread::sleep(HOLD);
    }
    assert!(
        launcher.child().try_wait().unwrap().is_none(),
        "the run ended before the last hold: the holds cannot have been tested"
    );
    let status = wait_exit(launcher.child(), Duration::from_secs(300));
    remove_rig_files(&rig_id);
    let stderr = std::fs::read_to_string(dir.join("rig.stderr")).unwrap();
    assert!(status.success(), "{status}\n{stderr}");
    let telemetry = std::fs::read(out.join("telemetry.csv")).unwrap();
    assert!(
        telemetry == expected,
        "held and continued, lockstep through CAN differs from the run without CAN"
    );
    let _ = std::fs::remove_dir_all(dir);
}

/// A fault of the chain in lockstep through CAN: `name` gets `sig`.
fn lockstep_fault(name: &str, sig: i32, what: &str) {
    let _serial = serial();
    require_bus();
    let rig_id = unique_rig_id(&format!("vcan_ls_{what}"));
    let dir = scratch_dir(&format!("vcan-lockstep-{what}"));
    let capture = Capture::start(&dir.join("candump.log"));
    let (mut launcher, out, can_log) = lockstep_run(&dir, &rig_id);
    let launcher_pid = launcher.child().id();
    let pid = child_pid(launcher_pid, name);
    let signalled_ns = rig_tests::launcher::monotonic_ns();
    signal(pid, sig);
    let status = wait_exit(launcher.child(), Duration::from_secs(60));
    let files = rig_files_left(&rig_id);
    assert!(files.is_empty(), "{what}: left behind: {files:?}");
    let capture = capture.finish();
    let stderr = std::fs::read_to_string(dir.join("rig.stderr")).unwrap();
    assert_eq!(status.code(), Some(4), "{what}: {status}\n{stderr}");
    let line = error_line(&stderr);
    assert!(
        line.contains(name) && line.contains("tick"),
        "{what}: the error line does not name {name} and its tick: {line}"
    );
    // A death is seen at once, a stall after the lockstep timeout.
    let timeout = if sig == libc::SIGSTOP {
        Duration::from_millis(LOCKSTEP_TIMEOUT_MS)
    } else {
        Duration::ZERO
    };
    assert_detected_within(&out, signalled_ns, timeout, what);
    let bridge_text = std::fs::read_to_string(out.join("logs/esc-bridge.log")).unwrap();
    assert!(
        bridge_text.contains("esc-bridge: ESCs disarmed"),
        "{what}:\n{bridge_text}"
    );
    let from_bridge = stop_seen(&census(&read_log(&can_log).sent_by(BRIDGE_NODE_ID)), None);
    assert_full_stop(&from_bridge, &format!("{what}, the bridge's log"));
    let on_bus_log = capture.sent_by(BRIDGE_NODE_ID);
    let on_bus = stop_seen(&census(&on_bus_log), None);
    assert_stop_on_bus(&on_bus, &on_bus_log, &format!("{what}, candump"));
    let esc_sim = std::fs::read_to_string(out.join("logs/esc-sim.log")).unwrap();
    assert!(esc_sim.contains("esc-sim: disarmed"), "{what}:\n{esc_sim}");
    let _ = std::fs::remove_dir_all(dir);
}

#[test]
fn issue_16_vcan_lockstep_a_killed_plant_is_named_and_the_escs_held_at_zero_then_disarmed() {
    lockstep_fault("plant-proc", libc::SIGKILL, "plant_kill");
}

#[test]
fn issue_16_vcan_lockstep_a_stalled_controller_is_named_and_the_escs_held_at_zero_then_disarmed() {
    lockstep_fault("controller-proc", libc::SIGSTOP, "ctrl_stall");
}
