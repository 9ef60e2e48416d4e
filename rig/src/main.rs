//! `rig`: the quadrig command line.
//!
//! Exit codes: 0 success; 2 bad input (command line or scenario file);
//! 3 an output could not be written; 4 the run itself failed.

use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::time::Instant;

use anyhow::Context as _;
use clap::{Parser, Subcommand};
use indicatif::{ProgressBar, ProgressStyle};

use rig::compare::{self, CompareError, Comparison};
use rig::launch::{LaunchOptions, launch};
use rig::metrics::RunMetrics;
use rig::process::RunArgs;
use rig::run::{RunError, RunOptions, run};
use rig::scenario::{ControllerChoice, Scenario};

#[derive(Parser)]
#[command(
    name = "rig",
    version,
    about = "quadrig: hardware-in-the-loop rig for a shipboard quadrotor"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Run a scenario in one process; writes telemetry.csv and metrics.json.
    Sim {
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
    },
    /// Run every attitude law on the same scenario and seed; writes a table and a figure.
    Compare {
        scenario: PathBuf,
        /// Output folder (default: out/<scenario>).
        #[arg(long)]
        out: Option<PathBuf>,
    },
    /// Run the scenario as four processes over iceoryx2 (lockstep or realtime);
    /// writes telemetry.csv, metrics.json and timing.json.
    Run {
        #[command(flatten)]
        run: RunArgs,
        /// Output folder (default: out/<scenario>/run-<mode>).
        #[arg(long)]
        out: Option<PathBuf>,
    },
    /// Compare on every scenario of a folder and regenerate the README's results section.
    Report {
        /// Folder of scenario files.
        #[arg(long, default_value = "scenarios")]
        scenarios: PathBuf,
        /// Output folder for per-scenario results and figures.
        #[arg(long, default_value = "results")]
        out: PathBuf,
        /// README to update between its results markers.
        #[arg(long, default_value = "README.md")]
        readme: PathBuf,
    },
}

/// A failure with the exit code it maps to.
struct Failure {
    code: u8,
    error: anyhow::Error,
}

impl Failure {
    fn input(error: impl Into<anyhow::Error>) -> Self {
        Self {
            code: 2,
            error: error.into(),
        }
    }
    fn output(error: impl Into<anyhow::Error>) -> Self {
        Self {
            code: 3,
            error: error.into(),
        }
    }
    fn run(error: RunError) -> Self {
        let code = match error {
            RunError::Invalid(_) => 2,
            RunError::Output { .. } => 3,
            RunError::Stale(_) => 4,
        };
        Self {
            code,
            error: error.into(),
        }
    }
    fn compare(error: CompareError) -> Self {
        match error {
            CompareError::Run { controller, source } => {
                let mut failure = Self::run(source);
                failure.error = failure.error.context(format!("controller {controller}"));
                failure
            }
            CompareError::Output { .. } => Self::output(error),
        }
    }
}

fn load(path: &Path, seed: Option<u64>) -> Result<Scenario, Failure> {
    let mut scenario = Scenario::load(path).map_err(Failure::input)?;
    if let Some(seed) = seed {
        scenario.scenario.seed = seed;
    }
    Ok(scenario)
}

fn degrees(value: f64) -> String {
    format!("{:.4}", value.to_degrees())
}

fn print_summary(metrics: &RunMetrics, wall_s: f64) {
    println!(
        "{} / {}: {} ticks in {:.3} s wall ({:.0}× real time)",
        metrics.scenario,
        metrics.controller,
        metrics.ticks,
        wall_s,
        metrics.ticks as f64 * 1e-3 / wall_s.max(1e-9)
    );
    println!(
        "{:<6} {:>12} {:>12} {:>14} {:>14}",
        "axis", "RMS [°]", "peak [°]", "IAE [°·s]", "recovery [s]"
    );
    for (name, axis) in [
        ("roll", &metrics.roll),
        ("pitch", &metrics.pitch),
        ("yaw", &metrics.yaw),
    ] {
        println!(
            "{:<6} {:>12} {:>12} {:>14} {:>14}",
            name,
            degrees(axis.rms_rad),
            degrees(axis.peak_deviation_rad),
            degrees(axis.iae_rad_s),
            axis.recovery_time_s
                .map_or("not recovered".to_string(), |s| format!("{s:.3}"))
        );
    }
    println!(
        "position RMSE [m]: x {:.4}  y {:.4}  z {:.4};  saturated {:.2} % of ticks",
        metrics.x.rmse_m, metrics.y.rmse_m, metrics.z.rmse_m, metrics.saturated_percent
    );
    if let Some(touchdown) = &metrics.touchdown {
        println!(
            "touchdown at {:.3} s, relative vertical speed {:.3} m/s",
            touchdown.time_s, touchdown.relative_vz_m_s
        );
    }
}

fn sim(
    path: &Path,
    controller: Option<ControllerChoice>,
    out: Option<PathBuf>,
    seed: Option<u64>,
) -> Result<(), Failure> {
    let mut scenario = load(path, seed)?;
    if let Some(ControllerChoice(kind)) = controller {
        scenario.controller.kind = kind;
    }
    let out = out.unwrap_or_else(|| {
        Path::new("out")
            .join(&scenario.scenario.name)
            .join(scenario.controller.kind.name())
    });
    let bar = ProgressBar::new(scenario.ticks());
    bar.set_style(
        ProgressStyle::with_template(
            "{prefix} [{bar:40}] {pos}/{len} ticks ({per_sec}, eta {eta})",
        )
        .map_err(Failure::output)?
        .progress_chars("=> "),
    );
    bar.set_prefix(format!(
        "{} / {}",
        scenario.scenario.name,
        scenario.controller.kind.name()
    ));
    let started = Instant::now();
    let mut on_progress = |done: u64| bar.set_position(done);
    let result = run(
        &scenario,
        RunOptions {
            out_dir: Some(&out),
            telemetry: true,
            trace: false,
            progress: Some(&mut on_progress),
        },
    )
    .map_err(Failure::run)?;
    bar.finish_and_clear();
    print_summary(&result.metrics, started.elapsed().as_secs_f64());
    println!(
        "wrote {}/telemetry.csv and {}/metrics.json",
        out.display(),
        out.display()
    );
    Ok(())
}

fn run_rig(args: &RunArgs, out: Option<PathBuf>) -> Result<(), Failure> {
    let scenario = load(&args.scenario, args.seed)?;
    let mode = match args.mode {
        rig::process::ModeArg::Lockstep => "lockstep",
        rig::process::ModeArg::Realtime => "realtime",
    };
    let out = out.unwrap_or_else(|| {
        Path::new("out")
            .join(&scenario.scenario.name)
            .join(format!("run-{mode}"))
    });
    let bar = ProgressBar::new(scenario.ticks());
    bar.set_style(
        ProgressStyle::with_template(
            "{prefix} [{bar:40}] {pos}/{len} ticks ({per_sec}, eta {eta})",
        )
        .map_err(Failure::output)?
        .progress_chars("=> "),
    );
    bar.set_prefix(format!("{} / {mode}", scenario.scenario.name));
    let mut on_progress = |done: u64| bar.set_position(done);
    let outcome = launch(LaunchOptions {
        args,
        out_dir: &out,
        progress: Some(&mut on_progress),
    });
    bar.finish_and_clear();
    let outcome = outcome.map_err(|error| Failure {
        code: error.exit_code(),
        error: error.into(),
    })?;
    print_summary(&outcome.metrics, outcome.timing.wall_s);
    let timing = &outcome.timing;
    println!(
        "{} ticks through 4 processes: {:.0} ticks/s ({:.1}× real time); recorder dropped {} ticks",
        timing.ticks, timing.ticks_per_s, timing.real_time_factor, timing.recorder_dropped_ticks
    );
    println!(
        "{:<17} {:>8} {:>8} {:>10} {:>10} {:>10} {:>10} {:>10}",
        "process", "misses", "grace", "late p50", "late p99", "late max", "exec p50", "exec p99"
    );
    for process in &timing.processes {
        println!(
            "{:<17} {:>8} {:>8} {:>8.1}µs {:>8.1}µs {:>8.1}µs {:>8.1}µs {:>8.1}µs",
            process.process,
            process.misses,
            process.grace_misses,
            process.lateness.p50_us,
            process.lateness.p99_us,
            process.lateness.max_us,
            process.execution.p50_us,
            process.execution.p99_us
        );
    }
    println!(
        "wrote {}/{{telemetry.csv,metrics.json,timing.json}}",
        out.display()
    );
    Ok(())
}

fn compare_one(path: &Path, out: &Path, telemetry: bool) -> Result<Comparison, Failure> {
    let scenario = load(path, None)?;
    let started = Instant::now();
    let output = compare::CompareOutput {
        dir: out,
        telemetry,
    };
    let comparison = compare::compare(&scenario, Some(output)).map_err(Failure::compare)?;
    eprintln!(
        "{}: compared in {:.2} s wall",
        scenario.scenario.name,
        started.elapsed().as_secs_f64()
    );
    Ok(comparison)
}

fn report(scenarios: &Path, out: &Path, readme: &Path) -> Result<(), Failure> {
    let files = compare::scenario_files(scenarios)
        .with_context(|| format!("cannot list scenario folder {}", scenarios.display()))
        .map_err(Failure::input)?;
    if files.is_empty() {
        return Err(Failure::input(anyhow::anyhow!(
            "no *.toml scenario in {}",
            scenarios.display()
        )));
    }
    let mut comparisons = Vec::with_capacity(files.len());
    for file in &files {
        let scenario = load(file, None)?;
        comparisons.push(compare_one(
            file,
            &out.join(&scenario.scenario.name),
            false,
        )?);
    }
    let figures = out.to_string_lossy().into_owned();
    let section = compare::results_section(&comparisons, Some(&figures));
    let text = std::fs::read_to_string(readme)
        .with_context(|| format!("cannot read {}", readme.display()))
        .map_err(Failure::input)?;
    let updated = compare::splice_readme(&text, &section)
        .map_err(|message| Failure::input(anyhow::anyhow!("{}: {message}", readme.display())))?;
    std::fs::write(readme, updated)
        .with_context(|| format!("cannot write {}", readme.display()))
        .map_err(Failure::output)?;
    println!(
        "updated {} with {} scenarios; figures in {}",
        readme.display(),
        comparisons.len(),
        out.display()
    );
    Ok(())
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    let outcome = match cli.command {
        Command::Sim {
            scenario,
            controller,
            out,
            seed,
        } => sim(&scenario, controller, out, seed),
        Command::Compare { scenario, out } => {
            let out_dir = match &out {
                Some(dir) => dir.clone(),
                None => match load(&scenario, None) {
                    Ok(loaded) => Path::new("out").join(&loaded.scenario.name),
                    Err(failure) => {
                        eprintln!("error: {:#}", failure.error);
                        return ExitCode::from(failure.code);
                    }
                },
            };
            compare_one(&scenario, &out_dir, true).map(|comparison| {
                println!("{}", comparison.markdown_table());
                println!(
                    "wrote {}/comparison.md and {}/comparison.png",
                    out_dir.display(),
                    out_dir.display()
                );
            })
        }
        Command::Report {
            scenarios,
            out,
            readme,
        } => report(&scenarios, &out, &readme),
        Command::Run { run, out } => run_rig(&run, out),
    };
    match outcome {
        Ok(()) => ExitCode::SUCCESS,
        Err(failure) => {
            eprintln!("error: {:#}", failure.error);
            ExitCode::from(failure.code)
        }
    }
}
