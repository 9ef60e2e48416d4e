//! ADRC for one attitude axis: tracking differentiator (TD), third-order
//! extended state observer (ESO) and nonlinear state-error feedback (NLSEF),
//! as in the paper's §3.2, for the plant ÿ = f + b0·u with u a body torque.
//!
//! Discretisation (1 kHz, h = tick):
//! - TD: Han's discrete `fhan` law. The paper's eq. 2-1 is the continuous
//!   law ẋ2 = −l·sign(x1 − v + x2|x2|/(2l)); discretised by Euler it chatters
//!   around the target (x2 switches ±l·h every tick), which `fhan` avoids by
//!   construction.
//! - ESO: the h-multiplied explicit update with the old z on the right-hand
//!   side, gains β1 = 3ωo, β2 = 3ωo²·δ^(1−α1), β3 = ωo³·δ^(1−α2): inside the fal
//!   linear zone |e| ≤ δ this is exactly the linear ESO with its triple pole at
//!   −ωo; outside it the correction grows more slowly than linear (less
//!   peaking on large transients). The update form and the gains belong
//!   together (`docs/physics.md`, section ADRC: putting h-absorbed gains
//!   into this form makes every gain 1000× too small).
//! - The ESO is fed the torque that actually acted over the previous tick,
//!   not the one that was asked for; otherwise z3 winds up whenever the
//!   mixer saturates. By default that torque is computed from the rotor
//!   speeds the ESCs report, so motor lag is not mistaken for disturbance
//!   either (see `config::ObserverInput`).
//! - Control law: u = (u0 − z3)/b0 (not u0 − z3/b0, a bug seen in public code),
//!   u0 = k1·fal(e1, a3, δ) + k2·fal(e2, a4, δ) with k1 = ωc²·δ^(1−a3),
//!   k2 = 2ωc·δ^(1−a4), i.e. kp = ωc², kd = 2ωc (not swapped) near zero error.

use crate::han::{fal, fhan};

/// Tracking differentiator: smooth reference v1 and its rate v2.
#[derive(Clone, Debug, PartialEq)]
pub struct TrackingDifferentiator {
    speed_rad_s2: f64,
    filter_step_s: f64,
    /// Smoothed reference, rad.
    pub v1: f64,
    /// Its derivative, rad/s.
    pub v2: f64,
}

impl TrackingDifferentiator {
    /// A TD with speed factor r = `speed_rad_s2` and filter factor h0 =
    /// `filter_step_s`, at rest on `initial_rad`.
    pub fn new(speed_rad_s2: f64, filter_step_s: f64, initial_rad: f64) -> Self {
        Self {
            speed_rad_s2,
            filter_step_s,
            v1: initial_rad,
            v2: 0.0,
        }
    }

    /// One `fhan` step of length `dt_s` towards `reference_rad`.
    pub fn update(&mut self, reference_rad: f64, dt_s: f64) {
        let acceleration = fhan(
            self.v1 - reference_rad,
            self.v2,
            self.speed_rad_s2,
            self.filter_step_s,
        );
        self.v1 += dt_s * self.v2;
        self.v2 += dt_s * acceleration;
    }
}

/// Gains of the third-order ESO.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct EsoGains {
    /// Gain of the z1 correction β1 = 3ωo, 1/s.
    pub beta1: f64,
    /// Gain of the z2 correction β2 = 3ωo²·δ^(1−α1).
    pub beta2: f64,
    /// Gain of the z3 correction β3 = ωo³·δ^(1−α2).
    pub beta3: f64,
    /// fal exponent α1 of the z2 correction.
    pub alpha1: f64,
    /// fal exponent α2 of the z3 correction.
    pub alpha2: f64,
    /// fal linear zone δ, rad.
    pub delta: f64,
    /// Control gain b0 (1/I for a torque input), 1/(kg·m²).
    pub b0: f64,
}

impl EsoGains {
    /// Gains whose linear zone equals a linear ESO with bandwidth ωo.
    pub fn from_bandwidth(
        observer_bandwidth_rad_s: f64,
        alpha: [f64; 2],
        delta: f64,
        b0: f64,
    ) -> Self {
        let omega = observer_bandwidth_rad_s;
        Self {
            beta1: 3.0 * omega,
            beta2: 3.0 * omega * omega * delta.powf(1.0 - alpha[0]),
            beta3: omega * omega * omega * delta.powf(1.0 - alpha[1]),
            alpha1: alpha[0],
            alpha2: alpha[1],
            delta,
            b0,
        }
    }
}

/// Third-order (nonlinear) extended state observer.
#[derive(Clone, Debug, PartialEq)]
pub struct ExtendedStateObserver {
    gains: EsoGains,
    /// Estimate of the output y, rad.
    pub z1: f64,
    /// Estimate of ẏ, rad/s.
    pub z2: f64,
    /// Estimate of the total disturbance f, rad/s².
    pub z3: f64,
}

impl ExtendedStateObserver {
    /// An observer at rest on `measured` (z2 = z3 = 0).
    pub fn new(gains: EsoGains, measured: f64) -> Self {
        Self {
            gains,
            z1: measured,
            z2: 0.0,
            z3: 0.0,
        }
    }

    /// One observer step with the new measurement and the control applied
    /// over the last step.
    pub fn update(&mut self, measured: f64, applied_control: f64, dt_s: f64) {
        let gains = &self.gains;
        let error = self.z1 - measured;
        let z1 = self.z1 + dt_s * (self.z2 - gains.beta1 * error);
        let z2 = self.z2
            + dt_s
                * (self.z3 - gains.beta2 * fal(error, gains.alpha1, gains.delta)
                    + gains.b0 * applied_control);
        let z3 = self.z3 - dt_s * gains.beta3 * fal(error, gains.alpha2, gains.delta);
        self.z1 = z1;
        self.z2 = z2;
        self.z3 = z3;
    }
}

/// Parameters of one ADRC axis.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct AdrcAxisParams {
    /// Closed-loop bandwidth ωc of the NLSEF, rad/s.
    pub control_bandwidth_rad_s: f64,
    /// ESO bandwidth ωo, rad/s.
    pub observer_bandwidth_rad_s: f64,
    /// TD speed factor r: the largest reference acceleration, rad/s².
    pub td_speed_rad_s2: f64,
    /// TD filter factor h0, s.
    pub td_filter_step_s: f64,
    /// ESO fal exponents (α1, α2) of the z2 and z3 corrections; 1 = linear.
    pub eso_alpha: [f64; 2],
    /// ESO fal linear zone δ, rad.
    pub eso_delta: f64,
    /// NLSEF fal exponents (a3 on the angle error, a4 on the rate error);
    /// 1 = linear.
    pub nlsef_alpha: [f64; 2],
    /// NLSEF fal linear zone δ (rad and rad/s).
    pub nlsef_delta: f64,
    /// b0, 1/(kg·m²) for a torque output.
    pub b0: f64,
}

/// One ADRC channel.
#[derive(Clone, Debug, PartialEq)]
pub struct AdrcAxis {
    params: AdrcAxisParams,
    k1: f64,
    k2: f64,
    /// Tracking differentiator of the attitude reference.
    pub td: TrackingDifferentiator,
    /// Extended state observer of the measured angle.
    pub eso: ExtendedStateObserver,
}

impl AdrcAxis {
    /// An axis with TD and ESO at rest on `initial_measurement`, rad.
    pub fn new(params: AdrcAxisParams, initial_measurement: f64) -> Self {
        let omega = params.control_bandwidth_rad_s;
        let delta = params.nlsef_delta;
        let eso_gains = EsoGains::from_bandwidth(
            params.observer_bandwidth_rad_s,
            params.eso_alpha,
            params.eso_delta,
            params.b0,
        );
        Self {
            params,
            k1: omega * omega * delta.powf(1.0 - params.nlsef_alpha[0]),
            k2: 2.0 * omega * delta.powf(1.0 - params.nlsef_alpha[1]),
            td: TrackingDifferentiator::new(
                params.td_speed_rad_s2,
                params.td_filter_step_s,
                initial_measurement,
            ),
            eso: ExtendedStateObserver::new(eso_gains, initial_measurement),
        }
    }

    /// Re-initialises on the current measurement (arm, landing).
    pub fn reset(&mut self, measured: f64) {
        *self = Self::new(self.params, measured);
    }

    /// Control for this tick (body torque, N·m). `applied_control` is the
    /// torque the mixer actually delivered on the previous tick.
    pub fn update(
        &mut self,
        reference: f64,
        measured: f64,
        applied_control: f64,
        dt_s: f64,
    ) -> f64 {
        self.td.update(reference, dt_s);
        self.eso.update(measured, applied_control, dt_s);
        let params = &self.params;
        let angle_error = self.td.v1 - self.eso.z1;
        let rate_error = self.td.v2 - self.eso.z2;
        let u0 = self.k1 * fal(angle_error, params.nlsef_alpha[0], params.nlsef_delta)
            + self.k2 * fal(rate_error, params.nlsef_alpha[1], params.nlsef_delta);
        (u0 - self.eso.z3) / params.b0
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const DT: f64 = 0.001;

    #[test]
    fn td_tracks_a_step_without_overshoot_or_chatter() {
        for step in [1.0, -1.0, 0.2] {
            let mut td = TrackingDifferentiator::new(100.0, 5.0 * DT, 0.0);
            let mut peak: f64 = 0.0;
            for _ in 0..1000 {
                td.update(step, DT);
                peak = peak.max(td.v1 * f64::signum(step));
            }
            // Settled on the target (a 1 rad step with r = 100 needs ≈ 0.2 s).
            assert!((td.v1 - step).abs() < 1e-6, "v1 {}", td.v1);
            assert!(peak <= step.abs() * (1.0 + 1e-3), "overshoot {peak}");
            // No chatter: once settled, the rate stays at zero.
            let mut max_rate: f64 = 0.0;
            for _ in 0..500 {
                td.update(step, DT);
                max_rate = max_rate.max(td.v2.abs());
            }
            assert!(max_rate < 1e-6, "rate chatter {max_rate}");
        }
    }

    #[test]
    fn euler_discretised_sign_law_chatters_but_fhan_does_not() {
        // The paper's eq. 2-1 by forward Euler, for contrast with the test
        // above: the rate keeps switching by ±l·h around the target.
        let (speed, mut x1, mut x2) = (100.0, 0.0f64, 0.0f64);
        let mut switches = 0;
        let mut last_sign = 0.0;
        for tick in 0..2000 {
            let e = x1 - 1.0;
            let a = -speed * crate::han::sign(e + x2 * x2.abs() / (2.0 * speed));
            x1 += DT * x2;
            x2 += DT * a;
            if tick > 1000 && a != last_sign {
                switches += 1;
            }
            last_sign = a;
        }
        assert!(switches > 100, "sign law switched only {switches} times");
    }

    #[test]
    fn eso_z3_converges_to_a_constant_torque_disturbance() {
        // Double integrator with inertia I, control u = 0 except a constant
        // disturbance torque: f = τd/I. The ESO must find z3 → τd/I.
        let inertia = 0.017;
        let disturbance_torque = 0.05;
        for alpha in [[1.0, 1.0], [0.5, 0.25]] {
            let gains = EsoGains::from_bandwidth(100.0, alpha, 0.01, 1.0 / inertia);
            let mut eso = ExtendedStateObserver::new(gains, 0.0);
            let (mut angle, mut rate) = (0.0f64, 0.0f64);
            let applied = 0.02; // some known control torque too
            for _ in 0..3000 {
                let acceleration = (applied + disturbance_torque) / inertia;
                angle += DT * rate + 0.5 * DT * DT * acceleration;
                rate += DT * acceleration;
                eso.update(angle, applied, DT);
            }
            let expected = disturbance_torque / inertia;
            assert!(
                (eso.z3 - expected).abs() < 1e-3 * expected,
                "alpha {alpha:?}: z3 {} vs {expected}",
                eso.z3
            );
            assert!(
                (eso.z2 - rate).abs() < 1e-3 * rate.abs(),
                "z2 {} vs {rate}",
                eso.z2
            );
        }
    }

    #[test]
    fn eso_tracks_a_measurement_step_within_a_few_time_constants() {
        let gains = EsoGains::from_bandwidth(100.0, [1.0, 1.0], 0.01, 58.8);
        let mut eso = ExtendedStateObserver::new(gains, 0.0);
        for _ in 0..100 {
            eso.update(0.1, 0.0, DT);
        }
        // Ten observer time constants (1/ωo = 10 ms) after the step.
        assert!((eso.z1 - 0.1).abs() < 0.01 * 0.1, "z1 {}", eso.z1);
    }

    fn axis_params() -> AdrcAxisParams {
        AdrcAxisParams {
            control_bandwidth_rad_s: 12.0,
            observer_bandwidth_rad_s: 120.0,
            td_speed_rad_s2: 400.0,
            td_filter_step_s: 5.0 * DT,
            eso_alpha: [0.5, 0.25],
            eso_delta: 0.01,
            nlsef_alpha: [0.75, 1.25],
            nlsef_delta: 0.05,
            b0: 1.0 / 0.017,
        }
    }

    /// Closed loop on a rigid axis I·θ̈ = u + τd − c·θ̇.
    fn closed_loop(
        params: AdrcAxisParams,
        reference: f64,
        disturbance_torque: f64,
        seconds: f64,
    ) -> (f64, f64) {
        let inertia = 0.017;
        let damping = 0.01;
        let mut axis = AdrcAxis::new(params, 0.0);
        let (mut angle, mut rate, mut applied) = (0.0f64, 0.0f64, 0.0f64);
        let mut peak: f64 = 0.0;
        for _ in 0..(seconds / DT) as usize {
            let torque = axis.update(reference, angle, applied, DT).clamp(-1.0, 1.0);
            applied = torque;
            let acceleration = (torque + disturbance_torque - damping * rate) / inertia;
            angle += DT * rate + 0.5 * DT * DT * acceleration;
            rate += DT * acceleration;
            peak = peak.max(angle);
        }
        (angle, peak)
    }

    #[test]
    fn closed_loop_step_settles_without_steady_state_error() {
        let (angle, peak) = closed_loop(axis_params(), 0.2, 0.0, 2.0);
        assert!((angle - 0.2).abs() < 1e-4, "final {angle}");
        assert!(peak < 0.2 * 1.1, "overshoot {peak}");
    }

    #[test]
    fn closed_loop_rejects_a_constant_torque_disturbance() {
        let (angle, _) = closed_loop(axis_params(), 0.0, 0.1, 2.0);
        assert!(angle.abs() < 1e-4, "residual {angle}");
    }
}
