//! MIL-F-8785C discrete 1-cosine gust (the Aerospace Blockset "Discrete
//! Wind Gust Model"), with a choice of how the penetration distance grows.
//!
//! The shape is a function of the distance x the vehicle has penetrated into
//! the gust, not of time:
//!
//! ```text
//! V(x) = 0                           x < 0
//!      = (Vm/2)·(1 − cos(π·x/dm))    0 ≤ x ≤ dm
//!      = Vm                          x > dm        (step shape)
//! ```
//!
//! The Simulink block advances x by the distance flown, x = ∫ V_airspeed dt,
//! so a hovering vehicle with V = 0 never enters the gust at all. That is
//! faithful for fixed-wing aircraft and useless for a hovering quadrotor,
//! which is why the convection mode exists: x = speed·(t − start), a frozen
//! gust front blown past the vehicle (typically at the mean wind speed).
//! The bump shape, up and back down over 2·dm, is the "gust pulse" that
//! papers usually mean; the block itself only produces the smooth step.

use nalgebra::Vector3;

use crate::config::{GustAdvance, GustConfig, GustShape};

/// Gust velocity at penetration distance `distance_m` for the given shape.
pub(crate) fn one_minus_cosine_m_s(
    shape: GustShape,
    amplitude_m_s: f64,
    length_m: f64,
    distance_m: f64,
) -> f64 {
    let rising =
        |x_m: f64| 0.5 * amplitude_m_s * (1.0 - (std::f64::consts::PI * x_m / length_m).cos());
    match shape {
        GustShape::Step => {
            if distance_m < 0.0 {
                0.0
            } else if distance_m <= length_m {
                rising(distance_m)
            } else {
                amplitude_m_s
            }
        }
        GustShape::Bump => {
            if (0.0..=2.0 * length_m).contains(&distance_m) {
                rising(distance_m)
            } else {
                0.0
            }
        }
    }
}

/// How a running gust advances its penetration distance.
#[derive(Clone, Copy, Debug)]
enum Advance {
    /// Integrate |v_air| over time, v_air = vehicle velocity − (mean wind +
    /// turbulence). Keeps the distance flown so far and the time it was
    /// last advanced to.
    Airspeed {
        distance_m: f64,
        advanced_to_s: Option<f64>,
    },
    /// Distance = speed·(t − start).
    Convection { speed_m_s: f64 },
}

/// One configured gust, with its running state.
#[derive(Clone, Debug)]
pub(crate) struct Gust {
    axis_index: usize,
    amplitude_m_s: f64,
    length_m: f64,
    start_s: f64,
    shape: GustShape,
    advance: Advance,
}

impl Gust {
    pub(crate) fn new(config: &GustConfig) -> Self {
        let advance = match &config.advance {
            GustAdvance::Airspeed {} => Advance::Airspeed {
                distance_m: 0.0,
                advanced_to_s: None,
            },
            GustAdvance::Convection(convection) => Advance::Convection {
                speed_m_s: convection.speed_m_s,
            },
        };
        Self {
            axis_index: config.axis.index(),
            amplitude_m_s: config.amplitude_m_s,
            length_m: config.length_m,
            start_s: config.start_s,
            shape: config.shape,
            advance,
        }
    }

    pub(crate) fn start_s(&self) -> f64 {
        self.start_s
    }

    /// The gust's wind velocity in the world frame at time `t_s`.
    ///
    /// `air_relative_velocity_world_m_s` is the vehicle velocity minus the
    /// wind *without any gust or wind event* (mean + turbulence); only the
    /// airspeed mode uses it. The airspeed mode integrates with the
    /// right-endpoint rule over the time between calls, starting exactly at
    /// `start_s`: with a constant airspeed V the distance is V·(t − start_s)
    /// up to rounding, even when `start_s` falls between ticks. Time going
    /// backwards adds no distance.
    pub(crate) fn sample_world_m_s(
        &mut self,
        t_s: f64,
        air_relative_velocity_world_m_s: &Vector3<f64>,
    ) -> Vector3<f64> {
        let mut wind_world_m_s = Vector3::zeros();
        // Before the start the vehicle has not reached the gust front (x < 0).
        if t_s < self.start_s {
            return wind_world_m_s;
        }
        let distance_m = match &mut self.advance {
            Advance::Convection { speed_m_s } => *speed_m_s * (t_s - self.start_s),
            Advance::Airspeed {
                distance_m,
                advanced_to_s,
            } => {
                // Only ever set at or after the start, so the first interval
                // begins exactly at the gust front.
                let from_s = advanced_to_s.unwrap_or(self.start_s);
                let elapsed_s = (t_s - from_s).max(0.0);
                *distance_m += air_relative_velocity_world_m_s.norm() * elapsed_s;
                *advanced_to_s = Some(from_s.max(t_s));
                *distance_m
            }
        };
        wind_world_m_s[self.axis_index] =
            one_minus_cosine_m_s(self.shape, self.amplitude_m_s, self.length_m, distance_m);
        wind_world_m_s
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::{Axis, ConvectionAdvance};

    const AMPLITUDE_M_S: f64 = 3.5;
    const LENGTH_M: f64 = 12.0;

    fn assert_close(actual: f64, expected: f64, tolerance: f64, what: &str) {
        assert!(
            (actual - expected).abs() <= tolerance,
            "{what}: got {actual}, expected {expected}"
        );
    }

    #[test]
    fn shape_closed_form_values() {
        let value = |shape, x| one_minus_cosine_m_s(shape, AMPLITUDE_M_S, LENGTH_M, x);
        for shape in [GustShape::Step, GustShape::Bump] {
            assert_eq!(value(shape, -1e-9), 0.0);
            assert_close(value(shape, 0.0), 0.0, 1e-15, "x = 0");
            assert_close(
                value(shape, LENGTH_M / 2.0),
                AMPLITUDE_M_S / 2.0,
                1e-12,
                "x = dm/2",
            );
            assert_close(value(shape, LENGTH_M), AMPLITUDE_M_S, 1e-12, "x = dm");
        }
        assert_close(
            value(GustShape::Step, 2.0 * LENGTH_M),
            AMPLITUDE_M_S,
            0.0,
            "step x = 2dm",
        );
        assert_close(
            value(GustShape::Step, 100.0 * LENGTH_M),
            AMPLITUDE_M_S,
            0.0,
            "step far",
        );
        assert_close(
            value(GustShape::Bump, 1.5 * LENGTH_M),
            AMPLITUDE_M_S / 2.0,
            1e-12,
            "bump 1.5dm",
        );
        assert_close(
            value(GustShape::Bump, 2.0 * LENGTH_M),
            0.0,
            1e-12,
            "bump x = 2dm",
        );
        assert_eq!(value(GustShape::Bump, 2.0 * LENGTH_M + 1e-9), 0.0);
    }

    /// Runs a gust on a 1 kHz tick grid with a constant air-relative velocity
    /// and returns its world-axis value at the ticks asked for.
    fn run_on_tick_grid(config: &GustConfig, air_m_s: Vector3<f64>, ticks: &[u64]) -> Vec<f64> {
        let dt_s = 0.001;
        let mut gust = Gust::new(config);
        let last_tick = ticks.iter().copied().max().unwrap_or(0);
        let mut values = Vec::new();
        for tick in 0..=last_tick {
            let sample = gust.sample_world_m_s(tick as f64 * dt_s, &air_m_s);
            if ticks.contains(&tick) {
                values.push(sample[config.axis.index()]);
            }
        }
        values
    }

    fn gust(shape: GustShape, advance: GustAdvance) -> GustConfig {
        GustConfig {
            axis: Axis::Y,
            amplitude_m_s: AMPLITUDE_M_S,
            length_m: LENGTH_M,
            start_s: 1.0,
            shape,
            advance,
        }
    }

    #[test]
    fn both_advance_modes_hit_closed_form_values_at_zero_half_full_and_double_length() {
        // Airspeed mode: |v_air| = 4 m/s (mixed components: 2.4 and 3.2), so
        // x = dm/2 = 6 m after 1.5 s, dm after 3 s, 2dm after 6 s. Convection
        // at 4 m/s gives the same distances.
        let air_m_s = Vector3::new(2.4, -3.2, 0.0);
        // Ticks at start, start + 1.5 s, + 3 s, + 6 s; and one before start.
        let ticks = [999, 1000, 2500, 4000, 7000];
        let expected_step = [0.0, 0.0, AMPLITUDE_M_S / 2.0, AMPLITUDE_M_S, AMPLITUDE_M_S];
        let expected_bump = [0.0, 0.0, AMPLITUDE_M_S / 2.0, AMPLITUDE_M_S, 0.0];
        let convection = GustAdvance::Convection(ConvectionAdvance { speed_m_s: 4.0 });
        for advance in [GustAdvance::Airspeed {}, convection] {
            for (shape, expected) in [
                (GustShape::Step, expected_step),
                (GustShape::Bump, expected_bump),
            ] {
                let values = run_on_tick_grid(&gust(shape, advance.clone()), air_m_s, &ticks);
                for ((value, expected), tick) in values.iter().zip(expected).zip(ticks) {
                    assert_close(
                        *value,
                        expected,
                        1e-9,
                        &format!("{shape:?} {advance:?} tick {tick}"),
                    );
                }
            }
        }
    }

    #[test]
    fn airspeed_mode_gives_no_gust_to_a_vehicle_hovering_in_calm_air() {
        let values = run_on_tick_grid(
            &gust(GustShape::Step, GustAdvance::Airspeed {}),
            Vector3::zeros(),
            &[20_000],
        );
        assert_eq!(values, vec![0.0]);
    }

    #[test]
    fn gust_acts_only_on_its_axis() {
        let mut gust = Gust::new(&gust(GustShape::Step, GustAdvance::Airspeed {}));
        let _ = gust.sample_world_m_s(0.0, &Vector3::new(4.0, 0.0, 0.0));
        let sample = gust.sample_world_m_s(10.0, &Vector3::new(4.0, 0.0, 0.0));
        assert_eq!(sample, Vector3::new(0.0, AMPLITUDE_M_S, 0.0));
    }
}
