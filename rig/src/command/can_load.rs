//! `rig can-load`: the bus load of a `candump -L` log on a classic CAN bus,
//! per data type (named from esc-bridge's DroneCAN table), with exact and
//! worst-case bit stuffing.

use std::collections::BTreeMap;
use std::path::PathBuf;

use anyhow::Context as _;
use esc_bridge::busload::{bus_load, frame_bits};
use esc_bridge::dronecan::{CanId, data_type_name, parse_candump_line};
use esc_bridge::link::parse_drop_line;

use crate::cli::Failure;

/// The arguments of `rig can-load`.
#[derive(clap::Args)]
pub struct CanLoadArgs {
    /// candump -L log file.
    log: PathBuf,
    /// Bus bit rate, bit/s.
    #[arg(long, default_value_t = 1_000_000, value_parser = clap::value_parser!(u64).range(10_000..=1_000_000))]
    bitrate: u64,
    /// The log is of a realtime run slowed with `rig run --period-us P`
    /// (1000..=10000): its time stamps are wall time, P µs per 1 ms tick,
    /// so they are scaled by 1000/P and the load is the one at real time.
    #[arg(long, default_value_t = 1000, value_parser = clap::value_parser!(u64).range(1000..=10_000))]
    period_us: u64,
}

/// Runs `rig can-load`.
pub fn execute(args: CanLoadArgs) -> Result<(), Failure> {
    let CanLoadArgs {
        log: path,
        bitrate,
        period_us,
    } = args;
    let text = std::fs::read_to_string(&path)
        .with_context(|| format!("cannot read {}", path.display()))
        .map_err(Failure::input)?;
    let mut frames = Vec::new();
    let mut lost = 0u64;
    for (number, line) in text.lines().enumerate() {
        if line.trim().is_empty() {
            continue;
        }
        // `candump -d` and the bridge's --can-log mark frames the logger
        // lost on a full receive queue: "DROPCOUNT: dropped N CAN frame…".
        if let Some(count) = parse_drop_line(line) {
            let count = count
                .with_context(|| {
                    format!(
                        "{}:{}: {line:?}: a DROPCOUNT line must give its count",
                        path.display(),
                        number + 1
                    )
                })
                .map_err(Failure::input)?;
            lost += count;
            continue;
        }
        let (timestamp_s, _, frame) = parse_candump_line(line)
            .with_context(|| format!("{}:{}: {line:?}", path.display(), number + 1))
            .map_err(Failure::input)?;
        // Simulated time: every frame of a slowed run is sent on the
        // simulation's clock (the bridge per tick, the emulated ESCs on
        // theirs), so real time is the wall time compressed by the period.
        frames.push((timestamp_s * 1000.0 / period_us as f64, frame));
    }
    let Some(load) = bus_load(&frames, bitrate as f64) else {
        return Err(Failure::input(anyhow::anyhow!(
            "{}: need at least two frames spanning some time to compute a load",
            path.display()
        )));
    };
    // Per data type: frames/s and share of the bus (exact stuffing).
    let mut by_type: BTreeMap<String, (usize, u64)> = BTreeMap::new();
    for (_, frame) in &frames {
        let name = match CanId::from_raw(frame.id()) {
            Ok(CanId::Message { data_type_id, .. }) => match data_type_name(data_type_id) {
                Some(name) => format!("{data_type_id} {name}"),
                None => format!("{data_type_id} (other)"),
            },
            Ok(_) => "service/anonymous".to_string(),
            Err(_) => "undecodable id".to_string(),
        };
        let entry = by_type.entry(name).or_default();
        entry.0 += 1;
        entry.1 += u64::from(frame_bits(frame));
    }
    let capacity = bitrate as f64 * load.duration_s;
    let slowed = match period_us {
        1000 => String::new(),
        _ => format!(" of real time (logged at {period_us} µs per 1 ms tick)"),
    };
    println!(
        "{}: {} frames over {:.3} s{slowed} at {} bit/s",
        path.display(),
        load.frames,
        load.duration_s,
        bitrate
    );
    println!("{:<30} {:>10} {:>9}", "data type", "frames/s", "load");
    for (name, (count, bits)) in &by_type {
        println!(
            "{name:<30} {:>10.1} {:>8.2}%",
            *count as f64 / load.duration_s,
            100.0 * *bits as f64 / capacity
        );
    }
    println!(
        "total: {:.2}% (exact stuffing), {:.2}% (worst-case stuffing)",
        100.0 * load.exact,
        100.0 * load.worst_case
    );
    if lost > 0 {
        println!("the logger lost {lost} frames (DROPCOUNT lines): the bus carried more than this");
    }
    Ok(())
}
