//! `controller-proc`: the flight controller as a pure core.
//!
//! Structure (the paper's): an outer PID position loop (eq. 2-5) produces a
//! desired acceleration, turned into roll/pitch references and a collective
//! thrust; an inner attitude loop (ADRC per axis, or the PID baseline) turns
//! attitude references into body torques; the X mixer turns thrust and
//! torques into rotor speed set-points. [`FlightController::update`] does one
//! 1 kHz tick from the measured state; time is passed in.

#![warn(missing_docs)]

pub mod adrc;
pub mod config;
pub mod han;
pub mod mixer;
pub mod pid;
pub mod position;
pub mod reference;

use rig_msgs::{
    ControllerDebug, DeckObservation, MotorCommand, PlantState, Stamp, VehicleState, tick_time_s,
};

pub use config::{ControllerConfig, ControllerKind, ObserverInput, VehicleModel};
pub use reference::{Reference, ReferenceConfig};

use adrc::{AdrcAxis, AdrcAxisParams};
use mixer::{Mixer, MixerOutput};
use pid::{Pid, PidGains};
use position::{AttitudeTarget, PositionController};

/// Everything the controller is built from, as the launcher resolved it
/// from the scenario (`controller-proc` receives exactly this).
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ControllerSetup {
    /// Attitude law and tuning.
    pub controller: ControllerConfig,
    /// What the vehicle should do.
    pub reference: ReferenceConfig,
    /// The airframe as the controller models it (true values unless the
    /// scenario sets a model mismatch).
    pub model: VehicleModel,
    /// The plant's state at tick 0, which the controller starts from.
    pub initial_state: VehicleState,
}

/// Contact time after the landing descent after which the motors stop, s.
const LANDED_CONFIRM_S: f64 = 0.2;

/// Everything the controller reads at tick k.
#[derive(Clone, Copy, Debug)]
pub struct ControllerInput<'a> {
    /// Tick k of the plant state being answered.
    pub tick: u64,
    /// Simulation time of tick k, s ([`tick_time_s`]).
    pub t_s: f64,
    /// Measured (or true, with sensors off) vehicle state.
    pub measured: &'a VehicleState,
    /// Ship deck as relayed by the plant.
    pub deck: &'a DeckObservation,
    /// Landing-gear contact switch.
    pub in_contact: bool,
    /// Rotor speeds the ESCs reported for the last step, rad/s.
    pub rotor_speed_rad_s: &'a [f64; rig_msgs::MOTOR_COUNT],
}

/// Attitude law of the three axes (roll, pitch, yaw).
// Built once and owned by the controller (never moved in the loop), so
// the size difference between the variants costs nothing.
#[allow(clippy::large_enum_variant)]
#[derive(Clone, Debug)]
enum AttitudeLaw {
    Adrc([AdrcAxis; 3]),
    Pid([Pid; 3]),
}

/// Per-axis attitude output.
#[derive(Clone, Copy, Debug, Default)]
struct AttitudeOutput {
    torque_body_n_m: [f64; 3],
    z1: [f64; 3],
    z2: [f64; 3],
    z3: [f64; 3],
}

/// Euler angle rates from body rates (ZYX): [φ̇, θ̇, ψ̇].
fn euler_rates(euler_rpy_rad: &[f64; 3], body_rate_rad_s: &[f64; 3]) -> [f64; 3] {
    let [roll, pitch, _] = *euler_rpy_rad;
    let [p, q, r] = *body_rate_rad_s;
    let (sin_roll, cos_roll) = roll.sin_cos();
    // Pitch is kept away from ±90° by the tilt limit; guard anyway.
    let cos_pitch = pitch.cos().max(1e-3);
    let tan_pitch = pitch.sin() / cos_pitch;
    [
        p + (sin_roll * q + cos_roll * r) * tan_pitch,
        cos_roll * q - sin_roll * r,
        (sin_roll * q + cos_roll * r) / cos_pitch,
    ]
}

fn wrap_angle(angle_rad: f64) -> f64 {
    let wrapped =
        (angle_rad + std::f64::consts::PI).rem_euclid(std::f64::consts::TAU) - std::f64::consts::PI;
    if wrapped.is_finite() { wrapped } else { 0.0 }
}

/// The flight controller.
#[derive(Clone, Debug)]
pub struct FlightController {
    kind: ControllerKind,
    observer_input: ObserverInput,
    dt_s: f64,
    reference: ReferenceConfig,
    position: PositionController,
    attitude: AttitudeLaw,
    mixer: Mixer,
    divider: u32,
    target: AttitudeTarget,
    /// Measured yaw, unwrapped so the yaw observer sees a continuous signal.
    yaw_unwrapped_rad: f64,
    previous_mixer: MixerOutput,
    previous_torque_cmd: [f64; 3],
    landed_for_s: f64,
    last_reference: Reference,
}

impl FlightController {
    /// The controller of a resolved setup, on the rig's 1 ms tick.
    pub fn from_setup(setup: &ControllerSetup) -> Self {
        Self::new(
            &setup.controller,
            &setup.reference,
            &setup.model,
            &setup.initial_state,
            rig_msgs::TICK_PERIOD_S,
        )
    }

    /// Builds the controller. `config` must have been validated with
    /// [`ControllerConfig::validate`] and `reference` with its own check.
    pub fn new(
        config: &ControllerConfig,
        reference: &ReferenceConfig,
        model: &VehicleModel,
        initial: &VehicleState,
        dt_s: f64,
    ) -> Self {
        let inertia = model.inertia_kg_m2;
        let bandwidth = config.attitude_bandwidth_rad_s;
        let attitude = if config.kind.is_adrc() {
            let linear = config.kind == ControllerKind::Ladrc;
            let adrc = &config.adrc;
            let axis = |index: usize| {
                let params = AdrcAxisParams {
                    control_bandwidth_rad_s: bandwidth[index],
                    observer_bandwidth_rad_s: bandwidth[index] * adrc.observer_bandwidth_ratio,
                    td_speed_rad_s2: adrc.td_speed_rad_s2[index],
                    td_filter_step_s: adrc.td_filter_ticks * dt_s,
                    eso_alpha: if linear { [1.0, 1.0] } else { adrc.eso_alpha },
                    eso_delta: adrc.eso_delta_rad,
                    nlsef_alpha: if linear { [1.0, 1.0] } else { adrc.nlsef_alpha },
                    nlsef_delta: adrc.nlsef_delta,
                    b0: adrc.b0_scale / inertia[index],
                };
                AdrcAxis::new(params, initial.euler_rpy_rad[index])
            };
            AttitudeLaw::Adrc([axis(0), axis(1), axis(2)])
        } else {
            let integral_fraction = if config.kind == ControllerKind::PidWeak {
                config.pid.weak_integral_fraction
            } else {
                1.0
            };
            let mixer = Mixer::new(model);
            let axis = |index: usize| {
                let omega = bandwidth[index];
                let limit = if index == 2 {
                    mixer.max_yaw_torque_n_m()
                } else {
                    mixer.max_roll_pitch_torque_n_m()
                };
                // Poles (s + ωc)³ on I·θ̈ = u: Kp = 3ωc²·I, Ki = ωc³·I, Kd = 3ωc·I.
                Pid::new(PidGains {
                    kp: 3.0 * omega * omega * inertia[index],
                    ki: integral_fraction * omega * omega * omega * inertia[index],
                    kd: 3.0 * omega * inertia[index],
                    derivative_filter_s: config.pid.derivative_filter_s,
                    output_limit: limit,
                })
            };
            AttitudeLaw::Pid([axis(0), axis(1), axis(2)])
        };
        let hover_thrust_n = model.mass_kg * model.gravity_m_s2;
        let mixer = Mixer::new(model);
        let previous_mixer = mixer.mix(hover_thrust_n, [0.0; 3]);
        let deck = DeckObservation::default();
        let last_reference = reference::evaluate(reference, 0.0, &deck);
        Self {
            kind: config.kind,
            observer_input: config.adrc.observer_input,
            dt_s,
            reference: reference.clone(),
            position: PositionController::new(&config.position, model, dt_s),
            attitude,
            mixer,
            divider: config.position.divider,
            target: AttitudeTarget {
                roll_rad: 0.0,
                pitch_rad: 0.0,
                thrust_n: hover_thrust_n,
            },
            yaw_unwrapped_rad: initial.euler_rpy_rad[2],
            previous_mixer,
            previous_torque_cmd: [0.0; 3],
            landed_for_s: 0.0,
            last_reference,
        }
    }

    /// The attitude law.
    pub fn kind(&self) -> ControllerKind {
        self.kind
    }

    /// Command k from plant state k: the node entry point used by the
    /// in-process loop and the `controller-proc` process alike.
    pub fn update_from_state(&mut self, state: &PlantState) -> MotorCommand {
        let tick = state.stamp.tick;
        self.update(&ControllerInput {
            tick,
            t_s: tick_time_s(tick),
            measured: &state.measured,
            deck: &state.deck,
            in_contact: state.contact.is_in_contact(),
            rotor_speed_rad_s: &state.rotor_speed_rad_s,
        })
    }

    /// One control tick.
    pub fn update(&mut self, input: &ControllerInput<'_>) -> MotorCommand {
        let measured = input.measured;
        let euler = measured.euler_rpy_rad;
        self.yaw_unwrapped_rad += wrap_angle(euler[2] - wrap_angle(self.yaw_unwrapped_rad));
        let angles = [euler[0], euler[1], self.yaw_unwrapped_rad];

        if self.landed_for_s >= LANDED_CONFIRM_S {
            // On the deck with the motors stopped: the loops stay reset until
            // the scenario ends (no take-off logic yet).
            self.position.reset();
        } else if input.tick.is_multiple_of(u64::from(self.divider)) {
            // Deck references need the deck; until the first deck sample
            // arrives, hold the current position.
            self.last_reference = if self.reference.needs_deck() && !input.deck.is_valid() {
                Reference {
                    position_world_m: measured.position_world_m,
                    yaw_rad: euler[2],
                    ..Default::default()
                }
            } else {
                reference::evaluate(&self.reference, input.t_s, input.deck)
            };
            self.target = self.position.update(&self.last_reference, measured);
        }
        let reference = self.last_reference;

        // Landing: once the descent is complete and the gear has been in
        // contact for a while, stop the motors and reset the observers.
        if reference.landing_complete && input.in_contact {
            self.landed_for_s += self.dt_s;
        } else {
            self.landed_for_s = 0.0;
        }
        let landed = self.landed_for_s >= LANDED_CONFIRM_S;

        let yaw_reference =
            self.yaw_unwrapped_rad + wrap_angle(reference.yaw_rad - self.yaw_unwrapped_rad);
        let attitude_reference = [self.target.roll_rad, self.target.pitch_rad, yaw_reference];
        let rates = euler_rates(&euler, &measured.body_rate_rad_s);
        let commanded = self.previous_mixer.torque_achieved_body_n_m;
        let observed = match self.observer_input {
            ObserverInput::EscFeedback => self.mixer.wrench_from_speeds(input.rotor_speed_rad_s).1,
            ObserverInput::Commanded => commanded,
        };
        let attitude = if landed {
            self.reset_attitude(&angles);
            AttitudeOutput::default()
        } else {
            self.attitude_update(&attitude_reference, &angles, &rates, &commanded, &observed)
        };
        let thrust_n = if landed { 0.0 } else { self.target.thrust_n };
        let mixed = self.mixer.mix(thrust_n, attitude.torque_body_n_m);
        self.previous_mixer = mixed;
        self.previous_torque_cmd = attitude.torque_body_n_m;

        MotorCommand {
            stamp: Stamp::new(input.tick, input.tick),
            rotor_speed_cmd_rad_s: mixed.rotor_speed_rad_s,
            debug: ControllerDebug {
                position_ref_world_m: reference.position_world_m,
                attitude_ref_rpy_rad: [
                    attitude_reference[0],
                    attitude_reference[1],
                    wrap_angle(yaw_reference),
                ],
                eso_z1_rad: attitude.z1,
                eso_z2_rad_s: attitude.z2,
                eso_z3_rad_s2: attitude.z3,
                torque_cmd_body_n_m: attitude.torque_body_n_m,
                torque_achieved_body_n_m: mixed.torque_achieved_body_n_m,
                thrust_cmd_n: thrust_n,
                thrust_achieved_n: mixed.thrust_achieved_n,
                saturated: u8::from(mixed.saturated),
                _pad: [0; 7],
            },
            // The shell fills it in: a pure controller has no clock.
            timing: Default::default(),
        }
    }

    fn reset_attitude(&mut self, angles: &[f64; 3]) {
        match &mut self.attitude {
            AttitudeLaw::Adrc(axes) => {
                for (axis, angle) in axes.iter_mut().zip(angles) {
                    axis.reset(*angle);
                }
            }
            AttitudeLaw::Pid(axes) => axes.iter_mut().for_each(Pid::reset),
        }
    }

    fn attitude_update(
        &mut self,
        reference: &[f64; 3],
        angles: &[f64; 3],
        rates: &[f64; 3],
        commanded_torque: &[f64; 3],
        observed_torque: &[f64; 3],
    ) -> AttitudeOutput {
        let mut output = AttitudeOutput::default();
        match &mut self.attitude {
            AttitudeLaw::Adrc(axes) => {
                for index in 0..3 {
                    let axis = &mut axes[index];
                    output.torque_body_n_m[index] = axis.update(
                        reference[index],
                        angles[index],
                        observed_torque[index],
                        self.dt_s,
                    );
                    output.z1[index] = axis.eso.z1;
                    output.z2[index] = axis.eso.z2;
                    output.z3[index] = axis.eso.z3;
                }
            }
            AttitudeLaw::Pid(axes) => {
                for index in 0..3 {
                    let shortfall = self.previous_torque_cmd[index] - commanded_torque[index];
                    let pid = &mut axes[index];
                    pid.set_external_saturation(if shortfall.abs() > 1e-9 {
                        shortfall.signum()
                    } else {
                        0.0
                    });
                    // Derivative on measurement: the error rate is −θ̇.
                    output.torque_body_n_m[index] = pid.update(
                        reference[index] - angles[index],
                        -rates[index],
                        0.0,
                        self.dt_s,
                    );
                    output.z1[index] = angles[index];
                    output.z2[index] = rates[index];
                }
            }
        }
        output
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn wrap_angle_range() {
        for angle in [-10.0, -3.2, -1.0, 0.0, 1.0, 3.2, 10.0] {
            let wrapped = wrap_angle(angle);
            assert!((-std::f64::consts::PI..std::f64::consts::PI).contains(&wrapped));
            assert!(((angle - wrapped) / std::f64::consts::TAU).fract().abs() < 1e-12);
        }
    }

    #[test]
    fn euler_rates_level_equal_body_rates() {
        assert_eq!(euler_rates(&[0.0; 3], &[0.1, 0.2, 0.3]), [0.1, 0.2, 0.3]);
    }
}
