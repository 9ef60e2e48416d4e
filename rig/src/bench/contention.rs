//! Lockstep under CPU contention, a measurement of `rig bench`: the
//! four-process rig in lockstep while CPU-bound jobs run beside it, as a
//! build does on a CI machine.
//!
//! The jobs are threads of the bench process that spin without ever
//! blocking or yielding (the worst neighbour for processes that wait for
//! each other on a few cores): the scheduler shares the cores between
//! them and the rig's processes, and what the rig's waits do under that
//! sharing is what is measured.

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::thread::JoinHandle;

use super::BenchError;
use super::lockstep::{launch_measured, rig_argv};
use crate::launch::RunTiming;

/// CPU-bound jobs running until dropped.
struct BusyJobs {
    stop: Arc<AtomicBool>,
    threads: Vec<JoinHandle<u64>>,
}

impl BusyJobs {
    /// Starts `count` spinning threads.
    fn start(count: usize) -> Result<Self, BenchError> {
        let stop = Arc::new(AtomicBool::new(false));
        let mut jobs = Self {
            stop: stop.clone(),
            threads: Vec::with_capacity(count),
        };
        for index in 0..count {
            let stop = stop.clone();
            let thread = std::thread::Builder::new()
                .name(format!("busy-{index}"))
                .spawn(move || {
                    // Work the optimiser cannot drop, checked for the stop
                    // every million iterations.
                    let counter = AtomicU64::new(0);
                    while !stop.load(Ordering::Relaxed) {
                        for _ in 0..1_000_000 {
                            counter.fetch_add(1, Ordering::Relaxed);
                        }
                    }
                    counter.load(Ordering::Relaxed)
                })
                .map_err(BenchError::BusyJob)?;
            jobs.threads.push(thread);
        }
        Ok(jobs)
    }
}

impl Drop for BusyJobs {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
        for thread in self.threads.drain(..) {
            // A job that panicked has stopped spinning too.
            let _ = thread.join();
        }
    }
}

/// The lockstep rig's timing for `ticks` with `jobs` CPU-bound jobs beside
/// it (the same run as the idle one: recorder on, no CSV).
pub(super) fn lockstep_under_contention(
    scenario_arg: &str,
    id: u16,
    spin_us: u64,
    ticks: u64,
    jobs: usize,
    out: &std::path::Path,
) -> Result<RunTiming, BenchError> {
    let duration_s = ticks as f64 / 1000.0;
    let busy = BusyJobs::start(jobs)?;
    let timing = launch_measured(
        rig_argv(scenario_arg, id, spin_us, duration_s, &[]),
        &out.join("lockstep-contended"),
        false,
        None,
    );
    drop(busy);
    timing
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn busy_jobs_spin_until_dropped_and_then_stop() {
        let jobs = BusyJobs::start(2).expect("start");
        assert_eq!(jobs.threads.len(), 2);
        std::thread::sleep(std::time::Duration::from_millis(20));
        assert!(jobs.threads.iter().all(|thread| !thread.is_finished()));
        jobs.stop.store(true, Ordering::Relaxed);
        let deadline = std::time::Instant::now() + std::time::Duration::from_secs(5);
        while !jobs.threads.iter().all(JoinHandle::is_finished) {
            assert!(std::time::Instant::now() < deadline, "a job did not stop");
            std::thread::sleep(std::time::Duration::from_millis(1));
        }
        drop(jobs);
    }
}
