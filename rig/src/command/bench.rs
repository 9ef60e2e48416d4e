//! `rig bench`: the command-line side of the benchmark in `rig::bench` —
//! its flags, and the report printed and written to `bench.json`.

use std::path::PathBuf;

use rig::bench::{BenchOptions, bench, memory_soak};

use crate::cli::Failure;

/// The arguments of `rig bench`.
#[derive(clap::Args)]
pub struct BenchArgs {
    /// Scenario for the in-process and four-process runs.
    #[arg(default_value = "scenarios/hover-waves.toml")]
    scenario: PathBuf,
    /// Ticks per measurement.
    #[arg(long, default_value_t = 30_000)]
    ticks: u64,
    /// Yield-poll budget of every process, µs.
    #[arg(long, default_value_t = 50)]
    spin_us: u64,
    /// Also run a realtime soak of this many seconds (0: skip).
    #[arg(long, default_value_t = 0.0)]
    realtime_s: f64,
    /// SCHED_FIFO priority for the realtime soak (refused → warning).
    #[arg(long)]
    sched_fifo: Option<u8>,
    /// Output folder (bench.json and the runs' files).
    #[arg(long, default_value = "out/bench")]
    out: PathBuf,
    /// Pairs of lockstep runs, one without and one with `--rerun save`
    /// (every other pair in the other order), for the recording's cost
    /// (0: skip).
    #[arg(long, default_value_t = 31)]
    rerun_reps: usize,
    /// Ticks per run of the recording's cost: longer than `--ticks`,
    /// since the cost shows in the steady state of batches going out.
    #[arg(long, default_value_t = 100_000)]
    rerun_ticks: u64,
    /// CPU-bound jobs (spinning threads) beside a second lockstep run, as
    /// a build beside CI's tests (0: skip).
    #[arg(long, default_value_t = 2)]
    contention_jobs: usize,
    /// Instead of the measurements: a memory soak, one lockstep run of this
    /// many ticks (at least 20000, at most 86400000) with every process's
    /// RSS sampled; fails (exit 4) when one spreads by more than 1 MiB
    /// after the 10000-tick warm-up or a tick loop allocates. Writes
    /// soak.json.
    #[arg(long, value_parser = clap::value_parser!(u64).range(20_000..=86_400_000))]
    soak_ticks: Option<u64>,
}

/// Runs `rig bench`.
pub fn execute(args: BenchArgs) -> Result<(), Failure> {
    if let Some(ticks) = args.soak_ticks {
        let report =
            memory_soak(&args.scenario, ticks, args.spin_us, &args.out).map_err(Failure::bench)?;
        report.print();
        let path = report.write(&args.out).map_err(Failure::bench)?;
        println!("\nwrote {}", path.display());
        return report.verdict().map_err(Failure::bench);
    }
    let options = BenchOptions {
        scenario: &args.scenario,
        ticks: args.ticks,
        spin_us: args.spin_us,
        realtime_s: args.realtime_s,
        sched_fifo: args.sched_fifo,
        rerun_reps: args.rerun_reps,
        rerun_ticks: args.rerun_ticks,
        contention_jobs: args.contention_jobs,
        out: &args.out,
    };
    let report = bench(&options).map_err(Failure::bench)?;
    report.print();
    let path = report.write(&args.out).map_err(Failure::bench)?;
    println!("\nwrote {}", path.display());
    Ok(())
}
