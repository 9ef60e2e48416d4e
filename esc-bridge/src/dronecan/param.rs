//! The parameter services (`docs/can.md`, Node services):
//! `uavcan.protocol.param.GetSet` reads a parameter by index or name and
//! optionally sets it; `uavcan.protocol.param.ExecuteOpcode` saves them
//! (or erases the stored ones). This is how an ESC gets its ESC index,
//! whatever name its firmware gives that parameter.
//!
//! Both value types are DSDL unions: a tag (3 bits for [`ParamValue`], 2
//! for [`NumericValue`]) then the chosen field. The void padding before
//! each union in the response keeps the fields byte-aligned.

use super::bits::{BitReader, BitWriter};
use super::messages::ServicePayload;
use super::protocol::BoundedBytes;
use super::{DecodeError, EncodeError};

/// `uavcan.protocol.param.Value`: a parameter's value, or nothing.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub enum ParamValue {
    /// Tag 0: no value (a read in a request; "no such parameter" in a
    /// response).
    #[default]
    Empty,
    /// Tag 1: int64.
    Integer(i64),
    /// Tag 2: float32.
    Real(f32),
    /// Tag 3: uint8, 0 or 1 by convention.
    Boolean(u8),
    /// Tag 4: uint8[<=128], 8-bit length prefix.
    String(BoundedBytes<128>),
}

impl ParamValue {
    fn write_to(&self, writer: &mut BitWriter<'_>) -> Result<(), EncodeError> {
        match self {
            Self::Empty => writer.write_unsigned(0, 3),
            Self::Integer(value) => {
                writer.write_unsigned(1, 3)?;
                writer.write_signed(*value, 64)
            }
            Self::Real(value) => {
                writer.write_unsigned(2, 3)?;
                writer.write_unsigned(u64::from(value.to_bits()), 32)
            }
            Self::Boolean(value) => {
                writer.write_unsigned(3, 3)?;
                writer.write_unsigned(u64::from(*value), 8)
            }
            Self::String(text) => {
                writer.write_unsigned(4, 3)?;
                text.write_prefixed(writer, 8)
            }
        }
    }

    fn read_from(reader: &mut BitReader<'_>) -> Result<Self, DecodeError> {
        match reader.read_unsigned(3)? {
            0 => Ok(Self::Empty),
            1 => Ok(Self::Integer(reader.read_signed(64)?)),
            2 => Ok(Self::Real(f32::from_bits(reader.read_unsigned(32)? as u32))),
            3 => Ok(Self::Boolean(reader.read_unsigned(8)? as u8)),
            4 => Ok(Self::String(BoundedBytes::read_prefixed(reader, 8)?)),
            tag => Err(DecodeError::InvalidUnionTag {
                union: "param.Value",
                tag: tag as u8,
            }),
        }
    }
}

/// `uavcan.protocol.param.NumericValue`: a limit, or nothing.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub enum NumericValue {
    /// Tag 0: no limit.
    #[default]
    Empty,
    /// Tag 1: int64.
    Integer(i64),
    /// Tag 2: float32.
    Real(f32),
}

impl NumericValue {
    fn write_to(&self, writer: &mut BitWriter<'_>) -> Result<(), EncodeError> {
        match self {
            Self::Empty => writer.write_unsigned(0, 2),
            Self::Integer(value) => {
                writer.write_unsigned(1, 2)?;
                writer.write_signed(*value, 64)
            }
            Self::Real(value) => {
                writer.write_unsigned(2, 2)?;
                writer.write_unsigned(u64::from(value.to_bits()), 32)
            }
        }
    }

    fn read_from(reader: &mut BitReader<'_>) -> Result<Self, DecodeError> {
        match reader.read_unsigned(2)? {
            0 => Ok(Self::Empty),
            1 => Ok(Self::Integer(reader.read_signed(64)?)),
            2 => Ok(Self::Real(f32::from_bits(reader.read_unsigned(32)? as u32))),
            tag => Err(DecodeError::InvalidUnionTag {
                union: "param.NumericValue",
                tag: tag as u8,
            }),
        }
    }
}

/// Signature of `uavcan.protocol.param.GetSet`.
const GET_SET_SIGNATURE: u64 = 0xA7B6_22F9_39D1_A4D5;

/// `uavcan.protocol.param.GetSet` (service 11), request: read parameter
/// `name` (or, when the name is empty, the one at `index`) and, when
/// `value` is not empty, set it first.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct GetSetRequest {
    /// uint13: the parameter's index, used when `name` is empty (listing
    /// walks 0, 1, … until the response is empty).
    pub index: u16,
    /// The new value; [`ParamValue::Empty`] to only read.
    pub value: ParamValue,
    /// uint8[<=92], tail array: the parameter's name.
    pub name: BoundedBytes<92>,
}

impl ServicePayload for GetSetRequest {
    const SERVICE_TYPE_ID: u8 = 11;
    const SIGNATURE: u64 = GET_SET_SIGNATURE;
    const IS_REQUEST: bool = true;
    /// 13 + 3 bits, 1 + 128 bytes of value, 92 of name.
    const MAX_PAYLOAD_BYTES: usize = 2 + 129 + 92;

    fn encode(&self, out: &mut [u8]) -> Result<usize, EncodeError> {
        let mut writer = BitWriter::new(out);
        writer.write_unsigned_saturated(u64::from(self.index), 13)?;
        self.value.write_to(&mut writer)?;
        writer.write_bytes(self.name.as_slice())?;
        Ok(writer.finish())
    }

    fn decode(payload: &[u8]) -> Result<Self, DecodeError> {
        let mut reader = BitReader::new(payload);
        Ok(Self {
            index: reader.read_unsigned(13)? as u16,
            value: ParamValue::read_from(&mut reader)?,
            name: BoundedBytes::read_tail(&mut reader)?,
        })
    }
}

/// `uavcan.protocol.param.GetSet` (service 11), response: the parameter's
/// value (after any set), its default and limits, and its name; an empty
/// name and value mean there is no such parameter.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct GetSetResponse {
    /// The current value.
    pub value: ParamValue,
    /// The default, when the node reports one.
    pub default_value: ParamValue,
    /// The upper limit, when the node reports one.
    pub max_value: NumericValue,
    /// The lower limit, when the node reports one.
    pub min_value: NumericValue,
    /// uint8[<=92], tail array: the parameter's name.
    pub name: BoundedBytes<92>,
}

impl ServicePayload for GetSetResponse {
    const SERVICE_TYPE_ID: u8 = 11;
    const SIGNATURE: u64 = GET_SET_SIGNATURE;
    const IS_REQUEST: bool = false;
    /// Two values of 1 + 1 + 128 bytes, two limits of 1 + 8, 92 of name.
    const MAX_PAYLOAD_BYTES: usize = 2 * 130 + 2 * 9 + 92;

    fn encode(&self, out: &mut [u8]) -> Result<usize, EncodeError> {
        let mut writer = BitWriter::new(out);
        writer.write_unsigned(0, 5)?;
        self.value.write_to(&mut writer)?;
        writer.write_unsigned(0, 5)?;
        self.default_value.write_to(&mut writer)?;
        writer.write_unsigned(0, 6)?;
        self.max_value.write_to(&mut writer)?;
        writer.write_unsigned(0, 6)?;
        self.min_value.write_to(&mut writer)?;
        writer.write_bytes(self.name.as_slice())?;
        Ok(writer.finish())
    }

    fn decode(payload: &[u8]) -> Result<Self, DecodeError> {
        let mut reader = BitReader::new(payload);
        reader.read_unsigned(5)?;
        let value = ParamValue::read_from(&mut reader)?;
        reader.read_unsigned(5)?;
        let default_value = ParamValue::read_from(&mut reader)?;
        reader.read_unsigned(6)?;
        let max_value = NumericValue::read_from(&mut reader)?;
        reader.read_unsigned(6)?;
        let min_value = NumericValue::read_from(&mut reader)?;
        Ok(Self {
            value,
            default_value,
            max_value,
            min_value,
            name: BoundedBytes::read_tail(&mut reader)?,
        })
    }
}

/// Signature of `uavcan.protocol.param.ExecuteOpcode`.
const EXECUTE_OPCODE_SIGNATURE: u64 = 0x3B13_1AC5_EB69_D2CD;

/// `uavcan.protocol.param.ExecuteOpcode` (service 10), request.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct ExecuteOpcodeRequest {
    /// uint8: [`Self::OPCODE_SAVE`] or [`Self::OPCODE_ERASE`].
    pub opcode: u8,
    /// int48: reserved, zero.
    pub argument: i64,
}

impl ExecuteOpcodeRequest {
    /// Save every parameter to non-volatile storage.
    pub const OPCODE_SAVE: u8 = 0;
    /// Erase the stored parameters (defaults after the next restart).
    pub const OPCODE_ERASE: u8 = 1;
}

impl ServicePayload for ExecuteOpcodeRequest {
    const SERVICE_TYPE_ID: u8 = 10;
    const SIGNATURE: u64 = EXECUTE_OPCODE_SIGNATURE;
    const IS_REQUEST: bool = true;
    /// 8 + 48 bits.
    const MAX_PAYLOAD_BYTES: usize = 7;

    fn encode(&self, out: &mut [u8]) -> Result<usize, EncodeError> {
        let mut writer = BitWriter::new(out);
        writer.write_unsigned(u64::from(self.opcode), 8)?;
        writer.write_signed_saturated(self.argument, 48)?;
        Ok(writer.finish())
    }

    fn decode(payload: &[u8]) -> Result<Self, DecodeError> {
        super::messages::expect_exact_length(payload, Self::MAX_PAYLOAD_BYTES)?;
        let mut reader = BitReader::new(payload);
        Ok(Self {
            opcode: reader.read_unsigned(8)? as u8,
            argument: reader.read_signed(48)?,
        })
    }
}

/// `uavcan.protocol.param.ExecuteOpcode` (service 10), response.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct ExecuteOpcodeResponse {
    /// int48: opcode-specific, zero for save and erase.
    pub argument: i64,
    /// The operation succeeded.
    pub ok: bool,
}

impl ServicePayload for ExecuteOpcodeResponse {
    const SERVICE_TYPE_ID: u8 = 10;
    const SIGNATURE: u64 = EXECUTE_OPCODE_SIGNATURE;
    const IS_REQUEST: bool = false;
    /// 48 + 1 bits.
    const MAX_PAYLOAD_BYTES: usize = 7;

    fn encode(&self, out: &mut [u8]) -> Result<usize, EncodeError> {
        let mut writer = BitWriter::new(out);
        writer.write_signed_saturated(self.argument, 48)?;
        writer.write_bool(self.ok)?;
        Ok(writer.finish())
    }

    fn decode(payload: &[u8]) -> Result<Self, DecodeError> {
        super::messages::expect_exact_length(payload, Self::MAX_PAYLOAD_BYTES)?;
        let mut reader = BitReader::new(payload);
        Ok(Self {
            argument: reader.read_signed(48)?,
            ok: reader.read_bool()?,
        })
    }
}
