//! The overrun policy: what a deadline miss leads to ([`OverrunAction`]:
//! count, warn, or halt after N misses) and [`DeadlineMonitor`], which
//! applies it after a start-up grace window. Kept apart from the clock and the
//! histograms because it is policy, configured per scenario, not measurement.

use serde::{Deserialize, Serialize};

/// What a [`DeadlineMonitor`] does about deadline misses after the grace
/// window. Every policy counts every miss.
///
/// Serde representation: a table tagged by `kind` (snake_case), e.g. in TOML
///
/// ```toml
/// overrun = { kind = "count" }
/// overrun = { kind = "warn" }
/// overrun = { kind = "halt_after", misses = 5 }
/// ```
///
/// Unknown kinds or fields and `misses = 0` are rejected. The default is
/// [`OverrunAction::Warn`].
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(try_from = "OverrunActionRepr", into = "OverrunActionRepr")]
pub enum OverrunAction {
    /// Only count misses.
    Count,
    /// Count, and warn on the 1st, 2nd, 4th, 8th, … miss.
    #[default]
    Warn,
    /// Count, warn like [`OverrunAction::Warn`], and halt when this many
    /// misses have been counted (0 behaves like 1).
    HaltAfter(u64),
}

/// The wire form of [`OverrunAction`].
#[derive(Clone, Copy, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
enum OverrunActionRepr {
    // Empty struct variants rather than unit variants: serde ignores extra
    // fields on internally tagged unit variants even with
    // `deny_unknown_fields`, and `{ kind = "warn", misses = 3 }` must be an
    // error, not a silently ignored limit.
    Count {},
    Warn {},
    HaltAfter { misses: u64 },
}

/// Why an [`OverrunActionRepr`] is not an [`OverrunAction`] (serde reports
/// it as the deserialisation error).
#[derive(Debug, thiserror::Error)]
enum InvalidOverrunAction {
    /// `halt_after` with `misses = 0`.
    #[error("halt_after: misses must be at least 1")]
    HaltAfterZero,
}

impl TryFrom<OverrunActionRepr> for OverrunAction {
    type Error = InvalidOverrunAction;

    fn try_from(repr: OverrunActionRepr) -> Result<Self, Self::Error> {
        match repr {
            OverrunActionRepr::Count {} => Ok(Self::Count),
            OverrunActionRepr::Warn {} => Ok(Self::Warn),
            OverrunActionRepr::HaltAfter { misses: 0 } => Err(InvalidOverrunAction::HaltAfterZero),
            OverrunActionRepr::HaltAfter { misses } => Ok(Self::HaltAfter(misses)),
        }
    }
}

impl From<OverrunAction> for OverrunActionRepr {
    fn from(action: OverrunAction) -> Self {
        match action {
            OverrunAction::Count => Self::Count {},
            OverrunAction::Warn => Self::Warn {},
            OverrunAction::HaltAfter(misses) => Self::HaltAfter { misses },
        }
    }
}

/// What the loop should do after [`DeadlineMonitor::record`].
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum MonitorVerdict {
    /// Nothing to report.
    Ok,
    /// Report this miss: `misses` counted so far (after grace), the latest at
    /// `tick`.
    Warn {
        /// The tick that missed.
        tick: u64,
        /// Misses counted after the grace window, including this one.
        misses: u64,
    },
    /// Stop the run: the [`OverrunAction::HaltAfter`] limit is reached.
    Halt {
        /// The tick that missed.
        tick: u64,
        /// Misses counted after the grace window, including this one.
        misses: u64,
    },
}

/// Counts deadline misses and applies an [`OverrunAction`], ignoring misses
/// in the ticks `0..grace_ticks` (counted separately as grace misses).
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct DeadlineMonitor {
    action: OverrunAction,
    grace_ticks: u64,
    misses: u64,
    grace_misses: u64,
}

impl DeadlineMonitor {
    /// A monitor applying `action` to misses of ticks `≥ grace_ticks`.
    pub fn new(action: OverrunAction, grace_ticks: u64) -> Self {
        Self {
            action,
            grace_ticks,
            misses: 0,
            grace_misses: 0,
        }
    }

    /// The policy.
    pub fn action(&self) -> OverrunAction {
        self.action
    }

    /// Length of the start-up grace window (ticks).
    pub fn grace_ticks(&self) -> u64 {
        self.grace_ticks
    }

    /// Records whether `tick` missed its deadline.
    ///
    /// A miss with `tick < grace_ticks` only increments
    /// [`grace_misses`](Self::grace_misses) and returns `Ok`. Otherwise it is
    /// counted; [`Halt`](MonitorVerdict::Halt) when the policy's limit is
    /// reached (and on every miss after it), else
    /// [`Warn`](MonitorVerdict::Warn) on the 1st, 2nd, 4th, 8th, … miss under
    /// `Warn`/`HaltAfter`, else `Ok`. A tick that did not miss returns `Ok`.
    pub fn record(&mut self, tick: u64, missed: bool) -> MonitorVerdict {
        if !missed {
            return MonitorVerdict::Ok;
        }
        if tick < self.grace_ticks {
            self.grace_misses = self.grace_misses.saturating_add(1);
            return MonitorVerdict::Ok;
        }
        self.misses = self.misses.saturating_add(1);
        let misses = self.misses;
        let warn = MonitorVerdict::Warn { tick, misses };
        match self.action {
            OverrunAction::Count => MonitorVerdict::Ok,
            OverrunAction::HaltAfter(limit) if misses >= limit.max(1) => {
                MonitorVerdict::Halt { tick, misses }
            }
            OverrunAction::Warn | OverrunAction::HaltAfter(_) if misses.is_power_of_two() => warn,
            OverrunAction::Warn | OverrunAction::HaltAfter(_) => MonitorVerdict::Ok,
        }
    }

    /// Misses counted after the grace window.
    pub fn misses(&self) -> u64 {
        self.misses
    }

    /// Misses inside the grace window.
    pub fn grace_misses(&self) -> u64 {
        self.grace_misses
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn grace_misses_never_warn_or_halt() {
        let mut m = DeadlineMonitor::new(OverrunAction::HaltAfter(1), 10);
        for tick in 0..10 {
            assert_eq!(m.record(tick, true), MonitorVerdict::Ok, "tick {tick}");
        }
        assert_eq!((m.misses(), m.grace_misses()), (0, 10));
        assert_eq!(m.record(10, false), MonitorVerdict::Ok);
        assert_eq!(
            m.record(11, true),
            MonitorVerdict::Halt {
                tick: 11,
                misses: 1
            }
        );
        assert_eq!((m.misses(), m.grace_misses()), (1, 10));
    }

    #[test]
    fn halt_after_n_misses_warning_on_powers_of_two_before() {
        let mut m = DeadlineMonitor::new(OverrunAction::HaltAfter(5), 0);
        let verdicts: Vec<_> = (0..5).map(|tick| m.record(tick * 2, true)).collect();
        assert_eq!(
            verdicts,
            [
                MonitorVerdict::Warn { tick: 0, misses: 1 },
                MonitorVerdict::Warn { tick: 2, misses: 2 },
                MonitorVerdict::Ok,
                MonitorVerdict::Warn { tick: 6, misses: 4 },
                MonitorVerdict::Halt { tick: 8, misses: 5 },
            ]
        );
        assert_eq!(m.record(9, false), MonitorVerdict::Ok);
        assert_eq!(
            m.record(10, true),
            MonitorVerdict::Halt {
                tick: 10,
                misses: 6
            }
        );
    }

    #[test]
    fn halt_after_zero_behaves_like_one() {
        let mut m = DeadlineMonitor::new(OverrunAction::HaltAfter(0), 0);
        assert_eq!(m.record(3, false), MonitorVerdict::Ok);
        assert_eq!(
            m.record(4, true),
            MonitorVerdict::Halt { tick: 4, misses: 1 }
        );
    }

    #[test]
    fn warn_only_at_powers_of_two() {
        let mut m = DeadlineMonitor::new(OverrunAction::Warn, 3);
        let mut warned_at = Vec::new();
        for tick in 0..200 {
            // every other tick misses, including in the grace window
            if let MonitorVerdict::Warn { misses, .. } = m.record(tick, tick % 2 == 0) {
                warned_at.push(misses);
            }
        }
        assert_eq!(warned_at, [1, 2, 4, 8, 16, 32, 64]);
        assert_eq!((m.misses(), m.grace_misses()), (98, 2));
    }

    #[test]
    fn count_never_warns_or_halts() {
        let mut m = DeadlineMonitor::new(OverrunAction::Count, 0);
        for tick in 0..100 {
            assert_eq!(m.record(tick, true), MonitorVerdict::Ok);
        }
        assert_eq!(m.misses(), 100);
    }

    #[derive(Debug, Deserialize, Serialize, PartialEq)]
    struct Policy {
        overrun: OverrunAction,
    }

    #[test]
    fn overrun_action_toml_representation() {
        let parse = |s: &str| toml::from_str::<Policy>(s).map(|p| p.overrun);
        assert_eq!(
            parse(r#"overrun = { kind = "halt_after", misses = 5 }"#).ok(),
            Some(OverrunAction::HaltAfter(5))
        );
        assert_eq!(
            parse(r#"overrun = { kind = "warn" }"#).ok(),
            Some(OverrunAction::Warn)
        );
        assert_eq!(
            parse("[overrun]\nkind = \"count\"\n").ok(),
            Some(OverrunAction::Count)
        );
        for bad in [
            r#"overrun = { kind = "halt_after", misses = 0 }"#,
            r#"overrun = { kind = "halt_after" }"#,
            r#"overrun = { kind = "halt" }"#,
            r#"overrun = { kind = "warn", misses = 3 }"#,
            r#"overrun = "warn""#,
        ] {
            assert!(parse(bad).is_err(), "accepted {bad}");
        }
        for action in [
            OverrunAction::Count,
            OverrunAction::Warn,
            OverrunAction::HaltAfter(7),
        ] {
            let text = toml::to_string(&Policy { overrun: action }).unwrap();
            assert_eq!(parse(&text).ok(), Some(action), "round trip of {text}");
        }
        let text = toml::to_string(&Policy {
            overrun: OverrunAction::HaltAfter(7),
        })
        .unwrap();
        assert!(text.contains(r#"kind = "halt_after""#), "{text}");
        assert!(text.contains("misses = 7"), "{text}");
    }
}
