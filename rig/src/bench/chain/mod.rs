//! The rig's chained tick protocol on a chosen transport, with the rig's
//! message types and sizes but no computation, so two transports can be
//! compared on the protocol alone: the roles the `chain-bench` binary
//! plays, and the driver that `rig bench` runs them with.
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

mod driver;
mod iceoryx2;
mod udp;

use std::time::{Duration, Instant};

use clap::Parser;
use rig_ipc::ipc::IpcError;

pub(super) use driver::chain;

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

/// The command line of `chain-bench`: one role of one benchmark instance.
#[derive(Parser)]
#[command(
    name = "chain-bench",
    about = "quadrig tick-chain transport benchmark (one role per process)"
)]
pub struct ChainArgs {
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

impl ChainArgs {
    /// Plays the role to the end of the benchmark (the plant prints the
    /// report).
    pub fn run(&self) -> Result<(), ChainError> {
        match self.transport {
            TransportKind::Iceoryx2 => iceoryx2::role(self),
            TransportKind::Udp => udp::role(self),
        }
    }

    /// The process as error messages name it: `chain-bench Udp/Plant`.
    pub fn name(&self) -> String {
        format!("chain-bench {:?}/{:?}", self.transport, self.role)
    }
}

/// Why a role of the tick chain stopped.
#[derive(Debug, thiserror::Error)]
pub enum ChainError {
    /// An iceoryx2 port, inbox or waker failed.
    #[error(transparent)]
    Ipc(#[from] IpcError),
    /// A UDP socket failed.
    #[error(transparent)]
    Io(#[from] std::io::Error),
    /// The input of a tick did not arrive within [`TIMEOUT`] (iceoryx2).
    #[error("no input for tick {tick} within {timeout:?}")]
    NoInput {
        /// The tick waited for.
        tick: u64,
        /// How long the role waited.
        timeout: Duration,
    },
    /// The datagram of a tick did not arrive within [`TIMEOUT`] (UDP).
    #[error("no datagram for tick {tick} within {timeout:?}")]
    NoDatagram {
        /// The tick waited for.
        tick: u64,
        /// How long the role waited.
        timeout: Duration,
    },
    /// The plant's start barrier timed out.
    #[error("only {seen} of 3 peers ready")]
    PeersNotReady {
        /// Peers that reported ready.
        seen: usize,
    },
}

/// Every wait gives up after this long: a dead peer ends the benchmark.
pub const TIMEOUT: Duration = Duration::from_secs(5);

fn report(ticks: u64, started: Instant) {
    let seconds = started.elapsed().as_secs_f64();
    println!(
        "{{\"ticks\": {ticks}, \"seconds\": {seconds}, \"ticks_per_s\": {}}}",
        ticks as f64 / seconds.max(1e-9)
    );
}
