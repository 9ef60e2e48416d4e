//! Node services on vcan, against pydronecan as the independent peer
//! (`vcan/dronecan_peers.py`): `rig can-scan`'s census of emulated ESCs,
//! pydronecan's node monitor reading our GetNodeInfo, an anonymous
//! pydronecan node getting its ID from our allocator (and the same ID
//! after both restart), and the refusal of a node-ID conflict.

use std::io::{BufRead, BufReader, Write};
use std::path::{Path, PathBuf};
use std::process::{Child, ChildStdin, ChildStdout, Command, Output, Stdio};
use std::time::{Duration, Instant};

use rig_tests::{rig_binary, scenario_path, scratch_dir, venv_python};
use serde_json::Value;

use crate::{interface, require_bus, serial};

/// A child killed and reaped when the test ends, passed or not, unless
/// the test took it to wait for it.
pub(crate) struct Reaped(Option<Child>);

impl Reaped {
    pub(crate) fn new(child: Child) -> Self {
        Self(Some(child))
    }

    pub(crate) fn child(&mut self) -> &mut Child {
        self.0.as_mut().expect("the child is still ours")
    }

    fn take(&mut self) -> Child {
        self.0.take().expect("the child is still ours")
    }
}

impl Drop for Reaped {
    fn drop(&mut self) {
        if let Some(mut child) = self.0.take() {
            let _ = child.kill();
            let _ = child.wait();
        }
    }
}

fn peers_script() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("tests/vcan/dronecan_peers.py")
}

/// Waits until `log` has a line starting with `prefix` (start-up from the
/// VM's 9p root is slow), failing if `child` exits first.
pub(crate) fn wait_for_line(log: &Path, prefix: &str, child: &mut Child, limit: Duration) {
    let deadline = Instant::now() + limit;
    loop {
        let text = std::fs::read_to_string(log).unwrap_or_default();
        if text.lines().any(|line| line.starts_with(prefix)) {
            return;
        }
        if let Some(status) = child.try_wait().unwrap() {
            panic!("exited ({status}) before `{prefix}`:\n{text}");
        }
        assert!(
            Instant::now() < deadline,
            "no `{prefix}` within {limit:?}:\n{text}"
        );
        std::thread::sleep(Duration::from_millis(50));
    }
}

/// A pydronecan peer, started with its stderr in `dir/<name>.log`; it
/// prints `ready` there once pydronecan is loaded and waits for `go`.
pub(crate) struct Peer {
    child: Reaped,
    stdin: Option<ChildStdin>,
    stdout: BufReader<ChildStdout>,
}

impl Peer {
    pub(crate) fn start(dir: &Path, name: &str, args: &[&str]) -> Self {
        let log = dir.join(format!("{name}.log"));
        let mut child = Command::new(venv_python())
            .arg(peers_script())
            .args(args)
            .stdin(Stdio::piped())
            .stdout(Stdio::piped())
            .stderr(Stdio::from(std::fs::File::create(&log).unwrap()))
            .spawn()
            .unwrap_or_else(|error| panic!("cannot run {}: {error}", venv_python().display()));
        wait_for_line(&log, "ready", &mut child, Duration::from_secs(180));
        let stdin = child.stdin.take();
        let stdout = BufReader::new(child.stdout.take().unwrap());
        Self {
            child: Reaped(Some(child)),
            stdin,
            stdout,
        }
    }

    pub(crate) fn go(&mut self) {
        let mut stdin = self.stdin.take().unwrap();
        stdin.write_all(b"go\n").unwrap();
    }

    /// Every line it prints until it exits (bounded by its own duration).
    fn results(mut self) -> Vec<Value> {
        let mut lines = Vec::new();
        let mut line = String::new();
        while self.stdout.read_line(&mut line).unwrap() > 0 {
            lines.push(serde_json::from_str(&line).unwrap_or_else(|e| panic!("{e}: {line}")));
            line.clear();
        }
        let status = self.child.take().wait().unwrap();
        assert!(status.success(), "peer failed: {status}");
        lines
    }
}

/// `rig can-scan` started in the background, stderr in `dir/<name>.log`.
pub(crate) struct Scan {
    child: Reaped,
}

impl Scan {
    pub(crate) fn start(dir: &Path, name: &str, args: &[&str]) -> Self {
        let log = dir.join(format!("{name}.log"));
        let mut child = Command::new(rig_binary())
            .args(["can-scan", &interface(), "--json"])
            .args(args)
            .stdout(Stdio::piped())
            .stderr(Stdio::from(std::fs::File::create(&log).unwrap()))
            .spawn()
            .unwrap();
        wait_for_line(
            &log,
            "can-scan: listening",
            &mut child,
            Duration::from_secs(60),
        );
        Self {
            child: Reaped(Some(child)),
        }
    }

    pub(crate) fn report(mut self) -> Value {
        let output: Output = self.child.take().wait_with_output().unwrap();
        assert!(
            output.status.success(),
            "can-scan failed: {:?}",
            output.status
        );
        serde_json::from_slice(&output.stdout).unwrap()
    }
}

fn start_emulator(dir: &Path) -> Reaped {
    let log = dir.join("esc-sim.log");
    let mut child = Command::new(rig_binary())
        .args(["esc-sim", scenario_path("hover-pulse").to_str().unwrap()])
        // 10 Hz per ESC: pydronecan in the emulated VM falls behind a busier
        // bus, and then sees its requests time out before their answers.
        .args(["--can", &interface(), "--mode", "realtime"])
        .args(["--status-rate-hz", "10"])
        .args(["--duration-s", "120", "--out", dir.to_str().unwrap()])
        .stderr(Stdio::from(std::fs::File::create(&log).unwrap()))
        .spawn()
        .unwrap();
    wait_for_line(&log, "esc-sim: ready", &mut child, Duration::from_secs(60));
    Reaped(Some(child))
}

#[test]
fn issue_15_can_scan_lists_the_escs_and_pydronecan_reads_our_node_info() {
    let _serial = serial();
    require_bus();
    let dir = scratch_dir("vcan-can-scan");
    let _emulator = start_emulator(&dir);
    let mut monitor = Peer::start(&dir, "monitor", &["monitor", &interface(), "100", "8"]);
    monitor.go();
    let table = dir.join("allocation.txt");
    let scan = Scan::start(
        &dir,
        "can-scan",
        &[
            "--duration-s",
            "5",
            "--allocation-table",
            table.to_str().unwrap(),
        ],
    );
    let report = scan.report();
    let nodes = report["nodes"].as_array().unwrap();
    let esc_nodes: Vec<&Value> = nodes
        .iter()
        .filter(|node| (20..=23).contains(&node["node_id"].as_u64().unwrap()))
        .collect();
    assert_eq!(esc_nodes.len(), 4, "{report:#}");
    for (position, node) in esc_nodes.iter().enumerate() {
        let node_id = 20 + position as u8;
        assert_eq!(node["name"], "org.quadrig.esc-sim", "{node:#}");
        let unique_id: String = esc_bridge::emulator::emulated_unique_id(node_id)
            .iter()
            .map(|byte| format!("{byte:02x}"))
            .collect();
        assert_eq!(node["unique_id"], unique_id.as_str());
        assert_eq!(
            (node["health"].as_str(), node["mode"].as_str()),
            (Some("ok"), Some("operational"))
        );
        let escs = node["escs"].as_array().unwrap();
        assert_eq!(escs.len(), 1, "{node:#}");
        assert_eq!(escs[0]["esc_index"], position as u64);
        // Configured 10 Hz; the emulated VM's clock catches up in bursts.
        let rate = escs[0]["rate_hz"].as_f64().unwrap();
        assert!((5.0..=15.0).contains(&rate), "ESC {position} at {rate} Hz");
    }
    // pydronecan's node is on the bus too.
    assert!(
        nodes.iter().any(|node| node["node_id"] == 100),
        "{report:#}"
    );
    assert_eq!(report["raw_command_senders"], serde_json::json!([]));
    assert_eq!(report["allocators"], serde_json::json!([]));
    assert_eq!(report["state"]["up"], true);

    // pydronecan's NodeMonitor asked our node GetNodeInfo and understood it.
    let known = monitor.results();
    let ours = known
        .iter()
        .find(|entry| entry["node_id"] == 127)
        .unwrap_or_else(|| panic!("pydronecan never saw node 127: {known:?}"));
    assert_eq!(ours["name"], "org.quadrig.can-scan", "{ours}");
    assert_eq!(ours["unique_id"].as_str().unwrap().len(), 32);
    assert_eq!(
        (ours["health"].as_u64(), ours["mode"].as_u64()),
        (Some(0), Some(0))
    );
    for node_id in 20..=23 {
        let esc = known
            .iter()
            .find(|entry| entry["node_id"] == node_id)
            .unwrap();
        assert_eq!(esc["name"], "org.quadrig.esc-sim", "{esc}");
    }

    // Our node ID taken by an ESC: refused, naming it.
    let output = Command::new(rig_binary())
        .args([
            "can-scan",
            &interface(),
            "--node-id",
            "20",
            "--no-allocator",
        ])
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert_eq!(output.status.code(), Some(4), "{stderr}");
    assert!(
        stderr.contains("another node on the bus uses node ID 20, ours"),
        "{stderr}"
    );
    let _ = std::fs::remove_dir_all(dir);
}

/// An allocatee with `unique_id`, loaded and waiting for its go.
fn allocatee(dir: &Path, name: &str, unique_id: &str) -> Peer {
    Peer::start(dir, name, &["allocatee", &interface(), unique_id, "6"])
}

/// Lets an allocatee ask; returns the node ID it got and how long that took
/// from its first request.
fn allocate(mut node: Peer) -> (Option<u64>, f64) {
    node.go();
    let result = node.results();
    assert_eq!(result.len(), 1, "{result:?}");
    (
        result[0]["node_id"].as_u64(),
        result[0]["asked_s"].as_f64().unwrap_or(f64::NAN),
    )
}

#[test]
fn issue_15_an_anonymous_pydronecan_node_gets_its_id_from_our_allocator_and_keeps_it() {
    let _serial = serial();
    require_bus();
    let dir = scratch_dir("vcan-allocation");
    let table = dir.join("allocation.txt");
    let table_arg = table.to_str().unwrap().to_string();
    let first = "00112233445566778899aabbccddeeff";
    let second = "0123456789abcdef0123456789abcdef";
    // Longer than the allocator's listening time (1.5 s).
    let listening = Duration::from_millis(1600);

    // With the allocator off the node waits, and the census says so.
    let node = allocatee(&dir, "waiting", first);
    let scan = Scan::start(&dir, "scan-off", &["--duration-s", "8", "--no-allocator"]);
    assert_eq!(allocate(node).0, None);
    let report = scan.report();
    assert_eq!(
        report["waiting_for_id"],
        serde_json::json!(["001122334455"]),
        "{report:#}"
    );
    assert_eq!(report["allocator"], "off");

    // On: the node gets 125 within 2 s of asking.
    let node = allocatee(&dir, "first", first);
    let scan = Scan::start(
        &dir,
        "scan-on",
        &["--duration-s", "10", "--allocation-table", &table_arg],
    );
    std::thread::sleep(listening);
    let (node_id, asked_s) = allocate(node);
    assert_eq!(node_id, Some(125));
    assert!(
        asked_s <= 2.0,
        "granted {asked_s:.2} s after the first request"
    );
    let report = scan.report();
    assert_eq!(report["granted"][0]["node_id"], 125, "{report:#}");
    assert_eq!(report["granted"][0]["new"], true);
    let saved = std::fs::read_to_string(&table).unwrap();
    assert!(
        saved.lines().any(|line| line == format!("{first} 125")),
        "{saved}"
    );

    // Both restart: another node first takes the next ID, then the first
    // node gets its own back from the table.
    let other = allocatee(&dir, "second", second);
    let again = allocatee(&dir, "first-again", first);
    let scan = Scan::start(
        &dir,
        "scan-again",
        &["--duration-s", "16", "--allocation-table", &table_arg],
    );
    std::thread::sleep(listening);
    assert_eq!(allocate(other).0, Some(124));
    assert_eq!(allocate(again).0, Some(125));
    let report = scan.report();
    let granted = report["granted"].as_array().unwrap();
    assert_eq!(granted.len(), 2, "{report:#}");
    assert_eq!(
        (granted[1]["node_id"].as_u64(), granted[1]["new"].as_bool()),
        (Some(125), Some(false))
    );
    let _ = std::fs::remove_dir_all(dir);
}

/// `rig esc-sim --node-id dynamic` with `escs` ESCs whose unique IDs are
/// those of serials `serial..`, keeping their parameters in `state`.
fn start_dynamic_emulator(dir: &Path, name: &str, escs: u8, serial: u8, state: &Path) -> Reaped {
    let log = dir.join(format!("{name}.log"));
    let out = dir.join(name);
    let mut child = Command::new(rig_binary())
        .args(["esc-sim", scenario_path("hover-pulse").to_str().unwrap()])
        .args(["--can", &interface(), "--mode", "realtime"])
        .args(["--status-rate-hz", "10", "--node-id", "dynamic"])
        .args(["--escs", &escs.to_string(), "--serial", &serial.to_string()])
        .args(["--state", state.to_str().unwrap()])
        .args(["--duration-s", "300", "--out", out.to_str().unwrap()])
        .stderr(Stdio::from(std::fs::File::create(&log).unwrap()))
        .spawn()
        .unwrap();
    wait_for_line(&log, "esc-sim: ready", &mut child, Duration::from_secs(60));
    Reaped(Some(child))
}

pub(crate) fn hex(id: [u8; 16]) -> String {
    id.iter().map(|byte| format!("{byte:02x}")).collect()
}

#[test]
fn issue_15_pydronecans_allocator_gives_dynamic_emulated_escs_their_ids() {
    let _serial = serial();
    require_bus();
    let dir = scratch_dir("vcan-pydronecan-allocator");
    let mut server = Peer::start(&dir, "allocator", &["allocator", &interface(), "100", "12"]);
    let _escs = start_dynamic_emulator(&dir, "esc-sim", 2, 20, &dir.join("state.toml"));
    server.go();
    let table = server.results();
    let log = std::fs::read_to_string(dir.join("esc-sim.log")).unwrap();
    for (position, serial) in [(0, 20), (1, 21)] {
        let unique_id = hex(esc_bridge::emulator::emulated_unique_id(serial));
        let entry = table
            .iter()
            .find(|entry| entry["unique_id"] == unique_id.as_str())
            .unwrap_or_else(|| {
                panic!("pydronecan allocated no ID to {unique_id}: {table:?}\n{log}")
            });
        let node_id = entry["node_id"].as_u64().unwrap();
        assert!(
            log.contains(&format!("esc-sim: ESC {position} got node ID {node_id}")),
            "{log}"
        );
    }
    let _ = std::fs::remove_dir_all(dir);
}

#[test]
fn issue_15_a_run_on_escs_still_waiting_for_an_id_is_refused_naming_them_not_offline() {
    let _serial = serial();
    require_bus();
    let dir = scratch_dir("vcan-waiting-run");
    let _escs = start_dynamic_emulator(&dir, "esc-sim", 4, 20, &dir.join("state.toml"));
    let rig_id = rig_tests::unique_rig_id("vcan_waiting");
    let output = rig_tests::rig_run(
        &scenario_path("hover-pulse"),
        &dir.join("run"),
        &rig_id,
        &[
            "--mode",
            "realtime",
            "--can",
            &interface(),
            "--no-esc-sim",
            "--duration-s",
            "5",
            "--ready-timeout-s",
            "25",
            // Without the bridge's allocator, nothing gives them IDs.
            "--no-allocator",
        ],
    );
    rig_tests::remove_rig_files(&rig_id);
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert_eq!(output.status.code(), Some(4), "{stderr}");
    assert!(
        stderr.contains("refusing to arm the ESCs")
            && stderr
                .contains("nodes without a node ID ask for one (unique IDs starting 717561647269)"),
        "{stderr}"
    );
    assert!(!stderr.contains("offline"), "{stderr}");
    let _ = std::fs::remove_dir_all(dir);
}

#[test]
fn issue_15_can_scan_decodes_the_controllers_error_frames() {
    let _serial = serial();
    require_bus();
    let dir = scratch_dir("vcan-scan-errors");
    let scan = Scan::start(&dir, "scan", &["--duration-s", "3", "--no-allocator"]);
    // What a controller would report (vcan has none): error-passive with
    // its counters, a frame nobody acknowledged, and the same again.
    for frame in [
        "20000204#0020000000008001",
        "20000020#0000000000000000",
        "20000020#0000000000000000",
    ] {
        let sent = Command::new("cansend")
            .args([interface().as_str(), frame])
            .status()
            .unwrap();
        assert!(sent.success(), "cansend {frame}: {sent}");
    }
    let report = scan.report();
    let errors = report["controller_errors"].as_array().unwrap();
    let found = |start: &str| {
        errors
            .iter()
            .find(|error| error["condition"].as_str().unwrap().starts_with(start))
            .unwrap_or_else(|| panic!("no `{start}` in {report:#}"))["frames"]
            .as_u64()
    };
    assert_eq!(found("error-passive: an error counter passed 127"), Some(1));
    assert_eq!(
        found("no ACK: no other node acknowledged our frame"),
        Some(2)
    );
    let _ = std::fs::remove_dir_all(dir);
}
