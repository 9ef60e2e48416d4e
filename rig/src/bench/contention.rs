//! Lockstep under CPU contention, a measurement of `rig bench`: the
//! four-process rig in lockstep while CPU-bound jobs run beside it, as a
//! build does on a CI machine.
//!
//! The jobs are threads of the bench process that spin without ever
//! blocking or yielding (the worst neighbour for processes that wait for
//! each other on a few cores): the scheduler shares the cores between
//! them and the rig's processes, and what the rig's waits do under that
//! sharing is what is measured, once as the rig starts by default and once
//! with its four processes pinned to one CPU (`--rig-cpu`), idle and beside
//! the jobs.

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::thread::JoinHandle;

use super::BenchError;
use super::lockstep::{launch_measured, rig_argv};
use super::report::Contended;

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

/// The lockstep rig beside `jobs` CPU-bound jobs, as it starts by default
/// and pinned with `--rig-cpu` (idle and beside them); `idle_ticks_per_s`
/// is the default idle run's.
pub(super) fn contended(
    scenario_arg: &str,
    id: u16,
    spin_us: u64,
    ticks: u64,
    jobs: usize,
    idle_ticks_per_s: f64,
    out: &std::path::Path,
) -> Result<Contended, BenchError> {
    let run = |name: &str, jobs: usize, extra: &[String]| {
        let busy = BusyJobs::start(jobs)?;
        let timing = launch_measured(
            rig_argv(scenario_arg, id, spin_us, ticks as f64 / 1000.0, extra),
            &out.join(name),
            false,
            None,
        );
        drop(busy);
        let rate = timing?.ticks_per_s;
        eprintln!("four-process rig (iceoryx2, lockstep), {name}: {rate:.0} ticks/s");
        Ok::<_, BenchError>(rate)
    };
    let ticks_per_s = run("lockstep-contended", jobs, &[])?;
    let rig_cpu = last_allowed_cpu()?;
    let pinned = ["--rig-cpu".to_string(), rig_cpu.to_string()];
    let pinned_idle_ticks_per_s = run("lockstep-pinned", 0, &pinned)?;
    let pinned_ticks_per_s = run("lockstep-pinned-contended", jobs, &pinned)?;
    Ok(Contended {
        jobs,
        ticks_per_s,
        vs_idle: ticks_per_s / idle_ticks_per_s,
        rig_cpu,
        pinned_idle_ticks_per_s,
        pinned_ticks_per_s,
    })
}

/// The highest CPU this process may run on: the one `--rig-cpu` takes
/// (CPU 0 tends to serve more interrupts).
fn last_allowed_cpu() -> Result<usize, BenchError> {
    // SAFETY: a zeroed cpu_set_t is a valid empty set.
    let mut set: libc::cpu_set_t = unsafe { std::mem::zeroed() };
    // SAFETY: sched_getaffinity writes at most the size it is given.
    let rc = unsafe { libc::sched_getaffinity(0, size_of::<libc::cpu_set_t>(), &raw mut set) };
    if rc != 0 {
        return Err(BenchError::Affinity(std::io::Error::last_os_error()));
    }
    (0..libc::CPU_SETSIZE as usize)
        .rev()
        // SAFETY: `cpu` is below CPU_SETSIZE, within the set.
        .find(|&cpu| unsafe { libc::CPU_ISSET(cpu, &set) })
        .ok_or_else(|| BenchError::Affinity(std::io::Error::other("no CPU allowed")))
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

    #[test]
    fn the_rig_cpu_is_one_a_process_can_be_pinned_to() {
        let cpu = last_allowed_cpu().expect("affinity");
        let warnings = std::thread::spawn(move || {
            rig_ipc::realtime::apply(&rig_ipc::realtime::RealtimeOptions {
                cpu: Some(cpu),
                ..Default::default()
            })
            .iter()
            .map(ToString::to_string)
            .collect::<Vec<_>>()
        })
        .join()
        .expect("thread");
        assert!(warnings.is_empty(), "cpu {cpu}: {warnings:?}");
    }
}
