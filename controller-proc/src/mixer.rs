//! X-quadrotor mixer: collective thrust and body torques → four rotor speeds.
//!
//! Motor numbering and spin directions are those of `rig_msgs::MOTOR_COUNT`
//! (1 front-right CCW, 2 rear-left CCW, 3 front-left CW, 4 rear-right CW),
//! in the FLU body frame:
//!
//! ```text
//! T  =      f1 + f2 + f3 + f4
//! τx = d·(−f1 + f2 + f3 − f4)      roll (left rotors lift: right wing down)
//! τy = d·(−f1 + f2 − f3 + f4)      pitch (rear rotors lift: nose down)
//! τz = κ·(−f1 − f2 + f3 + f4)      yaw (CCW rotors' drag yaws the body CW)
//! ```
//!
//! The rows are orthogonal, so fᵢ = T/4 + sxᵢ·τx/(4d) + syᵢ·τy/(4d) + szᵢ·τz/(4κ).
//!
//! Saturation keeps attitude authority first, in this priority:
//! 1. roll/pitch: if the roll/pitch differential alone needs more than the
//!    rotors' range it is scaled down (direction kept);
//! 2. collective thrust is shifted into the range left over;
//! 3. yaw gets whatever fraction of its differential still fits.
//!
//! The thrust and torques actually achieved are computed back from the
//! clamped rotor forces; the attitude laws feed these to their observers and
//! integrators.

use rig_msgs::MOTOR_COUNT;
use rig_msgs::geometry::TORQUE_SIGN;

use crate::config::VehicleModel;

/// Sign of τx, τy, τz in each rotor's force (see the module table).
const ALLOCATION_SIGN: [[f64; 3]; MOTOR_COUNT] = TORQUE_SIGN;

/// Result of one mixing step.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct MixerOutput {
    /// Rotor speed set-point per motor, rad/s, within the model's range.
    pub rotor_speed_rad_s: [f64; MOTOR_COUNT],
    /// Collective thrust of the clamped rotor forces, N.
    pub thrust_achieved_n: f64,
    /// Body torque of the clamped rotor forces, FLU, N·m.
    pub torque_achieved_body_n_m: [f64; 3],
    /// True when any stage had to cut the request.
    pub saturated: bool,
}

/// The allocation for one airframe.
#[derive(Clone, Debug, PartialEq)]
pub struct Mixer {
    rotor_offset_m: f64,
    yaw_moment_arm_m: f64,
    thrust_coefficient: f64,
    min_force_n: f64,
    max_force_n: f64,
}

impl Mixer {
    /// The mixer of the controller's airframe model.
    pub fn new(model: &VehicleModel) -> Self {
        Self {
            rotor_offset_m: model.rotor_offset_m,
            yaw_moment_arm_m: model.yaw_moment_arm_m,
            thrust_coefficient: model.thrust_coefficient,
            min_force_n: model.thrust_coefficient * model.min_speed_rad_s.powi(2),
            max_force_n: model.thrust_coefficient * model.max_speed_rad_s.powi(2),
        }
    }

    /// Largest roll/pitch torque with the other axes at zero and hover
    /// thrust not limiting, N·m.
    pub fn max_roll_pitch_torque_n_m(&self) -> f64 {
        2.0 * self.rotor_offset_m * (self.max_force_n - self.min_force_n)
    }

    /// Largest yaw torque, N·m.
    pub fn max_yaw_torque_n_m(&self) -> f64 {
        2.0 * self.yaw_moment_arm_m * (self.max_force_n - self.min_force_n)
    }

    /// Thrust and body torques that rotors spinning at `rotor_speed_rad_s`
    /// produce, by the controller's model (kf·ω² per rotor).
    pub fn wrench_from_speeds(&self, rotor_speed_rad_s: &[f64; MOTOR_COUNT]) -> (f64, [f64; 3]) {
        let force_n = rotor_speed_rad_s.map(|speed| self.thrust_coefficient * speed * speed);
        self.forward(&force_n)
    }

    /// Forces → achieved thrust and torques.
    fn forward(&self, force_n: &[f64; MOTOR_COUNT]) -> (f64, [f64; 3]) {
        let mut thrust = 0.0;
        let mut torque = [0.0; 3];
        for motor in 0..MOTOR_COUNT {
            thrust += force_n[motor];
            for axis in 0..3 {
                torque[axis] += ALLOCATION_SIGN[motor][axis] * force_n[motor];
            }
        }
        torque[0] *= self.rotor_offset_m;
        torque[1] *= self.rotor_offset_m;
        torque[2] *= self.yaw_moment_arm_m;
        (thrust, torque)
    }

    /// Rotor speeds for collective thrust `thrust_n` (N) and body torque
    /// `torque_body_n_m` (FLU, N·m), with the saturation priority of the module
    /// docs.
    pub fn mix(&self, thrust_n: f64, torque_body_n_m: [f64; 3]) -> MixerOutput {
        let (low, high) = (self.min_force_n, self.max_force_n);
        let range = high - low;
        let mut saturated = false;

        let mut roll_pitch = [0.0; MOTOR_COUNT];
        let mut yaw = [0.0; MOTOR_COUNT];
        for motor in 0..MOTOR_COUNT {
            let sign = ALLOCATION_SIGN[motor];
            roll_pitch[motor] = (sign[0] * torque_body_n_m[0] + sign[1] * torque_body_n_m[1])
                / (4.0 * self.rotor_offset_m);
            yaw[motor] = sign[2] * torque_body_n_m[2] / (4.0 * self.yaw_moment_arm_m);
        }
        let (mut rp_min, mut rp_max) = min_max(&roll_pitch);
        let span = rp_max - rp_min;
        if span > range {
            let scale = range / span;
            roll_pitch.iter_mut().for_each(|value| *value *= scale);
            rp_min *= scale;
            rp_max *= scale;
            saturated = true;
        }

        let wanted_collective = 0.25 * thrust_n;
        // After scaling, the window [low − rp_min, high − rp_max] may be
        // empty by a rounding error; max-then-min never panics and picks the
        // upper edge in that case.
        let collective = wanted_collective.min(high - rp_max).max(low - rp_min);
        if collective != wanted_collective {
            saturated = true;
        }

        // Largest fraction of the yaw differential that keeps every rotor in range.
        let mut yaw_fraction: f64 = 1.0;
        for motor in 0..MOTOR_COUNT {
            let base = collective + roll_pitch[motor];
            let delta = yaw[motor];
            if delta > 0.0 && base + delta > high {
                yaw_fraction = yaw_fraction.min(((high - base) / delta).max(0.0));
            } else if delta < 0.0 && base + delta < low {
                yaw_fraction = yaw_fraction.min(((low - base) / delta).max(0.0));
            }
        }
        if yaw_fraction < 1.0 {
            saturated = true;
        }

        let mut force_n = [0.0; MOTOR_COUNT];
        let mut rotor_speed_rad_s = [0.0; MOTOR_COUNT];
        for motor in 0..MOTOR_COUNT {
            // The clamp only removes rounding; the stages above keep forces in range.
            force_n[motor] =
                (collective + roll_pitch[motor] + yaw_fraction * yaw[motor]).clamp(low, high);
            rotor_speed_rad_s[motor] = (force_n[motor] / self.thrust_coefficient).sqrt();
        }
        let (thrust_achieved_n, torque_achieved_body_n_m) = self.forward(&force_n);
        MixerOutput {
            rotor_speed_rad_s,
            thrust_achieved_n,
            torque_achieved_body_n_m,
            saturated,
        }
    }
}

fn min_max(values: &[f64; MOTOR_COUNT]) -> (f64, f64) {
    values
        .iter()
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(low, high), value| {
            (low.min(*value), high.max(*value))
        })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn model() -> VehicleModel {
        VehicleModel::paper_default()
    }

    fn close(a: f64, b: f64) -> bool {
        (a - b).abs() < 1e-9
    }

    #[test]
    fn unsaturated_request_is_delivered_exactly() {
        let mixer = Mixer::new(&model());
        let output = mixer.mix(11.76, [0.1, -0.2, 0.02]);
        assert!(!output.saturated);
        assert!(close(output.thrust_achieved_n, 11.76));
        assert!(close(output.torque_achieved_body_n_m[0], 0.1));
        assert!(close(output.torque_achieved_body_n_m[1], -0.2));
        assert!(close(output.torque_achieved_body_n_m[2], 0.02));
    }

    #[test]
    fn roll_pitch_keep_priority_over_thrust_and_yaw() {
        let mixer = Mixer::new(&model());
        // Near full thrust, ask for roll and yaw: roll is delivered, the
        // collective gives way, yaw is cut.
        let output = mixer.mix(23.0, [0.5, 0.0, 0.15]);
        assert!(output.saturated);
        assert!(close(output.torque_achieved_body_n_m[0], 0.5), "{output:?}");
        assert!(output.thrust_achieved_n < 23.0);
        assert!(output.torque_achieved_body_n_m[2] < 0.15);
        for speed in output.rotor_speed_rad_s {
            assert!((0.0..=1000.0 + 1e-9).contains(&speed));
        }
    }

    #[test]
    fn oversized_roll_pitch_is_scaled_keeping_direction() {
        let mixer = Mixer::new(&model());
        let output = mixer.mix(11.76, [10.0, 5.0, 0.0]);
        assert!(output.saturated);
        let [roll, pitch, _] = output.torque_achieved_body_n_m;
        assert!(close(roll / pitch, 2.0), "{roll} / {pitch}");
        assert!(roll > 0.0 && roll <= mixer.max_roll_pitch_torque_n_m() + 1e-9);
    }

    #[test]
    fn roll_pitch_exactly_at_full_range_does_not_panic() {
        // Regression: a span equal to the range up to rounding left an empty
        // collective window (min > max) and f64::clamp panicked in the loop.
        let mixer = Mixer::new(&model());
        let full = mixer.max_roll_pitch_torque_n_m();
        for scale in [1.0 - 1e-15, 1.0, 1.0 + 1e-15, 3.7] {
            let output = mixer.mix(11.76, [full * scale * 0.6, full * scale * 0.4, 0.01]);
            assert!(
                output
                    .rotor_speed_rad_s
                    .iter()
                    .all(|speed| speed.is_finite())
            );
        }
    }

    #[test]
    fn wrench_from_speeds_inverts_the_mix() {
        let mixer = Mixer::new(&model());
        let output = mixer.mix(12.0, [0.05, -0.08, 0.01]);
        let (thrust, torque) = mixer.wrench_from_speeds(&output.rotor_speed_rad_s);
        assert!(close(thrust, output.thrust_achieved_n));
        for axis in 0..3 {
            assert!(close(torque[axis], output.torque_achieved_body_n_m[axis]));
        }
    }

    #[test]
    fn zero_thrust_gives_zero_speeds() {
        let mixer = Mixer::new(&model());
        let output = mixer.mix(0.0, [0.0, 0.0, 0.0]);
        assert_eq!(output.rotor_speed_rad_s, [0.0; MOTOR_COUNT]);
    }
}
