//! The frames one tick sends, in order, without allocating.

use crate::dronecan::CanFrame;

use super::BridgeError;

/// Up to this many frames leave the bridge in one tick (a 20-slot
/// RawCommand takes 6 frames, a 20-slot RPMCommand 7; NodeStatus,
/// SafetyState, ArmingStatus 1 each).
pub const MAX_FRAMES_PER_TICK: usize = 12;

/// The frames of one tick, in send order.
#[derive(Clone, Copy, Debug)]
pub struct FrameBatch {
    frames: [Option<CanFrame>; MAX_FRAMES_PER_TICK],
    len: usize,
}

impl Default for FrameBatch {
    fn default() -> Self {
        Self {
            frames: [None; MAX_FRAMES_PER_TICK],
            len: 0,
        }
    }
}

impl FrameBatch {
    pub(super) fn push_all(&mut self, frames: &[CanFrame]) -> Result<(), BridgeError> {
        if self.len + frames.len() > MAX_FRAMES_PER_TICK {
            return Err(BridgeError::Encode {
                what: "the tick's frames",
                detail: format!("more than {MAX_FRAMES_PER_TICK} frames"),
            });
        }
        for frame in frames {
            self.frames[self.len] = Some(*frame);
            self.len += 1;
        }
        Ok(())
    }

    /// The frames, in send order.
    pub fn iter(&self) -> impl Iterator<Item = &CanFrame> {
        self.frames[..self.len].iter().flatten()
    }

    /// Number of frames.
    pub fn len(&self) -> usize {
        self.len
    }

    /// True when the tick sends nothing.
    pub fn is_empty(&self) -> bool {
        self.len == 0
    }
}
