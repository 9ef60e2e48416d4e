//! The `rig bench` side of the tick chain: starts the four `chain-bench`
//! roles as processes and reads the plant's report.

use std::path::PathBuf;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use crate::bench::BenchError;

/// Runs the four roles of `chain-bench` and returns the plant's ticks/s.
/// The binary is looked for next to the running executable, then on
/// `PATH`.
pub(in crate::bench) fn chain(
    transport: &'static str,
    id: u16,
    ticks: u64,
    spin_us: u64,
) -> Result<f64, BenchError> {
    let binary = std::env::current_exe()
        .ok()
        .and_then(|exe| exe.parent().map(|dir| dir.join("chain-bench")))
        .unwrap_or_else(|| PathBuf::from("chain-bench"));
    let mut children = Vec::new();
    for role in ["plant", "disturbance", "controller", "esc"] {
        let child = Command::new(&binary)
            .args([
                "--role",
                role,
                "--transport",
                transport,
                "--id",
                &id.to_string(),
            ])
            .args([
                "--ticks",
                &ticks.to_string(),
                "--spin-us",
                &spin_us.to_string(),
            ])
            .stdout(Stdio::piped())
            .stderr(Stdio::inherit())
            .spawn()
            .map_err(|source| BenchError::ChainStart {
                binary: binary.clone(),
                source,
            })?;
        children.push(child);
    }
    let deadline = Instant::now() + Duration::from_secs(120);
    let mut plant_output = None;
    for (index, mut child) in children.into_iter().enumerate() {
        loop {
            if let Ok(Some(_)) = child.try_wait() {
                break;
            }
            if Instant::now() > deadline {
                let _ = child.kill();
                break;
            }
            std::thread::sleep(Duration::from_millis(5));
        }
        let output = child
            .wait_with_output()
            .map_err(|source| BenchError::ChainWait { source })?;
        if !output.status.success() {
            return Err(BenchError::ChainRole { transport, index });
        }
        if index == 0 {
            plant_output = Some(output.stdout);
        }
    }
    let stdout = String::from_utf8_lossy(plant_output.as_deref().unwrap_or_default()).into_owned();
    let report: serde_json::Value =
        serde_json::from_str(stdout.trim()).map_err(|source| BenchError::ChainReport {
            transport,
            stdout: stdout.clone(),
            source,
        })?;
    report["ticks_per_s"]
        .as_f64()
        .ok_or(BenchError::ChainNoRate { transport, stdout })
}
