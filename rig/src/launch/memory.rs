//! The resident memory of the launcher and its children, sampled while a
//! run goes on: a leak shows as growth after the warm-up, which a soak
//! (`rig bench --soak-ticks`) bounds.

use std::time::{Duration, Instant};

use serde::Serialize;

/// How often the launcher samples every process's RSS.
pub(super) const SAMPLE_EVERY: Duration = Duration::from_millis(250);

/// Ticks before the samples count: the processes touch their shared-memory
/// pools, page in their code and fill their histograms during the first
/// ticks, which is growth but not a leak.
pub const WARM_UP_TICKS: u64 = 10_000;

/// The resident set of one process over a run, KiB (from
/// `/proc/<pid>/statm`, resident pages: its own and the shared memory it
/// has touched).
#[derive(Clone, Copy, Debug, Default, Serialize)]
pub struct RssJson {
    /// The first sample after the warm-up ([`WARM_UP_TICKS`]), KiB; null
    /// when the run was shorter.
    pub after_warm_up_kib: Option<u64>,
    /// The smallest sample after the warm-up, KiB.
    pub min_kib: Option<u64>,
    /// The largest sample after the warm-up, KiB.
    pub max_kib: Option<u64>,
    /// The last sample, KiB.
    pub last_kib: Option<u64>,
    /// Samples after the warm-up.
    pub samples: u64,
}

impl RssJson {
    /// Growth after the warm-up: the largest sample minus the smallest,
    /// KiB (0 without samples).
    pub fn spread_kib(&self) -> u64 {
        match (self.min_kib, self.max_kib) {
            (Some(min), Some(max)) => max - min,
            _ => 0,
        }
    }

    /// Adds one sample taken at `tick`.
    pub(super) fn push(&mut self, kib: u64, tick: u64) {
        self.last_kib = Some(kib);
        if tick < WARM_UP_TICKS {
            return;
        }
        self.after_warm_up_kib.get_or_insert(kib);
        self.min_kib = Some(self.min_kib.map_or(kib, |min| min.min(kib)));
        self.max_kib = Some(self.max_kib.map_or(kib, |max| max.max(kib)));
        self.samples += 1;
    }
}

/// The resident set of `pid`, KiB; `None` once it is gone, or has exited
/// and is not yet reaped (a zombie, whose `statm` reads all zeros: counted,
/// it would look like the process had shrunk to nothing).
pub(super) fn rss_kib(pid: u32) -> Option<u64> {
    let statm = std::fs::read_to_string(format!("/proc/{pid}/statm")).ok()?;
    let resident_pages: u64 = statm.split_whitespace().nth(1)?.parse().ok()?;
    (resident_pages > 0).then(|| resident_pages * page_size() / 1024)
}

fn page_size() -> u64 {
    // SAFETY: sysconf with a valid name has no preconditions.
    let size = unsafe { libc::sysconf(libc::_SC_PAGESIZE) };
    u64::try_from(size).unwrap_or(4096)
}

/// When the next sample is due.
pub(super) struct Sampler {
    next: Instant,
}

impl Sampler {
    pub(super) fn new() -> Self {
        Self {
            next: Instant::now() + SAMPLE_EVERY,
        }
    }

    /// True once per [`SAMPLE_EVERY`].
    pub(super) fn due(&mut self) -> bool {
        let now = Instant::now();
        if now < self.next {
            return false;
        }
        self.next = now + SAMPLE_EVERY;
        true
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn samples_of_the_warm_up_do_not_count() {
        let mut rss = RssJson::default();
        rss.push(100, 0);
        rss.push(5000, WARM_UP_TICKS - 1);
        assert_eq!(rss.samples, 0);
        assert_eq!(rss.spread_kib(), 0);
        rss.push(6000, WARM_UP_TICKS);
        rss.push(6100, WARM_UP_TICKS + 1);
        rss.push(6050, WARM_UP_TICKS + 2);
        assert_eq!(rss.after_warm_up_kib, Some(6000));
        assert_eq!(
            (rss.min_kib, rss.max_kib, rss.last_kib),
            (Some(6000), Some(6100), Some(6050))
        );
        assert_eq!(rss.spread_kib(), 100);
    }

    #[test]
    fn this_process_has_a_resident_set() {
        let kib = rss_kib(std::process::id()).unwrap();
        assert!(kib > 0);
        assert_eq!(rss_kib(u32::MAX), None);
    }

    #[test]
    fn a_zombie_has_no_resident_set_to_sample() {
        let mut child = std::process::Command::new("true").spawn().unwrap();
        let pid = child.id();
        // Exited, not reaped: a zombie until `wait`.
        let deadline = std::time::Instant::now() + Duration::from_secs(10);
        while !std::fs::read_to_string(format!("/proc/{pid}/stat"))
            .is_ok_and(|stat| stat.contains(") Z "))
        {
            assert!(std::time::Instant::now() < deadline, "{pid} never exited");
            std::thread::sleep(Duration::from_millis(5));
        }
        assert_eq!(rss_kib(pid), None);
        child.wait().unwrap();
    }
}
