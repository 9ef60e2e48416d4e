//! [`LatencyHistogram`]: nanosecond durations in fixed 1 µs bins up to
//! 10 ms, allocated once, so that recording a duration inside the tick loop
//! never allocates; and its [`LatencySummary`] (p50/p99/p99.9/max/mean in
//! µs), the form the run summary reports.

use std::fmt;

use serde::{Deserialize, Serialize};

/// Nanoseconds per microsecond (the histogram's bin width).
const NS_PER_US: u64 = 1_000;
/// Number of 1 µs bins: the histogram resolves values up to 10 ms.
const BIN_COUNT: usize = 10_000;

/// Histogram of nanosecond durations at 1 µs resolution up to 10 ms, plus an
/// overflow bin, the exact maximum, count and sum.
///
/// Bin `i` (0 ≤ i < 10 000) holds values in `(i µs, (i+1) µs]` — bin 0 also
/// holds 0 — so a value that is an exact multiple of 1 µs is the upper edge of
/// its own bin. Values above 10 ms go to the overflow bin.
///
/// All storage is allocated once in [`LatencyHistogram::new`]; [`record`],
/// [`merge`], [`percentile_ns`], [`summary`] and [`clear`] neither allocate
/// nor panic, so it can be used inside the tick loop.
///
/// [`record`]: LatencyHistogram::record
/// [`merge`]: LatencyHistogram::merge
/// [`percentile_ns`]: LatencyHistogram::percentile_ns
/// [`summary`]: LatencyHistogram::summary
/// [`clear`]: LatencyHistogram::clear
#[derive(Clone)]
pub struct LatencyHistogram {
    bins: Box<[u64]>,
    overflow: u64,
    count: u64,
    sum_ns: u128,
    max_ns: u64,
}

impl Default for LatencyHistogram {
    fn default() -> Self {
        Self::new()
    }
}

impl fmt::Debug for LatencyHistogram {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.debug_struct("LatencyHistogram")
            .field("count", &self.count)
            .field("overflow", &self.overflow)
            .field("max_ns", &self.max_ns)
            .field("sum_ns", &self.sum_ns)
            .finish_non_exhaustive()
    }
}

impl LatencyHistogram {
    /// An empty histogram (allocates its 10 000 bins, once).
    pub fn new() -> Self {
        Self {
            bins: vec![0; BIN_COUNT].into_boxed_slice(),
            overflow: 0,
            count: 0,
            sum_ns: 0,
            max_ns: 0,
        }
    }

    /// Records one duration (ns). No allocation, no panic.
    pub fn record(&mut self, value_ns: u64) {
        // (i µs, (i+1) µs] → bin i; 0 → bin 0.
        let index = usize::try_from(value_ns.saturating_sub(1) / NS_PER_US).unwrap_or(usize::MAX);
        match self.bins.get_mut(index) {
            Some(bin) => *bin = bin.saturating_add(1),
            None => self.overflow = self.overflow.saturating_add(1),
        }
        self.count = self.count.saturating_add(1);
        self.sum_ns = self.sum_ns.saturating_add(u128::from(value_ns));
        self.max_ns = self.max_ns.max(value_ns);
    }

    /// Adds every sample of `other` to `self`.
    pub fn merge(&mut self, other: &Self) {
        for (mine, theirs) in self.bins.iter_mut().zip(other.bins.iter()) {
            *mine = mine.saturating_add(*theirs);
        }
        self.overflow = self.overflow.saturating_add(other.overflow);
        self.count = self.count.saturating_add(other.count);
        self.sum_ns = self.sum_ns.saturating_add(other.sum_ns);
        self.max_ns = self.max_ns.max(other.max_ns);
    }

    /// Forgets every sample, keeping the storage.
    pub fn clear(&mut self) {
        self.bins.fill(0);
        self.overflow = 0;
        self.count = 0;
        self.sum_ns = 0;
        self.max_ns = 0;
    }

    /// Number of recorded samples.
    pub fn count(&self) -> u64 {
        self.count
    }

    /// Number of samples above 10 ms (the overflow bin).
    pub fn overflow_count(&self) -> u64 {
        self.overflow
    }

    /// Largest recorded value (ns), exact; 0 when empty.
    pub fn max_ns(&self) -> u64 {
        self.max_ns
    }

    /// Sum of all recorded values (ns), exact.
    pub fn sum_ns(&self) -> u128 {
        self.sum_ns
    }

    /// Mean of the recorded values (ns), exact up to `f64` rounding; 0 when
    /// empty.
    pub fn mean_ns(&self) -> f64 {
        if self.count == 0 {
            0.0
        } else {
            self.sum_ns as f64 / self.count as f64
        }
    }

    /// The `p`-quantile (`p` in `[0, 1]`, clamped; NaN counts as 0), in ns.
    ///
    /// Nearest-rank definition: the value of the `⌈p·count⌉`-th smallest
    /// sample (at least the 1st), reported as the upper edge of its 1 µs bin
    /// but never more than the exact maximum — an upper bound on the true
    /// quantile that is at most 1 µs too high. A quantile that falls in the
    /// overflow bin (> 10 ms) reports the exact maximum. 0 when empty.
    pub fn percentile_ns(&self, p: f64) -> u64 {
        if self.count == 0 {
            return 0;
        }
        let rank = nearest_rank(p, self.count);
        let mut seen: u64 = 0;
        for (index, &n) in self.bins.iter().enumerate() {
            seen = seen.saturating_add(n);
            if seen >= rank {
                let upper_edge_ns = (index as u64 + 1) * NS_PER_US;
                return upper_edge_ns.min(self.max_ns);
            }
        }
        self.max_ns
    }

    /// p50/p99/p99.9/max/mean in microseconds and the sample count; all
    /// zeros (never NaN) when empty.
    pub fn summary(&self) -> LatencySummary {
        let us = |ns: u64| ns as f64 / NS_PER_US as f64;
        LatencySummary {
            count: self.count,
            p50_us: us(self.percentile_ns(0.5)),
            p99_us: us(self.percentile_ns(0.99)),
            p999_us: us(self.percentile_ns(0.999)),
            max_us: us(self.max_ns),
            mean_us: self.mean_ns() / NS_PER_US as f64,
        }
    }
}

/// `⌈p·count⌉` clamped to `1..=count`, tolerant of `p·count` landing a hair
/// above an integer through floating-point rounding (e.g. 0.07 × 100).
fn nearest_rank(p: f64, count: u64) -> u64 {
    let p = if p.is_nan() { 0.0 } else { p.clamp(0.0, 1.0) };
    let exact = p * count as f64;
    let rounded = exact.round();
    let rank = if (exact - rounded).abs() <= 1e-9 * rounded.max(1.0) {
        rounded
    } else {
        exact.ceil()
    };
    // `as` from f64 saturates; the clamp keeps the rank a real sample.
    (rank as u64).clamp(1, count)
}

/// Summary of a [`LatencyHistogram`], in microseconds.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct LatencySummary {
    /// Number of samples.
    pub count: u64,
    /// Median (µs), see [`LatencyHistogram::percentile_ns`].
    pub p50_us: f64,
    /// 99th percentile (µs).
    pub p99_us: f64,
    /// 99.9th percentile (µs).
    pub p999_us: f64,
    /// Exact maximum (µs).
    pub max_us: f64,
    /// Exact mean (µs).
    pub mean_us: f64,
}

#[cfg(test)]
mod tests {
    use super::*;

    const US: u64 = 1_000;
    const MS: u64 = 1_000_000;

    fn uniform_1_to_1000_us() -> LatencyHistogram {
        let mut h = LatencyHistogram::new();
        for us in 1..=1000 {
            h.record(us * US);
        }
        h
    }

    #[test]
    fn uniform_percentiles_land_on_bin_edges() {
        let h = uniform_1_to_1000_us();
        assert_eq!(h.count(), 1000);
        assert_eq!(h.percentile_ns(0.5), 500 * US);
        assert_eq!(h.percentile_ns(0.99), 990 * US);
        assert_eq!(h.percentile_ns(0.999), 999 * US);
        assert_eq!(h.percentile_ns(1.0), 1000 * US);
        assert_eq!(h.percentile_ns(0.0), US, "p0 is the smallest sample");
        assert_eq!(h.max_ns(), 1000 * US);
        assert_eq!(h.sum_ns(), 500_500 * u128::from(US));
        let s = h.summary();
        assert_eq!(
            s,
            LatencySummary {
                count: 1000,
                p50_us: 500.0,
                p99_us: 990.0,
                p999_us: 999.0,
                max_us: 1000.0,
                mean_us: 500.5,
            }
        );
    }

    #[test]
    fn bins_are_upper_closed_microseconds() {
        // 1001..=2000 ns share the bin whose upper edge is 2 µs.
        let mut h = LatencyHistogram::new();
        h.record(1_001);
        h.record(2_000);
        h.record(2_001);
        assert_eq!(h.percentile_ns(1.0 / 3.0), 2_000);
        assert_eq!(h.percentile_ns(2.0 / 3.0), 2_000);
        // The top bin's edge (3 µs) is clamped to the exact maximum.
        assert_eq!(h.percentile_ns(1.0), 2_001);
    }

    #[test]
    fn percentile_never_exceeds_max() {
        let mut h = LatencyHistogram::new();
        h.record(500_300);
        assert_eq!(h.percentile_ns(0.5), 500_300);
        let mut zeros = LatencyHistogram::new();
        zeros.record(0);
        zeros.record(0);
        assert_eq!(zeros.percentile_ns(0.99), 0);
    }

    #[test]
    fn nearest_rank_survives_float_noise() {
        // 0.07 × 100 = 7.000000000000001 in f64; the rank must be 7, not 8.
        let mut h = LatencyHistogram::new();
        for us in 1..=100 {
            h.record(us * US);
        }
        assert_eq!(h.percentile_ns(0.07), 7 * US);
        assert_eq!(h.percentile_ns(0.071), 8 * US);
    }

    #[test]
    fn out_of_range_p_is_clamped() {
        let h = uniform_1_to_1000_us();
        assert_eq!(h.percentile_ns(-1.0), US);
        assert_eq!(h.percentile_ns(f64::NAN), US);
        assert_eq!(h.percentile_ns(7.0), 1000 * US);
    }

    #[test]
    fn overflow_bin_reports_exact_max() {
        let mut h = LatencyHistogram::new();
        h.record(10 * MS); // last regular bin
        h.record(10 * MS + 1); // overflow
        h.record(50 * MS); // overflow
        assert_eq!(h.overflow_count(), 2);
        assert_eq!(h.percentile_ns(1.0 / 3.0), 10 * MS);
        assert_eq!(h.percentile_ns(0.5), 50 * MS);
        assert_eq!(h.percentile_ns(0.99), 50 * MS);
        assert_eq!(h.summary().max_us, 50_000.0);
    }

    #[test]
    fn extreme_values_do_not_panic_and_sum_exactly() {
        let mut h = LatencyHistogram::new();
        h.record(u64::MAX);
        h.record(u64::MAX);
        h.record(0);
        assert_eq!(h.sum_ns(), 2 * u128::from(u64::MAX));
        assert_eq!(h.max_ns(), u64::MAX);
        assert_eq!(h.overflow_count(), 2);
        // 0 sits in bin 0, reported as its upper edge (1 µs ≤ max).
        assert_eq!(h.percentile_ns(0.0), US);
        assert_eq!(h.percentile_ns(0.5), u64::MAX);
        assert!(h.summary().mean_us.is_finite());
    }

    #[test]
    fn merge_equals_recording_everything_in_one() {
        let mut low = LatencyHistogram::new();
        let mut high = LatencyHistogram::new();
        for us in 1..=500 {
            low.record(us * US);
        }
        for us in 501..=1000 {
            high.record(us * US);
        }
        high.record(20 * MS);
        let mut all = uniform_1_to_1000_us();
        all.record(20 * MS);
        low.merge(&high);
        assert_eq!(low.summary(), all.summary());
        assert_eq!(low.count(), 1001);
        assert_eq!(low.overflow_count(), 1);
        assert_eq!(low.max_ns(), 20 * MS);
        assert_eq!(low.sum_ns(), all.sum_ns());
        for p in [0.1, 0.25, 0.5, 0.9, 0.99, 0.999, 1.0] {
            assert_eq!(low.percentile_ns(p), all.percentile_ns(p), "p = {p}");
        }
    }

    #[test]
    fn empty_and_cleared_summaries_are_zero() {
        let zero = LatencySummary {
            count: 0,
            p50_us: 0.0,
            p99_us: 0.0,
            p999_us: 0.0,
            max_us: 0.0,
            mean_us: 0.0,
        };
        let mut h = LatencyHistogram::new();
        assert_eq!(h.summary(), zero);
        assert_eq!(h.percentile_ns(0.5), 0);
        h.record(3 * MS);
        h.record(30 * MS);
        h.clear();
        assert_eq!(h.summary(), zero);
        assert_eq!(h.overflow_count(), 0);
    }
}
