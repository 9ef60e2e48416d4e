//! The pre-arm checks on a real bus: before a realtime run the bridge
//! listens, and a bus it must not arm on is refused, each problem named,
//! before anything is armed or commanded. The emulated ESCs follow the
//! VM's slowed clock, as in the realtime flight tests.

use std::path::Path;
use std::process::{Command, Output, Stdio};
use std::time::Duration;

use rig_tests::{remove_rig_files, rig_binary, rig_run, scenario_path, scratch_dir, unique_rig_id};

use crate::node_services::{Peer, Reaped, wait_for_line};
use crate::{BRIDGE_NODE_ID, VM_PERIOD_US, census, interface, read_log, require_bus, serial};

/// `rig run --can` in realtime on the VM's clock with `extra`; the bridge's
/// frames go to `dir/bridge-can.log`.
fn run(dir: &Path, name: &str, extra: &[&str]) -> Output {
    let rig_id = unique_rig_id(&format!("vcan_prearm_{name}"));
    let period_us = VM_PERIOD_US.to_string();
    let bridge_log = dir.join("bridge-can.log");
    let iface = interface();
    let mut args = vec![
        "--can",
        &iface,
        "--mode",
        "realtime",
        "--period-us",
        &period_us,
        "--duration-s",
        "2",
        // The launcher adds the bridge's listening to it: a refusal comes
        // after 8 s of emulated time (40 s here).
        "--ready-timeout-s",
        "25",
        "--peer-timeout-ms",
        "2000",
        "--spin-us",
        "0",
        "--can-log",
        bridge_log.to_str().unwrap(),
    ];
    args.extend_from_slice(extra);
    let output = rig_run(
        &scenario_path("hover-pulse"),
        &dir.join("run"),
        &rig_id,
        &args,
    );
    remove_rig_files(&rig_id);
    output
}

/// The run was refused before the start with every one of `needles`, and
/// the bridge (node `bridge_node`) armed and commanded nothing.
fn assert_refused(output: &Output, dir: &Path, bridge_node: u8, needles: &[&str]) {
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert_eq!(output.status.code(), Some(4), "{stderr}");
    assert!(
        stderr.contains("esc-bridge failed before the run started"),
        "{stderr}"
    );
    for needle in needles {
        assert!(stderr.contains(needle), "`{needle}` not in: {stderr}");
    }
    let sent = census(&read_log(&dir.join("bridge-can.log")).sent_by(bridge_node));
    assert_eq!(
        (sent.raw_commands.len(), sent.arming, sent.safety),
        (0, 0, 0),
        "the bridge armed or commanded before the checks passed"
    );
    let esc_sim = std::fs::read_to_string(dir.join("run/logs/esc-sim.log")).unwrap_or_default();
    assert!(!esc_sim.contains("esc-sim: armed"), "{esc_sim}");
}

/// One more emulated ESC (static node ID `node_id`, ESC index 0) on the
/// VM's clock.
fn extra_esc(dir: &Path, node_id: u8) -> Reaped {
    let log = dir.join("extra-esc.log");
    let mut child = Command::new(rig_binary())
        .args(["esc-sim", scenario_path("hover-pulse").to_str().unwrap()])
        .args(["--can", &interface(), "--mode", "realtime"])
        .args(["--period-us", &VM_PERIOD_US.to_string()])
        .args(["--escs", "1", "--node-id", &node_id.to_string()])
        .args(["--duration-s", "150"])
        .args(["--out", dir.join("extra-esc").to_str().unwrap()])
        .stderr(Stdio::from(std::fs::File::create(&log).unwrap()))
        .spawn()
        .unwrap();
    wait_for_line(&log, "esc-sim: ready", &mut child, Duration::from_secs(60));
    Reaped::new(child)
}

#[test]
fn issue_15_vcan_a_missing_or_duplicate_esc_index_is_refused_before_arming() {
    let _serial = serial();
    require_bus();
    let dir = scratch_dir("vcan-prearm-indices");
    // The launcher's ESCs are nodes 20..=23 on indices 0..=3; a fifth ESC
    // on node 40 also says index 0, and motor 4 asks for index 4.
    let _extra = extra_esc(&dir, 40);
    let output = run(&dir, "indices", &["--esc-map", "0,1,2,4"]);
    assert_refused(
        &output,
        &dir,
        BRIDGE_NODE_ID,
        &[
            "refusing to arm the ESCs",
            "motor 1: ESC index 0 is reported by nodes [20, 40]",
            "motor 4: no node reports ESC index 4",
        ],
    );
    let _ = std::fs::remove_dir_all(dir);
}

#[test]
fn issue_15_vcan_a_second_raw_command_sender_is_refused_before_arming() {
    let _serial = serial();
    require_bus();
    let dir = scratch_dir("vcan-prearm-commander");
    // pydronecan's node 1 commands the ESCs, as a flight controller left on
    // the bench would.
    let mut commander = Peer::start(&dir, "commander", &["commander", &interface(), "1", "150"]);
    commander.go();
    let output = run(&dir, "commander", &[]);
    assert_refused(
        &output,
        &dir,
        BRIDGE_NODE_ID,
        &["node 1 sends RawCommand: its commands would fight the bridge's"],
    );
    let _ = std::fs::remove_dir_all(dir);
}

#[test]
fn issue_15_vcan_a_node_on_the_bridges_node_id_is_refused_before_arming() {
    let _serial = serial();
    require_bus();
    let dir = scratch_dir("vcan-prearm-conflict");
    // The launcher's first ESC is node 20.
    let output = run(&dir, "conflict", &["--node-id", "20"]);
    assert_refused(
        &output,
        &dir,
        20,
        &["another node on the bus uses node ID 20"],
    );
    let _ = std::fs::remove_dir_all(dir);
}
