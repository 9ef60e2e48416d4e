//! Rerun recordings read back with the `rerun rrd` tools of the pip package
//! `rerun-sdk==0.36.3` (installed by scripts/install-test-deps.sh into
//! `$QUADRIG_VENV`): the entity paths are there and every tick is recorded
//! (`rig sim`, `rig run` in lockstep, `rig compare`); in realtime every tick
//! is recorded or counted as dropped. A missing `rerun` binary fails the
//! test.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::{Duration, Instant};

use rig::rerun::{SERIES_ENTITY, series, series_component, series_names_component};
use rig_tests::launcher::{
    assert_nothing_left, error_line, finish, long_scenario, serial, signal, spawn_run, wait_rows,
};
use rig_tests::{
    remove_rig_files, rerun_cli, rig, rig_run, scenario_path, scratch_dir, unique_rig_id,
    venv_python,
};

/// What `rerun rrd ARGS… RRD` prints, which must succeed.
fn rrd_command(args: &[&str], rrd: &Path) -> String {
    let output = Command::new(rerun_cli())
        .arg("rrd")
        .args(args)
        .arg(rrd)
        .output()
        .expect("run rerun rrd");
    assert!(
        output.status.success(),
        "rerun rrd {args:?}: {}",
        String::from_utf8_lossy(&output.stderr)
    );
    String::from_utf8_lossy(&output.stdout).into_owned()
}

/// Rows per (entity path, component) of the recording, from `rerun rrd
/// print`: `rows["/series"]["quadrig:attitude_roll"]`.
/// Static chunks (legend names, colours, geometry) count under their own
/// components, so per-tick components count ticks only.
type Rows = BTreeMap<String, BTreeMap<String, u64>>;

fn rows_per_entity(rrd: &Path) -> Rows {
    let mut rows = Rows::new();
    for line in rrd_command(&["print"], rrd).lines() {
        // "Chunk(chunk_…) with 1000 rows (99.8 KiB) - /series - data columns: [quadrig:attitude_pitch …]"
        let Some(rest) = line.strip_prefix("Chunk(") else {
            continue;
        };
        let count: u64 = rest
            .split(" with ")
            .nth(1)
            .and_then(|tail| tail.split_whitespace().next())
            .and_then(|count| count.parse().ok())
            .unwrap_or_else(|| panic!("unexpected line {line:?}"));
        let mut fields = rest.split(" - ");
        let entity = fields
            .nth(1)
            .unwrap_or_else(|| panic!("unexpected line {line:?}"));
        let columns = fields
            .next()
            .and_then(|columns| columns.strip_prefix("data columns: ["))
            .and_then(|columns| columns.strip_suffix(']'))
            .unwrap_or_else(|| panic!("unexpected line {line:?}"));
        for column in columns.split_whitespace() {
            *rows
                .entry(entity.to_string())
                .or_default()
                .entry(column.to_string())
                .or_default() += count;
        }
    }
    rows
}

fn rows_of(rows: &Rows, entity: &str, component: &str) -> u64 {
    rows.get(entity)
        .and_then(|components| components.get(component))
        .copied()
        .unwrap_or(0)
}

/// Every per-tick component under `prefix` has exactly `ticks` rows (with
/// `timing`, a multi-process run, the process timing series too), each
/// series has its static line names; the static scene and the trajectory
/// lines are there.
fn assert_complete(rows: &Rows, prefix: &str, ticks: u64, timing: bool) {
    let path = |entity: &str| format!("{prefix}/{entity}");
    let series_path = path(SERIES_ENTITY);
    if !timing {
        assert_eq!(rows_of(rows, &series_path, &series_component("timing")), 0);
    }
    for (name, _) in series(timing) {
        assert_eq!(
            rows_of(rows, &series_path, &series_component(name)),
            ticks,
            "{series_path} {name}: {rows:?}"
        );
        assert_eq!(
            rows_of(rows, &series_path, &series_names_component(name)),
            1,
            "{series_path} {name} names: {rows:?}"
        );
    }
    for (entity, component) in [
        ("world/vehicle", "Transform3D:translation"),
        ("world/vehicle", "Transform3D:quaternion"),
        ("world/vehicle", "Arrows3D:vectors"),
    ] {
        assert_eq!(
            rows_of(rows, &path(entity), component),
            ticks,
            "{}: {rows:?}",
            path(entity)
        );
    }
    for (entity, component) in [
        ("world/vehicle/body", "Boxes3D:half_sizes"),
        ("world/vehicle/arms", "LineStrips3D:strips"),
        ("world/vehicle/rotors/ccw", "LineStrips3D:strips"),
        ("world/vehicle/rotors/cw", "LineStrips3D:strips"),
        ("world/deck/plate", "Boxes3D:half_sizes"),
        ("world/trajectory/actual", "LineStrips3D:strips"),
        ("world/trajectory/reference", "LineStrips3D:strips"),
    ] {
        assert!(
            rows_of(rows, &path(entity), component) >= 1,
            "{} has no {component}: {rows:?}",
            path(entity)
        );
    }
}

/// What `rerun rrd print` says of the recording: one line per chunk.
fn rrd_print(rrd: &Path) -> String {
    rrd_command(&["print"], rrd)
}

/// The static line names of `/series` come before its first per-tick chunk
/// in the recording: a viewer that got only the start of a stream (one
/// stopped before it wrote its last messages) still names its lines.
fn assert_static_first(rrd: &Path) {
    let text = rrd_print(rrd);
    let series = format!(" - /{SERIES_ENTITY} - data columns: [");
    let chunks: Vec<&str> = text
        .lines()
        .filter(|line| line.starts_with("Chunk(") && line.contains(&series))
        .collect();
    let names = chunks.iter().position(|line| line.contains("_names"));
    let ticks = chunks.iter().position(|line| !line.contains("_names"));
    assert!(
        matches!((names, ticks), (Some(names), Some(ticks)) if names < ticks),
        "{}: the line names are not ahead of the ticks: {chunks:#?}",
        rrd.display()
    );
}

/// What a viewer received from `stream_sim`: every tick of the 2 s run,
/// the blueprint, and the static scene ahead of the ticks.
fn assert_streamed(rrd: &Path) {
    assert_complete(&rows_per_entity(rrd), "", 2000, false);
    assert_blueprint(rrd);
    assert_static_first(rrd);
}

/// The recording carries a blueprint (the default layout), activated.
fn assert_blueprint(rrd: &Path) {
    let text = rrd_print(rrd);
    assert!(
        text.contains("make_active: true, make_default: true"),
        "no activated blueprint in {}",
        rrd.display()
    );
    assert!(text.contains("/viewport"), "no viewport in the blueprint");
}

fn succeeded(output: &std::process::Output) {
    assert!(
        output.status.success(),
        "{}\n{}",
        String::from_utf8_lossy(&output.stdout),
        String::from_utf8_lossy(&output.stderr)
    );
}

/// `rig sim SCENARIO --duration-s S --rerun save DIR/NAME.rrd`, which must
/// succeed; returns the recording's path.
fn record_sim(scenario: &str, duration_s: &str, dir: &Path) -> PathBuf {
    let rrd = dir.join(format!("{scenario}.rrd"));
    let output = rig(&[
        "sim",
        scenario_path(scenario).to_str().unwrap(),
        "--duration-s",
        duration_s,
        "--out",
        dir.to_str().unwrap(),
        "--rerun",
        "save",
        rrd.to_str().unwrap(),
    ]);
    succeeded(&output);
    rrd
}

/// The `telemetry.csv` columns of each line of each scalar series, in
/// the series' order, written out here rather than taken from the
/// recorder, so a series that plots the wrong value fails.
const SERIES_COLUMNS: &[(&str, &[&str])] = &[
    ("attitude_roll", &["roll", "roll_ref"]),
    ("attitude_pitch", &["pitch", "pitch_ref"]),
    ("attitude_yaw", &["yaw", "yaw_ref"]),
    ("eso_z1", &["eso_z1_roll", "eso_z1_pitch", "eso_z1_yaw"]),
    ("eso_z2", &["eso_z2_roll", "eso_z2_pitch", "eso_z2_yaw"]),
    ("eso_z3", &["eso_z3_roll", "eso_z3_pitch", "eso_z3_yaw"]),
    (
        "motors",
        &[
            "w1_cmd", "w2_cmd", "w3_cmd", "w4_cmd", "w1", "w2", "w3", "w4",
        ],
    ),
    ("wind", &["wind_x", "wind_y", "wind_z"]),
    ("force", &["force_x", "force_y", "force_z"]),
    ("torque", &["torque_x", "torque_y", "torque_z"]),
];

/// `telemetry.csv` as (header, rows of numbers).
fn read_telemetry(csv: &Path) -> (Vec<String>, Vec<Vec<f64>>) {
    let text = std::fs::read_to_string(csv).unwrap();
    let mut lines = text.lines();
    let header = lines.next().unwrap().split(',').map(String::from).collect();
    let rows = lines
        .map(|line| line.split(',').map(|cell| cell.parse().unwrap()).collect())
        .collect();
    (header, rows)
}

/// ZYX Euler angles (roll, pitch, yaw) of the unit quaternion `[x, y, z, w]`.
fn euler_rpy_of_xyzw([x, y, z, w]: [f64; 4]) -> [f64; 3] {
    [
        (2.0 * (w * x + y * z)).atan2(1.0 - 2.0 * (x * x + y * y)),
        (2.0 * (w * y - z * x)).clamp(-1.0, 1.0).asin(),
        (2.0 * (w * z + x * y)).atan2(1.0 - 2.0 * (y * y + z * z)),
    ]
}

/// Every value of the recording, read back by Rerun's own reader
/// (`rerun/rrd_values.py`, rerun-sdk's `RrdReader`), equals `csv` rounded
/// to f32 (the recording's type), tick by tick, for every scalar series
/// and the vehicle's position; its attitude quaternion gives the CSV's
/// Euler angles to f32 precision. Each tick of the CSV is there once.
fn assert_values_match_telemetry(rrd: &Path, csv: &Path) {
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/rerun/rrd_values.py");
    let output = Command::new(venv_python())
        .arg(&script)
        .arg(rrd)
        .output()
        .expect("run rrd_values.py");
    assert!(
        output.status.success(),
        "rrd_values.py {}: {}",
        rrd.display(),
        String::from_utf8_lossy(&output.stderr)
    );
    let values: serde_json::Value = serde_json::from_slice(&output.stdout).unwrap();
    let (header, rows) = read_telemetry(csv);
    let column = |name: &str| {
        header
            .iter()
            .position(|column| column == name)
            .unwrap_or_else(|| panic!("no column {name} in {}", csv.display()))
    };
    // As f32, the recording's type: serde_json's float parsing may miss the
    // f64 the reader printed by an ulp, which the f32 rounding absorbs.
    let recorded = |table: &serde_json::Value, tick: usize, what: &str| -> Vec<f32> {
        table[tick.to_string()]
            .as_array()
            .unwrap_or_else(|| panic!("{what}: tick {tick} not in the recording"))
            .iter()
            .map(|value| value.as_f64().unwrap() as f32)
            .collect()
    };
    let tick_column = column("tick");
    let names: Vec<&str> = series(false).map(|(name, _)| *name).collect();
    let mapped: Vec<&str> = SERIES_COLUMNS.iter().map(|(name, _)| *name).collect();
    assert_eq!(names, mapped, "a series without its telemetry columns here");
    for (name, columns) in SERIES_COLUMNS {
        let component = series_component(name);
        let table = &values["series"][&component];
        assert_eq!(
            table.as_object().map(|ticks| ticks.len()),
            Some(rows.len()),
            "{component}: rows"
        );
        let indices: Vec<usize> = columns.iter().map(|name| column(name)).collect();
        for row in &rows {
            let tick = row[tick_column] as usize;
            let got = recorded(table, tick, &component);
            let want: Vec<f32> = indices.iter().map(|&index| row[index] as f32).collect();
            assert_eq!(got, want, "{component} at tick {tick} ({columns:?})");
        }
    }
    let translation = &values["vehicle"]["translation"];
    let quaternion = &values["vehicle"]["quaternion"];
    let position = [column("x"), column("y"), column("z")];
    let attitude = [column("roll"), column("pitch"), column("yaw")];
    for row in &rows {
        let tick = row[tick_column] as usize;
        let want: Vec<f32> = position.iter().map(|&index| row[index] as f32).collect();
        assert_eq!(
            recorded(translation, tick, "translation"),
            want,
            "vehicle at tick {tick}"
        );
        let xyzw: [f32; 4] = recorded(quaternion, tick, "quaternion").try_into().unwrap();
        for (axis, angle) in euler_rpy_of_xyzw(xyzw.map(f64::from)).iter().enumerate() {
            // f32 components: about 6e-8 each; the angles well within 1e-6
            // away from pitch ±90° (gimbal lock), which these runs never near.
            let error = (angle - row[attitude[axis]] + std::f64::consts::PI)
                .rem_euclid(std::f64::consts::TAU)
                - std::f64::consts::PI;
            assert!(
                error.abs() < 1e-6,
                "attitude axis {axis} at tick {tick}: {angle} vs {}",
                row[attitude[axis]]
            );
        }
    }
    assert_eq!(
        translation.as_object().map(|ticks| ticks.len()),
        Some(rows.len())
    );
}

#[test]
fn issue_5_rig_sim_recording_has_every_series_and_every_tick() {
    let dir = scratch_dir("rerun-sim");
    let rrd = record_sim("ship-deck", "2.5", &dir);
    let rows = rows_per_entity(&rrd);
    assert_complete(&rows, "", 2500, false);
    assert_values_match_telemetry(&rrd, &dir.join("telemetry.csv"));
    // The ship deck moves: one pose per tick.
    assert_eq!(
        rows_of(&rows, "/world/deck", "Transform3D:translation"),
        2500,
        "{rows:?}"
    );
    // A trajectory strip a second (ticks 999, 1999) and one at the end.
    assert_eq!(
        rows_of(&rows, "/world/trajectory/actual", "LineStrips3D:strips"),
        3
    );
    assert_blueprint(&rrd);
}

/// `rig run hover-pulse --mode MODE --duration-s S --rerun save RUN.rrd`,
/// which must succeed; returns its output, the recording and `timing.json`.
fn record_run(
    test: &str,
    mode: &str,
    duration_s: &str,
) -> (std::process::Output, PathBuf, serde_json::Value) {
    let dir = scratch_dir(&format!("rerun-run-{mode}"));
    let rig_id = unique_rig_id(test);
    let rrd = dir.join("run.rrd");
    let output = rig_run(
        &scenario_path("hover-pulse"),
        &dir.join("run"),
        &rig_id,
        &[
            "--mode",
            mode,
            "--duration-s",
            duration_s,
            "--rerun",
            "save",
            rrd.to_str().unwrap(),
            // The test is about what reaches the recording, not stall
            // detection (multiprocess.rs tests that): a 100 ms scheduling
            // gap of a loaded 2-core CI machine (this file's other tests run
            // a browser) must count as misses, not end the run.
            "--peer-timeout-ms",
            "5000",
        ],
    );
    remove_rig_files(&rig_id);
    succeeded(&output);
    let timing =
        serde_json::from_str(&std::fs::read_to_string(dir.join("run/timing.json")).unwrap())
            .unwrap();
    (output, rrd, timing)
}

/// The cells of column `header` of `/series`, one per row in file order,
/// from the table `rerun rrd print -vvv` prints for each chunk (a chunk
/// without that column, as the static chunk of line names, adds none).
fn series_cells(rrd: &Path, header: &str) -> Vec<String> {
    let entity = format!("/{SERIES_ENTITY}");
    let text = rrd_command(&["print", "-vvv", "--entity", &entity], rrd);
    let mut cells_of_column = Vec::new();
    let mut column = None;
    for line in text.lines() {
        let cells: Vec<&str> = line.split('┆').map(str::trim).collect();
        if line.starts_with("Chunk(") {
            column = None;
        } else if line.contains("│ RowId") {
            column = cells.iter().position(|cell| *cell == header);
        } else if let Some(column) = column.filter(|_| line.contains("│ row_")) {
            let cell = cells
                .get(column)
                .unwrap_or_else(|| panic!("unexpected row {line:?}"));
            cells_of_column.push(cell.to_string());
        }
    }
    cells_of_column
}

/// The values of the timing series (component `quadrig:timing`) per row.
fn timing_rows(rrd: &Path) -> Vec<Vec<f64>> {
    series_cells(rrd, &series_component("timing"))
        .iter()
        .map(|cell| {
            cell.strip_prefix('[')
                .and_then(|cell| cell.strip_suffix(']'))
                // (`rrd print` shortens long cells with "…": the recorder
                // keeps these short, whole ns in µs.)
                .unwrap_or_else(|| panic!("unexpected cell {cell:?}"))
                .split(", ")
                .map(|value| value.trim().parse().unwrap())
                .collect()
        })
        .collect()
}

#[test]
fn issue_5_rig_run_lockstep_records_every_tick_like_rig_sim() {
    let (_, rrd, timing) = record_run("rerun_lockstep", "lockstep", "3");
    let rows = rows_per_entity(&rrd);
    assert_complete(&rows, "", 3000, true);
    let dir = rrd.parent().unwrap();
    assert_values_match_telemetry(&rrd, &dir.join("run/telemetry.csv"));
    assert_blueprint(&rrd);
    assert_eq!(timing["rerun"]["ticks_sent"], 3000, "{timing}");
    assert_eq!(timing["rerun"]["dropped_ticks"], 0, "{timing}");
    // The per-tick timing is measured, not a placeholder: 8 values a tick
    // (lateness then execution of plant, disturbance, controller, ESC
    // bridge, µs), and every process spends time computing.
    let timing_rows = timing_rows(&rrd);
    assert_eq!(timing_rows.len(), 3000);
    assert!(
        timing_rows
            .iter()
            .all(|row| row.len() == 8 && row.iter().all(|us| us.is_finite() && *us >= 0.0)),
        "{:?}",
        &timing_rows[..3]
    );
    for (process, name) in ["plant", "disturbance", "controller", "ESC bridge"]
        .iter()
        .enumerate()
    {
        let computing = timing_rows
            .iter()
            .filter(|row| row[4 + process] > 0.0)
            .count();
        assert!(
            computing > 2900,
            "{name}: execution > 0 in only {computing} of 3000 ticks"
        );
    }
}

#[test]
fn issue_5_rig_run_realtime_accounts_for_every_tick() {
    let _serial = serial();
    // Realtime: the recorder never waits, so ticks may be dropped; each one
    // is either in the recording or counted.
    let (output, rrd, timing) = record_run("rerun_realtime", "realtime", "2");
    let sent = timing["rerun"]["ticks_sent"].as_u64().unwrap();
    let dropped = timing["rerun"]["dropped_ticks"].as_u64().unwrap();
    let recorded = 2000 - timing["recorder_dropped_ticks"].as_u64().unwrap();
    assert_eq!(sent + dropped, recorded, "{timing}");
    // The recorder drops only when Rerun falls behind, which is for a
    // saturated machine: with this binary's other rigs and viewers held
    // off (`serial`), at least 90 % of the ticks the launcher recorded
    // (those in telemetry.csv; a tick a process skipped is a deadline miss,
    // multiprocess.rs bounds those) reach the recording.
    assert!(
        sent * 10 >= recorded * 9,
        "only {sent} of {recorded} recorded ticks sent: {timing}"
    );
    let rows = rows_per_entity(&rrd);
    assert_eq!(
        rows_of(&rows, "/world/vehicle", "Transform3D:translation"),
        sent
    );
    for name in ["attitude_roll", "timing"] {
        assert_eq!(
            rows_of(&rows, &format!("/{SERIES_ENTITY}"), &series_component(name)),
            sent,
            "{name}"
        );
    }
    let stdout = String::from_utf8_lossy(&output.stdout);
    assert!(
        stdout.contains(&format!(
            "recorded {sent} ticks to Rerun; {dropped} dropped"
        )),
        "{stdout}"
    );
}

/// The ticks of the rows of `/series` in the recording, in file order
/// (its `tick` timeline column).
fn series_ticks(rrd: &Path) -> Vec<u64> {
    series_cells(rrd, "tick")
        .iter()
        .map(|cell| {
            cell.replace(['#', ','], "")
                .parse()
                .unwrap_or_else(|_| panic!("unexpected tick {cell:?}"))
        })
        .collect()
}

#[test]
fn issue_16_sigint_and_sigterm_end_the_telemetry_and_the_recording_at_the_same_tick() {
    let _serial = serial();
    let rig_id = unique_rig_id("rerun_signals");
    let dir = scratch_dir("rerun-signals");
    let scenario = long_scenario(&dir);
    for mode in ["lockstep", "realtime"] {
        for (sig, name, code) in [
            (libc::SIGINT, "SIGINT", 130),
            (libc::SIGTERM, "SIGTERM", 143),
        ] {
            let case = format!("{mode} {name}");
            let out = dir.join(format!("{mode}-{name}"));
            let rrd = out.join("run.rrd");
            let mut extra = vec!["--mode", mode, "--rerun", "save", rrd.to_str().unwrap()];
            if mode == "realtime" {
                // As record_run: scheduling gaps of a loaded machine are
                // misses here, not stalls.
                extra.extend(["--peer-timeout-ms", "5000"]);
            }
            let child = spawn_run(&scenario, &out, &rig_id, &extra);
            // About two seconds of simulated time.
            wait_rows(&rig_id, &out, 2_000_000);
            signal(child.id() as i32, sig);
            let (output, _) = finish(child, Instant::now(), Duration::from_secs(30));
            let stderr = String::from_utf8_lossy(&output.stderr);
            assert_eq!(output.status.code(), Some(code), "{case}: {stderr}");
            let headline = error_line(&stderr);
            // "error: interrupted by SIGINT at tick N; processes stopped,
            // files finished; S ticks recorded to Rerun, D dropped"
            let numbers: Vec<u64> = headline
                .strip_prefix(&format!("error: interrupted by {name} at tick "))
                .unwrap_or_else(|| panic!("{case}: {stderr}"))
                .split(|c: char| !c.is_ascii_digit())
                .filter_map(|number| number.parse().ok())
                .collect();
            let [tick, sent, dropped] = numbers[..] else {
                panic!("{case}: {stderr}");
            };
            // The telemetry: whole rows, in order, through the tick named.
            let csv = std::fs::read_to_string(out.join("telemetry.csv")).unwrap();
            let csv_ticks: Vec<u64> = csv
                .lines()
                .skip(1)
                .map(|row| row.split(',').next().unwrap().parse().unwrap())
                .collect();
            let rrd_ticks = series_ticks(&rrd);
            assert_eq!(rrd_ticks.len() as u64, sent, "{case}");
            assert_eq!(sent + dropped, csv_ticks.len() as u64, "{case}");
            if mode == "lockstep" {
                // Every tick, in both files, through tick N - 1.
                assert!(csv_ticks.iter().copied().eq(0..tick), "{case}");
                assert_eq!(rrd_ticks, csv_ticks, "{case}");
            } else {
                // Realtime: the launcher skips a tick whose samples its
                // queues lost, and the recorder drops batches rather than
                // wait, both counted; what is there is in order and ends
                // where the telemetry ends when nothing was dropped.
                assert!(csv_ticks.windows(2).all(|pair| pair[0] < pair[1]), "{case}");
                assert!(csv_ticks.last().is_some_and(|last| *last < tick), "{case}");
                if dropped == 0 {
                    assert_eq!(rrd_ticks, csv_ticks, "{case}");
                } else {
                    assert!(rrd_ticks.iter().all(|t| csv_ticks.binary_search(t).is_ok()));
                }
            }
            assert_nothing_left(&rig_id);
            eprintln!(
                "{case}: exit {code} at tick {tick}; telemetry {} rows through tick {:?}, recording {} rows through tick {:?}",
                csv_ticks.len(),
                csv_ticks.last(),
                rrd_ticks.len(),
                rrd_ticks.last()
            );
        }
    }
    let _ = std::fs::remove_dir_all(dir);
}

#[test]
fn issue_5_rig_compare_records_every_controller_side_by_side() {
    let dir = scratch_dir("rerun-compare");
    let rrd = dir.join("compare.rrd");
    let scenario = dir.join("short.toml");
    let text = std::fs::read_to_string(scenario_path("hover-pulse")).unwrap();
    std::fs::write(&scenario, shorten(&text, 1.5)).unwrap();
    let output = rig(&[
        "compare",
        scenario.to_str().unwrap(),
        "--out",
        dir.join("out").to_str().unwrap(),
        "--rerun",
        "save",
        rrd.to_str().unwrap(),
    ]);
    succeeded(&output);
    let rows = rows_per_entity(&rrd);
    for controller in ["adrc", "ladrc", "pid", "pid-weak"] {
        assert_complete(&rows, &format!("/{controller}"), 1500, false);
        // Every plot overlays all four: each line names its controller.
        let entity = format!("/{controller}/{SERIES_ENTITY}");
        let output = Command::new(rerun_cli())
            .args(["rrd", "print", "-vvv", "--entity", &entity])
            .arg(&rrd)
            .output()
            .expect("run rerun rrd print -vvv");
        let text = String::from_utf8_lossy(&output.stdout);
        let names = format!("[{controller} roll, {controller} roll ref]");
        assert!(text.contains(&names), "{entity}: no line names {names}");
    }
    assert_blueprint(&rrd);
}

/// The scenario text with its duration replaced.
fn shorten(text: &str, duration_s: f64) -> String {
    let mut replaced = false;
    let lines: Vec<String> = text
        .lines()
        .map(|line| {
            if line.trim_start().starts_with("duration_s") && !replaced {
                replaced = true;
                format!("duration_s = {duration_s}")
            } else {
                line.to_string()
            }
        })
        .collect();
    assert!(replaced, "no duration_s in the scenario");
    lines.join("\n")
}

#[test]
fn issue_5_bad_rerun_sinks_are_refused_before_anything_runs() {
    let dir = scratch_dir("rerun-bad");
    let scenario = scenario_path("hover-pulse");
    for (args, expected) in [
        (vec!["--rerun", "save", "x.csv"], "must end in .rrd"),
        (
            vec!["--rerun", "view"],
            "expected spawn, connect [ADDR] or save FILE.rrd",
        ),
        (vec!["--rerun", "connect", "ftp://host"], "HOST:PORT"),
    ] {
        let mut argv = vec![
            "sim",
            scenario.to_str().unwrap(),
            "--out",
            dir.to_str().unwrap(),
        ];
        argv.extend(args.iter().copied());
        let output = rig(&argv);
        assert_eq!(output.status.code(), Some(2), "{args:?}");
        let stderr = String::from_utf8_lossy(&output.stderr);
        assert!(stderr.contains(expected), "{args:?}: {stderr}");
        assert!(
            !dir.join("telemetry.csv").exists(),
            "{args:?}: the run started"
        );
    }
}

/// Restores the default action of SIGINT in this process, so the viewers
/// it starts (directly or through `rig`) inherit it: a shell without job
/// control starts background commands with SIGINT ignored (`bash
/// scripts/test.sh &`), and an ignored SIGINT is inherited across exec,
/// so the viewers would never finish their files.
fn default_sigint() {
    static ONCE: std::sync::Once = std::sync::Once::new();
    ONCE.call_once(|| {
        // SAFETY: installs the default disposition; no handler runs.
        unsafe { libc::signal(libc::SIGINT, libc::SIG_DFL) };
    });
}

/// A TCP port nobody listens on right now.
fn free_port() -> u16 {
    let listener = std::net::TcpListener::bind("127.0.0.1:0").expect("bind");
    listener.local_addr().expect("address").port()
}

/// Processes with `arg` among their arguments.
fn pids_with_arg(arg: &str) -> Vec<u32> {
    let mut pids = Vec::new();
    for entry in std::fs::read_dir("/proc").expect("/proc").flatten() {
        let Ok(pid) = entry.file_name().to_string_lossy().parse::<u32>() else {
            continue;
        };
        let Ok(cmdline) = std::fs::read(entry.path().join("cmdline")) else {
            continue;
        };
        if cmdline
            .split(|byte| *byte == 0)
            .any(|word| word == arg.as_bytes())
        {
            pids.push(pid);
        }
    }
    pids
}

/// Interrupts (Ctrl-C: the viewer finishes its file) the Rerun viewer with
/// `arg` and waits, bounded, until every process with `arg` is gone.
///
/// Only the viewer itself is interrupted: the pip package's `rerun` is a
/// Python wrapper that, interrupted too, gives the viewer 0.25 s and then
/// SIGKILLs it, which can cut the end off the file it is finishing (a
/// first, slow run once lost its last messages that way). The wrapper
/// exits when the viewer does.
fn interrupt_and_wait(arg: &str) {
    for pid in pids_with_arg(arg) {
        let program = std::fs::read(format!("/proc/{pid}/cmdline")).unwrap_or_default();
        let program = program.split(|byte| *byte == 0).next().unwrap_or_default();
        if !program.ends_with(b"/rerun_cli/rerun") {
            continue;
        }
        let _ = Command::new("kill")
            .args(["-INT", &pid.to_string()])
            .status();
    }
    let deadline = Instant::now() + Duration::from_secs(20);
    while !pids_with_arg(arg).is_empty() {
        assert!(
            Instant::now() < deadline,
            "the Rerun viewer with {arg} did not exit"
        );
        std::thread::sleep(Duration::from_millis(100));
    }
}

/// Runs `rig sim hover-pulse --duration-s 2 --out DIR` with the `--rerun`
/// arguments `rerun` (and `path_prefix` first on PATH), output to files in
/// DIR (a viewer it spawns inherits them and outlives it, so pipes would
/// never close), at most 120 s.
fn stream_sim(rerun: &[&str], dir: &Path, path_prefix: Option<&Path>) -> std::process::ExitStatus {
    let scenario = scenario_path("hover-pulse");
    let mut args = vec![
        "sim",
        scenario.to_str().unwrap(),
        "--duration-s",
        "2",
        "--out",
        dir.to_str().unwrap(),
    ];
    args.extend_from_slice(rerun);
    default_sigint();
    let mut command = Command::new(rig_tests::rig_binary());
    command
        .args(&args)
        .stdout(std::fs::File::create(dir.join("rig.stdout")).unwrap())
        .stderr(std::fs::File::create(dir.join("rig.stderr")).unwrap());
    if let Some(prefix) = path_prefix {
        let path = std::env::var("PATH").unwrap_or_default();
        command.env("PATH", format!("{}:{path}", prefix.display()));
    }
    let mut child = command.spawn().expect("start rig");
    let deadline = Instant::now() + Duration::from_secs(120);
    loop {
        if let Some(status) = child.try_wait().expect("wait for rig") {
            return status;
        }
        if Instant::now() > deadline {
            let _ = child.kill();
            panic!("rig {args:?} did not finish in 120 s");
        }
        std::thread::sleep(Duration::from_millis(50));
    }
}

#[test]
fn issue_5_connect_and_save_at_once_both_get_every_tick() {
    let _serial = serial();
    let dir = scratch_dir("rerun-connect");
    let received = dir.join("received.rrd");
    let received_arg = received.to_str().unwrap().to_string();
    let port = free_port();
    // A headless viewer: a gRPC server that saves what it receives.
    default_sigint();
    let mut server = Command::new(rerun_cli())
        .args(["--bind", "127.0.0.1", "--port", &port.to_string(), "--save"])
        .arg(&received)
        .stdout(std::fs::File::create(dir.join("server.log")).unwrap())
        .stderr(std::fs::File::create(dir.join("server.err")).unwrap())
        .spawn()
        .expect("start rerun");
    let deadline = Instant::now() + Duration::from_secs(30);
    while std::net::TcpStream::connect(("127.0.0.1", port)).is_err() {
        if Instant::now() > deadline || server.try_wait().unwrap().is_some() {
            let _ = server.kill();
            panic!(
                "rerun did not listen on {port}: {}",
                std::fs::read_to_string(dir.join("server.err")).unwrap_or_default()
            );
        }
        std::thread::sleep(Duration::from_millis(100));
    }
    let local = dir.join("local.rrd");
    let address = format!("127.0.0.1:{port}");
    let status = stream_sim(
        &[
            "--rerun",
            "connect",
            &address,
            "--rerun",
            "save",
            local.to_str().unwrap(),
        ],
        &dir,
        None,
    );
    interrupt_and_wait(&received_arg);
    let _ = server.wait();
    assert!(
        status.success(),
        "{}",
        std::fs::read_to_string(dir.join("rig.stderr")).unwrap_or_default()
    );
    assert_complete(&rows_per_entity(&local), "", 2000, false);
    assert_static_first(&local);
    assert_streamed(&received);
}

/// `rig sim … --rerun spawn` with `rerun` on PATH a wrapper that makes the
/// viewer headless (it saves what it receives to `DIR/spawned.rrd` instead
/// of opening a window: CI has no display) and starts it `delay_s` late,
/// as a viewer's first start on a cold machine is; returns the recording
/// after the viewer has written it.
fn spawn_late_viewer(test: &str, delay_s: u32) -> PathBuf {
    // A spawned viewer listens on Rerun's default port, and a second spawn
    // would stream to the first one's viewer: one at a time, and apart from
    // this binary's other rigs (a viewer's start-up is heavy).
    let _serial = serial();
    let dir = scratch_dir(test);
    let bin = dir.join("bin");
    std::fs::create_dir_all(&bin).unwrap();
    let spawned = dir.join("spawned.rrd");
    let spawned_arg = spawned.to_str().unwrap().to_string();
    let wrapper = bin.join("rerun");
    // Rerun's spawn asks `rerun --version` first and waits for the answer:
    // that answers at once; the viewer itself comes up late.
    std::fs::write(
        &wrapper,
        format!(
            "#!/bin/sh\ncase \"$1\" in --version) exec '{rerun}' --version ;; esac\n\
             sleep {delay_s}\nexec '{rerun}' --save '{spawned_arg}' \"$@\"\n",
            rerun = rerun_cli().display(),
        ),
    )
    .unwrap();
    std::process::Command::new("chmod")
        .args(["+x", wrapper.to_str().unwrap()])
        .status()
        .unwrap();
    let status = stream_sim(&["--rerun", "spawn"], &dir, Some(&bin));
    let spawned_viewers = pids_with_arg(&spawned_arg);
    // A wrapper still sleeping (a launcher that gave up early) goes too, or
    // its viewer would come up after the test and hold the port.
    interrupt_and_wait(wrapper.to_str().unwrap());
    interrupt_and_wait(&spawned_arg);
    assert!(
        status.success(),
        "{}",
        std::fs::read_to_string(dir.join("rig.stderr")).unwrap_or_default()
    );
    assert!(
        !spawned_viewers.is_empty(),
        "rig --rerun spawn started no viewer"
    );
    spawned
}

#[test]
fn issue_5_spawn_starts_a_viewer_and_streams_every_tick_to_it() {
    assert_streamed(&spawn_late_viewer("rerun-spawn", 0));
}

#[test]
fn issue_13_a_viewer_that_starts_late_still_gets_the_static_scene_and_every_tick() {
    // 7 s late: longer than the run itself (2 s of ticks take well under a
    // second), so without a wait every message, the store info, the
    // blueprint and the static scene first, would be sent before the viewer
    // listens; and longer than the 5 s within which Rerun's gRPC sink must
    // have connected when it is flushed (before the launcher waited for the
    // viewer, this run failed with "gRPC has been unable to connect for 5s"
    // and the viewer got nothing).
    assert_streamed(&spawn_late_viewer("rerun-spawn-late", 7));
}

/// An RGB screenshot.
struct Screenshot {
    width: usize,
    height: usize,
    rgb: Vec<[u8; 3]>,
}

impl Screenshot {
    fn load(path: &Path) -> Self {
        let decoder = png::Decoder::new(std::fs::File::open(path).expect("open screenshot"));
        let mut reader = decoder.read_info().expect("PNG header");
        let mut buffer = vec![0; reader.output_buffer_size()];
        let info = reader.next_frame(&mut buffer).expect("PNG data");
        let channels = match info.color_type {
            png::ColorType::Rgba => 4,
            png::ColorType::Rgb => 3,
            other => panic!("unexpected PNG colour type {other:?}"),
        };
        assert_eq!(info.bit_depth, png::BitDepth::Eight);
        let rgb = buffer[..info.buffer_size()]
            .chunks_exact(channels)
            .map(|pixel| [pixel[0], pixel[1], pixel[2]])
            .collect();
        Self {
            width: info.width as usize,
            height: info.height as usize,
            rgb,
        }
    }

    fn pixel(&self, x: usize, y: usize) -> [u8; 3] {
        self.rgb[y * self.width + x]
    }

    /// Pixels of the region (fractions of width and height) that `test` accepts.
    fn fraction(&self, x: (f64, f64), y: (f64, f64), test: impl Fn([u8; 3]) -> bool) -> f64 {
        let xs = (x.0 * self.width as f64) as usize..(x.1 * self.width as f64) as usize;
        let ys = (y.0 * self.height as f64) as usize..(y.1 * self.height as f64) as usize;
        let total = xs.len() * ys.len();
        let hits = ys
            .flat_map(|row| xs.clone().map(move |column| (column, row)))
            .filter(|(column, row)| test(self.pixel(*column, *row)))
            .count();
        hits as f64 / total.max(1) as f64
    }
}

/// Rerun 0.36.3's light theme: the title bar of a view.
fn is_view_title_bar(pixel: [u8; 3]) -> bool {
    pixel
        .iter()
        .zip([238u8, 238, 237])
        .all(|(got, want)| got.abs_diff(want) <= 3)
}

/// A coloured (plotted or drawn) pixel, not the theme's greys and white.
fn is_saturated(pixel: [u8; 3]) -> bool {
    let max = pixel.iter().max().copied().unwrap_or(0);
    let min = pixel.iter().min().copied().unwrap_or(0);
    max - min > 60
}

#[test]
fn issue_5_web_viewer_opens_a_recording_in_the_blueprint_layout() {
    let _serial = serial();
    // A ship-deck recording in the Rerun web viewer in headless Chromium
    // (scripts/viewer-screenshot.py, 1600×1000 window). The blueprint puts
    // the 3D view on the left half of the viewport and four stacked plot
    // views (attitude, ESO, motors, disturbance) on the right; see
    // [`layout_problem`] for what a shot must show.
    //
    // How long the wasm viewer takes to compile and render depends on the
    // machine's load (SwiftShader renders on the CPU the tests share), so
    // the script takes a shot every 5 s and the test checks each as it
    // comes: the first that shows the layout passes. The bound: 240 s, four
    // times the 60 s a single fixed wait needed on an idle CI machine. A
    // page still loading, blank, or in the viewer's own automatic layout
    // for all of it fails, with the last shot's problem.
    let dir = scratch_dir("rerun-screenshot");
    let rrd = record_sim("ship-deck", "6", &dir);
    let shot = dir.join("viewer.png");
    let stop = dir.join("stop");
    let python = rerun_cli().with_file_name("python");
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("../scripts/viewer-screenshot.py");
    let mut child = Command::new(&python)
        .arg(&script)
        .arg(&rrd)
        .arg(&shot)
        .args(["--wait-s", "15", "--every-s", "5", "--max-s", "240"])
        .args(["--size", "1600x1000", "--stop-file"])
        .arg(&stop)
        .stdout(std::fs::File::create(dir.join("screenshot.log")).unwrap())
        .stderr(std::fs::File::create(dir.join("screenshot.err")).unwrap())
        .spawn()
        .expect("run scripts/viewer-screenshot.py");
    // The script's own bound plus a shot's 60 s and its clean-up.
    let deadline = Instant::now() + Duration::from_secs(240 + 60 + 60);
    let mut checked = 0;
    let mut last_problem = String::from("no screenshot was taken");
    let passed = loop {
        let next = dir.join(format!("viewer-{:03}.png", checked + 1));
        if next.exists() {
            checked += 1;
            match layout_problem(&Screenshot::load(&next)) {
                None => {
                    std::fs::write(&stop, b"").unwrap();
                    break Some(next);
                }
                Some(problem) => {
                    last_problem = format!("{problem}; screenshot: {}", next.display())
                }
            }
            continue;
        }
        if let Some(status) = child.try_wait().expect("wait for the script") {
            assert!(
                status.success(),
                "viewer-screenshot.py failed: {}",
                std::fs::read_to_string(dir.join("screenshot.err")).unwrap_or_default()
            );
            // Shots written just before it ended.
            if !dir.join(format!("viewer-{:03}.png", checked + 1)).exists() {
                break None;
            }
            continue;
        }
        if Instant::now() > deadline {
            let _ = child.kill();
            panic!("viewer-screenshot.py did not finish within its bound");
        }
        std::thread::sleep(Duration::from_millis(200));
    };
    // Bounded: the script stops before its next shot, 5 s away at most.
    let stopping = Instant::now();
    while child.try_wait().expect("wait for the script").is_none() {
        if stopping.elapsed() > Duration::from_secs(120) {
            let _ = child.kill();
            panic!("viewer-screenshot.py did not stop");
        }
        std::thread::sleep(Duration::from_millis(100));
    }
    // The viewer it served the file with is gone, with its children (the
    // venv's `rerun` is a wrapper around the real binary: a leftover viewer
    // once kept burning CPU after the test).
    let leftovers = pids_with_arg(rrd.to_str().unwrap());
    assert!(
        leftovers.is_empty(),
        "viewer processes left running: {leftovers:?}"
    );
    let passed = passed
        .unwrap_or_else(|| panic!("{checked} screenshots, none in the layout: {last_problem}"));
    eprintln!(
        "screenshot {checked} shows the layout: {}",
        passed.display()
    );
}

/// What is wrong with a screenshot of the ship-deck recording, if anything:
/// - the 3D view: the left region is mostly the 3D background (a green
///   tinted gradient) or the deck plate, and something is drawn on it;
/// - four view title bars, one above the other, in the right region;
/// - each of the four plots has drawn lines.
fn layout_problem(image: &Screenshot) -> Option<String> {
    let scene = image.fraction((0.14, 0.45), (0.10, 0.65), |[r, g, b]| {
        let green_background = g > r.saturating_add(8) && g > b.saturating_add(8);
        let deck = (100..=140).contains(&r) && g > r && g.abs_diff(b) < 20;
        green_background || deck
    });
    if scene <= 0.5 {
        return Some(format!(
            "the left of the viewport is not the 3D view ({:.0} % 3D background)",
            100.0 * scene
        ));
    }

    // …and draws the scene, not just its background: the deck plate, the
    // trajectory, the rotors, the wind arrow.
    let drawn = image.fraction((0.14, 0.45), (0.10, 0.65), |pixel| {
        let [r, g, b] = pixel;
        is_saturated(pixel) || ((100..=140).contains(&r) && g > r && g.abs_diff(b) < 20)
    });
    if drawn <= 0.01 {
        return Some(format!(
            "the 3D view shows no scene ({:.2} % drawn)",
            100.0 * drawn
        ));
    }

    // Title bars in the plot region: rows that are mostly title-bar grey
    // (titles and tab names cover the rest), in runs of ≥ 8 rows.
    let mut bars = Vec::new();
    let mut run_start = None;
    for row in 0..image.height {
        let y = row as f64 / image.height as f64;
        let bar_row = image.fraction(
            (0.48, 0.80),
            (y, y + 1.0 / image.height as f64),
            is_view_title_bar,
        ) > 0.5;
        match (bar_row, run_start) {
            (true, None) => run_start = Some(row),
            (false, Some(start)) => {
                if row - start >= 8 {
                    bars.push(start);
                }
                run_start = None;
            }
            _ => {}
        }
    }
    // The top one is the viewport's first row of titles; the time panel
    // below the views has none at this column.
    let plot_bars: Vec<usize> = bars
        .iter()
        .copied()
        .filter(|row| *row < image.height * 3 / 4)
        .collect();
    if plot_bars.len() != 4 {
        return Some(format!(
            "expected 4 stacked plot views, title bars at rows {bars:?}"
        ));
    }
    for (index, top) in plot_bars.iter().enumerate() {
        let bottom = plot_bars
            .get(index + 1)
            .copied()
            .unwrap_or(image.height * 3 / 4);
        let lines = image.fraction(
            (0.48, 0.80),
            (
                (*top + 20) as f64 / image.height as f64,
                bottom as f64 / image.height as f64,
            ),
            is_saturated,
        );
        if lines <= 0.002 {
            return Some(format!(
                "plot view {} (rows {top}..{bottom}) has no lines ({:.2} % coloured)",
                index + 1,
                100.0 * lines
            ));
        }
    }
    None
}
