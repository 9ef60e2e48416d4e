//! Streaming a run to Rerun: `--rerun spawn | connect [ADDR] | save FILE.rrd`.
//!
//! Three layers:
//! - [`TickColumns`], pure: appends each [`TickRecord`] to the columns Rerun
//!   is sent (one `Vec<f32>` per scalar series, flat `f32` buffers for the
//!   poses), reserved for the whole batch, because Rerun copes badly with
//!   1 kHz row-by-row logging. The columns become the Arrow arrays without
//!   a copy.
//! - [`RerunRecorder`], one per run: batches the run's ticks (10 000 in
//!   lockstep, or 0.1 s of wall time; 100 in realtime) and hands each batch
//!   over a bounded queue to its own thread, which builds one chunk per
//!   entity on the `tick` and `sim_time` timelines. With only `save` sinks
//!   that thread also encodes the chunks into the files itself
//!   (`rrd_sink::RrdAppender`); with a viewer among the sinks they go
//!   through the recording stream. Every recording thread runs at nice 19
//!   (`rrd_sink::lower_own_priority`). The Rerun SDK and our file writes
//!   block (they never drop) when a sink is slow, so the queue decides what
//!   the run feels: [`Delivery::Backpressure`] (lockstep) waits — every tick
//!   is recorded and the rig's own backpressure holds the loop; with
//!   [`Delivery::DropWhenFull`] (realtime) a full queue drops the batch and
//!   counts its ticks, so a slow viewer never reaches the loop.
//! - [`RerunSession`]: the recording stream, its sinks and the default
//!   blueprint (the layout a recording opens in). Several recorders share
//!   one session under entity prefixes (`rig compare`: one per controller).
//!
//! Entity layout under a recorder's prefix (world frame Z up, FLU body;
//! motor numbering and positions as `plant_proc::dynamics`):
//! - `world/vehicle` — Transform3D per tick (position + attitude) and the
//!   wind at the vehicle, an arrow per tick ([`WIND_ARROW_M_PER_M_S`]) in
//!   the body frame, so the transform draws it in world directions; static
//!   children `body`, `arms`, `rotors` (CCW and CW), `nose`;
//! - `world/trajectory/{actual,reference}` — the last [`TRAIL_WINDOW_TICKS`]
//!   of the path, a point every [`TRAJECTORY_EVERY_TICKS`], one line strip
//!   every [`TRAIL_EVERY_TICKS`] (and at the end);
//! - `world/deck` — the ship deck's pose per tick (scenarios with a deck),
//!   static child `plate`;
//! - `series` — every scalar series, one component `quadrig:NAME` each
//!   ([`SERIES`], `f32`), its lines named by the static `quadrig:NAME_names`:
//!   - `attitude_{roll,pitch,yaw}` — actual and reference, rad;
//!   - `eso_{z1,z2,z3}` — ESO estimates per axis (roll, pitch, yaw): angle
//!     (rad), rate (rad/s), total disturbance (rad/s²);
//!   - `motors` — command and ESC speed of motors 1–4, rad/s;
//!   - `wind`, `force`, `torque` — x, y, z in m/s (world), N (world), N·m
//!     (body);
//!   - `timing` (`rig run` only) — each process's lateness and execution
//!     per tick, µs ([`rig_msgs::TickTiming`]).

use std::path::PathBuf;
use std::sync::Arc;
use std::sync::mpsc::{Receiver, SyncSender, TrySendError, sync_channel};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use plant_proc::VehicleParams;
use rerun::blueprint::{
    Blueprint, ContainerLike, Grid, Horizontal, Spatial3DView, Tabs, TimeSeriesView, Vertical,
    Visualizer, VisualizerComponentMapping, components::VisualizerInstructionId,
};
use rig_msgs::geometry::{ROTOR_POSITION_SIGN, SPIN_DIRECTION};

use rerun::external::arrow::array::{
    Array as _, ArrayRef, FixedSizeBinaryArray, FixedSizeListArray, Float32Array, ListArray,
};
use rerun::external::arrow::buffer::{Buffer, OffsetBuffer, ScalarBuffer};
use rerun::external::arrow::datatypes::{DataType, Field};
use rerun::log::{Chunk, ChunkId, LogMsg, RowId};

use crate::rrd_sink::{RrdAppender, RrdFile, RrdFileSink, lower_own_priority};
use crate::sim::TickRecord;

/// The viewer's default gRPC proxy address (`rerun` listens there).
pub const DEFAULT_CONNECT_URL: &str = "rerun+http://127.0.0.1:9876/proxy";

/// The trajectory lines keep one point per this many ticks (50 Hz).
pub const TRAJECTORY_EVERY_TICKS: u64 = 20;

/// The trajectory lines show this much of the past (30 s): each strip is
/// sent whole, so an unbounded one would grow the recording quadratically.
pub const TRAIL_WINDOW_TICKS: u64 = 30_000;

/// A trajectory strip goes out at most once per this many ticks (1 s), in
/// lockstep and realtime alike.
pub const TRAIL_EVERY_TICKS: i64 = 1000;

/// Wind arrow length per unit wind speed, m per m/s: 10 m/s draws 1 m.
pub const WIND_ARROW_M_PER_M_S: f32 = 0.1;

/// How long [`RerunSession::finish`] (and a recorder writing to files
/// itself, before its first chunk) waits for the sinks.
const FLUSH_TIMEOUT: Duration = Duration::from_secs(10);

/// Where `--rerun` sends the recording.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum RerunSink {
    /// Start a viewer on this machine and stream to it.
    Spawn,
    /// Stream to a running viewer at this proxy URL.
    Connect(String),
    /// Write an `.rrd` file.
    Save(PathBuf),
}

/// Parses the values of every `--rerun` (clap hands them over in one list):
/// `spawn`, `connect [ADDR]` or `save FILE.rrd`, each once or more. ADDR is
/// a proxy URL (`rerun+http://HOST:PORT/proxy`) or `HOST:PORT`.
pub fn parse_sinks(values: &[String]) -> Result<Vec<RerunSink>, String> {
    const KEYWORDS: [&str; 3] = ["spawn", "connect", "save"];
    let mut sinks = Vec::new();
    let mut words = values.iter().map(String::as_str).peekable();
    while let Some(word) = words.next() {
        let target = words.next_if(|next| !KEYWORDS.contains(next));
        let sink = match (word, target) {
            ("spawn", None) => RerunSink::Spawn,
            ("spawn", Some(extra)) => {
                return Err(format!(
                    "--rerun spawn takes no value, got {extra:?} (put the scenario before --rerun)"
                ));
            }
            ("connect", None) => RerunSink::Connect(DEFAULT_CONNECT_URL.to_string()),
            ("connect", Some(address)) => RerunSink::Connect(connect_url(address)?),
            ("save", None) => {
                return Err("--rerun save needs a file: --rerun save FILE.rrd".to_string());
            }
            ("save", Some(path)) if path.ends_with(".rrd") => RerunSink::Save(PathBuf::from(path)),
            ("save", Some(path)) => {
                return Err(format!("--rerun save {path}: the file must end in .rrd"));
            }
            (other, _) => {
                return Err(format!(
                    "--rerun {other}: expected spawn, connect [ADDR] or save FILE.rrd"
                ));
            }
        };
        sinks.push(sink);
    }
    Ok(sinks)
}

fn connect_url(address: &str) -> Result<String, String> {
    let url = if address.contains("://") {
        address.to_string()
    } else {
        format!("rerun+http://{address}/proxy")
    };
    let scheme_ok = ["rerun://", "rerun+http://", "rerun+https://"]
        .iter()
        .any(|scheme| url.starts_with(scheme));
    if !scheme_ok || !url.ends_with("/proxy") {
        return Err(format!(
            "--rerun connect {address}: expected HOST:PORT or a Rerun proxy URL such as {DEFAULT_CONNECT_URL}"
        ));
    }
    url.parse::<rerun::external::re_uri::ProxyUri>()
        .map_err(|error| format!("--rerun connect {address}: {error}"))?;
    Ok(url)
}

/// Appends one tick's scalar values to their columns, one column per entry
/// of [`series`] and in that order (f64 → the recording's f32). Each column
/// takes a fixed number of values per tick, so every copy has a size known
/// at compile time (no per-value loop, no call to `memcpy`).
fn push_scalars(record: &TickRecord, timing: bool, columns: &mut [Vec<f32>]) {
    let truth = &record.plant.truth;
    let debug = &record.command.debug;
    let disturbance = &record.disturbance;
    let mut columns = columns.iter_mut();
    for axis in 0..3 {
        put(
            &mut columns,
            [truth.euler_rpy_rad[axis], debug.attitude_ref_rpy_rad[axis]],
        );
    }
    put(&mut columns, debug.eso_z1_rad);
    put(&mut columns, debug.eso_z2_rad_s);
    put(&mut columns, debug.eso_z3_rad_s2);
    let [cmd_1, cmd_2, cmd_3, cmd_4] = record.command.rotor_speed_cmd_rad_s;
    let [esc_1, esc_2, esc_3, esc_4] = record.esc.rotor_speed_rad_s;
    put(
        &mut columns,
        [cmd_1, cmd_2, cmd_3, cmd_4, esc_1, esc_2, esc_3, esc_4],
    );
    put(&mut columns, disturbance.wind_world_m_s);
    put(&mut columns, disturbance.force_world_n);
    put(&mut columns, disturbance.torque_body_n_m);
    if timing {
        // Process order of TIMING_SERIES; ns → µs (a division, then the
        // recording's f32: 118 ns reads back as 0.118).
        let timings = [
            record.plant.timing,
            record.disturbance.timing,
            record.command.timing,
            record.esc.timing,
        ];
        let [late_1, late_2, late_3, late_4] = timings.map(|t| t.lateness_ns as f64 / 1000.0);
        let [run_1, run_2, run_3, run_4] = timings.map(|t| t.execution_ns as f64 / 1000.0);
        put(
            &mut columns,
            [late_1, late_2, late_3, late_4, run_1, run_2, run_3, run_4],
        );
    }
    debug_assert!(columns.next().is_none(), "a series column got no values");
}

/// Appends `values` to the next column.
fn put<const N: usize>(columns: &mut std::slice::IterMut<'_, Vec<f32>>, values: [f64; N]) {
    let column = columns.next();
    debug_assert!(column.is_some(), "more values than series columns");
    if let Some(column) = column {
        column.extend_from_slice(&values.map(|value| value as f32));
    }
}

/// The scalar series, all in one entity (`series` under the recorder's
/// prefix): each a component `quadrig:NAME` holding one row per tick of
/// several values, one line each, named here in the order [`push_scalars`]
/// fills (the names are the static component `quadrig:NAME_names`). One
/// entity rather than one per plot: every entity's chunk repeats the row
/// ids and both timelines, which were half the recording's bytes; each
/// plot of the blueprint picks its component by a component mapping.
pub const SERIES: &[(&str, &[&str])] = &[
    ("attitude_roll", &["roll", "roll ref"]),
    ("attitude_pitch", &["pitch", "pitch ref"]),
    ("attitude_yaw", &["yaw", "yaw ref"]),
    ("eso_z1", &["z1 roll", "z1 pitch", "z1 yaw"]),
    ("eso_z2", &["z2 roll", "z2 pitch", "z2 yaw"]),
    ("eso_z3", &["z3 roll", "z3 pitch", "z3 yaw"]),
    (
        "motors",
        &[
            "motor 1 cmd",
            "motor 2 cmd",
            "motor 3 cmd",
            "motor 4 cmd",
            "motor 1 ESC",
            "motor 2 ESC",
            "motor 3 ESC",
            "motor 4 ESC",
        ],
    ),
    ("wind", &["wind x", "wind y", "wind z"]),
    ("force", &["force x", "force y", "force z"]),
    ("torque", &["torque x", "torque y", "torque z"]),
];

/// The entity of the scalar series ([`SERIES`]) under a recorder's prefix.
pub const SERIES_ENTITY: &str = "series";

/// Archetype name of the series' components: `quadrig:attitude_roll`…
pub const SERIES_ARCHETYPE: &str = "quadrig";

/// The component of series `name`, e.g. `quadrig:attitude_roll`.
pub fn series_component(name: &str) -> String {
    format!("{SERIES_ARCHETYPE}:{name}")
}

/// The static component naming the lines of series `name`.
pub fn series_names_component(name: &str) -> String {
    format!("{SERIES_ARCHETYPE}:{name}_names")
}

/// The descriptor of [`series_component`]`(name)`.
fn series_descriptor(name: &str) -> rerun::ComponentDescriptor {
    let archetype = rerun::ArchetypeName::from_static_str(SERIES_ARCHETYPE);
    rerun::ComponentDescriptor {
        archetype: Some(archetype),
        component: rerun::ComponentIdentifier::from_archetype_field(archetype, name),
        component_type: None,
    }
}

/// Per-tick timing of each process, µs (multi-process runs only: `rig sim`
/// is one process without deadlines). Meaning as
/// [`rig_msgs::TickTiming`] and `timing.json`.
pub const TIMING_SERIES: &[(&str, &[&str])] = &[(
    "timing",
    &[
        "plant lateness",
        "disturbance lateness",
        "controller lateness",
        "ESC bridge lateness",
        "plant execution",
        "disturbance execution",
        "controller execution",
        "ESC bridge execution",
    ],
)];

/// The scalar series a recording carries: [`SERIES`], and with `timing`
/// [`TIMING_SERIES`] after them.
pub fn series(
    timing: bool,
) -> impl Iterator<Item = &'static (&'static str, &'static [&'static str])> {
    SERIES.iter().chain(
        TIMING_SERIES
            .iter()
            .take(if timing { TIMING_SERIES.len() } else { 0 }),
    )
}

/// Where the wind arrow starts, body frame, m: above the vehicle, clear of
/// the rotor discs.
const WIND_ARROW_ORIGIN_BODY_M: [f32; 3] = [0.0, 0.0, 0.3];

/// A batch of ticks as the columns Rerun is sent, built on the control
/// loop's side in buffers reserved for the whole batch: per tick, a few
/// fixed-size appends and nothing else. The buffers become the Arrow arrays
/// on the recorder's thread without a copy.
pub struct TickColumns {
    pub ticks: Vec<i64>,
    pub sim_time_ns: Vec<i64>,
    /// `series[i]` holds the values of the `i`-th of [`series`], row after
    /// row.
    pub series: Vec<Vec<f32>>,
    /// Vehicle position, x y z per tick, m (world).
    pub positions: Vec<f32>,
    /// Attitude, x y z w per tick (Rerun's quaternion order).
    pub rotations_xyzw: Vec<f32>,
    /// Reference position per tick, m (world): the trail's input.
    pub reference_positions: Vec<[f32; 3]>,
    /// Wind arrow, x y z per tick, m ([`WIND_ARROW_M_PER_M_S`]), body frame
    /// ([`world_to_body`]): it is a component of the vehicle's entity, whose
    /// transform turns it back into the world's directions. One entity
    /// fewer per tick: each repeats the row ids and both timelines.
    pub wind_arrows_body: Vec<f32>,
    /// The deck's rows: only ticks with a valid deck observation.
    pub deck: DeckColumns,
    timing: bool,
    capacity_ticks: usize,
}

/// Deck pose per tick it was observed (flat, as [`TickColumns`]).
#[derive(Default)]
pub struct DeckColumns {
    pub ticks: Vec<i64>,
    pub sim_time_ns: Vec<i64>,
    pub positions: Vec<f32>,
    pub rotations_xyzw: Vec<f32>,
}

/// `vector_world` in the body frame of attitude `attitude_wxyz` (the
/// rotation body → world the vehicle's Transform3D is logged with):
/// R(q)ᵀ v, i.e. v rotated by the conjugate quaternion.
fn world_to_body(attitude_wxyz: [f64; 4], vector_world: [f64; 3]) -> [f64; 3] {
    let [w, x, y, z] = attitude_wxyz;
    // Conjugate: (w, −u). v' = v + 2w (u' × v) + 2 u' × (u' × v).
    let u = [-x, -y, -z];
    let cross = |a: [f64; 3], b: [f64; 3]| {
        [
            a[1] * b[2] - a[2] * b[1],
            a[2] * b[0] - a[0] * b[2],
            a[0] * b[1] - a[1] * b[0],
        ]
    };
    let t = cross(u, vector_world).map(|value| 2.0 * value);
    let u_t = cross(u, t);
    [0, 1, 2].map(|axis| vector_world[axis] + w * t[axis] + u_t[axis])
}

fn to_f32<const N: usize>(vector: [f64; N]) -> [f32; N] {
    vector.map(|value| value as f32)
}

/// Deck attitude from roll and pitch (yaw 0: the deck frame is the ship's
/// heading), as `[x, y, z, w]`: q = q_y(pitch) ⊗ q_x(roll), ZYX order.
fn deck_rotation_xyzw(roll_rad: f64, pitch_rad: f64) -> [f32; 4] {
    let (sr, cr) = (0.5 * roll_rad).sin_cos();
    let (sp, cp) = (0.5 * pitch_rad).sin_cos();
    [
        (sr * cp) as f32,
        (cr * sp) as f32,
        (-sr * sp) as f32,
        (cr * cp) as f32,
    ]
}

impl TickColumns {
    /// Empty columns with room for `capacity_ticks` ticks (a batch grows
    /// past it without harm, by reallocating); `timing`: also the
    /// [`TIMING_SERIES`].
    pub fn new(timing: bool, capacity_ticks: usize) -> Self {
        Self {
            ticks: Vec::with_capacity(capacity_ticks),
            sim_time_ns: Vec::with_capacity(capacity_ticks),
            series: series(timing)
                .map(|(_, names)| Vec::with_capacity(capacity_ticks * names.len()))
                .collect(),
            positions: Vec::with_capacity(capacity_ticks * 3),
            rotations_xyzw: Vec::with_capacity(capacity_ticks * 4),
            reference_positions: Vec::with_capacity(capacity_ticks),
            wind_arrows_body: Vec::with_capacity(capacity_ticks * 3),
            deck: DeckColumns::default(),
            timing,
            capacity_ticks,
        }
    }

    pub fn push(&mut self, record: &TickRecord) {
        let tick = record.plant.stamp.tick as i64;
        let sim_time_ns = record.plant.stamp.sim_time_ns as i64;
        self.ticks.push(tick);
        self.sim_time_ns.push(sim_time_ns);
        push_scalars(record, self.timing, &mut self.series);
        let truth = &record.plant.truth;
        let position = to_f32(truth.position_world_m);
        self.positions.extend_from_slice(&position);
        let [w, x, y, z] = truth.attitude_wxyz;
        self.rotations_xyzw.extend_from_slice(&to_f32([x, y, z, w]));
        self.reference_positions
            .push(to_f32(record.command.debug.position_ref_world_m));
        let wind_body = world_to_body(truth.attitude_wxyz, record.disturbance.wind_world_m_s);
        self.wind_arrows_body
            .extend_from_slice(&to_f32(wind_body).map(|value| value * WIND_ARROW_M_PER_M_S));
        let deck = &record.disturbance.deck;
        if deck.is_valid() {
            if self.deck.ticks.capacity() == 0 {
                self.deck = DeckColumns::with_capacity(self.capacity_ticks);
            }
            self.deck.ticks.push(tick);
            self.deck.sim_time_ns.push(sim_time_ns);
            self.deck
                .positions
                .extend_from_slice(&to_f32(deck.position_world_m));
            self.deck
                .rotations_xyzw
                .extend_from_slice(&deck_rotation_xyzw(
                    deck.roll_pitch_rad[0],
                    deck.roll_pitch_rad[1],
                ));
        }
    }

    pub fn len(&self) -> usize {
        self.ticks.len()
    }

    pub fn is_empty(&self) -> bool {
        self.ticks.is_empty()
    }

    /// Hands out the batch and starts an empty one of the same capacity.
    pub fn take(&mut self) -> Self {
        let empty = Self::new(self.timing, self.capacity_ticks);
        std::mem::replace(self, empty)
    }
}

impl DeckColumns {
    fn with_capacity(ticks: usize) -> Self {
        Self {
            ticks: Vec::with_capacity(ticks),
            sim_time_ns: Vec::with_capacity(ticks),
            positions: Vec::with_capacity(ticks * 3),
            rotations_xyzw: Vec::with_capacity(ticks * 4),
        }
    }
}

/// Why recording failed.
#[derive(Debug, thiserror::Error)]
pub enum RecorderError {
    #[error("Rerun: {0}")]
    Rerun(String),
    #[error("Rerun recorder thread stopped: {0}")]
    Worker(String),
}

fn rerun_error(error: impl std::fmt::Display) -> RecorderError {
    RecorderError::Rerun(error.to_string())
}

/// A recording stream to every `--rerun` sink, with its default layout.
pub struct RerunSession {
    stream: rerun::RecordingStream,
    /// The `save` sinks, closed (footer written, errors seen) at the end.
    files: Vec<RrdFile>,
    /// Where the recorders send their chunks.
    chunks: ChunkOutput,
}

impl RerunSession {
    /// Opens recording `recording` of application `quadrig` on `sinks`;
    /// the blueprint lays out one view set per entry of `prefixes`, with
    /// the timing plots if `timing` (see [`blueprint`]).
    pub fn open(
        recording: &str,
        sinks: &[RerunSink],
        prefixes: &[&str],
        timing: bool,
    ) -> Result<Self, RecorderError> {
        // A viewer is not recording work: it starts from this thread, at
        // normal priority.
        if sinks.contains(&RerunSink::Spawn) {
            let options = rerun::SpawnOptions::default();
            rerun::spawn(&options).map_err(rerun_error)?;
            wait_for_viewer(options.connect_addr(), VIEWER_START_TIMEOUT)?;
        }
        for sink in sinks {
            if let RerunSink::Save(path) = sink
                && let Some(parent) = path.parent().filter(|p| !p.as_os_str().is_empty())
            {
                std::fs::create_dir_all(parent).map_err(|error| {
                    RecorderError::Rerun(format!("cannot create {}: {error}", parent.display()))
                })?;
            }
        }
        // Rerun's stream starts its threads (batcher, gRPC senders) when it
        // is built and they inherit the builder's priority, so build it on
        // a thread at the recording's priority (see [`lower_own_priority`]).
        let builder = rerun::RecordingStreamBuilder::new("quadrig")
            .recording_id(recording.to_string())
            .with_blueprint(blueprint(prefixes, timing));
        let sinks = sinks.to_vec();
        std::thread::Builder::new()
            .name("rerun-open".into())
            .spawn(move || {
                lower_own_priority();
                Self::build(builder, &sinks)
            })
            .map_err(|error| RecorderError::Worker(error.to_string()))?
            .join()
            .map_err(|_| RecorderError::Worker("opening the recording panicked".into()))?
    }

    fn build(
        builder: rerun::RecordingStreamBuilder,
        sinks: &[RerunSink],
    ) -> Result<Self, RecorderError> {
        let mut boxed: Vec<Box<dyn rerun::sink::LogSink>> = Vec::new();
        let mut files = Vec::new();
        for sink in sinks {
            match sink {
                RerunSink::Save(path) => {
                    let (sink, file) = RrdFileSink::create(path).map_err(RecorderError::Rerun)?;
                    boxed.push(Box::new(sink));
                    files.push(file);
                }
                RerunSink::Connect(address) => boxed.push(Box::new(rerun::sink::GrpcSink::new(
                    address.parse().map_err(rerun_error)?,
                ))),
                // The viewer `open` started, on its default port.
                RerunSink::Spawn => boxed.push(Box::new(rerun::sink::GrpcSink::default())),
            }
        }
        let stream = builder.set_sinks(boxed).map_err(rerun_error)?;
        if !stream.is_enabled() {
            // Rerun's SDK honours `RERUN=off`: it would record nothing.
            return Err(RecorderError::Rerun(
                "the Rerun SDK is disabled (environment variable RERUN); unset it, or drop --rerun"
                    .into(),
            ));
        }
        // Files only (no viewer to stream to): the recorders write their
        // chunks straight into the files.
        let chunks = if sinks.iter().all(|sink| matches!(sink, RerunSink::Save(_))) {
            let store_id = stream
                .store_info()
                .map(|info| info.store_id)
                .ok_or_else(|| RecorderError::Rerun("the recording stream has no store".into()))?;
            ChunkOutput::Files {
                store_id,
                files: files.iter().map(RrdFile::appender).collect(),
            }
        } else {
            ChunkOutput::Stream
        };
        Ok(Self {
            stream,
            files,
            chunks,
        })
    }

    /// Waits (bounded) until the sinks have everything, then closes the
    /// files (call after the recorders have finished).
    pub fn finish(self) -> Result<(), RecorderError> {
        let flushed = self
            .stream
            .flush_with_timeout(FLUSH_TIMEOUT)
            .map_err(rerun_error);
        drop(self.stream);
        let mut closed = Ok(());
        for file in self.files {
            if let Err(message) = file.close() {
                closed = closed.and(Err(RecorderError::Rerun(message)));
            }
        }
        flushed.and(closed)
    }
}

/// How long a viewer started by `--rerun spawn` may take to listen. A first
/// start on a cold machine is slow (the pip package's wrapper, then the
/// viewer's own start-up); Rerun's gRPC sink gives up on a server it has
/// not reached within 5 s when it is flushed, and everything sent to it is
/// lost, so the run waits for the viewer before it sends anything.
const VIEWER_START_TIMEOUT: Duration = Duration::from_secs(60);

/// Waits until something listens on `address` (the viewer `rerun::spawn`
/// started: it returns once the process is started, not once it listens).
fn wait_for_viewer(address: std::net::SocketAddr, timeout: Duration) -> Result<(), RecorderError> {
    let started = Instant::now();
    loop {
        if std::net::TcpStream::connect_timeout(&address, Duration::from_millis(200)).is_ok() {
            return Ok(());
        }
        if started.elapsed() >= timeout {
            return Err(RecorderError::Rerun(format!(
                "--rerun spawn: the viewer did not listen on {address} within {} s (is `rerun` on PATH the Rerun 0.36 viewer? `rerun --version` says which)",
                timeout.as_secs()
            )));
        }
        std::thread::sleep(Duration::from_millis(50));
    }
}

/// `prefix/path`, or `path` without a prefix.
fn entity(prefix: &str, path: &str) -> String {
    if prefix.is_empty() {
        path.to_string()
    } else {
        format!("{prefix}/{path}")
    }
}

/// The default layout: the 3D scene(s) on the left; on the right attitude,
/// ESO, motors and disturbances (and with `timing` the processes' lateness
/// and execution), each a tab set of time-series views. With several
/// prefixes (`rig compare`), one 3D view per prefix and every plot overlays
/// all of them.
pub fn blueprint(prefixes: &[&str], timing: bool) -> Blueprint {
    // Each plot shows the series entity of every prefix, its line visualizer
    // reading the plot's component (and the lines' names) through a
    // component mapping: all series share one entity (see [`SERIES`]).
    let plot_all = |title: String, names: &[&str]| -> ContainerLike {
        let paths: Vec<String> = prefixes
            .iter()
            .map(|prefix| format!("/{}", entity(prefix, SERIES_ENTITY)))
            .collect();
        let mut view = TimeSeriesView::new(title)
            .with_origin("/")
            .with_contents(paths.iter().cloned());
        for path in paths {
            let entity_path = rerun::EntityPath::from(path.as_str());
            view = view.with_overrides(
                path,
                names.iter().map(|name| {
                    let mut visualizer = Visualizer::new("SeriesLines").with_mappings([
                        VisualizerComponentMapping::new_source_component(
                            rerun::Scalars::descriptor_scalars().component.as_str(),
                            series_component(name),
                        )
                        .into(),
                        VisualizerComponentMapping::new_source_component(
                            rerun::SeriesLines::descriptor_names().component.as_str(),
                            series_names_component(name),
                        )
                        .into(),
                    ]);
                    // The default line colours derive from this id: a
                    // random one (the default) recolours every recording.
                    let index = series(true)
                        .position(|(series_name, _)| series_name == name)
                        .unwrap_or(usize::MAX);
                    visualizer.id = VisualizerInstructionId::new_deterministic(&entity_path, index);
                    visualizer
                }),
            );
        }
        view.into()
    };
    let plot = |title: String, name: &str| plot_all(title, &[name]);
    let tabs = |views: Vec<ContainerLike>| -> ContainerLike { Tabs::new(views).into() };
    let attitude = if prefixes.len() > 1 {
        tabs(
            ["roll", "pitch", "yaw"]
                .iter()
                .map(|axis| plot(format!("{axis}, rad"), &format!("attitude_{axis}")))
                .collect(),
        )
    } else {
        plot_all(
            "attitude vs reference, rad".into(),
            &["attitude_roll", "attitude_pitch", "attitude_yaw"],
        )
    };
    let mut rows = vec![
        attitude,
        tabs(vec![
            plot("ESO z3: total disturbance, rad/s²".into(), "eso_z3"),
            plot("ESO z1: angle, rad".into(), "eso_z1"),
            plot("ESO z2: rate, rad/s".into(), "eso_z2"),
        ]),
        plot("motor command vs ESC, rad/s".into(), "motors"),
        tabs(vec![
            plot("wind, m/s".into(), "wind"),
            plot("force, N".into(), "force"),
            plot("torque, N·m".into(), "torque"),
        ]),
    ];
    if timing {
        rows.push(plot("process lateness and execution, µs".into(), "timing"));
    }
    let plots = Vertical::new(rows);
    let scenes: Vec<ContainerLike> = prefixes
        .iter()
        .map(|prefix| {
            let title = if prefix.is_empty() {
                "3D".to_string()
            } else {
                (*prefix).to_string()
            };
            Spatial3DView::new(title)
                .with_origin(format!("/{}", entity(prefix, "world")))
                .into()
        })
        .collect();
    let scene: ContainerLike = match scenes.len() {
        1 => scenes
            .into_iter()
            .next()
            .unwrap_or_else(|| Grid::new([]).into()),
        _ => Grid::new(scenes).with_grid_columns(2).into(),
    };
    Blueprint::new(Horizontal::new([scene, plots.into()]).with_column_shares([0.5, 0.5]))
}

/// What a recorder does when its queue to the Rerun thread is full.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Delivery {
    /// Wait: every tick is recorded (lockstep, in-process runs).
    Backpressure,
    /// Drop the batch and count its ticks (realtime: never block the loop).
    DropWhenFull,
}

impl Delivery {
    /// Ticks per batch: large in lockstep (every chunk costs tens of µs to
    /// encode whatever its length, so fewer, longer chunks are cheaper; at
    /// the rig's 80 000 ticks/s [`MAX_BATCH_AGE`] cuts a batch at about
    /// 8000), small in realtime (a live viewer is 0.1 s behind, a drop
    /// loses 0.1 s).
    fn batch_ticks(self) -> usize {
        match self {
            Delivery::Backpressure => 10_000,
            Delivery::DropWhenFull => 100,
        }
    }

    /// The batch age is looked at every this many ticks: in lockstep a
    /// clock read per tick would cost more than the check is worth; in
    /// realtime a tick is at least 1 ms, and a slowed run (`--period-us`)
    /// would otherwise send its batches late.
    fn age_check_ticks(self) -> usize {
        match self {
            Delivery::Backpressure => 64,
            Delivery::DropWhenFull => 1,
        }
    }

    /// Batches queued for the Rerun thread.
    fn queue_batches(self) -> usize {
        match self {
            Delivery::Backpressure => 2,
            Delivery::DropWhenFull => 10,
        }
    }
}

/// A batch also goes out once it is this old (wall time), so a live viewer
/// of a slow lockstep run (e.g. through CAN ESCs) stays close behind.
const MAX_BATCH_AGE: Duration = Duration::from_millis(100);

/// What a finished recorder sent and dropped.
#[derive(Clone, Copy, Debug, Default, PartialEq, serde::Serialize)]
pub struct RecordSummary {
    pub ticks_sent: u64,
    pub dropped_ticks: u64,
    /// Wall time [`RerunRecorder::finish`] waited after the last tick for
    /// the queued batches to reach the session, s (part of a recorded run's
    /// cost: `rig bench` counts it).
    pub drain_s: f64,
}

/// Records one run (one entity prefix) into a [`RerunSession`].
pub struct RerunRecorder {
    columns: TickColumns,
    batch_started: Instant,
    delivery: Delivery,
    sender: Option<SyncSender<TickColumns>>,
    worker: Option<JoinHandle<Result<u64, RecorderError>>>,
    dropped_ticks: u64,
}

impl RerunRecorder {
    /// Logs the static scene (vehicle geometry, deck plate, legend names)
    /// under `prefix` and starts the recorder's thread. `timing`: the run's
    /// messages carry per-tick process timing ([`TIMING_SERIES`]).
    pub fn new(
        session: &RerunSession,
        prefix: &str,
        vehicle: &VehicleParams,
        delivery: Delivery,
        timing: bool,
    ) -> Result<Self, RecorderError> {
        let stream = session.stream.clone();
        log_static_scene(&stream, prefix, vehicle, timing)?;
        if matches!(session.chunks, ChunkOutput::Files { .. }) {
            // The store's info, the blueprint and the static scene go
            // through the stream: in the files before the first chunk the
            // recorder appends itself.
            stream
                .flush_with_timeout(FLUSH_TIMEOUT)
                .map_err(rerun_error)?;
        } else {
            // The static scene is logged as rows, which Rerun's batcher
            // holds until its next tick, while the per-tick chunks pass
            // straight through: without this flush the names and geometry
            // could follow every tick on the wire, and a viewer stopped
            // before it wrote its last messages would have the data
            // without them. The flush orders them first; it does not wait.
            stream.flush_async().map_err(rerun_error)?;
        }
        let (sender, receiver) = sync_channel(delivery.queue_batches());
        let worker = BatchSender::new(stream, session.chunks.clone(), prefix, timing);
        let worker = std::thread::Builder::new()
            .name("rerun-recorder".into())
            .spawn(move || {
                lower_own_priority();
                worker.run(receiver)
            })
            .map_err(|error| RecorderError::Worker(error.to_string()))?;
        Ok(Self {
            columns: TickColumns::new(timing, delivery.batch_ticks()),
            batch_started: Instant::now(),
            delivery,
            sender: Some(sender),
            worker: Some(worker),
            dropped_ticks: 0,
        })
    }

    /// Adds one tick; a full batch goes to the Rerun thread.
    pub fn push(&mut self, record: &TickRecord) -> Result<(), RecorderError> {
        if self.columns.is_empty() {
            self.batch_started = Instant::now();
        }
        self.columns.push(record);
        let length = self.columns.len();
        let full = length >= self.delivery.batch_ticks();
        let old = length.is_multiple_of(self.delivery.age_check_ticks())
            && self.batch_started.elapsed() >= MAX_BATCH_AGE;
        if full || old {
            let batch = self.columns.take();
            self.hand_over(batch, self.delivery)?;
        }
        Ok(())
    }

    /// Ticks dropped so far ([`Delivery::DropWhenFull`] only).
    pub fn dropped_ticks(&self) -> u64 {
        self.dropped_ticks
    }

    fn hand_over(&mut self, batch: TickColumns, delivery: Delivery) -> Result<(), RecorderError> {
        let Some(sender) = self.sender.as_ref() else {
            return Err(RecorderError::Worker("already finished".into()));
        };
        let delivered = match delivery {
            Delivery::Backpressure => sender.send(batch).is_ok(),
            Delivery::DropWhenFull => match sender.try_send(batch) {
                Ok(()) => true,
                Err(TrySendError::Full(batch)) => {
                    self.dropped_ticks += batch.len() as u64;
                    true
                }
                Err(TrySendError::Disconnected(_)) => false,
            },
        };
        if delivered {
            Ok(())
        } else {
            // The thread has quit: its error says why.
            Err(self
                .join()
                .err()
                .unwrap_or_else(|| RecorderError::Worker("stopped without an error".into())))
        }
    }

    fn join(&mut self) -> Result<u64, RecorderError> {
        self.sender = None;
        match self.worker.take() {
            Some(worker) => worker
                .join()
                .map_err(|_| RecorderError::Worker("the thread panicked".into()))?,
            None => Err(RecorderError::Worker("already finished".into())),
        }
    }

    /// Sends the last partial batch (waiting: the loop is over) and waits
    /// for the thread to pass everything to the session.
    pub fn finish(mut self) -> Result<RecordSummary, RecorderError> {
        let started = Instant::now();
        if !self.columns.is_empty() {
            let batch = self.columns.take();
            self.hand_over(batch, Delivery::Backpressure)?;
        }
        let ticks_sent = self.join()?;
        Ok(RecordSummary {
            ticks_sent,
            dropped_ticks: self.dropped_ticks,
            drain_s: started.elapsed().as_secs_f64(),
        })
    }
}

/// The static part of the scene, logged once.
fn log_static_scene(
    stream: &rerun::RecordingStream,
    prefix: &str,
    vehicle: &VehicleParams,
    timing: bool,
) -> Result<(), RecorderError> {
    // Under a prefix (`rig compare`: one per controller, every plot
    // overlaying all of them) each line says whose it is.
    let line_name = |line: &str| {
        if prefix.is_empty() {
            line.to_string()
        } else {
            format!("{prefix} {line}")
        }
    };
    let mut line_names = rerun::DynamicArchetype::new(SERIES_ARCHETYPE);
    for (name, names) in series(timing) {
        let field =
            rerun::ComponentIdentifier::try_new(format!("{name}_names")).map_err(rerun_error)?;
        line_names = line_names.with_component::<rerun::components::Name>(
            field,
            names.iter().map(|line| line_name(line)),
        );
    }
    stream
        .log_static(entity(prefix, SERIES_ENTITY), &line_names)
        .map_err(rerun_error)?;
    let offset_m = vehicle.rotor_offset_m() as f32;
    let rotor_centres: Vec<[f32; 3]> = ROTOR_POSITION_SIGN
        .iter()
        .map(|(x, y)| [*x as f32 * offset_m, *y as f32 * offset_m, 0.0])
        .collect();
    // A drawn size, not a model parameter: 60 % of the rotor offset keeps
    // neighbouring discs (2 × offset apart) from touching.
    let rotor_radius_m = 0.6 * offset_m;
    let circle = |centre: [f32; 3]| -> Vec<[f32; 3]> {
        (0..=32)
            .map(|step| {
                let angle = step as f32 / 32.0 * std::f32::consts::TAU;
                [
                    centre[0] + rotor_radius_m * angle.cos(),
                    centre[1] + rotor_radius_m * angle.sin(),
                    centre[2] + 0.01,
                ]
            })
            .collect()
    };
    let vehicle_path = entity(prefix, "world/vehicle");
    stream
        .log_static(
            format!("{vehicle_path}/body"),
            &rerun::Boxes3D::from_half_sizes([(0.4 * offset_m, 0.4 * offset_m, 0.03)])
                .with_colors([[90, 90, 100]])
                .with_fill_mode(rerun::FillMode::Solid),
        )
        .map_err(rerun_error)?;
    stream
        .log_static(
            format!("{vehicle_path}/arms"),
            &rerun::LineStrips3D::new([
                [rotor_centres[0], rotor_centres[1]],
                [rotor_centres[2], rotor_centres[3]],
            ])
            .with_colors([[60, 60, 60]])
            .with_radii([0.008]),
        )
        .map_err(rerun_error)?;
    for (direction, name, color) in [(1.0, "ccw", [40, 160, 255]), (-1.0, "cw", [255, 140, 30])] {
        let discs: Vec<Vec<[f32; 3]>> = rotor_centres
            .iter()
            .zip(SPIN_DIRECTION)
            .filter(|(_, spin)| *spin == direction)
            .map(|(centre, _)| circle(*centre))
            .collect();
        stream
            .log_static(
                format!("{vehicle_path}/rotors/{name}"),
                &rerun::LineStrips3D::new(discs)
                    .with_colors([color])
                    .with_radii([0.004]),
            )
            .map_err(rerun_error)?;
    }
    // Body +x (forward): the nose.
    stream
        .log_static(
            format!("{vehicle_path}/nose"),
            &rerun::Arrows3D::from_vectors([[1.5 * offset_m, 0.0, 0.0]])
                .with_colors([[220, 40, 40]]),
        )
        .map_err(rerun_error)?;
    // A drawn deck plate (3 m × 3 m), its top at the deck frame's origin
    // (the touchdown point).
    stream
        .log_static(
            entity(prefix, "world/deck/plate"),
            &rerun::Boxes3D::from_centers_and_half_sizes([(0.0, 0.0, -0.025)], [(1.5, 1.5, 0.025)])
                .with_colors([[120, 130, 120]])
                .with_fill_mode(rerun::FillMode::Solid),
        )
        .map_err(rerun_error)?;
    for (path, color, radius_m) in [
        ("world/trajectory/actual", [40, 200, 80], 0.01),
        ("world/trajectory/reference", [200, 200, 200], 0.006),
    ] {
        stream
            .log_static(
                entity(prefix, path),
                &rerun::LineStrips3D::update_fields()
                    .with_colors([color])
                    .with_radii([radius_m]),
            )
            .map_err(rerun_error)?;
    }
    stream
        .log_static(
            vehicle_path.as_str(),
            &rerun::Arrows3D::update_fields()
                .with_origins([WIND_ARROW_ORIGIN_BODY_M])
                .with_colors([[120, 180, 255]]),
        )
        .map_err(rerun_error)?;
    Ok(())
}

/// The recorder's thread: sends each batch as columns.
struct BatchSender {
    stream: rerun::RecordingStream,
    chunks: ChunkOutput,
    series_path: rerun::EntityPath,
    /// Each series' component and its values per row.
    series: Vec<(rerun::ComponentDescriptor, usize)>,
    vehicle_path: rerun::EntityPath,
    deck_path: rerun::EntityPath,
    actual_path: rerun::EntityPath,
    reference_path: rerun::EntityPath,
    trail: Trail,
    offsets: SharedOffsets,
    ticks_sent: u64,
}

/// One line strip of the trail, at the tick it was cut.
struct TrailStrip {
    tick: i64,
    sim_time_ns: i64,
    actual: Vec<[f32; 3]>,
    reference: Vec<[f32; 3]>,
}

/// The recent path, actual and reference, cut into a strip at every
/// [`TRAIL_EVERY_TICKS`]-th tick and at the end of the run: pure, and
/// independent of how the ticks were batched.
#[derive(Default)]
struct Trail {
    actual: std::collections::VecDeque<[f32; 3]>,
    reference: std::collections::VecDeque<[f32; 3]>,
    /// (tick, sim time ns) of the newest tick seen, and whether a strip was
    /// cut there.
    newest: Option<(i64, i64)>,
    cut_at_newest: bool,
}

impl Trail {
    const POINTS: usize = (TRAIL_WINDOW_TICKS / TRAJECTORY_EVERY_TICKS) as usize;

    /// Adds a tick; returns the strip cut at it, if it is a strip tick.
    fn push(
        &mut self,
        tick: i64,
        sim_time_ns: i64,
        actual: [f32; 3],
        reference: [f32; 3],
    ) -> Option<TrailStrip> {
        self.newest = Some((tick, sim_time_ns));
        self.cut_at_newest = false;
        if (tick as u64).is_multiple_of(TRAJECTORY_EVERY_TICKS) {
            if self.actual.len() == Self::POINTS {
                self.actual.pop_front();
                self.reference.pop_front();
            }
            self.actual.push_back(actual);
            self.reference.push_back(reference);
        }
        if (tick + 1).rem_euclid(TRAIL_EVERY_TICKS) == 0 {
            self.cut()
        } else {
            None
        }
    }

    /// The strip at the end of the run, unless one was cut at its last tick.
    fn last(&mut self) -> Option<TrailStrip> {
        if self.cut_at_newest { None } else { self.cut() }
    }

    fn cut(&mut self) -> Option<TrailStrip> {
        let (tick, sim_time_ns) = self.newest?;
        self.cut_at_newest = true;
        Some(TrailStrip {
            tick,
            sim_time_ns,
            actual: self.actual.iter().copied().collect(),
            reference: self.reference.iter().copied().collect(),
        })
    }
}

/// The `tick` and `sim_time` timelines of a batch's rows.
fn timelines(ticks: Vec<i64>, sim_time_ns: Vec<i64>) -> [rerun::TimeColumn; 2] {
    [
        rerun::TimeColumn::new(
            Some(true),
            rerun::Timeline::new_sequence("tick"),
            ticks.into(),
        ),
        rerun::TimeColumn::new(
            Some(true),
            rerun::Timeline::new_duration("sim_time"),
            sim_time_ns.into(),
        ),
    ]
}

/// Sends one entity's columns as a chunk: what `RecordingStream::
/// send_columns` does, less its per-row work. That sorts the rows by time
/// (ours come in tick order) and builds the row ids one by one through
/// Rerun's generic serializer; here they are written in one pass.
fn send_chunk(
    stream: &rerun::RecordingStream,
    output: &ChunkOutput,
    entity: &rerun::EntityPath,
    times: [rerun::TimeColumn; 2],
    columns: impl IntoIterator<Item = rerun::SerializedComponentColumn>,
) -> Result<(), RecorderError> {
    let id = ChunkId::new();
    let rows = times[0].num_rows();
    let timelines = times
        .into_iter()
        .map(|column| (*column.timeline().name(), column))
        .collect();
    let components = columns
        .into_iter()
        .map(|column| (column.descriptor, column.list_array))
        .collect();
    let chunk = Chunk::new(
        id,
        entity.clone(),
        Some(true),
        row_ids(id, rows),
        timelines,
        components,
    )
    .map_err(rerun_error)?;
    match output {
        ChunkOutput::Stream => stream.send_chunk(chunk),
        ChunkOutput::Files { store_id, files } => {
            let message =
                LogMsg::ArrowMsg(store_id.clone(), chunk.to_arrow_msg().map_err(rerun_error)?);
            for file in files {
                file.append(&message).map_err(RecorderError::Rerun)?;
            }
        }
    }
    Ok(())
}

/// Where a recorder's chunks go.
#[derive(Clone)]
enum ChunkOutput {
    /// Through the recording stream, to every sink (a viewer is among them).
    Stream,
    /// Straight into the session's `.rrd` files, from the recorder's thread
    /// ([`RrdAppender`]): every sink is a file.
    Files {
        store_id: rerun::StoreId,
        files: Vec<RrdAppender>,
    },
}

/// The row ids of a chunk of `rows` rows, as Rerun's own chunk builders
/// assign them (the successors of the chunk's id, so they are unique and
/// sorted), as their Arrow column: 16 big-endian bytes each.
fn row_ids(id: ChunkId, rows: usize) -> FixedSizeBinaryArray {
    // `(*id)`: the TUID's successor (in debug builds `ChunkId` has a
    // `next` of its own, returning a `ChunkId`).
    let first = RowId::from_tuid((*id).next());
    let mut bytes = Vec::with_capacity(rows * ROW_ID_BYTES);
    for row in 0..rows as u64 {
        bytes.extend_from_slice(&first.incremented_by(row).as_bytes());
    }
    FixedSizeBinaryArray::new(ROW_ID_BYTES as i32, Buffer::from_vec(bytes), None)
}

/// Bytes of a row id (a TUID).
const ROW_ID_BYTES: usize = 16;

/// List offsets of a batch's columns: one buffer per (rows, width), shared
/// by every column of that shape (Arrow buffers are reference-counted),
/// instead of one per column built from list lengths. A batch asks for a few
/// shapes (its rows, and the deck's rows when a deck is seen); the cache
/// keeps the last few.
#[derive(Default)]
struct SharedOffsets {
    shapes: Vec<((usize, usize), OffsetBuffer<i32>)>,
}

impl SharedOffsets {
    const SHAPES_KEPT: usize = 8;

    /// Offsets of `rows` lists of `width` values each.
    fn get(&mut self, rows: usize, width: usize) -> Result<OffsetBuffer<i32>, RecorderError> {
        if let Some((_, offsets)) = self
            .shapes
            .iter()
            .find(|(shape, _)| *shape == (rows, width))
        {
            return Ok(offsets.clone());
        }
        if i32::try_from(rows * width).is_err() {
            return Err(RecorderError::Rerun(format!(
                "a batch of {rows} rows of {width} values is too long for Arrow's i32 offsets"
            )));
        }
        let offsets: Vec<i32> = (0..=rows).map(|row| (row * width) as i32).collect();
        let offsets = OffsetBuffer::new(ScalarBuffer::from(offsets));
        if self.shapes.len() == Self::SHAPES_KEPT {
            self.shapes.remove(0);
        }
        self.shapes.push(((rows, width), offsets.clone()));
        Ok(offsets)
    }
}

/// A list column over `values` (as Rerun's own `partitioned` builds it:
/// nullable list items, no list nulls).
fn list_column(
    values: ArrayRef,
    offsets: OffsetBuffer<i32>,
    descriptor: rerun::ComponentDescriptor,
) -> Result<rerun::SerializedComponentColumn, RecorderError> {
    let field = Arc::new(Field::new_list_field(values.data_type().clone(), true));
    let list_array = ListArray::try_new(field, offsets, values, None).map_err(rerun_error)?;
    Ok(rerun::SerializedComponentColumn::new(
        list_array, descriptor,
    ))
}

/// A Scalars column of `width` values per row, from the values row after
/// row (no copy: the buffer becomes the Arrow array).
fn scalar_column(
    values: Vec<f32>,
    width: usize,
    descriptor: rerun::ComponentDescriptor,
    offsets: &mut SharedOffsets,
) -> Result<rerun::SerializedComponentColumn, RecorderError> {
    let rows = values.len() / width.max(1);
    list_column(
        Arc::new(Float32Array::from(values)),
        offsets.get(rows, width)?,
        descriptor,
    )
}

/// A column of one fixed-size f32 vector per row (component `C`: a
/// position, translation, quaternion…), from the vectors' values one after
/// another, without a copy. The Arrow type is the component's own, so the
/// viewer reads it exactly as if logged through the archetype builders.
fn vector_column<C: rerun::Loggable>(
    flat: Vec<f32>,
    descriptor: rerun::ComponentDescriptor,
    offsets: &mut SharedOffsets,
) -> Result<rerun::SerializedComponentColumn, RecorderError> {
    let DataType::FixedSizeList(field, size) = C::arrow_datatype() else {
        return Err(RecorderError::Rerun(format!(
            "{} is not a fixed-size vector",
            std::any::type_name::<C>()
        )));
    };
    let array = FixedSizeListArray::try_new(field, size, Arc::new(Float32Array::from(flat)), None)
        .map_err(rerun_error)?;
    let rows = array.len();
    list_column(Arc::new(array), offsets.get(rows, 1)?, descriptor)
}

/// A LineStrips3D strips column of one strip per row (what the archetype
/// builder's `columns_of_unit_batches` sends), built from the points in one
/// pass instead of point by point.
fn strips_column(
    strips: &[Vec<[f32; 3]>],
    offsets: &mut SharedOffsets,
) -> Result<rerun::SerializedComponentColumn, RecorderError> {
    let not_points =
        || RecorderError::Rerun("LineStrip3D is not a list of 3-vectors in this Rerun".to_string());
    let DataType::List(strip_field) =
        <rerun::components::LineStrip3D as rerun::Loggable>::arrow_datatype()
    else {
        return Err(not_points());
    };
    let DataType::FixedSizeList(point_field, 3) = strip_field.data_type() else {
        return Err(not_points());
    };
    let points: usize = strips.iter().map(Vec::len).sum();
    let mut flat: Vec<f32> = Vec::with_capacity(3 * points);
    let mut point_offsets = Vec::with_capacity(strips.len() + 1);
    point_offsets.push(0_i32);
    for strip in strips {
        flat.extend(strip.iter().flatten());
        let end = i32::try_from(flat.len() / 3).map_err(|_| {
            RecorderError::Rerun(format!(
                "{points} trail points overflow Arrow's i32 offsets"
            ))
        })?;
        point_offsets.push(end);
    }
    let points = FixedSizeListArray::try_new(
        point_field.clone(),
        3,
        Arc::new(Float32Array::from(flat)),
        None,
    )
    .map_err(rerun_error)?;
    let strips_array = ListArray::try_new(
        strip_field,
        OffsetBuffer::new(ScalarBuffer::from(point_offsets)),
        Arc::new(points),
        None,
    )
    .map_err(rerun_error)?;
    list_column(
        Arc::new(strips_array),
        offsets.get(strips.len(), 1)?,
        rerun::LineStrips3D::descriptor_strips(),
    )
}

/// Transform3D columns of a pose per row: translation (x y z) and rotation
/// (x y z w), flat. Both in every row: a Transform3D row resets the fields
/// it does not carry.
fn pose_columns(
    positions: Vec<f32>,
    rotations_xyzw: Vec<f32>,
    offsets: &mut SharedOffsets,
) -> Result<[rerun::SerializedComponentColumn; 2], RecorderError> {
    Ok([
        vector_column::<rerun::components::Translation3D>(
            positions,
            rerun::Transform3D::descriptor_translation(),
            offsets,
        )?,
        vector_column::<rerun::components::RotationQuat>(
            rotations_xyzw,
            rerun::Transform3D::descriptor_quaternion(),
            offsets,
        )?,
    ])
}

impl BatchSender {
    fn new(
        stream: rerun::RecordingStream,
        chunks: ChunkOutput,
        prefix: &str,
        timing: bool,
    ) -> Self {
        Self {
            stream,
            chunks,
            series_path: entity(prefix, SERIES_ENTITY).into(),
            series: series(timing)
                .map(|(name, names)| (series_descriptor(name), names.len()))
                .collect(),
            vehicle_path: entity(prefix, "world/vehicle").into(),
            deck_path: entity(prefix, "world/deck").into(),
            actual_path: entity(prefix, "world/trajectory/actual").into(),
            reference_path: entity(prefix, "world/trajectory/reference").into(),
            trail: Trail::default(),
            offsets: SharedOffsets::default(),
            ticks_sent: 0,
        }
    }

    fn run(mut self, batches: Receiver<TickColumns>) -> Result<u64, RecorderError> {
        while let Ok(batch) = batches.recv() {
            self.send(batch)?;
        }
        if let Some(strip) = self.trail.last() {
            self.send_trail(vec![strip])?;
        }
        Ok(self.ticks_sent)
    }

    fn send(&mut self, batch: TickColumns) -> Result<(), RecorderError> {
        if batch.is_empty() {
            return Ok(());
        }
        let rows = batch.len();
        let TickColumns {
            ticks,
            sim_time_ns,
            series,
            positions,
            rotations_xyzw,
            reference_positions,
            wind_arrows_body,
            deck,
            ..
        } = batch;
        let strips: Vec<TrailStrip> = ticks
            .iter()
            .zip(&sim_time_ns)
            .zip(positions.chunks_exact(3))
            .zip(&reference_positions)
            .filter_map(|(((tick, sim_time_ns), position), reference)| {
                self.trail.push(
                    *tick,
                    *sim_time_ns,
                    [position[0], position[1], position[2]],
                    *reference,
                )
            })
            .collect();
        // Each entity's chunk shares the batch's timeline buffers.
        let times = timelines(ticks, sim_time_ns);
        let columns = self
            .series
            .iter()
            .zip(series)
            .map(|((descriptor, width), values)| {
                scalar_column(values, *width, descriptor.clone(), &mut self.offsets)
            })
            .collect::<Result<Vec<_>, _>>()?;
        send_chunk(
            &self.stream,
            &self.chunks,
            &self.series_path,
            times.clone(),
            columns,
        )?;
        let [translations, rotations] = pose_columns(positions, rotations_xyzw, &mut self.offsets)?;
        let wind = vector_column::<rerun::components::Vector3D>(
            wind_arrows_body,
            rerun::Arrows3D::descriptor_vectors(),
            &mut self.offsets,
        )?;
        send_chunk(
            &self.stream,
            &self.chunks,
            &self.vehicle_path,
            times,
            [translations, rotations, wind],
        )?;
        if !deck.ticks.is_empty() {
            send_chunk(
                &self.stream,
                &self.chunks,
                &self.deck_path,
                timelines(deck.ticks, deck.sim_time_ns),
                pose_columns(deck.positions, deck.rotations_xyzw, &mut self.offsets)?,
            )?;
        }
        if !strips.is_empty() {
            self.send_trail(strips)?;
        }
        self.ticks_sent += rows as u64;
        Ok(())
    }

    /// The strips, one row each at the tick it was cut.
    fn send_trail(&mut self, strips: Vec<TrailStrip>) -> Result<(), RecorderError> {
        let times = timelines(
            strips.iter().map(|strip| strip.tick).collect(),
            strips.iter().map(|strip| strip.sim_time_ns).collect(),
        );
        let (actual, reference): (Vec<_>, Vec<_>) = strips
            .into_iter()
            .map(|strip| (strip.actual, strip.reference))
            .unzip();
        for (path, lines) in [
            (&self.actual_path, actual),
            (&self.reference_path, reference),
        ] {
            send_chunk(
                &self.stream,
                &self.chunks,
                path,
                times.clone(),
                [strips_column(&lines, &mut self.offsets)?],
            )?;
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn words(text: &str) -> Vec<String> {
        text.split_whitespace().map(str::to_string).collect()
    }

    fn parse(text: &str) -> Result<Vec<RerunSink>, String> {
        parse_sinks(&words(text))
    }

    #[test]
    fn sinks_parse_and_bad_values_name_what_is_allowed() {
        assert_eq!(parse("spawn"), Ok(vec![RerunSink::Spawn]));
        assert_eq!(
            parse("save out/run.rrd"),
            Ok(vec![RerunSink::Save(PathBuf::from("out/run.rrd"))])
        );
        assert_eq!(
            parse("connect"),
            Ok(vec![RerunSink::Connect(DEFAULT_CONNECT_URL.into())])
        );
        assert_eq!(
            parse("connect 10.0.0.2:9876"),
            Ok(vec![RerunSink::Connect(
                "rerun+http://10.0.0.2:9876/proxy".into()
            )])
        );
        assert_eq!(
            parse("connect rerun+http://127.0.0.1:9877/proxy"),
            Ok(vec![RerunSink::Connect(
                "rerun+http://127.0.0.1:9877/proxy".into()
            )])
        );
        // Several `--rerun` at once, as clap hands them over.
        assert_eq!(
            parse("connect spawn save a.rrd"),
            Ok(vec![
                RerunSink::Connect(DEFAULT_CONNECT_URL.into()),
                RerunSink::Spawn,
                RerunSink::Save(PathBuf::from("a.rrd")),
            ])
        );
        assert!(parse("save out/run.csv").is_err());
        assert!(parse("save").is_err());
        assert!(parse("save spawn").is_err());
        assert!(parse("connect http://127.0.0.1:9876").is_err());
        let error = parse("spawn scenarios/helix.toml").unwrap_err();
        assert!(error.contains("before --rerun"), "{error}");
        let error = parse("view").unwrap_err();
        assert!(
            error.contains("spawn, connect [ADDR] or save FILE.rrd"),
            "{error}"
        );
    }

    #[test]
    fn every_series_gets_one_value_per_tick() {
        for timing in [false, true] {
            let mut columns = TickColumns::new(timing, 2);
            let mut record = TickRecord::default();
            for tick in 0..5 {
                record.plant.stamp.tick = tick;
                record.plant.truth.position_world_m = [tick as f64, 2.0, 3.0];
                record.plant.truth.attitude_wxyz = [1.0, 0.0, 0.0, 0.0];
                record.disturbance.wind_world_m_s = [10.0, 0.0, -20.0];
                record.command.debug.position_ref_world_m = [4.0, 5.0, 6.0];
                record.esc.timing.execution_ns = 1500;
                columns.push(&record);
            }
            assert_eq!(columns.series.len(), series(timing).count());
            for (column, (path, names)) in columns.series.iter().zip(series(timing)) {
                assert_eq!(column.len(), 5 * names.len(), "{path}");
            }
            if timing {
                // µs; lateness, then execution, in process order: the ESC
                // bridge's execution is the last line.
                let timing = columns.series.last().unwrap();
                assert_eq!(&timing[..8], &[0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.5]);
            }
            // Each tick's pose lands in its own columns, in tick order (the
            // batch grew past its reserved 2 ticks).
            assert_eq!(columns.positions.len(), 5 * 3);
            assert_eq!(&columns.positions[12..], &[4.0, 2.0, 3.0]);
            assert_eq!(columns.rotations_xyzw.len(), 5 * 4);
            assert_eq!(&columns.rotations_xyzw[..4], &[0.0, 0.0, 0.0, 1.0]);
            assert_eq!(columns.reference_positions, vec![[4.0, 5.0, 6.0]; 5]);
            // Level attitude: the body frame is the world's.
            assert_eq!(&columns.wind_arrows_body[12..], &[1.0, 0.0, -2.0]);
            assert!(columns.deck.ticks.is_empty(), "no deck, no deck rows");
            let batch = columns.take();
            assert_eq!(batch.len(), 5);
            assert!(columns.is_empty());
            assert_eq!(columns.series.len(), series(timing).count());
            assert!(columns.series.iter().all(Vec::is_empty));
        }
    }

    #[test]
    fn direct_columns_match_the_builders_and_series_are_lists_per_row() {
        // The recorder builds its Arrow columns itself (no per-value
        // conversion): the pose columns must be what the archetype builders
        // would have sent.
        let positions = [[1.0_f32, 2.0, 3.0], [4.0, 5.0, 6.0]];
        let quaternions = [[0.0_f32, 0.0, 0.0, 1.0], [0.5, 0.5, 0.5, 0.5]];
        let built = rerun::Transform3D::update_fields()
            .with_many_translation(positions)
            .with_many_quaternion(quaternions.map(rerun::Quaternion::from_xyzw))
            .columns_of_unit_batches()
            .unwrap()
            .collect::<Vec<_>>();
        let mut offsets = SharedOffsets::default();
        let direct = pose_columns(positions.concat(), quaternions.concat(), &mut offsets).unwrap();
        for column in &direct {
            let twin = built
                .iter()
                .find(|other| other.descriptor == column.descriptor)
                .unwrap();
            assert_eq!(
                twin.list_array, column.list_array,
                "{:?}",
                column.descriptor
            );
        }
        // A series column: one list of `width` values per row, under the
        // series' own component.
        let values = vec![0.1_f32, 0.2, 0.3, 0.4, 0.5, 0.6];
        let direct =
            scalar_column(values.clone(), 3, series_descriptor("eso_z1"), &mut offsets).unwrap();
        assert_eq!(direct.descriptor.component.as_str(), "quadrig:eso_z1");
        assert_eq!(series_component("eso_z1"), "quadrig:eso_z1");
        assert_eq!(direct.list_array.len(), 2);
        assert_eq!(direct.list_array.value_offsets(), &[0, 3, 6]);
        let built = rerun::SerializedComponentBatch::new(
            Arc::new(Float32Array::from(values.clone())),
            series_descriptor("eso_z1"),
        )
        .partitioned(std::iter::repeat_n(3, 2))
        .unwrap();
        assert_eq!(built.list_array, direct.list_array, "as Rerun builds it");
        // The offsets are shared by shape, across the batch's columns.
        let again = offsets.get(2, 3).unwrap();
        assert_eq!(again.as_ref(), direct.list_array.value_offsets());
        assert_eq!(offsets.get(5, 3).unwrap().as_ref(), &[0, 3, 6, 9, 12, 15]);
        assert_eq!(offsets.get(2, 3).unwrap().as_ref(), &[0, 3, 6]);
        let flat = direct.list_array.values();
        let flat = flat.as_any().downcast_ref::<Float32Array>().unwrap();
        assert_eq!(flat.values().as_ref(), values.as_slice());
    }

    #[test]
    fn the_strips_column_is_what_the_line_strip_builder_sends() {
        let strips = vec![
            vec![[1.0_f32, 2.0, 3.0], [4.0, 5.0, 6.0], [7.0, 8.0, 9.0]],
            vec![],
            vec![[0.5, 0.25, 0.125]],
        ];
        let built = rerun::LineStrips3D::update_fields()
            .with_strips(strips.clone())
            .columns_of_unit_batches()
            .unwrap()
            .collect::<Vec<_>>();
        let direct = strips_column(&strips, &mut SharedOffsets::default()).unwrap();
        assert_eq!(built.len(), 1);
        assert_eq!(built[0].descriptor, direct.descriptor);
        assert_eq!(built[0].list_array, direct.list_array);
    }

    #[test]
    fn row_ids_are_the_chunk_ids_successors_as_rerun_writes_them() {
        let id = ChunkId::new();
        let direct = row_ids(id, 1000);
        let successors: Vec<RowId> =
            std::iter::successors(Some(RowId::from_tuid((*id).next())), |row_id| {
                Some(row_id.next())
            })
            .take(1000)
            .collect();
        assert_eq!(direct, RowId::arrow_from_slice(&successors));
        assert_eq!(RowId::slice_from_arrow(&direct), successors.as_slice());
        assert_eq!(row_ids(id, 0).len(), 0);
        // A chunk built from them is sorted and valid.
        let times = timelines(vec![0, 1, 2], vec![0, 1_000_000, 2_000_000]);
        let column = scalar_column(
            vec![0.0; 6],
            2,
            series_descriptor("attitude_roll"),
            &mut SharedOffsets::default(),
        )
        .unwrap();
        let chunk = Chunk::new(
            id,
            "series".into(),
            None,
            row_ids(id, 3),
            times
                .into_iter()
                .map(|column| (*column.timeline().name(), column))
                .collect(),
            [(column.descriptor, column.list_array)]
                .into_iter()
                .collect(),
        )
        .unwrap();
        assert!(chunk.is_row_ids_sorted(), "computed from the ids (None)");
        assert_eq!(chunk.num_rows(), 3);
    }

    #[test]
    fn the_trail_is_bounded_and_cut_once_a_second_and_at_the_end() {
        let mut trail = Trail::default();
        assert!(trail.last().is_none(), "nothing seen, nothing to send");
        let mut cut = Vec::new();
        for tick in 0..95_500i64 {
            if let Some(strip) = trail.push(tick, tick * 1_000_000, [tick as f32; 3], [0.0; 3]) {
                assert!(strip.actual.len() <= Trail::POINTS);
                assert_eq!(strip.actual.len(), strip.reference.len());
                cut.push(strip.tick);
            }
        }
        assert_eq!(trail.actual.len(), Trail::POINTS);
        assert_eq!(trail.actual.back(), Some(&[95_480.0; 3]), "newest kept");
        assert_eq!(cut.first(), Some(&999));
        assert_eq!(cut.len(), 95);
        assert!(
            cut.windows(2).all(|pair| pair[1] - pair[0] == 1000),
            "{cut:?}"
        );
        // The run ends 500 ticks after the last strip: one more, once.
        let last = trail.last().unwrap();
        assert_eq!((last.tick, last.sim_time_ns), (95_499, 95_499_000_000));
        assert!(trail.last().is_none());
        // A run that ends on a strip tick gets no second strip there.
        let mut trail = Trail::default();
        for tick in 0..2000 {
            trail.push(tick, tick, [0.0; 3], [0.0; 3]);
        }
        assert!(trail.last().is_none());
    }

    #[test]
    fn the_wind_in_the_body_frame_is_turned_back_by_the_vehicles_rotation() {
        // Yawed +90°: body x points along world y, so world +x is body −y.
        let half = std::f64::consts::FRAC_PI_4;
        let yawed = [half.cos(), 0.0, 0.0, half.sin()];
        let body = world_to_body(yawed, [1.0, 0.0, 0.0]);
        for (got, want) in body.iter().zip([0.0, -1.0, 0.0]) {
            assert!((got - want).abs() < 1e-12, "{body:?}");
        }
        // Any attitude: R(q) (Rᵀ(q) v) = v, and the length is kept.
        let norm = (0.9_f64 * 0.9 + 0.1 * 0.1 + 0.3 * 0.3 + 0.2 * 0.2).sqrt();
        let attitude = [0.9, 0.1, -0.3, 0.2].map(|value| value / norm);
        let wind = [3.0, -4.0, 1.5];
        let body = world_to_body(attitude, wind);
        let [w, x, y, z] = attitude;
        let back = world_to_body([w, -x, -y, -z], body);
        for (got, want) in back.iter().zip(wind) {
            assert!((got - want).abs() < 1e-12, "{back:?}");
        }
        let length = |v: [f64; 3]| v.iter().map(|value| value * value).sum::<f64>().sqrt();
        assert!((length(body) - length(wind)).abs() < 1e-12);
    }

    #[test]
    fn deck_rotation_is_a_unit_quaternion_that_matches_roll_then_pitch() {
        let [x, y, z, w] = deck_rotation_xyzw(0.1, -0.05);
        let norm = (x * x + y * y + z * z + w * w).sqrt();
        assert!((norm - 1.0).abs() < 1e-6, "{norm}");
        // Pure roll and pure pitch rotate about x and y.
        let [x, y, z, _] = deck_rotation_xyzw(0.2, 0.0);
        assert!(x > 0.0 && y == 0.0 && z == 0.0);
        let [x, y, z, _] = deck_rotation_xyzw(0.0, 0.2);
        assert!(x == 0.0 && y > 0.0 && z == 0.0);
    }
}
