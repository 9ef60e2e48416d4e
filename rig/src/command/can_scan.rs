//! `rig can-scan IFACE`: a census of a CAN bus in a few seconds. Our node
//! (node ID 127 unless told otherwise, the top of the range the spec keeps
//! for maintenance tools) listens, asks every node it hears for
//! GetNodeInfo, and runs the allocation server so that nodes without a node
//! ID get one and show up. It prints each node (ID, name, unique ID,
//! health, mode, uptime, the ESC indices it reports and their rates), the
//! interface's state and the controller errors it reported (bus-off,
//! error-passive, no ACK, …, decoded), any other node sending RawCommand
//! and any other allocator.

use std::path::PathBuf;

use anyhow::Context as _;
use esc_bridge::bus_node::{BusEvent, BusNode};
use esc_bridge::dronecan::NodeId;
use esc_bridge::dronecan::node::{AllocatorEvent, Census, CensusReport, HexId};
use esc_bridge::socketcan_bus::{InterfaceState, SocketCanBus, interface_state};
use serde::Serialize;

use crate::cli::Failure;
use crate::cli::exit_code::RUN_FAILED;

/// The arguments of `rig can-scan`.
#[derive(clap::Args)]
pub struct CanScanArgs {
    /// CAN interface (can0 on the bench, vcan0 in tests).
    interface: String,
    /// How long to listen, s (1..=60; every node publishes NodeStatus at
    /// least once a second).
    #[arg(long, default_value_t = 3, value_parser = clap::value_parser!(u64).range(1..=60))]
    duration_s: u64,
    /// Our node ID (1..=127; 126 and 127 are kept for tools like this one).
    #[arg(long, default_value_t = 127, value_parser = clap::value_parser!(u8).range(1..=127))]
    node_id: u8,
    /// Do not answer allocation requests (nodes without an ID are then
    /// listed as waiting).
    #[arg(long)]
    no_allocator: bool,
    /// The allocation table (unique ID → node ID), kept across runs
    /// (default: ~/.local/state/quadrig/allocation-IFACE.txt).
    #[arg(long, value_name = "FILE")]
    allocation_table: Option<PathBuf>,
    /// Print JSON instead of a table.
    #[arg(long)]
    json: bool,
}

/// A node ID granted during the scan.
#[derive(Serialize)]
struct Grant {
    node_id: u8,
    unique_id: String,
    new: bool,
}

#[derive(Serialize)]
struct ScanReport {
    interface: String,
    state: InterfaceState,
    our_node_id: u8,
    allocator: &'static str,
    granted: Vec<Grant>,
    /// The controller's error conditions during the scan, decoded, with
    /// how many error frames reported each.
    controller_errors: Vec<ControllerError>,
    #[serde(flatten)]
    census: CensusReport,
}

#[derive(Serialize)]
struct ControllerError {
    condition: String,
    frames: u64,
}

/// Runs `rig can-scan`.
pub fn execute(args: CanScanArgs) -> Result<(), Failure> {
    let failed = |error: anyhow::Error| Failure {
        code: RUN_FAILED,
        error,
    };
    let node_id = NodeId::new(args.node_id).map_err(Failure::input)?;
    let state = interface_state(&args.interface).map_err(|e| failed(e.into()))?;
    let allocator = super::allocator_setup(
        &args.interface,
        args.no_allocator,
        args.allocation_table.as_deref(),
    )?;
    let bus = SocketCanBus::open(&args.interface).map_err(|e| failed(e.into()))?;
    let own = super::own_node(node_id, "can-scan")?;
    match allocator.as_ref().map(|setup| setup.path.as_path()) {
        Some(path) => eprintln!(
            "can-scan: listening on {} as node {node_id} for {} s, allocator on (table {})",
            args.interface,
            args.duration_s,
            path.display()
        ),
        None => eprintln!(
            "can-scan: listening on {} as node {node_id} for {} s, allocator off",
            args.interface, args.duration_s
        ),
    }
    let mut node = BusNode::new(bus, super::monotonic_clock(), own, allocator);
    let mut census = Census::new();
    let listen_until_us = args.duration_s * 1_000_000;
    // After listening, a little longer for the last GetNodeInfo answers.
    let settle_until_us = listen_until_us + 1_500_000;
    let mut granted = Vec::new();
    let mut allocator_state = if args.no_allocator { "off" } else { "on" };
    loop {
        let now_us = node.now_us();
        if now_us >= settle_until_us || (now_us >= listen_until_us && census.settled()) {
            break;
        }
        let until_us = if now_us < listen_until_us {
            listen_until_us
        } else {
            settle_until_us
        };
        let received = node
            .next_transfer(until_us.min(now_us + 50_000))
            .context("the scan stopped")
            .map_err(failed)?;
        if let Some((transfer, at_us)) = received {
            census.accept(&transfer, at_us);
        }
        for event in node.take_events() {
            match event {
                BusEvent::Allocator(AllocatorEvent::Granted {
                    unique_id,
                    node_id,
                    new,
                }) => granted.push(Grant {
                    node_id: node_id.get(),
                    unique_id: HexId(unique_id).to_string(),
                    new,
                }),
                BusEvent::Allocator(AllocatorEvent::StoodDown { other }) => {
                    allocator_state = "stood down (another allocator answered)";
                    if !args.json {
                        eprintln!(
                            "warning: node {other} answers allocation requests: ours stands down (two allocators must never both answer)"
                        );
                    }
                }
                BusEvent::Allocator(AllocatorEvent::NoFreeId { unique_id }) => {
                    eprintln!(
                        "warning: node {} asks for a node ID but every ID up to 125 is taken",
                        HexId(unique_id)
                    );
                }
            }
        }
        super::ask_node_info(&mut node, &mut census)
            .context("cannot ask GetNodeInfo")
            .map_err(failed)?;
    }
    let report = ScanReport {
        interface: args.interface.clone(),
        state,
        our_node_id: node_id.get(),
        allocator: allocator_state,
        granted,
        controller_errors: node
            .bus_errors()
            .iter()
            .map(|(condition, frames)| ControllerError {
                condition: condition.clone(),
                frames: *frames,
            })
            .collect(),
        census: census.report(),
    };
    if args.json {
        let text = serde_json::to_string_pretty(&report).map_err(Failure::output)?;
        println!("{text}");
    } else {
        print_report(&report);
    }
    Ok(())
}

fn optional<T: std::fmt::Display>(value: Option<T>) -> String {
    value.map_or("-".to_string(), |value| value.to_string())
}

fn print_report(report: &ScanReport) {
    let state = &report.state;
    println!(
        "{}: {}, state {}, bitrate {}, restart-ms {}{}",
        report.interface,
        if state.up { "up" } else { "DOWN" },
        state.state.unwrap_or("- (virtual)"),
        optional(state.bitrate),
        optional(state.restart_ms),
        state
            .error_counters
            .map_or(String::new(), |(tx, rx)| format!(
                ", errors tx {tx} rx {rx}"
            )),
    );
    if state.restart_ms == Some(0) {
        println!(
            "  hint: bus-off recovery is off (restart-ms 0): after a bus-off the interface stays off until `ip link set {} type can restart-ms 100`",
            report.interface
        );
    }
    println!(
        "{:>4}  {:<24} {:<32}  {:<8} {:<12} {:>8}  ESC index @ rate",
        "node", "name", "unique ID", "health", "mode", "uptime"
    );
    for node in &report.census.nodes {
        let escs: Vec<String> = node
            .escs
            .iter()
            .map(|esc| {
                format!(
                    "{} @ {}",
                    esc.esc_index,
                    esc.rate_hz
                        .map_or("-".to_string(), |rate| format!("{rate:.0} Hz"))
                )
            })
            .collect();
        println!(
            "{:>4}  {:<24} {:<32}  {:<8} {:<12} {:>6} s  {}",
            node.node_id,
            node.name.as_deref().unwrap_or("(no GetNodeInfo answer)"),
            node.unique_id.as_deref().unwrap_or("-"),
            node.health,
            node.mode,
            node.uptime_s,
            if escs.is_empty() {
                "-".to_string()
            } else {
                escs.join(", ")
            }
        );
    }
    println!(
        "{:>4}  this tool (allocator {})",
        report.our_node_id, report.allocator
    );
    for grant in &report.granted {
        println!(
            "granted node ID {} to {}{}",
            grant.node_id,
            grant.unique_id,
            if grant.new {
                " (new)"
            } else {
                " (from the table)"
            }
        );
    }
    let list = |ids: &[u8]| {
        if ids.is_empty() {
            "none".to_string()
        } else {
            ids.iter().map(u8::to_string).collect::<Vec<_>>().join(", ")
        }
    };
    for error in &report.controller_errors {
        println!(
            "CAN controller: {} ({} error frames)",
            error.condition, error.frames
        );
    }
    println!(
        "RawCommand senders: {}",
        list(&report.census.raw_command_senders)
    );
    println!("other allocators: {}", list(&report.census.allocators));
    if !report.census.waiting_for_id.is_empty() {
        println!(
            "waiting for a node ID (unique ID starts): {}",
            report.census.waiting_for_id.join(", ")
        );
    }
}
