//! Vehicle parameters: the `[vehicle]` section of a scenario.
//!
//! Defaults are the paper's Table 1 (m = 1.2 kg, 0.45 m diagonal, g = 9.8,
//! K1..3 = 0.02, K4..6 = 0.01, I = diag(0.017, 0.017, 0.004)). The paper does
//! not give rotor constants; the defaults are the consistent set for a
//! 1.2 kg / 450 mm quad derived in `docs/physics.md`, section Rotor constants:
//! kf = 5.88e-6 N/(rad/s)², km = 9.4e-8 N·m/(rad/s)² (κ = 0.016 m),
//! ω_max = 1000 rad/s (thrust-to-weight 2, hover at ≈ 707 rad/s), motor time
//! constant 20 ms, rotor inertia 3e-5 kg·m² (motor bell plus a 10" prop).

use rig_msgs::InvalidField;
use rig_msgs::config::{check_positive, check_range, check_range_each};
use serde::{Deserialize, Serialize};

/// Rigid body, aerodynamics and rotors of the quadrotor.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct VehicleParams {
    /// Total mass, kg. Default 1.2. Range (0, 100].
    pub mass_kg: f64,
    /// Motor-to-motor diagonal, m (arm length = diagonal / 2). Default 0.45. Range (0, 5].
    pub diagonal_m: f64,
    /// Gravitational acceleration, m/s². Default 9.8. Range [0, 20].
    pub gravity_m_s2: f64,
    /// Principal moments of inertia (Ixx, Iyy, Izz) in the body frame, kg·m².
    /// Default (0.017, 0.017, 0.004) as the paper; note Izz < Ixx is unusual
    /// for a flat frame (perpendicular-axis theorem gives Izz ≈ Ixx + Iyy).
    pub inertia_kg_m2: [f64; 3],
    /// Paper's translational drag K1..3, world frame, applied to the
    /// air-relative velocity, N/(m/s). Default 0.02 each. Range [0, 100].
    pub linear_drag_n_per_m_s: [f64; 3],
    /// Optional quadratic body drag: Cd·A per body axis, m². The force is
    /// −½·ρ·CdA·|v_air,i|·v_air,i per body axis. Default 0 (off, the paper's
    /// model). 0.05–0.1 m² is realistic for a 450 mm quad: with it a 3.5 m/s
    /// gust pushes with 0.4–0.75 N instead of the linear model's 0.07 N.
    pub quadratic_drag_area_m2: [f64; 3],
    /// Air density for the quadratic drag, kg/m³. Default 1.225.
    pub air_density_kg_m3: f64,
    /// Paper's rotational drag K4..6 on the body rates, N·m/(rad/s). Default 0.01 each.
    pub rotational_drag_n_m_per_rad_s: [f64; 3],
    /// Height of the CG above the landing gear's contact points, m. Default 0.1.
    pub landing_gear_height_m: f64,
    /// Rotor and motor constants (`[vehicle.rotor]`).
    pub rotor: RotorParams,
}

/// Rotor and motor constants (identical for all four rotors).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RotorParams {
    /// Thrust per rotor = kf·ω², N/(rad/s)². Default 5.88e-6.
    pub thrust_coefficient_n_per_rad_s_sq: f64,
    /// Reaction torque per rotor = km·ω², N·m/(rad/s)². Default 9.4e-8.
    pub torque_coefficient_n_m_per_rad_s_sq: f64,
    /// Rotor (motor bell + propeller) inertia about its spin axis, kg·m².
    /// Drives the gyroscopic term of paper eq. 1-10. Default 3e-5.
    pub inertia_kg_m2: f64,
    /// Lowest speed the ESC holds while armed, rad/s. Default 0.
    pub min_speed_rad_s: f64,
    /// Highest speed, rad/s (100 % ESC command). Default 1000.
    pub max_speed_rad_s: f64,
    /// First-order motor time constant, s. Default 0.02. Range [0, 1].
    pub time_constant_s: f64,
}

impl Default for RotorParams {
    fn default() -> Self {
        Self {
            thrust_coefficient_n_per_rad_s_sq: 5.88e-6,
            torque_coefficient_n_m_per_rad_s_sq: 9.4e-8,
            inertia_kg_m2: 3.0e-5,
            min_speed_rad_s: 0.0,
            max_speed_rad_s: 1000.0,
            time_constant_s: 0.02,
        }
    }
}

impl Default for VehicleParams {
    fn default() -> Self {
        Self {
            mass_kg: 1.2,
            diagonal_m: 0.45,
            gravity_m_s2: 9.8,
            inertia_kg_m2: [0.017, 0.017, 0.004],
            linear_drag_n_per_m_s: [0.02, 0.02, 0.02],
            quadratic_drag_area_m2: [0.0, 0.0, 0.0],
            air_density_kg_m3: 1.225,
            rotational_drag_n_m_per_rad_s: [0.01, 0.01, 0.01],
            landing_gear_height_m: 0.1,
            rotor: RotorParams::default(),
        }
    }
}

impl VehicleParams {
    /// Distance from the CG to each rotor along the body x and y axes, m.
    /// For the X layout each rotor sits at (±d, ±d) with d = arm/√2.
    pub fn rotor_offset_m(&self) -> f64 {
        0.5 * self.diagonal_m * std::f64::consts::FRAC_1_SQRT_2
    }

    /// Yaw torque per newton of thrust, κ = km/kf, m.
    pub fn yaw_moment_arm_m(&self) -> f64 {
        self.rotor.torque_coefficient_n_m_per_rad_s_sq
            / self.rotor.thrust_coefficient_n_per_rad_s_sq
    }

    /// Rotor speed at which the four rotors carry the weight, rad/s.
    pub fn hover_speed_rad_s(&self) -> f64 {
        (self.mass_kg * self.gravity_m_s2 / (4.0 * self.rotor.thrust_coefficient_n_per_rad_s_sq))
            .sqrt()
    }

    /// Checks every field; paths are rooted at `vehicle`.
    pub fn validate(&self) -> Result<(), InvalidField> {
        check_positive("vehicle.mass_kg", self.mass_kg, 100.0)?;
        check_positive("vehicle.diagonal_m", self.diagonal_m, 5.0)?;
        check_range("vehicle.gravity_m_s2", self.gravity_m_s2, 0.0, 20.0)?;
        for (index, inertia) in self.inertia_kg_m2.iter().enumerate() {
            check_positive(&format!("vehicle.inertia_kg_m2[{index}]"), *inertia, 100.0)?;
        }
        check_range_each(
            "vehicle.linear_drag_n_per_m_s",
            &self.linear_drag_n_per_m_s,
            0.0,
            100.0,
        )?;
        check_range_each(
            "vehicle.quadratic_drag_area_m2",
            &self.quadratic_drag_area_m2,
            0.0,
            10.0,
        )?;
        check_range(
            "vehicle.air_density_kg_m3",
            self.air_density_kg_m3,
            0.0,
            5.0,
        )?;
        check_range_each(
            "vehicle.rotational_drag_n_m_per_rad_s",
            &self.rotational_drag_n_m_per_rad_s,
            0.0,
            100.0,
        )?;
        check_range(
            "vehicle.landing_gear_height_m",
            self.landing_gear_height_m,
            0.0,
            2.0,
        )?;
        let rotor = &self.rotor;
        check_positive(
            "vehicle.rotor.thrust_coefficient_n_per_rad_s_sq",
            rotor.thrust_coefficient_n_per_rad_s_sq,
            1.0,
        )?;
        check_positive(
            "vehicle.rotor.torque_coefficient_n_m_per_rad_s_sq",
            rotor.torque_coefficient_n_m_per_rad_s_sq,
            1.0,
        )?;
        check_range("vehicle.rotor.inertia_kg_m2", rotor.inertia_kg_m2, 0.0, 1.0)?;
        check_positive(
            "vehicle.rotor.max_speed_rad_s",
            rotor.max_speed_rad_s,
            1.0e5,
        )?;
        check_range(
            "vehicle.rotor.min_speed_rad_s",
            rotor.min_speed_rad_s,
            0.0,
            rotor.max_speed_rad_s,
        )?;
        check_range(
            "vehicle.rotor.time_constant_s",
            rotor.time_constant_s,
            0.0,
            1.0,
        )?;
        let max_thrust_n =
            4.0 * rotor.thrust_coefficient_n_per_rad_s_sq * rotor.max_speed_rad_s.powi(2);
        let weight_n = self.mass_kg * self.gravity_m_s2;
        if max_thrust_n <= weight_n {
            return Err(InvalidField::new(
                "vehicle.rotor.max_speed_rad_s",
                rotor.max_speed_rad_s,
                format!(
                    "a speed whose total thrust 4·kf·ω² exceeds the weight {weight_n:.3} N (now {max_thrust_n:.3} N)"
                ),
            ));
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn defaults_are_the_paper_table_and_valid() {
        let params = VehicleParams::default();
        params.validate().expect("defaults valid");
        assert_eq!(params.mass_kg, 1.2);
        assert_eq!(params.inertia_kg_m2, [0.017, 0.017, 0.004]);
        // Hover near 707 rad/s with the derived rotor set.
        assert!((params.hover_speed_rad_s() - 707.1).abs() < 0.5);
    }

    #[test]
    fn unknown_field_is_rejected() {
        let error = toml::from_str::<VehicleParams>("mass_kg = 1.0\nmas_kg = 2.0\n").unwrap_err();
        assert!(error.to_string().contains("mas_kg"), "{error}");
    }

    #[test]
    fn invalid_values_name_the_field() {
        let mut params = VehicleParams {
            mass_kg: -1.0,
            ..Default::default()
        };
        assert_eq!(params.validate().unwrap_err().field, "vehicle.mass_kg");
        params.mass_kg = 1.2;
        params.inertia_kg_m2[2] = 0.0;
        assert_eq!(
            params.validate().unwrap_err().field,
            "vehicle.inertia_kg_m2[2]"
        );
        params.inertia_kg_m2[2] = 0.004;
        params.rotor.max_speed_rad_s = 100.0;
        assert_eq!(
            params.validate().unwrap_err().field,
            "vehicle.rotor.max_speed_rad_s"
        );
    }
}
