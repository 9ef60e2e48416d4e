//! Pulse, step, sine and random events on force, torque and wind channels.
//!
//! Windows are decided on the tick grid, not by comparing floating-point
//! times: `start_s` and `start_s + duration_s` are converted once to the
//! first tick at or after them (a boundary within 1e-6 tick of a tick counts
//! as that tick, absorbing the rounding of k·dt). An event is active on
//! ticks `first_tick ≤ k < end_tick`, the half-open window
//! `[start_s, start_s + duration_s)`.

use nalgebra::Vector3;

use crate::config::{Channel, EventConfig};
use crate::noise::{GaussMarkov, GaussianSource, SourceKind, stream_rng};

/// Boundary tolerance in ticks; see the module docs.
const TICK_BOUNDARY_TOLERANCE: f64 = 1e-6;

/// The first tick whose time k·dt is at or after `time_s`.
pub(crate) fn first_tick_at_or_after(time_s: f64, dt_s: f64) -> u64 {
    // Float-to-int `as` saturates; validated times are far below u64::MAX ticks.
    (time_s / dt_s - TICK_BOUNDARY_TOLERANCE).ceil().max(0.0) as u64
}

/// Per-channel sums of all events at one tick.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub(crate) struct ChannelSums {
    pub(crate) force_world_n: Vector3<f64>,
    pub(crate) torque_body_n_m: Vector3<f64>,
    pub(crate) wind_world_m_s: Vector3<f64>,
}

impl ChannelSums {
    fn add(&mut self, channel: Channel, value: f64) {
        match channel {
            Channel::ForceX => self.force_world_n.x += value,
            Channel::ForceY => self.force_world_n.y += value,
            Channel::ForceZ => self.force_world_n.z += value,
            Channel::TorqueX => self.torque_body_n_m.x += value,
            Channel::TorqueY => self.torque_body_n_m.y += value,
            Channel::TorqueZ => self.torque_body_n_m.z += value,
            Channel::WindX => self.wind_world_m_s.x += value,
            Channel::WindY => self.wind_world_m_s.y += value,
            Channel::WindZ => self.wind_world_m_s.z += value,
        }
    }
}

#[derive(Clone, Debug)]
enum Waveform {
    /// Pulse and step: a constant inside the window.
    Constant { amplitude: f64 },
    /// amplitude·sin(ω·(t − start) + phase).
    Sine {
        amplitude: f64,
        angular_frequency_rad_s: f64,
        phase_rad: f64,
    },
    /// Gauss–Markov noise; stepped every tick from tick 0 whatever the
    /// window, so its stream does not depend on `start_s`. Boxed because
    /// the generator state is ~350 bytes and the other variants are tiny.
    Random { process: Box<GaussMarkov> },
}

/// One configured event, ready to sample.
#[derive(Clone, Debug)]
pub(crate) struct Event {
    channel: Channel,
    start_s: f64,
    first_tick: u64,
    /// Exclusive; `None` means until the end of the run.
    end_tick: Option<u64>,
    waveform: Waveform,
}

impl Event {
    /// Builds `config`, the `index`-th entry of `disturbance.events`; random
    /// events draw from the stream of (`scenario_seed`, event, `index`).
    pub(crate) fn new(config: &EventConfig, index: usize, scenario_seed: u64, dt_s: f64) -> Self {
        let start_s = config.start_s();
        let waveform = match config {
            EventConfig::Pulse(pulse) => Waveform::Constant {
                amplitude: pulse.amplitude,
            },
            EventConfig::Step(step) => Waveform::Constant {
                amplitude: step.amplitude,
            },
            EventConfig::Sine(sine) => Waveform::Sine {
                amplitude: sine.amplitude,
                angular_frequency_rad_s: std::f64::consts::TAU * sine.frequency_hz,
                phase_rad: sine.phase_rad,
            },
            EventConfig::Random(random) => {
                let correlation_per_tick = (-std::f64::consts::TAU * random.corner_hz * dt_s).exp();
                let gaussian =
                    GaussianSource::new(stream_rng(scenario_seed, SourceKind::Event, index as u64));
                Waveform::Random {
                    process: Box::new(GaussMarkov::new(
                        random.amplitude,
                        correlation_per_tick,
                        gaussian,
                    )),
                }
            }
        };
        Self {
            channel: config.channel(),
            start_s,
            first_tick: first_tick_at_or_after(start_s, dt_s),
            end_tick: config
                .duration_s()
                .map(|duration_s| first_tick_at_or_after(start_s + duration_s, dt_s)),
            waveform,
        }
    }

    pub(crate) fn start_s(&self) -> f64 {
        self.start_s
    }

    fn is_active(&self, tick: u64) -> bool {
        tick >= self.first_tick && self.end_tick.is_none_or(|end_tick| tick < end_tick)
    }

    /// Adds this event's value at (`tick`, `t_s`) to `sums`.
    pub(crate) fn accumulate(&mut self, tick: u64, t_s: f64, sums: &mut ChannelSums) {
        let active = self.is_active(tick);
        let value = match &mut self.waveform {
            Waveform::Random { process } => {
                // Stepped whether or not the window is open, so the value at a
                // tick is the same whatever the window.
                let value = process.advance_to(tick);
                if !active {
                    return;
                }
                value
            }
            _ if !active => return,
            Waveform::Constant { amplitude } => *amplitude,
            Waveform::Sine {
                amplitude,
                angular_frequency_rad_s,
                phase_rad,
            } => *amplitude * (*angular_frequency_rad_s * (t_s - self.start_s) + *phase_rad).sin(),
        };
        sums.add(self.channel, value);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::{PulseEvent, RandomEvent, SineEvent, StepEvent};

    const DT_S: f64 = 0.001;

    /// Value of a single event on its channel at `tick` after running every tick up to it.
    fn values_at(config: &EventConfig, ticks: &[u64]) -> Vec<f64> {
        let mut event = Event::new(config, 0, 1, DT_S);
        let last_tick = ticks.iter().copied().max().unwrap_or(0);
        let mut values = Vec::new();
        for tick in 0..=last_tick {
            let mut sums = ChannelSums::default();
            event.accumulate(tick, tick as f64 * DT_S, &mut sums);
            if ticks.contains(&tick) {
                let value = match config.channel() {
                    Channel::ForceX => sums.force_world_n.x,
                    Channel::TorqueY => sums.torque_body_n_m.y,
                    Channel::WindZ => sums.wind_world_m_s.z,
                    other => panic!("channel {other:?} not used in these tests"),
                };
                values.push(value);
            }
        }
        values
    }

    #[test]
    fn tick_boundaries_absorb_rounding() {
        assert_eq!(first_tick_at_or_after(2.0, DT_S), 2000);
        assert_eq!(first_tick_at_or_after(2.5, DT_S), 2500);
        assert_eq!(first_tick_at_or_after(0.3, 0.1), 3);
        assert_eq!(first_tick_at_or_after(2.0005, DT_S), 2001);
        assert_eq!(first_tick_at_or_after(0.0, DT_S), 0);
    }

    #[test]
    fn pulse_edges() {
        // start 2.0 s, duration 0.5 s at 1 kHz: on for ticks 2000..2500.
        let pulse = EventConfig::Pulse(PulseEvent {
            channel: Channel::TorqueY,
            start_s: 2.0,
            duration_s: 0.5,
            amplitude: 0.1,
        });
        let values = values_at(&pulse, &[1999, 2000, 2499, 2500]);
        assert_eq!(values, vec![0.0, 0.1, 0.1, 0.0]);
    }

    #[test]
    fn step_with_and_without_duration() {
        let open_ended = EventConfig::Step(StepEvent {
            channel: Channel::ForceX,
            start_s: 1.0,
            duration_s: None,
            amplitude: -2.0,
        });
        assert_eq!(
            values_at(&open_ended, &[999, 1000, 50_000]),
            vec![0.0, -2.0, -2.0]
        );
        let bounded = EventConfig::Step(StepEvent {
            duration_s: Some(3.0),
            ..match open_ended {
                EventConfig::Step(step) => step,
                _ => unreachable!(),
            }
        });
        assert_eq!(
            values_at(&bounded, &[999, 1000, 3999, 4000]),
            vec![0.0, -2.0, -2.0, 0.0]
        );
    }

    #[test]
    fn sine_values_at_chosen_points() {
        let amplitude = 2.0;
        let phase_rad = 0.3;
        let sine = EventConfig::Sine(SineEvent {
            channel: Channel::WindZ,
            start_s: 1.0,
            duration_s: Some(2.0),
            amplitude,
            frequency_hz: 1.0,
            phase_rad,
        });
        // t = start, start + quarter period, start + half period, window end.
        let values = values_at(&sine, &[999, 1000, 1250, 1500, 2999, 3000]);
        let expected = [
            0.0,
            amplitude * phase_rad.sin(),
            amplitude * phase_rad.cos(),
            -amplitude * phase_rad.sin(),
            amplitude * (std::f64::consts::TAU * 1.999 + phase_rad).sin(),
            0.0,
        ];
        for (value, expected) in values.iter().zip(expected) {
            assert!(
                (value - expected).abs() < 1e-9,
                "got {value}, expected {expected}"
            );
        }
    }

    #[test]
    fn random_event_is_gated_but_its_stream_ignores_start() {
        let random = |start_s| {
            EventConfig::Random(RandomEvent {
                channel: Channel::ForceX,
                start_s,
                duration_s: Some(1.0),
                amplitude: 1.0,
                corner_hz: 2.0,
            })
        };
        let early = values_at(&random(1.0), &[999, 1000, 1500, 2000]);
        let late = values_at(&random(1.4), &[1399, 1500]);
        assert_eq!(early[0], 0.0);
        assert_ne!(early[1], 0.0);
        assert_eq!(early[3], 0.0);
        assert_eq!(late[0], 0.0);
        // Tick 1500 is inside both windows and the streams are the same.
        assert_eq!(early[2].to_bits(), late[1].to_bits());
    }
}
