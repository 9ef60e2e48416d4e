//! Cross-check of the DroneCAN codec against pydronecan, an independent
//! implementation (`tests/pydronecan_crosscheck.py` is its half).
//!
//! (a) Rust encodes a few hundred pseudo-random transfers of every type into
//!     a candump log; pydronecan decodes them; the fields must match what
//!     the Rust decoder reads from the same frames.
//! (b) pydronecan encodes pseudo-random transfers; the Rust [`Receiver`]
//!     must reassemble them (two transfers interleaved at a time) into the
//!     fields pydronecan decodes, and the Rust encoder must produce the
//!     identical frames from the same inputs.
//!
//! Float fields are compared as f32 bit patterns (NaN as NaN). The Python
//! interpreter is `$QUADRIG_PYTHON`, else `/var/tmp/quadrig-venv/bin/python`;
//! if it or pydronecan is missing the tests fail: a cross-check that skips
//! silently checks nothing.
//!
//! This binary also installs a counting allocator to prove the codec's hot
//! path (encode, segment, reassemble, decode, candump formatting) never
//! allocates.

mod support;

use rig_msgs::noise::SplitMix64;
use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;
use std::fmt::Write as _;
use std::path::PathBuf;

use esc_bridge::dronecan::{
    ArmingStatus, CanFrame, EscStatus, EscStatusExtended, Message, NodeHealth, NodeId, NodeMode,
    NodeStatus, Priority, RawCommand, ReceivedTransfer, Receiver, RpmCommand, SafetyState,
    TransferFrames, TransferId, Transmitter, encode_transfer, f16_bits_to_f32, parse_candump_line,
};
use serde_json::{Value, json};

/// Counts allocations per thread, so parallel tests do not disturb each other.
struct CountingAllocator;

thread_local! {
    static ALLOCATIONS: Cell<u64> = const { Cell::new(0) };
}

fn count_allocation() {
    // `try_with`: a thread being torn down may still allocate.
    let _ = ALLOCATIONS.try_with(|count| count.set(count.get() + 1));
}

unsafe impl GlobalAlloc for CountingAllocator {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        count_allocation();
        unsafe { System.alloc(layout) }
    }

    unsafe fn alloc_zeroed(&self, layout: Layout) -> *mut u8 {
        count_allocation();
        unsafe { System.alloc_zeroed(layout) }
    }

    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        count_allocation();
        unsafe { System.realloc(ptr, layout, new_size) }
    }

    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        unsafe { System.dealloc(ptr, layout) }
    }
}

#[global_allocator]
static ALLOCATOR: CountingAllocator = CountingAllocator;

fn allocations() -> u64 {
    ALLOCATIONS.with(Cell::get)
}

/// Readings plus the float16 edge cases: NaN, exact ties, values that
/// saturate, subnormals, ±0 and infinities.
fn float(rng: &mut SplitMix64) -> f32 {
    let sign = (rng.next_u64() as u32 & 1) << 31;
    match rng.below(20) {
        0 | 1 => f32::NAN,
        2..=4 => {
            let exponent = 113 + rng.below(30) as u32;
            let mantissa = (rng.next_u64() as u32 & 0x3FF) << 13 | 0x1000;
            f32::from_bits(sign | exponent << 23 | mantissa)
        }
        5 => f32::from_bits(sign | (0x4780_0000 + (rng.next_u64() as u32 & 0x00FF_FFFF))),
        6 => f32::from_bits(sign | (rng.next_u64() as u32 % 0x3880_0000)),
        7 => f32::from_bits(sign),
        8 => f32::from_bits(sign | 0x7F80_0000),
        _ => (rng.below(100_000) as f32 - 50_000.0) / 97.0,
    }
}

/// One message of any of the seven types.
#[derive(Clone, Debug)]
enum Sample {
    RawCommand(RawCommand),
    EscStatus(EscStatus),
    NodeStatus(NodeStatus),
    SafetyState(SafetyState),
    ArmingStatus(ArmingStatus),
    EscStatusExtended(EscStatusExtended),
    RpmCommand(RpmCommand),
}

fn node_mode(code: u8) -> NodeMode {
    match code {
        0 => NodeMode::Operational,
        1 => NodeMode::Initialization,
        2 => NodeMode::Maintenance,
        3 => NodeMode::SoftwareUpdate,
        7 => NodeMode::Offline,
        reserved => NodeMode::Reserved(reserved),
    }
}

fn node_mode_code(mode: NodeMode) -> u8 {
    match mode {
        NodeMode::Operational => 0,
        NodeMode::Initialization => 1,
        NodeMode::Maintenance => 2,
        NodeMode::SoftwareUpdate => 3,
        NodeMode::Offline => 7,
        NodeMode::Reserved(code) => code,
    }
}

fn node_health(code: u64) -> NodeHealth {
    match code {
        0 => NodeHealth::Ok,
        1 => NodeHealth::Warning,
        2 => NodeHealth::Error,
        3 => NodeHealth::Critical,
        other => panic!("health {other} from pydronecan"),
    }
}

/// JSON form of an f32 as the Python script writes it: the bit pattern,
/// with every NaN collapsed into one marker.
fn float_json(value: f32) -> Value {
    if value.is_nan() {
        json!("NaN")
    } else {
        json!(value.to_bits())
    }
}

fn normalise_python_float(value: &Value) -> Value {
    let bits = value.as_u64().expect("float bits") as u32;
    float_json(f32::from_bits(bits))
}

fn field<'a>(fields: &'a Value, name: &str) -> &'a Value {
    fields
        .get(name)
        .unwrap_or_else(|| panic!("field {name} missing in {fields}"))
}

fn uint(fields: &Value, name: &str) -> u64 {
    field(fields, name)
        .as_u64()
        .unwrap_or_else(|| panic!("{name} not an unsigned integer in {fields}"))
}

fn int(fields: &Value, name: &str) -> i64 {
    field(fields, name)
        .as_i64()
        .unwrap_or_else(|| panic!("{name} not an integer in {fields}"))
}

impl Sample {
    fn random(rng: &mut SplitMix64, index: usize) -> Self {
        match index % 7 {
            0 => {
                // 1..=20 ESCs: five or more are multi-frame.
                let count = 1 + rng.below(20) as usize;
                let commands: Vec<i16> = (0..count)
                    .map(|_| {
                        if rng.chance(90) {
                            rng.below(16384) as i16 - 8192
                        } else {
                            rng.next_u64() as i16 // saturates
                        }
                    })
                    .collect();
                Self::RawCommand(RawCommand::new(&commands).expect("≤ 20 commands"))
            }
            1 => Self::EscStatus(EscStatus {
                error_count: rng.next_u64() as u32,
                voltage_v: float(rng),
                current_a: float(rng),
                temperature_k: float(rng),
                rpm: rng.below(600_000) as i32 - 300_000,
                power_rating_pct: rng.next_u64() as u8,
                esc_index: rng.next_u64() as u8,
            }),
            2 => Self::NodeStatus(NodeStatus {
                uptime_s: rng.next_u64() as u32,
                health: node_health(rng.below(4)),
                mode: node_mode(rng.below(8) as u8),
                sub_mode: rng.next_u64() as u8,
                vendor_specific_status_code: rng.next_u64() as u16,
            }),
            3 => Self::SafetyState(SafetyState {
                status: rng.next_u64() as u8,
            }),
            4 => Self::ArmingStatus(ArmingStatus {
                status: rng.next_u64() as u8,
            }),
            5 => Self::EscStatusExtended(EscStatusExtended {
                // Beyond each field's width now and then: saturated.
                input_pct: rng.next_u64() as u8,
                output_pct: rng.next_u64() as u8,
                motor_temperature_deg_c: rng.below(700) as i16 - 350,
                motor_angle_deg: rng.below(600) as u16,
                status_flags: rng.next_u64() as u32 >> 12,
                esc_index: rng.below(40) as u8,
            }),
            _ => {
                let count = 1 + rng.below(20) as usize;
                let rpm: Vec<i32> = (0..count)
                    .map(|_| rng.below(300_000) as i32 - 150_000)
                    .collect();
                Self::RpmCommand(RpmCommand::new(&rpm).expect("≤ 20 set-points"))
            }
        }
    }

    /// The message from the script's `input` object.
    fn from_python_input(type_name: &str, input: &Value) -> Self {
        let float = |name: &str| f32::from_bits(uint(input, name) as u32);
        match type_name {
            "RawCommand" => {
                let commands: Vec<i16> = field(input, "cmd")
                    .as_array()
                    .expect("cmd array")
                    .iter()
                    .map(|value| value.as_i64().expect("cmd item") as i16)
                    .collect();
                Self::RawCommand(RawCommand::new(&commands).expect("≤ 20 commands"))
            }
            "EscStatus" => Self::EscStatus(EscStatus {
                error_count: uint(input, "error_count") as u32,
                voltage_v: float("voltage"),
                current_a: float("current"),
                temperature_k: float("temperature"),
                rpm: int(input, "rpm") as i32,
                power_rating_pct: uint(input, "power_rating_pct") as u8,
                esc_index: uint(input, "esc_index") as u8,
            }),
            "NodeStatus" => Self::NodeStatus(NodeStatus {
                uptime_s: uint(input, "uptime_sec") as u32,
                health: node_health(uint(input, "health")),
                mode: node_mode(uint(input, "mode") as u8),
                sub_mode: uint(input, "sub_mode") as u8,
                vendor_specific_status_code: uint(input, "vendor_specific_status_code") as u16,
            }),
            "SafetyState" => Self::SafetyState(SafetyState {
                status: uint(input, "status") as u8,
            }),
            "ArmingStatus" => Self::ArmingStatus(ArmingStatus {
                status: uint(input, "status") as u8,
            }),
            "EscStatusExtended" => Self::EscStatusExtended(EscStatusExtended {
                input_pct: uint(input, "input_pct") as u8,
                output_pct: uint(input, "output_pct") as u8,
                motor_temperature_deg_c: int(input, "motor_temperature_degC") as i16,
                motor_angle_deg: uint(input, "motor_angle") as u16,
                status_flags: uint(input, "status_flags") as u32,
                esc_index: uint(input, "esc_index") as u8,
            }),
            "RpmCommand" => {
                let rpm: Vec<i32> = field(input, "rpm")
                    .as_array()
                    .expect("rpm array")
                    .iter()
                    .map(|value| value.as_i64().expect("rpm item") as i32)
                    .collect();
                Self::RpmCommand(RpmCommand::new(&rpm).expect("≤ 20 set-points"))
            }
            other => panic!("unknown type {other} from the script"),
        }
    }

    fn decode(transfer: &ReceivedTransfer) -> Self {
        let decoded = match transfer.data_type_id() {
            Some(RawCommand::DATA_TYPE_ID) => transfer.decode().map(Self::RawCommand),
            Some(EscStatus::DATA_TYPE_ID) => transfer.decode().map(Self::EscStatus),
            Some(NodeStatus::DATA_TYPE_ID) => transfer.decode().map(Self::NodeStatus),
            Some(SafetyState::DATA_TYPE_ID) => transfer.decode().map(Self::SafetyState),
            Some(ArmingStatus::DATA_TYPE_ID) => transfer.decode().map(Self::ArmingStatus),
            Some(EscStatusExtended::DATA_TYPE_ID) => transfer.decode().map(Self::EscStatusExtended),
            Some(RpmCommand::DATA_TYPE_ID) => transfer.decode().map(Self::RpmCommand),
            other => panic!("unexpected data type {other:?}"),
        };
        decoded.unwrap_or_else(|error| panic!("decoding {transfer:?}: {error}"))
    }

    fn type_name(&self) -> &'static str {
        match self {
            Self::RawCommand(_) => "RawCommand",
            Self::EscStatus(_) => "EscStatus",
            Self::NodeStatus(_) => "NodeStatus",
            Self::SafetyState(_) => "SafetyState",
            Self::ArmingStatus(_) => "ArmingStatus",
            Self::EscStatusExtended(_) => "EscStatusExtended",
            Self::RpmCommand(_) => "RpmCommand",
        }
    }

    fn encode(
        &self,
        priority: Priority,
        source: NodeId,
        transfer_id: TransferId,
    ) -> TransferFrames {
        match self {
            Self::RawCommand(m) => encode_transfer(m, priority, source, transfer_id),
            Self::EscStatus(m) => encode_transfer(m, priority, source, transfer_id),
            Self::NodeStatus(m) => encode_transfer(m, priority, source, transfer_id),
            Self::SafetyState(m) => encode_transfer(m, priority, source, transfer_id),
            Self::ArmingStatus(m) => encode_transfer(m, priority, source, transfer_id),
            Self::EscStatusExtended(m) => encode_transfer(m, priority, source, transfer_id),
            Self::RpmCommand(m) => encode_transfer(m, priority, source, transfer_id),
        }
        .unwrap_or_else(|error| panic!("encoding {self:?}: {error}"))
    }

    /// The fields with pydronecan's names, floats as [`float_json`].
    fn fields_json(&self) -> Value {
        match self {
            Self::RawCommand(m) => json!({ "cmd": m.commands() }),
            Self::EscStatus(m) => json!({
                "error_count": m.error_count,
                "voltage": float_json(m.voltage_v),
                "current": float_json(m.current_a),
                "temperature": float_json(m.temperature_k),
                "rpm": m.rpm,
                "power_rating_pct": m.power_rating_pct,
                "esc_index": m.esc_index,
            }),
            Self::NodeStatus(m) => json!({
                "uptime_sec": m.uptime_s,
                "health": m.health as u8,
                "mode": node_mode_code(m.mode),
                "sub_mode": m.sub_mode,
                "vendor_specific_status_code": m.vendor_specific_status_code,
            }),
            Self::SafetyState(m) => json!({ "status": m.status }),
            Self::ArmingStatus(m) => json!({ "status": m.status }),
            Self::EscStatusExtended(m) => json!({
                "input_pct": m.input_pct,
                "output_pct": m.output_pct,
                "motor_temperature_degC": m.motor_temperature_deg_c,
                "motor_angle": m.motor_angle_deg,
                "status_flags": m.status_flags,
                "esc_index": m.esc_index,
            }),
            Self::RpmCommand(m) => json!({ "rpm": m.rpm() }),
        }
    }
}

/// The `fields` object of a script line with its floats normalised.
fn python_fields(line: &Value) -> Value {
    let mut fields = field(line, "fields").clone();
    if let Some(object) = fields.as_object_mut() {
        for name in ["voltage", "current", "temperature"] {
            if let Some(value) = object.get_mut(name) {
                *value = normalise_python_float(value);
            }
        }
    }
    fields
}

fn all_types_receiver() -> Receiver {
    Receiver::new(&[
        (RawCommand::DATA_TYPE_ID, RawCommand::SIGNATURE),
        (EscStatus::DATA_TYPE_ID, EscStatus::SIGNATURE),
        (NodeStatus::DATA_TYPE_ID, NodeStatus::SIGNATURE),
        (SafetyState::DATA_TYPE_ID, SafetyState::SIGNATURE),
        (ArmingStatus::DATA_TYPE_ID, ArmingStatus::SIGNATURE),
        (
            EscStatusExtended::DATA_TYPE_ID,
            EscStatusExtended::SIGNATURE,
        ),
        (RpmCommand::DATA_TYPE_ID, RpmCommand::SIGNATURE),
    ])
}

/// Runs `tests/pydronecan_crosscheck.py` and parses its JSON lines.
fn run_script(args: &[&str]) -> Vec<Value> {
    support::run_script("pydronecan_crosscheck.py", args)
}

#[test]
fn pydronecan_decodes_what_rust_encodes() {
    const TRANSFERS: usize = 400;
    let mut rng = SplitMix64(0x00C0_FFEE);
    let mut receiver = all_types_receiver();
    let mut log = String::new();
    let mut expected = Vec::new();
    let mut frame_count = 0usize;
    let mut multi_frame = 0usize;
    for index in 0..TRANSFERS {
        let sample = Sample::random(&mut rng, index);
        let source = NodeId::new(1 + rng.below(127) as u8).expect("node id");
        let transfer_id = TransferId::new(rng.below(32) as u8).expect("transfer id");
        let priority = Priority::new(rng.below(32) as u8).expect("priority");
        let frames = sample.encode(priority, source, transfer_id);
        if frames.len() > 1 {
            multi_frame += 1;
        }
        // What the Rust receiver makes of the frames is the reference
        // pydronecan must agree with; 3 s apart so every transfer starts
        // fresh whatever its transfer ID.
        let now_us = index as u64 * 3_000_000;
        let mut completed = None;
        for frame in &frames {
            let timestamp_s = 1_702_450_000.0 + frame_count as f64 * 0.000_25;
            writeln!(log, "{}", frame.to_candump_line(timestamp_s, "vcan0")).expect("write");
            frame_count += 1;
            completed = receiver.accept(frame, now_us).expect("own frames accepted");
        }
        let transfer = completed.expect("last frame completes the transfer");
        let decoded = Sample::decode(&transfer);
        expected.push(json!({
            "type": sample.type_name(),
            "source": source.get(),
            "transfer_id": transfer_id.get(),
            "priority": priority.get(),
            "fields": decoded.fields_json(),
        }));
    }
    // All EscStatus and most RawCommand transfers.
    assert!(
        multi_frame > TRANSFERS / 4,
        "{multi_frame} multi-frame transfers"
    );

    let path = PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join("rust_encoded_candump.log");
    std::fs::write(&path, log).expect("write the candump log");
    let decoded_by_python = run_script(&["decode", path.to_str().expect("UTF-8 path")]);
    assert_eq!(decoded_by_python.len(), TRANSFERS, "one line per transfer");
    for (index, (python, rust)) in decoded_by_python.iter().zip(&expected).enumerate() {
        for key in ["type", "source", "transfer_id", "priority"] {
            assert_eq!(
                python[key], rust[key],
                "transfer {index}: {key}\n{python}\n{rust}"
            );
        }
        assert_eq!(
            python_fields(python),
            rust["fields"],
            "transfer {index} fields: pydronecan vs Rust"
        );
    }
}

#[test]
fn rust_reassembles_and_reproduces_what_pydronecan_encodes() {
    const TRANSFERS: usize = 400;
    let lines = run_script(&["encode", &TRANSFERS.to_string(), "20240613"]);
    assert_eq!(lines.len(), TRANSFERS);
    let mut receiver = all_types_receiver();
    let mut multi_frame = 0;
    let mut interleaved = 0;
    // Pairs of consecutive transfers, their frames alternated when the two
    // use different CAN IDs (always, bar a chance collision), 3 s apart.
    for (pair_index, pair) in lines.chunks(2).enumerate() {
        let mut parsed: Vec<Vec<CanFrame>> = Vec::new();
        for line in pair {
            let type_name = field(line, "type").as_str().expect("type");
            let input = Sample::from_python_input(type_name, field(line, "input"));
            let frames: Vec<CanFrame> = field(line, "frames")
                .as_array()
                .expect("frames")
                .iter()
                .map(|text| {
                    let text = text.as_str().expect("candump line");
                    parse_candump_line(text)
                        .unwrap_or_else(|error| panic!("{text}: {error}"))
                        .2
                })
                .collect();
            let source = NodeId::new(uint(line, "source") as u8).expect("node id");
            let transfer_id = TransferId::new(uint(line, "transfer_id") as u8).expect("tid");
            let priority = Priority::new(uint(line, "priority") as u8).expect("priority");
            let ours = input.encode(priority, source, transfer_id);
            assert_eq!(
                ours.as_slice(),
                frames.as_slice(),
                "Rust encoding of {input:?} differs from pydronecan's"
            );
            if frames.len() > 1 {
                multi_frame += 1;
            }
            parsed.push(frames);
        }
        let now_us = pair_index as u64 * 3_000_000;
        let mut order: Vec<(usize, &CanFrame)> = Vec::new();
        let distinct_ids = parsed.len() == 2 && parsed[0][0].id() != parsed[1][0].id();
        if distinct_ids {
            interleaved += 1;
            for position in 0..parsed[0].len().max(parsed[1].len()) {
                for (which, frames) in parsed.iter().enumerate() {
                    if let Some(frame) = frames.get(position) {
                        order.push((which, frame));
                    }
                }
            }
        } else {
            for (which, frames) in parsed.iter().enumerate() {
                order.extend(frames.iter().map(|frame| (which, frame)));
            }
        }
        let mut completed = vec![None; pair.len()];
        for (which, frame) in order {
            // Without interleaving, the second transfer gets its own time
            // so a repeated (source, type, transfer ID) is not a duplicate.
            let time = if distinct_ids {
                now_us
            } else {
                now_us + which as u64 * 2_500_000
            };
            if let Some(transfer) = receiver
                .accept(frame, time)
                .expect("pydronecan frame accepted")
            {
                assert!(completed[which].is_none(), "transfer completed twice");
                completed[which] = Some(transfer);
            }
        }
        for (line, transfer) in pair.iter().zip(completed) {
            let transfer = transfer.unwrap_or_else(|| panic!("not reassembled: {line}"));
            assert_eq!(
                u64::from(transfer.transfer_id().get()),
                uint(line, "transfer_id")
            );
            assert_eq!(u64::from(transfer.priority().get()), uint(line, "priority"));
            assert_eq!(
                transfer.source().map(|node| u64::from(node.get())),
                Some(uint(line, "source"))
            );
            let decoded = Sample::decode(&transfer);
            assert_eq!(Some(decoded.type_name()), field(line, "type").as_str());
            assert_eq!(
                decoded.fields_json(),
                python_fields(line),
                "Rust decoding of pydronecan's frames\n{line}"
            );
        }
    }
    assert!(
        multi_frame > TRANSFERS / 4,
        "{multi_frame} multi-frame transfers"
    );
    assert!(
        interleaved > TRANSFERS / 4,
        "{interleaved} interleaved pairs"
    );
}

#[test]
fn float16_ties_and_nan_reach_pydronecan_bit_exactly() {
    // The float16 tie and NaN of `docs/can.md` in one transfer, checked
    // against fixed values rather than only against the Rust decoder.
    let status = EscStatus {
        error_count: 1,
        voltage_v: f32::from_bits(0x3E41_5000),
        current_a: f32::NAN,
        temperature_k: -f32::from_bits(0x3E41_5000),
        rpm: -131_072,
        power_rating_pct: 127,
        esc_index: 31,
    };
    let frames = encode_transfer(
        &status,
        Priority::LOW,
        NodeId::new(42).expect("node"),
        TransferId::ZERO,
    )
    .expect("encode");
    let mut log = String::new();
    for frame in &frames {
        writeln!(log, "{}", frame.to_candump_line(1.0, "vcan0")).expect("write");
    }
    let path = PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join("float16_ties.log");
    std::fs::write(&path, log).expect("write the candump log");
    let lines = run_script(&["decode", path.to_str().expect("UTF-8 path")]);
    assert_eq!(lines.len(), 1);
    let fields = python_fields(&lines[0]);
    assert_eq!(fields["voltage"], json!(f16_bits_to_f32(0x320B).to_bits()));
    assert_eq!(fields["current"], json!("NaN"));
    assert_eq!(
        fields["temperature"],
        json!(f16_bits_to_f32(0xB20B).to_bits())
    );
    assert_eq!(fields["rpm"], json!(-131_072));
}

/// A `fmt::Write` into a stack buffer, for formatting without allocation.
struct StackText {
    bytes: [u8; 96],
    len: usize,
}

impl std::fmt::Write for StackText {
    fn write_str(&mut self, text: &str) -> std::fmt::Result {
        let end = self.len + text.len();
        self.bytes
            .get_mut(self.len..end)
            .ok_or(std::fmt::Error)?
            .copy_from_slice(text.as_bytes());
        self.len = end;
        Ok(())
    }
}

#[test]
fn hot_path_does_not_allocate() {
    let source = NodeId::new(10).expect("node");
    let mut transmitter = Transmitter::new(source);
    let mut receiver = all_types_receiver();
    let command = RawCommand::new(&[1000, -2000, 3000, 4000, 5000, 6000, 7000, 8000]).expect("cmd");
    let status = EscStatus {
        error_count: 3,
        voltage_v: 16.2,
        current_a: f32::NAN,
        temperature_k: 300.0,
        rpm: -1234,
        power_rating_pct: 50,
        esc_index: 2,
    };
    let node_status = NodeStatus {
        uptime_s: 5,
        health: NodeHealth::Ok,
        mode: NodeMode::Operational,
        sub_mode: 0,
        vendor_specific_status_code: 0,
    };
    let mut text = StackText {
        bytes: [0; 96],
        len: 0,
    };

    let before = allocations();
    let mut received = 0;
    for tick in 0..2000u64 {
        let batches = [
            transmitter.broadcast(&command, Priority::HIGHEST),
            transmitter.broadcast(&status, Priority::LOW),
            transmitter.broadcast(&node_status, Priority::LOWEST),
            transmitter.broadcast(
                &SafetyState {
                    status: SafetyState::SAFETY_OFF,
                },
                Priority::MEDIUM,
            ),
            transmitter.broadcast(
                &ArmingStatus {
                    status: ArmingStatus::FULLY_ARMED,
                },
                Priority::MEDIUM,
            ),
        ];
        for frames in batches {
            let frames = frames.expect("encode");
            for frame in &frames {
                text.len = 0;
                write!(
                    text,
                    "{}",
                    frame.to_candump_line(tick as f64 * 0.001, "vcan0")
                )
                .expect("fits");
                let copy = CanFrame::new(frame.id(), frame.data()).expect("frame");
                if let Some(transfer) = receiver.accept(&copy, tick * 1000).expect("accepted") {
                    received += 1;
                    match transfer.data_type_id() {
                        Some(RawCommand::DATA_TYPE_ID) => {
                            assert_eq!(transfer.decode::<RawCommand>(), Ok(command));
                        }
                        Some(EscStatus::DATA_TYPE_ID) => {
                            transfer.decode::<EscStatus>().expect("status");
                        }
                        _ => {}
                    }
                }
            }
        }
        // Garbage goes through the error paths.
        let garbage = CanFrame::new(0x1804_0A05, &[0x12, 0x05]).expect("frame");
        assert!(receiver.accept(&garbage, tick * 1000).is_err());
    }
    let after = allocations();
    assert_eq!(received, 5 * 2000);
    assert_eq!(
        after - before,
        0,
        "the codec allocated {} times",
        after - before
    );
}
