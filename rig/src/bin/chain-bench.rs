//! `chain-bench`: the rig's chained tick protocol on a chosen transport,
//! with the rig's message types and sizes but no computation, so two
//! transports can be compared on the protocol alone.
//!
//! Four roles, each its own process (started by `rig bench`): the plant
//! sends state k to disturbance and controller, the controller sends a
//! command to the ESC, disturbance and ESC answer the plant, which then
//! starts tick k+1. Transports:
//! - `iceoryx2`: the rig's services and inboxes (rig-ipc), with the same
//!   yield-poll budget before blocking;
//! - `udp`: datagrams on 127.0.0.1, the way PX4 and ArduPilot SITL couple
//!   simulator and autopilot; the same yield-poll budget on a non-blocking
//!   socket, then a blocking receive with a timeout.
//!
//! The plant prints one JSON line: ticks, seconds, ticks per second.

use std::net::UdpSocket;
use std::process::ExitCode;
use std::time::{Duration, Instant};

use clap::Parser;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::ZeroCopySend;
use rig_ipc::ipc::{self, CHAIN_BUFFER, Inbox, RigNode, Transport, Waker};
use rig_msgs::{
    Disturbance, EscFeedback, Health, MotorCommand, PlantState, ProcessRole, ProcessState, Stamp,
    Stamped, services,
};

#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
enum Role {
    Plant,
    Disturbance,
    Controller,
    Esc,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
enum TransportKind {
    Iceoryx2,
    Udp,
}

#[derive(Parser)]
#[command(
    name = "chain-bench",
    about = "quadrig tick-chain transport benchmark (one role per process)"
)]
struct Args {
    #[arg(long, value_enum)]
    role: Role,
    #[arg(long, value_enum)]
    transport: TransportKind,
    /// Benchmark instance id (rig id for iceoryx2; UDP port offset).
    #[arg(long)]
    id: u16,
    #[arg(long, default_value_t = 20_000)]
    ticks: u64,
    /// Yield-poll budget before blocking, µs.
    #[arg(long, default_value_t = 50)]
    spin_us: u64,
}

/// Every wait gives up after this long: a dead peer ends the benchmark.
const TIMEOUT: Duration = Duration::from_secs(5);

fn main() -> ExitCode {
    let args = Args::parse();
    let result = match args.transport {
        TransportKind::Iceoryx2 => iceoryx2_role(&args),
        TransportKind::Udp => udp_role(&args),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(error) => {
            eprintln!(
                "chain-bench {:?}/{:?}: error: {error}",
                args.transport, args.role
            );
            ExitCode::FAILURE
        }
    }
}

fn report(ticks: u64, started: Instant) {
    let seconds = started.elapsed().as_secs_f64();
    println!(
        "{{\"ticks\": {ticks}, \"seconds\": {seconds}, \"ticks_per_s\": {}}}",
        ticks as f64 / seconds.max(1e-9)
    );
}

// ---------------------------------------------------------------- iceoryx2

struct Iox {
    node: RigNode,
    inbox: Inbox,
    spin: Duration,
}

impl Iox {
    fn wait_for<T: core::fmt::Debug + ZeroCopySend + Copy + Stamped + 'static>(
        &self,
        subscriber: &Subscriber<Transport, T, ()>,
        tick: u64,
    ) -> Result<T, String> {
        let started = Instant::now();
        loop {
            while let Some(sample) = ipc::receive(subscriber, "input").map_err(|e| e.to_string())? {
                if sample.stamp().tick == tick {
                    return Ok(sample);
                }
            }
            let elapsed = started.elapsed();
            if elapsed > TIMEOUT {
                return Err(format!("no input for tick {tick} within {TIMEOUT:?}"));
            }
            if elapsed < self.spin {
                std::thread::yield_now();
            } else {
                self.inbox
                    .wait(Duration::from_millis(10))
                    .map_err(|e| e.to_string())?;
            }
        }
    }
}

fn iceoryx2_role(args: &Args) -> Result<(), String> {
    let rig_id = format!("bench{}", args.id);
    let role = match args.role {
        Role::Plant => ProcessRole::Plant,
        Role::Disturbance => ProcessRole::Disturbance,
        Role::Controller => ProcessRole::Controller,
        Role::Esc => ProcessRole::EscBridge,
    };
    let node = RigNode::new(&rig_id, role).map_err(|e| e.to_string())?;
    let inbox = node.inbox(role).map_err(|e| e.to_string())?;
    let iox = Iox {
        node,
        inbox,
        spin: Duration::from_micros(args.spin_us),
    };
    let node = &iox.node;
    let e = |error: ipc::IpcError| error.to_string();
    match args.role {
        Role::Plant => {
            let states: Publisher<Transport, PlantState, ()> =
                node.publisher(services::PLANT_STATE).map_err(e)?;
            let disturbances: Subscriber<Transport, Disturbance, ()> = node
                .subscriber(services::DISTURBANCE, CHAIN_BUFFER)
                .map_err(e)?;
            let feedbacks: Subscriber<Transport, EscFeedback, ()> = node
                .subscriber(services::ESC_FEEDBACK, CHAIN_BUFFER)
                .map_err(e)?;
            let ready: Subscriber<Transport, Health, ()> =
                node.subscriber(services::HEALTH, CHAIN_BUFFER).map_err(e)?;
            let wakers: Vec<Waker> = [ProcessRole::Disturbance, ProcessRole::Controller]
                .iter()
                .map(|role| node.waker(*role))
                .collect::<Result<_, _>>()
                .map_err(e)?;
            // Start barrier: the three others have their ports open.
            let deadline = Instant::now() + TIMEOUT;
            let mut seen = 0;
            while seen < 3 {
                while ipc::receive(&ready, "ready").map_err(e)?.is_some() {
                    seen += 1;
                }
                if Instant::now() > deadline {
                    return Err(format!("only {seen} of 3 peers ready"));
                }
                iox.inbox.wait(Duration::from_millis(5)).map_err(e)?;
            }
            let started = Instant::now();
            for tick in 0..args.ticks {
                let state = PlantState {
                    stamp: Stamp::new(tick, tick),
                    ..Default::default()
                };
                ipc::send(&states, state, "state").map_err(e)?;
                for waker in &wakers {
                    waker.wake().map_err(e)?;
                }
                iox.wait_for(&disturbances, tick)?;
                iox.wait_for(&feedbacks, tick)?;
            }
            report(args.ticks, started);
        }
        Role::Disturbance | Role::Controller => {
            let states: Subscriber<Transport, PlantState, ()> = node
                .subscriber(services::PLANT_STATE, CHAIN_BUFFER)
                .map_err(e)?;
            let (next, waker) = if args.role == Role::Disturbance {
                (
                    services::DISTURBANCE,
                    node.waker(ProcessRole::Plant).map_err(e)?,
                )
            } else {
                (
                    services::MOTOR_COMMAND,
                    node.waker(ProcessRole::EscBridge).map_err(e)?,
                )
            };
            let disturbance_out: Option<Publisher<Transport, Disturbance, ()>> = (args.role
                == Role::Disturbance)
                .then(|| node.publisher(next))
                .transpose()
                .map_err(e)?;
            let command_out: Option<Publisher<Transport, MotorCommand, ()>> = (args.role
                == Role::Controller)
                .then(|| node.publisher(next))
                .transpose()
                .map_err(e)?;
            announce_ready(node, ProcessRole::Plant)?;
            for tick in 0..args.ticks {
                iox.wait_for(&states, tick)?;
                let stamp = Stamp::new(tick, tick);
                if let Some(publisher) = &disturbance_out {
                    ipc::send(
                        publisher,
                        Disturbance {
                            stamp,
                            ..Default::default()
                        },
                        "disturbance",
                    )
                    .map_err(e)?;
                }
                if let Some(publisher) = &command_out {
                    ipc::send(
                        publisher,
                        MotorCommand {
                            stamp,
                            ..Default::default()
                        },
                        "command",
                    )
                    .map_err(e)?;
                }
                waker.wake().map_err(e)?;
            }
        }
        Role::Esc => {
            let commands: Subscriber<Transport, MotorCommand, ()> = node
                .subscriber(services::MOTOR_COMMAND, CHAIN_BUFFER)
                .map_err(e)?;
            let feedbacks: Publisher<Transport, EscFeedback, ()> =
                node.publisher(services::ESC_FEEDBACK).map_err(e)?;
            let waker = node.waker(ProcessRole::Plant).map_err(e)?;
            announce_ready(node, ProcessRole::Plant)?;
            for tick in 0..args.ticks {
                iox.wait_for(&commands, tick)?;
                let stamp = Stamp::new(tick, tick);
                ipc::send(
                    &feedbacks,
                    EscFeedback {
                        stamp,
                        ..Default::default()
                    },
                    "feedback",
                )
                .map_err(e)?;
                waker.wake().map_err(e)?;
            }
        }
    }
    Ok(())
}

fn announce_ready(node: &RigNode, plant: ProcessRole) -> Result<(), String> {
    let e = |error: ipc::IpcError| error.to_string();
    let health: Publisher<Transport, Health, ()> = node.publisher(services::HEALTH).map_err(e)?;
    // The plant's subscriber must exist before the sample is sent.
    std::thread::sleep(Duration::from_millis(200));
    let ready = Health {
        state: ProcessState::Ready as u32,
        ..Default::default()
    };
    ipc::send(&health, ready, "ready").map_err(e)?;
    node.waker(plant).map_err(e)?.wake().map_err(e)
}

// --------------------------------------------------------------------- UDP

/// Ports: base + id·10 + role.
fn port(id: u16, role: Role) -> u16 {
    let offset = match role {
        Role::Plant => 0,
        Role::Disturbance => 1,
        Role::Controller => 2,
        Role::Esc => 3,
    };
    40_000 + (id % 2000) * 10 + offset
}

/// The raw bytes of a `#[repr(C)]` message, as SITL bridges send structs.
fn bytes_of<T: Copy>(value: &T) -> &[u8] {
    // SAFETY: any initialised `Copy` value may be viewed as bytes for the
    // duration of the borrow; the messages are `#[repr(C)]` with explicit
    // padding fields, so every byte is initialised.
    unsafe { std::slice::from_raw_parts((value as *const T).cast::<u8>(), size_of::<T>()) }
}

/// The tick of a received message: its first 8 bytes (every message starts
/// with its `Stamp`); nothing else is interpreted.
fn tick_of(datagram: &[u8]) -> Option<u64> {
    datagram
        .get(..8)
        .map(|bytes| u64::from_ne_bytes(bytes.try_into().unwrap_or([0; 8])))
}

struct Udp {
    socket: UdpSocket,
    spin: Duration,
    buffer: Vec<u8>,
}

impl Udp {
    fn wait_for(&mut self, tick: u64) -> Result<(), String> {
        let started = Instant::now();
        loop {
            let elapsed = started.elapsed();
            if elapsed > TIMEOUT {
                return Err(format!("no datagram for tick {tick} within {TIMEOUT:?}"));
            }
            let spinning = elapsed < self.spin;
            self.socket
                .set_nonblocking(spinning)
                .map_err(|e| e.to_string())?;
            match self.socket.recv(&mut self.buffer) {
                Ok(length) => {
                    if tick_of(&self.buffer[..length]) == Some(tick) {
                        return Ok(());
                    }
                }
                Err(error)
                    if error.kind() == std::io::ErrorKind::WouldBlock
                        || error.kind() == std::io::ErrorKind::TimedOut =>
                {
                    if spinning {
                        std::thread::yield_now();
                    }
                }
                Err(error) => return Err(error.to_string()),
            }
        }
    }

    fn send<T: Copy>(&self, value: &T, to: u16) -> Result<(), String> {
        self.socket
            .send_to(bytes_of(value), ("127.0.0.1", to))
            .map(|_| ())
            .map_err(|e| e.to_string())
    }
}

fn udp_role(args: &Args) -> Result<(), String> {
    let socket =
        UdpSocket::bind(("127.0.0.1", port(args.id, args.role))).map_err(|e| e.to_string())?;
    socket
        .set_read_timeout(Some(Duration::from_millis(10)))
        .map_err(|e| e.to_string())?;
    let mut udp = Udp {
        socket,
        spin: Duration::from_micros(args.spin_us),
        buffer: vec![0; 2048],
    };
    let plant = port(args.id, Role::Plant);
    match args.role {
        Role::Plant => {
            // Start barrier: three "ready" datagrams (tick u64::MAX).
            let deadline = Instant::now() + TIMEOUT;
            let mut seen = 0;
            while seen < 3 {
                if Instant::now() > deadline {
                    return Err(format!("only {seen} of 3 peers ready"));
                }
                if let Ok(length) = udp.socket.recv(&mut udp.buffer)
                    && tick_of(&udp.buffer[..length]) == Some(u64::MAX)
                {
                    seen += 1;
                }
            }
            let started = Instant::now();
            for tick in 0..args.ticks {
                let state = PlantState {
                    stamp: Stamp::new(tick, tick),
                    ..Default::default()
                };
                udp.send(&state, port(args.id, Role::Disturbance))?;
                udp.send(&state, port(args.id, Role::Controller))?;
                udp.wait_for(tick)?;
                udp.wait_for(tick)?;
            }
            report(args.ticks, started);
        }
        role => {
            let ready = Stamp::new(u64::MAX, u64::MAX);
            // Give the plant's socket time to exist.
            std::thread::sleep(Duration::from_millis(200));
            udp.send(&ready, plant)?;
            for tick in 0..args.ticks {
                udp.wait_for(tick)?;
                let stamp = Stamp::new(tick, tick);
                match role {
                    Role::Disturbance => udp.send(
                        &Disturbance {
                            stamp,
                            ..Default::default()
                        },
                        plant,
                    )?,
                    Role::Controller => udp.send(
                        &MotorCommand {
                            stamp,
                            ..Default::default()
                        },
                        port(args.id, Role::Esc),
                    )?,
                    Role::Esc | Role::Plant => udp.send(
                        &EscFeedback {
                            stamp,
                            ..Default::default()
                        },
                        plant,
                    )?,
                }
            }
        }
    }
    Ok(())
}
