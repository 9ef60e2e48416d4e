//! The tick chain over UDP loopback: datagrams on 127.0.0.1, the way PX4
//! and ArduPilot SITL couple simulator and autopilot; the same yield-poll
//! budget on a non-blocking socket, then a blocking receive with a timeout.

use std::net::UdpSocket;
use std::time::{Duration, Instant};

use rig_msgs::{Disturbance, EscFeedback, MotorCommand, PlantState, Stamp};

use super::{ChainArgs, ChainError, Role, TIMEOUT, report};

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
    fn wait_for(&mut self, tick: u64) -> Result<(), ChainError> {
        let started = Instant::now();
        loop {
            let elapsed = started.elapsed();
            if elapsed > TIMEOUT {
                return Err(ChainError::NoDatagram {
                    tick,
                    timeout: TIMEOUT,
                });
            }
            let spinning = elapsed < self.spin;
            self.socket.set_nonblocking(spinning)?;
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
                Err(error) => return Err(error.into()),
            }
        }
    }

    fn send<T: Copy>(&self, value: &T, to: u16) -> Result<(), ChainError> {
        self.socket.send_to(bytes_of(value), ("127.0.0.1", to))?;
        Ok(())
    }
}

/// Plays `args.role` over UDP loopback.
pub(super) fn role(args: &ChainArgs) -> Result<(), ChainError> {
    let socket = UdpSocket::bind(("127.0.0.1", port(args.id, args.role)))?;
    socket.set_read_timeout(Some(Duration::from_millis(10)))?;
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
                    return Err(ChainError::PeersNotReady { seen });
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
