//! Seeded random sources shared by every crate that draws noise: stream
//! seeding, uniform and Gaussian draws.
//!
//! Reproducibility is a contract of the rig (same scenario and seed →
//! bit-identical telemetry, and every controller is compared on the same
//! disturbance), so everything between the ChaCha8 keystream and the sample is
//! written here rather than taken from `rand`/`rand_distr`, whose algorithms
//! may change between releases:
//!
//! - **Stream seeding.** Each random source (a disturbance event, a
//!   turbulence axis, the deck phases, the sensor model) has its own ChaCha8
//!   generator keyed from `(scenario seed, subsystem tag, source index)`:
//!   `key = splitmix64(splitmix64(seed ^ tag) ^ index)`, and the 32-byte
//!   ChaCha seed is four successive outputs of a SplitMix64 generator whose
//!   state starts at `key`, little-endian. Sources never share a stream, so
//!   adding one leaves every other stream unchanged.
//! - **Uniform.** `(u64 >> 11) as f64 · 2⁻⁵³`, uniform on [0, 1) with 53 bits.
//! - **Gaussian.** Box–Muller: `r = sqrt(−2·ln(1 − u1))`, angle `2π·u2`; both
//!   `r·cos` and `r·sin` are used (the second is kept for the next draw).
//!   `1 − u1` lies in (0, 1], so the logarithm never sees zero.
//!
//! Bit-identical output needs the same ChaCha8 keystream (a fixed cipher)
//! and the same `ln`/`sin`/`cos`/`sqrt`; `sqrt` is IEEE-exact, the others
//! come from the platform's libm, so runs are bit-identical on one platform.

use rand_chacha::ChaCha8Rng;
use rand_core::{RngCore, SeedableRng};

/// Subsystem tags mixed into stream seeds: the ASCII bytes of a short name,
/// little-endian, so the values are self-describing and never change.
pub mod tags {
    /// `disturbance.events[index]`.
    pub const DISTURBANCE_EVENT: u64 = u64::from_le_bytes(*b"dp.event");
    /// Turbulence, index = world axis (hover) or u/v/w (Dryden).
    pub const TURBULENCE: u64 = u64::from_le_bytes(*b"dp.turbl");
    /// Deck motion phases (index 0).
    pub const DECK: u64 = u64::from_le_bytes(*b"dp.deck_");
    /// Plant sensor model (index 0).
    pub const SENSORS: u64 = u64::from_le_bytes(*b"pl.senso");
}

/// SplitMix64 finaliser (Steele, Lea, Flood 2014; the constants of
/// `java.util.SplittableRandom`): a bijective avalanche mix of 64 bits.
pub fn splitmix64(value: u64) -> u64 {
    let mut z = value.wrapping_add(0x9E37_79B9_7F4A_7C15);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// The SplitMix64 sequence seeded with `self.0` — outputs
/// `splitmix64(seed)`, `splitmix64(seed + γ)`, … — for deterministic test
/// and tool data where a keyed ChaCha stream is not needed.
#[derive(Clone, Debug)]
pub struct SplitMix64(pub u64);

impl SplitMix64 {
    /// The next output: `splitmix64` of the state, then the state advances by
    /// the golden-ratio increment γ = 0x9E37_79B9_7F4A_7C15.
    pub fn next_u64(&mut self) -> u64 {
        let out = splitmix64(self.0);
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        out
    }

    /// Uniform enough in `0..bound` for test data (modulo bias aside).
    pub fn below(&mut self, bound: u64) -> u64 {
        self.next_u64() % bound
    }

    /// True with probability `percent` %.
    pub fn chance(&mut self, percent: u64) -> bool {
        self.below(100) < percent
    }
}

/// The ChaCha8 generator of one source, keyed as described in the module docs.
pub fn stream_rng(scenario_seed: u64, tag: u64, index: u64) -> ChaCha8Rng {
    let key = splitmix64(splitmix64(scenario_seed ^ tag) ^ index);
    let mut seed = [0_u8; 32];
    let mut state = key;
    for chunk in seed.chunks_exact_mut(8) {
        // SplitMix64 generator step: advance the state by the golden-ratio
        // increment, output its finalised value.
        chunk.copy_from_slice(&splitmix64(state).to_le_bytes());
        state = state.wrapping_add(0x9E37_79B9_7F4A_7C15);
    }
    ChaCha8Rng::from_seed(seed)
}

/// Uniform on [0, 1) from the top 53 bits of a `u64`.
pub fn unit_interval(bits: u64) -> f64 {
    const TWO_POW_MINUS_53: f64 = 1.0 / (1_u64 << 53) as f64;
    (bits >> 11) as f64 * TWO_POW_MINUS_53
}

/// Standard normal draws from one ChaCha8 stream, by Box–Muller.
#[derive(Clone, Debug)]
pub struct GaussianSource {
    rng: ChaCha8Rng,
    /// The sine half of the last Box–Muller pair, not yet returned.
    spare: Option<f64>,
}

impl GaussianSource {
    /// Draws from `rng` (normally a [`stream_rng`]), starting with no spare.
    pub fn new(rng: ChaCha8Rng) -> Self {
        Self { rng, spare: None }
    }

    /// One N(0, 1) sample.
    pub fn standard_normal(&mut self) -> f64 {
        if let Some(spare) = self.spare.take() {
            return spare;
        }
        // 1 − u lies in (0, 1]: ln never sees 0, and radius is finite (≤ 8.6).
        let radius_source = 1.0 - unit_interval(self.rng.next_u64());
        let angle_rad = std::f64::consts::TAU * unit_interval(self.rng.next_u64());
        let radius = (-2.0 * radius_source.ln()).sqrt();
        self.spare = Some(radius * angle_rad.sin());
        radius * angle_rad.cos()
    }
}

/// Sample mean, (biased) variance and lag-1 autocorrelation of a series;
/// what the statistical tests of every random model check.
pub fn mean_variance_lag1(samples: &[f64]) -> (f64, f64, f64) {
    let count = samples.len() as f64;
    let mean = samples.iter().sum::<f64>() / count;
    let variance = samples.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / count;
    let lag1 = samples
        .windows(2)
        .map(|pair| (pair[0] - mean) * (pair[1] - mean))
        .sum::<f64>()
        / (count - 1.0)
        / variance;
    (mean, variance, lag1)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn splitmix64_matches_reference_values() {
        // Reference: the first outputs of SplitMix64 seeded with 0 are
        // 0xE220A8397B1DCDAF, 0x6E789E6AA1B965F4 (Vigna's splitmix64.c).
        assert_eq!(splitmix64(0), 0xE220_A839_7B1D_CDAF);
        assert_eq!(splitmix64(0x9E37_79B9_7F4A_7C15), 0x6E78_9E6A_A1B9_65F4);
    }

    #[test]
    fn unit_interval_covers_zero_to_just_below_one() {
        assert_eq!(unit_interval(0), 0.0);
        assert_eq!(unit_interval(u64::MAX), 1.0 - f64::EPSILON / 2.0);
        assert_eq!(unit_interval(1 << 63), 0.5);
    }

    #[test]
    fn gaussian_has_unit_variance_and_zero_mean() {
        // 400 000 independent samples: the standard error of the mean is
        // 1/sqrt(N) = 0.0016 and of the variance sqrt(2/N) = 0.0022; the
        // tolerances are about 5 standard errors.
        let mut source = GaussianSource::new(stream_rng(7, tags::DISTURBANCE_EVENT, 0));
        let samples: Vec<f64> = (0..400_000).map(|_| source.standard_normal()).collect();
        let (mean, variance, lag1) = mean_variance_lag1(&samples);
        assert!(mean.abs() < 0.008, "mean {mean}");
        assert!((variance - 1.0).abs() < 0.011, "variance {variance}");
        assert!(lag1.abs() < 0.008, "lag-1 {lag1}");
        assert!(samples.iter().all(|x| x.is_finite()));
    }

    #[test]
    fn streams_differ_by_seed_tag_and_index() {
        let first = |seed, tag, index| stream_rng(seed, tag, index).next_u64();
        let base = first(42, tags::SENSORS, 0);
        assert_eq!(base, first(42, tags::SENSORS, 0));
        assert_ne!(base, first(43, tags::SENSORS, 0));
        assert_ne!(base, first(42, tags::DECK, 0));
        assert_ne!(base, first(42, tags::SENSORS, 1));
    }
}
