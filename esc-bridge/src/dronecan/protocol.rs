//! The `uavcan.protocol` types of node services (`docs/can.md`, Node
//! services): dynamic node ID allocation and GetNodeInfo. Like every type of
//! this codec they live in fixed-size storage, so encoding and decoding
//! never allocate.
//!
//! Serialisation follows the v0 rules: nested types are packed in place, a
//! dynamic array gets a length prefix of ⌈log2(capacity + 1)⌉ bits, except
//! the last field of the top-level type when its items are at least 8 bits
//! wide (tail array optimisation), whose length is whatever the payload
//! holds.

use core::fmt;

use super::bits::{BitReader, BitWriter};
use super::messages::{Message, NodeStatus, ServicePayload};
use super::{DecodeError, EncodeError};

/// Up to `N` bytes in place: a DSDL `uint8[<=N]` array.
#[derive(Clone, Copy, PartialEq, Eq, Hash)]
pub struct BoundedBytes<const N: usize> {
    len: usize,
    /// Bytes past `len` are zero, so the derived equality is that of the
    /// arrays.
    data: [u8; N],
}

impl<const N: usize> BoundedBytes<N> {
    /// The empty array.
    pub const EMPTY: Self = Self {
        len: 0,
        data: [0; N],
    };

    /// A copy of `bytes`; [`EncodeError::ArrayTooLong`] beyond `N`.
    pub fn new(bytes: &[u8]) -> Result<Self, EncodeError> {
        let mut value = Self::EMPTY;
        let destination = value
            .data
            .get_mut(..bytes.len())
            .ok_or(EncodeError::ArrayTooLong {
                len: bytes.len(),
                capacity: N,
            })?;
        destination.copy_from_slice(bytes);
        value.len = bytes.len();
        Ok(value)
    }

    /// The bytes.
    pub fn as_slice(&self) -> &[u8] {
        self.data.get(..self.len).unwrap_or(&[])
    }

    /// Number of bytes.
    pub fn len(&self) -> usize {
        self.len
    }

    /// True when empty.
    pub fn is_empty(&self) -> bool {
        self.len == 0
    }

    /// The bytes as text, with anything not UTF-8 replaced (names and
    /// string parameters are ASCII by convention, not by rule).
    pub fn to_text(&self) -> String {
        String::from_utf8_lossy(self.as_slice()).into_owned()
    }

    /// Writes the array with a `prefix_bits`-bit length prefix.
    pub(super) fn write_prefixed(
        &self,
        writer: &mut BitWriter<'_>,
        prefix_bits: u8,
    ) -> Result<(), EncodeError> {
        writer.write_unsigned(self.len as u64, prefix_bits)?;
        writer.write_bytes(self.as_slice())
    }

    /// Reads an array with a `prefix_bits`-bit length prefix.
    pub(super) fn read_prefixed(
        reader: &mut BitReader<'_>,
        prefix_bits: u8,
    ) -> Result<Self, DecodeError> {
        let len = reader.read_unsigned(prefix_bits)? as usize;
        Self::read_items(reader, len)
    }

    /// Reads the tail array: every byte left in the payload.
    pub(super) fn read_tail(reader: &mut BitReader<'_>) -> Result<Self, DecodeError> {
        let len = reader.remaining_bits() / 8;
        Self::read_items(reader, len)
    }

    fn read_items(reader: &mut BitReader<'_>, len: usize) -> Result<Self, DecodeError> {
        let mut value = Self::EMPTY;
        let destination = value
            .data
            .get_mut(..len)
            .ok_or(DecodeError::ArrayTooLong { len, capacity: N })?;
        reader.read_bytes(destination)?;
        value.len = len;
        Ok(value)
    }
}

impl<const N: usize> fmt::Debug for BoundedBytes<N> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.debug_list().entries(self.as_slice()).finish()
    }
}

/// The 128-bit unique ID every DroneCAN node has (its hardware's serial
/// number, typically), the key of dynamic node ID allocation.
pub type UniqueId = [u8; 16];

/// `uavcan.protocol.dynamic_node_id.Allocation` (1): the allocation
/// exchange. From an anonymous node it is a request (its preferred node ID
/// and up to 6 more bytes of its unique ID); from an allocator it echoes the
/// unique ID received so far, and carries the granted node ID once all 16
/// bytes are in.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Allocation {
    /// uint7: the preferred node ID in a request (0: no preference), the
    /// allocated one in a response (0 until granted).
    pub node_id: u8,
    /// A request's first stage (the first bytes of the unique ID).
    pub first_part_of_unique_id: bool,
    /// uint8[<=16], tail array: part of the unique ID.
    pub unique_id: BoundedBytes<16>,
}

impl Allocation {
    /// An allocatee waits at least this long between first-stage requests.
    pub const MIN_REQUEST_PERIOD_MS: u16 = 600;
    /// ... and at most this long.
    pub const MAX_REQUEST_PERIOD_MS: u16 = 1000;
    /// An allocatee's longest wait before its follow-up request.
    pub const MAX_FOLLOWUP_DELAY_MS: u16 = 400;
    /// The allocator forgets a half-received unique ID after this long.
    pub const FOLLOWUP_TIMEOUT_MS: u16 = 500;
    /// Unique ID bytes one (single-frame) request carries at most.
    pub const MAX_LENGTH_OF_UNIQUE_ID_IN_REQUEST: usize = 6;
    /// `node_id` of a request without a preference.
    pub const ANY_NODE_ID: u8 = 0;
}

impl Message for Allocation {
    const DATA_TYPE_ID: u16 = 1;
    const SIGNATURE: u64 = 0x0B2A_8126_20A1_1D40;
    /// 8 bits and 16 bytes.
    const MAX_PAYLOAD_BYTES: usize = 17;

    fn encode(&self, out: &mut [u8]) -> Result<usize, EncodeError> {
        let mut writer = BitWriter::new(out);
        writer.write_unsigned_saturated(u64::from(self.node_id), 7)?;
        writer.write_bool(self.first_part_of_unique_id)?;
        writer.write_bytes(self.unique_id.as_slice())?;
        Ok(writer.finish())
    }

    fn decode(payload: &[u8]) -> Result<Self, DecodeError> {
        let mut reader = BitReader::new(payload);
        Ok(Self {
            node_id: reader.read_unsigned(7)? as u8,
            first_part_of_unique_id: reader.read_bool()?,
            unique_id: BoundedBytes::read_tail(&mut reader)?,
        })
    }
}

/// `uavcan.protocol.SoftwareVersion`.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct SoftwareVersion {
    /// uint8.
    pub major: u8,
    /// uint8.
    pub minor: u8,
    /// uint8: bit 0 `vcs_commit` is set, bit 1 `image_crc` is set.
    pub optional_field_flags: u8,
    /// uint32: version control commit (e.g. the short git hash).
    pub vcs_commit: u32,
    /// uint64: CRC-64-WE of the firmware image.
    pub image_crc: u64,
}

impl SoftwareVersion {
    /// `optional_field_flags`: `vcs_commit` is set.
    pub const OPTIONAL_FIELD_FLAG_VCS_COMMIT: u8 = 1;
    /// `optional_field_flags`: `image_crc` is set.
    pub const OPTIONAL_FIELD_FLAG_IMAGE_CRC: u8 = 2;
}

/// `uavcan.protocol.HardwareVersion`.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct HardwareVersion {
    /// uint8.
    pub major: u8,
    /// uint8.
    pub minor: u8,
    /// uint8[16]: the node's unique ID.
    pub unique_id: UniqueId,
    /// uint8[<=255], 8-bit length prefix.
    pub certificate_of_authenticity: BoundedBytes<255>,
}

/// `uavcan.protocol.GetNodeInfo` (service 1), request: empty.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct GetNodeInfoRequest;

/// The signature of `uavcan.protocol.GetNodeInfo`.
const GET_NODE_INFO_SIGNATURE: u64 = 0xEE46_8A81_21C4_6A9E;

impl ServicePayload for GetNodeInfoRequest {
    const SERVICE_TYPE_ID: u8 = 1;
    const SIGNATURE: u64 = GET_NODE_INFO_SIGNATURE;
    const IS_REQUEST: bool = true;
    const MAX_PAYLOAD_BYTES: usize = 0;

    fn encode(&self, _out: &mut [u8]) -> Result<usize, EncodeError> {
        Ok(0)
    }

    fn decode(payload: &[u8]) -> Result<Self, DecodeError> {
        super::messages::expect_exact_length(payload, 0)?;
        Ok(Self)
    }
}

/// `uavcan.protocol.GetNodeInfo` (service 1), response: who a node is.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct GetNodeInfoResponse {
    /// Its current NodeStatus.
    pub status: NodeStatus,
    /// Its firmware's version.
    pub software_version: SoftwareVersion,
    /// Its hardware's version and unique ID.
    pub hardware_version: HardwareVersion,
    /// uint8[<=80], tail array: e.g. `org.ardupilot.ap_periph`.
    pub name: BoundedBytes<80>,
}

impl ServicePayload for GetNodeInfoResponse {
    const SERVICE_TYPE_ID: u8 = 1;
    const SIGNATURE: u64 = GET_NODE_INFO_SIGNATURE;
    const IS_REQUEST: bool = false;
    /// 7 + 15 + (2 + 16 + 1 + 255) + 80 bytes.
    const MAX_PAYLOAD_BYTES: usize = 376;

    fn encode(&self, out: &mut [u8]) -> Result<usize, EncodeError> {
        let mut writer = BitWriter::new(out);
        self.status.write_to(&mut writer)?;
        let software = &self.software_version;
        writer.write_unsigned(u64::from(software.major), 8)?;
        writer.write_unsigned(u64::from(software.minor), 8)?;
        writer.write_unsigned(u64::from(software.optional_field_flags), 8)?;
        writer.write_unsigned(u64::from(software.vcs_commit), 32)?;
        writer.write_unsigned(software.image_crc, 64)?;
        let hardware = &self.hardware_version;
        writer.write_unsigned(u64::from(hardware.major), 8)?;
        writer.write_unsigned(u64::from(hardware.minor), 8)?;
        writer.write_bytes(&hardware.unique_id)?;
        hardware
            .certificate_of_authenticity
            .write_prefixed(&mut writer, 8)?;
        writer.write_bytes(self.name.as_slice())?;
        Ok(writer.finish())
    }

    fn decode(payload: &[u8]) -> Result<Self, DecodeError> {
        let mut reader = BitReader::new(payload);
        let status = NodeStatus::read_from(&mut reader)?;
        let software_version = SoftwareVersion {
            major: reader.read_unsigned(8)? as u8,
            minor: reader.read_unsigned(8)? as u8,
            optional_field_flags: reader.read_unsigned(8)? as u8,
            vcs_commit: reader.read_unsigned(32)? as u32,
            image_crc: reader.read_unsigned(64)?,
        };
        let major = reader.read_unsigned(8)? as u8;
        let minor = reader.read_unsigned(8)? as u8;
        let mut unique_id = [0u8; 16];
        reader.read_bytes(&mut unique_id)?;
        let certificate_of_authenticity = BoundedBytes::read_prefixed(&mut reader, 8)?;
        Ok(Self {
            status,
            software_version,
            hardware_version: HardwareVersion {
                major,
                minor,
                unique_id,
                certificate_of_authenticity,
            },
            name: BoundedBytes::read_tail(&mut reader)?,
        })
    }
}
