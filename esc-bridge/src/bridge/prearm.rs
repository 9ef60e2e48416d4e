//! Pre-arm checks: what the bus must show before the bridge arms ESCs in a
//! realtime run. They read a [`CensusReport`] of the listening before the
//! run (pure: no socket, no clock) and refuse with every problem found,
//! each with what to fix:
//! - every mapped ESC index is reported by exactly one node, and that node
//!   is OPERATIONAL and not in error;
//! - it reports often enough for `--esc-stale-ms`: at least one esc.Status
//!   per stale limit, measured over at least [`MIN_REPORTS`] reports;
//! - no other node sends RawCommand (a flight controller left on the bus
//!   would fight the bridge's commands);
//! - no node is still waiting for a node ID.
//!
//! Our own node ID being free is checked by the node itself on every frame
//! it receives ([`crate::dronecan::node::OwnNode`]).

use rig_msgs::MOTOR_COUNT;

use crate::dronecan::node::{CensusReport, NodeReport};

use super::EscMap;

/// Fewest esc.Status reports a rate is measured from: two close together
/// would pass an ESC that reports far too rarely.
pub const MIN_REPORTS: u64 = 5;

/// What the checks compare against.
#[derive(Clone, Copy, Debug)]
pub struct PreArmConfig {
    /// Which ESC index drives each motor.
    pub esc_map: EscMap,
    /// `--esc-stale-ms`: telemetry older than this is stale, ms of
    /// simulated time.
    pub stale_ms: u64,
    /// Wall seconds per simulated second on the bus: 1 for real ESCs, more
    /// for emulated ESCs on a slowed clock (`--period-us` / 1000).
    pub wall_per_sim: f64,
}

/// One reason not to arm.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum PreArmProblem {
    /// No node reports a mapped ESC index.
    #[error(
        "motor {motor}: no node reports ESC index {esc_index}; give an ESC that index (`rig can-param IFACE NODE ESC_NUMBER {esc_index}` on AP_Periph) or change --esc-map",
        motor = motor + 1
    )]
    Missing {
        /// The motor, 0-based (shown 1-based).
        motor: usize,
        /// Its ESC index.
        esc_index: u8,
    },
    /// Two or more nodes report the same ESC index.
    #[error(
        "motor {motor}: ESC index {esc_index} is reported by nodes {nodes:?}; give each ESC its own index (`rig can-param`)",
        motor = motor + 1
    )]
    Duplicate {
        /// The motor, 0-based.
        motor: usize,
        /// Its ESC index.
        esc_index: u8,
        /// The nodes reporting it.
        nodes: Vec<u8>,
    },
    /// The node of an ESC index is not OPERATIONAL, or reports an error.
    #[error(
        "motor {motor}: node {node} (ESC index {esc_index}) is {mode}, health {health}; it must be operational and without error before arming (see `rig can-scan`)",
        motor = motor + 1
    )]
    NotReady {
        /// The motor, 0-based.
        motor: usize,
        /// Its ESC index.
        esc_index: u8,
        /// The node reporting it.
        node: u8,
        /// Its NodeStatus mode.
        mode: &'static str,
        /// Its NodeStatus health.
        health: &'static str,
    },
    /// An ESC reports too rarely for the stale limit.
    #[error(
        "motor {motor}: node {node} reports ESC index {esc_index} at {rate}, slower than one esc.Status per --esc-stale-ms {stale_ms} ({needed_hz:.1} Hz); raise the ESC's telemetry rate or --esc-stale-ms",
        motor = motor + 1,
        rate = match rate_hz { Some(hz) => format!("{hz:.1} Hz"), None => format!("fewer than {MIN_REPORTS} reports") }
    )]
    TooSlow {
        /// The motor, 0-based.
        motor: usize,
        /// Its ESC index.
        esc_index: u8,
        /// The node reporting it.
        node: u8,
        /// Its rate in simulated time, Hz (none from fewer than
        /// [`MIN_REPORTS`]).
        rate_hz: Option<f64>,
        /// The stale limit, ms.
        stale_ms: u64,
        /// The slowest rate accepted, Hz.
        needed_hz: f64,
    },
    /// Another node sends RawCommand.
    #[error(
        "node {node} sends RawCommand: its commands would fight the bridge's; disconnect it or stop its ESC output (a flight controller left on the bus?)"
    )]
    OtherSender {
        /// The sender.
        node: u8,
    },
    /// Nodes still ask for a node ID. They are told apart only by the
    /// first 6 bytes of their unique ID (all a request's first stage
    /// carries), so nodes sharing a prefix show once.
    #[error(
        "nodes without a node ID ask for one (unique IDs starting {prefixes}) and ignore commands until they have one; run with the allocator on (no --no-allocator), or give them IDs with `rig can-scan IFACE`"
    )]
    WaitingForId {
        /// Their unique-ID prefixes, hex, comma-separated.
        prefixes: String,
    },
}

/// The checks failed: every problem found.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
#[error("refusing to arm the ESCs: {}", list(.problems))]
pub struct PreArmRefusal {
    /// The problems, motors first.
    pub problems: Vec<PreArmProblem>,
}

fn list(problems: &[PreArmProblem]) -> String {
    problems
        .iter()
        .map(ToString::to_string)
        .collect::<Vec<_>>()
        .join("; ")
}

/// The node found for one motor.
#[derive(Clone, Debug, PartialEq)]
pub struct MotorNode {
    /// The motor, 0-based.
    pub motor: usize,
    /// Its ESC index.
    pub esc_index: u8,
    /// The node that reports it.
    pub node: u8,
    /// Its name, where GetNodeInfo answered.
    pub name: Option<String>,
    /// Its esc.Status rate in simulated time, Hz.
    pub rate_hz: f64,
}

/// Checks the census; returns the node of each motor, or every problem.
pub fn check(
    report: &CensusReport,
    config: &PreArmConfig,
) -> Result<[MotorNode; MOTOR_COUNT], PreArmRefusal> {
    let mut problems = Vec::new();
    let mut found = Vec::with_capacity(MOTOR_COUNT);
    let needed_hz = 1000.0 / config.stale_ms as f64;
    for motor in 0..MOTOR_COUNT {
        let esc_index = config.esc_map.esc_index(motor);
        let reporters: Vec<(&NodeReport, Option<f64>)> = report
            .nodes
            .iter()
            .filter_map(|node| {
                node.escs
                    .iter()
                    .find(|esc| esc.esc_index == esc_index)
                    .map(|esc| {
                        let rate_hz = esc.rate_hz.filter(|_| esc.count >= MIN_REPORTS);
                        (node, rate_hz.map(|hz| hz * config.wall_per_sim))
                    })
            })
            .collect();
        let (node, rate_hz) = match reporters.as_slice() {
            [] => {
                problems.push(PreArmProblem::Missing { motor, esc_index });
                continue;
            }
            [one] => *one,
            several => {
                problems.push(PreArmProblem::Duplicate {
                    motor,
                    esc_index,
                    nodes: several.iter().map(|(node, _)| node.node_id).collect(),
                });
                continue;
            }
        };
        if node.mode != "operational" || matches!(node.health, "error" | "critical") {
            problems.push(PreArmProblem::NotReady {
                motor,
                esc_index,
                node: node.node_id,
                mode: node.mode,
                health: node.health,
            });
        }
        match rate_hz {
            Some(hz) if hz >= needed_hz => found.push(MotorNode {
                motor,
                esc_index,
                node: node.node_id,
                name: node.name.clone(),
                rate_hz: hz,
            }),
            _ => problems.push(PreArmProblem::TooSlow {
                motor,
                esc_index,
                node: node.node_id,
                rate_hz,
                stale_ms: config.stale_ms,
                needed_hz,
            }),
        }
    }
    for &node in &report.raw_command_senders {
        problems.push(PreArmProblem::OtherSender { node });
    }
    if !report.waiting_for_id.is_empty() {
        problems.push(PreArmProblem::WaitingForId {
            prefixes: report.waiting_for_id.join(", "),
        });
    }
    match <[MotorNode; MOTOR_COUNT]>::try_from(found) {
        Ok(motors) if problems.is_empty() => Ok(motors),
        _ => Err(PreArmRefusal { problems }),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::dronecan::node::EscReport;

    fn esc_node(node_id: u8, esc_index: u8, rate_hz: f64) -> NodeReport {
        NodeReport {
            node_id,
            name: Some("com.quadrig.esc".to_string()),
            unique_id: None,
            software_version: None,
            health: "ok",
            mode: "operational",
            uptime_s: 3,
            escs: vec![EscReport {
                esc_index,
                count: 100,
                rate_hz: Some(rate_hz),
                rpm: 0,
            }],
            raw_commands: 0,
        }
    }

    fn bench() -> CensusReport {
        CensusReport {
            nodes: (0..4)
                .map(|index| esc_node(125 - index, index, 50.0))
                .collect(),
            raw_command_senders: Vec::new(),
            allocators: Vec::new(),
            waiting_for_id: Vec::new(),
        }
    }

    const CONFIG: PreArmConfig = PreArmConfig {
        esc_map: EscMap::IDENTITY,
        stale_ms: 30,
        wall_per_sim: 1.0,
    };

    #[test]
    fn four_operational_escs_at_50_hz_pass() {
        let motors = check(&bench(), &CONFIG).unwrap();
        let nodes: Vec<u8> = motors.iter().map(|motor| motor.node).collect();
        assert_eq!(nodes, [125, 124, 123, 122]);
    }

    #[test]
    fn every_problem_is_named_at_once() {
        let mut report = bench();
        // Motor 2's ESC gone, motor 3's index on two nodes, motor 4's ESC
        // too slow and in maintenance; a flight controller commanding; one
        // node still waiting for an ID.
        report.nodes.retain(|node| node.node_id != 124);
        report.nodes.push(esc_node(40, 2, 50.0));
        report.nodes[2].escs[0].rate_hz = Some(20.0);
        report.nodes[2].mode = "maintenance";
        report.raw_command_senders.push(1);
        report.waiting_for_id.push("0a0b0c0d0e0f".to_string());
        let refusal = check(&report, &CONFIG).unwrap_err();
        assert_eq!(
            refusal.problems,
            vec![
                PreArmProblem::Missing {
                    motor: 1,
                    esc_index: 1
                },
                PreArmProblem::Duplicate {
                    motor: 2,
                    esc_index: 2,
                    nodes: vec![123, 40]
                },
                PreArmProblem::NotReady {
                    motor: 3,
                    esc_index: 3,
                    node: 122,
                    mode: "maintenance",
                    health: "ok"
                },
                PreArmProblem::TooSlow {
                    motor: 3,
                    esc_index: 3,
                    node: 122,
                    rate_hz: Some(20.0),
                    stale_ms: 30,
                    needed_hz: 1000.0 / 30.0
                },
                PreArmProblem::OtherSender { node: 1 },
                PreArmProblem::WaitingForId {
                    prefixes: "0a0b0c0d0e0f".to_string()
                },
            ]
        );
        let text = refusal.to_string();
        assert!(text.starts_with("refusing to arm the ESCs: motor 2: no node reports ESC index 1"));
        assert!(
            text.contains("at 20.0 Hz, slower than one esc.Status per --esc-stale-ms 30 (33.3 Hz)")
        );
    }

    #[test]
    fn a_slowed_emulated_clock_scales_the_rate() {
        let mut report = bench();
        for node in &mut report.nodes {
            node.escs[0].rate_hz = Some(10.0);
        }
        // 10 Hz of wall time at 5 ms per emulated tick is 50 Hz emulated.
        let slowed = PreArmConfig {
            wall_per_sim: 5.0,
            ..CONFIG
        };
        assert!(check(&report, &slowed).is_ok());
        assert_eq!(check(&report, &CONFIG).unwrap_err().problems.len(), 4);
    }

    #[test]
    fn a_rate_from_too_few_reports_is_not_taken() {
        let mut report = bench();
        report.nodes[1].escs[0].count = MIN_REPORTS - 1;
        let problems = check(&report, &CONFIG).unwrap_err().problems;
        assert!(
            matches!(
                problems[..],
                [PreArmProblem::TooSlow {
                    node: 124,
                    rate_hz: None,
                    ..
                }]
            ),
            "{problems:?}"
        );
        assert!(problems[0].to_string().contains("at fewer than 5 reports"));
    }

    #[test]
    fn a_warning_passes_an_error_does_not() {
        let mut report = bench();
        report.nodes[0].health = "warning";
        assert!(check(&report, &CONFIG).is_ok());
        report.nodes[0].health = "error";
        assert!(matches!(
            check(&report, &CONFIG).unwrap_err().problems[..],
            [PreArmProblem::NotReady { node: 125, .. }]
        ));
    }
}
