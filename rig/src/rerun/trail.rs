//! The trajectory trail: the recent path, actual and reference, sent as
//! line strips. Each strip is sent whole, so it is bounded to a window of
//! the past and cut at most once a second (and at the end of the run),
//! whatever the batching: the recording is the same in lockstep and
//! realtime.

use std::collections::VecDeque;

/// The trajectory lines keep one point per this many ticks (50 Hz).
pub const TRAJECTORY_EVERY_TICKS: u64 = 20;

/// The trajectory lines show this much of the past (30 s): each strip is
/// sent whole, so an unbounded one would grow the recording quadratically.
pub const TRAIL_WINDOW_TICKS: u64 = 30_000;

/// A trajectory strip goes out at most once per this many ticks (1 s), in
/// lockstep and realtime alike.
pub const TRAIL_EVERY_TICKS: i64 = 1000;

/// One line strip of the trail, at the tick it was cut.
pub(super) struct TrailStrip {
    pub(super) tick: i64,
    pub(super) sim_time_ns: i64,
    pub(super) actual: Vec<[f32; 3]>,
    pub(super) reference: Vec<[f32; 3]>,
}

/// The recent path, actual and reference, cut into a strip at every
/// [`TRAIL_EVERY_TICKS`]-th tick and at the end of the run: pure, and
/// independent of how the ticks were batched.
#[derive(Default)]
pub(super) struct Trail {
    actual: VecDeque<[f32; 3]>,
    reference: VecDeque<[f32; 3]>,
    /// (tick, sim time ns) of the newest tick seen, and whether a strip was
    /// cut there.
    newest: Option<(i64, i64)>,
    cut_at_newest: bool,
}

impl Trail {
    const POINTS: usize = (TRAIL_WINDOW_TICKS / TRAJECTORY_EVERY_TICKS) as usize;

    /// Adds a tick; returns the strip cut at it, if it is a strip tick.
    pub(super) fn push(
        &mut self,
        tick: i64,
        sim_time_ns: i64,
        actual: [f32; 3],
        reference: [f32; 3],
    ) -> Option<TrailStrip> {
        self.newest = Some((tick, sim_time_ns));
        self.cut_at_newest = false;
        if (tick as u64).is_multiple_of(TRAJECTORY_EVERY_TICKS) {
            if self.actual.len() == Self::POINTS {
                self.actual.pop_front();
                self.reference.pop_front();
            }
            self.actual.push_back(actual);
            self.reference.push_back(reference);
        }
        if (tick + 1).rem_euclid(TRAIL_EVERY_TICKS) == 0 {
            self.cut()
        } else {
            None
        }
    }

    /// The strip at the end of the run, unless one was cut at its last tick.
    pub(super) fn last(&mut self) -> Option<TrailStrip> {
        if self.cut_at_newest { None } else { self.cut() }
    }

    fn cut(&mut self) -> Option<TrailStrip> {
        let (tick, sim_time_ns) = self.newest?;
        self.cut_at_newest = true;
        Some(TrailStrip {
            tick,
            sim_time_ns,
            actual: self.actual.iter().copied().collect(),
            reference: self.reference.iter().copied().collect(),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_trail_is_bounded_and_cut_once_a_second_and_at_the_end() {
        let mut trail = Trail::default();
        assert!(trail.last().is_none(), "nothing seen, nothing to send");
        let mut cut = Vec::new();
        for tick in 0..95_500i64 {
            if let Some(strip) = trail.push(tick, tick * 1_000_000, [tick as f32; 3], [0.0; 3]) {
                assert!(strip.actual.len() <= Trail::POINTS);
                assert_eq!(strip.actual.len(), strip.reference.len());
                cut.push(strip.tick);
            }
        }
        assert_eq!(trail.actual.len(), Trail::POINTS);
        assert_eq!(trail.actual.back(), Some(&[95_480.0; 3]), "newest kept");
        assert_eq!(cut.first(), Some(&999));
        assert_eq!(cut.len(), 95);
        assert!(
            cut.windows(2).all(|pair| pair[1] - pair[0] == 1000),
            "{cut:?}"
        );
        // The run ends 500 ticks after the last strip: one more, once.
        let last = trail.last().unwrap();
        assert_eq!((last.tick, last.sim_time_ns), (95_499, 95_499_000_000));
        assert!(trail.last().is_none());
        // A run that ends on a strip tick gets no second strip there.
        let mut trail = Trail::default();
        for tick in 0..2000 {
            trail.push(tick, tick, [0.0; 3], [0.0; 3]);
        }
        assert!(trail.last().is_none());
    }
}
