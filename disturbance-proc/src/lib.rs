//! The disturbance core of quadrig: everything the environment does to the
//! vehicle, sampled once per tick.
//!
//! [`DisturbanceModel`] is built from the `[disturbance]` section of a
//! scenario ([`DisturbanceConfig`]), the scenario seed and the tick period,
//! and then sampled with [`DisturbanceModel::update`] at every tick. It is a
//! pure core: no clocks (time is passed in), no I/O, no IPC, and `update`
//! does not allocate. Given the same config, seed and sequence of inputs it
//! produces bit-identical samples.
//!
//! What it produces ([`DisturbanceSample`]):
//! - the total wind velocity in the world frame: mean wind + turbulence
//!   (hover Gauss–Markov or Dryden) + discrete 1-cosine gusts + `wind_*`
//!   events. Turning wind into force and moment is the plant's job (its drag
//!   model), so wind never appears in `force_world_n`;
//! - an external force on the CG in the world frame and an external torque
//!   in the body frame, from the `force_*` and `torque_*` events;
//! - the ship deck state, when a deck is configured.
//!
//! Frames: world X forward, Y left, Z up; body FLU. Units are in every field
//! name.

#![warn(missing_docs)]
#![cfg_attr(not(test), forbid(unsafe_code))]

pub mod config;
mod deck;
mod events;
mod gust;
pub mod node;
mod noise;
mod turbulence;

pub use config::*;
pub use deck::{HEAVE_PERIOD_S, PITCH_PERIOD_S, ROLL_PERIOD_S, SeaStateMotion};

use nalgebra::Vector3;
use rig_msgs::{DeckState, InvalidField};

use crate::deck::DeckMotion;
use crate::events::{ChannelSums, Event};
use crate::gust::Gust;
use crate::turbulence::Turbulence;

/// What the disturbance model needs to know about the vehicle each tick.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct VehicleKinematics {
    /// Vehicle CG position in the world frame, m. Not used by the current
    /// models (turbulence is uniform in space); part of the contract so that
    /// position-dependent effects (ship airwake) need no API change.
    pub position_world_m: Vector3<f64>,
    /// Vehicle CG velocity in the world frame, m/s (used by airspeed-driven gusts).
    pub velocity_world_m_s: Vector3<f64>,
}

/// Everything the environment applies at one tick.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct DisturbanceSample {
    /// Total wind velocity in the world frame, m/s: mean + turbulence +
    /// gusts + `wind_*` events.
    pub wind_world_m_s: Vector3<f64>,
    /// External force on the CG in the world frame, N (`force_*` events).
    pub force_world_n: Vector3<f64>,
    /// External torque in the body frame (FLU), N·m (`torque_*` events).
    pub torque_body_n_m: Vector3<f64>,
    /// Deck state; `Some` exactly when a deck is configured.
    pub deck: Option<DeckState>,
}

/// Everything the disturbance model is built from, as the launcher
/// resolved it from the scenario (`disturbance-proc` receives exactly this).
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DisturbanceSetup {
    /// The scenario's `[disturbance]` section.
    pub disturbance: DisturbanceConfig,
    /// The scenario seed (every random source derives from it).
    pub seed: u64,
}

/// All configured disturbance generators with their running state.
#[derive(Clone, Debug)]
pub struct DisturbanceModel {
    mean_wind_world_m_s: Vector3<f64>,
    events: Vec<Event>,
    gusts: Vec<Gust>,
    turbulence: Option<Turbulence>,
    deck: Option<DeckMotion>,
}

impl DisturbanceModel {
    /// The model of a resolved setup, on the rig's 1 ms tick.
    pub fn from_setup(setup: &DisturbanceSetup) -> Result<Self, InvalidField> {
        Self::new(&setup.disturbance, setup.seed, rig_msgs::TICK_PERIOD_S)
    }

    /// Validates `config` (returns the first [`InvalidField`], with dotted
    /// paths rooted at `disturbance`, e.g. `disturbance.events[1].duration_s`;
    /// a bad `dt_s` is reported as `dt_s`) and builds every generator.
    /// `seed` is the scenario seed; `dt_s` the tick period (0.001 in the rig).
    ///
    /// Random sources are seeded independently from (seed, kind, index), see
    /// the `noise` module: event i uses index i of `disturbance.events`,
    /// turbulence uses one stream per axis, the deck one stream for its
    /// phases.
    pub fn new(config: &DisturbanceConfig, seed: u64, dt_s: f64) -> Result<Self, InvalidField> {
        config.validate(dt_s)?;
        Ok(Self {
            mean_wind_world_m_s: Vector3::from(config.mean_wind_world_m_s),
            events: config
                .events
                .iter()
                .enumerate()
                .map(|(index, event)| Event::new(event, index, seed, dt_s))
                .collect(),
            gusts: config.gusts.iter().map(Gust::new).collect(),
            turbulence: config
                .turbulence
                .as_ref()
                .map(|turbulence| Turbulence::new(turbulence, seed, dt_s)),
            deck: config.deck.as_ref().map(|deck| DeckMotion::new(deck, seed)),
        })
    }

    /// Samples the disturbances at tick `tick`, time `t_s` (= tick·dt_s,
    /// passed in). Does not allocate.
    ///
    /// Call once per tick with non-decreasing ticks, as the rig does.
    /// Random processes are indexed by tick (skipped ticks are stepped
    /// through; a repeated or earlier tick returns the current value), event
    /// windows are decided by tick, and airspeed-driven gusts integrate the
    /// vehicle's air-relative speed over the time between calls.
    pub fn update(
        &mut self,
        tick: u64,
        t_s: f64,
        vehicle: &VehicleKinematics,
    ) -> DisturbanceSample {
        let turbulence_world_m_s = match &mut self.turbulence {
            Some(turbulence) => turbulence.sample_world_m_s(tick),
            None => Vector3::zeros(),
        };
        // Airspeed-driven gusts advance with the speed relative to the air
        // *without gusts or wind events* (mean + turbulence), so gusts never
        // feed back on each other or on their own advance.
        let background_wind_world_m_s = self.mean_wind_world_m_s + turbulence_world_m_s;
        let air_relative_velocity_world_m_s =
            vehicle.velocity_world_m_s - background_wind_world_m_s;
        let mut gusts_world_m_s = Vector3::zeros();
        for gust in &mut self.gusts {
            gusts_world_m_s += gust.sample_world_m_s(t_s, &air_relative_velocity_world_m_s);
        }
        let mut sums = ChannelSums::default();
        for event in &mut self.events {
            event.accumulate(tick, t_s, &mut sums);
        }
        DisturbanceSample {
            wind_world_m_s: background_wind_world_m_s + gusts_world_m_s + sums.wind_world_m_s,
            force_world_n: sums.force_world_n,
            torque_body_n_m: sums.torque_body_n_m,
            deck: self.deck.as_ref().map(|deck| deck.state_at(t_s)),
        }
    }

    /// Earliest start time of any event or gust, s (the metrics'
    /// "disturbance onset"); `None` if there are none. Mean wind, turbulence
    /// and deck motion act from t = 0 and do not count.
    pub fn onset_s(&self) -> Option<f64> {
        let event_starts = self.events.iter().map(Event::start_s);
        let gust_starts = self.gusts.iter().map(Gust::start_s);
        event_starts.chain(gust_starts).reduce(f64::min)
    }
}

// Counts per thread, so a test can prove `update` allocates nothing while
// other tests run in parallel.
#[cfg(test)]
#[global_allocator]
static GLOBAL: rig_ipc::alloc::ThreadCountingAllocator = rig_ipc::alloc::ThreadCountingAllocator;

#[cfg(test)]
mod tests {
    use super::*;

    const DT_S: f64 = 0.001;

    /// A scenario section exercising every kind of source.
    const FULL_EXAMPLE: &str = r#"
        [disturbance]
        mean_wind_world_m_s = [-2.0, 0.5, 0.0]

        [[disturbance.events]]
        kind = "pulse"
        channel = "torque_x"
        start_s = 2.0
        duration_s = 0.5
        amplitude = 0.1

        [[disturbance.events]]
        kind = "step"
        channel = "force_z"
        start_s = 3.0
        amplitude = -1.5

        [[disturbance.events]]
        kind = "sine"
        channel = "wind_y"
        start_s = 1.0
        duration_s = 4.0
        amplitude = 0.8
        frequency_hz = 1.0
        phase_rad = 0.25

        [[disturbance.events]]
        kind = "random"
        channel = "torque_z"
        start_s = 0.5
        amplitude = 0.02
        corner_hz = 0.5

        [[disturbance.gusts]]
        axis = "x"
        amplitude_m_s = 3.5
        length_m = 120.0
        start_s = 5.0
        shape = "bump"
        advance = { kind = "convection", speed_m_s = 5.0 }

        [[disturbance.gusts]]
        axis = "z"
        amplitude_m_s = -1.0
        length_m = 80.0
        start_s = 1.5

        [disturbance.turbulence]
        kind = "hover"
        sigma_m_s = [1.0, 1.0, 0.5]
        time_constant_s = 2.0

        [disturbance.deck]
        sea_state = 4
        position_world_m = [1.0, 0.0, 0.5]
    "#;

    /// Scenario files embed the section as `[disturbance]`.
    #[derive(Debug, serde::Deserialize)]
    #[serde(deny_unknown_fields)]
    struct Scenario {
        disturbance: DisturbanceConfig,
    }

    fn parse(text: &str) -> Result<DisturbanceConfig, toml::de::Error> {
        toml::from_str::<Scenario>(text).map(|scenario| scenario.disturbance)
    }

    fn full_config() -> DisturbanceConfig {
        parse(FULL_EXAMPLE).expect("the full example parses")
    }

    fn run(config: &DisturbanceConfig, seed: u64, ticks: u64) -> Vec<DisturbanceSample> {
        let mut model = DisturbanceModel::new(config, seed, DT_S).expect("valid config");
        let vehicle = VehicleKinematics {
            position_world_m: Vector3::new(0.0, 0.0, 2.0),
            velocity_world_m_s: Vector3::new(0.3, 0.0, 0.0),
        };
        (0..ticks)
            .map(|tick| model.update(tick, tick as f64 * DT_S, &vehicle))
            .collect()
    }

    fn bits(samples: &[DisturbanceSample]) -> Vec<[u64; 9]> {
        samples
            .iter()
            .map(|sample| {
                let w = sample.wind_world_m_s;
                let f = sample.force_world_n;
                let m = sample.torque_body_n_m;
                [w.x, w.y, w.z, f.x, f.y, f.z, m.x, m.y, m.z].map(f64::to_bits)
            })
            .collect()
    }

    fn invalid_field(config: &DisturbanceConfig) -> InvalidField {
        match DisturbanceModel::new(config, 1, DT_S) {
            Ok(_) => panic!("config unexpectedly valid: {config:?}"),
            Err(error) => error,
        }
    }

    #[test]
    fn full_example_parses_into_the_expected_config() {
        let config = full_config();
        assert_eq!(config.mean_wind_world_m_s, [-2.0, 0.5, 0.0]);
        assert_eq!(config.events.len(), 4);
        assert_eq!(
            config.events[0],
            EventConfig::Pulse(PulseEvent {
                channel: Channel::TorqueX,
                start_s: 2.0,
                duration_s: 0.5,
                amplitude: 0.1,
            })
        );
        assert_eq!(config.events[1].duration_s(), None);
        match &config.events[2] {
            EventConfig::Sine(sine) => assert_eq!((sine.frequency_hz, sine.phase_rad), (1.0, 0.25)),
            other => panic!("expected a sine, got {other:?}"),
        }
        assert_eq!(config.gusts[0].shape, GustShape::Bump);
        assert_eq!(
            config.gusts[0].advance,
            GustAdvance::Convection(ConvectionAdvance { speed_m_s: 5.0 })
        );
        // Defaults: step shape, airspeed advance.
        assert_eq!(config.gusts[1].shape, GustShape::Step);
        assert_eq!(config.gusts[1].advance, GustAdvance::Airspeed {});
        assert_eq!(
            config.turbulence,
            Some(TurbulenceConfig::Hover(HoverTurbulenceConfig {
                sigma_m_s: [1.0, 1.0, 0.5],
                time_constant_s: 2.0,
            }))
        );
        assert_eq!(
            config.deck,
            Some(DeckConfig {
                sea_state: SeaState::Four,
                position_world_m: [1.0, 0.0, 0.5],
            })
        );
        assert!(DisturbanceModel::new(&config, 7, DT_S).is_ok());
    }

    #[test]
    fn config_round_trips_through_toml() {
        let config = full_config();
        let text = toml::to_string(&config).expect("serialises");
        let reparsed: DisturbanceConfig = toml::from_str(&text).expect("reparses");
        assert_eq!(reparsed, config);
    }

    #[test]
    fn dryden_and_defaults_parse() {
        let config = parse(
            r#"
            [disturbance]
            [disturbance.turbulence]
            kind = "dryden"
            intensity = "moderate"
            airspeed_m_s = 10.0
            altitude_m = 10.0
            "#,
        )
        .expect("parses");
        assert_eq!(config.mean_wind_world_m_s, [0.0; 3]);
        assert!(config.events.is_empty() && config.gusts.is_empty() && config.deck.is_none());
        assert_eq!(
            config.turbulence,
            Some(TurbulenceConfig::Dryden(DrydenTurbulenceConfig {
                intensity: DrydenIntensity::Moderate,
                airspeed_m_s: 10.0,
                altitude_m: 10.0,
                heading_rad: 0.0,
            }))
        );
        assert!(DisturbanceModel::new(&config, 7, DT_S).is_ok());
        assert_eq!(
            parse("[disturbance]\n").expect("parses"),
            DisturbanceConfig::default()
        );
    }

    #[test]
    fn same_seed_is_bit_identical_and_different_seed_differs() {
        let config = full_config();
        let first = run(&config, 42, 6_000);
        let second = run(&config, 42, 6_000);
        assert_eq!(bits(&first), bits(&second));
        assert_eq!(first, second);
        let other_seed = run(&config, 43, 6_000);
        assert_ne!(bits(&first), bits(&other_seed));
        // The difference is in the random sources, throughout the run.
        let differing = first
            .iter()
            .zip(&other_seed)
            .filter(|(a, b)| a.wind_world_m_s != b.wind_world_m_s && a.deck != b.deck)
            .count();
        assert_eq!(differing, first.len());
    }

    #[test]
    fn appending_an_event_leaves_other_streams_unchanged() {
        let config = full_config();
        let mut extended = config.clone();
        extended.events.push(EventConfig::Random(RandomEvent {
            channel: Channel::TorqueZ,
            start_s: 0.0,
            duration_s: None,
            amplitude: 0.0,
            corner_hz: 3.0,
        }));
        let base = run(&config, 5, 3_000);
        let with_extra = run(&extended, 5, 3_000);
        // The extra event has zero amplitude, so every output is unchanged:
        // the other random event, the turbulence and the deck kept their streams.
        assert_eq!(bits(&base), bits(&with_extra));
    }

    #[test]
    fn outputs_are_the_sum_of_their_sources() {
        let pulse = |channel, amplitude| {
            EventConfig::Pulse(PulseEvent {
                channel,
                start_s: 1.0,
                duration_s: 1.0,
                amplitude,
            })
        };
        let config = DisturbanceConfig {
            mean_wind_world_m_s: [1.0, 2.0, 3.0],
            events: vec![
                pulse(Channel::ForceX, 1.0),
                pulse(Channel::ForceX, 0.5),
                pulse(Channel::ForceZ, -2.0),
                pulse(Channel::TorqueY, 0.05),
                pulse(Channel::WindX, 0.25),
                pulse(Channel::WindZ, -0.5),
            ],
            gusts: vec![GustConfig {
                axis: Axis::Y,
                amplitude_m_s: 2.0,
                length_m: 1.0,
                start_s: 0.0,
                shape: GustShape::Step,
                advance: GustAdvance::Convection(ConvectionAdvance { speed_m_s: 10.0 }),
            }],
            turbulence: None,
            deck: None,
        };
        let mut model = DisturbanceModel::new(&config, 0, DT_S).expect("valid");
        let vehicle = VehicleKinematics::default();
        let before = model.update(500, 0.5, &vehicle);
        assert_eq!(before.wind_world_m_s, Vector3::new(1.0, 4.0, 3.0));
        assert_eq!(before.force_world_n, Vector3::zeros());
        assert_eq!(before.torque_body_n_m, Vector3::zeros());
        assert_eq!(before.deck, None);
        let during = model.update(1500, 1.5, &vehicle);
        assert_eq!(during.wind_world_m_s, Vector3::new(1.25, 4.0, 2.5));
        assert_eq!(during.force_world_n, Vector3::new(1.5, 0.0, -2.0));
        assert_eq!(during.torque_body_n_m, Vector3::new(0.0, 0.05, 0.0));
    }

    #[test]
    fn airspeed_gust_advances_with_the_mean_wind_for_a_hovering_vehicle() {
        // Hovering in a 4 m/s mean wind: |v − wind| = 4 m/s, so a 12 m step
        // gust starting at 1 s reaches Vm/2 at 2.5 s and Vm at 4 s.
        let config = DisturbanceConfig {
            mean_wind_world_m_s: [-4.0, 0.0, 0.0],
            gusts: vec![GustConfig {
                axis: Axis::X,
                amplitude_m_s: -3.0,
                length_m: 12.0,
                start_s: 1.0,
                shape: GustShape::Step,
                advance: GustAdvance::Airspeed {},
            }],
            ..DisturbanceConfig::default()
        };
        let mut model = DisturbanceModel::new(&config, 0, DT_S).expect("valid");
        let hover = VehicleKinematics::default();
        let mut wind_x_at = std::collections::HashMap::new();
        for tick in 0..=4_000_u64 {
            let sample = model.update(tick, tick as f64 * DT_S, &hover);
            wind_x_at.insert(tick, sample.wind_world_m_s.x);
        }
        assert!((wind_x_at[&1000] - -4.0).abs() < 1e-9);
        assert!((wind_x_at[&2500] - (-4.0 - 1.5)).abs() < 1e-9);
        assert!((wind_x_at[&4000] - (-4.0 - 3.0)).abs() < 1e-9);
    }

    #[test]
    fn deck_is_reported_when_configured() {
        let config = full_config();
        let samples = run(&config, 1, 10);
        let deck = samples[5].deck.expect("deck configured");
        assert_eq!(deck.position_world_m.x, 1.0);
        assert!((deck.height_at_m(1.0, 0.0) - deck.position_world_m.z).abs() < 1e-15);
    }

    #[test]
    fn onset_is_the_earliest_event_or_gust_start() {
        assert_eq!(
            DisturbanceModel::new(&full_config(), 0, DT_S)
                .expect("valid")
                .onset_s(),
            Some(0.5)
        );
        let mut gust_first = full_config();
        gust_first.gusts[1].start_s = 0.25;
        assert_eq!(
            DisturbanceModel::new(&gust_first, 0, DT_S)
                .expect("valid")
                .onset_s(),
            Some(0.25)
        );
        let calm_with_turbulence = DisturbanceConfig {
            turbulence: full_config().turbulence,
            ..DisturbanceConfig::default()
        };
        assert_eq!(
            DisturbanceModel::new(&calm_with_turbulence, 0, DT_S)
                .expect("valid")
                .onset_s(),
            None
        );
    }

    #[test]
    fn update_does_not_allocate() {
        let config = full_config();
        let mut model = DisturbanceModel::new(&config, 3, DT_S).expect("valid");
        let vehicle = VehicleKinematics {
            position_world_m: Vector3::new(0.0, 0.0, 1.0),
            velocity_world_m_s: Vector3::new(1.0, 0.0, 0.0),
        };
        let mut checksum = 0.0;
        let before = rig_ipc::alloc::thread_allocations();
        for tick in 0..20_000 {
            let sample = model.update(tick, tick as f64 * DT_S, &vehicle);
            checksum += sample.wind_world_m_s.x + sample.torque_body_n_m.z;
        }
        let after = rig_ipc::alloc::thread_allocations();
        assert!(checksum.is_finite());
        assert_eq!(after - before, 0, "update allocated");
        // The counter works: a Vec allocates.
        let vector = std::hint::black_box(vec![1_u8; 16]);
        assert!(rig_ipc::alloc::thread_allocations() > after);
        drop(vector);
    }

    #[test]
    fn invalid_values_name_their_field() {
        let base = full_config();
        let expect_field = |config: &DisturbanceConfig, field: &str| {
            let error = invalid_field(config);
            assert_eq!(error.field, field, "{error}");
            error
        };

        let mut config = base.clone();
        config.events[1] = EventConfig::Step(StepEvent {
            channel: Channel::ForceZ,
            start_s: 3.0,
            duration_s: Some(-1.0),
            amplitude: 1.0,
        });
        expect_field(&config, "disturbance.events[1].duration_s");

        let mut config = base.clone();
        if let EventConfig::Pulse(pulse) = &mut config.events[0] {
            pulse.duration_s = 0.0;
        }
        expect_field(&config, "disturbance.events[0].duration_s");

        // Shorter than one tick: the pulse would never fire.
        let mut config = base.clone();
        if let EventConfig::Pulse(pulse) = &mut config.events[0] {
            pulse.duration_s = 0.0005;
        }
        expect_field(&config, "disturbance.events[0].duration_s");

        let mut config = base.clone();
        if let EventConfig::Pulse(pulse) = &mut config.events[0] {
            pulse.start_s = -0.1;
        }
        expect_field(&config, "disturbance.events[0].start_s");

        let mut config = base.clone();
        if let EventConfig::Pulse(pulse) = &mut config.events[0] {
            pulse.amplitude = f64::NAN;
        }
        expect_field(&config, "disturbance.events[0].amplitude");

        let mut config = base.clone();
        if let EventConfig::Sine(sine) = &mut config.events[2] {
            sine.frequency_hz = 600.0; // above Nyquist at 1 kHz
        }
        expect_field(&config, "disturbance.events[2].frequency_hz");

        let mut config = base.clone();
        if let EventConfig::Random(random) = &mut config.events[3] {
            random.amplitude = -0.1; // a standard deviation
        }
        expect_field(&config, "disturbance.events[3].amplitude");

        let mut config = base.clone();
        if let EventConfig::Random(random) = &mut config.events[3] {
            random.corner_hz = 0.0;
        }
        expect_field(&config, "disturbance.events[3].corner_hz");

        let mut config = base.clone();
        config.mean_wind_world_m_s[2] = f64::INFINITY;
        expect_field(&config, "disturbance.mean_wind_world_m_s[2]");

        let mut config = base.clone();
        config.gusts[1].length_m = 0.0;
        expect_field(&config, "disturbance.gusts[1].length_m");

        let mut config = base.clone();
        config.gusts[0].advance = GustAdvance::Convection(ConvectionAdvance { speed_m_s: -5.0 });
        expect_field(&config, "disturbance.gusts[0].advance.speed_m_s");

        let mut config = base.clone();
        config.turbulence = Some(TurbulenceConfig::Hover(HoverTurbulenceConfig {
            sigma_m_s: [1.0, -1.0, 0.5],
            time_constant_s: 2.0,
        }));
        expect_field(&config, "disturbance.turbulence.sigma_m_s[1]");

        let dryden = |airspeed_m_s, altitude_m| {
            Some(TurbulenceConfig::Dryden(DrydenTurbulenceConfig {
                intensity: DrydenIntensity::Light,
                airspeed_m_s,
                altitude_m,
                heading_rad: 0.0,
            }))
        };
        let mut config = base.clone();
        config.turbulence = dryden(0.0, 10.0);
        let error = expect_field(&config, "disturbance.turbulence.airspeed_m_s");
        assert!(error.allowed.contains("kind = \"hover\""), "{error}");

        let mut config = base.clone();
        config.turbulence = dryden(10.0, 500.0);
        expect_field(&config, "disturbance.turbulence.altitude_m");

        // V·T must stay below L_w = h: 100 m/s at dt = 0.02 s covers 2 m > 1 m.
        let mut config = base.clone();
        config.turbulence = dryden(100.0, 1.0);
        config.events.clear();
        let error = match DisturbanceModel::new(&config, 1, 0.02) {
            Ok(_) => panic!("V·T ≥ L accepted"),
            Err(error) => error,
        };
        assert_eq!(error.field, "disturbance.turbulence.airspeed_m_s");
        assert!(error.allowed.contains("scale length"), "{error}");

        let mut config = base.clone();
        if let Some(deck) = &mut config.deck {
            deck.position_world_m[0] = f64::NAN;
        }
        expect_field(&config, "disturbance.deck.position_world_m[0]");

        let error = match DisturbanceModel::new(&base, 1, 0.0) {
            Ok(_) => panic!("dt 0 accepted"),
            Err(error) => error,
        };
        assert_eq!(error.field, "dt_s");
    }

    #[test]
    fn the_first_invalid_field_is_reported() {
        let mut config = full_config();
        config.mean_wind_world_m_s[0] = 100.0;
        config.gusts[0].length_m = -1.0;
        assert_eq!(
            invalid_field(&config).field,
            "disturbance.mean_wind_world_m_s[0]"
        );
    }

    #[test]
    fn malformed_toml_is_rejected_with_a_clear_message() {
        let with = |replace: &str, by: &str| {
            assert!(FULL_EXAMPLE.contains(replace), "fixture lacks {replace}");
            FULL_EXAMPLE.replacen(replace, by, 1)
        };
        let expect_error = |text: String, needles: &[&str]| {
            let message = match parse(&text) {
                Ok(config) => panic!("parsed unexpectedly: {config:?}"),
                Err(error) => error.to_string(),
            };
            for needle in needles {
                assert!(message.contains(needle), "`{needle}` not in: {message}");
            }
        };
        // Unknown field at the top level and inside a variant struct.
        expect_error(
            with("mean_wind_world_m_s", "mean_wind_m_s"),
            &["mean_wind_m_s"],
        );
        expect_error(with("phase_rad = 0.25", "phase_deg = 0.25"), &["phase_deg"]);
        expect_error(
            with("time_constant_s = 2.0", "time_constant_s = 2.0\ntau = 1.0"),
            &["tau"],
        );
        expect_error(
            with("speed_m_s = 5.0", "speed_m_s = 5.0, gain = 2.0"),
            &["gain"],
        );
        // A field of another kind is unknown too: frequency_hz on a pulse.
        expect_error(
            with("amplitude = 0.1", "amplitude = 0.1\nfrequency_hz = 1.0"),
            &["frequency_hz"],
        );
        // The airspeed advance takes no parameters.
        expect_error(
            with(
                "advance = { kind = \"convection\", speed_m_s = 5.0 }",
                "advance = { kind = \"airspeed\", speed_m_s = 5.0 }",
            ),
            &["speed_m_s"],
        );
        // Pulse without duration.
        expect_error(with("duration_s = 0.5\n", ""), &["duration_s"]);
        // Sea state outside 3..=5.
        expect_error(
            with("sea_state = 4", "sea_state = 7"),
            &["sea_state", "3, 4 or 5"],
        );
        // Unknown kinds and channels.
        expect_error(with("kind = \"pulse\"", "kind = \"ramp\""), &["ramp"]);
        expect_error(
            with("channel = \"torque_x\"", "channel = \"torque_w\""),
            &["torque_w"],
        );
        expect_error(
            with("kind = \"hover\"", "kind = \"von_karman\""),
            &["von_karman"],
        );
        expect_error(with("shape = \"bump\"", "shape = \"ramp\""), &["ramp"]);
    }
}
