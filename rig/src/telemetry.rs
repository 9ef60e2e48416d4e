//! `telemetry.csv`: one row per tick, SI units, radians.
//!
//! Row k holds the true plant state at t = k·1 ms, the references and
//! controller internals of command k, the rotor speeds the plant integrated
//! with from k to k+1 (`w1..w4`, the ESC answer to command k) and the
//! disturbance inputs of tick k. Motor numbering: 1 front-right CCW,
//! 2 rear-left CCW, 3 front-left CW, 4 rear-right CW.
//!
//! Floats are written with Rust's shortest round-trip formatting, so the file
//! is a deterministic function of the run (byte-identical for the same
//! scenario and seed) and reads back to the exact same bits.

use std::io::{self, Write};

use plant_proc::{RigidBodyModel, VehicleParams};
use rig_msgs::tick_time_s;

use crate::sim::TickRecord;

/// Column names, in order.
pub const COLUMNS: &[&str] = &[
    "tick",
    "t",
    "x",
    "y",
    "z",
    "vx",
    "vy",
    "vz",
    "roll",
    "pitch",
    "yaw",
    "p",
    "q",
    "r",
    "x_ref",
    "y_ref",
    "z_ref",
    "roll_ref",
    "pitch_ref",
    "yaw_ref",
    "w1",
    "w2",
    "w3",
    "w4",
    "w1_cmd",
    "w2_cmd",
    "w3_cmd",
    "w4_cmd",
    "roll_meas",
    "pitch_meas",
    "yaw_meas",
    "eso_z1_roll",
    "eso_z1_pitch",
    "eso_z1_yaw",
    "eso_z2_roll",
    "eso_z2_pitch",
    "eso_z2_yaw",
    "eso_z3_roll",
    "eso_z3_pitch",
    "eso_z3_yaw",
    "thrust_cmd",
    "thrust_achieved",
    "tau_x_cmd",
    "tau_y_cmd",
    "tau_z_cmd",
    "tau_x_achieved",
    "tau_y_achieved",
    "tau_z_achieved",
    "thrust_applied",
    "tau_x_applied",
    "tau_y_applied",
    "tau_z_applied",
    "wind_x",
    "wind_y",
    "wind_z",
    "force_x",
    "force_y",
    "force_z",
    "torque_x",
    "torque_y",
    "torque_z",
    "deck_z",
    "deck_roll",
    "deck_pitch",
    "in_contact",
    "saturated",
];

/// Number of float columns after `tick`.
const FLOAT_COLUMNS: usize = 63;
const _: () = assert!(COLUMNS.len() == 1 + FLOAT_COLUMNS + 2);

fn float_values(record: &TickRecord, model: &RigidBodyModel) -> [f64; FLOAT_COLUMNS] {
    let truth = &record.plant.truth;
    let measured = &record.plant.measured;
    let debug = &record.command.debug;
    let disturbance = &record.disturbance;
    let deck = &disturbance.deck;
    let [x, y, z] = truth.position_world_m;
    let [vx, vy, vz] = truth.velocity_world_m_s;
    let [roll, pitch, yaw] = truth.euler_rpy_rad;
    let [p, q, r] = truth.body_rate_rad_s;
    let reference = debug.position_ref_world_m;
    let attitude_ref = debug.attitude_ref_rpy_rad;
    let rotor = record.esc.rotor_speed_rad_s;
    let rotor_cmd = record.command.rotor_speed_cmd_rad_s;
    let meas = measured.euler_rpy_rad;
    let (z1, z2, z3) = (debug.eso_z1_rad, debug.eso_z2_rad_s, debug.eso_z3_rad_s2);
    let (torque_cmd, torque_ach) = (debug.torque_cmd_body_n_m, debug.torque_achieved_body_n_m);
    // What the plant applies from k to k+1: its own rotor model at w1..w4.
    // The `*_achieved` columns are the controller's mixer at its clamped
    // set-points, which differ from it by the motor lag (and by any model
    // error the scenario gives the controller).
    let applied = model.rotor_wrench(&rotor);
    let (wind, force, torque) = (
        disturbance.wind_world_m_s,
        disturbance.force_world_n,
        disturbance.torque_body_n_m,
    );
    [
        tick_time_s(record.plant.stamp.tick),
        x,
        y,
        z,
        vx,
        vy,
        vz,
        roll,
        pitch,
        yaw,
        p,
        q,
        r,
        reference[0],
        reference[1],
        reference[2],
        attitude_ref[0],
        attitude_ref[1],
        attitude_ref[2],
        rotor[0],
        rotor[1],
        rotor[2],
        rotor[3],
        rotor_cmd[0],
        rotor_cmd[1],
        rotor_cmd[2],
        rotor_cmd[3],
        meas[0],
        meas[1],
        meas[2],
        z1[0],
        z1[1],
        z1[2],
        z2[0],
        z2[1],
        z2[2],
        z3[0],
        z3[1],
        z3[2],
        debug.thrust_cmd_n,
        debug.thrust_achieved_n,
        torque_cmd[0],
        torque_cmd[1],
        torque_cmd[2],
        torque_ach[0],
        torque_ach[1],
        torque_ach[2],
        applied.thrust_n,
        applied.torque_body_n_m.x,
        applied.torque_body_n_m.y,
        applied.torque_body_n_m.z,
        wind[0],
        wind[1],
        wind[2],
        force[0],
        force[1],
        force[2],
        torque[0],
        torque[1],
        torque[2],
        if deck.is_valid() {
            deck.position_world_m[2]
        } else {
            0.0
        },
        deck.roll_pitch_rad[0],
        deck.roll_pitch_rad[1],
    ]
}

/// Streams telemetry rows to a writer.
pub struct TelemetryWriter<W: Write> {
    out: W,
    /// The simulated vehicle, for the applied wrench.
    model: RigidBodyModel,
}

impl<W: Write> TelemetryWriter<W> {
    /// Writes the header line; `vehicle` is the simulated airframe.
    pub fn new(mut out: W, vehicle: &VehicleParams) -> io::Result<Self> {
        writeln!(out, "{}", COLUMNS.join(","))?;
        Ok(Self {
            out,
            model: RigidBodyModel::new(vehicle),
        })
    }

    /// Writes the row of one tick.
    pub fn write(&mut self, record: &TickRecord) -> io::Result<()> {
        write!(self.out, "{}", record.plant.stamp.tick)?;
        for value in float_values(record, &self.model) {
            write!(self.out, ",{value}")?;
        }
        writeln!(
            self.out,
            ",{},{}",
            u8::from(record.plant.contact.is_in_contact()),
            u8::from(record.command.debug.is_saturated())
        )
    }

    /// Flushes and returns the writer.
    pub fn finish(mut self) -> io::Result<W> {
        self.out.flush()?;
        Ok(self.out)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn header_has_the_promised_leading_columns() {
        let header = COLUMNS.join(",");
        assert!(header.starts_with(
            "tick,t,x,y,z,vx,vy,vz,roll,pitch,yaw,p,q,r,x_ref,y_ref,z_ref,roll_ref,pitch_ref,yaw_ref,w1,w2,w3,w4"
        ));
    }

    #[test]
    fn a_row_has_one_value_per_column_and_reads_back_exactly() {
        let mut record = TickRecord::default();
        record.plant.stamp.tick = 7;
        record.plant.truth.position_world_m = [0.1, -2.0 / 3.0, 5.0];
        let mut writer = TelemetryWriter::new(Vec::new(), &VehicleParams::default()).unwrap();
        writer.write(&record).unwrap();
        let text = String::from_utf8(writer.finish().unwrap()).unwrap();
        let row = text.lines().nth(1).unwrap();
        let fields: Vec<&str> = row.split(',').collect();
        assert_eq!(fields.len(), COLUMNS.len());
        assert_eq!(fields[0], "7");
        assert_eq!(fields[1].parse::<f64>().unwrap(), 0.007);
        assert_eq!(fields[3].parse::<f64>().unwrap(), -2.0 / 3.0);
    }
}
