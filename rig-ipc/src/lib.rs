//! Process shell support for the quadrig rig: the iceoryx2 node and
//! services every process opens the same way ([`ipc`]), real-time pacing
//! and timing statistics ([`realtime`]), and the allocation counter that
//! checks the tick loops allocate nothing ([`alloc`]). The cores (plant,
//! disturbance, controller, ESC) never see any of this.

#![warn(missing_docs)]

pub mod alloc;
pub mod ipc;
pub mod realtime;
