//! Cross-check of the node-service types and of the anonymous and service
//! frame layouts against pydronecan (`tests/pydronecan_services.py` is its
//! half): dynamic node ID allocation, GetNodeInfo, param.GetSet and
//! param.ExecuteOpcode, requests and responses.
//!
//! (a) pydronecan encodes pseudo-random transfers; the Rust receiver (of
//!     node 42, the destination of every service transfer) must reassemble
//!     them into the fields pydronecan decodes, and the Rust encoder must
//!     give the identical frames, CAN IDs included (for an anonymous frame
//!     that is libcanard's discriminator).
//! (b) Rust encodes pseudo-random transfers into a candump log; pydronecan
//!     must decode the fields the Rust values hold.
//!
//! A missing interpreter or pydronecan fails the tests (`support`).

mod support;

use std::fmt::Write as _;

use esc_bridge::dronecan::{
    Allocation, BoundedBytes, CanFrame, ExecuteOpcodeRequest, ExecuteOpcodeResponse,
    GetNodeInfoRequest, GetNodeInfoResponse, GetSetRequest, GetSetResponse, HardwareVersion,
    Message, NodeHealth, NodeId, NodeMode, NodeStatus, NumericValue, ParamValue, Port, Priority,
    ReceivedTransfer, Receiver, ServicePayload, SoftwareVersion, TransferFrames, TransferId,
    encode_anonymous, encode_service, encode_transfer, parse_candump_line,
};
use rig_msgs::noise::SplitMix64;
use serde_json::{Value, json};

/// The node every service transfer of the test is addressed to.
const LOCAL: u8 = 42;

#[derive(Clone, Debug, PartialEq)]
enum Sample {
    Allocation(Allocation),
    GetNodeInfoRequest,
    GetNodeInfoResponse(Box<GetNodeInfoResponse>),
    GetSetRequest(Box<GetSetRequest>),
    GetSetResponse(Box<GetSetResponse>),
    ExecuteOpcodeRequest(ExecuteOpcodeRequest),
    ExecuteOpcodeResponse(ExecuteOpcodeResponse),
}

fn receiver() -> Receiver {
    Receiver::for_node(
        NodeId::new(LOCAL).expect("node id"),
        &[
            (
                Port::Message(Allocation::DATA_TYPE_ID),
                Allocation::SIGNATURE,
            ),
            (Port::Request(1), GetNodeInfoRequest::SIGNATURE),
            (Port::Response(1), GetNodeInfoResponse::SIGNATURE),
            (Port::Request(11), GetSetRequest::SIGNATURE),
            (Port::Response(11), GetSetResponse::SIGNATURE),
            (Port::Request(10), ExecuteOpcodeRequest::SIGNATURE),
            (Port::Response(10), ExecuteOpcodeResponse::SIGNATURE),
        ],
    )
    .expect("seven ports")
}

fn bytes_json<const N: usize>(bytes: &BoundedBytes<N>) -> Value {
    json!(bytes.as_slice())
}

fn value_json(value: &ParamValue) -> Value {
    match value {
        ParamValue::Empty => json!({"tag": "empty", "value": null}),
        ParamValue::Integer(v) => json!({"tag": "integer_value", "value": v}),
        ParamValue::Real(v) => json!({"tag": "real_value", "value": v.to_bits()}),
        ParamValue::Boolean(v) => json!({"tag": "boolean_value", "value": v}),
        ParamValue::String(v) => json!({"tag": "string_value", "value": bytes_json(v)}),
    }
}

fn numeric_json(value: &NumericValue) -> Value {
    match value {
        NumericValue::Empty => json!({"tag": "empty", "value": null}),
        NumericValue::Integer(v) => json!({"tag": "integer_value", "value": v}),
        NumericValue::Real(v) => json!({"tag": "real_value", "value": v.to_bits()}),
    }
}

fn mode_code(mode: NodeMode) -> u8 {
    match mode {
        NodeMode::Operational => 0,
        NodeMode::Initialization => 1,
        NodeMode::Maintenance => 2,
        NodeMode::SoftwareUpdate => 3,
        NodeMode::Offline => 7,
        NodeMode::Reserved(code) => code,
    }
}

impl Sample {
    fn kind(&self) -> &'static str {
        match self {
            Self::Allocation(_) => "Allocation",
            Self::GetNodeInfoRequest => "GetNodeInfoRequest",
            Self::GetNodeInfoResponse(_) => "GetNodeInfoResponse",
            Self::GetSetRequest(_) => "GetSetRequest",
            Self::GetSetResponse(_) => "GetSetResponse",
            Self::ExecuteOpcodeRequest(_) => "ExecuteOpcodeRequest",
            Self::ExecuteOpcodeResponse(_) => "ExecuteOpcodeResponse",
        }
    }

    /// The fields as the Python script writes them.
    fn fields_json(&self) -> Value {
        match self {
            Self::Allocation(m) => json!({
                "node_id": m.node_id,
                "first_part_of_unique_id": u8::from(m.first_part_of_unique_id),
                "unique_id": bytes_json(&m.unique_id),
            }),
            Self::GetNodeInfoRequest => json!({}),
            Self::GetNodeInfoResponse(m) => json!({
                "status": {
                    "uptime_sec": m.status.uptime_s,
                    "health": m.status.health as u8,
                    "mode": mode_code(m.status.mode),
                    "sub_mode": m.status.sub_mode,
                    "vendor_specific_status_code": m.status.vendor_specific_status_code,
                },
                "software_version": {
                    "major": m.software_version.major,
                    "minor": m.software_version.minor,
                    "optional_field_flags": m.software_version.optional_field_flags,
                    "vcs_commit": m.software_version.vcs_commit,
                    "image_crc": m.software_version.image_crc,
                },
                "hardware_version": {
                    "major": m.hardware_version.major,
                    "minor": m.hardware_version.minor,
                    "unique_id": m.hardware_version.unique_id,
                    "certificate_of_authenticity":
                        bytes_json(&m.hardware_version.certificate_of_authenticity),
                },
                "name": bytes_json(&m.name),
            }),
            Self::GetSetRequest(m) => json!({
                "index": m.index,
                "value": value_json(&m.value),
                "name": bytes_json(&m.name),
            }),
            Self::GetSetResponse(m) => json!({
                "value": value_json(&m.value),
                "default_value": value_json(&m.default_value),
                "max_value": numeric_json(&m.max_value),
                "min_value": numeric_json(&m.min_value),
                "name": bytes_json(&m.name),
            }),
            Self::ExecuteOpcodeRequest(m) => json!({"opcode": m.opcode, "argument": m.argument}),
            Self::ExecuteOpcodeResponse(m) => {
                json!({"argument": m.argument, "ok": u8::from(m.ok)})
            }
        }
    }

    fn decode(transfer: &ReceivedTransfer) -> Self {
        let sample = match transfer.port() {
            Port::Message(1) => transfer.decode().map(Self::Allocation),
            Port::Request(1) => transfer
                .decode_service::<GetNodeInfoRequest>()
                .map(|_| Self::GetNodeInfoRequest),
            Port::Response(1) => transfer
                .decode_service()
                .map(|m| Self::GetNodeInfoResponse(Box::new(m))),
            Port::Request(11) => transfer
                .decode_service()
                .map(|m| Self::GetSetRequest(Box::new(m))),
            Port::Response(11) => transfer
                .decode_service()
                .map(|m| Self::GetSetResponse(Box::new(m))),
            Port::Request(10) => transfer.decode_service().map(Self::ExecuteOpcodeRequest),
            Port::Response(10) => transfer.decode_service().map(Self::ExecuteOpcodeResponse),
            other => panic!("unexpected port {other}"),
        };
        sample.unwrap_or_else(|error| panic!("{error}: {transfer:?}"))
    }

    /// The frames of this sample from `source` (`None`: anonymous).
    fn encode(
        &self,
        priority: Priority,
        source: Option<NodeId>,
        transfer_id: TransferId,
    ) -> TransferFrames {
        let local = NodeId::new(LOCAL).expect("node id");
        let service = |source: Option<NodeId>| source.expect("services have a source");
        let frames = match self {
            Self::Allocation(m) => match source {
                None => encode_anonymous(m, priority, transfer_id),
                Some(source) => encode_transfer(m, priority, source, transfer_id),
            },
            Self::GetNodeInfoRequest => encode_service(
                &GetNodeInfoRequest,
                priority,
                service(source),
                local,
                transfer_id,
            ),
            Self::GetNodeInfoResponse(m) => {
                encode_service(&**m, priority, service(source), local, transfer_id)
            }
            Self::GetSetRequest(m) => {
                encode_service(&**m, priority, service(source), local, transfer_id)
            }
            Self::GetSetResponse(m) => {
                encode_service(&**m, priority, service(source), local, transfer_id)
            }
            Self::ExecuteOpcodeRequest(m) => {
                encode_service(m, priority, service(source), local, transfer_id)
            }
            Self::ExecuteOpcodeResponse(m) => {
                encode_service(m, priority, service(source), local, transfer_id)
            }
        };
        frames.expect("encodes")
    }

    /// A pseudo-random sample of the kind `index` selects; anonymous for
    /// half of the allocation messages.
    fn random(rng: &mut SplitMix64, index: usize) -> (Self, bool) {
        fn bytes(rng: &mut SplitMix64, most: u64) -> Vec<u8> {
            (0..rng.below(most + 1))
                .map(|_| rng.next_u64() as u8)
                .collect()
        }
        let value = |rng: &mut SplitMix64| match rng.below(5) {
            0 => ParamValue::Empty,
            1 => ParamValue::Integer(rng.next_u64() as i64),
            2 => ParamValue::Real(f32::from_bits(rng.next_u64() as u32 & 0x7F7F_FFFF)),
            3 => ParamValue::Boolean(rng.next_u64() as u8),
            _ => ParamValue::String(BoundedBytes::new(&bytes(rng, 128)).expect("≤ 128")),
        };
        let numeric = |rng: &mut SplitMix64| match rng.below(3) {
            0 => NumericValue::Empty,
            1 => NumericValue::Integer(rng.next_u64() as i64),
            _ => NumericValue::Real(f32::from_bits(rng.next_u64() as u32 & 0x7F7F_FFFF)),
        };
        let argument = |rng: &mut SplitMix64| (rng.next_u64() as i64) >> 16;
        match index % 7 {
            0 => {
                let anonymous = rng.below(2) == 0;
                let unique_id = bytes(rng, if anonymous { 6 } else { 16 });
                let sample = Self::Allocation(Allocation {
                    node_id: rng.below(128) as u8,
                    first_part_of_unique_id: anonymous && rng.below(2) == 0,
                    unique_id: BoundedBytes::new(&unique_id).expect("≤ 16"),
                });
                (sample, anonymous)
            }
            1 => (Self::GetNodeInfoRequest, false),
            2 => {
                let mut unique_id = [0u8; 16];
                unique_id.iter_mut().for_each(|b| *b = rng.next_u64() as u8);
                let most = if rng.below(5) == 0 { 255 } else { 8 };
                let certificate = bytes(rng, most);
                let name = bytes(rng, 80);
                let response = GetNodeInfoResponse {
                    status: NodeStatus {
                        uptime_s: rng.next_u64() as u32,
                        health: [
                            NodeHealth::Ok,
                            NodeHealth::Warning,
                            NodeHealth::Error,
                            NodeHealth::Critical,
                        ][rng.below(4) as usize],
                        mode: NodeMode::Operational,
                        sub_mode: 0,
                        vendor_specific_status_code: rng.next_u64() as u16,
                    },
                    software_version: SoftwareVersion {
                        major: rng.next_u64() as u8,
                        minor: rng.next_u64() as u8,
                        optional_field_flags: rng.below(4) as u8,
                        vcs_commit: rng.next_u64() as u32,
                        image_crc: rng.next_u64(),
                    },
                    hardware_version: HardwareVersion {
                        major: rng.next_u64() as u8,
                        minor: rng.next_u64() as u8,
                        unique_id,
                        certificate_of_authenticity: BoundedBytes::new(&certificate)
                            .expect("≤ 255"),
                    },
                    name: BoundedBytes::new(&name).expect("≤ 80"),
                };
                (Self::GetNodeInfoResponse(Box::new(response)), false)
            }
            3 => {
                let request = GetSetRequest {
                    index: rng.below(8192) as u16,
                    value: value(rng),
                    name: BoundedBytes::new(&bytes(rng, 92)).expect("≤ 92"),
                };
                (Self::GetSetRequest(Box::new(request)), false)
            }
            4 => {
                let response = GetSetResponse {
                    value: value(rng),
                    default_value: value(rng),
                    max_value: numeric(rng),
                    min_value: numeric(rng),
                    name: BoundedBytes::new(&bytes(rng, 92)).expect("≤ 92"),
                };
                (Self::GetSetResponse(Box::new(response)), false)
            }
            5 => (
                Self::ExecuteOpcodeRequest(ExecuteOpcodeRequest {
                    opcode: rng.next_u64() as u8,
                    argument: argument(rng),
                }),
                false,
            ),
            _ => (
                Self::ExecuteOpcodeResponse(ExecuteOpcodeResponse {
                    argument: argument(rng),
                    ok: rng.below(2) == 0,
                }),
                false,
            ),
        }
    }
}

fn candump_frames(frames: &TransferFrames) -> Vec<String> {
    frames
        .iter()
        .map(|frame| {
            let line = frame.to_candump_line(0.0, "vcan0").to_string();
            line["(0.000000) vcan0 ".len()..].to_owned()
        })
        .collect()
}

fn uint(line: &Value, key: &str) -> u64 {
    line[key]
        .as_u64()
        .unwrap_or_else(|| panic!("{key} in {line}"))
}

#[test]
fn rust_reassembles_and_reproduces_what_pydronecan_encodes() {
    const TRANSFERS: usize = 700;
    let lines = support::run_script(
        "pydronecan_services.py",
        &["encode", &TRANSFERS.to_string(), "20261218"],
    );
    assert_eq!(lines.len(), TRANSFERS);
    let mut receiver = receiver();
    let (mut anonymous, mut longest) = (0, 0);
    for (index, line) in lines.iter().enumerate() {
        let frames: Vec<CanFrame> = line["frames"]
            .as_array()
            .expect("frames")
            .iter()
            .map(|text| {
                parse_candump_line(text.as_str().expect("text"))
                    .expect("candump")
                    .2
            })
            .collect();
        longest = longest.max(frames.len());
        let now_us = index as u64 * 3_000_000;
        let (last, rest) = frames.split_last().expect("a frame");
        for frame in rest {
            assert_eq!(receiver.accept(frame, now_us), Ok(None), "transfer {index}");
        }
        let transfer = receiver
            .accept(last, now_us)
            .unwrap_or_else(|error| panic!("transfer {index}: {error}\n{line}"))
            .expect("the last frame completes the transfer");
        let sample = Sample::decode(&transfer);
        assert_eq!(sample.kind(), line["kind"], "transfer {index}");
        assert_eq!(
            sample.fields_json(),
            line["fields"],
            "transfer {index} fields"
        );
        let source = NodeId::new(uint(line, "source") as u8).ok();
        anonymous += usize::from(source.is_none());
        assert_eq!(transfer.source(), source, "transfer {index}");
        let priority = Priority::new(uint(line, "priority") as u8).expect("priority");
        let transfer_id = TransferId::new(uint(line, "transfer_id") as u8).expect("tid");
        let python_frames: Vec<String> = line["frames"]
            .as_array()
            .expect("frames")
            .iter()
            .map(|text| {
                text.as_str()
                    .expect("text")
                    .split(' ')
                    .nth(2)
                    .expect("frame")
                    .to_owned()
            })
            .collect();
        assert_eq!(
            candump_frames(&sample.encode(priority, source, transfer_id)),
            python_frames,
            "transfer {index}: Rust frames vs pydronecan's\n{line}"
        );
    }
    assert!(
        anonymous > TRANSFERS / 20,
        "{anonymous} anonymous transfers"
    );
    // The largest GetNodeInfo responses span most of the frame buffer.
    assert!(longest > 40, "longest transfer: {longest} frames");
}

#[test]
fn pydronecan_decodes_what_rust_encodes() {
    const TRANSFERS: usize = 700;
    let mut rng = SplitMix64(0x005E_ED0F_D0CA);
    let mut log = String::new();
    let mut expected = Vec::new();
    for index in 0..TRANSFERS {
        let (sample, anonymous) = Sample::random(&mut rng, index);
        let source = (!anonymous).then(|| NodeId::new(1 + rng.below(127) as u8).expect("id"));
        let priority = Priority::new(rng.below(32) as u8).expect("priority");
        let transfer_id = TransferId::new(rng.below(32) as u8).expect("tid");
        for frame in &sample.encode(priority, source, transfer_id) {
            let timestamp_s = 1_766_000_000.0 + index as f64;
            writeln!(log, "{}", frame.to_candump_line(timestamp_s, "vcan0")).expect("write");
        }
        let service = !matches!(sample, Sample::Allocation(_));
        expected.push(json!({
            "kind": sample.kind(),
            "source": source.map_or(0, NodeId::get),
            "destination": if service { json!(LOCAL) } else { Value::Null },
            "transfer_id": transfer_id.get(),
            "priority": priority.get(),
            "fields": sample.fields_json(),
        }));
    }
    let path = std::path::PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join("rust_services.log");
    std::fs::write(&path, log).expect("write the candump log");
    let decoded = support::run_script(
        "pydronecan_services.py",
        &["decode", path.to_str().expect("UTF-8 path")],
    );
    assert_eq!(decoded.len(), TRANSFERS, "one line per transfer");
    for (index, (python, rust)) in decoded.iter().zip(&expected).enumerate() {
        assert_eq!(python, rust, "transfer {index}: pydronecan vs Rust");
    }
}
