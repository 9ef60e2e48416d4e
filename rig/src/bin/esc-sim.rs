//! `esc-sim`: DroneCAN ESC nodes emulated on a CAN interface, the stand-in
//! for real ESCs on vcan (see `esc_bridge::emulator` for the behaviour).
//!
//! - lockstep: every RawCommand advances the motors one tick and is answered
//!   at once by one esc.Status per ESC, so a lockstep run through CAN is
//!   deterministic;
//! - realtime: the motors run on this process's own clock (absolute
//!   deadlines, one emulated 1 ms tick per `--period-us`, 1 kHz at real
//!   time) with the latest command, and each ESC reports at
//!   `--status-rate-hz` of emulated time.
//!
//! In both modes an ESC whose last command is older than
//! `--command-timeout-ms` stops its motor, as AP_Periph does: wall time in
//! lockstep, emulated time in realtime (the same at real time).
//! Runs until SIGINT/SIGTERM (the launcher stops it after the run) or
//! `--duration-s`; exit status 0 on a clean stop, 1 on a CAN failure, 2 on
//! bad input.

use std::fs::File;
use std::io::BufWriter;
use std::process::ExitCode;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant, SystemTime, UNIX_EPOCH};

use anyhow::{Context, bail};
use clap::Parser;
use esc_bridge::dronecan::CanFrame;
use esc_bridge::emulator::{EmulatorConfig, EscEmulator, Event};
use esc_bridge::link::{CanBus, LinkError, LoggedBus};
use esc_bridge::socketcan_bus::SocketCanBus;
use rig::resolve::ModeArg;
use rig_ipc::realtime::{self, Pacer};
use rig_msgs::{TICK_PERIOD_NS, TICK_PERIOD_S};
use rig_scenario::Scenario;

#[derive(Parser)]
#[command(
    name = "esc-sim",
    version,
    about = "emulated DroneCAN ESCs on a CAN interface"
)]
struct Args {
    /// Scenario whose motor model (speed range, time constant, initial
    /// speed) the emulated motors use.
    scenario: std::path::PathBuf,
    /// CAN interface (e.g. vcan0).
    #[arg(long, value_name = "IFACE")]
    can: String,
    /// lockstep: answer each RawCommand at once; realtime: own clock, one
    /// 1 ms tick per `--period-us`.
    #[arg(long, value_enum, default_value = "lockstep")]
    mode: ModeArg,
    /// Realtime: wall-clock µs per emulated 1 ms tick (1000..=10000; 1000 is
    /// real time), the rig's `--period-us`. Status rate and command timeout
    /// are in emulated time, so they slow down with it.
    #[arg(long, default_value_t = 1000, value_parser = clap::value_parser!(u64).range(1000..=10_000))]
    period_us: u64,
    /// Number of ESC nodes (1..=20); ESC i has ESC index i.
    #[arg(long, default_value_t = 4, value_parser = clap::value_parser!(u8).range(1..=20))]
    escs: u8,
    /// Node id of ESC index 0; ESC i is this + i (all within 1..=127).
    #[arg(long, default_value_t = 20, value_parser = clap::value_parser!(u8).range(1..=127))]
    first_node_id: u8,
    /// Realtime: esc.Status rate per ESC, Hz (a divisor of 1000: 1, 2, 4, 5,
    /// 8, 10, …, 500, 1000).
    #[arg(long, default_value_t = 100)]
    status_rate_hz: u32,
    /// Stop a motor when its last command is this old, ms (1..=60000;
    /// AP_Periph's ESC_CMD_TIMO default is 200).
    #[arg(long, default_value_t = 200, value_parser = clap::value_parser!(u64).range(1..=60_000))]
    command_timeout_ms: u64,
    /// Supply voltage reported in esc.Status, V (0..=100).
    #[arg(long, default_value_t = 16.0)]
    supply_voltage_v: f32,
    /// Run the motors without waiting for SafetyState/ArmingStatus.
    #[arg(long)]
    no_arming: bool,
    /// Exit after this many seconds of wall time (default: until SIGTERM).
    #[arg(long)]
    duration_s: Option<f64>,
    /// Write every frame sent and received (candump -L format).
    #[arg(long, value_name = "FILE")]
    can_log: Option<std::path::PathBuf>,
}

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
    emulator: EmulatorConfig,
    mode: ModeArg,
    /// Wall-clock ns per emulated tick.
    period_ns: u64,
    deadline: Option<Instant>,
}

fn resolve(args: &Args) -> anyhow::Result<Resolved> {
    let scenario = Scenario::load(&args.scenario)?;
    if matches!(args.mode, ModeArg::Lockstep) && args.period_us != 1000 {
        bail!(
            "--period-us {}: applies to --mode realtime only (lockstep answers each command at once)",
            args.period_us
        );
    }
    if args.status_rate_hz == 0 || 1000 % args.status_rate_hz != 0 {
        bail!(
            "--status-rate-hz {}: must divide 1000 (1, 2, 4, 5, 8, 10, 20, 25, 40, 50, 100, 125, 200, 250, 500, 1000)",
            args.status_rate_hz
        );
    }
    if !(args.supply_voltage_v.is_finite() && (0.0..=100.0).contains(&args.supply_voltage_v)) {
        bail!(
            "--supply-voltage-v {}: must lie in 0..=100 V",
            args.supply_voltage_v
        );
    }
    let deadline = match args.duration_s {
        None => None,
        Some(seconds) if seconds.is_finite() && seconds > 0.0 && seconds <= 86_400.0 => {
            Some(Instant::now() + Duration::from_secs_f64(seconds))
        }
        Some(seconds) => bail!("--duration-s {seconds}: must lie in (0, 86400] s"),
    };
    let last_node = usize::from(args.first_node_id) + usize::from(args.escs) - 1;
    if last_node > 127 {
        bail!(
            "--first-node-id {} with --escs {}: node ids would reach {last_node}, beyond 127",
            args.first_node_id,
            args.escs
        );
    }
    let (motor, initial_speed_rad_s) = scenario.esc_motor();
    let ms_to_ticks = |ms: u64| ms * 1_000_000 / TICK_PERIOD_NS;
    Ok(Resolved {
        emulator: EmulatorConfig {
            esc_count: usize::from(args.escs),
            first_node_id: args.first_node_id,
            motor,
            initial_speed_rad_s,
            dt_s: TICK_PERIOD_S,
            command_timeout_ticks: ms_to_ticks(args.command_timeout_ms),
            status_period_ticks: u64::from(1000 / args.status_rate_hz),
            supply_voltage_v: args.supply_voltage_v,
            require_arming: !args.no_arming,
        },
        mode: args.mode,
        period_ns: args.period_us * 1000,
        deadline,
    })
}

fn main() -> ExitCode {
    let args = Args::parse();
    let resolved = match resolve(&args) {
        Ok(resolved) => resolved,
        Err(error) => {
            eprintln!("esc-sim: error: {}", rig::error_line(&error));
            return ExitCode::from(2);
        }
    };
    install_stop_handler();
    match serve(&args, resolved) {
        Ok(()) => ExitCode::SUCCESS,
        Err(error) => {
            eprintln!("esc-sim: error: {}", rig::error_line(&error));
            ExitCode::from(1)
        }
    }
}

fn wall_clock_s() -> f64 {
    SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map_or(0.0, |since| since.as_secs_f64())
}

fn serve(args: &Args, resolved: Resolved) -> anyhow::Result<()> {
    let mut emulator = EscEmulator::new(resolved.emulator.clone())?;
    let bus = SocketCanBus::open(&args.can)?;
    let config = &resolved.emulator;
    eprintln!(
        "esc-sim: ready on {}: {} ESCs (node ids {}..={}), {}, status {} Hz, command timeout {} ms",
        args.can,
        config.esc_count,
        config.first_node_id,
        usize::from(config.first_node_id) + config.esc_count - 1,
        match resolved.mode {
            ModeArg::Lockstep => "lockstep mode".to_string(),
            ModeArg::Realtime if resolved.period_ns == TICK_PERIOD_NS =>
                "realtime mode".to_string(),
            ModeArg::Realtime => format!(
                "realtime mode, slowed (a 1 ms tick every {} µs)",
                resolved.period_ns / 1000
            ),
        },
        1000 / config.status_period_ticks,
        config.command_timeout_ticks
    );
    let outcome = match &args.can_log {
        None => {
            let mut bus = bus;
            run(&mut bus, &mut emulator, &resolved)
        }
        Some(path) => {
            let file = File::create(path)
                .with_context(|| format!("cannot create --can-log {}", path.display()))?;
            let mut logged = LoggedBus::new(bus, BufWriter::new(file), wall_clock_s);
            let outcome = run(&mut logged, &mut emulator, &resolved);
            if let Some(error) = logged.log_error.take().or(logged.flush().err()) {
                eprintln!(
                    "esc-sim: warning: --can-log {} is incomplete: {error}",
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
) -> anyhow::Result<()> {
    let started_ns = realtime::monotonic_now_ns();
    let pacer = Pacer::new(started_ns, resolved.period_ns);
    // Emulated ticks since start, on the wall clock: the emulator's clock
    // for timeouts (one tick per period; lockstep is always at real time).
    let wall_tick = || (realtime::monotonic_now_ns() - started_ns) / resolved.period_ns;
    let now_us = || realtime::monotonic_now_ns() / 1000;
    let mut next_step_tick = 0u64;
    let mut timeouts_reported = 0;
    let stopping =
        || STOP.load(Ordering::SeqCst) || resolved.deadline.is_some_and(|at| Instant::now() >= at);
    while !stopping() {
        let time_driven = matches!(resolved.mode, ModeArg::Realtime) || emulator.is_timed_out();
        if time_driven {
            // One motor step per elapsed tick, catching up after a stall so
            // the motors stay on wall time.
            pacer.wait_until_release(next_step_tick)?;
            while let Some(received) = bus.receive(Duration::ZERO).map_err(receive_error)? {
                emulator.accept(&received, wall_tick(), now_us());
            }
            let now_tick = wall_tick();
            while next_step_tick <= now_tick {
                emulator.step(next_step_tick, &mut sender(bus))?;
                next_step_tick += 1;
            }
        } else {
            // Lockstep: wait for the next command, no longer than a short
            // slice (to notice a stop and the command timeout).
            match bus
                .receive(Duration::from_millis(5))
                .map_err(receive_error)?
            {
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

fn receive_error(error: LinkError) -> anyhow::Error {
    anyhow::Error::new(error).context("CAN receive failed")
}
