//! From the controller's rotor-speed set-point to the RawCommand value the
//! bridge sends, before the limits.
//!
//! Uncalibrated, RawCommand is taken as a speed set-point linear up to the
//! scenario's top speed, the simulated bank's model (so a run through the
//! emulator matches one without CAN). Real ESCs take it as throttle: with
//! a calibration, each motor gets the throttle its ESC's measured curve
//! needs for the set-point.

use rig_msgs::MOTOR_COUNT;

use crate::calibration::ThrottleCurve;
use crate::sim::{RAW_COMMAND_MAX, speed_to_raw};

/// What the bridge sends the ESCs each tick.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum EscCommand {
    /// `esc.RawCommand`: throttle, the way every DroneCAN ESC listens.
    Raw,
    /// `esc.RPMCommand`: a speed set-point in whole rpm, for ESCs configured
    /// for closed-loop speed control. The limited throttle t (0..=1) is
    /// sent as t·`max_speed_rad_s`, so the cap and slew limit keep their
    /// meaning as fractions of full speed.
    Rpm {
        /// The speed full throttle stands for, rad/s.
        max_speed_rad_s: f64,
    },
}

/// How set-points become RawCommand values.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum CommandScaling {
    /// `round(8191·ω/max_speed_rad_s)` ([`speed_to_raw`]).
    Linear {
        /// The speed RawCommand 8191 stands for, rad/s.
        max_speed_rad_s: f64,
    },
    /// The throttle of each motor's calibrated curve, in motor order.
    Calibrated {
        /// The curves.
        curves: [ThrottleCurve; MOTOR_COUNT],
    },
}

impl CommandScaling {
    /// The RawCommand value (0..=8191) for motor `motor` at `speed_rad_s`.
    pub fn raw(&self, motor: usize, speed_rad_s: f64) -> i16 {
        match self {
            Self::Linear { max_speed_rad_s } => speed_to_raw(speed_rad_s, *max_speed_rad_s),
            Self::Calibrated { curves } => {
                let throttle = curves[motor % MOTOR_COUNT].throttle_for(speed_rad_s);
                (throttle * f64::from(RAW_COMMAND_MAX)).round() as i16
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn calibrated_scaling_sends_the_throttle_of_each_motors_curve() {
        let curve = |a: f64, b: f64| ThrottleCurve {
            a_rad2_s2: a,
            b_rad2_s2: b,
            max_throttle: 1.0,
        };
        let scaling = CommandScaling::Calibrated {
            curves: [
                curve(1e6, 0.0),
                curve(350_000.0, 650_000.0),
                curve(0.0 + 1.0, 1e6 - 1.0),
                curve(1e6, 0.0),
            ],
        };
        // ω = √(a·t): 500 rad/s needs a quarter throttle.
        assert_eq!(scaling.raw(0, 500.0), (0.25f64 * 8191.0).round() as i16);
        // The same speed on the expo curve: t solves 0.35t + 0.65t² = 0.25.
        let t = (-0.35 + (0.35f64 * 0.35 + 4.0 * 0.65 * 0.25).sqrt()) / (2.0 * 0.65);
        assert_eq!(scaling.raw(1, 500.0), (t * 8191.0).round() as i16);
        assert_eq!(scaling.raw(2, 0.0), 0);
        assert_eq!(scaling.raw(3, 5000.0), RAW_COMMAND_MAX);
        let linear = CommandScaling::Linear {
            max_speed_rad_s: 1000.0,
        };
        assert_eq!(linear.raw(0, 500.0), speed_to_raw(500.0, 1000.0));
    }
}
