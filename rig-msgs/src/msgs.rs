//! Per-tick messages of the rig's chained tick protocol.
//!
//! Tick order (identical in `rig sim` and the multi-process rig):
//! plant publishes [`PlantState`] k → disturbance computes [`Disturbance`] k
//! and controller computes [`MotorCommand`] k from it → ESC side answers
//! [`EscFeedback`] k → the plant integrates from k to k+1 with exactly the
//! inputs stamped k.
//!
//! All vectors are `[f64; 3]` (x, y, z) rather than nalgebra types so the
//! layout is plain `#[repr(C)]` and identical in every process. Quaternions
//! are `[w, x, y, z]`, body-to-world.

use core::mem::size_of;

use iceoryx2::prelude::ZeroCopySend;

/// Number of rotors (and ESCs) on the X quadrotor.
///
/// Motor numbering (PX4 quad-X positions, expressed in the FLU body frame,
/// viewed from above):
///
/// | motor | position      | spin (seen from above) |
/// |-------|---------------|------------------------|
/// | 1     | front-right   | counter-clockwise      |
/// | 2     | rear-left     | counter-clockwise      |
/// | 3     | front-left    | clockwise              |
/// | 4     | rear-right    | clockwise              |
///
/// Array index `i` holds motor `i + 1` everywhere in the rig.
pub const MOTOR_COUNT: usize = 4;

/// The tick period of the rig: 1 ms (1 kHz).
pub const TICK_PERIOD_NS: u64 = 1_000_000;

/// The tick period in seconds, the `dt` every core integrates with.
pub const TICK_PERIOD_S: f64 = 0.001;

/// Simulation time of a tick, s. Every process derives time this one way
/// (tick × period in f64), so all of them agree to the last bit.
pub fn tick_time_s(tick: u64) -> f64 {
    tick as f64 * TICK_PERIOD_S
}

/// Header carried by every message.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, ZeroCopySend)]
pub struct Stamp {
    /// Tick index this message belongs to.
    pub tick: u64,
    /// Simulation time of that tick, ns since the start of the run.
    pub sim_time_ns: u64,
    /// Tick of the input this message was computed from (equal to `tick` for
    /// same-tick products; the plant's state k+1 is computed from inputs k).
    pub source_tick: u64,
}

impl Stamp {
    /// The stamp of tick `tick` computed from the input of `source_tick`.
    pub fn new(tick: u64, source_tick: u64) -> Self {
        Self {
            tick,
            sim_time_ns: tick * TICK_PERIOD_NS,
            source_tick,
        }
    }
}

/// How the producing process ran the tick of a message: wall-clock time,
/// never simulation input. It differs between runs, so telemetry and the
/// determinism contract leave it out; it exists for per-tick timing plots.
/// All zero in `rig sim` (one process, no deadlines).
///
/// Measured at the moment the message is handed to IPC:
/// - lateness: as in the process's `timing.json`, release of the tick
///   (realtime: t0 + k·1 ms; lockstep: when the process began waiting for
///   its input) to having the input;
/// - execution: as in `timing.json`. For the relays, from having the input
///   to handing this message over (the send itself is not in it); for the
///   plant, its previous tick: from its wake-up to the end of the
///   integration that produced this state, the wait for the chain's
///   answers included.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, ZeroCopySend)]
pub struct TickTiming {
    /// Release of the tick to having the input, ns.
    pub lateness_ns: u64,
    /// Having the input to handing this message to IPC (plant: its previous
    /// tick, wake-up to end of integration), ns.
    pub execution_ns: u64,
}

/// Rigid-body state of the vehicle.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, ZeroCopySend)]
#[cfg_attr(
    feature = "serde",
    derive(serde::Serialize, serde::Deserialize),
    serde(deny_unknown_fields)
)]
pub struct VehicleState {
    /// Centre of gravity, world frame, m.
    pub position_world_m: [f64; 3],
    /// CG velocity over ground, world frame, m/s.
    pub velocity_world_m_s: [f64; 3],
    /// Attitude quaternion body→world, `[w, x, y, z]`.
    pub attitude_wxyz: [f64; 4],
    /// ZYX Euler angles `[roll, pitch, yaw]`, rad (derived from the quaternion).
    pub euler_rpy_rad: [f64; 3],
    /// Body angular rate (p, q, r) in the FLU body frame, rad/s.
    pub body_rate_rad_s: [f64; 3],
    /// Specific force an accelerometer would measure, body frame, m/s².
    pub specific_force_body_m_s2: [f64; 3],
}

/// Ship deck state as the plant last received it (relayed to the controller).
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, ZeroCopySend)]
pub struct DeckObservation {
    /// 1 when a deck exists and has been received at least once, else 0.
    /// (Flags are `u8`, not `bool`: a peer may write any byte into shared
    /// memory, and a `bool` that is neither 0 nor 1 is undefined behaviour.)
    pub valid: u8,
    /// Padding to 8-byte alignment, written as zero.
    pub _pad: [u8; 7],
    /// Tick of the disturbance sample this deck state came from.
    pub source_tick: u64,
    /// Deck centre (touchdown point), world frame, m.
    pub position_world_m: [f64; 3],
    /// Deck centre velocity, world frame, m/s.
    pub velocity_world_m_s: [f64; 3],
    /// Deck roll and pitch, rad.
    pub roll_pitch_rad: [f64; 2],
    /// Deck roll and pitch rates, rad/s.
    pub roll_pitch_rate_rad_s: [f64; 2],
}

/// Contact flags of the plant.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, ZeroCopySend)]
pub struct ContactState {
    /// 1 while the vehicle rests on (or is pressed against) the ground or deck.
    pub in_contact: u8,
    /// 1 on the tick the vehicle first touched down after being airborne.
    pub touchdown: u8,
    /// Padding to 8-byte alignment, written as zero.
    pub _pad: [u8; 6],
    /// Vertical speed relative to the surface at the last touchdown, m/s
    /// (negative = descending).
    pub touchdown_relative_vz_m_s: f64,
}

/// Published by the plant at the start of tick k: the state at time k·dt.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, ZeroCopySend)]
#[type_name("rig_msgs::PlantState.v3")]
pub struct PlantState {
    /// Tick k; `source_tick` is the tick of the inputs the state was
    /// integrated from (k−1; 0 for the initial state).
    pub stamp: Stamp,
    /// How the producing process ran this tick (wall clock; not simulation input).
    pub timing: TickTiming,
    /// True state.
    pub truth: VehicleState,
    /// What the sensors report (equal to `truth` when the sensor model is off).
    pub measured: VehicleState,
    /// Rotor speeds the plant integrated with over the last step, rad/s.
    pub rotor_speed_rad_s: [f64; MOTOR_COUNT],
    /// Ground/deck contact at time k·dt.
    pub contact: ContactState,
    /// Ship deck as last received from the disturbance side (tick k−1).
    pub deck: DeckObservation,
}

/// Environment inputs for the step from tick k to k+1.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, ZeroCopySend)]
#[type_name("rig_msgs::Disturbance.v3")]
pub struct Disturbance {
    /// Tick k, computed from [`PlantState`] k.
    pub stamp: Stamp,
    /// How the producing process ran this tick (wall clock; not simulation input).
    pub timing: TickTiming,
    /// Wind velocity at the vehicle, world frame, m/s.
    pub wind_world_m_s: [f64; 3],
    /// External force on the CG, world frame, N.
    pub force_world_n: [f64; 3],
    /// External torque, body frame, N·m.
    pub torque_body_n_m: [f64; 3],
    /// Ship deck at tick k (`valid` false when the scenario has no deck).
    pub deck: DeckObservation,
}

/// Controller internals published with every command, for telemetry.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, ZeroCopySend)]
pub struct ControllerDebug {
    /// Position reference, world frame, m.
    pub position_ref_world_m: [f64; 3],
    /// Attitude reference `[roll, pitch, yaw]`, rad.
    pub attitude_ref_rpy_rad: [f64; 3],
    /// Observer estimate of each attitude angle (ESO z1; PID: the measurement), rad.
    pub eso_z1_rad: [f64; 3],
    /// Observer estimate of each angle rate (ESO z2; PID: the measured rate), rad/s.
    pub eso_z2_rad_s: [f64; 3],
    /// Observer estimate of the total disturbance per axis (ESO z3; PID: 0), rad/s².
    pub eso_z3_rad_s2: [f64; 3],
    /// Body torque the attitude loop asked for, N·m.
    pub torque_cmd_body_n_m: [f64; 3],
    /// Body torque the mixer could deliver after rotor saturation, N·m.
    pub torque_achieved_body_n_m: [f64; 3],
    /// Collective thrust asked for, N.
    pub thrust_cmd_n: f64,
    /// Collective thrust the mixer delivered after rotor saturation, N.
    pub thrust_achieved_n: f64,
    /// 1 when any rotor hit a limit this tick.
    pub saturated: u8,
    /// Padding to 8-byte alignment, written as zero.
    pub _pad: [u8; 7],
}

/// Controller output for tick k.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, ZeroCopySend)]
#[type_name("rig_msgs::MotorCommand.v3")]
pub struct MotorCommand {
    /// Tick k, computed from [`PlantState`] k.
    pub stamp: Stamp,
    /// How the producing process ran this tick (wall clock; not simulation input).
    pub timing: TickTiming,
    /// Rotor speed set-point per motor, rad/s (motor numbering: [`MOTOR_COUNT`]).
    pub rotor_speed_cmd_rad_s: [f64; MOTOR_COUNT],
    /// Controller internals of this tick, for telemetry.
    pub debug: ControllerDebug,
}

/// ESC side's answer for tick k: the rotor speeds the plant integrates with
/// from k to k+1, and what each ESC reports about itself.
///
/// The rotor speed is what a DroneCAN ESC can report: `esc.Status.rpm` is a
/// whole number of rpm (int18), so every ESC backend, the simulated bank
/// included, quantises to whole rpm. That keeps a run through CAN ESCs
/// bit-identical to the same run with the simulated bank.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, ZeroCopySend)]
#[type_name("rig_msgs::EscFeedback.v6")]
pub struct EscFeedback {
    /// Tick k, answering [`MotorCommand`] k.
    pub stamp: Stamp,
    /// How the producing process ran this tick (wall clock; not simulation input).
    pub timing: TickTiming,
    /// Rotor speed per motor over the coming step, rad/s (whole rpm).
    pub rotor_speed_rad_s: [f64; MOTOR_COUNT],
    /// The quantised command each ESC received, DroneCAN RawCommand units
    /// (0..=8191 = 0..100 % of the ESC's speed range).
    pub raw_command: [i16; MOTOR_COUNT],
    /// Ticks since each ESC's telemetry was last refreshed (0: this tick).
    pub telemetry_age_ticks: [u32; MOTOR_COUNT],
    /// Supply voltage each ESC reports, V (NaN: not reported).
    pub voltage_v: [f32; MOTOR_COUNT],
    /// Motor current each ESC reports, A (negative: regeneration; NaN: not reported).
    pub current_a: [f32; MOTOR_COUNT],
    /// ESC temperature, K (NaN: not reported).
    pub temperature_k: [f32; MOTOR_COUNT],
    /// Each ESC's own error counter (`esc.Status.error_count`).
    pub error_count: [u32; MOTOR_COUNT],
    /// The command each ESC says it received, % (`esc.StatusExtended`;
    /// NaN: not reported).
    pub esc_input_pct: [f32; MOTOR_COUNT],
    /// The output each ESC applies to its motor, % (NaN: not reported).
    pub esc_output_pct: [f32; MOTOR_COUNT],
    /// Motor temperature, K (NaN: not reported).
    pub motor_temperature_k: [f32; MOTOR_COUNT],
    /// Each ESC's manufacturer-specific status flags (0: none reported).
    pub esc_status_flags: [u32; MOTOR_COUNT],
    /// Health of the link to the ESCs, cumulative over the run.
    pub link: EscLinkStats,
}

/// Counters of the ESC link, cumulative since the bridge started (all zero
/// with the simulated bank, which has no link).
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, ZeroCopySend)]
#[cfg_attr(feature = "serde", derive(serde::Serialize))]
pub struct EscLinkStats {
    /// CAN frames the bus accepted for sending (RawCommand, NodeStatus,
    /// SafetyState, ArmingStatus).
    pub frames_sent: u64,
    /// Frames read from the bus, of any kind (foreign and bad ones included).
    pub frames_received: u64,
    /// Complete `esc.Status` transfers accepted.
    pub status_received: u64,
    /// Multi-frame transfers dropped because the transfer CRC did not match.
    pub crc_errors: u32,
    /// Frames or transfers that break the protocol: no tail byte, a bad CAN
    /// id, a start frame too short for its CRC, an over-long transfer, a
    /// payload that does not decode.
    pub malformed_frames: u32,
    /// Continuation frames out of sequence: no start of transfer seen, or
    /// the wrong toggle or transfer id. Each is a well-formed frame whose
    /// neighbours went missing or came twice: frames lost (see
    /// `rx_overflow_frames`), a CAN retransmission, or the bridge joining
    /// the bus in the middle of a transfer. The transfer is dropped, the
    /// next one is unaffected.
    pub out_of_sequence_frames: u32,
    /// Frames the kernel dropped because the bridge's receive queue was
    /// full (SocketCAN `SO_RXQ_OVFL`): the bridge did not keep up.
    pub rx_overflow_frames: u32,
    /// Well-formed DroneCAN frames nobody asked for: other data types,
    /// services, Status for an unmapped ESC.
    pub unexpected_frames: u32,
    /// Data frames with an 11-bit identifier (DroneCAN uses only 29-bit ones).
    pub standard_frames: u32,
    /// Remote-transmission requests, either identifier length.
    pub remote_frames: u32,
    /// Error frames from the controller (their conditions are logged).
    pub error_frames: u32,
    /// CAN FD frames (DroneCAN as the ESCs speak it is classic CAN).
    pub fd_frames: u32,
    /// `esc.Status` transfers of mapped ESCs that never arrived, from gaps in
    /// each ESC's transfer IDs (mod 32: a run of 32 or more lost in a row is
    /// seen as fewer).
    pub status_missed: u32,
    /// Allocation requests (nodes asking for a node ID). Fatal only while a
    /// mapped ESC has not reported yet: that ESC is the one waiting.
    pub allocation_requests: u32,
    /// Frames the bus refused to take (e.g. a full transmit queue).
    pub send_errors: u32,
    /// (ESC, tick) pairs at which an ESC's telemetry was older than the
    /// bridge's staleness limit.
    pub stale_ticks: u32,
    /// Bit i set: motor i's ESC is currently offline.
    pub offline_mask: u32,
}

impl DeckObservation {
    /// Whether the deck fields hold a received deck state (`valid != 0`).
    pub fn is_valid(&self) -> bool {
        self.valid != 0
    }
}

impl ContactState {
    /// Whether the vehicle rests on the ground or deck (`in_contact != 0`).
    pub fn is_in_contact(&self) -> bool {
        self.in_contact != 0
    }

    /// Whether this is the touchdown tick (`touchdown != 0`).
    pub fn is_touchdown(&self) -> bool {
        self.touchdown != 0
    }
}

impl ControllerDebug {
    /// Whether any rotor hit a limit this tick (`saturated != 0`).
    pub fn is_saturated(&self) -> bool {
        self.saturated != 0
    }
}

/// A message of the tick chain: it carries the tick it belongs to.
pub trait Stamped {
    /// The message's stamp (tick, simulation time, source tick).
    fn stamp(&self) -> &Stamp;
}

/// A message of the tick chain that carries its producer's [`TickTiming`].
pub trait Timed {
    /// Stores the producer's timing of this tick, just before the send.
    fn set_timing(&mut self, timing: TickTiming);
}

macro_rules! stamped {
    ($($message:ty),*) => {
        $(impl Stamped for $message {
            fn stamp(&self) -> &Stamp {
                &self.stamp
            }
        }
        impl Timed for $message {
            fn set_timing(&mut self, timing: TickTiming) {
                self.timing = timing;
            }
        })*
    };
}

stamped!(PlantState, Disturbance, MotorCommand, EscFeedback);

// The wire contract is fixed-size; a layout change must be deliberate.
const _: () = assert!(size_of::<Stamp>() == 24);
const _: () = assert!(size_of::<VehicleState>() == 152);
const _: () = assert!(size_of::<DeckObservation>() == 96);
const _: () = assert!(size_of::<ContactState>() == 16);
const _: () = assert!(size_of::<TickTiming>() == 16);
const _: () = assert!(size_of::<PlantState>() == 24 + 16 + 152 * 2 + 32 + 16 + 96);
const _: () = assert!(size_of::<Disturbance>() == 24 + 16 + 72 + 96);
const _: () = assert!(size_of::<ControllerDebug>() == 7 * 24 + 16 + 8);
const _: () = assert!(size_of::<MotorCommand>() == 24 + 16 + 32 + 192);
const _: () = assert!(size_of::<EscLinkStats>() == 3 * 8 + 14 * 4);
const _: () = assert!(size_of::<EscFeedback>() == 24 + 16 + 32 + 8 + 9 * 16 + 80);

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn stamp_time_follows_tick() {
        let stamp = Stamp::new(1500, 1499);
        assert_eq!(stamp.sim_time_ns, 1_500_000_000);
        assert_eq!(stamp.source_tick, 1499);
    }
}
