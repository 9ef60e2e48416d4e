//! Real-time pacing, timing statistics and deadline policy for the 1 kHz
//! process loops (Linux only).
//!
//! In "realtime" mode tick `k` of a process is *released* at the absolute
//! time `t0 + k·period` on `CLOCK_MONOTONIC`. This module provides the pieces
//! every process shell needs to run and to judge such a loop:
//!
//! * [`Pacer`] sleeps with `clock_nanosleep(CLOCK_MONOTONIC, TIMER_ABSTIME)`
//!   until the release of a given tick. The release times are computed from
//!   the tick index, never from the previous wake-up, so errors do not add up:
//!   a late wake-up delays that one tick, not every tick after it. A relative
//!   sleep (`sleep(period)`) or a re-armed interval (iceoryx2's
//!   `WaitSet::attach_interval`) starts counting at the wake-up and drifts by
//!   the loop's run time — measured at +8–20 % slow on this class of machine
//!   (`docs/architecture.md`, section Pacing).
//!   Every wait is bounded by construction: it ends at an absolute deadline
//!   the caller chose. When a release is already past, the wait returns at
//!   once, so after an overrun the late ticks run back to back until the loop
//!   has caught up (the tick chain of the rig must not skip ticks); each of
//!   them is still measured and counted.
//! * [`LatencyHistogram`] records nanosecond durations into fixed 1 µs bins
//!   (allocation-free after [`LatencyHistogram::new`], so it can sit inside the
//!   tick loop) and reports p50/p99/p99.9/max/mean.
//! * Two durations are measured *separately* per tick (`docs/architecture.md`,
//!   section Lateness and execution), because they have different causes and
//!   different cures:
//!   - **release lateness** = wake-up − release: the OS (scheduling class,
//!     timer slack, other load) woke us late. A stock kernel without
//!     SCHED_FIFO shows p99 of 1–2.5 ms here; only [`apply`] hygiene or a
//!     PREEMPT_RT kernel helps.
//!   - **execution time** = work done − wake-up: our own work (and IPC waits)
//!     took long. Metrics that only time execution hide the first kind
//!     entirely (horus PR #132).
//! * A **deadline miss** is a tick whose work finished after the release of
//!   the next tick: `done > release + period`, i.e. lateness + execution >
//!   period. [`DeadlineMonitor`] applies the overrun policy
//!   ([`OverrunAction`], the Simulink Real-Time model): count every miss;
//!   ignore misses during a start-up **grace window** of the first
//!   `grace_ticks` ticks (cold caches, page faults, peers still connecting —
//!   they are counted separately as grace misses, never warned about or
//!   halted on); warn (rate-limited to the 1st, 2nd, 4th, 8th, … miss); and
//!   optionally halt after N misses.
//! * [`apply`] requests real-time hygiene (SCHED_FIFO, `mlockall`, CPU
//!   affinity, timer slack) and returns one warning per request the OS
//!   refused. It never reports success it did not get: a run that silently
//!   falls back to SCHED_OTHER while claiming real time is worse than one that
//!   says so (`docs/architecture.md`, section Real-time hygiene).
//!
//! One submodule per job; everything is re-exported here, so users name
//! each item `rig_ipc::realtime::X`:
//!
//! * `pacing`: the monotonic clock, [`Pacer`], [`Release`],
//!   [`spin_to_release`] and their [`RealtimeError`];
//! * `histogram`: [`LatencyHistogram`] and [`LatencySummary`];
//! * `deadline`: the overrun policy, [`OverrunAction`], [`DeadlineMonitor`]
//!   and [`MonitorVerdict`];
//! * `timing`: [`TimingStats`] and [`TimingSummary`], a process's per-tick
//!   record of its run;
//! * `hygiene`: [`RealtimeOptions`], [`apply`] and [`HygieneWarning`];
//! * `baseline`: [`timer_baseline`], the empty loop that qualifies a machine.

mod baseline;
mod deadline;
mod histogram;
mod hygiene;
mod pacing;
mod timing;

pub use baseline::{TimerBaseline, timer_baseline};
pub use deadline::{DeadlineMonitor, MonitorVerdict, OverrunAction};
pub use histogram::{LatencyHistogram, LatencySummary};
pub use hygiene::{HygieneWarning, RealtimeOptions, apply};
pub use pacing::{
    Pacer, RealtimeError, Release, monotonic_now_ns, spin_to_release, try_monotonic_now_ns,
};
pub use timing::{TimingStats, TimingSummary};
