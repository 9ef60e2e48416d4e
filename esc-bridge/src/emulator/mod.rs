//! `esc-sim`'s core: N DroneCAN ESC nodes on one bus, as a pure core
//! (frames in, frames out, the tick passed in).
//!
//! Each emulated ESC has its own node id (`first_node_id + index`) and ESC
//! index (`index`, its slot in RawCommand), the same first-order motor
//! model as the simulated bank ([`Motor`]) taking RawCommand either as a
//! speed set-point, as the bank does, or as throttle through a nonlinear
//! curve, as real ESCs do ([`MotorResponse`]), and behaves like an AP_Periph
//! ESC node:
//! - its output stays at zero until it has received
//!   `ardupilot.indication.SafetyState` = SAFETY_OFF and
//!   `uavcan.equipment.safety.ArmingStatus` = FULLY_ARMED (when
//!   `require_arming`);
//! - it follows RawCommand, or RPMCommand as a closed-loop speed
//!   set-point (whichever came last);
//! - it holds the last command for `command_timeout_ticks` (AP_Periph's
//!   `ESC_CMD_TIMO`, 200 ms by default), then zeroes its output;
//! - it reports `esc.Status` every `status_period_ticks` (in realtime
//!   every [`EXTENDED_EVERY`]th followed by `esc.StatusExtended`: the
//!   command it received and the output it applies, its rotor angle, its
//!   timeout and arming state as flags) and `NodeStatus` at 1 Hz.
//!
//! Two ways to drive it:
//! - [`EscEmulator::answer_command`] (lockstep): each RawCommand advances
//!   the motors exactly one tick and is answered by one Status per ESC, so a
//!   run through CAN is a deterministic function of the commands: with the
//!   same motor model, bit-identical to the run with the simulated bank.
//! - [`EscEmulator::step`] (realtime, and lockstep after a command timeout):
//!   one tick of wall time with the latest command; Status when due.
//!
//! Voltage is the configured supply voltage; current and temperature are not
//! modelled and are reported as NaN, which DroneCAN defines as "unknown".

mod node;
mod state;
mod telemetry;

pub use node::{EMULATED_NODE_NAME, SavedParams, emulated_unique_id};
pub use state::{EmulatorState, SavedEsc, StateError};
pub use telemetry::{EXTENDED_EVERY, FLAG_COMMAND_TIMEOUT, FLAG_DISARMED};

use crate::dronecan::{
    Allocation, ArmingStatus, CanFrame, CanId, Message, NodeHealth, NodeId, NodeMode, NodeStatus,
    Priority, RawCommand, Receiver, RpmCommand, SafetyState, UniqueId,
};
use crate::link::Received;
use crate::sim::{Motor, MotorParams, MotorResponse, RAW_COMMAND_MAX, rpm_to_speed, speed_to_raw};
use node::EmulatedNode;

/// Priority of esc.Status (VESC's CANARD_TRANSFER_PRIORITY_LOW).
pub const STATUS_PRIORITY: u8 = 24;
/// Priority of the ESC nodes' NodeStatus.
pub const NODE_STATUS_PRIORITY: u8 = 30;
/// NodeStatus period, ticks (1 Hz).
pub const NODE_STATUS_PERIOD_TICKS: u64 = 1000;

/// Configuration of the emulated ESCs.
#[derive(Clone, Debug)]
pub struct EmulatorConfig {
    /// Number of ESC nodes (1..=20), ESC indices 0..esc_count.
    pub esc_count: usize,
    /// Node id of ESC index 0; ESC i is `first_node_id + i`.
    pub first_node_id: u8,
    /// Motor limits and time constant (the scenario's, as the simulated bank
    /// uses).
    pub motor: MotorParams,
    /// What a RawCommand means to the ESCs: a speed set-point (the
    /// simulated bank's model) or throttle.
    pub response: MotorResponse,
    /// Rotor speed at start-up, rad/s (the scenario's initial speed).
    pub initial_speed_rad_s: f64,
    /// Tick length, s.
    pub dt_s: f64,
    /// Hold the last command this many ticks, then stop the motor.
    pub command_timeout_ticks: u64,
    /// esc.Status period per ESC, ticks (realtime); ESCs are staggered
    /// across the period so their transfers do not collide.
    pub status_period_ticks: u64,
    /// Supply voltage reported in esc.Status, V.
    pub supply_voltage_v: f32,
    /// Motor temperature reported in esc.StatusExtended, °C (the emulator
    /// has no thermal model).
    pub motor_temperature_deg_c: i16,
    /// Stay at zero output until SafetyState and ArmingStatus allow it.
    pub require_arming: bool,
    /// The ESCs have no node ID and ask for one (AP_Periph's `CAN_NODE` =
    /// 0), and start with ESC index 0, as out of the box; `first_node_id +
    /// i` is then only ESC i's serial (its unique ID).
    pub dynamic_node_ids: bool,
    /// Parameters saved by an earlier run, by unique ID (`esc-sim --state`);
    /// ESCs not listed start with their defaults.
    pub restored: Vec<(UniqueId, SavedParams)>,
}

/// Why a configuration was refused.
#[derive(Debug, PartialEq, Eq, thiserror::Error)]
pub enum EmulatorConfigError {
    /// `esc_count` outside 1..=20 (the RawCommand slots).
    #[error("ESC count {0} is out of range 1..=20")]
    EscCount(usize),
    /// The node IDs `first_node_id..first_node_id + esc_count` leave 1..=127.
    #[error("node ids {first}..={last} must lie in 1..=127")]
    NodeIds {
        /// `first_node_id`.
        first: u8,
        /// Node ID the last ESC would get.
        last: usize,
    },
    /// `status_period_ticks` or `command_timeout_ticks` is 0.
    #[error("{what} must be at least 1 tick")]
    ZeroPeriod {
        /// Which setting, e.g. `the status period`.
        what: &'static str,
    },
}

struct EmulatedEsc {
    /// Its node: identity, parameters, services.
    node: EmulatedNode,
    motor: Motor,
    /// Mean rotor speed over the last step, rad/s.
    mean_speed_rad_s: f64,
    /// The command the motor is running on.
    raw: i16,
    /// Command timeouts so far (reported as esc.Status.error_count).
    timeouts: u32,
    /// Rotor angle, degrees in [0, 360) (esc.StatusExtended.motor_angle).
    angle_deg: f64,
    /// esc.Status reports sent in realtime (every
    /// [`EXTENDED_EVERY`]th is followed by StatusExtended).
    reports: u64,
}

/// Counters of what the emulator saw.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct EmulatorStats {
    /// Complete RawCommand transfers decoded.
    pub commands: u64,
    /// Times the last command aged past `command_timeout_ticks`.
    pub command_timeouts: u64,
    /// Frames that could not be used: foreign frames, frames the receiver
    /// refused (bad CAN ID, other data types, sequence or CRC errors) and
    /// payloads that do not decode.
    pub rejected_frames: u64,
    /// Complete transfers of an accepted type the emulator does not act on
    /// (NodeStatus).
    pub ignored_transfers: u64,
}

/// The emulated ESC nodes.
pub struct EscEmulator {
    config: EmulatorConfig,
    escs: Vec<EmulatedEsc>,
    receiver: Receiver,
    /// The latest RawCommand slots and the tick it arrived.
    command: [i16; 20],
    command_len: usize,
    command_tick: Option<u64>,
    /// The latest command was an RPMCommand: `rpm` holds its set-points
    /// (`command_len` of them) and the motors follow them in closed loop.
    rpm_mode: bool,
    rpm: [i32; 20],
    timed_out: bool,
    safety_off: bool,
    armed: bool,
    /// Ticks the motors have run (lockstep: commands answered).
    motor_ticks: u64,
    stats: EmulatorStats,
}

/// What one received frame meant.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Event {
    /// Nothing that changes the motors (continuation frame, heartbeat, …).
    None,
    /// A complete RawCommand.
    Command,
    /// A frame the emulator could not use (counted).
    Rejected,
}

impl EscEmulator {
    /// The ESC nodes of `config`, motors at the initial speed and disarmed;
    /// refuses an ESC count outside 1..=20, node IDs outside 1..=127 and a
    /// zero status period or command timeout.
    pub fn new(config: EmulatorConfig) -> Result<Self, EmulatorConfigError> {
        if !(1..=20).contains(&config.esc_count) {
            return Err(EmulatorConfigError::EscCount(config.esc_count));
        }
        let last = usize::from(config.first_node_id) + config.esc_count - 1;
        if config.first_node_id == 0 || last > 127 {
            return Err(EmulatorConfigError::NodeIds {
                first: config.first_node_id,
                last,
            });
        }
        if config.status_period_ticks == 0 {
            return Err(EmulatorConfigError::ZeroPeriod {
                what: "the status period",
            });
        }
        if config.command_timeout_ticks == 0 {
            return Err(EmulatorConfigError::ZeroPeriod {
                what: "the command timeout",
            });
        }
        let mut escs = Vec::with_capacity(config.esc_count);
        for index in 0..config.esc_count {
            let serial = config.first_node_id + index as u8;
            let unique_id = emulated_unique_id(serial);
            let defaults = if config.dynamic_node_ids {
                SavedParams {
                    esc_index: 0,
                    reversed: false,
                    node_id: 0,
                }
            } else {
                SavedParams {
                    esc_index: index as u8,
                    reversed: false,
                    node_id: serial,
                }
            };
            let params = config
                .restored
                .iter()
                .find(|(id, _)| *id == unique_id)
                .map_or(defaults, |(_, saved)| *saved);
            let motor = Motor::with_response(
                config.motor,
                config.response,
                config.initial_speed_rad_s,
                config.dt_s,
            );
            escs.push(EmulatedEsc {
                node: EmulatedNode::new(unique_id, params, defaults),
                mean_speed_rad_s: config.initial_speed_rad_s,
                motor,
                raw: 0,
                timeouts: 0,
                angle_deg: 0.0,
                reports: 0,
            });
        }
        Ok(Self {
            escs,
            receiver: Receiver::new(&[
                (RawCommand::DATA_TYPE_ID, RawCommand::SIGNATURE),
                (RpmCommand::DATA_TYPE_ID, RpmCommand::SIGNATURE),
                (SafetyState::DATA_TYPE_ID, SafetyState::SIGNATURE),
                (ArmingStatus::DATA_TYPE_ID, ArmingStatus::SIGNATURE),
                (NodeStatus::DATA_TYPE_ID, NodeStatus::SIGNATURE),
                (Allocation::DATA_TYPE_ID, Allocation::SIGNATURE),
            ]),
            command: [0; 20],
            command_len: 0,
            command_tick: None,
            rpm_mode: false,
            rpm: [0; 20],
            timed_out: false,
            safety_off: false,
            armed: false,
            motor_ticks: 0,
            stats: EmulatorStats::default(),
            config,
        })
    }

    /// What the emulator saw so far.
    pub fn stats(&self) -> &EmulatorStats {
        &self.stats
    }

    /// Mean speed of each ESC's motor over the last step, rad/s.
    pub fn mean_speeds_rad_s(&self) -> impl Iterator<Item = f64> + '_ {
        self.escs.iter().map(|esc| esc.mean_speed_rad_s)
    }

    /// Whether the motors may run (arming gate passed).
    pub fn is_armed(&self) -> bool {
        !self.config.require_arming || (self.safety_off && self.armed)
    }

    /// A command (RawCommand, or RPMCommand when `rpm`) was stored at
    /// `tick`: it restarts the timeout.
    fn took_command(&mut self, tick: u64, rpm: bool) -> Event {
        self.rpm_mode = rpm;
        self.command_tick = Some(tick);
        self.timed_out = false;
        self.stats.commands += 1;
        Event::Command
    }

    /// Takes in one frame received at motor tick `tick` (`now_us` for the
    /// reassembly timeout).
    pub fn accept(&mut self, received: &Received, tick: u64, now_us: u64) -> Event {
        let Received::Frame(frame) = received else {
            self.stats.rejected_frames += 1;
            return Event::Rejected;
        };
        let transfer = match self.receiver.accept(frame, now_us) {
            Ok(Some(transfer)) => transfer,
            Ok(None) => return Event::None,
            Err(_) => {
                self.stats.rejected_frames += 1;
                return Event::Rejected;
            }
        };
        let payload = transfer.payload();
        match transfer.data_type_id() {
            Some(RawCommand::DATA_TYPE_ID) => match RawCommand::decode(payload) {
                Ok(command) => {
                    let slots = command.commands();
                    self.command_len = slots.len().min(self.command.len());
                    self.command[..self.command_len].copy_from_slice(&slots[..self.command_len]);
                    self.took_command(tick, false)
                }
                Err(_) => {
                    self.stats.rejected_frames += 1;
                    Event::Rejected
                }
            },
            Some(RpmCommand::DATA_TYPE_ID) => match RpmCommand::decode(payload) {
                Ok(command) => {
                    let slots = command.rpm();
                    self.command_len = slots.len().min(self.rpm.len());
                    self.rpm[..self.command_len].copy_from_slice(&slots[..self.command_len]);
                    self.took_command(tick, true)
                }
                Err(_) => {
                    self.stats.rejected_frames += 1;
                    Event::Rejected
                }
            },
            Some(SafetyState::DATA_TYPE_ID) => match SafetyState::decode(payload) {
                Ok(state) => {
                    self.safety_off = state.status == SafetyState::SAFETY_OFF;
                    Event::None
                }
                Err(_) => {
                    self.stats.rejected_frames += 1;
                    Event::Rejected
                }
            },
            Some(ArmingStatus::DATA_TYPE_ID) => match ArmingStatus::decode(payload) {
                Ok(status) => {
                    self.armed = status.status == ArmingStatus::FULLY_ARMED;
                    Event::None
                }
                Err(_) => {
                    self.stats.rejected_frames += 1;
                    Event::Rejected
                }
            },
            Some(Allocation::DATA_TYPE_ID) => match Allocation::decode(payload) {
                Ok(message) => {
                    // The allocatee runs on the wall clock, as `step`
                    // polls it: see there.
                    for esc in &mut self.escs {
                        esc.node.on_allocation(&message, transfer.source(), now_us);
                    }
                    Event::None
                }
                Err(_) => {
                    self.stats.rejected_frames += 1;
                    Event::Rejected
                }
            },
            _ => {
                self.stats.ignored_transfers += 1;
                Event::None
            }
        }
    }

    /// The command slot of an ESC, after the arming gate and the timeout;
    /// an ESC without a node ID ignores commands. Negative (reverse)
    /// commands are not supported by this motor model and stop it.
    fn effective_raw(&self, esc: &EmulatedEsc) -> i16 {
        if self.timed_out || !self.is_armed() || esc.node.node_id().is_none() {
            return 0;
        }
        let slot = usize::from(esc.node.esc_index());
        if slot < self.command_len {
            self.command[slot].clamp(0, RAW_COMMAND_MAX)
        } else {
            0
        }
    }

    /// Closed loop (RPMCommand): the speed an ESC regulates to, after the
    /// same gate and timeout as a RawCommand; reverse is not supported and
    /// stops the motor, and the set-point is clamped to the top speed.
    fn effective_speed_rad_s(&self, esc: &EmulatedEsc) -> f64 {
        if self.timed_out || !self.is_armed() || esc.node.node_id().is_none() {
            return 0.0;
        }
        let slot = usize::from(esc.node.esc_index());
        let rpm = if slot < self.command_len {
            self.rpm[slot].max(0)
        } else {
            0
        };
        rpm_to_speed(rpm).min(self.config.motor.max_speed_rad_s)
    }

    fn advance_motors(&mut self) {
        for position in 0..self.escs.len() {
            if self.rpm_mode {
                let target = self.effective_speed_rad_s(&self.escs[position]);
                let esc = &mut self.escs[position];
                // What the reports show as throttle: the set-point's share.
                esc.raw = speed_to_raw(target, self.config.motor.max_speed_rad_s);
                esc.mean_speed_rad_s = esc.motor.step_to(target);
                let turned_deg = esc.mean_speed_rad_s.to_degrees() * self.config.dt_s;
                esc.angle_deg = (esc.angle_deg + turned_deg).rem_euclid(360.0);
                continue;
            }
            let raw = self.effective_raw(&self.escs[position]);
            let esc = &mut self.escs[position];
            esc.raw = raw;
            esc.mean_speed_rad_s = esc.motor.step(raw);
            let turned_deg = esc.mean_speed_rad_s.to_degrees() * self.config.dt_s;
            esc.angle_deg = (esc.angle_deg + turned_deg).rem_euclid(360.0);
        }
        self.motor_ticks += 1;
    }

    fn push_node_status(
        &mut self,
        out: &mut impl FnMut(&CanFrame),
    ) -> Result<(), crate::dronecan::EncodeError> {
        let uptime_s = (self.motor_ticks / NODE_STATUS_PERIOD_TICKS) as u32;
        let status = self.node_status(uptime_s);
        let priority = Priority::new(NODE_STATUS_PRIORITY)?;
        for esc in &mut self.escs {
            if let Some(transmitter) = esc.node.transmitter() {
                for frame in transmitter.broadcast(&status, priority)?.as_slice() {
                    out(frame);
                }
            }
        }
        Ok(())
    }

    /// Lockstep: answers the RawCommand just accepted — the motors advance
    /// one tick and every ESC reports its Status (NodeStatus once a second
    /// of motor time).
    pub fn answer_command(
        &mut self,
        out: &mut impl FnMut(&CanFrame),
    ) -> Result<(), crate::dronecan::EncodeError> {
        self.advance_motors();
        for position in 0..self.escs.len() {
            self.push_status(position, out)?;
        }
        if self.motor_ticks.is_multiple_of(NODE_STATUS_PERIOD_TICKS) {
            self.push_node_status(out)?;
        }
        Ok(())
    }

    /// One tick of wall time at tick `tick`: apply the timeout, advance the
    /// motors with the latest command, send the Status of every ESC whose
    /// turn it is and NodeStatus once a second.
    ///
    /// `now_us` is the wall clock, which times the dynamic node ID
    /// allocation requests even when the ticks follow a slowed clock: the
    /// allocator on the other side forgets a stage that does not follow
    /// within its own 500 ms of wall time, so an allocatee on a clock five
    /// times slower would never finish. A real ESC's firmware times it on
    /// its own clock, which is the wall clock.
    pub fn step(
        &mut self,
        tick: u64,
        now_us: u64,
        out: &mut impl FnMut(&CanFrame),
    ) -> Result<(), crate::dronecan::EncodeError> {
        self.check_timeout(tick);
        self.advance_motors();
        for esc in &mut self.escs {
            esc.node.poll_allocation(now_us, out)?;
        }
        let period = self.config.status_period_ticks;
        let count = self.escs.len() as u64;
        for position in 0..self.escs.len() {
            // Stagger: ESC i reports at phase i·period/N within the period.
            let phase = position as u64 * period / count;
            if tick % period == phase {
                self.push_status(position, out)?;
                self.escs[position].reports += 1;
                if self.escs[position].reports.is_multiple_of(EXTENDED_EVERY) {
                    self.push_extended(position, out)?;
                }
            }
        }
        if tick.is_multiple_of(NODE_STATUS_PERIOD_TICKS) {
            self.push_node_status(out)?;
        }
        Ok(())
    }

    /// Every emulated node's NodeStatus: a warning while timed out.
    fn node_status(&self, uptime_s: u32) -> NodeStatus {
        NodeStatus {
            uptime_s,
            health: if self.timed_out {
                NodeHealth::Warning
            } else {
                NodeHealth::Ok
            },
            mode: NodeMode::Operational,
            sub_mode: 0,
            vendor_specific_status_code: 0,
        }
    }

    /// Answers a service request addressed to one of the emulated nodes
    /// (GetNodeInfo, param.GetSet, param.ExecuteOpcode), sending the
    /// response through `out`. Returns false for any other frame, which is
    /// for [`Self::accept`].
    pub fn serve(
        &mut self,
        frame: &CanFrame,
        now_us: u64,
        out: &mut impl FnMut(&CanFrame),
    ) -> Result<bool, crate::dronecan::EncodeError> {
        let Ok(can_id) = CanId::from_raw(frame.id()) else {
            return Ok(false);
        };
        let Some(destination) = can_id.destination() else {
            return Ok(false);
        };
        let uptime_s = (self.motor_ticks / NODE_STATUS_PERIOD_TICKS) as u32;
        let status = self.node_status(uptime_s);
        if let Some(esc) = self
            .escs
            .iter_mut()
            .find(|esc| esc.node.node_id() == Some(destination))
        {
            esc.node.serve(frame, now_us, status, out)?;
        }
        Ok(true)
    }

    /// Every ESC's unique ID, node ID (none while it asks for one) and
    /// parameters, in ESC order.
    pub fn nodes(&self) -> impl Iterator<Item = (&UniqueId, Option<NodeId>, SavedParams)> + '_ {
        self.escs
            .iter()
            .map(|esc| (esc.node.unique_id(), esc.node.node_id(), esc.node.params()))
    }

    /// True once after a node was told to save its parameters (the shell
    /// then writes [`Self::nodes`]' parameters to its state file).
    pub fn take_save_request(&mut self) -> bool {
        let mut requested = false;
        for esc in &mut self.escs {
            requested |= esc.node.take_save_request();
        }
        requested
    }

    /// Zeroes the outputs when the last command is older than the timeout.
    /// Returns true when this call is the one that timed out.
    pub fn check_timeout(&mut self, tick: u64) -> bool {
        let expired = match self.command_tick {
            Some(at) => tick.saturating_sub(at) >= self.config.command_timeout_ticks,
            None => false,
        };
        if expired && !self.timed_out {
            self.timed_out = true;
            self.stats.command_timeouts += 1;
            for esc in &mut self.escs {
                esc.timeouts = esc.timeouts.saturating_add(1);
            }
            return true;
        }
        false
    }

    /// True from a command timeout until the next RawCommand.
    pub fn is_timed_out(&self) -> bool {
        self.timed_out
    }

    /// Whether any ESC drives its motor from the latest command (armed,
    /// with a node ID, a positive command in its slot, not timed out): what
    /// only a zero command or the command timeout ends.
    pub fn holds_a_moving_command(&self) -> bool {
        self.escs.iter().any(|esc| {
            if self.rpm_mode {
                self.effective_speed_rad_s(esc) > 0.0
            } else {
                self.effective_raw(esc) > 0
            }
        })
    }
}
