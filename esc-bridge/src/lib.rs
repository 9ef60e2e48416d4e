//! `esc-bridge`: turns each tick's motor command into rotor speeds.
//!
//! Here the ESCs are simulated ([`SimEscBank`]); the CAN backend that talks
//! DroneCAN to real ESCs comes with its own issue and will quantise commands
//! exactly as [`speed_to_raw`] does, so a run through CAN and a run with the
//! simulated bank see the same commands.
//!
//! Command scaling: an ESC receives `uavcan.equipment.esc.RawCommand` values
//! in 0..=8191 (the positive half of int14; reverse is not used), mapped
//! linearly onto 0..=`max_speed_rad_s`. The ESC then holds at least
//! `min_speed_rad_s` while commanded above zero (idle spin).

use rig_msgs::{EscFeedback, MOTOR_COUNT, MotorCommand, Stamp};

/// Largest forward RawCommand value (int14 positive range).
pub const RAW_COMMAND_MAX: i16 = 8191;

/// Quantises a rotor speed set-point to a RawCommand value.
pub fn speed_to_raw(speed_rad_s: f64, max_speed_rad_s: f64) -> i16 {
    if !speed_rad_s.is_finite() || speed_rad_s <= 0.0 {
        return 0;
    }
    let fraction = (speed_rad_s / max_speed_rad_s).min(1.0);
    // Round to nearest: the ESC sees the closest representable command.
    (fraction * f64::from(RAW_COMMAND_MAX)).round() as i16
}

/// The speed an ESC regulates to for a RawCommand value.
pub fn raw_to_speed(raw: i16, min_speed_rad_s: f64, max_speed_rad_s: f64) -> f64 {
    if raw <= 0 {
        return 0.0;
    }
    let fraction = f64::from(raw.min(RAW_COMMAND_MAX)) / f64::from(RAW_COMMAND_MAX);
    (fraction * max_speed_rad_s).max(min_speed_rad_s)
}

/// Motor limits and dynamics of the simulated ESC bank.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct MotorParams {
    pub min_speed_rad_s: f64,
    pub max_speed_rad_s: f64,
    /// First-order time constant of rotor speed, s (0 = instantaneous).
    pub time_constant_s: f64,
}

/// Four simulated ESCs with first-order motors.
///
/// The motor responds to the command of tick k during the step from k to
/// k+1: ω(t) = c + (ω₀ − c)·e^(−t/τ). The speed reported for the plant's step
/// is the exact mean of ω over the step, so the command has an effect in the
/// same step (no extra tick of delay) and the result does not depend on
/// where in the step the thrust is sampled.
#[derive(Clone, Debug)]
pub struct SimEscBank {
    params: MotorParams,
    rotor_speed_rad_s: [f64; MOTOR_COUNT],
    /// e^(−dt/τ).
    decay: f64,
    /// Mean of e^(−t/τ) over a step: (τ/dt)·(1 − e^(−dt/τ)).
    mean_decay: f64,
}

impl SimEscBank {
    /// A bank spinning at `initial_speed_rad_s` on every motor.
    pub fn new(params: MotorParams, initial_speed_rad_s: f64, dt_s: f64) -> Self {
        let (decay, mean_decay) = if params.time_constant_s > 0.0 {
            let decay = (-dt_s / params.time_constant_s).exp();
            (decay, params.time_constant_s / dt_s * (1.0 - decay))
        } else {
            (0.0, 0.0)
        };
        Self {
            params,
            rotor_speed_rad_s: [initial_speed_rad_s; MOTOR_COUNT],
            decay,
            mean_decay,
        }
    }

    /// Current rotor speeds (end of the last step), rad/s.
    pub fn rotor_speed_rad_s(&self) -> [f64; MOTOR_COUNT] {
        self.rotor_speed_rad_s
    }

    /// Answers command k with the rotor speeds for the step k → k+1.
    pub fn update(&mut self, command: &MotorCommand) -> EscFeedback {
        let mut feedback = EscFeedback {
            stamp: Stamp::new(command.stamp.tick, command.stamp.tick),
            ..Default::default()
        };
        for motor in 0..MOTOR_COUNT {
            let raw = speed_to_raw(
                command.rotor_speed_cmd_rad_s[motor],
                self.params.max_speed_rad_s,
            );
            let target = raw_to_speed(
                raw,
                self.params.min_speed_rad_s,
                self.params.max_speed_rad_s,
            );
            let start = self.rotor_speed_rad_s[motor];
            feedback.raw_command[motor] = raw;
            feedback.rotor_speed_rad_s[motor] = target + (start - target) * self.mean_decay;
            self.rotor_speed_rad_s[motor] = target + (start - target) * self.decay;
        }
        feedback
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const PARAMS: MotorParams = MotorParams {
        min_speed_rad_s: 100.0,
        max_speed_rad_s: 1000.0,
        time_constant_s: 0.02,
    };

    #[test]
    fn raw_scaling_round_trips_within_one_count() {
        for speed in [0.0, 150.0, 500.0, 707.1, 999.9, 1000.0] {
            let raw = speed_to_raw(speed, 1000.0);
            assert!((0..=RAW_COMMAND_MAX).contains(&raw));
            if speed >= 100.0 {
                let back = raw_to_speed(raw, 100.0, 1000.0);
                assert!(
                    (back - speed).abs() <= 1000.0 / 8191.0 / 2.0 + 1e-9,
                    "{speed} → {raw} → {back}"
                );
            }
        }
        assert_eq!(speed_to_raw(-5.0, 1000.0), 0);
        assert_eq!(speed_to_raw(f64::NAN, 1000.0), 0);
        assert_eq!(speed_to_raw(5000.0, 1000.0), RAW_COMMAND_MAX);
        assert_eq!(raw_to_speed(1, 100.0, 1000.0), 100.0);
        assert_eq!(raw_to_speed(0, 100.0, 1000.0), 0.0);
    }

    #[test]
    fn first_order_step_response_matches_closed_form() {
        let dt = 0.001;
        let mut bank = SimEscBank::new(PARAMS, 500.0, dt);
        let command = MotorCommand {
            rotor_speed_cmd_rad_s: [800.0; MOTOR_COUNT],
            ..Default::default()
        };
        let target = raw_to_speed(speed_to_raw(800.0, 1000.0), 100.0, 1000.0);
        let mut mean_sum = 0.0;
        for _ in 0..20 {
            mean_sum += bank.update(&command).rotor_speed_rad_s[0];
        }
        // After one time constant: 63.2 % of the way.
        let expected = target + (500.0 - target) * (-1.0f64).exp();
        assert!((bank.rotor_speed_rad_s()[0] - expected).abs() < 1e-9);
        // The mean over the steps integrates the exponential exactly:
        // ∫₀^τ ω dt / τ = c + (ω₀ − c)(1 − e⁻¹).
        let expected_mean = target + (500.0 - target) * (1.0 - (-1.0f64).exp());
        assert!((mean_sum / 20.0 - expected_mean).abs() < 1e-9);
    }

    #[test]
    fn zero_time_constant_is_instantaneous() {
        let params = MotorParams {
            time_constant_s: 0.0,
            ..PARAMS
        };
        let mut bank = SimEscBank::new(params, 0.0, 0.001);
        let command = MotorCommand {
            rotor_speed_cmd_rad_s: [600.0, 0.0, 50.0, 1000.0],
            ..Default::default()
        };
        let feedback = bank.update(&command);
        assert_eq!(feedback.rotor_speed_rad_s[1], 0.0);
        assert_eq!(feedback.rotor_speed_rad_s[2], 100.0, "idle speed floor");
        assert_eq!(feedback.rotor_speed_rad_s[3], 1000.0);
        assert_eq!(feedback.raw_command[3], RAW_COMMAND_MAX);
    }
}
