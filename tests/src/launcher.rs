//! Driving `rig run` from a test: start it, wait for its rows, signal its
//! processes, wait for it (bounded), and check what it left.

use std::path::{Path, PathBuf};
use std::process::{Child, Command, Output, Stdio};
use std::time::{Duration, Instant};

use crate::{pids_of, rig_binary};

/// The four processes of a rig, by binary name.
pub const PROCESSES: [&str; 4] = [
    "plant-proc",
    "disturbance-proc",
    "controller-proc",
    "esc-bridge",
];

/// The rigs of a test binary run one at a time: each is four busy processes
/// on a 2-core machine, and the fault tests bound how long detection may
/// take.
static SERIAL: std::sync::Mutex<()> = std::sync::Mutex::new(());

/// Holds the rig of this test binary until dropped.
pub fn serial() -> std::sync::MutexGuard<'static, ()> {
    SERIAL
        .lock()
        .unwrap_or_else(std::sync::PoisonError::into_inner)
}

/// Asserts that `rig run` succeeded, showing its stderr when it did not.
pub fn assert_success(output: &Output) {
    assert!(
        output.status.success(),
        "rig run failed ({:?}): {}",
        output.status,
        String::from_utf8_lossy(&output.stderr)
    );
}

/// The `error: …` line of a failed run's stderr (empty when there is none).
pub fn error_line(stderr: &str) -> &str {
    stderr
        .lines()
        .find(|line| line.starts_with("error: "))
        .unwrap_or_default()
}

/// A run's `timing.json`.
pub fn timing(out: &Path) -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(out.join("timing.json")).unwrap()).unwrap()
}

/// Every process of the run reports a tick loop that allocated nothing in
/// steady state (after tick 100).
pub fn assert_no_loop_allocations(timing: &serde_json::Value) {
    for process in timing["processes"].as_array().unwrap() {
        assert_eq!(process["loop_allocations"].as_u64(), Some(0), "{process}");
    }
}

/// No process of the rig runs, and none of its files is left in shared
/// memory or iceoryx2's directories.
pub fn assert_nothing_left(rig_id: &str) {
    for process in PROCESSES {
        let left = pids_of(process, rig_id);
        assert!(
            left.is_empty(),
            "{process} still running after the launcher exited: {left:?}"
        );
    }
    let files = crate::rig_files_left(rig_id);
    assert!(files.is_empty(), "left behind: {files:?}");
}

/// A 600 s hover scenario in `dir`: long enough that a test can act on a
/// running rig.
pub fn long_scenario(dir: &Path) -> PathBuf {
    let path = dir.join("long.toml");
    std::fs::write(
        &path,
        "[scenario]\nname = \"long\"\nduration_s = 600.0\nseed = 1\n\n[reference]\nkind = \"hover\"\n\
         position_world_m = [0.0, 0.0, 5.0]\n",
    )
    .unwrap();
    path
}

/// Starts `rig run` (stdout and stderr piped).
pub fn spawn_run(scenario: &Path, out: &Path, rig_id: &str, extra: &[&str]) -> Child {
    let mut command = Command::new(rig_binary());
    command
        .args([
            "run",
            scenario.to_str().unwrap(),
            "--out",
            out.to_str().unwrap(),
            "--rig-id",
            rig_id,
        ])
        .args(extra)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped());
    command.spawn().expect("spawn rig run")
}

/// Waits until `process` of `rig_id` is running and the run has started;
/// returns its pid.
pub fn wait_running(process: &str, rig_id: &str, out: &Path) -> i32 {
    wait_rows(rig_id, out, 100_000);
    pids_of(process, rig_id)
        .first()
        .copied()
        .unwrap_or_else(|| {
            panic!(
                "{process} of rig {rig_id} ({}) is not running",
                out.display()
            )
        })
}

/// Waits (at most 20 s) until the run's telemetry holds `bytes` (about a
/// kilobyte a tick).
pub fn wait_rows(rig_id: &str, out: &Path, bytes: u64) {
    let deadline = Instant::now() + Duration::from_secs(20);
    while !std::fs::metadata(out.join("telemetry.csv")).is_ok_and(|meta| meta.len() > bytes) {
        assert!(
            Instant::now() < deadline,
            "rig {rig_id} never got going ({} has fewer than {bytes} bytes)",
            out.join("telemetry.csv").display()
        );
        std::thread::sleep(Duration::from_millis(20));
    }
}

/// Waits (bounded) for the launcher and returns its output and how long it
/// took after `since`; past `bound` the launcher is killed and the test
/// fails.
pub fn finish(mut child: Child, since: Instant, bound: Duration) -> (Output, Duration) {
    loop {
        if let Ok(Some(_)) = child.try_wait() {
            let elapsed = since.elapsed();
            return (child.wait_with_output().unwrap(), elapsed);
        }
        if since.elapsed() > bound {
            let _ = child.kill();
            let output = child.wait_with_output().unwrap();
            panic!(
                "rig run still running {bound:?} after the fault: {}",
                String::from_utf8_lossy(&output.stderr)
            );
        }
        std::thread::sleep(Duration::from_millis(10));
    }
}

/// Holds each process of rig `rig_id` in turn, plant first: SIGSTOP, `hold`,
/// SIGCONT, then `between` before the next.
pub fn hold_each_process(rig_id: &str, hold: Duration, between: Duration) {
    for victim in PROCESSES {
        let pid = pids_of(victim, rig_id)
            .first()
            .copied()
            .unwrap_or_else(|| panic!("{victim} of rig {rig_id} is not running"));
        signal(pid, libc::SIGSTOP);
        std::thread::sleep(hold);
        signal(pid, libc::SIGCONT);
        std::thread::sleep(between);
    }
}

/// Sends `signal` to `pid`, which must exist.
pub fn signal(pid: i32, signal: i32) {
    // SAFETY: sending a signal to a pid we looked up; no memory involved.
    let result = unsafe { libc::kill(pid, signal) };
    assert_eq!(result, 0, "kill({pid}, {signal}) failed");
}

/// CLOCK_MONOTONIC now, ns: the clock of the launcher's `failure.json`.
pub fn monotonic_ns() -> u64 {
    rig_ipc::realtime::monotonic_now_ns()
}
