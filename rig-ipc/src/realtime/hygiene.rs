//! Real-time hygiene requested from the OS before a loop starts:
//! SCHED_FIFO, `mlockall`, CPU pinning and timer slack ([`RealtimeOptions`],
//! [`apply`]). Kept apart because it is the only part that changes the
//! process rather than measuring it, and every refusal comes back as a
//! [`HygieneWarning`] instead of being ignored: a run that silently falls
//! back to SCHED_OTHER while claiming real time is worse than one that says
//! so.

use std::io;
use std::mem::MaybeUninit;

use serde::{Deserialize, Serialize};

/// Valid SCHED_FIFO priorities on Linux.
const FIFO_PRIORITY_RANGE: std::ops::RangeInclusive<u8> = 1..=99;
/// Bit of `CAP_IPC_LOCK` in the capability sets of `/proc/self/status`.
const CAP_IPC_LOCK_BIT: u32 = 14;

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

/// One request of [`apply`] that the OS refused, or that was not attempted
/// because it was invalid or would be unsafe. The message says what the run
/// does instead (e.g. "running SCHED_OTHER"); the OS's error, where there is
/// one, is the [`source`](std::error::Error::source).
#[derive(Debug, thiserror::Error)]
pub enum HygieneWarning {
    /// The SCHED_FIFO priority is outside 1..=99.
    #[error(
        "SCHED_FIFO priority {priority} outside the valid range {}..={}: running SCHED_OTHER{}",
        FIFO_PRIORITY_RANGE.start(),
        FIFO_PRIORITY_RANGE.end(),
        slack_hint(*timer_slack_requested)
    )]
    FifoPriorityOutOfRange {
        /// The requested priority.
        priority: u8,
        /// Whether timer slack was requested too (else the message suggests it).
        timer_slack_requested: bool,
    },
    /// `sched_setscheduler(SCHED_FIFO)` failed.
    #[error(
        "SCHED_FIFO priority {priority} refused ({}): running SCHED_OTHER{}{}",
        errno_text(source),
        privilege_hint(*priority, source),
        slack_hint(*timer_slack_requested)
    )]
    FifoRefused {
        /// The requested priority.
        priority: u8,
        /// Whether timer slack was requested too (else the message suggests it).
        timer_slack_requested: bool,
        /// The errno of `sched_setscheduler`.
        source: io::Error,
    },
    /// `mlockall` was not attempted: a finite `RLIMIT_MEMLOCK` without
    /// `CAP_IPC_LOCK` would make allocations fail mid-run.
    #[error(
        "mlockall(MCL_CURRENT | MCL_FUTURE) not attempted: RLIMIT_MEMLOCK is {limit_bytes} bytes \
         and the process lacks CAP_IPC_LOCK, so allocations beyond the limit would fail mid-run; \
         memory not locked (raise memlock to unlimited: `ulimit -l unlimited`, limits.conf, \
         or docker --ulimit memlock=-1)"
    )]
    MemlockNotAttempted {
        /// The soft `RLIMIT_MEMLOCK`.
        limit_bytes: u64,
    },
    /// `mlockall` failed.
    #[error(
        "mlockall(MCL_CURRENT | MCL_FUTURE) refused ({}): memory not locked, page faults can stall ticks",
        errno_text(source)
    )]
    MemlockRefused {
        /// The errno of `mlockall`.
        source: io::Error,
    },
    /// The CPU number does not fit a `cpu_set_t`.
    #[error("CPU {cpu} outside cpu_set_t's range 0..{set_bits}: affinity unchanged")]
    CpuOutOfRange {
        /// The requested CPU.
        cpu: usize,
        /// Number of CPUs a `cpu_set_t` holds.
        set_bits: usize,
    },
    /// `sched_setaffinity` failed.
    #[error(
        "pinning to CPU {cpu} refused ({}): affinity unchanged",
        errno_text(source)
    )]
    PinRefused {
        /// The requested CPU.
        cpu: usize,
        /// The errno of `sched_setaffinity`.
        source: io::Error,
    },
    /// The timer slack does not fit the `unsigned long` of `prctl`.
    #[error("timer slack {slack_ns} ns does not fit an unsigned long: timer slack unchanged")]
    TimerSlackTooLarge {
        /// The requested slack (ns).
        slack_ns: u64,
    },
    /// `prctl(PR_SET_TIMERSLACK)` failed.
    #[error(
        "timer slack {slack_ns} ns refused ({}): timer slack unchanged",
        errno_text(source)
    )]
    TimerSlackRefused {
        /// The requested slack (ns).
        slack_ns: u64,
        /// The errno of `prctl`.
        source: io::Error,
    },
}

/// Requests the hygiene in `options` from the OS and returns one warning
/// per request that was refused (or not attempted because it was invalid or
/// would be unsafe); an empty list means every request was granted. Never
/// panics.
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
pub fn apply(options: &RealtimeOptions) -> Vec<HygieneWarning> {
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

/// The advice a SCHED_FIFO warning ends with when no timer slack was
/// requested.
fn slack_hint(timer_slack_requested: bool) -> &'static str {
    if timer_slack_requested {
        ""
    } else {
        "; consider timer_slack_ns = 1 to cut the default 50 µs timer slack"
    }
}

/// What a refused SCHED_FIFO `priority` needs, when the refusal was for lack
/// of privilege.
fn privilege_hint(priority: u8, error: &io::Error) -> String {
    if error.raw_os_error() == Some(libc::EPERM) {
        format!(" (needs CAP_SYS_NICE or an rtprio limit ≥ {priority})")
    } else {
        String::new()
    }
}

fn set_fifo(priority: u8, timer_slack_requested: bool) -> Option<HygieneWarning> {
    if !FIFO_PRIORITY_RANGE.contains(&priority) {
        return Some(HygieneWarning::FifoPriorityOutOfRange {
            priority,
            timer_slack_requested,
        });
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
    Some(HygieneWarning::FifoRefused {
        priority,
        timer_slack_requested,
        source: io::Error::last_os_error(),
    })
}

fn lock_memory() -> Option<HygieneWarning> {
    if let Some(warning) = memlock_precheck(memlock_limit_bytes(), has_cap_ipc_lock()) {
        return Some(warning);
    }
    // SAFETY: mlockall takes only flags.
    let rc = unsafe { libc::mlockall(libc::MCL_CURRENT | libc::MCL_FUTURE) };
    if rc == 0 {
        return None;
    }
    Some(HygieneWarning::MemlockRefused {
        source: io::Error::last_os_error(),
    })
}

/// Why locking memory must not be attempted, if it must not: a finite
/// `RLIMIT_MEMLOCK` (`limit_bytes`, `None` = unlimited or unknown) without
/// `CAP_IPC_LOCK`.
fn memlock_precheck(limit_bytes: Option<u64>, has_ipc_lock: bool) -> Option<HygieneWarning> {
    match limit_bytes {
        Some(limit_bytes) if !has_ipc_lock => {
            Some(HygieneWarning::MemlockNotAttempted { limit_bytes })
        }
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

fn pin_to_cpu(cpu: usize) -> Option<HygieneWarning> {
    let set_bits = 8 * std::mem::size_of::<libc::cpu_set_t>();
    if cpu >= set_bits {
        return Some(HygieneWarning::CpuOutOfRange { cpu, set_bits });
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
    Some(HygieneWarning::PinRefused {
        cpu,
        source: io::Error::last_os_error(),
    })
}

fn set_timer_slack(slack_ns: u64) -> Option<HygieneWarning> {
    let Some(slack) = libc::c_ulong::try_from(slack_ns).ok() else {
        return Some(HygieneWarning::TimerSlackTooLarge { slack_ns });
    };
    // SAFETY: PR_SET_TIMERSLACK takes one unsigned long argument.
    let rc = unsafe { libc::prctl(libc::PR_SET_TIMERSLACK, slack) };
    if rc == 0 {
        return None;
    }
    Some(HygieneWarning::TimerSlackRefused {
        slack_ns,
        source: io::Error::last_os_error(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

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
    fn apply_default_requests_nothing() {
        let warnings = apply(&RealtimeOptions::default());
        assert!(warnings.is_empty(), "{warnings:?}");
    }

    #[test]
    fn apply_rejects_priorities_outside_1_to_99() {
        for priority in [0, 100, 255] {
            let warnings = apply(&RealtimeOptions {
                sched_fifo_priority: Some(priority),
                ..RealtimeOptions::default()
            });
            assert_eq!(warnings.len(), 1, "{warnings:?}");
            let text = warnings[0].to_string();
            assert!(text.contains("1..=99"), "{text}");
            assert!(text.contains(&format!("priority {priority} ")), "{text}");
            assert!(text.contains("SCHED_OTHER"), "{text}");
        }
    }

    #[test]
    fn apply_rejects_cpu_outside_the_set() {
        let warnings = apply(&RealtimeOptions {
            cpu: Some(1 << 20),
            ..RealtimeOptions::default()
        });
        assert_eq!(warnings.len(), 1, "{warnings:?}");
        let text = warnings[0].to_string();
        assert!(text.contains("affinity unchanged"), "{text}");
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
        assert!(warnings.is_empty(), "{warnings:?}");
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
        assert!(warnings.is_empty(), "{warnings:?}");
        let slack = unsafe { libc::prctl(libc::PR_GET_TIMERSLACK) };
        assert_eq!(slack, 1);
    }

    #[test]
    fn memlock_is_not_attempted_when_it_could_break_allocation() {
        let warning = memlock_precheck(Some(8 << 20), false).unwrap().to_string();
        assert!(warning.contains("8388608 bytes"), "{warning}");
        assert!(warning.contains("not attempted"), "{warning}");
        assert!(memlock_precheck(Some(8 << 20), true).is_none());
        assert!(memlock_precheck(None, false).is_none());
    }

    #[test]
    fn errno_text_drops_the_os_error_suffix() {
        let text = errno_text(&io::Error::from_raw_os_error(libc::EPERM));
        assert_eq!(text, "Operation not permitted");
    }

    #[test]
    fn warnings_read_as_before_they_were_typed() {
        let eperm = || io::Error::from_raw_os_error(libc::EPERM);
        let einval = || io::Error::from_raw_os_error(libc::EINVAL);
        let cases = [
            (
                HygieneWarning::FifoPriorityOutOfRange {
                    priority: 0,
                    timer_slack_requested: false,
                },
                "SCHED_FIFO priority 0 outside the valid range 1..=99: running SCHED_OTHER; \
                 consider timer_slack_ns = 1 to cut the default 50 µs timer slack",
            ),
            (
                HygieneWarning::FifoPriorityOutOfRange {
                    priority: 100,
                    timer_slack_requested: true,
                },
                "SCHED_FIFO priority 100 outside the valid range 1..=99: running SCHED_OTHER",
            ),
            (
                HygieneWarning::FifoRefused {
                    priority: 80,
                    timer_slack_requested: false,
                    source: eperm(),
                },
                "SCHED_FIFO priority 80 refused (Operation not permitted): running SCHED_OTHER \
                 (needs CAP_SYS_NICE or an rtprio limit ≥ 80); \
                 consider timer_slack_ns = 1 to cut the default 50 µs timer slack",
            ),
            (
                HygieneWarning::FifoRefused {
                    priority: 80,
                    timer_slack_requested: true,
                    source: einval(),
                },
                "SCHED_FIFO priority 80 refused (Invalid argument): running SCHED_OTHER",
            ),
            (
                HygieneWarning::MemlockRefused { source: eperm() },
                "mlockall(MCL_CURRENT | MCL_FUTURE) refused (Operation not permitted): \
                 memory not locked, page faults can stall ticks",
            ),
            (
                HygieneWarning::CpuOutOfRange {
                    cpu: 2000,
                    set_bits: 1024,
                },
                "CPU 2000 outside cpu_set_t's range 0..1024: affinity unchanged",
            ),
            (
                HygieneWarning::PinRefused {
                    cpu: 3,
                    source: einval(),
                },
                "pinning to CPU 3 refused (Invalid argument): affinity unchanged",
            ),
            (
                HygieneWarning::TimerSlackTooLarge { slack_ns: 7 },
                "timer slack 7 ns does not fit an unsigned long: timer slack unchanged",
            ),
            (
                HygieneWarning::TimerSlackRefused {
                    slack_ns: 1,
                    source: eperm(),
                },
                "timer slack 1 ns refused (Operation not permitted): timer slack unchanged",
            ),
        ];
        for (warning, text) in cases {
            assert_eq!(warning.to_string(), text);
        }
    }
}
