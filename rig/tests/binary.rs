//! Smoke test of the built `rig` binary; it also makes `cargo test
//! --workspace` build the binary that the integration tests in `tests/` run.

use std::process::Command;

#[test]
fn help_lists_the_subcommands() {
    let output = Command::new(env!("CARGO_BIN_EXE_rig"))
        .arg("--help")
        .output()
        .expect("run rig");
    assert!(output.status.success());
    let help = String::from_utf8_lossy(&output.stdout);
    for command in ["sim", "compare", "report"] {
        assert!(help.contains(command), "{help}");
    }
}
