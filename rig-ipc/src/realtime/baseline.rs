//! [`timer_baseline`]: an empty loop paced exactly like the plant, the floor
//! under every rig timing figure. `rig bench` runs it so that a user can
//! qualify a bench machine: what `cyclictest` measures, with the rig's own
//! pacing. It uses the pacing and the histograms but is no part of a process
//! loop.

use serde::Serialize;

use super::histogram::{LatencyHistogram, LatencySummary};
use super::pacing::{Pacer, RealtimeError, spin_to_release, try_monotonic_now_ns};

/// What the machine itself allows: an empty loop paced exactly like the
/// plant (see [`timer_baseline`]), the floor under every rig figure.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct TimerBaseline {
    /// Ticks paced.
    pub ticks: u64,
    /// Ticks the loop reached only after the next release: a deadline miss
    /// of a loop that does no work at all.
    pub misses: u64,
    /// Release lateness, after the spin to the release (what the plant's
    /// lateness is).
    pub lateness: LatencySummary,
    /// How late `clock_nanosleep` itself woke (against release − margin).
    pub timer_wakeup: LatencySummary,
}

/// Paces `ticks` empty ticks on `period_ns` the way the plant does (sleep
/// until `margin_ns` before each release with `clock_nanosleep(TIMER_ABSTIME)`,
/// spin to it) and measures the lateness: what `cyclictest` measures, with
/// the rig's own pacing, so a user can qualify a bench machine. The calling
/// thread's scheduling (SCHED_FIFO or not) is what is measured.
///
/// # Errors
/// The clock cannot be read or the sleep fails ([`Pacer::wait_until_release`]).
pub fn timer_baseline(
    ticks: u64,
    period_ns: u64,
    margin_ns: u64,
) -> Result<TimerBaseline, RealtimeError> {
    let start_ns = try_monotonic_now_ns()?.saturating_add(period_ns);
    let pacer = Pacer::new(start_ns, period_ns);
    let early = Pacer::new(start_ns.saturating_sub(margin_ns), period_ns);
    let (mut lateness, mut timer_wakeup) = (LatencyHistogram::new(), LatencyHistogram::new());
    let mut misses = 0;
    for tick in 0..ticks {
        let (timer, release) = spin_to_release(&early, &pacer, tick)?;
        timer_wakeup.record(timer.lateness_ns);
        lateness.record(release.lateness_ns);
        if release.lateness_ns >= period_ns {
            misses += 1;
        }
    }
    Ok(TimerBaseline {
        ticks,
        misses,
        lateness: lateness.summary(),
        timer_wakeup: timer_wakeup.summary(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::realtime::monotonic_now_ns;

    #[test]
    fn timer_baseline_paces_every_tick_on_absolute_releases() {
        let started_ns = monotonic_now_ns();
        let baseline = timer_baseline(200, 1_000_000, 200_000).unwrap();
        let elapsed_ns = monotonic_now_ns() - started_ns;
        assert_eq!(baseline.ticks, 200);
        assert_eq!(baseline.lateness.count, 200);
        assert_eq!(baseline.timer_wakeup.count, 200);
        // Tick 199 is released 200 periods after the call (tick 0 one period
        // in): however fast the machine, the loop cannot end sooner.
        assert!(elapsed_ns >= 200 * 1_000_000, "{elapsed_ns} ns");
    }
}
