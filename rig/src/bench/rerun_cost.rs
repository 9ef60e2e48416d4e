//! The cost of recording to Rerun, measured two ways: lockstep runs of the
//! rig without and with `--rerun save`, in alternating pairs; and the CPU
//! time of recording alone, in this process, with no rig to compete with.

use std::path::Path;
use std::time::Instant;

use super::lockstep::{launch_measured, rig_argv};
use super::report::RerunCost;
use super::{BenchError, BenchOptions};
use crate::rerun::{Delivery, RerunRecorder, RerunSession, RerunSink};
use crate::sim::{Simulation, TickRecord};
use rig_scenario::Scenario;

/// In-process recordings timed for [`RerunCost::recording_cpu_us_per_tick`].
pub(super) const RECORDING_CPU_REPETITIONS: usize = 7;

/// User + system CPU time of this process so far (every thread), s.
fn process_cpu_s() -> f64 {
    // SAFETY: getrusage only writes the struct it is given.
    let mut usage: libc::rusage = unsafe { std::mem::zeroed() };
    if unsafe { libc::getrusage(libc::RUSAGE_SELF, &mut usage) } != 0 {
        return f64::NAN;
    }
    let seconds = |time: libc::timeval| time.tv_sec as f64 + time.tv_usec as f64 * 1e-6;
    seconds(usage.ru_utime) + seconds(usage.ru_stime)
}

/// A lockstep recording (with per-tick timing) of one run to `rrd`, as
/// `rig run --rerun save` makes it.
fn open_recording(
    recording: &str,
    rrd: &Path,
    vehicle: &plant_proc::VehicleParams,
) -> Result<(RerunSession, RerunRecorder), BenchError> {
    let session = RerunSession::open(
        recording,
        &[RerunSink::Save(rrd.to_path_buf())],
        &[""],
        true,
    )?;
    let recorder = RerunRecorder::new(&session, "", vehicle, Delivery::Backpressure, true)?;
    Ok((session, recorder))
}

/// Records `records` to an `.rrd` in this process `repetitions` times
/// and returns the median CPU time per tick, µs.
fn recording_cpu_us_per_tick(
    scenario: &Scenario,
    records: &[TickRecord],
    repetitions: usize,
    rrd: &Path,
) -> Result<f64, BenchError> {
    let mut per_tick = Vec::with_capacity(repetitions);
    for rep in 0..repetitions {
        let started = process_cpu_s();
        let (session, mut recorder) =
            open_recording(&format!("bench-cpu-{rep}"), rrd, &scenario.vehicle)?;
        for record in records {
            recorder.push(record)?;
        }
        recorder.finish()?;
        session.finish()?;
        per_tick.push((process_cpu_s() - started) / records.len().max(1) as f64 * 1e6);
    }
    Ok(median(&mut per_tick))
}

fn median(values: &mut [f64]) -> f64 {
    values.sort_by(f64::total_cmp);
    match values.len() {
        0 => f64::NAN,
        n if !n.is_multiple_of(2) => values[n / 2],
        n => 0.5 * (values[n / 2 - 1] + values[n / 2]),
    }
}

/// Measures the recording's cost on `scenario` (at the path `scenario_arg`,
/// rig id `id`); `None` when `options.rerun_reps` is 0.
pub(super) fn measure(
    options: &BenchOptions<'_>,
    scenario: &Scenario,
    scenario_arg: &str,
    id: u16,
) -> Result<Option<RerunCost>, BenchError> {
    let BenchOptions {
        spin_us,
        rerun_reps,
        rerun_ticks,
        out,
        ..
    } = *options;
    // The cost of recording to Rerun: lockstep runs without and with
    // `--rerun save`, alternating. The cost is the median over the pairs
    // of 1 − with/without: this shared VM's speed drifts by ±15 %
    // between runs, and a pair's two runs are seconds apart. A recorded
    // run's time includes draining the recorder and flushing the file.
    let rerun_duration_s = rerun_ticks as f64 / 1000.0;
    let mut plain_rates = Vec::with_capacity(rerun_reps);
    let mut recorded_rates = Vec::with_capacity(rerun_reps);
    let mut pair_costs = Vec::with_capacity(rerun_reps);
    let run_plain = || -> Result<f64, BenchError> {
        Ok(launch_measured(
            rig_argv(scenario_arg, id, spin_us, rerun_duration_s, &[]),
            &out.join("rerun-off"),
            false,
            None,
        )?
        .ticks_per_s)
    };
    let run_recorded = |rep: usize| -> Result<f64, BenchError> {
        let rrd = out.join(format!("rerun-on/run{rep}.rrd"));
        let (session, recorder) = open_recording(&format!("bench-{rep}"), &rrd, &scenario.vehicle)?;
        let recorded = launch_measured(
            rig_argv(scenario_arg, id, spin_us, rerun_duration_s, &[]),
            &out.join("rerun-on"),
            false,
            Some(recorder),
        )?;
        let flush_started = Instant::now();
        session.finish()?;
        let summary = recorded.rerun.unwrap_or_default();
        if summary.ticks_sent != rerun_ticks {
            return Err(BenchError::RecordedTicks {
                sent: summary.ticks_sent,
                expected: rerun_ticks,
            });
        }
        let recorded_s = recorded.wall_s + summary.drain_s + flush_started.elapsed().as_secs_f64();
        Ok(rerun_ticks as f64 / recorded_s)
    };
    for rep in 0..rerun_reps {
        // Every other pair records first, so a drift of the machine's
        // speed within a pair does not always favour the same side.
        let (without, with) = if rep % 2 == 0 {
            let without = run_plain()?;
            (without, run_recorded(rep)?)
        } else {
            let with = run_recorded(rep)?;
            (run_plain()?, with)
        };
        plain_rates.push(without);
        recorded_rates.push(with);
        pair_costs.push(1.0 - with / without);
        eprintln!(
            "rerun cost, pair {}: {without:.0} ticks/s without, {with:.0} with recording ({:.1} %)",
            rep + 1,
            100.0 * (1.0 - with / without)
        );
    }
    if rerun_reps == 0 {
        return Ok(None);
    }
    // The recording's own CPU per tick, without a rig to compete with: the
    // same ticks (computed in-process, as the rig computes them), recorded
    // in this process.
    let recording_cpu_us = {
        let mut scenario = scenario.clone();
        scenario.scenario.duration_s = rerun_duration_s;
        let mut simulation = Simulation::new(&scenario)?;
        let records = (0..simulation.ticks())
            .map(|_| simulation.step())
            .collect::<Result<Vec<_>, _>>()
            .map_err(BenchError::Stale)?;
        let cpu = recording_cpu_us_per_tick(
            &scenario,
            &records,
            RECORDING_CPU_REPETITIONS,
            &out.join("rerun-cpu.rrd"),
        )?;
        eprintln!("recording CPU: {cpu:.2} µs per tick");
        cpu
    };
    let (lowest, highest) = pair_costs
        .iter()
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(low, high), cost| {
            (low.min(*cost), high.max(*cost))
        });
    let without = median(&mut plain_rates);
    let with = median(&mut recorded_rates);
    Ok(Some(RerunCost {
        repetitions: rerun_reps,
        ticks_per_run: rerun_ticks,
        lockstep_without_ticks_per_s: without,
        lockstep_with_rerun_ticks_per_s: with,
        throughput_cost: median(&mut pair_costs),
        cost_of_medians: 1.0 - with / without,
        lowest_pair_cost: lowest,
        highest_pair_cost: highest,
        recording_cpu_us_per_tick: recording_cpu_us,
    }))
}
