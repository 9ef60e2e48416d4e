//! Pacing on absolute release times: the monotonic clock, [`Pacer`] (an
//! absolute `clock_nanosleep` to the release of tick `k`) and
//! [`spin_to_release`] (sleep to just before the release, spin the rest).
//!
//! This is the only code of the realtime loops that waits. It is kept apart
//! from the statistics and the policy because its contract is different:
//! every wait ends at an absolute deadline computed from the tick index, so
//! it is bounded and the schedule never drifts (see the [`realtime`](super)
//! overview).

use std::io;
use std::mem::MaybeUninit;

/// Nanoseconds per second.
const NS_PER_S: u64 = 1_000_000_000;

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

#[cfg(test)]
mod tests {
    use super::*;

    const MS: u64 = 1_000_000;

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
