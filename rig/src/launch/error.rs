//! Why `rig run` failed ([`LaunchError`]) and the exit code each failure
//! maps to.

use std::path::{Path, PathBuf};
use std::process::ExitStatus;

use rig_ipc::handover::HandoverError;
use rig_ipc::ipc;
use rig_msgs::BadCode;

use super::{Diagnosis, Stall};
use crate::rerun::{RecordSummary, RecorderError};
use crate::resolve::ResolveError;

/// Why `rig run` failed.
#[derive(Debug, thiserror::Error)]
pub enum LaunchError {
    /// The command line or the scenario could not be resolved.
    #[error(transparent)]
    Resolve(#[from] ResolveError),
    /// The stop signals could not be caught.
    #[error(transparent)]
    Signals(#[from] rig_ipc::signals::SignalError),
    /// An iceoryx2 operation of the launcher failed.
    #[error(transparent)]
    Ipc(#[from] ipc::IpcError),
    /// Live iceoryx2 nodes already exist under this rig id.
    #[error(
        "rig id `{rig_id}` is in use: {alive} live iceoryx2 node(s) under prefix {prefix} (another `rig run --rig-id {rig_id}`?)"
    )]
    RigInUse {
        /// The rig id (`--rig-id`).
        rig_id: String,
        /// Number of live nodes found.
        alive: usize,
        /// The rig id's iceoryx2 prefix, `rig_<id>.`.
        prefix: String,
    },
    /// Another launcher holds this rig id's lock.
    #[error(
        "rig id `{rig_id}` is in use: another launcher holds its lock @{name} (another `rig run --rig-id {rig_id}`?)"
    )]
    RigLocked {
        /// The rig id (`--rig-id`).
        rig_id: String,
        /// The lock's abstract socket name ([`rig_lock_name`]).
        name: String,
    },
    /// The ESC calibration file is unreadable, malformed or does not cover
    /// every motor.
    #[error(transparent)]
    Calibration(#[from] esc_bridge::calibration::CalibrationError),
    /// Real ESCs (`--no-esc-sim`) with a mode or period they cannot run in;
    /// the text says what is needed.
    #[error("--no-esc-sim (real ESCs) {0}")]
    RealEscs(&'static str),
    /// The rig id's lock could not be taken for another reason than
    /// another launcher holding it.
    #[error("cannot lock rig id `{rig_id}` with the abstract socket @{name}: {source}")]
    Lock {
        /// The rig id (`--rig-id`).
        rig_id: String,
        /// The lock's abstract socket name ([`rig_lock_name`]).
        name: String,
        /// The I/O error.
        #[source]
        source: std::io::Error,
    },
    /// A child process could not be started.
    #[error("cannot start {process} ({path}): {source}")]
    Spawn {
        /// Its name (`plant-proc`, …, `esc-sim`).
        process: &'static str,
        /// The binary.
        path: PathBuf,
        /// The I/O error.
        #[source]
        source: std::io::Error,
    },
    /// Processes did not report ready within the ready timeout.
    #[error("{missing} did not report ready within {waited_s} s")]
    NotReady {
        /// The processes that had not, comma-separated.
        missing: String,
        /// The ready timeout, s.
        waited_s: u64,
    },
    /// A process reported ready with a configuration hash other than the
    /// launcher's.
    #[error("{process} resolved another configuration (hash {theirs:016x}, launcher {ours:016x})")]
    ConfigMismatch {
        /// The process.
        process: &'static str,
        /// The hash it reported.
        theirs: u64,
        /// The launcher's hash.
        ours: u64,
    },
    /// Lockstep: a message of a tick never reached the recorder (a later one
    /// came first).
    #[error(
        "recorder: messages out of order at tick {tick} (plant {}, disturbance {}, command {}, ESC {}): lockstep must deliver every tick",
        ticks[0], ticks[1], ticks[2], ticks[3]
    )]
    OutOfOrder {
        /// The tick the recorder expected next.
        tick: u64,
        /// The tick of the oldest pending plant state, disturbance, command
        /// and ESC feedback.
        ticks: [u64; 4],
    },
    /// Streaming the run to Rerun failed (its message starts `Rerun: `).
    #[error(transparent)]
    Rerun(RecorderError),
    /// `esc-sim` exited, or did not start listening within the ready timeout.
    #[error("esc-sim on {interface} {failure}{}", log_suffix(last_line))]
    EmulatorStart {
        /// The CAN interface it was started on.
        interface: String,
        /// How it failed.
        failure: EmulatorStartFailure,
        /// The last non-empty line of its log (`logs/esc-sim.log`), if any.
        last_line: Option<String>,
    },
    /// A process reported a failure before the run started.
    #[error("{process} failed before the run started{}", log_suffix(last_line))]
    FailedBeforeStart {
        /// The process.
        process: &'static str,
        /// The last non-empty line of its log (`logs/<process>.log`), if any.
        last_line: Option<String>,
    },
    /// A process exited before the run started.
    #[error("{process} {exit} before the run started{}", log_suffix(last_line))]
    ExitedBeforeStart {
        /// The process.
        process: &'static str,
        /// How it ended (`exited with status 2`, `was killed by signal 9`).
        exit: String,
        /// The last non-empty line of its log (`logs/<process>.log`), if any.
        last_line: Option<String>,
    },
    /// A health report carried an unknown process code.
    #[error("malformed health report: {0}")]
    MalformedHealth(#[source] BadCode),
    /// A process's health report carried an unknown state code.
    #[error("malformed health report from {process}: {source}")]
    MalformedHealthFrom {
        /// The process that sent it.
        process: &'static str,
        /// The bad code.
        #[source]
        source: BadCode,
    },
    /// Every tick was recorded, but processes did not report done in time.
    #[error("every tick was recorded, but {missing} did not report done within {waited_ms} ms")]
    NotDone {
        /// The processes that had not, comma-separated.
        missing: String,
        /// How long the launcher waited after the last tick, ms.
        waited_ms: u128,
    },
    /// A process died or reported a failure during the run: the diagnosis
    /// names the culprit and the tick.
    #[error("{0}")]
    RunFailed(Box<Diagnosis>),
    /// The chain stopped advancing without anyone reporting why.
    #[error("{0}")]
    Stalled(Box<Stall>),
    /// The run failed and the ESC emulator had exited during it.
    #[error(
        "{run}; esc-sim exited during the run ({status}){}",
        log_suffix(last_line)
    )]
    EmulatorDied {
        /// The run's own failure.
        run: Box<LaunchError>,
        /// How `esc-sim` exited.
        status: ExitStatus,
        /// The last non-empty line of its log (`logs/esc-sim.log`), if any.
        last_line: Option<String>,
    },
    /// SIGINT, SIGTERM or SIGHUP reached the launcher: the processes were
    /// stopped and the files finished.
    #[error(
        "interrupted by {} at tick {tick}; processes stopped, files finished{}",
        rig_ipc::signals::name(*signal),
        recorded_suffix(rerun)
    )]
    Interrupted {
        /// Ticks recorded by then (0 before the start): the telemetry and
        /// the recording end with tick `tick - 1`.
        tick: u64,
        /// The signal.
        signal: i32,
        /// What reached the Rerun recording (runs with `--rerun`).
        rerun: Option<RecordSummary>,
    },
    /// Creating an output folder, or writing an output file, failed.
    #[error("cannot write {path}: {source}")]
    Output {
        /// The folder or file.
        path: PathBuf,
        /// The I/O (or JSON serialisation) error.
        #[source]
        source: std::io::Error,
    },
    /// A process's setup could not be built from the scenario (a field out of
    /// range).
    #[error("the scenario cannot be built: {0}")]
    Build(#[from] rig_msgs::InvalidField),
    /// The emulated ESCs' setup was rejected.
    #[error("the emulated ESCs: {0}")]
    EmulatorSetup(#[from] esc_bridge::setup::EmulatorSetupError),
    /// A process's handover (`logs/<process>.run.toml`) could not be written.
    #[error("cannot hand {process} its run: {source}")]
    Handover {
        /// The process.
        process: &'static str,
        /// The handover error.
        #[source]
        source: HandoverError,
    },
}

/// Why `esc-sim` did not come up.
#[derive(Debug)]
pub enum EmulatorStartFailure {
    /// It exited.
    Exited(ExitStatus),
    /// It did not print its ready line within this many seconds.
    NotListening {
        /// The ready timeout, s.
        waited_s: u64,
    },
}

impl std::fmt::Display for EmulatorStartFailure {
    fn fmt(&self, formatter: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Self::Exited(status) => write!(formatter, "exited ({status})"),
            Self::NotListening { waited_s } => {
                write!(formatter, "did not start listening within {waited_s} s")
            }
        }
    }
}

/// `; N ticks recorded to Rerun, M dropped`, or nothing without `--rerun`.
fn recorded_suffix(rerun: &Option<RecordSummary>) -> String {
    rerun
        .as_ref()
        .map(|summary| {
            format!(
                "; {} ticks recorded to Rerun, {} dropped",
                summary.ticks_sent, summary.dropped_ticks
            )
        })
        .unwrap_or_default()
}

/// `: <the last line of its log>`, or nothing when the log is empty.
fn log_suffix(last_line: &Option<String>) -> String {
    last_line
        .as_ref()
        .map(|line| format!(": {line}"))
        .unwrap_or_default()
}

impl LaunchError {
    /// A failure of the run itself (not of its input, output or start-up
    /// requests): what an exited emulator is worth adding to.
    pub(super) fn is_run_failure(&self) -> bool {
        matches!(
            self,
            Self::OutOfOrder { .. }
                | Self::Rerun(_)
                | Self::FailedBeforeStart { .. }
                | Self::ExitedBeforeStart { .. }
                | Self::MalformedHealth(_)
                | Self::MalformedHealthFrom { .. }
                | Self::NotDone { .. }
                | Self::RunFailed(_)
                | Self::Stalled(_)
        )
    }

    /// Exit code of `rig run`: 2 bad input, 3 output, 4 run failure, 130
    /// SIGINT (Ctrl-C), 143 SIGTERM.
    pub fn exit_code(&self) -> u8 {
        match self {
            Self::Resolve(_)
            | Self::Build(_)
            | Self::EmulatorSetup(_)
            | Self::RealEscs(_)
            | Self::Calibration(_) => 2,
            Self::Output { .. }
            | Self::Handover { .. }
            | Self::Rerun(RecorderError::File(_) | RecorderError::CreateFolder { .. }) => 3,
            // 128 + the signal, as a shell reports a process it killed.
            Self::Interrupted { signal, .. } if *signal == libc::SIGTERM => 143,
            Self::Interrupted { .. } => 130,
            _ => 4,
        }
    }
}

pub(super) fn rerun_failed(error: RecorderError) -> LaunchError {
    LaunchError::Rerun(error)
}

pub(super) fn output_error(path: &Path) -> impl FnOnce(std::io::Error) -> LaunchError + '_ {
    move |source| LaunchError::Output {
        path: path.to_path_buf(),
        source,
    }
}
