//! What the pydronecan cross-checks share: finding the interpreter, failing
//! (never skipping) when pydronecan is missing, and running a script of
//! theirs that prints one JSON object per line.

use std::path::PathBuf;
use std::process::Command;

use serde_json::Value;

const DEFAULT_PYTHON: &str = "/var/tmp/quadrig-venv/bin/python";
const INSTALL_HINT: &str = "create the venv with `python3 -m venv /var/tmp/quadrig-venv && \
     /var/tmp/quadrig-venv/bin/pip install dronecan==1.0.27 python-can`, or point \
     QUADRIG_PYTHON at an interpreter that has both";

/// `$QUADRIG_PYTHON`, else the test venv's interpreter.
pub fn python() -> PathBuf {
    std::env::var_os("QUADRIG_PYTHON")
        .map(PathBuf::from)
        .unwrap_or_else(|| PathBuf::from(DEFAULT_PYTHON))
}

/// Fails (never skips) when the interpreter or pydronecan is missing.
pub fn require_pydronecan() -> PathBuf {
    let python = python();
    let output = Command::new(&python)
        .args(["-c", "import dronecan, can"])
        .output()
        .unwrap_or_else(|error| {
            panic!(
                "cannot run the Python interpreter {}: {error}; {INSTALL_HINT}",
                python.display()
            )
        });
    assert!(
        output.status.success(),
        "{} cannot import dronecan and python-can:\n{}\n{INSTALL_HINT}",
        python.display(),
        String::from_utf8_lossy(&output.stderr)
    );
    python
}

/// Runs `tests/<script>` with `args` and parses its JSON lines.
pub fn run_script(script: &str, args: &[&str]) -> Vec<Value> {
    let python = require_pydronecan();
    let path = PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("tests")
        .join(script);
    let output = Command::new(&python)
        .arg(&path)
        .args(args)
        .output()
        .expect("run the pydronecan script");
    assert!(
        output.status.success(),
        "pydronecan script {script} {args:?} failed:\n{}",
        String::from_utf8_lossy(&output.stderr)
    );
    String::from_utf8(output.stdout)
        .expect("UTF-8 output")
        .lines()
        .map(|line| serde_json::from_str(line).unwrap_or_else(|e| panic!("{e}: {line}")))
        .collect()
}
