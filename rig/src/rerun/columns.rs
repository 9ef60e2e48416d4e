//! The loop's side of a batch: [`TickColumns`] appends each tick record to
//! the columns Rerun is sent, in buffers reserved for the whole batch (a
//! few fixed-size appends per tick, nothing else), because Rerun copes
//! badly with 1 kHz row-by-row logging. The values are converted here once
//! (f64 → f32, the wind into the body frame, the deck's attitude into a
//! quaternion); the recorder's thread turns the buffers into Arrow arrays
//! without a copy.

use crate::sim::TickRecord;

use super::series::series;

/// Wind arrow length per unit wind speed, m per m/s: 10 m/s draws 1 m.
pub const WIND_ARROW_M_PER_M_S: f32 = 0.1;

/// Appends one tick's scalar values to their columns, one column per entry
/// of [`series`] and in that order (f64 → the recording's f32). Each column
/// takes a fixed number of values per tick, so every copy has a size known
/// at compile time (no per-value loop, no call to `memcpy`).
pub(super) fn push_scalars(record: &TickRecord, timing: bool, columns: &mut [Vec<f32>]) {
    let truth = &record.plant.truth;
    let debug = &record.command.debug;
    let disturbance = &record.disturbance;
    let mut columns = columns.iter_mut();
    for axis in 0..3 {
        put(
            &mut columns,
            [truth.euler_rpy_rad[axis], debug.attitude_ref_rpy_rad[axis]],
        );
    }
    put(&mut columns, debug.eso_z1_rad);
    put(&mut columns, debug.eso_z2_rad_s);
    put(&mut columns, debug.eso_z3_rad_s2);
    let [cmd_1, cmd_2, cmd_3, cmd_4] = record.command.rotor_speed_cmd_rad_s;
    let [esc_1, esc_2, esc_3, esc_4] = record.esc.rotor_speed_rad_s;
    put(
        &mut columns,
        [cmd_1, cmd_2, cmd_3, cmd_4, esc_1, esc_2, esc_3, esc_4],
    );
    put(&mut columns, disturbance.wind_world_m_s);
    put(&mut columns, disturbance.force_world_n);
    put(&mut columns, disturbance.torque_body_n_m);
    if timing {
        // Process order of TIMING_SERIES; ns → µs (a division, then the
        // recording's f32: 118 ns reads back as 0.118).
        let timings = [
            record.plant.timing,
            record.disturbance.timing,
            record.command.timing,
            record.esc.timing,
        ];
        let [late_1, late_2, late_3, late_4] = timings.map(|t| t.lateness_ns as f64 / 1000.0);
        let [run_1, run_2, run_3, run_4] = timings.map(|t| t.execution_ns as f64 / 1000.0);
        put(
            &mut columns,
            [late_1, late_2, late_3, late_4, run_1, run_2, run_3, run_4],
        );
    }
    debug_assert!(columns.next().is_none(), "a series column got no values");
}

/// Appends `values` to the next column.
fn put<const N: usize>(columns: &mut std::slice::IterMut<'_, Vec<f32>>, values: [f64; N]) {
    let column = columns.next();
    debug_assert!(column.is_some(), "more values than series columns");
    if let Some(column) = column {
        column.extend_from_slice(&values.map(|value| value as f32));
    }
}

/// A batch of ticks as the columns Rerun is sent, built on the control
/// loop's side in buffers reserved for the whole batch: per tick, a few
/// fixed-size appends and nothing else. The buffers become the Arrow arrays
/// on the recorder's thread without a copy.
pub struct TickColumns {
    /// The `tick` timeline: each row's tick.
    pub ticks: Vec<i64>,
    /// The `sim_time` timeline: each row's simulated time, ns.
    pub sim_time_ns: Vec<i64>,
    /// `series[i]` holds the values of the `i`-th of [`series`], row after
    /// row.
    pub series: Vec<Vec<f32>>,
    /// Vehicle position, x y z per tick, m (world).
    pub positions: Vec<f32>,
    /// Attitude, x y z w per tick (Rerun's quaternion order).
    pub rotations_xyzw: Vec<f32>,
    /// Reference position per tick, m (world): the trail's input.
    pub reference_positions: Vec<[f32; 3]>,
    /// Wind arrow, x y z per tick, m ([`WIND_ARROW_M_PER_M_S`]), body frame
    /// (`world_to_body`): it is a component of the vehicle's entity, whose
    /// transform turns it back into the world's directions. One entity
    /// fewer per tick: each repeats the row ids and both timelines.
    pub wind_arrows_body: Vec<f32>,
    /// The deck's rows: only ticks with a valid deck observation.
    pub deck: DeckColumns,
    timing: bool,
    capacity_ticks: usize,
}

/// Deck pose per tick it was observed (flat, as [`TickColumns`]).
#[derive(Default)]
pub struct DeckColumns {
    /// The tick of each row.
    pub ticks: Vec<i64>,
    /// The simulated time of each row, ns.
    pub sim_time_ns: Vec<i64>,
    /// Deck position, x y z per row, m (world).
    pub positions: Vec<f32>,
    /// Deck attitude, x y z w per row (roll and pitch, no yaw).
    pub rotations_xyzw: Vec<f32>,
}

/// `vector_world` in the body frame of attitude `attitude_wxyz` (the
/// rotation body → world the vehicle's Transform3D is logged with):
/// R(q)ᵀ v, i.e. v rotated by the conjugate quaternion.
fn world_to_body(attitude_wxyz: [f64; 4], vector_world: [f64; 3]) -> [f64; 3] {
    let [w, x, y, z] = attitude_wxyz;
    // Conjugate: (w, −u). v' = v + 2w (u' × v) + 2 u' × (u' × v).
    let u = [-x, -y, -z];
    let cross = |a: [f64; 3], b: [f64; 3]| {
        [
            a[1] * b[2] - a[2] * b[1],
            a[2] * b[0] - a[0] * b[2],
            a[0] * b[1] - a[1] * b[0],
        ]
    };
    let t = cross(u, vector_world).map(|value| 2.0 * value);
    let u_t = cross(u, t);
    [0, 1, 2].map(|axis| vector_world[axis] + w * t[axis] + u_t[axis])
}

fn to_f32<const N: usize>(vector: [f64; N]) -> [f32; N] {
    vector.map(|value| value as f32)
}

/// Deck attitude from roll and pitch (yaw 0: the deck frame is the ship's
/// heading), as `[x, y, z, w]`: q = q_y(pitch) ⊗ q_x(roll), ZYX order.
fn deck_rotation_xyzw(roll_rad: f64, pitch_rad: f64) -> [f32; 4] {
    let (sr, cr) = (0.5 * roll_rad).sin_cos();
    let (sp, cp) = (0.5 * pitch_rad).sin_cos();
    [
        (sr * cp) as f32,
        (cr * sp) as f32,
        (-sr * sp) as f32,
        (cr * cp) as f32,
    ]
}

impl TickColumns {
    /// Empty columns with room for `capacity_ticks` ticks (a batch grows
    /// past it without harm, by reallocating); `timing`: also the
    /// [`TIMING_SERIES`](super::TIMING_SERIES).
    pub fn new(timing: bool, capacity_ticks: usize) -> Self {
        Self {
            ticks: Vec::with_capacity(capacity_ticks),
            sim_time_ns: Vec::with_capacity(capacity_ticks),
            series: series(timing)
                .map(|(_, names)| Vec::with_capacity(capacity_ticks * names.len()))
                .collect(),
            positions: Vec::with_capacity(capacity_ticks * 3),
            rotations_xyzw: Vec::with_capacity(capacity_ticks * 4),
            reference_positions: Vec::with_capacity(capacity_ticks),
            wind_arrows_body: Vec::with_capacity(capacity_ticks * 3),
            deck: DeckColumns::default(),
            timing,
            capacity_ticks,
        }
    }

    /// Appends one tick: its scalars, poses, reference, wind arrow and (if
    /// the deck was observed) the deck's pose.
    pub fn push(&mut self, record: &TickRecord) {
        let tick = record.plant.stamp.tick as i64;
        let sim_time_ns = record.plant.stamp.sim_time_ns as i64;
        self.ticks.push(tick);
        self.sim_time_ns.push(sim_time_ns);
        push_scalars(record, self.timing, &mut self.series);
        let truth = &record.plant.truth;
        let position = to_f32(truth.position_world_m);
        self.positions.extend_from_slice(&position);
        let [w, x, y, z] = truth.attitude_wxyz;
        self.rotations_xyzw.extend_from_slice(&to_f32([x, y, z, w]));
        self.reference_positions
            .push(to_f32(record.command.debug.position_ref_world_m));
        let wind_body = world_to_body(truth.attitude_wxyz, record.disturbance.wind_world_m_s);
        self.wind_arrows_body
            .extend_from_slice(&to_f32(wind_body).map(|value| value * WIND_ARROW_M_PER_M_S));
        let deck = &record.disturbance.deck;
        if deck.is_valid() {
            if self.deck.ticks.capacity() == 0 {
                self.deck = DeckColumns::with_capacity(self.capacity_ticks);
            }
            self.deck.ticks.push(tick);
            self.deck.sim_time_ns.push(sim_time_ns);
            self.deck
                .positions
                .extend_from_slice(&to_f32(deck.position_world_m));
            self.deck
                .rotations_xyzw
                .extend_from_slice(&deck_rotation_xyzw(
                    deck.roll_pitch_rad[0],
                    deck.roll_pitch_rad[1],
                ));
        }
    }

    /// Ticks in the batch.
    pub fn len(&self) -> usize {
        self.ticks.len()
    }

    /// Whether the batch holds no tick.
    pub fn is_empty(&self) -> bool {
        self.ticks.is_empty()
    }

    /// Hands out the batch and starts an empty one of the same capacity.
    pub fn take(&mut self) -> Self {
        let empty = Self::new(self.timing, self.capacity_ticks);
        std::mem::replace(self, empty)
    }
}

impl DeckColumns {
    fn with_capacity(ticks: usize) -> Self {
        Self {
            ticks: Vec::with_capacity(ticks),
            sim_time_ns: Vec::with_capacity(ticks),
            positions: Vec::with_capacity(ticks * 3),
            rotations_xyzw: Vec::with_capacity(ticks * 4),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_series_gets_one_value_per_tick() {
        for timing in [false, true] {
            let mut columns = TickColumns::new(timing, 2);
            let mut record = TickRecord::default();
            for tick in 0..5 {
                record.plant.stamp.tick = tick;
                record.plant.truth.position_world_m = [tick as f64, 2.0, 3.0];
                record.plant.truth.attitude_wxyz = [1.0, 0.0, 0.0, 0.0];
                record.disturbance.wind_world_m_s = [10.0, 0.0, -20.0];
                record.command.debug.position_ref_world_m = [4.0, 5.0, 6.0];
                record.esc.timing.execution_ns = 1500;
                columns.push(&record);
            }
            assert_eq!(columns.series.len(), series(timing).count());
            for (column, (path, names)) in columns.series.iter().zip(series(timing)) {
                assert_eq!(column.len(), 5 * names.len(), "{path}");
            }
            if timing {
                // µs; lateness, then execution, in process order: the ESC
                // bridge's execution is the last line.
                let timing = columns.series.last().unwrap();
                assert_eq!(&timing[..8], &[0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.5]);
            }
            // Each tick's pose lands in its own columns, in tick order (the
            // batch grew past its reserved 2 ticks).
            assert_eq!(columns.positions.len(), 5 * 3);
            assert_eq!(&columns.positions[12..], &[4.0, 2.0, 3.0]);
            assert_eq!(columns.rotations_xyzw.len(), 5 * 4);
            assert_eq!(&columns.rotations_xyzw[..4], &[0.0, 0.0, 0.0, 1.0]);
            assert_eq!(columns.reference_positions, vec![[4.0, 5.0, 6.0]; 5]);
            // Level attitude: the body frame is the world's.
            assert_eq!(&columns.wind_arrows_body[12..], &[1.0, 0.0, -2.0]);
            assert!(columns.deck.ticks.is_empty(), "no deck, no deck rows");
            let batch = columns.take();
            assert_eq!(batch.len(), 5);
            assert!(columns.is_empty());
            assert_eq!(columns.series.len(), series(timing).count());
            assert!(columns.series.iter().all(Vec::is_empty));
        }
    }

    #[test]
    fn the_wind_in_the_body_frame_is_turned_back_by_the_vehicles_rotation() {
        // Yawed +90°: body x points along world y, so world +x is body −y.
        let half = std::f64::consts::FRAC_PI_4;
        let yawed = [half.cos(), 0.0, 0.0, half.sin()];
        let body = world_to_body(yawed, [1.0, 0.0, 0.0]);
        for (got, want) in body.iter().zip([0.0, -1.0, 0.0]) {
            assert!((got - want).abs() < 1e-12, "{body:?}");
        }
        // Any attitude: R(q) (Rᵀ(q) v) = v, and the length is kept.
        let norm = (0.9_f64 * 0.9 + 0.1 * 0.1 + 0.3 * 0.3 + 0.2 * 0.2).sqrt();
        let attitude = [0.9, 0.1, -0.3, 0.2].map(|value| value / norm);
        let wind = [3.0, -4.0, 1.5];
        let body = world_to_body(attitude, wind);
        let [w, x, y, z] = attitude;
        let back = world_to_body([w, -x, -y, -z], body);
        for (got, want) in back.iter().zip(wind) {
            assert!((got - want).abs() < 1e-12, "{back:?}");
        }
        let length = |v: [f64; 3]| v.iter().map(|value| value * value).sum::<f64>().sqrt();
        assert!((length(body) - length(wind)).abs() < 1e-12);
    }

    #[test]
    fn deck_rotation_is_a_unit_quaternion_that_matches_roll_then_pitch() {
        let [x, y, z, w] = deck_rotation_xyzw(0.1, -0.05);
        let norm = (x * x + y * y + z * z + w * w).sqrt();
        assert!((norm - 1.0).abs() < 1e-6, "{norm}");
        // Pure roll and pure pitch rotate about x and y.
        let [x, y, z, _] = deck_rotation_xyzw(0.2, 0.0);
        assert!(x > 0.0 && y == 0.0 && z == 0.0);
        let [x, y, z, _] = deck_rotation_xyzw(0.0, 0.2);
        assert!(x == 0.0 && y > 0.0 && z == 0.0);
    }
}
