//! The four-process rig (`rig run`) against its contract: lockstep output
//! byte-identical to the in-process loop, realtime identical up to its first
//! deadline miss, every failure bounded and diagnosed to the right process,
//! rigs with different ids independent, nothing left running.
//!
//! Each test uses its own rig id (own iceoryx2 prefix) and removes its files.
//! The fault matrix (every process killed or stopped, in either mode; the
//! launcher killed) is tests/tests/faults.rs.

use std::path::Path;
use std::process::{Child, Command, Output, Stdio};
use std::time::{Duration, Instant};

use rig_tests::launcher::{
    assert_no_loop_allocations, assert_nothing_left, assert_success, finish, hold_each_process,
    long_scenario, serial, signal, spawn_run, timing, wait_rows, wait_running,
};
use rig_tests::{
    pids_of, rig_binary, rig_run, scenario_path, scratch_dir, sim_telemetry, unique_rig_id,
};

fn run(scenario: &Path, out: &Path, rig_id: &str, extra: &[&str]) -> Output {
    rig_run(scenario, out, rig_id, extra)
}

/// Asserts `rig run` was refused (exit 4) because `rig_id` is in use, the
/// error going on with `detail`.
fn assert_in_use(output: &Output, rig_id: &str, detail: &str) {
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert_eq!(output.status.code(), Some(4), "{stderr}");
    assert!(
        stderr.contains(&format!("rig id `{rig_id}` is in use{detail}")),
        "{stderr}"
    );
}

#[test]
fn issue_3_lockstep_is_byte_identical_to_in_process_on_three_scenarios() {
    let _serial = serial();
    // hover-waves: random disturbances and sensor noise; ship-deck: deck
    // relay, contact and landing; hover-pulse: the paper's case.
    let rig_id = unique_rig_id("lockstep");
    let dir = scratch_dir("lockstep");
    for name in ["hover-pulse", "hover-waves", "ship-deck"] {
        let scenario = scenario_path(name);
        let expected = sim_telemetry(&scenario, &dir.join(format!("{name}-sim")), &[]);
        let out = dir.join(format!("{name}-run"));
        let output = run(&scenario, &out, &rig_id, &["--mode", "lockstep"]);
        assert_success(&output);
        let telemetry = std::fs::read(out.join("telemetry.csv")).unwrap();
        assert!(
            telemetry == expected,
            "{name}: lockstep telemetry differs from rig sim"
        );
        let metrics_sim =
            std::fs::read_to_string(dir.join(format!("{name}-sim/metrics.json"))).unwrap();
        let metrics_run = std::fs::read_to_string(out.join("metrics.json")).unwrap();
        assert_eq!(metrics_sim, metrics_run, "{name}: metrics differ");
        // Every process ran every tick and its tick loop allocated nothing
        // in steady state (after tick 100), iceoryx2's publishing included
        // (vendor/README.md; rig-ipc/tests/transport_alloc.rs).
        let timing = timing(&out);
        let ticks = timing["ticks"].as_u64().unwrap();
        for process in timing["processes"].as_array().unwrap() {
            assert_eq!(process["ticks"].as_u64(), Some(ticks), "{process}");
            assert_eq!(process["loop_allocations"].as_u64(), Some(0), "{process}");
        }
    }
    assert_nothing_left(&rig_id);
    let _ = std::fs::remove_dir_all(dir);
}

#[test]
fn two_lockstep_runs_are_identical() {
    let _serial = serial();
    let rig_id = unique_rig_id("twice");
    let dir = scratch_dir("twice");
    let scenario = scenario_path("hover-waves");
    assert_success(&run(&scenario, &dir.join("a"), &rig_id, &[]));
    assert_success(&run(&scenario, &dir.join("b"), &rig_id, &[]));
    let a = std::fs::read(dir.join("a/telemetry.csv")).unwrap();
    let b = std::fs::read(dir.join("b/telemetry.csv")).unwrap();
    assert!(a == b, "two lockstep runs differ");
    assert_nothing_left(&rig_id);
    let _ = std::fs::remove_dir_all(dir);
}

#[test]
fn realtime_matches_lockstep_until_its_first_deadline_miss() {
    let timing = realtime_against_lockstep("realtime", None, 1000);
    assert_eq!(timing["period_us"].as_u64(), Some(1000), "{timing}");
}

#[test]
fn a_slowed_realtime_run_keeps_its_period_and_matches_lockstep() {
    // `--period-us` slows the wall clock only: the same 1 ms ticks, the
    // same telemetry, released every 4 ms (2 s of it: 8 s of wall time).
    let timing = realtime_against_lockstep("realtime_slowed", Some("2"), 4000);
    assert_eq!(timing["period_us"].as_u64(), Some(4000), "{timing}");
    let ticks = timing["ticks"].as_u64().unwrap();
    let wall_s = timing["wall_s"].as_f64().unwrap();
    // The last release is (ticks − 1) periods after the first: a bound the
    // pacing cannot beat, however fast the machine.
    assert!(
        wall_s >= (ticks - 1) as f64 * 4e-3,
        "{ticks} ticks in {wall_s} s at 4 ms per tick"
    );
}

/// Runs hover-step (for `duration_s`, default its own) in realtime at
/// `period_us` per tick, compares its telemetry with the in-process run up
/// to the first deadline miss (all of it without one), bounds its misses
/// by the machine's floor and returns `timing.json`.
///
/// What holds on a loaded 2-core machine, and so is all that is asserted:
/// a realtime run may miss any tick, the first included (the VM stalls for
/// milliseconds, and the empty paced loop misses too), so the rows before
/// the first miss are compared, however few; every tick has its row or is
/// counted as dropped; the misses are counted consistently and bounded by
/// [`assert_misses_near_the_floor`]; no loop allocates. The run itself must
/// not fail: a scheduling gap is a miss here, not a stall (the 5 s peer
/// timeout is about 300 times the longest stall the empty paced loop saw on
/// this VM, 17 ms; stall detection has its own test below).
fn realtime_against_lockstep(
    test: &str,
    duration_s: Option<&str>,
    period_us: u64,
) -> serde_json::Value {
    let _serial = serial();
    let rig_id = unique_rig_id(test);
    let dir = scratch_dir(test);
    let scenario = scenario_path("hover-step");
    let duration: Vec<&str> = duration_s.map_or(vec![], |s| vec!["--duration-s", s]);
    let expected = sim_telemetry(&scenario, &dir.join("sim"), &duration);
    let ticks = expected.iter().filter(|byte| **byte == b'\n').count() as u64 - 1;
    // The floor, during the run on the same machine: the empty loop paced
    // on the same period for as many ticks, sleeping to each release
    // without the plant's spin (a fifth spinner would take a core's fifth
    // from the rig). Measured before the run instead, it did not predict
    // the run: 0 floor misses came with 141-238 rig misses, 8 with none.
    let floor = std::thread::spawn(move || {
        rig_ipc::realtime::timer_baseline(ticks, period_us * 1000, 0).unwrap()
    });
    let period = period_us.to_string();
    let mut args = vec![
        "--mode",
        "realtime",
        "--peer-timeout-ms",
        "5000",
        "--period-us",
        &period,
    ];
    args.extend_from_slice(&duration);
    let out = dir.join("rt");
    let output = run(&scenario, &out, &rig_id, &args);
    assert_success(&output);
    let timing = timing(&out);
    assert_eq!(timing["mode"], "realtime");
    let processes = timing["processes"].as_array().unwrap();
    let first_miss = processes
        .iter()
        .filter_map(|process| process["first_miss_tick"].as_u64())
        .min();
    for process in processes {
        let misses =
            process["misses"].as_u64().unwrap() + process["grace_misses"].as_u64().unwrap();
        assert_eq!(
            misses > 0,
            process["first_miss_tick"].as_u64().is_some(),
            "misses and first miss disagree: {process}"
        );
    }
    let telemetry = std::fs::read_to_string(out.join("telemetry.csv")).unwrap();
    let expected = String::from_utf8(expected).unwrap();
    let got: Vec<&str> = telemetry.lines().collect();
    let want: Vec<&str> = expected.lines().collect();
    // A tick is dropped only where a process skipped ahead, which is a
    // miss: every other tick has its row.
    let dropped = timing["recorder_dropped_ticks"].as_u64().unwrap() as usize;
    assert_eq!(got.len() + dropped, want.len(), "rows + dropped ticks");
    assert!(
        dropped == 0 || first_miss.is_some(),
        "ticks dropped without a miss"
    );
    // Header plus every tick before the first miss (all of them without one).
    let rows = first_miss.map_or(want.len(), |tick| tick as usize + 1);
    for (index, (got, want)) in got.iter().zip(&want).take(rows).enumerate() {
        assert_eq!(
            got, want,
            "row {index} differs before the first miss ({first_miss:?})"
        );
    }
    eprintln!(
        "{test}: first miss {first_miss:?}, {} rows compared",
        rows - 1
    );
    assert_misses_near_the_floor(test, processes, &floor.join().unwrap());
    // Realtime tick loops allocate nothing in steady state either, deadline
    // misses (and their warnings) included.
    assert_no_loop_allocations(&timing);
    assert_nothing_left(&rig_id);
    let _ = std::fs::remove_dir_all(dir);
    timing
}

#[test]
fn issue_13_forced_deadline_misses_allocate_nothing_in_any_process() {
    // Misses made deterministic: each process in turn is held with SIGSTOP
    // for 30 ms (30 periods) and let go, so it misses its deadlines and the
    // others see a late or absent peer — every process's miss path, warning
    // and skip-ahead included, runs at least once.
    let _serial = serial();
    let rig_id = unique_rig_id("forced_miss");
    let dir = scratch_dir("forced_miss");
    let scenario = scenario_path("hover-step");
    let out = dir.join("rt");
    let child = spawn_run(
        &scenario,
        &out,
        &rig_id,
        &[
            "--mode",
            "realtime",
            "--duration-s",
            "6",
            // 30 ms held is a miss, not a stall (detection: its own test).
            "--peer-timeout-ms",
            "5000",
        ],
    );
    // Past the warm-up (allocations are counted from tick 100): ~1000 rows.
    wait_rows(&rig_id, &out, 1_000_000);
    hold_each_process(
        &rig_id,
        Duration::from_millis(30),
        Duration::from_millis(300),
    );
    let (output, _) = finish(child, Instant::now(), Duration::from_secs(60));
    assert_success(&output);
    let timing = timing(&out);
    for process in timing["processes"].as_array().unwrap() {
        let misses =
            process["misses"].as_u64().unwrap() + process["grace_misses"].as_u64().unwrap();
        // Each process was held for 30 periods, so it missed at least once.
        assert!(misses >= 1, "no miss was forced: {process}");
    }
    assert_no_loop_allocations(&timing);
    assert_nothing_left(&rig_id);
    let _ = std::fs::remove_dir_all(dir);
}

#[test]
fn issue_13_a_process_that_finishes_first_keeps_its_ports_for_the_late_ones() {
    // The ESC bridge is held with SIGSTOP across the end of a realtime run,
    // so the plant (the clock master) finishes every tick while the
    // bridge still has its last ones to do. A finished process keeps its
    // ports until the launcher releases the rig: if the plant's inbox
    // vanished, the bridge's next wake-up would rebuild iceoryx2's
    // connection list, which allocates inside its tick loop (CI: one
    // allocation in the bridge of a realtime run that ended with misses).
    let _serial = serial();
    let rig_id = unique_rig_id("ends_first");
    let dir = scratch_dir("ends_first");
    let out = dir.join("rt");
    // Slowed to 5 ms of wall time a tick, the 2000 ticks take 10 s: the
    // plant's last tick comes 10 s after tick 0, which is released 0.2 s
    // after the launch on an idle machine. Held from 7 s to 12.5 s after
    // the launch, the bridge is stopped across that end for any start-up
    // up to 2.5 s; a slower start-up only makes the test miss the race
    // (the bridge still misses, and nothing can allocate), never fail
    // falsely. The 20 s peer timeout outlasts the 5.5 s hold.
    let launched = Instant::now();
    let child = spawn_run(
        &scenario_path("hover-step"),
        &out,
        &rig_id,
        &[
            "--mode",
            "realtime",
            "--period-us",
            "5000",
            "--duration-s",
            "2",
            "--peer-timeout-ms",
            "20000",
        ],
    );
    let bridge = loop {
        if let Some(pid) = pids_of("esc-bridge", &rig_id).first().copied() {
            break pid;
        }
        assert!(
            launched.elapsed() < Duration::from_secs(7),
            "esc-bridge did not start"
        );
        std::thread::sleep(Duration::from_millis(20));
    };
    std::thread::sleep(Duration::from_secs(7).saturating_sub(launched.elapsed()));
    signal(bridge, libc::SIGSTOP);
    std::thread::sleep(Duration::from_millis(12_500).saturating_sub(launched.elapsed()));
    signal(bridge, libc::SIGCONT);
    let (output, _) = finish(child, Instant::now(), Duration::from_secs(60));
    assert_success(&output);
    let timing = timing(&out);
    assert_no_loop_allocations(&timing);
    let bridge = timing["processes"]
        .as_array()
        .unwrap()
        .iter()
        .find(|process| process["process"] == "esc-bridge")
        .unwrap();
    assert!(
        bridge["misses"].as_u64().unwrap() > 0,
        "the bridge was not held across the end: {bridge}"
    );
    assert_nothing_left(&rig_id);
    let _ = std::fs::remove_dir_all(dir);
}

#[test]
fn rigs_with_different_ids_run_side_by_side() {
    let _serial = serial();
    let dir = scratch_dir("parallel");
    let ids = [unique_rig_id("left"), unique_rig_id("right")];
    let scenarios = [scenario_path("hover-pulse"), scenario_path("hover-sine")];
    let expected: Vec<Vec<u8>> = scenarios
        .iter()
        .enumerate()
        .map(|(index, scenario)| sim_telemetry(scenario, &dir.join(format!("sim{index}")), &[]))
        .collect();
    let children: Vec<Child> = (0..2)
        .map(|index| {
            spawn_run(
                &scenarios[index],
                &dir.join(format!("run{index}")),
                &ids[index],
                &[],
            )
        })
        .collect();
    for (index, child) in children.into_iter().enumerate() {
        let (output, _) = finish(child, Instant::now(), Duration::from_secs(60));
        assert_success(&output);
        let telemetry = std::fs::read(dir.join(format!("run{index}/telemetry.csv"))).unwrap();
        assert!(
            telemetry == expected[index],
            "rig {} differs from its in-process run",
            ids[index]
        );
    }
    for id in &ids {
        assert_nothing_left(id);
    }
    let _ = std::fs::remove_dir_all(dir);
}

#[test]
fn a_rig_id_in_use_is_refused_and_ctrl_c_stops_cleanly() {
    let _serial = serial();
    let rig_id = unique_rig_id("inuse");
    let dir = scratch_dir("inuse");
    let scenario = long_scenario(&dir);
    let first_out = dir.join("first");
    let first = spawn_run(&scenario, &first_out, &rig_id, &[]);
    let launcher_pid = first.id() as i32;
    wait_running("plant-proc", &rig_id, &first_out);
    // While it runs, no file of the rig is open to other users (iceoryx2
    // makes its domain's node counter world-writable; the launcher takes
    // that back).
    {
        use std::os::unix::fs::PermissionsExt as _;
        let files = rig_tests::rig_files_left(&rig_id);
        assert!(files.len() > 10, "{files:?}");
        for file in files {
            // A file may go between the listing and this look.
            let Ok(metadata) = std::fs::metadata(&file) else {
                continue;
            };
            let mode = metadata.permissions().mode();
            assert_eq!(mode & 0o022, 0, "{} is {mode:o}", file.display());
        }
    }
    let second = run(
        &scenario_path("hover-pulse"),
        &dir.join("second"),
        &rig_id,
        &[],
    );
    assert_in_use(&second, &rig_id, "");
    // Ctrl-C (SIGINT to the launcher): processes stopped, files flushed.
    let interrupted_at = Instant::now();
    signal(launcher_pid, libc::SIGINT);
    let (output, _) = finish(first, interrupted_at, Duration::from_secs(10));
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert_eq!(output.status.code(), Some(130), "{stderr}");
    assert!(stderr.contains("interrupted by SIGINT at tick"), "{stderr}");
    let telemetry = std::fs::read_to_string(first_out.join("telemetry.csv")).unwrap();
    assert!(
        telemetry.ends_with('\n'),
        "telemetry not flushed to a whole row"
    );
    assert_nothing_left(&rig_id);
    let _ = std::fs::remove_dir_all(dir);
}

#[test]
fn issue_3_a_rig_id_locked_by_a_starting_launcher_is_refused() {
    use std::os::linux::net::SocketAddrExt as _;
    let _serial = serial();
    let rig_id = unique_rig_id("locked");
    let dir = scratch_dir("locked");
    let scenario = scenario_path("hover-pulse");
    // A launcher between its in-use check and its first node: it holds the
    // rig's lock and nothing else of the rig exists yet, so only the lock
    // tells a second launcher (review of issue 3: two launchers started at
    // the same instant could both pass the live-node check).
    let name = rig::launch::rig_lock_name(&rig_id);
    let address = std::os::unix::net::SocketAddr::from_abstract_name(name.as_bytes()).unwrap();
    let held = std::os::unix::net::UnixListener::bind_addr(&address).unwrap();
    let refused = run(
        &scenario,
        &dir.join("refused"),
        &rig_id,
        &["--duration-s", "1.5"],
    );
    assert_in_use(
        &refused,
        &rig_id,
        &format!(": another launcher holds its lock @{name}"),
    );
    assert_nothing_left(&rig_id);
    // Released (as the kernel does when a launcher exits or is killed): the
    // next run starts, and frees the name when it ends.
    drop(held);
    let output = run(
        &scenario,
        &dir.join("run"),
        &rig_id,
        &["--duration-s", "1.5"],
    );
    assert_success(&output);
    assert_nothing_left(&rig_id);
    let again = std::os::unix::net::UnixListener::bind_addr(&address);
    assert!(again.is_ok(), "@{name} still held: {again:?}");
    let _ = std::fs::remove_dir_all(dir);
}

#[test]
fn a_rig_id_with_live_nodes_and_no_launcher_is_refused() {
    let _serial = serial();
    let rig_id = unique_rig_id("orphan");
    let dir = scratch_dir("orphan");
    let scenario = scenario_path("hover-pulse");
    // A process of the rig running without its launcher (started by hand,
    // on the handover an earlier run of this rig id wrote): no lock is
    // held, but its iceoryx2 node is alive.
    let earlier = run(
        &scenario,
        &dir.join("earlier"),
        &rig_id,
        &["--duration-s", "1.5"],
    );
    assert_success(&earlier);
    let handover = dir.join("earlier/logs/plant-proc.run.toml");
    let mut orphan = Command::new(rig_binary().with_file_name("plant-proc"))
        .args(["--run", handover.to_str().unwrap()])
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .expect("spawn plant-proc");
    let nodes = std::env::temp_dir().join("iceoryx2/nodes");
    let prefix = rig_ipc::ipc::rig_prefix(&rig_id);
    let deadline = Instant::now() + Duration::from_secs(10);
    while !std::fs::read_dir(&nodes).is_ok_and(|entries| {
        entries
            .flatten()
            .any(|entry| entry.file_name().to_string_lossy().starts_with(&prefix))
    }) {
        assert!(Instant::now() < deadline, "plant-proc created no node");
        std::thread::sleep(Duration::from_millis(10));
    }
    let refused = run(
        &scenario,
        &dir.join("refused"),
        &rig_id,
        &["--duration-s", "1.5"],
    );
    let _ = orphan.kill();
    let _ = orphan.wait();
    assert_in_use(&refused, &rig_id, ": 1 live iceoryx2 node(s)");
    // The killed process's node is dead now: the next run of the id
    // removes it, runs, and leaves nothing of the rig behind.
    assert!(!rig_tests::rig_files_left(&rig_id).is_empty());
    let next = run(
        &scenario,
        &dir.join("next"),
        &rig_id,
        &["--duration-s", "1.5"],
    );
    assert_success(&next);
    // iceoryx2 cleans the dead node, unless the process died while
    // creating a service: then the launcher removes the rig's files.
    let stderr = String::from_utf8_lossy(&next.stderr);
    assert!(
        stderr.contains("removed 1 dead iceoryx2 node(s)")
            || stderr.contains("could not clean a dead node"),
        "{stderr}"
    );
    assert_nothing_left(&rig_id);
    let _ = std::fs::remove_dir_all(dir);
}

/// A process may miss this many deadlines per miss of the empty paced loop
/// run beside it ([`assert_misses_near_the_floor`]).
const MISSES_PER_FLOOR_MISS: u64 = 10;

/// And this many on top, for a floor of a few misses.
const MISSES_OVER_FLOOR: u64 = 20;

/// Each process's deadline misses stay near what the machine itself
/// allows, measured during the run by the empty paced loop (`floor`, the
/// same ticks at the same period): at most
/// `MISSES_PER_FLOOR_MISS · floor + MISSES_OVER_FLOOR` of them.
///
/// A machine stall that makes the empty loop miss k deadlines makes every
/// process of the rig miss about k as well, and more when it comes while
/// the four processes share the two cores (a tick needs all four in time,
/// and the consumers spin near each release). Measured on this kind of
/// machine, idle, 8000 ticks at 1 ms (floor → the worst process): 0 → 1,
/// 5 → 6, 10 → 29, 38 → 166, at most 4.4 times the floor and 20 above it;
/// the factor and the slack leave twice that.
fn assert_misses_near_the_floor(
    test: &str,
    processes: &[serde_json::Value],
    floor: &rig_ipc::realtime::TimerBaseline,
) {
    for process in processes {
        let misses =
            process["misses"].as_u64().unwrap() + process["grace_misses"].as_u64().unwrap();
        let bound = MISSES_PER_FLOOR_MISS * floor.misses + MISSES_OVER_FLOOR;
        eprintln!(
            "{test}: {} missed {misses} of {} ticks; the empty paced loop {} (bound {bound})",
            process["process"], floor.ticks, floor.misses
        );
        assert!(
            misses <= bound,
            "{test}: {} missed {misses} deadlines in {} ticks, the empty paced loop {} just before (bound {bound})",
            process["process"],
            floor.ticks,
            floor.misses
        );
    }
}
