//! `esc-bridge`: the ESC side of the rig as a process.
//!
//! Without `--can` it answers motor command k with the simulated ESC bank's
//! rotor speeds for the step k → k+1. With `--can IFACE` it sends command k
//! to DroneCAN ESCs as one RawCommand and answers with what their
//! `esc.Status` reports:
//! - lockstep: it waits (bounded by `--timeout-ms`) until every ESC has
//!   reported after the command, so the run is a deterministic function of
//!   the commands (the emulator answers each command once per ESC);
//! - realtime: it takes whatever telemetry has arrived by the time it
//!   answers and reports each ESC's age; an ESC silent for
//!   `--esc-offline-ms` stops the run.
//!
//! On every way out — done, stopped, any failure — it commands zero once and
//! then stops sending, so the ESCs' own command timeout fires as well.

use std::fs::File;
use std::io::BufWriter;
use std::time::{Duration, Instant, SystemTime, UNIX_EPOCH};

use clap::Parser;
use esc_bridge::bridge::{BridgeConfig, CanEscBridge};
use esc_bridge::dronecan::NodeId;
use esc_bridge::link::{CanBus, LoggedBus};
use esc_bridge::socketcan_bus::SocketCanBus;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use rig::process::{CanArgs, ProcessError, ResolvedRun, RunArgs, Shell, relay_loop, run_process};
use rig::sim::{build_esc, esc_motor};
use rig_ipc::ipc::{CHAIN_BUFFER, Transport, Waker};
use rig_ipc::realtime;
use rig_msgs::{
    EscFeedback, MotorCommand, ProcessRole, RunControl, RunMode, TICK_PERIOD_NS, TimingReport,
    services,
};

// Counts every allocation so the run reports its tick loop's (zero).
#[global_allocator]
static ALLOCATOR: rig_ipc::alloc::CountingAllocator = rig_ipc::alloc::CountingAllocator;

#[derive(Parser)]
#[command(name = "esc-bridge", version, about = "quadrig ESC bridge process")]
struct Args {
    #[command(flatten)]
    run: RunArgs,
    #[command(flatten)]
    can: CanArgs,
}

const ROLE: ProcessRole = ProcessRole::EscBridge;

/// Longest single wait for a CAN frame, so a stop is noticed promptly.
const RECEIVE_SLICE: Duration = Duration::from_millis(20);

fn main() -> std::process::ExitCode {
    let args = Args::parse();
    match args.can.can.clone() {
        None => run_simulated(&args.run),
        Some(interface) => run_can(&args, &interface),
    }
}

/// The bridge's place in the tick chain: commands in, feedback out, the
/// plant woken.
type Ports = (
    Subscriber<Transport, MotorCommand, ()>,
    Publisher<Transport, EscFeedback, ()>,
    Waker,
);

fn ports(shell: &Shell) -> Result<Ports, ProcessError> {
    Ok((
        shell
            .node
            .subscriber::<MotorCommand>(services::MOTOR_COMMAND, CHAIN_BUFFER)?,
        shell
            .node
            .publisher::<EscFeedback>(services::ESC_FEEDBACK)?,
        shell.node.waker(ProcessRole::Plant)?,
    ))
}

/// The bridge's tick loop: each motor command answered with `compute`'s
/// feedback.
fn bridge_loop(
    shell: &Shell,
    run: &ResolvedRun,
    start: &RunControl,
    (commands, output, plant): &Ports,
    compute: impl FnMut(&MotorCommand) -> Result<EscFeedback, ProcessError>,
) -> Result<TimingReport, ProcessError> {
    relay_loop(
        shell,
        run,
        start,
        ROLE,
        (commands, ProcessRole::Controller),
        (output, "ESC feedback"),
        plant,
        compute,
    )
}

fn run_simulated(args: &RunArgs) -> std::process::ExitCode {
    run_process(
        ROLE,
        args,
        |shell, run| Ok((build_esc(&run.scenario), ports(shell)?)),
        |shell, run, start, (bank, ports)| {
            let outcome = bridge_loop(shell, run, start, ports, |command| Ok(bank.update(command)));
            // Failsafe: the simulated motors spin down.
            bank.update(&MotorCommand::default());
            outcome
        },
    )
}

fn link_error(tick: u64) -> impl Fn(esc_bridge::link::LinkError) -> ProcessError {
    move |error| ProcessError::EscLink {
        tick,
        detail: error.to_string(),
    }
}

fn bridge_error(tick: u64) -> impl Fn(esc_bridge::bridge::BridgeError) -> ProcessError {
    move |error| ProcessError::EscLink {
        tick,
        detail: error.to_string(),
    }
}

fn wall_clock_s() -> f64 {
    SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map_or(0.0, |since| since.as_secs_f64())
}

fn bridge_config(run: &ResolvedRun, can: &CanArgs) -> Result<BridgeConfig, ProcessError> {
    let node_id = NodeId::new(can.node_id).map_err(|error| ProcessError::EscLink {
        tick: 0,
        detail: format!("--node-id {}: {error}", can.node_id),
    })?;
    let (motor, initial_speed_rad_s) = esc_motor(&run.scenario);
    let ticks = |ms: u64| ms * 1_000_000 / TICK_PERIOD_NS;
    Ok(BridgeConfig {
        node_id,
        esc_map: can.esc_map,
        max_speed_rad_s: motor.max_speed_rad_s,
        initial_speed_rad_s,
        stale_after_ticks: ticks(can.esc_stale_ms),
        offline_after_ticks: ticks(can.esc_offline_ms),
    })
}

/// The bridge's CAN socket, with every frame logged when `--can-log` asks.
enum CanPort {
    Plain(SocketCanBus),
    Logged {
        bus: LoggedBus<SocketCanBus, BufWriter<File>, fn() -> f64>,
        path: std::path::PathBuf,
    },
}

impl CanPort {
    /// Opens `interface`, and creates the log file (before the rig starts,
    /// so a path that cannot be written is refused up front).
    fn open(interface: &str, can_log: Option<&std::path::Path>) -> Result<Self, ProcessError> {
        let bus = SocketCanBus::open(interface).map_err(link_error(0))?;
        let Some(path) = can_log else {
            return Ok(Self::Plain(bus));
        };
        let file = File::create(path).map_err(|error| ProcessError::EscLink {
            tick: 0,
            detail: format!("cannot create --can-log {}: {error}", path.display()),
        })?;
        let clock: fn() -> f64 = wall_clock_s;
        Ok(Self::Logged {
            bus: LoggedBus::new(bus, BufWriter::new(file), clock),
            path: path.to_path_buf(),
        })
    }

    fn bus(&mut self) -> &mut dyn CanBus {
        match self {
            Self::Plain(bus) => bus,
            Self::Logged { bus, .. } => bus,
        }
    }

    /// Flushes the log; a log that lost frames is a warning, not a failure
    /// of the run.
    fn finish_log(&mut self) {
        if let Self::Logged { bus, path } = self
            && let Some(error) = bus.log_error.take().or(bus.flush().err())
        {
            eprintln!(
                "esc-bridge: warning: --can-log {} is incomplete: {error}",
                path.display()
            );
        }
    }
}

fn run_can(args: &Args, interface: &str) -> std::process::ExitCode {
    run_process(
        ROLE,
        &args.run,
        |shell, run| {
            let bridge = CanEscBridge::new(bridge_config(run, &args.can)?);
            let port = CanPort::open(interface, args.can.can_log.as_deref())?;
            Ok((bridge, port, ports(shell)?))
        },
        |shell, run, start, (bridge, port, ports)| {
            let bus = port.bus();
            let outcome = bridge_loop(shell, run, start, ports, |command| {
                answer(bus, bridge, run, shell.input_timeout(), command)
            });
            failsafe(bus, bridge);
            port.finish_log();
            let stats = bridge.stats();
            eprintln!(
                "esc-bridge: CAN {interface}: {} frames sent, {} received, {} esc.Status, {} CRC errors, {} malformed, {} out of sequence, {} lost to receive-queue overflow, {} unexpected, {} send errors, {} stale ESC-ticks",
                stats.frames_sent,
                stats.frames_received,
                stats.status_received,
                stats.crc_errors,
                stats.malformed_frames,
                stats.out_of_sequence_frames,
                stats.rx_overflow_frames,
                stats.unexpected_frames,
                stats.send_errors,
                stats.stale_ticks
            );
            outcome
        },
    )
}

/// One tick through CAN: send command k, collect telemetry, answer.
fn answer(
    bus: &mut dyn CanBus,
    bridge: &mut CanEscBridge,
    run: &ResolvedRun,
    timeout: Duration,
    command: &MotorCommand,
) -> Result<EscFeedback, ProcessError> {
    let tick = command.stamp.tick;
    let frames = bridge.command_frames(command).map_err(bridge_error(tick))?;
    for frame in frames.iter() {
        if let Err(error) = bus.send(frame) {
            bridge.send_failed();
            return Err(link_error(tick)(error));
        }
        bridge.sent(1);
    }
    let now_us = || realtime::monotonic_now_ns() / 1000;
    match run.mode {
        RunMode::Lockstep => {
            let deadline = Instant::now() + timeout;
            while !bridge.all_fresh() {
                let now = Instant::now();
                if now >= deadline {
                    let (motor, esc_index) = bridge.first_not_fresh().unwrap_or((0, 0));
                    return Err(ProcessError::EscLink {
                        tick,
                        detail: format!(
                            "ESC of motor {} (ESC index {esc_index}) sent no esc.Status for RawCommand {tick} within {} ms (ESC off the bus, wrong ESC index, or esc-sim not running)",
                            motor + 1,
                            timeout.as_millis()
                        ),
                    });
                }
                if let Some(received) = bus
                    .receive((deadline - now).min(RECEIVE_SLICE))
                    .map_err(link_error(tick))?
                {
                    bridge.accept(&received, tick, now_us());
                }
            }
        }
        RunMode::Realtime => {
            // Take what has arrived; never wait for telemetry in realtime.
            while let Some(received) = bus.receive(Duration::ZERO).map_err(link_error(tick))? {
                bridge.accept(&received, tick, now_us());
            }
        }
    }
    bridge.rx_overflowed(bus.rx_overflow_frames());
    bridge.feedback(tick).map_err(bridge_error(tick))
}

/// Commands zero once; errors are reported, not retried (the ESCs' own
/// timeout covers a bridge that cannot send any more).
fn failsafe(bus: &mut dyn CanBus, bridge: &mut CanEscBridge) {
    eprintln!("esc-bridge: commanding zero");
    match bridge.zero_command_frames() {
        Ok(frames) => {
            for frame in frames.iter() {
                if let Err(error) = bus.send(frame) {
                    bridge.send_failed();
                    eprintln!("esc-bridge: error: cannot send the zero command: {error}");
                    return;
                }
                bridge.sent(1);
            }
        }
        Err(error) => eprintln!("esc-bridge: error: cannot encode the zero command: {error}"),
    }
}
