//! The throttle limits every RawCommand passes through on its way to real
//! (or emulated) ESCs: a cap on the throttle and a limit on how fast it may
//! change.
//!
//! Both are in fractions of full-scale throttle (RawCommand 8191), the unit
//! a DroneCAN ESC understands. The slew limit is per second of simulated
//! time (per tick, in the core), so a lockstep run is the same whatever the
//! host's speed. Zero is exempt from the slew limit: stopping is never
//! delayed.

use serde::{Deserialize, Serialize};

use crate::sim::RAW_COMMAND_MAX;

/// Default throttle cap, fraction of full scale: none beyond full scale, so
/// a flight has all the authority the plant model assumes. Lower it for a
/// first bench try.
pub const DEFAULT_THROTTLE_CAP: f64 = 1.0;
/// Default slew limit, full scale per second: 0 → 100 % in 50 ms, about a
/// propeller's own spin-up time, so it changes little of what a motor does
/// while a controller's step command never reaches the ESC as a step.
pub const DEFAULT_THROTTLE_SLEW_PER_S: f64 = 20.0;
/// Largest slew limit accepted, full scale per second: 100 % per 1 ms tick,
/// which never binds (for comparing with a run that has no limit).
pub const MAX_THROTTLE_SLEW_PER_S: f64 = 1000.0;

/// The throttle limits, as configured.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ThrottleLimits {
    /// Highest throttle sent, fraction of full scale, (0, 1].
    pub cap: f64,
    /// Fastest change of throttle, full scale per second, (0, 1000].
    pub slew_per_s: f64,
}

impl Default for ThrottleLimits {
    fn default() -> Self {
        Self {
            cap: DEFAULT_THROTTLE_CAP,
            slew_per_s: DEFAULT_THROTTLE_SLEW_PER_S,
        }
    }
}

/// Why throttle limits were refused.
#[derive(Clone, Copy, Debug, PartialEq, thiserror::Error)]
pub enum ThrottleLimitsError {
    /// A cap outside (0, 1] (or not a number).
    #[error("a throttle cap of {:.1} % is outside (0, 100] %", .0 * 100.0)]
    Cap(f64),
    /// A slew limit outside (0, 1000] full scale per second.
    #[error(
        "a throttle slew limit of {:.0} %/s is outside (0, {:.0}] %/s",
        .0 * 100.0,
        MAX_THROTTLE_SLEW_PER_S * 100.0
    )]
    Slew(f64),
}

impl ThrottleLimits {
    /// Checks both limits.
    pub fn validate(&self) -> Result<(), ThrottleLimitsError> {
        if !(self.cap.is_finite() && self.cap > 0.0 && self.cap <= 1.0) {
            return Err(ThrottleLimitsError::Cap(self.cap));
        }
        if !(self.slew_per_s.is_finite()
            && self.slew_per_s > 0.0
            && self.slew_per_s <= MAX_THROTTLE_SLEW_PER_S)
        {
            return Err(ThrottleLimitsError::Slew(self.slew_per_s));
        }
        Ok(())
    }
}

/// The limits applied to one ESC's RawCommand values, tick by tick.
#[derive(Clone, Copy, Debug)]
pub struct Limiter {
    cap_raw: i16,
    step_raw: i16,
    last_raw: i16,
}

impl Limiter {
    /// A limiter for ticks of `dt_s`, whose ESC was last commanded
    /// `initial_raw` (the throttle the motor spins at when the run starts).
    pub fn new(limits: &ThrottleLimits, dt_s: f64, initial_raw: i16) -> Self {
        let full = f64::from(RAW_COMMAND_MAX);
        let cap_raw = (limits.cap * full).round().clamp(1.0, full) as i16;
        // At least one count per tick, so a tiny limit still moves.
        let step_raw = (limits.slew_per_s * dt_s * full).round().clamp(1.0, full) as i16;
        Self {
            cap_raw,
            step_raw,
            last_raw: initial_raw.clamp(0, cap_raw),
        }
    }

    /// The value to send for `wanted_raw`: capped, then at most one slew
    /// step from the last value sent; zero passes at once.
    pub fn apply(&mut self, wanted_raw: i16) -> i16 {
        let capped = wanted_raw.clamp(0, self.cap_raw);
        let sent = if capped == 0 {
            0
        } else {
            capped.clamp(
                self.last_raw.saturating_sub(self.step_raw),
                self.last_raw.saturating_add(self.step_raw),
            )
        };
        self.last_raw = sent;
        sent
    }

    /// The highest value this limiter sends.
    pub fn cap_raw(&self) -> i16 {
        self.cap_raw
    }

    /// The largest change between two ticks (zero excepted).
    pub fn step_raw(&self) -> i16 {
        self.step_raw
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const DT_S: f64 = 0.001;

    #[test]
    fn defaults_are_valid_and_out_of_range_limits_are_named() {
        assert_eq!(ThrottleLimits::default().validate(), Ok(()));
        for cap in [0.0, -0.1, 1.01, f64::NAN, f64::INFINITY] {
            let limits = ThrottleLimits {
                cap,
                ..Default::default()
            };
            assert!(matches!(
                limits.validate(),
                Err(ThrottleLimitsError::Cap(_))
            ));
        }
        for slew_per_s in [0.0, -1.0, 1000.5, f64::NAN] {
            let limits = ThrottleLimits {
                slew_per_s,
                ..Default::default()
            };
            assert!(matches!(
                limits.validate(),
                Err(ThrottleLimitsError::Slew(_))
            ));
        }
        let message = ThrottleLimitsError::Cap(1.5).to_string();
        assert!(
            message.contains("150.0 %") && message.contains("(0, 100]"),
            "{message}"
        );
    }

    #[test]
    fn a_step_is_ramped_at_the_slew_rate_and_held_below_the_cap() {
        let limits = ThrottleLimits {
            cap: 0.5,
            slew_per_s: 10.0,
        };
        let mut limiter = Limiter::new(&limits, DT_S, 0);
        let step = limiter.step_raw();
        assert_eq!(step, (10.0 * DT_S * 8191.0_f64).round() as i16);
        assert_eq!(limiter.cap_raw(), 4096);
        let mut previous = 0i16;
        let mut ticks_to_cap = 0;
        for tick in 1..=200 {
            let sent = limiter.apply(RAW_COMMAND_MAX);
            assert!(sent <= 4096);
            assert!(sent - previous <= step, "tick {tick}: {previous} → {sent}");
            if sent == 4096 && ticks_to_cap == 0 {
                ticks_to_cap = tick;
            }
            previous = sent;
        }
        // 4096 counts at `step` per tick.
        assert_eq!(ticks_to_cap, (4096 + step - 1) / step);
    }

    #[test]
    fn zero_is_never_delayed_and_the_way_down_is_slewed_too() {
        let mut limiter = Limiter::new(&ThrottleLimits::default(), DT_S, 6000);
        let step = limiter.step_raw();
        assert_eq!(limiter.apply(1000), 6000 - step);
        assert_eq!(limiter.apply(0), 0);
        // From zero back up: one step at a time.
        assert_eq!(limiter.apply(6000), step);
    }

    #[test]
    fn the_largest_slew_limit_never_binds() {
        let limits = ThrottleLimits {
            cap: 1.0,
            slew_per_s: MAX_THROTTLE_SLEW_PER_S,
        };
        let mut limiter = Limiter::new(&limits, DT_S, 0);
        for wanted in [8191, 0, 8191, 1, 8191, 4000, 12, 8191] {
            assert_eq!(limiter.apply(wanted), wanted);
        }
        // Negative (reverse) commands are never sent.
        assert_eq!(limiter.apply(-5), 0);
    }
}
