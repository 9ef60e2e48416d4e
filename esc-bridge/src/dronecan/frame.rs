//! Extended CAN 2.0B frames and `candump -L` log lines.
//!
//! DroneCAN only uses 29-bit data frames with up to 8 bytes, so that is all
//! [`CanFrame`] can hold; standard IDs, remote frames and CAN FD are
//! rejected when parsing a log rather than silently misread. Writing a log
//! line goes through [`core::fmt::Display`] and needs no allocation;
//! parsing returns an owned interface name (it is test and tool code).

use core::fmt;

/// Largest 29-bit identifier.
pub const CAN_MAX_EXTENDED_ID: u32 = 0x1FFF_FFFF;

/// Classic CAN payload limit.
pub const CAN_MAX_DATA_BYTES: usize = 8;

/// An extended (29-bit) classic CAN data frame.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct CanFrame {
    id: u32,
    len: u8,
    /// Bytes past `len` are always zero, so the derived equality is
    /// equality of the frames.
    data: [u8; CAN_MAX_DATA_BYTES],
}

/// Why a frame could not be built or a candump line not parsed.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum FrameError {
    /// [`CanFrame::new`] was given an ID wider than 29 bits (also an
    /// 8-digit candump ID above 0x1FFF_FFFF, e.g. an error frame).
    #[error("CAN ID {id:#x} does not fit in 29 bits")]
    IdOutOfRange {
        /// The identifier given.
        id: u32,
    },
    /// More than 8 data bytes, given to [`CanFrame::new`] or in a candump line.
    #[error("{len} data bytes exceed the classic CAN limit of 8")]
    DataTooLong {
        /// Data bytes given.
        len: usize,
    },
    /// The candump line is empty.
    #[error("candump line has no `(timestamp)` field")]
    MissingTimestamp,
    /// The first field is not a parenthesised decimal number of seconds.
    #[error("candump timestamp `{0}` is not `(seconds.micros)`")]
    MalformedTimestamp(String),
    /// The line ends after the timestamp.
    #[error("candump line has no interface field")]
    MissingInterface,
    /// The line ends after the interface.
    #[error("candump line has no `ID#DATA` field")]
    MissingFrame,
    /// More fields follow `ID#DATA` (the offending field).
    #[error("unexpected text after the frame: `{0}`")]
    TrailingText(String),
    /// The frame field has no `#`.
    #[error("frame `{0}` has no `#` between ID and data")]
    MissingSeparator(String),
    /// A 3-hex-digit ID: a standard (11-bit) frame.
    #[error("standard (11-bit) ID `{0}`: DroneCAN uses extended IDs only")]
    StandardIdNotSupported(String),
    /// The ID is not 8 hex digits (nor a 3-digit standard ID).
    #[error("CAN ID `{0}` is not 8 hex digits")]
    MalformedId(String),
    /// The data starts with `R`: a remote transmission request.
    #[error("remote (RTR) frame `{0}`: DroneCAN uses data frames only")]
    RemoteFrameNotSupported(String),
    /// `ID##…`: a CAN FD frame.
    #[error("CAN FD frame `{0}`: only classic CAN is supported")]
    CanFdNotSupported(String),
    /// The data is not pairs of hex digits.
    #[error("frame data `{0}` is not an even number of hex digits")]
    MalformedData(String),
}

impl CanFrame {
    /// A frame with `id` (≤ 0x1FFF_FFFF) and up to 8 data bytes.
    pub fn new(id: u32, data: &[u8]) -> Result<Self, FrameError> {
        if id > CAN_MAX_EXTENDED_ID {
            return Err(FrameError::IdOutOfRange { id });
        }
        let mut bytes = [0u8; CAN_MAX_DATA_BYTES];
        let Some(destination) = bytes.get_mut(..data.len()) else {
            return Err(FrameError::DataTooLong { len: data.len() });
        };
        destination.copy_from_slice(data);
        Ok(Self {
            id,
            len: data.len() as u8,
            data: bytes,
        })
    }

    /// For the transport, which builds IDs from checked fields and never
    /// more than 8 bytes: keeps the invariants by masking instead of failing.
    pub(crate) const fn from_parts(id: u32, data: [u8; CAN_MAX_DATA_BYTES], len: usize) -> Self {
        let len = if len > CAN_MAX_DATA_BYTES {
            CAN_MAX_DATA_BYTES
        } else {
            len
        };
        // `while`: `for` is not allowed in a `const fn`; index < 8 = data.len().
        let mut data = data;
        let mut index = len;
        while index < CAN_MAX_DATA_BYTES {
            data[index] = 0;
            index += 1;
        }
        Self {
            id: id & CAN_MAX_EXTENDED_ID,
            len: len as u8,
            data,
        }
    }

    /// The 29-bit identifier.
    pub const fn id(&self) -> u32 {
        self.id
    }

    /// The data bytes (0..=8; for DroneCAN the last one is the tail byte).
    pub fn data(&self) -> &[u8] {
        self.data.get(..usize::from(self.len)).unwrap_or(&[])
    }

    /// The frame as one `candump -L` line (without newline), e.g.
    /// `(1702450000.123456) vcan0 1F04060A#E80F407B82E80FC0`.
    pub fn to_candump_line<'a>(&self, timestamp_s: f64, interface: &'a str) -> CandumpLine<'a> {
        CandumpLine {
            frame: *self,
            timestamp_s,
            interface,
        }
    }

    /// Parses one `candump -L` line; see [`parse_candump_line`].
    pub fn parse_candump_line(line: &str) -> Result<(f64, String, CanFrame), FrameError> {
        parse_candump_line(line)
    }
}

/// Parses one `candump -L` line of an extended data frame into
/// (timestamp in s, interface, frame), e.g.
/// `(1702450000.123456) vcan0 1F04060A#E80F407B82E80FC0`.
pub fn parse_candump_line(line: &str) -> Result<(f64, String, CanFrame), FrameError> {
    let mut fields = line.split_ascii_whitespace();
    let timestamp_field = fields.next().ok_or(FrameError::MissingTimestamp)?;
    let timestamp_s = parse_timestamp(timestamp_field)?;
    let interface = fields.next().ok_or(FrameError::MissingInterface)?;
    let frame_field = fields.next().ok_or(FrameError::MissingFrame)?;
    if let Some(extra) = fields.next() {
        return Err(FrameError::TrailingText(extra.to_owned()));
    }
    let (id_text, data_text) = frame_field
        .split_once('#')
        .ok_or_else(|| FrameError::MissingSeparator(frame_field.to_owned()))?;
    // candump writes CAN FD frames as `ID##<flags><data>`.
    if data_text.starts_with('#') {
        return Err(FrameError::CanFdNotSupported(frame_field.to_owned()));
    }
    // candump writes 3 hex digits for standard IDs, 8 for extended ones.
    let all_hex = id_text.bytes().all(|byte| byte.is_ascii_hexdigit());
    if id_text.len() == 3 && all_hex {
        return Err(FrameError::StandardIdNotSupported(id_text.to_owned()));
    }
    if id_text.len() != 8 || !all_hex {
        return Err(FrameError::MalformedId(id_text.to_owned()));
    }
    let id = u32::from_str_radix(id_text, 16)
        .map_err(|_| FrameError::MalformedId(id_text.to_owned()))?;
    if data_text.starts_with(['R', 'r']) {
        return Err(FrameError::RemoteFrameNotSupported(frame_field.to_owned()));
    }
    let data = parse_hex_data(data_text)?;
    let frame = CanFrame::new(id, data.as_slice())?;
    Ok((timestamp_s, interface.to_owned(), frame))
}

fn parse_timestamp(field: &str) -> Result<f64, FrameError> {
    let malformed = || FrameError::MalformedTimestamp(field.to_owned());
    let inner = field
        .strip_prefix('(')
        .and_then(|rest| rest.strip_suffix(')'))
        .ok_or_else(malformed)?;
    // f64's parser also takes "inf", "NaN" and exponents; candump only
    // writes digits and one dot.
    if inner.is_empty()
        || !inner
            .bytes()
            .all(|byte| byte.is_ascii_digit() || byte == b'.')
    {
        return Err(malformed());
    }
    inner.parse::<f64>().map_err(|_| malformed())
}

fn parse_hex_data(text: &str) -> Result<Vec<u8>, FrameError> {
    let malformed = || FrameError::MalformedData(text.to_owned());
    if !text.len().is_multiple_of(2) || !text.bytes().all(|byte| byte.is_ascii_hexdigit()) {
        return Err(malformed());
    }
    if text.len() / 2 > CAN_MAX_DATA_BYTES {
        return Err(FrameError::DataTooLong {
            len: text.len() / 2,
        });
    }
    text.as_bytes()
        .chunks_exact(2)
        .map(|pair| {
            core::str::from_utf8(pair)
                .ok()
                .and_then(|digits| u8::from_str_radix(digits, 16).ok())
                .ok_or_else(malformed)
        })
        .collect()
}

/// A frame formatted as a `candump -L` line; see [`CanFrame::to_candump_line`].
#[derive(Clone, Copy, Debug)]
pub struct CandumpLine<'a> {
    frame: CanFrame,
    timestamp_s: f64,
    interface: &'a str,
}

impl fmt::Display for CandumpLine<'_> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(
            f,
            "({:.6}) {} {:08X}#",
            self.timestamp_s,
            self.interface,
            self.frame.id()
        )?;
        for byte in self.frame.data() {
            write!(f, "{byte:02X}")?;
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const GOLDEN_LINE: &str = "(1702450000.123456) vcan0 1F04060A#E80F407B82E80FC0";

    fn golden_frame() -> CanFrame {
        CanFrame::new(
            0x1F04_060A,
            &[0xE8, 0x0F, 0x40, 0x7B, 0x82, 0xE8, 0x0F, 0xC0],
        )
        .unwrap()
    }

    #[test]
    fn frame_construction_checks_limits() {
        assert_eq!(
            CanFrame::new(0x2000_0000, &[]),
            Err(FrameError::IdOutOfRange { id: 0x2000_0000 })
        );
        assert_eq!(
            CanFrame::new(1, &[0; 9]),
            Err(FrameError::DataTooLong { len: 9 })
        );
        let frame = CanFrame::new(CAN_MAX_EXTENDED_ID, &[1, 2, 3]).unwrap();
        assert_eq!(frame.id(), CAN_MAX_EXTENDED_ID);
        assert_eq!(frame.data(), &[1, 2, 3]);
        assert_eq!(CanFrame::new(0, &[]).unwrap().data(), &[] as &[u8]);
        // from_parts masks what it cannot represent and zeroes unused bytes.
        let masked = CanFrame::from_parts(0xFFFF_FFFF, [7; 8], 2);
        assert_eq!(masked, CanFrame::new(CAN_MAX_EXTENDED_ID, &[7, 7]).unwrap());
        assert_eq!(CanFrame::from_parts(5, [1; 8], 20).data().len(), 8);
    }

    #[test]
    fn candump_line_has_the_exact_format() {
        let frame = golden_frame();
        assert_eq!(
            frame
                .to_candump_line(1_702_450_000.123456, "vcan0")
                .to_string(),
            GOLDEN_LINE
        );
        let short = CanFrame::new(0x0000_0155, &[0xC0]).unwrap();
        assert_eq!(
            short.to_candump_line(0.5, "can1").to_string(),
            "(0.500000) can1 00000155#C0"
        );
        let empty = CanFrame::new(0x1F00_0001, &[]).unwrap();
        assert_eq!(
            empty.to_candump_line(3.0, "vcan0").to_string(),
            "(3.000000) vcan0 1F000001#"
        );
    }

    #[test]
    fn candump_line_writes_without_allocating_into_a_fixed_buffer() {
        use core::fmt::Write;
        struct Fixed {
            bytes: [u8; 64],
            len: usize,
        }
        impl Write for Fixed {
            fn write_str(&mut self, text: &str) -> fmt::Result {
                let end = self.len + text.len();
                self.bytes
                    .get_mut(self.len..end)
                    .ok_or(fmt::Error)?
                    .copy_from_slice(text.as_bytes());
                self.len = end;
                Ok(())
            }
        }
        let mut out = Fixed {
            bytes: [0; 64],
            len: 0,
        };
        write!(
            out,
            "{}",
            golden_frame().to_candump_line(1_702_450_000.123456, "vcan0")
        )
        .unwrap();
        assert_eq!(&out.bytes[..out.len], GOLDEN_LINE.as_bytes());
    }

    #[test]
    fn candump_line_round_trips() {
        let (timestamp, interface, frame) = CanFrame::parse_candump_line(GOLDEN_LINE).unwrap();
        assert_eq!(timestamp, 1_702_450_000.123456);
        assert_eq!(interface, "vcan0");
        assert_eq!(frame, golden_frame());
        assert_eq!(
            frame.to_candump_line(timestamp, &interface).to_string(),
            GOLDEN_LINE
        );
        // Lower-case hex, surrounding whitespace and an empty payload parse.
        let (_, _, lower) =
            CanFrame::parse_candump_line("  (0.000001) can0 1f04060a#e80f  \n").unwrap();
        assert_eq!(lower, CanFrame::new(0x1F04_060A, &[0xE8, 0x0F]).unwrap());
        let (_, _, empty) = CanFrame::parse_candump_line("(1.0) can0 00000001#").unwrap();
        assert_eq!(empty.data(), &[] as &[u8]);
    }

    #[test]
    fn candump_parse_errors_are_specific() {
        let cases: [(&str, FrameError); 17] = [
            ("", FrameError::MissingTimestamp),
            (
                "1702450000.1 vcan0 1F04060A#C0",
                FrameError::MalformedTimestamp("1702450000.1".into()),
            ),
            (
                "(inf) vcan0 1F04060A#C0",
                FrameError::MalformedTimestamp("(inf)".into()),
            ),
            ("(1.0)", FrameError::MissingInterface),
            ("(1.0) vcan0", FrameError::MissingFrame),
            (
                "(1.0) vcan0 1F04060A#C0 R",
                FrameError::TrailingText("R".into()),
            ),
            (
                "(1.0) vcan0 1F04060AC0",
                FrameError::MissingSeparator("1F04060AC0".into()),
            ),
            (
                "(1.0) vcan0 123#C0",
                FrameError::StandardIdNotSupported("123".into()),
            ),
            (
                "(1.0) vcan0 1F0406#C0",
                FrameError::MalformedId("1F0406".into()),
            ),
            (
                "(1.0) vcan0 1F04060G#C0",
                FrameError::MalformedId("1F04060G".into()),
            ),
            (
                "(1.0) vcan0 +F04060A#C0",
                FrameError::MalformedId("+F04060A".into()),
            ),
            (
                "(1.0) vcan0 3F04060A#C0",
                FrameError::IdOutOfRange { id: 0x3F04_060A },
            ),
            (
                "(1.0) vcan0 1F04060A#R",
                FrameError::RemoteFrameNotSupported("1F04060A#R".into()),
            ),
            (
                "(1.0) vcan0 1F04060A#R8",
                FrameError::RemoteFrameNotSupported("1F04060A#R8".into()),
            ),
            (
                "(1.0) vcan0 1F04060A##1E80F",
                FrameError::CanFdNotSupported("1F04060A##1E80F".into()),
            ),
            (
                "(1.0) vcan0 1F04060A#E80",
                FrameError::MalformedData("E80".into()),
            ),
            (
                "(1.0) vcan0 1F04060A#E80F407B82E80FC0AA",
                FrameError::DataTooLong { len: 9 },
            ),
        ];
        for (line, expected) in cases {
            assert_eq!(
                CanFrame::parse_candump_line(line),
                Err(expected),
                "{line:?}"
            );
        }
        assert_eq!(
            CanFrame::parse_candump_line("(1.0) vcan0 1F04060A#E8ZZ"),
            Err(FrameError::MalformedData("E8ZZ".into()))
        );
    }
}
