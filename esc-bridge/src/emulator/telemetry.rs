//! What the emulated ESCs report: esc.Status from each motor, and in
//! realtime esc.StatusExtended after every [`EXTENDED_EVERY`]th.

use crate::dronecan::{CanFrame, EscStatus, EscStatusExtended, Message, Priority};
use crate::sim::{RAW_COMMAND_MAX, rpm_to_speed, speed_to_raw, speed_to_rpm};

use super::{EmulatedEsc, EscEmulator, STATUS_PRIORITY};

/// esc.StatusExtended goes out after every this many esc.Status of an ESC
/// in realtime (10 Hz at the default 50 Hz), as "at a lower rate" as the
/// DSDL asks.
pub const EXTENDED_EVERY: u64 = 5;
/// esc.StatusExtended.status_flags bit: the last command timed out, the
/// output is held at zero (the emulator's own flags; the DSDL leaves them
/// to the manufacturer).
pub const FLAG_COMMAND_TIMEOUT: u32 = 1 << 0;
/// esc.StatusExtended.status_flags bit: not armed (SafetyState or
/// ArmingStatus withholds the output).
pub const FLAG_DISARMED: u32 = 1 << 1;

impl EscEmulator {
    fn status_of(&self, esc: &EmulatedEsc) -> EscStatus {
        EscStatus {
            error_count: esc.timeouts,
            voltage_v: self.config.supply_voltage_v,
            current_a: f32::NAN,
            temperature_k: f32::NAN,
            rpm: speed_to_rpm(esc.mean_speed_rad_s),
            power_rating_pct: Self::pct(esc.raw),
            esc_index: esc.node.esc_index(),
        }
    }

    /// Broadcasts `message` from the ESC at `position`, at the telemetry
    /// priority.
    fn broadcast_from<M: Message>(
        &mut self,
        position: usize,
        message: &M,
        out: &mut impl FnMut(&CanFrame),
    ) -> Result<(), crate::dronecan::EncodeError> {
        let priority = Priority::new(STATUS_PRIORITY)?;
        // A node without an ID sends nothing but its allocation requests.
        if let Some(transmitter) = self.escs[position].node.transmitter() {
            for frame in transmitter.broadcast(message, priority)?.as_slice() {
                out(frame);
            }
        }
        Ok(())
    }

    pub(super) fn push_status(
        &mut self,
        position: usize,
        out: &mut impl FnMut(&CanFrame),
    ) -> Result<(), crate::dronecan::EncodeError> {
        let status = self.status_of(&self.escs[position]);
        self.broadcast_from(position, &status, out)
    }

    /// A percentage of full-scale RawCommand, rounded, 0..=100.
    fn pct(raw: i16) -> u8 {
        let raw = i32::from(raw.clamp(0, RAW_COMMAND_MAX));
        ((raw * 100 + i32::from(RAW_COMMAND_MAX) / 2) / i32::from(RAW_COMMAND_MAX)) as u8
    }

    fn extended_of(&self, esc: &EmulatedEsc) -> EscStatusExtended {
        let slot = usize::from(esc.node.esc_index());
        let received = match (slot < self.command_len, self.rpm_mode) {
            (false, _) => 0,
            (true, false) => self.command[slot],
            (true, true) => speed_to_raw(
                rpm_to_speed(self.rpm[slot]),
                self.config.motor.max_speed_rad_s,
            ),
        };
        let mut status_flags = 0;
        if self.timed_out {
            status_flags |= FLAG_COMMAND_TIMEOUT;
        }
        if !self.is_armed() {
            status_flags |= FLAG_DISARMED;
        }
        EscStatusExtended {
            input_pct: Self::pct(received),
            output_pct: Self::pct(esc.raw),
            motor_temperature_deg_c: self.config.motor_temperature_deg_c,
            // Whole degrees in [0, 360).
            motor_angle_deg: (esc.angle_deg as u16).min(359),
            status_flags,
            esc_index: esc.node.esc_index(),
        }
    }

    pub(super) fn push_extended(
        &mut self,
        position: usize,
        out: &mut impl FnMut(&CanFrame),
    ) -> Result<(), crate::dronecan::EncodeError> {
        let extended = self.extended_of(&self.escs[position]);
        self.broadcast_from(position, &extended, out)
    }
}
