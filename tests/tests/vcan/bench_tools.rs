//! The bench path of the README's "Bringing up real ESCs", end to end on
//! one set of emulated ESCs taken out of the box: throttle-driven
//! (`esc-sim --motor throttle`, whose steady speed is ω_max·√((1 − e)·t +
//! e·t²)), without node IDs, all at ESC index 0, on the VM's slowed clock
//! (their allocation requests keep wall time, as firmware's do).
//!
//! 1. Four such ESCs start.
//! 2. `rig can-scan` gives them IDs and lists them.
//! 3. `rig can-param` sets their indices.
//! 4. `rig esc-test` spins exactly the chosen ESC and stops like a run, as
//!    candump sees it.
//! 5. `rig esc-calibrate` recovers the emulator's curve within 2 %.
//! 6. `rig run` refuses the runs it must refuse, then flies hover-pulse on
//!    them through the calibration as the in-process run does.

use std::path::Path;
use std::process::{Command, Output, Stdio};
use std::time::Duration;

use esc_bridge::calibration::Calibration;
use esc_bridge::sim::RAW_COMMAND_MAX;
use rig_tests::{remove_rig_files, rig_binary, rig_run, scenario_path, scratch_dir, sim_telemetry};
use serde_json::Value;

use crate::node_services::{Reaped, Scan, hex, wait_for_line};
use crate::{
    Capture, VM_PERIOD_US, assert_flies_as_in_process, census, interface, require_bus, serial,
};

/// Our tools' node ID (`--node-id` default).
const TOOL_NODE_ID: u8 = 127;
/// hover-pulse's top speed, rad/s, and the emulator's default thrust expo.
const MAX_SPEED_RAD_S: f64 = 1000.0;
const THRUST_EXPO: f64 = 0.65;
/// The tools list a node once they have its NodeStatus, once a second of
/// the ESCs' slowed time: 5 s of wall time.
const LISTEN_S: &str = "6";

fn emulated_speed(throttle: f64) -> f64 {
    MAX_SPEED_RAD_S * ((1.0 - THRUST_EXPO) * throttle + THRUST_EXPO * throttle * throttle).sqrt()
}

/// The first ESC's serial: the unique IDs are those of serials 30..=33.
const FIRST_SERIAL: u8 = 30;

/// Four throttle-driven ESCs out of the box (no node ID, index 0), their
/// parameters kept in `dir/state.toml`, on the VM's slowed clock,
/// telemetry at AP_Periph's 50 Hz (of emulated time).
fn start_escs_out_of_the_box(dir: &Path) -> Reaped {
    let log = dir.join("esc-sim.log");
    let state = dir.join("state.toml");
    let mut child = Command::new(rig_binary())
        .args(["esc-sim", scenario_path("hover-pulse").to_str().unwrap()])
        .args(["--can", &interface(), "--mode", "realtime"])
        .args(["--period-us", &VM_PERIOD_US.to_string()])
        .args(["--motor", "throttle", "--status-rate-hz", "50"])
        .args(["--node-id", "dynamic", "--escs", "4"])
        .args(["--serial", &FIRST_SERIAL.to_string()])
        .args(["--state", state.to_str().unwrap()])
        .args(["--duration-s", "900", "--out", dir.to_str().unwrap()])
        .stderr(Stdio::from(std::fs::File::create(&log).unwrap()))
        .spawn()
        .unwrap();
    wait_for_line(&log, "esc-sim: ready", &mut child, Duration::from_secs(60));
    Reaped::new(child)
}

fn rig(args: &[&str]) -> Output {
    Command::new(rig_binary()).args(args).output().unwrap()
}

fn text(output: &Output) -> String {
    format!(
        "{:?}\n{}\n{}",
        output.status,
        String::from_utf8_lossy(&output.stdout),
        String::from_utf8_lossy(&output.stderr)
    )
}

#[test]
fn issue_15_bench_path_from_the_box_to_a_first_flight() {
    let _serial = serial();
    require_bus();
    let dir = scratch_dir("vcan-bench-path");
    refused_before_the_bus();
    // 1. Four ESCs out of the box.
    let escs = start_escs_out_of_the_box(&dir);
    // 2. The census gives them IDs and lists them.
    let ids = census_allocates_and_lists(&dir);
    // 3. Each gets its index, saved.
    set_indices(&dir, &ids);
    // 4. The motor test spins index 2 alone.
    esc_test_spins_only(&dir, 2, ids[2]);
    // 5. The calibration recovers each ESC's curve.
    let file = dir.join("esc-calibration.toml");
    let calibration = calibrate(&file, &ids);
    // 6. A first flight through it.
    fly_through(&dir, &file, &calibration, &ids);
    drop(escs);
    let _ = std::fs::remove_dir_all(dir);
}

/// What the motor tools refuse before they touch the bus: a high throttle
/// without the propellers confirmed off, a calibration without the frame
/// confirmed clamped.
fn refused_before_the_bus() {
    let iface = interface();
    let output = rig(&[
        "esc-test",
        &iface,
        "--esc-index",
        "2",
        "--throttle-pct",
        "30",
    ]);
    assert_eq!(output.status.code(), Some(2), "{}", text(&output));
    assert!(
        text(&output).contains("above 15 %: confirm the propellers are off with --props-off"),
        "{}",
        text(&output)
    );
    let output = rig(&["esc-calibrate", &iface, "--max-throttle-pct", "50"]);
    assert_eq!(output.status.code(), Some(2), "{}", text(&output));
    assert!(text(&output).contains("confirm the frame is clamped down"));
}

/// Step 2: `rig can-scan` (its allocator on, the table in `dir`) gives the
/// four ESCs the IDs 125 down to 122 and lists each at index 0. Returns
/// the node ID of each ESC, in serial order.
fn census_allocates_and_lists(dir: &Path) -> Vec<u8> {
    let table = dir.join("allocation.txt");
    // Allocation takes a few seconds of wall time, then a node is listed
    // with its next NodeStatus, once a second of the ESCs' slowed time.
    let report = Scan::start(
        dir,
        "can-scan",
        &[
            "--duration-s",
            "16",
            "--allocation-table",
            table.to_str().unwrap(),
        ],
    )
    .report();
    let mut ids = Vec::new();
    for serial in FIRST_SERIAL..FIRST_SERIAL + 4 {
        let unique_id = hex(esc_bridge::emulator::emulated_unique_id(serial));
        let node = report["nodes"]
            .as_array()
            .unwrap()
            .iter()
            .find(|node| node["unique_id"] == unique_id.as_str())
            .unwrap_or_else(|| panic!("no node with unique ID {unique_id}: {report:#}"));
        let indices: Vec<u64> = node["escs"]
            .as_array()
            .unwrap()
            .iter()
            .map(|esc| esc["esc_index"].as_u64().unwrap())
            .collect();
        assert_eq!(
            indices,
            [0],
            "out of the box every ESC is index 0: {node:#}"
        );
        ids.push(u8::try_from(node["node_id"].as_u64().unwrap()).unwrap());
    }
    let mut sorted = ids.clone();
    sorted.sort_unstable();
    assert_eq!(sorted, [122, 123, 124, 125], "{report:#}");
    let granted = report["granted"].as_array().unwrap();
    assert_eq!(granted.len(), 4, "{report:#}");
    ids
}

/// Step 3: `rig can-param` gives ESC i (serial order) index i, saved on
/// the node; a listing names every parameter; a value of the wrong type is
/// refused.
fn set_indices(dir: &Path, ids: &[u8]) {
    let iface = interface();
    for (i, node_id) in ids.iter().enumerate() {
        let node = node_id.to_string();
        let value = i.to_string();
        let output = rig(&["can-param", &iface, &node, "ESC_NUMBER", &value]);
        assert!(output.status.success(), "{}", text(&output));
        let stdout = String::from_utf8_lossy(&output.stdout);
        assert!(
            stdout.starts_with(&format!("ESC_NUMBER = {i}  (default 0, 0..=19)")),
            "{stdout}"
        );
        assert!(
            stdout.contains(&format!("saved on node {node_id}")),
            "{stdout}"
        );
    }
    let state = std::fs::read_to_string(dir.join("state.toml")).unwrap();
    for i in 0..ids.len() {
        assert!(state.contains(&format!("esc_index = {i}")), "{state}");
    }
    let output = rig(&["can-param", &iface, &ids[0].to_string()]);
    let listing = String::from_utf8_lossy(&output.stdout);
    for name in ["CAN_NODE = 0", "ESC_NUMBER = 0", "ESC_REVERSE = 0"] {
        assert!(listing.contains(name), "{listing}");
    }
    let output = rig(&[
        "can-param",
        &iface,
        &ids[1].to_string(),
        "ESC_NUMBER",
        "one",
    ]);
    assert_eq!(output.status.code(), Some(2), "{}", text(&output));
    assert!(
        text(&output).contains("ESC_NUMBER is an integer; `one` is not one"),
        "{}",
        text(&output)
    );
}

/// Step 4: `rig esc-test` spins index `index` (on node `node_id`) at 10 %
/// to the emulator's steady speed there, no other ESC turns, and candump
/// sees only that slot commanded, then zeros for 300 ms and the disarm.
fn esc_test_spins_only(dir: &Path, index: usize, node_id: u8) {
    // Only our tool's frames: the ESCs keep reporting after it ends.
    let capture = Capture::of_node(&dir.join("candump.log"), TOOL_NODE_ID);
    let output = rig(&[
        "esc-test",
        &interface(),
        "--esc-index",
        &index.to_string(),
        "--duration-s",
        "3",
        "--listen-s",
        LISTEN_S,
        "--json",
    ]);
    assert!(output.status.success(), "{}", text(&output));
    let log = capture.finish();
    let report: Value = serde_json::from_slice(&output.stdout).unwrap();
    assert_eq!(report["node_id"], node_id, "{report:#}");
    assert_eq!(report["name"], "org.quadrig.esc-sim", "{report:#}");
    // 10 % of full scale, as RawCommand carries it; the emulated motor's
    // steady speed there, within an rpm's rounding and the slew's tail.
    let raw = (0.1 * f64::from(RAW_COMMAND_MAX)).round() as i16;
    let expected = emulated_speed(f64::from(raw) / f64::from(RAW_COMMAND_MAX));
    let got = report["speed_rad_s"].as_f64().unwrap();
    assert!(
        (got / expected - 1.0).abs() < 0.01,
        "{got} rad/s at 10 % (the emulator's curve: {expected}): {report:#}"
    );
    assert!(report["reports"].as_u64().unwrap() >= 5, "{report:#}");
    // Every other ESC was heard, and none turned.
    let others = report["others"].as_array().unwrap();
    let indices: Vec<usize> = others
        .iter()
        .map(|other| other["esc_index"].as_u64().unwrap() as usize)
        .collect();
    let expected_others: Vec<usize> = (0..4).filter(|&other| other != index).collect();
    assert_eq!(indices, expected_others, "{report:#}");
    for other in others {
        assert_eq!(other["max_rpm"], 0, "{report:#}");
    }
    // On the bus: our RawCommands gave only slot `index` a throttle, never
    // above 10 %, and ended in zeros for 300 ms, then disarm.
    let ours_log = log.sent_by(TOOL_NODE_ID);
    let ours = census(&ours_log);
    assert!(ours.raw_commands.len() > 100, "{}", ours.raw_commands.len());
    for slots in &ours.raw_commands {
        assert_eq!(slots.len(), 4, "{slots:?}");
        for (slot, &value) in slots.iter().enumerate() {
            if slot == index {
                assert!((0..=raw).contains(&value), "{slots:?}");
            } else {
                assert_eq!(value, 0, "{slots:?}");
            }
        }
    }
    assert!(ours.raw_commands.iter().any(|slots| slots[index] == raw));
    let stopped = crate::stop::stop_seen(&ours, None);
    crate::stop::assert_stop_on_bus(&stopped, &ours_log, "esc-test's end");
}

/// Step 5: `rig esc-calibrate` steps the four ESCs through 8 levels and
/// writes `file`, whose curves are within 2 % of the emulator's from 5 %
/// throttle up, each ESC named by its node ID.
fn calibrate(file: &Path, ids: &[u8]) -> Calibration {
    let output = rig(&[
        "esc-calibrate",
        &interface(),
        "--secured",
        "--listen-s",
        LISTEN_S,
        "--levels",
        "8",
        "--settle-s",
        "1",
        "--measure-s",
        "1.5",
        "--out",
        file.to_str().unwrap(),
    ]);
    assert!(output.status.success(), "{}", text(&output));
    eprintln!("{}", String::from_utf8_lossy(&output.stdout));
    let calibration = Calibration::load(file).unwrap();
    let indices: Vec<u8> = calibration.esc.iter().map(|esc| esc.esc_index).collect();
    assert_eq!(indices, [0, 1, 2, 3]);
    for esc in &calibration.esc {
        assert_eq!(esc.node_id, ids[usize::from(esc.esc_index)]);
        assert_eq!(esc.points.len(), 8);
        for step in 5..=100 {
            let throttle = f64::from(step) / 100.0;
            let error = esc.curve.speed_rad_s(throttle) / emulated_speed(throttle) - 1.0;
            assert!(
                error.abs() < 0.02,
                "ESC index {}: {:.2} % off at throttle {throttle}: {esc:?}",
                esc.esc_index,
                error * 100.0
            );
        }
    }
    calibration
}

/// Step 6: the runs a bench must refuse (a slowed clock on ESCs not
/// declared emulated, no calibration on throttle-driven ESCs, a
/// calibration of other ESCs), then the flight through `file`, which
/// tracks as the in-process run does.
fn fly_through(dir: &Path, file: &Path, calibration: &Calibration, ids: &[u8]) {
    let iface = interface();
    let file_arg = file.to_str().unwrap();
    // Real ESCs refuse a slowed clock; emulated ones say so explicitly.
    let scenario = scenario_path("hover-pulse");
    let run_args = |extra: &[&str]| -> Vec<String> {
        let mut args: Vec<String> = [
            "--can",
            iface.as_str(),
            "--no-esc-sim",
            "--ready-timeout-s",
            "25",
        ]
        .map(ToString::to_string)
        .into();
        // The clock of the ESCs this test started.
        args.extend(crate::vm_flight_args(VM_PERIOD_US));
        args.extend(["--esc-calibration", file_arg].map(ToString::to_string));
        args.extend(extra.iter().map(ToString::to_string));
        args
    };
    let refused_id = rig_tests::unique_rig_id("vcan_cal_refused");
    let args = run_args(&[]);
    let args: Vec<&str> = args.iter().map(String::as_str).collect();
    let output = rig_run(&scenario, &dir.join("refused"), &refused_id, &args);
    remove_rig_files(&refused_id);
    assert_eq!(output.status.code(), Some(2), "{}", text(&output));
    assert!(
        text(&output).contains("needs --period-us 1000"),
        "{}",
        text(&output)
    );
    // Uncalibrated, the linear command spins these ESCs 7 % above hover:
    // the spool-up before tick 0 refuses the run, naming every motor.
    let uncalibrated_id = rig_tests::unique_rig_id("vcan_uncalibrated");
    let args = run_args(&["--emulated-escs"]);
    let calibration_at = args
        .iter()
        .position(|arg| arg == "--esc-calibration")
        .unwrap();
    let args: Vec<&str> = args
        .iter()
        .enumerate()
        .filter(|(at, _)| !(calibration_at..=calibration_at + 1).contains(at))
        .map(|(_, arg)| arg.as_str())
        .collect();
    let output = rig_run(
        &scenario,
        &dir.join("uncalibrated"),
        &uncalibrated_id,
        &args,
    );
    remove_rig_files(&uncalibrated_id);
    assert_eq!(output.status.code(), Some(4), "{}", text(&output));
    for motor in 1..=4 {
        let named = format!("motor {motor} (ESC index {}) reports 75", motor - 1);
        assert!(text(&output).contains(&named), "{named}: {}", text(&output));
    }
    assert!(text(&output).contains("calibrate it (rig esc-calibrate)"));
    // A calibration measured on other ESCs (index 0's unique ID changed)
    // is refused before anything is armed.
    let elsewhere = dir.join("elsewhere.toml");
    let contents = std::fs::read_to_string(file).unwrap();
    let first_id = &calibration.esc[0].unique_id;
    assert_eq!(first_id.len(), 32, "{first_id}");
    std::fs::write(
        &elsewhere,
        contents.replacen(first_id.as_str(), &"0".repeat(32), 1),
    )
    .unwrap();
    let elsewhere_id = rig_tests::unique_rig_id("vcan_elsewhere");
    let mut args = run_args(&["--emulated-escs"]);
    let at = args.iter().position(|arg| arg == file_arg).unwrap();
    args[at] = elsewhere.to_str().unwrap().to_string();
    let args: Vec<&str> = args.iter().map(String::as_str).collect();
    let output = rig_run(&scenario, &dir.join("elsewhere"), &elsewhere_id, &args);
    remove_rig_files(&elsewhere_id);
    assert_eq!(output.status.code(), Some(4), "{}", text(&output));
    assert!(
        text(&output).contains(&format!(
            "motor 1's ESC index 0 is on node {} (unique ID ",
            ids[0]
        )),
        "{}",
        text(&output)
    );
    // The run through the calibration flies as the in-process one does.
    sim_telemetry(&scenario, &dir.join("sim"), &["--duration-s", "6"]);
    let rig_id = rig_tests::unique_rig_id("vcan_calibrated");
    let args = run_args(&["--emulated-escs"]);
    let args: Vec<&str> = args.iter().map(String::as_str).collect();
    let out = dir.join("can");
    let output = rig_run(&scenario, &out, &rig_id, &args);
    remove_rig_files(&rig_id);
    assert!(output.status.success(), "{}", text(&output));
    // Within 2 cm: a curve off by 7 % (the uncalibrated linear command)
    // would not pass the spool-up, and this run measured 0.2 mm.
    assert_flies_as_in_process(&out, &dir.join("sim"), "calibrated", 0.02);
}
