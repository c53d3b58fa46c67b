//! Typed messages, independent of their wire encoding (ROS 2 CDR or Foxglove protobuf).
//! Large byte blobs borrow from the message buffer (`&'a [u8]`): decoding copies no pixels or points.

use glam::{DQuat, DVec3};
use humanoidpano::Isometry3;
use serde::{Deserialize, Serialize};

/// `std_msgs/Header` without the ROS 1 seq: stamp in ns since the epoch and frame.
#[derive(Clone, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct Header {
    pub stamp_ns: u64,
    pub frame_id: String,
}

/// `sensor_msgs/msg/CompressedImage` and `foxglove.CompressedImage`.
#[derive(Clone, Debug, PartialEq)]
pub struct CompressedImage<'a> {
    pub header: Header,
    /// "jpeg", "png", or ROS's "rgb8; jpeg compressed bgr8" style strings.
    pub format: String,
    pub data: &'a [u8],
}

/// `sensor_msgs/msg/Image` and `foxglove.RawImage`.
#[derive(Clone, Debug, PartialEq)]
pub struct Image<'a> {
    pub header: Header,
    pub height: u32,
    pub width: u32,
    /// rgb8, bgr8, rgba8, bgra8, mono8, mono16, 16UC1, 32FC1 (as in `sensor_msgs/image_encodings.hpp`).
    pub encoding: String,
    pub is_bigendian: bool,
    /// Bytes per row, at least `width * bytes_per_pixel`.
    pub step: u32,
    pub data: &'a [u8],
}

impl<'a> Image<'a> {
    /// A little-endian image of `width x height` pixels in `encoding`, `step` bytes per row.
    pub fn new(header: Header, encoding: &str, width: u32, height: u32, step: u32, data: &'a [u8]) -> Self {
        Image { header, height, width, encoding: encoding.to_owned(), is_bigendian: false, step, data }
    }
}

/// Datatype of a point field (the `sensor_msgs/PointField` constants, plus 64-bit ints from
/// `foxglove.PackedElementField`).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub enum FieldType {
    I8,
    U8,
    I16,
    U16,
    I32,
    U32,
    F32,
    F64,
    I64,
    U64,
}

impl FieldType {
    /// Every field type, in declaration order.
    pub const ALL: [FieldType; 10] = [
        FieldType::I8,
        FieldType::U8,
        FieldType::I16,
        FieldType::U16,
        FieldType::I32,
        FieldType::U32,
        FieldType::F32,
        FieldType::F64,
        FieldType::I64,
        FieldType::U64,
    ];

    pub fn size(self) -> u32 {
        match self {
            FieldType::I8 | FieldType::U8 => 1,
            FieldType::I16 | FieldType::U16 => 2,
            FieldType::I32 | FieldType::U32 | FieldType::F32 => 4,
            FieldType::F64 | FieldType::I64 | FieldType::U64 => 8,
        }
    }
}

/// `sensor_msgs/msg/PointField` (`count` elements of `datatype` at `offset`).
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct PointField {
    pub name: String,
    pub offset: u32,
    pub datatype: FieldType,
    pub count: u32,
}

/// `sensor_msgs/msg/PointCloud2`; `foxglove.PointCloud` decodes to this too (height 1, its pose folded
/// into `pose` and its `point_stride` as `point_step`).
#[derive(Clone, Debug, PartialEq)]
pub struct PointCloud2<'a> {
    pub header: Header,
    pub height: u32,
    pub width: u32,
    pub fields: Vec<PointField>,
    pub is_bigendian: bool,
    pub point_step: u32,
    pub row_step: u32,
    pub data: &'a [u8],
    pub is_dense: bool,
    /// `foxglove.PointCloud.pose` (frame_from_points); identity for ROS clouds.
    pub pose: Isometry3,
}

/// `sensor_msgs/msg/RegionOfInterest`.
#[derive(Clone, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct RegionOfInterest {
    pub x_offset: u32,
    pub y_offset: u32,
    pub height: u32,
    pub width: u32,
    pub do_rectify: bool,
}

/// `sensor_msgs/msg/CameraInfo`.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct CameraInfo {
    pub header: Header,
    pub height: u32,
    pub width: u32,
    pub distortion_model: String,
    pub d: Vec<f64>,
    pub k: [f64; 9],
    pub r: [f64; 9],
    pub p: [f64; 12],
    pub binning_x: u32,
    pub binning_y: u32,
    pub roi: RegionOfInterest,
}

/// One `geometry_msgs/TransformStamped`: `parent_from_child` at `header.stamp_ns`
/// (`header.frame_id` = parent).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct TransformStamped {
    pub header: Header,
    pub child_frame_id: String,
    pub parent_from_child: Isometry3,
}

impl TransformStamped {
    pub fn new(stamp_ns: u64, parent: &str, child: &str, translation: DVec3, rotation: DQuat) -> Self {
        Self {
            header: Header { stamp_ns, frame_id: parent.to_owned() },
            child_frame_id: child.to_owned(),
            parent_from_child: Isometry3::new(rotation, translation),
        }
    }
}

/// `tf2_msgs/msg/TFMessage`, `foxglove.FrameTransform` (one) and `foxglove.FrameTransforms`.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct TfMessage {
    pub transforms: Vec<TransformStamped>,
}

/// `livox_ros_driver2/msg/CustomPoint`.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct LivoxPoint {
    /// ns after the message's `timebase`.
    pub offset_time: u32,
    pub x: f32,
    pub y: f32,
    pub z: f32,
    pub reflectivity: u8,
    pub tag: u8,
    pub line: u8,
}

/// `livox_ros_driver2/msg/CustomMsg`.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct LivoxCustomMsg {
    pub header: Header,
    /// Absolute time of the first point, ns.
    pub timebase: u64,
    pub point_num: u32,
    pub lidar_id: u8,
    pub rsvd: [u8; 3],
    pub points: Vec<LivoxPoint>,
}

/// `humanoidpano_msgs/msg/BevMap` (`recording/msg/BevMap.msg`): a BEV semantic map, ground truth or
/// prediction. Per-cell arrays are row-major, row 0 first, `rows * cols` long (or empty where allowed).
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct BevMap {
    /// Stamp of the panorama frame; `frame_id` is the parent of `parent_from_bev` (e.g. `odom`), may be empty.
    pub header: Header,
    /// Frame of the grid itself, normally `bev`.
    pub map_frame_id: String,
    /// Pose of the map frame's origin in `header.frame_id`, when known.
    pub parent_from_bev: Option<Isometry3>,
    pub rows: u32,
    pub cols: u32,
    pub resolution_m: f32,
    /// Class ids (conventions.md), `rows * cols`.
    pub labels: Vec<u8>,
    /// 1 where the cell got at least one depth point, `rows * cols`; empty means every cell is observed.
    pub observed: Vec<u8>,
    /// Maximum z in the map frame per cell, metres (NaN where unobserved); may be empty.
    pub heights: Vec<f32>,
    /// Maximum softmax probability per cell of a prediction; empty when absent (ground truth).
    pub confidence: Vec<f32>,
}

impl BevMap {
    /// Number of cells, `rows * cols`.
    pub fn cell_count(&self) -> usize {
        self.rows as usize * self.cols as usize
    }

    /// Index of cell (row, col) in the per-cell arrays, `None` outside the grid.
    pub fn index(&self, row: u32, col: u32) -> Option<usize> {
        (row < self.rows && col < self.cols).then(|| row as usize * self.cols as usize + col as usize)
    }

    /// Whether cell `index` was observed (an empty mask means all cells were).
    pub fn is_observed(&self, index: usize) -> bool {
        self.observed.is_empty() || self.observed.get(index).is_some_and(|&m| m != 0)
    }

    /// The cell whose square holds the point (x, y) of the map frame, m (conventions.md's grid).
    pub fn cell_of(&self, x: f64, y: f64) -> Option<(u32, u32)> {
        let res = self.resolution_m as f64;
        if !(res > 0.0) {
            return None;
        }
        let r = (self.rows as f64 / 2.0 - x / res).floor();
        let c = (self.cols as f64 / 2.0 - y / res).floor();
        ((0.0..self.rows as f64).contains(&r) && (0.0..self.cols as f64).contains(&c))
            .then_some((r as u32, c as u32))
    }

    /// The centre (x, y) of cell (row, col) in the map frame, m.
    pub fn cell_centre(&self, row: u32, col: u32) -> (f64, f64) {
        let res = self.resolution_m as f64;
        ((self.rows as f64 / 2.0 - row as f64 - 0.5) * res, (self.cols as f64 / 2.0 - col as f64 - 0.5) * res)
    }

    /// This map's labels and observed mask on the grid of `target` (nearest: each target cell takes the
    /// cell under its centre), for comparing a ground truth with a prediction on another grid, as
    /// `hpano eval` scores. Target cells outside this map, or over its unobserved cells, are unobserved.
    /// Heights and confidences are dropped. `None` when either resolution is not positive.
    pub fn resampled_onto(&self, target: &BevMap) -> Option<BevMap> {
        if !(self.resolution_m > 0.0 && target.resolution_m > 0.0) {
            return None;
        }
        let n = target.cell_count();
        let (mut labels, mut observed) = (vec![0u8; n], vec![0u8; n]);
        for r in 0..target.rows {
            for c in 0..target.cols {
                let (x, y) = target.cell_centre(r, c);
                let Some(k) = self.cell_of(x, y).and_then(|(sr, sc)| self.index(sr, sc)) else { continue };
                if let Some(&label) = self.labels.get(k) {
                    let out = r as usize * target.cols as usize + c as usize;
                    labels[out] = label;
                    observed[out] = self.is_observed(k) as u8;
                }
            }
        }
        Some(BevMap {
            header: self.header.clone(),
            map_frame_id: self.map_frame_id.clone(),
            parent_from_bev: self.parent_from_bev,
            rows: target.rows,
            cols: target.cols,
            resolution_m: target.resolution_m,
            labels,
            observed,
            heights: Vec::new(),
            confidence: Vec::new(),
        })
    }
}

/// `humanoidpano_msgs/msg/SdaQuery`: the model's trace of one query (one type for the model and the message).
pub use humanoidpano::model::trace::SdaQueryTrace as SdaQuery;

/// `humanoidpano_msgs/msg/SdaTrace` (`recording/msg/SdaTrace.msg`): the model's attention trace of one frame
/// (`humanoidpano::model::trace`), stamped with the panorama frame's header; `header.frame_id` is the frame
/// of `point_bev_m` (normally `bev`). The CDR codec is `ros2`'s.
pub type SdaTrace = humanoidpano::model::trace::SdaTrace<Header>;

#[cfg(test)]
mod tests {
    use super::*;

    fn map(rows: u32, cols: u32, resolution_m: f32, labels: Vec<u8>, observed: Vec<u8>) -> BevMap {
        BevMap { rows, cols, resolution_m, labels, observed, ..Default::default() }
    }

    #[test]
    fn cell_centres_round_trip_through_cell_of() {
        let m = map(4, 6, 0.25, vec![0; 24], vec![]);
        for r in 0..4 {
            for c in 0..6 {
                let (x, y) = m.cell_centre(r, c);
                assert_eq!(m.cell_of(x, y), Some((r, c)));
            }
        }
        // Row 0 is forward (+x), column 0 is left (+y).
        assert_eq!(m.cell_centre(0, 0), (0.375, 0.625));
        assert_eq!(m.cell_of(0.6, 0.0), None);
    }

    #[test]
    fn a_fine_map_resampled_onto_a_coarse_grid_takes_the_cell_under_each_centre() {
        // 4x4 at 0.5 m onto 2x2 at 1 m: each coarse centre (+-0.5, +-0.5) lies on a fine-cell corner and
        // floor picks the fine cell towards -x/-y (rows 1 and 3, columns 1 and 3).
        let fine: Vec<u8> = (0..16).collect();
        let mut observed = vec![1u8; 16];
        observed[15] = 0;
        let out = map(4, 4, 0.5, fine, observed).resampled_onto(&map(2, 2, 1.0, vec![0; 4], vec![])).unwrap();
        assert_eq!((out.rows, out.cols, out.resolution_m), (2, 2, 1.0));
        assert_eq!(out.labels, vec![5, 7, 13, 15]);
        assert_eq!(out.observed, vec![1, 1, 1, 0]);
        // A target larger than the source: the outside is unobserved.
        let wide = map(2, 2, 0.5, vec![3; 4], vec![]).resampled_onto(&map(4, 4, 0.5, vec![0; 16], vec![]));
        let wide = wide.unwrap();
        assert_eq!(wide.observed.iter().filter(|&&o| o == 1).count(), 4);
        assert_eq!(wide.labels[5], 3);
        assert!(map(2, 2, 0.0, vec![0; 4], vec![]).resampled_onto(&wide).is_none());
    }
}
