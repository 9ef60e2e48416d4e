//! The CAN bridge core against the ESC emulator core over the in-process
//! loopback bus: the same frames the processes exchange over vcan, without
//! sockets, so every rule is checked on every `cargo test`.

use std::time::Duration;

use esc_bridge::bridge::{
    BridgeConfig, BridgeError, CanEscBridge, CommandScaling, EscCommand, EscMap, EscMapError,
    MAX_THROTTLE_SLEW_PER_S, ThrottleLimits, ZERO_HOLD_US,
};
use esc_bridge::can_error::ErrorFrame;
use esc_bridge::dronecan::{
    Allocation, ArmingStatus, BoundedBytes, CanFrame, EscStatus, Message, NodeId, NodeStatus,
    Priority, RawCommand, Receiver, SafetyState, TransferId, Transmitter, encode_anonymous,
};
use esc_bridge::emulator::{EmulatorConfig, EscEmulator, Event};
use esc_bridge::link::{CanBus, ForeignFrame, LoopbackBus, Received};
use esc_bridge::sim::MotorResponse;
use esc_bridge::{MotorParams, SimEscBank};
use rig_msgs::{MOTOR_COUNT, MotorCommand, Stamp};

const MOTOR: MotorParams = MotorParams {
    min_speed_rad_s: 100.0,
    max_speed_rad_s: 1000.0,
    time_constant_s: 0.02,
};
const HOVER: f64 = 405.0;
const DT: f64 = 0.001;

fn bridge_config(esc_map: EscMap) -> BridgeConfig {
    BridgeConfig {
        node_id: NodeId::new(10).expect("node id"),
        esc_map,
        scaling: CommandScaling::Linear {
            max_speed_rad_s: MOTOR.max_speed_rad_s,
        },
        restart_hint: None,
        command: EscCommand::Raw,
        initial_speed_rad_s: HOVER,
        stale_after_ticks: 30,
        offline_after_ticks: 250,
        // The simulated bank has no throttle limits: 100 % per tick never
        // binds, so the two can be compared bit for bit.
        limits: ThrottleLimits {
            cap: 1.0,
            slew_per_s: MAX_THROTTLE_SLEW_PER_S,
        },
    }
}

fn emulator_config() -> EmulatorConfig {
    EmulatorConfig {
        esc_count: 4,
        first_node_id: 20,
        motor: MOTOR,
        response: MotorResponse::Speed,
        initial_speed_rad_s: HOVER,
        dt_s: DT,
        command_timeout_ticks: 200,
        status_period_ticks: 10,
        supply_voltage_v: 16.0,
        motor_temperature_deg_c: 25,
        require_arming: true,
        dynamic_node_ids: false,
        restored: Vec::new(),
    }
}

fn command(tick: u64, speeds: [f64; MOTOR_COUNT]) -> MotorCommand {
    MotorCommand {
        stamp: Stamp::new(tick, tick),
        rotor_speed_cmd_rad_s: speeds,
        ..Default::default()
    }
}

/// A varied command sequence: steps, saturation, zero, idle.
fn speeds(tick: u64) -> [f64; MOTOR_COUNT] {
    let phase = tick as f64 * 0.013;
    [
        HOVER + 300.0 * phase.sin(),
        if tick % 97 < 10 { 0.0 } else { HOVER + 50.0 },
        1500.0 * (phase * 0.5).cos().abs(),
        if tick % 50 < 25 { 120.0 } else { 60.0 },
    ]
}

/// Lockstep over loopback: bridge sends, emulator answers every command,
/// bridge collects. Returns the bridge's feedback per tick.
fn lockstep_feedback(esc_map: EscMap, ticks: u64) -> Vec<rig_msgs::EscFeedback> {
    let (mut bridge_end, mut esc_end) = LoopbackBus::pair();
    let mut bridge = CanEscBridge::new(bridge_config(esc_map));
    let mut emulator = EscEmulator::new(emulator_config()).expect("emulator");
    let mut out = Vec::new();
    for tick in 0..ticks {
        for frame in bridge
            .command_frames(&command(tick, speeds(tick)))
            .expect("frames")
            .iter()
        {
            bridge_end.send(frame).expect("send");
        }
        while let Some(received) = esc_end.receive(Duration::ZERO).expect("rx") {
            if emulator.accept(&received, tick, tick * 1000) == Event::Command {
                emulator
                    .answer_command(&mut |frame: &CanFrame| esc_end.send(frame).expect("send"))
                    .expect("answer");
            }
        }
        while let Some(received) = bridge_end.receive(Duration::ZERO).expect("rx") {
            bridge.accept(&received, tick, tick * 1000);
        }
        assert!(
            bridge.all_fresh(),
            "tick {tick}: {:?}",
            bridge.first_not_fresh()
        );
        out.push(bridge.feedback(tick).expect("feedback"));
    }
    out
}

#[test]
fn lockstep_through_the_codec_equals_the_simulated_bank_bit_for_bit() {
    let ticks = 3000;
    let through_can = lockstep_feedback(EscMap::IDENTITY, ticks);
    let mut bank = SimEscBank::new(MOTOR, HOVER, DT);
    for (tick, can) in through_can.iter().enumerate() {
        let sim = bank.update(&command(tick as u64, speeds(tick as u64)));
        assert_eq!(can.raw_command, sim.raw_command, "tick {tick}");
        assert_eq!(
            can.rotor_speed_rad_s.map(f64::to_bits),
            sim.rotor_speed_rad_s.map(f64::to_bits),
            "tick {tick}"
        );
        assert_eq!(can.telemetry_age_ticks, [0; MOTOR_COUNT]);
        assert_eq!(can.voltage_v, [16.0; MOTOR_COUNT]);
        assert!(can.current_a.iter().all(|current| current.is_nan()));
    }
    let link = through_can.last().expect("ticks").link;
    assert_eq!(link.status_received, 4 * ticks);
    assert_eq!(
        link.crc_errors + link.malformed_frames + link.unexpected_frames,
        0
    );
    assert!(link.frames_received > 3 * 4 * ticks, "3 frames per Status");
}

#[test]
fn a_permuted_esc_map_routes_each_motor_to_its_slot_and_back() {
    let map = EscMap::new([3, 0, 2, 1]).expect("map");
    let permuted = lockstep_feedback(map, 400);
    let identity = lockstep_feedback(EscMap::IDENTITY, 400);
    // Telemetry comes back by esc_index, so per motor it is unchanged.
    for (a, b) in permuted.iter().zip(&identity) {
        assert_eq!(a.rotor_speed_rad_s, b.rotor_speed_rad_s);
        assert_eq!(a.raw_command, b.raw_command);
    }
}

#[test]
fn esc_map_parsing_names_what_is_wrong() {
    assert_eq!(EscMap::parse("0,1,2,3"), Ok(EscMap::IDENTITY));
    assert_eq!(
        EscMap::parse(" 3, 2,1 ,0").map(|map| map.esc_index(0)),
        Ok(3)
    );
    assert!(matches!(
        EscMap::parse("0,1,2"),
        Err(EscMapError::Shape { .. })
    ));
    assert!(matches!(
        EscMap::parse("0,1,2,20"),
        Err(EscMapError::OutOfRange { .. })
    ));
    assert!(matches!(
        EscMap::parse("0,1,x,3"),
        Err(EscMapError::OutOfRange { .. })
    ));
    assert!(matches!(
        EscMap::parse("0,1,1,3"),
        Err(EscMapError::Duplicate { index: 1, .. })
    ));
    let message = EscMap::parse("0,1").unwrap_err().to_string();
    assert!(
        message.contains("0..=19") && message.contains("0,1,2,3"),
        "{message}"
    );
}

#[test]
fn garbage_is_counted_by_kind_and_never_disturbs_the_escs() {
    let (mut bridge_end, esc_end) = LoopbackBus::pair();
    let mut bridge = CanEscBridge::new(bridge_config(EscMap::IDENTITY));
    // A stranger's Status with a broken CRC, an orphan continuation, a
    // standard-id frame, an error frame, an unknown data type, an empty
    // frame, and a valid Status for an ESC index nobody drives.
    let mut stranger = Transmitter::new(NodeId::new(99).expect("node"));
    let status = EscStatus {
        error_count: 0,
        voltage_v: 16.0,
        current_a: 1.0,
        temperature_k: 300.0,
        rpm: 4000,
        power_rating_pct: 50,
        esc_index: 0,
    };
    let priority = Priority::new(24).expect("priority");
    let mut frames: Vec<CanFrame> = stranger
        .broadcast(&status, priority)
        .expect("status")
        .as_slice()
        .to_vec();
    let mut first = frames[0].data().to_vec();
    first[0] ^= 0x5A;
    frames[0] = CanFrame::new(frames[0].id(), &first).expect("frame");
    for frame in &frames {
        esc_end.inject_towards_peer(Received::Frame(*frame));
    }
    esc_end.inject_towards_peer(Received::Frame(frames[1]));
    esc_end.inject_towards_peer(Received::Foreign(ForeignFrame::StandardId(0x123)));
    esc_end.inject_towards_peer(Received::Foreign(ForeignFrame::Remote(0x123)));
    esc_end.inject_towards_peer(Received::Foreign(ForeignFrame::Fd(0x1234_5678)));
    // Error-passive: a degraded bus, counted, the run goes on.
    esc_end.inject_towards_peer(Received::Foreign(ForeignFrame::Error(ErrorFrame {
        classes: 0x04,
        data: [0, 0x20, 0, 0, 0, 0, 0, 0],
    })));
    let unknown = CanFrame::new(24 << 24 | 20500 << 8 | 99, &[1, 2, 0xC0]).expect("frame");
    esc_end.inject_towards_peer(Received::Frame(unknown));
    esc_end.inject_towards_peer(Received::Frame(
        CanFrame::new(24 << 24 | 1034 << 8 | 98, &[]).expect("frame"),
    ));
    let unmapped = EscStatus {
        esc_index: 7,
        ..status
    };
    for frame in stranger
        .broadcast(&unmapped, priority)
        .expect("status")
        .as_slice()
    {
        esc_end.inject_towards_peer(Received::Frame(*frame));
    }
    while let Some(received) = bridge_end.receive(Duration::ZERO).expect("rx") {
        bridge.accept(&received, 0, 0);
    }
    let stats = *bridge.stats();
    assert_eq!(stats.crc_errors, 1, "{stats:?}");
    assert_eq!(stats.malformed_frames, 1, "empty: {stats:?}");
    assert_eq!(stats.out_of_sequence_frames, 1, "orphan: {stats:?}");
    assert_eq!(
        stats.unexpected_frames, 2,
        "unknown type, unmapped: {stats:?}"
    );
    assert_eq!(stats.standard_frames, 1, "{stats:?}");
    assert_eq!(stats.error_frames, 1, "{stats:?}");
    assert_eq!(stats.remote_frames, 1, "{stats:?}");
    assert_eq!(stats.fd_frames, 1, "{stats:?}");
    assert_eq!(stats.status_received, 0);
    let news = bridge.take_bus_news();
    assert_eq!(news.len(), 1);
    assert!(
        news[0].to_string().starts_with("error-passive"),
        "{}",
        news[0]
    );
    assert!(bridge.bus_problem().is_ok());
}

#[test]
fn a_bus_off_or_unacknowledged_frames_end_the_run_with_the_cause() {
    for (classes, cause) in [
        (0x40, "bus-off: the controller"),
        (0x20, "no ACK: no other node"),
    ] {
        let mut bridge = CanEscBridge::new(BridgeConfig {
            restart_hint: Some("; bus-off recovery is off".to_string()),
            ..bridge_config(EscMap::IDENTITY)
        });
        for _ in 0..3 {
            bridge.accept(
                &Received::Foreign(ForeignFrame::Error(ErrorFrame {
                    classes,
                    data: [0; 8],
                })),
                5,
                0,
            );
        }
        let error = bridge.feedback(5).unwrap_err().to_string();
        assert!(
            error.starts_with(&format!("CAN controller error: {cause}")),
            "{error}"
        );
        assert!(error.ends_with("; bus-off recovery is off"), "{error}");
        // Reported once however many frames came.
        assert_eq!(bridge.take_bus_news().len(), 1);
    }
}

#[test]
fn an_esc_that_stops_reporting_goes_stale_then_offline_naming_its_motor() {
    let mut bridge = CanEscBridge::new(bridge_config(EscMap::IDENTITY));
    let (mut bridge_end, mut esc_end) = LoopbackBus::pair();
    let mut emulator = EscEmulator::new(emulator_config()).expect("emulator");
    // Realtime style: the emulator runs on its own ticks; ESC index 2 is
    // cut off after tick 100 (its frames are dropped on the way).
    let mut error = None;
    for tick in 0..400u64 {
        for frame in bridge
            .command_frames(&command(tick, [HOVER; 4]))
            .expect("frames")
            .iter()
        {
            bridge_end.send(frame).expect("send");
        }
        while let Some(received) = esc_end.receive(Duration::ZERO).expect("rx") {
            emulator.accept(&received, tick, tick * 1000);
        }
        emulator
            .step(tick, tick * 1000, &mut |frame: &CanFrame| {
                let from_esc_2 = frame.id() & 0x7F == 22;
                if !(from_esc_2 && tick > 100) {
                    esc_end.send(frame).expect("send");
                }
            })
            .expect("step");
        while let Some(received) = bridge_end.receive(Duration::ZERO).expect("rx") {
            bridge.accept(&received, tick, tick * 1000);
        }
        match bridge.feedback(tick) {
            Ok(feedback) => {
                if tick > 10 {
                    assert!(feedback.telemetry_age_ticks[0] < 10, "{feedback:?}");
                }
            }
            Err(stop) => {
                error = Some((tick, stop));
                break;
            }
        }
    }
    let (tick, error) = error.expect("ESC 2 must go offline");
    match error {
        BridgeError::EscOffline {
            motor, esc_index, ..
        } => {
            assert_eq!((motor, esc_index), (2, 2));
        }
        other => panic!("{other}"),
    }
    // Its last Status came at ≤ tick 100; offline after 250 silent ticks.
    assert!((340..=362).contains(&tick), "offline at tick {tick}");
    assert!(bridge.stats().stale_ticks > 200, "{:?}", bridge.stats());
    assert!(error.to_string().contains("motor 3"), "{error}");
}

#[test]
fn the_emulator_holds_a_command_for_the_timeout_then_stops() {
    let mut emulator = EscEmulator::new(emulator_config()).expect("emulator");
    let (mut controller_end, mut esc_end) = LoopbackBus::pair();
    let mut bridge = CanEscBridge::new(bridge_config(EscMap::IDENTITY));
    // One command at tick 0, then silence.
    for frame in bridge
        .command_frames(&command(0, [800.0; 4]))
        .expect("frames")
        .iter()
    {
        controller_end.send(frame).expect("send");
    }
    while let Some(received) = esc_end.receive(Duration::ZERO).expect("rx") {
        emulator.accept(&received, 0, 0);
    }
    assert!(emulator.is_armed(), "SafetyState + ArmingStatus came first");
    let mut speed_at = Vec::new();
    let mut held_through = None;
    for tick in 0..600 {
        emulator
            .step(tick, tick * 1000, &mut |_: &CanFrame| {})
            .expect("step");
        speed_at.push(emulator.mean_speeds_rad_s().next().expect("esc"));
        if emulator.holds_a_moving_command() {
            held_through = Some(tick);
        }
    }
    // What esc-sim, asked to stop, waits out: the command until its timeout.
    assert_eq!(held_through, Some(199));
    // Running towards 800 rad/s until 200 ticks, then spinning down to 0.
    assert!(speed_at[199] > 790.0, "{}", speed_at[199]);
    assert!(speed_at[210] < speed_at[199]);
    assert!(speed_at[599] < 1e-3, "{}", speed_at[599]);
    assert!(emulator.is_timed_out());
    assert_eq!(emulator.stats().command_timeouts, 1);
}

#[test]
fn an_unarmed_emulator_keeps_its_motors_stopped() {
    let mut emulator = EscEmulator::new(EmulatorConfig {
        response: MotorResponse::Speed,
        initial_speed_rad_s: 0.0,
        ..emulator_config()
    })
    .expect("emulator");
    let mut sender = Transmitter::new(NodeId::new(10).expect("node"));
    let command = esc_bridge::dronecan::RawCommand::new(&[4000; 4]).expect("command");
    for frame in sender
        .broadcast(&command, Priority::new(7).expect("priority"))
        .expect("frames")
        .as_slice()
    {
        assert_eq!(
            emulator.accept(&Received::Frame(*frame), 0, 0),
            Event::Command
        );
    }
    emulator
        .answer_command(&mut |_: &CanFrame| {})
        .expect("answer");
    assert!(!emulator.is_armed());
    assert_eq!(emulator.mean_speeds_rad_s().next(), Some(0.0));
}

#[test]
fn emulator_configuration_is_validated() {
    for (config, expected) in [
        (
            EmulatorConfig {
                esc_count: 0,
                ..emulator_config()
            },
            "ESC count",
        ),
        (
            EmulatorConfig {
                first_node_id: 126,
                ..emulator_config()
            },
            "node ids",
        ),
        (
            EmulatorConfig {
                status_period_ticks: 0,
                ..emulator_config()
            },
            "status period",
        ),
    ] {
        let error = EscEmulator::new(config).err().expect("refused").to_string();
        assert!(error.contains(expected), "{error}");
    }
}

/// Runs the bridge against emulated ESCs until it stops, returning why.
fn run_until_stopped(
    emulator_config: EmulatorConfig,
    inject: impl Fn(u64) -> Option<CanFrame>,
) -> (u64, BridgeError) {
    match fly(emulator_config, 5000, inject, |_, _| false) {
        (_, Some(stopped)) => stopped,
        (_, None) => panic!("the bridge never stopped"),
    }
}

/// Runs the bridge against emulated ESCs for `ticks` or until it stops.
/// `inject` adds a frame of the test's at a tick; `drop` loses an ESC
/// frame sent at a tick.
fn fly(
    emulator_config: EmulatorConfig,
    ticks: u64,
    inject: impl Fn(u64) -> Option<CanFrame>,
    drop: impl Fn(u64, &CanFrame) -> bool,
) -> (CanEscBridge, Option<(u64, BridgeError)>) {
    let mut bridge = CanEscBridge::new(bridge_config(EscMap::IDENTITY));
    let (mut bridge_end, mut esc_end) = LoopbackBus::pair();
    let mut emulator = EscEmulator::new(emulator_config).expect("emulator");
    for tick in 0..ticks {
        for frame in bridge
            .command_frames(&command(tick, [HOVER; 4]))
            .expect("frames")
            .iter()
        {
            bridge_end.send(frame).expect("send");
        }
        while let Some(received) = esc_end.receive(Duration::ZERO).expect("rx") {
            emulator.accept(&received, tick, tick * 1000);
        }
        emulator
            .step(tick, tick * 1000, &mut |frame: &CanFrame| {
                if !drop(tick, frame) {
                    esc_end.send(frame).expect("send")
                }
            })
            .expect("step");
        if let Some(frame) = inject(tick) {
            esc_end.send(&frame).expect("send");
        }
        while let Some(received) = bridge_end.receive(Duration::ZERO).expect("rx") {
            bridge.accept(&received, tick, tick * 1000);
        }
        if let Err(stop) = bridge.feedback(tick) {
            return (bridge, Some((tick, stop)));
        }
    }
    (bridge, None)
}

/// A first-stage allocation request from a node out of the box.
fn allocation_request() -> CanFrame {
    let request = Allocation {
        node_id: 0,
        first_part_of_unique_id: true,
        unique_id: BoundedBytes::new(b"quadri").expect("6 bytes"),
    };
    encode_anonymous(&request, Priority::LOW, TransferId::ZERO)
        .expect("request")
        .as_slice()[0]
}

#[test]
fn a_lone_frame_with_the_bridges_node_id_is_noise_not_a_conflict() {
    // Node 10 (the bridge's) as the source of a vendor data type's single
    // frame: what 1 in 128 random identifiers looks like on a noisy bus.
    let noise = CanFrame::new(24 << 24 | 20500 << 8 | 10, &[1, 2, 0xC0]).expect("frame");
    let (bridge, stopped) = fly(
        emulator_config(),
        1000,
        |tick| (tick == 50).then_some(noise),
        |_, _| false,
    );
    assert!(stopped.is_none(), "{stopped:?}");
    assert_eq!(bridge.stats().unexpected_frames, 1, "{:?}", bridge.stats());
}

#[test]
fn an_allocation_request_once_every_esc_reported_is_counted_and_the_run_goes_on() {
    let (bridge, stopped) = fly(
        emulator_config(),
        1000,
        |tick| (tick == 100).then(allocation_request),
        |_, _| false,
    );
    assert!(stopped.is_none(), "{stopped:?}");
    assert_eq!(bridge.stats().allocation_requests, 1);
}

#[test]
fn an_esc_gone_silent_while_a_node_asks_for_an_id_is_named_as_waiting() {
    // ESC node 23 stops reporting at tick 300 (it rebooted without its ID)
    // and a request comes at tick 400: "offline" would be the lesser news.
    let (_, stopped) = fly(
        emulator_config(),
        2000,
        |tick| (tick == 400).then(allocation_request),
        |tick, frame| tick >= 300 && frame.id() & 0x7F == 23,
    );
    let (tick, error) = stopped.expect("stopped");
    // Its last Status came in the 10 ticks before 300; offline 250 later.
    assert!(
        (300 + 240..=300 + 251).contains(&tick),
        "tick {tick}: {error}"
    );
    assert!(
        matches!(error, BridgeError::WaitingForNodeId { count: 1, .. }),
        "{error}"
    );
}

#[test]
fn lost_status_transfers_are_counted_from_transfer_id_gaps() {
    // Status every 10 ticks from each of 4 ESCs, as 3 frames each (14 bytes
    // and the transfer CRC, 7 to a frame). Losing the first frame of ESC 21's 20th, 40th and 60th
    // Status loses 3 transfers; nothing else is lost.
    let starts = std::cell::Cell::new(0);
    let (bridge, stopped) = fly(
        emulator_config(),
        1000,
        |_| None,
        |_, frame| {
            let start = frame.id() & 0x7F == 21
                && frame.id() >> 8 & 0xFFFF == u32::from(EscStatus::DATA_TYPE_ID)
                && frame.data().last().is_some_and(|tail| tail & 0x80 != 0);
            if start {
                starts.set(starts.get() + 1);
            }
            start && [20, 40, 60].contains(&starts.get())
        },
    );
    assert!(starts.get() > 60, "{} starts", starts.get());
    assert!(stopped.is_none(), "{stopped:?}");
    let stats = bridge.stats();
    assert_eq!(stats.status_missed, 3, "{stats:?}");
    // Each lost start leaves its 2 continuation frames without one.
    assert_eq!(stats.out_of_sequence_frames, 6, "{stats:?}");
}

#[test]
fn escs_waiting_for_a_node_id_stop_the_run_naming_them_not_as_offline() {
    let mut config = emulator_config();
    config.dynamic_node_ids = true;
    let (tick, error) = run_until_stopped(config, |_| None);
    match error {
        BridgeError::WaitingForNodeId { first, count } => {
            assert_eq!(first.to_string(), "717561647269");
            assert!(count >= 1);
        }
        other => panic!("{other}"),
    }
    // At the first request (600..=1000 ms), long before "offline" (250).
    assert!((600..=1001).contains(&tick), "stopped at tick {tick}");
    assert!(
        error
            .to_string()
            .contains("waits for one and ignores commands"),
        "{error}"
    );
}

#[test]
fn a_node_with_the_bridges_node_id_stops_the_run() {
    let (tick, error) = run_until_stopped(emulator_config(), |tick| {
        // At tick 50 a NodeStatus from node 10, the bridge's own ID.
        (tick == 50).then(|| {
            let status = esc_bridge::dronecan::NodeStatus {
                uptime_s: 1,
                health: esc_bridge::dronecan::NodeHealth::Ok,
                mode: esc_bridge::dronecan::NodeMode::Operational,
                sub_mode: 0,
                vendor_specific_status_code: 0,
            };
            Transmitter::new(NodeId::new(10).unwrap())
                .broadcast(&status, Priority::LOW)
                .unwrap()
                .as_slice()[0]
        })
    });
    assert_eq!(tick, 50);
    assert!(matches!(error, BridgeError::NodeIdConflict { node_id } if node_id.get() == 10));
    assert!(
        error.to_string().contains("uses node ID 10, the bridge's"),
        "{error}"
    );
}

/// What a bridge batch carries, decoded: RawCommand slots, ArmingStatus
/// and SafetyState values, in order.
#[derive(Debug, PartialEq)]
enum Sent {
    Raw(Vec<i16>),
    Arming(u8),
    Safety(u8),
}

fn decode_sent(receiver: &mut Receiver, frames: &[CanFrame]) -> Vec<Sent> {
    let mut sent = Vec::new();
    for frame in frames {
        let Some(transfer) = receiver.accept(frame, 0).expect("well-formed") else {
            continue;
        };
        let payload = transfer.payload();
        sent.push(match transfer.data_type_id() {
            Some(RawCommand::DATA_TYPE_ID) => Sent::Raw(
                RawCommand::decode(payload)
                    .expect("raw")
                    .commands()
                    .to_vec(),
            ),
            Some(ArmingStatus::DATA_TYPE_ID) => {
                Sent::Arming(ArmingStatus::decode(payload).expect("arming").status)
            }
            Some(SafetyState::DATA_TYPE_ID) => {
                Sent::Safety(SafetyState::decode(payload).expect("safety").status)
            }
            _ => continue,
        });
    }
    sent
}

fn listener() -> Receiver {
    Receiver::new(&[
        (RawCommand::DATA_TYPE_ID, RawCommand::SIGNATURE),
        (ArmingStatus::DATA_TYPE_ID, ArmingStatus::SIGNATURE),
        (SafetyState::DATA_TYPE_ID, SafetyState::SIGNATURE),
        (NodeStatus::DATA_TYPE_ID, NodeStatus::SIGNATURE),
    ])
}

#[test]
fn throttle_is_capped_and_slewed_from_the_initial_throttle_and_zero_passes_at_once() {
    let limits = ThrottleLimits {
        cap: 0.6,
        slew_per_s: 10.0,
    };
    let mut bridge = CanEscBridge::new(BridgeConfig {
        limits,
        ..bridge_config(EscMap::IDENTITY)
    });
    let mut receiver = listener();
    let cap_raw = (0.6 * 8191.0_f64).round() as i16;
    let step_raw = (10.0 * DT * 8191.0_f64).round() as i16;
    // The limiter starts at the hover throttle, where the motors spin at
    // tick 0 (405 of 1000 rad/s).
    let mut previous = (HOVER / MOTOR.max_speed_rad_s * 8191.0).round() as i16;
    let mut saw_cap = false;
    for tick in 0..2000 {
        let frames: Vec<CanFrame> = bridge
            .command_frames(&command(tick, speeds(tick)))
            .expect("frames")
            .iter()
            .copied()
            .collect();
        let raw: Vec<Vec<i16>> = decode_sent(&mut receiver, &frames)
            .into_iter()
            .filter_map(|sent| match sent {
                Sent::Raw(raw) => Some(raw),
                _ => None,
            })
            .collect();
        assert_eq!(raw.len(), 1, "tick {tick}: one RawCommand");
        let value = raw[0][0];
        assert!(value <= cap_raw, "tick {tick}: {value} above the cap");
        assert!(
            value == 0 || (value - previous).abs() <= step_raw,
            "tick {tick}: {previous} → {value}"
        );
        saw_cap |= value == cap_raw;
        previous = value;
        // Motor 2 is commanded zero for 10 ticks in 97: zero at once.
        if tick % 97 < 10 {
            assert_eq!(raw[0][1], 0, "tick {tick}");
        }
    }
    assert!(saw_cap, "the sine reaches the cap");
}

#[test]
fn arming_goes_out_before_the_first_command_and_raw_command_leads_every_tick() {
    let mut bridge = CanEscBridge::new(bridge_config(EscMap::IDENTITY));
    let mut receiver = listener();
    let armed: Vec<CanFrame> = bridge.arm_frames().expect("arm").iter().copied().collect();
    assert_eq!(
        decode_sent(&mut receiver, &armed),
        vec![
            Sent::Safety(SafetyState::SAFETY_OFF),
            Sent::Arming(ArmingStatus::FULLY_ARMED)
        ]
    );
    for tick in 0..300 {
        let frames: Vec<CanFrame> = bridge
            .command_frames(&command(tick, [HOVER; 4]))
            .expect("frames")
            .iter()
            .copied()
            .collect();
        let sent = decode_sent(&mut receiver, &frames);
        assert!(matches!(sent[0], Sent::Raw(_)), "tick {tick}: {sent:?}");
        // Re-armed at 10 Hz, after the command.
        let rearmed = sent.contains(&Sent::Arming(ArmingStatus::FULLY_ARMED));
        assert_eq!(rearmed, tick > 0 && tick % 100 == 0, "tick {tick}");
    }
}

#[test]
fn the_stop_sequence_holds_zero_then_disarms_the_emulated_escs_and_nothing_spins_after() {
    let (mut bridge_end, mut esc_end) = LoopbackBus::pair();
    let mut bridge = CanEscBridge::new(bridge_config(EscMap::IDENTITY));
    let mut emulator = EscEmulator::new(emulator_config()).expect("emulator");
    let mut receiver = listener();
    let mut deliver = |emulator: &mut EscEmulator, frames: &[CanFrame], tick: u64| {
        for frame in frames {
            bridge_end.send(frame).expect("send");
        }
        while let Some(received) = esc_end.receive(Duration::ZERO).expect("rx") {
            emulator.accept(&received, tick, tick * 1000);
        }
        emulator
            .step(tick, tick * 1000, &mut |_: &CanFrame| {})
            .expect("step");
    };
    let armed: Vec<CanFrame> = bridge.arm_frames().expect("arm").iter().copied().collect();
    deliver(&mut emulator, &armed, 0);
    for tick in 0..200 {
        let frames: Vec<CanFrame> = bridge
            .command_frames(&command(tick, [700.0; 4]))
            .expect("frames")
            .iter()
            .copied()
            .collect();
        deliver(&mut emulator, &frames, tick);
    }
    // Let the emulator see each step at the 1 kHz the shell sends it; its
    // clock is the bridge's here.
    let mut zeros_at = Vec::new();
    let mut disarms = 0;
    let mut now_us = 200_000;
    let mut armed_during_zeros = true;
    while let Some((batch, next_us)) = bridge.stop_frames(now_us).expect("stop") {
        let frames: Vec<CanFrame> = batch.iter().copied().collect();
        let tick = now_us / 1000;
        for sent in decode_sent(&mut receiver, &frames) {
            match sent {
                Sent::Raw(raw) => {
                    assert_eq!(raw, vec![0; 4]);
                    assert_eq!(disarms, 0, "a zero after the disarm");
                    zeros_at.push(now_us);
                    armed_during_zeros &= emulator.is_armed();
                }
                Sent::Arming(status) => {
                    assert_eq!(status, ArmingStatus::DISARMED);
                    disarms += 1;
                }
                Sent::Safety(status) => assert_eq!(status, SafetyState::SAFETY_ON),
            }
        }
        deliver(&mut emulator, &frames, tick);
        now_us = next_us;
    }
    assert!(armed_during_zeros, "zeros come before the disarm");
    assert!(zeros_at.last().unwrap() - zeros_at[0] >= ZERO_HOLD_US);
    assert_eq!(disarms, 3);
    assert!(!emulator.is_armed(), "disarmed");
    assert!(
        !emulator.is_timed_out(),
        "stopped by zeros, not by the timeout"
    );
    // Nothing for esc-sim, asked to stop now, to wait out.
    assert!(!emulator.holds_a_moving_command());
    // Spinning down from 700 rad/s with τ = 20 ms: ~0 after 300 ms.
    let speed = emulator.mean_speeds_rad_s().next().expect("esc");
    assert!(speed < 700.0 * (-15.0_f64).exp() + 1e-9, "{speed}");
    // A command after the stop sends nothing at all.
    assert!(
        bridge
            .command_frames(&command(999, [900.0; 4]))
            .expect("frames")
            .is_empty()
    );
    assert!(bridge.arm_frames().expect("arm").is_empty());
}

#[test]
fn status_extended_reaches_the_feedback_in_realtime() {
    let mut bridge = CanEscBridge::new(bridge_config(EscMap::IDENTITY));
    let (mut bridge_end, mut esc_end) = LoopbackBus::pair();
    let mut emulator = EscEmulator::new(emulator_config()).expect("emulator");
    let speeds = [300.0, 400.0, 500.0, 600.0];
    let mut feedback = None;
    // Status every 10 ticks, StatusExtended after every 5th: by tick 60
    // every ESC has sent one.
    for tick in 0..60u64 {
        for frame in bridge
            .command_frames(&command(tick, speeds))
            .expect("frames")
            .iter()
        {
            bridge_end.send(frame).expect("send");
        }
        while let Some(received) = esc_end.receive(Duration::ZERO).expect("rx") {
            emulator.accept(&received, tick, tick * 1000);
        }
        emulator
            .step(tick, tick * 1000, &mut |frame: &CanFrame| {
                esc_end.send(frame).expect("send")
            })
            .expect("step");
        while let Some(received) = bridge_end.receive(Duration::ZERO).expect("rx") {
            bridge.accept(&received, tick, tick * 1000);
        }
        feedback = Some(bridge.feedback(tick).expect("feedback"));
    }
    let feedback = feedback.expect("ran");
    for (motor, speed) in speeds.iter().enumerate() {
        // The linear command, in whole percent, as received and as applied.
        let pct = (speed / MOTOR.max_speed_rad_s * 100.0).round() as f32;
        assert_eq!(feedback.esc_input_pct[motor], pct, "{feedback:?}");
        assert_eq!(feedback.esc_output_pct[motor], pct, "{feedback:?}");
        assert_eq!(feedback.motor_temperature_k[motor], 25.0 + 273.15);
        assert_eq!(feedback.esc_status_flags[motor], 0, "armed, commanded");
    }
    assert_eq!(bridge.stats().unexpected_frames, 0, "{:?}", bridge.stats());
    // The simulated bank reports none of it.
    let bank = SimEscBank::new(MOTOR, HOVER, DT).update(&command(0, speeds));
    assert!(bank.esc_output_pct.iter().all(|pct| pct.is_nan()));
}

#[test]
fn a_stop_waits_out_the_command_timeout_on_the_emulated_clock_in_realtime_only() {
    let mut setup = esc_bridge::setup::EmulatorSetup::new("vcan0".to_string(), MOTOR, 0.0);
    setup.command_timeout_ms = 200;
    assert_eq!(setup.stop_hold(), Duration::ZERO, "lockstep");
    setup.mode = rig_msgs::RunMode::Realtime;
    assert_eq!(setup.stop_hold(), Duration::from_millis(201));
    // Slowed: each emulated 1 ms tick lasts a period.
    setup.period_us = 5000;
    assert_eq!(setup.stop_hold(), Duration::from_micros(201 * 5000));
}
