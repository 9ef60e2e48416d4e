//! Outer position loop: PID per world axis (paper eq. 2-5) → desired
//! acceleration → roll/pitch references and collective thrust.
//!
//! Departure from the paper: eq. 2-8/2-9 (θr = −ax/g, φr = ay/g) have signs
//! that do not match the paper's own frame (X forward, Y left, Z up; FLU
//! body). With R = Rz(ψ)·Ry(θ)·Rx(φ) the thrust direction in the heading
//! frame is (cos φ·sin θ, −sin φ, cos φ·cos θ), so a forward acceleration
//! needs a *positive* pitch and a leftward one a *negative* roll. The
//! references are computed exactly (not small-angle) from the desired thrust
//! vector t = m·(a + g·ẑ), rotated into the heading frame so yaw is handled:
//! θr = atan2(t_fwd, t_z), φr = atan2(−t_left, √(t_fwd² + t_z²)). The
//! collective is eq. 2-9's u = t_z / (cos φ·cos θ) on the *measured*
//! attitude, so altitude holds while the attitude loop catches up.

use rig_msgs::VehicleState;

use crate::config::{PositionConfig, VehicleModel};
use crate::pid::{Pid, PidGains};
use crate::reference::Reference;

/// What the outer loop asks of the inner loop.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct AttitudeTarget {
    /// Roll reference, rad.
    pub roll_rad: f64,
    /// Pitch reference, rad (positive: nose down, accelerates forward).
    pub pitch_rad: f64,
    /// Collective thrust, N (at most the four rotors at full speed).
    pub thrust_n: f64,
}

/// The position controller.
#[derive(Clone, Debug)]
pub struct PositionController {
    axes: [Pid; 3],
    mass_kg: f64,
    gravity_m_s2: f64,
    max_tilt_rad: f64,
    max_thrust_n: f64,
    /// Period of the outer loop, s.
    period_s: f64,
}

impl PositionController {
    /// A loop running every `config.divider` ticks of `tick_s`, with the
    /// model's mass and rotor limits.
    pub fn new(config: &PositionConfig, model: &VehicleModel, tick_s: f64) -> Self {
        let axis = |index: usize| {
            let omega = config.bandwidth_rad_s[index];
            // Poles (s + ω)³ on the double integrator ẍ = a.
            Pid::new(PidGains {
                kp: 3.0 * omega * omega,
                ki: omega * omega * omega,
                kd: 3.0 * omega,
                derivative_filter_s: config.derivative_filter_s,
                output_limit: config.max_acceleration_m_s2,
            })
        };
        Self {
            axes: [axis(0), axis(1), axis(2)],
            mass_kg: model.mass_kg,
            gravity_m_s2: model.gravity_m_s2,
            max_tilt_rad: config.max_tilt_rad,
            max_thrust_n: 4.0 * model.thrust_coefficient * model.max_speed_rad_s.powi(2),
            period_s: tick_s * f64::from(config.divider),
        }
    }

    /// Clears the integrators and filters (after landing).
    pub fn reset(&mut self) {
        self.axes.iter_mut().for_each(Pid::reset);
    }

    /// One outer-loop step: attitude references and collective thrust that
    /// track `reference` from the `measured` state.
    pub fn update(&mut self, reference: &Reference, measured: &VehicleState) -> AttitudeTarget {
        let mut acceleration = [0.0; 3];
        for (axis, pid) in self.axes.iter_mut().enumerate() {
            let error = reference.position_world_m[axis] - measured.position_world_m[axis];
            let error_rate = reference.velocity_world_m_s[axis] - measured.velocity_world_m_s[axis];
            acceleration[axis] = pid.update(
                error,
                error_rate,
                reference.acceleration_world_m_s2[axis],
                self.period_s,
            );
        }
        // Desired thrust vector in the world frame; keep it pointing up.
        let mut thrust_x = self.mass_kg * acceleration[0];
        let mut thrust_y = self.mass_kg * acceleration[1];
        let thrust_z = (self.mass_kg * (acceleration[2] + self.gravity_m_s2))
            .max(0.1 * self.mass_kg * self.gravity_m_s2);
        let horizontal = thrust_x.hypot(thrust_y);
        let horizontal_limit = thrust_z * self.max_tilt_rad.tan();
        let tilt_limited = horizontal > horizontal_limit;
        if tilt_limited {
            let scale = horizontal_limit / horizontal;
            thrust_x *= scale;
            thrust_y *= scale;
        }
        // Anti-windup: a tilt-limited axis must not keep integrating outward.
        for (axis, pid) in self.axes.iter_mut().take(2).enumerate() {
            let direction = if tilt_limited {
                acceleration[axis].signum()
            } else {
                0.0
            };
            pid.set_external_saturation(direction);
        }

        let yaw = measured.euler_rpy_rad[2];
        let (sin_yaw, cos_yaw) = yaw.sin_cos();
        let thrust_forward = cos_yaw * thrust_x + sin_yaw * thrust_y;
        let thrust_left = -sin_yaw * thrust_x + cos_yaw * thrust_y;
        let pitch_rad = thrust_forward.atan2(thrust_z);
        let roll_rad = (-thrust_left).atan2(thrust_forward.hypot(thrust_z));

        let [roll, pitch, _] = measured.euler_rpy_rad;
        let tilt_cosine = (roll.cos() * pitch.cos()).max(self.max_tilt_rad.cos() * 0.8);
        let thrust_n = (thrust_z / tilt_cosine).min(self.max_thrust_n);
        AttitudeTarget {
            roll_rad,
            pitch_rad,
            thrust_n,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn model() -> VehicleModel {
        VehicleModel::paper_default()
    }

    fn level_at(position: [f64; 3], yaw: f64) -> VehicleState {
        VehicleState {
            position_world_m: position,
            euler_rpy_rad: [0.0, 0.0, yaw],
            ..Default::default()
        }
    }

    #[test]
    fn on_target_commands_hover() {
        let mut controller = PositionController::new(&PositionConfig::default(), &model(), 0.001);
        let reference = Reference {
            position_world_m: [0.0, 0.0, 5.0],
            ..Default::default()
        };
        let target = controller.update(&reference, &level_at([0.0, 0.0, 5.0], 0.0));
        assert_eq!((target.roll_rad, target.pitch_rad), (0.0, 0.0));
        assert!((target.thrust_n - 1.2 * 9.8).abs() < 1e-12);
    }

    #[test]
    fn forward_target_pitches_positive_left_target_rolls_negative() {
        let reference = Reference {
            position_world_m: [1.0, 0.0, 5.0],
            ..Default::default()
        };
        let mut controller = PositionController::new(&PositionConfig::default(), &model(), 0.001);
        let target = controller.update(&reference, &level_at([0.0, 0.0, 5.0], 0.0));
        assert!(target.pitch_rad > 0.0 && target.roll_rad.abs() < 1e-12);
        // Facing +Y (yaw 90°), a +X target lies to the right: positive roll.
        let mut controller = PositionController::new(&PositionConfig::default(), &model(), 0.001);
        let target = controller.update(
            &reference,
            &level_at([0.0, 0.0, 5.0], std::f64::consts::FRAC_PI_2),
        );
        assert!(
            target.roll_rad > 0.0 && target.pitch_rad.abs() < 1e-9,
            "{target:?}"
        );
        let left = Reference {
            position_world_m: [0.0, 1.0, 5.0],
            ..Default::default()
        };
        let mut controller = PositionController::new(&PositionConfig::default(), &model(), 0.001);
        assert!(
            controller
                .update(&left, &level_at([0.0, 0.0, 5.0], 0.0))
                .roll_rad
                < 0.0
        );
    }

    #[test]
    fn tilt_is_limited() {
        let config = PositionConfig::default();
        let mut controller = PositionController::new(&config, &model(), 0.001);
        let far = Reference {
            position_world_m: [100.0, 100.0, 5.0],
            ..Default::default()
        };
        let target = controller.update(&far, &level_at([0.0, 0.0, 5.0], 0.0));
        let tilt = (target.roll_rad.cos() * target.pitch_rad.cos()).acos();
        assert!(tilt <= config.max_tilt_rad + 1e-9, "tilt {tilt}");
    }
}
