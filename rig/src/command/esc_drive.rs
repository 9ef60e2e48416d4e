//! What `rig esc-test` and `rig esc-calibrate` share: our node on the bus
//! (with the allocation server, so ESCs out of the box get their IDs), a
//! census to find the ESCs and refuse a bus that is not safe to drive, and
//! the loop that runs a [`MotorDrive`] on the socket, catching Ctrl-C and
//! SIGTERM so that every way out ends in zeros, then disarm.

use std::path::PathBuf;

use anyhow::{Context as _, anyhow};
use esc_bridge::bridge::{ARMING_PRIORITY, COMMAND_PRIORITY};
use esc_bridge::bus_node::{BusEvent, BusNode};
use esc_bridge::dronecan::node::{AllocatorEvent, Census, CensusReport, HexId};
use esc_bridge::dronecan::{
    ArmingStatus, EscStatus, Message as _, NodeId, Port, Priority, SafetyState,
};
use esc_bridge::link::CanBus;
use esc_bridge::motor_drive::{DriveStep, MotorDrive};
use esc_bridge::socketcan_bus::SocketCanBus;
use rig_ipc::signals;

use crate::cli::Failure;
use crate::cli::exit_code::{self, RUN_FAILED};

/// Highest throttle without a confirmation, fraction of full scale.
pub const UNCONFIRMED_THROTTLE: f64 = 0.15;

/// The bus side of a bench verb that drives ESCs.
#[derive(clap::Args)]
pub struct BusArgs {
    /// CAN interface (can0 on the bench, vcan0 in tests).
    pub interface: String,
    /// Our node ID (1..=127; 126 and 127 are kept for tools like this one).
    #[arg(long, default_value_t = 127, value_parser = clap::value_parser!(u8).range(1..=127))]
    pub node_id: u8,
    /// Listen this long before driving anything, s (1..=30): every node
    /// sends NodeStatus at least once a second.
    #[arg(long, default_value_t = 2, value_parser = clap::value_parser!(u64).range(1..=30))]
    pub listen_s: u64,
    /// Do not answer allocation requests.
    #[arg(long)]
    pub no_allocator: bool,
    /// The allocation table (default: ~/.local/state/quadrig/allocation-IFACE.txt).
    #[arg(long, value_name = "FILE", conflicts_with = "no_allocator")]
    pub allocation_table: Option<PathBuf>,
}

/// A failed run of the tool ([`RUN_FAILED`]).
pub fn failed(error: anyhow::Error) -> Failure {
    Failure {
        code: RUN_FAILED,
        error,
    }
}

/// Our node on the bus.
pub type Node = BusNode<SocketCanBus, Box<dyn FnMut() -> u64>>;

/// Opens the bus as node `tool`, the allocator on unless told otherwise.
pub fn open(args: &BusArgs, tool: &str) -> Result<Node, Failure> {
    let node_id = NodeId::new(args.node_id).map_err(Failure::input)?;
    let allocator = super::allocator_setup(
        &args.interface,
        args.no_allocator,
        args.allocation_table.as_deref(),
    )?;
    let bus = SocketCanBus::open(&args.interface).map_err(|e| failed(e.into()))?;
    let own = super::own_node(node_id, tool)?;
    let clock: Box<dyn FnMut() -> u64> = Box::new(super::monotonic_clock());
    Ok(BusNode::new(bus, clock, own, allocator))
}

/// Listens `listen_us`, asking every node for GetNodeInfo, and returns the
/// census; the allocator's news goes to stderr.
pub fn listen(node: &mut Node, listen_us: u64, tool: &str) -> Result<CensusReport, Failure> {
    let mut census = Census::new();
    let until_us = node.now_us() + listen_us;
    loop {
        let now_us = node.now_us();
        if now_us >= until_us {
            return Ok(census.report());
        }
        if let Some(signal) = signals::received() {
            return Err(Failure {
                code: exit_code::stopped_by(signal),
                error: anyhow!(
                    "interrupted by {} while listening; nothing was armed",
                    signals::name(signal)
                ),
            });
        }
        let received = node
            .next_transfer(until_us.min(now_us + 50_000))
            .context("listening failed")
            .map_err(failed)?;
        if let Some((transfer, at_us)) = received {
            census.accept(&transfer, at_us);
        }
        for event in node.take_events() {
            let BusEvent::Allocator(event) = event;
            match event {
                AllocatorEvent::Granted {
                    unique_id, node_id, ..
                } => {
                    census.allocated(&unique_id);
                    eprintln!(
                        "{tool}: allocator: node {} gets node ID {node_id}",
                        HexId(unique_id)
                    );
                }
                AllocatorEvent::StoodDown { other } => eprintln!(
                    "{tool}: allocator: node {other} answers allocation requests; ours stands down"
                ),
                AllocatorEvent::NoFreeId { unique_id } => eprintln!(
                    "{tool}: allocator: node {} asks for a node ID but every ID up to 125 is taken",
                    HexId(unique_id)
                ),
            }
        }
        super::ask_node_info(node, &mut census)
            .context("cannot ask GetNodeInfo")
            .map_err(failed)?;
    }
}

/// The node that reports an ESC index.
#[derive(Clone, Debug)]
pub struct FoundEsc {
    /// The ESC index.
    pub esc_index: u8,
    /// Its node.
    pub node_id: u8,
    /// Its name (GetNodeInfo).
    pub name: Option<String>,
    /// Its unique ID, hex.
    pub unique_id: Option<String>,
}

/// Finds the node of each of `indices` in the census and checks the bus is
/// safe to drive: each index reported by exactly one OPERATIONAL node not in
/// error, and no other node sending RawCommand. Refuses with every problem.
pub fn find(report: &CensusReport, indices: &[u8]) -> Result<Vec<FoundEsc>, Failure> {
    let mut problems = Vec::new();
    let mut found = Vec::new();
    for &esc_index in indices {
        let nodes: Vec<_> = report
            .nodes
            .iter()
            .filter(|node| node.escs.iter().any(|esc| esc.esc_index == esc_index))
            .collect();
        match nodes.as_slice() {
            [] => problems.push(format!(
                "no node reports ESC index {esc_index} (see `rig can-scan`; give an ESC that index with `rig can-param IFACE NODE ESC_NUMBER {esc_index}` on AP_Periph)"
            )),
            [node] if node.mode != "operational" || matches!(node.health, "error" | "critical") => {
                problems.push(format!(
                    "node {} (ESC index {esc_index}) is {}, health {}: it must be operational and without error",
                    node.node_id, node.mode, node.health
                ));
            }
            [node] => found.push(FoundEsc {
                esc_index,
                node_id: node.node_id,
                name: node.name.clone(),
                unique_id: node.unique_id.clone(),
            }),
            several => problems.push(format!(
                "ESC index {esc_index} is reported by nodes {:?}: give each ESC its own index (`rig can-param`)",
                several.iter().map(|node| node.node_id).collect::<Vec<_>>()
            )),
        }
    }
    for node in &report.raw_command_senders {
        problems.push(format!(
            "node {node} sends RawCommand: its commands would fight ours; disconnect it (a flight controller left on the bus?)"
        ));
    }
    if problems.is_empty() {
        Ok(found)
    } else {
        Err(failed(anyhow!(
            "refusing to drive the ESCs: {}",
            problems.join("; ")
        )))
    }
}

/// One slot past the highest ESC index the census heard (and the driven
/// ones): every ESC on the bus hears an explicit zero.
pub fn command_len(report: &CensusReport, driven: &[u8]) -> usize {
    report
        .nodes
        .iter()
        .flat_map(|node| node.escs.iter().map(|esc| esc.esc_index))
        .chain(driven.iter().copied())
        .max()
        .map_or(1, |index| usize::from(index) + 1)
}

/// How a drive ended.
pub enum Ended {
    /// The plan ran to its end.
    Completed,
    /// A stop signal cut it short (the stop sequence still ran).
    Interrupted(i32),
}

/// Runs `drive` on the bus to its end: each step sent when due, each
/// esc.Status passed in. A stop signal or a failed send starts the stop
/// sequence; sends during it that fail are counted and it goes on. A panic
/// inside (which the loop is written never to raise) still leaves through
/// the stop sequence before it unwinds further.
pub fn run<B: CanBus, C: FnMut() -> u64>(
    node: &mut BusNode<B, C>,
    drive: &mut MotorDrive,
) -> Result<Ended, Failure> {
    let outcome = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
        drive_loop(node, drive, false)
    }));
    match outcome {
        Ok(outcome) => outcome,
        Err(panic) => {
            let stopped = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
                drive_loop(node, drive, true)
            }));
            if stopped.is_err() {
                // The drive itself is broken: zeros to every index, then
                // disarm, built without it.
                eprintln!("rig: the stop sequence failed too; sending zeros and disarm directly");
                emergency_stop(node);
            }
            std::panic::resume_unwind(panic)
        }
    }
}

/// Zero throttle to all 20 ESC indices for [`esc_bridge::bridge::ZERO_HOLD_US`]
/// at the drive's command rate, then ArmingStatus DISARMED and SafetyState
/// SAFETY_ON; errors ignored (nothing is left to report them to).
fn emergency_stop<B: CanBus, C: FnMut() -> u64>(node: &mut BusNode<B, C>) {
    let (Ok(command_priority), Ok(arming_priority)) = (
        Priority::new(COMMAND_PRIORITY),
        Priority::new(ARMING_PRIORITY),
    ) else {
        return;
    };
    let zeros = esc_bridge::dronecan::RawCommand::new(&[0; 20]).unwrap_or_default();
    let start = std::time::Instant::now();
    while start.elapsed() < std::time::Duration::from_micros(esc_bridge::bridge::ZERO_HOLD_US) {
        let _ = node.broadcast(&zeros, command_priority);
        std::thread::sleep(std::time::Duration::from_micros(
            esc_bridge::motor_drive::COMMAND_PERIOD_US,
        ));
    }
    let _ = node.broadcast(
        &ArmingStatus {
            status: ArmingStatus::DISARMED,
        },
        arming_priority,
    );
    let _ = node.broadcast(
        &SafetyState {
            status: SafetyState::SAFETY_ON,
        },
        arming_priority,
    );
}

/// [`run`]'s loop; with `stopping` the stop sequence from the first step.
fn drive_loop<B: CanBus, C: FnMut() -> u64>(
    node: &mut BusNode<B, C>,
    drive: &mut MotorDrive,
    stopping: bool,
) -> Result<Ended, Failure> {
    let command_priority = Priority::new(COMMAND_PRIORITY).map_err(Failure::input)?;
    let arming_priority = Priority::new(ARMING_PRIORITY).map_err(Failure::input)?;
    let mut first_error: Option<anyhow::Error> = None;
    let mut failed_sends = 0u64;
    let mut next_us = node.now_us();
    loop {
        let now_us = node.now_us();
        if now_us >= next_us {
            let stop = stopping || signals::received().is_some() || first_error.is_some();
            let sent = match drive.poll(now_us, stop) {
                DriveStep::Command {
                    command,
                    arm,
                    next_us: next,
                } => {
                    next_us = next;
                    let arming = if arm {
                        node.broadcast(
                            &SafetyState {
                                status: SafetyState::SAFETY_OFF,
                            },
                            arming_priority,
                        )
                        .and_then(|()| {
                            node.broadcast(
                                &ArmingStatus {
                                    status: ArmingStatus::FULLY_ARMED,
                                },
                                arming_priority,
                            )
                        })
                    } else {
                        Ok(())
                    };
                    arming.and_then(|()| node.broadcast(&command, command_priority))
                }
                DriveStep::Disarm { next_us: next } => {
                    next_us = next;
                    node.broadcast(
                        &ArmingStatus {
                            status: ArmingStatus::DISARMED,
                        },
                        arming_priority,
                    )
                    .and_then(|()| {
                        node.broadcast(
                            &SafetyState {
                                status: SafetyState::SAFETY_ON,
                            },
                            arming_priority,
                        )
                    })
                }
                DriveStep::Done => break,
            };
            if let Err(error) = sent {
                failed_sends += 1;
                first_error
                    .get_or_insert_with(|| anyhow::Error::new(error).context("sending failed"));
            }
            continue;
        }
        if stopping {
            // After a panic: send the stop sequence, read nothing.
            let wait_us = next_us.saturating_sub(node.now_us());
            std::thread::sleep(std::time::Duration::from_micros(wait_us.min(1_000)));
            continue;
        }
        match node.next_transfer(next_us) {
            Ok(Some((transfer, at_us))) => {
                if transfer.port() == Port::Message(EscStatus::DATA_TYPE_ID)
                    && let (Ok(status), Some(source)) =
                        (transfer.decode::<EscStatus>(), transfer.source())
                {
                    drive.on_status(&status, source, at_us);
                }
            }
            Ok(None) => {}
            Err(error) => {
                first_error
                    .get_or_insert_with(|| anyhow::Error::new(error).context("the bus failed"));
                // Keep to the command period while the bus is failing.
                std::thread::sleep(std::time::Duration::from_millis(1));
            }
        }
    }
    if let Some(error) = first_error {
        return Err(failed(error.context(format!(
            "stopped: zeros and disarm were sent after it ({failed_sends} send(s) refused)"
        ))));
    }
    Ok(match signals::received() {
        Some(signal) => Ended::Interrupted(signal),
        None => Ended::Completed,
    })
}

/// The refusal of a throttle above [`UNCONFIRMED_THROTTLE`] without the
/// confirmation flag.
pub fn check_throttle(
    throttle: f64,
    confirmed: bool,
    flag: &str,
    what: &str,
) -> Result<(), Failure> {
    if !(throttle > 0.0 && throttle <= 1.0) {
        return Err(Failure::input(anyhow!(
            "a throttle of {:.1} % is outside (0, 100] %",
            throttle * 100.0
        )));
    }
    if throttle > UNCONFIRMED_THROTTLE && !confirmed {
        return Err(Failure::input(anyhow!(
            "a throttle of {:.1} % is above {:.0} %: confirm {what} with {flag}",
            throttle * 100.0,
            UNCONFIRMED_THROTTLE * 100.0
        )));
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use esc_bridge::bridge::ThrottleLimits;
    use esc_bridge::dronecan::{RawCommand, Receiver};
    use esc_bridge::link::{LinkError, LoopbackBus, Received};
    use esc_bridge::motor_drive::{DriveConfig, Level};

    /// A loopback bus whose `receive` panics once, after `panic_after`
    /// frames were sent: a bug inside the drive loop, mid-drive.
    struct PanicsOnce {
        bus: LoopbackBus,
        sent: usize,
        panic_after: usize,
        panicked: bool,
        /// When each frame was sent, in order.
        sent_at: std::rc::Rc<std::cell::RefCell<Vec<std::time::Instant>>>,
    }

    impl CanBus for PanicsOnce {
        fn interface(&self) -> &str {
            self.bus.interface()
        }

        fn send(&mut self, frame: &esc_bridge::dronecan::CanFrame) -> Result<(), LinkError> {
            self.sent += 1;
            self.sent_at.borrow_mut().push(std::time::Instant::now());
            self.bus.send(frame)
        }

        fn receive(&mut self, timeout: std::time::Duration) -> Result<Option<Received>, LinkError> {
            if self.sent >= self.panic_after && !self.panicked {
                self.panicked = true;
                panic!("injected bug in the drive loop");
            }
            self.bus.receive(timeout)
        }

        fn rx_overflow_frames(&self) -> u64 {
            0
        }
    }

    /// What the other end heard, in order.
    #[derive(Debug, PartialEq)]
    enum Heard {
        Command(Vec<i16>),
        Arming(u8),
        Safety(u8),
    }

    #[test]
    fn a_panic_mid_drive_still_ends_in_zeros_then_disarm() {
        let (ours, mut theirs) = LoopbackBus::pair();
        let sent_at = std::rc::Rc::new(std::cell::RefCell::new(Vec::new()));
        let bus = PanicsOnce {
            bus: ours,
            sent: 0,
            panic_after: 60,
            panicked: false,
            sent_at: sent_at.clone(),
        };
        let own =
            esc_bridge::bus_node::quadrig_node(NodeId::new(127).unwrap(), "esc-test").unwrap();
        let mut node = BusNode::new(bus, super::super::monotonic_clock(), own, None);
        let mut drive = MotorDrive::new(DriveConfig {
            driven: vec![1],
            command_len: 4,
            plan: vec![Level {
                throttle: 0.1,
                hold_us: 1_000_000,
                measure_us: 500_000,
            }],
            limits: ThrottleLimits {
                cap: 0.1,
                slew_per_s: 10.0,
            },
        });
        let outcome =
            std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| run(&mut node, &mut drive)));
        assert!(outcome.is_err(), "the panic goes on up");
        let mut receiver = Receiver::new(&[
            (RawCommand::DATA_TYPE_ID, RawCommand::SIGNATURE),
            (ArmingStatus::DATA_TYPE_ID, ArmingStatus::SIGNATURE),
            (SafetyState::DATA_TYPE_ID, SafetyState::SIGNATURE),
        ]);
        let mut heard = Vec::new();
        // Every message here is one frame: frame i was sent at sent_at[i].
        let mut times = Vec::new();
        let sent_at = sent_at.borrow();
        let mut index = 0;
        while let Ok(Some(Received::Frame(frame))) = theirs.receive(Default::default()) {
            let at = sent_at[index];
            index += 1;
            let Ok(Some(transfer)) = receiver.accept(&frame, 0) else {
                continue;
            };
            times.push(at);
            heard.push(match transfer.data_type_id() {
                Some(RawCommand::DATA_TYPE_ID) => {
                    let command: RawCommand = transfer.decode().unwrap();
                    Heard::Command(command.commands().to_vec())
                }
                Some(ArmingStatus::DATA_TYPE_ID) => {
                    Heard::Arming(transfer.decode::<ArmingStatus>().unwrap().status)
                }
                _ => Heard::Safety(transfer.decode::<SafetyState>().unwrap().status),
            });
        }
        // Driving when it panicked: slot 1 had a throttle.
        let driving = heard
            .iter()
            .position(|h| matches!(h, Heard::Command(slots) if slots[1] > 0))
            .expect("a throttle before the panic");
        // Then zeros for at least 300 ms of the sender's clock, then disarm
        // and safety on, and nothing else.
        let tail = &heard[driving..];
        let last_throttle = tail
            .iter()
            .rposition(|h| matches!(h, Heard::Command(slots) if slots.iter().any(|&s| s != 0)))
            .unwrap();
        let after = &tail[last_throttle + 1..];
        let zeros = after
            .iter()
            .take_while(|h| **h == Heard::Command(vec![0; 4]))
            .count();
        assert!(zeros >= 2, "{zeros} zero commands: {after:?}");
        let first_zero = driving + last_throttle + 1;
        let held = times[first_zero + zeros] - times[first_zero];
        assert!(
            held >= std::time::Duration::from_micros(esc_bridge::bridge::MIN_ZERO_US),
            "zeros for {held:?} only"
        );
        // The disarm, as many times as the sequence repeats it.
        let disarms = &after[zeros..];
        assert!(!disarms.is_empty(), "{after:?}");
        for pair in disarms.chunks(2) {
            assert_eq!(
                pair,
                [
                    Heard::Arming(ArmingStatus::DISARMED),
                    Heard::Safety(SafetyState::SAFETY_ON)
                ],
                "{disarms:?}"
            );
        }
    }
}
