//! Newton–Euler rigid-body dynamics of the X quadrotor and its RK4 integrator.
//!
//! Frames: world X forward, Y left, Z up; body FLU. The attitude is a unit
//! quaternion body→world (renormalised after every step); Euler angles are
//! derived for output only.
//!
//! Departures from the paper, all deliberate:
//! - Rotation order. Eq. 1-4 writes R = Rθ·Rφ·Rψ; the ZYX (yaw-pitch-roll)
//!   convention the rest of the paper uses is R = Rψ·Rθ·Rφ, which is what the
//!   quaternion represents here.
//! - Eq. 1-9 and 1-11 mix Euler-angle rates with body rates and multiply the
//!   gyroscopic products by angle rates; the correct Euler equation is
//!   I·ω̇ = τ − ω × (I·ω) − ω × h_rotor, integrated in body rates (eq. 1-8 is
//!   the right form), with Euler angles obtained from the quaternion.
//! - Eq. 1-10's rotor gyroscopic torque is (−q·h, p·h, 0) with
//!   h = I_R·Σ sᵢ·ωᵢ, sᵢ = +1 for counter-clockwise rotors (spin along +z in
//!   FLU); it falls out of −ω × (0, 0, h) and is not added by hand.
//! - Eq. 1-5's drag acts on the ground velocity; here it acts on the velocity
//!   relative to the air, so wind enters through drag.
//!
//! Rotor speeds, wind and external force/torque are held constant over a step
//! (zero-order hold, as the tick protocol delivers them). The reaction torque
//! of rotor *acceleration* (I_R·ω̇ᵢ about z) is neglected, as in the paper.

use nalgebra::{Quaternion, UnitQuaternion, Vector3};
use rig_msgs::MOTOR_COUNT;
use rig_msgs::geometry::{ROTOR_POSITION_SIGN, SPIN_DIRECTION};

use crate::params::VehicleParams;

/// Continuous state of the rigid body.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RigidBodyState {
    /// CG position, world frame, m.
    pub position_world_m: Vector3<f64>,
    /// CG velocity, world frame, m/s.
    pub velocity_world_m_s: Vector3<f64>,
    /// Body→world attitude; unit after every completed step.
    pub attitude: Quaternion<f64>,
    /// Body rates (p, q, r), FLU body frame, rad/s.
    pub body_rate_rad_s: Vector3<f64>,
}

impl RigidBodyState {
    /// A state at rest at `position_world_m`, level, heading `yaw_rad`.
    pub fn at_rest(position_world_m: Vector3<f64>, yaw_rad: f64) -> Self {
        Self {
            position_world_m,
            velocity_world_m_s: Vector3::zeros(),
            attitude: UnitQuaternion::from_euler_angles(0.0, 0.0, yaw_rad).into_inner(),
            body_rate_rad_s: Vector3::zeros(),
        }
    }

    /// ZYX Euler angles (roll, pitch, yaw), rad, for R = Rz(yaw)·Ry(pitch)·Rx(roll).
    pub fn euler_rpy_rad(&self) -> [f64; 3] {
        quaternion_to_euler_rpy(&self.attitude)
    }

    fn add_scaled(&self, derivative: &StateDerivative, scale: f64) -> Self {
        Self {
            position_world_m: self.position_world_m + derivative.velocity_world_m_s * scale,
            velocity_world_m_s: self.velocity_world_m_s
                + derivative.acceleration_world_m_s2 * scale,
            attitude: self.attitude + derivative.attitude_rate * scale,
            body_rate_rad_s: self.body_rate_rad_s + derivative.angular_acceleration_rad_s2 * scale,
        }
    }
}

/// ZYX Euler angles of a (not necessarily unit) quaternion body→world.
pub fn quaternion_to_euler_rpy(attitude: &Quaternion<f64>) -> [f64; 3] {
    let q = attitude.normalize();
    let (w, x, y, z) = (q.w, q.i, q.j, q.k);
    let roll = (2.0 * (w * x + y * z)).atan2(1.0 - 2.0 * (x * x + y * y));
    let pitch = (2.0 * (w * y - z * x)).clamp(-1.0, 1.0).asin();
    let yaw = (2.0 * (w * z + x * y)).atan2(1.0 - 2.0 * (y * y + z * z));
    [roll, pitch, yaw]
}

/// Time derivative of [`RigidBodyState`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct StateDerivative {
    /// Rate of change of the position: the CG velocity, world frame, m/s.
    pub velocity_world_m_s: Vector3<f64>,
    /// CG acceleration, gravity included, world frame, m/s².
    pub acceleration_world_m_s2: Vector3<f64>,
    /// Quaternion rate q̇ = ½·q ⊗ (0, p, q, r), 1/s.
    pub attitude_rate: Quaternion<f64>,
    /// Body angular acceleration (ṗ, q̇, ṙ), FLU body frame, rad/s².
    pub angular_acceleration_rad_s2: Vector3<f64>,
    /// Non-gravitational acceleration in the body frame (what an ideal
    /// accelerometer reads), m/s².
    pub specific_force_body_m_s2: Vector3<f64>,
}

/// Inputs held constant over one step.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct ForceInputs {
    /// Rotor speeds, rad/s, motor numbering of [`rig_msgs::MOTOR_COUNT`].
    pub rotor_speed_rad_s: [f64; MOTOR_COUNT],
    /// Wind velocity, world frame, m/s.
    pub wind_world_m_s: Vector3<f64>,
    /// External force on the CG, world frame, N.
    pub force_world_n: Vector3<f64>,
    /// External torque, body frame, N·m.
    pub torque_body_n_m: Vector3<f64>,
}

/// Collective thrust and body torque produced by the four rotors.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RotorWrench {
    /// Along body +z, N.
    pub thrust_n: f64,
    /// Body frame, N·m.
    pub torque_body_n_m: Vector3<f64>,
    /// Net rotor angular momentum along body +z, N·m·s.
    pub rotor_momentum_z_n_m_s: f64,
}

/// Precomputed constants of the rigid body, rotors and aerodynamics.
#[derive(Clone, Debug, PartialEq)]
pub struct RigidBodyModel {
    mass_kg: f64,
    gravity_m_s2: f64,
    inertia_kg_m2: Vector3<f64>,
    linear_drag_n_per_m_s: Vector3<f64>,
    /// ½·ρ·CdA per body axis, N/(m/s)².
    quadratic_drag_n_per_m_s_sq: Vector3<f64>,
    rotational_drag_n_m_per_rad_s: Vector3<f64>,
    thrust_coefficient: f64,
    rotor_offset_m: f64,
    yaw_moment_arm_m: f64,
    rotor_inertia_kg_m2: f64,
}

impl RigidBodyModel {
    /// The model of `params` (not validated here; [`crate::Quadrotor::new`]
    /// validates).
    pub fn new(params: &VehicleParams) -> Self {
        let half_rho = 0.5 * params.air_density_kg_m3;
        Self {
            mass_kg: params.mass_kg,
            gravity_m_s2: params.gravity_m_s2,
            inertia_kg_m2: Vector3::from(params.inertia_kg_m2),
            linear_drag_n_per_m_s: Vector3::from(params.linear_drag_n_per_m_s),
            quadratic_drag_n_per_m_s_sq: Vector3::from(params.quadratic_drag_area_m2) * half_rho,
            rotational_drag_n_m_per_rad_s: Vector3::from(params.rotational_drag_n_m_per_rad_s),
            thrust_coefficient: params.rotor.thrust_coefficient_n_per_rad_s_sq,
            rotor_offset_m: params.rotor_offset_m(),
            yaw_moment_arm_m: params.yaw_moment_arm_m(),
            rotor_inertia_kg_m2: params.rotor.inertia_kg_m2,
        }
    }

    /// Thrust, torque and rotor momentum of the X layout.
    ///
    /// A rotor at body (x, y) pushing fᵢ along +z gives torque (y·fᵢ, −x·fᵢ, 0);
    /// a CCW rotor's drag torque on the body is −κ·fᵢ about z (reaction to
    /// spinning the air counter-clockwise).
    pub fn rotor_wrench(&self, rotor_speed_rad_s: &[f64; MOTOR_COUNT]) -> RotorWrench {
        let mut thrust_n = 0.0;
        let mut torque = Vector3::zeros();
        let mut momentum = 0.0;
        for motor in 0..MOTOR_COUNT {
            let speed = rotor_speed_rad_s[motor];
            let force_n = self.thrust_coefficient * speed * speed;
            let (x_sign, y_sign) = ROTOR_POSITION_SIGN[motor];
            thrust_n += force_n;
            torque.x += y_sign * self.rotor_offset_m * force_n;
            torque.y -= x_sign * self.rotor_offset_m * force_n;
            torque.z -= SPIN_DIRECTION[motor] * self.yaw_moment_arm_m * force_n;
            momentum += SPIN_DIRECTION[motor] * self.rotor_inertia_kg_m2 * speed;
        }
        RotorWrench {
            thrust_n,
            torque_body_n_m: torque,
            rotor_momentum_z_n_m_s: momentum,
        }
    }

    /// Total mass, kg.
    pub fn mass_kg(&self) -> f64 {
        self.mass_kg
    }

    /// Gravitational acceleration, m/s² (acts along world −z).
    pub fn gravity_m_s2(&self) -> f64 {
        self.gravity_m_s2
    }

    /// Principal moments of inertia (Ixx, Iyy, Izz), body frame, kg·m².
    pub fn inertia_kg_m2(&self) -> Vector3<f64> {
        self.inertia_kg_m2
    }

    /// Right-hand side of the equations of motion.
    pub fn derivative(
        &self,
        state: &RigidBodyState,
        inputs: &ForceInputs,
        wrench: &RotorWrench,
    ) -> StateDerivative {
        let attitude = UnitQuaternion::new_unchecked(state.attitude.normalize());
        let rotation = attitude.to_rotation_matrix();
        let air_velocity_world = state.velocity_world_m_s - inputs.wind_world_m_s;
        let air_velocity_body = rotation.inverse_transform_vector(&air_velocity_world);
        let quadratic_drag_body = -self
            .quadratic_drag_n_per_m_s_sq
            .component_mul(&air_velocity_body.abs())
            .component_mul(&air_velocity_body);
        let thrust_body = Vector3::new(0.0, 0.0, wrench.thrust_n);
        let body_forces_world = rotation * (thrust_body + quadratic_drag_body);
        let linear_drag_world = -self
            .linear_drag_n_per_m_s
            .component_mul(&air_velocity_world);
        let non_gravity_force_world = body_forces_world + linear_drag_world + inputs.force_world_n;
        let mut acceleration_world = non_gravity_force_world / self.mass_kg;
        acceleration_world.z -= self.gravity_m_s2;

        let rate = state.body_rate_rad_s;
        let angular_momentum = self.inertia_kg_m2.component_mul(&rate);
        let rotor_momentum = Vector3::new(0.0, 0.0, wrench.rotor_momentum_z_n_m_s);
        let torque = wrench.torque_body_n_m
            - self.rotational_drag_n_m_per_rad_s.component_mul(&rate)
            + inputs.torque_body_n_m
            - rate.cross(&angular_momentum)
            - rate.cross(&rotor_momentum);
        let angular_acceleration = torque.component_div(&self.inertia_kg_m2);

        let rate_quaternion = Quaternion::new(0.0, rate.x, rate.y, rate.z);
        StateDerivative {
            velocity_world_m_s: state.velocity_world_m_s,
            acceleration_world_m_s2: acceleration_world,
            attitude_rate: state.attitude * rate_quaternion * 0.5,
            angular_acceleration_rad_s2: angular_acceleration,
            specific_force_body_m_s2: rotation.inverse_transform_vector(&non_gravity_force_world)
                / self.mass_kg,
        }
    }

    /// One classical fourth-order Runge–Kutta step of length `dt_s`; the
    /// quaternion is renormalised at the end.
    pub fn rk4_step(
        &self,
        state: &RigidBodyState,
        inputs: &ForceInputs,
        dt_s: f64,
    ) -> RigidBodyState {
        let wrench = self.rotor_wrench(&inputs.rotor_speed_rad_s);
        rk4(state, dt_s, |at| self.derivative(at, inputs, &wrench))
    }

    /// [`Self::rk4_step`] for a vehicle standing on its landing gear: the
    /// gear's reaction cancels the horizontal and the roll and pitch
    /// accelerations, so a state with no horizontal velocity and p = q = 0
    /// keeps them exactly through the step (the vertical motion is left to
    /// the contact resolution, the yaw is free).
    pub fn rk4_step_on_gear(
        &self,
        state: &RigidBodyState,
        inputs: &ForceInputs,
        dt_s: f64,
    ) -> RigidBodyState {
        let wrench = self.rotor_wrench(&inputs.rotor_speed_rad_s);
        rk4(state, dt_s, |at| {
            let mut derivative = self.derivative(at, inputs, &wrench);
            derivative.acceleration_world_m_s2.x = 0.0;
            derivative.acceleration_world_m_s2.y = 0.0;
            derivative.angular_acceleration_rad_s2.x = 0.0;
            derivative.angular_acceleration_rad_s2.y = 0.0;
            derivative
        })
    }
}

/// One classical fourth-order Runge–Kutta step of `derivative` from
/// `state`; the quaternion is renormalised at the end.
fn rk4(
    state: &RigidBodyState,
    dt_s: f64,
    derivative: impl Fn(&RigidBodyState) -> StateDerivative,
) -> RigidBodyState {
    {
        let k1 = derivative(state);
        let k2 = derivative(&state.add_scaled(&k1, 0.5 * dt_s));
        let k3 = derivative(&state.add_scaled(&k2, 0.5 * dt_s));
        let k4 = derivative(&state.add_scaled(&k3, dt_s));
        let sixth = dt_s / 6.0;
        let mut next = RigidBodyState {
            position_world_m: state.position_world_m
                + (k1.velocity_world_m_s
                    + 2.0 * k2.velocity_world_m_s
                    + 2.0 * k3.velocity_world_m_s
                    + k4.velocity_world_m_s)
                    * sixth,
            velocity_world_m_s: state.velocity_world_m_s
                + (k1.acceleration_world_m_s2
                    + 2.0 * k2.acceleration_world_m_s2
                    + 2.0 * k3.acceleration_world_m_s2
                    + k4.acceleration_world_m_s2)
                    * sixth,
            attitude: state.attitude
                + (k1.attitude_rate
                    + k2.attitude_rate * 2.0
                    + k3.attitude_rate * 2.0
                    + k4.attitude_rate)
                    * sixth,
            body_rate_rad_s: state.body_rate_rad_s
                + (k1.angular_acceleration_rad_s2
                    + 2.0 * k2.angular_acceleration_rad_s2
                    + 2.0 * k3.angular_acceleration_rad_s2
                    + k4.angular_acceleration_rad_s2)
                    * sixth,
        };
        next.attitude = next.attitude.normalize();
        next
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn drag_free_params() -> VehicleParams {
        VehicleParams {
            linear_drag_n_per_m_s: [0.0; 3],
            rotational_drag_n_m_per_rad_s: [0.0; 3],
            ..VehicleParams::default()
        }
    }

    #[test]
    fn euler_round_trip() {
        let (roll, pitch, yaw) = (0.3, -0.2, 1.1);
        let attitude = UnitQuaternion::from_euler_angles(roll, pitch, yaw).into_inner();
        let [r, p, y] = quaternion_to_euler_rpy(&attitude);
        assert!((r - roll).abs() < 1e-12 && (p - pitch).abs() < 1e-12 && (y - yaw).abs() < 1e-12);
    }

    #[test]
    fn mixer_geometry_signs() {
        // Speeding up the left pair (motors 2 and 3) rolls right-wing-down:
        // positive torque about body x (FLU). Speeding up the front pair
        // (1 and 3) pitches nose-up, which is negative about body y (FLU).
        // Speeding up the CCW pair (1 and 2) yaws the body clockwise (−z).
        let model = RigidBodyModel::new(&VehicleParams::default());
        let hover = 700.0;
        let left = model.rotor_wrench(&[hover, hover + 10.0, hover + 10.0, hover]);
        assert!(left.torque_body_n_m.x > 0.0 && left.torque_body_n_m.y.abs() < 1e-12);
        let front = model.rotor_wrench(&[hover + 10.0, hover, hover + 10.0, hover]);
        assert!(front.torque_body_n_m.y < 0.0 && front.torque_body_n_m.x.abs() < 1e-12);
        let ccw = model.rotor_wrench(&[hover + 10.0, hover + 10.0, hover, hover]);
        assert!(ccw.torque_body_n_m.z < 0.0);
        assert!(ccw.rotor_momentum_z_n_m_s > 0.0);
    }

    #[test]
    fn positive_pitch_accelerates_forward_positive_roll_moves_right() {
        let params = drag_free_params();
        let model = RigidBodyModel::new(&params);
        let hover = params.hover_speed_rad_s();
        let inputs = ForceInputs {
            rotor_speed_rad_s: [hover; 4],
            ..Default::default()
        };
        let wrench = model.rotor_wrench(&inputs.rotor_speed_rad_s);
        let mut state = RigidBodyState::at_rest(Vector3::new(0.0, 0.0, 10.0), 0.0);
        state.attitude = UnitQuaternion::from_euler_angles(0.0, 0.1, 0.0).into_inner();
        assert!(
            model
                .derivative(&state, &inputs, &wrench)
                .acceleration_world_m_s2
                .x
                > 0.0
        );
        state.attitude = UnitQuaternion::from_euler_angles(0.1, 0.0, 0.0).into_inner();
        assert!(
            model
                .derivative(&state, &inputs, &wrench)
                .acceleration_world_m_s2
                .y
                < 0.0
        );
    }
}
