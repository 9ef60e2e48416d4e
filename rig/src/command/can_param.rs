//! `rig can-param IFACE NODE [NAME [VALUE]]`: a node's parameters over
//! `uavcan.protocol.param.GetSet`. Without a name it lists them (by index
//! until the node answers with an empty one); with a name it reads one;
//! with a value it sets it, reads it back, and saves (param.ExecuteOpcode
//! SAVE) unless told not to. This is how an ESC gets its ESC index,
//! whatever its firmware calls that parameter (AP_Periph: `ESC_NUMBER`).

use anyhow::{Context as _, anyhow};
use esc_bridge::bus_node::BusNode;
use esc_bridge::dronecan::{
    BoundedBytes, ExecuteOpcodeRequest, ExecuteOpcodeResponse, GetSetRequest, GetSetResponse,
    NodeId, NumericValue, ParamValue,
};
use esc_bridge::socketcan_bus::SocketCanBus;
use serde::Serialize;

use crate::cli::Failure;
use crate::cli::exit_code::RUN_FAILED;

/// Requests per parameter before the node counts as silent.
const ATTEMPTS: u8 = 3;
/// Wait for each answer, µs.
const TIMEOUT_US: u64 = 500_000;
/// Parameters listed at most (the index is 13 bits).
const MAX_PARAMS: u16 = 8191;

/// The arguments of `rig can-param`.
#[derive(clap::Args)]
pub struct CanParamArgs {
    /// CAN interface.
    interface: String,
    /// The node's ID (1..=127).
    #[arg(value_parser = clap::value_parser!(u8).range(1..=127))]
    node: u8,
    /// The parameter (none: list them all).
    name: Option<String>,
    /// Its new value: an integer, a real (with a `.`), or text; it must be
    /// of the parameter's own type.
    value: Option<String>,
    /// Set without saving (the node forgets it at its next restart).
    #[arg(long)]
    no_save: bool,
    /// Our node ID (1..=127; 126 and 127 are kept for tools).
    #[arg(long, default_value_t = 127, value_parser = clap::value_parser!(u8).range(1..=127))]
    node_id: u8,
    /// Print JSON instead of text.
    #[arg(long)]
    json: bool,
}

/// One parameter as read.
#[derive(Serialize)]
struct Param {
    name: String,
    value: Value,
    default: Value,
    min: Value,
    max: Value,
}

/// A value for printing and JSON.
#[derive(Serialize, PartialEq)]
#[serde(untagged)]
enum Value {
    None,
    Integer(i64),
    Real(f32),
    Text(String),
}

impl std::fmt::Display for Value {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Self::None => write!(f, "-"),
            Self::Integer(v) => write!(f, "{v}"),
            Self::Real(v) => write!(f, "{v}"),
            Self::Text(v) => write!(f, "{v:?}"),
        }
    }
}

fn value(value: &ParamValue) -> Value {
    match value {
        ParamValue::Empty => Value::None,
        ParamValue::Integer(v) => Value::Integer(*v),
        ParamValue::Real(v) => Value::Real(*v),
        ParamValue::Boolean(v) => Value::Integer(i64::from(*v)),
        ParamValue::String(v) => Value::Text(v.to_text()),
    }
}

fn numeric(value: &NumericValue) -> Value {
    match value {
        NumericValue::Empty => Value::None,
        NumericValue::Integer(v) => Value::Integer(*v),
        NumericValue::Real(v) => Value::Real(*v),
    }
}

fn param(response: &GetSetResponse) -> Param {
    Param {
        name: response.name.to_text(),
        value: value(&response.value),
        default: value(&response.default_value),
        min: numeric(&response.min_value),
        max: numeric(&response.max_value),
    }
}

/// `text` as a value of the type `current` has.
fn typed(text: &str, current: &ParamValue, name: &str) -> anyhow::Result<ParamValue> {
    let wrong = |kind: &str| anyhow!("{name} is {kind}; `{text}` is not one");
    Ok(match current {
        ParamValue::Integer(_) => {
            ParamValue::Integer(text.parse().map_err(|_| wrong("an integer"))?)
        }
        ParamValue::Real(_) => ParamValue::Real(text.parse().map_err(|_| wrong("a real number"))?),
        ParamValue::Boolean(_) => match text {
            "0" | "false" => ParamValue::Boolean(0),
            "1" | "true" => ParamValue::Boolean(1),
            _ => return Err(wrong("a boolean (0, 1, true, false)")),
        },
        ParamValue::String(_) => ParamValue::String(
            BoundedBytes::new(text.as_bytes())
                .map_err(|_| anyhow!("{name}: text longer than 128 bytes"))?,
        ),
        ParamValue::Empty => return Err(anyhow!("{name} has no value type to set")),
    })
}

/// Runs `rig can-param`.
pub fn execute(args: CanParamArgs) -> Result<(), Failure> {
    let failed = |error: anyhow::Error| Failure {
        code: RUN_FAILED,
        error,
    };
    let target = NodeId::new(args.node).map_err(Failure::input)?;
    let bus = SocketCanBus::open(&args.interface).map_err(|e| failed(e.into()))?;
    let own = super::own_node(
        NodeId::new(args.node_id).map_err(Failure::input)?,
        "can-param",
    )?;
    let mut node = BusNode::new(bus, super::monotonic_clock(), own, None);
    let mut get_set = |request: GetSetRequest| -> anyhow::Result<GetSetResponse> {
        Ok(node.call(target, &request, "param.GetSet", ATTEMPTS, TIMEOUT_US)?)
    };
    let Some(name) = &args.name else {
        let mut params = Vec::new();
        for index in 0..=MAX_PARAMS {
            let response = get_set(GetSetRequest {
                index,
                value: ParamValue::Empty,
                name: BoundedBytes::EMPTY,
            })
            .map_err(failed)?;
            if response.name.is_empty() {
                break;
            }
            params.push(param(&response));
        }
        return print_params(&params, args.json);
    };
    let request_name = BoundedBytes::new(name.as_bytes())
        .map_err(|_| Failure::input(anyhow!("parameter name longer than 92 bytes: {name}")))?;
    let read = |value: ParamValue| GetSetRequest {
        index: 0,
        value,
        name: request_name,
    };
    let current = get_set(read(ParamValue::Empty)).map_err(failed)?;
    if current.name.is_empty() {
        return Err(Failure::input(anyhow!(
            "node {target} has no parameter {name} (`rig can-param {} {target}` lists them)",
            args.interface
        )));
    }
    let Some(text) = &args.value else {
        return print_params(&[param(&current)], args.json);
    };
    let wanted = typed(text, &current.value, name).map_err(Failure::input)?;
    let after = get_set(read(wanted)).map_err(failed)?;
    if after.value != wanted {
        return Err(failed(anyhow!(
            "node {target} kept {name} = {} instead of {text} (outside {}..={}?)",
            value(&after.value),
            numeric(&after.min_value),
            numeric(&after.max_value)
        )));
    }
    print_params(&[param(&after)], args.json)?;
    if !args.no_save {
        let saved: ExecuteOpcodeResponse = node
            .call(
                target,
                &ExecuteOpcodeRequest {
                    opcode: ExecuteOpcodeRequest::OPCODE_SAVE,
                    argument: 0,
                },
                "param.ExecuteOpcode",
                ATTEMPTS,
                TIMEOUT_US,
            )
            .context("saving")
            .map_err(failed)?;
        if !saved.ok {
            return Err(failed(anyhow!(
                "node {target} refused to save its parameters"
            )));
        }
        if !args.json {
            println!("saved on node {target}");
        }
    }
    Ok(())
}

fn print_params(params: &[Param], json: bool) -> Result<(), Failure> {
    if json {
        let text = serde_json::to_string_pretty(params).map_err(Failure::output)?;
        println!("{text}");
        return Ok(());
    }
    for param in params {
        println!(
            "{} = {}  (default {}, {}..={})",
            param.name, param.value, param.default, param.min, param.max
        );
    }
    Ok(())
}
