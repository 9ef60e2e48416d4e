//! Han Jingqing's nonlinear functions: `fhan`, `fal` and a zero-safe `sign`.
//!
//! `fhan` is the discrete time-optimal synthesis function (classic form,
//! `docs/physics.md`, section ADRC). Two bugs seen in public code are
//! avoided on purpose: `sign(0)` is 0 (not 1), and the
//! `sign(y)` factor in `a = x2 + (a0 − d)/2 · sign(y)` is present — without
//! it the tracking differentiator diverges for positive steps only.

/// sign with sign(0) = 0 (f64::signum returns 1 for +0).
pub fn sign(value: f64) -> f64 {
    if value > 0.0 {
        1.0
    } else if value < 0.0 {
        -1.0
    } else {
        0.0
    }
}

/// Han's discrete time-optimal control synthesis function.
///
/// `x1` position error, `x2` rate, `speed` r (largest acceleration the
/// response may use), `filter_step_s` h0 (≥ the integration step).
pub fn fhan(x1: f64, x2: f64, speed: f64, filter_step_s: f64) -> f64 {
    let d = speed * filter_step_s;
    let d0 = filter_step_s * d;
    let y = x1 + filter_step_s * x2;
    let a0 = (d * d + 8.0 * speed * y.abs()).sqrt();
    let a = if y.abs() > d0 {
        x2 + 0.5 * (a0 - d) * sign(y)
    } else {
        x2 + y / filter_step_s
    };
    if a.abs() > d {
        -speed * sign(a)
    } else {
        -speed * a / d
    }
}

/// Han's `fal`: a power law with a linear segment of slope δ^(α−1) inside
/// |e| ≤ δ, so its gain stays finite at zero error.
///
/// α < 1 gives high gain to small errors, α > 1 low gain; α = 1 is linear.
pub fn fal(error: f64, alpha: f64, delta: f64) -> f64 {
    if delta <= 0.0 {
        return error;
    }
    if error.abs() <= delta {
        error / delta.powf(1.0 - alpha)
    } else {
        error.abs().powf(alpha) * sign(error)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sign_of_zero_is_zero() {
        assert_eq!(sign(0.0), 0.0);
        assert_eq!(sign(-0.0), 0.0);
        assert_eq!(sign(2.0), 1.0);
        assert_eq!(sign(-2.0), -1.0);
    }

    #[test]
    fn fal_is_continuous_at_delta_and_odd() {
        for alpha in [0.25, 0.5, 0.75, 1.0, 1.25, 1.5] {
            let delta = 0.05;
            let inside = fal(delta * (1.0 - 1e-12), alpha, delta);
            let outside = fal(delta * (1.0 + 1e-12), alpha, delta);
            assert!((inside - outside).abs() < 1e-9, "alpha {alpha}");
            assert_eq!(fal(-0.3, alpha, delta), -fal(0.3, alpha, delta));
        }
        assert_eq!(fal(0.2, 1.0, 0.01), 0.2);
        assert_eq!(fal(0.2, 0.5, 0.0), 0.2);
    }

    #[test]
    fn fhan_is_odd_and_bounded() {
        let (speed, step) = (100.0, 0.005);
        for (x1, x2) in [(1.0, 0.0), (0.3, -2.0), (-0.01, 0.4), (5.0, 3.0)] {
            let value = fhan(x1, x2, speed, step);
            assert!(value.abs() <= speed + 1e-12);
            assert!((value + fhan(-x1, -x2, speed, step)).abs() < 1e-12);
        }
        // Far positive error, at rest: full deceleration towards it.
        assert_eq!(fhan(1.0, 0.0, speed, step), -speed);
        assert_eq!(fhan(0.0, 0.0, speed, step), 0.0);
    }
}
