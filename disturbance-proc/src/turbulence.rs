//! Continuous turbulence: hover coloured noise (CETI-like) and MIL-F-8785C
//! low-altitude Dryden in the Simulink discrete form.
//!
//! **Hover.** Dryden and von Kármán describe a vehicle flying through a
//! frozen turbulence field (Taylor's hypothesis): the spatial spectrum is
//! turned into a temporal one by the airspeed V, and as V → 0 the spectra
//! and the discrete recursion degenerate (the pole 1 − V·T/L goes to 1 and
//! the input gain to 0). MathWorks' CETI hover example therefore drives the
//! vehicle with first-order coloured noise instead. Here each world axis
//! gets an independent first-order Gauss–Markov process with
//! a = exp(−dt/τ), stationary standard deviation σ exactly, started in its
//! stationary distribution.
//!
//! **Dryden.** Low altitude (h < 1000 ft), h in feet inside the formulas:
//! `L_w = h`, `L_u = L_v = h/(0.177 + 0.000823·h)^1.2`, `σ_w = 0.1·W20`,
//! `σ_u = σ_v = σ_w/(0.177 + 0.000823·h)^0.4`. Each of u, v, w follows the
//! first-order recursion of the "Dryden Wind Turbulence Model (Discrete)"
//! block, `x(k+1) = (1 − V·T/L)·x(k) + sqrt(2·V·T/L)·σ·η`, with T the tick
//! period. That recursion's stationary variance is σ²/(1 − V·T/(2L)),
//! slightly above σ² (0.0075 % at V = 10 m/s, T = 1 ms, L = 67 m); we keep
//! the block's recursion unchanged and start it in *that* stationary
//! distribution. The rotational p/q/r terms are not modelled. u points along
//! `heading_rad` (world yaw), v 90° to its left, w up; the result is rotated
//! into the world frame. (MIL-F-8785C's v is to the right in aircraft axes;
//! for zero-mean symmetric noise the sign convention is immaterial.)

use nalgebra::Vector3;

use crate::config::{
    DrydenIntensity, DrydenTurbulenceConfig, HoverTurbulenceConfig, TurbulenceConfig,
};
use crate::noise::{GaussMarkov, GaussianSource, SourceKind, stream_rng};

/// Metres per international foot, exactly.
const METRES_PER_FOOT: f64 = 0.3048;

/// Dryden scale lengths and intensities at one altitude.
#[derive(Clone, Copy, Debug, PartialEq)]
pub(crate) struct DrydenScales {
    pub(crate) length_u_m: f64,
    pub(crate) length_v_m: f64,
    pub(crate) length_w_m: f64,
    pub(crate) sigma_u_m_s: f64,
    pub(crate) sigma_v_m_s: f64,
    pub(crate) sigma_w_m_s: f64,
}

impl DrydenScales {
    /// MIL-F-8785C low-altitude scales at `altitude_m`.
    pub(crate) fn low_altitude(intensity: DrydenIntensity, altitude_m: f64) -> Self {
        // The formulas are fitted in feet; the intensities scale linearly with
        // W20 and so can stay in m/s.
        let altitude_ft = altitude_m / METRES_PER_FOOT;
        let denominator = 0.177 + 0.000823 * altitude_ft;
        let length_horizontal_m = altitude_ft / denominator.powf(1.2) * METRES_PER_FOOT;
        let sigma_w_m_s = 0.1 * intensity.wind_at_20_ft_m_s();
        let sigma_horizontal_m_s = sigma_w_m_s / denominator.powf(0.4);
        Self {
            length_u_m: length_horizontal_m,
            length_v_m: length_horizontal_m,
            length_w_m: altitude_m,
            sigma_u_m_s: sigma_horizontal_m_s,
            sigma_v_m_s: sigma_horizontal_m_s,
            sigma_w_m_s,
        }
    }

    /// The shortest of the three scale lengths, m, which bounds V·T.
    pub(crate) fn shortest_length_m(&self) -> f64 {
        self.length_u_m.min(self.length_v_m).min(self.length_w_m)
    }
}

/// A running turbulence generator.
#[derive(Clone, Debug)]
pub(crate) enum Turbulence {
    /// Independent processes along world X, Y, Z.
    Hover { axes: [GaussMarkov; 3] },
    /// Processes along u (heading), v (left of heading), w (up).
    Dryden {
        u: GaussMarkov,
        v: GaussMarkov,
        w: GaussMarkov,
        heading_cos: f64,
        heading_sin: f64,
    },
}

impl Turbulence {
    /// Builds the generator; axis i draws from the stream of
    /// (`scenario_seed`, turbulence, i), i = 0, 1, 2 for X/Y/Z or u/v/w.
    pub(crate) fn new(config: &TurbulenceConfig, scenario_seed: u64, dt_s: f64) -> Self {
        let gaussian = |axis: u64| {
            GaussianSource::new(stream_rng(scenario_seed, SourceKind::Turbulence, axis))
        };
        match config {
            TurbulenceConfig::Hover(HoverTurbulenceConfig {
                sigma_m_s,
                time_constant_s,
            }) => {
                let correlation_per_tick = (-dt_s / time_constant_s).exp();
                Turbulence::Hover {
                    axes: [0, 1, 2].map(|axis| {
                        GaussMarkov::new(
                            sigma_m_s[axis],
                            correlation_per_tick,
                            gaussian(axis as u64),
                        )
                    }),
                }
            }
            TurbulenceConfig::Dryden(DrydenTurbulenceConfig {
                intensity,
                airspeed_m_s,
                altitude_m,
                heading_rad,
            }) => {
                let scales = DrydenScales::low_altitude(*intensity, *altitude_m);
                let advance_per_tick_m = airspeed_m_s * dt_s;
                let dryden_axis = |sigma_m_s: f64, length_m: f64, axis: u64| {
                    // x(k+1) = (1 − ε)·x(k) + sqrt(2ε)·σ·η with ε = V·T/L is the
                    // Gauss–Markov form with a = 1 − ε and stationary standard
                    // deviation σ/sqrt(1 − ε/2).
                    let fraction_of_scale = advance_per_tick_m / length_m;
                    let stationary_std = sigma_m_s / (1.0 - 0.5 * fraction_of_scale).sqrt();
                    GaussMarkov::new(stationary_std, 1.0 - fraction_of_scale, gaussian(axis))
                };
                Turbulence::Dryden {
                    u: dryden_axis(scales.sigma_u_m_s, scales.length_u_m, 0),
                    v: dryden_axis(scales.sigma_v_m_s, scales.length_v_m, 1),
                    w: dryden_axis(scales.sigma_w_m_s, scales.length_w_m, 2),
                    heading_cos: heading_rad.cos(),
                    heading_sin: heading_rad.sin(),
                }
            }
        }
    }

    /// Turbulent wind velocity in the world frame at `tick`.
    pub(crate) fn sample_world_m_s(&mut self, tick: u64) -> Vector3<f64> {
        match self {
            Turbulence::Hover { axes: [x, y, z] } => {
                Vector3::new(x.advance_to(tick), y.advance_to(tick), z.advance_to(tick))
            }
            Turbulence::Dryden {
                u,
                v,
                w,
                heading_cos,
                heading_sin,
            } => {
                let along_m_s = u.advance_to(tick);
                let left_m_s = v.advance_to(tick);
                let up_m_s = w.advance_to(tick);
                // Rotation about world Z by the heading: (u, v) → (x, y).
                Vector3::new(
                    *heading_cos * along_m_s - *heading_sin * left_m_s,
                    *heading_sin * along_m_s + *heading_cos * left_m_s,
                    up_m_s,
                )
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::noise::tests::mean_variance_lag1;

    fn assert_close(actual: f64, expected: f64, tolerance: f64, what: &str) {
        assert!(
            (actual - expected).abs() <= tolerance,
            "{what}: got {actual}, expected {expected}"
        );
    }

    #[test]
    fn dryden_scales_match_the_reference_table_at_10_m() {
        // `docs/physics.md` Dryden table, 10 m: L_w 10 m, L_u = L_v 67.4 m, σ_w 0.77 /
        // 1.54 / 2.32 m/s, σ_u = σ_v 1.46 / 2.92 / 4.37 m/s, rounded to the
        // table's last digit. The exact values are 1.457 / 2.915 / 4.372 (W20
        // from 15 / 30 / 45 kt exactly; with the rounded 23.2 m/s severe would
        // be 4.381, off the table): the table's 2.92 is twice the rounded
        // light value, so σ is checked to 0.006 rather than half a digit.
        let expected = [
            (DrydenIntensity::Light, 0.77, 1.46),
            (DrydenIntensity::Moderate, 1.54, 2.92),
            (DrydenIntensity::Severe, 2.32, 4.37),
        ];
        for (intensity, sigma_w_m_s, sigma_u_m_s) in expected {
            let scales = DrydenScales::low_altitude(intensity, 10.0);
            assert_close(scales.length_w_m, 10.0, 1e-12, "L_w");
            assert_close(scales.length_u_m, 67.4, 0.05, "L_u");
            assert_eq!(scales.length_u_m, scales.length_v_m);
            assert_close(scales.sigma_w_m_s, sigma_w_m_s, 0.006, "σ_w");
            assert_close(scales.sigma_u_m_s, sigma_u_m_s, 0.006, "σ_u");
            assert_eq!(scales.sigma_u_m_s, scales.sigma_v_m_s);
            assert_eq!(scales.shortest_length_m(), scales.length_w_m);
        }
        // 5 m and 20 m rows too: L_u 36.6 m and 116 m, σ_u light 1.50 and 1.39.
        let low = DrydenScales::low_altitude(DrydenIntensity::Light, 5.0);
        assert_close(low.length_u_m, 36.6, 0.05, "L_u at 5 m");
        assert_close(low.sigma_u_m_s, 1.50, 0.005, "σ_u at 5 m");
        let high = DrydenScales::low_altitude(DrydenIntensity::Light, 20.0);
        assert_close(high.length_u_m, 116.0, 0.5, "L_u at 20 m");
        assert_close(high.sigma_u_m_s, 1.39, 0.005, "σ_u at 20 m");
    }

    #[test]
    fn hover_turbulence_has_configured_sigma_and_correlation() {
        // dt = 1 ms, τ = 0.01 s: a = exp(−0.1) = 0.905. N = 200 000 gives
        // N_eff = N·(1 − a²)/(1 + a²) ≈ 19 900 and a relative standard error
        // of the variance of sqrt(2/N_eff) ≈ 1.0 %; 5 % is 5 of them. The
        // lag-1 estimate's standard error is about sqrt((1 − a²)/N) ≈ 0.001.
        let dt_s = 0.001;
        let sigma_m_s = [1.0, 0.5, 2.0];
        let config = TurbulenceConfig::Hover(HoverTurbulenceConfig {
            sigma_m_s,
            time_constant_s: 0.01,
        });
        let mut turbulence = Turbulence::new(&config, 99, dt_s);
        let samples: Vec<Vector3<f64>> = (0..200_000)
            .map(|tick| turbulence.sample_world_m_s(tick))
            .collect();
        let expected_lag1 = (-dt_s / 0.01_f64).exp();
        for axis in 0..3 {
            let series: Vec<f64> = samples.iter().map(|sample| sample[axis]).collect();
            let (_, variance, lag1) = mean_variance_lag1(&series);
            let relative_error = variance / sigma_m_s[axis].powi(2) - 1.0;
            assert!(
                relative_error.abs() < 0.05,
                "axis {axis} variance {variance}"
            );
            assert_close(lag1, expected_lag1, 0.005, "lag-1");
        }
        // The axes are independent streams: their correlation is ≈ 0 (standard
        // error ≈ 1/sqrt(N_eff) ≈ 0.007).
        let (x, y): (Vec<f64>, Vec<f64>) =
            samples.iter().map(|sample| (sample.x, sample.y)).unzip();
        let cross =
            x.iter().zip(&y).map(|(a, b)| a * b).sum::<f64>() / x.len() as f64 / (1.0 * 0.5);
        assert!(cross.abs() < 0.04, "cross-correlation {cross}");
    }

    #[test]
    fn dryden_recursion_reaches_its_sigmas_with_the_block_sample_time() {
        // At the block's default T = 0.1 s, V = 10 m/s, h = 10 m: ε_u = 1/67.4,
        // ε_w = 0.1, so u decorrelates in ≈ 67 samples. N = 400 000 gives
        // N_eff ≈ N·ε/(1 − ε) ≈ 6 000 for u and a relative standard error of
        // the variance of ≈ 1.8 %; 10 % is over 5 of them.
        let config = TurbulenceConfig::Dryden(DrydenTurbulenceConfig {
            intensity: DrydenIntensity::Moderate,
            airspeed_m_s: 10.0,
            altitude_m: 10.0,
            heading_rad: 0.0,
        });
        let dt_s = 0.1;
        let scales = DrydenScales::low_altitude(DrydenIntensity::Moderate, 10.0);
        let mut turbulence = Turbulence::new(&config, 3, dt_s);
        let samples: Vec<Vector3<f64>> = (0..400_000)
            .map(|tick| turbulence.sample_world_m_s(tick))
            .collect();
        for (axis, sigma_m_s, length_m) in [
            (0, scales.sigma_u_m_s, scales.length_u_m),
            (1, scales.sigma_v_m_s, scales.length_v_m),
            (2, scales.sigma_w_m_s, scales.length_w_m),
        ] {
            let series: Vec<f64> = samples.iter().map(|sample| sample[axis]).collect();
            let (_, variance, lag1) = mean_variance_lag1(&series);
            let fraction_of_scale = 10.0 * dt_s / length_m;
            let expected_variance = sigma_m_s.powi(2) / (1.0 - 0.5 * fraction_of_scale);
            assert!(
                (variance / expected_variance - 1.0).abs() < 0.10,
                "axis {axis}: variance {variance}, expected {expected_variance}"
            );
            assert_close(lag1, 1.0 - fraction_of_scale, 0.01, "lag-1");
        }
    }

    #[test]
    fn dryden_heading_rotates_u_v_into_world() {
        let dryden = |heading_rad| {
            TurbulenceConfig::Dryden(DrydenTurbulenceConfig {
                intensity: DrydenIntensity::Light,
                airspeed_m_s: 10.0,
                altitude_m: 10.0,
                heading_rad,
            })
        };
        let mut along_x = Turbulence::new(&dryden(0.0), 8, 0.001);
        let mut along_y = Turbulence::new(&dryden(std::f64::consts::FRAC_PI_2), 8, 0.001);
        for tick in [0, 1, 500, 5000] {
            let reference = along_x.sample_world_m_s(tick);
            let rotated = along_y.sample_world_m_s(tick);
            // Heading +90°: u along world +Y, v (its left) along world −X.
            assert_close(rotated.x, -reference.y, 1e-12, "x");
            assert_close(rotated.y, reference.x, 1e-12, "y");
            assert_eq!(rotated.z, reference.z);
        }
    }
}
