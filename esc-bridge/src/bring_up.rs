//! The bridge's bring-up before a realtime run on CAN ESCs: it listens to
//! the bus as its own node (NodeStatus, GetNodeInfo answered, the
//! allocation server when on), takes a census, and runs the pre-arm checks
//! ([`crate::bridge::prearm`]) until they pass or time is up.
//!
//! It listens at least [`LISTEN_MIN_US`] of simulated time, so every node
//! on the bus has sent NodeStatus (at least once a second, by the spec):
//! a node using our ID, or a flight controller commanding, is found even
//! when quiet otherwise. Then it stops as soon as the checks pass, and at
//! [`LISTEN_MAX_US`] refuses with every problem left: long enough for four
//! ESCs out of the box to be given their IDs and to report. The allocator
//! listens [`crate::dronecan::node::DEFAULT_DISCOVERY_US`] (1.5 s) before
//! its first answer, an allocatee asks every 0.6–1 s and the allocator
//! serves one at a time, and a node's first NodeStatus may come 1 s after
//! its ID: four emulated ESCs pass after 5.1 s.
//!
//! Also the spool-up between the start and tick 0 ([`spool_up`]) and the
//! stop sequence on every way out ([`stop_sequence`]).
//!
//! Generic over the bus and the clock, so the unit tests run it on the
//! in-process loopback.

use crate::bridge::prearm::{self, MotorNode, PreArmConfig, PreArmRefusal};
use crate::bus_node::{BusEvent, BusNode, BusNodeError};
use crate::dronecan::GetNodeInfoRequest;
use crate::dronecan::node::{AllocatorEvent, Census, CensusReport, HexId};
use crate::link::CanBus;
use rig_msgs::MOTOR_COUNT;

/// Shortest listening, µs of simulated time.
pub const LISTEN_MIN_US: u64 = 1_200_000;
/// Longest listening before the checks refuse, µs of simulated time.
pub const LISTEN_MAX_US: u64 = 8_000_000;
/// How often the checks are tried once the shortest listening is over, µs
/// of wall time.
const CHECK_PERIOD_US: u64 = 50_000;

/// Why the bring-up did not end in an armable bus.
#[derive(Debug, thiserror::Error)]
pub enum BringUpError {
    /// The bus or our node failed (a node using our ID among them).
    #[error(transparent)]
    Node(#[from] BusNodeError),
    /// The pre-arm checks still failed at the end of the listening.
    #[error(
        "{refusal} (after listening {listened_ms} ms){}",
        controller_errors(.bus_errors)
    )]
    Refused {
        /// Every problem.
        refusal: PreArmRefusal,
        /// Wall time listened, ms.
        listened_ms: u64,
        /// The controller's error conditions meanwhile, and their counts
        /// (a bus nobody acknowledges explains missing ESCs).
        bus_errors: Vec<(String, u64)>,
    },
}

fn controller_errors(errors: &[(String, u64)]) -> String {
    if errors.is_empty() {
        return String::new();
    }
    let list: Vec<String> = errors
        .iter()
        .map(|(text, count)| format!("{text} ({count} error frames)"))
        .collect();
    format!("; the CAN controller reported: {}", list.join("; "))
}

/// What the bring-up found.
#[derive(Clone, Debug)]
pub struct BringUp {
    /// The node of each motor.
    pub motors: [MotorNode; MOTOR_COUNT],
    /// The census at the end.
    pub census: CensusReport,
    /// What to tell the user: IDs granted, the allocator standing down.
    pub notes: Vec<String>,
    /// Wall time listened, µs.
    pub listened_us: u64,
}

/// A motor's ESC index is on another ESC than the one calibrated for it.
#[derive(Debug, thiserror::Error)]
#[error(
    "refusing to arm the ESCs: motor {motor}'s ESC index {esc_index} is on node {node} (unique ID {now}), but the calibration was measured on unique ID {then}: calibrate again (rig esc-calibrate), or give the calibrated ESC that index"
)]
pub struct CalibratedElsewhere {
    /// The motor, 1-based.
    pub motor: usize,
    /// Its ESC index.
    pub esc_index: u8,
    /// The node reporting that index now.
    pub node: u8,
    /// That node's unique ID.
    pub now: String,
    /// The unique ID in the calibration.
    pub then: String,
}

impl BringUp {
    /// Checks each motor's ESC against the unique ID it was calibrated on
    /// (`calibrated`, in motor order; empty: unknown). A node that did not
    /// answer GetNodeInfo passes: its unique ID is unknown.
    pub fn check_calibrated(
        &self,
        calibrated: &[String; MOTOR_COUNT],
    ) -> Result<(), CalibratedElsewhere> {
        for motor in &self.motors {
            let now = self
                .census
                .nodes
                .iter()
                .find(|node| node.node_id == motor.node)
                .and_then(|node| node.unique_id.clone());
            let then = &calibrated[motor.motor];
            if let Some(now) = now
                && !then.is_empty()
                && now != *then
            {
                return Err(CalibratedElsewhere {
                    motor: motor.motor + 1,
                    esc_index: motor.esc_index,
                    node: motor.node,
                    now,
                    then: then.clone(),
                });
            }
        }
        Ok(())
    }
}

fn note(event: BusEvent) -> String {
    match event {
        BusEvent::Allocator(AllocatorEvent::Granted {
            unique_id,
            node_id,
            new,
        }) => format!(
            "allocator: node {} gets node ID {node_id}{}",
            HexId(unique_id),
            if new { " (new)" } else { " (from the table)" }
        ),
        BusEvent::Allocator(AllocatorEvent::StoodDown { other }) => format!(
            "allocator: node {other} answers allocation requests; ours stands down (two allocators must never both answer)"
        ),
        BusEvent::Allocator(AllocatorEvent::NoFreeId { unique_id }) => format!(
            "allocator: node {} asks for a node ID but every ID up to 125 is taken",
            HexId(unique_id)
        ),
    }
}

/// Listens on `node` and checks the bus against `config`; `stop` is looked
/// at between waits (a caught signal ends the bring-up with `Ok(None)`).
pub fn bring_up<B: CanBus, C: FnMut() -> u64>(
    node: &mut BusNode<B, C>,
    config: &PreArmConfig,
    mut stop: impl FnMut() -> bool,
) -> Result<Option<BringUp>, BringUpError> {
    let started_us = node.now_us();
    let scale = |sim_us: u64| (sim_us as f64 * config.wall_per_sim) as u64;
    let min_us = started_us + scale(LISTEN_MIN_US);
    let max_us = started_us + scale(LISTEN_MAX_US);
    let mut census = Census::new();
    let mut notes = Vec::new();
    let mut next_check_us = min_us;
    loop {
        if stop() {
            return Ok(None);
        }
        let now_us = node.now_us();
        if now_us >= next_check_us {
            let report = census.report();
            match prearm::check(&report, config) {
                Ok(motors) => {
                    return Ok(Some(BringUp {
                        motors,
                        census: report,
                        notes,
                        listened_us: now_us - started_us,
                    }));
                }
                Err(refusal) if now_us >= max_us => {
                    return Err(BringUpError::Refused {
                        refusal,
                        listened_ms: (now_us - started_us) / 1000,
                        bus_errors: node.bus_errors().to_vec(),
                    });
                }
                Err(_) => next_check_us = now_us + CHECK_PERIOD_US,
            }
        }
        if let Some((transfer, at_us)) = node.next_transfer(next_check_us.min(now_us + 20_000))? {
            census.accept(&transfer, at_us);
        }
        for event in node.take_events() {
            if let BusEvent::Allocator(AllocatorEvent::Granted { unique_id, .. }) = event {
                census.allocated(&unique_id);
            }
            notes.push(note(event));
        }
        let now_us = node.now_us();
        for destination in census.due_requests(now_us) {
            let transfer_id = node.request(destination, &GetNodeInfoRequest)?;
            census.sent(destination, transfer_id, now_us);
        }
    }
}

/// Why the spool-up did not end with the motors at the initial speed.
#[derive(Debug, thiserror::Error)]
pub enum SpoolUpFailed {
    /// A frame could not be sent or received.
    #[error(transparent)]
    Link(#[from] crate::link::LinkError),
    /// A command could not be encoded, or the bus showed a problem (a node
    /// on our ID, a node waiting for one).
    #[error(transparent)]
    Bridge(#[from] crate::bridge::BridgeError),
    /// A motor is not at the initial speed at the end.
    #[error(transparent)]
    Short(#[from] crate::bridge::SpoolUpError),
}

/// How often the spool-up sends, µs on the shell's clock.
#[derive(Clone, Copy, Debug)]
pub struct SpoolUpPeriods {
    /// RawCommand (one per tick of the run).
    pub command_us: u64,
    /// SafetyState and ArmingStatus (as in the run, 10 Hz of simulated time).
    pub arming_us: u64,
    /// Our NodeStatus (as in the run, 1 Hz of simulated time).
    pub node_status_us: u64,
}

/// Runs the spool-up of `plan` on `bus`: RawCommand every
/// `periods.command_us` on the ramp, the arming messages every
/// `periods.arming_us`, our NodeStatus every `periods.node_status_us`,
/// every frame received passed to the bridge; then
/// the check. `stop` is looked at before each send (a caught signal ends it
/// with `Ok(None)`; the caller runs the stop sequence).
pub fn spool_up<B: CanBus + ?Sized>(
    bus: &mut B,
    bridge: &mut crate::bridge::CanEscBridge,
    mut now_us: impl FnMut() -> u64,
    plan: crate::bridge::SpoolUpPlan,
    periods: SpoolUpPeriods,
    mut stop: impl FnMut() -> bool,
) -> Result<Option<[f64; MOTOR_COUNT]>, SpoolUpFailed> {
    let mut next_send_us = now_us();
    let mut next_arming_us = next_send_us;
    let mut next_status_us = next_send_us;
    loop {
        let now = now_us();
        if now >= plan.end_us {
            break;
        }
        if now >= next_send_us {
            if stop() {
                return Ok(None);
            }
            let arm = now >= next_arming_us;
            if arm {
                next_arming_us = now + periods.arming_us;
            }
            let uptime_s = (now >= next_status_us).then(|| {
                next_status_us = now + periods.node_status_us;
                (now.saturating_sub(plan.node_up_us) / 1_000_000) as u32
            });
            let frames = bridge.spool_up_frames(plan.fraction(now), arm, uptime_s)?;
            for frame in frames.iter() {
                if let Err(error) = bus.send(frame) {
                    bridge.send_failed();
                    return Err(error.into());
                }
                bridge.sent(1);
            }
            next_send_us = now + periods.command_us;
        }
        let wait_us = next_send_us.min(plan.end_us).saturating_sub(now_us());
        if let Some(received) =
            bus.receive(std::time::Duration::from_micros(wait_us.min(20_000)))?
        {
            bridge.accept(&received, 0, now_us());
        }
    }
    // What makes an ESC miss its speed is the better message: a node on
    // our ID, or one waiting for an ID.
    bridge.bus_problem()?;
    let spool_ms = plan.end_us.saturating_sub(plan.start_us) / 1000;
    Ok(Some(bridge.check_spooled_up(spool_ms)?))
}

/// What the stop sequence did.
#[derive(Debug, Default)]
pub struct StopOutcome {
    /// Steps the bus refused.
    pub refused: u64,
    /// The first refusal.
    pub first_refusal: Option<crate::link::LinkError>,
    /// The sequence could not be encoded (it ends there).
    pub encode_error: Option<crate::bridge::BridgeError>,
}

/// Runs the bridge's stop sequence (zero for at least 300 ms, then
/// disarm) on `bus`, bounded: every step is sent even when one is refused
/// (a bus that is down may come back), and the whole takes
/// [`crate::bridge::STOP_SEQUENCE_US`] plus the host's lateness. Received
/// frames are drained meanwhile.
pub fn stop_sequence<B: CanBus + ?Sized>(
    bus: &mut B,
    bridge: &mut crate::bridge::CanEscBridge,
    mut now_us: impl FnMut() -> u64,
) -> StopOutcome {
    let mut outcome = StopOutcome::default();
    loop {
        let (frames, next_us) = match bridge.stop_frames(now_us()) {
            Ok(Some(step)) => step,
            Ok(None) => return outcome,
            Err(error) => {
                outcome.encode_error = Some(error);
                return outcome;
            }
        };
        for frame in frames.iter() {
            match bus.send(frame) {
                Ok(()) => bridge.sent(1),
                Err(error) => {
                    bridge.send_failed();
                    outcome.refused += 1;
                    outcome.first_refusal.get_or_insert(error);
                    // The rest of this step would be refused too.
                    break;
                }
            }
        }
        // Wait for the next step, draining what arrives.
        loop {
            let now = now_us();
            if now >= next_us {
                break;
            }
            let wait = std::time::Duration::from_micros(next_us - now);
            if bus.receive(wait).is_err() {
                std::thread::sleep(wait);
            }
        }
    }
}
