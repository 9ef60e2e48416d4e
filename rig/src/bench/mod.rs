//! `rig bench`: the throughput of the rig's transports, measured side by
//! side in one run, and the `chain-bench` roles it starts.
//!
//! The measurements, in the order they run, each in its own module:
//! 1. `lockstep`: the in-process loop, then the four-process rig over
//!    iceoryx2 in lockstep (recorder on, no CSV);
//! 2. `rerun_cost`: what recording to Rerun costs the lockstep rig, and
//!    the recording's own CPU per tick; `contention`: the lockstep rig
//!    again with CPU-bound jobs beside it;
//! 3. [`chain`]: the bare tick chain over iceoryx2 and over UDP loopback,
//!    four `chain-bench` processes per transport;
//! 4. `soak`: optionally, a realtime soak after the machine's own timer
//!    baseline.
//!
//! [`memory_soak`] is a mode of its own (`rig bench --soak-ticks N`): a
//! long lockstep run with every process's memory watched.
//!
//! `report` holds what they find: `bench.json` and its tables.

pub mod chain;
mod contention;
mod error;
mod lockstep;
mod memory_soak;
mod report;
mod rerun_cost;
mod soak;

use std::path::Path;

use rig_scenario::Scenario;

pub use error::BenchError;
pub use memory_soak::{RSS_TOLERANCE_KIB, SoakProcess, SoakReport, memory_soak};
pub use report::{BenchReport, Contended, RealtimeMargin, RerunCost};

/// What `rig bench` measures, and where its runs write.
#[derive(Clone, Copy, Debug)]
pub struct BenchOptions<'a> {
    /// Scenario for the in-process and four-process runs.
    pub scenario: &'a Path,
    /// Ticks per measurement.
    pub ticks: u64,
    /// Yield-poll budget of every process, µs.
    pub spin_us: u64,
    /// Length of the realtime soak, s (not above 0: no soak).
    pub realtime_s: f64,
    /// SCHED_FIFO priority for the realtime soak (refused → warning).
    pub sched_fifo: Option<u8>,
    /// Pairs of lockstep runs without and with recording (0: skip).
    pub rerun_reps: usize,
    /// Ticks per run of the recording's cost.
    pub rerun_ticks: u64,
    /// CPU-bound jobs beside the lockstep run under contention (0: skip).
    pub contention_jobs: usize,
    /// Output folder: `bench.json` and the runs' files.
    pub out: &'a Path,
}

/// Runs every measurement, reporting progress on stderr, and returns the
/// report (printed and written by the caller: [`BenchReport::print`],
/// [`BenchReport::write`]).
pub fn bench(options: &BenchOptions<'_>) -> Result<BenchReport, BenchError> {
    let BenchOptions {
        scenario: scenario_path,
        ticks,
        spin_us,
        out,
        ..
    } = *options;
    let duration_s = ticks as f64 / 1000.0;
    let mut scenario = Scenario::load(scenario_path)?;
    scenario.scenario.duration_s = duration_s;
    scenario.validate()?;

    // 1. In-process loop (no telemetry file, as the four-process run below).
    let in_process = lockstep::in_process(&scenario, ticks)?;
    eprintln!("in-process loop: {in_process:.0} ticks/s");

    // 2. The four-process rig, lockstep, recorder on, no CSV.
    let id = (std::process::id() % 1000) as u16;
    let scenario_arg = scenario_path.display().to_string();
    let lockstep = lockstep::launch_measured(
        lockstep::rig_argv(&scenario_arg, id, spin_us, duration_s, &[]),
        &out.join("lockstep"),
        false,
        None,
    )?;
    let four_process = lockstep.ticks_per_s;
    eprintln!("four-process rig (iceoryx2, lockstep): {four_process:.0} ticks/s");

    // 2b, 2c. The cost of recording to Rerun.
    let rerun_cost = rerun_cost::measure(options, &scenario, &scenario_arg, id)?;

    // 2d. The same lockstep run with CPU-bound jobs beside it, then pinned
    // (`--rig-cpu`) idle and beside them.
    let contended = match options.contention_jobs {
        0 => None,
        jobs => Some(contention::contended(
            &scenario_arg,
            id,
            spin_us,
            ticks,
            jobs,
            four_process,
            out,
        )?),
    };

    // 3. The bare tick chain over iceoryx2 and over UDP loopback.
    let chain_iceoryx2 = chain::chain("iceoryx2", id, ticks, spin_us)?;
    eprintln!("tick chain over iceoryx2: {chain_iceoryx2:.0} ticks/s");
    let chain_udp = chain::chain("udp", id, ticks, spin_us)?;
    eprintln!("tick chain over UDP loopback: {chain_udp:.0} ticks/s");

    // 4. Optional realtime soak.
    let (timer_baseline, realtime) = soak::soak(options, &scenario_arg, id)?;

    Ok(BenchReport {
        ticks,
        spin_us,
        in_process_ticks_per_s: in_process,
        four_process_iceoryx2_ticks_per_s: four_process,
        four_process_vs_in_process: four_process / in_process,
        chain_iceoryx2_ticks_per_s: chain_iceoryx2,
        chain_udp_ticks_per_s: chain_udp,
        iceoryx2_vs_udp: chain_iceoryx2 / chain_udp,
        rerun_cost,
        contended,
        realtime_margin: timer_baseline.as_ref().zip(realtime.as_ref()).and_then(
            |(floor, realtime)| {
                RealtimeMargin::of(
                    floor.misses,
                    realtime
                        .processes
                        .iter()
                        .map(|process| (process.process, process.misses)),
                )
            },
        ),
        timer_baseline,
        realtime,
    })
}
