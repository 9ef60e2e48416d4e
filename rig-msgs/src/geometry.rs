//! The X airframe's rotor geometry, shared by the plant (which turns rotor
//! forces into a wrench) and the controller's mixer (which inverts that
//! map). One table, so the two cannot disagree about where a motor is or
//! which way it spins.
//!
//! Motor order is that of [`MOTOR_COUNT`](crate::MOTOR_COUNT): 1 front-right
//! CCW, 2 rear-left CCW, 3 front-left CW, 4 rear-right CW (PX4 quad-X
//! positions in the FLU body frame, seen from above).

use crate::MOTOR_COUNT;

/// Spin direction per motor: +1 counter-clockwise seen from above (angular
/// velocity along body +z), −1 clockwise. Motors 1 and 2 are CCW.
pub const SPIN_DIRECTION: [f64; MOTOR_COUNT] = [1.0, 1.0, -1.0, -1.0];

/// Rotor position signs (x, y) in the body frame, multiplied by the rotor
/// offset d: motor 1 front-right, 2 rear-left, 3 front-left, 4 rear-right.
pub const ROTOR_POSITION_SIGN: [(f64, f64); MOTOR_COUNT] =
    [(1.0, -1.0), (-1.0, 1.0), (1.0, 1.0), (-1.0, -1.0)];

/// Sign of each body torque (τx, τy, τz) in each rotor's force: a rotor at
/// (x, y) = (sx·d, sy·d) with thrust f along body +z gives τx = sy·d·f and
/// τy = −sx·d·f, and its drag torque yaws the body against its spin,
/// τz = −s·κ·f.
pub const TORQUE_SIGN: [[f64; 3]; MOTOR_COUNT] = {
    let mut signs = [[0.0; 3]; MOTOR_COUNT];
    let mut motor = 0;
    while motor < MOTOR_COUNT {
        let (x_sign, y_sign) = ROTOR_POSITION_SIGN[motor];
        signs[motor] = [y_sign, -x_sign, -SPIN_DIRECTION[motor]];
        motor += 1;
    }
    signs
};

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn torque_signs_are_the_documented_x_allocation() {
        // τx = d·(−f1 + f2 + f3 − f4), τy = d·(−f1 + f2 − f3 + f4),
        // τz = κ·(−f1 − f2 + f3 + f4).
        assert_eq!(
            TORQUE_SIGN,
            [
                [-1.0, -1.0, -1.0],
                [1.0, 1.0, -1.0],
                [1.0, -1.0, 1.0],
                [-1.0, 1.0, 1.0],
            ]
        );
    }
}
