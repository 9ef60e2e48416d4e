//! `metrics.json`: how well the run went, computed online from every tick.
//!
//! Definitions (`docs/physics.md`, section Metrics), over the
//! window t ≥ `metrics.start_s`, on the true state at the 1 kHz plant rate:
//! - attitude error e = reference − actual per axis (yaw wrapped to ±π), the
//!   reference being what the outer loop commanded;
//! - RMS = sqrt(mean e²), IAE = h·Σ|e|, ITAE = h·Σ(t − t0)·|e|;
//! - peak deviation: the signed error of largest magnitude and its time;
//! - recovery time: from the disturbance onset until |e| re-enters the
//!   recovery band and stays there to the end of the run (`null` when it
//!   never stays in, i.e. "not recovered"); 0 if it never left;
//! - control effort: ∫τ² dt of the commanded body torque and its total
//!   variation Σ|Δτ|; the share of ticks in which the mixer saturated;
//! - position: RMSE and peak of reference − actual per world axis, and the
//!   recovery time into `metrics.position_band_m`;
//! - scoring stops at the first touchdown (landing scenarios report the
//!   touchdown time and relative vertical speed instead).

use serde::Serialize;

use rig_msgs::{TICK_PERIOD_S, tick_time_s};

use crate::sim::TickRecord;
use rig_scenario::Scenario;

/// Scores of one attitude axis.
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct AttitudeAxisMetrics {
    /// RMS of the error e = reference − actual (yaw wrapped to ±π) over the
    /// scoring window, rad.
    pub rms_rad: f64,
    /// Integral of |e| over the window (IAE), rad·s.
    pub iae_rad_s: f64,
    /// Integral of (t − window start)·|e| over the window (ITAE), rad·s².
    pub itae_rad_s2: f64,
    /// Signed error of largest magnitude in the window, rad.
    pub peak_deviation_rad: f64,
    /// Simulation time of that peak, s.
    pub peak_time_s: f64,
    /// From the onset until |e| re-enters the recovery band and stays there
    /// to the end, s; 0 if it never left, `None` if not recovered.
    pub recovery_time_s: Option<f64>,
    /// ∫τ² dt of the commanded body torque on this axis (x for roll, y for
    /// pitch, z for yaw) over the window, N²·m²·s.
    pub control_effort_n2_m2_s: f64,
    /// Total variation Σ|Δτ| of that torque between scored ticks, N·m.
    pub control_variation_n_m: f64,
}

/// Scores of one position axis.
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct PositionAxisMetrics {
    /// RMS of the error reference − actual along this world axis over the
    /// scoring window, m.
    pub rmse_m: f64,
    /// Signed position error of largest magnitude in the window, m.
    pub peak_deviation_m: f64,
    /// From the onset until |error| re-enters the position band and stays
    /// there to the end, s; 0 if it never left, `None` if not recovered.
    pub recovery_time_s: Option<f64>,
}

/// First touchdown, when there was one.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Touchdown {
    /// Simulation time of the touchdown tick, s.
    pub time_s: f64,
    /// Vertical speed relative to the surface, m/s (negative: descending).
    pub relative_vz_m_s: f64,
}

/// Everything in `metrics.json`.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct RunMetrics {
    /// Scenario name (`[scenario] name`).
    pub scenario: String,
    /// Attitude law that flew the run (`adrc`, `ladrc`, `pid`, `pid-weak`).
    pub controller: String,
    /// Seed of the run.
    pub seed: u64,
    /// Ticks run, scored or not (before the window, after touchdown).
    pub ticks: u64,
    /// Start of the scoring window (`metrics.start_s`), s.
    pub window_start_s: f64,
    /// Time recovery is measured from, s: `metrics.onset_s`, else the
    /// disturbance onset, else the window start.
    pub onset_s: f64,
    /// Attitude recovery band (`metrics.recovery_band_rad`), rad.
    pub recovery_band_rad: f64,
    /// Position recovery band (`metrics.position_band_m`), m.
    pub position_band_m: f64,
    /// Scores of the roll angle.
    pub roll: AttitudeAxisMetrics,
    /// Scores of the pitch angle.
    pub pitch: AttitudeAxisMetrics,
    /// Scores of the yaw angle.
    pub yaw: AttitudeAxisMetrics,
    /// Scores of the x position, world frame.
    pub x: PositionAxisMetrics,
    /// Scores of the y position, world frame.
    pub y: PositionAxisMetrics,
    /// Scores of the z position, world frame.
    pub z: PositionAxisMetrics,
    /// Share of scored ticks in which the mixer saturated a rotor, %.
    pub saturated_percent: f64,
    /// First touchdown, where scoring stopped (`None`: never touched down).
    pub touchdown: Option<Touchdown>,
}

#[derive(Clone, Debug, Default)]
struct ErrorStats {
    sum_sq: f64,
    sum_abs: f64,
    sum_time_abs: f64,
    peak: f64,
    peak_time_s: f64,
    /// Last time (after onset) the error was outside the band.
    last_out_of_band_s: Option<f64>,
}

impl ErrorStats {
    fn push(&mut self, error: f64, t_s: f64, window_start_s: f64, onset_s: f64, band: f64) {
        self.sum_sq += error * error;
        self.sum_abs += error.abs();
        self.sum_time_abs += (t_s - window_start_s) * error.abs();
        if error.abs() > self.peak.abs() {
            self.peak = error;
            self.peak_time_s = t_s;
        }
        if t_s >= onset_s && error.abs() > band {
            self.last_out_of_band_s = Some(t_s);
        }
    }

    /// Recovery time, `None` when still out of band on the last tick.
    fn recovery_s(&self, onset_s: f64, last_t_s: f64) -> Option<f64> {
        match self.last_out_of_band_s {
            None => Some(0.0),
            Some(last) if last >= last_t_s => None,
            Some(last) => Some(last + TICK_PERIOD_S - onset_s),
        }
    }
}

fn wrap(angle_rad: f64) -> f64 {
    (angle_rad + std::f64::consts::PI).rem_euclid(std::f64::consts::TAU) - std::f64::consts::PI
}

/// Accumulates [`RunMetrics`] tick by tick (no per-tick storage).
#[derive(Clone, Debug)]
pub struct MetricsAccumulator {
    scenario: String,
    controller: String,
    seed: u64,
    window_start_s: f64,
    onset_s: f64,
    band_rad: f64,
    band_m: f64,
    count: u64,
    ticks: u64,
    last_t_s: f64,
    attitude: [ErrorStats; 3],
    position: [ErrorStats; 3],
    effort: [f64; 3],
    variation: [f64; 3],
    previous_torque: Option<[f64; 3]>,
    saturated: u64,
    touchdown: Option<Touchdown>,
}

impl MetricsAccumulator {
    /// Starts empty for `scenario` flown by `controller` (its name); recovery
    /// is measured from `metrics.onset_s`, else `disturbance_onset_s`, else
    /// the window start.
    pub fn new(scenario: &Scenario, controller: &str, disturbance_onset_s: Option<f64>) -> Self {
        let metrics = &scenario.metrics;
        let onset_s = metrics
            .onset_s
            .or(disturbance_onset_s)
            .unwrap_or(metrics.start_s);
        Self {
            scenario: scenario.scenario.name.clone(),
            controller: controller.to_string(),
            seed: scenario.scenario.seed,
            window_start_s: metrics.start_s,
            onset_s,
            band_rad: metrics.recovery_band_rad,
            band_m: metrics.position_band_m,
            count: 0,
            ticks: 0,
            last_t_s: 0.0,
            attitude: Default::default(),
            position: Default::default(),
            effort: [0.0; 3],
            variation: [0.0; 3],
            previous_torque: None,
            saturated: 0,
            touchdown: None,
        }
    }

    /// Adds one tick: notes the first touchdown, and scores the tick if it is
    /// in the window and before touchdown.
    pub fn push(&mut self, record: &TickRecord) {
        let t_s = tick_time_s(record.plant.stamp.tick);
        self.ticks += 1;
        self.last_t_s = t_s;
        let contact = record.plant.contact;
        if contact.is_touchdown() && self.touchdown.is_none() {
            self.touchdown = Some(Touchdown {
                time_s: t_s,
                relative_vz_m_s: contact.touchdown_relative_vz_m_s,
            });
        }
        // The scores cover flight: they end at the first touchdown (a
        // landing scenario's result is the touchdown itself).
        if t_s < self.window_start_s || self.touchdown.is_some() {
            return;
        }
        self.count += 1;
        let debug = &record.command.debug;
        let truth = &record.plant.truth;
        for axis in 0..3 {
            let mut error = debug.attitude_ref_rpy_rad[axis] - truth.euler_rpy_rad[axis];
            if axis == 2 {
                error = wrap(error);
            }
            self.attitude[axis].push(error, t_s, self.window_start_s, self.onset_s, self.band_rad);
            let position_error = debug.position_ref_world_m[axis] - truth.position_world_m[axis];
            self.position[axis].push(
                position_error,
                t_s,
                self.window_start_s,
                self.onset_s,
                self.band_m,
            );
            let torque = debug.torque_cmd_body_n_m[axis];
            self.effort[axis] += torque * torque * TICK_PERIOD_S;
            if let Some(previous) = self.previous_torque {
                self.variation[axis] += (torque - previous[axis]).abs();
            }
        }
        self.previous_torque = Some(debug.torque_cmd_body_n_m);
        self.saturated += u64::from(debug.is_saturated());
    }

    /// The scores of every tick pushed.
    pub fn finish(self) -> RunMetrics {
        let count = self.count.max(1) as f64;
        let attitude_axis = |axis: usize| {
            let stats = &self.attitude[axis];
            AttitudeAxisMetrics {
                rms_rad: (stats.sum_sq / count).sqrt(),
                iae_rad_s: stats.sum_abs * TICK_PERIOD_S,
                itae_rad_s2: stats.sum_time_abs * TICK_PERIOD_S,
                peak_deviation_rad: stats.peak,
                peak_time_s: stats.peak_time_s,
                recovery_time_s: stats.recovery_s(self.onset_s, self.last_t_s),
                control_effort_n2_m2_s: self.effort[axis],
                control_variation_n_m: self.variation[axis],
            }
        };
        let position_axis = |axis: usize| {
            let stats = &self.position[axis];
            PositionAxisMetrics {
                rmse_m: (stats.sum_sq / count).sqrt(),
                peak_deviation_m: stats.peak,
                recovery_time_s: stats.recovery_s(self.onset_s, self.last_t_s),
            }
        };
        RunMetrics {
            scenario: self.scenario.clone(),
            controller: self.controller.clone(),
            seed: self.seed,
            ticks: self.ticks,
            window_start_s: self.window_start_s,
            onset_s: self.onset_s,
            recovery_band_rad: self.band_rad,
            position_band_m: self.band_m,
            roll: attitude_axis(0),
            pitch: attitude_axis(1),
            yaw: attitude_axis(2),
            x: position_axis(0),
            y: position_axis(1),
            z: position_axis(2),
            saturated_percent: 100.0 * self.saturated as f64 / count,
            touchdown: self.touchdown.clone(),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn error_statistics_match_hand_computation() {
        // Error 0 until onset at 1 s, 0.01 rad for 0.5 s, then 0.
        let mut stats = ErrorStats::default();
        let band = 0.001;
        let mut last_t = 0.0;
        for tick in 0..3000u64 {
            let t = tick_time_s(tick);
            let error = if (1.0..1.5).contains(&t) { 0.01 } else { 0.0 };
            stats.push(error, t, 0.0, 1.0, band);
            last_t = t;
        }
        assert!((stats.sum_abs * TICK_PERIOD_S - 0.005).abs() < 1e-12);
        assert_eq!(stats.peak, 0.01);
        assert_eq!(stats.peak_time_s, 1.0);
        let recovery = stats.recovery_s(1.0, last_t).unwrap();
        assert!((recovery - 0.5).abs() < 1e-9, "{recovery}");
    }

    #[test]
    fn never_recovering_is_none() {
        let mut stats = ErrorStats::default();
        for tick in 0..100u64 {
            stats.push(0.1, tick_time_s(tick), 0.0, 0.0, 0.01);
        }
        assert_eq!(stats.recovery_s(0.0, tick_time_s(99)), None);
    }
}
