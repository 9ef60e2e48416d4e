//! quadrig's wire contract.
//!
//! Everything that crosses a process boundary in the multi-process rig is
//! defined here, and the in-process loop (`rig sim`) passes exactly these
//! values between the cores in the same order, so the two modes cannot drift
//! apart. Messages are `#[repr(C)]`, `Copy`, fixed size (asserted at compile
//! time), carry the tick they belong to and the tick of the input they were
//! computed from, and name their units and frames in their field names.
//!
//! Frames: world is X forward, Y left, Z up (the paper's ground frame); body
//! is FLU (X forward, Y left, Z up). Angles are radians, roll/pitch/yaw are
//! the ZYX (yaw-pitch-roll) Euler angles of the body in the world frame.

#![warn(missing_docs)]

pub mod config;
pub mod control;
pub mod deck;
pub mod geometry;
pub mod msgs;
pub mod noise;

pub use config::InvalidField;
pub use control::*;
pub use deck::DeckState;
pub use msgs::*;
