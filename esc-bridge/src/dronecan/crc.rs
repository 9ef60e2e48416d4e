//! The multi-frame transfer CRC (`docs/can.md`, Multi-frame transfers and the CRC).
//!
//! CRC-16-CCITT-FALSE (poly 0x1021, init 0xFFFF, no reflection, no final
//! xor) over the data type signature as 8 little-endian bytes followed by
//! the payload. Seeding with the signature makes a receiver that expects a
//! different definition of the type reject the transfer, which is the only
//! type check v0 has. A 256-entry table is built at compile time.

const POLYNOMIAL: u16 = 0x1021;

const TABLE: [u16; 256] = build_table();

const fn build_table() -> [u16; 256] {
    let mut table = [0u16; 256];
    let mut index = 0;
    while index < 256 {
        let mut crc = (index as u16) << 8;
        let mut bit = 0;
        while bit < 8 {
            crc = if crc & 0x8000 != 0 {
                (crc << 1) ^ POLYNOMIAL
            } else {
                crc << 1
            };
            bit += 1;
        }
        table[index] = crc;
        index += 1;
    }
    table
}

/// A running transfer CRC.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct TransferCrc(u16);

impl TransferCrc {
    /// The CRC-16-CCITT-FALSE initial value.
    pub const INITIAL: u16 = 0xFFFF;

    /// A CRC with no input yet (the anonymous-discriminator seed).
    pub const fn new() -> Self {
        Self(Self::INITIAL)
    }

    /// The CRC after the signature bytes: libcanard's per-type `base_crc`.
    pub const fn for_signature(signature: u64) -> Self {
        let mut crc = Self::new();
        crc.add(&signature.to_le_bytes());
        crc
    }

    /// Feeds `bytes` into the CRC.
    pub const fn add(&mut self, bytes: &[u8]) {
        // A `while` loop because `for` is not allowed in a `const fn`;
        // neither index can go out of bounds (index < len; a u8 into 256).
        let mut index = 0;
        while index < bytes.len() {
            let byte = bytes[index];
            let table_index = ((self.0 >> 8) as u8 ^ byte) as usize;
            self.0 = (self.0 << 8) ^ TABLE[table_index];
            index += 1;
        }
    }

    /// The CRC of everything fed so far.
    pub const fn value(self) -> u16 {
        self.0
    }
}

impl Default for TransferCrc {
    fn default() -> Self {
        Self::new()
    }
}

/// CRC-16-CCITT-FALSE of `bytes` from the standard 0xFFFF seed.
pub const fn crc16_ccitt_false(bytes: &[u8]) -> u16 {
    let mut crc = TransferCrc::new();
    crc.add(bytes);
    crc.value()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn check_value() {
        assert_eq!(crc16_ccitt_false(b"123456789"), 0x29B1);
        assert_eq!(crc16_ccitt_false(b""), 0xFFFF);
    }

    #[test]
    fn base_crcs_match_the_reference_table() {
        // `docs/can.md`, Data types: (signature, base_crc).
        let table = [
            (0x217F_5C87_D7EC_951D, 0xE4B8), // esc.RawCommand
            (0xCE0F_9F62_1CF7_E70B, 0xF8B4), // esc.RPMCommand
            (0xA9AF_28AE_A2FB_B254, 0x1591), // esc.Status
            (0x02DC_203C_5096_0EDC, 0xE786), // esc.StatusExtended
            (0x0F08_68D0_C1A7_C6F1, 0xBE5F), // protocol.NodeStatus
            (0xEE46_8A81_21C4_6A9E, 0xD9A7), // protocol.GetNodeInfo
            (0x8700_F375_556A_8003, 0x1890), // safety.ArmingStatus
            (0xE965_701A_95A1_A6A1, 0x06A7), // ardupilot SafetyState
            (0xD8A7_4862_38EC_3AF3, 0x5E37), // actuator.ArrayCommand
        ];
        for (signature, base_crc) in table {
            assert_eq!(
                TransferCrc::for_signature(signature).value(),
                base_crc,
                "{signature:#018x}"
            );
        }
    }

    #[test]
    fn incremental_equals_one_shot() {
        let mut crc = TransferCrc::for_signature(0x0123_4567_89AB_CDEF);
        crc.add(b"1234");
        crc.add(b"56789");
        let mut whole = [0u8; 17];
        whole[..8].copy_from_slice(&0x0123_4567_89AB_CDEFu64.to_le_bytes());
        whole[8..].copy_from_slice(b"123456789");
        assert_eq!(crc.value(), crc16_ccitt_false(&whole));
    }
}
