//! The bench tools that drive motors, on emulated throttle-driven ESCs
//! (`esc-sim --motor throttle`, whose steady speed is ω_max·√((1 − e)·t +
//! e·t²)): `rig esc-test` spins exactly the chosen ESC and stops like a run,
//! as candump sees it; `rig esc-calibrate` recovers the emulator's curve
//! within 2 %; and `rig run` flies hover-pulse on those ESCs through the
//! calibration.
//!
//! The ESCs out of the box getting their IDs and indices (steps 1–3 of the
//! bench path) are `node_services`' bring-up test: allocation on a slowed
//! clock would take minutes in the VM, so these steps (4–6) use ESCs with
//! static IDs on the slowed clock the run needs.

use std::path::Path;
use std::process::{Command, Output, Stdio};
use std::time::Duration;

use esc_bridge::calibration::Calibration;
use esc_bridge::sim::RAW_COMMAND_MAX;
use rig_tests::{remove_rig_files, rig_binary, rig_run, scenario_path, scratch_dir, sim_telemetry};
use serde_json::Value;

use crate::node_services::{Reaped, wait_for_line};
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

/// Four throttle-driven ESCs, node IDs 20..=23, indices 0..=3, on the VM's
/// slowed clock, telemetry at AP_Periph's 50 Hz (of emulated time).
fn start_throttle_escs(dir: &Path) -> Reaped {
    let log = dir.join("esc-sim.log");
    let mut child = Command::new(rig_binary())
        .args(["esc-sim", scenario_path("hover-pulse").to_str().unwrap()])
        .args(["--can", &interface(), "--mode", "realtime"])
        .args(["--period-us", &VM_PERIOD_US.to_string()])
        .args(["--motor", "throttle", "--status-rate-hz", "50"])
        .args(["--duration-s", "400", "--out", dir.to_str().unwrap()])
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
fn issue_15_esc_test_spins_exactly_the_chosen_esc_and_stops_like_a_run() {
    let _serial = serial();
    require_bus();
    let dir = scratch_dir("vcan-esc-test");
    let iface = interface();
    // High throttle without the confirmation: refused before the bus.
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
    let escs = start_throttle_escs(&dir);
    let capture = Capture::start(&dir.join("candump.log"));
    let output = rig(&[
        "esc-test",
        &iface,
        "--esc-index",
        "2",
        "--duration-s",
        "3",
        "--listen-s",
        LISTEN_S,
        "--json",
    ]);
    assert!(output.status.success(), "{}", text(&output));
    // The ESCs report until stopped: the capture ends once the bus is quiet.
    drop(escs);
    let log = capture.finish();
    let report: Value = serde_json::from_slice(&output.stdout).unwrap();
    assert_eq!(report["node_id"], 22, "{report:#}");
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
    let indices: Vec<u64> = others
        .iter()
        .map(|other| other["esc_index"].as_u64().unwrap())
        .collect();
    assert_eq!(indices, [0, 1, 3], "{report:#}");
    for other in others {
        assert_eq!(other["max_rpm"], 0, "{report:#}");
    }
    // On the bus: our RawCommands gave only slot 2 a throttle, never above
    // 10 %, and ended in zeros for 300 ms, then disarm.
    let ours = census(&log.sent_by(TOOL_NODE_ID));
    assert!(ours.raw_commands.len() > 100, "{}", ours.raw_commands.len());
    for slots in &ours.raw_commands {
        assert_eq!(slots.len(), 4, "{slots:?}");
        assert_eq!([slots[0], slots[1], slots[3]], [0, 0, 0], "{slots:?}");
        assert!((0..=raw).contains(&slots[2]), "{slots:?}");
    }
    assert!(ours.raw_commands.iter().any(|slots| slots[2] == raw));
    let stopped = crate::stop::stop_seen(&ours, None);
    crate::stop::assert_stop_on_bus(&stopped, log.dropped(), "esc-test's end");
    let _ = std::fs::remove_dir_all(dir);
}

#[test]
fn issue_15_esc_calibrate_recovers_the_emulated_curve_and_a_run_flies_through_it() {
    let _serial = serial();
    require_bus();
    let dir = scratch_dir("vcan-esc-calibrate");
    let iface = interface();
    let file = dir.join("esc-calibration.toml");
    let file_arg = file.to_str().unwrap();
    let output = rig(&["esc-calibrate", &iface, "--max-throttle-pct", "50"]);
    assert_eq!(output.status.code(), Some(2), "{}", text(&output));
    assert!(text(&output).contains("confirm the frame is clamped down"));
    let _escs = start_throttle_escs(&dir);
    let output = rig(&[
        "esc-calibrate",
        &iface,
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
        file_arg,
    ]);
    assert!(output.status.success(), "{}", text(&output));
    eprintln!("{}", String::from_utf8_lossy(&output.stdout));
    let calibration = Calibration::load(&file).unwrap();
    let indices: Vec<u8> = calibration.esc.iter().map(|esc| esc.esc_index).collect();
    assert_eq!(indices, [0, 1, 2, 3]);
    for esc in &calibration.esc {
        assert_eq!(esc.node_id, 20 + esc.esc_index);
        assert_eq!(esc.points.len(), 8);
        // Within 2 % of the emulator's curve from 5 % throttle up.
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
    // Real ESCs refuse a slowed clock; emulated ones say so explicitly.
    let scenario = scenario_path("hover-pulse");
    let period = VM_PERIOD_US.to_string();
    let run_args = |extra: &[&str]| -> Vec<String> {
        let mut args: Vec<String> = [
            "--can",
            iface.as_str(),
            "--no-esc-sim",
            "--mode",
            "realtime",
            "--period-us",
            period.as_str(),
            "--duration-s",
            "6",
            "--ready-timeout-s",
            "25",
            "--peer-timeout-ms",
            "5000",
            "--esc-offline-ms",
            "5000",
            "--spin-us",
            "0",
            "--esc-calibration",
            file_arg,
        ]
        .iter()
        .map(ToString::to_string)
        .collect();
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
    let contents = std::fs::read_to_string(&file).unwrap();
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
        text(&output).contains("motor 1's ESC index 0 is on node 20 (unique ID "),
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
    let _ = std::fs::remove_dir_all(dir);
}
