//! Shared helpers of the integration tests in `tests/tests/`.

use std::path::{Path, PathBuf};

pub mod launcher;

/// The workspace root (where `scenarios/` and `README.md` live).
pub fn workspace_root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .map(Path::to_path_buf)
        .unwrap_or_else(|| PathBuf::from(".."))
}

/// A shipped scenario by name.
pub fn scenario_path(name: &str) -> PathBuf {
    workspace_root()
        .join("scenarios")
        .join(format!("{name}.toml"))
}

/// The `rig` binary built alongside the running test binary
/// (`target/<profile>/rig`; `cargo test --workspace` builds it).
pub fn rig_binary() -> PathBuf {
    let exe = std::env::current_exe().expect("test binary path");
    // target/<profile>/deps/<test> → target/<profile>/rig
    let profile_dir = exe
        .parent()
        .and_then(Path::parent)
        .expect("test binary lives in target/<profile>/deps");
    let binary = profile_dir.join(format!("rig{}", std::env::consts::EXE_SUFFIX));
    assert!(
        binary.exists(),
        "{} not built: run the tests with `cargo test --workspace`",
        binary.display()
    );
    binary
}

/// The `rerun` command of the pip package `rerun-sdk` in `$QUADRIG_VENV`
/// (default `/var/tmp/quadrig-venv`, installed by
/// scripts/install-test-deps.sh): Rerun's own reader of recordings. A
/// missing one fails the test.
pub fn rerun_cli() -> PathBuf {
    let venv = std::env::var("QUADRIG_VENV").unwrap_or_else(|_| "/var/tmp/quadrig-venv".into());
    let path = PathBuf::from(venv).join("bin/rerun");
    assert!(
        path.exists(),
        "{} not found: run scripts/install-test-deps.sh (pip rerun-sdk)",
        path.display()
    );
    path
}

/// The test venv's Python (`$QUADRIG_PYTHON`, default the venv's), with
/// rerun-sdk, pyarrow and pydronecan. A missing one fails the test.
pub fn venv_python() -> PathBuf {
    let path = std::env::var_os("QUADRIG_PYTHON")
        .map(PathBuf::from)
        .unwrap_or_else(|| PathBuf::from("/var/tmp/quadrig-venv/bin/python"));
    assert!(
        path.exists(),
        "{} not found: run scripts/install-test-deps.sh",
        path.display()
    );
    path
}

/// Runs the `rig` binary with `args` and returns what it did.
pub fn rig(args: &[&str]) -> std::process::Output {
    std::process::Command::new(rig_binary())
        .args(args)
        .output()
        .expect("run rig")
}

/// `rig sim SCENARIO --out OUT EXTRA…`, which must succeed; returns the
/// bytes of its `telemetry.csv`.
pub fn sim_telemetry(scenario: &Path, out: &Path, extra: &[&str]) -> Vec<u8> {
    let mut args = vec![
        "sim",
        scenario.to_str().expect("utf-8 path"),
        "--out",
        out.to_str().expect("utf-8 path"),
    ];
    args.extend_from_slice(extra);
    let output = rig(&args);
    assert!(
        output.status.success(),
        "rig sim failed: {}",
        String::from_utf8_lossy(&output.stderr)
    );
    std::fs::read(out.join("telemetry.csv")).expect("telemetry written")
}

/// `rig run SCENARIO --out OUT --rig-id ID EXTRA…`.
pub fn rig_run(scenario: &Path, out: &Path, rig_id: &str, extra: &[&str]) -> std::process::Output {
    let mut args = vec![
        "run",
        scenario.to_str().expect("utf-8 path"),
        "--out",
        out.to_str().expect("utf-8 path"),
        "--rig-id",
        rig_id,
    ];
    args.extend_from_slice(extra);
    rig(&args)
}

/// A fresh, empty folder under the system temp dir, unique per test.
pub fn scratch_dir(test: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("quadrig-test-{}-{test}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).expect("create scratch dir");
    dir
}

/// A rig id unique to this test process and test, so parallel tests and
/// earlier runs never share iceoryx2 resources.
pub fn unique_rig_id(test: &str) -> String {
    format!("t{}_{test}", std::process::id())
}

/// Every file of rig `rig_id` in shared memory and in iceoryx2's
/// directories: what a run must not leave behind. A node's directory
/// (`nodes/<node id>/`, named by number) counts when a file in it is the
/// rig's.
pub fn rig_files_left(rig_id: &str) -> Vec<PathBuf> {
    let prefix = rig_ipc::ipc::rig_prefix(rig_id);
    let ours = |path: &Path| {
        path.file_name()
            .is_some_and(|name| name.to_string_lossy().starts_with(&prefix))
    };
    let entries = |folder: &Path| -> Vec<PathBuf> {
        std::fs::read_dir(folder)
            .map(|entries| entries.flatten().map(|entry| entry.path()).collect())
            .unwrap_or_default()
    };
    let root = std::env::temp_dir().join("iceoryx2");
    let mut left = Vec::new();
    for folder in [
        PathBuf::from("/dev/shm"),
        root.clone(),
        root.join("services"),
    ] {
        left.extend(entries(&folder).into_iter().filter(|path| ours(path)));
    }
    for node in entries(&root.join("nodes")) {
        if ours(&node) || entries(&node).iter().any(|path| ours(path)) {
            left.push(node);
        }
    }
    left
}

/// Removes every file of a rig id ([`rig_files_left`]): after a test that
/// runs its processes without the launcher, which is what cleans up.
pub fn remove_rig_files(rig_id: &str) {
    for path in rig_files_left(rig_id) {
        let _ = std::fs::remove_file(&path).or_else(|_| std::fs::remove_dir_all(&path));
    }
}

/// PIDs of running processes whose command line starts with the rig binary
/// `binary` (e.g. `controller-proc`) and whose handover (`--run FILE`)
/// belongs to rig `rig_id`.
pub fn pids_of(binary: &str, rig_id: &str) -> Vec<i32> {
    let mut pids = Vec::new();
    let Ok(entries) = std::fs::read_dir("/proc") else {
        return pids;
    };
    for entry in entries.flatten() {
        let Ok(pid) = entry.file_name().to_string_lossy().parse::<i32>() else {
            continue;
        };
        let Ok(cmdline) = std::fs::read(entry.path().join("cmdline")) else {
            continue;
        };
        let args: Vec<String> = cmdline
            .split(|byte| *byte == 0)
            .map(|arg| String::from_utf8_lossy(arg).into_owned())
            .collect();
        let is_binary = args
            .first()
            .is_some_and(|program| program.ends_with(&format!("/{binary}")));
        let has_id = args.windows(2).any(|pair| {
            pair[0] == "--run"
                && std::fs::read_to_string(&pair[1]).is_ok_and(|handover| {
                    handover
                        .lines()
                        .any(|line| line == format!("rig_id = \"{rig_id}\""))
                })
        });
        if is_binary && has_id {
            pids.push(pid);
        }
    }
    pids
}
