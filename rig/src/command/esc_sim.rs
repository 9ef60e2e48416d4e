//! `rig esc-sim`: emulated DroneCAN ESCs on a CAN interface, on their own
//! (what `rig run --can` starts beside the rig). It resolves the scenario's
//! motor model and the flags into one description, writes it to
//! `OUT/esc-sim.run.toml`, and becomes `esc-sim --run` on it (exec: the
//! same process, so its pid, signals and exit status are the emulator's).

use std::os::unix::process::CommandExt as _;
use std::path::PathBuf;

use anyhow::Context as _;
use esc_bridge::setup::emulator_defaults as defaults;
use esc_bridge::sim::MotorResponse;
use rig::resolve::ModeArg;
use rig_ipc::handover;

use super::load;
use crate::cli::Failure;

/// The arguments of `rig esc-sim`.
#[derive(clap::Args)]
pub struct EscSimArgs {
    /// Scenario whose motor model (speed range, time constant, initial
    /// speed) the emulated motors use.
    scenario: PathBuf,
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
    #[arg(long, default_value_t = defaults::ESC_COUNT, value_parser = clap::value_parser!(u8).range(1..=20))]
    escs: u8,
    /// Node ID of ESC index 0, ESC i having this + i (all within 1..=127);
    /// or `dynamic`: the ESCs have none and ask for one, with ESC index 0,
    /// as out of the box (realtime only).
    #[arg(long, default_value = "20", value_name = "N|dynamic", value_parser = parse_node_id)]
    node_id: NodeIdArg,
    /// With `--node-id dynamic`: ESC i's unique ID is that of the static
    /// ESC with node ID this + i (1..=127; default 20).
    #[arg(long, value_parser = clap::value_parser!(u8).range(1..=127))]
    serial: Option<u8>,
    /// Keep the ESCs' parameters (ESC index, direction, node ID) in this
    /// file when they are told to save, and start from it.
    #[arg(long, value_name = "FILE")]
    state: Option<PathBuf>,
    /// Realtime: esc.Status rate per ESC, Hz (a divisor of 1000: 1, 2, 4, 5,
    /// 8, 10, …, 500, 1000).
    #[arg(long, default_value_t = defaults::STATUS_RATE_HZ)]
    status_rate_hz: u32,
    /// Stop a motor when its last command is this old, ms (1..=60000;
    /// AP_Periph's ESC_CMD_TIMO default is 200).
    #[arg(long, default_value_t = defaults::COMMAND_TIMEOUT_MS, value_parser = clap::value_parser!(u64).range(1..=60_000))]
    command_timeout_ms: u64,
    /// What a RawCommand means to the emulated ESCs: `speed`, a speed
    /// set-point linear up to the scenario's top speed (the simulated
    /// bank's model), or `throttle`, open-loop throttle through a
    /// nonlinear curve (`--thrust-expo`), as real ESCs.
    #[arg(long, value_enum, default_value = "speed")]
    motor: MotorArg,
    /// With `--motor throttle`: the thrust curve's expo e, 0..=1; full
    /// speed · √((1 − e)·t + e·t²) at throttle t.
    /// (default 0.65, ArduPilot's `MOT_THST_EXPO` default).
    #[arg(long)]
    thrust_expo: Option<f64>,
    /// Supply voltage reported in esc.Status, V (0..=100).
    #[arg(long, default_value_t = defaults::SUPPLY_VOLTAGE_V)]
    supply_voltage_v: f32,
    /// Motor temperature reported in esc.StatusExtended, °C (−40..=150; the
    /// emulator has no thermal model).
    #[arg(long, default_value_t = defaults::MOTOR_TEMPERATURE_DEG_C, value_parser = clap::value_parser!(i16).range(-40..=150))]
    motor_temperature_c: i16,
    /// Run the motors without waiting for SafetyState/ArmingStatus.
    #[arg(long)]
    no_arming: bool,
    /// Exit after this many seconds of wall time (default: until SIGTERM);
    /// in realtime, motors still on a non-zero command first run out
    /// their command timeout.
    #[arg(long)]
    duration_s: Option<f64>,
    /// Write every frame sent and received (candump -L format).
    #[arg(long, value_name = "FILE")]
    can_log: Option<PathBuf>,
    /// Folder for the resolved description `esc-sim.run.toml`.
    #[arg(long, default_value = "out/esc-sim")]
    out: PathBuf,
}

/// `--motor`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
enum MotorArg {
    Speed,
    Throttle,
}

/// `--node-id`: a static first node ID, or dynamic allocation.
#[derive(Clone, Copy, Debug)]
enum NodeIdArg {
    Static(u8),
    Dynamic,
}

fn parse_node_id(text: &str) -> Result<NodeIdArg, String> {
    match text {
        "dynamic" => Ok(NodeIdArg::Dynamic),
        _ => match text.parse::<u8>() {
            Ok(id) if (1..=127).contains(&id) => Ok(NodeIdArg::Static(id)),
            _ => Err(format!(
                "`{text}` is neither a node ID in 1..=127 nor `dynamic`"
            )),
        },
    }
}

/// Runs `rig esc-sim`: returns only when the emulator cannot be started.
pub fn execute(args: EscSimArgs) -> Result<(), Failure> {
    let scenario = load(&args.scenario, None)?;
    let mut setup = scenario.emulator_setup(args.can);
    setup.mode = args.mode.into();
    setup.period_us = args.period_us;
    setup.esc_count = args.escs;
    match (args.node_id, args.serial) {
        (NodeIdArg::Static(first), None) => setup.first_node_id = first,
        (NodeIdArg::Static(_), Some(_)) => {
            return Err(Failure::input(anyhow::anyhow!(
                "--serial applies with --node-id dynamic only (a static ESC's unique ID follows its node ID)"
            )));
        }
        (NodeIdArg::Dynamic, serial) => {
            setup.first_node_id = serial.unwrap_or(defaults::FIRST_NODE_ID);
            setup.dynamic_node_ids = true;
        }
    }
    setup.state_file = args.state;
    setup.status_rate_hz = args.status_rate_hz;
    setup.command_timeout_ms = args.command_timeout_ms;
    setup.motor_response = match (args.motor, args.thrust_expo) {
        (MotorArg::Speed, None) => MotorResponse::Speed,
        (MotorArg::Speed, Some(_)) => {
            return Err(Failure::input(anyhow::anyhow!(
                "--thrust-expo applies with --motor throttle only (a speed-following motor has no thrust curve)"
            )));
        }
        (MotorArg::Throttle, expo) => MotorResponse::Throttle {
            thrust_expo: expo.unwrap_or(defaults::THRUST_EXPO),
        },
    };
    setup.supply_voltage_v = args.supply_voltage_v;
    setup.motor_temperature_deg_c = args.motor_temperature_c;
    setup.require_arming = !args.no_arming;
    setup.duration_s = args.duration_s;
    setup.can_log = args.can_log;
    setup.emulator_config().map_err(Failure::input)?;
    std::fs::create_dir_all(&args.out)
        .with_context(|| format!("cannot create {}", args.out.display()))
        .map_err(Failure::output)?;
    let description = args.out.join("esc-sim.run.toml");
    handover::write_toml(&setup, &description).map_err(Failure::output)?;
    let binary = rig::launch::sibling_binary("esc-sim");
    let error = std::process::Command::new(&binary)
        .arg("--run")
        .arg(&description)
        .exec();
    Err(Failure::output(
        anyhow::Error::new(error).context(format!("cannot start {}", binary.display())),
    ))
}
