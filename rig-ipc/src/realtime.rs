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

use std::fmt;
use std::io;
use std::mem::MaybeUninit;

use serde::{Deserialize, Serialize};

/// Nanoseconds per second.
const NS_PER_S: u64 = 1_000_000_000;
/// Nanoseconds per microsecond (the histogram's bin width).
const NS_PER_US: u64 = 1_000;
/// Number of 1 µs bins: the histogram resolves values up to 10 ms.
const BIN_COUNT: usize = 10_000;
/// Valid SCHED_FIFO priorities on Linux.
const FIFO_PRIORITY_RANGE: std::ops::RangeInclusive<u8> = 1..=99;
/// Bit of `CAP_IPC_LOCK` in the capability sets of `/proc/self/status`.
const CAP_IPC_LOCK_BIT: u32 = 14;

/// Failures of the monotonic clock or of the absolute sleep.
#[derive(Debug, thiserror::Error)]
pub enum RealtimeError {
    /// `clock_gettime(CLOCK_MONOTONIC)` failed (the errno is in the message).
    #[error("clock_gettime(CLOCK_MONOTONIC) failed: {0}")]
    Clock(io::Error),
    /// The monotonic clock returned a time that is not a `u64` nanosecond
    /// count (negative or beyond ~584 years).
    #[error(
        "clock_gettime(CLOCK_MONOTONIC) returned {tv_sec} s + {tv_nsec} ns, \
         not representable as u64 nanoseconds"
    )]
    ClockOutOfRange {
        /// Seconds field as returned.
        tv_sec: i64,
        /// Nanoseconds field as returned.
        tv_nsec: i64,
    },
    /// `clock_nanosleep(CLOCK_MONOTONIC, TIMER_ABSTIME)` failed with
    /// something other than `EINTR` (which is retried).
    #[error(
        "clock_nanosleep(CLOCK_MONOTONIC, TIMER_ABSTIME) until {release_ns} ns failed: {error}"
    )]
    Sleep {
        /// The absolute release time that was being waited for.
        release_ns: u64,
        /// The errno reported by `clock_nanosleep`.
        error: io::Error,
    },
    /// `start_ns + tick·period_ns` does not fit the clock's range, so there
    /// is no release time to wait for.
    #[error(
        "release of tick {tick} (start {start_ns} ns + tick × {period_ns} ns) \
         is beyond the range of the monotonic clock"
    )]
    ReleaseOutOfRange {
        /// The tick whose release was requested.
        tick: u64,
        /// The pacer's start time.
        start_ns: u64,
        /// The pacer's period.
        period_ns: u64,
    },
}

/// `CLOCK_MONOTONIC` now, in nanoseconds, or the error of `clock_gettime`.
#[allow(
    clippy::useless_conversion,
    reason = "time_t and c_long are i32 on some targets"
)]
pub fn try_monotonic_now_ns() -> Result<u64, RealtimeError> {
    let mut ts = MaybeUninit::<libc::timespec>::uninit();
    // SAFETY: `ts` is a valid, writable timespec; clock_gettime only writes it.
    let rc = unsafe { libc::clock_gettime(libc::CLOCK_MONOTONIC, ts.as_mut_ptr()) };
    if rc != 0 {
        return Err(RealtimeError::Clock(io::Error::last_os_error()));
    }
    // SAFETY: clock_gettime returned 0, so it initialised `ts`.
    let ts = unsafe { ts.assume_init() };
    ns_from_timespec(&ts).ok_or(RealtimeError::ClockOutOfRange {
        tv_sec: i64::from(ts.tv_sec),
        tv_nsec: i64::from(ts.tv_nsec),
    })
}

/// `CLOCK_MONOTONIC` now, in nanoseconds (via `libc::clock_gettime`).
///
/// `clock_gettime(CLOCK_MONOTONIC)` cannot fail on Linux with a valid
/// buffer; should it ever, this returns 0 rather than panicking. Use
/// [`try_monotonic_now_ns`] to see the error instead.
pub fn monotonic_now_ns() -> u64 {
    try_monotonic_now_ns().unwrap_or(0)
}

fn ns_from_timespec(ts: &libc::timespec) -> Option<u64> {
    let sec = u64::try_from(ts.tv_sec).ok()?;
    let nsec = u64::try_from(ts.tv_nsec).ok()?;
    sec.checked_mul(NS_PER_S)?.checked_add(nsec)
}

fn timespec_from_ns(ns: u64) -> Option<libc::timespec> {
    // SAFETY: timespec is plain old data; all-zero is a valid value (and
    // zeroes any padding fields some targets have).
    let mut ts: libc::timespec = unsafe { std::mem::zeroed() };
    ts.tv_sec = (ns / NS_PER_S).try_into().ok()?;
    ts.tv_nsec = (ns % NS_PER_S).try_into().ok()?;
    Some(ts)
}

/// What one [`Pacer::wait_until_release`] observed.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Release {
    /// Scheduled release time of the tick (`CLOCK_MONOTONIC`, ns).
    pub release_ns: u64,
    /// When the wait returned (`CLOCK_MONOTONIC`, ns); not before
    /// `release_ns` (an absolute sleep cannot end early).
    pub woke_ns: u64,
    /// Release lateness: `woke_ns − release_ns` (ns, saturating at 0). For a release that was
    /// already past when the wait was called, this is how late the call came.
    pub lateness_ns: u64,
}

/// Paces a loop on absolute release times `start_ns + tick·period_ns`
/// (`CLOCK_MONOTONIC`).
///
/// The release of a tick depends only on the tick index, so the schedule
/// never drifts, whatever the wake-ups and the work did.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Pacer {
    start_ns: u64,
    period_ns: u64,
}

impl Pacer {
    /// A pacer whose tick 0 is released at `start_ns` (`CLOCK_MONOTONIC`,
    /// e.g. `monotonic_now_ns() + period_ns`) and tick `k` at
    /// `start_ns + k·period_ns`.
    pub fn new(start_ns: u64, period_ns: u64) -> Self {
        Self {
            start_ns,
            period_ns,
        }
    }

    /// Release time of tick 0 (ns).
    pub fn start_ns(&self) -> u64 {
        self.start_ns
    }

    /// Tick period (ns).
    pub fn period_ns(&self) -> u64 {
        self.period_ns
    }

    /// Release time of `tick`: `start_ns + tick·period_ns`, saturating at
    /// `u64::MAX` (which [`Pacer::wait_until_release`] refuses to wait for).
    pub fn release_ns(&self, tick: u64) -> u64 {
        self.checked_release_ns(tick).unwrap_or(u64::MAX)
    }

    fn checked_release_ns(&self, tick: u64) -> Option<u64> {
        tick.checked_mul(self.period_ns)?.checked_add(self.start_ns)
    }

    /// Sleeps until the release of `tick` with
    /// `clock_nanosleep(CLOCK_MONOTONIC, TIMER_ABSTIME)`, retrying on
    /// `EINTR` with the same absolute deadline (so a signal cannot stretch
    /// the wait), and reports when it woke.
    ///
    /// If the release is already past, returns at once with
    /// `lateness_ns = now − release_ns`. The wait never ends before the
    /// release (`woke_ns ≥ release_ns`).
    ///
    /// # Errors
    /// [`RealtimeError::ReleaseOutOfRange`] if the release time overflows,
    /// [`RealtimeError::Clock`]/[`RealtimeError::ClockOutOfRange`] if the
    /// clock cannot be read, [`RealtimeError::Sleep`] if `clock_nanosleep`
    /// fails with anything but `EINTR`.
    pub fn wait_until_release(&self, tick: u64) -> Result<Release, RealtimeError> {
        let out_of_range = || RealtimeError::ReleaseOutOfRange {
            tick,
            start_ns: self.start_ns,
            period_ns: self.period_ns,
        };
        let release_ns = self.checked_release_ns(tick).ok_or_else(out_of_range)?;
        let now_ns = try_monotonic_now_ns()?;
        if now_ns >= release_ns {
            return Ok(Release {
                release_ns,
                woke_ns: now_ns,
                lateness_ns: now_ns - release_ns,
            });
        }
        let deadline = timespec_from_ns(release_ns).ok_or_else(out_of_range)?;
        loop {
            // SAFETY: `deadline` is a valid timespec; with TIMER_ABSTIME the
            // remaining-time pointer is unused and may be null.
            let rc = unsafe {
                libc::clock_nanosleep(
                    libc::CLOCK_MONOTONIC,
                    libc::TIMER_ABSTIME,
                    &deadline,
                    std::ptr::null_mut(),
                )
            };
            match rc {
                0 => break,
                // Interrupted by a signal: sleep again towards the same
                // absolute deadline.
                libc::EINTR => continue,
                errno => {
                    return Err(RealtimeError::Sleep {
                        release_ns,
                        error: io::Error::from_raw_os_error(errno),
                    });
                }
            }
        }
        // An absolute CLOCK_MONOTONIC sleep does not return early; were it
        // to, `woke_ns` would show it and the lateness saturates at 0.
        let woke_ns = try_monotonic_now_ns()?;
        Ok(Release {
            release_ns,
            woke_ns,
            lateness_ns: woke_ns.saturating_sub(release_ns),
        })
    }
}

/// Histogram of nanosecond durations at 1 µs resolution up to 10 ms, plus an
/// overflow bin, the exact maximum, count and sum.
///
/// Bin `i` (0 ≤ i < 10 000) holds values in `(i µs, (i+1) µs]` — bin 0 also
/// holds 0 — so a value that is an exact multiple of 1 µs is the upper edge of
/// its own bin. Values above 10 ms go to the overflow bin.
///
/// All storage is allocated once in [`LatencyHistogram::new`]; [`record`],
/// [`merge`], [`percentile_ns`], [`summary`] and [`clear`] neither allocate
/// nor panic, so it can be used inside the tick loop.
///
/// [`record`]: LatencyHistogram::record
/// [`merge`]: LatencyHistogram::merge
/// [`percentile_ns`]: LatencyHistogram::percentile_ns
/// [`summary`]: LatencyHistogram::summary
/// [`clear`]: LatencyHistogram::clear
#[derive(Clone)]
pub struct LatencyHistogram {
    bins: Box<[u64]>,
    overflow: u64,
    count: u64,
    sum_ns: u128,
    max_ns: u64,
}

impl Default for LatencyHistogram {
    fn default() -> Self {
        Self::new()
    }
}

impl fmt::Debug for LatencyHistogram {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.debug_struct("LatencyHistogram")
            .field("count", &self.count)
            .field("overflow", &self.overflow)
            .field("max_ns", &self.max_ns)
            .field("sum_ns", &self.sum_ns)
            .finish_non_exhaustive()
    }
}

impl LatencyHistogram {
    /// An empty histogram (allocates its 10 000 bins, once).
    pub fn new() -> Self {
        Self {
            bins: vec![0; BIN_COUNT].into_boxed_slice(),
            overflow: 0,
            count: 0,
            sum_ns: 0,
            max_ns: 0,
        }
    }

    /// Records one duration (ns). No allocation, no panic.
    pub fn record(&mut self, value_ns: u64) {
        // (i µs, (i+1) µs] → bin i; 0 → bin 0.
        let index = usize::try_from(value_ns.saturating_sub(1) / NS_PER_US).unwrap_or(usize::MAX);
        match self.bins.get_mut(index) {
            Some(bin) => *bin = bin.saturating_add(1),
            None => self.overflow = self.overflow.saturating_add(1),
        }
        self.count = self.count.saturating_add(1);
        self.sum_ns = self.sum_ns.saturating_add(u128::from(value_ns));
        self.max_ns = self.max_ns.max(value_ns);
    }

    /// Adds every sample of `other` to `self`.
    pub fn merge(&mut self, other: &Self) {
        for (mine, theirs) in self.bins.iter_mut().zip(other.bins.iter()) {
            *mine = mine.saturating_add(*theirs);
        }
        self.overflow = self.overflow.saturating_add(other.overflow);
        self.count = self.count.saturating_add(other.count);
        self.sum_ns = self.sum_ns.saturating_add(other.sum_ns);
        self.max_ns = self.max_ns.max(other.max_ns);
    }

    /// Forgets every sample, keeping the storage.
    pub fn clear(&mut self) {
        self.bins.fill(0);
        self.overflow = 0;
        self.count = 0;
        self.sum_ns = 0;
        self.max_ns = 0;
    }

    /// Number of recorded samples.
    pub fn count(&self) -> u64 {
        self.count
    }

    /// Number of samples above 10 ms (the overflow bin).
    pub fn overflow_count(&self) -> u64 {
        self.overflow
    }

    /// Largest recorded value (ns), exact; 0 when empty.
    pub fn max_ns(&self) -> u64 {
        self.max_ns
    }

    /// Sum of all recorded values (ns), exact.
    pub fn sum_ns(&self) -> u128 {
        self.sum_ns
    }

    /// Mean of the recorded values (ns), exact up to `f64` rounding; 0 when
    /// empty.
    pub fn mean_ns(&self) -> f64 {
        if self.count == 0 {
            0.0
        } else {
            self.sum_ns as f64 / self.count as f64
        }
    }

    /// The `p`-quantile (`p` in `[0, 1]`, clamped; NaN counts as 0), in ns.
    ///
    /// Nearest-rank definition: the value of the `⌈p·count⌉`-th smallest
    /// sample (at least the 1st), reported as the upper edge of its 1 µs bin
    /// but never more than the exact maximum — an upper bound on the true
    /// quantile that is at most 1 µs too high. A quantile that falls in the
    /// overflow bin (> 10 ms) reports the exact maximum. 0 when empty.
    pub fn percentile_ns(&self, p: f64) -> u64 {
        if self.count == 0 {
            return 0;
        }
        let rank = nearest_rank(p, self.count);
        let mut seen: u64 = 0;
        for (index, &n) in self.bins.iter().enumerate() {
            seen = seen.saturating_add(n);
            if seen >= rank {
                let upper_edge_ns = (index as u64 + 1) * NS_PER_US;
                return upper_edge_ns.min(self.max_ns);
            }
        }
        self.max_ns
    }

    /// p50/p99/p99.9/max/mean in microseconds and the sample count; all
    /// zeros (never NaN) when empty.
    pub fn summary(&self) -> LatencySummary {
        let us = |ns: u64| ns as f64 / NS_PER_US as f64;
        LatencySummary {
            count: self.count,
            p50_us: us(self.percentile_ns(0.5)),
            p99_us: us(self.percentile_ns(0.99)),
            p999_us: us(self.percentile_ns(0.999)),
            max_us: us(self.max_ns),
            mean_us: self.mean_ns() / NS_PER_US as f64,
        }
    }
}

/// `⌈p·count⌉` clamped to `1..=count`, tolerant of `p·count` landing a hair
/// above an integer through floating-point rounding (e.g. 0.07 × 100).
fn nearest_rank(p: f64, count: u64) -> u64 {
    let p = if p.is_nan() { 0.0 } else { p.clamp(0.0, 1.0) };
    let exact = p * count as f64;
    let rounded = exact.round();
    let rank = if (exact - rounded).abs() <= 1e-9 * rounded.max(1.0) {
        rounded
    } else {
        exact.ceil()
    };
    // `as` from f64 saturates; the clamp keeps the rank a real sample.
    (rank as u64).clamp(1, count)
}

/// Summary of a [`LatencyHistogram`], in microseconds.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct LatencySummary {
    /// Number of samples.
    pub count: u64,
    /// Median (µs), see [`LatencyHistogram::percentile_ns`].
    pub p50_us: f64,
    /// 99th percentile (µs).
    pub p99_us: f64,
    /// 99.9th percentile (µs).
    pub p999_us: f64,
    /// Exact maximum (µs).
    pub max_us: f64,
    /// Exact mean (µs).
    pub mean_us: f64,
}

/// Real-time hygiene to request from the OS with [`apply`]. The default
/// requests nothing.
///
/// In a scenario/config file (all fields optional):
/// `{ sched_fifo_priority = 80, lock_memory = true, cpu = 1, timer_slack_ns = 1 }`.
#[derive(Clone, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct RealtimeOptions {
    /// Run the calling thread SCHED_FIFO at this priority (valid 1..=99;
    /// 50–80 is typical for a 1 kHz loop). Needs `CAP_SYS_NICE` or an
    /// `rtprio` limit at least this high.
    pub sched_fifo_priority: Option<u8>,
    /// `mlockall(MCL_CURRENT | MCL_FUTURE)`: no page faults in the loop.
    pub lock_memory: bool,
    /// Pin the calling thread to this CPU (ideally an isolated one).
    pub cpu: Option<usize>,
    /// `prctl(PR_SET_TIMERSLACK)` for the calling thread (ns; 1 is the
    /// useful value, 0 restores the default of 50 µs). The kernel ignores
    /// timer slack for SCHED_FIFO threads, so this matters when FIFO is
    /// refused.
    pub timer_slack_ns: Option<u64>,
}

/// Requests the hygiene in `options` from the OS and returns one
/// human-readable warning per request that was refused (or not attempted
/// because it was invalid or would be unsafe); an empty list means every
/// request was granted. Never panics.
///
/// Scheduling, affinity and timer slack apply to the **calling thread**
/// (and are inherited by threads it spawns afterwards), so call this from the
/// tick-loop thread before starting the loop. The memory lock applies to the
/// whole process.
///
/// `lock_memory` is not attempted when `RLIMIT_MEMLOCK` is finite and the
/// process lacks `CAP_IPC_LOCK`: `MCL_FUTURE` would then make every later
/// allocation or mapping (including iceoryx2 shared memory) fail once the
/// limit is reached, mid-run. That case is reported as a warning too.
pub fn apply(options: &RealtimeOptions) -> Vec<String> {
    let mut warnings = Vec::new();
    if let Some(cpu) = options.cpu {
        warnings.extend(pin_to_cpu(cpu));
    }
    if options.lock_memory {
        warnings.extend(lock_memory());
    }
    if let Some(priority) = options.sched_fifo_priority {
        warnings.extend(set_fifo(priority, options.timer_slack_ns.is_some()));
    }
    if let Some(slack_ns) = options.timer_slack_ns {
        warnings.extend(set_timer_slack(slack_ns));
    }
    warnings
}

/// The OS's text for an errno, without std's " (os error N)" suffix.
fn errno_text(error: &io::Error) -> String {
    let text = error.to_string();
    match error.raw_os_error() {
        Some(code) => text
            .strip_suffix(&format!(" (os error {code})"))
            .map_or_else(|| text.clone(), str::to_owned),
        None => text,
    }
}

fn set_fifo(priority: u8, timer_slack_requested: bool) -> Option<String> {
    let slack_hint = if timer_slack_requested {
        ""
    } else {
        "; consider timer_slack_ns = 1 to cut the default 50 µs timer slack"
    };
    if !FIFO_PRIORITY_RANGE.contains(&priority) {
        return Some(format!(
            "SCHED_FIFO priority {priority} outside the valid range {}..={}: running SCHED_OTHER{slack_hint}",
            FIFO_PRIORITY_RANGE.start(),
            FIFO_PRIORITY_RANGE.end()
        ));
    }
    // SAFETY: sched_param is plain old data; all-zero is valid (and zeroes
    // the extra fields some libcs have).
    let mut param: libc::sched_param = unsafe { std::mem::zeroed() };
    param.sched_priority = libc::c_int::from(priority);
    // SAFETY: `param` is a valid sched_param; pid 0 is the calling thread.
    let rc = unsafe { libc::sched_setscheduler(0, libc::SCHED_FIFO, &param) };
    if rc == 0 {
        return None;
    }
    let error = io::Error::last_os_error();
    let privilege_hint = if error.raw_os_error() == Some(libc::EPERM) {
        format!(" (needs CAP_SYS_NICE or an rtprio limit ≥ {priority})")
    } else {
        String::new()
    };
    Some(format!(
        "SCHED_FIFO priority {priority} refused ({}): running SCHED_OTHER{privilege_hint}{slack_hint}",
        errno_text(&error)
    ))
}

fn lock_memory() -> Option<String> {
    if let Some(warning) = memlock_precheck(memlock_limit_bytes(), has_cap_ipc_lock()) {
        return Some(warning);
    }
    // SAFETY: mlockall takes only flags.
    let rc = unsafe { libc::mlockall(libc::MCL_CURRENT | libc::MCL_FUTURE) };
    if rc == 0 {
        return None;
    }
    Some(format!(
        "mlockall(MCL_CURRENT | MCL_FUTURE) refused ({}): memory not locked, page faults can stall ticks",
        errno_text(&io::Error::last_os_error())
    ))
}

/// Why locking memory must not be attempted, if it must not: a finite
/// `RLIMIT_MEMLOCK` (`limit_bytes`, `None` = unlimited or unknown) without
/// `CAP_IPC_LOCK`.
fn memlock_precheck(limit_bytes: Option<u64>, has_ipc_lock: bool) -> Option<String> {
    match limit_bytes {
        Some(limit) if !has_ipc_lock => Some(format!(
            "mlockall(MCL_CURRENT | MCL_FUTURE) not attempted: RLIMIT_MEMLOCK is {limit} bytes \
             and the process lacks CAP_IPC_LOCK, so allocations beyond the limit would fail mid-run; \
             memory not locked (raise memlock to unlimited: `ulimit -l unlimited`, limits.conf, \
             or docker --ulimit memlock=-1)"
        )),
        _ => None,
    }
}

/// The soft `RLIMIT_MEMLOCK` in bytes; `None` if unlimited or unreadable
/// (then `mlockall` itself reports any refusal).
#[allow(
    clippy::useless_conversion,
    reason = "rlim_t is 32-bit on some targets"
)]
fn memlock_limit_bytes() -> Option<u64> {
    let mut limit = MaybeUninit::<libc::rlimit>::uninit();
    // SAFETY: `limit` is a valid, writable rlimit.
    let rc = unsafe { libc::getrlimit(libc::RLIMIT_MEMLOCK, limit.as_mut_ptr()) };
    if rc != 0 {
        return None;
    }
    // SAFETY: getrlimit returned 0, so it initialised `limit`.
    let limit = unsafe { limit.assume_init() };
    if limit.rlim_cur == libc::RLIM_INFINITY {
        None
    } else {
        u64::try_from(limit.rlim_cur).ok()
    }
}

/// Whether `CAP_IPC_LOCK` is in the effective set (from
/// `/proc/self/status`); `false` if that cannot be read.
fn has_cap_ipc_lock() -> bool {
    std::fs::read_to_string("/proc/self/status")
        .ok()
        .and_then(|status| {
            status
                .lines()
                .find_map(|line| line.strip_prefix("CapEff:"))
                .and_then(|hex| u64::from_str_radix(hex.trim(), 16).ok())
        })
        .is_some_and(|caps| caps & (1 << CAP_IPC_LOCK_BIT) != 0)
}

fn pin_to_cpu(cpu: usize) -> Option<String> {
    let set_bits = 8 * std::mem::size_of::<libc::cpu_set_t>();
    if cpu >= set_bits {
        return Some(format!(
            "CPU {cpu} outside cpu_set_t's range 0..{set_bits}: affinity unchanged"
        ));
    }
    // SAFETY: cpu_set_t is a plain bit array; all-zero is the empty set.
    let mut set: libc::cpu_set_t = unsafe { std::mem::zeroed() };
    // SAFETY: `cpu` < the set's bit count (checked above), so CPU_SET stays in
    // bounds; `set` is a valid cpu_set_t of the size passed; pid 0 is the
    // calling thread.
    let rc = unsafe {
        libc::CPU_SET(cpu, &mut set);
        libc::sched_setaffinity(0, std::mem::size_of::<libc::cpu_set_t>(), &set)
    };
    if rc == 0 {
        return None;
    }
    Some(format!(
        "pinning to CPU {cpu} refused ({}): affinity unchanged",
        errno_text(&io::Error::last_os_error())
    ))
}

fn set_timer_slack(slack_ns: u64) -> Option<String> {
    let Some(slack) = libc::c_ulong::try_from(slack_ns).ok() else {
        return Some(format!(
            "timer slack {slack_ns} ns does not fit an unsigned long: timer slack unchanged"
        ));
    };
    // SAFETY: PR_SET_TIMERSLACK takes one unsigned long argument.
    let rc = unsafe { libc::prctl(libc::PR_SET_TIMERSLACK, slack) };
    if rc == 0 {
        return None;
    }
    Some(format!(
        "timer slack {slack_ns} ns refused ({}): timer slack unchanged",
        errno_text(&io::Error::last_os_error())
    ))
}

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

impl TryFrom<OverrunActionRepr> for OverrunAction {
    type Error = String;

    fn try_from(repr: OverrunActionRepr) -> Result<Self, Self::Error> {
        match repr {
            OverrunActionRepr::Count {} => Ok(Self::Count),
            OverrunActionRepr::Warn {} => Ok(Self::Warn),
            OverrunActionRepr::HaltAfter { misses: 0 } => {
                Err("halt_after: misses must be at least 1".to_owned())
            }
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
    /// [`Pacer::wait_until_release`], `done_ns` when its work finished
    /// (`CLOCK_MONOTONIC`), `period_ns` the tick period. Execution time is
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

/// Sleeps until `early`'s release of `tick` (the release less a timer
/// margin), then spins on the clock to `pacer`'s: the timer's wake-up
/// lateness (50–200 µs on a VM) lands in the spin, not in the tick. Returns
/// the timer's wake-up and the release as reached.
///
/// # Errors
/// As [`Pacer::wait_until_release`].
pub fn spin_to_release(
    early: &Pacer,
    pacer: &Pacer,
    tick: u64,
) -> Result<(Release, Release), RealtimeError> {
    let timer = early.wait_until_release(tick)?;
    let release_ns = pacer.release_ns(tick);
    let mut now_ns = try_monotonic_now_ns()?;
    while now_ns < release_ns {
        std::hint::spin_loop();
        now_ns = try_monotonic_now_ns()?;
    }
    let release = Release {
        release_ns,
        woke_ns: now_ns,
        lateness_ns: now_ns - release_ns,
    };
    Ok((timer, release))
}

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

    const US: u64 = 1_000;
    const MS: u64 = 1_000_000;

    fn uniform_1_to_1000_us() -> LatencyHistogram {
        let mut h = LatencyHistogram::new();
        for us in 1..=1000 {
            h.record(us * US);
        }
        h
    }

    #[test]
    fn uniform_percentiles_land_on_bin_edges() {
        let h = uniform_1_to_1000_us();
        assert_eq!(h.count(), 1000);
        assert_eq!(h.percentile_ns(0.5), 500 * US);
        assert_eq!(h.percentile_ns(0.99), 990 * US);
        assert_eq!(h.percentile_ns(0.999), 999 * US);
        assert_eq!(h.percentile_ns(1.0), 1000 * US);
        assert_eq!(h.percentile_ns(0.0), US, "p0 is the smallest sample");
        assert_eq!(h.max_ns(), 1000 * US);
        assert_eq!(h.sum_ns(), 500_500 * u128::from(US));
        let s = h.summary();
        assert_eq!(
            s,
            LatencySummary {
                count: 1000,
                p50_us: 500.0,
                p99_us: 990.0,
                p999_us: 999.0,
                max_us: 1000.0,
                mean_us: 500.5,
            }
        );
    }

    #[test]
    fn bins_are_upper_closed_microseconds() {
        // 1001..=2000 ns share the bin whose upper edge is 2 µs.
        let mut h = LatencyHistogram::new();
        h.record(1_001);
        h.record(2_000);
        h.record(2_001);
        assert_eq!(h.percentile_ns(1.0 / 3.0), 2_000);
        assert_eq!(h.percentile_ns(2.0 / 3.0), 2_000);
        // The top bin's edge (3 µs) is clamped to the exact maximum.
        assert_eq!(h.percentile_ns(1.0), 2_001);
    }

    #[test]
    fn percentile_never_exceeds_max() {
        let mut h = LatencyHistogram::new();
        h.record(500_300);
        assert_eq!(h.percentile_ns(0.5), 500_300);
        let mut zeros = LatencyHistogram::new();
        zeros.record(0);
        zeros.record(0);
        assert_eq!(zeros.percentile_ns(0.99), 0);
    }

    #[test]
    fn nearest_rank_survives_float_noise() {
        // 0.07 × 100 = 7.000000000000001 in f64; the rank must be 7, not 8.
        let mut h = LatencyHistogram::new();
        for us in 1..=100 {
            h.record(us * US);
        }
        assert_eq!(h.percentile_ns(0.07), 7 * US);
        assert_eq!(h.percentile_ns(0.071), 8 * US);
    }

    #[test]
    fn out_of_range_p_is_clamped() {
        let h = uniform_1_to_1000_us();
        assert_eq!(h.percentile_ns(-1.0), US);
        assert_eq!(h.percentile_ns(f64::NAN), US);
        assert_eq!(h.percentile_ns(7.0), 1000 * US);
    }

    #[test]
    fn overflow_bin_reports_exact_max() {
        let mut h = LatencyHistogram::new();
        h.record(10 * MS); // last regular bin
        h.record(10 * MS + 1); // overflow
        h.record(50 * MS); // overflow
        assert_eq!(h.overflow_count(), 2);
        assert_eq!(h.percentile_ns(1.0 / 3.0), 10 * MS);
        assert_eq!(h.percentile_ns(0.5), 50 * MS);
        assert_eq!(h.percentile_ns(0.99), 50 * MS);
        assert_eq!(h.summary().max_us, 50_000.0);
    }

    #[test]
    fn extreme_values_do_not_panic_and_sum_exactly() {
        let mut h = LatencyHistogram::new();
        h.record(u64::MAX);
        h.record(u64::MAX);
        h.record(0);
        assert_eq!(h.sum_ns(), 2 * u128::from(u64::MAX));
        assert_eq!(h.max_ns(), u64::MAX);
        assert_eq!(h.overflow_count(), 2);
        // 0 sits in bin 0, reported as its upper edge (1 µs ≤ max).
        assert_eq!(h.percentile_ns(0.0), US);
        assert_eq!(h.percentile_ns(0.5), u64::MAX);
        assert!(h.summary().mean_us.is_finite());
    }

    #[test]
    fn merge_equals_recording_everything_in_one() {
        let mut low = LatencyHistogram::new();
        let mut high = LatencyHistogram::new();
        for us in 1..=500 {
            low.record(us * US);
        }
        for us in 501..=1000 {
            high.record(us * US);
        }
        high.record(20 * MS);
        let mut all = uniform_1_to_1000_us();
        all.record(20 * MS);
        low.merge(&high);
        assert_eq!(low.summary(), all.summary());
        assert_eq!(low.count(), 1001);
        assert_eq!(low.overflow_count(), 1);
        assert_eq!(low.max_ns(), 20 * MS);
        assert_eq!(low.sum_ns(), all.sum_ns());
        for p in [0.1, 0.25, 0.5, 0.9, 0.99, 0.999, 1.0] {
            assert_eq!(low.percentile_ns(p), all.percentile_ns(p), "p = {p}");
        }
    }

    #[test]
    fn empty_and_cleared_summaries_are_zero() {
        let zero = LatencySummary {
            count: 0,
            p50_us: 0.0,
            p99_us: 0.0,
            p999_us: 0.0,
            max_us: 0.0,
            mean_us: 0.0,
        };
        let mut h = LatencyHistogram::new();
        assert_eq!(h.summary(), zero);
        assert_eq!(h.percentile_ns(0.5), 0);
        h.record(3 * MS);
        h.record(30 * MS);
        h.clear();
        assert_eq!(h.summary(), zero);
        assert_eq!(h.overflow_count(), 0);
    }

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

    #[test]
    fn realtime_options_toml() {
        let o: RealtimeOptions =
            toml::from_str("sched_fifo_priority = 80\ntimer_slack_ns = 1\n").unwrap();
        assert_eq!(
            o,
            RealtimeOptions {
                sched_fifo_priority: Some(80),
                lock_memory: false,
                cpu: None,
                timer_slack_ns: Some(1),
            }
        );
        assert!(toml::from_str::<RealtimeOptions>("fifo = 80").is_err());
    }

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

    #[test]
    fn monotonic_clock_reads_and_does_not_go_back() {
        let a = try_monotonic_now_ns().unwrap();
        let b = monotonic_now_ns();
        assert!(a > 0);
        assert!(b >= a);
    }

    #[test]
    fn release_arithmetic() {
        let p = Pacer::new(1_000, MS);
        assert_eq!(p.release_ns(0), 1_000);
        assert_eq!(p.release_ns(1), 1_001_000);
        assert_eq!(p.release_ns(3_600_000), 3_600 * 1_000_000_000 + 1_000);
        assert_eq!(p.release_ns(u64::MAX), u64::MAX);
        assert_eq!((p.start_ns(), p.period_ns()), (1_000, MS));
        assert!(matches!(
            p.wait_until_release(u64::MAX),
            Err(RealtimeError::ReleaseOutOfRange { tick: u64::MAX, .. })
        ));
    }

    #[test]
    fn timespec_round_trip() {
        for ns in [0, 1, 999_999_999, 1_000_000_000, 123_456_789_012_345] {
            let ts = timespec_from_ns(ns).unwrap();
            assert_eq!(ns_from_timespec(&ts), Some(ns));
        }
    }

    #[test]
    fn past_release_returns_with_its_lateness() {
        let before = monotonic_now_ns();
        let pacer = Pacer::new(before - 10 * MS, MS);
        let r = pacer.wait_until_release(0).unwrap();
        assert_eq!(r.release_ns, before - 10 * MS);
        assert!(r.woke_ns >= before);
        assert!(r.woke_ns >= r.release_ns);
        assert_eq!(r.lateness_ns, r.woke_ns - r.release_ns);
        assert!(r.lateness_ns >= 10 * MS);
        // tick 5 is released at before − 5 ms: also past
        let r5 = pacer.wait_until_release(5).unwrap();
        assert_eq!(r5.release_ns, before - 5 * MS);
        assert!(r5.lateness_ns >= 5 * MS);
    }

    #[test]
    fn future_release_is_never_woken_early() {
        let pacer = Pacer::new(monotonic_now_ns() + 2 * MS, MS);
        for tick in 0..3 {
            let r = pacer.wait_until_release(tick).unwrap();
            assert_eq!(r.release_ns, pacer.release_ns(tick));
            assert!(r.woke_ns >= r.release_ns, "woke early: {r:?}");
            assert_eq!(r.lateness_ns, r.woke_ns - r.release_ns);
            assert!(monotonic_now_ns() >= r.release_ns);
        }
    }

    #[test]
    fn apply_default_requests_nothing() {
        assert_eq!(apply(&RealtimeOptions::default()), Vec::<String>::new());
    }

    #[test]
    fn apply_rejects_priorities_outside_1_to_99() {
        for priority in [0, 100, 255] {
            let warnings = apply(&RealtimeOptions {
                sched_fifo_priority: Some(priority),
                ..RealtimeOptions::default()
            });
            assert_eq!(warnings.len(), 1, "{warnings:?}");
            assert!(warnings[0].contains("1..=99"), "{warnings:?}");
            assert!(
                warnings[0].contains(&format!("priority {priority} ")),
                "{warnings:?}"
            );
            assert!(warnings[0].contains("SCHED_OTHER"), "{warnings:?}");
        }
    }

    #[test]
    fn apply_rejects_cpu_outside_the_set() {
        let warnings = apply(&RealtimeOptions {
            cpu: Some(1 << 20),
            ..RealtimeOptions::default()
        });
        assert_eq!(warnings.len(), 1, "{warnings:?}");
        assert!(warnings[0].contains("affinity unchanged"), "{warnings:?}");
    }

    fn current_affinity() -> libc::cpu_set_t {
        let mut set: libc::cpu_set_t = unsafe { std::mem::zeroed() };
        let rc =
            unsafe { libc::sched_getaffinity(0, std::mem::size_of::<libc::cpu_set_t>(), &mut set) };
        assert_eq!(rc, 0);
        set
    }

    #[test]
    fn apply_pins_to_an_allowed_cpu() {
        // Runs on the test's own thread, so the change stays with this test.
        let allowed = current_affinity();
        let cpu = (0..1024)
            .find(|&cpu| unsafe { libc::CPU_ISSET(cpu, &allowed) })
            .unwrap();
        let warnings = apply(&RealtimeOptions {
            cpu: Some(cpu),
            ..RealtimeOptions::default()
        });
        assert_eq!(warnings, Vec::<String>::new());
        let now = current_affinity();
        assert_eq!(unsafe { libc::CPU_COUNT(&now) }, 1);
        assert!(unsafe { libc::CPU_ISSET(cpu, &now) });
    }

    #[test]
    fn apply_sets_timer_slack_of_the_calling_thread() {
        let warnings = apply(&RealtimeOptions {
            timer_slack_ns: Some(1),
            ..RealtimeOptions::default()
        });
        assert_eq!(warnings, Vec::<String>::new());
        let slack = unsafe { libc::prctl(libc::PR_GET_TIMERSLACK) };
        assert_eq!(slack, 1);
    }

    #[test]
    fn memlock_is_not_attempted_when_it_could_break_allocation() {
        let warning = memlock_precheck(Some(8 << 20), false).unwrap();
        assert!(warning.contains("8388608 bytes"), "{warning}");
        assert!(warning.contains("not attempted"), "{warning}");
        assert_eq!(memlock_precheck(Some(8 << 20), true), None);
        assert_eq!(memlock_precheck(None, false), None);
    }

    #[test]
    fn errno_text_drops_the_os_error_suffix() {
        let text = errno_text(&io::Error::from_raw_os_error(libc::EPERM));
        assert_eq!(text, "Operation not permitted");
    }

    #[test]
    fn errors_name_the_errno() {
        let e = RealtimeError::Sleep {
            release_ns: 42,
            error: io::Error::from_raw_os_error(libc::EINVAL),
        };
        let text = e.to_string();
        assert!(text.contains("42 ns"), "{text}");
        assert!(text.contains("Invalid argument"), "{text}");
    }
}
