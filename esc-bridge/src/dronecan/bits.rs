//! The DroneCAN v0 bit stream (`docs/can.md`, Bit packing).
//!
//! v0 fills each output byte from bit 7 down to bit 0, but a scalar is not
//! simply written MSB-first: its n-bit two's-complement value is split into
//! little-endian bytes, every full byte is emitted as 8 bits MSB-first and
//! the final partial byte contributes its low (n mod 8) bits MSB-first.
//! That is exactly what libcanard's `canardEncodeScalar` does, and it is
//! *not* the LSB-first packing of Cyphal v1, so no v1 bit codec can be
//! reused. Fields are not aligned; the last byte is zero-padded.
//!
//! Writing goes bit by bit: the largest payload the bridge sends is 280
//! bits, so clarity wins over a byte-aligned fast path.

use super::float16::{f16_bits_to_f32, f32_to_f16_bits, saturate_to_f16_range};
use super::{DecodeError, EncodeError};

/// Mask of the low `bit_length` bits (1..=64).
const fn low_bits_mask(bit_length: u8) -> u64 {
    if bit_length >= 64 {
        u64::MAX
    } else {
        (1u64 << bit_length) - 1
    }
}

/// Serialises scalars into a caller-provided buffer.
#[derive(Debug)]
pub struct BitWriter<'a> {
    buffer: &'a mut [u8],
    bit_position: usize,
}

impl<'a> BitWriter<'a> {
    /// A writer at bit 0 of `buffer`. The buffer need not be zeroed: every
    /// bit is written explicitly and [`BitWriter::finish`] clears the padding.
    pub fn new(buffer: &'a mut [u8]) -> Self {
        Self {
            buffer,
            bit_position: 0,
        }
    }

    /// Bits written so far.
    pub fn bit_position(&self) -> usize {
        self.bit_position
    }

    /// Writes the low `bit_length` bits of `value` (higher bits are
    /// discarded, like a DSDL `truncated` cast).
    pub fn write_unsigned(&mut self, value: u64, bit_length: u8) -> Result<(), EncodeError> {
        self.reserve(bit_length)?;
        let value = value & low_bits_mask(bit_length);
        let full_bytes = bit_length / 8;
        for byte_index in 0..full_bytes {
            self.put_bits((value >> (8 * u32::from(byte_index))) as u8, 8);
        }
        let partial_bits = bit_length % 8;
        if partial_bits != 0 {
            self.put_bits((value >> (8 * u32::from(full_bytes))) as u8, partial_bits);
        }
        Ok(())
    }

    /// Writes the `bit_length`-bit two's complement of `value`, truncated.
    pub fn write_signed(&mut self, value: i64, bit_length: u8) -> Result<(), EncodeError> {
        // Reinterpreting as unsigned keeps the two's-complement bits.
        self.write_unsigned(value as u64, bit_length)
    }

    /// Writes `value` clamped to the unsigned `bit_length`-bit range
    /// (DSDL `saturated`, the default cast mode).
    pub fn write_unsigned_saturated(
        &mut self,
        value: u64,
        bit_length: u8,
    ) -> Result<(), EncodeError> {
        check_bit_length(bit_length)?;
        self.write_unsigned(value.min(low_bits_mask(bit_length)), bit_length)
    }

    /// Writes `value` clamped to the signed `bit_length`-bit range
    /// (DSDL `saturated`, the default cast mode).
    pub fn write_signed_saturated(
        &mut self,
        value: i64,
        bit_length: u8,
    ) -> Result<(), EncodeError> {
        check_bit_length(bit_length)?;
        let (min, max) = signed_range(bit_length);
        self.write_signed(value.clamp(min, max), bit_length)
    }

    /// Writes a DSDL `bool`: one bit, 1 for true.
    pub fn write_bool(&mut self, value: bool) -> Result<(), EncodeError> {
        self.write_unsigned(u64::from(value), 1)
    }

    /// Writes a DSDL `saturated float16`: finite values beyond ±65504 clamp
    /// to ±65504 (as libuavcan and pydronecan do), then libcanard's
    /// conversion rounds (ties away from zero) and maps NaN to 0x7FFF.
    pub fn write_float16(&mut self, value: f32) -> Result<(), EncodeError> {
        let bits = f32_to_f16_bits(saturate_to_f16_range(value));
        self.write_unsigned(u64::from(bits), 16)
    }

    /// Writes `bytes` as `uint8` items, in order.
    pub fn write_bytes(&mut self, bytes: &[u8]) -> Result<(), EncodeError> {
        for &byte in bytes {
            self.write_unsigned(u64::from(byte), 8)?;
        }
        Ok(())
    }

    /// Zero-pads the last byte and returns the number of bytes used.
    pub fn finish(self) -> usize {
        let used_bits_in_last_byte = self.bit_position % 8;
        if used_bits_in_last_byte != 0
            && let Some(last) = self.buffer.get_mut(self.bit_position / 8)
        {
            *last &= !(0xFFu8 >> used_bits_in_last_byte);
        }
        self.bit_position.div_ceil(8)
    }

    /// Checks that `bit_length` more bits fit, so a field is never written
    /// halfway.
    fn reserve(&self, bit_length: u8) -> Result<(), EncodeError> {
        check_bit_length(bit_length)?;
        let end = self.bit_position + usize::from(bit_length);
        if end > self.buffer.len() * 8 {
            return Err(EncodeError::BufferTooSmall {
                needed: end.div_ceil(8),
                available: self.buffer.len(),
            });
        }
        Ok(())
    }

    /// Emits the low `count` bits of `value`, most significant first.
    fn put_bits(&mut self, value: u8, count: u8) {
        for shift in (0..count).rev() {
            self.put_bit((value >> shift) & 1 != 0);
        }
    }

    fn put_bit(&mut self, bit: bool) {
        let mask = 0x80u8 >> (self.bit_position % 8);
        // `reserve` guarantees the byte exists; `get_mut` keeps that a
        // non-panicking invariant rather than an index.
        if let Some(byte) = self.buffer.get_mut(self.bit_position / 8) {
            if bit {
                *byte |= mask;
            } else {
                *byte &= !mask;
            }
        }
        self.bit_position += 1;
    }
}

/// Deserialises scalars from a payload.
#[derive(Clone, Debug)]
pub struct BitReader<'a> {
    payload: &'a [u8],
    bit_position: usize,
}

impl<'a> BitReader<'a> {
    /// A reader at bit 0 of `payload`.
    pub fn new(payload: &'a [u8]) -> Self {
        Self {
            payload,
            bit_position: 0,
        }
    }

    /// Bits read so far.
    pub fn bit_position(&self) -> usize {
        self.bit_position
    }

    /// Bits left in the payload (the last byte's padding included).
    pub fn remaining_bits(&self) -> usize {
        (self.payload.len() * 8).saturating_sub(self.bit_position)
    }

    /// Reads an unsigned `bit_length`-bit field.
    pub fn read_unsigned(&mut self, bit_length: u8) -> Result<u64, DecodeError> {
        if !(1..=64).contains(&bit_length) {
            return Err(DecodeError::InvalidBitLength { bits: bit_length });
        }
        if usize::from(bit_length) > self.remaining_bits() {
            return Err(DecodeError::PayloadTooShort {
                needed_bits: self.bit_position + usize::from(bit_length),
                available_bits: self.payload.len() * 8,
            });
        }
        let mut value = 0u64;
        let full_bytes = bit_length / 8;
        for byte_index in 0..full_bytes {
            value |= u64::from(self.take_bits(8)) << (8 * u32::from(byte_index));
        }
        let partial_bits = bit_length % 8;
        if partial_bits != 0 {
            value |= u64::from(self.take_bits(partial_bits)) << (8 * u32::from(full_bytes));
        }
        Ok(value)
    }

    /// Reads a signed `bit_length`-bit field and sign-extends it.
    pub fn read_signed(&mut self, bit_length: u8) -> Result<i64, DecodeError> {
        let raw = self.read_unsigned(bit_length)?;
        let sign_bit = 1u64 << (bit_length - 1);
        let extended = if raw & sign_bit != 0 {
            raw | !low_bits_mask(bit_length)
        } else {
            raw
        };
        // Reinterpreting the sign-extended bits is the two's-complement value.
        Ok(extended as i64)
    }

    /// Reads a DSDL `bool` (one bit).
    pub fn read_bool(&mut self) -> Result<bool, DecodeError> {
        Ok(self.read_unsigned(1)? != 0)
    }

    /// Reads a float16 field; the conversion is exact.
    pub fn read_float16(&mut self) -> Result<f32, DecodeError> {
        Ok(f16_bits_to_f32(self.read_unsigned(16)? as u16))
    }

    /// Fills `out` with `uint8` items, in order.
    pub fn read_bytes(&mut self, out: &mut [u8]) -> Result<(), DecodeError> {
        for byte in out {
            *byte = self.read_unsigned(8)? as u8;
        }
        Ok(())
    }

    /// Takes `count` (1..=8) bits, the first one becoming the most
    /// significant of the result.
    fn take_bits(&mut self, count: u8) -> u8 {
        let mut value = 0u8;
        for _ in 0..count {
            let byte = self
                .payload
                .get(self.bit_position / 8)
                .copied()
                .unwrap_or(0);
            let bit = (byte >> (7 - self.bit_position % 8)) & 1;
            value = (value << 1) | bit;
            self.bit_position += 1;
        }
        value
    }
}

fn check_bit_length(bit_length: u8) -> Result<(), EncodeError> {
    if (1..=64).contains(&bit_length) {
        Ok(())
    } else {
        Err(EncodeError::InvalidBitLength { bits: bit_length })
    }
}

/// The range of a signed `bit_length`-bit integer (1..=64).
const fn signed_range(bit_length: u8) -> (i64, i64) {
    if bit_length >= 64 {
        (i64::MIN, i64::MAX)
    } else {
        let max = (1i64 << (bit_length - 1)) - 1;
        (-max - 1, max)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    use rig_msgs::noise::SplitMix64;

    #[test]
    fn spec_figure_example() {
        // Spec figure: 0xBEDA as 12 bits, -1 as 3, -5 as 4, -1 as 2, 0x88
        // as 4 bits (the figure truncates, so 0xBEDA → 0xEDA, 0x88 → 0x8).
        let mut buffer = [0xAAu8; 4];
        let mut writer = BitWriter::new(&mut buffer);
        writer.write_unsigned(0xBEDA, 12).unwrap();
        writer.write_signed(-1, 3).unwrap();
        writer.write_signed(-5, 4).unwrap();
        writer.write_signed(-1, 2).unwrap();
        writer.write_unsigned(0x88, 4).unwrap();
        assert_eq!(writer.bit_position(), 25);
        assert_eq!(writer.finish(), 4);
        assert_eq!(buffer, [0xDA, 0xEF, 0x7C, 0x00]);

        let mut reader = BitReader::new(&buffer);
        assert_eq!(reader.read_unsigned(12), Ok(0xEDA));
        assert_eq!(reader.read_signed(3), Ok(-1));
        assert_eq!(reader.read_signed(4), Ok(-5));
        assert_eq!(reader.read_signed(2), Ok(-1));
        assert_eq!(reader.read_unsigned(4), Ok(0x8));
        assert_eq!(reader.remaining_bits(), 7);
    }

    #[test]
    fn reference_raw_command_walkthrough() {
        // The worked example of `docs/can.md`: 1000 and 2000 as int14 →
        // E8 0F 40 7…; with only two commands the low nibble of the fourth
        // byte is padding.
        let mut buffer = [0u8; 4];
        let mut writer = BitWriter::new(&mut buffer);
        writer.write_signed(1000, 14).unwrap();
        writer.write_signed(2000, 14).unwrap();
        assert_eq!(writer.finish(), 4);
        assert_eq!(buffer, [0xE8, 0x0F, 0x40, 0x70]);
    }

    /// The signed value whose low `bit_length` bits are `value`.
    fn sign_extend(value: u64, bit_length: u8) -> i64 {
        let shift = 64 - u32::from(bit_length);
        ((value << shift) as i64) >> shift
    }

    #[test]
    fn random_field_sequences_round_trip() {
        let mut rng = SplitMix64(0x5EED);
        for _ in 0..2000 {
            let mut fields = [(0u8, false, 0u64); 16];
            let mut total_bits = 0usize;
            for field in &mut fields {
                let bit_length = (rng.next_u64() % 64) as u8 + 1;
                let signed = rng.next_u64().is_multiple_of(2) && bit_length > 1;
                let value = rng.next_u64() & low_bits_mask(bit_length);
                *field = (bit_length, signed, value);
                total_bits += usize::from(bit_length);
            }
            let mut buffer = [0u8; 128];
            let mut writer = BitWriter::new(&mut buffer);
            for &(bit_length, signed, value) in &fields {
                if signed {
                    writer
                        .write_signed(sign_extend(value, bit_length), bit_length)
                        .unwrap();
                } else {
                    writer.write_unsigned(value, bit_length).unwrap();
                }
            }
            assert_eq!(writer.finish(), total_bits.div_ceil(8));
            let mut reader = BitReader::new(&buffer);
            for &(bit_length, signed, value) in &fields {
                if signed {
                    assert_eq!(
                        reader.read_signed(bit_length),
                        Ok(sign_extend(value, bit_length))
                    );
                } else {
                    assert_eq!(reader.read_unsigned(bit_length), Ok(value));
                }
            }
        }
    }

    #[test]
    fn byte_aligned_scalars_are_little_endian() {
        let mut buffer = [0u8; 8];
        let mut writer = BitWriter::new(&mut buffer);
        writer.write_unsigned(0x1234_5678, 32).unwrap();
        writer.write_unsigned(0xABCD, 16).unwrap();
        assert_eq!(writer.finish(), 6);
        assert_eq!(&buffer[..6], &[0x78, 0x56, 0x34, 0x12, 0xCD, 0xAB]);
    }

    #[test]
    fn saturated_writes_clamp_to_the_field_range() {
        let mut buffer = [0u8; 8];
        let mut writer = BitWriter::new(&mut buffer);
        writer.write_unsigned_saturated(300, 7).unwrap();
        writer.write_signed_saturated(-200_000, 18).unwrap();
        writer.write_signed_saturated(200_000, 18).unwrap();
        writer.finish();
        let mut reader = BitReader::new(&buffer);
        assert_eq!(reader.read_unsigned(7), Ok(127));
        assert_eq!(reader.read_signed(18), Ok(-131_072));
        assert_eq!(reader.read_signed(18), Ok(131_071));
    }

    #[test]
    fn extreme_widths_work() {
        let mut buffer = [0u8; 17];
        let mut writer = BitWriter::new(&mut buffer);
        writer.write_bool(true).unwrap();
        writer.write_signed_saturated(i64::MIN, 64).unwrap();
        writer.write_unsigned_saturated(u64::MAX, 64).unwrap();
        writer.write_signed(-1, 1).unwrap();
        assert_eq!(writer.finish(), 17);
        let mut reader = BitReader::new(&buffer);
        assert_eq!(reader.read_bool(), Ok(true));
        assert_eq!(reader.read_signed(64), Ok(i64::MIN));
        assert_eq!(reader.read_unsigned(64), Ok(u64::MAX));
        assert_eq!(reader.read_signed(1), Ok(-1));
    }

    #[test]
    fn finish_clears_stale_padding_bits() {
        let mut buffer = [0xFFu8; 2];
        let mut writer = BitWriter::new(&mut buffer);
        writer.write_unsigned(0, 3).unwrap();
        writer.write_unsigned(1, 6).unwrap();
        assert_eq!(writer.finish(), 2);
        assert_eq!(buffer, [0b0000_0000, 0b1000_0000]);
    }

    #[test]
    fn errors_instead_of_overruns() {
        let mut buffer = [0u8; 2];
        let mut writer = BitWriter::new(&mut buffer);
        writer.write_unsigned(0, 10).unwrap();
        assert_eq!(
            writer.write_unsigned(0, 7),
            Err(EncodeError::BufferTooSmall {
                needed: 3,
                available: 2
            })
        );
        // A failed field writes nothing.
        assert_eq!(writer.bit_position(), 10);
        assert_eq!(
            writer.write_unsigned(0, 0),
            Err(EncodeError::InvalidBitLength { bits: 0 })
        );
        assert_eq!(
            writer.write_signed_saturated(0, 65),
            Err(EncodeError::InvalidBitLength { bits: 65 })
        );

        let mut reader = BitReader::new(&[0xFF, 0xFF]);
        assert_eq!(reader.read_unsigned(12), Ok(0xFFF));
        assert_eq!(
            reader.read_unsigned(5),
            Err(DecodeError::PayloadTooShort {
                needed_bits: 17,
                available_bits: 16
            })
        );
        assert_eq!(
            reader.read_signed(0),
            Err(DecodeError::InvalidBitLength { bits: 0 })
        );
        assert_eq!(
            reader.read_unsigned(65),
            Err(DecodeError::InvalidBitLength { bits: 65 })
        );
        assert_eq!(
            BitReader::new(&[]).read_bool(),
            Err(DecodeError::PayloadTooShort {
                needed_bits: 1,
                available_bits: 0
            })
        );
    }

    #[test]
    fn float16_fields_saturate_finite_values() {
        let mut buffer = [0u8; 8];
        let mut writer = BitWriter::new(&mut buffer);
        writer.write_float16(1.0).unwrap();
        writer.write_float16(1.0e6).unwrap();
        writer.write_float16(f32::NEG_INFINITY).unwrap();
        writer.write_float16(f32::NAN).unwrap();
        writer.finish();
        let mut reader = BitReader::new(&buffer);
        assert_eq!(reader.read_unsigned(16), Ok(0x3C00));
        assert_eq!(reader.read_unsigned(16), Ok(0x7BFF));
        assert_eq!(reader.read_unsigned(16), Ok(0xFC00));
        let mut reader = BitReader::new(&buffer[6..]);
        assert!(reader.read_float16().unwrap().is_nan());
    }
}
