//! The tick chain over iceoryx2: the rig's services and inboxes (rig-ipc),
//! with the same yield-poll budget before blocking on the inbox.

use std::time::{Duration, Instant};

use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::ZeroCopySend;
use rig_ipc::ipc::{self, CHAIN_BUFFER, Inbox, RigNode, Transport, Waker};
use rig_msgs::{
    Disturbance, EscFeedback, Health, MotorCommand, PlantState, ProcessRole, ProcessState, Stamp,
    Stamped, services,
};

use super::{ChainArgs, ChainError, Role, TIMEOUT, report};

struct Iox {
    node: RigNode,
    inbox: Inbox,
    spin: Duration,
}

impl Iox {
    fn wait_for<T: core::fmt::Debug + ZeroCopySend + Copy + Stamped + 'static>(
        &self,
        subscriber: &Subscriber<Transport, T, ()>,
        tick: u64,
    ) -> Result<T, ChainError> {
        let started = Instant::now();
        loop {
            while let Some(sample) = ipc::receive(subscriber, "input")? {
                if sample.stamp().tick == tick {
                    return Ok(sample);
                }
            }
            let elapsed = started.elapsed();
            if elapsed > TIMEOUT {
                return Err(ChainError::NoInput {
                    tick,
                    timeout: TIMEOUT,
                });
            }
            if elapsed < self.spin {
                std::thread::yield_now();
            } else {
                self.inbox.wait(Duration::from_millis(10))?;
            }
        }
    }
}

/// Plays `args.role` over iceoryx2.
pub(super) fn role(args: &ChainArgs) -> Result<(), ChainError> {
    let rig_id = format!("bench{}", args.id);
    let role = match args.role {
        Role::Plant => ProcessRole::Plant,
        Role::Disturbance => ProcessRole::Disturbance,
        Role::Controller => ProcessRole::Controller,
        Role::Esc => ProcessRole::EscBridge,
    };
    let node = RigNode::new(&rig_id, role)?;
    let inbox = node.inbox(role)?;
    let iox = Iox {
        node,
        inbox,
        spin: Duration::from_micros(args.spin_us),
    };
    let node = &iox.node;
    match args.role {
        Role::Plant => {
            let states: Publisher<Transport, PlantState, ()> =
                node.publisher(services::PLANT_STATE)?;
            let disturbances: Subscriber<Transport, Disturbance, ()> =
                node.subscriber(services::DISTURBANCE, CHAIN_BUFFER)?;
            let feedbacks: Subscriber<Transport, EscFeedback, ()> =
                node.subscriber(services::ESC_FEEDBACK, CHAIN_BUFFER)?;
            let ready: Subscriber<Transport, Health, ()> =
                node.subscriber(services::HEALTH, CHAIN_BUFFER)?;
            let wakers: Vec<Waker> = [ProcessRole::Disturbance, ProcessRole::Controller]
                .iter()
                .map(|role| node.waker(*role))
                .collect::<Result<_, _>>()?;
            // Start barrier: the three others have their ports open.
            let deadline = Instant::now() + TIMEOUT;
            let mut seen = 0;
            while seen < 3 {
                while ipc::receive(&ready, "ready")?.is_some() {
                    seen += 1;
                }
                if Instant::now() > deadline {
                    return Err(ChainError::PeersNotReady { seen });
                }
                iox.inbox.wait(Duration::from_millis(5))?;
            }
            let started = Instant::now();
            for tick in 0..args.ticks {
                let state = PlantState {
                    stamp: Stamp::new(tick, tick),
                    ..Default::default()
                };
                ipc::send(&states, state, "state")?;
                for waker in &wakers {
                    waker.wake()?;
                }
                iox.wait_for(&disturbances, tick)?;
                iox.wait_for(&feedbacks, tick)?;
            }
            report(args.ticks, started);
        }
        Role::Disturbance | Role::Controller => {
            let states: Subscriber<Transport, PlantState, ()> =
                node.subscriber(services::PLANT_STATE, CHAIN_BUFFER)?;
            let (next, waker) = if args.role == Role::Disturbance {
                (services::DISTURBANCE, node.waker(ProcessRole::Plant)?)
            } else {
                (services::MOTOR_COMMAND, node.waker(ProcessRole::EscBridge)?)
            };
            let disturbance_out: Option<Publisher<Transport, Disturbance, ()>> = (args.role
                == Role::Disturbance)
                .then(|| node.publisher(next))
                .transpose()?;
            let command_out: Option<Publisher<Transport, MotorCommand, ()>> = (args.role
                == Role::Controller)
                .then(|| node.publisher(next))
                .transpose()?;
            announce_ready(node, ProcessRole::Plant)?;
            for tick in 0..args.ticks {
                iox.wait_for(&states, tick)?;
                let stamp = Stamp::new(tick, tick);
                if let Some(publisher) = &disturbance_out {
                    ipc::send(
                        publisher,
                        Disturbance {
                            stamp,
                            ..Default::default()
                        },
                        "disturbance",
                    )?;
                }
                if let Some(publisher) = &command_out {
                    ipc::send(
                        publisher,
                        MotorCommand {
                            stamp,
                            ..Default::default()
                        },
                        "command",
                    )?;
                }
                waker.wake()?;
            }
        }
        Role::Esc => {
            let commands: Subscriber<Transport, MotorCommand, ()> =
                node.subscriber(services::MOTOR_COMMAND, CHAIN_BUFFER)?;
            let feedbacks: Publisher<Transport, EscFeedback, ()> =
                node.publisher(services::ESC_FEEDBACK)?;
            let waker = node.waker(ProcessRole::Plant)?;
            announce_ready(node, ProcessRole::Plant)?;
            for tick in 0..args.ticks {
                iox.wait_for(&commands, tick)?;
                let stamp = Stamp::new(tick, tick);
                ipc::send(
                    &feedbacks,
                    EscFeedback {
                        stamp,
                        ..Default::default()
                    },
                    "feedback",
                )?;
                waker.wake()?;
            }
        }
    }
    Ok(())
}

fn announce_ready(node: &RigNode, plant: ProcessRole) -> Result<(), ChainError> {
    let health: Publisher<Transport, Health, ()> = node.publisher(services::HEALTH)?;
    // The plant's subscriber must exist before the sample is sent.
    std::thread::sleep(Duration::from_millis(200));
    let ready = Health {
        state: ProcessState::Ready as u32,
        ..Default::default()
    };
    ipc::send(&health, ready, "ready")?;
    node.waker(plant)?.wake()?;
    Ok(())
}
