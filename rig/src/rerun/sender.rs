//! The recorder's thread: each batch from the queue becomes one chunk per
//! entity (the series, the vehicle, the deck, the trail's strips) on the
//! `tick` and `sim_time` timelines, sent through the recording stream or,
//! with only `save` sinks, encoded straight into the `.rrd` files. It runs
//! at the recording's priority, beside the control loop.

use std::sync::mpsc::Receiver;

use rerun::log::{Chunk, ChunkId, LogMsg};

use super::arrow_columns::{
    SharedOffsets, pose_columns, row_ids, scalar_column, strips_column, timelines, vector_column,
};
use super::columns::TickColumns;
use super::entity;
use super::error::RecorderError;
use super::series::{SERIES_ENTITY, series, series_descriptor};
use super::session::ChunkOutput;
use super::trail::{Trail, TrailStrip};

/// The recorder's thread: sends each batch as columns.
pub(super) struct BatchSender {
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
    )?;
    match output {
        ChunkOutput::Stream => stream.send_chunk(chunk),
        ChunkOutput::Files { store_id, files } => {
            let message = LogMsg::ArrowMsg(store_id.clone(), chunk.to_arrow_msg()?);
            for file in files {
                file.append(&message)?;
            }
        }
    }
    Ok(())
}

impl BatchSender {
    pub(super) fn new(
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

    pub(super) fn run(mut self, batches: Receiver<TickColumns>) -> Result<u64, RecorderError> {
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
