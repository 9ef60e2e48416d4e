//! The process shell of the quadrig rig: the iceoryx2 node and services
//! every process opens the same way ([`ipc`]), real-time pacing and timing
//! statistics ([`realtime`]), the resolved run the launcher hands each
//! process ([`handover`]), the connected process and its bounded waits
//! ([`shell`]), its tick timing ([`tick_timing`]) and its life from start
//! to exit ([`process`]). The cores (plant, disturbance, controller, ESC)
//! never see any of this.

pub mod alloc;
pub mod handover;
pub mod ipc;
pub mod pacing;
pub mod process;
pub mod realtime;
pub mod shell;
pub mod tick_timing;
