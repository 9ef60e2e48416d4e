//! The fault matrix of `rig run` (issue 16 §1): each of the four processes
//! killed (SIGKILL) or stalled (SIGSTOP) in lockstep and in realtime, a
//! stop released within the timeout, the launcher itself killed. Every
//! failure is named with its process and tick within its documented bound,
//! nothing of the rig is left, and the next run on the same id starts.
//!
//! Detection is measured from the test's own CLOCK_MONOTONIC at the
//! signal to the launcher's, in `failure.json`, when it first saw the
//! failure: the bound is the input timeout (realtime `--peer-timeout-ms`,
//! 50 ms by default; lockstep `--timeout-ms`) plus [`SCHEDULING_SLACK`].

use std::path::Path;
use std::time::{Duration, Instant};

use rig_tests::launcher::{
    PROCESSES, assert_nothing_left, assert_success, error_line, finish, hold_each_process,
    long_scenario, monotonic_ns, serial, signal, spawn_run, wait_rows, wait_running,
};
use rig_tests::{pids_of, rig_run, scratch_dir, sim_telemetry, unique_rig_id};

/// What detection may take beyond the input timeout: the tick the waiting
/// process was on when the fault came (1 ms of wall time in realtime,
/// microseconds in lockstep), its wake-up and the launcher's (1 ms polls),
/// and scheduling on a loaded 2-core machine. The longest stall of the
/// empty paced loop measured on this kind of machine (17 ms, in the
/// emulated VM) fits three times over.
const SCHEDULING_SLACK: Duration = Duration::from_millis(50);

/// The realtime default `--peer-timeout-ms`.
const REALTIME_TIMEOUT: Duration = rig::resolve::REALTIME_PEER_TIMEOUT;

/// The lockstep `--timeout-ms` of these tests.
const LOCKSTEP_TIMEOUT_MS: u64 = 500;

fn failure_json(out: &Path) -> serde_json::Value {
    let path = out.join("failure.json");
    let text = std::fs::read_to_string(&path)
        .unwrap_or_else(|error| panic!("{}: {error}", path.display()));
    serde_json::from_str(&text).unwrap()
}

/// The tick an `error: … at tick N of M` line names.
fn named_tick(headline: &str) -> u64 {
    headline
        .split(" at tick ")
        .nth(1)
        .and_then(|rest| rest.split_whitespace().next())
        .and_then(|tick| tick.parse().ok())
        .unwrap_or_else(|| panic!("no tick in {headline:?}"))
}

#[test]
fn issue_16_every_process_killed_or_stopped_in_either_mode_is_named_within_its_bound() {
    let _serial = serial();
    let rig_id = unique_rig_id("matrix");
    let dir = scratch_dir("matrix");
    let scenario = long_scenario(&dir);
    let lockstep_timeout = LOCKSTEP_TIMEOUT_MS.to_string();
    let mut table = Vec::new();
    for mode in ["lockstep", "realtime"] {
        let (extra, timeout): (Vec<&str>, Duration) = match mode {
            "lockstep" => (
                vec!["--timeout-ms", &lockstep_timeout],
                Duration::from_millis(LOCKSTEP_TIMEOUT_MS),
            ),
            _ => (vec!["--mode", "realtime"], REALTIME_TIMEOUT),
        };
        for (sig, sig_name) in [(libc::SIGKILL, "SIGKILL"), (libc::SIGSTOP, "SIGSTOP")] {
            for victim in PROCESSES {
                let case = format!("{mode} {sig_name} {victim}");
                let out = dir.join(format!("{mode}-{sig_name}-{victim}"));
                let child = spawn_run(&scenario, &out, &rig_id, &extra);
                let pid = wait_running(victim, &rig_id, &out);
                let signalled_ns = monotonic_ns();
                let signalled_at = Instant::now();
                signal(pid, sig);
                let (output, elapsed) = finish(child, signalled_at, Duration::from_secs(10));
                let stderr = String::from_utf8_lossy(&output.stderr);
                assert_eq!(output.status.code(), Some(4), "{case}: {stderr}");
                assert!(!stderr.contains("panicked"), "{case}: {stderr}");
                let headline = error_line(&stderr);
                let named = match sig {
                    libc::SIGKILL => format!("error: {victim} was killed by signal 9 at tick "),
                    _ => format!("error: {victim} stalled or failed at tick "),
                };
                assert!(headline.starts_with(&named), "{case}: {stderr}");
                let failure = failure_json(&out);
                assert_eq!(failure["process"], victim, "{case}: {failure}");
                assert_eq!(
                    failure["tick"].as_u64(),
                    Some(named_tick(headline)),
                    "{case}: {failure}"
                );
                let detected_ns = failure["detected_monotonic_ns"].as_u64().unwrap();
                let detection = Duration::from_nanos(detected_ns.saturating_sub(signalled_ns));
                assert!(
                    detected_ns >= signalled_ns && detection <= timeout + SCHEDULING_SLACK,
                    "{case}: detected {detection:?} after the signal, bound {:?}",
                    timeout + SCHEDULING_SLACK
                );
                // The rest is the diagnosis settle and the stop grace period.
                assert!(elapsed < Duration::from_secs(5), "{case}: took {elapsed:?}");
                assert_nothing_left(&rig_id);
                table.push(format!(
                    "{case}: detected after {:.1} ms (timeout {} ms), exited after {:.0} ms",
                    detection.as_secs_f64() * 1e3,
                    timeout.as_millis(),
                    elapsed.as_secs_f64() * 1e3
                ));
            }
        }
    }
    eprintln!("{}", table.join("\n"));
    // Sixteen failed runs on this id: the next one starts and ends clean.
    let output = rig_run(
        &scenario,
        &dir.join("after"),
        &rig_id,
        &["--duration-s", "2"],
    );
    assert_success(&output);
    assert_nothing_left(&rig_id);
    let _ = std::fs::remove_dir_all(dir);
}

#[test]
fn issue_16_each_process_stopped_and_continued_within_the_timeout_leaves_lockstep_unchanged() {
    let _serial = serial();
    let rig_id = unique_rig_id("stop_cont");
    let dir = scratch_dir("stop_cont");
    let scenario = long_scenario(&dir);
    // 60 s of hover: at 37× real time about 1.6 s of wall time, of which the
    // four holds below take 0.6 s with the chain standing still; the chain
    // advances only in the 20 ms between them.
    let duration = ["--duration-s", "60"];
    let expected = sim_telemetry(&scenario, &dir.join("sim"), &duration);
    let out = dir.join("run");
    let mut child = spawn_run(&scenario, &out, &rig_id, &duration);
    wait_rows(&rig_id, &out, 100_000);
    // Each hold 150 ms, under a tenth of the 2 s default timeout.
    hold_each_process(
        &rig_id,
        Duration::from_millis(150),
        Duration::from_millis(20),
    );
    assert!(
        child.try_wait().unwrap().is_none(),
        "the run ended before the last hold was released: the holds were not mid-run"
    );
    let (output, _) = finish(child, Instant::now(), Duration::from_secs(60));
    assert_success(&output);
    let telemetry = std::fs::read(out.join("telemetry.csv")).unwrap();
    assert!(
        telemetry == expected,
        "telemetry differs from the in-process run after the holds"
    );
    assert_nothing_left(&rig_id);
    let _ = std::fs::remove_dir_all(dir);
}

#[test]
fn issue_16_a_killed_launcher_takes_every_child_with_it_within_a_second() {
    let _serial = serial();
    let rig_id = unique_rig_id("launcher_kill");
    let dir = scratch_dir("launcher_kill");
    let scenario = long_scenario(&dir);
    for mode in ["lockstep", "realtime"] {
        let out = dir.join(mode);
        let mut child = spawn_run(&scenario, &out, &rig_id, &["--mode", mode]);
        wait_running("plant-proc", &rig_id, &out);
        for process in PROCESSES {
            assert!(!pids_of(process, &rig_id).is_empty(), "{mode}: {process}");
        }
        signal(child.id() as i32, libc::SIGKILL);
        let killed_at = Instant::now();
        // The kernel's parent-death signal: SIGKILL to the simulation's
        // processes, SIGTERM to the bridge (its stop sequence; without CAN
        // ESCs there is nothing to stop). A zombie has no command line, so
        // `pids_of` counts only what still runs.
        let running = |process: &&str| !pids_of(process, &rig_id).is_empty();
        while PROCESSES.iter().any(running) {
            let left: Vec<&str> = PROCESSES.iter().copied().filter(|p| running(p)).collect();
            assert!(
                killed_at.elapsed() <= Duration::from_secs(1),
                "{mode}: still running 1 s after the launcher's SIGKILL: {left:?}"
            );
            std::thread::sleep(Duration::from_millis(5));
        }
        eprintln!(
            "{mode}: every child gone {:.0} ms after the launcher's SIGKILL",
            killed_at.elapsed().as_secs_f64() * 1e3
        );
        let _ = child.wait();
        // The launcher could not clean up after itself: the next run of the
        // id does, then runs, and leaves nothing.
        let next = rig_run(
            &scenario,
            &dir.join(format!("{mode}-next")),
            &rig_id,
            &["--duration-s", "2"],
        );
        assert_success(&next);
        assert_nothing_left(&rig_id);
    }
    let _ = std::fs::remove_dir_all(dir);
}
