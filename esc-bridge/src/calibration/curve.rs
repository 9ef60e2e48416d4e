//! The throttle → steady rotor speed curve of one ESC and its motor.
//!
//! Model: thrust goes with ω², and an open-loop ESC's thrust is close to
//! a quadratic in throttle through zero (the shape ArduPilot's
//! `MOT_THST_EXPO` assumes), so
//!
//! ```text
//! ω²(t) = a·t + b·t²        t = throttle, 0..=1
//! ```
//!
//! which is linear in (a, b): a least-squares fit of the measured ω² on
//! (t, t²), each point weighted by 1/ω⁴ so every level counts by its
//! relative error, not the fast ones alone. The inverse, the throttle for a
//! speed, is the positive root of b·t² + a·t − ω² = 0, written as
//! 2ω² / (a + √(a² + 4bω²)) so that it holds for b = 0 too.

use serde::{Deserialize, Serialize};

/// A fitted curve: ω² = a·t + b·t² in rad²/s², valid up to `max_throttle`.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ThrottleCurve {
    /// Linear coefficient a, rad²/s² per unit throttle.
    pub a_rad2_s2: f64,
    /// Quadratic coefficient b, rad²/s² per unit throttle².
    pub b_rad2_s2: f64,
    /// The highest throttle measured, (0, 1]: above it the curve is an
    /// extrapolation.
    pub max_throttle: f64,
}

/// One measured level: a throttle and the steady speed it gave.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CurvePoint {
    /// Throttle, (0, 1].
    pub throttle: f64,
    /// Mean steady rotor speed at that throttle, rad/s.
    pub speed_rad_s: f64,
}

/// Why points do not make a curve.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum FitError {
    /// Fewer than two usable levels.
    #[error(
        "{0} level(s) with the motor turning: a curve needs at least 2 levels with throttle in (0, 1] and speed > 0"
    )]
    TooFewPoints(usize),
    /// A throttle outside (0, 1] or a speed not above zero.
    #[error(
        "level {index}: throttle {throttle} and speed {speed_rad_s} rad/s (throttle must be in (0, 1], speed above 0)"
    )]
    BadPoint {
        /// Position in the list.
        index: usize,
        /// Its throttle.
        throttle: f64,
        /// Its speed, rad/s.
        speed_rad_s: f64,
    },
    /// The fit does not rise over the measured range: the motor did not
    /// speed up with throttle.
    #[error(
        "the fitted curve (a = {a_rad2_s2:.1}, b = {b_rad2_s2:.1} rad²/s²) does not rise from 0 to throttle {max_throttle}: the speeds do not grow with throttle"
    )]
    NotRising {
        /// Fitted a.
        a_rad2_s2: f64,
        /// Fitted b.
        b_rad2_s2: f64,
        /// The top level.
        max_throttle: f64,
    },
}

impl ThrottleCurve {
    /// The least-squares curve through `points` (see the module's model).
    pub fn fit(points: &[CurvePoint]) -> Result<Self, FitError> {
        for (index, point) in points.iter().enumerate() {
            let throttle_ok = point.throttle > 0.0 && point.throttle <= 1.0;
            let speed_ok = point.speed_rad_s.is_finite() && point.speed_rad_s > 0.0;
            if !throttle_ok || !speed_ok {
                return Err(FitError::BadPoint {
                    index,
                    throttle: point.throttle,
                    speed_rad_s: point.speed_rad_s,
                });
            }
        }
        let (mut s11, mut s12, mut s22, mut r1, mut r2) = (0.0, 0.0, 0.0, 0.0, 0.0);
        for point in points {
            let t = point.throttle;
            let y = point.speed_rad_s * point.speed_rad_s;
            let w = 1.0 / (y * y);
            s11 += w * t * t;
            s12 += w * t * t * t;
            s22 += w * t * t * t * t;
            r1 += w * t * y;
            r2 += w * t * t * y;
        }
        let det = s11 * s22 - s12 * s12;
        // Two distinct throttles make the normal equations regular.
        let distinct = points
            .iter()
            .any(|point| (point.throttle - points[0].throttle).abs() > 1e-9);
        if points.len() < 2 || !distinct || det.abs() <= f64::EPSILON * s11 * s22 {
            return Err(FitError::TooFewPoints(if distinct {
                points.len()
            } else {
                points.len().min(1)
            }));
        }
        let a_rad2_s2 = (r1 * s22 - r2 * s12) / det;
        let b_rad2_s2 = (s11 * r2 - s12 * r1) / det;
        let max_throttle = points.iter().map(|p| p.throttle).fold(0.0, f64::max);
        // dω²/dt = a + 2bt is positive on [0, max] iff it is at both ends.
        if !(a_rad2_s2 > 0.0 && a_rad2_s2 + 2.0 * b_rad2_s2 * max_throttle > 0.0) {
            return Err(FitError::NotRising {
                a_rad2_s2,
                b_rad2_s2,
                max_throttle,
            });
        }
        Ok(Self {
            a_rad2_s2,
            b_rad2_s2,
            max_throttle,
        })
    }

    /// Steady speed at throttle `throttle` (0..=1), rad/s.
    pub fn speed_rad_s(&self, throttle: f64) -> f64 {
        let t = throttle.clamp(0.0, 1.0);
        (self.a_rad2_s2 * t + self.b_rad2_s2 * t * t)
            .max(0.0)
            .sqrt()
    }

    /// The throttle (0..=1) whose steady speed is `speed_rad_s`: 0 for a
    /// speed at or below zero (or not a number), 1 for one the curve does
    /// not reach.
    pub fn throttle_for(&self, speed_rad_s: f64) -> f64 {
        // Also NaN.
        if speed_rad_s.is_nan() || speed_rad_s <= 0.0 {
            return 0.0;
        }
        let y = speed_rad_s * speed_rad_s;
        let discriminant = self.a_rad2_s2 * self.a_rad2_s2 + 4.0 * self.b_rad2_s2 * y;
        if discriminant < 0.0 {
            // Beyond the top of a falling curve.
            return 1.0;
        }
        let t = 2.0 * y / (self.a_rad2_s2 + discriminant.sqrt());
        if t.is_finite() {
            t.clamp(0.0, 1.0)
        } else {
            1.0
        }
    }

    /// The largest relative speed error of the curve at `points`.
    pub fn max_relative_error(&self, points: &[CurvePoint]) -> f64 {
        points
            .iter()
            .map(|point| (self.speed_rad_s(point.throttle) / point.speed_rad_s - 1.0).abs())
            .fold(0.0, f64::max)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// ω_max·√((1 − e)·t + e·t²), the emulator's throttle response.
    fn expo_curve(max: f64, expo: f64, t: f64) -> f64 {
        max * ((1.0 - expo) * t + expo * t * t).sqrt()
    }

    fn points(levels: &[f64], speed: impl Fn(f64) -> f64) -> Vec<CurvePoint> {
        levels
            .iter()
            .map(|&throttle| CurvePoint {
                throttle,
                speed_rad_s: speed(throttle),
            })
            .collect()
    }

    #[test]
    fn exact_points_give_back_the_coefficients() {
        let levels = [0.1, 0.2, 0.35, 0.5, 0.8, 1.0];
        for expo in [0.0, 0.3, 0.65, 1.0] {
            let curve =
                ThrottleCurve::fit(&points(&levels, |t| expo_curve(1000.0, expo, t))).unwrap();
            let a = 1e6 * (1.0 - expo);
            let b = 1e6 * expo;
            assert!((curve.a_rad2_s2 - a).abs() <= 1e-6 * 1e6, "{curve:?}");
            assert!((curve.b_rad2_s2 - b).abs() <= 1e-6 * 1e6, "{curve:?}");
            assert_eq!(curve.max_throttle, 1.0);
        }
    }

    #[test]
    fn inverse_undoes_the_curve() {
        let curve = ThrottleCurve {
            a_rad2_s2: 350_000.0,
            b_rad2_s2: 650_000.0,
            max_throttle: 1.0,
        };
        for t in [0.001, 0.05, 0.3, 0.55, 0.9, 1.0] {
            let back = curve.throttle_for(curve.speed_rad_s(t));
            assert!((back - t).abs() < 1e-12, "{t} → {back}");
        }
        assert_eq!(curve.throttle_for(0.0), 0.0);
        assert_eq!(curve.throttle_for(-3.0), 0.0);
        assert_eq!(curve.throttle_for(f64::NAN), 0.0);
        assert_eq!(curve.throttle_for(2000.0), 1.0, "beyond full speed");
        // b = 0: thrust linear in throttle, ω = √(a·t).
        let linear = ThrottleCurve {
            a_rad2_s2: 1e6,
            b_rad2_s2: 0.0,
            max_throttle: 1.0,
        };
        assert!((linear.throttle_for(500.0) - 0.25).abs() < 1e-12);
    }

    #[test]
    fn quantised_speeds_fit_within_a_fraction_of_a_percent() {
        // Whole rpm, as esc.Status carries them.
        let rpm = |speed: f64| {
            (speed * 30.0 / std::f64::consts::PI).round() * std::f64::consts::PI / 30.0
        };
        let levels: Vec<f64> = (1..=10).map(|i| f64::from(i) / 10.0).collect();
        let measured = points(&levels, |t| rpm(expo_curve(1000.0, 0.65, t)));
        let curve = ThrottleCurve::fit(&measured).unwrap();
        assert!(curve.max_relative_error(&measured) < 1e-3);
        for i in 1..100 {
            let t = f64::from(i) / 100.0;
            let truth = expo_curve(1000.0, 0.65, t);
            assert!((curve.speed_rad_s(t) / truth - 1.0).abs() < 2e-3, "t = {t}");
        }
    }

    #[test]
    fn unusable_points_are_refused_naming_the_problem() {
        assert_eq!(ThrottleCurve::fit(&[]), Err(FitError::TooFewPoints(0)));
        let one = points(&[0.5], |_| 500.0);
        assert_eq!(ThrottleCurve::fit(&one), Err(FitError::TooFewPoints(1)));
        let same = points(&[0.5, 0.5], |_| 500.0);
        assert_eq!(ThrottleCurve::fit(&same), Err(FitError::TooFewPoints(1)));
        let stopped = points(&[0.2, 0.4], |t| if t < 0.3 { 0.0 } else { 400.0 });
        assert!(matches!(
            ThrottleCurve::fit(&stopped),
            Err(FitError::BadPoint { index: 0, .. })
        ));
        let falling = points(&[0.2, 0.4, 0.6], |t| 800.0 - 1000.0 * t);
        let error = ThrottleCurve::fit(&falling).unwrap_err();
        assert!(matches!(error, FitError::NotRising { .. }), "{error}");
        assert!(error.to_string().contains("do not grow with throttle"));
    }
}
