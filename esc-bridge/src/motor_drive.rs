//! Driving ESCs from the bench tools (`rig esc-test`, `rig esc-calibrate`),
//! as a pure core: a plan of throttle levels in, the frames' contents and
//! what the ESCs reported out. No socket, no clock: the shell passes the
//! time and every esc.Status in, and sends what [`MotorDrive::poll`] says.
//!
//! The same rules as a run: SafetyState SAFETY_OFF and ArmingStatus
//! FULLY_ARMED before the first command and at 10 Hz; every throttle through
//! the cap and the slew limit ([`Limiter`]); and every way out, the plan's
//! end or a stop asked for (Ctrl-C), ends in the [`StopSequence`]: zeros
//! for 300 ms, then disarm. Only the driven ESC indices get a throttle;
//! every other index on the bus gets zero in the same RawCommand.
//!
//! Each level of the plan is held `hold_us`; the esc.Status of its last
//! `measure_us` are its measurement (the settling before is not counted).

use crate::bridge::{Limiter, StopSequence, StopStep, ThrottleLimits};
use crate::dronecan::{EscStatus, NodeId, RawCommand};
use crate::sim::{RAW_COMMAND_MAX, rpm_to_speed};

/// Commands go out every this many µs (100 Hz: well inside any ESC's
/// command timeout).
pub const COMMAND_PERIOD_US: u64 = 10_000;
/// SafetyState/ArmingStatus go out every this many µs (10 Hz).
pub const ARMING_PERIOD_US: u64 = 100_000;

/// One throttle level.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Level {
    /// Throttle of every driven ESC, fraction of full scale, 0..=1.
    pub throttle: f64,
    /// How long it is held, µs.
    pub hold_us: u64,
    /// The last this many µs of the hold are measured.
    pub measure_us: u64,
}

/// What is driven and how.
#[derive(Clone, Debug)]
pub struct DriveConfig {
    /// The ESC indices given the plan's throttle.
    pub driven: Vec<u8>,
    /// RawCommand length: one slot past the highest ESC index on the bus,
    /// so every ESC hears an explicit zero.
    pub command_len: usize,
    /// The levels, in order.
    pub plan: Vec<Level>,
    /// The cap and the slew limit (per second of wall time).
    pub limits: ThrottleLimits,
}

/// What to send now.
#[derive(Clone, Debug, PartialEq)]
pub enum DriveStep {
    /// A RawCommand (arming first when `arm`); come back at `next_us`.
    Command {
        /// The command.
        command: RawCommand,
        /// Send SafetyState SAFETY_OFF and ArmingStatus FULLY_ARMED
        /// before it.
        arm: bool,
        /// When to call again, µs.
        next_us: u64,
    },
    /// ArmingStatus DISARMED and SafetyState SAFETY_ON; come back at
    /// `next_us`.
    Disarm {
        /// When to call again, µs.
        next_us: u64,
    },
    /// Over: send nothing more.
    Done,
}

/// The reports of one ESC index over a level's measuring window.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Measured {
    /// esc.Status reports in the window.
    pub count: u32,
    /// Mean speed, rad/s (|rpm|: the sign is the direction).
    pub mean_speed_rad_s: f64,
    /// Mean over the window's first half and its second half, rad/s: a
    /// steady motor has them equal.
    pub halves_rad_s: [f64; 2],
    /// Reports with a negative rpm (the ESC says it turns in reverse).
    pub negative: u32,
}

#[derive(Clone, Copy, Debug, Default)]
struct Sums {
    count: [u32; 2],
    sum: [f64; 2],
    negative: u32,
}

/// What one ESC index (driven or not) reported over the whole drive.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Seen {
    /// Its ESC index.
    pub esc_index: u8,
    /// The node that reported it last.
    pub node: NodeId,
    /// The highest |rpm| it reported.
    pub max_abs_rpm: i32,
    /// esc.Status reports.
    pub count: u64,
}

/// The drive's state.
pub struct MotorDrive {
    config: DriveConfig,
    limiter: Limiter,
    started_us: Option<u64>,
    next_arming_us: u64,
    stop: StopSequence,
    /// Per level, per driven index.
    sums: Vec<Vec<Sums>>,
    seen: Vec<Seen>,
}

impl MotorDrive {
    /// A drive of `config`, nothing sent yet.
    pub fn new(config: DriveConfig) -> Self {
        let limiter = Limiter::new(&config.limits, COMMAND_PERIOD_US as f64 * 1e-6, 0);
        let sums = vec![vec![Sums::default(); config.driven.len()]; config.plan.len()];
        Self {
            config,
            limiter,
            started_us: None,
            next_arming_us: 0,
            stop: StopSequence::default(),
            sums,
            seen: Vec::new(),
        }
    }

    /// The level running at `now_us` and how far into it, µs; none
    /// before the start and after the plan.
    fn level_at(&self, now_us: u64) -> Option<(usize, u64)> {
        let mut elapsed = now_us.checked_sub(self.started_us?)?;
        for (index, level) in self.config.plan.iter().enumerate() {
            if elapsed < level.hold_us {
                return Some((index, elapsed));
            }
            elapsed -= level.hold_us;
        }
        None
    }

    /// The whole plan's length, µs.
    pub fn plan_us(&self) -> u64 {
        self.config.plan.iter().map(|level| level.hold_us).sum()
    }

    /// What to send at `now_us`; `stop` asks for the stop sequence now
    /// (Ctrl-C, an error in the shell). The first call starts the plan.
    pub fn poll(&mut self, now_us: u64, stop: bool) -> DriveStep {
        let started_us = *self.started_us.get_or_insert(now_us);
        let level = self.level_at(now_us);
        if stop || level.is_none() || self.stop.started() {
            return match self.stop.step(now_us) {
                StopStep::Zero { next_us } => {
                    self.limiter.apply(0);
                    DriveStep::Command {
                        command: self.command(0),
                        arm: false,
                        next_us,
                    }
                }
                StopStep::Disarm { next_us } => DriveStep::Disarm { next_us },
                StopStep::Done => DriveStep::Done,
            };
        }
        let wanted = level.map_or(0.0, |(index, _)| self.config.plan[index].throttle);
        let wanted_raw = (wanted.clamp(0.0, 1.0) * f64::from(RAW_COMMAND_MAX)).round() as i16;
        let raw = self.limiter.apply(wanted_raw);
        let arm = now_us >= self.next_arming_us;
        if arm {
            self.next_arming_us = now_us.max(started_us) + ARMING_PERIOD_US;
        }
        DriveStep::Command {
            command: self.command(raw),
            arm,
            next_us: now_us + COMMAND_PERIOD_US,
        }
    }

    fn command(&self, raw: i16) -> RawCommand {
        let mut slots = [0i16; 20];
        for &index in &self.config.driven {
            if let Some(slot) = slots.get_mut(usize::from(index)) {
                *slot = raw;
            }
        }
        let len = self.config.command_len.clamp(1, slots.len());
        // At most 20 slots of 0..=8191: always encodable.
        RawCommand::new(&slots[..len]).unwrap_or_default()
    }

    /// Takes in an esc.Status from `node` received at `now_us`.
    pub fn on_status(&mut self, status: &EscStatus, node: NodeId, now_us: u64) {
        let abs_rpm = status.rpm.saturating_abs();
        match self
            .seen
            .iter_mut()
            .find(|seen| seen.esc_index == status.esc_index)
        {
            Some(seen) => {
                seen.node = node;
                seen.max_abs_rpm = seen.max_abs_rpm.max(abs_rpm);
                seen.count += 1;
            }
            None => self.seen.push(Seen {
                esc_index: status.esc_index,
                node,
                max_abs_rpm: abs_rpm,
                count: 1,
            }),
        }
        if self.stop.started() {
            return;
        }
        let Some((level_index, into_us)) = self.level_at(now_us) else {
            return;
        };
        let level = self.config.plan[level_index];
        let window_start = level.hold_us.saturating_sub(level.measure_us);
        let Some(driven) = self
            .config
            .driven
            .iter()
            .position(|&index| index == status.esc_index)
        else {
            return;
        };
        if into_us < window_start {
            return;
        }
        let half = usize::from(into_us - window_start >= level.measure_us / 2);
        let sums = &mut self.sums[level_index][driven];
        sums.count[half] += 1;
        sums.sum[half] += rpm_to_speed(abs_rpm);
        if status.rpm < 0 {
            sums.negative += 1;
        }
    }

    /// The measurement of each level, per driven index (in the order of
    /// `DriveConfig::driven`).
    pub fn measured(&self) -> Vec<Vec<Measured>> {
        self.sums
            .iter()
            .map(|level| {
                level
                    .iter()
                    .map(|sums| {
                        let mean = |half: usize| {
                            if sums.count[half] == 0 {
                                f64::NAN
                            } else {
                                sums.sum[half] / f64::from(sums.count[half])
                            }
                        };
                        let count = sums.count[0] + sums.count[1];
                        Measured {
                            count,
                            mean_speed_rad_s: if count == 0 {
                                f64::NAN
                            } else {
                                (sums.sum[0] + sums.sum[1]) / f64::from(count)
                            },
                            halves_rad_s: [mean(0), mean(1)],
                            negative: sums.negative,
                        }
                    })
                    .collect()
            })
            .collect()
    }

    /// Every ESC index that reported, driven or not, in index order.
    pub fn seen(&self) -> Vec<Seen> {
        let mut seen = self.seen.clone();
        seen.sort_by_key(|seen| seen.esc_index);
        seen
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn drive(stop_at_us: Option<u64>) -> (MotorDrive, Vec<(u64, DriveStep)>) {
        let mut drive = MotorDrive::new(DriveConfig {
            driven: vec![2],
            command_len: 4,
            plan: vec![Level {
                throttle: 0.1,
                hold_us: 1_000_000,
                measure_us: 500_000,
            }],
            limits: ThrottleLimits {
                cap: 0.15,
                slew_per_s: 0.5,
            },
        });
        let mut steps = Vec::new();
        let mut now_us = 5_000;
        loop {
            let stop = stop_at_us.is_some_and(|at| now_us >= at);
            let step = drive.poll(now_us, stop);
            let next_us = match &step {
                DriveStep::Command { next_us, .. } | DriveStep::Disarm { next_us } => *next_us,
                DriveStep::Done => break,
            };
            steps.push((now_us, step));
            now_us = next_us;
        }
        (drive, steps)
    }

    fn slots(step: &DriveStep) -> Option<Vec<i16>> {
        match step {
            DriveStep::Command { command, .. } => Some(command.commands().to_vec()),
            _ => None,
        }
    }

    #[test]
    fn only_the_driven_index_turns_slewed_up_and_the_end_is_zero_then_disarm() {
        let (_, steps) = drive(None);
        // Armed first, with the first command.
        assert!(matches!(steps[0].1, DriveStep::Command { arm: true, .. }));
        let target = (0.1f64 * 8191.0).round() as i16;
        let step_raw = (0.5f64 * 0.01 * 8191.0).round() as i16;
        let mut previous = 0;
        for (_, step) in &steps {
            let Some(slots) = slots(step) else { continue };
            assert_eq!(slots.len(), 4);
            assert_eq!([slots[0], slots[1], slots[3]], [0, 0, 0]);
            assert!(slots[2] <= target);
            assert!(
                slots[2] - previous <= step_raw,
                "slew {previous} → {}",
                slots[2]
            );
            previous = slots[2];
        }
        assert!(
            steps
                .iter()
                .any(|(_, s)| slots(s).is_some_and(|v| v[2] == target))
        );
        // The plan's end: zeros for ≥ 300 ms, then three disarms, nothing after.
        let first_zero = steps
            .iter()
            .position(|(at, s)| *at >= 1_005_000 && slots(s).is_some_and(|v| v[2] == 0))
            .unwrap();
        let disarms: Vec<_> = steps
            .iter()
            .filter(|(_, s)| matches!(s, DriveStep::Disarm { .. }))
            .collect();
        assert_eq!(disarms.len(), 3);
        assert!(disarms[0].0 - steps[first_zero].0 >= 300_000);
        assert!(matches!(steps.last().unwrap().1, DriveStep::Disarm { .. }));
        assert!(
            steps[first_zero..]
                .iter()
                .all(|(_, s)| slots(s).is_none_or(|v| v.iter().all(|&x| x == 0)))
        );
    }

    #[test]
    fn a_stop_asked_for_cuts_the_plan_short_with_the_same_sequence() {
        let (_, steps) = drive(Some(200_000));
        let stop = steps.iter().position(|(at, _)| *at >= 200_000).unwrap();
        assert!(
            steps[stop..]
                .iter()
                .all(|(_, s)| slots(s).is_none_or(|v| v.iter().all(|&x| x == 0)))
        );
        let disarms = steps
            .iter()
            .filter(|(_, s)| matches!(s, DriveStep::Disarm { .. }))
            .count();
        assert_eq!(disarms, 3);
        assert!(steps.last().unwrap().0 < 600_000);
    }

    #[test]
    fn status_in_the_window_is_measured_and_other_indices_are_seen() {
        let mut drive = MotorDrive::new(DriveConfig {
            driven: vec![1],
            command_len: 2,
            plan: vec![Level {
                throttle: 0.1,
                hold_us: 1_000_000,
                measure_us: 400_000,
            }],
            limits: ThrottleLimits::default(),
        });
        drive.poll(0, false);
        let node = NodeId::new(30).unwrap();
        let status = |esc_index, rpm| EscStatus {
            error_count: 0,
            voltage_v: 16.0,
            current_a: f32::NAN,
            temperature_k: f32::NAN,
            rpm,
            power_rating_pct: 10,
            esc_index,
        };
        // Settling: not measured.
        drive.on_status(&status(1, 100), node, 500_000);
        // The window's halves.
        drive.on_status(&status(1, 1000), node, 700_000);
        drive.on_status(&status(1, -1200), node, 900_000);
        drive.on_status(&status(0, 40), NodeId::new(31).unwrap(), 900_000);
        let measured = drive.measured()[0][0];
        assert_eq!(measured.count, 2);
        assert_eq!(measured.negative, 1);
        assert!((measured.mean_speed_rad_s - rpm_to_speed(1100)).abs() < 1e-9);
        assert!((measured.halves_rad_s[0] - rpm_to_speed(1000)).abs() < 1e-9);
        let seen = drive.seen();
        assert_eq!(seen.len(), 2);
        assert_eq!((seen[0].esc_index, seen[0].max_abs_rpm), (0, 40));
        assert_eq!((seen[1].esc_index, seen[1].max_abs_rpm), (1, 1200));
    }
}
