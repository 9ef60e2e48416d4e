//! The first measurement of `rig bench`, and how every later one starts the
//! rig: the in-process loop against the four-process rig in lockstep, both
//! without a telemetry file.

use std::path::Path;
use std::time::Instant;

use clap::Parser;

use super::BenchError;
use crate::launch::{LaunchOptions, READY_TIMEOUT, RunTiming, launch};
use crate::rerun::RerunRecorder;
use crate::resolve::RunArgs;
use crate::sim::Simulation;
use rig_scenario::Scenario;

#[derive(Parser)]
struct RunArgsCli {
    #[command(flatten)]
    run: RunArgs,
}

/// The in-process loop's ticks per second over the scenario's `ticks`.
pub(super) fn in_process(scenario: &Scenario, ticks: u64) -> Result<f64, BenchError> {
    let mut simulation = Simulation::new(scenario)?;
    let started = Instant::now();
    for _ in 0..simulation.ticks() {
        simulation.step().map_err(BenchError::Stale)?;
    }
    Ok(ticks as f64 / started.elapsed().as_secs_f64())
}

fn run_args(argv: Vec<String>) -> RunArgs {
    RunArgsCli::parse_from(std::iter::once("rig".to_string()).chain(argv)).run
}

/// `rig run` arguments of a benchmark run.
pub(super) fn rig_argv(
    scenario: &str,
    id: u16,
    spin_us: u64,
    duration_s: f64,
    extra: &[String],
) -> Vec<String> {
    let mut argv = vec![
        scenario.to_string(),
        "--rig-id".to_string(),
        format!("bench{id}"),
        "--duration-s".to_string(),
        duration_s.to_string(),
        "--spin-us".to_string(),
        spin_us.to_string(),
    ];
    argv.extend_from_slice(extra);
    argv
}

/// Runs the four-process rig and returns its timing.
pub(super) fn launch_measured(
    argv: Vec<String>,
    out_dir: &Path,
    telemetry: bool,
    rerun: Option<RerunRecorder>,
) -> Result<RunTiming, BenchError> {
    let args = run_args(argv);
    launch(LaunchOptions {
        args: &args,
        out_dir,
        telemetry,
        progress: None,
        can: None,
        ready_timeout: READY_TIMEOUT,
        rerun,
    })
    .map(|outcome| outcome.timing)
    .map_err(|error| BenchError::Launch(Box::new(error)))
}
