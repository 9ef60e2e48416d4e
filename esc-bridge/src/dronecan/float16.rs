//! IEEE 754 binary16 conversion, ported from libcanard
//! (`canardConvertNativeFloatToFloat16` / `canardConvertFloat16ToNativeFloat`).
//!
//! libcanard, libuavcan and pydronecan all use this "magic multiply"
//! routine, which differs from IEEE round-to-nearest-even (and so from the
//! `half` crate) in two places (`docs/can.md`, float16): exact ties round *away from
//! zero*, and NaN becomes 0x7FFF. Porting it bit for bit keeps our frames
//! identical to what the ESC firmware and pydronecan produce.

/// Largest finite float16 value.
pub const FLOAT16_MAX: f32 = 65504.0;

/// f32 bit pattern of +infinity.
const F32_INFINITY_BITS: u32 = 255 << 23;
/// f32 bit pattern that, after the exponent shift, is float16 +infinity.
const F16_INFINITY_BITS_IN_F32: u32 = 31 << 23;
/// 2^-112: moves an f32 exponent (bias 127) onto the float16 bias (15).
const EXPONENT_SHIFT_DOWN: f32 = f32::from_bits(15 << 23);
/// Clears the 12 mantissa bits below the float16 rounding bit; subtracting
/// it (mod 2^32) adds 0x1000, half a float16 ulp: round half away from zero.
const ROUND_MASK: u32 = 0xFFFF_F000;
/// 2^112: the inverse exponent shift for decoding.
const EXPONENT_SHIFT_UP: f32 = f32::from_bits((254 - 15) << 23);
/// Smallest shifted value that came from an all-ones float16 exponent.
const WAS_INFINITY_OR_NAN: f32 = f32::from_bits((127 + 16) << 23);

/// Converts to float16 bits exactly as libcanard does: no saturation
/// (values ≥ 65520 become ±infinity), ties away from zero, NaN → 0x7FFF.
pub fn f32_to_f16_bits(value: f32) -> u16 {
    let bits = value.to_bits();
    let sign = bits & 0x8000_0000;
    let magnitude = bits ^ sign;
    let unsigned = if magnitude >= F32_INFINITY_BITS {
        if magnitude > F32_INFINITY_BITS {
            0x7FFF
        } else {
            0x7C00
        }
    } else {
        let scaled = f32::from_bits(magnitude & ROUND_MASK) * EXPONENT_SHIFT_DOWN;
        let rounded = scaled.to_bits().wrapping_sub(ROUND_MASK);
        (rounded.min(F16_INFINITY_BITS_IN_F32) >> 13) as u16
    };
    unsigned | (sign >> 16) as u16
}

/// Converts float16 bits to f32 (exact; libcanard's routine).
pub fn f16_bits_to_f32(bits: u16) -> f32 {
    let shifted = f32::from_bits(u32::from(bits & 0x7FFF) << 13) * EXPONENT_SHIFT_UP;
    let mut out = shifted.to_bits();
    if shifted >= WAS_INFINITY_OR_NAN {
        out |= F32_INFINITY_BITS;
    }
    out |= u32::from(bits & 0x8000) << 16;
    f32::from_bits(out)
}

/// The DSDL `saturated` cast for float16: finite values clamp to ±65504,
/// infinities and NaN pass through (libuavcan's rule; pydronecan also clamps
/// infinities, libcanard-generated code does not clamp at all).
pub fn saturate_to_f16_range(value: f32) -> f32 {
    if value.is_finite() {
        value.clamp(-FLOAT16_MAX, FLOAT16_MAX)
    } else {
        value
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Independent IEEE decoding of a finite float16, in f64.
    fn reference_value(bits: u16) -> f64 {
        let sign = if bits & 0x8000 != 0 { -1.0 } else { 1.0 };
        let exponent = i32::from((bits >> 10) & 0x1F);
        let mantissa = f64::from(bits & 0x3FF);
        let magnitude = if exponent == 0 {
            mantissa * 2f64.powi(-24)
        } else {
            (1.0 + mantissa / 1024.0) * 2f64.powi(exponent - 15)
        };
        sign * magnitude
    }

    fn is_finite_f16(bits: u16) -> bool {
        bits & 0x7C00 != 0x7C00
    }

    #[test]
    fn libcanard_reference_values() {
        assert_eq!(f32_to_f16_bits(0.0), 0x0000);
        assert_eq!(f32_to_f16_bits(-0.0), 0x8000);
        assert_eq!(f32_to_f16_bits(1.0), 0x3C00);
        assert_eq!(f32_to_f16_bits(-2.0), 0xC000);
        assert_eq!(f32_to_f16_bits(999_999.0), 0x7C00);
        assert_eq!(f32_to_f16_bits(-65519.0), 0xFBFF);
        assert_eq!(f32_to_f16_bits(65504.0), 0x7BFF);
        assert_eq!(f32_to_f16_bits(f32::INFINITY), 0x7C00);
        assert_eq!(f32_to_f16_bits(f32::NEG_INFINITY), 0xFC00);
        assert_eq!(f32_to_f16_bits(f32::NAN), 0x7FFF);
        assert_eq!(f32_to_f16_bits(-f32::NAN), 0xFFFF);

        assert_eq!(f16_bits_to_f32(0x3C00), 1.0);
        assert_eq!(f16_bits_to_f32(0xC000), -2.0);
        assert_eq!(f16_bits_to_f32(0xFBFF), -65504.0);
        assert_eq!(f16_bits_to_f32(0x7C00), f32::INFINITY);
        assert_eq!(f16_bits_to_f32(0xFC00), f32::NEG_INFINITY);
        assert!(f16_bits_to_f32(0x7FFF).is_nan());
        assert!(f16_bits_to_f32(0x7E00).is_nan());
    }

    #[test]
    fn reference_tie_rounds_away_from_zero() {
        // `docs/can.md`, float16: f32 0x3E415000 is exactly halfway between 0x320A and
        // 0x320B; IEEE (and `half`) would give 0x320A.
        assert_eq!(f32_to_f16_bits(f32::from_bits(0x3E41_5000)), 0x320B);
        assert_eq!(f32_to_f16_bits(f32::from_bits(0xBE41_5000)), 0xB20B);
    }

    #[test]
    fn decoding_is_exact_for_every_finite_value() {
        for bits in 0..=u16::MAX {
            if is_finite_f16(bits) {
                let decoded = f16_bits_to_f32(bits);
                assert_eq!(f64::from(decoded), reference_value(bits), "{bits:#06x}");
                assert_eq!(f32_to_f16_bits(decoded), bits, "round trip {bits:#06x}");
            } else if bits & 0x03FF == 0 {
                assert!(f16_bits_to_f32(bits).is_infinite());
            } else {
                assert!(f16_bits_to_f32(bits).is_nan());
                assert_eq!(
                    f32_to_f16_bits(f16_bits_to_f32(bits)),
                    0x7FFF | (bits & 0x8000)
                );
            }
        }
    }

    #[test]
    fn every_midpoint_rounds_away_from_zero_and_neighbours_round_to_nearest() {
        // For each pair of adjacent positive finite float16 values, the
        // exact midpoint (representable in f32) goes to the larger one, and
        // the f32 values just either side of it go to the nearer one.
        for low in 0u16..0x7BFF {
            let high = low + 1;
            let midpoint = ((reference_value(low) + reference_value(high)) / 2.0) as f32;
            assert_eq!(f32_to_f16_bits(midpoint), high, "midpoint above {low:#06x}");
            assert_eq!(f32_to_f16_bits(-midpoint), high | 0x8000);
            let below = f32::from_bits(midpoint.to_bits() - 1);
            assert_eq!(
                f32_to_f16_bits(below),
                low,
                "just below midpoint {low:#06x}"
            );
            let above = f32::from_bits(midpoint.to_bits() + 1);
            assert_eq!(
                f32_to_f16_bits(above),
                high,
                "just above midpoint {low:#06x}"
            );
        }
        // Past the midpoint between 65504 and the next (absent) value: inf.
        assert_eq!(f32_to_f16_bits(65519.0), 0x7BFF);
        assert_eq!(f32_to_f16_bits(65520.0), 0x7C00);
    }

    #[test]
    fn saturation_clamps_only_finite_values() {
        assert_eq!(saturate_to_f16_range(1.0e9), FLOAT16_MAX);
        assert_eq!(saturate_to_f16_range(-1.0e9), -FLOAT16_MAX);
        assert_eq!(saturate_to_f16_range(12.5), 12.5);
        assert_eq!(saturate_to_f16_range(f32::INFINITY), f32::INFINITY);
        assert!(saturate_to_f16_range(f32::NAN).is_nan());
    }
}
