//! The `rig` crate: scenario files, the in-process closed loop, telemetry,
//! metrics, comparisons and figures, and the benchmark (`bench`). The `rig`
//! binary (`src/main.rs`, with its `cli/` and `command/`) is the
//! command-line shell around it; `chain-bench` is the shell of
//! `bench::chain`.

#![warn(missing_docs)]

pub mod bench;
pub mod compare;
pub mod launch;
pub mod metrics;
pub mod plot;
pub mod rerun;
pub mod resolve;
pub mod run;
pub mod sim;
pub mod telemetry;

pub use rig_scenario::Scenario;
pub use sim::{Simulation, TickRecord};

/// An error and its causes as one line, `outer: cause: …`
/// ([`rig_ipc::process::error_line`], for an anyhow chain).
pub fn error_line(error: &anyhow::Error) -> String {
    rig_ipc::process::error_line(error.as_ref())
}

#[cfg(test)]
mod tests {
    #[derive(Debug, thiserror::Error)]
    #[error("cannot read {path}: {source}")]
    struct Read {
        path: &'static str,
        #[source]
        source: std::io::Error,
    }

    #[test]
    fn error_line_prints_each_cause_once() {
        let io = std::io::Error::new(std::io::ErrorKind::NotFound, "no such file");
        let error = anyhow::Error::new(Read {
            path: "a.toml",
            source: io,
        });
        assert_eq!(
            super::error_line(&error),
            "cannot read a.toml: no such file"
        );
        let error = error.context("loading the scenario");
        assert_eq!(
            super::error_line(&error),
            "loading the scenario: cannot read a.toml: no such file"
        );
        // A cause that only appears inside the message is still printed.
        let io = std::io::Error::new(std::io::ErrorKind::TimedOut, "timed out");
        let error = anyhow::Error::new(io).context("timed out waiting for the viewer; retry");
        assert_eq!(
            super::error_line(&error),
            "timed out waiting for the viewer; retry: timed out"
        );
    }
}
