//! The recorder, the control loop's side of recording one run: it adds each
//! tick to a batch ([`TickColumns`]), cuts the batch when it is full or old,
//! and hands it over a bounded queue to its own thread (`sender.rs`). The
//! Rerun SDK and our file writes block (they never drop) when a sink is
//! slow, so the queue decides what the run feels: [`Delivery`] waits in
//! lockstep, drops and counts in realtime.

use std::sync::mpsc::{SyncSender, TrySendError, sync_channel};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use plant_proc::VehicleParams;

use crate::sim::TickRecord;

use super::columns::TickColumns;
use super::error::RecorderError;
use super::resources::lower_own_priority;
use super::scene::log_static_scene;
use super::sender::BatchSender;
use super::session::{ChunkOutput, FLUSH_TIMEOUT, RerunSession};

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
    /// Ticks the recorder's thread passed to the session.
    pub ticks_sent: u64,
    /// Ticks dropped because the queue was full ([`Delivery::DropWhenFull`]).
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
    /// messages carry per-tick process timing ([`TIMING_SERIES`](super::TIMING_SERIES)).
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
            stream.flush_with_timeout(FLUSH_TIMEOUT)?;
        } else {
            // The static scene is logged as rows, which Rerun's batcher
            // holds until its next tick, while the per-tick chunks pass
            // straight through: without this flush the names and geometry
            // could follow every tick on the wire, and a viewer stopped
            // before it wrote its last messages would have the data
            // without them. The flush orders them first; it does not wait.
            stream.flush_async()?;
        }
        let (sender, receiver) = sync_channel(delivery.queue_batches());
        let worker = BatchSender::new(stream, session.chunks.clone(), prefix, timing);
        let worker = std::thread::Builder::new()
            .name("rerun-recorder".into())
            .spawn(move || {
                lower_own_priority();
                worker.run(receiver)
            })
            .map_err(RecorderError::StartThread)?;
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
            return Err(RecorderError::AlreadyFinished);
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
                .unwrap_or(RecorderError::StoppedWithoutError))
        }
    }

    fn join(&mut self) -> Result<u64, RecorderError> {
        self.sender = None;
        match self.worker.take() {
            Some(worker) => worker.join().map_err(|_| RecorderError::Panicked)?,
            None => Err(RecorderError::AlreadyFinished),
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
