//! `rig sim`: one scenario in one process, with a progress bar; writes
//! telemetry.csv and metrics.json and prints the run's summary.

use std::path::{Path, PathBuf};
use std::time::Instant;

use rig::rerun::{Delivery, RerunRecorder};
use rig::run::{RunOptions, run};
use rig_scenario::ControllerChoice;

use super::{load, open_session, print_summary, progress_bar};
use crate::cli::{Failure, RerunArgs};

/// The arguments of `rig sim`.
#[derive(clap::Args)]
pub struct SimArgs {
    /// Scenario file (TOML).
    scenario: PathBuf,
    /// Attitude law: adrc, ladrc, pid or pid-weak (default: the scenario's).
    #[arg(long)]
    controller: Option<ControllerChoice>,
    /// Output folder (default: out/<scenario>/<controller>).
    #[arg(long)]
    out: Option<PathBuf>,
    /// Override the scenario seed.
    #[arg(long)]
    seed: Option<u64>,
    /// Override the scenario duration, s (as `rig run --duration-s`).
    #[arg(long)]
    duration_s: Option<f64>,
    #[command(flatten)]
    rerun: RerunArgs,
}

/// Runs `rig sim`.
pub fn execute(args: SimArgs) -> Result<(), Failure> {
    let SimArgs {
        scenario: path,
        controller,
        out,
        seed,
        duration_s,
        rerun,
    } = args;
    let rerun_sinks = rerun.sinks()?;
    let mut scenario = load(&path, seed)?;
    if let Some(ControllerChoice(kind)) = controller {
        scenario.controller.kind = kind;
    }
    if let Some(duration_s) = duration_s {
        scenario.scenario.duration_s = duration_s;
        scenario
            .validate()
            .map_err(|source| rig_scenario::ScenarioError::Invalid {
                path: path.clone(),
                source,
            })
            .map_err(Failure::input)?;
    }
    let out = out.unwrap_or_else(|| {
        Path::new("out")
            .join(&scenario.scenario.name)
            .join(scenario.controller.kind.name())
    });
    let bar = progress_bar(
        scenario.ticks(),
        format!(
            "{} / {}",
            scenario.scenario.name,
            scenario.controller.kind.name()
        ),
    )?;
    let started = Instant::now();
    let mut on_progress = |done: u64| bar.set_position(done);
    let id = format!(
        "{}-{}",
        scenario.scenario.name,
        scenario.controller.kind.name()
    );
    let session = open_session(&id, &rerun_sinks, &[""], false)?;
    let mut recorder = session
        .as_ref()
        .map(|session| {
            RerunRecorder::new(
                session,
                "",
                &scenario.vehicle,
                Delivery::Backpressure,
                false,
            )
            .map_err(Failure::output)
        })
        .transpose()?;
    let mut record_error = None;
    let mut on_record = |record: &rig::TickRecord| {
        if let Some(recorder) = recorder.as_mut()
            && record_error.is_none()
            && let Err(error) = recorder.push(record)
        {
            record_error = Some(error);
        }
    };
    let result = run(
        &scenario,
        RunOptions {
            out_dir: Some(&out),
            telemetry: true,
            trace: false,
            progress: Some(&mut on_progress),
            observer: Some(&mut on_record),
        },
    )
    .map_err(Failure::run)?;
    bar.finish_and_clear();
    if let Some(error) = record_error {
        return Err(Failure::output(error));
    }
    if let (Some(recorder), Some(session)) = (recorder, session) {
        let summary = recorder.finish().map_err(Failure::output)?;
        session.finish().map_err(Failure::output)?;
        println!("recorded {} ticks to Rerun", summary.ticks_sent);
    }
    print_summary(&result.metrics, started.elapsed().as_secs_f64());
    println!(
        "wrote {}/telemetry.csv and {}/metrics.json",
        out.display(),
        out.display()
    );
    Ok(())
}
