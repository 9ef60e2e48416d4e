//! `rig run`: the multi-process rig.
//!
//! The launcher takes the rig id's lock (the abstract Unix socket
//! `@quadrig-launcher-<id>`, held for the whole run and released by
//! the kernel however the launcher ends, `kill -9` included, so two
//! launchers started at the same instant cannot both pass the in-use check),
//! cleans what crashed runs of this rig id left behind, opens
//! every service, spawns `plant-proc`, `disturbance-proc`,
//! `controller-proc` and `esc-bridge` (each in its own process group, so a
//! Ctrl-C reaches only the launcher, which then stops them in order), waits
//! (bounded) until all four report ready with the launcher's configuration
//! hash, starts them, and records every tick's four messages into the same
//! `telemetry.csv` and `metrics.json` that `rig sim` writes, plus
//! `timing.json`.
//!
//! Never hang: the launcher polls its children, their health reports and
//! the recorder's progress every millisecond; a child that dies, a process
//! that reports a missing input, or a chain that stops advancing ends the
//! run with a diagnosis naming the culprit and the tick. Remaining children
//! are told to stop, killed after a grace period, and always reaped (an
//! unreaped zombie would keep its iceoryx2 node alive).
//!
//! With `--can IFACE` the ESC bridge drives DroneCAN ESCs on that interface,
//! and unless told otherwise the launcher first starts `esc-sim` there (the
//! emulated ESCs), waits until it is listening, and stops it (SIGTERM, then
//! SIGKILL) after the four processes.

mod children;
mod diagnosis;
mod lock;
mod recorder;
mod report;
mod supervise;

use std::path::{Path, PathBuf};
use std::process::ExitStatus;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;

use iceoryx2::node::NodeState;
use iceoryx2::prelude::*;
pub use lock::rig_lock_name;
pub use report::{EscLinkJson, LatencyJson, ProcessTimingJson, RunTiming};
use rig_ipc::ipc::{self, RigNode, SUBSCRIBER_BUFFER, Transport};
use rig_msgs::{BadCode, Health, ProcessRole, RecorderProgress, RunControl, RunMode, services};
use serde::Serialize;

use crate::metrics::RunMetrics;
use crate::rerun::{RecorderError, RerunRecorder};
use crate::resolve::{CanArgs, ResolveError, RunArgs};
use rig_ipc::handover::HandoverError;

pub use children::sibling_binary;
use children::{spawn, start_emulator, stop_and_reap, surface_warnings};
pub use diagnosis::{Diagnosis, Stall};
use lock::lock_rig;
use recorder::Recorder;
use supervise::supervise;

/// How long the four processes (and `esc-sim`) get by default to connect
/// and report ready (`rig run --ready-timeout-s`). It must stay below the
/// processes' own wait for the start ([`rig_ipc::shell::START_TIMEOUT`]).
pub const READY_TIMEOUT: Duration = Duration::from_secs(10);

pub(super) static INTERRUPTED: AtomicBool = AtomicBool::new(false);

pub(super) extern "C" fn on_interrupt(_signal: libc::c_int) {
    INTERRUPTED.store(true, Ordering::SeqCst);
}

pub(super) fn install_interrupt_handler() {
    // SAFETY: the handler only stores to an atomic, which is
    // async-signal-safe; `signal` with a valid function pointer is sound.
    unsafe {
        libc::signal(
            libc::SIGINT,
            on_interrupt as *const () as libc::sighandler_t,
        );
        libc::signal(
            libc::SIGTERM,
            on_interrupt as *const () as libc::sighandler_t,
        );
    }
}

/// Why `rig run` failed.
#[derive(Debug, thiserror::Error)]
pub enum LaunchError {
    /// The command line or the scenario could not be resolved.
    #[error(transparent)]
    Resolve(#[from] ResolveError),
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
    /// Streaming the run to Rerun failed.
    #[error("recording to Rerun: {0}")]
    Rerun(#[source] RecorderError),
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
    RunFailed(Diagnosis),
    /// The chain stopped advancing without anyone reporting why.
    #[error("{0}")]
    Stalled(Stall),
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
    /// SIGINT or SIGTERM reached the launcher: the processes were stopped and
    /// the files flushed.
    #[error("interrupted at tick {tick}; processes stopped, files flushed")]
    Interrupted {
        /// Ticks recorded by then (0 before the start).
        tick: u64,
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
    fn is_run_failure(&self) -> bool {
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

    /// Exit code of `rig run`: 2 bad input, 3 output, 4 run failure, 130 Ctrl-C.
    pub fn exit_code(&self) -> u8 {
        match self {
            Self::Resolve(_)
            | Self::Build(_)
            | Self::EmulatorSetup(_)
            | Self::RealEscs(_)
            | Self::Calibration(_) => 2,
            Self::Output { .. } | Self::Handover { .. } => 3,
            Self::Interrupted { .. } => 130,
            _ => 4,
        }
    }
}

/// Result of a finished run.
pub struct RunOutcome {
    /// The run's scores (what `metrics.json` holds).
    pub metrics: RunMetrics,
    /// The run's timing (what `timing.json` holds).
    pub timing: RunTiming,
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

/// Options of `rig run` beyond the per-process ones.
pub struct LaunchOptions<'a> {
    /// The run's command-line options; `launch` resolves them.
    pub args: &'a RunArgs,
    /// Folder for `metrics.json`, `timing.json`, `telemetry.csv` and `logs/`
    /// (each process's log and handover), created if missing.
    pub out_dir: &'a Path,
    /// Write `telemetry.csv` (metrics and timing are always written).
    pub telemetry: bool,
    /// Called with the number of recorded ticks as the run progresses.
    pub progress: Option<&'a mut dyn FnMut(u64)>,
    /// ESCs on CAN instead of the simulated bank.
    pub can: Option<&'a CanLaunch>,
    /// How long the processes get to report ready ([`READY_TIMEOUT`]).
    pub ready_timeout: Duration,
    /// Streams every recorded tick to Rerun (finished by the launcher; its
    /// summary lands in `timing.json` → `rerun`).
    pub rerun: Option<RerunRecorder>,
}

/// `rig run --can IFACE` and what goes with it.
#[derive(Clone, Debug)]
pub struct CanLaunch {
    /// Passed to `esc-bridge` (`can.can` is the interface; always set).
    pub can: CanArgs,
    /// Start `esc-sim` on the interface (false: real ESCs are on the bus).
    pub emulator: bool,
    /// `esc-sim --status-rate-hz` (realtime telemetry rate per ESC).
    pub status_rate_hz: u32,
    /// Without the emulator: the ESCs on the bus are emulators started
    /// outside the launcher, so a slowed clock (`--period-us` above 1000)
    /// is allowed; real ESCs refuse it.
    pub emulated_escs: bool,
}

/// Launches, runs and reaps the four processes.
pub fn launch(options: LaunchOptions<'_>) -> Result<RunOutcome, LaunchError> {
    let run = options.args.resolve()?;
    if let Some(can) = options.can.filter(|can| !can.emulator) {
        // Real motors keep their own clock: lockstep would wait every tick
        // for telemetry of motors that never waited for the simulation, and
        // a slowed run would stretch the bridge's NodeStatus (1 s) and
        // arming (0.1 s) periods past what real nodes accept.
        match run.plan.mode {
            RunMode::Lockstep => {
                return Err(LaunchError::RealEscs(
                    "needs --mode realtime: real motors run on their own clock, not in lockstep with the simulation",
                ));
            }
            RunMode::Realtime
                if run.plan.period_ns != rig_msgs::TICK_PERIOD_NS && !can.emulated_escs =>
            {
                return Err(LaunchError::RealEscs(
                    "needs --period-us 1000: real ESCs run in real time, and expect NodeStatus every second and arming every 0.1 s (emulated ESCs started on the same slowed clock: --emulated-escs)",
                ));
            }
            RunMode::Realtime => {}
        }
    }
    // Read once (the calibration file among it), handed to the bridge whole.
    let can_setup = options
        .can
        .map(|can| can.can.to_setup())
        .transpose()?
        .flatten();
    // The bridge's spool-up before tick 0 (realtime on CAN): its length,
    // from the same resolved setup the bridge gets.
    let spool_up_sim_us = can_setup
        .as_ref()
        .and_then(|can| run.scenario.esc_setup(Some(can.clone())).spool_up())
        .map(|timing| timing.total_us);
    let config = ipc::rig_config(&run.plan.rig_id)?;
    // Held until this function returns, after every child is reaped.
    let _rig_lock = lock_rig(&run.plan.rig_id)?;
    // Dropped before the lock, after every node and port of the launcher:
    // whichever way the launch ends, nothing of the rig stays behind.
    let _leftovers = Leftovers(&run.plan.rig_id);
    match ipc::cleanup_dead_nodes(&config) {
        Ok(0) => {}
        Ok(cleaned) => eprintln!(
            "rig: removed {cleaned} dead iceoryx2 node(s) left by an earlier run of rig id `{}`",
            run.plan.rig_id
        ),
        // The files go below, once no live node is found.
        Err(error) => eprintln!(
            "rig: iceoryx2 could not clean a dead node of rig id `{}` ({error}): removing its files",
            run.plan.rig_id
        ),
    }
    let mut alive = 0;
    Node::<Transport>::list(&config, |state| {
        if let NodeState::Alive(_) = state {
            alive += 1;
        }
        CallbackProgression::Continue
    })
    .map_err(|source| ipc::IpcError::ListNodes { source })?;
    if alive > 0 {
        return Err(LaunchError::RigInUse {
            rig_id: run.plan.rig_id.clone(),
            alive,
            prefix: ipc::rig_prefix(&run.plan.rig_id),
        });
    }
    // Nothing of the rig runs: what a process killed mid-creation left
    // (a service no one could open again) goes before the first node.
    match ipc::remove_leftovers(&run.plan.rig_id) {
        Ok(0) => {}
        Ok(removed) => eprintln!(
            "rig: removed {removed} file(s) left in shared memory by an earlier run of rig id `{}`",
            run.plan.rig_id
        ),
        // Another user's file, say: a clash shows when the node is made.
        Err(error) => eprintln!("rig: warning: {error}"),
    }

    std::fs::create_dir_all(options.out_dir).map_err(output_error(options.out_dir))?;
    let logs_dir = options.out_dir.join("logs");
    std::fs::create_dir_all(&logs_dir).map_err(output_error(&logs_dir))?;

    let node = RigNode::new(&run.plan.rig_id, ProcessRole::Launcher)?;
    // Its node made the domain's world-writable node counter: the rig's
    // other processes are this user's.
    if let Err(error) = ipc::restrict_to_owner(&run.plan.rig_id) {
        eprintln!("rig: warning: {error}");
    }
    let mut recorder = Recorder::new(&node)?;
    let health = node.subscriber::<Health>(services::HEALTH, SUBSCRIBER_BUFFER)?;
    let control = node.publisher::<RunControl>(services::RUN_CONTROL)?;
    let progress_out = node.publisher::<RecorderProgress>(services::RECORDER_PROGRESS)?;
    let inbox = node.inbox(ProcessRole::Launcher)?;
    let wakers = ProcessRole::PROCESSES
        .iter()
        .map(|role| node.waker(*role))
        .collect::<Result<Vec<_>, _>>()?;

    install_interrupt_handler();
    let can = options.can.cloned();
    let interface = can.as_ref().and_then(|can| can.can.can.clone());
    let mut emulator = match (&can, &interface) {
        (Some(can), Some(interface)) if can.emulator => Some(start_emulator(
            &run,
            can,
            interface,
            &logs_dir,
            options.ready_timeout,
        )?),
        _ => None,
    };
    let mut processes = Vec::with_capacity(4);
    for role in ProcessRole::PROCESSES {
        match spawn(role, &run, can_setup.clone(), &logs_dir) {
            Ok(process) => processes.push(process),
            Err(error) => {
                stop_and_reap(&control, &wakers, &mut processes, 0);
                if let Some(emulator) = emulator.as_mut() {
                    emulator.stop();
                }
                return Err(error);
            }
        }
    }

    let options_out_dir = options.out_dir.to_path_buf();
    let result = supervise(
        &run,
        &mut recorder,
        &health,
        &control,
        &progress_out,
        &inbox,
        &wakers,
        &mut processes,
        options,
        spool_up_sim_us,
    );
    let last_tick = recorder.next_tick;
    stop_and_reap(&control, &wakers, &mut processes, last_tick);
    let mut result = result;
    if let Some(emulator) = emulator.as_mut() {
        // Exited on its own before being stopped: part of the diagnosis.
        emulator.poll_exit();
        let died = emulator
            .exit
            .map(|status| (status, emulator.last_log_line()));
        emulator.stop();
        if let Some((status, last_line)) = died {
            result = result.map_err(|error| match error.is_run_failure() {
                true => LaunchError::EmulatorDied {
                    run: Box::new(error),
                    status,
                    last_line,
                },
                false => error,
            });
        }
    }
    if let (Ok(outcome), Some(interface)) = (result.as_mut(), &interface)
        && let Some(link) = outcome.timing.esc_link.as_mut()
    {
        link.interface = interface.clone();
    }
    if let Ok(outcome) = &result {
        write_json(&options_out_dir.join("timing.json"), &outcome.timing)?;
    }
    surface_warnings(&processes);
    result
}

/// On drop, [`ipc::remove_leftovers`] of the rig id: killed children
/// leave dead nodes behind, and every run the domain's node counter; both
/// go now rather than stay until the next run of this id (or for ever).
struct Leftovers<'a>(&'a str);

impl Drop for Leftovers<'_> {
    fn drop(&mut self) {
        if let Err(error) = ipc::remove_leftovers(self.0) {
            eprintln!("rig: warning: cleaning up the rig's shared memory: {error}");
        }
    }
}

pub(super) fn write_json(path: &Path, value: &impl Serialize) -> Result<(), LaunchError> {
    let json = serde_json::to_string_pretty(value).map_err(|error| LaunchError::Output {
        path: path.to_path_buf(),
        source: std::io::Error::other(error),
    })?;
    std::fs::write(path, format!("{json}\n")).map_err(output_error(path))
}
