//! `timing.json`: the run's timing, per process, and the ESC link.

use serde::Serialize;

use super::memory::RssJson;
use crate::rerun::RecordSummary;

/// Everything that ends up in `timing.json`.
#[derive(Debug, Serialize)]
pub struct RunTiming {
    /// `lockstep` or `realtime`.
    pub mode: &'static str,
    /// Ticks of the run (the scenario's duration at 1 kHz).
    pub ticks: u64,
    /// Wall-clock time from the start message to the last tick recorded, s.
    pub wall_s: f64,
    /// Ticks per wall-clock second (`ticks / wall_s`).
    pub ticks_per_s: f64,
    /// Simulated time over wall time, as run.
    pub real_time_factor: f64,
    /// Realtime: wall-clock µs between tick releases (`--period-us`; 1000
    /// is real time). Absent in lockstep.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub period_us: Option<u64>,
    /// Samples lost between the processes and the recorder (realtime only;
    /// lockstep applies backpressure and loses nothing).
    pub recorder_dropped_ticks: u64,
    /// Each process's own timing, from its last health report.
    pub processes: Vec<ProcessTimingJson>,
    /// The CAN link's counters at the last recorded tick (runs with `--can`).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub esc_link: Option<EscLinkJson>,
    /// The launcher's own resident memory (the recorder).
    pub launcher_rss: RssJson,
    /// Ticks sent to Rerun and dropped on the way (runs with `--rerun`;
    /// drops only in realtime, where the recorder never waits).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub rerun: Option<RecordSummary>,
}

/// [`rig_msgs::EscLinkStats`] in `timing.json`, with the interface's name.
#[derive(Debug, Serialize)]
pub struct EscLinkJson {
    /// The SocketCAN interface (`--can`).
    pub interface: String,
    /// The link's counters, as fields of the same object.
    #[serde(flatten)]
    pub counters: rig_msgs::EscLinkStats,
}

/// Percentiles of one timing quantity ([`rig_msgs::LatencyReport`]) in
/// `timing.json`, µs.
#[derive(Debug, Serialize)]
pub struct LatencyJson {
    /// Median (upper edge of its 1 µs histogram bin), µs.
    pub p50_us: f64,
    /// 99th percentile (as `p50_us`), µs.
    pub p99_us: f64,
    /// 99.9th percentile (as `p50_us`), µs.
    pub p999_us: f64,
    /// Maximum, µs.
    pub max_us: f64,
    /// Mean, µs.
    pub mean_us: f64,
}

/// One process's timing in `timing.json` ([`rig_msgs::TimingReport`]).
#[derive(Debug, Serialize)]
pub struct ProcessTimingJson {
    /// The process (`plant-proc`, `disturbance-proc`, `controller-proc`,
    /// `esc-bridge`).
    pub process: &'static str,
    /// Ticks the process timed.
    pub ticks: u64,
    /// Deadline misses after the start-up grace window (`--grace-ticks`).
    pub misses: u64,
    /// Deadline misses inside the grace window (counted, never acted on).
    pub grace_misses: u64,
    /// First tick that missed its deadline (null: none).
    pub first_miss_tick: Option<u64>,
    /// Heap allocations inside the process's tick loop (contract: 0).
    pub loop_allocations: u64,
    /// Realtime: wake-up minus release; lockstep: time blocked on the chain.
    pub lateness: LatencyJson,
    /// From input received to output sent.
    pub execution: LatencyJson,
    /// Its resident memory over the run, sampled by the launcher.
    pub rss: RssJson,
}

pub(super) fn latency_json(report: &rig_msgs::LatencyReport) -> LatencyJson {
    LatencyJson {
        p50_us: report.p50_us,
        p99_us: report.p99_us,
        p999_us: report.p999_us,
        max_us: report.max_us,
        mean_us: report.mean_us,
    }
}
