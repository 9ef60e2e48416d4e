//! The launcher's run options, resolved once.
//!
//! `rig run` (and `rig bench`) take the options of a multi-process run on
//! the command line ([`RunArgs`], [`CanArgs`]); [`RunArgs::resolve`] loads
//! and validates the scenario, applies the overrides, checks the options
//! against each other and hashes the result. The launcher then writes each
//! process its handover ([`rig_ipc::handover`]): the shared [`RunPlan`] and
//! that process's own configuration, so a process never parses these
//! options or the scenario itself.

use std::path::PathBuf;
use std::time::Duration;

use esc_bridge::calibration::{Calibration, CalibrationError};
use esc_bridge::setup::{CanSetup, EscCommandKind};
use rig_ipc::handover::RunPlan;
use rig_ipc::ipc;
use rig_msgs::{RunMode, config_hash};
use rig_scenario::{ControllerChoice, Scenario, ScenarioError};

/// Realtime: an input missing this long means its producer died or stalled
/// (default of `--peer-timeout-ms`).
pub const REALTIME_PEER_TIMEOUT: Duration = Duration::from_millis(50);

/// Realtime: wall-clock period of real time, µs (default of `--period-us`).
pub const REALTIME_PERIOD_US: u64 = rig_msgs::TICK_PERIOD_NS / 1000;

/// `--mode` values.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum ModeArg {
    /// As fast as possible: every tick waits for all its inputs.
    Lockstep,
    /// Tick k is released at t0 + k·period (see `--period-us`).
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
    /// Pin all four rig processes to this CPU, in either mode; refused →
    /// warning. For lockstep beside other load (a build): the hand-overs
    /// stay on one core and the scheduler moves the load to the others.
    /// Not for realtime: the whole tick chain on one core missed about 10×
    /// the floor's deadlines (docs/performance.md).
    #[arg(long, conflicts_with = "cpu")]
    pub rig_cpu: Option<usize>,
    /// Timer slack to request, ns (Linux default 50000; 1 is the finest).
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
    /// Highest throttle sent to the ESCs, % of full scale, (0, 100]. A cap
    /// below the initial (hover) throttle fails the realtime spool-up with
    /// CAN ESCs, naming each motor; try motors at low throttle with
    /// `rig esc-test` instead.
    #[arg(long, value_name = "PCT", default_value_t = 100.0 * esc_bridge::bridge::DEFAULT_THROTTLE_CAP, value_parser = parse_throttle_cap_pct)]
    pub throttle_cap_pct: f64,
    /// Fastest throttle change sent to the ESCs, % of full scale per second
    /// of simulated time, (0, 100000]; 100000 (100 % per tick) never binds.
    #[arg(long, value_name = "PCT_PER_S", default_value_t = 100.0 * esc_bridge::bridge::DEFAULT_THROTTLE_SLEW_PER_S, value_parser = parse_throttle_slew_pct_per_s)]
    pub throttle_slew_pct_per_s: f64,
    /// Realtime: do not run the bridge's allocation server before the run
    /// (ESCs without a node ID then refuse the run, named).
    #[arg(long, requires = "can")]
    pub no_allocator: bool,
    /// The allocation table the bridge's allocation server keeps (unique
    /// ID → node ID), shared with `rig can-scan` (default:
    /// ~/.local/state/quadrig/allocation-IFACE.txt).
    #[arg(
        long,
        value_name = "FILE",
        requires = "can",
        conflicts_with = "no_allocator"
    )]
    pub allocation_table: Option<PathBuf>,
    /// The ESCs' throttle calibration (`rig esc-calibrate`): each motor is
    /// sent the throttle its ESC's measured curve needs for the set-point.
    /// Without it RawCommand is scaled linearly to the top speed, which is
    /// right for the emulator's default motor only.
    #[arg(long, value_name = "FILE", requires = "can")]
    pub esc_calibration: Option<PathBuf>,
    /// What the bridge sends: `raw` (RawCommand, throttle: every DroneCAN
    /// ESC) or `rpm` (RPMCommand, a speed set-point: ESCs configured for
    /// closed-loop speed control, which need no calibration).
    #[arg(long, value_enum, default_value = "raw", requires = "can")]
    pub esc_command: EscCommandArg,
}

/// `--esc-command`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum EscCommandArg {
    /// RawCommand.
    Raw,
    /// RPMCommand.
    Rpm,
}

/// A throttle limit given in `unit` (a percentage), checked as the limits
/// `with(fraction)` makes.
fn parse_limit_pct(
    text: &str,
    unit: &str,
    with: impl Fn(f64) -> esc_bridge::bridge::ThrottleLimits,
) -> Result<f64, String> {
    let pct: f64 = text
        .parse()
        .map_err(|_| format!("{text:?} is not a number of {unit}"))?;
    with(pct / 100.0)
        .validate()
        .map_err(|error| error.to_string())?;
    Ok(pct)
}

fn parse_throttle_cap_pct(text: &str) -> Result<f64, String> {
    parse_limit_pct(text, "%", |cap| esc_bridge::bridge::ThrottleLimits {
        cap,
        ..Default::default()
    })
}

fn parse_throttle_slew_pct_per_s(text: &str) -> Result<f64, String> {
    parse_limit_pct(text, "%/s", |slew_per_s| {
        esc_bridge::bridge::ThrottleLimits {
            slew_per_s,
            ..Default::default()
        }
    })
}

fn parse_esc_map(text: &str) -> Result<esc_bridge::bridge::EscMap, String> {
    esc_bridge::bridge::EscMap::parse(text).map_err(|error| error.to_string())
}

impl CanArgs {
    /// The CAN side of the ESC process's handover (none without `--can`),
    /// with the calibration file read and checked against the ESC map.
    pub fn to_setup(&self) -> Result<Option<CanSetup>, CalibrationError> {
        let Some(interface) = self.can.clone() else {
            return Ok(None);
        };
        if self.esc_command == EscCommandArg::Rpm && self.esc_calibration.is_some() {
            return Err(CalibrationError::WithRpmCommand);
        }
        let calibration = self
            .esc_calibration
            .as_deref()
            .map(|path| {
                let calibration = Calibration::load(path)?;
                let curves = calibration.motor_curves(&self.esc_map, path)?;
                Ok::<_, CalibrationError>((curves, calibration.motor_unique_ids(&self.esc_map)))
            })
            .transpose()?;
        let (throttle_curves, calibrated_unique_ids) = match calibration {
            Some((curves, ids)) => (Some(curves), Some(ids)),
            None => (None, None),
        };
        Ok(Some(CanSetup {
            can_log: self.can_log.clone(),
            esc_map: self.esc_map,
            node_id: self.node_id,
            esc_stale_ms: self.esc_stale_ms,
            esc_offline_ms: self.esc_offline_ms,
            throttle: esc_bridge::bridge::ThrottleLimits {
                cap: self.throttle_cap_pct / 100.0,
                slew_per_s: self.throttle_slew_pct_per_s / 100.0,
            },
            allocation_table: (!self.no_allocator).then(|| {
                self.allocation_table
                    .clone()
                    .unwrap_or_else(|| esc_bridge::bus_node::default_allocation_table(&interface))
            }),
            throttle_curves,
            calibrated_unique_ids,
            esc_command: match self.esc_command {
                EscCommandArg::Raw => EscCommandKind::Raw,
                EscCommandArg::Rpm => EscCommandKind::Rpm,
            },
            interface,
        }))
    }
}

/// A run resolved from its command line: the scenario with the overrides
/// applied, and the plan every process of it shares.
#[derive(Clone, Debug)]
pub struct ResolvedRun {
    /// The scenario the run flies.
    pub scenario: Scenario,
    /// Mode, pacing, timeouts and the configuration hash.
    pub plan: RunPlan,
    /// Whether `plan.cpu` is every process's (`--rig-cpu`) or the plant's
    /// alone (`--cpu`).
    pub cpu_for_all: bool,
}

impl ResolvedRun {
    /// The plan of `role`: `--cpu` goes to the plant only, `--rig-cpu` to
    /// all four.
    pub fn plan_for(&self, role: rig_msgs::ProcessRole) -> RunPlan {
        let mut plan = self.plan.clone();
        if role != rig_msgs::ProcessRole::Plant && !self.cpu_for_all {
            plan.cpu = None;
        }
        plan
    }
}

/// Why a command line could not be resolved.
#[derive(Debug, thiserror::Error)]
pub enum ResolveError {
    /// The scenario could not be loaded or validated.
    #[error(transparent)]
    Scenario(#[from] ScenarioError),
    /// `--rig-id` cannot name a rig.
    #[error("{0}")]
    RigId(ipc::InvalidRigId),
    /// The resolved scenario could not be serialised for the configuration
    /// hash.
    #[error("cannot serialise the resolved scenario for its hash: {0}")]
    Hash(#[source] toml::ser::Error),
    /// `--period-us` other than real time with `--mode lockstep`.
    #[error(
        "--period-us {period_us}: applies to --mode realtime only (lockstep runs as fast as it can)"
    )]
    PeriodInLockstep {
        /// The `--period-us` given.
        period_us: u64,
    },
    /// Realtime: `--peer-timeout-ms` shorter than 5 periods.
    #[error(
        "--period-us {period_us} with --peer-timeout-ms {peer_timeout_ms}: the peer timeout must be at least 5 periods ({} ms), or a healthy peer between two ticks looks stalled",
        period_us.div_ceil(200)
    )]
    PeriodBeyondPeerTimeout {
        /// The `--period-us` given.
        period_us: u64,
        /// The `--peer-timeout-ms` given.
        peer_timeout_ms: u64,
    },
}

impl RunArgs {
    /// Loads and validates the scenario, applies the overrides and hashes
    /// the result: once, in the launcher, which hands each process its part.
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
        let canonical = toml::to_string(&scenario).map_err(ResolveError::Hash)?;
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
            cpu_for_all: self.rig_cpu.is_some(),
            plan: RunPlan {
                rig_id: self.rig_id.clone(),
                mode,
                config_hash,
                input_timeout_ms: match mode {
                    RunMode::Lockstep => self.timeout_ms,
                    RunMode::Realtime => self.peer_timeout_ms,
                },
                period_ns: period_us * 1000,
                spin_us: self.spin_us,
                sched_fifo_priority: self.sched_fifo,
                lock_memory: self.lock_memory,
                cpu: self.rig_cpu.or(self.cpu),
                timer_slack_ns: self.timer_slack_ns,
                halt_after_misses: self.halt_after_misses,
                grace_ticks: self.grace_ticks,
            },
        })
    }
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
        Cli::parse_from(argv)
            .run
            .resolve()
            .unwrap()
            .plan
            .config_hash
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
    fn each_process_reads_back_exactly_what_the_launcher_resolved() {
        use rig_ipc::handover::Handover;
        use rig_msgs::ProcessRole;
        let scenario = concat!(env!("CARGO_MANIFEST_DIR"), "/../scenarios/ship-deck.toml");
        let run = Cli::parse_from([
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
            "--cpu",
            "1",
        ])
        .run
        .resolve()
        .unwrap();
        assert_eq!(run.plan.period_ns, 2_500_000);
        assert_eq!(run.plan_for(ProcessRole::Plant).cpu, Some(1));
        assert_eq!(run.plan_for(ProcessRole::Controller).cpu, None);
        let every = |extra: &[&str]| {
            let run = Cli::parse_from(["rig", scenario].iter().chain(extra))
                .run
                .resolve()
                .unwrap();
            ProcessRole::PROCESSES.map(|role| run.plan_for(role).cpu)
        };
        assert_eq!(every(&["--rig-cpu", "1"]), [Some(1); 4]);
        assert_eq!(every(&[]), [None; 4]);
        assert!(Cli::try_parse_from(["rig", scenario, "--cpu", "0", "--rig-cpu", "1"]).is_err());
        fn round_trip<C>(run: &ResolvedRun, role: ProcessRole, process: C)
        where
            C: serde::Serialize + serde::de::DeserializeOwned + PartialEq + std::fmt::Debug,
        {
            let handover = Handover {
                run: run.plan_for(role),
                process,
            };
            let text = handover.to_toml().unwrap();
            let back = Handover::<C>::parse(&text, std::path::Path::new("h.toml")).unwrap();
            assert_eq!(back, handover, "{text}");
        }
        let scenario = &run.scenario;
        round_trip(&run, ProcessRole::Plant, scenario.plant_setup());
        round_trip(&run, ProcessRole::Disturbance, scenario.disturbance_setup());
        round_trip(
            &run,
            ProcessRole::Controller,
            scenario.controller_setup().unwrap(),
        );
        let can = CanArgs {
            can: Some("vcan0".to_string()),
            can_log: Some(PathBuf::from("/tmp/can.log")),
            esc_map: esc_bridge::bridge::EscMap::new([3, 2, 1, 0]).unwrap(),
            node_id: 11,
            esc_stale_ms: 30,
            esc_offline_ms: 250,
            throttle_cap_pct: 80.0,
            throttle_slew_pct_per_s: 1500.0,
            no_allocator: false,
            allocation_table: Some(PathBuf::from("/tmp/allocation.txt")),
            esc_calibration: None,
            esc_command: EscCommandArg::Rpm,
        };
        round_trip(
            &run,
            ProcessRole::EscBridge,
            scenario.esc_setup(can.to_setup().unwrap()),
        );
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
