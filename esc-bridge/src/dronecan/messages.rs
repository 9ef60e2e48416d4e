//! The DroneCAN message types the bridge sends and receives (`docs/can.md`, Data types),
//! each with its default data type ID and signature.
//!
//! Encoding applies the DSDL `saturated` cast (the v0 default) to every
//! field: out-of-range values clamp to the field's range instead of
//! wrapping. Decoding is strict about length: a fixed-size type needs
//! exactly its byte count and `RawCommand` a byte count some command count
//! produces, which is what ArduPilot's generated decoders check too; the
//! values of padding bits are not checked.

use core::fmt;

use super::bits::{BitReader, BitWriter};
use super::{DecodeError, EncodeError};

/// A DSDL message type with a fixed data type ID and signature.
pub trait Message: Sized {
    /// Default data type ID (DTID): bits 23..8 of a message frame's CAN ID.
    const DATA_TYPE_ID: u16;
    /// 64-bit data type signature (CRC-64-WE of the normalised DSDL
    /// definition); seeds the transfer CRC of multi-frame transfers.
    const SIGNATURE: u64;
    /// Serialised size of the largest value of the type.
    const MAX_PAYLOAD_BYTES: usize;

    /// Serialises into `out`, returning the payload length in bytes.
    fn encode(&self, out: &mut [u8]) -> Result<usize, EncodeError>;

    /// Deserialises a complete transfer payload.
    fn decode(payload: &[u8]) -> Result<Self, DecodeError>;
}

/// One half of a DSDL service type: its request or its response. Both
/// halves share the service type ID and signature; a response carries the
/// transfer ID of the request it answers.
pub trait ServicePayload: Sized {
    /// Default service type ID: bits 23..16 of a service frame's CAN ID.
    const SERVICE_TYPE_ID: u8;
    /// 64-bit signature of the whole service definition (both halves).
    const SIGNATURE: u64;
    /// True for the request half, false for the response.
    const IS_REQUEST: bool;
    /// Serialised size of the largest value of this half.
    const MAX_PAYLOAD_BYTES: usize;

    /// Serialises into `out`, returning the payload length in bytes.
    fn encode(&self, out: &mut [u8]) -> Result<usize, EncodeError>;

    /// Deserialises a complete transfer payload.
    fn decode(payload: &[u8]) -> Result<Self, DecodeError>;
}

pub(super) fn expect_exact_length(payload: &[u8], expected: usize) -> Result<(), DecodeError> {
    if payload.len() == expected {
        Ok(())
    } else {
        Err(DecodeError::PayloadLengthMismatch {
            expected,
            actual: payload.len(),
        })
    }
}

/// `uavcan.equipment.esc.RawCommand` (1030): `int14[<=20] cmd`.
///
/// Commands are normalised to [-8192, 8191]; 0 stops, positive is forward.
/// `cmd` is the last field of the top-level type and int14 is ≥ 8 bits, so
/// tail array optimisation applies: no length prefix, the receiver derives
/// the count from the payload length. Four commands fill exactly 7 bytes
/// (one frame); five or more need a multi-frame transfer.
#[derive(Clone, Copy, Default, PartialEq, Eq)]
pub struct RawCommand {
    commands: EscSlots<i16>,
}

impl RawCommand {
    /// Capacity of `cmd` (`int14[<=20]`): one slot per ESC index 0..=19.
    pub const MAX_COMMANDS: usize = 20;
    /// Smallest int14 value: full reverse.
    pub const COMMAND_MIN: i16 = -8192;
    /// Largest int14 value: full forward (100 %).
    pub const COMMAND_MAX: i16 = 8191;
    const COMMAND_BITS: u8 = 14;

    /// Up to 20 commands, stored as given; values outside int14 are
    /// saturated when encoded.
    pub fn new(commands: &[i16]) -> Result<Self, EncodeError> {
        Ok(Self {
            commands: EscSlots::new(commands)?,
        })
    }

    /// The commands, slot i for ESC index i (as given to [`Self::new`], or
    /// as decoded).
    pub fn commands(&self) -> &[i16] {
        self.commands.as_slice()
    }
}

impl fmt::Debug for RawCommand {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.debug_tuple("RawCommand").field(&self.commands()).finish()
    }
}

impl Message for RawCommand {
    const DATA_TYPE_ID: u16 = 1030;
    const SIGNATURE: u64 = 0x217F_5C87_D7EC_951D;
    const MAX_PAYLOAD_BYTES: usize = (Self::MAX_COMMANDS * Self::COMMAND_BITS as usize).div_ceil(8);

    fn encode(&self, out: &mut [u8]) -> Result<usize, EncodeError> {
        self.commands.encode(out, Self::COMMAND_BITS)
    }

    fn decode(payload: &[u8]) -> Result<Self, DecodeError> {
        Ok(Self {
            commands: EscSlots::decode(payload, Self::COMMAND_BITS)?,
        })
    }
}

/// An ESC-indexed array of signed integers (RawCommand's `int14[<=20]`,
/// RPMCommand's `int18[<=20]`), the last field of its message: stored in 20
/// slots with its length, encoded without a length prefix (tail array
/// optimisation). Equality looks at the used slots only.
#[derive(Clone, Copy, Default)]
struct EscSlots<T> {
    values: [T; RawCommand::MAX_COMMANDS],
    len: u8,
}

impl<T: Copy + Default + Into<i64> + TryFrom<i64>> EscSlots<T> {
    fn new(values: &[T]) -> Result<Self, EncodeError> {
        let mut stored = [T::default(); RawCommand::MAX_COMMANDS];
        let destination = stored
            .get_mut(..values.len())
            .ok_or(EncodeError::ArrayTooLong {
                len: values.len(),
                capacity: RawCommand::MAX_COMMANDS,
            })?;
        destination.copy_from_slice(values);
        Ok(Self {
            values: stored,
            len: values.len() as u8,
        })
    }

    fn as_slice(&self) -> &[T] {
        self.values.get(..usize::from(self.len)).unwrap_or(&[])
    }

    /// Each value as a `bits`-wide signed integer, saturated.
    fn encode(&self, out: &mut [u8], bits: u8) -> Result<usize, EncodeError> {
        let mut writer = BitWriter::new(out);
        for &value in self.as_slice() {
            writer.write_signed_saturated(value.into(), bits)?;
        }
        Ok(writer.finish())
    }

    /// As many `bits`-wide values as the payload holds.
    fn decode(payload: &[u8], bits: u8) -> Result<Self, DecodeError> {
        let count = tail_array_count(payload, bits)?;
        let mut reader = BitReader::new(payload);
        let mut values = [T::default(); RawCommand::MAX_COMMANDS];
        for value in values.iter_mut().take(count) {
            // `bits` (14, 18) is narrower than `T` (i16, i32): it always fits.
            *value = T::try_from(reader.read_signed(bits)?).unwrap_or_default();
        }
        Ok(Self {
            values,
            len: count as u8,
        })
    }
}

impl<T: PartialEq> PartialEq for EscSlots<T> {
    fn eq(&self, other: &Self) -> bool {
        fn used<T>(slots: &EscSlots<T>) -> &[T] {
            slots.values.get(..usize::from(slots.len)).unwrap_or(&[])
        }
        used(self) == used(other)
    }
}

impl<T: Eq> Eq for EscSlots<T> {}

/// How many `bits`-wide items a tail-optimised array (no length prefix)
/// holds: as many as fit, the last byte's padding being under 8 bits. A
/// length no count produces (e.g. 1 or 3 bytes of int14) means a truncated
/// or foreign payload.
fn tail_array_count(payload: &[u8], bits: u8) -> Result<usize, DecodeError> {
    let count = payload.len() * 8 / usize::from(bits);
    if count > RawCommand::MAX_COMMANDS {
        return Err(DecodeError::ArrayTooLong {
            len: count,
            capacity: RawCommand::MAX_COMMANDS,
        });
    }
    expect_exact_length(payload, (count * usize::from(bits)).div_ceil(8))?;
    Ok(count)
}

/// `uavcan.equipment.esc.Status` (1034): one ESC's telemetry.
///
/// The spec says unknown float fields should be NaN; receivers must treat
/// NaN as "unknown". The floats travel as float16 (about 3 significant
/// digits).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct EscStatus {
    /// uint32; resets when the motor restarts.
    pub error_count: u32,
    /// float16, V.
    pub voltage_v: f32,
    /// float16, A; negative while regenerating.
    pub current_a: f32,
    /// float16, **kelvin**.
    pub temperature_k: f32,
    /// int18 (±131071), same sign convention as the command.
    pub rpm: i32,
    /// uint7, 0..=127 % of maximum power.
    pub power_rating_pct: u8,
    /// uint5, index into `RawCommand` commands (0 = first ESC).
    pub esc_index: u8,
}

impl Message for EscStatus {
    const DATA_TYPE_ID: u16 = 1034;
    const SIGNATURE: u64 = 0xA9AF_28AE_A2FB_B254;
    /// 110 bits.
    const MAX_PAYLOAD_BYTES: usize = 14;

    fn encode(&self, out: &mut [u8]) -> Result<usize, EncodeError> {
        let mut writer = BitWriter::new(out);
        writer.write_unsigned(u64::from(self.error_count), 32)?;
        writer.write_float16(self.voltage_v)?;
        writer.write_float16(self.current_a)?;
        writer.write_float16(self.temperature_k)?;
        writer.write_signed_saturated(i64::from(self.rpm), 18)?;
        writer.write_unsigned_saturated(u64::from(self.power_rating_pct), 7)?;
        writer.write_unsigned_saturated(u64::from(self.esc_index), 5)?;
        Ok(writer.finish())
    }

    fn decode(payload: &[u8]) -> Result<Self, DecodeError> {
        expect_exact_length(payload, Self::MAX_PAYLOAD_BYTES)?;
        let mut reader = BitReader::new(payload);
        // Each read is narrower than its target type, so the casts are exact.
        Ok(Self {
            error_count: reader.read_unsigned(32)? as u32,
            voltage_v: reader.read_float16()?,
            current_a: reader.read_float16()?,
            temperature_k: reader.read_float16()?,
            rpm: reader.read_signed(18)? as i32,
            power_rating_pct: reader.read_unsigned(7)? as u8,
            esc_index: reader.read_unsigned(5)? as u8,
        })
    }
}

/// `uavcan.equipment.esc.StatusExtended` (1036): one ESC's extra
/// telemetry, sent at a lower rate than [`EscStatus`]. 56 bits, one frame.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct EscStatusExtended {
    /// uint7, the command the ESC received, % (0..=100).
    pub input_pct: u8,
    /// uint7, the output it applies to the motor, % (0..=100).
    pub output_pct: u8,
    /// int9, motor temperature, °C (−256..=255).
    pub motor_temperature_deg_c: i16,
    /// uint9, the angle sensor's reading, degrees (0..=360; it falls while
    /// the motor turns in reverse).
    pub motor_angle_deg: u16,
    /// uint19, manufacturer-specific status flags.
    pub status_flags: u32,
    /// uint5, the reporting ESC's index.
    pub esc_index: u8,
}

impl Message for EscStatusExtended {
    const DATA_TYPE_ID: u16 = 1036;
    const SIGNATURE: u64 = 0x02DC_203C_5096_0EDC;
    /// 56 bits.
    const MAX_PAYLOAD_BYTES: usize = 7;

    fn encode(&self, out: &mut [u8]) -> Result<usize, EncodeError> {
        let mut writer = BitWriter::new(out);
        writer.write_unsigned_saturated(u64::from(self.input_pct), 7)?;
        writer.write_unsigned_saturated(u64::from(self.output_pct), 7)?;
        writer.write_signed_saturated(i64::from(self.motor_temperature_deg_c), 9)?;
        writer.write_unsigned_saturated(u64::from(self.motor_angle_deg), 9)?;
        writer.write_unsigned_saturated(u64::from(self.status_flags), 19)?;
        writer.write_unsigned_saturated(u64::from(self.esc_index), 5)?;
        Ok(writer.finish())
    }

    fn decode(payload: &[u8]) -> Result<Self, DecodeError> {
        expect_exact_length(payload, Self::MAX_PAYLOAD_BYTES)?;
        let mut reader = BitReader::new(payload);
        // Each read is narrower than its target type, so the casts are exact.
        Ok(Self {
            input_pct: reader.read_unsigned(7)? as u8,
            output_pct: reader.read_unsigned(7)? as u8,
            motor_temperature_deg_c: reader.read_signed(9)? as i16,
            motor_angle_deg: reader.read_unsigned(9)? as u16,
            status_flags: reader.read_unsigned(19)? as u32,
            esc_index: reader.read_unsigned(5)? as u8,
        })
    }
}

/// `uavcan.equipment.esc.RPMCommand` (1031): `int18[<=20] rpm`, a speed
/// set-point per ESC index for ESCs in closed-loop speed control. Like
/// [`RawCommand`], the array is the last field: no length prefix.
#[derive(Clone, Copy, Default, PartialEq, Eq)]
pub struct RpmCommand {
    rpm: EscSlots<i32>,
}

impl RpmCommand {
    const RPM_BITS: u8 = 18;

    /// Up to 20 set-points, rpm, stored as given; values outside int18 are
    /// saturated when encoded.
    pub fn new(rpm: &[i32]) -> Result<Self, EncodeError> {
        Ok(Self {
            rpm: EscSlots::new(rpm)?,
        })
    }

    /// The set-points, slot i for ESC index i.
    pub fn rpm(&self) -> &[i32] {
        self.rpm.as_slice()
    }
}

impl fmt::Debug for RpmCommand {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.debug_tuple("RpmCommand").field(&self.rpm()).finish()
    }
}

impl Message for RpmCommand {
    const DATA_TYPE_ID: u16 = 1031;
    const SIGNATURE: u64 = 0xCE0F_9F62_1CF7_E70B;
    const MAX_PAYLOAD_BYTES: usize =
        (RawCommand::MAX_COMMANDS * Self::RPM_BITS as usize).div_ceil(8);

    fn encode(&self, out: &mut [u8]) -> Result<usize, EncodeError> {
        self.rpm.encode(out, Self::RPM_BITS)
    }

    fn decode(payload: &[u8]) -> Result<Self, DecodeError> {
        Ok(Self {
            rpm: EscSlots::decode(payload, Self::RPM_BITS)?,
        })
    }
}

/// `uavcan.protocol.NodeStatus` health (uint2; every value is defined).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum NodeHealth {
    /// `HEALTH_OK`: functioning properly.
    Ok = 0,
    /// `HEALTH_WARNING`: a critical parameter out of range or a minor failure.
    Warning = 1,
    /// `HEALTH_ERROR`: a major failure.
    Error = 2,
    /// `HEALTH_CRITICAL`: a fatal malfunction.
    Critical = 3,
}

impl NodeHealth {
    const fn from_bits(bits: u8) -> Self {
        match bits & 0x3 {
            0 => Self::Ok,
            1 => Self::Warning,
            2 => Self::Error,
            _ => Self::Critical,
        }
    }
}

/// `uavcan.protocol.NodeStatus` mode (uint3).
///
/// Values 4..=6 are reserved "for future revisions of the specification",
/// so a conforming future node may send them: they decode to
/// [`NodeMode::Reserved`] (keeping the rest of the status usable) instead
/// of failing. Encoding `Reserved` with a value outside 4..=6 is an error.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum NodeMode {
    /// `MODE_OPERATIONAL` (0): normal operation.
    Operational,
    /// `MODE_INITIALIZATION` (1): starting up.
    Initialization,
    /// `MODE_MAINTENANCE` (2): e.g. calibration or the bootloader.
    Maintenance,
    /// `MODE_SOFTWARE_UPDATE` (3): firmware being updated.
    SoftwareUpdate,
    /// The node announces it is about to shut down.
    Offline,
    /// A reserved code, 4..=6.
    Reserved(u8),
}

impl NodeMode {
    const fn from_bits(bits: u8) -> Self {
        match bits & 0x7 {
            0 => Self::Operational,
            1 => Self::Initialization,
            2 => Self::Maintenance,
            3 => Self::SoftwareUpdate,
            7 => Self::Offline,
            reserved => Self::Reserved(reserved),
        }
    }

    fn to_bits(self) -> Result<u8, EncodeError> {
        match self {
            Self::Operational => Ok(0),
            Self::Initialization => Ok(1),
            Self::Maintenance => Ok(2),
            Self::SoftwareUpdate => Ok(3),
            Self::Offline => Ok(7),
            Self::Reserved(code @ 4..=6) => Ok(code),
            Self::Reserved(code) => Err(EncodeError::InvalidEnumValue {
                field: "NodeStatus.mode",
                value: code,
            }),
        }
    }
}

/// `uavcan.protocol.NodeStatus` (341): every node publishes it at 1 Hz.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct NodeStatus {
    /// uint32 `uptime_sec`: seconds since the node started.
    pub uptime_s: u32,
    /// uint2 `health`.
    pub health: NodeHealth,
    /// uint3 `mode`.
    pub mode: NodeMode,
    /// uint3; "keep zero when publishing, ignore when receiving".
    pub sub_mode: u8,
    /// uint16, meaning defined by the vendor (the bridge sends 0).
    pub vendor_specific_status_code: u16,
}

impl NodeStatus {
    /// A node that has not heard from a node for this long considers it
    /// offline.
    pub const OFFLINE_TIMEOUT_MS: u16 = 3000;
    /// Longest period at which a node must publish NodeStatus, ms.
    pub const MAX_BROADCASTING_PERIOD_MS: u16 = 1000;
    /// Shortest period at which a node may publish NodeStatus, ms.
    pub const MIN_BROADCASTING_PERIOD_MS: u16 = 2;
}

impl Message for NodeStatus {
    const DATA_TYPE_ID: u16 = 341;
    const SIGNATURE: u64 = 0x0F08_68D0_C1A7_C6F1;
    /// 56 bits.
    const MAX_PAYLOAD_BYTES: usize = 7;

    fn encode(&self, out: &mut [u8]) -> Result<usize, EncodeError> {
        let mut writer = BitWriter::new(out);
        self.write_to(&mut writer)?;
        Ok(writer.finish())
    }

    fn decode(payload: &[u8]) -> Result<Self, DecodeError> {
        expect_exact_length(payload, Self::MAX_PAYLOAD_BYTES)?;
        Self::read_from(&mut BitReader::new(payload))
    }
}

impl NodeStatus {
    /// Packs the fields in place (also nested, in GetNodeInfo's response).
    pub(super) fn write_to(&self, writer: &mut BitWriter<'_>) -> Result<(), EncodeError> {
        let mode = self.mode.to_bits()?;
        writer.write_unsigned(u64::from(self.uptime_s), 32)?;
        writer.write_unsigned(self.health as u64, 2)?;
        writer.write_unsigned(u64::from(mode), 3)?;
        writer.write_unsigned_saturated(u64::from(self.sub_mode), 3)?;
        writer.write_unsigned(u64::from(self.vendor_specific_status_code), 16)
    }

    /// Reads the fields in place.
    pub(super) fn read_from(reader: &mut BitReader<'_>) -> Result<Self, DecodeError> {
        Ok(Self {
            uptime_s: reader.read_unsigned(32)? as u32,
            health: NodeHealth::from_bits(reader.read_unsigned(2)? as u8),
            mode: NodeMode::from_bits(reader.read_unsigned(3)? as u8),
            sub_mode: reader.read_unsigned(3)? as u8,
            vendor_specific_status_code: reader.read_unsigned(16)? as u16,
        })
    }
}

/// SafetyState and ArmingStatus are both a single `uint8 status`.
fn encode_status_byte(status: u8, out: &mut [u8]) -> Result<usize, EncodeError> {
    let mut writer = BitWriter::new(out);
    writer.write_unsigned(u64::from(status), 8)?;
    Ok(writer.finish())
}

fn decode_status_byte(payload: &[u8]) -> Result<u8, DecodeError> {
    expect_exact_length(payload, 1)?;
    Ok(BitReader::new(payload).read_unsigned(8)? as u8)
}

/// `ardupilot.indication.SafetyState` (20000). AP_Periph ESCs keep their
/// outputs safe until they receive [`SafetyState::SAFETY_OFF`].
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct SafetyState {
    /// uint8 `status`: [`Self::SAFETY_ON`] (0) or [`Self::SAFETY_OFF`] (255).
    pub status: u8,
}

impl SafetyState {
    /// `STATUS_SAFETY_ON` in the DSDL.
    pub const SAFETY_ON: u8 = 0;
    /// `STATUS_SAFETY_OFF` in the DSDL.
    pub const SAFETY_OFF: u8 = 255;
}

impl Message for SafetyState {
    const DATA_TYPE_ID: u16 = 20000;
    const SIGNATURE: u64 = 0xE965_701A_95A1_A6A1;
    const MAX_PAYLOAD_BYTES: usize = 1;

    fn encode(&self, out: &mut [u8]) -> Result<usize, EncodeError> {
        encode_status_byte(self.status, out)
    }

    fn decode(payload: &[u8]) -> Result<Self, DecodeError> {
        Ok(Self {
            status: decode_status_byte(payload)?,
        })
    }
}

/// `uavcan.equipment.safety.ArmingStatus` (1100). AP_Periph ESCs soft-arm
/// on [`ArmingStatus::FULLY_ARMED`].
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct ArmingStatus {
    /// uint8 `status`: [`Self::DISARMED`] (0) or [`Self::FULLY_ARMED`] (255).
    pub status: u8,
}

impl ArmingStatus {
    /// `STATUS_DISARMED` in the DSDL.
    pub const DISARMED: u8 = 0;
    /// `STATUS_FULLY_ARMED` in the DSDL.
    pub const FULLY_ARMED: u8 = 255;
}

impl Message for ArmingStatus {
    const DATA_TYPE_ID: u16 = 1100;
    const SIGNATURE: u64 = 0x8700_F375_556A_8003;
    const MAX_PAYLOAD_BYTES: usize = 1;

    fn encode(&self, out: &mut [u8]) -> Result<usize, EncodeError> {
        encode_status_byte(self.status, out)
    }

    fn decode(payload: &[u8]) -> Result<Self, DecodeError> {
        Ok(Self {
            status: decode_status_byte(payload)?,
        })
    }
}

/// The data types of this module by data type ID, with the short names
/// tools print for them: the workspace's one DroneCAN data type ID table,
/// built from each type's [`Message::DATA_TYPE_ID`].
const DATA_TYPE_NAMES: [(u16, &str); 8] = [
    (
        super::protocol::Allocation::DATA_TYPE_ID,
        "dynamic_node_id.Allocation",
    ),
    (RawCommand::DATA_TYPE_ID, "esc.RawCommand"),
    (EscStatus::DATA_TYPE_ID, "esc.Status"),
    (EscStatusExtended::DATA_TYPE_ID, "esc.StatusExtended"),
    (RpmCommand::DATA_TYPE_ID, "esc.RPMCommand"),
    (NodeStatus::DATA_TYPE_ID, "NodeStatus"),
    (ArmingStatus::DATA_TYPE_ID, "safety.ArmingStatus"),
    (SafetyState::DATA_TYPE_ID, "ardupilot SafetyState"),
];

/// The short name of a data type this codec speaks, for tools that label
/// frames by type (`rig can-load`): the DSDL name without its `uavcan.*`
/// namespace (`esc.RawCommand` for 1030, `NodeStatus` for 341), and
/// `ardupilot SafetyState` for ArduPilot's vendor type 20000. `None` for
/// every other data type ID.
pub fn data_type_name(data_type_id: u16) -> Option<&'static str> {
    DATA_TYPE_NAMES
        .iter()
        .find(|(id, _)| *id == data_type_id)
        .map(|(_, name)| *name)
}

#[cfg(test)]
mod tests {
    use super::super::float16::{f16_bits_to_f32, f32_to_f16_bits};
    use super::*;
    use rig_msgs::noise::SplitMix64;

    /// An f32 that float16 represents exactly (so it round-trips).
    fn float16_value(rng: &mut SplitMix64) -> f32 {
        loop {
            let bits = rng.next_u64() as u16;
            if bits & 0x7C00 != 0x7C00 {
                return f16_bits_to_f32(bits);
            }
        }
    }

    fn encode<M: Message>(message: &M) -> Vec<u8> {
        let mut buffer = [0u8; 64];
        let len = message.encode(&mut buffer).unwrap();
        buffer[..len].to_vec()
    }

    #[test]
    fn raw_command_golden_payload() {
        let command = RawCommand::new(&[1000, 2000, 3000, 4000]).unwrap();
        assert_eq!(encode(&command), [0xE8, 0x0F, 0x40, 0x7B, 0x82, 0xE8, 0x0F]);
        assert_eq!(
            RawCommand::decode(&[0xE8, 0x0F, 0x40, 0x7B, 0x82, 0xE8, 0x0F]),
            Ok(command)
        );
    }

    #[test]
    fn raw_command_payload_sizes_follow_tail_array_optimisation() {
        for count in 0..=RawCommand::MAX_COMMANDS {
            let commands: Vec<i16> = (0..count as i16).map(|i| i * 400 - 4000).collect();
            let command = RawCommand::new(&commands).unwrap();
            let payload = encode(&command);
            assert_eq!(payload.len(), (count * 14).div_ceil(8));
            assert_eq!(
                RawCommand::decode(&payload).unwrap().commands(),
                &commands[..]
            );
        }
        assert_eq!(RawCommand::MAX_PAYLOAD_BYTES, 35);
    }

    #[test]
    fn raw_command_limits() {
        assert_eq!(
            RawCommand::new(&[0; 21]),
            Err(EncodeError::ArrayTooLong {
                len: 21,
                capacity: 20
            })
        );
        // Saturated cast to int14 on encode.
        let command = RawCommand::new(&[i16::MAX, i16::MIN, 8191, -8192, 8192]).unwrap();
        assert_eq!(
            RawCommand::decode(&encode(&command)).unwrap().commands(),
            &[8191, -8192, 8191, -8192, 8191]
        );
        // 37 bytes hold 21 commands.
        assert_eq!(
            RawCommand::decode(&[0; 37]),
            Err(DecodeError::ArrayTooLong {
                len: 21,
                capacity: 20
            })
        );
        // 1, 3 and 36 bytes are not the length of any command count.
        for (len, expected) in [(1, 0), (3, 2), (36, 35)] {
            assert_eq!(
                RawCommand::decode(&vec![0; len]),
                Err(DecodeError::PayloadLengthMismatch {
                    expected,
                    actual: len
                })
            );
        }
        assert_eq!(RawCommand::decode(&[]).unwrap().commands(), &[] as &[i16]);
        let mut small = [0u8; 3];
        assert_eq!(
            RawCommand::new(&[1, 2]).unwrap().encode(&mut small[..2]),
            Err(EncodeError::BufferTooSmall {
                needed: 4,
                available: 2
            })
        );
    }

    #[test]
    fn raw_command_equality_ignores_unused_storage() {
        let a = RawCommand::new(&[5, 6]).unwrap();
        let b = RawCommand::decode(&encode(&RawCommand::new(&[5, 6]).unwrap())).unwrap();
        assert_eq!(a, b);
        assert_ne!(a, RawCommand::new(&[5]).unwrap());
    }

    #[test]
    fn esc_status_layout() {
        let status = EscStatus {
            error_count: 0x0102_0304,
            voltage_v: 16.0,
            current_a: -2.5,
            temperature_k: 300.0,
            rpm: -1,
            power_rating_pct: 127,
            esc_index: 31,
        };
        let payload = encode(&status);
        // 16.0 = 0x4C00, -2.5 = 0xC100, 300 = 0x5CB0; int18 -1, uint7 127
        // and uint5 31 are 30 one-bits followed by two padding zeros.
        assert_eq!(
            payload,
            [
                0x04, 0x03, 0x02, 0x01, 0x00, 0x4C, 0x00, 0xC1, 0xB0, 0x5C, 0xFF, 0xFF, 0xFF, 0xFC
            ]
        );
        assert_eq!(EscStatus::decode(&payload), Ok(status));
        assert_eq!(
            EscStatus::decode(&payload[..13]),
            Err(DecodeError::PayloadLengthMismatch {
                expected: 14,
                actual: 13
            })
        );
    }

    #[test]
    fn esc_status_saturates_and_keeps_nan() {
        let status = EscStatus {
            error_count: u32::MAX,
            voltage_v: f32::NAN,
            current_a: 1.0e9,
            temperature_k: f32::from_bits(0x3E41_5000),
            rpm: -300_000,
            power_rating_pct: 200,
            esc_index: 40,
        };
        let decoded = EscStatus::decode(&encode(&status)).unwrap();
        assert!(decoded.voltage_v.is_nan());
        assert_eq!(decoded.current_a, 65504.0);
        assert_eq!(f32_to_f16_bits(decoded.temperature_k), 0x320B);
        assert_eq!(decoded.rpm, -131_072);
        assert_eq!(decoded.power_rating_pct, 127);
        assert_eq!(decoded.esc_index, 31);
        assert_eq!(decoded.error_count, u32::MAX);
    }

    #[test]
    fn node_status_golden_payload() {
        let status = NodeStatus {
            uptime_s: 123,
            health: NodeHealth::Ok,
            mode: NodeMode::Operational,
            sub_mode: 0,
            vendor_specific_status_code: 0,
        };
        assert_eq!(encode(&status), [0x7B, 0, 0, 0, 0, 0, 0]);
        // Byte 4 is health << 6 | mode << 3 | sub_mode.
        let busy = NodeStatus {
            health: NodeHealth::Critical,
            mode: NodeMode::Offline,
            sub_mode: 5,
            vendor_specific_status_code: 0xBEEF,
            ..status
        };
        assert_eq!(encode(&busy), [0x7B, 0, 0, 0, 0xFD, 0xEF, 0xBE]);
        assert_eq!(NodeStatus::decode(&encode(&busy)), Ok(busy));
    }

    #[test]
    fn node_status_reserved_modes() {
        for code in 4..=6u8 {
            let payload = [0, 0, 0, 0, code << 3, 0, 0];
            let status = NodeStatus::decode(&payload).unwrap();
            assert_eq!(status.mode, NodeMode::Reserved(code));
            assert_eq!(encode(&status), payload);
        }
        let invalid = NodeStatus {
            uptime_s: 0,
            health: NodeHealth::Warning,
            mode: NodeMode::Reserved(7),
            sub_mode: 0,
            vendor_specific_status_code: 0,
        };
        assert_eq!(
            invalid.encode(&mut [0; 7]),
            Err(EncodeError::InvalidEnumValue {
                field: "NodeStatus.mode",
                value: 7
            })
        );
        // sub_mode saturates to uint3.
        let wide_sub_mode = NodeStatus {
            mode: NodeMode::Maintenance,
            sub_mode: 200,
            ..invalid
        };
        assert_eq!(
            NodeStatus::decode(&encode(&wide_sub_mode))
                .unwrap()
                .sub_mode,
            7
        );
    }

    #[test]
    fn one_byte_messages() {
        let safety = SafetyState {
            status: SafetyState::SAFETY_OFF,
        };
        assert_eq!(encode(&safety), [0xFF]);
        assert_eq!(SafetyState::decode(&[0xFF]), Ok(safety));
        let arming = ArmingStatus {
            status: ArmingStatus::FULLY_ARMED,
        };
        assert_eq!(encode(&arming), [0xFF]);
        assert_eq!(ArmingStatus::decode(&[0x00]).unwrap().status, 0);
        assert_eq!(
            ArmingStatus::decode(&[0, 0]),
            Err(DecodeError::PayloadLengthMismatch {
                expected: 1,
                actual: 2
            })
        );
        assert!(SafetyState::decode(&[]).is_err());
    }

    #[test]
    fn random_values_round_trip() {
        let mut rng = SplitMix64(0xD20_7EC5);
        for _ in 0..5000 {
            let count = rng.below(21) as usize;
            let commands: Vec<i16> = (0..count)
                .map(|_| (rng.below(16384) as i64 - 8192) as i16)
                .collect();
            let command = RawCommand::new(&commands).unwrap();
            assert_eq!(RawCommand::decode(&encode(&command)), Ok(command));

            let status = EscStatus {
                error_count: rng.next_u64() as u32,
                voltage_v: float16_value(&mut rng),
                current_a: float16_value(&mut rng),
                temperature_k: float16_value(&mut rng),
                rpm: rng.below(262_144) as i32 - 131_072,
                power_rating_pct: rng.below(128) as u8,
                esc_index: rng.below(32) as u8,
            };
            let decoded = EscStatus::decode(&encode(&status)).unwrap();
            // Compare bits so -0.0 and 0.0 stay distinct.
            assert_eq!(decoded.voltage_v.to_bits(), status.voltage_v.to_bits());
            assert_eq!(decoded.current_a.to_bits(), status.current_a.to_bits());
            assert_eq!(
                decoded.temperature_k.to_bits(),
                status.temperature_k.to_bits()
            );
            assert_eq!(decoded, status);

            let modes = [
                NodeMode::Operational,
                NodeMode::Initialization,
                NodeMode::Maintenance,
                NodeMode::SoftwareUpdate,
                NodeMode::Reserved(4),
                NodeMode::Reserved(5),
                NodeMode::Reserved(6),
                NodeMode::Offline,
            ];
            let node = NodeStatus {
                uptime_s: rng.next_u64() as u32,
                health: NodeHealth::from_bits(rng.below(4) as u8),
                mode: modes[rng.below(8) as usize],
                sub_mode: rng.below(8) as u8,
                vendor_specific_status_code: rng.next_u64() as u16,
            };
            assert_eq!(NodeStatus::decode(&encode(&node)), Ok(node));

            let safety = SafetyState {
                status: rng.next_u64() as u8,
            };
            assert_eq!(SafetyState::decode(&encode(&safety)), Ok(safety));
            let arming = ArmingStatus {
                status: rng.next_u64() as u8,
            };
            assert_eq!(ArmingStatus::decode(&encode(&arming)), Ok(arming));
            let extended = EscStatusExtended {
                input_pct: rng.below(128) as u8,
                output_pct: rng.below(128) as u8,
                motor_temperature_deg_c: rng.below(512) as i16 - 256,
                motor_angle_deg: rng.below(512) as u16,
                status_flags: rng.below(1 << 19) as u32,
                esc_index: rng.below(32) as u8,
            };
            assert_eq!(EscStatusExtended::decode(&encode(&extended)), Ok(extended));
            let rpm: Vec<i32> = (0..1 + rng.below(20))
                .map(|_| rng.below(1 << 18) as i32 - (1 << 17))
                .collect();
            let rpm = RpmCommand::new(&rpm).unwrap();
            assert_eq!(RpmCommand::decode(&encode(&rpm)), Ok(rpm));
        }
    }

    #[test]
    fn every_data_type_has_a_short_name() {
        assert_eq!(data_type_name(1030), Some("esc.RawCommand"));
        assert_eq!(data_type_name(1034), Some("esc.Status"));
        assert_eq!(data_type_name(341), Some("NodeStatus"));
        assert_eq!(data_type_name(1100), Some("safety.ArmingStatus"));
        assert_eq!(data_type_name(20000), Some("ardupilot SafetyState"));
        assert_eq!(data_type_name(1031), Some("esc.RPMCommand"));
        assert_eq!(data_type_name(1036), Some("esc.StatusExtended"));
        assert_eq!(data_type_name(1035), None);
    }
}
