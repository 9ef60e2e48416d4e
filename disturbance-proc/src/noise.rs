//! Random sources of the disturbance models: which stream each source
//! draws from, and the exactly discretised first-order Gauss–Markov process.
//!
//! Stream seeding, uniform and Gaussian draws are the rig-wide ones of
//! [`rig_msgs::noise`]; this module only maps disturbance sources to their
//! tags. Inserting an event *before* another shifts that one's index and
//! therefore its stream; appending leaves every other stream unchanged.

use rand_chacha::ChaCha8Rng;
pub(crate) use rig_msgs::noise::GaussianSource;
use rig_msgs::noise::tags;
pub(crate) use rig_msgs::noise::unit_interval;

/// Which family a random source belongs to; mixed into its stream seed so
/// that, say, event 0 and turbulence axis 0 never share a stream.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) enum SourceKind {
    /// `disturbance.events[index]`.
    Event,
    /// Turbulence, index = world axis (hover) or u/v/w (Dryden).
    Turbulence,
    /// Deck motion phases (index 0).
    Deck,
}

impl SourceKind {
    fn tag(self) -> u64 {
        match self {
            SourceKind::Event => tags::DISTURBANCE_EVENT,
            SourceKind::Turbulence => tags::TURBULENCE,
            SourceKind::Deck => tags::DECK,
        }
    }
}

/// The ChaCha8 generator of one disturbance source.
pub(crate) fn stream_rng(scenario_seed: u64, kind: SourceKind, index: u64) -> ChaCha8Rng {
    rig_msgs::noise::stream_rng(scenario_seed, kind.tag(), index)
}

/// First-order Gauss–Markov process with exact discretisation,
/// `x_{k+1} = a·x_k + σ·sqrt(1 − a²)·η_k`, η ~ N(0, 1).
///
/// Its stationary variance is exactly σ² for any `a` in [0, 1), and the
/// initial state is drawn from that stationary distribution, so the process
/// has no start-up transient. The state is indexed by tick: `advance_to(k)`
/// moves it to x_k, so the value at a tick does not depend on how many
/// times that tick was sampled.
#[derive(Clone, Debug)]
pub(crate) struct GaussMarkov {
    /// a, the lag-1 autocorrelation.
    correlation_per_tick: f64,
    /// σ·sqrt(1 − a²).
    innovation_std: f64,
    state: f64,
    state_tick: u64,
    gaussian: GaussianSource,
}

impl GaussMarkov {
    /// A process with stationary standard deviation `stationary_std` (≥ 0)
    /// and lag-1 autocorrelation `correlation_per_tick` (in [0, 1)), at tick 0.
    pub(crate) fn new(
        stationary_std: f64,
        correlation_per_tick: f64,
        mut gaussian: GaussianSource,
    ) -> Self {
        let innovation_std =
            stationary_std * (1.0 - correlation_per_tick * correlation_per_tick).sqrt();
        let state = stationary_std * gaussian.standard_normal();
        Self {
            correlation_per_tick,
            innovation_std,
            state,
            state_tick: 0,
            gaussian,
        }
    }

    /// Moves the state to `tick` (stepping once per elapsed tick) and returns
    /// x_tick. A tick earlier than the current one returns the current value:
    /// the process cannot run backwards.
    pub(crate) fn advance_to(&mut self, tick: u64) -> f64 {
        while self.state_tick < tick {
            self.state = self.correlation_per_tick * self.state
                + self.innovation_std * self.gaussian.standard_normal();
            self.state_tick += 1;
        }
        self.state
    }
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use rand_core::RngCore;

    pub(crate) use rig_msgs::noise::mean_variance_lag1;

    #[test]
    fn streams_differ_by_seed_kind_and_index() {
        let first = |seed, kind, index| stream_rng(seed, kind, index).next_u64();
        let base = first(42, SourceKind::Event, 0);
        assert_eq!(base, first(42, SourceKind::Event, 0));
        assert_ne!(base, first(43, SourceKind::Event, 0));
        assert_ne!(base, first(42, SourceKind::Turbulence, 0));
        assert_ne!(base, first(42, SourceKind::Event, 1));
    }

    #[test]
    fn gauss_markov_has_stationary_variance_and_lag1_correlation() {
        // a = 0.9, N = 200 000. For an AR(1) process the variance estimate
        // has relative standard error sqrt(2/N_eff) with
        // N_eff = N·(1 − a²)/(1 + a²) ≈ 21 000, i.e. 0.0098; 5 % is about
        // 5 standard errors. The lag-1 estimate has standard error about
        // sqrt((1 − a²)/N) ≈ 0.001; 0.005 is 5 of them.
        let sigma = 2.5;
        let correlation = 0.9;
        let mut process = GaussMarkov::new(
            sigma,
            correlation,
            GaussianSource::new(stream_rng(11, SourceKind::Event, 3)),
        );
        let samples: Vec<f64> = (0..200_000).map(|tick| process.advance_to(tick)).collect();
        let (mean, variance, lag1) = mean_variance_lag1(&samples);
        let relative_variance_error = variance / (sigma * sigma) - 1.0;
        assert!(relative_variance_error.abs() < 0.05, "variance {variance}");
        assert!((lag1 - correlation).abs() < 0.005, "lag-1 {lag1}");
        // Standard error of the mean: σ·sqrt((1 + a)/((1 − a)·N)) ≈ 0.024.
        assert!(mean.abs() < 0.12, "mean {mean}");
    }

    #[test]
    fn gauss_markov_starts_in_its_stationary_distribution() {
        // The first sample of 4 000 independent streams must already have
        // variance σ² (relative standard error sqrt(2/4000) = 0.022; 0.11 is
        // 5 of them). A process started at zero would give variance 0 here.
        let sigma = 3.0;
        let first_samples: Vec<f64> = (0..4_000)
            .map(|index| {
                let gaussian = GaussianSource::new(stream_rng(5, SourceKind::Event, index));
                GaussMarkov::new(sigma, 0.999, gaussian).advance_to(0)
            })
            .collect();
        let (_, variance, _) = mean_variance_lag1(&first_samples);
        assert!(
            (variance / (sigma * sigma) - 1.0).abs() < 0.11,
            "variance {variance}"
        );
    }

    #[test]
    fn gauss_markov_value_depends_on_tick_not_on_call_count() {
        let make = || {
            GaussMarkov::new(
                1.0,
                0.5,
                GaussianSource::new(stream_rng(1, SourceKind::Event, 0)),
            )
        };
        let mut every_tick = make();
        let mut sparse = make();
        let mut last = 0.0;
        for tick in 0..=10 {
            last = every_tick.advance_to(tick);
        }
        assert_eq!(sparse.advance_to(10).to_bits(), last.to_bits());
        // Repeating or going back holds the value.
        assert_eq!(sparse.advance_to(10).to_bits(), last.to_bits());
        assert_eq!(sparse.advance_to(3).to_bits(), last.to_bits());
    }
}
