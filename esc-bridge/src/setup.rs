//! What the `esc-bridge` process and `esc-sim` are built from, as the
//! launcher (or `rig esc-sim`) resolved it: the motor model from the
//! scenario, the CAN side from the bench's command line.

use std::path::PathBuf;

use serde::{Deserialize, Deserializer, Serialize, Serializer};

use rig_msgs::{RunMode, TICK_PERIOD_NS, TICK_PERIOD_S};

use crate::bridge::{EscMap, ThrottleLimits};
use crate::calibration::ThrottleCurve;
use crate::emulator::{EmulatorConfig, EmulatorConfigError, EscEmulator};
use crate::sim::{MotorParams, MotorResponse};

/// The ESC process's resolved configuration.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct EscSetup {
    /// The motor model the simulated bank (and RawCommand scaling) uses.
    pub motor: MotorParams,
    /// Rotor speed at tick 0, rad/s (hover, matching the plant's initial
    /// specific force).
    pub initial_speed_rad_s: f64,
    /// DroneCAN ESCs on a CAN interface instead of the simulated bank.
    pub can: Option<CanSetup>,
}

impl EscSetup {
    /// How the bridge turns set-points into RawCommand values: through the
    /// calibration's curves, else linearly to the top speed.
    pub fn command_scaling(&self) -> crate::bridge::CommandScaling {
        match self.can.as_ref().and_then(|can| can.throttle_curves) {
            Some(curves) => crate::bridge::CommandScaling::Calibrated { curves },
            None => crate::bridge::CommandScaling::Linear {
                max_speed_rad_s: self.motor.max_speed_rad_s,
            },
        }
    }

    /// The spool-up before tick 0 of a realtime run on CAN ESCs (none
    /// without CAN): the launcher delays tick 0 by its length, the bridge
    /// ramps over its ramp.
    pub fn spool_up(&self) -> Option<crate::bridge::SpoolUpTiming> {
        let can = self.can.as_ref()?;
        Some(crate::bridge::SpoolUpTiming::new(
            &self.command_scaling(),
            self.initial_speed_rad_s,
            &can.throttle,
        ))
    }
}

/// How the bridge reaches DroneCAN ESCs. Bench configuration: not part of
/// the run's configuration hash.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CanSetup {
    /// SocketCAN interface (can0 on the bench, vcan0 in tests).
    pub interface: String,
    /// Write every frame sent and received here (`candump -L` format).
    pub can_log: Option<PathBuf>,
    /// ESC index of each motor, in motor order 1..4.
    #[serde(serialize_with = "esc_map_text", deserialize_with = "esc_map_parse")]
    pub esc_map: EscMap,
    /// The bridge's own DroneCAN node id, 1..=127.
    pub node_id: u8,
    /// Realtime: telemetry older than this counts as stale, ms of simulated
    /// time.
    pub esc_stale_ms: u64,
    /// Realtime: an ESC silent this long is offline and the run stops, ms of
    /// simulated time.
    pub esc_offline_ms: u64,
    /// The throttle cap and slew limit every RawCommand passes.
    pub throttle: ThrottleLimits,
    /// Each motor's throttle → speed curve, in motor order, from the
    /// calibration file (`rig run --esc-calibration`); none: RawCommand is
    /// scaled linearly to the top speed, as the simulated bank takes it.
    pub throttle_curves: Option<[ThrottleCurve; rig_msgs::MOTOR_COUNT]>,
    /// With the curves: the unique ID (32 hex digits, empty if unknown) of
    /// each motor's ESC when it was calibrated; the bridge refuses a run
    /// whose ESC index is now on another ESC.
    pub calibrated_unique_ids: Option<[String; rig_msgs::MOTOR_COUNT]>,
    /// What the bridge sends: `raw` (RawCommand, throttle) or `rpm`
    /// (RPMCommand, for ESCs in closed-loop speed control).
    pub esc_command: EscCommandKind,
    /// Realtime: the allocation table of the bridge's allocation server,
    /// which runs while the bridge listens before the run; none: the
    /// server is off.
    pub allocation_table: Option<PathBuf>,
}

/// The command type on the bus, as configured.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum EscCommandKind {
    /// `uavcan.equipment.esc.RawCommand`.
    Raw,
    /// `uavcan.equipment.esc.RPMCommand`.
    Rpm,
}

/// `esc_map = "0,1,2,3"`, as on the command line.
fn esc_map_text<S: Serializer>(map: &EscMap, serializer: S) -> Result<S::Ok, S::Error> {
    serializer.serialize_str(&map.to_string())
}

fn esc_map_parse<'de, D: Deserializer<'de>>(deserializer: D) -> Result<EscMap, D::Error> {
    let text = String::deserialize(deserializer)?;
    EscMap::parse(&text).map_err(serde::de::Error::custom)
}

/// Defaults of the emulated ESCs: four nodes from node ID 20, AP_Periph's
/// 200 ms command timeout, a 4S pack, telemetry at 50 Hz (AP_Periph's
/// `ESC_TELEM_RATE` default).
pub mod emulator_defaults {
    /// ESC nodes.
    pub const ESC_COUNT: u8 = 4;
    /// Node ID of ESC index 0.
    pub const FIRST_NODE_ID: u8 = 20;
    /// esc.Status rate per ESC in realtime, Hz.
    pub const STATUS_RATE_HZ: u32 = 50;
    /// Thrust expo of `--motor throttle` (ArduPilot's `MOT_THST_EXPO`
    /// default).
    pub const THRUST_EXPO: f64 = 0.65;
    /// A motor stops when its last command is this old, ms (AP_Periph's
    /// `ESC_CMD_TIMO` default).
    pub const COMMAND_TIMEOUT_MS: u64 = 200;
    /// Supply voltage reported in esc.Status, V.
    pub const SUPPLY_VOLTAGE_V: f32 = 16.0;
    /// Motor temperature reported in esc.StatusExtended, °C: a room.
    pub const MOTOR_TEMPERATURE_DEG_C: i16 = 25;
}

/// What `esc-sim` is built from, resolved by `rig esc-sim` or by the
/// launcher (`rig run --can`) and handed over as one TOML file.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct EmulatorSetup {
    /// SocketCAN interface the emulated ESCs sit on.
    pub interface: String,
    /// lockstep: each RawCommand is answered at once; realtime: the motors
    /// run on the emulator's own clock.
    #[serde(with = "rig_ipc::handover::mode_name")]
    pub mode: RunMode,
    /// Realtime: wall-clock µs per emulated 1 ms tick, 1000..=10000 (1000
    /// is real time); lockstep: 1000.
    pub period_us: u64,
    /// ESC nodes, 1..=20; ESC i has ESC index i.
    pub esc_count: u8,
    /// Node ID of ESC index 0; ESC i has `first_node_id + i`, all within
    /// 1..=127. With `dynamic_node_ids`, only the serial that ESC i's
    /// unique ID is made from.
    pub first_node_id: u8,
    /// The ESCs start without a node ID and ask for one (realtime only),
    /// with ESC index 0, as out of the box.
    pub dynamic_node_ids: bool,
    /// Where the ESCs keep their parameters when told to save (none: they
    /// forget them at exit).
    pub state_file: Option<PathBuf>,
    /// The scenario's motor model.
    pub motor: MotorParams,
    /// What a RawCommand means to the emulated ESCs: `speed` (a set-point,
    /// the simulated bank's model) or `throttle` (with a thrust expo in
    /// 0..=1, as real open-loop ESCs).
    pub motor_response: MotorResponse,
    /// Rotor speed at start-up, rad/s (the scenario's hover speed).
    pub initial_speed_rad_s: f64,
    /// Realtime: esc.Status rate per ESC, Hz of emulated time; divides 1000.
    pub status_rate_hz: u32,
    /// A motor stops when its last command is this old, ms, 1..=60000
    /// (wall time in lockstep, emulated time in realtime).
    pub command_timeout_ms: u64,
    /// Supply voltage reported in esc.Status, V, 0..=100.
    pub supply_voltage_v: f32,
    /// Motor temperature reported in esc.StatusExtended, °C, −40..=150 (the
    /// emulator has no thermal model).
    pub motor_temperature_deg_c: i16,
    /// Keep the motors at zero until SafetyState and ArmingStatus allow
    /// them to run.
    pub require_arming: bool,
    /// Exit after this many seconds of wall time, (0, 86400] (none: until
    /// SIGINT or SIGTERM); then [`Self::stop_hold`] at most.
    pub duration_s: Option<f64>,
    /// Write every frame sent and received here (`candump -L` format).
    pub can_log: Option<PathBuf>,
}

/// Why an [`EmulatorSetup`] was refused: what is wrong and what is allowed.
#[derive(Debug, PartialEq, thiserror::Error)]
pub enum EmulatorSetupError {
    /// A period other than real time in lockstep.
    #[error(
        "a period of {0} µs applies to realtime mode only (lockstep answers each command at once)"
    )]
    LockstepPeriod(u64),
    /// Dynamic node IDs in lockstep.
    #[error(
        "dynamic node IDs need realtime mode (allocation runs on the ESCs' clock; lockstep answers each command at once)"
    )]
    LockstepDynamic,
    /// A period outside 1000..=10000 µs.
    #[error("a period of {0} µs is outside 1000..=10000 µs")]
    Period(u64),
    /// A status rate that does not divide 1000 Hz.
    #[error(
        "a status rate of {0} Hz must divide 1000 (1, 2, 4, 5, 8, 10, 20, 25, 40, 50, 100, 125, 200, 250, 500, 1000)"
    )]
    StatusRate(u32),
    /// A command timeout outside 1..=60000 ms.
    #[error("a command timeout of {0} ms is outside 1..=60000 ms")]
    CommandTimeout(u64),
    /// A supply voltage outside 0..=100 V (or not a number).
    #[error("a supply voltage of {0} V is outside 0..=100 V")]
    SupplyVoltage(f32),
    /// A motor temperature outside −40..=150 °C.
    #[error("a motor temperature of {0} °C is outside -40..=150 °C")]
    MotorTemperature(i16),
    /// A thrust expo outside 0..=1 (or not a number).
    #[error("a thrust expo of {0} is outside 0..=1")]
    ThrustExpo(f64),
    /// A duration outside (0, 86400] s (or not a number).
    #[error("a duration of {0} s is outside (0, 86400] s")]
    Duration(f64),
    /// The ESC count or node IDs the emulator refuses.
    #[error(transparent)]
    Emulator(#[from] EmulatorConfigError),
}

impl EmulatorSetup {
    /// The emulated ESCs of a motor model on `interface`, with the
    /// [`emulator_defaults`], in lockstep at real time.
    pub fn new(interface: String, motor: MotorParams, initial_speed_rad_s: f64) -> Self {
        Self {
            interface,
            mode: RunMode::Lockstep,
            period_us: 1000,
            esc_count: emulator_defaults::ESC_COUNT,
            first_node_id: emulator_defaults::FIRST_NODE_ID,
            dynamic_node_ids: false,
            state_file: None,
            motor,
            motor_response: MotorResponse::Speed,
            initial_speed_rad_s,
            status_rate_hz: emulator_defaults::STATUS_RATE_HZ,
            command_timeout_ms: emulator_defaults::COMMAND_TIMEOUT_MS,
            supply_voltage_v: emulator_defaults::SUPPLY_VOLTAGE_V,
            motor_temperature_deg_c: emulator_defaults::MOTOR_TEMPERATURE_DEG_C,
            require_arming: true,
            duration_s: None,
            can_log: None,
        }
    }

    /// How long a stop request waits for the realtime command timeout, wall
    /// time (one emulated 1 ms tick per period, and one tick more); zero in
    /// lockstep, whose motors move only on a command, so nothing runs on
    /// after one (`esc-sim`'s hold, the launcher's grace for it).
    pub fn stop_hold(&self) -> std::time::Duration {
        match self.mode {
            RunMode::Lockstep => std::time::Duration::ZERO,
            RunMode::Realtime => std::time::Duration::from_micros(
                (self.command_timeout_ms + 1).saturating_mul(self.period_us),
            ),
        }
    }

    /// Checks every setting and gives the emulator core's configuration.
    pub fn emulator_config(&self) -> Result<EmulatorConfig, EmulatorSetupError> {
        if !(1000..=10_000).contains(&self.period_us) {
            return Err(EmulatorSetupError::Period(self.period_us));
        }
        if self.mode == RunMode::Lockstep && self.period_us != 1000 {
            return Err(EmulatorSetupError::LockstepPeriod(self.period_us));
        }
        if self.mode == RunMode::Lockstep && self.dynamic_node_ids {
            return Err(EmulatorSetupError::LockstepDynamic);
        }
        if self.status_rate_hz == 0 || 1000 % self.status_rate_hz != 0 {
            return Err(EmulatorSetupError::StatusRate(self.status_rate_hz));
        }
        if !(1..=60_000).contains(&self.command_timeout_ms) {
            return Err(EmulatorSetupError::CommandTimeout(self.command_timeout_ms));
        }
        if !(self.supply_voltage_v.is_finite() && (0.0..=100.0).contains(&self.supply_voltage_v)) {
            return Err(EmulatorSetupError::SupplyVoltage(self.supply_voltage_v));
        }
        if !(-40..=150).contains(&self.motor_temperature_deg_c) {
            return Err(EmulatorSetupError::MotorTemperature(
                self.motor_temperature_deg_c,
            ));
        }
        if let MotorResponse::Throttle { thrust_expo } = self.motor_response
            && !(0.0..=1.0).contains(&thrust_expo)
        {
            return Err(EmulatorSetupError::ThrustExpo(thrust_expo));
        }
        if let Some(seconds) = self.duration_s
            && !(seconds.is_finite() && seconds > 0.0 && seconds <= 86_400.0)
        {
            return Err(EmulatorSetupError::Duration(seconds));
        }
        let config = EmulatorConfig {
            esc_count: usize::from(self.esc_count),
            first_node_id: self.first_node_id,
            dynamic_node_ids: self.dynamic_node_ids,
            restored: Vec::new(),
            motor: self.motor,
            response: self.motor_response,
            initial_speed_rad_s: self.initial_speed_rad_s,
            dt_s: TICK_PERIOD_S,
            command_timeout_ticks: self.command_timeout_ms * 1_000_000 / TICK_PERIOD_NS,
            status_period_ticks: u64::from(1000 / self.status_rate_hz),
            supply_voltage_v: self.supply_voltage_v,
            motor_temperature_deg_c: self.motor_temperature_deg_c,
            require_arming: self.require_arming,
        };
        // The emulator's own checks (ESC count, node IDs), before any
        // socket is opened.
        EscEmulator::new(config.clone())?;
        Ok(config)
    }
}
