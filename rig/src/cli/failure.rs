//! [`Failure`]: an error on its way out of `rig`, with the exit code it
//! maps to, and the mapping of each library error to its code.

use rig::bench::BenchError;
use rig::compare::CompareError;
use rig::launch::LaunchError;
use rig::run::RunError;

use super::exit_code::{INPUT, INTERRUPTED, OUTPUT, RUN_FAILED, TERMINATED};

/// A failure with the exit code it maps to.
pub struct Failure {
    /// The process's exit code (one of [`super::exit_code`]).
    pub code: u8,
    /// What went wrong, printed as one `error:` line.
    pub error: anyhow::Error,
}

impl Failure {
    /// Bad input ([`INPUT`]).
    pub fn input(error: impl Into<anyhow::Error>) -> Self {
        Self {
            code: INPUT,
            error: error.into(),
        }
    }

    /// An output that could not be written ([`OUTPUT`]).
    pub fn output(error: impl Into<anyhow::Error>) -> Self {
        Self {
            code: OUTPUT,
            error: error.into(),
        }
    }

    /// An in-process run: an invalid scenario is input, an unwritable
    /// output is output, a stale input is a failed run.
    pub fn run(error: RunError) -> Self {
        let code = match error {
            RunError::Invalid(_) => INPUT,
            RunError::Output { .. } => OUTPUT,
            RunError::Stale(_) => RUN_FAILED,
        };
        Self {
            code,
            error: error.into(),
        }
    }

    /// A comparison: a controller's run as [`Failure::run`], named by its
    /// controller; the table, the figure or the recording as output.
    pub fn compare(error: CompareError) -> Self {
        match error {
            CompareError::Run { controller, source } => {
                let mut failure = Self::run(source);
                failure.error = failure.error.context(format!("controller {controller}"));
                failure
            }
            CompareError::Output { .. } | CompareError::Rerun { .. } => Self::output(error),
        }
    }

    /// `rig run`: the launcher picks the code itself, one of [`INPUT`],
    /// [`OUTPUT`], [`RUN_FAILED`], [`INTERRUPTED`] and [`TERMINATED`].
    pub fn launch(error: LaunchError) -> Self {
        let code = error.exit_code();
        debug_assert!(
            [INPUT, OUTPUT, RUN_FAILED, INTERRUPTED, TERMINATED].contains(&code),
            "exit code {code} is not one of cli::exit_code"
        );
        Self {
            code,
            error: error.into(),
        }
    }

    /// `rig bench`: the scenario is input; the recordings, `bench.json` and
    /// starting `chain-bench` are output; a measurement that failed or gave
    /// no figure, or whose CPU-bound jobs or pinning could not start, is a
    /// failed run.
    pub fn bench(error: BenchError) -> Self {
        let code = match error {
            BenchError::Scenario(_) | BenchError::Invalid(_) => INPUT,
            BenchError::Rerun(_)
            | BenchError::ChainStart { .. }
            | BenchError::ChainWait { .. }
            | BenchError::Write(_)
            | BenchError::Json(_) => OUTPUT,
            BenchError::Stale(_)
            | BenchError::Launch(_)
            | BenchError::RecordedTicks { .. }
            | BenchError::ChainRole { .. }
            | BenchError::ChainReport { .. }
            | BenchError::ChainNoRate { .. }
            | BenchError::BusyJob(_)
            | BenchError::Affinity(_)
            | BenchError::TimerPanicked
            | BenchError::TimerBaseline(_)
            | BenchError::SoakTooShort { .. }
            | BenchError::MemoryGrew { .. }
            | BenchError::LoopAllocations { .. } => RUN_FAILED,
        };
        Self {
            code,
            error: error.into(),
        }
    }
}
