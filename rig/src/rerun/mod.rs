//! Streaming a run to Rerun: `--rerun spawn | connect [ADDR] | save FILE.rrd`.
//!
//! Three layers:
//! - [`TickColumns`], pure: appends each
//!   [`TickRecord`](crate::sim::TickRecord) to the columns Rerun
//!   is sent (one `Vec<f32>` per scalar series, flat `f32` buffers for the
//!   poses), reserved for the whole batch, because Rerun copes badly with
//!   1 kHz row-by-row logging. The columns become the Arrow arrays without
//!   a copy.
//! - [`RerunRecorder`], one per run: batches the run's ticks (10 000 in
//!   lockstep, or 0.1 s of wall time; 100 in realtime) and hands each batch
//!   over a bounded queue to its own thread, which builds one chunk per
//!   entity on the `tick` and `sim_time` timelines. With only `save` sinks
//!   that thread also encodes the chunks into the files itself
//!   (`rrd_file::RrdAppender`); with a viewer among the sinks they go
//!   through the recording stream. Every recording thread runs at nice 19
//!   (`resources::lower_own_priority`). The Rerun SDK and our file writes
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
//!
//! One file per job:
//! - `sinks.rs` — what `--rerun` asks for ([`parse_sinks`]) and setting it
//!   up: the viewer `spawn` starts, the folders and files of `save`, the
//!   gRPC sinks;
//! - `session.rs` — [`RerunSession`]: the recording stream over the sinks,
//!   and where the recorders' chunks go (the stream, or the files directly);
//! - `blueprint.rs` — the default layout ([`blueprint()`]);
//! - `series.rs` — the scalar series and their component names (what the
//!   columns, the scene's legend, the blueprint and the tests agree on);
//! - `columns.rs` — [`TickColumns`], the loop's side of a batch;
//! - `recorder.rs` — [`RerunRecorder`]: batching, the queue and
//!   [`Delivery`], the run's [`RecordSummary`];
//! - `sender.rs` — the recorder's thread: a batch becomes one chunk per
//!   entity, sent to the stream or appended to the files;
//! - `arrow_columns.rs` — the Arrow arrays of those chunks, built from the
//!   batch's buffers without a copy;
//! - `trail.rs` — the trajectory strips, cut independently of batching;
//! - `scene.rs` — the static scene logged once per recorder;
//! - `rrd_file.rs` and `direct_file.rs` — our `.rrd` writer for `save`, and
//!   the `O_DIRECT` file under it;
//! - `resources.rs` — how recording shares the machine with the rig: the
//!   recording threads' priority and the heap setting for its buffers;
//! - `error.rs` — [`RecorderError`].

mod arrow_columns;
mod blueprint;
mod columns;
mod direct_file;
mod error;
mod recorder;
mod resources;
mod rrd_file;
mod scene;
mod sender;
mod series;
mod session;
mod sinks;
mod trail;

pub use blueprint::blueprint;
pub use columns::{DeckColumns, TickColumns, WIND_ARROW_M_PER_M_S};
pub use error::RecorderError;
pub use recorder::{Delivery, RecordSummary, RerunRecorder};
pub use resources::keep_large_buffers_in_heap;
pub use rrd_file::RrdError;
pub use series::{
    SERIES, SERIES_ARCHETYPE, SERIES_ENTITY, TIMING_SERIES, series, series_component,
    series_names_component,
};
pub use session::RerunSession;
pub use sinks::{DEFAULT_CONNECT_URL, RerunSink, SinkError, parse_sinks};
pub use trail::{TRAIL_EVERY_TICKS, TRAIL_WINDOW_TICKS, TRAJECTORY_EVERY_TICKS};

/// `prefix/path`, or `path` without a prefix.
fn entity(prefix: &str, path: &str) -> String {
    if prefix.is_empty() {
        path.to_string()
    } else {
        format!("{prefix}/{path}")
    }
}
