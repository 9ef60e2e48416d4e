//! The simulated ESC bank and the motor model every ESC backend shares.
//!
//! Command scaling: an ESC receives `uavcan.equipment.esc.RawCommand` values
//! in 0..=8191 (the positive half of int14; reverse is not used), mapped
//! linearly onto 0..=`max_speed_rad_s`. The ESC then holds at least
//! `min_speed_rad_s` while commanded above zero (idle spin).
//!
//! Speed feedback is quantised to whole rpm, the resolution of
//! `esc.Status.rpm`, so the simulated bank, the CAN emulator and real ESCs
//! all hand the plant the same kind of number.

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
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MotorParams {
    /// Idle speed held while the command is above zero, rad/s.
    pub min_speed_rad_s: f64,
    /// Speed RawCommand 8191 stands for, rad/s.
    pub max_speed_rad_s: f64,
    /// First-order time constant of rotor speed, s (0 = instantaneous).
    pub time_constant_s: f64,
}

/// rad/s per rpm.
const RAD_S_PER_RPM: f64 = core::f64::consts::PI / 30.0;

/// Largest |rpm| `esc.Status.rpm` (int18) can carry.
pub const STATUS_RPM_MAX: i32 = (1 << 17) - 1;

/// A rotor speed as an ESC reports it: whole rpm, saturated to int18.
pub fn speed_to_rpm(speed_rad_s: f64) -> i32 {
    if !speed_rad_s.is_finite() {
        return 0;
    }
    let rpm = (speed_rad_s / RAD_S_PER_RPM).round();
    rpm.clamp(-f64::from(STATUS_RPM_MAX), f64::from(STATUS_RPM_MAX)) as i32
}

/// The rotor speed an rpm report stands for, rad/s.
pub fn rpm_to_speed(rpm: i32) -> f64 {
    f64::from(rpm) * RAD_S_PER_RPM
}

/// What an ESC makes of a RawCommand: the steady rotor speed it drives
/// the motor to.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
pub enum MotorResponse {
    /// A speed set-point, linear in 0..=`max_speed_rad_s` with the idle
    /// floor ([`raw_to_speed`]): the simulated bank's model, so a lockstep
    /// run through emulated ESCs is bit-identical to one without CAN.
    Speed,
    /// Throttle (PWM duty) of an open-loop ESC, as real DroneCAN ESCs take
    /// RawCommand: thrust is about (1 − e)·t + e·t² of full thrust at
    /// throttle t (the shape ArduPilot's `MOT_THST_EXPO` models), and thrust
    /// goes with ω², so the steady speed is
    /// `max_speed_rad_s`·√((1 − e)·t + e·t²), with no idle floor.
    Throttle {
        /// The thrust curve's expo e, 0..=1 (ArduPilot's default 0.65; 0 is
        /// thrust linear in throttle).
        thrust_expo: f64,
    },
}

impl MotorResponse {
    /// The steady speed for RawCommand `raw`, rad/s.
    pub fn steady_speed_rad_s(&self, raw: i16, params: &MotorParams) -> f64 {
        match *self {
            Self::Speed => raw_to_speed(raw, params.min_speed_rad_s, params.max_speed_rad_s),
            Self::Throttle { thrust_expo } => {
                if raw <= 0 {
                    return 0.0;
                }
                let t = f64::from(raw.min(RAW_COMMAND_MAX)) / f64::from(RAW_COMMAND_MAX);
                params.max_speed_rad_s * ((1.0 - thrust_expo) * t + thrust_expo * t * t).sqrt()
            }
        }
    }
}

/// One ESC and its motor: first-order speed response to RawCommand.
///
/// The motor responds to the command of tick k during the step from k to
/// k+1: ω(t) = c + (ω₀ − c)·e^(−t/τ), c the [`MotorResponse`]'s steady
/// speed. [`Motor::step`] returns the exact mean of ω over the step, so the
/// command has an effect in the same step (no extra tick of delay) and the
/// result does not depend on where in the step the thrust is sampled.
#[derive(Clone, Copy, Debug)]
pub struct Motor {
    params: MotorParams,
    response: MotorResponse,
    speed_rad_s: f64,
    /// e^(−dt/τ).
    decay: f64,
    /// Mean of e^(−t/τ) over a step: (τ/dt)·(1 − e^(−dt/τ)).
    mean_decay: f64,
}

impl Motor {
    /// A motor at `initial_speed_rad_s`, stepped every `dt_s`, taking
    /// RawCommand as a speed set-point ([`MotorResponse::Speed`]).
    pub fn new(params: MotorParams, initial_speed_rad_s: f64, dt_s: f64) -> Self {
        Self::with_response(params, MotorResponse::Speed, initial_speed_rad_s, dt_s)
    }

    /// A motor with the steady speeds of `response`.
    pub fn with_response(
        params: MotorParams,
        response: MotorResponse,
        initial_speed_rad_s: f64,
        dt_s: f64,
    ) -> Self {
        let (decay, mean_decay) = if params.time_constant_s > 0.0 {
            let decay = (-dt_s / params.time_constant_s).exp();
            (decay, params.time_constant_s / dt_s * (1.0 - decay))
        } else {
            (0.0, 0.0)
        };
        Self {
            params,
            response,
            speed_rad_s: initial_speed_rad_s,
            decay,
            mean_decay,
        }
    }

    /// Speed at the end of the last step, rad/s.
    pub fn speed_rad_s(&self) -> f64 {
        self.speed_rad_s
    }

    /// Limits and time constant.
    pub fn params(&self) -> &MotorParams {
        &self.params
    }

    /// Runs one step with RawCommand `raw`; returns the mean speed over it.
    pub fn step(&mut self, raw: i16) -> f64 {
        self.step_to(self.response.steady_speed_rad_s(raw, &self.params))
    }

    /// Runs one step towards `target_rad_s` directly (a closed-loop speed
    /// controller's set-point); returns the mean speed over it.
    pub fn step_to(&mut self, target_rad_s: f64) -> f64 {
        let target = target_rad_s;
        let start = self.speed_rad_s;
        self.speed_rad_s = target + (start - target) * self.decay;
        target + (start - target) * self.mean_decay
    }
}

/// Four simulated ESCs with first-order motors, answering each command in
/// the same call (no link, no telemetry delay).
#[derive(Clone, Debug)]
pub struct SimEscBank {
    motors: [Motor; MOTOR_COUNT],
}

impl SimEscBank {
    /// A bank spinning at `initial_speed_rad_s` on every motor.
    pub fn new(params: MotorParams, initial_speed_rad_s: f64, dt_s: f64) -> Self {
        Self {
            motors: [Motor::new(params, initial_speed_rad_s, dt_s); MOTOR_COUNT],
        }
    }

    /// The bank of a resolved setup, on the rig's 1 ms tick.
    pub fn from_setup(setup: &crate::setup::EscSetup) -> Self {
        Self::new(
            setup.motor,
            setup.initial_speed_rad_s,
            rig_msgs::TICK_PERIOD_S,
        )
    }

    /// Current rotor speeds (end of the last step), rad/s.
    pub fn rotor_speed_rad_s(&self) -> [f64; MOTOR_COUNT] {
        self.motors.map(|motor| motor.speed_rad_s())
    }

    /// Answers command k with the rotor speeds for the step k → k+1.
    pub fn update(&mut self, command: &MotorCommand) -> EscFeedback {
        let mut feedback = EscFeedback {
            stamp: Stamp::new(command.stamp.tick, command.stamp.tick),
            // The simulated bank reports no electrical quantities.
            voltage_v: [f32::NAN; MOTOR_COUNT],
            current_a: [f32::NAN; MOTOR_COUNT],
            temperature_k: [f32::NAN; MOTOR_COUNT],
            esc_input_pct: [f32::NAN; MOTOR_COUNT],
            esc_output_pct: [f32::NAN; MOTOR_COUNT],
            motor_temperature_k: [f32::NAN; MOTOR_COUNT],
            ..Default::default()
        };
        for (index, motor) in self.motors.iter_mut().enumerate() {
            let raw = speed_to_raw(
                command.rotor_speed_cmd_rad_s[index],
                motor.params().max_speed_rad_s,
            );
            feedback.raw_command[index] = raw;
            feedback.rotor_speed_rad_s[index] = rpm_to_speed(speed_to_rpm(motor.step(raw)));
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
            let reported = bank.update(&command).rotor_speed_rad_s[0];
            // Whole rpm: within half an rpm of the exact mean.
            assert_eq!(reported, rpm_to_speed(speed_to_rpm(reported)));
            mean_sum += reported;
        }
        // After one time constant: 63.2 % of the way.
        let expected = target + (500.0 - target) * (-1.0f64).exp();
        assert!((bank.rotor_speed_rad_s()[0] - expected).abs() < 1e-9);
        // The mean over the steps integrates the exponential exactly:
        // ∫₀^τ ω dt / τ = c + (ω₀ − c)(1 − e⁻¹).
        let expected_mean = target + (500.0 - target) * (1.0 - (-1.0f64).exp());
        assert!((mean_sum / 20.0 - expected_mean).abs() <= RAD_S_PER_RPM / 2.0);
    }

    #[test]
    fn throttle_response_settles_on_the_thrust_curve() {
        let response = MotorResponse::Throttle { thrust_expo: 0.65 };
        let mut motor = Motor::with_response(PARAMS, response, 0.0, 0.001);
        let raw = (0.5 * f64::from(RAW_COMMAND_MAX)).round() as i16;
        let t = f64::from(raw) / f64::from(RAW_COMMAND_MAX);
        // Thrust ∝ ω² = ω_max²·((1 − e)·t + e·t²).
        let steady = 1000.0 * (0.35 * t + 0.65 * t * t).sqrt();
        for _ in 0..600 {
            motor.step(raw);
        }
        // 30 time constants: e^−30 of the step is left.
        assert!((motor.speed_rad_s() - steady).abs() < 1e-6);
        // Through zero at zero, full speed at full throttle, rising between,
        // no idle floor.
        assert_eq!(response.steady_speed_rad_s(0, &PARAMS), 0.0);
        assert_eq!(
            response.steady_speed_rad_s(RAW_COMMAND_MAX, &PARAMS),
            1000.0
        );
        assert!(response.steady_speed_rad_s(1, &PARAMS) < PARAMS.min_speed_rad_s);
        let mut previous = 0.0;
        for raw in (0..=RAW_COMMAND_MAX).step_by(97) {
            let speed = response.steady_speed_rad_s(raw, &PARAMS);
            assert!(speed >= previous);
            previous = speed;
        }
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
        assert_eq!(
            feedback.rotor_speed_rad_s[2],
            rpm_to_speed(speed_to_rpm(100.0)),
            "idle speed floor"
        );
        assert_eq!(feedback.rotor_speed_rad_s[3], rpm_to_speed(9549));
        assert_eq!(feedback.raw_command[3], RAW_COMMAND_MAX);
    }

    #[test]
    fn rpm_quantisation_is_whole_rpm_and_saturates() {
        assert_eq!(speed_to_rpm(1000.0), 9549);
        assert_eq!(speed_to_rpm(-1000.0), -9549);
        assert_eq!(speed_to_rpm(f64::NAN), 0);
        assert_eq!(speed_to_rpm(1e9), STATUS_RPM_MAX);
        for speed in [0.0, 0.05, 123.456, 999.0] {
            let back = rpm_to_speed(speed_to_rpm(speed));
            assert!((back - speed).abs() <= RAD_S_PER_RPM / 2.0 + 1e-12);
        }
    }
}
