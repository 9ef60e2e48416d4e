//! The Arrow arrays of a batch's chunks, built the way Rerun's own
//! builders build them (the tests compare them) but from the batch's
//! buffers in one pass: the value buffers become the arrays without a copy,
//! list offsets are shared by every column of a shape, and the row ids are
//! written in one pass instead of through Rerun's generic serializer.

use std::sync::Arc;

use rerun::external::arrow::array::{
    Array as _, ArrayRef, FixedSizeBinaryArray, FixedSizeListArray, Float32Array, ListArray,
};
use rerun::external::arrow::buffer::{Buffer, OffsetBuffer, ScalarBuffer};
use rerun::external::arrow::datatypes::{DataType, Field};
use rerun::log::{ChunkId, RowId};

use super::error::RecorderError;

/// The `tick` and `sim_time` timelines of a batch's rows.
pub(super) fn timelines(ticks: Vec<i64>, sim_time_ns: Vec<i64>) -> [rerun::TimeColumn; 2] {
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

/// The row ids of a chunk of `rows` rows, as Rerun's own chunk builders
/// assign them (the successors of the chunk's id, so they are unique and
/// sorted), as their Arrow column: 16 big-endian bytes each.
pub(super) fn row_ids(id: ChunkId, rows: usize) -> FixedSizeBinaryArray {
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
pub(super) struct SharedOffsets {
    shapes: Vec<((usize, usize), OffsetBuffer<i32>)>,
}

impl SharedOffsets {
    const SHAPES_KEPT: usize = 8;

    /// Offsets of `rows` lists of `width` values each.
    pub(super) fn get(
        &mut self,
        rows: usize,
        width: usize,
    ) -> Result<OffsetBuffer<i32>, RecorderError> {
        if let Some((_, offsets)) = self
            .shapes
            .iter()
            .find(|(shape, _)| *shape == (rows, width))
        {
            return Ok(offsets.clone());
        }
        if i32::try_from(rows * width).is_err() {
            return Err(RecorderError::BatchTooLong { rows, width });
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
pub(super) fn list_column(
    values: ArrayRef,
    offsets: OffsetBuffer<i32>,
    descriptor: rerun::ComponentDescriptor,
) -> Result<rerun::SerializedComponentColumn, RecorderError> {
    let field = Arc::new(Field::new_list_field(values.data_type().clone(), true));
    let list_array = ListArray::try_new(field, offsets, values, None)?;
    Ok(rerun::SerializedComponentColumn::new(
        list_array, descriptor,
    ))
}

/// A Scalars column of `width` values per row, from the values row after
/// row (no copy: the buffer becomes the Arrow array).
pub(super) fn scalar_column(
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
pub(super) fn vector_column<C: rerun::Loggable>(
    flat: Vec<f32>,
    descriptor: rerun::ComponentDescriptor,
    offsets: &mut SharedOffsets,
) -> Result<rerun::SerializedComponentColumn, RecorderError> {
    let DataType::FixedSizeList(field, size) = C::arrow_datatype() else {
        return Err(RecorderError::NotAVector {
            component: std::any::type_name::<C>(),
        });
    };
    let array = FixedSizeListArray::try_new(field, size, Arc::new(Float32Array::from(flat)), None)?;
    let rows = array.len();
    list_column(Arc::new(array), offsets.get(rows, 1)?, descriptor)
}

/// A LineStrips3D strips column of one strip per row (what the archetype
/// builder's `columns_of_unit_batches` sends), built from the points in one
/// pass instead of point by point.
pub(super) fn strips_column(
    strips: &[Vec<[f32; 3]>],
    offsets: &mut SharedOffsets,
) -> Result<rerun::SerializedComponentColumn, RecorderError> {
    let DataType::List(strip_field) =
        <rerun::components::LineStrip3D as rerun::Loggable>::arrow_datatype()
    else {
        return Err(RecorderError::StripsNotPoints);
    };
    let DataType::FixedSizeList(point_field, 3) = strip_field.data_type() else {
        return Err(RecorderError::StripsNotPoints);
    };
    let points: usize = strips.iter().map(Vec::len).sum();
    let mut flat: Vec<f32> = Vec::with_capacity(3 * points);
    let mut point_offsets = Vec::with_capacity(strips.len() + 1);
    point_offsets.push(0_i32);
    for strip in strips {
        flat.extend(strip.iter().flatten());
        let end =
            i32::try_from(flat.len() / 3).map_err(|_| RecorderError::TrailTooLong { points })?;
        point_offsets.push(end);
    }
    let points = FixedSizeListArray::try_new(
        point_field.clone(),
        3,
        Arc::new(Float32Array::from(flat)),
        None,
    )?;
    let strips_array = ListArray::try_new(
        strip_field,
        OffsetBuffer::new(ScalarBuffer::from(point_offsets)),
        Arc::new(points),
        None,
    )?;
    list_column(
        Arc::new(strips_array),
        offsets.get(strips.len(), 1)?,
        rerun::LineStrips3D::descriptor_strips(),
    )
}

/// Transform3D columns of a pose per row: translation (x y z) and rotation
/// (x y z w), flat. Both in every row: a Transform3D row resets the fields
/// it does not carry.
pub(super) fn pose_columns(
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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rerun::series::{series_component, series_descriptor};
    use rerun::log::Chunk;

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
}
