//! The bridge's receive path under hostile frames, in process: a million
//! random and mutated frames (every ID, every length, every tail-byte state,
//! the ESCs' node IDs and data types among them) never panic, every one is
//! counted, and a frame the bridge rejects leaves what it knows of the ESCs
//! exactly as it was, frames from its own node ID included (only a
//! NodeStatus from it, a whole transfer, is a conflict). Crafted cases land
//! in exactly the counter they belong to.

use esc_bridge::bridge::{
    BridgeConfig, CanEscBridge, CommandScaling, EscCommand, EscMap, MAX_THROTTLE_SLEW_PER_S,
    ThrottleLimits,
};
use esc_bridge::dronecan::{CanFrame, EscStatus, NodeId, NodeStatus, Priority, Transmitter};
use esc_bridge::link::Received;
use proptest::prelude::*;
use proptest::test_runner::{Config, RngSeed, TestRunner};
use rig_msgs::{EscFeedback, EscLinkStats};

/// The bridge's node ID.
const OURS: u8 = 10;
/// The four ESCs' node IDs (index i on node 20 + i).
const ESC_NODES: [u8; 4] = [20, 21, 22, 23];
/// Data types a frame may claim: esc.Status, esc.StatusExtended,
/// NodeStatus, Allocation, RawCommand, RPMCommand, GetNodeInfo (service 1).
const DATA_TYPES: [u16; 7] = [1034, 1036, 341, 1, 1030, 1031, 1];
/// The tick every frame arrives at, and the feedback is read for.
const TICK: u64 = 100;

fn bridge() -> CanEscBridge {
    CanEscBridge::new(BridgeConfig {
        node_id: NodeId::new(OURS).unwrap(),
        esc_map: EscMap::new([0, 1, 2, 3]).unwrap(),
        scaling: CommandScaling::Linear {
            max_speed_rad_s: 1000.0,
        },
        restart_hint: None,
        command: EscCommand::Raw,
        initial_speed_rad_s: 405.0,
        stale_after_ticks: 30,
        offline_after_ticks: 250,
        limits: ThrottleLimits {
            cap: 1.0,
            slew_per_s: MAX_THROTTLE_SLEW_PER_S,
        },
    })
}

fn status(esc_index: u8, rpm: i32) -> EscStatus {
    EscStatus {
        error_count: 0,
        voltage_v: 16.0,
        current_a: 2.5,
        temperature_k: 300.0,
        rpm,
        power_rating_pct: 40,
        esc_index,
    }
}

/// A bridge that has heard each ESC once (so there is state to disturb).
fn primed() -> CanEscBridge {
    let mut bridge = bridge();
    for (index, node) in ESC_NODES.iter().enumerate() {
        let mut esc = Transmitter::new(NodeId::new(*node).unwrap());
        let frames = esc
            .broadcast(&status(index as u8, 3000 + index as i32), Priority::MEDIUM)
            .unwrap();
        for frame in frames.iter() {
            bridge.accept(&Received::Frame(*frame), TICK, 0);
        }
    }
    assert_eq!(bridge.stats().status_received, 4);
    bridge
}

/// What the bridge knows of the ESCs (its feedback, without the link
/// counters, then its bus problem), as text: NaN, for a field not
/// reported, equals itself there.
fn knowledge(bridge: &mut CanEscBridge) -> (String, String) {
    let feedback = bridge.feedback(TICK).map(|mut feedback| {
        feedback.link = EscLinkStats::default();
        feedback
    });
    (
        format!("{feedback:?}"),
        format!("{:?}", bridge.bus_problem()),
    )
}

/// The fields esc.Status (a multi-frame, CRC-checked transfer) sets.
fn status_fields(bridge: &mut CanEscBridge) -> String {
    let feedback: Result<EscFeedback, _> = bridge.feedback(TICK);
    match feedback {
        Ok(f) => format!(
            "{:?} {:?} {:?} {:?} {:?}",
            f.rotor_speed_rad_s, f.voltage_v, f.current_a, f.temperature_k, f.error_count
        ),
        Err(error) => format!("{error:?}"),
    }
}

/// A node's heartbeat: healthy and operational.
const HEALTHY: NodeStatus = NodeStatus {
    uptime_s: 5,
    health: esc_bridge::dronecan::NodeHealth::Ok,
    mode: esc_bridge::dronecan::NodeMode::Operational,
    sub_mode: 0,
    vendor_specific_status_code: 0,
};

/// The counters a rejected frame lands in.
fn rejections(stats: &EscLinkStats) -> u64 {
    u64::from(stats.crc_errors)
        + u64::from(stats.malformed_frames)
        + u64::from(stats.out_of_sequence_frames)
        + u64::from(stats.unexpected_frames)
}

/// A 29-bit CAN ID: anything, or a message or service frame built from the
/// fields a DroneCAN node would look at.
fn can_id() -> impl Strategy<Value = u32> {
    // Our own node ID among them: only a NodeStatus from it is a conflict.
    let source = prop_oneof![
        Just(0u8),
        Just(OURS),
        proptest::sample::select(ESC_NODES.to_vec()),
        1u8..=127,
    ];
    let data_type = prop_oneof![proptest::sample::select(DATA_TYPES.to_vec()), any::<u16>()];
    prop_oneof![
        1 => 0u32..1 << 29,
        3 => (0u32..32, data_type.clone(), source.clone())
            .prop_map(|(priority, dt, source)| priority << 24 | u32::from(dt) << 8 | u32::from(source)),
        1 => (0u32..32, any::<u8>(), any::<bool>(), 0u32..128, source)
            .prop_map(|(priority, service, request, destination, source)| {
                priority << 24
                    | u32::from(service) << 16
                    | u32::from(request) << 15
                    | destination << 8
                    | 1 << 7
                    | u32::from(source)
            }),
    ]
}

/// A frame: any length, any payload, a tail byte from any state (start,
/// end, toggle, transfer ID).
fn frame() -> impl Strategy<Value = CanFrame> {
    (
        can_id(),
        proptest::collection::vec(any::<u8>(), 0..=7),
        any::<u8>(),
        any::<bool>(),
    )
        .prop_map(|(id, mut data, tail, with_tail)| {
            if with_tail {
                data.push(tail);
            }
            CanFrame::new(id & 0x1FFF_FFFF, &data).expect("at most 8 bytes")
        })
}

#[test]
fn a_million_hostile_frames_never_panic_and_rejected_ones_change_nothing() {
    let mut runner = TestRunner::new(Config {
        cases: 10_000,
        rng_seed: RngSeed::Fixed(0xC0FF_EE15),
        failure_persistence: None,
        ..Config::default()
    });
    let strategy = proptest::collection::vec(frame(), 100);
    let result = runner.run(&strategy, |frames| {
        let mut bridge = primed();
        let before = status_fields(&mut bridge);
        for frame in &frames {
            let received = bridge.stats().frames_received;
            let rejected = rejections(bridge.stats());
            let known = knowledge(&mut bridge);
            bridge.accept(&Received::Frame(*frame), TICK, 0);
            prop_assert_eq!(bridge.stats().frames_received, received + 1);
            // Never counted as more than one rejection.
            prop_assert!(rejections(bridge.stats()) <= rejected + 1);
            if rejections(bridge.stats()) > rejected {
                prop_assert_eq!(
                    &knowledge(&mut bridge),
                    &known,
                    "frame {:08X} {:02X?} changed the state",
                    frame.id(),
                    frame.data()
                );
            }
        }
        // Nothing random completes a multi-frame transfer (its CRC), so
        // what esc.Status reported is what it was. (A random single frame
        // can be a valid StatusExtended, NodeStatus or allocation request,
        // and is taken as one.)
        // An allocation request makes the feedback refuse (a node waits for
        // an ID): then that is what it says.
        match bridge.bus_problem() {
            Ok(()) => prop_assert_eq!(status_fields(&mut bridge), before),
            Err(problem) => prop_assert_eq!(status_fields(&mut bridge), format!("{problem:?}")),
        }
        Ok(())
    });
    if let Err(failure) = result {
        panic!("{failure}");
    }
}

/// `frames` from a fresh primed bridge: the counters' change.
fn counted(frames: &[CanFrame]) -> EscLinkStats {
    let mut bridge = primed();
    let start = *bridge.stats();
    for frame in frames {
        bridge.accept(&Received::Frame(*frame), TICK, 0);
    }
    let end = *bridge.stats();
    EscLinkStats {
        frames_received: end.frames_received - start.frames_received,
        status_received: end.status_received - start.status_received,
        crc_errors: end.crc_errors - start.crc_errors,
        malformed_frames: end.malformed_frames - start.malformed_frames,
        out_of_sequence_frames: end.out_of_sequence_frames - start.out_of_sequence_frames,
        unexpected_frames: end.unexpected_frames - start.unexpected_frames,
        ..Default::default()
    }
}

#[test]
fn crafted_frames_land_in_exactly_their_counter() {
    // Node 21's next transfers (the primed bridge has heard its first).
    let mut esc = Transmitter::new(NodeId::new(ESC_NODES[1]).unwrap());
    esc.broadcast(&status(1, 1234), Priority::MEDIUM).unwrap();
    let n = 7u32;
    let mut transfers = |count: u32| -> Vec<Vec<CanFrame>> {
        (0..count)
            .map(|_| {
                let frames = esc.broadcast(&status(1, 1234), Priority::MEDIUM).unwrap();
                let frames: Vec<CanFrame> = frames.iter().copied().collect();
                assert_eq!(frames.len(), 3, "esc.Status is a three-frame transfer");
                frames
            })
            .collect()
    };
    // A bad transfer CRC (its first two payload bytes), n transfers.
    let bad_crc: Vec<CanFrame> = transfers(n)
        .into_iter()
        .flat_map(|mut frames| {
            let mut data = frames[0].data().to_vec();
            data[0] ^= 0xFF;
            frames[0] = CanFrame::new(frames[0].id(), &data).unwrap();
            frames
        })
        .collect();
    let stats = counted(&bad_crc);
    assert_eq!(
        (stats.crc_errors, rejections(&stats)),
        (n, u64::from(n)),
        "{stats:?}"
    );
    // The middle and last frames without their start: out of sequence.
    let headless: Vec<CanFrame> = transfers(n)
        .into_iter()
        .flat_map(|frames| frames[1..].to_vec())
        .collect();
    let stats = counted(&headless);
    assert_eq!(
        (stats.out_of_sequence_frames, rejections(&stats)),
        (2 * n, u64::from(2 * n)),
        "{stats:?}"
    );
    // A frame with no tail byte: malformed.
    let id = transfers(1)[0][0].id();
    let empty = CanFrame::new(id, &[]).unwrap();
    let stats = counted(&vec![empty; n as usize]);
    assert_eq!(
        (stats.malformed_frames, rejections(&stats)),
        (n, u64::from(n)),
        "{stats:?}"
    );
    // A whole, valid Status for an index no motor maps: unexpected.
    let mut stranger = Transmitter::new(NodeId::new(40).unwrap());
    let unmapped: Vec<CanFrame> = stranger
        .broadcast(&status(9, 1), Priority::MEDIUM)
        .unwrap()
        .iter()
        .copied()
        .collect();
    let stats = counted(&unmapped);
    assert_eq!(
        (stats.unexpected_frames, rejections(&stats)),
        (1, 1),
        "{stats:?}"
    );
    // A NodeStatus too short for its fields: malformed.
    let mut node = Transmitter::new(NodeId::new(41).unwrap());
    let node_status = node.broadcast(&HEALTHY, Priority::LOW).unwrap();
    let whole = node_status.iter().next().copied().unwrap();
    let tail = *whole.data().last().unwrap();
    let short = CanFrame::new(whole.id(), &[whole.data()[0], tail]).unwrap();
    let stats = counted(&[short]);
    assert_eq!(
        (stats.malformed_frames, rejections(&stats)),
        (1, 1),
        "{stats:?}"
    );
    // A malformed frame from our own node ID is only a rejected frame (1 in
    // 128 random identifiers carries it); a NodeStatus from it is another
    // node on our ID, and the bridge refuses to go on.
    let mut bridge = primed();
    let ours = CanFrame::new(1034 << 8 | u32::from(OURS), &[]).unwrap();
    bridge.accept(&Received::Frame(ours), TICK, 0);
    assert_eq!(bridge.stats().malformed_frames, 1);
    assert!(bridge.bus_problem().is_ok(), "{:?}", bridge.bus_problem());
    let mut impostor = Transmitter::new(NodeId::new(OURS).unwrap());
    for frame in impostor.broadcast(&HEALTHY, Priority::LOW).unwrap().iter() {
        bridge.accept(&Received::Frame(*frame), TICK, 0);
    }
    assert!(
        format!("{:?}", bridge.bus_problem()).contains("NodeIdConflict"),
        "{:?}",
        bridge.bus_problem()
    );
    // And n good transfers: a Status each, nothing rejected.
    let good: Vec<CanFrame> = transfers(n).into_iter().flatten().collect();
    let stats = counted(&good);
    assert_eq!(
        (stats.status_received, rejections(&stats)),
        (u64::from(n), 0),
        "{stats:?}"
    );
    assert_eq!(stats.frames_received, u64::from(3 * n));
}
