//! PID with a filtered derivative and conditional-integration anti-windup.
//!
//! The caller passes the error rate explicitly so each loop chooses what the
//! derivative acts on: attitude loops use the negative measured angle rate
//! (derivative on measurement, no derivative kick on reference steps); the
//! position loop uses the velocity error against the reference velocity.

/// Gains and limits of one PID.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PidGains {
    /// Proportional gain, output units per error unit.
    pub kp: f64,
    /// Integral gain, output units per error unit per s.
    pub ki: f64,
    /// Derivative gain, output units per error-rate unit (error unit/s).
    pub kd: f64,
    /// Time constant of the first-order low-pass on the error rate, s (0 = none).
    pub derivative_filter_s: f64,
    /// Output saturation, symmetric, output units.
    pub output_limit: f64,
}

/// One PID channel.
#[derive(Clone, Debug, PartialEq)]
pub struct Pid {
    gains: PidGains,
    /// ∫ ki·e dt, in output units.
    integral: f64,
    filtered_error_rate: f64,
    initialised: bool,
    /// +1/−1 when the actuator downstream saturated in that direction on the
    /// previous step, 0 otherwise (set by the caller from the mixer).
    external_saturation: f64,
}

impl Pid {
    /// A PID with zero integral; the first update seeds the derivative filter.
    pub fn new(gains: PidGains) -> Self {
        Self {
            gains,
            integral: 0.0,
            filtered_error_rate: 0.0,
            initialised: false,
            external_saturation: 0.0,
        }
    }

    /// The gains and limits.
    pub fn gains(&self) -> &PidGains {
        &self.gains
    }

    /// The integral term ∫ ki·e dt, output units.
    pub fn integral(&self) -> f64 {
        self.integral
    }

    /// Clears the integral, the derivative filter and the saturation flag.
    pub fn reset(&mut self) {
        *self = Self::new(self.gains);
    }

    /// Tells the integrator that the actuator could not deliver the last
    /// output: `direction` is the sign of the shortfall (+1: wanted more).
    pub fn set_external_saturation(&mut self, direction: f64) {
        self.external_saturation = direction;
    }

    /// Output for this step; `feedforward` is added before saturation.
    pub fn update(&mut self, error: f64, error_rate: f64, feedforward: f64, dt_s: f64) -> f64 {
        let gains = self.gains;
        if !self.initialised || gains.derivative_filter_s <= 0.0 {
            self.filtered_error_rate = error_rate;
            self.initialised = true;
        } else {
            // Backward-Euler discretisation of 1/(T·s + 1): stable for any dt.
            let blend = dt_s / (gains.derivative_filter_s + dt_s);
            self.filtered_error_rate += blend * (error_rate - self.filtered_error_rate);
        }
        let candidate_integral = self.integral + gains.ki * error * dt_s;
        let unsaturated = feedforward
            + gains.kp * error
            + candidate_integral
            + gains.kd * self.filtered_error_rate;
        let output = unsaturated.clamp(-gains.output_limit, gains.output_limit);
        // Conditional integration: stop integrating while the error would
        // drive a saturated output (ours or the actuator's) further out.
        let internally_saturated = (unsaturated > gains.output_limit && error > 0.0)
            || (unsaturated < -gains.output_limit && error < 0.0);
        let externally_saturated = self.external_saturation * error > 0.0;
        if !internally_saturated && !externally_saturated {
            self.integral = candidate_integral;
        }
        output
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn gains() -> PidGains {
        PidGains {
            kp: 2.0,
            ki: 1.0,
            kd: 0.5,
            derivative_filter_s: 0.01,
            output_limit: 1.0,
        }
    }

    #[test]
    fn proportional_integral_derivative_terms() {
        let mut pid = Pid::new(PidGains {
            derivative_filter_s: 0.0,
            output_limit: 100.0,
            ..gains()
        });
        let output = pid.update(0.5, -0.2, 0.1, 0.01);
        assert!(
            (output - (0.1 + 1.0 + 0.005 - 0.1)).abs() < 1e-12,
            "{output}"
        );
    }

    #[test]
    fn derivative_filter_is_first_order() {
        let mut pid = Pid::new(PidGains {
            kp: 0.0,
            ki: 0.0,
            kd: 1.0,
            derivative_filter_s: 0.01,
            output_limit: 100.0,
        });
        pid.update(0.0, 0.0, 0.0, 0.001);
        let mut output = 0.0;
        for _ in 0..10 {
            output = pid.update(0.0, 1.0, 0.0, 0.001);
        }
        // After one time constant a first-order filter reaches ≈ 63 %.
        assert!((output - 0.63).abs() < 0.03, "{output}");
    }

    #[test]
    fn integrator_does_not_wind_up_in_saturation() {
        let mut pid = Pid::new(gains());
        for _ in 0..10_000 {
            assert!(pid.update(1.0, 0.0, 0.0, 0.01).abs() <= 1.0);
        }
        // Saturated at +1 by kp·e = 2 alone: the integral never grew.
        assert_eq!(pid.integral(), 0.0);
        // Reversing the error desaturates at once.
        assert!(pid.update(-0.2, 0.0, 0.0, 0.01) < 0.0);
    }

    #[test]
    fn external_saturation_freezes_the_integral_in_that_direction_only() {
        let mut pid = Pid::new(PidGains {
            kp: 0.0,
            output_limit: 100.0,
            ..gains()
        });
        pid.set_external_saturation(1.0);
        pid.update(1.0, 0.0, 0.0, 0.1);
        assert_eq!(pid.integral(), 0.0);
        pid.update(-1.0, 0.0, 0.0, 0.1);
        assert!(pid.integral() < 0.0);
    }
}
