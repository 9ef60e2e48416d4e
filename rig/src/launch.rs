//! `rig run`: the multi-process rig.
//!
//! The launcher takes the rig id's lock (an `flock` on
//! `/dev/shm/quadrig-launcher-<id>.lock`, held for the whole run and released by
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

use std::collections::VecDeque;
use std::fs::File;
use std::io::BufWriter;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitStatus, Stdio};
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use iceoryx2::node::NodeState;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;
use rig_ipc::ipc::{self, RigNode, SUBSCRIBER_BUFFER, Transport};
use rig_ipc::realtime::monotonic_now_ns;
use rig_msgs::{
    Disturbance, EscFeedback, FailureKind, Health, MotorCommand, PlantState, ProcessRole,
    ProcessState, RecorderProgress, RunCommand, RunControl, RunMode, Stamp, Stamped, TimingReport,
    services,
};
use serde::Serialize;

use crate::metrics::{MetricsAccumulator, RunMetrics};
use crate::process::{CanArgs, ResolveError, ResolvedRun, RunArgs};
use crate::rerun::{RecordSummary, RecorderError, RerunRecorder};
use crate::sim::{TickRecord, build_disturbance};
use crate::telemetry::TelemetryWriter;

/// How long the four processes (and `esc-sim`) get by default to connect
/// and report ready (`rig run --ready-timeout-s`). It must stay below the
/// processes' own wait for the start ([`crate::process::START_TIMEOUT`]).
pub const READY_TIMEOUT: Duration = Duration::from_secs(10);

/// Realtime: tick 0 is released this long after the start message, so every
/// process is waiting when it comes.
const REALTIME_START_DELAY: Duration = Duration::from_millis(50);

/// How long stopped children get to exit before they are killed.
const STOP_GRACE: Duration = Duration::from_millis(500);

/// The recorder publishes its progress every this many ticks.
const PROGRESS_EVERY_TICKS: u64 = 32;

static INTERRUPTED: AtomicBool = AtomicBool::new(false);

extern "C" fn on_interrupt(_signal: libc::c_int) {
    INTERRUPTED.store(true, Ordering::SeqCst);
}

fn install_interrupt_handler() {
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
    #[error(transparent)]
    Resolve(#[from] ResolveError),
    #[error(transparent)]
    Ipc(#[from] ipc::IpcError),
    #[error(
        "rig id `{rig_id}` is in use: {alive} live iceoryx2 node(s) under prefix {prefix} (another `rig run --rig-id {rig_id}`?)"
    )]
    RigInUse {
        rig_id: String,
        alive: usize,
        prefix: String,
    },
    #[error(
        "rig id `{rig_id}` is in use: another launcher holds {} (another `rig run --rig-id {rig_id}`?)",
        path.display()
    )]
    RigLocked { rig_id: String, path: PathBuf },
    #[error("--no-esc-sim (real ESCs) {0}")]
    RealEscs(&'static str),
    #[error("cannot lock rig id `{rig_id}` with {}: {source}", path.display())]
    Lock {
        rig_id: String,
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    #[error("cannot start {process} ({path}): {source}")]
    Spawn {
        process: &'static str,
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    #[error("{missing} did not report ready within {waited_s} s")]
    NotReady { missing: String, waited_s: u64 },
    #[error("{process} resolved another configuration (hash {theirs:016x}, launcher {ours:016x})")]
    ConfigMismatch {
        process: &'static str,
        theirs: u64,
        ours: u64,
    },
    #[error("{0}")]
    Failed(String),
    #[error("interrupted at tick {tick}; processes stopped, files flushed")]
    Interrupted { tick: u64 },
    #[error("cannot write {path}: {source}")]
    Output {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    #[error("the scenario cannot be built: {0}")]
    Build(#[from] rig_msgs::InvalidField),
}

impl LaunchError {
    /// Exit code of `rig run`: 2 bad input, 3 output, 4 run failure, 130 Ctrl-C.
    pub fn exit_code(&self) -> u8 {
        match self {
            Self::Resolve(_) | Self::Build(_) | Self::RealEscs(_) => 2,
            Self::Output { .. } => 3,
            Self::Interrupted { .. } => 130,
            _ => 4,
        }
    }
}

/// One spawned process.
struct Process {
    role: ProcessRole,
    child: Child,
    exit: Option<ExitStatus>,
    health: Option<Health>,
    log: PathBuf,
}

impl Process {
    fn poll_exit(&mut self) {
        if self.exit.is_none()
            && let Ok(Some(status)) = self.child.try_wait()
        {
            self.exit = Some(status);
        }
    }

    fn state(&self) -> Option<ProcessState> {
        self.health
            .and_then(|health| ProcessState::from_code(health.state).ok())
    }

    fn describe_exit(&self) -> String {
        use std::os::unix::process::ExitStatusExt;
        match self.exit {
            Some(status) => match (status.code(), status.signal()) {
                (Some(code), _) => format!("exited with status {code}"),
                (None, Some(signal)) => format!("was killed by signal {signal}"),
                _ => "exited".to_string(),
            },
            None => "is running".to_string(),
        }
    }

    fn last_log_line(&self) -> Option<String> {
        last_log_line(&self.log)
    }
}

/// Everything that ends up in `timing.json`.
#[derive(Debug, Serialize)]
pub struct RunTiming {
    pub mode: &'static str,
    pub ticks: u64,
    pub wall_s: f64,
    pub ticks_per_s: f64,
    /// Simulated time over wall time, as run.
    pub real_time_factor: f64,
    /// Realtime: wall-clock µs between tick releases (`--period-us`; 1000
    /// is real time). Absent in lockstep.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub period_us: Option<u64>,
    /// Samples lost between the processes and the recorder (realtime only;
    /// lockstep applies backpressure and loses nothing).
    pub recorder_dropped_ticks: u64,
    pub processes: Vec<ProcessTimingJson>,
    /// The CAN link's counters at the last recorded tick (runs with `--can`).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub esc_link: Option<EscLinkJson>,
    /// Ticks sent to Rerun and dropped on the way (runs with `--rerun`;
    /// drops only in realtime, where the recorder never waits).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub rerun: Option<RecordSummary>,
}

/// [`rig_msgs::EscLinkStats`] in `timing.json`, with the interface's name.
#[derive(Debug, Serialize)]
pub struct EscLinkJson {
    pub interface: String,
    #[serde(flatten)]
    pub counters: rig_msgs::EscLinkStats,
}

#[derive(Debug, Serialize)]
pub struct LatencyJson {
    pub p50_us: f64,
    pub p99_us: f64,
    pub p999_us: f64,
    pub max_us: f64,
    pub mean_us: f64,
}

#[derive(Debug, Serialize)]
pub struct ProcessTimingJson {
    pub process: &'static str,
    pub ticks: u64,
    pub misses: u64,
    pub grace_misses: u64,
    /// First tick that missed its deadline (null: none).
    pub first_miss_tick: Option<u64>,
    /// Heap allocations inside the process's tick loop (contract: 0).
    pub loop_allocations: u64,
    /// Realtime: wake-up minus release; lockstep: time blocked on the chain.
    pub lateness: LatencyJson,
    /// From input received to output sent.
    pub execution: LatencyJson,
}

fn latency_json(report: &rig_msgs::LatencyReport) -> LatencyJson {
    LatencyJson {
        p50_us: report.p50_us,
        p99_us: report.p99_us,
        p999_us: report.p999_us,
        max_us: report.max_us,
        mean_us: report.mean_us,
    }
}

/// Result of a finished run.
pub struct RunOutcome {
    pub metrics: RunMetrics,
    pub timing: RunTiming,
}

/// Per-topic queues that pair the four messages of each tick.
struct Recorder {
    plant: Subscriber<Transport, PlantState, ()>,
    disturbance: Subscriber<Transport, Disturbance, ()>,
    command: Subscriber<Transport, MotorCommand, ()>,
    esc: Subscriber<Transport, EscFeedback, ()>,
    queues: (
        VecDeque<PlantState>,
        VecDeque<Disturbance>,
        VecDeque<MotorCommand>,
        VecDeque<EscFeedback>,
    ),
    next_tick: u64,
    dropped_ticks: u64,
    /// Newest tick received per topic (plant, disturbance, command, ESC).
    last_seen: [Option<u64>; 4],
}

fn drain<T: core::fmt::Debug + ZeroCopySend + Copy + Stamped + 'static>(
    subscriber: &Subscriber<Transport, T, ()>,
    queue: &mut VecDeque<T>,
    last_seen: &mut Option<u64>,
    what: &str,
) -> Result<(), ipc::IpcError> {
    while let Some(sample) = ipc::receive(subscriber, what)? {
        *last_seen = Some(sample.stamp().tick);
        queue.push_back(sample);
    }
    Ok(())
}

impl Recorder {
    fn new(node: &RigNode) -> Result<Self, ipc::IpcError> {
        let capacity = 2 * SUBSCRIBER_BUFFER;
        Ok(Self {
            plant: node.subscriber(services::PLANT_STATE, SUBSCRIBER_BUFFER)?,
            disturbance: node.subscriber(services::DISTURBANCE, SUBSCRIBER_BUFFER)?,
            command: node.subscriber(services::MOTOR_COMMAND, SUBSCRIBER_BUFFER)?,
            esc: node.subscriber(services::ESC_FEEDBACK, SUBSCRIBER_BUFFER)?,
            queues: (
                VecDeque::with_capacity(capacity),
                VecDeque::with_capacity(capacity),
                VecDeque::with_capacity(capacity),
                VecDeque::with_capacity(capacity),
            ),
            next_tick: 0,
            dropped_ticks: 0,
            last_seen: [None; 4],
        })
    }

    /// Moves everything received into the queues and returns every tick
    /// that is now complete, in order.
    fn collect(
        &mut self,
        mode: RunMode,
        complete: &mut Vec<TickRecord>,
    ) -> Result<(), LaunchError> {
        let seen = &mut self.last_seen;
        drain(&self.plant, &mut self.queues.0, &mut seen[0], "plant state")?;
        drain(
            &self.disturbance,
            &mut self.queues.1,
            &mut seen[1],
            "disturbance",
        )?;
        drain(
            &self.command,
            &mut self.queues.2,
            &mut seen[2],
            "motor command",
        )?;
        drain(&self.esc, &mut self.queues.3, &mut seen[3], "ESC feedback")?;
        loop {
            let (plant, disturbance, command, esc) = &mut self.queues;
            // Drop anything older than the tick being assembled (realtime
            // leftovers after a gap).
            let next = self.next_tick;
            while plant.front().is_some_and(|m| m.stamp.tick < next) {
                plant.pop_front();
            }
            while disturbance.front().is_some_and(|m| m.stamp.tick < next) {
                disturbance.pop_front();
            }
            while command.front().is_some_and(|m| m.stamp.tick < next) {
                command.pop_front();
            }
            while esc.front().is_some_and(|m| m.stamp.tick < next) {
                esc.pop_front();
            }
            let (Some(p), Some(d), Some(c), Some(e)) = (
                plant.front(),
                disturbance.front(),
                command.front(),
                esc.front(),
            ) else {
                return Ok(());
            };
            let ticks = [p.stamp.tick, d.stamp.tick, c.stamp.tick, e.stamp.tick];
            if ticks.iter().all(|tick| *tick == next) {
                complete.push(TickRecord {
                    plant: *p,
                    disturbance: *d,
                    command: *c,
                    esc: *e,
                });
                plant.pop_front();
                disturbance.pop_front();
                command.pop_front();
                esc.pop_front();
                self.next_tick += 1;
                continue;
            }
            match mode {
                RunMode::Lockstep => {
                    return Err(LaunchError::Failed(format!(
                        "recorder: messages out of order at tick {next} (plant {}, disturbance {}, command {}, ESC {}): \
                         lockstep must deliver every tick",
                        ticks[0], ticks[1], ticks[2], ticks[3]
                    )));
                }
                RunMode::Realtime => {
                    // A sample of this tick was lost (queue overflow): skip it.
                    self.dropped_ticks += 1;
                    self.next_tick += 1;
                }
            }
        }
    }

    /// Newest tick of each topic received (for diagnosis).
    fn last_ticks(&self) -> [Option<u64>; 4] {
        self.last_seen
    }
}

fn rerun_failed(error: RecorderError) -> LaunchError {
    LaunchError::Failed(format!("recording to Rerun: {error}"))
}

fn sibling_binary(name: &str) -> PathBuf {
    std::env::current_exe()
        .ok()
        .and_then(|exe| exe.parent().map(Path::to_path_buf))
        .unwrap_or_else(|| PathBuf::from("."))
        .join(name)
}

fn binary_path(role: ProcessRole) -> PathBuf {
    sibling_binary(role.name())
}

fn output_error(path: &Path) -> impl FnOnce(std::io::Error) -> LaunchError + '_ {
    move |source| LaunchError::Output {
        path: path.to_path_buf(),
        source,
    }
}

/// Options of `rig run` beyond the per-process ones.
pub struct LaunchOptions<'a> {
    pub args: &'a RunArgs,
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
}

/// The running `esc-sim`.
struct Emulator {
    child: Child,
    log: PathBuf,
    exit: Option<ExitStatus>,
}

impl Emulator {
    fn poll_exit(&mut self) {
        if self.exit.is_none()
            && let Ok(Some(status)) = self.child.try_wait()
        {
            self.exit = Some(status);
        }
    }

    fn last_log_line(&self) -> Option<String> {
        last_log_line(&self.log)
    }

    /// SIGTERM, a grace period, SIGKILL; always reaped.
    fn stop(&mut self) {
        self.poll_exit();
        if self.exit.is_none() {
            if let Ok(pid) = i32::try_from(self.child.id()) {
                // SAFETY: sending a signal to our own child's pid.
                unsafe {
                    libc::kill(pid, libc::SIGTERM);
                }
            }
            let deadline = Instant::now() + STOP_GRACE;
            while Instant::now() < deadline && self.exit.is_none() {
                std::thread::sleep(Duration::from_millis(2));
                self.poll_exit();
            }
            if self.exit.is_none() {
                let _ = self.child.kill();
            }
        }
        if let Ok(status) = self.child.wait() {
            self.exit.get_or_insert(status);
        }
    }
}

/// Starts `esc-sim` and waits until it listens on the interface.
fn start_emulator(
    run: &ResolvedRun,
    args: &RunArgs,
    can: &CanLaunch,
    interface: &str,
    logs_dir: &Path,
    ready_timeout: Duration,
) -> Result<Emulator, LaunchError> {
    let log = logs_dir.join("esc-sim.log");
    let args_out = vec![
        args.scenario.display().to_string(),
        "--can".to_string(),
        interface.to_string(),
        "--mode".to_string(),
        run.mode.name().to_string(),
        "--status-rate-hz".to_string(),
        can.status_rate_hz.to_string(),
        "--period-us".to_string(),
        (run.period_ns / 1000).to_string(),
    ];
    let child = spawn_child("esc-sim", &sibling_binary("esc-sim"), &args_out, &log)?;
    let mut emulator = Emulator {
        child,
        log,
        exit: None,
    };
    let deadline = Instant::now() + ready_timeout;
    loop {
        let text = std::fs::read_to_string(&emulator.log).unwrap_or_default();
        if text.lines().any(|line| line.starts_with("esc-sim: ready")) {
            return Ok(emulator);
        }
        emulator.poll_exit();
        let failed = emulator.exit.is_some() || Instant::now() >= deadline;
        if failed || INTERRUPTED.load(Ordering::SeqCst) {
            let what = match emulator.exit {
                Some(status) => format!("exited ({status})"),
                None => format!(
                    "did not start listening within {} s",
                    ready_timeout.as_secs()
                ),
            };
            let detail = emulator
                .last_log_line()
                .map(|line| format!(": {line}"))
                .unwrap_or_default();
            emulator.stop();
            return Err(LaunchError::Failed(format!(
                "esc-sim on {interface} {what}{detail}"
            )));
        }
        std::thread::sleep(Duration::from_millis(5));
    }
}

/// The lock file of rig `rig_id`. Deliberately outside the rig's
/// `rig_<id>_` prefix, so clearing a rig's shared-memory files (after a
/// crash, by hand) cannot unlink the lock of a run that is still going.
pub fn rig_lock_path(rig_id: &str) -> PathBuf {
    PathBuf::from(format!("/dev/shm/quadrig-launcher-{rig_id}.lock"))
}

/// Takes rig `rig_id`'s lock without waiting; held while the file lives.
///
/// The file is never removed by the launcher: unlinking a lock file lets a
/// third launcher lock a new file while a second still holds the old one.
/// It is opened read-only when it exists (`flock` needs no write access,
/// so a lock file another user created still works).
fn lock_rig(rig_id: &str) -> Result<File, LaunchError> {
    use std::os::fd::AsRawFd;
    let path = rig_lock_path(rig_id);
    let lock_error = |source| LaunchError::Lock {
        rig_id: rig_id.to_string(),
        path: path.clone(),
        source,
    };
    let file = File::open(&path)
        .or_else(|_| {
            std::fs::OpenOptions::new()
                .create(true)
                .truncate(false)
                .write(true)
                .open(&path)
        })
        .map_err(lock_error)?;
    // SAFETY: flock on a descriptor owned by `file`, which outlives the call.
    if unsafe { libc::flock(file.as_raw_fd(), libc::LOCK_EX | libc::LOCK_NB) } != 0 {
        let error = std::io::Error::last_os_error();
        if error.raw_os_error() == Some(libc::EWOULDBLOCK) {
            return Err(LaunchError::RigLocked {
                rig_id: rig_id.to_string(),
                path,
            });
        }
        return Err(lock_error(error));
    }
    Ok(file)
}

/// Launches, runs and reaps the four processes.
pub fn launch(options: LaunchOptions<'_>) -> Result<RunOutcome, LaunchError> {
    let run = options.args.resolve()?;
    if options.can.is_some_and(|can| !can.emulator) {
        // Real motors keep their own clock: lockstep would wait every tick
        // for telemetry of motors that never waited for the simulation, and
        // a slowed run would stretch the bridge's NodeStatus (1 s) and
        // arming (0.1 s) periods past what real nodes accept.
        match run.mode {
            RunMode::Lockstep => {
                return Err(LaunchError::RealEscs(
                    "needs --mode realtime: real motors run on their own clock, not in lockstep with the simulation",
                ));
            }
            RunMode::Realtime if run.period_ns != rig_msgs::TICK_PERIOD_NS => {
                return Err(LaunchError::RealEscs(
                    "needs --period-us 1000: real ESCs run in real time, and expect NodeStatus every second and arming every 0.1 s",
                ));
            }
            RunMode::Realtime => {}
        }
    }
    let config = ipc::rig_config(&run.rig_id)?;
    // Held until this function returns, after every child is reaped.
    let _rig_lock = lock_rig(&run.rig_id)?;
    let cleaned = ipc::cleanup_dead_nodes(&config)?;
    if cleaned > 0 {
        eprintln!(
            "rig: removed {cleaned} dead iceoryx2 node(s) left by an earlier run of rig id `{}`",
            run.rig_id
        );
    }
    let mut alive = 0;
    Node::<Transport>::list(&config, |state| {
        if let NodeState::Alive(_) = state {
            alive += 1;
        }
        CallbackProgression::Continue
    })
    .map_err(|error| ipc::IpcError {
        action: "list nodes".to_string(),
        detail: format!("{error:?}"),
    })?;
    if alive > 0 {
        return Err(LaunchError::RigInUse {
            rig_id: run.rig_id.clone(),
            alive,
            prefix: ipc::rig_prefix(&run.rig_id),
        });
    }

    std::fs::create_dir_all(options.out_dir).map_err(output_error(options.out_dir))?;
    let logs_dir = options.out_dir.join("logs");
    std::fs::create_dir_all(&logs_dir).map_err(output_error(&logs_dir))?;

    let node = RigNode::new(&run.rig_id, ProcessRole::Launcher)?;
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
            options.args,
            can,
            interface,
            &logs_dir,
            options.ready_timeout,
        )?),
        _ => None,
    };
    let mut processes = Vec::with_capacity(4);
    for role in ProcessRole::PROCESSES {
        let extra = match (&can, role) {
            (Some(can), ProcessRole::EscBridge) => can.can.to_child_args(),
            _ => Vec::new(),
        };
        match spawn(role, options.args, &extra, &logs_dir) {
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
    );
    let last_tick = recorder.next_tick;
    stop_and_reap(&control, &wakers, &mut processes, last_tick);
    let mut result = result;
    if let Some(emulator) = emulator.as_mut() {
        // Exited on its own before being stopped: part of the diagnosis.
        emulator.poll_exit();
        let died = emulator.exit.map(|status| {
            format!(
                "; esc-sim exited during the run ({status}){}",
                emulator
                    .last_log_line()
                    .map(|line| format!(": {line}"))
                    .unwrap_or_default()
            )
        });
        emulator.stop();
        if let (Some(died), Err(LaunchError::Failed(message))) = (died, result.as_mut()) {
            message.push_str(&died);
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
    drop((recorder, health, control, progress_out, inbox, wakers, node));
    // Killed children leave dead nodes behind; clean them now rather than at
    // the next run of this id.
    if let Err(error) = ipc::cleanup_dead_nodes(&config) {
        eprintln!("rig: warning: cleaning up dead iceoryx2 nodes: {error}");
    }
    result
}

/// Warnings go to each process's log; the user sees the first few of each
/// here (refused real-time requests, deadline misses) and where the rest are.
fn surface_warnings(processes: &[Process]) {
    const SHOWN: usize = 3;
    for process in processes {
        let Ok(text) = std::fs::read_to_string(&process.log) else {
            continue;
        };
        let warnings: Vec<&str> = text
            .lines()
            .filter(|line| line.contains("warning:"))
            .collect();
        for line in warnings.iter().take(SHOWN) {
            eprintln!("{line}");
        }
        if warnings.len() > SHOWN {
            eprintln!(
                "{}: {} more warnings in {}",
                process.role.name(),
                warnings.len() - SHOWN,
                process.log.display()
            );
        }
    }
}

fn spawn(
    role: ProcessRole,
    args: &RunArgs,
    extra: &[String],
    logs_dir: &Path,
) -> Result<Process, LaunchError> {
    let log = logs_dir.join(format!("{}.log", role.name()));
    let mut child_args = args.to_child_args(role);
    child_args.extend_from_slice(extra);
    let child = spawn_child(role.name(), &binary_path(role), &child_args, &log)?;
    Ok(Process {
        role,
        child,
        exit: None,
        health: None,
        log,
    })
}

/// Starts a child in its own process group (a Ctrl-C reaches only the
/// launcher), stderr to `log`, killed by the kernel if the launcher dies.
fn spawn_child(
    name: &'static str,
    path: &Path,
    args: &[String],
    log: &Path,
) -> Result<Child, LaunchError> {
    use std::os::unix::process::CommandExt;
    let log_file = File::create(log).map_err(output_error(log))?;
    let mut command = Command::new(path);
    command
        .args(args)
        .stdin(Stdio::null())
        .stdout(Stdio::null())
        .stderr(Stdio::from(log_file))
        .process_group(0);
    // SAFETY: between fork and exec only prctl is called, which is
    // async-signal-safe. If the launcher dies (even by SIGKILL), the kernel
    // kills the child, so no orphan runs out its ticks alone.
    unsafe {
        command.pre_exec(|| {
            if libc::prctl(libc::PR_SET_PDEATHSIG, libc::SIGKILL) != 0 {
                return Err(std::io::Error::last_os_error());
            }
            Ok(())
        });
    }
    command.spawn().map_err(|source| LaunchError::Spawn {
        process: name,
        path: path.to_path_buf(),
        source,
    })
}

/// The last non-empty line a child wrote to its log.
fn last_log_line(log: &Path) -> Option<String> {
    let text = std::fs::read_to_string(log).ok()?;
    text.lines()
        .rev()
        .find(|line| !line.trim().is_empty())
        .map(str::to_string)
}

fn send_control(
    control: &iceoryx2::port::publisher::Publisher<Transport, RunControl, ()>,
    wakers: &[ipc::Waker],
    message: RunControl,
) -> Result<(), ipc::IpcError> {
    ipc::send(control, message, "run control")?;
    for waker in wakers {
        waker.wake()?;
    }
    Ok(())
}

/// Stops every child still running, kills what does not exit within the
/// grace period, and reaps all of them.
fn stop_and_reap(
    control: &iceoryx2::port::publisher::Publisher<Transport, RunControl, ()>,
    wakers: &[ipc::Waker],
    processes: &mut [Process],
    tick: u64,
) {
    for process in processes.iter_mut() {
        process.poll_exit();
    }
    if processes.iter().any(|process| process.exit.is_none()) {
        let stop = RunControl {
            stamp: Stamp::new(tick, tick),
            command: RunCommand::Stop as u32,
            ..Default::default()
        };
        if let Err(error) = send_control(control, wakers, stop) {
            eprintln!("rig: cannot send stop: {error}");
        }
        let deadline = Instant::now() + STOP_GRACE;
        while Instant::now() < deadline
            && processes.iter_mut().any(|process| {
                process.poll_exit();
                process.exit.is_none()
            })
        {
            std::thread::sleep(Duration::from_millis(2));
        }
    }
    for process in processes.iter_mut() {
        if process.exit.is_none() {
            let _ = process.child.kill();
        }
        if let Ok(status) = process.child.wait() {
            process.exit.get_or_insert(status);
        }
    }
}

#[allow(clippy::too_many_arguments)]
fn supervise(
    run: &ResolvedRun,
    recorder: &mut Recorder,
    health: &Subscriber<Transport, Health, ()>,
    control: &iceoryx2::port::publisher::Publisher<Transport, RunControl, ()>,
    progress_out: &iceoryx2::port::publisher::Publisher<Transport, RecorderProgress, ()>,
    inbox: &ipc::Inbox,
    wakers: &[ipc::Waker],
    processes: &mut [Process],
    mut options: LaunchOptions<'_>,
) -> Result<RunOutcome, LaunchError> {
    let ticks = run.scenario.ticks();

    // 1. Everyone ready with our configuration.
    let ready_deadline = Instant::now() + options.ready_timeout;
    loop {
        if INTERRUPTED.load(Ordering::SeqCst) {
            return Err(LaunchError::Interrupted { tick: 0 });
        }
        for process in processes.iter_mut() {
            process.poll_exit();
        }
        read_health(health, processes)?;
        if let Some(process) = processes
            .iter()
            .find(|process| reported_failure(process).is_some())
        {
            return Err(LaunchError::Failed(format!(
                "{} failed before the run started{}",
                process.role.name(),
                process
                    .last_log_line()
                    .map(|line| format!(": {line}"))
                    .unwrap_or_default()
            )));
        }
        for process in processes.iter_mut() {
            if let Some(report) = process.health
                && report.config_hash != run.config_hash
            {
                return Err(LaunchError::ConfigMismatch {
                    process: process.role.name(),
                    theirs: report.config_hash,
                    ours: run.config_hash,
                });
            }
            if process.exit.is_some() {
                return Err(LaunchError::Failed(format!(
                    "{} {} before the run started{}",
                    process.role.name(),
                    process.describe_exit(),
                    process
                        .last_log_line()
                        .map(|line| format!(": {line}"))
                        .unwrap_or_default()
                )));
            }
        }
        if processes
            .iter()
            .all(|process| process.state() == Some(ProcessState::Ready))
        {
            break;
        }
        if Instant::now() >= ready_deadline {
            let missing: Vec<&str> = processes
                .iter()
                .filter(|process| process.state() != Some(ProcessState::Ready))
                .map(|process| process.role.name())
                .collect();
            return Err(LaunchError::NotReady {
                missing: missing.join(", "),
                waited_s: options.ready_timeout.as_secs(),
            });
        }
        inbox.wait(Duration::from_millis(5))?;
    }

    // 2. Start.
    let start_monotonic_ns = match run.mode {
        RunMode::Lockstep => 0,
        RunMode::Realtime => monotonic_now_ns() + REALTIME_START_DELAY.as_nanos() as u64,
    };
    let started = Instant::now();
    send_control(
        control,
        wakers,
        RunControl {
            stamp: Stamp::new(0, 0),
            command: RunCommand::Start as u32,
            mode: run.mode as u32,
            config_hash: run.config_hash,
            ticks,
            start_monotonic_ns,
        },
    )?;

    // 3. Record.
    let telemetry_path = options.out_dir.join("telemetry.csv");
    let mut telemetry = if options.telemetry {
        let file = File::create(&telemetry_path).map_err(output_error(&telemetry_path))?;
        Some(
            TelemetryWriter::new(BufWriter::with_capacity(1 << 20, file))
                .map_err(output_error(&telemetry_path))?,
        )
    } else {
        None
    };
    let onset = build_disturbance(&run.scenario)?.onset_s();
    let mut metrics =
        MetricsAccumulator::new(&run.scenario, run.scenario.controller.kind.name(), onset);
    let mut complete = Vec::with_capacity(2 * SUBSCRIBER_BUFFER);
    let mut last_link: Option<rig_msgs::EscLinkStats> = None;
    let mut last_published_progress: Option<u64> = None;
    let stall_timeout = run.input_timeout + Duration::from_millis(500);
    let mut last_advance = Instant::now();
    let mut last_recorded = 0;
    let mut wall_s: Option<f64> = None;
    let mut all_recorded_at: Option<Instant> = None;
    let done_timeout = run.input_timeout + Duration::from_secs(1);
    loop {
        complete.clear();
        recorder.collect(run.mode, &mut complete)?;
        for record in &complete {
            if let Some(telemetry) = telemetry.as_mut() {
                telemetry
                    .write(record)
                    .map_err(output_error(&telemetry_path))?;
            }
            metrics.push(record);
            last_link = Some(record.esc.link);
            if let Some(rerun) = options.rerun.as_mut() {
                rerun.push(record).map_err(rerun_failed)?;
            }
        }
        let recorded = recorder.next_tick;
        if recorded > last_recorded {
            last_recorded = recorded;
            last_advance = Instant::now();
            if let Some(progress) = options.progress.as_mut() {
                progress(recorded);
            }
        }
        if recorded > 0 {
            let through = recorded - 1;
            let due = last_published_progress
                .is_none_or(|published| through >= published + PROGRESS_EVERY_TICKS);
            if due || recorded == ticks {
                ipc::send(
                    progress_out,
                    RecorderProgress {
                        stamp: Stamp::new(through, through),
                    },
                    "recorder progress",
                )?;
                wakers[0].wake()?;
                last_published_progress = Some(through);
            }
        }
        // Exits first, then health: a process that reported and exited in
        // between is then seen with its report, never as a crash.
        for process in processes.iter_mut() {
            process.poll_exit();
        }
        read_health(health, processes)?;
        if recorded >= ticks {
            wall_s.get_or_insert_with(|| started.elapsed().as_secs_f64());
            let finished_at = *all_recorded_at.get_or_insert_with(Instant::now);
            if processes
                .iter()
                .all(|process| process.state() == Some(ProcessState::Done))
            {
                break;
            }
            if finished_at.elapsed() > done_timeout {
                let missing: Vec<&str> = processes
                    .iter()
                    .filter(|process| process.state() != Some(ProcessState::Done))
                    .map(|process| process.role.name())
                    .collect();
                return Err(LaunchError::Failed(format!(
                    "every tick was recorded, but {} did not report done within {} ms",
                    missing.join(", "),
                    done_timeout.as_millis()
                )));
            }
        }
        if something_wrong(processes) {
            // Give the other processes a moment to report too: the first
            // report is often a downstream symptom, not the cause.
            let settle_until = Instant::now() + DIAGNOSIS_SETTLE;
            while Instant::now() < settle_until && !all_settled(processes) {
                inbox.wait(Duration::from_millis(2))?;
                for process in processes.iter_mut() {
                    process.poll_exit();
                }
                read_health(health, processes)?;
            }
            if let Some(writer) = telemetry.take() {
                let _ = writer.finish();
            }
            return Err(LaunchError::Failed(diagnose(
                processes, recorder, recorded, ticks,
            )));
        }
        if last_advance.elapsed() > stall_timeout && recorded < ticks {
            if let Some(writer) = telemetry.take() {
                let _ = writer.finish();
            }
            return Err(LaunchError::Failed(stall_report(
                processes,
                recorder,
                recorded,
                stall_timeout,
            )));
        }
        if INTERRUPTED.load(Ordering::SeqCst) {
            if let Some(writer) = telemetry.take() {
                writer.finish().map_err(output_error(&telemetry_path))?;
            }
            return Err(LaunchError::Interrupted { tick: recorded });
        }
        inbox.wait(Duration::from_millis(1))?;
    }
    let wall_s = wall_s.unwrap_or_else(|| started.elapsed().as_secs_f64());
    if let Some(writer) = telemetry.take() {
        writer.finish().map_err(output_error(&telemetry_path))?;
    }
    let rerun = options
        .rerun
        .take()
        .map(RerunRecorder::finish)
        .transpose()
        .map_err(rerun_failed)?;

    let metrics = metrics.finish();
    let metrics_path = options.out_dir.join("metrics.json");
    write_json(&metrics_path, &metrics)?;
    let timing = RunTiming {
        mode: run.mode.name(),
        ticks,
        wall_s,
        ticks_per_s: ticks as f64 / wall_s.max(1e-9),
        real_time_factor: ticks as f64 * rig_msgs::TICK_PERIOD_S / wall_s.max(1e-9),
        period_us: (run.mode == RunMode::Realtime).then_some(run.period_ns / 1000),
        recorder_dropped_ticks: recorder.dropped_ticks,
        rerun,
        processes: processes
            .iter()
            .map(|process| {
                let report: TimingReport = process
                    .health
                    .map(|health| health.timing)
                    .unwrap_or_default();
                ProcessTimingJson {
                    process: process.role.name(),
                    ticks: report.ticks,
                    misses: report.misses,
                    grace_misses: report.grace_misses,
                    first_miss_tick: (report.first_miss_tick != u64::MAX)
                        .then_some(report.first_miss_tick),
                    loop_allocations: report.loop_allocations,
                    lateness: latency_json(&report.lateness),
                    execution: latency_json(&report.execution),
                }
            })
            .collect(),
        esc_link: last_link
            .filter(|_| options.can.is_some())
            .map(|counters| EscLinkJson {
                interface: String::new(),
                counters,
            }),
    };
    // timing.json is written by `launch` once the ESC emulator is stopped.
    Ok(RunOutcome { metrics, timing })
}

fn write_json(path: &Path, value: &impl Serialize) -> Result<(), LaunchError> {
    let json = serde_json::to_string_pretty(value).map_err(|error| LaunchError::Output {
        path: path.to_path_buf(),
        source: std::io::Error::other(error),
    })?;
    std::fs::write(path, format!("{json}\n")).map_err(output_error(path))
}

fn read_health(
    health: &Subscriber<Transport, Health, ()>,
    processes: &mut [Process],
) -> Result<(), LaunchError> {
    while let Some(report) = ipc::receive(health, "health")? {
        let role = ProcessRole::from_code(report.process)
            .map_err(|error| LaunchError::Failed(format!("malformed health report: {error}")))?;
        ProcessState::from_code(report.state).map_err(|error| {
            LaunchError::Failed(format!(
                "malformed health report from {}: {error}",
                role.name()
            ))
        })?;
        if let Some(process) = processes.iter_mut().find(|process| process.role == role) {
            process.health = Some(report);
        }
    }
    Ok(())
}

/// A failure as a process reported it.
#[derive(Clone, Copy, Debug)]
struct ReportedFailure {
    kind: FailureKind,
    /// The producer whose input was missing, if that was the failure.
    peer: Option<ProcessRole>,
    tick: u64,
}

fn reported_failure(process: &Process) -> Option<ReportedFailure> {
    let health = process.health?;
    if ProcessState::from_code(health.state).ok()? != ProcessState::Failed {
        return None;
    }
    Some(ReportedFailure {
        kind: FailureKind::from_code(health.failure).unwrap_or(FailureKind::Transport),
        peer: ProcessRole::from_code(health.peer).ok(),
        tick: health.failed_tick,
    })
}

/// How long, after the first sign of trouble, other processes get to report.
const DIAGNOSIS_SETTLE: Duration = Duration::from_millis(300);

/// A child died before finishing, or a process reported a failure.
fn something_wrong(processes: &[Process]) -> bool {
    processes.iter().any(|process| {
        (process.exit.is_some() && process.state() != Some(ProcessState::Done))
            || reported_failure(process).is_some()
    })
}

/// Every process has exited or reported how it ended.
fn all_settled(processes: &[Process]) -> bool {
    processes.iter().all(|process| {
        process.exit.is_some()
            || matches!(
                process.state(),
                Some(ProcessState::Done | ProcessState::Failed | ProcessState::Stopped)
            )
    })
}

/// Names the culprit of a failed run.
///
/// A process that died without finishing is the culprit. Otherwise, of the
/// processes reporting a missing input, the blamed peer that does not itself
/// blame someone else is the root (a dead controller makes the ESC bridge
/// time out, which makes the plant time out: the controller is named).
fn diagnose(processes: &[Process], recorder: &Recorder, recorded: u64, ticks: u64) -> String {
    // Crashed: gone without saying how it ended (signal, panic, abort).
    let dead = processes.iter().find(|process| {
        process.exit.is_some()
            && !matches!(
                process.state(),
                Some(ProcessState::Done | ProcessState::Failed | ProcessState::Stopped)
            )
    });
    let failures: Vec<(&Process, ReportedFailure)> = processes
        .iter()
        .filter_map(|process| reported_failure(process).map(|failure| (process, failure)))
        .collect();
    let mut lines = Vec::new();
    if let Some(process) = dead {
        lines.push(format!(
            "{} {} at tick {} of {ticks}",
            process.role.name(),
            process.describe_exit(),
            recorded
        ));
    } else {
        let blamed: Vec<ProcessRole> = failures
            .iter()
            .filter_map(|(_, failure)| failure.peer)
            .collect();
        let root = blamed
            .iter()
            .find(|peer| {
                !failures
                    .iter()
                    .any(|(process, failure)| process.role == **peer && failure.peer.is_some())
            })
            .copied()
            .or_else(|| failures.first().map(|(process, _)| process.role));
        if let Some(root) = root {
            lines.push(format!(
                "{} stalled or failed at tick {recorded} of {ticks}",
                root.name()
            ));
        }
    }
    for (process, failure) in &failures {
        let detail = process
            .last_log_line()
            .unwrap_or_else(|| failure.kind.describe().to_string());
        let peer = failure
            .peer
            .map(|peer| format!(" (waiting for {})", peer.name()))
            .unwrap_or_default();
        let tick = failure.tick;
        lines.push(format!(
            "{} failed at tick {tick}{peer}: {detail}",
            process.role.name()
        ));
    }
    let [plant, disturbance, command, esc] = recorder.last_ticks();
    lines.push(format!(
        "last ticks seen: plant {}, disturbance {}, controller {}, ESC {}",
        show(plant),
        show(disturbance),
        show(command),
        show(esc)
    ));
    lines.join("; ")
}

fn show(tick: Option<u64>) -> String {
    tick.map_or("-".to_string(), |tick| tick.to_string())
}

fn stall_report(
    processes: &[Process],
    recorder: &Recorder,
    recorded: u64,
    timeout: Duration,
) -> String {
    let [plant, disturbance, command, esc] = recorder.last_ticks();
    let running: Vec<&str> = processes
        .iter()
        .filter(|process| process.exit.is_none())
        .map(|process| process.role.name())
        .collect();
    format!(
        "the tick chain stopped at tick {recorded} for {} ms with no process reporting why (running: {}); \
         last ticks seen: plant {}, disturbance {}, controller {}, ESC {}",
        timeout.as_millis(),
        running.join(", "),
        show(plant),
        show(disturbance),
        show(command),
        show(esc)
    )
}
