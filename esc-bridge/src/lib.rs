//! `esc-bridge`: the ESC side of the rig.
//!
//! - [`sim`]: the simulated ESC bank and the motor model all backends share
//!   (RawCommand scaling, first-order motors, whole-rpm feedback).
//! - [`dronecan`]: the DroneCAN (UAVCAN v0) codec, sans-IO: frames and bytes
//!   in, messages out.
//! - [`link`]: CAN I/O behind a small trait, an in-process loopback, and the
//!   `candump -L` log; [`socketcan_bus`] is the SocketCAN backend (the only
//!   module that touches the `socketcan` crate).
//! - [`bridge`]: the CAN bridge core (motor commands → RawCommand,
//!   esc.Status → [`rig_msgs::EscFeedback`]).
//! - [`emulator`]: `esc-sim`'s core, N emulated DroneCAN ESC nodes.
//! - [`bus_node`]: our node on a bus for the bench tools (NodeStatus,
//!   GetNodeInfo, the allocation server) around the node services.
//! - [`bring_up`]: the bridge's listening before a realtime run on CAN
//!   ESCs: census, allocation, pre-arm checks.
//! - [`can_error`]: SocketCAN's controller error frames, decoded.
//! - [`calibration`]: ESCs' fitted throttle → speed curves, and their file.
//! - [`busload`]: bit times per frame and bus load of a frame log.
//! - [`motor_drive`]: the bench tools' throttle plans (motor test,
//!   calibration): arming, limits, the stop sequence, what the ESCs said.
//! - [`setup`]: the resolved configuration the `esc-bridge` process gets.
//! - [`state_file`]: the small files kept between runs, written whole.

#![warn(missing_docs)]

pub mod bridge;
pub mod bring_up;
pub mod bus_node;
pub mod busload;
pub mod calibration;
pub mod can_error;
pub mod can_port;
pub mod dronecan;
pub mod emulator;
pub mod link;
pub mod motor_drive;
pub mod setup;
pub mod sim;
pub mod socketcan_bus;
pub mod state_file;

pub use sim::{
    MotorParams, RAW_COMMAND_MAX, SimEscBank, raw_to_speed, rpm_to_speed, speed_to_raw,
    speed_to_rpm,
};
