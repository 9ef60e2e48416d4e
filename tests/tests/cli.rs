//! The `rig` command line as a user meets it: byte-identical output for the
//! same scenario and seed, and one clear error line with a deliberate exit
//! code for every kind of bad input — never a panic.

use std::process::Output;

use rig_tests::{rig, scenario_path, scratch_dir, sim_telemetry};

/// Asserts a failed run: the exit code, one `error:` line naming `needle`, no panic.
fn assert_clean_failure(output: &Output, code: i32, needle: &str) {
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert_eq!(output.status.code(), Some(code), "stderr: {stderr}");
    assert!(!stderr.contains("panicked"), "panic: {stderr}");
    let lines: Vec<&str> = stderr
        .lines()
        .filter(|line| !line.trim().is_empty())
        .collect();
    assert_eq!(lines.len(), 1, "expected one error line, got: {stderr}");
    assert!(lines[0].starts_with("error: "), "{stderr}");
    assert!(lines[0].contains(needle), "`{needle}` not in: {stderr}");
    // Each cause once (an error that prints its source and also returns it
    // from `source()` once showed up twice).
    let parts: Vec<&str> = lines[0].split(": ").collect();
    for (index, part) in parts.iter().enumerate() {
        assert!(
            part.len() < 8 || !parts[index + 1..].contains(part),
            "`{part}` repeated in: {stderr}"
        );
    }
}

#[test]
fn same_scenario_and_seed_give_byte_identical_telemetry() {
    // hover-waves draws random torques and turbulence every tick.
    let dir = scratch_dir("determinism");
    let scenario = scenario_path("hover-waves");
    let first = sim_telemetry(&scenario, &dir.join("a"), &[]);
    let second = sim_telemetry(&scenario, &dir.join("b"), &[]);
    assert!(
        first == second,
        "telemetry differs between two identical runs"
    );
    let other_seed = sim_telemetry(&scenario, &dir.join("c"), &["--seed", "99"]);
    assert!(first != other_seed, "the seed has no effect");
    let metrics = std::fs::read_to_string(dir.join("a/metrics.json")).unwrap();
    assert!(metrics.contains("\"controller\": \"adrc\""), "{metrics}");
    let _ = std::fs::remove_dir_all(dir);
}

#[test]
fn telemetry_has_one_row_per_tick_and_the_documented_header() {
    let dir = scratch_dir("rows");
    let bytes = sim_telemetry(&scenario_path("hover-step"), &dir, &["--controller", "pid"]);
    // Plain numbers and bare names: no field is ever quoted, so a split on
    // commas reads the file exactly.
    let text = String::from_utf8(bytes).unwrap();
    let mut lines = text.lines();
    let header: Vec<&str> = lines.next().unwrap().split(',').collect();
    let expected =
        "tick,t,x,y,z,roll,pitch,yaw,x_ref,y_ref,z_ref,roll_ref,pitch_ref,yaw_ref,w1,w2,w3,w4";
    for name in expected.split(',') {
        assert!(header.contains(&name), "missing column {name}");
    }
    let mut rows = 0;
    for line in lines {
        assert_eq!(line.split(',').count(), header.len(), "row {rows}: {line}");
        rows += 1;
    }
    assert_eq!(rows, 8000, "hover-step lasts 8 s at 1 kHz");
    let _ = std::fs::remove_dir_all(dir);
}

#[test]
fn missing_scenario_file() {
    let output = rig(&["sim", "/nonexistent/none.toml"]);
    assert_clean_failure(&output, 2, "/nonexistent/none.toml");
}

#[test]
fn toml_syntax_error_names_line_and_column() {
    let dir = scratch_dir("syntax");
    let path = dir.join("bad.toml");
    std::fs::write(&path, "[scenario]\nname = \"x\"\nduration_s = = 3\n").unwrap();
    let output = rig(&["sim", path.to_str().unwrap()]);
    assert_clean_failure(&output, 2, "bad.toml:3:");
    let _ = std::fs::remove_dir_all(dir);
}

#[test]
fn unknown_field_is_named() {
    let dir = scratch_dir("unknown");
    let path = dir.join("typo.toml");
    let text = std::fs::read_to_string(scenario_path("hover-pulse")).unwrap();
    std::fs::write(
        &path,
        text.replace("[metrics]", "[metrics]\nstart_seconds = 1.0"),
    )
    .unwrap();
    let output = rig(&["sim", path.to_str().unwrap()]);
    assert_clean_failure(&output, 2, "unknown field `start_seconds`");
    let _ = std::fs::remove_dir_all(dir);
}

#[test]
fn invalid_value_names_field_value_and_allowed_range() {
    let dir = scratch_dir("invalid");
    let path = dir.join("invalid.toml");
    let text = std::fs::read_to_string(scenario_path("hover-pulse")).unwrap();
    std::fs::write(&path, text.replace("duration_s = 0.5", "duration_s = -0.5")).unwrap();
    let output = rig(&["sim", path.to_str().unwrap()]);
    assert_clean_failure(&output, 2, "disturbance.events[0].duration_s");
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert!(
        stderr.contains("-0.5") && stderr.contains("allowed"),
        "{stderr}"
    );
    let _ = std::fs::remove_dir_all(dir);
}

#[test]
fn unknown_controller_flag_lists_the_allowed_ones() {
    let output = rig(&[
        "sim",
        scenario_path("hover-pulse").to_str().unwrap(),
        "--controller",
        "lqr",
    ]);
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert_eq!(output.status.code(), Some(2), "{stderr}");
    assert!(stderr.contains("adrc, ladrc, pid, pid-weak"), "{stderr}");
    assert!(!stderr.contains("panicked"));
}

#[test]
fn unwritable_output_folder() {
    let dir = scratch_dir("unwritable");
    // A regular file where the output folder should be created.
    let blocker = dir.join("file");
    std::fs::write(&blocker, "not a folder").unwrap();
    let out = blocker.join("run");
    let output = rig(&[
        "sim",
        scenario_path("hover-pulse").to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
    ]);
    assert_clean_failure(&output, 3, "cannot write");
    let _ = std::fs::remove_dir_all(dir);
}

#[test]
fn compare_writes_table_and_figure() {
    let dir = scratch_dir("compare");
    let output = rig(&[
        "compare",
        scenario_path("hover-pulse").to_str().unwrap(),
        "--out",
        dir.to_str().unwrap(),
    ]);
    assert!(
        output.status.success(),
        "{}",
        String::from_utf8_lossy(&output.stderr)
    );
    let table = std::fs::read_to_string(dir.join("comparison.md")).unwrap();
    for controller in ["adrc", "ladrc", "pid", "pid-weak"] {
        assert!(table.contains(&format!("| {controller} |")), "{table}");
        assert!(dir.join(controller).join("telemetry.csv").exists());
    }
    let png = std::fs::read(dir.join("comparison.png")).unwrap();
    assert_eq!(&png[..8], b"\x89PNG\r\n\x1a\n", "not a PNG");
    let _ = std::fs::remove_dir_all(dir);
}

#[test]
fn period_us_outside_realtime_or_beyond_the_peer_timeout_is_refused() {
    let dir = scratch_dir("period-us");
    let scenario = scenario_path("hover-pulse");
    let out = dir.join("run");
    let run = |extra: &[&str]| {
        let mut args = vec![
            "run",
            scenario.to_str().unwrap(),
            "--out",
            out.to_str().unwrap(),
            "--rig-id",
            "period_us_refused",
        ];
        args.extend_from_slice(extra);
        rig(&args)
    };
    // Each is refused before anything starts.
    assert_clean_failure(
        &run(&["--period-us", "4000"]),
        2,
        "--period-us 4000: applies to --mode realtime only",
    );
    assert_clean_failure(
        &run(&[
            "--mode",
            "realtime",
            "--period-us",
            "10000",
            "--peer-timeout-ms",
            "40",
        ]),
        2,
        "the peer timeout must be at least 5 periods (50 ms)",
    );
    let output = run(&["--mode", "realtime", "--period-us", "30000"]);
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert_eq!(output.status.code(), Some(2), "{stderr}");
    assert!(stderr.contains("30000 is not in 1000..=10000"), "{stderr}");
    assert!(!out.exists(), "a refused run wrote {}", out.display());
    // The emulated ESCs take the same period, in realtime only, and
    // refuse it before writing anything.
    let esc_sim_out = dir.join("esc-sim");
    let output = rig(&[
        "esc-sim",
        scenario.to_str().unwrap(),
        "--can",
        "vcan0",
        "--period-us",
        "4000",
        "--out",
        esc_sim_out.to_str().unwrap(),
    ]);
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert_eq!(output.status.code(), Some(2), "{stderr}");
    assert_eq!(
        stderr.trim(),
        "error: a period of 4000 µs applies to realtime mode only (lockstep answers each command at once)"
    );
    assert!(
        !esc_sim_out.exists(),
        "a refused esc-sim wrote {}",
        esc_sim_out.display()
    );
    let _ = std::fs::remove_dir_all(dir);
}

#[test]
fn can_load_scales_a_slowed_log_to_real_time() {
    let dir = scratch_dir("can-load");
    let log = dir.join("slowed.log");
    // 11 RawCommand frames (priority 16, node 10), one per tick of a run at
    // 5000 µs per tick: 50 ms of wall time, 10 ms of simulated time.
    let id = (16u32 << 24) | (1030 << 8) | 10;
    let mut text: String = (0..11)
        .map(|tick| {
            format!(
                "({:.6}) vcan0 {id:08X}#00000000C0\n",
                100.0 + 0.005 * tick as f64
            )
        })
        .collect();
    // A logger's own losses (candump -d, the bridge's --can-log) are
    // reported, not mistaken for frames.
    text.push_str("DROPCOUNT: dropped 3 CAN frames on 'vcan0' socket (total drops 3)\n");
    std::fs::write(&log, text).unwrap();
    let rate = |extra: &[&str]| -> f64 {
        let mut args = vec!["can-load", log.to_str().unwrap()];
        args.extend_from_slice(extra);
        let output = rig(&args);
        let stdout = String::from_utf8_lossy(&output.stdout);
        assert!(
            output.status.success(),
            "{stdout}{}",
            String::from_utf8_lossy(&output.stderr)
        );
        assert!(
            stdout.contains("the logger lost 3 frames (DROPCOUNT lines)"),
            "{stdout}"
        );
        let line = stdout
            .lines()
            .find(|line| line.starts_with("1030 esc.RawCommand"))
            .unwrap_or_else(|| panic!("no RawCommand row: {stdout}"));
        line.split_whitespace().nth(2).unwrap().parse().unwrap()
    };
    let wall = rate(&[]);
    let real_time = rate(&["--period-us", "5000"]);
    assert!((wall - 220.0).abs() < 1e-6, "{wall} frames/s");
    assert!(
        (real_time - 5.0 * wall).abs() < 1e-6,
        "{real_time} frames/s"
    );
    let _ = std::fs::remove_dir_all(dir);
}

#[test]
fn real_escs_in_lockstep_or_slowed_are_refused() {
    let scenario = scenario_path("hover-pulse");
    let real_escs = |extra: &[&str]| {
        let mut args = vec!["run", scenario.to_str().unwrap()];
        args.extend_from_slice(&["--can", "can0", "--no-esc-sim", "--rig-id", "real_escs"]);
        args.extend_from_slice(extra);
        rig(&args)
    };
    assert_clean_failure(
        &real_escs(&[]),
        2,
        "--no-esc-sim (real ESCs) needs --mode realtime",
    );
    assert_clean_failure(
        &real_escs(&["--mode", "realtime", "--period-us", "2000"]),
        2,
        "--no-esc-sim (real ESCs) needs --period-us 1000",
    );
}

#[test]
fn throttle_limits_out_of_range_are_refused() {
    let scenario = scenario_path("hover-pulse");
    let refused = |flag: &str, value: &str, needle: &str| {
        let output = rig(&[
            "run",
            scenario.to_str().unwrap(),
            "--can",
            "vcan0",
            "--rig-id",
            "throttle_refused",
            flag,
            value,
        ]);
        let stderr = String::from_utf8_lossy(&output.stderr);
        assert_eq!(output.status.code(), Some(2), "{stderr}");
        assert!(!stderr.contains("panicked"), "{stderr}");
        assert!(stderr.contains(flag) && stderr.contains(needle), "{stderr}");
    };
    refused(
        "--throttle-cap-pct",
        "150",
        "a throttle cap of 150.0 % is outside (0, 100] %",
    );
    refused(
        "--throttle-cap-pct",
        "0",
        "a throttle cap of 0.0 % is outside (0, 100] %",
    );
    refused("--throttle-cap-pct", "NaN", "is outside (0, 100] %");
    refused(
        "--throttle-cap-pct",
        "half",
        "\"half\" is not a number of %",
    );
    refused(
        "--throttle-slew-pct-per-s",
        "200000",
        "a throttle slew limit of 200000 %/s is outside (0, 100000] %/s",
    );
    refused(
        "--throttle-slew-pct-per-s",
        "0",
        "a throttle slew limit of 0 %/s is outside (0, 100000] %/s",
    );
}

/// A process binary started by hand gets one clear line for a missing,
/// unreadable or foreign handover (another process's file), exit 2, and no
/// panic; `rig run` writes a handover per process that it accepts.
#[test]
fn a_process_refuses_a_handover_that_is_not_its_own() {
    let dir = scratch_dir("handover");
    let out = dir.join("run");
    let scenario = scenario_path("hover-pulse");
    let rig_id = format!("handover_{}", std::process::id());
    let output = rig_tests::rig_run(&scenario, &out, &rig_id, &["--duration-s", "1.5"]);
    assert!(
        output.status.success(),
        "{}",
        String::from_utf8_lossy(&output.stderr)
    );
    let process = |name: &str, args: &[&str]| {
        std::process::Command::new(rig_tests::rig_binary().with_file_name(name))
            .args(args)
            .output()
            .expect("run a process binary")
    };
    let refused = |output: Output, expected: &str| {
        let stderr = String::from_utf8_lossy(&output.stderr);
        assert_eq!(output.status.code(), Some(2), "{stderr}");
        assert!(!stderr.contains("panicked"), "{stderr}");
        assert_eq!(stderr.lines().count(), 1, "{stderr}");
        assert!(
            stderr.starts_with(expected),
            "`{expected}` is not the start of: {stderr}"
        );
    };
    let plant_handover = out.join("logs/plant-proc.run.toml");
    let plant_handover = plant_handover.to_str().unwrap();
    refused(
        process("controller-proc", &["--run", plant_handover]),
        &format!(
            "controller-proc: error: {plant_handover}: not a run description for this process: unknown field"
        ),
    );
    let missing = dir.join("missing.toml");
    refused(
        process("disturbance-proc", &["--run", missing.to_str().unwrap()]),
        &format!(
            "disturbance-proc: error: cannot read {}: ",
            missing.display()
        ),
    );
    refused(
        process("esc-bridge", &["scenarios/hover-pulse.toml"]),
        "esc-bridge: error: unexpected argument 'scenarios/hover-pulse.toml' found",
    );
    let help = process("plant-proc", &["--help"]);
    assert!(help.status.success());
    assert!(String::from_utf8_lossy(&help.stdout).contains("--run <FILE>"));
    refused(
        process("esc-sim", &["--run", plant_handover]),
        &format!(
            "esc-sim: error: {plant_handover}: not a run description for this process: unknown field"
        ),
    );
    let _ = std::fs::remove_dir_all(dir);
}

/// `rig esc-sim` resolves the scenario and the flags into one description
/// and becomes `esc-sim` on it; `esc-sim` checks the description's values
/// again (it may be written by hand).
#[test]
fn esc_sim_runs_on_the_description_rig_esc_sim_writes() {
    let dir = scratch_dir("esc-sim-description");
    let scenario = scenario_path("hover-pulse");
    // No such interface on the host (and none by this name in the VM): the
    // emulator itself reports it, so the description was handed over.
    let output = rig(&[
        "esc-sim",
        scenario.to_str().unwrap(),
        "--can",
        "nosuchcan9",
        "--mode",
        "realtime",
        "--status-rate-hz",
        "200",
        "--out",
        dir.to_str().unwrap(),
    ]);
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert_eq!(output.status.code(), Some(1), "{stderr}");
    assert_eq!(stderr.lines().count(), 1, "{stderr}");
    assert!(
        stderr.starts_with("esc-sim: error: CAN interface nosuchcan9: "),
        "{stderr}"
    );
    let description = dir.join("esc-sim.run.toml");
    let text = std::fs::read_to_string(&description).unwrap();
    for line in [
        "interface = \"nosuchcan9\"",
        "mode = \"realtime\"",
        "status_rate_hz = 200",
        "command_timeout_ms = 200",
        "require_arming = true",
    ] {
        assert!(text.lines().any(|l| l == line), "no `{line}` in:\n{text}");
    }
    // A rate that does not divide 1000, written by hand.
    std::fs::write(
        &description,
        text.replace("status_rate_hz = 200", "status_rate_hz = 3"),
    )
    .unwrap();
    let output = std::process::Command::new(rig_tests::rig_binary().with_file_name("esc-sim"))
        .arg("--run")
        .arg(&description)
        .output()
        .expect("run esc-sim");
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert_eq!(output.status.code(), Some(2), "{stderr}");
    assert_eq!(
        stderr.trim(),
        format!(
            "esc-sim: error: {}: a status rate of 3 Hz must divide 1000 (1, 2, 4, 5, 8, 10, 20, 25, 40, 50, 100, 125, 200, 250, 500, 1000)",
            description.display()
        )
    );
    let _ = std::fs::remove_dir_all(dir);
}

#[test]
fn report_puts_the_summary_in_the_readme_and_the_tables_in_the_results_page() {
    let dir = scratch_dir("report");
    let scenarios = dir.join("scenarios");
    std::fs::create_dir_all(&scenarios).unwrap();
    std::fs::create_dir_all(dir.join("docs")).unwrap();
    std::fs::copy(
        scenario_path("hover-step"),
        scenarios.join("hover-step.toml"),
    )
    .unwrap();
    let begin = "<!-- results:begin (generated by `rig report`; do not edit by hand) -->";
    let end = "<!-- results:end -->";
    let readme = dir.join("README.md");
    let details = dir.join("docs/results.md");
    std::fs::write(&readme, format!("# guide\n{begin}\nold\n{end}\nafter\n")).unwrap();
    std::fs::write(
        &details,
        format!("# results\n{begin}\nold\n{end}\nreading\n"),
    )
    .unwrap();
    let report = |readme: &std::path::Path| {
        rig(&[
            "report",
            "--scenarios",
            scenarios.to_str().unwrap(),
            "--out",
            dir.join("results").to_str().unwrap(),
            "--readme",
            readme.to_str().unwrap(),
            "--details",
            details.to_str().unwrap(),
        ])
    };
    let output = report(&readme);
    assert!(
        output.status.success(),
        "{}",
        String::from_utf8_lossy(&output.stderr)
    );

    // The README gets one summary row and a link to the page, the page the
    // per-controller table and the figure; the text around both is kept.
    let summary = std::fs::read_to_string(&readme).unwrap();
    assert!(
        summary.starts_with(&format!("# guide\n{begin}\n")),
        "{summary}"
    );
    assert!(summary.ends_with(&format!("{end}\nafter\n")), "{summary}");
    assert!(summary.contains("| `hover-step` | roll |"), "{summary}");
    assert!(summary.contains("(docs/results.md)"), "{summary}");
    assert!(!summary.contains("| adrc |"), "{summary}");
    let page = std::fs::read_to_string(&details).unwrap();
    assert!(page.starts_with(&format!("# results\n{begin}\n")), "{page}");
    assert!(page.ends_with(&format!("{end}\nreading\n")), "{page}");
    for controller in ["adrc", "ladrc", "pid", "pid-weak"] {
        assert!(page.contains(&format!("| {controller} |")), "{page}");
    }
    assert!(
        page.contains("![hover-step](../results/hover-step/comparison.png)"),
        "{page}"
    );
    assert!(dir.join("results/hover-step/comparison.png").exists());

    // A page without markers is refused before anything runs (exit 2,
    // naming the file and the missing line), and the other page is kept.
    let bare = dir.join("BARE.md");
    std::fs::write(&bare, "no markers\n").unwrap();
    let kept = format!("{begin}\nkept\n{end}\n");
    std::fs::write(&details, &kept).unwrap();
    let output = report(&bare);
    assert_clean_failure(&output, 2, "BARE.md: has no line `<!-- results:begin");
    assert_eq!(std::fs::read_to_string(&details).unwrap(), kept);
    let _ = std::fs::remove_dir_all(dir);
}

#[test]
fn issue_15_motor_tools_refuse_high_throttle_without_a_confirmation_before_the_bus() {
    // No CAN interface on this host: a refusal that came from the bus would
    // be exit 4, not 2.
    let refused = |args: &[&str], needle: &str| {
        let output = rig(args);
        let stderr = String::from_utf8_lossy(&output.stderr);
        assert_eq!(output.status.code(), Some(2), "{stderr}");
        assert!(stderr.contains(needle), "{stderr}");
    };
    refused(
        &[
            "esc-test",
            "can0",
            "--esc-index",
            "0",
            "--throttle-pct",
            "40",
        ],
        "a throttle of 40.0 % is above 15 %: confirm the propellers are off with --props-off",
    );
    refused(
        &[
            "esc-test",
            "can0",
            "--esc-index",
            "0",
            "--throttle-pct",
            "0",
        ],
        "a throttle of 0.0 % is outside (0, 100] %",
    );
    refused(
        &["esc-test", "can0", "--esc-index", "0", "--duration-s", "60"],
        "--duration-s 60 is outside 0.5..=30 s",
    );
    refused(
        &["esc-calibrate", "can0"],
        "a throttle of 100.0 % is above 15 %: confirm the frame is clamped down (or the propellers are off) and nobody is within reach with --secured",
    );
    refused(
        &["esc-calibrate", "can0", "--secured", "--settle-s", "0"],
        "--settle-s 0 is outside 0.1..=30 s",
    );
}

#[test]
fn issue_15_a_missing_or_unreadable_calibration_is_refused_before_the_run() {
    let scenario = scenario_path("hover-pulse");
    let dir = rig_tests::scratch_dir("cli-calibration");
    let run = |file: &std::path::Path| {
        rig(&[
            "run",
            scenario.to_str().unwrap(),
            "--can",
            "vcan0",
            "--rig-id",
            "calibration_refused",
            "--esc-calibration",
            file.to_str().unwrap(),
        ])
    };
    let output = run(&dir.join("none.toml"));
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert_eq!(output.status.code(), Some(2), "{stderr}");
    assert!(stderr.contains("cannot read the calibration"), "{stderr}");
    let partial = dir.join("partial.toml");
    std::fs::write(
        &partial,
        "interface = \"can0\"\n[[esc]]\nesc_index = 0\nnode_id = 20\nunique_id = \"\"\ncurve = { a_rad2_s2 = 350000.0, b_rad2_s2 = 650000.0, max_throttle = 1.0 }\npoints = []\n",
    )
    .unwrap();
    let output = run(&partial);
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert_eq!(output.status.code(), Some(2), "{stderr}");
    assert!(
        stderr.contains("has no curve for ESC index 1 (motor 2); it covers 0"),
        "{stderr}"
    );
    let _ = std::fs::remove_dir_all(dir);
}

#[test]
fn issue_15_rpm_command_refuses_a_calibration() {
    let scenario = scenario_path("hover-pulse");
    let output = rig(&[
        "run",
        scenario.to_str().unwrap(),
        "--can",
        "vcan0",
        "--esc-command",
        "rpm",
        "--esc-calibration",
        "cal.toml",
    ]);
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert_eq!(output.status.code(), Some(2), "{stderr}");
    assert!(
        stderr.contains("--esc-calibration does not apply with --esc-command rpm"),
        "{stderr}"
    );
}
