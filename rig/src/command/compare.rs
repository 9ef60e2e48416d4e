//! `rig compare`: every attitude law on one scenario and seed; prints the
//! markdown table and writes it with a figure. [`compare_one`] is also the
//! per-scenario step of `rig report`.

use std::path::{Path, PathBuf};
use std::time::Instant;

use rig::compare::{self, Comparison};
use rig::rerun::RerunSink;

use super::{load, open_session};
use crate::cli::{Failure, RerunArgs};

/// The arguments of `rig compare`.
#[derive(clap::Args)]
pub struct CompareArgs {
    scenario: PathBuf,
    /// Output folder (default: out/<scenario>).
    #[arg(long)]
    out: Option<PathBuf>,
    /// Every controller goes into one recording, each under its own
    /// name (`adrc/…`, `pid/…`), laid out side by side.
    #[command(flatten)]
    rerun: RerunArgs,
}

/// Runs `rig compare`.
pub fn execute(args: CompareArgs) -> Result<(), Failure> {
    let CompareArgs {
        scenario,
        out,
        rerun,
    } = args;
    let sinks = rerun.sinks()?;
    let out_dir = match &out {
        Some(dir) => dir.clone(),
        None => Path::new("out").join(&load(&scenario, None)?.scenario.name),
    };
    let comparison = compare_one(&scenario, &out_dir, true, &sinks)?;
    println!("{}", comparison.markdown_table());
    println!(
        "wrote {}/comparison.md and {}/comparison.png",
        out_dir.display(),
        out_dir.display()
    );
    Ok(())
}

/// Compares every controller on the scenario at `path`, writing to `out`
/// (with each controller's telemetry.csv when `telemetry`), recording to
/// `rerun_sinks` if any; reports the wall time on stderr.
pub fn compare_one(
    path: &Path,
    out: &Path,
    telemetry: bool,
    rerun_sinks: &[RerunSink],
) -> Result<Comparison, Failure> {
    let scenario = load(path, None)?;
    let started = Instant::now();
    let output = compare::CompareOutput {
        dir: out,
        telemetry,
    };
    let prefixes: Vec<&str> = controller_proc::ControllerKind::ALL
        .iter()
        .map(|kind| kind.name())
        .collect();
    let session = open_session(
        &format!("compare-{}", scenario.scenario.name),
        rerun_sinks,
        &prefixes,
        false,
    )?;
    let comparison =
        compare::compare(&scenario, Some(output), session.as_ref()).map_err(Failure::compare)?;
    if let Some(session) = session {
        session.finish().map_err(Failure::output)?;
        println!(
            "recorded {} controllers to Rerun, side by side",
            prefixes.len()
        );
    }
    eprintln!(
        "{}: compared in {:.2} s wall",
        scenario.scenario.name,
        started.elapsed().as_secs_f64()
    );
    Ok(comparison)
}
