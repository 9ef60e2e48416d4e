//! `rig esc-test IFACE --esc-index I`: spins one ESC at a low throttle for
//! a few seconds, to check the motor order and direction on the bench.
//!
//! It listens first (the allocator on) and refuses unless exactly one
//! operational node reports the index and nobody else sends RawCommand.
//! Then it arms, ramps the one index up (every other index on the bus is
//! sent zero), holds, and stops like a run: zeros for 300 ms, then disarm,
//! on Ctrl-C and SIGTERM too. It prints which node answered, the speed it
//! reached, the direction where the ESC reports one, and fails if any other
//! ESC turned or the driven one did not.

use anyhow::anyhow;
use esc_bridge::bridge::ThrottleLimits;
use esc_bridge::motor_drive::{DriveConfig, Level, MotorDrive};
use esc_bridge::sim::{rpm_to_speed, speed_to_rpm};
use rig_ipc::signals;
use serde::Serialize;

use super::esc_drive::{self, BusArgs, Ended};
use crate::cli::Failure;
use crate::cli::exit_code;

/// Slew of the test's throttle, full scale per second (10 % in 0.1 s).
const TEST_SLEW_PER_S: f64 = 1.0;
/// Another ESC turning faster than this while it was sent zero fails the
/// test, rpm.
const OTHER_TURNING_RPM: i32 = 100;

/// The arguments of `rig esc-test`.
#[derive(clap::Args)]
pub struct EscTestArgs {
    #[command(flatten)]
    bus: BusArgs,
    /// The ESC index to spin (0..=19).
    #[arg(long, value_parser = clap::value_parser!(u8).range(0..=19))]
    esc_index: u8,
    /// Throttle, % of full scale, (0, 100]; above 15 needs --props-off.
    #[arg(long, default_value_t = 10.0)]
    throttle_pct: f64,
    /// How long to hold the throttle, s (0.5..=30).
    #[arg(long, default_value_t = 3.0)]
    duration_s: f64,
    /// Confirm the propellers are off: allows a throttle above 15 %.
    #[arg(long)]
    props_off: bool,
    /// Print JSON instead of text.
    #[arg(long)]
    json: bool,
}

#[derive(Serialize)]
struct Other {
    esc_index: u8,
    node_id: u8,
    max_rpm: i32,
}

#[derive(Serialize)]
struct TestReport {
    interface: String,
    esc_index: u8,
    node_id: u8,
    name: Option<String>,
    unique_id: Option<String>,
    throttle_pct: f64,
    /// Mean over the hold's last half.
    rpm: i32,
    speed_rad_s: f64,
    reports: u32,
    direction: &'static str,
    others: Vec<Other>,
    interrupted: bool,
}

/// Runs `rig esc-test`.
pub fn execute(args: EscTestArgs) -> Result<(), Failure> {
    let throttle = args.throttle_pct / 100.0;
    esc_drive::check_throttle(
        throttle,
        args.props_off,
        "--props-off",
        "the propellers are off",
    )?;
    if !(0.5..=30.0).contains(&args.duration_s) {
        return Err(Failure::input(anyhow!(
            "--duration-s {} is outside 0.5..=30 s",
            args.duration_s
        )));
    }
    signals::catch_stop_signals(false).map_err(|e| esc_drive::failed(e.into()))?;
    let mut node = esc_drive::open(&args.bus, "esc-test")?;
    eprintln!(
        "esc-test: listening on {} for {} s",
        args.bus.interface, args.bus.listen_s
    );
    let census = esc_drive::listen(&mut node, args.bus.listen_s * 1_000_000, "esc-test")?;
    let found = esc_drive::find(&census, &[args.esc_index])?;
    let esc = &found[0];
    let hold_us = (args.duration_s * 1e6) as u64;
    let mut drive = MotorDrive::new(DriveConfig {
        driven: vec![args.esc_index],
        command_len: esc_drive::command_len(&census, &[args.esc_index]),
        plan: vec![Level {
            throttle,
            hold_us,
            measure_us: hold_us / 2,
        }],
        limits: ThrottleLimits {
            cap: throttle,
            slew_per_s: TEST_SLEW_PER_S,
        },
    });
    eprintln!(
        "esc-test: spinning ESC index {} (node {}) at {:.1} % for {} s; Ctrl-C stops it",
        args.esc_index, esc.node_id, args.throttle_pct, args.duration_s
    );
    let ended = esc_drive::run(&mut node, &mut drive)?;
    let measured = drive.measured()[0][0];
    let others: Vec<Other> = drive
        .seen()
        .into_iter()
        .filter(|seen| seen.esc_index != args.esc_index)
        .map(|seen| Other {
            esc_index: seen.esc_index,
            node_id: seen.node.get(),
            max_rpm: seen.max_abs_rpm,
        })
        .collect();
    let speed_rad_s = if measured.count > 0 {
        measured.mean_speed_rad_s
    } else {
        0.0
    };
    let report = TestReport {
        interface: args.bus.interface.clone(),
        esc_index: args.esc_index,
        node_id: esc.node_id,
        name: esc.name.clone(),
        unique_id: esc.unique_id.clone(),
        throttle_pct: args.throttle_pct,
        rpm: speed_to_rpm(speed_rad_s),
        speed_rad_s: rpm_to_speed(speed_to_rpm(speed_rad_s)),
        reports: measured.count,
        direction: if measured.negative > 0 {
            "reverse (negative rpm)"
        } else {
            "forward, or not reported (an ESC that reports rpm without a sign): check it by eye"
        },
        others,
        interrupted: matches!(ended, Ended::Interrupted(_)),
    };
    if args.json {
        let text = serde_json::to_string_pretty(&report).map_err(Failure::output)?;
        println!("{text}");
    } else {
        print_report(&report);
    }
    if let Ended::Interrupted(signal) = ended {
        return Err(Failure {
            code: exit_code::stopped_by(signal),
            error: anyhow!(
                "interrupted by {}: zeros for 300 ms and disarm were sent",
                signals::name(signal)
            ),
        });
    }
    let turned: Vec<String> = report
        .others
        .iter()
        .filter(|other| other.max_rpm > OTHER_TURNING_RPM)
        .map(|other| {
            format!(
                "ESC index {} (node {}) turned at up to {} rpm",
                other.esc_index, other.node_id, other.max_rpm
            )
        })
        .collect();
    if !turned.is_empty() {
        return Err(esc_drive::failed(anyhow!(
            "only ESC index {} was commanded, but {}: check each ESC's index (`rig can-param`) and the wiring",
            args.esc_index,
            turned.join(", ")
        )));
    }
    if report.reports == 0 || report.rpm == 0 {
        return Err(esc_drive::failed(anyhow!(
            "ESC index {} (node {}) was commanded {:.1} % but reported {} over the last {:.1} s: is the motor connected, and does the ESC follow RawCommand once armed?",
            args.esc_index,
            esc.node_id,
            args.throttle_pct,
            if report.reports == 0 {
                "no esc.Status".to_string()
            } else {
                "0 rpm".to_string()
            },
            args.duration_s / 2.0
        )));
    }
    Ok(())
}

fn print_report(report: &TestReport) {
    println!(
        "ESC index {} on {}: node {} ({}), unique ID {}",
        report.esc_index,
        report.interface,
        report.node_id,
        report.name.as_deref().unwrap_or("no GetNodeInfo answer"),
        report.unique_id.as_deref().unwrap_or("-")
    );
    println!(
        "throttle {:.1} %: {} rpm ({:.1} rad/s), mean of {} reports over the hold's last half",
        report.throttle_pct, report.rpm, report.speed_rad_s, report.reports
    );
    println!("direction: {}", report.direction);
    for other in &report.others {
        println!(
            "ESC index {} (node {}), sent zero: at most {} rpm",
            other.esc_index, other.node_id, other.max_rpm
        );
    }
    println!("stopped: zeros for 300 ms, then disarmed");
}
