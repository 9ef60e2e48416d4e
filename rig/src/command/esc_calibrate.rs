//! `rig esc-calibrate IFACE`: steps the ESCs through throttle levels, fits
//! each one's throttle → steady speed curve
//! ([`esc_bridge::calibration::ThrottleCurve`]) and writes the calibration
//! file that `rig run --esc-calibration` flies with.
//!
//! The ESCs (every index the census hears, or `--esc-indices`) are driven
//! together, so a frame clamped to the bench stays balanced in yaw. Each
//! level is held `--settle-s` + `--measure-s`; the speeds of the measuring
//! part are its point, and a speed still changing across it (its halves
//! differing by more than 2 %) refuses the calibration; levels below the
//! ESC's start, where the motor stands still, are left out and named; a
//! fit that misses a level by more than 5 % is refused. Ctrl-C stops like a
//! run: zeros for 300 ms, then disarm, and nothing is written.

use std::path::PathBuf;

use anyhow::{Context as _, anyhow};
use esc_bridge::bridge::ThrottleLimits;
use esc_bridge::calibration::{
    Calibration, CurvePoint, EscCalibration, MAX_FIT_ERROR, ThrottleCurve, points_from_levels,
};
use esc_bridge::motor_drive::{DriveConfig, Level, MotorDrive};
use esc_bridge::state_file::write_whole;
use rig_ipc::signals;
use serde::Serialize;

use super::esc_drive::{self, BusArgs, Ended};
use crate::cli::Failure;
use crate::cli::exit_code;

/// Slew between levels, full scale per second.
const CALIBRATION_SLEW_PER_S: f64 = 1.0;

/// The arguments of `rig esc-calibrate`.
#[derive(clap::Args)]
pub struct EscCalibrateArgs {
    #[command(flatten)]
    bus: BusArgs,
    /// The ESC indices to calibrate, comma-separated (default: every index
    /// the bus reports).
    #[arg(long, value_delimiter = ',', value_parser = clap::value_parser!(u8).range(0..=19))]
    esc_indices: Vec<u8>,
    /// Throttle levels, evenly spaced up to --max-throttle-pct (2..=50).
    #[arg(long, default_value_t = 10, value_parser = clap::value_parser!(u32).range(2..=50))]
    levels: u32,
    /// The top level, % of full scale, (0, 100]; above 15 needs --secured.
    #[arg(long, default_value_t = 100.0)]
    max_throttle_pct: f64,
    /// Each level's settling before it is measured, s (0.1..=30).
    #[arg(long, default_value_t = 1.0)]
    settle_s: f64,
    /// Each level's measuring, s (0.1..=30).
    #[arg(long, default_value_t = 1.0)]
    measure_s: f64,
    /// Confirm the frame is clamped to the bench (or the propellers are
    /// off) and nobody is within reach of the rotors: allows a throttle
    /// above 15 %. Calibrate with the propellers the vehicle flies with:
    /// the curve depends on the load.
    #[arg(long)]
    secured: bool,
    /// The calibration file to write.
    #[arg(long, default_value = "esc-calibration.toml")]
    out: PathBuf,
    /// Print JSON instead of text.
    #[arg(long)]
    json: bool,
}

#[derive(Serialize)]
struct FitReport {
    esc_index: u8,
    node_id: u8,
    max_error_pct: f64,
    curve: ThrottleCurve,
    points: Vec<CurvePoint>,
}

fn seconds(value: f64, flag: &str) -> Result<u64, Failure> {
    if !(0.1..=30.0).contains(&value) {
        return Err(Failure::input(anyhow!(
            "{flag} {value} is outside 0.1..=30 s"
        )));
    }
    Ok((value * 1e6) as u64)
}

/// Runs `rig esc-calibrate`.
pub fn execute(args: EscCalibrateArgs) -> Result<(), Failure> {
    let max_throttle = args.max_throttle_pct / 100.0;
    esc_drive::check_throttle(
        max_throttle,
        args.secured,
        "--secured",
        "the frame is clamped down (or the propellers are off) and nobody is within reach",
    )?;
    let settle_us = seconds(args.settle_s, "--settle-s")?;
    let measure_us = seconds(args.measure_s, "--measure-s")?;
    signals::catch_stop_signals(false).map_err(|e| esc_drive::failed(e.into()))?;
    let mut node = esc_drive::open(&args.bus, "esc-calibrate")?;
    eprintln!(
        "esc-calibrate: listening on {} for {} s",
        args.bus.interface, args.bus.listen_s
    );
    let census = esc_drive::listen(&mut node, args.bus.listen_s * 1_000_000, "esc-calibrate")?;
    let indices = if args.esc_indices.is_empty() {
        let mut heard: Vec<u8> = census
            .nodes
            .iter()
            .flat_map(|node| node.escs.iter().map(|esc| esc.esc_index))
            .collect();
        heard.sort_unstable();
        heard.dedup();
        if heard.is_empty() {
            return Err(esc_drive::failed(anyhow!(
                "no ESC reports esc.Status on {}: nothing to calibrate (see `rig can-scan`)",
                args.bus.interface
            )));
        }
        heard
    } else {
        let mut asked = args.esc_indices.clone();
        asked.sort_unstable();
        asked.dedup();
        asked
    };
    let found = esc_drive::find(&census, &indices)?;
    let plan: Vec<Level> = (1..=args.levels)
        .map(|k| Level {
            throttle: max_throttle * f64::from(k) / f64::from(args.levels),
            hold_us: settle_us + measure_us,
            measure_us,
        })
        .collect();
    let mut drive = MotorDrive::new(DriveConfig {
        driven: indices.clone(),
        command_len: esc_drive::command_len(&census, &indices),
        plan: plan.clone(),
        limits: ThrottleLimits {
            cap: max_throttle,
            slew_per_s: CALIBRATION_SLEW_PER_S,
        },
    });
    eprintln!(
        "esc-calibrate: ESC indices {indices:?}, {} levels up to {:.1} %, {:.0} s; Ctrl-C stops",
        args.levels,
        args.max_throttle_pct,
        drive.plan_us() as f64 * 1e-6
    );
    if let Ended::Interrupted(signal) = esc_drive::run(&mut node, &mut drive)? {
        return Err(Failure {
            code: exit_code::stopped_by(signal),
            error: anyhow!(
                "interrupted by {}: zeros for 300 ms and disarm were sent; nothing written",
                signals::name(signal)
            ),
        });
    }
    let measured = drive.measured();
    let mut fits = Vec::new();
    let mut problems = Vec::new();
    for (position, esc) in found.iter().enumerate() {
        let levels: Vec<_> = plan
            .iter()
            .zip(&measured)
            .map(|(level, per_index)| (level.throttle, per_index[position]))
            .collect();
        let found = match points_from_levels(&levels) {
            Ok(found) => found,
            Err(level_problems) => {
                for problem in level_problems {
                    problems.push(format!("ESC index {}: {problem}", esc.esc_index));
                }
                continue;
            }
        };
        if let Some(still) = found.still_up_to {
            eprintln!(
                "esc-calibrate: ESC index {} stood still up to throttle {:.1} %: the fit starts above",
                esc.esc_index,
                still * 100.0
            );
        }
        let points = found.points;
        match ThrottleCurve::fit(&points) {
            Ok(curve) => {
                let max_error = curve.max_relative_error(&points);
                if max_error > MAX_FIT_ERROR {
                    problems.push(format!(
                        "ESC index {}: the curve ω² = a·t + b·t² misses a level by {:.1} % (at most {:.0} %): this ESC's response is not of that shape",
                        esc.esc_index,
                        max_error * 100.0,
                        MAX_FIT_ERROR * 100.0
                    ));
                    continue;
                }
                fits.push(FitReport {
                    esc_index: esc.esc_index,
                    node_id: esc.node_id,
                    max_error_pct: max_error * 100.0,
                    curve,
                    points,
                });
            }
            Err(error) => problems.push(format!("ESC index {}: {error}", esc.esc_index)),
        }
    }
    if !problems.is_empty() {
        return Err(esc_drive::failed(anyhow!(
            "no calibration written: {}",
            problems.join("; ")
        )));
    }
    let calibration = Calibration {
        interface: args.bus.interface.clone(),
        esc: fits
            .iter()
            .zip(&found)
            .map(|(fit, esc)| EscCalibration {
                esc_index: fit.esc_index,
                node_id: fit.node_id,
                unique_id: esc.unique_id.clone().unwrap_or_default(),
                curve: fit.curve,
                points: fit.points.clone(),
            })
            .collect(),
    };
    let text = calibration.to_toml().map_err(Failure::output)?;
    write_whole(&args.out, &text)
        .with_context(|| format!("cannot write {}", args.out.display()))
        .map_err(Failure::output)?;
    if args.json {
        let text = serde_json::to_string_pretty(&fits).map_err(Failure::output)?;
        println!("{text}");
    } else {
        for fit in &fits {
            println!(
                "ESC index {} (node {}): ω² = {:.1}·t + {:.1}·t² rad²/s², largest error {:.2} %",
                fit.esc_index,
                fit.node_id,
                fit.curve.a_rad2_s2,
                fit.curve.b_rad2_s2,
                fit.max_error_pct
            );
            for point in &fit.points {
                println!(
                    "  throttle {:5.1} %  {:8.1} rad/s  fit {:8.1}",
                    point.throttle * 100.0,
                    point.speed_rad_s,
                    fit.curve.speed_rad_s(point.throttle)
                );
            }
        }
    }
    eprintln!("esc-calibrate: wrote {}", args.out.display());
    Ok(())
}
