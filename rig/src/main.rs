//! `rig`: the quadrig command line.
//!
//! Exit codes: 0 success; 2 bad input (command line or scenario file);
//! 3 an output could not be written; 4 the run itself failed.

use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::time::{Duration, Instant};

use anyhow::Context as _;
use clap::{Parser, Subcommand};
use indicatif::{ProgressBar, ProgressStyle};

use rig::compare::{self, CompareError, Comparison};
use rig::launch::{CanLaunch, LaunchOptions, launch};
use rig::metrics::RunMetrics;
use rig::process::{CanArgs, RunArgs};
use rig::rerun::{Delivery, RerunRecorder, RerunSession, RerunSink};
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

// Parsed once per invocation and matched at once: the size of its largest
// variant (`run`'s options) costs nothing worth a box.
#[allow(clippy::large_enum_variant)]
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
        /// Override the scenario duration, s (as `rig run --duration-s`).
        #[arg(long)]
        duration_s: Option<f64>,
        #[command(flatten)]
        rerun: RerunArgs,
    },
    /// Run every attitude law on the same scenario and seed; writes a table and a figure.
    Compare {
        scenario: PathBuf,
        /// Output folder (default: out/<scenario>).
        #[arg(long)]
        out: Option<PathBuf>,
        /// Every controller goes into one recording, each under its own
        /// name (`adrc/…`, `pid/…`), laid out side by side.
        #[command(flatten)]
        rerun: RerunArgs,
    },
    /// Run the scenario as four processes over iceoryx2 (lockstep or realtime);
    /// writes telemetry.csv, metrics.json and timing.json.
    Run {
        #[command(flatten)]
        run: RunArgs,
        #[command(flatten)]
        can: CanArgs,
        /// With --can: real ESCs are on the bus; do not start the emulator.
        #[arg(long, requires = "can")]
        no_esc_sim: bool,
        /// With --can and the emulator: esc.Status rate per ESC in realtime,
        /// Hz (a divisor of 1000; lockstep answers every command).
        #[arg(long, default_value_t = 100, requires = "can")]
        esc_status_rate_hz: u32,
        /// How long the processes get to start and report ready, s (1..=25;
        /// raise it on slow machines, e.g. an emulated VM).
        #[arg(long, default_value_t = 10, value_parser = clap::value_parser!(u64).range(1..=25))]
        ready_timeout_s: u64,
        /// Output folder (default: out/<scenario>/run-<mode>).
        #[arg(long)]
        out: Option<PathBuf>,
        /// In lockstep every tick is recorded (the rig waits for the
        /// recorder); in realtime the loop never waits and dropped ticks are
        /// counted (timing.json → rerun).
        #[command(flatten)]
        rerun: RerunArgs,
    },
    /// Measure: in-process loop vs the four-process rig (lockstep), the tick
    /// chain over iceoryx2 vs UDP loopback, and optionally a realtime soak.
    Bench {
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
    },
    /// Bus load of a `candump -L` log (e.g. from `esc-bridge --can-log`) on a
    /// classic CAN bus, per data type, with exact and worst-case bit stuffing.
    CanLoad {
        /// candump -L log file.
        log: PathBuf,
        /// Bus bit rate, bit/s.
        #[arg(long, default_value_t = 1_000_000, value_parser = clap::value_parser!(u64).range(10_000..=1_000_000))]
        bitrate: u64,
        /// The log is of a realtime run slowed with `rig run --period-us P`
        /// (1000..=10000): its time stamps are wall time, P µs per 1 ms tick,
        /// so they are scaled by 1000/P and the load is the one at real time.
        #[arg(long, default_value_t = 1000, value_parser = clap::value_parser!(u64).range(1000..=10_000))]
        period_us: u64,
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

/// `--rerun`, repeatable: several sinks at once.
#[derive(clap::Args, Clone, Debug, Default)]
struct RerunArgs {
    /// Stream to Rerun: `spawn` (start a viewer), `connect [ADDR]` (a running
    /// viewer; ADDR is HOST:PORT or a rerun+http://…/proxy URL, default
    /// 127.0.0.1:9876) or `save FILE.rrd`. Repeat for several sinks.
    #[arg(long = "rerun", num_args = 1..=2, value_names = ["SINK", "TARGET"], action = clap::ArgAction::Append)]
    rerun: Vec<String>,
}

impl RerunArgs {
    /// The sinks, validated before anything runs.
    fn sinks(&self) -> Result<Vec<RerunSink>, Failure> {
        rig::rerun::parse_sinks(&self.rerun)
            .map_err(|message| Failure::input(anyhow::anyhow!(message)))
    }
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
    fn run_failed(message: String) -> Self {
        Self {
            code: 4,
            error: anyhow::anyhow!(message),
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
            CompareError::Output { .. } | CompareError::Rerun { .. } => Self::output(error),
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
    duration_s: Option<f64>,
    rerun_sinks: &[RerunSink],
) -> Result<(), Failure> {
    let mut scenario = load(path, seed)?;
    if let Some(ControllerChoice(kind)) = controller {
        scenario.controller.kind = kind;
    }
    if let Some(duration_s) = duration_s {
        scenario.scenario.duration_s = duration_s;
        scenario
            .validate()
            .map_err(|source| rig::scenario::ScenarioError::Invalid {
                path: path.to_path_buf(),
                source,
            })
            .map_err(Failure::input)?;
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
    let id = format!(
        "{}-{}",
        scenario.scenario.name,
        scenario.controller.kind.name()
    );
    let session = open_session(&id, rerun_sinks, &[""], false)?;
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

mod bench {
    //! `rig bench`: throughput of the rig's transports, measured side by
    //! side in one run.

    use std::path::{Path, PathBuf};
    use std::process::{Command, Stdio};
    use std::time::{Duration, Instant};

    use clap::Parser;
    use rig::launch::{LaunchOptions, RunTiming, launch};
    use rig::process::RunArgs;
    use rig::sim::Simulation;
    use serde::Serialize;

    use rig::rerun::{Delivery, RerunRecorder, RerunSession, RerunSink};

    use super::{Failure, load};

    #[derive(Parser)]
    struct RunArgsCli {
        #[command(flatten)]
        run: RunArgs,
    }

    #[derive(Serialize)]
    struct BenchReport {
        ticks: u64,
        spin_us: u64,
        in_process_ticks_per_s: f64,
        four_process_iceoryx2_ticks_per_s: f64,
        four_process_vs_in_process: f64,
        chain_iceoryx2_ticks_per_s: f64,
        chain_udp_ticks_per_s: f64,
        iceoryx2_vs_udp: f64,
        rerun_cost: Option<RerunCost>,
        /// An empty loop paced like the plant, for as long as the soak.
        timer_baseline: Option<rig_ipc::realtime::TimerBaseline>,
        realtime: Option<RunTiming>,
    }

    /// Lockstep throughput without and with `--rerun save`, medians.
    #[derive(Serialize)]
    struct RerunCost {
        repetitions: usize,
        ticks_per_run: u64,
        lockstep_without_ticks_per_s: f64,
        lockstep_with_rerun_ticks_per_s: f64,
        /// Median over the pairs of 1 − with / without.
        throughput_cost: f64,
        /// 1 − (median with) / (median without).
        cost_of_medians: f64,
        lowest_pair_cost: f64,
        highest_pair_cost: f64,
        /// CPU time (user + system, every thread) of recording one tick,
        /// µs: the median of in-process runs that only record (no rig to
        /// compete with), the figure the cost above follows.
        recording_cpu_us_per_tick: f64,
    }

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
    ) -> Result<(RerunSession, RerunRecorder), Failure> {
        let session = RerunSession::open(
            recording,
            &[RerunSink::Save(rrd.to_path_buf())],
            &[""],
            true,
        )
        .map_err(Failure::output)?;
        let recorder = RerunRecorder::new(&session, "", vehicle, Delivery::Backpressure, true)
            .map_err(Failure::output)?;
        Ok((session, recorder))
    }

    /// Records `records` to an `.rrd` in this process `repetitions` times
    /// and returns the median CPU time per tick, µs.
    fn recording_cpu_us_per_tick(
        scenario: &rig::Scenario,
        records: &[rig::TickRecord],
        repetitions: usize,
        rrd: &Path,
    ) -> Result<f64, Failure> {
        let mut per_tick = Vec::with_capacity(repetitions);
        for rep in 0..repetitions {
            let started = process_cpu_s();
            let (session, mut recorder) =
                open_recording(&format!("bench-cpu-{rep}"), rrd, &scenario.vehicle)?;
            for record in records {
                recorder.push(record).map_err(Failure::output)?;
            }
            recorder.finish().map_err(Failure::output)?;
            session.finish().map_err(Failure::output)?;
            per_tick.push((process_cpu_s() - started) / records.len().max(1) as f64 * 1e6);
        }
        Ok(median(&mut per_tick))
    }

    /// In-process recordings timed for [`RerunCost::recording_cpu_us_per_tick`].
    const RECORDING_CPU_REPETITIONS: usize = 7;

    fn median(values: &mut [f64]) -> f64 {
        values.sort_by(f64::total_cmp);
        match values.len() {
            0 => f64::NAN,
            n if !n.is_multiple_of(2) => values[n / 2],
            n => 0.5 * (values[n / 2 - 1] + values[n / 2]),
        }
    }

    fn run_args(argv: Vec<String>) -> RunArgs {
        RunArgsCli::parse_from(std::iter::once("rig".to_string()).chain(argv)).run
    }

    /// `rig run` arguments of a benchmark run.
    fn rig_argv(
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
    fn launch_measured(
        argv: Vec<String>,
        out_dir: &Path,
        telemetry: bool,
        rerun: Option<RerunRecorder>,
    ) -> Result<RunTiming, Failure> {
        let args = run_args(argv);
        launch(LaunchOptions {
            args: &args,
            out_dir,
            telemetry,
            progress: None,
            can: None,
            ready_timeout: rig::launch::READY_TIMEOUT,
            rerun,
        })
        .map(|outcome| outcome.timing)
        .map_err(|error| Failure::run_failed(error.to_string()))
    }

    /// Runs the four roles of `chain-bench` and returns the plant's ticks/s.
    fn chain(transport: &str, id: u16, ticks: u64, spin_us: u64) -> Result<f64, Failure> {
        let binary = std::env::current_exe()
            .ok()
            .and_then(|exe| exe.parent().map(|dir| dir.join("chain-bench")))
            .unwrap_or_else(|| PathBuf::from("chain-bench"));
        let mut children = Vec::new();
        for role in ["plant", "disturbance", "controller", "esc"] {
            let child = Command::new(&binary)
                .args([
                    "--role",
                    role,
                    "--transport",
                    transport,
                    "--id",
                    &id.to_string(),
                ])
                .args([
                    "--ticks",
                    &ticks.to_string(),
                    "--spin-us",
                    &spin_us.to_string(),
                ])
                .stdout(Stdio::piped())
                .stderr(Stdio::inherit())
                .spawn()
                .map_err(|error| {
                    Failure::output(anyhow::anyhow!(
                        "cannot start {}: {error}",
                        binary.display()
                    ))
                })?;
            children.push(child);
        }
        let deadline = Instant::now() + Duration::from_secs(120);
        let mut plant_output = None;
        for (index, mut child) in children.into_iter().enumerate() {
            loop {
                if let Ok(Some(_)) = child.try_wait() {
                    break;
                }
                if Instant::now() > deadline {
                    let _ = child.kill();
                    break;
                }
                std::thread::sleep(Duration::from_millis(5));
            }
            let output = child
                .wait_with_output()
                .map_err(|error| Failure::output(anyhow::anyhow!("chain-bench: {error}")))?;
            if !output.status.success() {
                return Err(Failure::run_failed(format!(
                    "chain-bench {transport} role {index} failed"
                )));
            }
            if index == 0 {
                plant_output = Some(output.stdout);
            }
        }
        let stdout =
            String::from_utf8_lossy(plant_output.as_deref().unwrap_or_default()).into_owned();
        let report: serde_json::Value = serde_json::from_str(stdout.trim()).map_err(|error| {
            Failure::run_failed(format!(
                "chain-bench {transport}: bad report `{stdout}`: {error}"
            ))
        })?;
        report["ticks_per_s"].as_f64().ok_or_else(|| {
            Failure::run_failed(format!(
                "chain-bench {transport}: no ticks_per_s in `{stdout}`"
            ))
        })
    }

    pub fn bench(
        scenario_path: &Path,
        ticks: u64,
        spin_us: u64,
        realtime_s: f64,
        sched_fifo: Option<u8>,
        (rerun_reps, rerun_ticks): (usize, u64),
        out: &Path,
    ) -> Result<(), Failure> {
        let duration_s = ticks as f64 / 1000.0;
        let mut scenario = load(scenario_path, None)?;
        scenario.scenario.duration_s = duration_s;
        scenario.validate().map_err(Failure::input)?;

        // 1. In-process loop (no telemetry file, as the four-process run below).
        let mut simulation = Simulation::new(&scenario).map_err(Failure::input)?;
        let started = Instant::now();
        for _ in 0..simulation.ticks() {
            simulation
                .step()
                .map_err(|error| Failure::run_failed(error.to_string()))?;
        }
        let in_process = ticks as f64 / started.elapsed().as_secs_f64();
        eprintln!("in-process loop: {in_process:.0} ticks/s");

        // 2. The four-process rig, lockstep, recorder on, no CSV.
        let id = (std::process::id() % 1000) as u16;
        let scenario_arg = scenario_path.display().to_string();
        let lockstep = launch_measured(
            rig_argv(&scenario_arg, id, spin_us, duration_s, &[]),
            &out.join("lockstep"),
            false,
            None,
        )?;
        let four_process = lockstep.ticks_per_s;
        eprintln!("four-process rig (iceoryx2, lockstep): {four_process:.0} ticks/s");

        // 2b. The cost of recording to Rerun: lockstep runs without and with
        // `--rerun save`, alternating. The cost is the median over the pairs
        // of 1 − with/without: this shared VM's speed drifts by ±15 %
        // between runs, and a pair's two runs are seconds apart. A recorded
        // run's time includes draining the recorder and flushing the file.
        let rerun_duration_s = rerun_ticks as f64 / 1000.0;
        let mut plain_rates = Vec::with_capacity(rerun_reps);
        let mut recorded_rates = Vec::with_capacity(rerun_reps);
        let mut pair_costs = Vec::with_capacity(rerun_reps);
        let run_plain = || -> Result<f64, Failure> {
            Ok(launch_measured(
                rig_argv(&scenario_arg, id, spin_us, rerun_duration_s, &[]),
                &out.join("rerun-off"),
                false,
                None,
            )?
            .ticks_per_s)
        };
        let run_recorded = |rep: usize| -> Result<f64, Failure> {
            let rrd = out.join(format!("rerun-on/run{rep}.rrd"));
            let (session, recorder) =
                open_recording(&format!("bench-{rep}"), &rrd, &scenario.vehicle)?;
            let recorded = launch_measured(
                rig_argv(&scenario_arg, id, spin_us, rerun_duration_s, &[]),
                &out.join("rerun-on"),
                false,
                Some(recorder),
            )?;
            let flush_started = Instant::now();
            session.finish().map_err(Failure::output)?;
            let summary = recorded.rerun.unwrap_or_default();
            if summary.ticks_sent != rerun_ticks {
                return Err(Failure::run_failed(format!(
                    "the recorded bench run sent {} of {rerun_ticks} ticks to Rerun",
                    summary.ticks_sent
                )));
            }
            let recorded_s =
                recorded.wall_s + summary.drain_s + flush_started.elapsed().as_secs_f64();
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
        // 2c. The recording's own CPU per tick, without a rig to compete
        // with: the same ticks (computed in-process, as the rig computes
        // them), recorded in this process.
        let recording_cpu_us = if rerun_reps > 0 {
            let mut scenario = scenario.clone();
            scenario.scenario.duration_s = rerun_duration_s;
            let mut simulation = Simulation::new(&scenario).map_err(Failure::input)?;
            let records = (0..simulation.ticks())
                .map(|_| simulation.step())
                .collect::<Result<Vec<_>, _>>()
                .map_err(|error| Failure::run_failed(error.to_string()))?;
            let cpu = recording_cpu_us_per_tick(
                &scenario,
                &records,
                RECORDING_CPU_REPETITIONS,
                &out.join("rerun-cpu.rrd"),
            )?;
            eprintln!("recording CPU: {cpu:.2} µs per tick");
            cpu
        } else {
            f64::NAN
        };
        let rerun_cost = (rerun_reps > 0).then(|| {
            let (lowest, highest) = pair_costs
                .iter()
                .fold((f64::INFINITY, f64::NEG_INFINITY), |(low, high), cost| {
                    (low.min(*cost), high.max(*cost))
                });
            let without = median(&mut plain_rates);
            let with = median(&mut recorded_rates);
            RerunCost {
                repetitions: rerun_reps,
                ticks_per_run: rerun_ticks,
                lockstep_without_ticks_per_s: without,
                lockstep_with_rerun_ticks_per_s: with,
                throughput_cost: median(&mut pair_costs),
                cost_of_medians: 1.0 - with / without,
                lowest_pair_cost: lowest,
                highest_pair_cost: highest,
                recording_cpu_us_per_tick: recording_cpu_us,
            }
        });

        // 3. The bare tick chain over iceoryx2 and over UDP loopback.
        let chain_iceoryx2 = chain("iceoryx2", id, ticks, spin_us)?;
        eprintln!("tick chain over iceoryx2: {chain_iceoryx2:.0} ticks/s");
        let chain_udp = chain("udp", id, ticks, spin_us)?;
        eprintln!("tick chain over UDP loopback: {chain_udp:.0} ticks/s");

        // 4. Optional realtime soak, after what the machine itself allows:
        // an empty loop paced like the plant, for as long, with the same
        // scheduling request.
        let timer_baseline = if realtime_s > 0.0 {
            let ticks = (realtime_s * 1000.0).round() as u64;
            let options = rig_ipc::realtime::RealtimeOptions {
                sched_fifo_priority: sched_fifo,
                ..Default::default()
            };
            let baseline = std::thread::spawn(move || {
                let warnings = rig_ipc::realtime::apply(&options);
                rig_ipc::realtime::timer_baseline(
                    ticks,
                    rig_msgs::TICK_PERIOD_NS,
                    // The plant's margin, none without a spin budget.
                    if spin_us == 0 {
                        0
                    } else {
                        rig::process::PLANT_TIMER_MARGIN.as_nanos() as u64
                    },
                )
                .map(|baseline| (baseline, warnings))
            })
            .join()
            .map_err(|_| Failure::run_failed("the timer baseline thread panicked".to_string()))?
            .map_err(|error| Failure::run_failed(format!("timer baseline: {error}")))?;
            for warning in &baseline.1 {
                eprintln!("timer baseline: warning: {warning}");
            }
            eprintln!(
                "timer baseline: {} misses in {ticks} ticks, lateness p99.9 {:.0} µs",
                baseline.0.misses, baseline.0.lateness.p999_us
            );
            Some(baseline.0)
        } else {
            None
        };
        let realtime = if realtime_s > 0.0 {
            let mut extra = vec!["--mode".to_string(), "realtime".to_string()];
            if let Some(priority) = sched_fifo {
                extra.extend(["--sched-fifo".to_string(), priority.to_string()]);
            }
            let argv = rig_argv(&scenario_arg, id, spin_us, realtime_s, &extra);
            Some(launch_measured(argv, &out.join("realtime"), true, None)?)
        } else {
            None
        };

        let report = BenchReport {
            ticks,
            spin_us,
            in_process_ticks_per_s: in_process,
            four_process_iceoryx2_ticks_per_s: four_process,
            four_process_vs_in_process: four_process / in_process,
            chain_iceoryx2_ticks_per_s: chain_iceoryx2,
            chain_udp_ticks_per_s: chain_udp,
            iceoryx2_vs_udp: chain_iceoryx2 / chain_udp,
            rerun_cost,
            timer_baseline,
            realtime,
        };
        println!(
            "| measurement ({ticks} ticks, spin {spin_us} µs) | ticks/s | µs/tick | × real time |"
        );
        println!("|---|---:|---:|---:|");
        for (name, rate) in [
            ("in-process loop", in_process),
            ("four-process rig, iceoryx2, lockstep", four_process),
            ("tick chain only, iceoryx2", chain_iceoryx2),
            ("tick chain only, UDP loopback", chain_udp),
        ] {
            println!(
                "| {name} | {rate:.0} | {:.1} | {:.0} |",
                1e6 / rate,
                rate / 1000.0
            );
        }
        println!(
            "\nfour-process / in-process: {:.3}; iceoryx2 / UDP (chain): {:.2}",
            report.four_process_vs_in_process, report.iceoryx2_vs_udp
        );
        if let Some(cost) = &report.rerun_cost {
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
        if let Some(timing) = &report.realtime {
            println!("\nrealtime soak: {} ticks", timing.ticks);
            println!(
                "| process | misses | grace | lateness p50 | p99 | p99.9 | max | execution p50 | p99 |"
            );
            println!("|---|---:|---:|---:|---:|---:|---:|---:|---:|");
            if let Some(baseline) = &report.timer_baseline {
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
        std::fs::create_dir_all(out).map_err(Failure::output)?;
        let path = out.join("bench.json");
        let json = serde_json::to_string_pretty(&report).map_err(Failure::output)?;
        std::fs::write(&path, json).map_err(Failure::output)?;
        println!("\nwrote {}", path.display());
        Ok(())
    }
}

fn can_load(path: &Path, bitrate: u64, period_us: u64) -> Result<(), Failure> {
    use esc_bridge::busload::{bus_load, frame_bits};
    use esc_bridge::dronecan::{CanId, parse_candump_line};
    let text = std::fs::read_to_string(path)
        .with_context(|| format!("cannot read {}", path.display()))
        .map_err(Failure::input)?;
    let mut frames = Vec::new();
    for (number, line) in text.lines().enumerate() {
        if line.trim().is_empty() {
            continue;
        }
        let (timestamp_s, _, frame) = parse_candump_line(line)
            .with_context(|| format!("{}:{}: {line:?}", path.display(), number + 1))
            .map_err(Failure::input)?;
        // Simulated time: every frame of a slowed run is sent on the
        // simulation's clock (the bridge per tick, the emulated ESCs on
        // theirs), so real time is the wall time compressed by the period.
        frames.push((timestamp_s * 1000.0 / period_us as f64, frame));
    }
    let Some(load) = bus_load(&frames, bitrate as f64) else {
        return Err(Failure::input(anyhow::anyhow!(
            "{}: need at least two frames spanning some time to compute a load",
            path.display()
        )));
    };
    // Per data type: frames/s and share of the bus (exact stuffing).
    let mut by_type: std::collections::BTreeMap<String, (usize, u64)> = Default::default();
    for (_, frame) in &frames {
        let name = match CanId::from_raw(frame.id()) {
            Ok(CanId::Message { data_type_id, .. }) => match data_type_id {
                1030 => "1030 esc.RawCommand".to_string(),
                1034 => "1034 esc.Status".to_string(),
                341 => "341 NodeStatus".to_string(),
                1100 => "1100 safety.ArmingStatus".to_string(),
                20000 => "20000 ardupilot SafetyState".to_string(),
                other => format!("{other} (other)"),
            },
            Ok(_) => "service/anonymous".to_string(),
            Err(_) => "undecodable id".to_string(),
        };
        let entry = by_type.entry(name).or_default();
        entry.0 += 1;
        entry.1 += u64::from(frame_bits(frame));
    }
    let capacity = bitrate as f64 * load.duration_s;
    let slowed = match period_us {
        1000 => String::new(),
        _ => format!(" of real time (logged at {period_us} µs per 1 ms tick)"),
    };
    println!(
        "{}: {} frames over {:.3} s{slowed} at {} bit/s",
        path.display(),
        load.frames,
        load.duration_s,
        bitrate
    );
    println!("{:<30} {:>10} {:>9}", "data type", "frames/s", "load");
    for (name, (count, bits)) in &by_type {
        println!(
            "{name:<30} {:>10.1} {:>8.2}%",
            *count as f64 / load.duration_s,
            100.0 * *bits as f64 / capacity
        );
    }
    println!(
        "total: {:.2}% (exact stuffing), {:.2}% (worst-case stuffing)",
        100.0 * load.exact,
        100.0 * load.worst_case
    );
    Ok(())
}

fn run_rig(
    args: &RunArgs,
    can: Option<&CanLaunch>,
    ready_timeout: Duration,
    out: Option<PathBuf>,
    rerun_sinks: &[RerunSink],
) -> Result<(), Failure> {
    let scenario = load(&args.scenario, args.seed)?;
    let (mode, delivery) = match args.mode {
        rig::process::ModeArg::Lockstep => ("lockstep", Delivery::Backpressure),
        rig::process::ModeArg::Realtime => ("realtime", Delivery::DropWhenFull),
    };
    let session = open_session(
        &format!("{}-run-{mode}", scenario.scenario.name),
        rerun_sinks,
        &[""],
        true,
    )?;
    let recorder = session
        .as_ref()
        .map(|session| {
            RerunRecorder::new(session, "", &scenario.vehicle, delivery, true)
                .map_err(Failure::output)
        })
        .transpose()?;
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
        telemetry: true,
        progress: Some(&mut on_progress),
        can,
        ready_timeout,
        rerun: recorder,
    });
    bar.finish_and_clear();
    // Flushed on every way out (bounded), so a failed run's recording
    // still holds what was recorded.
    let flushed = session.map(RerunSession::finish).transpose();
    let outcome = outcome.map_err(|error| Failure {
        code: error.exit_code(),
        error: error.into(),
    })?;
    flushed.map_err(Failure::output)?;
    if let Some(rerun) = &outcome.timing.rerun {
        println!(
            "recorded {} ticks to Rerun; {} dropped (realtime: the recorder never waits)",
            rerun.ticks_sent, rerun.dropped_ticks
        );
    }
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
    if let Some(link) = &timing.esc_link {
        println!(
            "CAN {}: {} frames sent, {} received, {} esc.Status; {} CRC errors, {} malformed, {} out of sequence, {} lost to receive-queue overflow, {} unexpected, {} send errors, {} stale ESC-ticks",
            link.interface,
            link.counters.frames_sent,
            link.counters.frames_received,
            link.counters.status_received,
            link.counters.crc_errors,
            link.counters.malformed_frames,
            link.counters.out_of_sequence_frames,
            link.counters.rx_overflow_frames,
            link.counters.unexpected_frames,
            link.counters.send_errors,
            link.counters.stale_ticks
        );
    }
    println!(
        "wrote {}/{{telemetry.csv,metrics.json,timing.json}}",
        out.display()
    );
    Ok(())
}

/// The Rerun session of a run, when `--rerun` asked for one.
/// `timing`: the recording has the per-tick process timing (multi-process
/// runs).
fn open_session(
    recording: &str,
    sinks: &[RerunSink],
    prefixes: &[&str],
    timing: bool,
) -> Result<Option<RerunSession>, Failure> {
    if sinks.is_empty() {
        return Ok(None);
    }
    RerunSession::open(recording, sinks, prefixes, timing)
        .map(Some)
        .map_err(Failure::output)
}

fn compare_one(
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
            &[],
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
    // Before any thread starts: the mallopt(3) settings are process-wide.
    rig::rerun::keep_large_buffers_in_heap();
    match execute(Cli::parse().command) {
        Ok(()) => ExitCode::SUCCESS,
        Err(failure) => {
            eprintln!("error: {}", rig::error_line(&failure.error));
            ExitCode::from(failure.code)
        }
    }
}

fn execute(command: Command) -> Result<(), Failure> {
    match command {
        Command::Sim {
            scenario,
            controller,
            out,
            seed,
            duration_s,
            rerun,
        } => rerun
            .sinks()
            .and_then(|sinks| sim(&scenario, controller, out, seed, duration_s, &sinks)),
        Command::Compare {
            scenario,
            out,
            rerun,
        } => {
            let sinks = rerun.sinks()?;
            let out_dir = match &out {
                Some(dir) => dir.clone(),
                None => Path::new("out").join(&load(&scenario, None)?.scenario.name),
            };
            compare_one(&scenario, &out_dir, true, &sinks).map(|comparison| {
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
        Command::CanLoad {
            log,
            bitrate,
            period_us,
        } => can_load(&log, bitrate, period_us),
        Command::Run {
            run,
            can,
            no_esc_sim,
            esc_status_rate_hz,
            ready_timeout_s,
            out,
            rerun,
        } => {
            let sinks = rerun.sinks()?;
            let can = can.can.is_some().then_some(CanLaunch {
                can,
                emulator: !no_esc_sim,
                status_rate_hz: esc_status_rate_hz,
            });
            run_rig(
                &run,
                can.as_ref(),
                Duration::from_secs(ready_timeout_s),
                out,
                &sinks,
            )
        }
        Command::Bench {
            scenario,
            ticks,
            spin_us,
            realtime_s,
            sched_fifo,
            out,
            rerun_reps,
            rerun_ticks,
        } => bench::bench(
            &scenario,
            ticks,
            spin_us,
            realtime_s,
            sched_fifo,
            (rerun_reps, rerun_ticks),
            &out,
        ),
    }
}
