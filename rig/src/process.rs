//! The shell shared by the four rig processes (`plant-proc`,
//! `disturbance-proc`, `controller-proc`, `esc-bridge`) and the launcher.
//!
//! A process resolves its command line into a [`ResolvedRun`] (scenario,
//! mode, configuration hash) before it touches iceoryx2, connects, reports
//! `Ready` with its hash, waits (bounded) for the launcher's `Start` with the
//! same hash, runs its tick loop, and reports `Done` with its timing — or
//! `Failed` naming the peer it was waiting for, or `Stopped`.
//!
//! Every wait is bounded: inputs by the lockstep timeout or, in realtime,
//! by [`REALTIME_PEER_TIMEOUT`]; the start by [`START_TIMEOUT`]. A process
//! that waits never spins unboundedly: it may yield-poll for `spin_us`, then
//! blocks on its inbox in slices so it can notice a `Stop`.

use std::path::PathBuf;
use std::time::{Duration, Instant};

use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::ZeroCopySend;
use rig_ipc::ipc::{self, CHAIN_BUFFER, Inbox, IpcError, RigNode, Transport, Waker};
use rig_ipc::realtime::{
    self, MonitorVerdict, OverrunAction, RealtimeOptions, Release, TimingStats, TimingSummary,
};
use rig_msgs::{
    BadCode, FailureKind, Health, LatencyReport, ProcessRole, ProcessState, RunCommand, RunControl,
    RunMode, Stamp, Stamped, TickTiming, Timed, TimingReport, config_hash, services,
};

use crate::scenario::{ControllerChoice, Scenario, ScenarioError};

/// How long a process waits for the launcher's start after reporting ready.
pub const START_TIMEOUT: Duration = Duration::from_secs(30);

/// Realtime: an input missing this long means its producer died or stalled
/// (default of `--peer-timeout-ms`).
pub const REALTIME_PEER_TIMEOUT: Duration = Duration::from_millis(100);

/// Realtime: wall-clock period of real time, µs (default of `--period-us`).
pub const REALTIME_PERIOD_US: u64 = rig_msgs::TICK_PERIOD_NS / 1000;

/// Realtime: the plant's timer fires this long before each release and the
/// rest is spun, so timer wake-up lateness does not delay the tick (none
/// with `--spin-us 0`).
pub const PLANT_TIMER_MARGIN: Duration = Duration::from_micros(200);

/// Realtime: consumers stop sleeping this long before a tick's release and
/// poll until this long after it, so the plant's state reaches them without
/// an event wake-up. A timed sleep itself wakes 50–200 µs late on a VM
/// without SCHED_FIFO, hence the margin.
pub const REALTIME_EARLY_WAKE: Duration = Duration::from_micros(200);

/// Longest single block on the inbox, so a `Stop` is seen promptly even
/// when no producer notifies.
const WAIT_SLICE: Duration = Duration::from_millis(20);

/// How much longer than the launcher's own wait for the last report (the
/// input timeout plus 1 s) a finished process waits to be released.
const LINGER_MARGIN: Duration = Duration::from_secs(2);

/// `--mode` values.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum ModeArg {
    Lockstep,
    Realtime,
}

impl From<ModeArg> for RunMode {
    fn from(mode: ModeArg) -> Self {
        match mode {
            ModeArg::Lockstep => RunMode::Lockstep,
            ModeArg::Realtime => RunMode::Realtime,
        }
    }
}

/// Command-line options common to the launcher and the four processes.
#[derive(Clone, Debug, clap::Args)]
pub struct RunArgs {
    /// Scenario file (TOML).
    pub scenario: PathBuf,
    /// Rig instance id: processes of different ids never see each other.
    #[arg(long, default_value = "0")]
    pub rig_id: String,
    /// lockstep: as fast as possible, every tick waits for all inputs;
    /// realtime: tick k released at t0 + k·period (see `--period-us`).
    #[arg(long, value_enum, default_value = "lockstep")]
    pub mode: ModeArg,
    /// Realtime: wall-clock time between tick releases, µs (1000..=10000;
    /// the lateness histograms reach 10 ms).
    /// The simulated tick stays 1 ms: 1000 is real time, more runs the rig
    /// in slow motion with the same deadlines per tick (a real-time factor
    /// of 1000/period), for a machine that cannot hold 1 kHz, such as an
    /// emulated VM. Must be at most a fifth of `--peer-timeout-ms`, so a
    /// healthy peer is never taken for a stalled one.
    #[arg(long, default_value_t = REALTIME_PERIOD_US, value_parser = clap::value_parser!(u64).range(1000..=10_000))]
    pub period_us: u64,
    /// Attitude law override: adrc, ladrc, pid or pid-weak.
    #[arg(long)]
    pub controller: Option<ControllerChoice>,
    /// Seed override.
    #[arg(long)]
    pub seed: Option<u64>,
    /// Duration override, s (e.g. a 60 s realtime soak of a short scenario).
    #[arg(long)]
    pub duration_s: Option<f64>,
    /// Lockstep: wait this long for an input before declaring its producer
    /// stalled, ms (1..=600000).
    #[arg(long, default_value_t = 2000, value_parser = clap::value_parser!(u64).range(1..=600_000))]
    pub timeout_ms: u64,
    /// Realtime: wall time without a fresh input before its producer is
    /// declared dead or stalled, ms (10..=60000). Raise it only on machines
    /// that stall for longer (e.g. an emulated VM); the run still counts
    /// every miss.
    #[arg(long, default_value_t = REALTIME_PEER_TIMEOUT.as_millis() as u64, value_parser = clap::value_parser!(u64).range(10..=60_000))]
    pub peer_timeout_ms: u64,
    /// Yield-poll this long for an input before blocking on the inbox, µs
    /// (0..=1000). Trades CPU for latency: an event wake-up costs 20–40 µs
    /// on an idle machine, a hop found while yield-polling ~1 µs; 0 blocks
    /// at once.
    #[arg(long, default_value_t = 50, value_parser = clap::value_parser!(u64).range(0..=1000))]
    pub spin_us: u64,
    /// Realtime: request SCHED_FIFO at this priority (1..=99); refused → warning.
    #[arg(long, value_parser = clap::value_parser!(u8).range(1..=99))]
    pub sched_fifo: Option<u8>,
    /// Realtime: lock all memory (mlockall); refused → warning.
    #[arg(long)]
    pub lock_memory: bool,
    /// Realtime: pin the plant (the clock master) to this CPU; refused → warning.
    #[arg(long)]
    pub cpu: Option<usize>,
    /// Timer slack to request, ns (Linux default 50000).
    #[arg(long)]
    pub timer_slack_ns: Option<u64>,
    /// Realtime overrun policy: stop the run after this many deadline misses
    /// (after the grace window). Default: count and warn, never halt.
    #[arg(long, value_parser = clap::value_parser!(u64).range(1..))]
    pub halt_after_misses: Option<u64>,
    /// Realtime: misses in the first N ticks are counted apart and never
    /// acted on (cold caches, page faults at start-up).
    #[arg(long, default_value_t = 100)]
    pub grace_ticks: u64,
}

/// How the ESC side reaches its ESCs (`esc-bridge`, and `rig run` which
/// passes them on). Bench configuration, not part of the run's hash.
#[derive(Clone, Debug, clap::Args)]
pub struct CanArgs {
    /// Drive DroneCAN ESCs on this SocketCAN interface (can0 on the bench,
    /// vcan0 in tests) instead of the simulated ESC bank.
    #[arg(long, value_name = "IFACE")]
    pub can: Option<String>,
    /// Write every CAN frame sent and received to FILE (`candump -L` format).
    #[arg(long, value_name = "FILE", requires = "can")]
    pub can_log: Option<PathBuf>,
    /// ESC index (RawCommand slot, 0..=19) of each motor, in motor order 1..4
    /// (front-right, rear-left, front-left, rear-right).
    #[arg(long, default_value = "0,1,2,3", value_parser = parse_esc_map)]
    pub esc_map: esc_bridge::bridge::EscMap,
    /// The bridge's own DroneCAN node id (1..=127).
    #[arg(long, default_value_t = 10, value_parser = clap::value_parser!(u8).range(1..=127))]
    pub node_id: u8,
    /// Realtime: ESC telemetry older than this counts as stale, ms of
    /// simulated time (1..=60000; wall time at real time).
    #[arg(long, default_value_t = 30, value_parser = clap::value_parser!(u64).range(1..=60_000))]
    pub esc_stale_ms: u64,
    /// Realtime: an ESC silent this long is offline and the run stops, ms of
    /// simulated time (1..=60000). PX4 uses 1200 ms; the plant flies on these speeds, so
    /// the default is much shorter.
    #[arg(long, default_value_t = 250, value_parser = clap::value_parser!(u64).range(1..=60_000))]
    pub esc_offline_ms: u64,
}

fn parse_esc_map(text: &str) -> Result<esc_bridge::bridge::EscMap, String> {
    esc_bridge::bridge::EscMap::parse(text).map_err(|error| error.to_string())
}

impl CanArgs {
    /// The same options as arguments for `esc-bridge`.
    pub fn to_child_args(&self) -> Vec<String> {
        let Some(interface) = &self.can else {
            return Vec::new();
        };
        let mut args = vec![
            "--can".to_string(),
            interface.clone(),
            "--esc-map".to_string(),
            self.esc_map.to_string(),
            "--node-id".to_string(),
            self.node_id.to_string(),
            "--esc-stale-ms".to_string(),
            self.esc_stale_ms.to_string(),
            "--esc-offline-ms".to_string(),
            self.esc_offline_ms.to_string(),
        ];
        if let Some(log) = &self.can_log {
            args.extend(["--can-log".to_string(), log.display().to_string()]);
        }
        args
    }
}

/// Everything a process needs before it connects.
#[derive(Clone, Debug)]
pub struct ResolvedRun {
    pub scenario: Scenario,
    pub mode: RunMode,
    pub config_hash: u64,
    pub rig_id: String,
    pub input_timeout: Duration,
    /// Realtime: wall-clock ns between tick releases ([`TICK_PERIOD_NS`]
    /// at real time); lockstep: [`TICK_PERIOD_NS`], unused.
    ///
    /// [`TICK_PERIOD_NS`]: rig_msgs::TICK_PERIOD_NS
    pub period_ns: u64,
    pub spin: Duration,
    pub realtime: RealtimeOptions,
    pub overrun: OverrunAction,
    pub grace_ticks: u64,
}

/// Why a command line could not be resolved.
#[derive(Debug, thiserror::Error)]
pub enum ResolveError {
    #[error(transparent)]
    Scenario(#[from] ScenarioError),
    #[error("{0}")]
    RigId(ipc::InvalidRigId),
    #[error("cannot serialise the resolved scenario for its hash: {0}")]
    Hash(String),
    #[error(
        "--period-us {period_us}: applies to --mode realtime only (lockstep runs as fast as it can)"
    )]
    PeriodInLockstep { period_us: u64 },
    #[error(
        "--period-us {period_us} with --peer-timeout-ms {peer_timeout_ms}: the peer timeout must be at least 5 periods ({} ms), or a healthy peer between two ticks looks stalled",
        period_us.div_ceil(200)
    )]
    PeriodBeyondPeerTimeout {
        period_us: u64,
        peer_timeout_ms: u64,
    },
}

impl RunArgs {
    /// Loads and validates the scenario, applies the overrides and hashes
    /// the result, exactly the same way in every process.
    pub fn resolve(&self) -> Result<ResolvedRun, ResolveError> {
        ipc::validate_rig_id(&self.rig_id).map_err(ResolveError::RigId)?;
        let mut scenario = Scenario::load(&self.scenario)?;
        if let Some(seed) = self.seed {
            scenario.scenario.seed = seed;
        }
        if let Some(ControllerChoice(kind)) = self.controller {
            scenario.controller.kind = kind;
        }
        if let Some(duration_s) = self.duration_s {
            scenario.scenario.duration_s = duration_s;
            scenario.validate().map_err(|source| {
                ResolveError::Scenario(ScenarioError::Invalid {
                    path: self.scenario.clone(),
                    source,
                })
            })?;
        }
        let mode = RunMode::from(self.mode);
        let period_us = self.period_us;
        match mode {
            RunMode::Lockstep if period_us != REALTIME_PERIOD_US => {
                return Err(ResolveError::PeriodInLockstep { period_us });
            }
            RunMode::Realtime if self.peer_timeout_ms * 1000 < 5 * period_us => {
                return Err(ResolveError::PeriodBeyondPeerTimeout {
                    period_us,
                    peer_timeout_ms: self.peer_timeout_ms,
                });
            }
            _ => {}
        }
        let canonical =
            toml::to_string(&scenario).map_err(|error| ResolveError::Hash(error.to_string()))?;
        // The period is part of a realtime run's identity: a process paced
        // on another period would miss or idle through every tick. Real time
        // hashes as before the option existed.
        let period = match period_us {
            REALTIME_PERIOD_US => String::new(),
            _ => format!("period_us = {period_us}\n"),
        };
        let config_hash =
            config_hash(format!("{canonical}\nmode = {}\n{period}", mode.name()).as_bytes());
        Ok(ResolvedRun {
            scenario,
            mode,
            config_hash,
            rig_id: self.rig_id.clone(),
            input_timeout: match mode {
                RunMode::Lockstep => Duration::from_millis(self.timeout_ms),
                RunMode::Realtime => Duration::from_millis(self.peer_timeout_ms),
            },
            period_ns: period_us * 1000,
            spin: Duration::from_micros(self.spin_us),
            realtime: RealtimeOptions {
                sched_fifo_priority: self.sched_fifo,
                lock_memory: self.lock_memory,
                cpu: self.cpu,
                timer_slack_ns: self.timer_slack_ns,
            },
            overrun: self
                .halt_after_misses
                .map_or(OverrunAction::Warn, OverrunAction::HaltAfter),
            grace_ticks: self.grace_ticks,
        })
    }

    /// The same options as arguments for the child process `role`.
    /// `--cpu` goes to the plant only: pinning all four processes to one CPU
    /// would make them starve each other.
    pub fn to_child_args(&self, role: ProcessRole) -> Vec<String> {
        let mut args = vec![
            self.scenario.display().to_string(),
            "--rig-id".to_string(),
            self.rig_id.clone(),
            "--mode".to_string(),
            match self.mode {
                ModeArg::Lockstep => "lockstep",
                ModeArg::Realtime => "realtime",
            }
            .to_string(),
            "--timeout-ms".to_string(),
            self.timeout_ms.to_string(),
            "--peer-timeout-ms".to_string(),
            self.peer_timeout_ms.to_string(),
            "--spin-us".to_string(),
            self.spin_us.to_string(),
            "--period-us".to_string(),
            self.period_us.to_string(),
        ];
        if let Some(controller) = self.controller {
            args.extend(["--controller".to_string(), controller.to_string()]);
        }
        if let Some(seed) = self.seed {
            args.extend(["--seed".to_string(), seed.to_string()]);
        }
        if let Some(duration_s) = self.duration_s {
            args.extend(["--duration-s".to_string(), duration_s.to_string()]);
        }
        if let Some(priority) = self.sched_fifo {
            args.extend(["--sched-fifo".to_string(), priority.to_string()]);
        }
        if self.lock_memory {
            args.push("--lock-memory".to_string());
        }
        if let Some(cpu) = self.cpu.filter(|_| role == ProcessRole::Plant) {
            args.extend(["--cpu".to_string(), cpu.to_string()]);
        }
        if let Some(slack) = self.timer_slack_ns {
            args.extend(["--timer-slack-ns".to_string(), slack.to_string()]);
        }
        if let Some(misses) = self.halt_after_misses {
            args.extend(["--halt-after-misses".to_string(), misses.to_string()]);
        }
        args.extend(["--grace-ticks".to_string(), self.grace_ticks.to_string()]);
        args
    }
}

/// Why a process stopped before finishing its ticks.
#[derive(Debug, thiserror::Error)]
pub enum ProcessError {
    #[error(transparent)]
    Ipc(#[from] IpcError),
    #[error("no input from {peer} for tick {tick} within {waited_ms} ms ({peer} dead or stalled)", peer = peer.name())]
    InputTimeout {
        peer: ProcessRole,
        tick: u64,
        waited_ms: u64,
    },
    #[error("input from {peer} stamped tick {received}, expected tick {expected}", peer = peer.name())]
    StaleInput {
        peer: ProcessRole,
        expected: u64,
        received: u64,
    },
    #[error(
        "launcher runs configuration {launcher:016x}, this process resolved {ours:016x}: same scenario, seed, controller and mode required"
    )]
    ConfigMismatch { launcher: u64, ours: u64 },
    #[error("no start from the launcher within {} s", START_TIMEOUT.as_secs())]
    StartTimeout,
    #[error("malformed message from a peer: {0}")]
    BadPeer(#[from] BadCode),
    #[error("{misses} deadline misses by tick {tick} (overrun policy: halt)")]
    DeadlineMisses { tick: u64, misses: u64 },
    #[error(transparent)]
    Clock(#[from] realtime::RealtimeError),
    #[error("the scenario cannot be built: {0}")]
    Build(#[from] rig_msgs::InvalidField),
    #[error("ESC link at tick {tick}: {detail}")]
    EscLink { tick: u64, detail: String },
    #[error("stopped by the launcher")]
    Stopped,
    #[error(
        "done, but the launcher did not release the rig within {waited_ms} ms (exiting anyway)"
    )]
    NotReleased { waited_ms: u64 },
}

impl ProcessError {
    fn failure(&self) -> (FailureKind, u32, u64) {
        match self {
            Self::InputTimeout { peer, tick, .. } => {
                (FailureKind::InputTimeout, peer.code(), *tick)
            }
            Self::StaleInput { peer, expected, .. } => {
                (FailureKind::StaleInput, peer.code(), *expected)
            }
            Self::ConfigMismatch { .. } => (FailureKind::ConfigMismatch, 0, 0),
            Self::DeadlineMisses { tick, .. } => (FailureKind::DeadlineMisses, 0, *tick),
            Self::EscLink { tick, .. } => (FailureKind::EscLink, 0, *tick),
            _ => (FailureKind::Transport, 0, 0),
        }
    }
}

fn latency_report(summary: &rig_ipc::realtime::LatencySummary) -> LatencyReport {
    LatencyReport {
        p50_us: summary.p50_us,
        p99_us: summary.p99_us,
        p999_us: summary.p999_us,
        max_us: summary.max_us,
        mean_us: summary.mean_us,
    }
}

/// Wire form of a timing summary.
pub fn timing_report(
    summary: &TimingSummary,
    first_miss_tick: Option<u64>,
    loop_allocations: u64,
) -> TimingReport {
    TimingReport {
        loop_allocations,
        ticks: summary.ticks,
        misses: summary.misses,
        grace_misses: summary.grace_misses,
        first_miss_tick: first_miss_tick.unwrap_or(u64::MAX),
        lateness: latency_report(&summary.lateness),
        execution: latency_report(&summary.execution),
    }
}

/// A connected process.
pub struct Shell {
    pub role: ProcessRole,
    pub node: RigNode,
    pub inbox: Inbox,
    control: Subscriber<Transport, RunControl, ()>,
    health: Publisher<Transport, Health, ()>,
    launcher: Waker,
    config_hash: u64,
    input_timeout: Duration,
    spin: Duration,
    mode: RunMode,
    /// Realtime: CLOCK_MONOTONIC release of tick 0 (set by the start message).
    start_ns: std::cell::Cell<u64>,
    /// Realtime: wall-clock ns between releases.
    period_ns: u64,
    /// Ticks in the run (set by the start message): no valid input is stamped
    /// at or beyond it.
    ticks: std::cell::Cell<u64>,
}

impl Shell {
    /// Connects `role` to its rig (the caller reports `Ready` once its own
    /// ports and models are built).
    pub fn connect(role: ProcessRole, run: &ResolvedRun) -> Result<Self, IpcError> {
        let node = RigNode::new(&run.rig_id, role)?;
        let shell = Self {
            role,
            inbox: node.inbox(role)?,
            control: node.subscriber::<RunControl>(services::RUN_CONTROL, CHAIN_BUFFER)?,
            health: node.publisher::<Health>(services::HEALTH)?,
            launcher: node.waker(ProcessRole::Launcher)?,
            node,
            config_hash: run.config_hash,
            input_timeout: run.input_timeout,
            spin: run.spin,
            mode: run.mode,
            start_ns: std::cell::Cell::new(0),
            period_ns: run.period_ns,
            ticks: std::cell::Cell::new(0),
        };
        Ok(shell)
    }

    /// Publishes this process's health and wakes the launcher.
    pub fn report(
        &self,
        state: ProcessState,
        tick: u64,
        error: Option<&ProcessError>,
        timing: TimingReport,
    ) -> Result<(), IpcError> {
        let (failure, peer, failed_tick) =
            error.map_or((FailureKind::None, 0, 0), ProcessError::failure);
        let health = Health {
            stamp: Stamp::new(tick, tick),
            process: self.role.code(),
            state: state as u32,
            pid: std::process::id(),
            failure: failure as u32,
            failed_tick,
            peer,
            _pad: 0,
            config_hash: self.config_hash,
            timing,
        };
        ipc::send(&self.health, health, "health")?;
        self.launcher.wake()
    }

    /// Waits for `Start` (bounded); refuses a launcher with another hash.
    pub fn await_start(&self) -> Result<RunControl, ProcessError> {
        let deadline = Instant::now() + START_TIMEOUT;
        loop {
            if let Some(control) = ipc::receive(&self.control, "run control")? {
                match RunCommand::from_code(control.command)? {
                    RunCommand::Start if control.config_hash != self.config_hash => {
                        return Err(ProcessError::ConfigMismatch {
                            launcher: control.config_hash,
                            ours: self.config_hash,
                        });
                    }
                    RunCommand::Start => {
                        self.start_ns.set(control.start_monotonic_ns);
                        self.ticks.set(control.ticks);
                        return Ok(control);
                    }
                    RunCommand::Stop => return Err(ProcessError::Stopped),
                }
            }
            let now = Instant::now();
            if now >= deadline {
                return Err(ProcessError::StartTimeout);
            }
            self.inbox.wait((deadline - now).min(WAIT_SLICE))?;
        }
    }

    /// After the last tick: waits until the launcher releases the rig (its
    /// stop once every process is done), at most the launcher's own wait
    /// for the last report plus a second, so a process whose launcher is
    /// gone still exits.
    pub fn linger(&self) -> Result<(), ProcessError> {
        let until = Instant::now() + self.input_timeout + LINGER_MARGIN;
        loop {
            match self.check_stop() {
                Err(ProcessError::Stopped) => return Ok(()),
                Err(error) => return Err(error),
                Ok(()) => {}
            }
            let now = Instant::now();
            if now >= until {
                return Err(ProcessError::NotReleased {
                    waited_ms: (self.input_timeout + LINGER_MARGIN).as_millis() as u64,
                });
            }
            self.inbox.wait((until - now).min(WAIT_SLICE))?;
        }
    }

    /// Returns `Err(Stopped)` if the launcher asked to stop.
    pub fn check_stop(&self) -> Result<(), ProcessError> {
        while let Some(control) = ipc::receive(&self.control, "run control")? {
            if RunCommand::from_code(control.command)? == RunCommand::Stop {
                return Err(ProcessError::Stopped);
            }
        }
        Ok(())
    }

    /// Blocks until something may have arrived or `until` passes: yield-polls
    /// during the spin budget (measured from `started`), then sleeps on the
    /// inbox in slices. Also watches for `Stop`.
    pub fn idle(&self, started: Instant, until: Instant) -> Result<(), ProcessError> {
        let now = Instant::now();
        if now.duration_since(started) < self.spin {
            std::thread::yield_now();
            return Ok(());
        }
        self.check_stop()?;
        if now < until {
            self.inbox.wait((until - now).min(WAIT_SLICE))?;
        }
        Ok(())
    }

    /// Realtime variant of [`Self::idle`] for an input of tick `tick`: it
    /// cannot come before the tick's release, so sleep on the inbox until
    /// shortly before it, then yield-poll for the spin budget (an event
    /// wake-up costs tens of µs, a poll ~1 µs), then sleep again.
    fn idle_realtime(&self, tick: u64, until: Instant) -> Result<(), ProcessError> {
        let release_ns = release_of(self.start_ns.get(), tick, self.period_ns);
        let now_ns = realtime::monotonic_now_ns();
        let spin_ns = self.spin.as_nanos() as u64;
        // With no spin budget (`--spin-us 0`, e.g. under SCHED_FIFO where
        // spinning eats the real-time bandwidth) wake at the release and
        // block on the inbox.
        let margin_ns = if spin_ns == 0 {
            0
        } else {
            REALTIME_EARLY_WAKE.as_nanos() as u64
        };
        let wake_ns = release_ns.saturating_sub(margin_ns);
        if now_ns < wake_ns {
            // Nothing can arrive before the release, so sleep on the clock
            // (µs precision) rather than on the inbox, whose timed wait has
            // millisecond granularity. At most one tick, so a stop is still
            // seen promptly.
            self.check_stop()?;
            realtime::Pacer::new(wake_ns.min(now_ns + WAIT_SLICE.as_nanos() as u64), 1)
                .wait_until_release(0)?;
            return Ok(());
        }
        if now_ns < release_ns + spin_ns.max(margin_ns) {
            std::thread::yield_now();
            return Ok(());
        }
        self.check_stop()?;
        let now = Instant::now();
        if now < until {
            self.inbox.wait((until - now).min(WAIT_SLICE))?;
        }
        Ok(())
    }

    pub fn input_timeout(&self) -> Duration {
        self.input_timeout
    }

    /// Waits for the sample of tick `tick` from `peer` (bounded by the input
    /// timeout). Older samples are skipped.
    ///
    /// Lockstep: only tick `tick` is accepted; a newer one means the chain
    /// broke. Realtime: the chain does not wait for a slow consumer, so after
    /// a stall the queue may hold later ticks (or have dropped the wanted one):
    /// the newest sample at or after `tick` is returned and the caller skips
    /// ahead to its tick, counting the skipped ticks as misses.
    pub fn await_input<T: core::fmt::Debug + ZeroCopySend + Copy + Stamped + 'static>(
        &self,
        subscriber: &Subscriber<Transport, T, ()>,
        tick: u64,
        peer: ProcessRole,
    ) -> Result<T, ProcessError> {
        let started = Instant::now();
        let deadline = started + self.input_timeout;
        let mut newest: Option<T> = None;
        loop {
            while let Some(sample) = ipc::receive(subscriber, peer.name())? {
                let received = sample.stamp().tick;
                if received < tick {
                    continue;
                }
                // A stamp the producer cannot have reached is a broken peer,
                // not a reason to skip ahead (or to loop for 2^64 ticks).
                let reachable = match self.mode {
                    RunMode::Lockstep => self.ticks.get(),
                    RunMode::Realtime => {
                        let elapsed_ns =
                            realtime::monotonic_now_ns().saturating_sub(self.start_ns.get());
                        (elapsed_ns / self.period_ns + 2).min(self.ticks.get())
                    }
                };
                if received >= reachable {
                    return Err(ProcessError::StaleInput {
                        peer,
                        expected: tick,
                        received,
                    });
                }
                if received > tick && self.mode == RunMode::Lockstep {
                    return Err(ProcessError::StaleInput {
                        peer,
                        expected: tick,
                        received,
                    });
                }
                newest = Some(sample);
            }
            if let Some(sample) = newest {
                return Ok(sample);
            }
            if Instant::now() >= deadline {
                return Err(ProcessError::InputTimeout {
                    peer,
                    tick,
                    waited_ms: self.input_timeout.as_millis() as u64,
                });
            }
            match self.mode {
                RunMode::Lockstep => self.idle(started, deadline)?,
                RunMode::Realtime => self.idle_realtime(tick, deadline)?,
            }
        }
    }
}

/// Realtime release of `tick` (saturating: a nonsense start time from a
/// peer cannot overflow).
fn release_of(start_ns: u64, tick: u64, period_ns: u64) -> u64 {
    start_ns.saturating_add(tick.saturating_mul(period_ns))
}

/// Per-process timing of the tick loop.
///
/// Release of tick k: realtime, the absolute release t0 + k·period; lockstep,
/// the moment the process started waiting for tick k's input (so "lateness"
/// is the time spent blocked on the chain). Execution: from having the input
/// to handing the output to IPC (relays; the plant: to the end of its
/// integration step). Deadline misses exist only in realtime.
pub struct ProcessTiming {
    role: ProcessRole,
    mode: RunMode,
    start_ns: u64,
    period_ns: u64,
    stats: TimingStats,
    first_miss_tick: Option<u64>,
    /// Process allocation count at tick [`ALLOCATION_WARMUP_TICKS`] (steady
    /// state begins there: connections made, caches warm).
    allocations_at_warmup: Option<u64>,
}

/// Allocations are counted from this tick on.
pub const ALLOCATION_WARMUP_TICKS: u64 = 100;

impl ProcessTiming {
    pub fn new(run: &ResolvedRun, start: &RunControl, role: ProcessRole) -> Self {
        Self {
            role,
            mode: run.mode,
            start_ns: start.start_monotonic_ns,
            period_ns: run.period_ns,
            stats: TimingStats::new(run.overrun, run.grace_ticks),
            first_miss_tick: None,
            allocations_at_warmup: None,
        }
    }

    /// The release of `tick`, observed now (the input has just arrived).
    pub fn release(&self, tick: u64, waiting_since_ns: u64) -> Release {
        let woke_ns = realtime::monotonic_now_ns();
        let release_ns = match self.mode {
            RunMode::Lockstep => waiting_since_ns,
            RunMode::Realtime => release_of(self.start_ns, tick, self.period_ns),
        };
        Release {
            release_ns,
            woke_ns,
            lateness_ns: woke_ns.saturating_sub(release_ns),
        }
    }

    /// Records a finished tick and applies the overrun policy.
    pub fn record(
        &mut self,
        tick: u64,
        release: &Release,
        done_ns: u64,
    ) -> Result<(), ProcessError> {
        if self.allocations_at_warmup.is_none() && tick + 1 >= ALLOCATION_WARMUP_TICKS {
            self.allocations_at_warmup = Some(rig_ipc::alloc::allocations());
            rig_ipc::alloc::trace_from_now();
        }
        let period_ns = match self.mode {
            // No deadlines in lockstep.
            RunMode::Lockstep => u64::MAX / 2,
            RunMode::Realtime => self.period_ns,
        };
        if done_ns > release.release_ns.saturating_add(period_ns) {
            self.first_miss_tick.get_or_insert(tick);
        }
        match self.stats.record_tick(tick, release, done_ns, period_ns) {
            MonitorVerdict::Ok => Ok(()),
            MonitorVerdict::Warn { tick, misses } => {
                eprintln!(
                    "{}: warning: deadline missed at tick {tick} ({misses} misses so far)",
                    self.role.name()
                );
                Ok(())
            }
            MonitorVerdict::Halt { tick, misses } => {
                Err(ProcessError::DeadlineMisses { tick, misses })
            }
        }
    }

    /// Ticks `from..to` were skipped (realtime catch-up): each is a miss.
    pub fn skipped(&mut self, from: u64, to: u64) -> Result<(), ProcessError> {
        if from < to {
            self.first_miss_tick.get_or_insert(from);
        }
        for tick in from..to {
            if let MonitorVerdict::Halt { tick, misses } = self.stats.deadline.record(tick, true) {
                return Err(ProcessError::DeadlineMisses { tick, misses });
            }
        }
        Ok(())
    }

    /// The wire report of the run so far, including the allocations made in
    /// steady state, i.e. after tick [`ALLOCATION_WARMUP_TICKS`] (call it
    /// right after the loop, before anything else allocates).
    pub fn report(&self) -> TimingReport {
        let allocations = self
            .allocations_at_warmup
            .map_or(0, |at_warmup| rig_ipc::alloc::allocations() - at_warmup);
        rig_ipc::alloc::stop_tracing();
        timing_report(&self.stats.summary(), self.first_miss_tick, allocations)
    }
}

/// The tick loop of a process that answers each input with one output:
/// wait for input k from `peer`, compute, publish output k, wake the next
/// process in the chain. Realtime skip-ahead is counted as misses.
#[allow(clippy::too_many_arguments)]
pub fn relay_loop<In, Out>(
    shell: &Shell,
    run: &ResolvedRun,
    start: &RunControl,
    role: ProcessRole,
    (input, peer): (&Subscriber<Transport, In, ()>, ProcessRole),
    (output, what): (&Publisher<Transport, Out, ()>, &'static str),
    next: &Waker,
    mut compute: impl FnMut(&In) -> Result<Out, ProcessError>,
) -> Result<TimingReport, ProcessError>
where
    In: core::fmt::Debug + ZeroCopySend + Copy + Stamped + 'static,
    Out: core::fmt::Debug + ZeroCopySend + Copy + Timed + 'static,
{
    let mut timing = ProcessTiming::new(run, start, role);
    let mut tick = 0;
    while tick < start.ticks {
        let waiting_since = realtime::monotonic_now_ns();
        let sample = shell.await_input(input, tick, peer)?;
        timing.skipped(tick, sample.stamp().tick)?;
        tick = sample.stamp().tick;
        let release = timing.release(tick, waiting_since);
        let mut message = compute(&sample)?;
        // One clock read for both the message's timing and the tick's end:
        // in the emulated VM of the vcan tests a read is a syscall on an
        // emulated HPET, so each one costs a share of the 1 ms tick.
        let done_ns = realtime::monotonic_now_ns();
        message.set_timing(TickTiming {
            lateness_ns: release.lateness_ns,
            execution_ns: done_ns.saturating_sub(release.woke_ns),
        });
        ipc::send(output, message, what)?;
        next.wake()?;
        timing.record(tick, &release, done_ns)?;
        tick += 1;
    }
    Ok(timing.report())
}

/// Exit codes of the process binaries.
pub mod exit {
    /// Every tick done.
    pub const DONE: u8 = 0;
    /// A runtime failure (peer timeout, stale input, transport).
    pub const FAILED: u8 = 1;
    /// Bad command line or scenario.
    pub const BAD_INPUT: u8 = 2;
    /// Stopped by the launcher.
    pub const STOPPED: u8 = 5;
}

/// Runs a process: resolve, connect, build everything (`setup`: models and
/// ports, before reporting ready, so the first tick pays for nothing), wait
/// for start, run `tick_loop` with what `setup` built, report.
///
/// A process that finished every tick keeps its ports until the launcher
/// releases it ([`Shell::linger`]): a peer still in its last ticks would
/// otherwise see a port vanish, and iceoryx2 rebuilds its connection list
/// on that, which allocates inside that peer's tick loop.
pub fn run_process<Built>(
    role: ProcessRole,
    args: &RunArgs,
    setup: impl FnOnce(&Shell, &ResolvedRun) -> Result<Built, ProcessError>,
    tick_loop: impl FnOnce(
        &Shell,
        &ResolvedRun,
        &RunControl,
        &mut Built,
    ) -> Result<TimingReport, ProcessError>,
) -> std::process::ExitCode {
    use std::process::ExitCode;
    let run = match args.resolve() {
        Ok(run) => run,
        Err(error) => {
            eprintln!("{}: error: {error}", role.name());
            return ExitCode::from(exit::BAD_INPUT);
        }
    };
    for warning in realtime::apply(&run.realtime) {
        eprintln!("{}: warning: {warning}", role.name());
    }
    rig_ipc::alloc::read_trace_env();
    let shell = match Shell::connect(role, &run) {
        Ok(shell) => shell,
        Err(error) => {
            eprintln!("{}: error: {error}", role.name());
            return ExitCode::from(exit::FAILED);
        }
    };
    let mut built = None;
    let outcome = setup(&shell, &run).and_then(|setup| {
        let built = built.insert(setup);
        shell.report(ProcessState::Ready, 0, None, TimingReport::default())?;
        let start = shell.await_start()?;
        tick_loop(&shell, &run, &start, built)
    });
    let (state, code, timing, error) = match outcome {
        Ok(report) => (ProcessState::Done, exit::DONE, report, None),
        Err(ProcessError::Stopped) => (
            ProcessState::Stopped,
            exit::STOPPED,
            TimingReport::default(),
            None,
        ),
        Err(error) => (
            ProcessState::Failed,
            exit::FAILED,
            TimingReport::default(),
            Some(error),
        ),
    };
    if let Some(error) = &error {
        eprintln!("{}: error: {error}", role.name());
    }
    if let Err(report_error) = shell.report(state, timing.ticks, error.as_ref(), timing) {
        eprintln!(
            "{}: error: cannot report to the launcher: {report_error}",
            role.name()
        );
    } else if state == ProcessState::Done
        && let Err(linger_error) = shell.linger()
    {
        eprintln!("{}: warning: {linger_error}", role.name());
    }
    drop(built);
    ExitCode::from(code)
}

#[cfg(test)]
mod tests {
    use super::*;
    use clap::Parser;

    #[derive(Parser)]
    struct Cli {
        #[command(flatten)]
        run: RunArgs,
    }

    fn hash(args: &[&str]) -> u64 {
        let scenario = concat!(env!("CARGO_MANIFEST_DIR"), "/../scenarios/hover-pulse.toml");
        let mut argv = vec!["process", scenario];
        argv.extend_from_slice(args);
        Cli::parse_from(argv).run.resolve().unwrap().config_hash
    }

    #[test]
    fn config_hash_tells_runs_apart() {
        let base = hash(&[]);
        assert_eq!(
            base,
            hash(&["--rig-id", "other"]),
            "the rig id is not part of the run"
        );
        assert_eq!(
            base,
            hash(&["--spin-us", "0"]),
            "pacing knobs are not part of the run"
        );
        assert_ne!(base, hash(&["--seed", "7"]));
        assert_ne!(base, hash(&["--controller", "pid"]));
        assert_ne!(base, hash(&["--mode", "realtime"]));
        // A realtime process paced on another period would miss or idle
        // through every tick; real time hashes as without the option.
        let realtime = hash(&["--mode", "realtime"]);
        assert_eq!(
            realtime,
            hash(&["--mode", "realtime", "--period-us", "1000"])
        );
        assert_ne!(
            realtime,
            hash(&["--mode", "realtime", "--period-us", "5000"])
        );
    }

    #[test]
    fn child_arguments_resolve_to_the_same_run() {
        let scenario = concat!(env!("CARGO_MANIFEST_DIR"), "/../scenarios/hover-pulse.toml");
        let parent = Cli::parse_from([
            "rig",
            scenario,
            "--controller",
            "pid-weak",
            "--seed",
            "3",
            "--mode",
            "realtime",
            "--period-us",
            "2500",
        ])
        .run;
        let mut argv = vec!["process".to_string()];
        argv.extend(parent.to_child_args(ProcessRole::Controller));
        let child = Cli::parse_from(argv).run;
        assert_eq!(
            parent.resolve().unwrap().config_hash,
            child.resolve().unwrap().config_hash
        );
        assert_eq!(child.grace_ticks, parent.grace_ticks);
        assert_eq!(child.resolve().unwrap().period_ns, 2_500_000);
    }

    #[test]
    fn a_bad_rig_id_is_rejected_before_anything_starts() {
        let scenario = concat!(env!("CARGO_MANIFEST_DIR"), "/../scenarios/hover-pulse.toml");
        let error = Cli::parse_from(["rig", scenario, "--rig-id", "A/B"])
            .run
            .resolve()
            .unwrap_err();
        assert!(error.to_string().contains("a-z"), "{error}");
    }
}
