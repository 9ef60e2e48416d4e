//! The CAN side of `esc-bridge`, as a pure core: motor commands in, CAN
//! frames out; CAN frames in, [`EscFeedback`] out. No sockets and no clock:
//! the shell passes every received frame and the tick in.
//!
//! Per tick the bridge sends one `uavcan.equipment.esc.RawCommand` with a
//! slot per ESC ([`EscMap`]: motor i → `cmd[map[i]]`), at a numerically
//! lower (= higher) priority than anything else on the bus so it wins
//! arbitration. It also broadcasts its own `NodeStatus` at 1 Hz and, for
//! AP_Periph-style ESCs that keep their outputs off until told,
//! `ardupilot.indication.SafetyState` = SAFETY_OFF and
//! `uavcan.equipment.safety.ArmingStatus` = FULLY_ARMED at 10 Hz, the first
//! time before the first command.
//!
//! Set-points become RawCommand values through the [`CommandScaling`]
//! (linear, or each ESC's calibrated throttle curve). Every throttle passes
//! the [`Limiter`] (a cap and a slew limit) before it
//! is sent. Every way out of a run ends in the [`StopSequence`]: zero
//! throttle for at least 300 ms, then ArmingStatus DISARMED and SafetyState
//! SAFETY_ON.
//!
//! Telemetry is matched by `esc.Status.esc_index` (the RawCommand slot the
//! ESC is configured for), never by node id, as ArduPilot and PX4 do.
//! An ESC whose telemetry is older than `stale_after_ticks` counts a stale
//! tick; older than `offline_after_ticks` it is offline and the run stops
//! with an error naming it: the plant cannot integrate without rotor speeds.

use rig_msgs::{EscFeedback, EscLinkStats, MOTOR_COUNT, MotorCommand, Stamp};

use crate::dronecan::{
    Allocation, ArmingStatus, EscStatus, EscStatusExtended, Message, NodeHealth, NodeId, NodeMode,
    NodeStatus, Priority, RawCommand, Receiver, RpmCommand, SafetyState, TransferId, Transmitter,
};
use crate::sim::{RAW_COMMAND_MAX, rpm_to_speed, speed_to_rpm};

mod bus_errors;
mod error;
mod esc_map;
mod frames;
mod limits;
pub mod prearm;
mod receive;
mod scaling;
mod spool_up;
mod stop;

pub use error::{BridgeError, UniquePrefix};
pub use esc_map::{EscMap, EscMapError, MAX_ESC_INDEX};
pub use frames::{FrameBatch, MAX_FRAMES_PER_TICK};
pub use limits::{
    DEFAULT_THROTTLE_CAP, DEFAULT_THROTTLE_SLEW_PER_S, Limiter, MAX_THROTTLE_SLEW_PER_S,
    ThrottleLimits, ThrottleLimitsError,
};
pub use scaling::{CommandScaling, EscCommand};
pub use spool_up::{
    SPOOL_UP_HOLD_US, SPOOL_UP_RAMP_US, SPOOL_UP_TOLERANCE, SPOOL_UP_US, ShortMotor, SpoolUpError,
    SpoolUpPlan, SpoolUpTiming,
};
pub use stop::{
    DISARM_PERIOD_US, DISARM_REPEATS, MIN_ZERO_US, STOP_SEQUENCE_US, StopSequence, StopStep,
    ZERO_HOLD_US, ZERO_PERIOD_US,
};

/// An ESC that has never reported gets this long, ticks, before it counts
/// as offline: an ESC still waiting for a node ID sends an allocation
/// request at least once a second, and is then named as such instead.
pub const FIRST_REPORT_TICKS: u64 = 1100;

/// Configuration of the CAN bridge.
#[derive(Clone, Debug)]
pub struct BridgeConfig {
    /// The bridge's own DroneCAN node id (ArduPilot's default is 10).
    pub node_id: NodeId,
    /// Which RawCommand slot drives each motor.
    pub esc_map: EscMap,
    /// How speed set-points become RawCommand values: linear (the
    /// simulated bank's model) or through each ESC's calibrated curve.
    pub scaling: CommandScaling,
    /// What goes on the bus: RawCommand, or RPMCommand for ESCs in
    /// closed-loop speed control.
    pub command: EscCommand,
    /// Rotor speed assumed until an ESC's first Status arrives, rad/s (the
    /// scenario's initial rotor speed).
    pub initial_speed_rad_s: f64,
    /// Telemetry older than this many ticks counts as stale.
    pub stale_after_ticks: u64,
    /// Telemetry older than this many ticks: the ESC is offline (run stops).
    pub offline_after_ticks: u64,
    /// Added to a bus-off's error: the shell's hint on the interface's
    /// bus-off recovery (`restart-ms` 0 keeps it off), none when it is on
    /// or unknown.
    pub restart_hint: Option<String>,
    /// The throttle cap and slew limit. The limiter starts from the
    /// throttle of `initial_speed_rad_s`: the motors spin at that speed
    /// when tick 0 is commanded.
    pub limits: ThrottleLimits,
}

/// Priority of RawCommand: ArduPilot's (HIGH − 1 = 7), well above Status.
pub const COMMAND_PRIORITY: u8 = 7;
/// Priority of SafetyState and ArmingStatus.
pub const ARMING_PRIORITY: u8 = 16;
/// Priority of NodeStatus (the lowest: it is only a heartbeat).
pub const NODE_STATUS_PRIORITY: u8 = 30;
/// NodeStatus period, ticks (1 Hz; the spec allows at most 1 s).
pub const NODE_STATUS_PERIOD_TICKS: u64 = 1000;
/// SafetyState/ArmingStatus period, ticks (10 Hz; AP_Periph wants 2–10 Hz).
pub const ARMING_PERIOD_TICKS: u64 = 100;

/// The latest telemetry of one ESC.
#[derive(Clone, Copy, Debug, Default)]
struct EscTrack {
    status: Option<EscStatus>,
    /// The latest esc.StatusExtended, where the ESC sends it.
    extended: Option<EscStatusExtended>,
    /// Tick at which the latest Status arrived.
    received_tick: u64,
    /// A Status arrived since the last command was sent.
    fresh: bool,
    /// The transfer ID of the latest Status: the next one should follow it.
    status_transfer_id: Option<TransferId>,
}

/// The bridge core.
pub struct CanEscBridge {
    config: BridgeConfig,
    transmitter: Transmitter,
    receiver: Receiver,
    /// A NodeStatus came from our node ID.
    conflict: bool,
    bus_errors: bus_errors::BusErrors,
    /// Allocation requests seen, and the first one's unique-ID prefix.
    waiting: Option<(UniquePrefix, u64)>,
    escs: [EscTrack; MOTOR_COUNT],
    limiters: [Limiter; MOTOR_COUNT],
    last_raw: [i16; MOTOR_COUNT],
    stop: StopSequence,
    stats: EscLinkStats,
    sent_arming: bool,
    /// Our NodeStatus uptime at tick 0, s: the node was on the bus for the
    /// bring-up and the spool-up before it (a monitor takes an uptime that
    /// goes back for a restart).
    uptime_at_tick_zero_s: u32,
}

fn encode_error(what: &'static str) -> impl Fn(crate::dronecan::EncodeError) -> BridgeError {
    move |error| BridgeError::Encode {
        what,
        detail: error.to_string(),
    }
}

impl CanEscBridge {
    /// A bridge with no telemetry yet, listening for esc.Status and
    /// NodeStatus; the first command also sends SafetyState and ArmingStatus.
    pub fn new(config: BridgeConfig) -> Self {
        let limiters = std::array::from_fn(|motor| {
            let initial_raw = config.scaling.raw(motor, config.initial_speed_rad_s);
            Limiter::new(&config.limits, rig_msgs::TICK_PERIOD_S, initial_raw)
        });
        Self {
            transmitter: Transmitter::new(config.node_id),
            receiver: Receiver::new(&[
                (EscStatus::DATA_TYPE_ID, EscStatus::SIGNATURE),
                (
                    EscStatusExtended::DATA_TYPE_ID,
                    EscStatusExtended::SIGNATURE,
                ),
                (NodeStatus::DATA_TYPE_ID, NodeStatus::SIGNATURE),
                (Allocation::DATA_TYPE_ID, Allocation::SIGNATURE),
            ]),
            conflict: false,
            bus_errors: bus_errors::BusErrors::default(),
            waiting: None,
            escs: [EscTrack::default(); MOTOR_COUNT],
            limiters,
            last_raw: [0; MOTOR_COUNT],
            stop: StopSequence::default(),
            stats: EscLinkStats::default(),
            sent_arming: false,
            uptime_at_tick_zero_s: 0,
            config,
        }
    }

    /// Sets how long our node had been on the bus at tick 0, s.
    pub fn set_uptime_at_tick_zero_s(&mut self, uptime_s: u32) {
        self.uptime_at_tick_zero_s = uptime_s;
    }

    /// Our NodeStatus, up `uptime_s`: operational, healthy.
    fn push_node_status(
        &mut self,
        batch: &mut FrameBatch,
        uptime_s: u32,
    ) -> Result<(), BridgeError> {
        let status = NodeStatus {
            uptime_s,
            health: NodeHealth::Ok,
            mode: NodeMode::Operational,
            sub_mode: 0,
            vendor_specific_status_code: 0,
        };
        self.push(batch, &status, NODE_STATUS_PRIORITY, "NodeStatus")
    }

    /// The configuration the bridge was built with.
    pub fn config(&self) -> &BridgeConfig {
        &self.config
    }

    /// Link counters so far (what every [`EscFeedback`] carries).
    pub fn stats(&self) -> &EscLinkStats {
        &self.stats
    }

    /// The tick's command to the ESCs from each motor's limited throttle
    /// (RawCommand units): RawCommand as it is, or RPMCommand at the speed
    /// that throttle stands for on the linear scale, in whole rpm.
    fn push_command(
        &mut self,
        batch: &mut FrameBatch,
        raw: &[i16; MOTOR_COUNT],
    ) -> Result<(), BridgeError> {
        let len = self.config.esc_map.command_len();
        match self.config.command {
            EscCommand::Raw => {
                let mut slots = [0i16; (MAX_ESC_INDEX + 1) as usize];
                for (motor, value) in raw.iter().enumerate() {
                    slots[usize::from(self.config.esc_map.esc_index(motor))] = *value;
                }
                let message = RawCommand::new(&slots[..len]).map_err(encode_error("RawCommand"))?;
                self.push(batch, &message, COMMAND_PRIORITY, "RawCommand")
            }
            EscCommand::Rpm { max_speed_rad_s } => {
                let mut slots = [0i32; (MAX_ESC_INDEX + 1) as usize];
                for (motor, value) in raw.iter().enumerate() {
                    let speed = f64::from(*value) / f64::from(RAW_COMMAND_MAX) * max_speed_rad_s;
                    slots[usize::from(self.config.esc_map.esc_index(motor))] = speed_to_rpm(speed);
                }
                let message = RpmCommand::new(&slots[..len]).map_err(encode_error("RPMCommand"))?;
                self.push(batch, &message, COMMAND_PRIORITY, "RPMCommand")
            }
        }
    }

    fn push<M: Message>(
        &mut self,
        batch: &mut FrameBatch,
        message: &M,
        priority: u8,
        what: &'static str,
    ) -> Result<(), BridgeError> {
        let priority = Priority::new(priority).map_err(encode_error(what))?;
        let frames = self
            .transmitter
            .broadcast(message, priority)
            .map_err(encode_error(what))?;
        batch.push_all(frames.as_slice())
    }

    fn push_arming(&mut self, batch: &mut FrameBatch) -> Result<(), BridgeError> {
        self.sent_arming = true;
        self.push(
            batch,
            &SafetyState {
                status: SafetyState::SAFETY_OFF,
            },
            ARMING_PRIORITY,
            "SafetyState",
        )?;
        self.push(
            batch,
            &ArmingStatus {
                status: ArmingStatus::FULLY_ARMED,
            },
            ARMING_PRIORITY,
            "ArmingStatus",
        )
    }

    /// SafetyState SAFETY_OFF and ArmingStatus FULLY_ARMED, for the shell
    /// to send before the first command (ESCs that keep their outputs off
    /// until armed would drop a command that came first). Nothing once the
    /// stop sequence has begun.
    pub fn arm_frames(&mut self) -> Result<FrameBatch, BridgeError> {
        let mut batch = FrameBatch::default();
        if !self.stop.started() {
            self.push_arming(&mut batch)?;
        }
        Ok(batch)
    }

    /// The frames to send for command k: the RawCommand first, so it is
    /// queued ahead of everything else of the tick, then the heartbeat and
    /// the arming messages when due (the arming before the RawCommand if
    /// [`Self::arm_frames`] was never sent). Every ESC's telemetry becomes
    /// not-fresh until its next Status. Once the stop sequence has begun,
    /// nothing: a stopping bridge never spins a motor again.
    pub fn command_frames(&mut self, command: &MotorCommand) -> Result<FrameBatch, BridgeError> {
        let tick = command.stamp.tick;
        let mut batch = FrameBatch::default();
        if self.stop.started() {
            return Ok(batch);
        }
        if !self.sent_arming {
            self.push_arming(&mut batch)?;
        }
        let mut raw = [0i16; MOTOR_COUNT];
        for (motor, slot) in raw.iter_mut().enumerate() {
            *slot = self.limiters[motor].apply(
                self.config
                    .scaling
                    .raw(motor, command.rotor_speed_cmd_rad_s[motor]),
            );
        }
        self.push_command(&mut batch, &raw)?;
        if tick.is_multiple_of(NODE_STATUS_PERIOD_TICKS) {
            let uptime_s = self
                .uptime_at_tick_zero_s
                .saturating_add((tick / NODE_STATUS_PERIOD_TICKS) as u32);
            self.push_node_status(&mut batch, uptime_s)?;
        }
        if tick.is_multiple_of(ARMING_PERIOD_TICKS) && tick > 0 {
            self.push_arming(&mut batch)?;
        }
        self.last_raw = raw;
        for esc in &mut self.escs {
            esc.fresh = false;
        }
        Ok(batch)
    }

    /// The stop sequence's frames due at `now_us` (a monotonic clock, µs)
    /// and when to call again; `None` once it is over. The first call
    /// starts it; from then on [`Self::command_frames`] sends nothing.
    pub fn stop_frames(&mut self, now_us: u64) -> Result<Option<(FrameBatch, u64)>, BridgeError> {
        let mut batch = FrameBatch::default();
        match self.stop.step(now_us) {
            StopStep::Zero { next_us } => {
                self.push_command(&mut batch, &[0; MOTOR_COUNT])?;
                self.last_raw = [0; MOTOR_COUNT];
                for limiter in &mut self.limiters {
                    limiter.apply(0);
                }
                Ok(Some((batch, next_us)))
            }
            StopStep::Disarm { next_us } => {
                self.push(
                    &mut batch,
                    &ArmingStatus {
                        status: ArmingStatus::DISARMED,
                    },
                    ARMING_PRIORITY,
                    "ArmingStatus",
                )?;
                self.push(
                    &mut batch,
                    &SafetyState {
                        status: SafetyState::SAFETY_ON,
                    },
                    ARMING_PRIORITY,
                    "SafetyState",
                )?;
                Ok(Some((batch, next_us)))
            }
            StopStep::Done => Ok(None),
        }
    }

    /// Counts a frame the shell sent.
    pub fn sent(&mut self, frames: usize) {
        self.stats.frames_sent += frames as u64;
    }

    /// Takes the receive-queue overflow count the bus reports (cumulative
    /// since it was opened).
    pub fn rx_overflowed(&mut self, dropped_frames: u64) {
        self.stats.rx_overflow_frames = u32::try_from(dropped_frames).unwrap_or(u32::MAX);
    }

    /// Counts a frame the bus refused.
    pub fn send_failed(&mut self) {
        self.stats.send_errors = self.stats.send_errors.saturating_add(1);
    }

    /// The feedback for tick `tick` from the latest telemetry of each ESC.
    pub fn feedback(&mut self, tick: u64) -> Result<EscFeedback, BridgeError> {
        let mut feedback = EscFeedback {
            stamp: Stamp::new(tick, tick),
            raw_command: self.last_raw,
            ..Default::default()
        };
        let mut offline: Option<BridgeError> = None;
        self.stats.offline_mask = 0;
        for (motor, esc) in self.escs.iter().enumerate() {
            // Before the first Status, age counts from the start of the run.
            let age = tick.saturating_sub(esc.received_tick);
            feedback.telemetry_age_ticks[motor] = age.min(u64::from(u32::MAX)) as u32;
            if age > self.config.stale_after_ticks {
                self.stats.stale_ticks = self.stats.stale_ticks.saturating_add(1);
            }
            let limit_ticks = match esc.status {
                Some(_) => self.config.offline_after_ticks,
                None => self.config.offline_after_ticks.max(FIRST_REPORT_TICKS),
            };
            if age > limit_ticks {
                self.stats.offline_mask |= 1 << motor;
                offline.get_or_insert(BridgeError::EscOffline {
                    motor,
                    esc_index: self.config.esc_map.esc_index(motor),
                    silent_ticks: age,
                    limit_ticks,
                });
            }
            match &esc.status {
                Some(status) => {
                    feedback.rotor_speed_rad_s[motor] = rpm_to_speed(status.rpm);
                    feedback.voltage_v[motor] = status.voltage_v;
                    feedback.current_a[motor] = status.current_a;
                    feedback.temperature_k[motor] = status.temperature_k;
                    feedback.error_count[motor] = status.error_count;
                }
                None => {
                    feedback.rotor_speed_rad_s[motor] = self.config.initial_speed_rad_s;
                    feedback.voltage_v[motor] = f32::NAN;
                    feedback.current_a[motor] = f32::NAN;
                    feedback.temperature_k[motor] = f32::NAN;
                }
            }
            match &esc.extended {
                Some(extended) => {
                    feedback.esc_input_pct[motor] = f32::from(extended.input_pct);
                    feedback.esc_output_pct[motor] = f32::from(extended.output_pct);
                    feedback.motor_temperature_k[motor] =
                        f32::from(extended.motor_temperature_deg_c) + 273.15;
                    feedback.esc_status_flags[motor] = extended.status_flags;
                }
                None => {
                    feedback.esc_input_pct[motor] = f32::NAN;
                    feedback.esc_output_pct[motor] = f32::NAN;
                    feedback.motor_temperature_k[motor] = f32::NAN;
                }
            }
        }
        feedback.link = self.stats;
        // What makes an ESC go silent is the better message: a node that
        // shares our ID, or ESCs still waiting for one (an ESC that lost its
        // ID mid-run asks for one).
        self.bus_problem()?;
        match offline {
            Some(error) => {
                self.waiting_for_node_id()?;
                Err(error)
            }
            None => Ok(feedback),
        }
    }
}
