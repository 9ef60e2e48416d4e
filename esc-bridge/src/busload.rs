//! CAN bus load from frames: how many bit times each frame occupies on a
//! classic CAN bus, and the load a frame log puts on a bus of a given bit
//! rate.
//!
//! An extended (29-bit) data frame with n data bytes has 54 + 8n bits from
//! SOF to the end of the CRC, which are subject to bit stuffing (after five
//! equal bits the transmitter inserts one opposite bit), plus 13 fixed-form
//! bits (CRC delimiter, ACK slot and delimiter, 7 EOF, 3 interframe space):
//! 67 + 8n bits before stuffing. [`frame_bits`] computes the exact stuffed
//! length (CRC-15 included, so it is the bit stream the controller sends);
//! [`worst_case_frame_bits`] is the classic upper bound
//! 67 + 8n + ⌊(54 + 8n − 1)/4⌋ (Davis et al. 2007). vcan has no bit rate,
//! so on vcan these are the figures a real 1 Mbit/s bus would see.
//!
//! Offline analysis (it builds each frame's bit stream on the heap); not
//! for the tick loop.

use crate::dronecan::CanFrame;

/// Bits of an extended data frame outside the stuffed region.
const FIXED_TAIL_BITS: u32 = 13;

/// CAN's CRC-15 (polynomial 0x4599) over a bit sequence.
fn crc15(bits: &[bool]) -> u16 {
    let mut crc: u16 = 0;
    for &bit in bits {
        let feedback = bit ^ ((crc >> 14) & 1 == 1);
        crc = (crc << 1) & 0x7FFF;
        if feedback {
            crc ^= 0x4599;
        }
    }
    crc
}

fn push_bits(bits: &mut Vec<bool>, value: u32, count: u32) {
    for shift in (0..count).rev() {
        bits.push((value >> shift) & 1 == 1);
    }
}

/// Exact bit times of `frame` on the wire (stuffing included).
pub fn frame_bits(frame: &CanFrame) -> u32 {
    let id = frame.id();
    let data = frame.data();
    let mut bits = Vec::with_capacity(64 + 8 * data.len());
    bits.push(false); // SOF, dominant
    push_bits(&mut bits, id >> 18, 11); // base id
    bits.push(true); // SRR, recessive
    bits.push(true); // IDE, recessive: extended
    push_bits(&mut bits, id & 0x3FFFF, 18); // extended id
    bits.push(false); // RTR, dominant: data frame
    bits.push(false); // r1
    bits.push(false); // r0
    push_bits(&mut bits, data.len() as u32, 4); // DLC
    for byte in data {
        push_bits(&mut bits, u32::from(*byte), 8);
    }
    let crc = crc15(&bits);
    push_bits(&mut bits, u32::from(crc), 15);
    let mut stuffed = 0;
    let mut run_bit = None;
    let mut run_len = 0;
    for bit in bits.iter().copied() {
        if Some(bit) == run_bit {
            run_len += 1;
        } else {
            run_bit = Some(bit);
            run_len = 1;
        }
        if run_len == 5 {
            // The stuff bit is the opposite level and starts a new run.
            stuffed += 1;
            run_bit = Some(!bit);
            run_len = 1;
        }
    }
    bits.len() as u32 + stuffed + FIXED_TAIL_BITS
}

/// Upper bound of the bit times of an extended frame with `data_len` bytes.
pub fn worst_case_frame_bits(data_len: usize) -> u32 {
    let stuffable = 54 + 8 * data_len as u32;
    stuffable + FIXED_TAIL_BITS + (stuffable - 1) / 4
}

/// Bus load of a frame log over its duration.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct BusLoad {
    /// Frames in the log.
    pub frames: usize,
    /// Time from the first frame to the last, s.
    pub duration_s: f64,
    /// Fraction of the bus's bit times used, with exact stuffing.
    pub exact: f64,
    /// The same with every frame at its worst-case stuffing.
    pub worst_case: f64,
}

/// Load that `frames` (time-stamped in seconds, in order) put on a bus of
/// `bitrate_bit_s` over `[first, last]`. `None` with fewer than two frames
/// or no elapsed time.
pub fn bus_load(frames: &[(f64, CanFrame)], bitrate_bit_s: f64) -> Option<BusLoad> {
    let (first, last) = (frames.first()?.0, frames.last()?.0);
    let duration_s = last - first;
    if frames.len() < 2 || duration_s <= 0.0 || bitrate_bit_s <= 0.0 {
        return None;
    }
    let exact_bits: u64 = frames
        .iter()
        .map(|(_, frame)| u64::from(frame_bits(frame)))
        .sum();
    let worst_bits: u64 = frames
        .iter()
        .map(|(_, frame)| u64::from(worst_case_frame_bits(frame.data().len())))
        .sum();
    let capacity = bitrate_bit_s * duration_s;
    Some(BusLoad {
        frames: frames.len(),
        duration_s,
        exact: exact_bits as f64 / capacity,
        worst_case: worst_bits as f64 / capacity,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn frame(id: u32, data: &[u8]) -> CanFrame {
        CanFrame::new(id, data).expect("frame")
    }

    #[test]
    fn reference_frames_have_their_published_stuffed_lengths() {
        // The frames of `docs/can.md` (Bus load): RawCommand [1000, 2000,
        // 3000, 4000] stuffs to 141 bits; NodeStatus (uptime 123, node 20)
        // to 144 (13 stuff bits, no run of six equal bits anywhere).
        let raw = frame(
            0x1F04_060A,
            &[0xE8, 0x0F, 0x40, 0x7B, 0x82, 0xE8, 0x0F, 0xC0],
        );
        let node = frame(0x1F01_5514, &[0x7B, 0, 0, 0, 0, 0, 0, 0xC0]);
        assert_eq!(frame_bits(&raw), 141);
        assert_eq!(frame_bits(&node), 144);
    }

    #[test]
    fn stuffing_lies_between_nominal_and_worst_case() {
        let mut state = 0x9E37_79B9_7F4A_7C15u64;
        for _ in 0..2000 {
            state ^= state << 13;
            state ^= state >> 7;
            state ^= state << 17;
            let len = (state % 9) as usize;
            let bytes = state.to_le_bytes();
            let id = (state >> 35) as u32 & 0x1FFF_FFFF;
            let f = frame(id, &bytes[..len]);
            let bits = frame_bits(&f);
            assert!(bits >= 67 + 8 * len as u32, "{f:?}: {bits}");
            assert!(bits <= worst_case_frame_bits(len), "{f:?}: {bits}");
        }
        assert_eq!(worst_case_frame_bits(8), 160);
        assert_eq!(worst_case_frame_bits(3), 110);
    }

    #[test]
    fn an_all_zero_frame_needs_the_most_stuff_bits_of_its_kind() {
        // Long dominant runs: a stuff bit every 4 bits after the first 5.
        let zeros = frame(0, &[0; 8]);
        let mixed = frame(0x1555_5555, &[0x55; 8]);
        assert!(frame_bits(&zeros) > frame_bits(&mixed));
    }

    #[test]
    fn load_is_bits_over_capacity() {
        let f = frame(
            0x1F04_060A,
            &[0xE8, 0x0F, 0x40, 0x7B, 0x82, 0xE8, 0x0F, 0xC0],
        );
        // 1001 frames over 1 s at 1 Mbit/s: 1001 × 141 bits.
        let frames: Vec<(f64, CanFrame)> = (0..=1000).map(|i| (i as f64 * 0.001, f)).collect();
        let load = bus_load(&frames, 1e6).expect("load");
        assert!((load.exact - 1001.0 * 141.0 / 1e6).abs() < 1e-9);
        assert!((load.worst_case - 1001.0 * 160.0 / 1e6).abs() < 1e-9);
        assert_eq!(bus_load(&frames[..1], 1e6), None);
    }
}
