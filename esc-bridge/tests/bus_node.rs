//! Our bench node ([`BusNode`]) against the emulated ESCs and an
//! allocatee, through the in-process loopback on a simulated clock: the
//! census, GetNodeInfo both ways, allocation with its table file, and the
//! node-ID conflict.

use std::cell::Cell;
use std::rc::Rc;

use esc_bridge::bus_node::{AllocatorSetup, BusEvent, BusNode, BusNodeError, load_table};
use esc_bridge::dronecan::node::{
    Allocatee, AllocationTable, AllocatorEvent, Census, NodeIdConflict, OwnNode,
};
use esc_bridge::dronecan::{
    Allocation, BoundedBytes, GetNodeInfoRequest, GetNodeInfoResponse, Message, NodeHealth, NodeId,
    NodeMode, NodeStatus, Port, Priority, Receiver, ServicePayload, SoftwareVersion, TransferId,
    Transmitter, encode_anonymous,
};
use esc_bridge::emulator::{EMULATED_NODE_NAME, EmulatorConfig, EscEmulator, emulated_unique_id};
use esc_bridge::link::{CanBus, LoopbackBus, Received};
use esc_bridge::sim::{MotorParams, MotorResponse};

const MOTOR: MotorParams = MotorParams {
    min_speed_rad_s: 100.0,
    max_speed_rad_s: 1000.0,
    time_constant_s: 0.02,
};

fn id(value: u8) -> NodeId {
    NodeId::new(value).unwrap()
}

fn own() -> OwnNode {
    OwnNode {
        node_id: id(127),
        unique_id: [0x42; 16],
        name: BoundedBytes::new(b"org.quadrig.test").unwrap(),
        software_version: SoftwareVersion::default(),
    }
}

/// A clock that moves 10 µs per reading, from a base the test sets.
fn clock() -> (Rc<Cell<u64>>, impl FnMut() -> u64) {
    let time = Rc::new(Cell::new(0u64));
    let reader = time.clone();
    (time, move || {
        reader.set(reader.get() + 10);
        reader.get()
    })
}

type Node = BusNode<LoopbackBus, Box<dyn FnMut() -> u64>>;

fn bench_node(bus: LoopbackBus, allocator: Option<AllocatorSetup>) -> (Rc<Cell<u64>>, Node) {
    let (time, reader) = clock();
    let node = BusNode::new(
        bus,
        Box::new(reader) as Box<dyn FnMut() -> u64>,
        own(),
        allocator,
    );
    (time, node)
}

/// Runs our node for up to one millisecond of its clock.
fn run_node_ms(node: &mut Node, census: &mut Census) {
    let until = node.now_us() + 1000;
    while let Some((transfer, at)) = node.next_transfer(until).unwrap() {
        census.accept(&transfer, at);
    }
    let now = node.now_us();
    for destination in census.due_requests(now) {
        let transfer_id = node.request(destination, &GetNodeInfoRequest).unwrap();
        census.sent(destination, transfer_id, now);
    }
}

#[test]
fn the_census_finds_every_emulated_esc_with_its_info_and_rate() {
    let (ours, mut theirs) = LoopbackBus::pair();
    let (time, mut node) = bench_node(ours, None);
    let mut emulator = EscEmulator::new(EmulatorConfig {
        esc_count: 4,
        first_node_id: 20,
        motor: MOTOR,
        response: MotorResponse::Speed,
        initial_speed_rad_s: 0.0,
        dt_s: 0.001,
        command_timeout_ticks: 200,
        status_period_ticks: 10,
        supply_voltage_v: 16.0,
        motor_temperature_deg_c: 25,
        require_arming: true,
        dynamic_node_ids: false,
        restored: Vec::new(),
    })
    .unwrap();
    let mut census = Census::new();
    let mut our_status = 0;
    for tick in 0..3000u64 {
        time.set(tick * 1000);
        let mut outgoing = Vec::new();
        while let Some(Received::Frame(frame)) = theirs.receive(Default::default()).unwrap() {
            if !emulator
                .serve(&frame, tick * 1000, &mut |f| outgoing.push(*f))
                .unwrap()
            {
                our_status += 1;
            }
        }
        emulator
            .step(tick, tick * 1000, &mut |f| outgoing.push(*f))
            .unwrap();
        for frame in &outgoing {
            theirs.send(frame).unwrap();
        }
        run_node_ms(&mut node, &mut census);
    }
    assert!(census.settled());
    let report = census.report();
    assert_eq!(report.nodes.len(), 4, "{report:#?}");
    for (position, found) in report.nodes.iter().enumerate() {
        let node_id = 20 + position as u8;
        assert_eq!(found.node_id, node_id);
        assert_eq!(found.name.as_deref(), Some("org.quadrig.esc-sim"));
        assert_eq!(EMULATED_NODE_NAME, b"org.quadrig.esc-sim");
        let expected: String = emulated_unique_id(node_id)
            .iter()
            .map(|b| format!("{b:02x}"))
            .collect();
        assert_eq!(found.unique_id.as_deref(), Some(expected.as_str()));
        assert_eq!((found.health, found.mode), ("ok", "operational"));
        assert_eq!(found.escs.len(), 1);
        assert_eq!(found.escs[0].esc_index, position as u8);
        let rate = found.escs[0].rate_hz.unwrap();
        assert!((rate - 100.0).abs() < 1.0, "ESC {position}: {rate} Hz");
    }
    assert!(report.raw_command_senders.is_empty());
    assert!(report.allocators.is_empty());
    // Our node published NodeStatus about once a second (3 s run).
    assert!((3..=4).contains(&our_status), "{our_status} frames of ours");
}

#[test]
fn our_node_answers_get_node_info_and_refuses_a_second_node_with_its_id() {
    let (ours, mut theirs) = LoopbackBus::pair();
    let (_time, mut node) = bench_node(ours, None);
    let mut peer = Transmitter::new(id(9));
    let (tid, frames) = peer
        .request(id(127), &GetNodeInfoRequest, Priority::MEDIUM)
        .unwrap();
    for frame in &frames {
        theirs.send(frame).unwrap();
    }
    let until = node.now_us() + 5000;
    let (request, _) = node.next_transfer(until).unwrap().unwrap();
    assert_eq!(request.port(), Port::Request(1));
    let mut receiver = Receiver::for_node(
        id(9),
        &[
            (Port::Response(1), GetNodeInfoResponse::SIGNATURE),
            (
                Port::Message(NodeStatus::DATA_TYPE_ID),
                NodeStatus::SIGNATURE,
            ),
        ],
    )
    .unwrap();
    let mut info = None;
    while let Some(Received::Frame(frame)) = theirs.receive(Default::default()).unwrap() {
        if let Ok(Some(transfer)) = receiver.accept(&frame, 0)
            && transfer.port() == Port::Response(1)
        {
            assert_eq!(transfer.transfer_id(), tid);
            info = Some(transfer.decode_service::<GetNodeInfoResponse>().unwrap());
        }
    }
    let info = info.expect("a GetNodeInfo response");
    assert_eq!(info.name.as_slice(), b"org.quadrig.test");
    assert_eq!(info.hardware_version.unique_id, [0x42; 16]);
    assert_eq!(
        (info.status.health, info.status.mode),
        (NodeHealth::Ok, NodeMode::Operational)
    );

    // A NodeStatus from node 127, which is ours.
    let status = own().status(1);
    for frame in &Transmitter::new(id(127))
        .broadcast(&status, Priority::LOW)
        .unwrap()
    {
        theirs.send(frame).unwrap();
    }
    let until = node.now_us() + 5000;
    match node.next_transfer(until) {
        Err(BusNodeError::Conflict(NodeIdConflict { node_id })) => assert_eq!(node_id, id(127)),
        other => panic!("expected a conflict, got {other:?}"),
    }
}

#[test]
fn an_allocatee_gets_its_id_through_our_node_and_the_table_is_saved() {
    let dir = std::env::temp_dir().join(format!("quadrig-bus-node-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let path = dir.join("state/allocation.txt");
    let setup = AllocatorSetup {
        table: load_table(&path).unwrap(),
        path: path.clone(),
        discovery_us: 200_000,
    };
    let (ours, mut theirs) = LoopbackBus::pair();
    let (time, mut node) = bench_node(ours, Some(setup));
    let unique_id = *b"an-esc-out-of-bx";
    let mut esc = Allocatee::new(unique_id, 0, 0);
    let mut listener = Receiver::new(&[(Allocation::DATA_TYPE_ID, Allocation::SIGNATURE)]);
    let mut census = Census::new();
    let mut events = Vec::new();
    for ms in 0..5000u64 {
        let now = ms * 1000;
        time.set(now);
        if let Some(request) = esc.poll(now) {
            let frames = encode_anonymous(&request, Priority::LOW, TransferId::ZERO).unwrap();
            theirs.send(&frames.as_slice()[0]).unwrap();
        }
        run_node_ms(&mut node, &mut census);
        events.extend(node.take_events());
        while let Some(Received::Frame(frame)) = theirs.receive(Default::default()).unwrap() {
            if let Ok(Some(transfer)) = listener.accept(&frame, now) {
                let message = transfer.decode::<Allocation>().unwrap();
                esc.handle(&message, transfer.source(), now);
            }
        }
        if esc.granted().is_some() {
            break;
        }
    }
    assert_eq!(esc.granted(), Some(id(125)));
    assert_eq!(
        events,
        [BusEvent::Allocator(AllocatorEvent::Granted {
            unique_id,
            node_id: id(125),
            new: true
        })]
    );
    let saved: AllocationTable = load_table(&path).unwrap();
    assert_eq!(saved.node_of(&unique_id), Some(id(125)));
    let _ = std::fs::remove_dir_all(dir);
}
