//! The `[disturbance]` section of a scenario file, and its validation.
//!
//! Every struct rejects unknown keys (`deny_unknown_fields`) so a typo in a
//! scenario fails loudly instead of silently running an undisturbed test.
//! Variants are chosen with an internal `kind = "..."` tag and each variant
//! has its own struct, so a field that only makes sense for one kind (for
//! example `frequency_hz` for a sine) cannot be given to another.
//!
//! Frames: world is X forward, Y left, Z up; body is FLU. Every field name
//! carries its unit, except the event `amplitude`, whose unit is the unit of
//! its `channel` (N, N·m or m/s).
//!
//! Validation ([`DisturbanceConfig::validate`]) reports the first offending
//! field as a [`rig_msgs::InvalidField`] whose dotted path is rooted at
//! `disturbance`, e.g. `disturbance.events[1].duration_s`. The ranges below
//! are sanity bounds meant to catch typos and unit mistakes, not physical
//! limits of the vehicle.

use std::f64::consts::TAU;

use rig_msgs::InvalidField;
use rig_msgs::config::{check_positive, check_range, check_range_each};
use serde::{Deserialize, Serialize};

mod turbulence;

pub use turbulence::{
    DrydenIntensity, DrydenTurbulenceConfig, HoverTurbulenceConfig, TurbulenceConfig,
};

/// Largest accepted start time or event duration, s (about 11.6 days).
pub const MAX_TIME_S: f64 = 1.0e6;
/// Largest accepted absolute wind component or gust amplitude, m/s.
pub const MAX_WIND_M_S: f64 = 50.0;
/// Largest accepted absolute force-event amplitude, N.
pub const MAX_FORCE_N: f64 = 100.0;
/// Largest accepted absolute torque-event amplitude, N·m.
pub const MAX_TORQUE_N_M: f64 = 10.0;
/// Largest accepted gust length `dm`, m.
pub const MAX_GUST_LENGTH_M: f64 = 1.0e4;
/// Largest accepted gust convection speed, m/s.
pub const MAX_CONVECTION_SPEED_M_S: f64 = 100.0;
/// Largest accepted hover-turbulence standard deviation per axis, m/s.
pub const MAX_TURBULENCE_SIGMA_M_S: f64 = 20.0;
/// Largest accepted hover-turbulence time constant, s.
pub const MAX_TIME_CONSTANT_S: f64 = 1.0e4;
/// Smallest accepted Dryden mean airspeed, m/s. Below this the frozen-field
/// (Taylor) assumption behind Dryden is meaningless; use hover turbulence.
pub const MIN_DRYDEN_AIRSPEED_M_S: f64 = 1.0;
/// Largest accepted Dryden mean airspeed, m/s.
pub const MAX_DRYDEN_AIRSPEED_M_S: f64 = 100.0;
/// Dryden altitude range, m: the low-altitude (< 1000 ft) formulas only.
pub const DRYDEN_ALTITUDE_RANGE_M: (f64, f64) = (1.0, 300.0);
/// Largest accepted absolute deck position component, m.
pub const MAX_DECK_POSITION_M: f64 = 1.0e4;
/// Largest accepted tick period, s.
pub const MAX_DT_S: f64 = 1.0;

/// The whole `[disturbance]` section. Everything is optional; the default is
/// no disturbance at all (calm air, no events, no deck).
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DisturbanceConfig {
    /// Constant mean wind velocity in the world frame, m/s. Default zeros;
    /// each component in [-50, 50].
    #[serde(default)]
    pub mean_wind_world_m_s: [f64; 3],
    /// Deterministic and random events on force, torque or wind channels;
    /// all are summed. Default none.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub events: Vec<EventConfig>,
    /// MIL-F-8785C discrete 1-cosine gusts on world axes; all are summed.
    /// Default none.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub gusts: Vec<GustConfig>,
    /// Continuous turbulence added to the mean wind. Default none.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub turbulence: Option<TurbulenceConfig>,
    /// Moving ship deck. Default none (no deck in the sample).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub deck: Option<DeckConfig>,
}

/// Where an event acts. Forces act on the centre of gravity in the world
/// frame (N), torques in the body frame FLU (N·m), wind components are added
/// to the world wind velocity (m/s) that the plant's drag model sees.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Channel {
    /// World X force, N.
    ForceX,
    /// World Y force, N.
    ForceY,
    /// World Z force, N.
    ForceZ,
    /// Body X (roll) torque, N·m.
    TorqueX,
    /// Body Y (pitch) torque, N·m.
    TorqueY,
    /// Body Z (yaw) torque, N·m.
    TorqueZ,
    /// World X wind, m/s.
    WindX,
    /// World Y wind, m/s.
    WindY,
    /// World Z wind, m/s.
    WindZ,
}

impl Channel {
    /// The largest absolute amplitude accepted on this channel, in its unit.
    pub fn max_amplitude(self) -> f64 {
        match self {
            Channel::ForceX | Channel::ForceY | Channel::ForceZ => MAX_FORCE_N,
            Channel::TorqueX | Channel::TorqueY | Channel::TorqueZ => MAX_TORQUE_N_M,
            Channel::WindX | Channel::WindY | Channel::WindZ => MAX_WIND_M_S,
        }
    }

    /// The unit of this channel, for messages.
    pub fn unit(self) -> &'static str {
        match self {
            Channel::ForceX | Channel::ForceY | Channel::ForceZ => "N",
            Channel::TorqueX | Channel::TorqueY | Channel::TorqueZ => "N·m",
            Channel::WindX | Channel::WindY | Channel::WindZ => "m/s",
        }
    }
}

/// One `[[disturbance.events]]` entry, chosen by `kind`.
///
/// Every window is half-open, `[start_s, start_s + duration_s)`, and is
/// evaluated on the tick grid: a boundary within 1e-6 of a tick period of a
/// tick belongs to that tick, so `start_s = 2.0` at 1 kHz is exactly tick
/// 2000 despite floating-point rounding.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum EventConfig {
    /// Constant `amplitude` on `[start_s, start_s + duration_s)`.
    Pulse(PulseEvent),
    /// Constant `amplitude` from `start_s`, until `start_s + duration_s` if given.
    Step(StepEvent),
    /// `amplitude·sin(2π·frequency_hz·(t − start_s) + phase_rad)` inside the window.
    Sine(SineEvent),
    /// First-order Gauss–Markov noise with standard deviation `amplitude`
    /// inside the window.
    Random(RandomEvent),
}

impl EventConfig {
    /// The channel the event acts on.
    pub fn channel(&self) -> Channel {
        match self {
            EventConfig::Pulse(event) => event.channel,
            EventConfig::Step(event) => event.channel,
            EventConfig::Sine(event) => event.channel,
            EventConfig::Random(event) => event.channel,
        }
    }

    /// When the event starts acting, s.
    pub fn start_s(&self) -> f64 {
        match self {
            EventConfig::Pulse(event) => event.start_s,
            EventConfig::Step(event) => event.start_s,
            EventConfig::Sine(event) => event.start_s,
            EventConfig::Random(event) => event.start_s,
        }
    }

    /// How long the event acts, s; `None` means until the end of the run.
    pub fn duration_s(&self) -> Option<f64> {
        match self {
            EventConfig::Pulse(event) => Some(event.duration_s),
            EventConfig::Step(event) => event.duration_s,
            EventConfig::Sine(event) => event.duration_s,
            EventConfig::Random(event) => event.duration_s,
        }
    }

    fn validate(&self, path: &str, dt_s: f64) -> Result<(), InvalidField> {
        let channel = self.channel();
        check_range(&format!("{path}.start_s"), self.start_s(), 0.0, MAX_TIME_S)?;
        if let Some(duration_s) = self.duration_s() {
            // At least one tick, so an event can never silently fall between ticks.
            check_range(&format!("{path}.duration_s"), duration_s, dt_s, MAX_TIME_S)?;
        }
        let max_amplitude = channel.max_amplitude();
        let nyquist_hz = 0.5 / dt_s;
        match self {
            EventConfig::Pulse(PulseEvent { amplitude, .. })
            | EventConfig::Step(StepEvent { amplitude, .. }) => check_range(
                &format!("{path}.amplitude"),
                *amplitude,
                -max_amplitude,
                max_amplitude,
            ),
            EventConfig::Sine(event) => {
                check_range(
                    &format!("{path}.amplitude"),
                    event.amplitude,
                    -max_amplitude,
                    max_amplitude,
                )?;
                check_positive(
                    &format!("{path}.frequency_hz"),
                    event.frequency_hz,
                    nyquist_hz,
                )?;
                check_range(&format!("{path}.phase_rad"), event.phase_rad, -TAU, TAU)
            }
            EventConfig::Random(event) => {
                // For a random event the amplitude is a standard deviation, so it
                // cannot be negative.
                check_range(
                    &format!("{path}.amplitude"),
                    event.amplitude,
                    0.0,
                    max_amplitude,
                )?;
                check_positive(&format!("{path}.corner_hz"), event.corner_hz, nyquist_hz)
            }
        }
    }
}

/// `kind = "pulse"`: a rectangular pulse.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PulseEvent {
    /// Channel acted on.
    pub channel: Channel,
    /// Start time, s, in [0, 1e6].
    pub start_s: f64,
    /// Pulse length, s, in [dt, 1e6] (at least one tick). Required.
    pub duration_s: f64,
    /// Value during the pulse, in channel units; |amplitude| at most 100 N,
    /// 10 N·m or 50 m/s.
    pub amplitude: f64,
}

/// `kind = "step"`: a step, optionally ending after `duration_s`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct StepEvent {
    /// Channel acted on.
    pub channel: Channel,
    /// Start time, s, in [0, 1e6].
    pub start_s: f64,
    /// Optional length, s, in [dt, 1e6]; absent means until the end of the run.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub duration_s: Option<f64>,
    /// Step height, in channel units; |amplitude| at most 100 N, 10 N·m or 50 m/s.
    pub amplitude: f64,
}

/// `kind = "sine"`: `amplitude·sin(2π·frequency_hz·(t − start_s) + phase_rad)`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SineEvent {
    /// Channel acted on.
    pub channel: Channel,
    /// Start time, s, in [0, 1e6]; the sine's time origin.
    pub start_s: f64,
    /// Optional length, s, in [dt, 1e6]; absent means until the end of the run.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub duration_s: Option<f64>,
    /// Peak value, in channel units; |amplitude| at most 100 N, 10 N·m or 50 m/s.
    pub amplitude: f64,
    /// Frequency, Hz, in (0, Nyquist = 0.5/dt] (500 Hz at 1 kHz).
    pub frequency_hz: f64,
    /// Phase at `start_s`, rad, in [-2π, 2π]. Default 0.
    #[serde(default)]
    pub phase_rad: f64,
}

/// `kind = "random"`: first-order Gauss–Markov (exponentially correlated)
/// noise, exactly discretised, with stationary standard deviation
/// `amplitude`. The process runs from t = 0 whatever the window, so its
/// stream does not depend on `start_s`; the window only gates it.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RandomEvent {
    /// Channel acted on.
    pub channel: Channel,
    /// Start time, s, in [0, 1e6].
    pub start_s: f64,
    /// Optional length, s, in [dt, 1e6]; absent means until the end of the run.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub duration_s: Option<f64>,
    /// Stationary standard deviation, in channel units; in [0, 100 N / 10 N·m / 50 m/s].
    pub amplitude: f64,
    /// Corner frequency f_c of the process, Hz, in (0, 0.5/dt]: the lag-1
    /// autocorrelation is a = exp(−2π·f_c·dt).
    pub corner_hz: f64,
}

/// World axis a gust blows along.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Axis {
    /// World X (forward).
    X,
    /// World Y (left).
    Y,
    /// World Z (up).
    Z,
}

impl Axis {
    /// Index of the axis in a world vector.
    pub fn index(self) -> usize {
        match self {
            Axis::X => 0,
            Axis::Y => 1,
            Axis::Z => 2,
        }
    }
}

/// Profile of a 1-cosine gust over its penetration distance x.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum GustShape {
    /// MIL-F-8785C / Simulink shape: rises as (Vm/2)(1 − cos(πx/dm)) over
    /// 0 ≤ x ≤ dm and stays at Vm beyond (a smooth step). The default.
    #[default]
    Step,
    /// Up and back down: (Vm/2)(1 − cos(πx/dm)) over 0 ≤ x ≤ 2·dm, zero
    /// beyond (a 1-cosine bump, peak Vm at x = dm).
    Bump,
}

/// How the gust penetration distance x advances.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
pub enum GustAdvance {
    /// x = ∫ |v_air| dt from `start_s`, as the Simulink Discrete Wind Gust
    /// block (distance flown through the gust). v_air = vehicle velocity −
    /// (mean wind + turbulence); other gusts and wind events are excluded
    /// so gusts do not feed back on each other. A vehicle hovering in calm
    /// air gets no gust at all. The default, for fidelity to the block.
    /// Takes no parameters (written as an empty struct variant so that a
    /// stray key is rejected rather than ignored).
    Airspeed {},
    /// x = `speed_m_s`·(t − `start_s`): a frozen gust convected past the
    /// vehicle, typically at the mean wind speed; the way to get a gust in
    /// hover.
    Convection(ConvectionAdvance),
}

impl Default for GustAdvance {
    /// `{ kind = "airspeed" }`, as the Simulink block.
    fn default() -> Self {
        GustAdvance::Airspeed {}
    }
}

/// Parameters of [`GustAdvance::Convection`].
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ConvectionAdvance {
    /// Speed at which the gust front moves past the vehicle, m/s, in (0, 100].
    pub speed_m_s: f64,
}

/// One `[[disturbance.gusts]]` entry: a MIL-F-8785C discrete 1-cosine gust.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct GustConfig {
    /// World axis the gust velocity points along.
    pub axis: Axis,
    /// Gust amplitude Vm, m/s, in [-50, 50] (sign gives the direction).
    pub amplitude_m_s: f64,
    /// Gust length dm, m, in (0, 1e4].
    pub length_m: f64,
    /// Time the gust front reaches the vehicle, s, in [0, 1e6].
    pub start_s: f64,
    /// Profile; default `step`.
    #[serde(default)]
    pub shape: GustShape,
    /// Advance mode; default `{ kind = "airspeed" }`.
    #[serde(default)]
    pub advance: GustAdvance,
}

impl GustConfig {
    fn validate(&self, path: &str) -> Result<(), InvalidField> {
        check_range(
            &format!("{path}.amplitude_m_s"),
            self.amplitude_m_s,
            -MAX_WIND_M_S,
            MAX_WIND_M_S,
        )?;
        check_positive(
            &format!("{path}.length_m"),
            self.length_m,
            MAX_GUST_LENGTH_M,
        )?;
        check_range(&format!("{path}.start_s"), self.start_s, 0.0, MAX_TIME_S)?;
        match &self.advance {
            GustAdvance::Airspeed {} => Ok(()),
            GustAdvance::Convection(convection) => check_positive(
                &format!("{path}.advance.speed_m_s"),
                convection.speed_m_s,
                MAX_CONVECTION_SPEED_M_S,
            ),
        }
    }
}

/// NATO sea state of the deck motion model. Deserialised from the integer
/// 3, 4 or 5; anything else is rejected with a message listing those.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(try_from = "u8", into = "u8")]
pub enum SeaState {
    /// Sea state 3: Hs 0.5–1.25 m, Tp 5–7 s.
    Three,
    /// Sea state 4: Hs 1.25–2.5 m, Tp 7–10 s.
    Four,
    /// Sea state 5: Hs 2.5–4.0 m, Tp 10–13 s.
    Five,
}

/// The error for a sea state other than 3, 4 or 5.
#[derive(Clone, Copy, Debug, PartialEq, Eq, thiserror::Error)]
#[error("sea_state {0} is not modelled; allowed: 3, 4 or 5")]
pub struct UnsupportedSeaState(pub u8);

impl TryFrom<u8> for SeaState {
    type Error = UnsupportedSeaState;

    fn try_from(value: u8) -> Result<Self, Self::Error> {
        match value {
            3 => Ok(SeaState::Three),
            4 => Ok(SeaState::Four),
            5 => Ok(SeaState::Five),
            other => Err(UnsupportedSeaState(other)),
        }
    }
}

impl From<SeaState> for u8 {
    fn from(sea_state: SeaState) -> Self {
        match sea_state {
            SeaState::Three => 3,
            SeaState::Four => 4,
            SeaState::Five => 5,
        }
    }
}

/// `[disturbance.deck]`: a ship deck moving in heave, roll and pitch.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DeckConfig {
    /// Sea state 3, 4 or 5; selects representative amplitudes and periods.
    pub sea_state: SeaState,
    /// Mean deck centre (touchdown point) in the world frame, m, each
    /// component in [-1e4, 1e4]. Default zeros.
    #[serde(default)]
    pub position_world_m: [f64; 3],
}

impl DisturbanceConfig {
    /// The earliest event or gust start, s (what recovery is measured from
    /// by default); `None` without events and gusts. The same value as
    /// [`crate::DisturbanceModel::onset_s`] of the model built from this.
    pub fn onset_s(&self) -> Option<f64> {
        let event_starts = self.events.iter().map(EventConfig::start_s);
        let gust_starts = self.gusts.iter().map(|gust| gust.start_s);
        event_starts.chain(gust_starts).reduce(f64::min)
    }

    /// Checks every field and returns the first invalid one, with a dotted
    /// path rooted at `disturbance`. `dt_s` is the tick period, needed for
    /// the Nyquist limits and the Dryden stability condition; it must be in
    /// (0, 1] s and is reported as `dt_s` otherwise.
    pub fn validate(&self, dt_s: f64) -> Result<(), InvalidField> {
        check_positive("dt_s", dt_s, MAX_DT_S)?;
        check_range_each(
            "disturbance.mean_wind_world_m_s",
            &self.mean_wind_world_m_s,
            -MAX_WIND_M_S,
            MAX_WIND_M_S,
        )?;
        for (index, event) in self.events.iter().enumerate() {
            event.validate(&format!("disturbance.events[{index}]"), dt_s)?;
        }
        for (index, gust) in self.gusts.iter().enumerate() {
            gust.validate(&format!("disturbance.gusts[{index}]"))?;
        }
        if let Some(turbulence) = &self.turbulence {
            turbulence.validate("disturbance.turbulence", dt_s)?;
        }
        if let Some(deck) = &self.deck {
            check_range_each(
                "disturbance.deck.position_world_m",
                &deck.position_world_m,
                -MAX_DECK_POSITION_M,
                MAX_DECK_POSITION_M,
            )?;
        }
        Ok(())
    }
}
