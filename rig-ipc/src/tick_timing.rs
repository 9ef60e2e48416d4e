//! Per-process timing of the tick loop: releases, execution times, deadline
//! misses under the overrun policy, and the steady-state allocation count,
//! summarised into the wire's [`TimingReport`].

use rig_msgs::{LatencyReport, ProcessRole, TimingReport};

use crate::handover::RunPlan;
use crate::pacing::Pacing;
use crate::process::ProcessError;
use crate::realtime::{self, MonitorVerdict, Release, TimingStats, TimingSummary};

/// Per-process timing of the tick loop.
///
/// Releases come from the run's [`Pacing`]. Execution: from having the
/// input to handing the output to IPC (relays; the plant: to the end of its
/// integration step). A tick done later than the pacing's deadline after
/// its release is a miss (lockstep has none).
pub struct ProcessTiming {
    role: ProcessRole,
    deadline_ns: u64,
    stats: TimingStats,
    first_miss_tick: Option<u64>,
    /// Process allocation count at tick [`ALLOCATION_WARMUP_TICKS`] (steady
    /// state begins there: connections made, caches warm).
    allocations_at_warmup: Option<u64>,
}

/// Allocations are counted from this tick on.
pub const ALLOCATION_WARMUP_TICKS: u64 = 100;

impl ProcessTiming {
    /// The timing of `role`'s loop, paced by `pacing`.
    pub fn new(run: &RunPlan, pacing: &impl Pacing, role: ProcessRole) -> Self {
        Self {
            role,
            deadline_ns: pacing.deadline_ns(),
            stats: TimingStats::new(run.overrun(), run.grace_ticks),
            first_miss_tick: None,
            allocations_at_warmup: None,
        }
    }

    /// Records a finished tick and applies the overrun policy.
    pub fn record(
        &mut self,
        tick: u64,
        release: &Release,
        done_ns: u64,
    ) -> Result<(), ProcessError> {
        if self.allocations_at_warmup.is_none() && tick + 1 >= ALLOCATION_WARMUP_TICKS {
            self.allocations_at_warmup = Some(crate::alloc::allocations());
            crate::alloc::trace_from_now();
        }
        let period_ns = self.deadline_ns;
        if done_ns > release.release_ns.saturating_add(period_ns) {
            self.first_miss_tick.get_or_insert(tick);
        }
        match self.stats.record_tick(tick, release, done_ns, period_ns) {
            MonitorVerdict::Ok => Ok(()),
            MonitorVerdict::Warn { tick, misses } => {
                eprintln!(
                    "{}: warning: deadline missed at tick {tick} ({misses} misses so far)",
                    self.role.name()
                );
                Ok(())
            }
            MonitorVerdict::Halt { tick, misses } => {
                Err(ProcessError::DeadlineMisses { tick, misses })
            }
        }
    }

    /// Ticks `from..to` were skipped (realtime catch-up): each is a miss.
    pub fn skipped(&mut self, from: u64, to: u64) -> Result<(), ProcessError> {
        if from < to {
            self.first_miss_tick.get_or_insert(from);
        }
        for tick in from..to {
            if let MonitorVerdict::Halt { tick, misses } = self.stats.deadline.record(tick, true) {
                return Err(ProcessError::DeadlineMisses { tick, misses });
            }
        }
        Ok(())
    }

    /// The wire report of the run so far, including the allocations made in
    /// steady state, i.e. after tick [`ALLOCATION_WARMUP_TICKS`] (call it
    /// right after the loop, before anything else allocates).
    pub fn report(&self) -> TimingReport {
        let allocations = self
            .allocations_at_warmup
            .map_or(0, |at_warmup| crate::alloc::allocations() - at_warmup);
        crate::alloc::stop_tracing();
        timing_report(&self.stats.summary(), self.first_miss_tick, allocations)
    }
}

fn latency_report(summary: &realtime::LatencySummary) -> LatencyReport {
    LatencyReport {
        p50_us: summary.p50_us,
        p99_us: summary.p99_us,
        p999_us: summary.p999_us,
        max_us: summary.max_us,
        mean_us: summary.mean_us,
    }
}

/// Wire form of a timing summary.
pub fn timing_report(
    summary: &TimingSummary,
    first_miss_tick: Option<u64>,
    loop_allocations: u64,
) -> TimingReport {
    TimingReport {
        loop_allocations,
        ticks: summary.ticks,
        misses: summary.misses,
        grace_misses: summary.grace_misses,
        first_miss_tick: first_miss_tick.unwrap_or(u64::MAX),
        lateness: latency_report(&summary.lateness),
        execution: latency_report(&summary.execution),
    }
}
