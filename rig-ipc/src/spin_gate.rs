//! [`SpinGate`]: whether a lockstep wait may yield-poll before it blocks.
//!
//! Yield-polling (`sched_yield` between polls) is the fastest hand-over on
//! an idle machine: a poll costs about a µs, an event wake-up tens. On a
//! machine whose cores are taken by CPU-bound jobs (a build beside the
//! tests), one `sched_yield` hands the core to such a job for its whole
//! time slice, milliseconds, and the rig, which hands over several times a
//! tick, falls to a few hundred ticks a second. Blocking on the event
//! instead wakes the process ahead of the job (a sleeper is owed CPU).
//!
//! The gate times each yield. One that came back later than
//! [`SLOW_YIELD`] gave the core to another task for a slice; a stray one
//! happens on an idle machine too (the recorder's batch, a host hiccup),
//! but [`SLOW_IN_A_ROW`] of them with no fast one between mean the cores
//! are taken. The waits then block on their event at once for [`BLOCK`],
//! and try yielding again after it: a loaded machine is probed ten times
//! a second, each probe costing at most [`SLOW_IN_A_ROW`] slices.
//!
//! Pure: the caller passes the times in.

use std::cell::Cell;
use std::time::{Duration, Instant};

/// A yield that took longer than this gave the core away for a slice (the
/// scheduler's base slice is 0.75 ms, scaled up with the number of CPUs),
/// while a yield to one of the rig's own processes, which work a few µs a
/// tick, comes back within tens of µs.
pub const SLOW_YIELD: Duration = Duration::from_micros(1000);

/// Slow yields in a row, with no fast one between, that close the gate.
pub const SLOW_IN_A_ROW: u32 = 2;

/// How long the gate stays closed: the waits block at once.
pub const BLOCK: Duration = Duration::from_millis(100);

/// See the module docs. One per process (the shell's), used from its tick
/// thread only.
#[derive(Debug, Default)]
pub struct SpinGate {
    closed_until: Cell<Option<Instant>>,
    slow_in_a_row: Cell<u32>,
}

impl SpinGate {
    /// Whether a wait may yield-poll at `now`.
    pub fn may_spin(&self, now: Instant) -> bool {
        self.closed_until.get().is_none_or(|until| now >= until)
    }

    /// A yield came back at `now` after `took`.
    pub fn yielded(&self, took: Duration, now: Instant) {
        if took <= SLOW_YIELD {
            self.slow_in_a_row.set(0);
            return;
        }
        let slow = self.slow_in_a_row.get() + 1;
        if slow >= SLOW_IN_A_ROW {
            self.closed_until.set(Some(now + BLOCK));
            self.slow_in_a_row.set(0);
        } else {
            self.slow_in_a_row.set(slow);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const SLOW: Duration = Duration::from_micros(1001);
    const FAST: Duration = Duration::from_micros(20);

    #[test]
    fn slow_yields_in_a_row_close_the_gate_for_the_block_then_it_opens() {
        let gate = SpinGate::default();
        let start = Instant::now();
        assert!(gate.may_spin(start));
        for _ in 1..SLOW_IN_A_ROW {
            gate.yielded(SLOW, start);
            assert!(gate.may_spin(start), "one slow yield too few");
        }
        gate.yielded(SLOW, start);
        assert!(!gate.may_spin(start));
        assert!(!gate.may_spin(start + BLOCK - Duration::from_micros(1)));
        assert!(gate.may_spin(start + BLOCK));
        // The count started over: the next probe needs as many again.
        let later = start + BLOCK;
        for _ in 1..SLOW_IN_A_ROW {
            gate.yielded(SLOW, later);
            assert!(gate.may_spin(later));
        }
        gate.yielded(SLOW, later);
        assert!(!gate.may_spin(later));
    }

    #[test]
    fn a_fast_yield_between_slow_ones_keeps_the_gate_open() {
        let gate = SpinGate::default();
        let now = Instant::now();
        for _ in 0..10 {
            for _ in 1..SLOW_IN_A_ROW {
                gate.yielded(SLOW, now);
            }
            gate.yielded(FAST, now);
        }
        assert!(gate.may_spin(now));
        // A yield exactly at the threshold is not slow.
        for _ in 0..SLOW_IN_A_ROW {
            gate.yielded(SLOW_YIELD, now);
        }
        assert!(gate.may_spin(now));
    }
}
