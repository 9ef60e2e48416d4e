//! `[controller]` section of a scenario and the vehicle model the controller
//! believes in.
//!
//! Tuning is by bandwidth so that the ADRC and the PID baseline can be
//! compared at the same closed-loop bandwidth ωc (the fair baseline of
//! `docs/physics.md`, section The PID baselines):
//! - ADRC: ESO poles at ωo = `observer_bandwidth_ratio`·ωc, NLSEF equal to
//!   kp = ωc², kd = 2ωc inside its linear zone.
//! - PID ("pid"): closed-loop poles (s + ωc)³ on the rigid-body model:
//!   Kp = 3ωc², Ki = ωc³, Kd = 3ωc (per unit inertia).
//! - PID ("pid_weak"): the same PD with a weak integral, Ki = 0.05·ωc³, the
//!   kind of baseline many ADRC papers compare against.

use rig_msgs::InvalidField;
use rig_msgs::config::{check_positive, check_range};
use serde::{Deserialize, Serialize};

/// The attitude control law.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ControllerKind {
    /// Han's nonlinear ADRC: TD + fal ESO + fal NLSEF (the paper's inner loop).
    Adrc,
    /// Gao's linear ADRC: the same structure with every fal exponent 1.
    Ladrc,
    /// Attitude PID tuned to the same closed-loop bandwidth as the ADRC.
    Pid,
    /// Attitude PD with a weak integral (typical paper baseline).
    PidWeak,
}

impl ControllerKind {
    /// Every attitude law, in the order comparisons run them.
    pub const ALL: [ControllerKind; 4] = [Self::Adrc, Self::Ladrc, Self::Pid, Self::PidWeak];

    /// Name used on the command line and in file names.
    pub fn name(self) -> &'static str {
        match self {
            Self::Adrc => "adrc",
            Self::Ladrc => "ladrc",
            Self::Pid => "pid",
            Self::PidWeak => "pid-weak",
        }
    }

    /// True for the ADRC laws (`adrc`, `ladrc`).
    pub fn is_adrc(self) -> bool {
        matches!(self, Self::Adrc | Self::Ladrc)
    }
}

/// Controller configuration.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ControllerConfig {
    /// Attitude law. Default `adrc`. The CLI's `--controller` overrides it.
    pub kind: ControllerKind,
    /// Closed-loop attitude bandwidth ωc per axis (roll, pitch, yaw), rad/s.
    /// Default (12, 12, 6). Range (0, 100].
    pub attitude_bandwidth_rad_s: [f64; 3],
    /// ADRC options (`[controller.adrc]`).
    pub adrc: AdrcConfig,
    /// Attitude PID options (`[controller.pid]`).
    pub pid: AttitudePidConfig,
    /// Outer position loop (`[controller.position]`).
    pub position: PositionConfig,
    /// Inertia the controller assumes (Ixx, Iyy, Izz), kg·m². Default: the
    /// vehicle's true inertia. Set it to model a mismatch (e.g. the plant at
    /// +50 % inertia while the controller keeps the nominal value).
    pub model_inertia_kg_m2: Option<[f64; 3]>,
    /// Mass the controller assumes, kg. Default: the vehicle's true mass.
    pub model_mass_kg: Option<f64>,
}

impl Default for ControllerConfig {
    fn default() -> Self {
        Self {
            kind: ControllerKind::Adrc,
            attitude_bandwidth_rad_s: [12.0, 12.0, 6.0],
            adrc: AdrcConfig::default(),
            pid: AttitudePidConfig::default(),
            position: PositionConfig::default(),
            model_inertia_kg_m2: None,
            model_mass_kg: None,
        }
    }
}

/// ADRC parameters shared by the three attitude axes.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct AdrcConfig {
    /// ωo/ωc. Default 10. Range [1, 50]. The Euler-discretised ESO needs
    /// ωo·h ≲ 0.4 at 1 kHz (`docs/physics.md`, section ADRC), checked at validation.
    pub observer_bandwidth_ratio: f64,
    /// TD speed factor r per axis (roll, pitch, yaw): the largest reference
    /// acceleration, rad/s². Default (400, 400, 100). Range (0, 1e5].
    pub td_speed_rad_s2: [f64; 3],
    /// TD filter factor h0 in ticks (h0 = n·h). Default 5. Range [1, 100].
    pub td_filter_ticks: f64,
    /// ESO fal exponents (α for the z2 and the z3 correction). Han's values
    /// (0.5, 0.25) by default; range (0, 1.5].
    pub eso_alpha: [f64; 2],
    /// ESO fal linear zone δ, rad. Default 0.01. Range (0, 1].
    pub eso_delta_rad: f64,
    /// NLSEF fal exponents (a3 on the angle error, a4 on the rate error).
    /// Default (0.75, 1.25): high gain for small angle errors, extra damping
    /// for large rate errors. Range (0, 2].
    pub nlsef_alpha: [f64; 2],
    /// NLSEF fal linear zone δ. Default 0.05 (rad and rad/s). Range (0, 1].
    pub nlsef_delta: f64,
    /// b0 = scale / I_model. Default 1. Range [0.1, 10].
    pub b0_scale: f64,
    /// Which torque the ESO's b0·u term uses. Default `esc_feedback`.
    pub observer_input: ObserverInput,
}

/// The control signal fed to the ESO.
///
/// The ESO must see the torque that actually acted, or it reads its own
/// actuator's lag and saturation as disturbance. The motors lag the command
/// by their time constant (20 ms by default, slower than the observer), so
/// the best available signal is the torque computed from the rotor speeds
/// the ESCs report (DroneCAN `esc.Status` rpm, relayed in the plant state);
/// `commanded` uses the mixer's saturated command instead, as controllers
/// without ESC telemetry must.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ObserverInput {
    /// Torque from the ESC-reported rotor speeds of the last step.
    EscFeedback,
    /// Torque the mixer delivered after saturation, before motor lag.
    Commanded,
}

impl Default for AdrcConfig {
    fn default() -> Self {
        Self {
            observer_bandwidth_ratio: 10.0,
            td_speed_rad_s2: [400.0, 400.0, 100.0],
            td_filter_ticks: 5.0,
            eso_alpha: [0.5, 0.25],
            eso_delta_rad: 0.01,
            nlsef_alpha: [0.75, 1.25],
            nlsef_delta: 0.05,
            b0_scale: 1.0,
            observer_input: ObserverInput::EscFeedback,
        }
    }
}

/// Attitude PID options.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct AttitudePidConfig {
    /// Derivative low-pass time constant, s. Default 0.002. Range [0, 0.1].
    pub derivative_filter_s: f64,
    /// Ki multiplier for `pid_weak`. Default 0.05. Range [0, 1].
    pub weak_integral_fraction: f64,
}

impl Default for AttitudePidConfig {
    fn default() -> Self {
        Self {
            derivative_filter_s: 0.002,
            weak_integral_fraction: 0.05,
        }
    }
}

/// Outer position loop (paper eq. 2-5): PID per world axis → desired
/// acceleration → roll/pitch references and collective thrust.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PositionConfig {
    /// Closed-loop bandwidth per world axis (x, y, z), rad/s: poles (s + ω)³,
    /// Kp = 3ω², Ki = ω³, Kd = 3ω. Default (1.5, 1.5, 2.5). Range (0, 20].
    pub bandwidth_rad_s: [f64; 3],
    /// Largest commanded tilt, rad. Default 0.5 (28.6°). Range (0, 1.2].
    pub max_tilt_rad: f64,
    /// Largest commanded acceleration per axis, m/s². Default 6. Range (0, 50].
    pub max_acceleration_m_s2: f64,
    /// Outer loop runs every n ticks (n = 4 → 250 Hz at the 1 kHz tick).
    /// Default 4. Range [1, 100].
    pub divider: u32,
    /// Velocity-error low-pass time constant, s. Default 0.01. Range [0, 1].
    pub derivative_filter_s: f64,
}

impl Default for PositionConfig {
    fn default() -> Self {
        Self {
            bandwidth_rad_s: [1.5, 1.5, 2.5],
            max_tilt_rad: 0.5,
            max_acceleration_m_s2: 6.0,
            divider: 4,
            derivative_filter_s: 0.01,
        }
    }
}

impl ControllerConfig {
    /// Checks every field; paths rooted at `controller`.
    pub fn validate(&self, dt_s: f64) -> Result<(), InvalidField> {
        for (axis, bandwidth) in self.attitude_bandwidth_rad_s.iter().enumerate() {
            check_positive(
                &format!("controller.attitude_bandwidth_rad_s[{axis}]"),
                *bandwidth,
                100.0,
            )?;
        }
        let adrc = &self.adrc;
        check_range(
            "controller.adrc.observer_bandwidth_ratio",
            adrc.observer_bandwidth_ratio,
            1.0,
            50.0,
        )?;
        for (axis, bandwidth) in self.attitude_bandwidth_rad_s.iter().enumerate() {
            let observer_step = bandwidth * adrc.observer_bandwidth_ratio * dt_s;
            if observer_step > 0.4 {
                return Err(InvalidField::new(
                    "controller.adrc.observer_bandwidth_ratio",
                    adrc.observer_bandwidth_ratio,
                    format!(
                        "a ratio with ωo·h ≤ 0.4 (Euler ESO stability at this tick); axis {axis} gives ωo·h = {observer_step:.3}"
                    ),
                ));
            }
        }
        for (axis, speed) in adrc.td_speed_rad_s2.iter().enumerate() {
            check_positive(
                &format!("controller.adrc.td_speed_rad_s2[{axis}]"),
                *speed,
                1.0e5,
            )?;
        }
        check_range(
            "controller.adrc.td_filter_ticks",
            adrc.td_filter_ticks,
            1.0,
            100.0,
        )?;
        for (index, alpha) in adrc.eso_alpha.iter().enumerate() {
            check_positive(&format!("controller.adrc.eso_alpha[{index}]"), *alpha, 1.5)?;
        }
        check_positive("controller.adrc.eso_delta_rad", adrc.eso_delta_rad, 1.0)?;
        for (index, alpha) in adrc.nlsef_alpha.iter().enumerate() {
            check_positive(
                &format!("controller.adrc.nlsef_alpha[{index}]"),
                *alpha,
                2.0,
            )?;
        }
        check_positive("controller.adrc.nlsef_delta", adrc.nlsef_delta, 1.0)?;
        check_range("controller.adrc.b0_scale", adrc.b0_scale, 0.1, 10.0)?;
        check_range(
            "controller.pid.derivative_filter_s",
            self.pid.derivative_filter_s,
            0.0,
            0.1,
        )?;
        check_range(
            "controller.pid.weak_integral_fraction",
            self.pid.weak_integral_fraction,
            0.0,
            1.0,
        )?;
        let position = &self.position;
        for (axis, bandwidth) in position.bandwidth_rad_s.iter().enumerate() {
            check_positive(
                &format!("controller.position.bandwidth_rad_s[{axis}]"),
                *bandwidth,
                20.0,
            )?;
        }
        check_positive(
            "controller.position.max_tilt_rad",
            position.max_tilt_rad,
            1.2,
        )?;
        check_positive(
            "controller.position.max_acceleration_m_s2",
            position.max_acceleration_m_s2,
            50.0,
        )?;
        if !(1..=100).contains(&position.divider) {
            return Err(InvalidField::new(
                "controller.position.divider",
                position.divider,
                "an integer in [1, 100]",
            ));
        }
        check_range(
            "controller.position.derivative_filter_s",
            position.derivative_filter_s,
            0.0,
            1.0,
        )?;
        if let Some(inertia) = self.model_inertia_kg_m2 {
            for (axis, value) in inertia.iter().enumerate() {
                check_positive(
                    &format!("controller.model_inertia_kg_m2[{axis}]"),
                    *value,
                    100.0,
                )?;
            }
        }
        if let Some(mass) = self.model_mass_kg {
            check_positive("controller.model_mass_kg", mass, 100.0)?;
        }
        Ok(())
    }
}

/// What the controller knows about the airframe (its model, which may differ
/// from the simulated plant).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct VehicleModel {
    /// Mass, kg (`controller.model_mass_kg`, else the vehicle's).
    pub mass_kg: f64,
    /// Gravitational acceleration, m/s².
    pub gravity_m_s2: f64,
    /// Principal moments of inertia (Ixx, Iyy, Izz), kg·m²
    /// (`controller.model_inertia_kg_m2`, else the vehicle's).
    pub inertia_kg_m2: [f64; 3],
    /// Rotor offset d along body x and y (X layout), m.
    pub rotor_offset_m: f64,
    /// κ = km/kf, m.
    pub yaw_moment_arm_m: f64,
    /// kf, N/(rad/s)².
    pub thrust_coefficient: f64,
    /// Lowest rotor speed the mixer commands, rad/s.
    pub min_speed_rad_s: f64,
    /// Highest rotor speed the mixer commands, rad/s.
    pub max_speed_rad_s: f64,
}

impl VehicleModel {
    /// The paper's airframe with the default rotor set (test fixture).
    #[cfg(test)]
    pub(crate) fn paper_default() -> Self {
        Self {
            mass_kg: 1.2,
            gravity_m_s2: 9.8,
            inertia_kg_m2: [0.017, 0.017, 0.004],
            rotor_offset_m: 0.159,
            yaw_moment_arm_m: 0.016,
            thrust_coefficient: 5.88e-6,
            min_speed_rad_s: 0.0,
            max_speed_rad_s: 1000.0,
        }
    }
}
