//! The stop sequence, the same on every way out of a run: zero throttle for
//! at least [`ZERO_HOLD_US`], then disarm.
//!
//! Why both: a single zero frame can be lost (bus-off, a full queue), and
//! an ESC that merely stops hearing commands only stops after its own
//! command timeout (AP_Periph: 200 ms) and stays armed, ready to spin on
//! the next stray command. Zeros at the run's command rate for longer than
//! that timeout stop the motor whatever the ESC's timeout is; then
//! `ArmingStatus` DISARMED and `SafetyState` SAFETY_ON, repeated
//! [`DISARM_REPEATS`] times, keep its outputs off until it is armed again.
//!
//! Pure: the shell passes the time in and sends what it is told.

/// Zero throttle lasts at least this long as an observer on the bus sees
/// it, µs (longer than AP_Periph's 200 ms command timeout).
pub const MIN_ZERO_US: u64 = 300_000;
/// Zero throttle is commanded this long on the bridge's clock, µs: the
/// minimum plus 20 ms, because the time a frame takes from the bridge's
/// clock reading to the bus varies (by about a millisecond in the emulated
/// VM), and the first zero may be the slower one.
pub const ZERO_HOLD_US: u64 = MIN_ZERO_US + 20_000;
/// Zero commands go out at the run's command rate, every this many µs.
pub const ZERO_PERIOD_US: u64 = 1_000;
/// ArmingStatus DISARMED and SafetyState SAFETY_ON are sent this many times.
pub const DISARM_REPEATS: u32 = 3;
/// Between two disarm repeats, µs.
pub const DISARM_PERIOD_US: u64 = 10_000;
/// The whole sequence's length when every step is on time, µs (what the
/// launcher adds to a stopped bridge's grace period).
pub const STOP_SEQUENCE_US: u64 = ZERO_HOLD_US + DISARM_REPEATS as u64 * DISARM_PERIOD_US;

/// What to send now.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum StopStep {
    /// An all-zero RawCommand; come back at `next_us`.
    Zero {
        /// When the next step is due, µs on the caller's clock.
        next_us: u64,
    },
    /// ArmingStatus DISARMED and SafetyState SAFETY_ON; come back at
    /// `next_us`.
    Disarm {
        /// When the next step is due, µs on the caller's clock.
        next_us: u64,
    },
    /// The sequence is over: send nothing more.
    Done,
}

/// Where the stop sequence is.
#[derive(Clone, Copy, Debug, Default)]
pub struct StopSequence {
    started_us: Option<u64>,
    /// The zero hold is complete: a zero went out at or after
    /// `started + ZERO_HOLD_US`.
    held: bool,
    disarms_sent: u32,
}

impl StopSequence {
    /// The step due at `now_us` (a monotonic clock, µs). The first call
    /// starts the sequence. A late call never bursts: it sends one step and
    /// schedules the next from now.
    pub fn step(&mut self, now_us: u64) -> StopStep {
        let started_us = *self.started_us.get_or_insert(now_us);
        if !self.held {
            // The zero sent now covers the hold up to now.
            if now_us.saturating_sub(started_us) >= ZERO_HOLD_US {
                self.held = true;
            }
            return StopStep::Zero {
                next_us: now_us + ZERO_PERIOD_US,
            };
        }
        if self.disarms_sent < DISARM_REPEATS {
            self.disarms_sent += 1;
            return StopStep::Disarm {
                next_us: now_us + DISARM_PERIOD_US,
            };
        }
        StopStep::Done
    }

    /// True once the sequence has started.
    pub fn started(&self) -> bool {
        self.started_us.is_some()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Runs the sequence on time from `start_us`, with each step `late_us`
    /// late; returns the steps with their times.
    fn run(start_us: u64, late_us: u64) -> Vec<(u64, StopStep)> {
        let mut sequence = StopSequence::default();
        let mut now = start_us;
        let mut steps = Vec::new();
        loop {
            let step = sequence.step(now);
            steps.push((now, step));
            now = match step {
                StopStep::Zero { next_us } | StopStep::Disarm { next_us } => next_us + late_us,
                StopStep::Done => return steps,
            };
            assert!(steps.len() < 10_000, "the sequence never ends");
        }
    }

    fn check(steps: &[(u64, StopStep)], start_us: u64) {
        let zeros: Vec<u64> = steps
            .iter()
            .filter(|(_, step)| matches!(step, StopStep::Zero { .. }))
            .map(|(at, _)| *at)
            .collect();
        let disarms: Vec<u64> = steps
            .iter()
            .filter(|(_, step)| matches!(step, StopStep::Disarm { .. }))
            .map(|(at, _)| *at)
            .collect();
        // Zeros first, from the start, covering the hold.
        assert_eq!(zeros[0], start_us);
        assert!(zeros.last().unwrap() - start_us >= ZERO_HOLD_US);
        // Then the disarms, after every zero.
        assert_eq!(disarms.len(), DISARM_REPEATS as usize);
        assert!(disarms[0] > *zeros.last().unwrap());
        assert!(matches!(steps.last(), Some((_, StopStep::Done))));
        let kinds: Vec<bool> = steps
            .iter()
            .map(|(_, step)| matches!(step, StopStep::Zero { .. }))
            .collect();
        assert!(
            kinds.windows(2).all(|pair| pair[0] || !pair[1]),
            "zero after disarm"
        );
    }

    #[test]
    fn on_time_it_holds_zero_320_ms_at_1_khz_then_disarms_three_times() {
        let steps = run(5_000_000, 0);
        check(&steps, 5_000_000);
        let zeros = steps
            .iter()
            .filter(|(_, step)| matches!(step, StopStep::Zero { .. }))
            .count() as u64;
        assert_eq!(zeros, ZERO_HOLD_US / ZERO_PERIOD_US + 1);
        let (end, _) = steps.last().unwrap();
        assert_eq!(end - 5_000_000, STOP_SEQUENCE_US + ZERO_PERIOD_US);
    }

    #[test]
    fn late_steps_still_hold_zero_for_the_whole_time_and_never_burst() {
        for late_us in [1, 999, 4_000, 120_000, 400_000] {
            let steps = run(0, late_us);
            check(&steps, 0);
            for pair in steps.windows(2) {
                assert!(pair[1].0 > pair[0].0, "two steps at one time");
            }
        }
    }
}
