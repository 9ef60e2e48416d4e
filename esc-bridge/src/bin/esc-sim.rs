//! `esc-sim`: DroneCAN ESC nodes emulated on a CAN interface, the stand-in
//! for real ESCs on vcan (see `esc_bridge::emulator` for the behaviour).
//! It takes one resolved description, `--run FILE`
//! ([`esc_bridge::setup::EmulatorSetup`]), which `rig esc-sim` (on its own)
//! or `rig run --can` (beside the rig) writes from a scenario's motor model.
//!
//! - lockstep: every RawCommand advances the motors one tick and is answered
//!   at once by one esc.Status per ESC, so a lockstep run through CAN is
//!   deterministic;
//! - realtime: the motors run on this process's own clock (absolute
//!   deadlines, one emulated 1 ms tick per `period_us`, 1 kHz at real
//!   time) with the latest command, and each ESC reports at
//!   `status_rate_hz` of emulated time.
//!
//! In both modes an ESC whose last command is older than
//! `command_timeout_ms` stops its motor, as AP_Periph does: wall time in
//! lockstep, emulated time in realtime (the same at real time).
//! Runs until SIGINT/SIGTERM (the launcher stops it after the run) or
//! `duration_s`; in realtime, if its motors still follow a non-zero
//! command then, until the command timeout stops them. Exit status 0 on a
//! clean stop, 1 on a CAN failure, 2 on bad input.

use std::fs::File;
use std::io::BufWriter;
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant, SystemTime, UNIX_EPOCH};

use esc_bridge::dronecan::CanFrame;
use esc_bridge::dronecan::{NodeId, UniqueId};
use esc_bridge::emulator::{
    EmulatorConfig, EmulatorState, EscEmulator, Event, SavedParams, StateError,
};
use esc_bridge::link::{CanBus, LinkError, LoggedBus};
use esc_bridge::setup::{EmulatorSetup, EmulatorSetupError};
use esc_bridge::socketcan_bus::SocketCanBus;
use esc_bridge::state_file::{read_if_present, write_whole};
use rig_ipc::handover;
use rig_ipc::process::{ArgsError, ProcessArgs, error_line, exit};
use rig_ipc::realtime::{self, Pacer, RealtimeError};
use rig_msgs::{RunMode, TICK_PERIOD_NS, TICK_PERIOD_S};

static STOP: AtomicBool = AtomicBool::new(false);

extern "C" fn on_stop(_signal: libc::c_int) {
    STOP.store(true, Ordering::SeqCst);
}

fn install_stop_handler() {
    // SAFETY: the handler only stores to an atomic (async-signal-safe).
    unsafe {
        libc::signal(libc::SIGINT, on_stop as *const () as libc::sighandler_t);
        libc::signal(libc::SIGTERM, on_stop as *const () as libc::sighandler_t);
    }
}

/// Validated configuration.
struct Resolved {
    setup: EmulatorSetup,
    emulator: EmulatorConfig,
    /// Wall-clock ns per emulated tick.
    period_ns: u64,
    deadline: Option<Instant>,
}

/// Why `esc-sim` stopped early.
#[derive(Debug, thiserror::Error)]
enum ServeError {
    #[error("cannot create the CAN log {path}: {source}")]
    CanLog {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    #[error("CAN receive failed: {0}")]
    Receive(#[source] LinkError),
    #[error(transparent)]
    Link(#[from] LinkError),
    #[error(transparent)]
    Pacing(#[from] RealtimeError),
    #[error(transparent)]
    Config(#[from] esc_bridge::emulator::EmulatorConfigError),
    #[error("cannot save the ESCs' parameters to {path}: {source}")]
    WriteState {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    #[error(transparent)]
    Encode(#[from] esc_bridge::dronecan::EncodeError),
}

/// The parameters saved by an earlier run; none when the file does not
/// exist yet.
fn read_state(path: &Path) -> Result<Vec<(UniqueId, SavedParams)>, StartError> {
    let text = read_if_present(path).map_err(|source| StartError::ReadState {
        path: path.to_path_buf(),
        source,
    })?;
    let Some(text) = text else {
        return Ok(Vec::new());
    };
    EmulatorState::parse(&text).map_err(|source| StartError::State {
        path: path.to_path_buf(),
        source,
    })
}

/// Writes the ESCs' parameters whole.
fn write_state(path: &Path, emulator: &EscEmulator) -> Result<(), ServeError> {
    let failed = |source| ServeError::WriteState {
        path: path.to_path_buf(),
        source,
    };
    let text = EmulatorState::to_toml(emulator.nodes().map(|(id, _, params)| (id, params)))
        .map_err(|error| failed(std::io::Error::other(error)))?;
    write_whole(path, &text).map_err(failed)
}

/// Why `esc-sim` did not start.
#[derive(Debug, thiserror::Error)]
enum StartError {
    #[error("{path}: {source}")]
    State {
        path: PathBuf,
        #[source]
        source: StateError,
    },
    #[error("cannot read the state file {path}: {source}")]
    ReadState {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    #[error(transparent)]
    Args(#[from] ArgsError),
    #[error("{path}: {source}")]
    Setup {
        path: PathBuf,
        #[source]
        source: EmulatorSetupError,
    },
}

fn resolve() -> Result<Resolved, StartError> {
    let args = ProcessArgs::parse_from(
        "esc-sim",
        "`rig esc-sim` or `rig run --can`",
        std::env::args_os(),
    )?;
    let setup: EmulatorSetup = handover::read_toml(&args.run).map_err(ArgsError::from)?;
    let mut emulator = setup
        .emulator_config()
        .map_err(|source| StartError::Setup {
            path: args.run.clone(),
            source,
        })?;
    if let Some(path) = &setup.state_file {
        emulator.restored = read_state(path)?;
    }
    Ok(Resolved {
        period_ns: setup.period_us * 1000,
        deadline: setup
            .duration_s
            .map(|seconds| Instant::now() + Duration::from_secs_f64(seconds)),
        setup,
        emulator,
    })
}

fn main() -> ExitCode {
    let resolved = match resolve() {
        Ok(resolved) => resolved,
        Err(StartError::Args(ArgsError::Help(text))) => {
            print!("{text}");
            return ExitCode::from(exit::DONE);
        }
        Err(error) => {
            eprintln!("esc-sim: error: {}", error_line(&error));
            return ExitCode::from(exit::BAD_INPUT);
        }
    };
    install_stop_handler();
    match serve(resolved) {
        Ok(()) => ExitCode::SUCCESS,
        Err(error) => {
            eprintln!("esc-sim: error: {}", error_line(&error));
            ExitCode::from(exit::FAILED)
        }
    }
}

fn wall_clock_s() -> f64 {
    SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map_or(0.0, |since| since.as_secs_f64())
}

fn serve(resolved: Resolved) -> Result<(), ServeError> {
    let mut emulator = EscEmulator::new(resolved.emulator.clone())?;
    let bus = SocketCanBus::open(&resolved.setup.interface)?;
    let config = &resolved.emulator;
    let ids = match emulator
        .nodes()
        .map(|(_, node, _)| node)
        .collect::<Option<Vec<_>>>()
    {
        Some(ids) => format!(
            "node ids {}",
            ids.iter()
                .map(ToString::to_string)
                .collect::<Vec<_>>()
                .join(", ")
        ),
        None => "some without a node ID, asking for one".to_string(),
    };
    eprintln!(
        "esc-sim: ready on {}: {} ESCs ({ids}), {}, status {} Hz, command timeout {} ms",
        resolved.setup.interface,
        config.esc_count,
        match resolved.setup.mode {
            RunMode::Lockstep => "lockstep mode".to_string(),
            RunMode::Realtime if resolved.period_ns == TICK_PERIOD_NS =>
                "realtime mode".to_string(),
            RunMode::Realtime => format!(
                "realtime mode, slowed (a 1 ms tick every {} µs)",
                resolved.period_ns / 1000
            ),
        },
        1000 / config.status_period_ticks,
        config.command_timeout_ticks
    );
    let outcome = match &resolved.setup.can_log {
        None => {
            let mut bus = bus;
            run(&mut bus, &mut emulator, &resolved)
        }
        Some(path) => {
            let file = File::create(path).map_err(|source| ServeError::CanLog {
                path: path.clone(),
                source,
            })?;
            let mut logged = LoggedBus::new(bus, BufWriter::new(file), wall_clock_s);
            let outcome = run(&mut logged, &mut emulator, &resolved);
            if let Some(error) = logged.log_error.take().or(logged.flush().err()) {
                eprintln!(
                    "esc-sim: warning: the CAN log {} is incomplete: {error}",
                    path.display()
                );
            }
            outcome
        }
    };
    let stats = emulator.stats();
    eprintln!(
        "esc-sim: {} commands, {} command timeouts, {} rejected frames, {} ignored transfers",
        stats.commands, stats.command_timeouts, stats.rejected_frames, stats.ignored_transfers
    );
    outcome
}

/// Sends a batch of frames; a full queue drops the rest of the batch (a
/// real ESC would do the same) and is reported once per occurrence.
fn sender(bus: &mut dyn CanBus) -> impl FnMut(&CanFrame) + '_ {
    let mut failed = false;
    move |frame| {
        if failed {
            return;
        }
        if let Err(error) = bus.send(frame) {
            failed = true;
            eprintln!("esc-sim: warning: frame dropped: {error}");
        }
    }
}

fn run(
    bus: &mut dyn CanBus,
    emulator: &mut EscEmulator,
    resolved: &Resolved,
) -> Result<(), ServeError> {
    let started_ns = realtime::monotonic_now_ns();
    let pacer = Pacer::new(started_ns, resolved.period_ns);
    // Emulated ticks since start, on the wall clock: the emulator's clock
    // for timeouts (one tick per period; lockstep is always at real time).
    let wall_tick = || (realtime::monotonic_now_ns() - started_ns) / resolved.period_ns;
    let now_us = || realtime::monotonic_now_ns() / 1000;
    let mut next_step_tick = 0u64;
    let mut timeouts_reported = 0;
    let state_file = resolved.setup.state_file.as_deref();
    let mut known_ids: Vec<Option<NodeId>> = emulator.nodes().map(|(_, node, _)| node).collect();
    let mut armed = emulator.is_armed();
    let stop_requested =
        || STOP.load(Ordering::SeqCst) || resolved.deadline.is_some_and(|at| Instant::now() >= at);
    // Asked to stop in realtime while its motors still follow a non-zero
    // command (the bridge died without its stop sequence), an ESC keeps
    // them on it until its own command timeout; so does the emulator, and
    // its log shows the motors stopping. Bounded: one timeout and a tick of
    // wall time (none in lockstep, where motors move only on a command).
    let hold = resolved.setup.stop_hold();
    let mut holding_until: Option<Instant> = None;
    loop {
        if stop_requested() {
            if hold.is_zero() || !emulator.holds_a_moving_command() {
                break;
            }
            let now = Instant::now();
            let until = *holding_until.get_or_insert_with(|| {
                eprintln!(
                    "esc-sim: stop requested with the motors on a non-zero command: holding it until the command timeout, as an ESC does"
                );
                now + hold
            });
            if now >= until {
                eprintln!(
                    "esc-sim: warning: commands still arriving {} ms after the stop request: exiting with the motors commanded",
                    hold.as_millis()
                );
                break;
            }
        }
        let time_driven = resolved.setup.mode == RunMode::Realtime || emulator.is_timed_out();
        if time_driven {
            // One motor step per elapsed tick, catching up after a stall so
            // the motors stay on wall time.
            pacer.wait_until_release(next_step_tick)?;
            while let Some(received) = bus.receive(Duration::ZERO).map_err(receive_error)? {
                if !answer_service(bus, emulator, &received, now_us(), state_file)? {
                    emulator.accept(&received, wall_tick(), now_us());
                }
            }
            let now_tick = wall_tick();
            while next_step_tick <= now_tick {
                emulator.step(next_step_tick, now_us(), &mut sender(bus))?;
                next_step_tick += 1;
            }
        } else {
            // Lockstep: wait for the next command, no longer than a short
            // slice (to notice a stop and the command timeout).
            match bus
                .receive(Duration::from_millis(5))
                .map_err(receive_error)?
            {
                Some(received)
                    if answer_service(bus, emulator, &received, now_us(), state_file)? => {}
                Some(received) => {
                    if emulator.accept(&received, wall_tick(), now_us()) == Event::Command {
                        emulator.answer_command(&mut sender(bus))?;
                    }
                }
                None => {
                    if emulator.check_timeout(wall_tick()) {
                        // From now on the stopped motors run on wall time.
                        next_step_tick = wall_tick();
                    }
                }
            }
        }
        for (position, (_, node, _)) in emulator.nodes().enumerate() {
            if let (Some(node), Some(known)) = (node, known_ids.get_mut(position))
                && known.is_none()
            {
                *known = Some(node);
                eprintln!("esc-sim: ESC {position} got node ID {node}");
            }
        }
        if emulator.is_armed() != armed {
            armed = emulator.is_armed();
            eprintln!(
                "esc-sim: {} at {:.3} s",
                if armed {
                    "armed (SafetyState SAFETY_OFF, ArmingStatus FULLY_ARMED)"
                } else {
                    "disarmed: motors held at zero until armed again"
                },
                (wall_tick() as f64) * TICK_PERIOD_S
            );
        }
        let timeouts = emulator.stats().command_timeouts;
        if timeouts > timeouts_reported {
            timeouts_reported = timeouts;
            eprintln!(
                "esc-sim: no RawCommand for {} ms (at {:.3} s): motors stopping",
                resolved.emulator.command_timeout_ticks,
                (wall_tick() as f64) * TICK_PERIOD_S
            );
        }
    }
    Ok(())
}

/// Answers a service request to an emulated node (GetNodeInfo); false
/// for every other frame.
fn answer_service(
    bus: &mut dyn CanBus,
    emulator: &mut EscEmulator,
    received: &esc_bridge::link::Received,
    now_us: u64,
    state_file: Option<&Path>,
) -> Result<bool, ServeError> {
    let esc_bridge::link::Received::Frame(frame) = received else {
        return Ok(false);
    };
    let mut answer = Vec::new();
    let served = emulator.serve(frame, now_us, &mut |frame| answer.push(*frame))?;
    // A save is answered once the file is written, so "ok" means saved.
    if emulator.take_save_request()
        && let Some(path) = state_file
    {
        write_state(path, emulator)?;
        eprintln!("esc-sim: parameters saved to {}", path.display());
    }
    let mut send = sender(bus);
    answer.iter().for_each(&mut send);
    Ok(served)
}

fn receive_error(error: LinkError) -> ServeError {
    ServeError::Receive(error)
}
