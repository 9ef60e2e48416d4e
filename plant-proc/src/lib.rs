//! `plant-proc`: the simulated quadrotor.
//!
//! A pure core: [`Quadrotor::step`] advances the 6-DOF state by one tick from
//! inputs that are passed in (rotor speeds from the ESC side, wind, external
//! force/torque and the surface below from the disturbance side). No clocks,
//! no IPC; the binary shell (multi-process rig) and the in-process loop both
//! drive this struct.
//!
//! Contact model: the CG may not go below the surface (ground z = 0 or the
//! ship deck) plus the landing-gear height. On penetration the vehicle is put
//! back on the surface; a velocity into the surface is removed (inelastic, no
//! bounce), and while pressed against it the vehicle neither slides nor
//! rotates about its roll and pitch axes (landing gear friction): a tick
//! that starts on the gear is integrated without those accelerations, and
//! the position and attitude it started with are kept exactly.

#![warn(missing_docs)]

pub mod dynamics;
pub mod node;
pub mod params;
pub mod sensors;

use nalgebra::{Quaternion, UnitQuaternion, Vector3};
use rig_msgs::config::{check_range, check_range_each};
use rig_msgs::{ContactState, InvalidField, MOTOR_COUNT, VehicleState};
use serde::{Deserialize, Serialize};

pub use dynamics::{ForceInputs, RigidBodyModel, RigidBodyState, quaternion_to_euler_rpy};
pub use node::{PlantNode, PlantSetup, StaleInput};
pub use params::{RotorParams, VehicleParams};
pub use sensors::{SensorModel, SensorParams};

/// `[initial]` section of a scenario: where the vehicle starts.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct InitialState {
    /// CG position, world frame, m. Default (0, 0, 5): hovering 5 m up.
    pub position_world_m: [f64; 3],
    /// CG velocity, world frame, m/s. Default 0.
    pub velocity_world_m_s: [f64; 3],
    /// ZYX Euler angles (roll, pitch, yaw), rad. Default 0.
    pub attitude_rpy_rad: [f64; 3],
    /// Body rates, rad/s. Default 0.
    pub body_rate_rad_s: [f64; 3],
}

impl Default for InitialState {
    fn default() -> Self {
        Self {
            position_world_m: [0.0, 0.0, 5.0],
            velocity_world_m_s: [0.0; 3],
            attitude_rpy_rad: [0.0; 3],
            body_rate_rad_s: [0.0; 3],
        }
    }
}

impl InitialState {
    /// Checks every field; paths are rooted at `initial`. Position ±1e4 m,
    /// velocity ±100 m/s, roll and yaw ±3.2 rad, pitch ±1.5 rad, body rates
    /// ±50 rad/s.
    pub fn validate(&self) -> Result<(), InvalidField> {
        check_range_each(
            "initial.position_world_m",
            &self.position_world_m,
            -1.0e4,
            1.0e4,
        )?;
        check_range_each(
            "initial.velocity_world_m_s",
            &self.velocity_world_m_s,
            -100.0,
            100.0,
        )?;
        check_range(
            "initial.attitude_rpy_rad[0]",
            self.attitude_rpy_rad[0],
            -3.2,
            3.2,
        )?;
        check_range(
            "initial.attitude_rpy_rad[1]",
            self.attitude_rpy_rad[1],
            -1.5,
            1.5,
        )?;
        check_range(
            "initial.attitude_rpy_rad[2]",
            self.attitude_rpy_rad[2],
            -3.2,
            3.2,
        )?;
        check_range_each(
            "initial.body_rate_rad_s",
            &self.body_rate_rad_s,
            -50.0,
            50.0,
        )?;
        Ok(())
    }

    /// The rigid-body state: the attitude quaternion is built from the ZYX
    /// Euler angles.
    pub fn to_state(&self) -> RigidBodyState {
        let [roll, pitch, yaw] = self.attitude_rpy_rad;
        RigidBodyState {
            position_world_m: Vector3::from(self.position_world_m),
            velocity_world_m_s: Vector3::from(self.velocity_world_m_s),
            attitude: UnitQuaternion::from_euler_angles(roll, pitch, yaw).into_inner(),
            body_rate_rad_s: Vector3::from(self.body_rate_rad_s),
        }
    }
}

/// The surface below the vehicle at the end of the coming step.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct SurfaceSample {
    /// World z of the surface under the vehicle, m.
    pub height_m: f64,
    /// Vertical velocity of that surface point, m/s.
    pub vertical_velocity_m_s: f64,
}

/// Everything the plant needs for one step.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct StepInputs {
    /// Rotor speeds, wind and external force/torque, held over the step.
    pub forces: ForceInputs,
    /// Ground or deck under the vehicle, for the contact model.
    pub surface: SurfaceSample,
}

/// The simulated vehicle.
#[derive(Clone, Debug)]
pub struct Quadrotor {
    model: RigidBodyModel,
    state: RigidBodyState,
    substeps: u32,
    landing_gear_height_m: f64,
    rotor_speed_rad_s: [f64; MOTOR_COUNT],
    specific_force_body_m_s2: Vector3<f64>,
    contact: ContactState,
    /// The last step ended pressed against the surface, on the gear.
    on_gear: bool,
}

impl Quadrotor {
    /// A vehicle at `initial`, integrating each step in `substeps` RK4 substeps.
    pub fn new(
        params: &VehicleParams,
        initial: &InitialState,
        substeps: u32,
    ) -> Result<Self, InvalidField> {
        params.validate()?;
        initial.validate()?;
        if !(1..=100).contains(&substeps) {
            return Err(InvalidField::new(
                "simulation.plant_substeps",
                substeps,
                "an integer in [1, 100]",
            ));
        }
        let model = RigidBodyModel::new(params);
        let state = initial.to_state();
        // Start with the accelerometer reading of the initial state under
        // hover thrust, so tick 0 reports a consistent specific force.
        let hover_speed = params.hover_speed_rad_s();
        let rotor_speed_rad_s = [hover_speed; MOTOR_COUNT];
        let inputs = ForceInputs {
            rotor_speed_rad_s,
            ..Default::default()
        };
        let wrench = model.rotor_wrench(&rotor_speed_rad_s);
        let specific_force_body_m_s2 = model
            .derivative(&state, &inputs, &wrench)
            .specific_force_body_m_s2;
        Ok(Self {
            model,
            state,
            substeps,
            landing_gear_height_m: params.landing_gear_height_m,
            rotor_speed_rad_s,
            specific_force_body_m_s2,
            contact: ContactState::default(),
            on_gear: false,
        })
    }

    /// The rigid-body model (constants from the vehicle parameters).
    pub fn model(&self) -> &RigidBodyModel {
        &self.model
    }

    /// The current true rigid-body state.
    pub fn rigid_body(&self) -> &RigidBodyState {
        &self.state
    }

    /// Overrides the rigid-body state (tests and scenario resets).
    pub fn set_rigid_body(&mut self, state: RigidBodyState) {
        self.state = state;
    }

    /// Contact flags after the last step (all clear before the first).
    pub fn contact(&self) -> ContactState {
        self.contact
    }

    /// Rotor speeds the last step was integrated with, rad/s (before the
    /// first step: hover speed).
    pub fn rotor_speed_rad_s(&self) -> [f64; MOTOR_COUNT] {
        self.rotor_speed_rad_s
    }

    /// The current true state in wire form.
    pub fn vehicle_state(&self) -> VehicleState {
        let attitude = self.state.attitude;
        VehicleState {
            position_world_m: self.state.position_world_m.into(),
            velocity_world_m_s: self.state.velocity_world_m_s.into(),
            attitude_wxyz: [attitude.w, attitude.i, attitude.j, attitude.k],
            euler_rpy_rad: self.state.euler_rpy_rad(),
            body_rate_rad_s: self.state.body_rate_rad_s.into(),
            specific_force_body_m_s2: self.specific_force_body_m_s2.into(),
        }
    }

    /// Advances by `dt_s` with inputs held constant, then resolves contact.
    pub fn step(&mut self, inputs: &StepInputs, dt_s: f64) -> ContactState {
        let before = self.state;
        let was_in_contact = self.contact.is_in_contact();
        let was_on_gear = self.on_gear;
        let substep_s = dt_s / f64::from(self.substeps);
        for _ in 0..self.substeps {
            self.state = if was_on_gear {
                self.model
                    .rk4_step_on_gear(&self.state, &inputs.forces, substep_s)
            } else {
                self.model.rk4_step(&self.state, &inputs.forces, substep_s)
            };
        }
        self.rotor_speed_rad_s = inputs.forces.rotor_speed_rad_s;
        self.resolve_contact(&inputs.surface, was_on_gear.then_some((&before, dt_s)));
        self.contact.touchdown = u8::from(self.contact.is_in_contact() && !was_in_contact);
        let wrench = self.model.rotor_wrench(&inputs.forces.rotor_speed_rad_s);
        self.specific_force_body_m_s2 = self
            .model
            .derivative(&self.state, &inputs.forces, &wrench)
            .specific_force_body_m_s2;
        self.contact
    }

    /// Puts the vehicle back on `surface` if it went below it. `held` is
    /// the state before the step, and the step, when it began on the gear
    /// (the last step ended pressed against the surface):
    /// pressed against the surface, the vehicle then keeps that state's
    /// horizontal position, roll and pitch exactly (the step's integration
    /// would otherwise creep them by ½·a·dt² a tick while the rates are
    /// zeroed), and turns only in yaw, at its yaw rate.
    fn resolve_contact(&mut self, surface: &SurfaceSample, held: Option<(&RigidBodyState, f64)>) {
        let floor_m = surface.height_m + self.landing_gear_height_m;
        self.on_gear = false;
        let state = &mut self.state;
        if state.position_world_m.z > floor_m {
            self.contact.in_contact = 0;
            return;
        }
        let relative_vz_m_s = state.velocity_world_m_s.z - surface.vertical_velocity_m_s;
        if !self.contact.is_in_contact() {
            self.contact.touchdown_relative_vz_m_s = relative_vz_m_s;
        }
        self.contact.in_contact = 1;
        state.position_world_m.z = floor_m;
        if relative_vz_m_s <= 0.0 {
            // Pressed against the surface: no penetration, no sliding, gear
            // keeps roll and pitch from rotating. Yaw stays free.
            state.velocity_world_m_s = Vector3::new(0.0, 0.0, surface.vertical_velocity_m_s);
            state.body_rate_rad_s.x = 0.0;
            state.body_rate_rad_s.y = 0.0;
            self.on_gear = true;
            if let Some((before, dt_s)) = held {
                state.position_world_m.x = before.position_world_m.x;
                state.position_world_m.y = before.position_world_m.y;
                // With p = q = 0 the ZYX yaw rate is r·cos φ / cos θ. A turn
                // about the world's z axis changes the yaw only; none (r = 0)
                // leaves the attitude bit for bit.
                let [roll, pitch, _] = before.euler_rpy_rad();
                let r_rad_s = 0.5 * (before.body_rate_rad_s.z + state.body_rate_rad_s.z);
                let turned_rad = r_rad_s * dt_s * roll.cos() / pitch.cos();
                state.attitude = UnitQuaternion::from_axis_angle(&Vector3::z_axis(), turned_rad)
                    .into_inner()
                    * before.attitude;
            }
        }
    }
}

/// Builds a unit quaternion from `[w, x, y, z]` (wire form).
pub fn quaternion_from_wxyz(wxyz: &[f64; 4]) -> Quaternion<f64> {
    Quaternion::new(wxyz[0], wxyz[1], wxyz[2], wxyz[3])
}

#[cfg(test)]
mod tests {
    use super::*;

    const DT_S: f64 = 0.001;

    fn no_drag() -> VehicleParams {
        VehicleParams {
            linear_drag_n_per_m_s: [0.0; 3],
            rotational_drag_n_m_per_rad_s: [0.0; 3],
            ..VehicleParams::default()
        }
    }

    fn inputs_with_rotors(speed_rad_s: f64) -> StepInputs {
        StepInputs {
            forces: ForceInputs {
                rotor_speed_rad_s: [speed_rad_s; MOTOR_COUNT],
                ..Default::default()
            },
            surface: SurfaceSample {
                height_m: -1.0e6,
                vertical_velocity_m_s: 0.0,
            },
        }
    }

    #[test]
    fn hover_balance_holds_position_for_ten_seconds() {
        // With the paper's drag on, hover thrust must still balance exactly.
        let params = VehicleParams::default();
        let mut plant = Quadrotor::new(&params, &InitialState::default(), 1).unwrap();
        let inputs = inputs_with_rotors(params.hover_speed_rad_s());
        for _ in 0..10_000 {
            plant.step(&inputs, DT_S);
        }
        let state = plant.rigid_body();
        let drift = (state.position_world_m - Vector3::new(0.0, 0.0, 5.0)).norm();
        assert!(drift < 1e-9, "drift {drift} m");
        assert!(state.body_rate_rad_s.norm() < 1e-12);
    }

    #[test]
    fn free_fall_matches_closed_form() {
        let params = no_drag();
        let initial = InitialState {
            position_world_m: [0.0, 0.0, 100.0],
            ..Default::default()
        };
        let mut plant = Quadrotor::new(&params, &initial, 1).unwrap();
        let inputs = inputs_with_rotors(0.0);
        for _ in 0..2000 {
            plant.step(&inputs, DT_S);
        }
        let t = 2.0;
        let expected_z = 100.0 - 0.5 * params.gravity_m_s2 * t * t;
        let state = plant.rigid_body();
        // RK4 integrates a quadratic exactly; only rounding remains.
        assert!((state.position_world_m.z - expected_z).abs() < 1e-9);
        assert!((state.velocity_world_m_s.z + params.gravity_m_s2 * t).abs() < 1e-9);
    }

    #[test]
    fn fall_with_linear_drag_matches_exponential_closed_form() {
        let params = VehicleParams {
            linear_drag_n_per_m_s: [0.0, 0.0, 0.6],
            ..no_drag()
        };
        let initial = InitialState {
            position_world_m: [0.0, 0.0, 500.0],
            ..Default::default()
        };
        let mut plant = Quadrotor::new(&params, &initial, 1).unwrap();
        let inputs = inputs_with_rotors(0.0);
        for _ in 0..3000 {
            plant.step(&inputs, DT_S);
        }
        let (m, k, g, t) = (params.mass_kg, 0.6, params.gravity_m_s2, 3.0);
        let terminal = m * g / k;
        let expected_vz = -terminal * (1.0 - (-k * t / m).exp());
        let expected_z = 500.0 - terminal * (t - m / k * (1.0 - (-k * t / m).exp()));
        let state = plant.rigid_body();
        assert!((state.velocity_world_m_s.z - expected_vz).abs() < 1e-10);
        assert!((state.position_world_m.z - expected_z).abs() < 1e-9);
    }

    /// World-frame angular momentum R·I·ω and rotational energy.
    fn momentum_and_energy(plant: &Quadrotor) -> (Vector3<f64>, f64) {
        let state = plant.rigid_body();
        let inertia = plant.model().inertia_kg_m2();
        let body_momentum = inertia.component_mul(&state.body_rate_rad_s);
        let rotation = UnitQuaternion::new_normalize(state.attitude);
        let energy = 0.5 * body_momentum.dot(&state.body_rate_rad_s);
        (rotation * body_momentum, energy)
    }

    #[test]
    fn torque_free_spin_conserves_angular_momentum_and_energy() {
        // Asymmetric inertia and a rate about all axes: the body tumbles
        // (intermediate-axis dynamics), but L in the world frame and the
        // rotational energy must stay constant.
        let params = VehicleParams {
            inertia_kg_m2: [0.017, 0.025, 0.004],
            gravity_m_s2: 0.0,
            ..no_drag()
        };
        let initial = InitialState {
            body_rate_rad_s: [1.0, 3.0, -2.0],
            ..Default::default()
        };
        let mut plant = Quadrotor::new(&params, &initial, 1).unwrap();
        let (momentum_start, energy_start) = momentum_and_energy(&plant);
        let inputs = inputs_with_rotors(0.0);
        for _ in 0..10_000 {
            plant.step(&inputs, DT_S);
            let norm = plant.rigid_body().attitude.norm();
            assert!((norm - 1.0).abs() < 1e-14, "quaternion norm {norm}");
        }
        let (momentum_end, energy_end) = momentum_and_energy(&plant);
        let relative = (momentum_end - momentum_start).norm() / momentum_start.norm();
        assert!(relative < 1e-9, "angular momentum drift {relative}");
        assert!(((energy_end - energy_start) / energy_start).abs() < 1e-9);
    }

    #[test]
    fn rotor_gyroscopic_coupling_conserves_total_momentum() {
        // Spinning rotors add h·ẑ to the body's momentum; with no net
        // external torque the total R·(I·ω + h·ẑ) is conserved while the
        // rotor term makes the body precess. Motors 1 and 2 (both CCW) sit
        // on a diagonal, so their thrust gives no roll or pitch torque; their
        // yaw drag torque is cancelled by an equal external torque.
        let params = VehicleParams {
            gravity_m_s2: 0.0,
            rotor: RotorParams {
                inertia_kg_m2: 1.0e-3,
                ..RotorParams::default()
            },
            ..no_drag()
        };
        let initial = InitialState {
            body_rate_rad_s: [0.5, -0.3, 0.2],
            ..Default::default()
        };
        let mut plant = Quadrotor::new(&params, &initial, 1).unwrap();
        let speeds = [600.0, 600.0, 0.0, 0.0];
        let wrench = plant.model().rotor_wrench(&speeds);
        assert!(wrench.torque_body_n_m.x.abs() < 1e-12 && wrench.torque_body_n_m.y.abs() < 1e-12);
        let mut inputs = inputs_with_rotors(0.0);
        inputs.forces.rotor_speed_rad_s = speeds;
        inputs.forces.torque_body_n_m = -wrench.torque_body_n_m;
        let total = |plant: &Quadrotor| {
            let state = plant.rigid_body();
            let body = plant
                .model()
                .inertia_kg_m2()
                .component_mul(&state.body_rate_rad_s)
                + Vector3::new(0.0, 0.0, wrench.rotor_momentum_z_n_m_s);
            UnitQuaternion::new_normalize(state.attitude) * body
        };
        let start = total(&plant);
        let mut without_rotor_term = Quadrotor::new(&params, &initial, 1).unwrap();
        for _ in 0..5000 {
            plant.step(&inputs, DT_S);
            without_rotor_term.step(&inputs_with_rotors(0.0), DT_S);
        }
        let drift = (total(&plant) - start).norm() / start.norm();
        assert!(drift < 1e-9, "relative momentum drift {drift}");
        // The rotor term did act: the motion differs from the rotor-free body.
        let difference = (plant.rigid_body().body_rate_rad_s
            - without_rotor_term.rigid_body().body_rate_rad_s)
            .norm();
        assert!(
            difference > 0.1,
            "rotor gyroscopic term had no effect ({difference})"
        );
    }

    #[test]
    fn rk4_shows_fourth_order_convergence() {
        // A smooth, nonlinear manoeuvre: tilted, spinning, differential
        // thrust, drag on. Integrate 0.5 s at h, h/2, h/4 and compare with a
        // fine reference; the error ratio between halvings tends to 2⁴ = 16.
        let params = VehicleParams {
            quadratic_drag_area_m2: [0.05, 0.05, 0.1],
            ..VehicleParams::default()
        };
        let initial = InitialState {
            position_world_m: [0.0, 0.0, 50.0],
            velocity_world_m_s: [3.0, -1.0, 0.5],
            attitude_rpy_rad: [0.2, -0.1, 0.3],
            body_rate_rad_s: [2.0, -1.5, 3.0],
        };
        let mut inputs = inputs_with_rotors(0.0);
        inputs.forces.rotor_speed_rad_s = [650.0, 720.0, 700.0, 690.0];
        inputs.forces.wind_world_m_s = Vector3::new(2.0, 1.0, 0.0);
        let final_state = |step_s: f64| {
            let mut plant = Quadrotor::new(&params, &initial, 1).unwrap();
            let steps = (0.5 / step_s).round() as usize;
            for _ in 0..steps {
                plant.step(&inputs, step_s);
            }
            *plant.rigid_body()
        };
        let reference = final_state(0.02 / 64.0);
        let error = |step_s: f64| {
            let state = final_state(step_s);
            (state.position_world_m - reference.position_world_m).norm()
                + (state.body_rate_rad_s - reference.body_rate_rad_s).norm()
                + (state.attitude - reference.attitude).norm()
        };
        let errors = [error(0.02), error(0.01), error(0.005)];
        for pair in errors.windows(2) {
            let order = (pair[0] / pair[1]).log2();
            assert!(
                (3.6..4.4).contains(&order),
                "observed order {order} from {errors:?}"
            );
        }
    }

    #[test]
    fn never_sinks_through_ground_and_detects_touchdown() {
        let params = VehicleParams::default();
        let initial = InitialState {
            position_world_m: [0.0, 0.0, 1.0],
            ..Default::default()
        };
        let mut plant = Quadrotor::new(&params, &initial, 1).unwrap();
        let mut inputs = inputs_with_rotors(0.0);
        inputs.surface = SurfaceSample::default();
        let mut touchdowns = 0;
        for _ in 0..2000 {
            let contact = plant.step(&inputs, DT_S);
            assert!(plant.rigid_body().position_world_m.z >= params.landing_gear_height_m - 1e-12);
            touchdowns += usize::from(contact.is_touchdown());
        }
        assert_eq!(touchdowns, 1);
        let contact = plant.contact();
        assert!(contact.is_in_contact());
        // Free fall from 0.9 m above the gear: v = −sqrt(2·g·0.9) ≈ −4.2 m/s.
        let expected = -(2.0 * params.gravity_m_s2 * 0.9_f64).sqrt();
        assert!((contact.touchdown_relative_vz_m_s - expected).abs() < 0.05);
        assert_eq!(plant.rigid_body().velocity_world_m_s, Vector3::zeros());
    }

    #[test]
    fn held_on_the_ground_nothing_moves_but_yaw() {
        // On the ground below lift-off thrust, with a roll and pitch torque
        // that would tip it: after the touchdown tick, position, velocity,
        // roll and pitch stay exactly as they are, tick after tick.
        let params = VehicleParams::default();
        let initial = InitialState {
            position_world_m: [1.0, -2.0, params.landing_gear_height_m],
            attitude_rpy_rad: [0.01, -0.02, 0.3],
            ..Default::default()
        };
        let mut plant = Quadrotor::new(&params, &initial, 1).unwrap();
        let mut inputs = inputs_with_rotors(0.5 * params.hover_speed_rad_s());
        inputs.surface = SurfaceSample::default();
        inputs.forces.torque_body_n_m = Vector3::new(0.05, -0.03, 0.0);
        plant.step(&inputs, DT_S);
        let held = *plant.rigid_body();
        for tick in 0..5000 {
            plant.step(&inputs, DT_S);
            assert!(plant.contact().is_in_contact());
            let now = *plant.rigid_body();
            // The touchdown tick leaves a yaw rate of order 1e-25 rad/s
            // (the roll and pitch rates' coupling before they were
            // stopped), which yaw drag then decays: a turn far below one
            // ulp of the attitude.
            assert!(now.body_rate_rad_s.z.abs() <= held.body_rate_rad_s.z.abs());
            assert!(held.body_rate_rad_s.z.abs() < 1e-20);
            let without_yaw_rate = RigidBodyState {
                body_rate_rad_s: Vector3::new(
                    now.body_rate_rad_s.x,
                    now.body_rate_rad_s.y,
                    held.body_rate_rad_s.z,
                ),
                ..now
            };
            assert_eq!(without_yaw_rate, held, "tick {tick}");
        }
        // A yaw torque turns it in yaw only.
        inputs.forces.torque_body_n_m.z = 0.02;
        for _ in 0..1000 {
            plant.step(&inputs, DT_S);
        }
        let turned = plant.rigid_body();
        let [roll, pitch, yaw] = turned.euler_rpy_rad();
        let [roll0, pitch0, yaw0] = held.euler_rpy_rad();
        assert!((roll - roll0).abs() < 1e-12 && (pitch - pitch0).abs() < 1e-12);
        assert!(yaw > yaw0 + 0.01, "yaw {yaw0} -> {yaw}");
        assert_eq!(
            (turned.position_world_m, turned.velocity_world_m_s),
            (held.position_world_m, held.velocity_world_m_s)
        );
    }

    #[test]
    fn rides_a_rising_deck() {
        // The surface rises at 0.5 m/s under a vehicle at rest on it: it is
        // carried up, never below the surface.
        let params = VehicleParams::default();
        let initial = InitialState {
            position_world_m: [0.0, 0.0, 0.1],
            ..Default::default()
        };
        let mut plant = Quadrotor::new(&params, &initial, 1).unwrap();
        for tick in 1..=1000 {
            let surface_height = 0.5 * tick as f64 * DT_S;
            let mut inputs = inputs_with_rotors(0.0);
            inputs.surface = SurfaceSample {
                height_m: surface_height,
                vertical_velocity_m_s: 0.5,
            };
            plant.step(&inputs, DT_S);
            let z = plant.rigid_body().position_world_m.z;
            assert!(z >= surface_height + 0.1 - 1e-12, "tick {tick}: z {z}");
        }
        assert!((plant.rigid_body().velocity_world_m_s.z - 0.5).abs() < 1e-12);
    }

    #[test]
    fn rejects_bad_substeps() {
        let error =
            Quadrotor::new(&VehicleParams::default(), &InitialState::default(), 0).unwrap_err();
        assert_eq!(error.field, "simulation.plant_substeps");
    }
}
