//! The process shell of the quadrig rig: the iceoryx2 node and services
//! every process opens the same way ([`ipc`]), real-time pacing and timing
//! statistics ([`realtime`]), the resolved run the launcher hands each
//! process ([`handover`]), the connected process and its bounded waits
//! ([`shell`]), stop signals caught for an orderly way out ([`signals`]),
//! its tick timing ([`tick_timing`]) and its life from start
//! to exit ([`process`]), how its ticks are paced ([`pacing`]), and the
//! allocation counter that checks the tick loops allocate nothing
//! ([`alloc`]). The cores (plant, disturbance, controller, ESC) never see
//! any of this.

#![warn(missing_docs)]

pub mod alloc;
pub mod handover;
pub mod ipc;
pub mod pacing;
pub mod process;
pub mod realtime;
pub mod shell;
pub mod signals;
pub mod tick_timing;
