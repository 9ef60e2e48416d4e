//! `rig bench --soak-ticks N`: a long lockstep run of the four-process rig
//! (no telemetry file, as the throughput measurement), with every
//! process's resident memory sampled by the launcher. The rig holds when,
//! after the warm-up, no process's RSS spreads by more than
//! [`RSS_TOLERANCE_KIB`] and no tick loop allocated.

use std::path::Path;

use serde::Serialize;

use super::BenchError;
use super::lockstep::{launch_measured, rig_argv};
use crate::launch::{RssJson, WARM_UP_TICKS};

/// How much a process's RSS may spread after the warm-up, KiB. A leak of
/// one 40-byte allocation per tick is 39 MiB over 10⁶ ticks, and a page
/// (4 KiB) per 10⁴ ticks still 390 MiB. What moves without a leak is the
/// first touch of memory mapped at the start: iceoryx2's sample slots that
/// a consumer lagging further than ever before uses for the first time
/// (shared pages, a few hundred KiB per process, bounded by the segments'
/// size). The launcher writes its own queues once at the start so that they
/// do not count (`launch::recorder`).
pub const RSS_TOLERANCE_KIB: u64 = 1024;

/// One process of the soak.
#[derive(Debug, Serialize)]
pub struct SoakProcess {
    /// `plant-proc`, …, or `rig` (the launcher, with the recorder).
    pub process: &'static str,
    /// Its resident memory over the run.
    pub rss: RssJson,
    /// Largest minus smallest RSS after the warm-up, KiB.
    pub spread_kib: u64,
    /// Heap allocations in its tick loop after tick 100 (the launcher's
    /// recorder is not counted: `null`).
    pub loop_allocations: Option<u64>,
}

/// What the soak found (`soak.json`).
#[derive(Debug, Serialize)]
pub struct SoakReport {
    /// Ticks of the run.
    pub ticks: u64,
    /// Ticks before the RSS samples count.
    pub warm_up_ticks: u64,
    /// The spread allowed per process, KiB.
    pub tolerance_kib: u64,
    /// Wall time of the run, s.
    pub wall_s: f64,
    /// Simulated over wall time.
    pub real_time_factor: f64,
    /// The four processes and the launcher.
    pub processes: Vec<SoakProcess>,
}

impl SoakReport {
    /// The first process that grew past the tolerance or allocated in its
    /// loop, as the error the soak fails with.
    pub fn verdict(&self) -> Result<(), BenchError> {
        for process in &self.processes {
            if process.rss.samples < 2 {
                return Err(BenchError::SoakTooShort {
                    process: process.process,
                    samples: process.rss.samples,
                    warm_up_ticks: self.warm_up_ticks,
                });
            }
            if process.spread_kib > self.tolerance_kib {
                return Err(BenchError::MemoryGrew {
                    process: process.process,
                    spread_kib: process.spread_kib,
                    tolerance_kib: self.tolerance_kib,
                    ticks: self.ticks,
                });
            }
            if let Some(allocations) = process.loop_allocations.filter(|count| *count > 0) {
                return Err(BenchError::LoopAllocations {
                    process: process.process,
                    allocations,
                });
            }
        }
        Ok(())
    }

    /// The table `rig bench --soak-ticks` prints.
    pub fn print(&self) {
        println!(
            "| process ({} lockstep ticks, {:.0}× real time) | RSS after warm-up, KiB | spread, KiB | loop allocations |",
            self.ticks, self.real_time_factor
        );
        println!("|---|---:|---:|---:|");
        for process in &self.processes {
            println!(
                "| {} | {} | {} | {} |",
                process.process,
                process
                    .rss
                    .after_warm_up_kib
                    .map_or("-".to_string(), |kib| kib.to_string()),
                process.spread_kib,
                process
                    .loop_allocations
                    .map_or("-".to_string(), |count| count.to_string())
            );
        }
    }

    /// Writes `soak.json` into `out`; returns its path.
    pub fn write(&self, out: &Path) -> Result<std::path::PathBuf, BenchError> {
        super::report::write_json(self, out, "soak.json")
    }
}

/// Runs the rig in lockstep for `ticks` ticks of `scenario` and reports
/// every process's memory.
pub fn memory_soak(
    scenario: &Path,
    ticks: u64,
    spin_us: u64,
    out: &Path,
) -> Result<SoakReport, BenchError> {
    let id = (std::process::id() % 1000) as u16;
    let argv = rig_argv(
        &scenario.display().to_string(),
        id,
        spin_us,
        ticks as f64 / 1000.0,
        &[],
    );
    let timing = launch_measured(argv, &out.join("soak"), false, None)?;
    let mut processes: Vec<SoakProcess> = timing
        .processes
        .iter()
        .map(|process| SoakProcess {
            process: process.process,
            rss: process.rss,
            spread_kib: process.rss.spread_kib(),
            loop_allocations: Some(process.loop_allocations),
        })
        .collect();
    processes.push(SoakProcess {
        process: "rig",
        rss: timing.launcher_rss,
        spread_kib: timing.launcher_rss.spread_kib(),
        loop_allocations: None,
    });
    Ok(SoakReport {
        ticks,
        warm_up_ticks: WARM_UP_TICKS,
        tolerance_kib: RSS_TOLERANCE_KIB,
        wall_s: timing.wall_s,
        real_time_factor: timing.real_time_factor,
        processes,
    })
}
