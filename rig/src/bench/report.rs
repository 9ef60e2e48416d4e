//! What `rig bench` found: the report (`bench.json`) and its tables on
//! stdout.

use std::path::{Path, PathBuf};

use rig_ipc::realtime::TimerBaseline;
use serde::Serialize;

use super::BenchError;
use super::rerun_cost::RECORDING_CPU_REPETITIONS;
use crate::launch::RunTiming;

/// Every figure of one `rig bench`, as written to `bench.json`.
#[derive(Serialize)]
pub struct BenchReport {
    /// Ticks per measurement.
    pub ticks: u64,
    /// Yield-poll budget of every process, µs.
    pub spin_us: u64,
    /// The in-process loop.
    pub in_process_ticks_per_s: f64,
    /// The four-process rig over iceoryx2, lockstep.
    pub four_process_iceoryx2_ticks_per_s: f64,
    /// Four-process over in-process throughput.
    pub four_process_vs_in_process: f64,
    /// The bare tick chain over iceoryx2.
    pub chain_iceoryx2_ticks_per_s: f64,
    /// The bare tick chain over UDP loopback.
    pub chain_udp_ticks_per_s: f64,
    /// iceoryx2 over UDP throughput of the bare chain.
    pub iceoryx2_vs_udp: f64,
    /// The cost of recording to Rerun (`--rerun-reps` > 0).
    pub rerun_cost: Option<RerunCost>,
    /// The lockstep rig beside CPU-bound jobs (`--contention-jobs` > 0).
    pub contended: Option<Contended>,
    /// An empty loop paced like the plant, for as long as the soak.
    pub timer_baseline: Option<TimerBaseline>,
    /// The realtime soak's timing (`--realtime-s` > 0).
    pub realtime: Option<RunTiming>,
    /// The soak's misses against the floor's (`--realtime-s` > 0).
    pub realtime_margin: Option<RealtimeMargin>,
}

/// The realtime soak's misses against the machine's floor: a tick needs all
/// four processes in time, so the worst of them is the rig's figure.
#[derive(Debug, PartialEq, Serialize)]
pub struct RealtimeMargin {
    /// The process that missed most deadlines (after its grace window).
    pub worst_process: &'static str,
    /// Its misses.
    pub worst_process_misses: u64,
    /// The empty paced loop's misses over as many ticks. It has no grace
    /// window, so it counts the first `--grace-ticks` (100) that the
    /// processes leave out: if anything, the ratio flatters the rig.
    pub floor_misses: u64,
    /// `worst_process_misses / floor_misses`; absent when the floor
    /// missed none.
    pub ratio_to_floor: Option<f64>,
}

impl RealtimeMargin {
    /// The margin of the processes' `(name, misses)` over the floor's
    /// misses; `None` without processes.
    pub fn of(
        floor_misses: u64,
        processes: impl IntoIterator<Item = (&'static str, u64)>,
    ) -> Option<Self> {
        // The first of equals: the plant before its consumers, as launched.
        let (worst_process, worst_process_misses) = processes.into_iter().reduce(
            |worst, process| {
                if process.1 > worst.1 { process } else { worst }
            },
        )?;
        Some(Self {
            worst_process,
            worst_process_misses,
            floor_misses,
            ratio_to_floor: (floor_misses > 0)
                .then(|| worst_process_misses as f64 / floor_misses as f64),
        })
    }
}

/// The lockstep rig beside CPU-bound jobs.
#[derive(Serialize)]
pub struct Contended {
    /// CPU-bound jobs beside the run.
    pub jobs: usize,
    /// The four-process rig's lockstep throughput beside them.
    pub ticks_per_s: f64,
    /// That over the idle run's (`four_process_iceoryx2_ticks_per_s`).
    pub vs_idle: f64,
    /// The CPU the pinned runs put the four processes on (`--rig-cpu`).
    pub rig_cpu: usize,
    /// Pinned, idle.
    pub pinned_idle_ticks_per_s: f64,
    /// Pinned, beside the jobs.
    pub pinned_ticks_per_s: f64,
}

/// Lockstep throughput without and with `--rerun save`, medians.
#[derive(Serialize)]
pub struct RerunCost {
    /// Pairs of runs.
    pub repetitions: usize,
    /// Ticks of each run.
    pub ticks_per_run: u64,
    /// Median throughput without recording.
    pub lockstep_without_ticks_per_s: f64,
    /// Median throughput with `--rerun save`.
    pub lockstep_with_rerun_ticks_per_s: f64,
    /// Median over the pairs of 1 − with / without.
    pub throughput_cost: f64,
    /// 1 − (median with) / (median without).
    pub cost_of_medians: f64,
    /// The lowest cost of a pair.
    pub lowest_pair_cost: f64,
    /// The highest cost of a pair.
    pub highest_pair_cost: f64,
    /// CPU time (user + system, every thread) of recording one tick,
    /// µs: the median of in-process runs that only record (no rig to
    /// compete with), the figure the cost above follows.
    pub recording_cpu_us_per_tick: f64,
}

impl BenchReport {
    /// Prints the report as markdown tables on stdout.
    pub fn print(&self) {
        let (ticks, spin_us) = (self.ticks, self.spin_us);
        println!(
            "| measurement ({ticks} ticks, spin {spin_us} µs) | ticks/s | µs/tick | × real time |"
        );
        println!("|---|---:|---:|---:|");
        for (name, rate) in [
            ("in-process loop", self.in_process_ticks_per_s),
            (
                "four-process rig, iceoryx2, lockstep",
                self.four_process_iceoryx2_ticks_per_s,
            ),
            ("tick chain only, iceoryx2", self.chain_iceoryx2_ticks_per_s),
            ("tick chain only, UDP loopback", self.chain_udp_ticks_per_s),
        ] {
            println!(
                "| {name} | {rate:.0} | {:.1} | {:.0} |",
                1e6 / rate,
                rate / 1000.0
            );
        }
        println!(
            "\nfour-process / in-process: {:.3}; iceoryx2 / UDP (chain): {:.2}",
            self.four_process_vs_in_process, self.iceoryx2_vs_udp
        );
        if let Some(contended) = &self.contended {
            println!(
                "\nlockstep beside {} CPU-bound jobs: {:.0} ticks/s, {:.1}× real time, {:.2} of idle",
                contended.jobs,
                contended.ticks_per_s,
                contended.ticks_per_s / 1000.0,
                contended.vs_idle
            );
            println!(
                "with --rig-cpu {}: {:.0} ticks/s idle, {:.0} ticks/s beside the jobs ({:.1}× real time)",
                contended.rig_cpu,
                contended.pinned_idle_ticks_per_s,
                contended.pinned_ticks_per_s,
                contended.pinned_ticks_per_s / 1000.0
            );
        }
        if let Some(cost) = &self.rerun_cost {
            println!(
                "\nRerun recording (lockstep, {} pairs of {}-tick runs): median {:.0} ticks/s without, {:.0} with --rerun save ({:.1} % less); cost {:.1} % (median of the pairs; lowest {:.1} %, highest {:.1} %)",
                cost.repetitions,
                cost.ticks_per_run,
                cost.lockstep_without_ticks_per_s,
                cost.lockstep_with_rerun_ticks_per_s,
                100.0 * cost.cost_of_medians,
                100.0 * cost.throughput_cost,
                100.0 * cost.lowest_pair_cost,
                100.0 * cost.highest_pair_cost
            );
            println!(
                "Recording alone: {:.2} µs of CPU per tick (median of {RECORDING_CPU_REPETITIONS} in-process recordings of {} ticks), against {:.1} µs per tick of the unrecorded lockstep rig",
                cost.recording_cpu_us_per_tick,
                cost.ticks_per_run,
                1e6 / cost.lockstep_without_ticks_per_s
            );
        }
        if let Some(timing) = &self.realtime {
            println!("\nrealtime soak: {} ticks", timing.ticks);
            println!(
                "| process | misses | grace | lateness p50 | p99 | p99.9 | max | execution p50 | p99 |"
            );
            println!("|---|---:|---:|---:|---:|---:|---:|---:|---:|");
            if let Some(baseline) = &self.timer_baseline {
                let late = &baseline.lateness;
                println!(
                    "| empty loop, same pacing (the machine's floor) | {} | – | {:.0} µs | {:.0} µs | {:.0} µs | {:.0} µs | – | – |",
                    baseline.misses, late.p50_us, late.p99_us, late.p999_us, late.max_us
                );
            }
            for process in &timing.processes {
                println!(
                    "| {} | {} | {} | {:.0} µs | {:.0} µs | {:.0} µs | {:.0} µs | {:.0} µs | {:.0} µs |",
                    process.process,
                    process.misses,
                    process.grace_misses,
                    process.lateness.p50_us,
                    process.lateness.p99_us,
                    process.lateness.p999_us,
                    process.lateness.max_us,
                    process.execution.p50_us,
                    process.execution.p99_us
                );
            }
        }
        if let Some(margin) = &self.realtime_margin {
            let ratio = margin.ratio_to_floor.map_or_else(
                || "the floor missed none".to_string(),
                |ratio| format!("{ratio:.1}× the floor"),
            );
            println!(
                "\nrig / floor: {} missed {} deadlines, the floor {}: {ratio}",
                margin.worst_process, margin.worst_process_misses, margin.floor_misses
            );
        }
    }

    /// Writes `bench.json` into `out` (created if missing) and returns its
    /// path.
    pub fn write(&self, out: &Path) -> Result<PathBuf, BenchError> {
        write_json(self, out, "bench.json")
    }
}

/// Writes `report` as pretty JSON to `out/name` (`out` created if
/// missing) and returns its path.
pub(super) fn write_json(
    report: &impl Serialize,
    out: &Path,
    name: &str,
) -> Result<PathBuf, BenchError> {
    std::fs::create_dir_all(out)?;
    let path = out.join(name);
    std::fs::write(&path, serde_json::to_string_pretty(report)?)?;
    Ok(path)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_margin_is_the_worst_process_over_the_floor() {
        let processes = [
            ("plant-proc", 27),
            ("disturbance-proc", 6),
            ("esc-bridge", 27),
        ];
        assert_eq!(
            RealtimeMargin::of(9, processes),
            Some(RealtimeMargin {
                worst_process: "plant-proc",
                worst_process_misses: 27,
                floor_misses: 9,
                ratio_to_floor: Some(3.0),
            })
        );
        let none_missed = RealtimeMargin::of(0, processes).expect("processes");
        assert_eq!(none_missed.ratio_to_floor, None);
        assert_eq!(RealtimeMargin::of(3, []), None);
    }
}
