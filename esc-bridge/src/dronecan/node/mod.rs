//! Node services on top of the codec, sans-IO like it (transfers and time
//! in, messages out): dynamic node ID allocation, both sides
//! ([`allocator`], [`allocatee`]) and its table ([`table`]); our own node's
//! status, GetNodeInfo answer and conflict check ([`own`]); the bus census
//! ([`census`]).

pub mod allocatee;
pub mod allocator;
pub mod census;
pub mod own;
pub mod table;

pub use allocatee::Allocatee;
pub use allocator::{
    Allocator, AllocatorConfig, AllocatorEvent, AllocatorOutput, DEFAULT_DISCOVERY_US,
    MAX_ALLOCATED_NODE_ID,
};
pub use census::{Census, CensusReport, EscReport, NodeReport};
pub use own::{NodeIdConflict, OwnNode};
pub use table::{AllocationTable, HexBytes, HexId, TableError};

#[cfg(test)]
mod tests;
