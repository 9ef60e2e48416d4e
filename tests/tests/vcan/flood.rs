//! A hostile bus in realtime: while the rig flies through CAN, cangen and
//! cansend flood vcan with data frames on every 11-bit identifier and on
//! random 29-bit ones (random source nodes and data types: 1 in 128 carries
//! an ESC's node ID, 1 in 128 the bridge's), remote frames, CAN FD frames
//! (with and without bit-rate switch and error-state flags) and controller
//! error frames. The run must
//! complete, the bridge must count every kind of frame it was sent, and no
//! ESC telemetry may be lost beyond what the kernel reports dropping.
//!
//! vcan has no bit rate, so "bus load" can lose frames in two places only:
//! a receive queue that overflows (the bridge's, counted by `SO_RXQ_OVFL`)
//! and a transmit queue that refuses a frame (esc-sim logs each one). The
//! bounds below allow exactly those.

use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use rig_tests::{remove_rig_files, scratch_dir, unique_rig_id};

use crate::node_services::Reaped;
use crate::stop::{spooled_up_run, wait_exit};
use crate::{
    VM_PERIOD_US, assert_no_status_lost_beyond_drops, interface, require_bus, serial, timing,
};

/// Simulated seconds of flight: 50 s of wall time at [`VM_PERIOD_US`],
/// about twice what the flood takes in the VM.
const FLIGHT_S: u64 = 10;

/// One cangen: what it sends, how many frames, and the gap between them.
struct Generator {
    what: &'static str,
    /// The bridge's counter these frames land in (the extended data frames
    /// land in several, see below).
    counter: &'static str,
    args: &'static [&'static str],
    frames: u64,
    gap_ms: u64,
}

const GENERATORS: [Generator; 6] = [
    Generator {
        what: "11-bit data frames, each identifier once (0x000..=0x7FF)",
        counter: "standard_frames",
        args: &["-I", "i", "-L", "r", "-D", "r"],
        frames: 2048,
        gap_ms: 4,
    },
    Generator {
        what: "29-bit data frames, random identifiers",
        counter: "",
        args: &["-e", "-I", "r", "-L", "r", "-D", "r"],
        frames: 2000,
        gap_ms: 4,
    },
    Generator {
        what: "11-bit remote frames",
        counter: "remote_frames",
        args: &["-R", "-I", "r"],
        frames: 200,
        gap_ms: 20,
    },
    Generator {
        what: "29-bit remote frames",
        counter: "remote_frames",
        args: &["-e", "-R", "-I", "r"],
        frames: 200,
        gap_ms: 20,
    },
    Generator {
        what: "CAN FD frames",
        counter: "fd_frames",
        args: &["-f", "-I", "r", "-L", "r", "-D", "r"],
        frames: 200,
        gap_ms: 20,
    },
    Generator {
        what: "29-bit CAN FD frames with BRS and ESI",
        counter: "fd_frames",
        args: &["-f", "-b", "-E", "-e", "-I", "r", "-L", "r", "-D", "r"],
        frames: 200,
        gap_ms: 20,
    },
];

/// Error frames as a controller sends them (`CAN_ERR_FLAG` set in the
/// 8-digit id, so cansend writes an error frame): conditions that degrade
/// a bus but do not end a run (a bus-off or a missing ACK would).
const ERROR_FRAMES: [&str; 4] = [
    // Controller problem: receive error warning.
    "20000004#0004000000000000",
    // Protocol violation: a bit error.
    "20000008#0000010000000000",
    // Bus error.
    "20000080#0000000000000000",
    // Lost arbitration.
    "20000002#0000000000000000",
];
const ERROR_ROUNDS: u64 = 15;

/// `child` exits successfully within `limit` (the caller's [`Reaped`]
/// kills it otherwise).
fn assert_exits_ok(child: &mut Child, what: &str, limit: Duration) {
    let status = wait_exit(child, limit);
    assert!(status.success(), "{what}: {status}");
}

#[test]
fn issue_16_vcan_a_realtime_flight_through_a_flood_counts_every_kind_and_loses_no_telemetry() {
    let _serial = serial();
    require_bus();
    let rig_id = unique_rig_id("vcan_flood");
    let dir = scratch_dir("vcan-flood");
    let iface = interface();
    // From the spool-up on (after the bring-up, whose census would take
    // random sources for nodes) the bridge counts every frame. The emulated
    // VM stalls for tens of ms at a time, more with the flood's processes on
    // its two cores: the timeouts are the other flights'.
    let (mut launcher, out) = spooled_up_run(
        &dir,
        &rig_id,
        &[
            "--duration-s",
            &FLIGHT_S.to_string(),
            "--peer-timeout-ms",
            "5000",
            "--esc-offline-ms",
            "5000",
        ],
    );
    let started = Instant::now();
    // Reaped: a failing test leaves no generator flooding the next one's bus.
    let mut generators: Vec<(&Generator, Reaped)> = GENERATORS
        .iter()
        .map(|generator| {
            let child = Command::new("cangen")
                .arg(&iface)
                .args(generator.args)
                .args(["-g", &generator.gap_ms.to_string()])
                .args(["-n", &generator.frames.to_string()])
                // Poll on a full transmit queue instead of losing frames:
                // the count sent must be the count asked for.
                .args(["-p", "1000"])
                .stdout(Stdio::null())
                .spawn()
                .expect("start cangen");
            (generator, Reaped::new(child))
        })
        .collect();
    let mut error_frames = 0u64;
    for _ in 0..ERROR_ROUNDS {
        for frame in ERROR_FRAMES {
            let sent = Command::new("cansend")
                .args([iface.as_str(), frame])
                .status()
                .expect("run cansend");
            assert!(sent.success(), "cansend {frame}: {sent}");
            error_frames += 1;
        }
        std::thread::sleep(Duration::from_millis(200));
    }
    for (generator, child) in &mut generators {
        assert_exits_ok(child.child(), generator.what, Duration::from_secs(120));
    }
    let flood_s = started.elapsed().as_secs_f64();
    // The bridge reads its socket every tick; give a VM stall time to pass
    // before the flight may end, or the last frames go uncounted.
    std::thread::sleep(Duration::from_secs(2));
    assert!(
        launcher.child().try_wait().unwrap().is_none(),
        "the flight ended before the flood had ({flood_s:.1} s of flood): the counts cannot be compared"
    );
    let deadline = Duration::from_secs(FLIGHT_S * VM_PERIOD_US / 1000 + 120);
    assert_exits_ok(
        launcher.child(),
        "rig run --can through the flood",
        deadline,
    );
    remove_rig_files(&rig_id);
    eprintln!("flood: {flood_s:.1} s");

    // The run completed: every tick asked for ran, and each is in the
    // telemetry or counted as dropped by its recorder (in realtime the
    // recorder does not hold the rig back; the flood's processes slow it).
    let timing = timing(&out);
    assert_eq!(timing["ticks"].as_u64(), Some(FLIGHT_S * 1000), "{timing}");
    let telemetry = std::fs::read_to_string(out.join("telemetry.csv")).unwrap();
    let rows = telemetry.lines().count() as u64 - 1;
    let dropped = timing["recorder_dropped_ticks"].as_u64().unwrap();
    assert_eq!(
        rows + dropped,
        FLIGHT_S * 1000,
        "{rows} rows, {dropped} dropped"
    );
    let link = &timing["esc_link"];
    eprintln!("flood: esc_link {link}");
    let count = |counter: &str| {
        link[counter]
            .as_u64()
            .unwrap_or_else(|| panic!("{counter}"))
    };
    let overflowed = count("rx_overflow_frames");
    // Each kind exactly, less at most what the kernel dropped.
    let mut expected = std::collections::BTreeMap::new();
    for generator in GENERATORS.iter().filter(|g| !g.counter.is_empty()) {
        *expected.entry(generator.counter).or_insert(0) += generator.frames;
    }
    expected.insert("error_frames", error_frames);
    for (counter, sent) in &expected {
        let got = count(counter);
        assert!(
            got <= *sent && got + overflowed >= *sent,
            "{counter}: {got} counted of {sent} sent, {overflowed} lost to overflow: {link}"
        );
    }
    // Random 29-bit frames are DroneCAN frames to the bridge: each is
    // rejected into one counter, or taken for an allocation request (an
    // anonymous single frame of data type 1 decodes as one: 2 of 2000 in one
    // run), unless it happens to be a transfer of another type the bridge
    // listens for (3 of 65 536 data types; none expected in 2000 frames, one
    // allowed). The ESCs' own frames add at most 2 continuation frames per
    // ESC at the bridge's start and 2 per frame lost to overflow.
    let extended = GENERATORS[1].frames;
    let rejected = [
        "crc_errors",
        "malformed_frames",
        "out_of_sequence_frames",
        "unexpected_frames",
    ]
    .iter()
    .map(|counter| count(counter))
    .sum::<u64>()
        + count("allocation_requests");
    assert!(
        rejected + overflowed + 1 >= extended && rejected <= extended + 2 * 4 + 2 * overflowed,
        "{rejected} rejected or taken for allocation requests of {extended} random 29-bit frames: {link}"
    );
    // No ESC telemetry lost beyond the frames the kernel dropped.
    assert_no_status_lost_beyond_drops(&out, link);
    // And the ESCs kept reporting: 50 Hz from each over the flight.
    let status = count("status_received");
    assert!(
        status >= 4 * 50 * (FLIGHT_S - 1),
        "{status} esc.Status: {link}"
    );
    // The error frames' conditions are logged, each once, and the run went on.
    let bridge_log = std::fs::read_to_string(out.join("logs/esc-bridge.log")).unwrap();
    for condition in [
        "error warning: an error counter passed 96",
        "protocol violation (bit error)",
        "bus error",
        "arbitration lost",
    ] {
        let logged = bridge_log
            .lines()
            .filter(|line| line.starts_with("esc-bridge: warning: CAN controller at tick"))
            .filter(|line| line.ends_with(condition))
            .count();
        assert_eq!(
            logged, 1,
            "`{condition}` logged {logged} times:\n{bridge_log}"
        );
    }
    let _ = std::fs::remove_dir_all(dir);
}
