//! The bridge's bring-up (census, allocation, pre-arm checks) and its
//! spool-up before tick 0 against the
//! emulated ESCs through the in-process loopback. The emulator runs inside
//! the node's clock: every reading moves time 100 µs on, hands the
//! emulator what our node sent and, each millisecond, steps it.

use esc_bridge::bridge::prearm::{PreArmConfig, PreArmProblem};
use esc_bridge::bridge::{
    BridgeConfig, CanEscBridge, CommandScaling, EscCommand, EscMap, SPOOL_UP_RAMP_US, SPOOL_UP_US,
    SpoolUpPlan, ThrottleLimits,
};
use esc_bridge::bring_up::{
    BringUpError, LISTEN_MAX_US, LISTEN_MIN_US, SpoolUpFailed, SpoolUpPeriods, bring_up, spool_up,
};
use esc_bridge::bus_node::{AllocatorSetup, BusNode, BusNodeError};
use esc_bridge::calibration::ThrottleCurve;
use esc_bridge::dronecan::node::{AllocationTable, OwnNode};
use esc_bridge::dronecan::{
    BoundedBytes, CanFrame, Message, NodeId, NodeStatus, Priority, RawCommand, Receiver,
    SoftwareVersion, Transmitter,
};
use esc_bridge::emulator::{EmulatorConfig, EscEmulator, SavedParams, emulated_unique_id};
use esc_bridge::link::{CanBus, LoopbackBus, Received};
use esc_bridge::sim::{MotorParams, MotorResponse};

const OUR_NODE: u8 = 10;
/// Every reading of the clock moves it this far.
const STEP_US: u64 = 100;

/// `esc_count` emulated ESCs. Static: node IDs from `first_node_id`, ESC
/// indices 0, 1, …. Dynamic: no node IDs, serials from `first_node_id`,
/// and ESC indices 0, 1, … as `rig can-param` saved them (`indexed`) or
/// all 0 as out of the box.
fn emulator(esc_count: usize, first_node_id: u8, dynamic: bool) -> EscEmulator {
    build_emulator(
        esc_count,
        first_node_id,
        dynamic,
        false,
        MotorResponse::Speed,
    )
}

fn build_emulator(
    esc_count: usize,
    first_node_id: u8,
    dynamic: bool,
    indexed: bool,
    response: MotorResponse,
) -> EscEmulator {
    let restored = if indexed {
        (0..esc_count as u8)
            .map(|index| {
                let params = SavedParams {
                    esc_index: index,
                    reversed: false,
                    node_id: 0,
                };
                (emulated_unique_id(first_node_id + index), params)
            })
            .collect()
    } else {
        Vec::new()
    };
    EscEmulator::new(EmulatorConfig {
        esc_count,
        first_node_id,
        motor: MotorParams {
            min_speed_rad_s: 100.0,
            max_speed_rad_s: 1000.0,
            time_constant_s: 0.02,
        },
        response,
        initial_speed_rad_s: 0.0,
        dt_s: 0.001,
        command_timeout_ticks: 200,
        // 50 Hz, AP_Periph's default.
        status_period_ticks: 20,
        supply_voltage_v: 16.0,
        motor_temperature_deg_c: 25,
        require_arming: true,
        dynamic_node_ids: dynamic,
        restored,
    })
    .unwrap()
}

/// What else is on the bus besides the ESCs.
#[derive(Clone, Copy, Default)]
struct Others {
    /// A node that sends RawCommand at 100 Hz (a flight controller).
    commander: Option<u8>,
}

/// The clock: time, and the emulated bus behind it.
fn bench_clock(
    mut emulator: EscEmulator,
    mut theirs: LoopbackBus,
    others: Others,
) -> impl FnMut() -> u64 {
    let mut now_us = 0u64;
    let mut commander = others
        .commander
        .map(|node| Transmitter::new(NodeId::new(node).unwrap()));
    move || {
        now_us += STEP_US;
        let mut out: Vec<CanFrame> = Vec::new();
        while let Ok(Some(received)) = theirs.receive(std::time::Duration::ZERO) {
            let tick = now_us / 1000;
            if let Received::Frame(frame) = received
                && emulator
                    .serve(&frame, now_us, &mut |f| out.push(*f))
                    .unwrap()
            {
                continue;
            }
            emulator.accept(&received, tick, now_us);
        }
        if now_us.is_multiple_of(1000) {
            let tick = now_us / 1000;
            emulator.step(tick, now_us, &mut |f| out.push(*f)).unwrap();
            if let Some(transmitter) = commander.as_mut()
                && tick.is_multiple_of(10)
            {
                let command = RawCommand::new(&[0, 0, 0, 0]).unwrap();
                out.extend(
                    transmitter
                        .broadcast(&command, Priority::HIGH)
                        .unwrap()
                        .iter(),
                );
            }
        }
        for frame in &out {
            theirs.send(frame).unwrap();
        }
        now_us
    }
}

fn own() -> OwnNode {
    OwnNode {
        node_id: NodeId::new(OUR_NODE).unwrap(),
        unique_id: [0x42; 16],
        name: BoundedBytes::new(b"org.quadrig.esc-bridge").unwrap(),
        software_version: SoftwareVersion::default(),
    }
}

const CONFIG: PreArmConfig = PreArmConfig {
    esc_map: EscMap::IDENTITY,
    stale_ms: 30,
    wall_per_sim: 1.0,
};

fn allocator(dir: &std::path::Path) -> AllocatorSetup {
    AllocatorSetup {
        table: AllocationTable::default(),
        path: dir.join("allocation.toml"),
        discovery_us: esc_bridge::dronecan::node::DEFAULT_DISCOVERY_US,
    }
}

fn run(
    emulator: EscEmulator,
    others: Others,
    allocator: Option<AllocatorSetup>,
) -> Result<Option<esc_bridge::bring_up::BringUp>, BringUpError> {
    let (ours, theirs) = LoopbackBus::pair();
    let mut node = BusNode::new(
        ours,
        bench_clock(emulator, theirs, others),
        own(),
        allocator,
    );
    bring_up(&mut node, &CONFIG, || false)
}

#[test]
fn four_static_escs_pass_after_the_shortest_listening() {
    let found = run(emulator(4, 20, false), Others::default(), None)
        .unwrap()
        .unwrap();
    let nodes: Vec<u8> = found.motors.iter().map(|motor| motor.node).collect();
    assert_eq!(nodes, [20, 21, 22, 23]);
    for motor in &found.motors {
        assert!((motor.rate_hz - 50.0).abs() < 2.0, "{motor:?}");
        assert_eq!(
            motor.name.as_deref().map(str::as_bytes),
            Some(esc_bridge::emulator::EMULATED_NODE_NAME)
        );
    }
    assert!(
        (LISTEN_MIN_US..LISTEN_MIN_US + 100_000).contains(&found.listened_us),
        "{} µs",
        found.listened_us
    );
}

#[test]
fn escs_out_of_the_box_get_ids_from_our_allocator_and_then_pass() {
    let dir = std::env::temp_dir().join(format!("bring-up-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let found = run(
        build_emulator(4, 20, true, true, MotorResponse::Speed),
        Others::default(),
        Some(allocator(&dir)),
    )
    .unwrap()
    .unwrap();
    let mut nodes: Vec<u8> = found.motors.iter().map(|motor| motor.node).collect();
    nodes.sort_unstable();
    assert_eq!(nodes, [122, 123, 124, 125]);
    assert_eq!(
        found
            .notes
            .iter()
            .filter(|note| note.contains("(new)"))
            .count(),
        4,
        "{:?}",
        found.notes
    );
    assert!(
        found.listened_us < LISTEN_MAX_US,
        "{} µs",
        found.listened_us
    );
    assert!(dir.join("allocation.toml").exists());
    let _ = std::fs::remove_dir_all(dir);
}

fn refused(
    result: Result<Option<esc_bridge::bring_up::BringUp>, BringUpError>,
) -> Vec<PreArmProblem> {
    match result {
        Err(BringUpError::Refused {
            refusal,
            listened_ms,
            bus_errors,
        }) => {
            assert!(listened_ms * 1000 >= LISTEN_MAX_US, "{listened_ms} ms");
            assert!(bus_errors.is_empty(), "{bus_errors:?}");
            refusal.problems
        }
        Err(other) => panic!("expected a refusal: {other}"),
        Ok(_) => panic!("expected a refusal, the checks passed"),
    }
}

#[test]
fn escs_waiting_for_an_id_without_an_allocator_are_named() {
    let problems = refused(run(emulator(4, 20, true), Others::default(), None));
    assert_eq!(problems.len(), 5, "{problems:?}");
    assert!(matches!(
        problems[0],
        PreArmProblem::Missing {
            motor: 0,
            esc_index: 0
        }
    ));
    assert!(
        matches!(&problems[4], PreArmProblem::WaitingForId { .. }),
        "{problems:?}"
    );
}

#[test]
fn a_missing_esc_index_is_named() {
    let problems = refused(run(emulator(3, 20, false), Others::default(), None));
    assert_eq!(
        problems,
        [PreArmProblem::Missing {
            motor: 3,
            esc_index: 3
        }]
    );
}

#[test]
fn another_raw_command_sender_is_refused() {
    let others = Others { commander: Some(1) };
    let problems = refused(run(emulator(4, 20, false), others, None));
    assert_eq!(problems, [PreArmProblem::OtherSender { node: 1 }]);
}

#[test]
fn an_esc_on_our_node_id_is_a_conflict() {
    match run(emulator(4, OUR_NODE, false), Others::default(), None) {
        Err(BringUpError::Node(BusNodeError::Conflict(conflict))) => {
            assert_eq!(conflict.node_id.get(), OUR_NODE)
        }
        Err(other) => panic!("expected a conflict: {other}"),
        Ok(_) => panic!("expected a conflict, the checks passed"),
    }
}

#[test]
fn a_stop_signal_ends_the_listening() {
    let (ours, theirs) = LoopbackBus::pair();
    let mut node = BusNode::new(
        ours,
        bench_clock(emulator(4, 20, false), theirs, Others::default()),
        own(),
        None,
    );
    let mut polls = 0;
    let result = bring_up(&mut node, &CONFIG, || {
        polls += 1;
        polls > 10
    });
    assert!(matches!(result, Ok(None)));
}

/// The bridge of a realtime run on these ESCs, hover at 707 rad/s.
fn spool_bridge(scaling: CommandScaling) -> CanEscBridge {
    CanEscBridge::new(BridgeConfig {
        node_id: NodeId::new(OUR_NODE).unwrap(),
        esc_map: EscMap::IDENTITY,
        scaling,
        restart_hint: None,
        command: EscCommand::Raw,
        initial_speed_rad_s: 707.1,
        stale_after_ticks: 30,
        offline_after_ticks: 250,
        limits: ThrottleLimits::default(),
    })
}

/// The spool-up's result: the speeds reached, or why not.
type SpoolOutcome = Result<Option<[f64; 4]>, SpoolUpFailed>;

/// The run's spool-up at real time, starting at 0 with our node just up:
/// the ramp, the hold to one period before tick 0, the run's periods.
fn standard_plan() -> (SpoolUpPlan, SpoolUpPeriods) {
    let plan = SpoolUpPlan {
        start_us: 0,
        ramp_us: SPOOL_UP_RAMP_US,
        end_us: SPOOL_UP_US - 1000,
        node_up_us: 0,
    };
    let periods = SpoolUpPeriods {
        command_us: 1000,
        arming_us: 100_000,
        node_status_us: 1_000_000,
    };
    (plan, periods)
}

/// Spools `bridge` up on `emulator` (at rest) over the standard plan, at
/// real time; returns the outcome and what the bridge sent.
fn spool(emulator: EscEmulator, bridge: &mut CanEscBridge) -> (SpoolOutcome, Spooled) {
    let (mut ours, theirs) = LoopbackBus::pair();
    let (tap, mut tapped) = LoopbackBus::pair();
    let mut clock = bench_clock(emulator, theirs, Others::default());
    let (plan, periods) = standard_plan();
    // Every frame the bridge sends also goes to `tap`, read back below.
    let mut teed = Tee {
        bus: &mut ours,
        tap,
    };
    let outcome = spool_up(&mut teed, bridge, &mut clock, plan, periods, || false);
    let mut receiver = Receiver::new(&[
        (RawCommand::DATA_TYPE_ID, RawCommand::SIGNATURE),
        (NodeStatus::DATA_TYPE_ID, NodeStatus::SIGNATURE),
    ]);
    let mut sent = Spooled::default();
    while let Ok(Some(Received::Frame(frame))) = tapped.receive(std::time::Duration::ZERO) {
        let Ok(Some(transfer)) = receiver.accept(&frame, 0) else {
            continue;
        };
        if transfer.data_type_id() == Some(RawCommand::DATA_TYPE_ID) {
            let command: RawCommand = transfer.decode().unwrap();
            sent.commands.push(command.commands().to_vec());
        } else {
            let status: NodeStatus = transfer.decode().unwrap();
            sent.uptimes_s.push((sent.commands.len(), status.uptime_s));
        }
    }
    (outcome, sent)
}

/// What the bridge sent during a spool-up.
#[derive(Default)]
struct Spooled {
    /// Every RawCommand's slots.
    commands: Vec<Vec<i16>>,
    /// Every NodeStatus: how many commands went before it, and its uptime.
    uptimes_s: Vec<(usize, u32)>,
}

/// A bus that copies what it sends to a second one.
struct Tee<'a> {
    bus: &'a mut LoopbackBus,
    tap: LoopbackBus,
}

impl CanBus for Tee<'_> {
    fn interface(&self) -> &str {
        self.bus.interface()
    }

    fn send(&mut self, frame: &CanFrame) -> Result<(), esc_bridge::link::LinkError> {
        self.tap.send(frame)?;
        self.bus.send(frame)
    }

    fn receive(
        &mut self,
        timeout: std::time::Duration,
    ) -> Result<Option<Received>, esc_bridge::link::LinkError> {
        self.bus.receive(timeout)
    }

    fn rx_overflow_frames(&self) -> u64 {
        0
    }
}

#[test]
fn the_spool_up_ramps_from_rest_to_the_initial_speed_before_tick_0() {
    let mut bridge = spool_bridge(CommandScaling::Linear {
        max_speed_rad_s: 1000.0,
    });
    let (outcome, sent) = spool(emulator(4, 20, false), &mut bridge);
    let speeds = outcome.unwrap().unwrap();
    let commands = &sent.commands;
    for speed in speeds {
        // Whole rpm of the emulator's speed-following motor.
        assert!((speed - 707.1).abs() < 0.2, "{speeds:?}");
    }
    // A command every 1 ms or a little more (each reading of the test's
    // clock moves it 0.1 ms), from zero up to the hover throttle in 0.5 s,
    // never down, then held.
    let hover = (707.1f64 / 1000.0 * 8191.0).round() as i16;
    assert!(
        (1000..=1500).contains(&commands.len()),
        "{}",
        commands.len()
    );
    // From rest: the first command is within the ramp's first step.
    assert!(
        commands[0].iter().all(|&slot| slot <= hover / 100),
        "{:?}",
        commands[0]
    );
    for pair in commands.windows(2) {
        assert!(pair[1][0] >= pair[0][0] && pair[1][0] <= hover, "{pair:?}");
    }
    let reached = commands.iter().position(|slots| slots[0] == hover).unwrap();
    assert!(
        (400..=505).contains(&reached),
        "hover throttle at command {reached}"
    );
    // Our NodeStatus stays at 1 Hz, after the command it goes with, its
    // uptime counted from when the node came on the bus (0 here).
    let [(first_at, first_s), (second_at, second_s)] = sent.uptimes_s[..] else {
        panic!("{:?}", sent.uptimes_s);
    };
    assert_eq!((first_at, first_s), (1, 0));
    assert!((800..=1000).contains(&second_at), "{second_at}");
    assert_eq!(second_s, 1);
}

#[test]
fn throttle_escs_without_a_calibration_are_refused_at_the_end_naming_each_motor() {
    let mut bridge = spool_bridge(CommandScaling::Linear {
        max_speed_rad_s: 1000.0,
    });
    let throttle = MotorResponse::Throttle { thrust_expo: 0.65 };
    let (outcome, _) = spool(build_emulator(4, 20, false, false, throttle), &mut bridge);
    let Err(SpoolUpFailed::Short(error)) = outcome else {
        panic!("{outcome:?}");
    };
    assert_eq!(error.motors.len(), 4);
    let text = error.to_string();
    // 70.7 % throttle spins this motor at √(0.35·0.707 + 0.65·0.5) of full speed.
    assert!(
        text.starts_with("spool-up: motor 1 (ESC index 0) reports 75"),
        "{text}"
    );
    assert!(text.contains("calibrate it (rig esc-calibrate)"), "{text}");
    // Through the curve it reaches hover.
    let curve = ThrottleCurve {
        a_rad2_s2: 350_000.0,
        b_rad2_s2: 650_000.0,
        max_throttle: 1.0,
    };
    let mut bridge = spool_bridge(CommandScaling::Calibrated { curves: [curve; 4] });
    let (outcome, _) = spool(build_emulator(4, 20, false, false, throttle), &mut bridge);
    for speed in outcome.unwrap().unwrap() {
        assert!((speed - 707.1).abs() < 0.5, "{speed}");
    }
}

#[test]
fn a_stop_during_the_spool_up_ends_it_at_once_for_the_stop_sequence() {
    let mut bridge = spool_bridge(CommandScaling::Linear {
        max_speed_rad_s: 1000.0,
    });
    let (mut ours, theirs) = LoopbackBus::pair();
    let mut clock = bench_clock(emulator(4, 20, false), theirs, Others::default());
    let (plan, periods) = standard_plan();
    // The signal comes 200 commands into the ramp.
    let mut polls = 0;
    let outcome = spool_up(&mut ours, &mut bridge, &mut clock, plan, periods, || {
        polls += 1;
        polls > 200
    });
    assert!(matches!(outcome, Ok(None)), "{outcome:?}");
    assert_eq!(polls, 201);
    // The stop sequence follows, and nothing but zeros leaves after it began.
    let outcome = esc_bridge::bring_up::stop_sequence(&mut ours, &mut bridge, &mut clock);
    assert_eq!(outcome.refused, 0);
    assert!(
        bridge
            .spool_up_frames(1.0, true, Some(0))
            .expect("frames")
            .is_empty()
    );
}
