//! One complete in-process run: simulation, telemetry file, metrics, and an
//! optional decimated trace for figures.

use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};

use plant_proc::StaleInput;
use rig_msgs::{InvalidField, tick_time_s};

use crate::metrics::{MetricsAccumulator, RunMetrics};
use crate::sim::{Simulation, TickRecord};
use crate::telemetry::TelemetryWriter;
use rig_scenario::Scenario;

/// Why a run failed.
#[derive(Debug, thiserror::Error)]
pub enum RunError {
    /// A node could not be built from the scenario (a field out of range).
    #[error("scenario rejected: {0}")]
    Invalid(#[from] InvalidField),
    /// The plant received an input stamped for another tick.
    #[error("tick chain broken: {0}")]
    Stale(#[from] StaleInput),
    /// Creating the output folder, or writing `telemetry.csv` or
    /// `metrics.json`, failed.
    #[error("cannot write {path}: {source}")]
    Output {
        /// The folder or file.
        path: PathBuf,
        /// The I/O error.
        #[source]
        source: std::io::Error,
    },
}

/// Every `TRACE_DECIMATION`-th tick goes into the figure trace (100 Hz).
pub const TRACE_DECIMATION: u64 = 10;

/// One sample of the figure trace.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct TraceSample {
    /// Simulation time, s.
    pub t_s: f64,
    /// True attitude, ZYX Euler `[roll, pitch, yaw]`, rad.
    pub attitude_rpy_rad: [f64; 3],
    /// Attitude reference from the outer loop, `[roll, pitch, yaw]`, rad.
    pub attitude_ref_rpy_rad: [f64; 3],
    /// True CG position, world frame, m.
    pub position_world_m: [f64; 3],
    /// Position reference, world frame, m.
    pub position_ref_world_m: [f64; 3],
    /// The controller's estimate of the total disturbance per attitude axis
    /// (ESO z3; PID: 0), rad/s².
    pub disturbance_estimate_rad_s2: [f64; 3],
}

impl TraceSample {
    fn from_record(record: &TickRecord) -> Self {
        let debug = &record.command.debug;
        Self {
            t_s: tick_time_s(record.plant.stamp.tick),
            attitude_rpy_rad: record.plant.truth.euler_rpy_rad,
            attitude_ref_rpy_rad: debug.attitude_ref_rpy_rad,
            position_world_m: record.plant.truth.position_world_m,
            position_ref_world_m: debug.position_ref_world_m,
            disturbance_estimate_rad_s2: debug.eso_z3_rad_s2,
        }
    }
}

/// What a finished run returns.
#[derive(Clone, Debug)]
pub struct RunResult {
    /// The run's scores (what `metrics.json` holds).
    pub metrics: RunMetrics,
    /// Every [`TRACE_DECIMATION`]-th tick, for figures (empty unless
    /// [`RunOptions::trace`]).
    pub trace: Vec<TraceSample>,
}

/// Options of a run.
#[derive(Default)]
pub struct RunOptions<'a> {
    /// Folder for `metrics.json` (and `telemetry.csv`), created if missing.
    pub out_dir: Option<&'a Path>,
    /// Write `telemetry.csv` into `out_dir`.
    pub telemetry: bool,
    /// Keep a decimated trace for figures.
    pub trace: bool,
    /// Called every 1000 ticks with the number of ticks done.
    pub progress: Option<&'a mut dyn FnMut(u64)>,
    /// Every tick record also goes here (e.g. the Rerun recorder).
    pub observer: Option<&'a mut dyn FnMut(&TickRecord)>,
}

fn output_error(path: &Path) -> impl FnOnce(std::io::Error) -> RunError + '_ {
    move |source| RunError::Output {
        path: path.to_path_buf(),
        source,
    }
}

/// Runs `scenario` to the end.
pub fn run(scenario: &Scenario, mut options: RunOptions<'_>) -> Result<RunResult, RunError> {
    let mut simulation = Simulation::new(scenario)?;
    let mut metrics = MetricsAccumulator::new(
        scenario,
        simulation.controller_kind().name(),
        simulation.disturbance_onset_s(),
    );
    if let Some(dir) = options.out_dir {
        std::fs::create_dir_all(dir).map_err(output_error(dir))?;
    }
    let telemetry_path = options
        .out_dir
        .filter(|_| options.telemetry)
        .map(|dir| dir.join("telemetry.csv"));
    let mut telemetry = match &telemetry_path {
        Some(path) => {
            let file = File::create(path).map_err(output_error(path))?;
            Some(
                TelemetryWriter::new(BufWriter::with_capacity(1 << 20, file), &scenario.vehicle)
                    .map_err(output_error(path))?,
            )
        }
        _ => None,
    };
    let ticks = simulation.ticks();
    let mut trace = Vec::new();
    if options.trace {
        trace.reserve_exact((ticks / TRACE_DECIMATION + 1) as usize);
    }
    for tick in 0..ticks {
        let record = simulation.step()?;
        metrics.push(&record);
        if let Some(observer) = options.observer.as_mut() {
            observer(&record);
        }
        if let (Some(writer), Some(path)) = (telemetry.as_mut(), &telemetry_path) {
            writer.write(&record).map_err(output_error(path))?;
        }
        if options.trace && tick % TRACE_DECIMATION == 0 {
            trace.push(TraceSample::from_record(&record));
        }
        if let Some(progress) = options.progress.as_mut()
            && (tick + 1) % 1000 == 0
        {
            progress(tick + 1);
        }
    }
    if let (Some(writer), Some(path)) = (telemetry, &telemetry_path) {
        writer.finish().map_err(output_error(path))?;
    }
    let metrics = metrics.finish();
    if let Some(dir) = options.out_dir {
        let path = dir.join("metrics.json");
        let mut file = File::create(&path).map_err(output_error(&path))?;
        let json = serde_json::to_string_pretty(&metrics).map_err(|error| RunError::Output {
            path: path.clone(),
            source: std::io::Error::other(error),
        })?;
        writeln!(file, "{json}").map_err(output_error(&path))?;
    }
    Ok(RunResult { metrics, trace })
}
