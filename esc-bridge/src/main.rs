//! `esc-bridge`: the ESC side of the rig as a process.
//!
//! Without `--can` it answers motor command k with the simulated ESC bank's
//! rotor speeds for the step k → k+1. With `--can IFACE` it sends command k
//! to DroneCAN ESCs as one RawCommand and answers with what their
//! `esc.Status` reports:
//! - lockstep: it waits (bounded by `--timeout-ms`) until every ESC has
//!   reported after the command, so the run is a deterministic function of
//!   the commands (the emulator answers each command once per ESC);
//! - realtime: it takes whatever telemetry has arrived by the time it
//!   answers and reports each ESC's age; an ESC silent for
//!   `--esc-offline-ms` stops the run. Before it reports ready it listens
//!   to the bus, runs the allocation server and the pre-arm checks
//!   ([`esc_bridge::bring_up`]); a bus that fails them is refused before
//!   anything is armed. Between the start and tick 0 it spools the motors
//!   up from rest to the initial rotor speed and checks they got there
//!   ([`esc_bridge::bridge::SpoolUpPlan`]).
//!
//! Every way out — done, stopped by the launcher, any failure, SIGTERM or
//! SIGINT, the launcher's death (the kernel sends SIGTERM) — ends in the
//! stop sequence: zero throttle for at least 300 ms at 1 kHz, then
//! ArmingStatus DISARMED and SafetyState SAFETY_ON.

use std::time::Duration;

use esc_bridge::SimEscBank;
use esc_bridge::bridge::prearm::PreArmConfig;
use esc_bridge::bridge::{BridgeConfig, CanEscBridge, EscCommand, SpoolUpPlan};
use esc_bridge::bring_up::{SpoolUpPeriods, bring_up};
use esc_bridge::bus_node::{AllocatorSetup, BusNode, load_table, quadrig_node};
use esc_bridge::can_port::CanPort;
use esc_bridge::dronecan::NodeId;
use esc_bridge::dronecan::node::DEFAULT_DISCOVERY_US;
use esc_bridge::link::CanBus;
use esc_bridge::setup::{CanSetup, EscCommandKind, EscSetup};
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use rig_ipc::handover::RunPlan;
use rig_ipc::ipc::{CHAIN_BUFFER, Transport, Waker};
use rig_ipc::pacing::{Lockstep, Pacing, Realtime, Telemetry};
use rig_ipc::process::{ProcessError, relay_loop, relay_ticks, run_process};
use rig_ipc::realtime;
use rig_ipc::shell::Shell;
use rig_msgs::{
    EscFeedback, MotorCommand, ProcessRole, RunControl, RunMode, TICK_PERIOD_NS, TimingReport,
    services,
};

// Counts every allocation so the run reports its tick loop's (zero).
#[global_allocator]
static ALLOCATOR: rig_ipc::alloc::CountingAllocator = rig_ipc::alloc::CountingAllocator;

const ROLE: ProcessRole = ProcessRole::EscBridge;

/// Longest single wait for a CAN frame, so a stop is noticed promptly.
const RECEIVE_SLICE: Duration = Duration::from_millis(20);

fn main() -> std::process::ExitCode {
    // Before anything else: from here on a SIGTERM, or the launcher's death,
    // leaves through the stop sequence instead of killing the bridge where
    // it stands.
    if let Err(error) = rig_ipc::signals::catch_stop_signals(true) {
        eprintln!("{}: error: {error}", ROLE.name());
        return std::process::ExitCode::from(rig_ipc::process::exit::FAILED);
    }
    run_process(ROLE, setup, tick_loop)
}

/// The bridge's place in the tick chain: commands in, feedback out, the
/// plant woken.
type Ports = (
    Subscriber<Transport, MotorCommand, ()>,
    Publisher<Transport, EscFeedback, ()>,
    Waker,
);

fn ports(shell: &Shell) -> Result<Ports, ProcessError> {
    Ok((
        shell
            .node
            .subscriber::<MotorCommand>(services::MOTOR_COMMAND, CHAIN_BUFFER)?,
        shell
            .node
            .publisher::<EscFeedback>(services::ESC_FEEDBACK)?,
        shell.node.waker(ProcessRole::Plant)?,
    ))
}

/// The bridge's tick loop: each motor command answered with `compute`'s
/// feedback.
fn bridge_loop(
    shell: &Shell,
    run: &RunPlan,
    start: &RunControl,
    (commands, output, plant): &Ports,
    compute: impl FnMut(&MotorCommand) -> Result<EscFeedback, ProcessError>,
) -> Result<TimingReport, ProcessError> {
    relay_loop(
        shell,
        run,
        start,
        ROLE,
        (commands, ProcessRole::Controller),
        (output, "ESC feedback"),
        plant,
        compute,
    )
}

/// Why the CAN side failed (the run's `ProcessError::EscLink` carries it).
#[derive(Debug, thiserror::Error)]
enum CanSideError {
    #[error(transparent)]
    Link(#[from] esc_bridge::link::LinkError),
    #[error(transparent)]
    Bridge(#[from] esc_bridge::bridge::BridgeError),
    #[error("--node-id {node_id}: {source}")]
    NodeId {
        node_id: u8,
        #[source]
        source: esc_bridge::dronecan::EncodeError,
    },
    #[error(transparent)]
    Port(#[from] esc_bridge::can_port::CanPortError),
    #[error(transparent)]
    BringUp(#[from] esc_bridge::bring_up::BringUpError),
    #[error(transparent)]
    SpoolUp(#[from] esc_bridge::bring_up::SpoolUpFailed),
    #[error(transparent)]
    CalibratedElsewhere(#[from] esc_bridge::bring_up::CalibratedElsewhere),
    #[error(transparent)]
    Table(#[from] esc_bridge::bus_node::LoadTableError),
    #[error("cannot name the bridge's node: {0}")]
    OwnNode(#[source] esc_bridge::dronecan::EncodeError),
    #[error(
        "ESC of motor {motor} (ESC index {esc_index}) sent no esc.Status for RawCommand {tick} within {timeout_ms} ms (ESC off the bus, wrong ESC index, or esc-sim not running)"
    )]
    Silent {
        motor: usize,
        esc_index: u8,
        tick: u64,
        timeout_ms: u128,
    },
}

/// The CAN side's error at `tick`, as the run reports it.
fn esc_link(tick: u64) -> impl Fn(CanSideError) -> ProcessError {
    move |error| ProcessError::EscLink {
        tick,
        source: Box::new(error),
    }
}

fn link_error(tick: u64) -> impl Fn(esc_bridge::link::LinkError) -> ProcessError {
    move |error| esc_link(tick)(error.into())
}

fn bridge_error(tick: u64) -> impl Fn(esc_bridge::bridge::BridgeError) -> ProcessError {
    move |error| esc_link(tick)(error.into())
}

fn bridge_config(setup: &EscSetup, can: &CanSetup) -> Result<BridgeConfig, ProcessError> {
    let node_id = NodeId::new(can.node_id).map_err(|source| {
        esc_link(0)(CanSideError::NodeId {
            node_id: can.node_id,
            source,
        })
    })?;
    let ticks = |ms: u64| ms * 1_000_000 / TICK_PERIOD_NS;
    Ok(BridgeConfig {
        node_id,
        esc_map: can.esc_map,
        scaling: setup.command_scaling(),
        command: match can.esc_command {
            EscCommandKind::Raw => EscCommand::Raw,
            EscCommandKind::Rpm => EscCommand::Rpm {
                max_speed_rad_s: setup.motor.max_speed_rad_s,
            },
        },
        restart_hint: esc_bridge::socketcan_bus::bus_off_hint(&can.interface),
        initial_speed_rad_s: setup.initial_speed_rad_s,
        stale_after_ticks: ticks(can.esc_stale_ms),
        offline_after_ticks: ticks(can.esc_offline_ms),
        limits: can.throttle,
    })
}

/// Where the bridge's answers come from.
enum Backend {
    /// The simulated ESC bank.
    Simulated(SimEscBank),
    /// DroneCAN ESCs on a CAN interface.
    Can {
        bridge: Box<CanEscBridge>,
        port: CanPort,
        interface: String,
        /// The realtime spool-up's ramp, µs of simulated time.
        spool_ramp_us: u64,
        /// When our node came on the bus, µs on the monotonic clock.
        node_up_us: u64,
    },
}

fn setup(shell: &Shell, run: &RunPlan, setup: EscSetup) -> Result<(Backend, Ports), ProcessError> {
    let backend = match &setup.can {
        None => Backend::Simulated(SimEscBank::from_setup(&setup)),
        Some(can) => {
            let config = bridge_config(&setup, can)?;
            let node_id = config.node_id;
            let bridge = Box::new(CanEscBridge::new(config));
            let node_up_us = monotonic_us();
            let mut port = CanPort::open(&can.interface, can.can_log.as_deref())
                .map_err(|e| esc_link(0)(e.into()))?;
            // Lockstep runs on the emulator alone, which speaks only when
            // commanded: there is nothing to listen to before tick 0.
            if run.mode == RunMode::Realtime {
                listen_before_arming(&mut port, can, node_id, run, node_up_us)?;
            }
            Backend::Can {
                bridge,
                port,
                interface: can.interface.clone(),
                spool_ramp_us: setup.spool_up().map_or(0, |timing| timing.ramp_us),
                node_up_us,
            }
        }
    };
    Ok((backend, ports(shell)?))
}

/// Before a realtime run: the bus census with our allocator on (unless
/// `--no-allocator`) and the pre-arm checks ([`esc_bridge::bring_up`]);
/// the run starts only on a bus they pass.
fn listen_before_arming(
    port: &mut CanPort,
    can: &CanSetup,
    node_id: NodeId,
    run: &RunPlan,
    node_up_us: u64,
) -> Result<(), ProcessError> {
    let failed = esc_link(0);
    let own = quadrig_node(node_id, "esc-bridge").map_err(|e| failed(CanSideError::OwnNode(e)))?;
    let allocator = match &can.allocation_table {
        Some(path) => {
            eprintln!(
                "esc-bridge: listening on {} before arming, allocator on (table {})",
                can.interface,
                path.display()
            );
            Some(AllocatorSetup {
                table: load_table(path).map_err(|e| failed(e.into()))?,
                path: path.clone(),
                discovery_us: DEFAULT_DISCOVERY_US,
            })
        }
        None => {
            eprintln!(
                "esc-bridge: listening on {} before arming, allocator off",
                can.interface
            );
            None
        }
    };
    let config = PreArmConfig {
        esc_map: can.esc_map,
        stale_ms: can.esc_stale_ms,
        wall_per_sim: run.period_ns as f64 / TICK_PERIOD_NS as f64,
    };
    let clock = move || monotonic_us().saturating_sub(node_up_us);
    let mut node = BusNode::new(port.bus(), clock, own, allocator);
    let found = bring_up(&mut node, &config, || {
        rig_ipc::signals::received().is_some()
    })
    .map_err(|e| failed(e.into()))?;
    let Some(found) = found else {
        let signal = rig_ipc::signals::received().unwrap_or(libc::SIGTERM);
        return Err(ProcessError::Signal { signal });
    };
    for note in &found.notes {
        eprintln!("esc-bridge: {note}");
    }
    for motor in &found.motors {
        eprintln!(
            "esc-bridge: motor {}: ESC index {} on node {} ({}), esc.Status at {:.0} Hz",
            motor.motor + 1,
            motor.esc_index,
            motor.node,
            motor.name.as_deref().unwrap_or("no GetNodeInfo answer"),
            motor.rate_hz
        );
    }
    if let Some(calibrated) = &can.calibrated_unique_ids {
        found
            .check_calibrated(calibrated)
            .map_err(|e| failed(e.into()))?;
    }
    eprintln!(
        "esc-bridge: pre-arm checks passed after {} ms",
        found.listened_us / 1000
    );
    Ok(())
}

fn tick_loop(
    shell: &Shell,
    run: &RunPlan,
    start: &RunControl,
    (backend, ports): &mut (Backend, Ports),
) -> Result<TimingReport, ProcessError> {
    match backend {
        Backend::Simulated(bank) => {
            let outcome = bridge_loop(shell, run, start, ports, |command| Ok(bank.update(command)));
            // Failsafe: the simulated motors spin down.
            bank.update(&MotorCommand::default());
            outcome
        }
        Backend::Can {
            bridge,
            port,
            interface,
            spool_ramp_us,
            node_up_us,
        } => {
            let bus = port.bus();
            // The one place the mode is looked at: the loop is built for it.
            // A panic, which the loop is written never to raise, still
            // leaves through the stop sequence before it unwinds further.
            let outcome = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
                arm(bus, bridge).and_then(|()| match run.mode {
                    RunMode::Lockstep => can_ticks(
                        shell,
                        run,
                        start,
                        &Lockstep::new(run, start),
                        ports,
                        bus,
                        bridge,
                    ),
                    RunMode::Realtime => spool(
                        shell,
                        bus,
                        bridge,
                        run,
                        start,
                        (*spool_ramp_us, *node_up_us),
                    )
                    .and_then(|()| {
                        can_ticks(
                            shell,
                            run,
                            start,
                            &Realtime::new(run, start),
                            ports,
                            bus,
                            bridge,
                        )
                    }),
                })
            }));
            stop_sequence(bus, bridge);
            // The stop's own receive-queue drops, for the summary below (the
            // run's counters went to the launcher with the last tick).
            bridge.rx_overflowed(bus.rx_overflow_frames());
            if let Some((path, error)) = port.finish_log() {
                // A log that lost frames is a warning, not a failure.
                eprintln!(
                    "esc-bridge: warning: --can-log {} is incomplete: {error}",
                    path.display()
                );
            }
            let outcome = match outcome {
                Ok(outcome) => outcome,
                Err(panic) => std::panic::resume_unwind(panic),
            };
            let stats = bridge.stats();
            eprintln!(
                "esc-bridge: CAN {interface}: {} frames sent, {} received, {} esc.Status, {} CRC errors, {} malformed, {} out of sequence, {} lost to receive-queue overflow, {} unexpected, {} standard-id, {} remote, {} error frames, {} CAN FD, {} allocation requests; {} esc.Status missed, {} send errors, {} stale ESC-ticks",
                stats.frames_sent,
                stats.frames_received,
                stats.status_received,
                stats.crc_errors,
                stats.malformed_frames,
                stats.out_of_sequence_frames,
                stats.rx_overflow_frames,
                stats.unexpected_frames,
                stats.standard_frames,
                stats.remote_frames,
                stats.error_frames,
                stats.fd_frames,
                stats.allocation_requests,
                stats.status_missed,
                stats.send_errors,
                stats.stale_ticks
            );
            outcome
        }
    }
}

/// Realtime: from rest to the scenario's initial rotor speed between the
/// start message and tick 0's release ([`esc_bridge::bridge::SPOOL_UP_US`]
/// later, as the launcher set it), checked one period before it. `ramp_us`
/// is the ramp in simulated time, `node_up_us` when our node came on the
/// bus (its NodeStatus uptime goes on counting from there).
fn spool(
    shell: &Shell,
    bus: &mut dyn CanBus,
    bridge: &mut CanEscBridge,
    run: &RunPlan,
    start: &RunControl,
    (ramp_us, node_up_us): (u64, u64),
) -> Result<(), ProcessError> {
    let wall_per_sim = run.period_ns as f64 / TICK_PERIOD_NS as f64;
    let scale = |sim_us: u64| (sim_us as f64 * wall_per_sim) as u64;
    let plan = SpoolUpPlan {
        start_us: monotonic_us(),
        ramp_us: scale(ramp_us),
        end_us: (start.start_monotonic_ns.saturating_sub(run.period_ns)) / 1000,
        node_up_us,
    };
    let periods = SpoolUpPeriods {
        command_us: run.period_ns / 1000,
        arming_us: scale(100_000),
        node_status_us: scale(1_000_000),
    };
    let tick_zero_us = start.start_monotonic_ns / 1000;
    bridge.set_uptime_at_tick_zero_s((tick_zero_us.saturating_sub(node_up_us) / 1_000_000) as u32);
    eprintln!(
        "esc-bridge: spooling up to {:.1} rad/s over {} ms before tick 0",
        bridge.config().initial_speed_rad_s,
        plan.ramp_us / 1000
    );
    // The launcher's Stop as well as a signal: a bridge that ignored it
    // would be killed after its grace, mid-spool-up.
    let mut stopped = None;
    let stop = || match shell.check_stop() {
        Ok(()) => false,
        Err(error) => {
            stopped = Some(error);
            true
        }
    };
    let speeds = esc_bridge::bring_up::spool_up(bus, bridge, monotonic_us, plan, periods, stop)
        .map_err(|e| esc_link(0)(e.into()))?;
    let Some(speeds) = speeds else {
        return Err(stopped.unwrap_or(ProcessError::Stopped));
    };
    eprintln!(
        "esc-bridge: spooled up: motors at {:.1}, {:.1}, {:.1}, {:.1} rad/s",
        speeds[0], speeds[1], speeds[2], speeds[3]
    );
    Ok(())
}

/// The bridge's ticks through CAN on `pacing`.
fn can_ticks<P: Pacing>(
    shell: &Shell,
    run: &RunPlan,
    start: &RunControl,
    pacing: &P,
    (commands, output, plant): &Ports,
    bus: &mut dyn CanBus,
    bridge: &mut CanEscBridge,
) -> Result<TimingReport, ProcessError> {
    relay_ticks(
        shell,
        run,
        start,
        pacing,
        ROLE,
        (commands, ProcessRole::Controller),
        (output, "ESC feedback"),
        plant,
        |command| answer(bus, bridge, pacing, shell.input_timeout(), command),
    )
}

/// The telemetry answering one command: the bus and the bridge core.
struct CanTelemetry<'a> {
    bus: &'a mut dyn CanBus,
    bridge: &'a mut CanEscBridge,
    tick: u64,
}

impl Telemetry for CanTelemetry<'_> {
    fn all_in(&self) -> bool {
        self.bridge.all_fresh()
    }

    fn receive(&mut self, wait: Duration) -> Result<bool, ProcessError> {
        let received = self
            .bus
            .receive(wait.min(RECEIVE_SLICE))
            .map_err(link_error(self.tick))?;
        if let Some(frame) = &received {
            self.bridge
                .accept(frame, self.tick, realtime::monotonic_now_ns() / 1000);
        }
        Ok(received.is_some())
    }

    fn missing(&self, waited: Duration) -> ProcessError {
        let (motor, esc_index) = self.bridge.first_not_fresh().unwrap_or((0, 0));
        esc_link(self.tick)(CanSideError::Silent {
            motor: motor + 1,
            esc_index,
            tick: self.tick,
            timeout_ms: waited.as_millis(),
        })
    }
}

/// One tick through CAN: send command k, collect telemetry (as the pacing
/// says: lockstep until every ESC answered, realtime what has arrived),
/// answer.
fn answer(
    bus: &mut dyn CanBus,
    bridge: &mut CanEscBridge,
    pacing: &impl Pacing,
    timeout: Duration,
    command: &MotorCommand,
) -> Result<EscFeedback, ProcessError> {
    let tick = command.stamp.tick;
    if let Some(signal) = rig_ipc::signals::received() {
        return Err(ProcessError::Signal { signal });
    }
    let frames = bridge.command_frames(command).map_err(bridge_error(tick))?;
    send_all(bus, bridge, &frames).map_err(link_error(tick))?;
    pacing.collect_telemetry(&mut CanTelemetry { bus, bridge, tick }, timeout)?;
    bridge.rx_overflowed(bus.rx_overflow_frames());
    for report in bridge.take_bus_news() {
        eprintln!("esc-bridge: warning: CAN controller at tick {tick}: {report}");
    }
    bridge.feedback(tick).map_err(bridge_error(tick))
}

/// Sends a batch in order; the first refused frame ends it.
fn send_all(
    bus: &mut dyn CanBus,
    bridge: &mut CanEscBridge,
    frames: &esc_bridge::bridge::FrameBatch,
) -> Result<(), esc_bridge::link::LinkError> {
    for frame in frames.iter() {
        if let Err(error) = bus.send(frame) {
            bridge.send_failed();
            return Err(error);
        }
        bridge.sent(1);
    }
    Ok(())
}

/// Arms the ESCs before the first command.
fn arm(bus: &mut dyn CanBus, bridge: &mut CanEscBridge) -> Result<(), ProcessError> {
    let frames = bridge.arm_frames().map_err(bridge_error(0))?;
    send_all(bus, bridge, &frames).map_err(link_error(0))
}

fn monotonic_us() -> u64 {
    realtime::monotonic_now_ns() / 1000
}

/// The stop sequence ([`esc_bridge::bring_up::stop_sequence`]), with what
/// it did on the log.
fn stop_sequence(bus: &mut dyn CanBus, bridge: &mut CanEscBridge) {
    eprintln!("esc-bridge: commanding zero for 300 ms, then disarming");
    let outcome = esc_bridge::bring_up::stop_sequence(bus, bridge, monotonic_us);
    if let Some(error) = outcome.encode_error {
        eprintln!("esc-bridge: error: cannot encode the stop sequence: {error}");
        return;
    }
    match outcome.first_refusal {
        None => eprintln!("esc-bridge: ESCs disarmed"),
        Some(error) => {
            eprintln!("esc-bridge: error: the stop sequence cannot be sent: {error}");
            eprintln!(
                "esc-bridge: error: {} steps of the stop sequence were refused by the bus; the ESCs' own command timeout is what stops them",
                outcome.refused
            );
        }
    }
}
