//! The spool-up before tick 0 of a realtime run on CAN ESCs: real rotors
//! start at rest, the plant at the scenario's initial rotor speed (hover).
//! Between the start message and tick 0's release the bridge ramps each
//! motor's throttle from zero to the throttle of that speed (through the
//! scaling, under the cap) over [`SPOOL_UP_RAMP_US`] (longer where the slew
//! limit needs it), holds it, and at the
//! end checks that every ESC reports a speed within [`SPOOL_UP_TOLERANCE`]
//! of it: the first tick then starts from the speed the plant assumes, and
//! the throttle limiter, which starts at that throttle, sees no step.
//!
//! Pure: [`SpoolUpPlan::fraction`] is a function of the time passed in, and
//! the shell ([`crate::bring_up::spool_up`]) sends what
//! [`CanEscBridge::spool_up_frames`] gives.

use rig_msgs::MOTOR_COUNT;

use super::{BridgeError, CanEscBridge, CommandScaling, FrameBatch, ThrottleLimits};
use crate::sim::{RAW_COMMAND_MAX, rpm_to_speed};

/// Ramp from zero to the initial throttle, µs of simulated time (ArduPilot's
/// `MOT_SPOOL_TIME` default, 0.5 s).
pub const SPOOL_UP_RAMP_US: u64 = 500_000;
/// The hold after the ramp, µs of simulated time: 50 time constants of a
/// 20 ms motor, and time for a real ESC's sensorless start (a few hundred
/// ms) to settle.
pub const SPOOL_UP_HOLD_US: u64 = 1_000_000;
/// The whole spool-up at the default limits, ramp and hold, µs of
/// simulated time: the launcher releases tick 0 this much later in a
/// realtime run on CAN ESCs (longer when the slew limit makes the ramp
/// longer, [`SpoolUpTiming`]).
pub const SPOOL_UP_US: u64 = SPOOL_UP_RAMP_US + SPOOL_UP_HOLD_US;

/// How long the spool-up takes, µs of simulated time.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct SpoolUpTiming {
    /// The ramp from zero to the initial throttle: [`SPOOL_UP_RAMP_US`], or
    /// longer where the slew limit needs it.
    pub ramp_us: u64,
    /// Ramp and hold: how much later tick 0 is released.
    pub total_us: u64,
}

impl SpoolUpTiming {
    /// The timing for motors ramped to the throttle of `initial_speed_rad_s`
    /// through `scaling`, under `limits`: the ramp never changes throttle
    /// faster than the slew limit allows.
    pub fn new(
        scaling: &CommandScaling,
        initial_speed_rad_s: f64,
        limits: &ThrottleLimits,
    ) -> Self {
        let highest = (0..MOTOR_COUNT)
            .map(|motor| {
                let raw = scaling.raw(motor, initial_speed_rad_s);
                (f64::from(raw) / f64::from(RAW_COMMAND_MAX)).min(limits.cap)
            })
            .fold(0.0, f64::max);
        let slewed_us = (highest / limits.slew_per_s * 1e6).ceil() as u64;
        let ramp_us = SPOOL_UP_RAMP_US.max(slewed_us);
        Self {
            ramp_us,
            total_us: ramp_us + SPOOL_UP_HOLD_US,
        }
    }
}
/// At the end every reported speed must be within this fraction of the
/// initial rotor speed: 5 %, which is 10 % of thrust (thrust goes with
/// ω²). The uncalibrated linear command misses hover on an open-loop ESC
/// by more (7 % at 71 % of full speed with a thrust expo of 0.65).
pub const SPOOL_UP_TOLERANCE: f64 = 0.05;

/// When the spool-up runs, µs on the shell's clock.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SpoolUpPlan {
    /// The first command.
    pub start_us: u64,
    /// How long the ramp takes.
    pub ramp_us: u64,
    /// The check, just before tick 0's release.
    pub end_us: u64,
    /// When our node came on the bus (its NodeStatus uptime counts from
    /// there).
    pub node_up_us: u64,
}

impl SpoolUpPlan {
    /// The fraction (0..=1) of the initial throttle to send at `now_us`.
    pub fn fraction(&self, now_us: u64) -> f64 {
        let into = now_us.saturating_sub(self.start_us);
        if self.ramp_us == 0 || into >= self.ramp_us {
            1.0
        } else {
            into as f64 / self.ramp_us as f64
        }
    }
}

/// A motor that did not reach its initial speed.
#[derive(Clone, Debug, PartialEq)]
pub struct ShortMotor {
    /// The motor, 0-based (shown 1-based).
    pub motor: usize,
    /// Its ESC index.
    pub esc_index: u8,
    /// The speed it reported last, rad/s; none if it never reported.
    pub reported_rad_s: Option<f64>,
}

/// The spool-up did not end at the initial speed.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
#[error(
    "spool-up: {} after {spool_ms} ms at the throttle of {wanted_rad_s:.1} rad/s, the scenario's initial rotor speed (±{} %); {hint}",
    list(.motors),
    (SPOOL_UP_TOLERANCE * 100.0) as u32
)]
pub struct SpoolUpError {
    /// Every motor out of tolerance.
    pub motors: Vec<ShortMotor>,
    /// The speed wanted, rad/s.
    pub wanted_rad_s: f64,
    /// How long the spool-up ran, ms of wall time.
    pub spool_ms: u64,
    /// What to do.
    pub hint: &'static str,
}

fn list(motors: &[ShortMotor]) -> String {
    motors
        .iter()
        .map(|short| match short.reported_rad_s {
            Some(speed) => format!(
                "motor {} (ESC index {}) reports {speed:.1} rad/s",
                short.motor + 1,
                short.esc_index
            ),
            None => format!(
                "motor {} (ESC index {}) never reported",
                short.motor + 1,
                short.esc_index
            ),
        })
        .collect::<Vec<_>>()
        .join(", ")
}

impl CanEscBridge {
    /// The spool-up's frames at `fraction` of each motor's initial
    /// throttle: SafetyState and ArmingStatus first when `arm`, then one
    /// RawCommand, then our NodeStatus when an uptime is given (it stays
    /// at 1 Hz through the spool-up). Nothing once the stop sequence has
    /// begun.
    pub fn spool_up_frames(
        &mut self,
        fraction: f64,
        arm: bool,
        node_status_uptime_s: Option<u32>,
    ) -> Result<FrameBatch, BridgeError> {
        let mut batch = FrameBatch::default();
        if self.stop.started() {
            return Ok(batch);
        }
        if arm {
            self.push_arming(&mut batch)?;
        }

        let fraction = fraction.clamp(0.0, 1.0);
        let mut raw = [0i16; MOTOR_COUNT];
        for (motor, slot) in raw.iter_mut().enumerate() {
            let initial = self
                .config
                .scaling
                .raw(motor, self.config.initial_speed_rad_s)
                .min(self.limiters[motor].cap_raw());
            *slot = (f64::from(initial) * fraction).round() as i16;
        }
        self.push_command(&mut batch, &raw)?;
        self.last_raw = raw;
        if let Some(uptime_s) = node_status_uptime_s {
            self.push_node_status(&mut batch, uptime_s)?;
        }
        Ok(batch)
    }

    /// Every motor's last reported speed against the initial speed: the
    /// speeds, or every motor outside [`SPOOL_UP_TOLERANCE`]. A calibrated
    /// bridge's miss points at the ESC, an uncalibrated one's at the
    /// missing calibration.
    pub fn check_spooled_up(&self, spool_ms: u64) -> Result<[f64; MOTOR_COUNT], SpoolUpError> {
        let wanted_rad_s = self.config.initial_speed_rad_s;
        let mut speeds = [0.0; MOTOR_COUNT];
        let mut motors = Vec::new();
        for (motor, esc) in self.escs.iter().enumerate() {
            let reported = esc
                .status
                .map(|status| rpm_to_speed(status.rpm.saturating_abs()));
            match reported {
                Some(speed)
                    if (speed - wanted_rad_s).abs() <= SPOOL_UP_TOLERANCE * wanted_rad_s =>
                {
                    speeds[motor] = speed;
                }
                _ => motors.push(ShortMotor {
                    motor,
                    esc_index: self.config.esc_map.esc_index(motor),
                    reported_rad_s: reported,
                }),
            }
        }
        if motors.is_empty() {
            return Ok(speeds);
        }
        let hint = match self.config.scaling {
            super::CommandScaling::Linear { .. } => {
                "a real ESC takes RawCommand as throttle: calibrate it (rig esc-calibrate) and run with --esc-calibration; check the throttle cap"
            }
            super::CommandScaling::Calibrated { .. } => {
                "the ESCs do not match the calibration: calibrate again (rig esc-calibrate), and check the throttle cap and the propellers"
            }
        };
        Err(SpoolUpError {
            motors,
            wanted_rad_s,
            spool_ms,
            hint,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_ramp_honours_the_slew_limit() {
        let scaling = CommandScaling::Linear {
            max_speed_rad_s: 1000.0,
        };
        // Hover at 70.7 %: the default slew (2000 %/s) ramps in 35 ms, so
        // the 0.5 s floor holds; 50 %/s needs 1.414 s.
        let quick = SpoolUpTiming::new(&scaling, 707.1, &ThrottleLimits::default());
        assert_eq!(quick.ramp_us, SPOOL_UP_RAMP_US);
        assert_eq!(quick.total_us, SPOOL_UP_US);
        let slow = ThrottleLimits {
            cap: 1.0,
            slew_per_s: 0.5,
        };
        let slow = SpoolUpTiming::new(&scaling, 707.1, &slow);
        assert!((1_414_000..1_415_000).contains(&slow.ramp_us), "{slow:?}");
        assert_eq!(slow.total_us, slow.ramp_us + SPOOL_UP_HOLD_US);
        // A cap below hover: the ramp goes to the cap only.
        let capped = ThrottleLimits {
            cap: 0.3,
            slew_per_s: 0.5,
        };
        assert_eq!(
            SpoolUpTiming::new(&scaling, 707.1, &capped).ramp_us,
            600_000
        );
    }

    #[test]
    fn the_ramp_is_linear_then_holds() {
        let plan = SpoolUpPlan {
            start_us: 1_000,
            ramp_us: 500_000,
            end_us: 1_501_000,
            node_up_us: 0,
        };
        assert_eq!(plan.fraction(0), 0.0);
        assert_eq!(plan.fraction(1_000), 0.0);
        assert!((plan.fraction(251_000) - 0.5).abs() < 1e-12);
        assert_eq!(plan.fraction(501_000), 1.0);
        assert_eq!(plan.fraction(1_400_000), 1.0);
    }
}
