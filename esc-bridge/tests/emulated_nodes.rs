//! The emulated ESCs as DroneCAN nodes, through the in-process loopback: an
//! ESC out of the box asks for a node ID and ignores commands until it has
//! one; its parameters (ESC index, direction, node ID) are read, set,
//! saved and restored as a real ESC's are.

use std::cell::Cell;
use std::rc::Rc;

use esc_bridge::bus_node::{AllocatorSetup, BusNode};
use esc_bridge::dronecan::node::{AllocationTable, OwnNode};
use esc_bridge::dronecan::{
    ArmingStatus, BoundedBytes, CanFrame, EscStatus, ExecuteOpcodeRequest, ExecuteOpcodeResponse,
    GetSetRequest, GetSetResponse, Message, NodeId, ParamValue, Port, Priority, RawCommand,
    Receiver, SafetyState, ServicePayload, SoftwareVersion, Transmitter,
};
use esc_bridge::emulator::{
    EmulatorConfig, EmulatorState, EscEmulator, SavedParams, emulated_unique_id,
};
use esc_bridge::link::{CanBus, LoopbackBus, Received};
use esc_bridge::sim::{MotorParams, MotorResponse};

fn id(value: u8) -> NodeId {
    NodeId::new(value).unwrap()
}

fn config(dynamic: bool, restored: Vec<([u8; 16], SavedParams)>) -> EmulatorConfig {
    EmulatorConfig {
        esc_count: 2,
        first_node_id: 20,
        motor: MotorParams {
            min_speed_rad_s: 100.0,
            max_speed_rad_s: 1000.0,
            time_constant_s: 0.0,
        },
        response: MotorResponse::Speed,
        initial_speed_rad_s: 0.0,
        dt_s: 0.001,
        command_timeout_ticks: 200,
        status_period_ticks: 10,
        supply_voltage_v: 16.0,
        motor_temperature_deg_c: 25,
        require_arming: true,
        dynamic_node_ids: dynamic,
        restored,
    }
}

/// Frames the emulator sends in one tick of realtime, after taking in
/// `incoming`.
fn tick(emulator: &mut EscEmulator, tick: u64, incoming: &[CanFrame]) -> Vec<CanFrame> {
    let mut out = Vec::new();
    for frame in incoming {
        if !emulator
            .serve(frame, tick * 1000, &mut |f| out.push(*f))
            .unwrap()
        {
            emulator.accept(&Received::Frame(*frame), tick, tick * 1000);
        }
    }
    emulator
        .step(tick, tick * 1000, &mut |f| out.push(*f))
        .unwrap();
    out
}

fn arm_and_command(controller: &mut Transmitter) -> Vec<CanFrame> {
    let mut frames = Vec::new();
    let safety = SafetyState {
        status: SafetyState::SAFETY_OFF,
    };
    let arming = ArmingStatus {
        status: ArmingStatus::FULLY_ARMED,
    };
    let command = RawCommand::new(&[4000, 4000]).unwrap();
    frames.extend(
        controller
            .broadcast(&safety, Priority::LOW)
            .unwrap()
            .iter()
            .copied(),
    );
    frames.extend(
        controller
            .broadcast(&arming, Priority::LOW)
            .unwrap()
            .iter()
            .copied(),
    );
    frames.extend(
        controller
            .broadcast(&command, Priority::HIGH)
            .unwrap()
            .iter()
            .copied(),
    );
    frames
}

/// Our allocator (node 127) on `bus`, its clock `time` (µs) plus 10 µs a
/// read, its table in `table_path`.
fn allocator_node(
    bus: LoopbackBus,
    time: &Rc<Cell<u64>>,
    table_path: &std::path::Path,
) -> BusNode<LoopbackBus, impl FnMut() -> u64 + use<>> {
    let reader = time.clone();
    let clock = move || {
        reader.set(reader.get() + 10);
        reader.get()
    };
    let own = OwnNode {
        node_id: id(127),
        unique_id: [7; 16],
        name: BoundedBytes::new(b"org.quadrig.test").unwrap(),
        software_version: SoftwareVersion::default(),
    };
    let setup = AllocatorSetup {
        table: AllocationTable::default(),
        path: table_path.to_path_buf(),
        discovery_us: 0,
    };
    BusNode::new(bus, clock, own, Some(setup))
}

fn temp_table(name: &str) -> std::path::PathBuf {
    std::env::temp_dir().join(format!(
        "quadrig-emulated-{name}-{}.txt",
        std::process::id()
    ))
}

#[test]
fn an_esc_out_of_the_box_asks_for_an_id_and_ignores_commands_until_it_has_one() {
    let mut emulator = EscEmulator::new(config(true, Vec::new())).unwrap();
    assert!(emulator.nodes().all(|(_, node, _)| node.is_none()));
    let (ours, mut theirs) = LoopbackBus::pair();
    let time = Rc::new(Cell::new(0u64));
    let table_path = temp_table("out-of-the-box");
    let mut node = allocator_node(ours, &time, &table_path);
    let mut controller = Transmitter::new(id(10));
    let mut status_receiver = Receiver::new(&[(EscStatus::DATA_TYPE_ID, EscStatus::SIGNATURE)]);
    let (mut named_before_grant, mut statuses) = (0, Vec::new());
    let mut incoming = Vec::new();
    for ms in 0..6000u64 {
        time.set(ms * 1000);
        // Commands every tick: an ESC without an ID must not follow them.
        incoming.extend(arm_and_command(&mut controller));
        let out = tick(&mut emulator, ms, &std::mem::take(&mut incoming));
        let all_granted = emulator.nodes().all(|(_, node, _)| node.is_some());
        for frame in &out {
            let anonymous = frame.id() & 0x7F == 0;
            if !anonymous && emulator.nodes().all(|(_, node, _)| node.is_none()) {
                named_before_grant += 1;
            }
            if let Ok(Some(transfer)) = status_receiver.accept(frame, ms * 1000) {
                statuses.push((
                    transfer.source().unwrap(),
                    transfer.decode::<EscStatus>().unwrap(),
                ));
            }
            theirs.send(frame).unwrap();
        }
        let until = node.now_us() + 1000;
        while node.next_transfer(until).unwrap().is_some() {}
        while let Some(Received::Frame(frame)) = theirs.receive(Default::default()).unwrap() {
            incoming.push(frame);
        }
        if all_granted && statuses.len() > 20 {
            break;
        }
    }
    let ids: Vec<Option<u8>> = emulator
        .nodes()
        .map(|(_, node, _)| node.map(NodeId::get))
        .collect();
    assert_eq!(ids, [Some(125), Some(124)]);
    assert_eq!(
        named_before_grant, 0,
        "a node without an ID sent named frames"
    );
    // Out of the box both report ESC index 0, and run on slot 0's command.
    assert!(statuses.iter().all(|(_, status)| status.esc_index == 0));
    assert!(statuses.iter().any(|(_, status)| status.rpm > 0));
    let unique: Vec<[u8; 16]> = emulator.nodes().map(|(unique, _, _)| *unique).collect();
    assert_eq!(unique, [emulated_unique_id(20), emulated_unique_id(21)]);
    let _ = std::fs::remove_file(table_path);
}

/// Emulated ESCs on a clock `slowdown` times slower than the wall (one tick
/// per `slowdown` ms, as `esc-sim --period-us` does for the VM), against
/// our allocator on the wall clock: the wall time, ms, until both have an
/// ID, if within 10 s.
fn allocation_ms_on_slowed_clock(slowdown: u64) -> Option<u64> {
    let mut emulator = EscEmulator::new(config(true, Vec::new())).unwrap();
    let (ours, mut theirs) = LoopbackBus::pair();
    let time = Rc::new(Cell::new(0u64));
    let table_path = temp_table(&format!("slowed-{slowdown}"));
    let mut node = allocator_node(ours, &time, &table_path);
    let mut incoming = Vec::new();
    let mut granted = None;
    for ms in 0..10_000u64 {
        time.set(ms * 1000);
        if ms.is_multiple_of(slowdown) {
            let tick = ms / slowdown;
            let mut out = Vec::new();
            for frame in std::mem::take(&mut incoming) {
                emulator.accept(&Received::Frame(frame), tick, ms * 1000);
            }
            emulator
                .step(tick, ms * 1000, &mut |f| out.push(*f))
                .unwrap();
            for frame in &out {
                theirs.send(frame).unwrap();
            }
        }
        let until = node.now_us() + 1000;
        while node.next_transfer(until).unwrap().is_some() {}
        while let Some(Received::Frame(frame)) = theirs.receive(Default::default()).unwrap() {
            incoming.push(frame);
        }
        if emulator.nodes().all(|(_, node, _)| node.is_some()) {
            granted = Some(ms);
            break;
        }
    }
    let _ = std::fs::remove_file(table_path);
    granted
}

#[test]
fn allocation_follows_the_wall_clock_when_the_motors_follow_a_slowed_one() {
    // The allocator forgets a stage that does not follow within 500 ms of
    // its wall time; the requests are timed on the wall clock, so ESCs on
    // the VM's five-times slower clock get their IDs as fast as at real
    // time: within the spec's worst case of a few request periods.
    for slowdown in [1, 5] {
        let ms = allocation_ms_on_slowed_clock(slowdown);
        assert!(
            ms.is_some_and(|ms| ms < 5000),
            "slowed {slowdown}×: {ms:?} ms"
        );
    }
}

/// Sends a request to emulated node 20 and returns its decoded answer.
fn ask<Q: ServicePayload, R: ServicePayload>(
    emulator: &mut EscEmulator,
    tool: &mut Transmitter,
    request: &Q,
) -> R {
    let mut receiver = Receiver::for_node_fixed(
        id(127),
        &[(Port::Response(R::SERVICE_TYPE_ID), R::SIGNATURE)],
    );
    let (_, frames) = tool.request(id(20), request, Priority::MEDIUM).unwrap();
    let mut out = Vec::new();
    for frame in &frames {
        assert!(emulator.serve(frame, 0, &mut |f| out.push(*f)).unwrap());
    }
    let mut answer = None;
    for frame in &out {
        if let Ok(Some(transfer)) = receiver.accept(frame, 0) {
            answer = Some(transfer.decode_service::<R>().unwrap());
        }
    }
    answer.expect("an answer")
}

fn get_set(name: &str, value: ParamValue) -> GetSetRequest {
    GetSetRequest {
        index: 0,
        value,
        name: BoundedBytes::new(name.as_bytes()).unwrap(),
    }
}

#[test]
fn parameters_are_listed_set_saved_and_restored() {
    let mut emulator = EscEmulator::new(config(false, Vec::new())).unwrap();
    let mut tool = Transmitter::new(id(127));
    let mut names = Vec::new();
    for index in 0.. {
        let request = GetSetRequest {
            index,
            value: ParamValue::Empty,
            name: BoundedBytes::EMPTY,
        };
        let answer: GetSetResponse = ask(&mut emulator, &mut tool, &request);
        if answer.name.is_empty() {
            break;
        }
        names.push((answer.name.to_text(), answer.value));
    }
    assert_eq!(
        names,
        [
            ("CAN_NODE".to_string(), ParamValue::Integer(20)),
            ("ESC_NUMBER".to_string(), ParamValue::Integer(0)),
            ("ESC_REVERSE".to_string(), ParamValue::Integer(0)),
        ]
    );
    // Set the index; a value out of range is kept as it was.
    let set: GetSetResponse = ask(
        &mut emulator,
        &mut tool,
        &get_set("ESC_NUMBER", ParamValue::Integer(3)),
    );
    assert_eq!(set.value, ParamValue::Integer(3));
    let refused: GetSetResponse = ask(
        &mut emulator,
        &mut tool,
        &get_set("ESC_NUMBER", ParamValue::Integer(20)),
    );
    assert_eq!(refused.value, ParamValue::Integer(3));
    let unknown: GetSetResponse = ask(
        &mut emulator,
        &mut tool,
        &get_set("NO_SUCH", ParamValue::Empty),
    );
    assert!(unknown.name.is_empty());
    assert!(!emulator.take_save_request());
    let save = ExecuteOpcodeRequest {
        opcode: ExecuteOpcodeRequest::OPCODE_SAVE,
        argument: 0,
    };
    let saved: ExecuteOpcodeResponse = ask(&mut emulator, &mut tool, &save);
    assert!(saved.ok);
    assert!(emulator.take_save_request());

    // Restart from the state file's text: ESC 20 comes back with index 3
    // and reports it.
    let text =
        EmulatorState::to_toml(emulator.nodes().map(|(id, _, params)| (id, params))).unwrap();
    let restored = EmulatorState::parse(&text).unwrap();
    let mut emulator = EscEmulator::new(config(false, restored)).unwrap();
    let params: Vec<SavedParams> = emulator.nodes().map(|(_, _, params)| params).collect();
    assert_eq!(params[0].esc_index, 3);
    assert_eq!(params[1].esc_index, 1);
    let mut receiver = Receiver::new(&[(EscStatus::DATA_TYPE_ID, EscStatus::SIGNATURE)]);
    let mut reported = Vec::new();
    for ms in 0..10 {
        for frame in tick(&mut emulator, ms, &[]) {
            if let Ok(Some(transfer)) = receiver.accept(&frame, 0) {
                let status: EscStatus = transfer.decode().unwrap();
                reported.push((transfer.source().unwrap().get(), status.esc_index));
            }
        }
    }
    reported.sort_unstable();
    reported.dedup();
    assert_eq!(reported, [(20, 3), (21, 1)]);
    // ERASE brings the defaults back.
    let erase = ExecuteOpcodeRequest {
        opcode: ExecuteOpcodeRequest::OPCODE_ERASE,
        argument: 0,
    };
    let erased: ExecuteOpcodeResponse = ask(&mut emulator, &mut tool, &erase);
    assert!(erased.ok);
    assert_eq!(emulator.nodes().next().unwrap().2.esc_index, 0);
    // A bad state file names what is wrong.
    let error = EmulatorState::parse(
        "[[esc]]\nunique_id = \"00\"\nesc_index = 0\nreversed = false\nnode_id = 0\n",
    )
    .unwrap_err();
    assert_eq!(error.to_string(), "unique ID `00` is not 32 hex digits");
}
