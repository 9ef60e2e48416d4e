//! Optional sensor model: what the controller sees instead of the truth.
//!
//! Off by default, in which case the measured state is the true state bit for
//! bit. When on, the gyro and accelerometer get a constant bias plus white
//! Gaussian noise, and the attitude, position and velocity estimates get
//! white noise (a stand-in for an estimator's output error, not a filter).
//! The noise is drawn from a stream seeded from the scenario seed, so runs
//! stay reproducible.

use rig_msgs::config::{check_range, check_range_each};
use rig_msgs::noise::{GaussianSource, stream_rng, tags};
use rig_msgs::{InvalidField, VehicleState};
use serde::{Deserialize, Serialize};

/// `[sensors]` section of a scenario.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SensorParams {
    /// Feed the controller measured rather than true state. Default false.
    pub enabled: bool,
    /// Gyro white noise, standard deviation per axis and sample, rad/s. Range [0, 1].
    pub gyro_noise_std_rad_s: f64,
    /// Constant gyro bias, body frame, rad/s. Range [−1, 1] each.
    pub gyro_bias_rad_s: [f64; 3],
    /// Accelerometer white noise, m/s². Range [0, 10].
    pub accel_noise_std_m_s2: f64,
    /// Constant accelerometer bias, body frame, m/s². Range [−5, 5] each.
    pub accel_bias_m_s2: [f64; 3],
    /// Attitude estimate noise on each Euler angle, rad. Range [0, 0.5].
    pub attitude_noise_std_rad: f64,
    /// Position estimate noise per axis, m. Range [0, 10].
    pub position_noise_std_m: f64,
    /// Velocity estimate noise per axis, m/s. Range [0, 10].
    pub velocity_noise_std_m_s: f64,
}

impl SensorParams {
    /// Checks every field against the ranges in the field docs; paths are
    /// rooted at `sensors`.
    pub fn validate(&self) -> Result<(), InvalidField> {
        check_range(
            "sensors.gyro_noise_std_rad_s",
            self.gyro_noise_std_rad_s,
            0.0,
            1.0,
        )?;
        check_range_each("sensors.gyro_bias_rad_s", &self.gyro_bias_rad_s, -1.0, 1.0)?;
        check_range(
            "sensors.accel_noise_std_m_s2",
            self.accel_noise_std_m_s2,
            0.0,
            10.0,
        )?;
        check_range_each("sensors.accel_bias_m_s2", &self.accel_bias_m_s2, -5.0, 5.0)?;
        check_range(
            "sensors.attitude_noise_std_rad",
            self.attitude_noise_std_rad,
            0.0,
            0.5,
        )?;
        check_range(
            "sensors.position_noise_std_m",
            self.position_noise_std_m,
            0.0,
            10.0,
        )?;
        check_range(
            "sensors.velocity_noise_std_m_s",
            self.velocity_noise_std_m_s,
            0.0,
            10.0,
        )?;
        Ok(())
    }
}

/// The sensor model with its random stream.
#[derive(Clone, Debug)]
pub struct SensorModel {
    params: SensorParams,
    noise: GaussianSource,
}

impl SensorModel {
    /// The model of `params`, its noise stream keyed from `scenario_seed`
    /// ([`tags::SENSORS`], index 0). Does not validate `params`.
    pub fn new(params: &SensorParams, scenario_seed: u64) -> Self {
        Self {
            params: params.clone(),
            noise: GaussianSource::new(stream_rng(scenario_seed, tags::SENSORS, 0)),
        }
    }

    /// The measured counterpart of `truth`. Draws no noise when disabled, so
    /// enabling the model is the only thing that changes the stream.
    pub fn measure(&mut self, truth: &VehicleState) -> VehicleState {
        if !self.params.enabled {
            return *truth;
        }
        let params = &self.params;
        let noise = &mut self.noise;
        let mut measured = *truth;
        for axis in 0..3 {
            measured.body_rate_rad_s[axis] += params.gyro_bias_rad_s[axis]
                + params.gyro_noise_std_rad_s * noise.standard_normal();
            measured.specific_force_body_m_s2[axis] += params.accel_bias_m_s2[axis]
                + params.accel_noise_std_m_s2 * noise.standard_normal();
            measured.euler_rpy_rad[axis] += params.attitude_noise_std_rad * noise.standard_normal();
            measured.position_world_m[axis] +=
                params.position_noise_std_m * noise.standard_normal();
            measured.velocity_world_m_s[axis] +=
                params.velocity_noise_std_m_s * noise.standard_normal();
        }
        let [roll, pitch, yaw] = measured.euler_rpy_rad;
        let attitude = nalgebra::UnitQuaternion::from_euler_angles(roll, pitch, yaw);
        measured.attitude_wxyz = [attitude.w, attitude.i, attitude.j, attitude.k];
        measured
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn truth() -> VehicleState {
        VehicleState {
            position_world_m: [1.0, 2.0, 3.0],
            attitude_wxyz: [1.0, 0.0, 0.0, 0.0],
            ..Default::default()
        }
    }

    #[test]
    fn disabled_model_is_transparent() {
        let mut model = SensorModel::new(&SensorParams::default(), 3);
        assert_eq!(model.measure(&truth()), truth());
    }

    #[test]
    fn gyro_bias_and_noise_statistics() {
        let params = SensorParams {
            enabled: true,
            gyro_noise_std_rad_s: 0.01,
            gyro_bias_rad_s: [0.02, 0.0, -0.01],
            ..Default::default()
        };
        let mut model = SensorModel::new(&params, 3);
        let count = 20_000;
        let mut sum = [0.0; 3];
        let mut sum_sq = 0.0;
        for _ in 0..count {
            let measured = model.measure(&truth());
            for axis in 0..3 {
                sum[axis] += measured.body_rate_rad_s[axis];
            }
            sum_sq += (measured.body_rate_rad_s[1]).powi(2);
        }
        // Standard error of the mean: 0.01/sqrt(20000) = 7e-5; 5σ bound.
        assert!((sum[0] / count as f64 - 0.02).abs() < 3.5e-4);
        assert!((sum[2] / count as f64 + 0.01).abs() < 3.5e-4);
        let std = (sum_sq / count as f64).sqrt();
        assert!((std - 0.01).abs() < 0.01 * 0.05, "std {std}");
        // Same seed, same stream.
        let mut again = SensorModel::new(&params, 3);
        let mut first = SensorModel::new(&params, 3);
        assert_eq!(again.measure(&truth()), first.measure(&truth()));
    }
}
