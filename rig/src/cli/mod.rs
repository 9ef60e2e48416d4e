//! The shape of the `rig` command line: the top-level parser and its list
//! of verbs, and what several verbs share — the `--rerun` sinks, the exit
//! codes and the failure that carries one.

pub mod exit_code;
mod failure;
mod rerun;

use clap::{Parser, Subcommand};

use crate::command::bench::BenchArgs;
use crate::command::can_load::CanLoadArgs;
use crate::command::can_param::CanParamArgs;
use crate::command::can_scan::CanScanArgs;
use crate::command::compare::CompareArgs;
use crate::command::esc_calibrate::EscCalibrateArgs;
use crate::command::esc_sim::EscSimArgs;
use crate::command::esc_test::EscTestArgs;
use crate::command::report::ReportArgs;
use crate::command::run::RunCommandArgs;
use crate::command::sim::SimArgs;

pub use failure::Failure;
pub use rerun::RerunArgs;

/// `rig` and its verb.
#[derive(Parser)]
#[command(
    name = "rig",
    version,
    about = "quadrig: hardware-in-the-loop rig for a shipboard quadrotor"
)]
pub struct Cli {
    /// The verb to run.
    #[command(subcommand)]
    pub command: Command,
}

/// The verbs, each implemented in its own `command/<verb>.rs`.
// Parsed once per invocation and matched at once: the size of its largest
// variant (`run`'s options) costs nothing worth a box.
#[allow(clippy::large_enum_variant)]
#[derive(Subcommand)]
pub enum Command {
    /// Run a scenario in one process; writes telemetry.csv and metrics.json.
    Sim(SimArgs),
    /// Run every attitude law on the same scenario and seed; writes a table and a figure.
    Compare(CompareArgs),
    /// Run the scenario as four processes over iceoryx2 (lockstep or realtime);
    /// writes telemetry.csv, metrics.json and timing.json.
    Run(RunCommandArgs),
    /// Measure: in-process loop vs the four-process rig (lockstep), the tick
    /// chain over iceoryx2 vs UDP loopback, and optionally a realtime soak.
    Bench(BenchArgs),
    /// Bus load of a `candump -L` log (e.g. from `esc-bridge --can-log`) on a
    /// classic CAN bus, per data type, with exact and worst-case bit stuffing.
    CanLoad(CanLoadArgs),
    /// A node's parameters over DroneCAN: list, get, set (and save), e.g. an
    /// ESC's index.
    CanParam(CanParamArgs),
    /// Census of a CAN bus: every node (ID, name, unique ID, health, ESC
    /// indices and rates), the interface's state, other command senders and
    /// allocators; answers allocation requests meanwhile.
    CanScan(CanScanArgs),
    /// Emulated DroneCAN ESCs on a CAN interface, on their own (what
    /// `rig run --can` starts beside the rig): becomes `esc-sim`.
    EscSim(EscSimArgs),
    /// Spin one ESC at a low throttle for a few seconds (motor order and
    /// direction): which node answered, the speed it reached; stops with
    /// zeros, then disarm.
    EscTest(EscTestArgs),
    /// Step the ESCs through throttle levels and fit each one's throttle →
    /// speed curve; writes the calibration file `rig run --esc-calibration`
    /// takes.
    EscCalibrate(EscCalibrateArgs),
    /// Compare on every scenario of a folder and regenerate the README's results section.
    Report(ReportArgs),
}
