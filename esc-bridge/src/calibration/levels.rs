//! From the levels `rig esc-calibrate` measured to the points a curve is
//! fitted to: which levels count, and why the others refuse the
//! calibration.

use super::CurvePoint;
use crate::motor_drive::Measured;

/// Fewest esc.Status reports a level's point is taken from.
pub const MIN_REPORTS: u32 = 3;
/// Largest change of speed across a level's measuring window accepted as
/// steady (its halves' means), fraction of the level's mean.
pub const MAX_DRIFT: f64 = 0.02;

/// Why a level refuses the calibration.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum LevelProblem {
    /// Too few reports, or none in one half of the window.
    #[error(
        "{count} esc.Status at throttle {:.1} % (at least {MIN_REPORTS}, in both halves of the measuring: raise --measure-s or the ESC's telemetry rate)",
        throttle * 100.0
    )]
    TooFewReports {
        /// The level.
        throttle: f64,
        /// Reports in the window.
        count: u32,
    },
    /// The speed still changed across the window.
    #[error(
        "the speed still changed by {:.1} % while measured at throttle {:.1} % (at most {:.0} %): raise --settle-s",
        drift * 100.0,
        throttle * 100.0,
        MAX_DRIFT * 100.0
    )]
    NotSteady {
        /// The level.
        throttle: f64,
        /// The change, fraction.
        drift: f64,
    },
    /// The motor stood still at a level above one where it turned.
    #[error(
        "the motor stood still at throttle {:.1} % although it turned at a lower level (a stalled motor, or an ESC that lost its arming)",
        throttle * 100.0
    )]
    StoppedAbove {
        /// The level.
        throttle: f64,
    },
}

/// The usable levels.
#[derive(Clone, Debug, PartialEq)]
pub struct LevelPoints {
    /// One point per level where the motor turned steadily.
    pub points: Vec<CurvePoint>,
    /// The highest level below the first turning one at which the motor
    /// stood still (the ESC's start threshold lies above it); none if it
    /// turned from the first level.
    pub still_up_to: Option<f64>,
}

/// Sorts the levels (throttle and what the drive measured there, lowest
/// first) into points, or every problem.
pub fn points_from_levels(levels: &[(f64, Measured)]) -> Result<LevelPoints, Vec<LevelProblem>> {
    let mut points = Vec::new();
    let mut still_up_to = None;
    let mut problems = Vec::new();
    for &(throttle, measured) in levels {
        let [first, second] = measured.halves_rad_s;
        if measured.count < MIN_REPORTS || first.is_nan() || second.is_nan() {
            problems.push(LevelProblem::TooFewReports {
                throttle,
                count: measured.count,
            });
            continue;
        }
        if measured.mean_speed_rad_s <= 0.0 {
            // Below the ESC's start threshold, as long as nothing turned yet.
            if points.is_empty() {
                still_up_to = Some(throttle);
            } else {
                problems.push(LevelProblem::StoppedAbove { throttle });
            }
            continue;
        }
        let drift = (second - first).abs() / measured.mean_speed_rad_s;
        // Also NaN.
        if drift.is_nan() || drift > MAX_DRIFT {
            problems.push(LevelProblem::NotSteady { throttle, drift });
            continue;
        }
        points.push(CurvePoint {
            throttle,
            speed_rad_s: measured.mean_speed_rad_s,
        });
    }
    if problems.is_empty() {
        Ok(LevelPoints {
            points,
            still_up_to,
        })
    } else {
        Err(problems)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn level(throttle: f64, count: u32, halves: [f64; 2]) -> (f64, Measured) {
        (
            throttle,
            Measured {
                count,
                mean_speed_rad_s: (halves[0] + halves[1]) / 2.0,
                halves_rad_s: halves,
                negative: 0,
            },
        )
    }

    #[test]
    fn a_dead_band_is_skipped_and_reported() {
        let levels = [
            level(0.05, 10, [0.0, 0.0]),
            level(0.1, 10, [200.0, 200.5]),
            level(0.2, 10, [330.0, 330.0]),
        ];
        let found = points_from_levels(&levels).unwrap();
        assert_eq!(found.still_up_to, Some(0.05));
        assert_eq!(found.points.len(), 2);
        assert_eq!(found.points[0].throttle, 0.1);
    }

    #[test]
    fn unsteady_sparse_or_stalled_levels_are_each_named() {
        let levels = [
            level(0.1, 10, [200.0, 200.0]),
            level(0.2, 10, [300.0, 330.0]),
            level(0.3, 2, [400.0, 400.0]),
            level(0.4, 6, [f64::NAN, 500.0]),
            level(0.5, 10, [0.0, 0.0]),
        ];
        let problems = points_from_levels(&levels).unwrap_err();
        assert_eq!(problems.len(), 4, "{problems:?}");
        assert!(matches!(problems[0], LevelProblem::NotSteady { throttle, .. } if throttle == 0.2));
        assert!(matches!(
            problems[1],
            LevelProblem::TooFewReports { count: 2, .. }
        ));
        assert!(matches!(
            problems[2],
            LevelProblem::TooFewReports { count: 6, .. }
        ));
        assert!(matches!(problems[3], LevelProblem::StoppedAbove { .. }));
        assert!(
            problems[0]
                .to_string()
                .starts_with("the speed still changed by 9.5 %")
        );
    }
}
