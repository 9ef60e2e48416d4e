//! [`TimingStats`]: one process's per-tick record of a realtime run.
//! Release lateness and execution time are measured separately, each into
//! its own histogram, and the deadline policy judges the tick;
//! [`TimingSummary`] is what the run summary reports.
//! [`TimingStats::record_tick`] is the one call a tick loop makes per tick to
//! account for its timing, and it does not allocate.

use serde::{Deserialize, Serialize};

use super::deadline::{DeadlineMonitor, MonitorVerdict, OverrunAction};
use super::histogram::{LatencyHistogram, LatencySummary};
use super::pacing::Release;

/// Per-process timing of a real-time loop: release lateness and execution
/// time histograms plus the deadline policy.
///
/// Every tick, including those in the grace window, goes into both
/// histograms; the grace window only affects the miss policy.
#[derive(Clone, Debug)]
pub struct TimingStats {
    /// Release lateness per tick (wake − release, ns).
    pub lateness: LatencyHistogram,
    /// Execution time per tick (work done − wake, ns).
    pub execution: LatencyHistogram,
    /// Deadline misses and the overrun policy.
    pub deadline: DeadlineMonitor,
}

impl TimingStats {
    /// Empty statistics with the given overrun policy and grace window.
    pub fn new(action: OverrunAction, grace_ticks: u64) -> Self {
        Self {
            lateness: LatencyHistogram::new(),
            execution: LatencyHistogram::new(),
            deadline: DeadlineMonitor::new(action, grace_ticks),
        }
    }

    /// Records one tick: `release` as returned by
    /// [`Pacer::wait_until_release`](super::Pacer::wait_until_release),
    /// `done_ns` when its work finished (`CLOCK_MONOTONIC`), `period_ns` the
    /// tick period. Execution time is
    /// `done_ns − woke_ns` (0 if `done_ns` is earlier); the tick missed its
    /// deadline if `done_ns > release_ns + period_ns`. No allocation.
    pub fn record_tick(
        &mut self,
        tick: u64,
        release: &Release,
        done_ns: u64,
        period_ns: u64,
    ) -> MonitorVerdict {
        self.lateness.record(release.lateness_ns);
        self.execution
            .record(done_ns.saturating_sub(release.woke_ns));
        let missed = done_ns > release.release_ns.saturating_add(period_ns);
        self.deadline.record(tick, missed)
    }

    /// The run summary.
    pub fn summary(&self) -> TimingSummary {
        TimingSummary {
            ticks: self.lateness.count(),
            lateness: self.lateness.summary(),
            execution: self.execution.summary(),
            misses: self.deadline.misses(),
            grace_misses: self.deadline.grace_misses(),
            overrun: self.deadline.action(),
            grace_ticks: self.deadline.grace_ticks(),
        }
    }
}

/// Timing summary of one process's run, for the run summary file.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct TimingSummary {
    /// Ticks recorded.
    pub ticks: u64,
    /// Release lateness (wake − release).
    pub lateness: LatencySummary,
    /// Execution time (done − wake).
    pub execution: LatencySummary,
    /// Deadline misses after the grace window.
    pub misses: u64,
    /// Deadline misses inside the grace window.
    pub grace_misses: u64,
    /// The overrun policy the run used.
    pub overrun: OverrunAction,
    /// The grace window the run used (ticks).
    pub grace_ticks: u64,
}

#[cfg(test)]
mod tests {
    use super::*;

    const US: u64 = 1_000;
    const MS: u64 = 1_000_000;

    #[test]
    fn timing_stats_split_lateness_execution_and_misses() {
        let period = MS;
        let mut stats = TimingStats::new(OverrunAction::HaltAfter(2), 1);
        let release = |tick: u64, lateness: u64| Release {
            release_ns: tick * period,
            woke_ns: tick * period + lateness,
            lateness_ns: lateness,
        };
        // tick 0: in grace, finishes 1.5 ms after release → grace miss
        let r0 = release(0, 200 * US);
        assert_eq!(
            stats.record_tick(0, &r0, 1_500 * US, period),
            MonitorVerdict::Ok
        );
        // tick 1: done exactly at the next release → not a miss
        let r1 = release(1, 100 * US);
        assert_eq!(
            stats.record_tick(1, &r1, 2 * MS, period),
            MonitorVerdict::Ok
        );
        // tick 2: 1 ns past the next release → miss 1 (warn)
        let r2 = release(2, 0);
        assert_eq!(
            stats.record_tick(2, &r2, 3 * MS + 1, period),
            MonitorVerdict::Warn { tick: 2, misses: 1 }
        );
        // tick 3: woke 1.2 ms late, tiny work → miss 2 (halt)
        let r3 = release(3, 1_200 * US);
        assert_eq!(
            stats.record_tick(3, &r3, 3 * MS + 1_210 * US, period),
            MonitorVerdict::Halt { tick: 3, misses: 2 }
        );
        assert_eq!(stats.execution.max_ns(), 1_300 * US);
        assert_eq!(stats.lateness.max_ns(), 1_200 * US);
        let s = stats.summary();
        assert_eq!(s.ticks, 4);
        assert_eq!((s.misses, s.grace_misses), (2, 1));
        assert_eq!(s.overrun, OverrunAction::HaltAfter(2));
        assert_eq!(s.grace_ticks, 1);
        assert_eq!(s.lateness.count, 4);
        assert_eq!(s.lateness.max_us, 1200.0);
        assert_eq!(s.execution.p50_us, 900.0); // 1300, 900, 1000.001, 10 µs
        assert_eq!(s.execution.max_us, 1300.0);
    }

    #[test]
    fn execution_saturates_when_done_precedes_wake() {
        let mut stats = TimingStats::new(OverrunAction::Count, 0);
        let r = Release {
            release_ns: 10,
            woke_ns: 20,
            lateness_ns: 10,
        };
        assert_eq!(stats.record_tick(0, &r, 15, 1), MonitorVerdict::Ok);
        assert_eq!(stats.execution.max_ns(), 0);
        assert_eq!(stats.deadline.misses(), 1, "15 > 10 + 1 is a miss");
    }
}
