//! A rig process from start to exit: read the handover, connect, build
//! (before reporting ready, so the first tick pays for nothing), wait for
//! the launcher's start, run the tick loop, report `Done` with its timing,
//! `Failed` naming the peer it was waiting for, or `Stopped`.
//!
//! Also the loop of a process that answers each input with one output
//! ([`relay_loop`]): the disturbance, the controller and the ESC bridge.

use std::path::PathBuf;
use std::process::ExitCode;

use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::ZeroCopySend;
use rig_msgs::{
    BadCode, FailureKind, ProcessRole, ProcessState, RunControl, RunMode, Stamped, TickTiming,
    Timed, TimingReport,
};
use serde::Serialize;
use serde::de::DeserializeOwned;

use crate::handover::{Handover, HandoverError, RunPlan};
use crate::ipc::{self, IpcError, Transport, Waker};
use crate::pacing::{Lockstep, Pacing, Realtime};
use crate::realtime;
use crate::shell::{START_TIMEOUT, Shell};
use crate::tick_timing::ProcessTiming;

/// Why a process stopped before finishing its ticks.
#[derive(Debug, thiserror::Error)]
pub enum ProcessError {
    /// iceoryx2 refused an operation (node, service, port, send, wait).
    #[error(transparent)]
    Ipc(#[from] IpcError),
    /// An input did not arrive within the input timeout: its producer is
    /// dead or stalled.
    #[error("no input from {peer} for tick {tick} within {waited_ms} ms ({peer} dead or stalled)", peer = peer.name())]
    InputTimeout {
        /// The producer waited for.
        peer: ProcessRole,
        /// The tick whose input is missing.
        tick: u64,
        /// How long this process waited, ms.
        waited_ms: u64,
    },
    /// An input carried a stamp this process cannot use (lockstep: any
    /// other tick; realtime: a tick the producer cannot have reached).
    #[error("input from {peer} stamped tick {received}, expected tick {expected}", peer = peer.name())]
    StaleInput {
        /// The producer.
        peer: ProcessRole,
        /// The tick this process was at.
        expected: u64,
        /// The tick the input was stamped with.
        received: u64,
    },
    /// The launcher's start names another configuration than the handover
    /// this process was started on (a process of another run).
    #[error(
        "launcher runs configuration {launcher:016x}, this process was handed {ours:016x}: same scenario, seed, controller and mode required"
    )]
    ConfigMismatch {
        /// The hash in the launcher's start.
        launcher: u64,
        /// The hash in this process's handover.
        ours: u64,
    },
    /// No start within [`START_TIMEOUT`] of reporting ready.
    #[error("no start from the launcher within {} s", START_TIMEOUT.as_secs())]
    StartTimeout,
    /// A peer wrote a code outside its enum into shared memory.
    #[error("malformed message from a peer: {0}")]
    BadPeer(#[from] BadCode),
    /// The overrun policy's miss limit was reached.
    #[error("{misses} deadline misses by tick {tick} (overrun policy: halt)")]
    DeadlineMisses {
        /// The tick of the miss that reached the limit.
        tick: u64,
        /// Misses counted so far (grace window excluded).
        misses: u64,
    },
    /// The monotonic clock or a timed sleep failed.
    #[error(transparent)]
    Clock(#[from] realtime::RealtimeError),
    /// The handed configuration was refused by the core it builds.
    #[error("the run description cannot be built: {0}")]
    Build(#[from] rig_msgs::InvalidField),
    /// The ESC side (CAN socket, DroneCAN bridge, a silent ESC) failed.
    #[error("ESC link at tick {tick}: {source}")]
    EscLink {
        /// The tick being answered.
        tick: u64,
        /// What failed.
        #[source]
        source: Box<dyn std::error::Error + Send + Sync>,
    },
    /// The launcher sent `Stop`.
    #[error("stopped by the launcher")]
    Stopped,
    /// A stop signal arrived ([`crate::signals`]): someone stopped this
    /// process, or its launcher died.
    #[error("stopped by {} (the launcher died, or the process was told to stop)", crate::signals::name(*signal))]
    Signal {
        /// The signal number.
        signal: i32,
    },
    /// Every tick was done, but the launcher never released the rig.
    #[error(
        "done, but the launcher did not release the rig within {waited_ms} ms (exiting anyway)"
    )]
    NotReleased {
        /// How long this process lingered, ms.
        waited_ms: u64,
    },
}

impl ProcessError {
    pub(crate) fn failure(&self) -> (FailureKind, u32, u64) {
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

/// The tick loop of a process that answers each input with one output:
/// wait for input k from `peer`, compute, publish output k, wake the next
/// process in the chain. Realtime skip-ahead is counted as misses.
#[allow(clippy::too_many_arguments)]
pub fn relay_loop<In, Out>(
    shell: &Shell,
    run: &RunPlan,
    start: &RunControl,
    role: ProcessRole,
    input: (&Subscriber<Transport, In, ()>, ProcessRole),
    output: (&Publisher<Transport, Out, ()>, &'static str),
    next: &Waker,
    compute: impl FnMut(&In) -> Result<Out, ProcessError>,
) -> Result<TimingReport, ProcessError>
where
    In: core::fmt::Debug + ZeroCopySend + Copy + Stamped + 'static,
    Out: core::fmt::Debug + ZeroCopySend + Copy + Timed + 'static,
{
    // The one place the mode is looked at: the loop is built for it.
    match run.mode {
        RunMode::Lockstep => relay_ticks(
            shell,
            run,
            start,
            &Lockstep::new(run, start),
            role,
            input,
            output,
            next,
            compute,
        ),
        RunMode::Realtime => relay_ticks(
            shell,
            run,
            start,
            &Realtime::new(run, start),
            role,
            input,
            output,
            next,
            compute,
        ),
    }
}

/// [`relay_loop`] on a given pacing (for a process whose `compute` needs
/// the pacing too, such as the ESC bridge on CAN).
#[allow(clippy::too_many_arguments)]
pub fn relay_ticks<P, In, Out>(
    shell: &Shell,
    run: &RunPlan,
    start: &RunControl,
    pacing: &P,
    role: ProcessRole,
    (input, peer): (&Subscriber<Transport, In, ()>, ProcessRole),
    (output, what): (&Publisher<Transport, Out, ()>, &'static str),
    next: &Waker,
    mut compute: impl FnMut(&In) -> Result<Out, ProcessError>,
) -> Result<TimingReport, ProcessError>
where
    P: Pacing,
    In: core::fmt::Debug + ZeroCopySend + Copy + Stamped + 'static,
    Out: core::fmt::Debug + ZeroCopySend + Copy + Timed + 'static,
{
    let mut timing = ProcessTiming::new(run, pacing, role);
    let mut tick = 0;
    while tick < start.ticks {
        let waiting_since = realtime::monotonic_now_ns();
        let sample = shell.await_input(input, tick, peer, pacing)?;
        timing.skipped(tick, sample.stamp().tick)?;
        tick = sample.stamp().tick;
        let release = pacing.consumer_release(tick, waiting_since);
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
pub fn run_process<Config, Built>(
    role: ProcessRole,
    setup: impl FnOnce(&Shell, &RunPlan, Config) -> Result<Built, ProcessError>,
    tick_loop: impl FnOnce(
        &Shell,
        &RunPlan,
        &RunControl,
        &mut Built,
    ) -> Result<TimingReport, ProcessError>,
) -> ExitCode
where
    Config: Serialize + DeserializeOwned,
{
    let handover =
        match ProcessArgs::parse(role).and_then(|args| Ok(Handover::<Config>::load(&args.run)?)) {
            Ok(handover) => handover,
            Err(ArgsError::Help(text)) => {
                print!("{text}");
                return ExitCode::from(exit::DONE);
            }
            Err(error) => {
                eprintln!("{}: error: {error}", role.name());
                return ExitCode::from(exit::BAD_INPUT);
            }
        };
    let Handover {
        run,
        process: config,
    } = handover;
    for warning in realtime::apply(&run.realtime_options()) {
        eprintln!("{}: warning: {warning}", role.name());
    }
    crate::alloc::read_trace_env();
    let shell = match Shell::connect(role, &run) {
        Ok(shell) => shell,
        Err(error) => {
            eprintln!("{}: error: {error}", role.name());
            return ExitCode::from(exit::FAILED);
        }
    };
    let mut built = None;
    let outcome = setup(&shell, &run, config).and_then(|setup| {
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
        Err(error @ ProcessError::Signal { .. }) => {
            eprintln!("{}: {error}", role.name());
            (
                ProcessState::Stopped,
                exit::STOPPED,
                TimingReport::default(),
                None,
            )
        }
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

/// A relay process from start to exit: the disturbance and the
/// controller. It subscribes to `input` (its service and the producer),
/// publishes to `output` (its service and what it is, for errors), wakes
/// `next` after every output, builds its core with `build` from its handover
/// and answers each input with `compute`.
pub fn run_relay<Config, Core, In, Out>(
    role: ProcessRole,
    input: (&'static str, ProcessRole),
    output: (&'static str, &'static str),
    next: ProcessRole,
    build: impl FnOnce(Config) -> Result<Core, ProcessError>,
    mut compute: impl FnMut(&mut Core, &In) -> Out,
) -> ExitCode
where
    Config: Serialize + DeserializeOwned,
    In: core::fmt::Debug + ZeroCopySend + Copy + Stamped + 'static,
    Out: core::fmt::Debug + ZeroCopySend + Copy + Timed + 'static,
{
    let (input_service, peer) = input;
    let (output_service, what) = output;
    run_process(
        role,
        |shell, _run, config: Config| {
            let core = build(config)?;
            let inputs = shell
                .node
                .subscriber::<In>(input_service, crate::ipc::CHAIN_BUFFER)?;
            let outputs = shell.node.publisher::<Out>(output_service)?;
            let next = shell.node.waker(next)?;
            Ok((core, inputs, outputs, next))
        },
        |shell, run, start, (core, inputs, outputs, next)| {
            relay_loop(
                shell,
                run,
                start,
                role,
                (&*inputs, peer),
                (&*outputs, what),
                next,
                |sample| Ok(compute(core, sample)),
            )
        },
    )
}

/// The command line of a process binary: `--run FILE`, the handover the
/// launcher wrote (`rig run` puts it in the run's `logs/` folder), and
/// `--help`/`--version`. Nothing else: every option of the run is in the
/// file.
#[derive(Debug)]
pub struct ProcessArgs {
    /// The handover file.
    pub run: PathBuf,
}

/// Why a process's command line was refused (or answered).
#[derive(Debug, thiserror::Error)]
pub enum ArgsError {
    /// `--help` or `--version`: print this and exit successfully.
    #[error("{0}")]
    Help(String),
    /// Anything else: clap's message, on one line.
    #[error("{}", first_line(.0))]
    Usage(#[source] clap::Error),
    /// No `--run FILE`.
    #[error("--run FILE is required (the run description the launcher writes)")]
    MissingRun,
    /// The handover file could not be read.
    #[error(transparent)]
    Handover(#[from] HandoverError),
}

impl ProcessArgs {
    /// Parses this process's command line.
    pub fn parse(role: ProcessRole) -> Result<Self, ArgsError> {
        Self::parse_from(role.name(), "`rig run`", std::env::args_os())
    }

    /// Parses the command line of the program `name`, whose run
    /// description `started_by` writes (for `--help`).
    pub fn parse_from(
        name: &'static str,
        started_by: &str,
        argv: impl IntoIterator<Item = impl Into<std::ffi::OsString> + Clone>,
    ) -> Result<Self, ArgsError> {
        let command = clap::Command::new(name)
            .version(env!("CARGO_PKG_VERSION"))
            .about(format!("quadrig {name}, started by {started_by}"))
            .arg(
                clap::Arg::new("run")
                    .long("run")
                    .value_name("FILE")
                    .required(true)
                    .value_parser(clap::value_parser!(PathBuf))
                    .help(format!(
                        "The run description {started_by} wrote for this program (TOML)"
                    )),
            );
        match command.try_get_matches_from(argv) {
            Ok(mut matches) => Ok(Self {
                run: matches
                    .remove_one::<PathBuf>("run")
                    .ok_or(ArgsError::MissingRun)?,
            }),
            Err(error) => match error.kind() {
                clap::error::ErrorKind::DisplayHelp | clap::error::ErrorKind::DisplayVersion => {
                    Err(ArgsError::Help(error.to_string()))
                }
                _ => Err(ArgsError::Usage(error)),
            },
        }
    }
}

/// An error and its causes as one line, `outer: cause: …`, leaving out a
/// cause whose text the line already ends with: many errors print their
/// source at the end of their own message (`"{what}: {source}"`) and also
/// return it from `source()`, and printing the chain would repeat it.
pub fn error_line(error: &(dyn std::error::Error + 'static)) -> String {
    let mut line = error.to_string();
    let mut cause = error.source();
    while let Some(inner) = cause {
        let text = inner.to_string();
        if !line.ends_with(&text) {
            line.push_str(": ");
            line.push_str(&text);
        }
        cause = inner.source();
    }
    line
}

/// The first line of clap's message, without its `error: ` prefix (the
/// process prints its own).
fn first_line(error: &clap::Error) -> String {
    let text = error.to_string();
    text.lines()
        .next()
        .unwrap_or_default()
        .trim_start_matches("error: ")
        .to_string()
}
