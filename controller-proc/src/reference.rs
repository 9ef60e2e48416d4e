//! Reference generators: where the vehicle should be at time t.
//!
//! Every generator returns position, velocity and acceleration (world frame)
//! and a yaw angle, so the position loop gets velocity and acceleration
//! feed-forward. Curved paths (helix, figure-8) start from rest with a smooth
//! ramp of the path speed, so the reference velocity is continuous and the
//! acceleration bounded.
//!
//! The ship-deck generators follow the deck state the controller receives
//! (relayed by the plant, one tick old).

use rig_msgs::config::{check_positive, check_range, check_range_each};
use rig_msgs::{DeckObservation, InvalidField};
use serde::{Deserialize, Serialize};

/// `[reference]` section of a scenario.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
pub enum ReferenceConfig {
    /// Hold one point.
    Hover {
        /// Point to hold, world frame, m.
        position_world_m: [f64; 3],
        /// Heading to hold, rad. Default 0. Range [−10, 10].
        #[serde(default)]
        yaw_rad: f64,
    },
    /// Piecewise-constant set-points; before the first one the first is held.
    Steps {
        /// The set-points, in time order; at least one.
        steps: Vec<SetPoint>,
    },
    /// Helix around a vertical axis (paper Figs. 7–8).
    Helix {
        /// Centre of the circle at the start height, m.
        center_world_m: [f64; 3],
        /// Radius of the circle, m. The path starts at `center_world_m` + (r, 0, 0).
        /// Range (0, 1000].
        radius_m: f64,
        /// Angular speed around the axis, rad/s (sign = direction).
        angular_rate_rad_s: f64,
        /// Vertical speed, m/s.
        climb_rate_m_s: f64,
        /// Time the motion starts; the start point is held before it, s.
        #[serde(default)]
        start_s: f64,
        /// Time over which the path speed ramps up from zero, s. Default 2.
        #[serde(default = "default_ramp_s")]
        ramp_s: f64,
    },
    /// Figure-8 (lemniscate of Gerono) in a horizontal plane.
    FigureEight {
        /// Centre (crossing point) of the figure, world frame, m; the figure
        /// lies at its height and starts there.
        center_world_m: [f64; 3],
        /// Half extent along x, m.
        half_length_m: f64,
        /// Half extent along y, m.
        half_width_m: f64,
        /// Time for one full figure, s.
        period_s: f64,
        /// Time the motion starts; the centre is held before it, s. Default 0.
        #[serde(default)]
        start_s: f64,
        /// Time over which the path speed ramps up from zero, s. Default 2.
        #[serde(default = "default_ramp_s")]
        ramp_s: f64,
    },
    /// Straight legs between waypoints at constant speed, then hold the last.
    Waypoints {
        /// Corners of the path, world frame, m; at least two.
        waypoints_world_m: Vec<[f64; 3]>,
        /// Speed along every leg, m/s. Range (0, 50].
        speed_m_s: f64,
        /// Time the first leg starts; the first waypoint is held before it, s.
        /// Default 0.
        #[serde(default)]
        start_s: f64,
    },
    /// Hold above the moving ship deck, then descend onto it.
    DeckLanding {
        /// Height above the deck to hold first, m.
        hover_height_m: f64,
        /// Time the descent starts, s. Use a large value to only track.
        descent_start_s: f64,
        /// Descent speed relative to the deck, m/s.
        descent_rate_m_s: f64,
    },
}

fn default_ramp_s() -> f64 {
    2.0
}

/// One set-point of a [`ReferenceConfig::Steps`] reference.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SetPoint {
    /// Time the set-point takes effect, s; strictly increasing from one
    /// set-point to the next.
    pub at_s: f64,
    /// Point to hold, world frame, m.
    pub position_world_m: [f64; 3],
    /// Heading to hold, rad. Default 0.
    #[serde(default)]
    pub yaw_rad: f64,
}

/// The reference at one instant.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Reference {
    /// Position, world frame, m.
    pub position_world_m: [f64; 3],
    /// Velocity feed-forward, world frame, m/s.
    pub velocity_world_m_s: [f64; 3],
    /// Acceleration feed-forward, world frame, m/s².
    pub acceleration_world_m_s2: [f64; 3],
    /// Heading, rad (the controller takes the shortest way to it).
    pub yaw_rad: f64,
    /// Deck landing: the descent has reached the deck, motors may stop
    /// once the vehicle is in contact.
    pub landing_complete: bool,
}

const POSITION_LIMIT_M: f64 = 1.0e4;

impl ReferenceConfig {
    /// Checks every field; paths are rooted at `reference` (e.g.
    /// `reference.steps[2].at_s`).
    pub fn validate(&self) -> Result<(), InvalidField> {
        match self {
            Self::Hover {
                position_world_m,
                yaw_rad,
            } => {
                check_range_each(
                    "reference.position_world_m",
                    position_world_m,
                    -POSITION_LIMIT_M,
                    POSITION_LIMIT_M,
                )?;
                check_range("reference.yaw_rad", *yaw_rad, -10.0, 10.0)
            }
            Self::Steps { steps } => {
                if steps.is_empty() {
                    return Err(InvalidField::new(
                        "reference.steps",
                        "[]",
                        "at least one set-point",
                    ));
                }
                let mut previous = f64::NEG_INFINITY;
                for (index, step) in steps.iter().enumerate() {
                    let field = format!("reference.steps[{index}]");
                    check_range(&format!("{field}.at_s"), step.at_s, 0.0, 1.0e6)?;
                    if step.at_s <= previous {
                        return Err(InvalidField::new(
                            format!("{field}.at_s"),
                            step.at_s,
                            "times strictly increasing from one set-point to the next",
                        ));
                    }
                    previous = step.at_s;
                    check_range_each(
                        &format!("{field}.position_world_m"),
                        &step.position_world_m,
                        -POSITION_LIMIT_M,
                        POSITION_LIMIT_M,
                    )?;
                    check_range(&format!("{field}.yaw_rad"), step.yaw_rad, -10.0, 10.0)?;
                }
                Ok(())
            }
            Self::Helix {
                center_world_m,
                radius_m,
                angular_rate_rad_s,
                climb_rate_m_s,
                start_s,
                ramp_s,
            } => {
                check_range_each(
                    "reference.center_world_m",
                    center_world_m,
                    -POSITION_LIMIT_M,
                    POSITION_LIMIT_M,
                )?;
                check_positive("reference.radius_m", *radius_m, 1000.0)?;
                check_range(
                    "reference.angular_rate_rad_s",
                    *angular_rate_rad_s,
                    -10.0,
                    10.0,
                )?;
                check_range("reference.climb_rate_m_s", *climb_rate_m_s, -10.0, 10.0)?;
                check_range("reference.start_s", *start_s, 0.0, 1.0e6)?;
                check_range("reference.ramp_s", *ramp_s, 0.0, 1000.0)
            }
            Self::FigureEight {
                center_world_m,
                half_length_m,
                half_width_m,
                period_s,
                start_s,
                ramp_s,
            } => {
                check_range_each(
                    "reference.center_world_m",
                    center_world_m,
                    -POSITION_LIMIT_M,
                    POSITION_LIMIT_M,
                )?;
                check_positive("reference.half_length_m", *half_length_m, 1000.0)?;
                check_positive("reference.half_width_m", *half_width_m, 1000.0)?;
                check_range("reference.period_s", *period_s, 1.0, 1.0e4)?;
                check_range("reference.start_s", *start_s, 0.0, 1.0e6)?;
                check_range("reference.ramp_s", *ramp_s, 0.0, 1000.0)
            }
            Self::Waypoints {
                waypoints_world_m,
                speed_m_s,
                start_s,
            } => {
                if waypoints_world_m.len() < 2 {
                    return Err(InvalidField::new(
                        "reference.waypoints_world_m",
                        waypoints_world_m.len(),
                        "at least two waypoints",
                    ));
                }
                for (index, waypoint) in waypoints_world_m.iter().enumerate() {
                    check_range_each(
                        &format!("reference.waypoints_world_m[{index}]"),
                        waypoint,
                        -POSITION_LIMIT_M,
                        POSITION_LIMIT_M,
                    )?;
                }
                check_positive("reference.speed_m_s", *speed_m_s, 50.0)?;
                check_range("reference.start_s", *start_s, 0.0, 1.0e6)
            }
            Self::DeckLanding {
                hover_height_m,
                descent_start_s,
                descent_rate_m_s,
            } => {
                check_range("reference.hover_height_m", *hover_height_m, 0.0, 100.0)?;
                check_range("reference.descent_start_s", *descent_start_s, 0.0, 1.0e6)?;
                check_positive("reference.descent_rate_m_s", *descent_rate_m_s, 5.0)
            }
        }
    }

    /// True when this reference needs a ship deck in the scenario.
    pub fn needs_deck(&self) -> bool {
        matches!(self, Self::DeckLanding { .. })
    }
}

/// Phase along a path whose speed ramps linearly from 0 to `rate` over
/// `ramp_s`: returns (phase, phase rate, phase acceleration).
fn ramped_phase(elapsed_s: f64, rate: f64, ramp_s: f64) -> (f64, f64, f64) {
    if elapsed_s <= 0.0 {
        (0.0, 0.0, 0.0)
    } else if elapsed_s < ramp_s {
        let fraction = elapsed_s / ramp_s;
        (
            0.5 * rate * elapsed_s * fraction,
            rate * fraction,
            rate / ramp_s,
        )
    } else {
        (rate * (elapsed_s - 0.5 * ramp_s), rate, 0.0)
    }
}

/// Evaluates a [`ReferenceConfig`] (validated) at time `t_s`.
pub fn evaluate(config: &ReferenceConfig, t_s: f64, deck: &DeckObservation) -> Reference {
    match config {
        ReferenceConfig::Hover {
            position_world_m,
            yaw_rad,
        } => Reference {
            position_world_m: *position_world_m,
            yaw_rad: *yaw_rad,
            ..Default::default()
        },
        ReferenceConfig::Steps { steps } => {
            let active = steps
                .iter()
                .rev()
                .find(|step| step.at_s <= t_s)
                .or(steps.first());
            active.map_or_else(Reference::default, |step| Reference {
                position_world_m: step.position_world_m,
                yaw_rad: step.yaw_rad,
                ..Default::default()
            })
        }
        ReferenceConfig::Helix {
            center_world_m,
            radius_m,
            angular_rate_rad_s,
            climb_rate_m_s,
            start_s,
            ramp_s,
        } => {
            let (angle, angle_rate, angle_acceleration) =
                ramped_phase(t_s - start_s, *angular_rate_rad_s, *ramp_s);
            // The climb ramps with the same profile so the path keeps its pitch.
            let scale = if *angular_rate_rad_s != 0.0 {
                climb_rate_m_s / angular_rate_rad_s
            } else {
                0.0
            };
            let (cos, sin) = (angle.cos(), angle.sin());
            let r = *radius_m;
            Reference {
                position_world_m: [
                    center_world_m[0] + r * cos,
                    center_world_m[1] + r * sin,
                    center_world_m[2] + scale * angle,
                ],
                velocity_world_m_s: [
                    -r * sin * angle_rate,
                    r * cos * angle_rate,
                    scale * angle_rate,
                ],
                acceleration_world_m_s2: [
                    -r * (cos * angle_rate * angle_rate + sin * angle_acceleration),
                    r * (-sin * angle_rate * angle_rate + cos * angle_acceleration),
                    scale * angle_acceleration,
                ],
                yaw_rad: 0.0,
                landing_complete: false,
            }
        }
        ReferenceConfig::FigureEight {
            center_world_m,
            half_length_m,
            half_width_m,
            period_s,
            start_s,
            ramp_s,
        } => {
            let rate = std::f64::consts::TAU / period_s;
            let (phase, phase_rate, phase_acceleration) =
                ramped_phase(t_s - start_s, rate, *ramp_s);
            let (a, b) = (*half_length_m, *half_width_m);
            // x = a·sin φ, y = b·sin φ·cos φ = (b/2)·sin 2φ.
            let (sin, cos) = (phase.sin(), phase.cos());
            let (sin2, cos2) = ((2.0 * phase).sin(), (2.0 * phase).cos());
            Reference {
                position_world_m: [
                    center_world_m[0] + a * sin,
                    center_world_m[1] + 0.5 * b * sin2,
                    center_world_m[2],
                ],
                velocity_world_m_s: [a * cos * phase_rate, b * cos2 * phase_rate, 0.0],
                acceleration_world_m_s2: [
                    a * (-sin * phase_rate * phase_rate + cos * phase_acceleration),
                    b * (-2.0 * sin2 * phase_rate * phase_rate + cos2 * phase_acceleration),
                    0.0,
                ],
                yaw_rad: 0.0,
                landing_complete: false,
            }
        }
        ReferenceConfig::Waypoints {
            waypoints_world_m,
            speed_m_s,
            start_s,
        } => waypoint_reference(waypoints_world_m, *speed_m_s, t_s - start_s),
        ReferenceConfig::DeckLanding {
            hover_height_m,
            descent_start_s,
            descent_rate_m_s,
        } => {
            let descended_m = (t_s - descent_start_s).max(0.0) * descent_rate_m_s;
            let height_m = hover_height_m - descended_m;
            // Below the deck by a margin once the descent is done, so the
            // vehicle presses onto it instead of hovering a hair above.
            let target_height_m = height_m.max(-0.3);
            let descending = t_s > *descent_start_s && height_m > -0.3;
            let deck_position = deck.position_world_m;
            let deck_velocity = deck.velocity_world_m_s;
            Reference {
                position_world_m: [
                    deck_position[0],
                    deck_position[1],
                    deck_position[2] + target_height_m,
                ],
                velocity_world_m_s: [
                    deck_velocity[0],
                    deck_velocity[1],
                    deck_velocity[2] - if descending { *descent_rate_m_s } else { 0.0 },
                ],
                acceleration_world_m_s2: [0.0; 3],
                yaw_rad: 0.0,
                landing_complete: height_m <= 0.0,
            }
        }
    }
}

fn waypoint_reference(waypoints: &[[f64; 3]], speed_m_s: f64, elapsed_s: f64) -> Reference {
    let Some(first) = waypoints.first() else {
        return Reference::default();
    };
    let mut remaining_m = elapsed_s.max(0.0) * speed_m_s;
    for leg in waypoints.windows(2) {
        let (from, to) = (leg[0], leg[1]);
        let delta = [to[0] - from[0], to[1] - from[1], to[2] - from[2]];
        let length_m = (delta[0] * delta[0] + delta[1] * delta[1] + delta[2] * delta[2]).sqrt();
        if length_m <= 0.0 {
            continue;
        }
        if remaining_m < length_m {
            let fraction = remaining_m / length_m;
            let velocity_scale = if elapsed_s > 0.0 {
                speed_m_s / length_m
            } else {
                0.0
            };
            return Reference {
                position_world_m: [
                    from[0] + fraction * delta[0],
                    from[1] + fraction * delta[1],
                    from[2] + fraction * delta[2],
                ],
                velocity_world_m_s: [
                    delta[0] * velocity_scale,
                    delta[1] * velocity_scale,
                    delta[2] * velocity_scale,
                ],
                ..Default::default()
            };
        }
        remaining_m -= length_m;
    }
    Reference {
        position_world_m: *waypoints.last().unwrap_or(first),
        ..Default::default()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn no_deck() -> DeckObservation {
        DeckObservation::default()
    }

    /// Central-difference check that velocity and acceleration are the
    /// derivatives of position.
    fn assert_consistent_derivatives(config: &ReferenceConfig, times: &[f64]) {
        let h = 1e-5;
        for &t in times {
            let at = |time| evaluate(config, time, &no_deck());
            let (before, now, after) = (at(t - h), at(t), at(t + h));
            for axis in 0..3 {
                let velocity =
                    (after.position_world_m[axis] - before.position_world_m[axis]) / (2.0 * h);
                let acceleration =
                    (after.velocity_world_m_s[axis] - before.velocity_world_m_s[axis]) / (2.0 * h);
                assert!(
                    (velocity - now.velocity_world_m_s[axis]).abs() < 1e-5,
                    "t {t} axis {axis} velocity"
                );
                assert!(
                    (acceleration - now.acceleration_world_m_s2[axis]).abs() < 1e-4,
                    "t {t} axis {axis} acceleration {acceleration} vs {}",
                    now.acceleration_world_m_s2[axis]
                );
            }
        }
    }

    #[test]
    fn helix_derivatives_are_consistent_and_start_at_rest() {
        let helix = ReferenceConfig::Helix {
            center_world_m: [0.0, 0.0, 5.0],
            radius_m: 2.0,
            angular_rate_rad_s: 0.5,
            climb_rate_m_s: 0.2,
            start_s: 1.0,
            ramp_s: 2.0,
        };
        helix.validate().unwrap();
        assert_consistent_derivatives(&helix, &[0.5, 1.7, 2.9, 4.0, 10.0]);
        let start = evaluate(&helix, 0.0, &no_deck());
        assert_eq!(start.position_world_m, [2.0, 0.0, 5.0]);
        assert_eq!(start.velocity_world_m_s, [0.0; 3]);
        // Full speed after the ramp: tangential r·ω, vertical climb rate.
        let cruising = evaluate(&helix, 10.0, &no_deck());
        let horizontal = cruising.velocity_world_m_s[0].hypot(cruising.velocity_world_m_s[1]);
        assert!((horizontal - 1.0).abs() < 1e-12);
        assert!((cruising.velocity_world_m_s[2] - 0.2).abs() < 1e-12);
    }

    #[test]
    fn figure_eight_derivatives_are_consistent_and_periodic() {
        let figure = ReferenceConfig::FigureEight {
            center_world_m: [1.0, 2.0, 5.0],
            half_length_m: 3.0,
            half_width_m: 2.0,
            period_s: 12.0,
            start_s: 0.0,
            ramp_s: 0.0,
        };
        figure.validate().unwrap();
        assert_consistent_derivatives(&figure, &[0.3, 3.0, 7.7]);
        let a = evaluate(&figure, 2.0, &no_deck());
        let b = evaluate(&figure, 14.0, &no_deck());
        for axis in 0..3 {
            assert!((a.position_world_m[axis] - b.position_world_m[axis]).abs() < 1e-9);
        }
    }

    #[test]
    fn steps_switch_at_their_times() {
        let steps = ReferenceConfig::Steps {
            steps: vec![
                SetPoint {
                    at_s: 0.0,
                    position_world_m: [0.0, 0.0, 5.0],
                    yaw_rad: 0.0,
                },
                SetPoint {
                    at_s: 2.0,
                    position_world_m: [1.0, 0.0, 5.0],
                    yaw_rad: 0.5,
                },
            ],
        };
        steps.validate().unwrap();
        assert_eq!(evaluate(&steps, 1.999, &no_deck()).position_world_m[0], 0.0);
        let after = evaluate(&steps, 2.0, &no_deck());
        assert_eq!((after.position_world_m[0], after.yaw_rad), (1.0, 0.5));
    }

    #[test]
    fn waypoints_move_at_constant_speed_then_hold() {
        let waypoints = ReferenceConfig::Waypoints {
            waypoints_world_m: vec![[0.0, 0.0, 5.0], [4.0, 0.0, 5.0], [4.0, 3.0, 5.0]],
            speed_m_s: 2.0,
            start_s: 0.0,
        };
        waypoints.validate().unwrap();
        let mid_first = evaluate(&waypoints, 1.0, &no_deck());
        assert_eq!(mid_first.position_world_m, [2.0, 0.0, 5.0]);
        assert_eq!(mid_first.velocity_world_m_s, [2.0, 0.0, 0.0]);
        let mid_second = evaluate(&waypoints, 2.5, &no_deck());
        assert!((mid_second.position_world_m[1] - 1.0).abs() < 1e-12);
        let end = evaluate(&waypoints, 100.0, &no_deck());
        assert_eq!(end.position_world_m, [4.0, 3.0, 5.0]);
        assert_eq!(end.velocity_world_m_s, [0.0; 3]);
    }

    #[test]
    fn deck_landing_follows_the_deck_and_descends() {
        let landing = ReferenceConfig::DeckLanding {
            hover_height_m: 2.0,
            descent_start_s: 5.0,
            descent_rate_m_s: 0.5,
        };
        landing.validate().unwrap();
        let deck = DeckObservation {
            valid: 1,
            position_world_m: [1.0, -1.0, 0.4],
            velocity_world_m_s: [0.0, 0.0, 0.3],
            ..Default::default()
        };
        let holding = evaluate(&landing, 4.0, &deck);
        assert_eq!(holding.position_world_m, [1.0, -1.0, 2.4]);
        assert_eq!(holding.velocity_world_m_s[2], 0.3);
        let descending = evaluate(&landing, 6.0, &deck);
        assert!((descending.position_world_m[2] - 1.9).abs() < 1e-12);
        assert!((descending.velocity_world_m_s[2] - (0.3 - 0.5)).abs() < 1e-12);
        assert!(!descending.landing_complete);
        assert!(evaluate(&landing, 9.0, &deck).landing_complete);
    }

    #[test]
    fn invalid_references_name_the_field() {
        let bad = ReferenceConfig::Steps {
            steps: vec![
                SetPoint {
                    at_s: 1.0,
                    position_world_m: [0.0; 3],
                    yaw_rad: 0.0,
                },
                SetPoint {
                    at_s: 1.0,
                    position_world_m: [0.0; 3],
                    yaw_rad: 0.0,
                },
            ],
        };
        assert_eq!(bad.validate().unwrap_err().field, "reference.steps[1].at_s");
        let error = toml::from_str::<ReferenceConfig>("kind = \"spiral\"").unwrap_err();
        assert!(error.to_string().contains("spiral"), "{error}");
    }
}
