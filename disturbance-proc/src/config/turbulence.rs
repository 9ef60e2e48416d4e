//! `[disturbance.turbulence]`: continuous turbulence, coloured noise in
//! hover or MIL-F-8785C Dryden in forward flight, and its validation.

use std::f64::consts::TAU;

use rig_msgs::InvalidField;
use rig_msgs::config::{check_positive, check_range, check_range_each};
use serde::{Deserialize, Serialize};

use super::{
    DRYDEN_ALTITUDE_RANGE_M, MAX_DRYDEN_AIRSPEED_M_S, MAX_TIME_CONSTANT_S,
    MAX_TURBULENCE_SIGMA_M_S, MIN_DRYDEN_AIRSPEED_M_S,
};

/// `[disturbance.turbulence]`, chosen by `kind`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum TurbulenceConfig {
    /// Coloured noise valid in hover (CETI-like).
    Hover(HoverTurbulenceConfig),
    /// MIL-F-8785C low-altitude Dryden, forward flight only.
    Dryden(DrydenTurbulenceConfig),
}

/// `kind = "hover"`: an independent first-order Gauss–Markov process per
/// world axis, a = exp(−dt/τ), started in its stationary distribution.
///
/// Dryden and von Kármán assume a frozen turbulence field swept past a
/// vehicle in forward flight (Taylor's hypothesis) and degenerate as the
/// airspeed goes to zero; MathWorks' CETI hover example uses first-order
/// coloured noise instead, which is what this is.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct HoverTurbulenceConfig {
    /// Stationary standard deviation per world axis (X, Y, Z), m/s, each in [0, 20].
    pub sigma_m_s: [f64; 3],
    /// Correlation time τ, s, in (0, 1e4].
    pub time_constant_s: f64,
}

/// MIL-F-8785C turbulence intensity; selects the wind speed at 20 ft, W20.
///
/// The standard defines W20 in knots (15 / 30 / 45 kt); the exact
/// conversion is used, 7.717 / 15.433 / 23.150 m/s, which the usual
/// "7.72 / 15.4 / 23.2 m/s" round. The σ table of `docs/physics.md` (e.g. σ_u
/// moderate 2.92 m/s at 10 m) is reproduced only with the exact values.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum DrydenIntensity {
    /// W20 = 15 kt ≈ 7.72 m/s.
    Light,
    /// W20 = 30 kt ≈ 15.4 m/s.
    Moderate,
    /// W20 = 45 kt ≈ 23.2 m/s.
    Severe,
}

/// Metres per second in one knot (1852 m per hour), exactly.
const METRES_PER_SECOND_PER_KNOT: f64 = 1852.0 / 3600.0;

impl DrydenIntensity {
    /// Wind speed at 20 ft (6 m), W20, m/s: 15, 30 or 45 kt (MIL-F-8785C).
    pub fn wind_at_20_ft_m_s(self) -> f64 {
        let knots = match self {
            DrydenIntensity::Light => 15.0,
            DrydenIntensity::Moderate => 30.0,
            DrydenIntensity::Severe => 45.0,
        };
        knots * METRES_PER_SECOND_PER_KNOT
    }
}

/// `kind = "dryden"`: MIL-F-8785C low-altitude Dryden turbulence, in the
/// first-order discrete form of the Simulink "Dryden Wind Turbulence Model
/// (Discrete)" block, translational u/v/w only.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DrydenTurbulenceConfig {
    /// Light, moderate or severe.
    pub intensity: DrydenIntensity,
    /// Mean relative airspeed V used in the frozen-field recursion, m/s, in
    /// [1, 100], and V·dt must stay below every scale length. Dryden is
    /// invalid in hover: for hover use `kind = "hover"`.
    pub airspeed_m_s: f64,
    /// Altitude used for the scale lengths and intensities, m, in [1, 300]
    /// (a fixed parameter, not the vehicle's altitude).
    pub altitude_m: f64,
    /// World yaw of the mean flow the u axis points along, rad, in [-2π, 2π].
    /// v points 90° to the left of u, w up. Default 0 (u along world X).
    #[serde(default)]
    pub heading_rad: f64,
}

impl TurbulenceConfig {
    pub(super) fn validate(&self, path: &str, dt_s: f64) -> Result<(), InvalidField> {
        match self {
            TurbulenceConfig::Hover(hover) => {
                check_range_each(
                    &format!("{path}.sigma_m_s"),
                    &hover.sigma_m_s,
                    0.0,
                    MAX_TURBULENCE_SIGMA_M_S,
                )?;
                check_positive(
                    &format!("{path}.time_constant_s"),
                    hover.time_constant_s,
                    MAX_TIME_CONSTANT_S,
                )
            }
            TurbulenceConfig::Dryden(dryden) => {
                let airspeed_path = format!("{path}.airspeed_m_s");
                let airspeed_ok = dryden.airspeed_m_s.is_finite()
                    && dryden.airspeed_m_s >= MIN_DRYDEN_AIRSPEED_M_S
                    && dryden.airspeed_m_s <= MAX_DRYDEN_AIRSPEED_M_S;
                if !airspeed_ok {
                    return Err(InvalidField::new(
                        airspeed_path,
                        dryden.airspeed_m_s,
                        format!(
                            "a finite number in [{MIN_DRYDEN_AIRSPEED_M_S}, {MAX_DRYDEN_AIRSPEED_M_S}]; \
                             Dryden models forward flight through frozen turbulence and is invalid \
                             in hover: for hover use kind = \"hover\""
                        ),
                    ));
                }
                let (min_altitude_m, max_altitude_m) = DRYDEN_ALTITUDE_RANGE_M;
                check_range(
                    &format!("{path}.altitude_m"),
                    dryden.altitude_m,
                    min_altitude_m,
                    max_altitude_m,
                )?;
                check_range(
                    &format!("{path}.heading_rad"),
                    dryden.heading_rad,
                    -TAU,
                    TAU,
                )?;
                // The recursion's pole 1 − V·T/L must stay inside the unit circle
                // and positive; L_w = h is the shortest scale length at low altitude.
                let shortest_scale_length_m = crate::turbulence::DrydenScales::low_altitude(
                    dryden.intensity,
                    dryden.altitude_m,
                )
                .shortest_length_m();
                let advance_per_tick_m = dryden.airspeed_m_s * dt_s;
                if advance_per_tick_m >= shortest_scale_length_m {
                    return Err(InvalidField::new(
                        airspeed_path,
                        dryden.airspeed_m_s,
                        format!(
                            "airspeed_m_s·dt_s < the shortest scale length {shortest_scale_length_m} m \
                             (airspeed below {} m/s at dt_s = {dt_s})",
                            shortest_scale_length_m / dt_s
                        ),
                    ));
                }
                Ok(())
            }
        }
    }
}
