//! `rig run` out of resources (issue 16 §2): a full disk under
//! `telemetry.csv` and under the `.rrd` recording, a full `/dev/shm`, and a
//! lockstep soak whose every process keeps its memory flat.
//!
//! The small file systems are tmpfs mounts, which need root (CI runs as
//! root): without it these tests fail, they are never skipped.

use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::{Duration, Instant};

use rig_tests::launcher::{
    assert_nothing_left, assert_success, error_line, finish, long_scenario, serial, signal,
    spawn_run, wait_rows,
};
use rig_tests::{rerun_cli, rig, scenario_path, scratch_dir, unique_rig_id};

/// A tmpfs of `size_kib` mounted at `path` (in this process's mount
/// namespace) until dropped.
struct Tmpfs {
    path: PathBuf,
}

impl Tmpfs {
    fn mount(path: &Path, size_kib: u64) -> Self {
        // SAFETY: geteuid has no preconditions.
        let uid = unsafe { libc::geteuid() };
        assert_eq!(
            uid, 0,
            "mounting a {size_kib} KiB tmpfs as a full disk needs root (CI runs as root)"
        );
        std::fs::create_dir_all(path).unwrap();
        let status = Command::new("mount")
            .args(["-t", "tmpfs", "-o", &format!("size={size_kib}k,mode=0755")])
            .arg("tmpfs")
            .arg(path)
            .status()
            .expect("run mount");
        assert!(status.success(), "mount -t tmpfs at {}", path.display());
        Self {
            path: path.to_path_buf(),
        }
    }
}

impl Drop for Tmpfs {
    fn drop(&mut self) {
        let _ = Command::new("umount").arg(&self.path).status();
    }
}

#[test]
fn issue_16_a_full_disk_under_telemetry_csv_exits_3_naming_it_and_keeps_the_rows_written() {
    let _serial = serial();
    let rig_id = unique_rig_id("full_csv");
    let dir = scratch_dir("full_csv");
    let scenario = long_scenario(&dir);
    // About 1 KB a tick: the disk is full within the first second of
    // simulated time, with the setup files and the process logs written.
    let disk = Tmpfs::mount(&dir.join("disk"), 512);
    let out = disk.path.join("run");
    let child = spawn_run(&scenario, &out, &rig_id, &["--duration-s", "60"]);
    let (output, _) = finish(child, Instant::now(), Duration::from_secs(60));
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert_eq!(output.status.code(), Some(3), "{stderr}");
    let csv = out.join("telemetry.csv");
    let named = format!(
        "error: cannot write {}: No space left on device",
        csv.display()
    );
    assert!(error_line(&stderr).starts_with(&named), "{stderr}");
    assert!(!stderr.contains("panicked"), "{stderr}");
    assert_nothing_left(&rig_id);
    // What was written stays readable: a header, then whole rows of
    // numbers; only the last line may be cut.
    let text = std::fs::read_to_string(&csv).unwrap();
    let mut lines = text.lines();
    let columns = lines.next().unwrap().split(',').count();
    let rows: Vec<&str> = lines.collect();
    let (last, whole) = rows.split_last().expect("rows were written");
    for row in whole {
        let cells: Vec<f64> = row
            .split(',')
            .map(|cell| cell.parse().unwrap_or_else(|_| panic!("row {row:?}")))
            .collect();
        assert_eq!(cells.len(), columns, "row {row:?}");
    }
    assert!(last.split(',').count() <= columns);
    assert!(whole.len() > 100, "only {} whole rows", whole.len());
    eprintln!(
        "{} whole rows before the disk was full: {}",
        whole.len(),
        error_line(&stderr)
    );
    drop(disk);
    let _ = std::fs::remove_dir_all(dir);
}

#[test]
fn issue_16_a_full_disk_under_the_recording_exits_3_naming_it_and_keeps_it_readable() {
    let _serial = serial();
    let rig_id = unique_rig_id("full_rrd");
    let dir = scratch_dir("full_rrd");
    let scenario = long_scenario(&dir);
    let disk = Tmpfs::mount(&dir.join("disk"), 512);
    let rrd = disk.path.join("run.rrd");
    let child = spawn_run(
        &scenario,
        &dir.join("run"),
        &rig_id,
        &[
            "--duration-s",
            "60",
            "--rerun",
            "save",
            rrd.to_str().unwrap(),
        ],
    );
    let (output, _) = finish(child, Instant::now(), Duration::from_secs(60));
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert_eq!(output.status.code(), Some(3), "{stderr}");
    let named = format!("error: Rerun: cannot write {}: ", rrd.display());
    assert!(error_line(&stderr).starts_with(&named), "{stderr}");
    assert!(stderr.contains("No space left on device"), "{stderr}");
    assert!(!stderr.contains("panicked"), "{stderr}");
    assert_nothing_left(&rig_id);
    // Rerun's own reader reads the chunks written before the disk was full.
    let print = Command::new(rerun_cli())
        .args(["rrd", "print"])
        .arg(&rrd)
        .output()
        .expect("run rerun rrd print");
    let listing = String::from_utf8_lossy(&print.stdout);
    let chunks = listing
        .lines()
        .filter(|line| line.starts_with("Chunk("))
        .count();
    eprintln!(
        "rerun rrd print ({:?}): {chunks} chunks of the cut recording; {}",
        print.status,
        String::from_utf8_lossy(&print.stderr).trim()
    );
    assert!(chunks > 1, "{listing}");
    drop(disk);
    let _ = std::fs::remove_dir_all(dir);
}

/// Bytes of the files of rig `rig_id` in /dev/shm, by their size (what
/// tmpfs must be able to back once every page is touched).
fn shared_memory_bytes(rig_id: &str) -> u64 {
    let prefix = rig_ipc::ipc::rig_prefix(rig_id);
    std::fs::read_dir(rig_ipc::ipc::SHARED_MEMORY_DIR)
        .unwrap()
        .flatten()
        .filter(|entry| entry.file_name().to_string_lossy().starts_with(&prefix))
        .filter_map(|entry| entry.metadata().ok())
        .map(|meta| meta.len())
        .sum()
}

#[test]
fn issue_16_a_full_dev_shm_is_one_clear_error_not_a_hang() {
    let _serial = serial();
    let rig_id = unique_rig_id("full_shm");
    let dir = scratch_dir("full_shm");
    let scenario = long_scenario(&dir);
    // What a running rig's segments take: two thirds at most of the room
    // the launcher asks for, the rest its reserve.
    let out = dir.join("sized");
    let child = spawn_run(&scenario, &out, &rig_id, &["--mode", "realtime"]);
    wait_rows(&rig_id, &out, 100_000);
    let used = shared_memory_bytes(&rig_id);
    signal(child.id() as i32, libc::SIGINT);
    let (output, _) = finish(child, Instant::now(), Duration::from_secs(10));
    assert_eq!(output.status.code(), Some(130));
    assert!(
        used > 0 && 3 * used <= 2 * rig_ipc::ipc::SHARED_MEMORY_BYTES,
        "the rig's segments take {used} bytes; SHARED_MEMORY_BYTES is {}",
        rig_ipc::ipc::SHARED_MEMORY_BYTES
    );
    // SAFETY: geteuid has no preconditions.
    assert_eq!(
        unsafe { libc::geteuid() },
        0,
        "a private /dev/shm needs root"
    );
    // The rig in a mount namespace of its own whose /dev/shm holds 64 KiB:
    // tmpfs would let iceoryx2 size its segments, then kill the first
    // process that touches a page it cannot back (SIGBUS).
    let rig = rig_tests::rig_binary();
    let started = Instant::now();
    let output = Command::new("unshare")
        .args(["--mount", "--propagation", "private", "sh", "-c"])
        .arg(format!(
            "mount -t tmpfs -o size=64k tmpfs /dev/shm && exec {} run {} --out {} --rig-id {rig_id} --duration-s 2",
            rig.display(),
            scenario.display(),
            dir.join("run").display()
        ))
        .output()
        .expect("run unshare");
    let elapsed = started.elapsed();
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert!(
        elapsed < Duration::from_secs(30),
        "took {elapsed:?}: {stderr}"
    );
    assert_eq!(output.status.code(), Some(4), "{stderr}");
    assert!(!stderr.contains("panicked"), "{stderr}");
    let line = error_line(&stderr);
    assert!(
        line.starts_with("error: /dev/shm has ") && line.contains(" KiB free; "),
        "{stderr}"
    );
    eprintln!(
        "segments of a running rig: {used} bytes; full /dev/shm refused after {elapsed:?}: {line}"
    );
    let _ = std::fs::remove_dir_all(dir);
}

#[test]
fn issue_16_a_million_lockstep_ticks_keep_every_process_memory_flat() {
    let _serial = serial();
    let dir = scratch_dir("soak");
    let scenario = scenario_path("hover-waves");
    let output = rig(&[
        "bench",
        scenario.to_str().unwrap(),
        "--soak-ticks",
        "1000000",
        "--out",
        dir.to_str().unwrap(),
    ]);
    assert_success(&output);
    let soak: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("soak.json")).unwrap()).unwrap();
    let processes = soak["processes"].as_array().unwrap();
    assert_eq!(processes.len(), 5, "{soak}");
    for process in processes {
        assert!(
            process["rss"]["samples"].as_u64().unwrap() >= 2,
            "{process}"
        );
        assert!(process["spread_kib"].as_u64().unwrap() <= 1024, "{process}");
        assert!(
            process["loop_allocations"].is_null()
                || process["loop_allocations"].as_u64() == Some(0),
            "{process}"
        );
    }
    eprintln!("{}", String::from_utf8_lossy(&output.stdout));
    let _ = std::fs::remove_dir_all(dir);
}
