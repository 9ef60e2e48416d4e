//! [`BenchError`]: why `rig bench` stopped. Each message is the one the
//! bench has always printed; `rig` maps the variants to exit codes.

use std::io;
use std::path::PathBuf;

use plant_proc::StaleInput;
use rig_ipc::realtime::RealtimeError;
use rig_msgs::InvalidField;

use crate::launch::LaunchError;
use crate::rerun::RecorderError;
use rig_scenario::ScenarioError;

/// Why a benchmark failed.
#[derive(Debug, thiserror::Error)]
pub enum BenchError {
    /// The scenario file could not be read, parsed or validated.
    #[error(transparent)]
    Scenario(#[from] ScenarioError),
    /// The scenario at the bench's duration is invalid, or its models
    /// cannot be built.
    #[error(transparent)]
    Invalid(#[from] InvalidField),
    /// The in-process loop found a stale input.
    #[error("{0}")]
    Stale(StaleInput),
    /// A four-process run failed. Only the launcher's own message is
    /// printed, not its causes.
    #[error("{0}")]
    Launch(Box<LaunchError>),
    /// A Rerun recording could not be opened, fed or flushed.
    #[error(transparent)]
    Rerun(#[from] RecorderError),
    /// A recorded run sent fewer ticks to Rerun than it ran.
    #[error("the recorded bench run sent {sent} of {expected} ticks to Rerun")]
    RecordedTicks {
        /// Ticks the recorder sent.
        sent: u64,
        /// Ticks the run had.
        expected: u64,
    },
    /// A CPU-bound job of the contention measurement could not start.
    #[error("cannot start a CPU-bound job for the contention measurement: {0}")]
    BusyJob(#[source] io::Error),
    /// The CPUs this process may run on could not be read (for
    /// `--rig-cpu` in the contention measurement).
    #[error("cannot read this process's CPU affinity: {0}")]
    Affinity(#[source] io::Error),
    /// The `chain-bench` binary could not be started.
    #[error("cannot start {}: {source}", binary.display())]
    ChainStart {
        /// The binary the bench tried to start.
        binary: PathBuf,
        /// Why it did not start.
        #[source]
        source: io::Error,
    },
    /// Waiting for a `chain-bench` role failed.
    #[error("chain-bench: {source}")]
    ChainWait {
        /// Why the wait failed.
        #[source]
        source: io::Error,
    },
    /// A `chain-bench` role exited unsuccessfully (or was killed after the
    /// bench's deadline).
    #[error("chain-bench {transport} role {index} failed")]
    ChainRole {
        /// `iceoryx2` or `udp`.
        transport: &'static str,
        /// 0 plant, 1 disturbance, 2 controller, 3 ESC.
        index: usize,
    },
    /// The plant role's report is not JSON.
    #[error("chain-bench {transport}: bad report `{stdout}`: {source}")]
    ChainReport {
        /// `iceoryx2` or `udp`.
        transport: &'static str,
        /// What the plant printed.
        stdout: String,
        /// Why it did not parse.
        #[source]
        source: serde_json::Error,
    },
    /// The plant role's report has no `ticks_per_s`.
    #[error("chain-bench {transport}: no ticks_per_s in `{stdout}`")]
    ChainNoRate {
        /// `iceoryx2` or `udp`.
        transport: &'static str,
        /// What the plant printed.
        stdout: String,
    },
    /// The thread that measures the timer baseline panicked.
    #[error("the timer baseline thread panicked")]
    TimerPanicked,
    /// The timer baseline could not be measured (its own message only).
    #[error("timer baseline: {0}")]
    TimerBaseline(RealtimeError),
    /// The memory soak had too few samples after its warm-up to judge.
    #[error(
        "soak: {process} has {samples} RSS sample(s) after the {warm_up_ticks}-tick warm-up; run more ticks (--soak-ticks)"
    )]
    SoakTooShort {
        /// The process.
        process: &'static str,
        /// Its samples after the warm-up.
        samples: u64,
        /// The warm-up, ticks.
        warm_up_ticks: u64,
    },
    /// A process's resident memory grew during the soak.
    #[error(
        "soak: {process}'s RSS spread by {spread_kib} KiB over {ticks} ticks after the warm-up (allowed {tolerance_kib} KiB): a leak"
    )]
    MemoryGrew {
        /// The process.
        process: &'static str,
        /// Largest minus smallest RSS after the warm-up, KiB.
        spread_kib: u64,
        /// The allowed spread, KiB.
        tolerance_kib: u64,
        /// Ticks of the soak.
        ticks: u64,
    },
    /// A process's tick loop allocated during the soak.
    #[error("soak: {process}'s tick loop allocated {allocations} time(s)")]
    LoopAllocations {
        /// The process.
        process: &'static str,
        /// Allocations after tick 100.
        allocations: u64,
    },
    /// The output folder or `bench.json` could not be written.
    #[error(transparent)]
    Write(#[from] io::Error),
    /// The report could not be serialised.
    #[error(transparent)]
    Json(#[from] serde_json::Error),
}
