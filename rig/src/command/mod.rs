//! The verbs of `rig`, one module each, and what several of them share:
//! loading a scenario, opening a Rerun session, the progress bar and the
//! summary table of a run.

pub mod bench;
pub mod can_load;
pub mod can_param;
pub mod can_scan;
pub mod compare;
pub mod esc_calibrate;
mod esc_drive;
pub mod esc_sim;
pub mod esc_test;
pub mod report;
pub mod run;
pub mod sim;

use std::path::Path;

use esc_bridge::bus_node::{
    AllocatorSetup, BusNode, BusNodeError, default_allocation_table, load_table, quadrig_node,
};
use esc_bridge::dronecan::GetNodeInfoRequest;
use esc_bridge::dronecan::NodeId;
use esc_bridge::dronecan::node::Census;
use esc_bridge::dronecan::node::DEFAULT_DISCOVERY_US;
use esc_bridge::dronecan::node::OwnNode;
use esc_bridge::link::CanBus;
use indicatif::{ProgressBar, ProgressStyle};
use rig::metrics::RunMetrics;
use rig::rerun::{RerunSession, RerunSink};
use rig_scenario::Scenario;

use crate::cli::Failure;

/// Our node on the bus for a bench tool (`rig can-scan`, `rig can-param`):
/// named `org.quadrig.<tool>`, with a unique ID stable on this machine.
pub fn own_node(node_id: NodeId, tool: &str) -> Result<OwnNode, Failure> {
    quadrig_node(node_id, tool).map_err(Failure::input)
}

/// The allocation server of a bench tool: off with `--no-allocator`,
/// else on the table given or the interface's default one.
pub fn allocator_setup(
    interface: &str,
    no_allocator: bool,
    table: Option<&Path>,
) -> Result<Option<AllocatorSetup>, Failure> {
    if no_allocator {
        return Ok(None);
    }
    let path = table.map_or_else(|| default_allocation_table(interface), Path::to_path_buf);
    let table = load_table(&path).map_err(Failure::input)?;
    Ok(Some(AllocatorSetup {
        table,
        path,
        discovery_us: DEFAULT_DISCOVERY_US,
    }))
}

/// Asks GetNodeInfo of every node the census wants to know more about.
pub fn ask_node_info<B: CanBus, C: FnMut() -> u64>(
    node: &mut BusNode<B, C>,
    census: &mut Census,
) -> Result<(), BusNodeError> {
    let now_us = node.now_us();
    for destination in census.due_requests(now_us) {
        let transfer_id = node.request(destination, &GetNodeInfoRequest)?;
        census.sent(destination, transfer_id, now_us);
    }
    Ok(())
}

/// Microseconds since the first call: the bench node's clock.
pub fn monotonic_clock() -> impl FnMut() -> u64 {
    let started = std::time::Instant::now();
    move || started.elapsed().as_micros() as u64
}

/// Loads a scenario file, with the seed overridden when `seed` is given.
pub fn load(path: &Path, seed: Option<u64>) -> Result<Scenario, Failure> {
    let mut scenario = Scenario::load(path).map_err(Failure::input)?;
    if let Some(seed) = seed {
        scenario.scenario.seed = seed;
    }
    Ok(scenario)
}

/// The Rerun session of a run, when `--rerun` asked for one.
/// `timing`: the recording has the per-tick process timing (multi-process
/// runs).
pub fn open_session(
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

/// The progress bar of a run of `ticks` ticks, labelled `prefix`.
pub fn progress_bar(ticks: u64, prefix: String) -> Result<ProgressBar, Failure> {
    let bar = ProgressBar::new(ticks);
    bar.set_style(
        ProgressStyle::with_template(
            "{prefix} [{bar:40}] {pos}/{len} ticks ({per_sec}, eta {eta})",
        )
        .map_err(Failure::output)?
        .progress_chars("=> "),
    );
    bar.set_prefix(prefix);
    Ok(bar)
}

fn degrees(value: f64) -> String {
    format!("{:.4}", value.to_degrees())
}

/// Prints the metrics of one run (`rig sim`, `rig run`) as a table.
pub fn print_summary(metrics: &RunMetrics, wall_s: f64) {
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
