//! Process shell support for the quadrig rig: the iceoryx2 node and
//! services every process opens the same way ([`ipc`]), and real-time
//! pacing and timing statistics ([`realtime`]). The cores (plant,
//! disturbance, controller, ESC) never see any of this.

pub mod alloc;
pub mod ipc;
pub mod realtime;
