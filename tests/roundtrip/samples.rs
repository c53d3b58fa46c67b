//! The sample message of every type and the helpers that write one to an MCAP and read it back both
//! ways (typed and generic). Must not assert behaviour itself: the tests are in `messages` and `writer`.

use anyhow::{Context as _, Result, ensure};
use glam::{DQuat, DVec3, Vec3};
use humanoidpano::Isometry3;
use recording::msgs::decode::{Decoded, decode_generic, decode_message};
use recording::msgs::generic::{FieldTree, Value};
use recording::msgs::ros2::Ros2Message;
use recording::msgs::types::{
    BevMap, CameraInfo, CompressedImage, FieldType, Header, Image, LivoxCustomMsg, LivoxPoint, PointCloud2,
    PointField, RegionOfInterest, SdaQuery, SdaTrace, TfMessage, TransformStamped,
};
use recording::pointcloud::{LIVOX_LAYOUT, livox_point_bytes};
use recording::writer::RecordingWriter;
use std::path::Path;

pub(super) fn header(stamp_ns: u64, frame: &str) -> Header {
    Header { stamp_ns, frame_id: frame.into() }
}

pub(super) fn compressed_image(data: &[u8]) -> CompressedImage<'_> {
    CompressedImage { header: header(1_700_000_000_000_000_001, "pano"), format: "jpeg".into(), data }
}

pub(super) fn image(data: &[u8]) -> Image<'_> {
    Image {
        header: header(1_700_000_000_500_000_000, "pano"),
        height: 2,
        width: 3,
        encoding: "rgb8".into(),
        is_bigendian: false,
        step: 9,
        data,
    }
}

pub(super) fn field(name: &str, offset: u32, datatype: FieldType) -> PointField {
    PointField { name: name.into(), offset, datatype, count: 1 }
}

/// A cloud of `points` (x, y, z, intensity) in one of several layouts.
#[derive(Clone, Copy, Debug)]
pub(super) enum Layout {
    /// livox_ros_driver2: x y z intensity f32, tag u8 @16, line u8 @17, timestamp f64 @18, step 26.
    Livox,
    /// PCL PointXYZI: x y z f32 + 4 pad, intensity f32 @16, step 32.
    PaddedXyzi,
    /// x y z float64, step 24 (no intensity).
    Float64,
    /// x y z intensity f32, big-endian data.
    BigEndian,
    /// Organized 2 rows, step 16, each row padded by 8 bytes.
    RowPadding,
}

/// A cloud's geometry and its packed bytes, as one of the [`Layout`]s lays them out.
pub(super) struct CloudBytes {
    pub fields: Vec<PointField>,
    pub height: u32,
    pub width: u32,
    pub point_step: u32,
    pub row_step: u32,
    pub is_bigendian: bool,
    pub data: Vec<u8>,
}

/// Packs `points` (x, y, z, intensity) in `layout`.
pub(super) fn cloud_bytes(layout: Layout, points: &[[f32; 4]]) -> CloudBytes {
    let cloud = |fields, height, width, point_step, row_step, is_bigendian, data| CloudBytes {
        fields,
        height,
        width,
        point_step,
        row_step,
        is_bigendian,
        data,
    };
    use FieldType::{F32, F64};
    let xyzi =
        || vec![field("x", 0, F32), field("y", 4, F32), field("z", 8, F32), field("intensity", 12, F32)];
    let n = points.len() as u32;
    let mut data = Vec::new();
    match layout {
        Layout::Livox => {
            for (i, p) in points.iter().enumerate() {
                let position = Vec3::new(p[0], p[1], p[2]);
                let timestamp_ns = 1.7e18 + i as f64 * 1e4;
                data.extend_from_slice(&livox_point_bytes(position, p[3], 0x10, i as u8 % 4, timestamp_ns));
            }
            let step = LIVOX_LAYOUT.point_step;
            cloud(LIVOX_LAYOUT.point_fields(), 1, n, step, step * n, false, data)
        }
        Layout::PaddedXyzi => {
            let fields =
                vec![field("x", 0, F32), field("y", 4, F32), field("z", 8, F32), field("intensity", 16, F32)];
            for p in points {
                p[..3].iter().for_each(|v| data.extend_from_slice(&v.to_le_bytes()));
                data.extend_from_slice(&[0; 4]);
                data.extend_from_slice(&p[3].to_le_bytes());
                data.extend_from_slice(&[0; 12]);
            }
            cloud(fields, 1, n, 32, 32 * n, false, data)
        }
        Layout::Float64 => {
            let fields = vec![field("x", 0, F64), field("y", 8, F64), field("z", 16, F64)];
            for p in points {
                p[..3].iter().for_each(|&v| data.extend_from_slice(&f64::from(v).to_le_bytes()));
            }
            cloud(fields, 1, n, 24, 24 * n, false, data)
        }
        Layout::BigEndian => {
            for p in points {
                p.iter().for_each(|v| data.extend_from_slice(&v.to_be_bytes()));
            }
            cloud(xyzi(), 1, n, 16, 16 * n, true, data)
        }
        Layout::RowPadding => {
            assert!(n.is_multiple_of(2));
            let width = n / 2;
            for row in points.chunks(width as usize) {
                for p in row {
                    p.iter().for_each(|v| data.extend_from_slice(&v.to_le_bytes()));
                }
                data.extend_from_slice(&[0xEE; 8]);
            }
            cloud(xyzi(), 2, width, 16, 16 * width + 8, false, data)
        }
    }
}

pub(super) const POINTS: [[f32; 4]; 4] =
    [[1.0, 2.0, 3.0, 10.0], [-1.5, 0.25, 0.0, 20.0], [4.0, -4.0, 0.5, 30.0], [0.0, 0.0, -1.0, 0.0]];

pub(super) fn point_cloud(layout: Layout, data: &[u8]) -> PointCloud2<'_> {
    let shape = cloud_bytes(layout, &POINTS);
    PointCloud2 {
        header: header(1_700_000_000_100_000_000, "livox_frame"),
        height: shape.height,
        width: shape.width,
        fields: shape.fields,
        is_bigendian: shape.is_bigendian,
        point_step: shape.point_step,
        row_step: shape.row_step,
        data,
        is_dense: true,
        pose: Isometry3::IDENTITY,
    }
}

/// Reads field `name` of point (row, col) as f64, as any layout-aware consumer would.
pub(super) fn read_point_field(cloud: &PointCloud2<'_>, row: u32, col: u32, name: &str) -> Option<f64> {
    let f = cloud.fields.iter().find(|f| f.name == name)?;
    let at = (row * cloud.row_step + col * cloud.point_step + f.offset) as usize;
    let bytes = cloud.data.get(at..at + f.datatype.size() as usize)?;
    Some(match (f.datatype, cloud.is_bigendian) {
        (FieldType::F32, false) => f32::from_le_bytes(bytes.try_into().ok()?).into(),
        (FieldType::F32, true) => f32::from_be_bytes(bytes.try_into().ok()?).into(),
        (FieldType::F64, false) => f64::from_le_bytes(bytes.try_into().ok()?),
        (FieldType::F64, true) => f64::from_be_bytes(bytes.try_into().ok()?),
        _ => return None,
    })
}

pub(super) fn camera_info() -> CameraInfo {
    CameraInfo {
        header: header(1_700_000_000_000_000_000, "pano_optical"),
        height: 1440,
        width: 2880,
        distortion_model: "equidistant".into(),
        d: vec![0.1, -0.02, 0.003, 0.0],
        k: [700.0, 0.0, 1440.0, 0.0, 700.0, 720.0, 0.0, 0.0, 1.0],
        r: [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0],
        p: [700.0, 0.0, 1440.0, 0.0, 0.0, 700.0, 720.0, 0.0, 0.0, 0.0, 1.0, 0.0],
        binning_x: 1,
        binning_y: 2,
        roi: RegionOfInterest { x_offset: 3, y_offset: 4, height: 5, width: 6, do_rectify: true },
    }
}

pub(super) fn tf_message() -> TfMessage {
    let rotation = DQuat::from_xyzw(0.0, 0.0, 0.6, 0.8);
    TfMessage {
        transforms: vec![
            TransformStamped::new(
                1_000,
                "base_link",
                "livox_frame",
                DVec3::new(0.1, 0.0, 0.3),
                DQuat::IDENTITY,
            ),
            TransformStamped {
                header: header(2_000, "pano"),
                child_frame_id: "livox_frame".into(),
                parent_from_child: Isometry3 { rotation, translation: DVec3::new(-0.05, 0.02, -0.2) },
            },
        ],
    }
}

pub(super) fn livox_custom() -> LivoxCustomMsg {
    LivoxCustomMsg {
        header: header(1_700_000_000_000_000_000, "livox_frame"),
        timebase: 1_700_000_000_000_000_000,
        point_num: 3,
        lidar_id: 1,
        rsvd: [0, 7, 0],
        points: (0..3)
            .map(|i| LivoxPoint {
                offset_time: i * 1000,
                x: i as f32,
                y: -(i as f32) * 0.5,
                z: 0.25,
                reflectivity: 100 + i as u8,
                tag: 0x10,
                line: i as u8,
            })
            .collect(),
    }
}

pub(super) fn bev_map(with_origin: bool, confidence: bool) -> BevMap {
    let (rows, cols) = (3u32, 4u32);
    let cells = (rows * cols) as usize;
    BevMap {
        header: header(1_700_000_000_000_000_000, if with_origin { "odom" } else { "" }),
        map_frame_id: "bev".into(),
        parent_from_bev: with_origin
            .then(|| Isometry3::from_yaw_pitch_roll(0.5, 0.0, 0.0, DVec3::new(1.0, 2.0, 0.0))),
        rows,
        cols,
        resolution_m: 0.02,
        labels: (0..cells).map(|i| (i % 21) as u8).collect(),
        observed: (0..cells).map(|i| u8::from(i % 3 != 0)).collect(),
        heights: (0..cells).map(|i| i as f32 * 0.1 - 0.5).collect(),
        confidence: if confidence { (0..cells).map(|i| 0.5 + i as f32 / 48.0).collect() } else { vec![] },
    }
}

pub(super) fn sda_trace() -> SdaTrace {
    let (heads, points) = (4u32, 2u32);
    let samples = (heads * points) as usize;
    SdaTrace {
        header: header(1_700_000_000_000_000_000, "bev"),
        model: "humanoidpano-tiny".into(),
        num_layers: 2,
        num_heads: heads,
        num_points: points,
        feature_width: 64,
        feature_height: 32,
        queries: (0..3)
            .map(|q| SdaQuery {
                layer: q % 2,
                row: 10 + q,
                col: 20 - q,
                point_bev_m: [1.0 + q as f32, -0.5, 0.2],
                phi_rad: -0.46,
                theta_rad: 1.4,
                dphi_rad: 0.01 * q as f32,
                dtheta_rad: -0.02,
                ref_u_px: 40.5,
                ref_v_px: 15.25,
                sample_u_px: (0..samples).map(|s| 40.0 + s as f32).collect(),
                sample_v_px: (0..samples).map(|s| 15.0 - s as f32 * 0.5).collect(),
                weights: (0..samples).map(|s| (s % 2) as f32 * 0.25 + 0.25).collect(),
            })
            .collect(),
    }
}

// ---------------------------------------------------------------------------------------------------------
// Helpers

/// Writes `msg` on `topic` into a fresh MCAP and returns its bytes.
pub(super) fn write_one<M: Ros2Message>(dir: &Path, topic: &str, msg: &M) -> Result<Vec<u8>> {
    let path = dir.join(format!("{}.mcap", topic.trim_start_matches('/').replace('/', "_")));
    let mut writer = RecordingWriter::create(&path)?;
    writer.write(topic, msg, 42)?;
    let final_path = writer.finish()?;
    ensure!(final_path == path);
    Ok(std::fs::read(&path)?)
}

/// Checks the file's header, summary and single message, and returns the message decoded both ways.
pub(super) fn read_back<'a>(
    bytes: &[u8],
    topic: &str,
    schema_name: &str,
    schema_text: &str,
    storage: &'a mut Vec<u8>,
) -> Result<(Decoded<'a>, FieldTree)> {
    let Some(Ok(mcap::records::Record::Header(file_header))) = mcap::read::LinearReader::new(bytes)?.next()
    else {
        anyhow::bail!("no header record");
    };
    ensure!(file_header.profile == "ros2", "profile {:?}", file_header.profile);
    ensure!(file_header.library.starts_with("hpano-recording/"));

    let summary = mcap::Summary::read(bytes)?.context("no summary")?;
    ensure!(summary.channels.len() == 1 && summary.schemas.len() == 1);
    let channel = summary.channels.values().next().unwrap();
    ensure!(channel.topic == topic && channel.message_encoding == "cdr");
    let schema = channel.schema.as_ref().context("channel without schema")?;
    ensure!(schema.name == schema_name && schema.encoding == "ros2msg");
    ensure!(schema.data.as_ref() == schema_text.as_bytes());
    ensure!(summary.stats.as_ref().map(|s| s.message_count) == Some(1));
    ensure!(!summary.chunk_indexes.is_empty());
    ensure!(summary.chunk_indexes.iter().all(|c| c.compression == "zstd"), "chunks are zstd");

    let messages: Vec<mcap::Message<'static>> = mcap::MessageStream::new(bytes)?.collect::<Result<_, _>>()?;
    ensure!(messages.len() == 1);
    let message = &messages[0];
    ensure!(message.log_time == 42 && message.publish_time == 42);
    *storage = message.data.to_vec();
    let storage: &'a [u8] = storage;
    let schema_name = schema.name.clone();
    let schema_data = schema.data.to_vec();
    let generic = decode_generic(&schema_name, "ros2msg", &schema_data, "cdr", storage)?;
    let typed = decode_message(&schema_name, "ros2msg", &schema_data, "cdr", storage)?;
    Ok((typed, generic))
}

pub(super) fn num(tree: &FieldTree, path: &str) -> f64 {
    tree.get(path)
        .and_then(Value::as_f64)
        .unwrap_or_else(|| panic!("{path} missing or not a number:\n{tree}"))
}

pub(super) fn text<'t>(tree: &'t FieldTree, path: &str) -> &'t str {
    tree.get(path).and_then(Value::as_str).unwrap_or_else(|| panic!("{path} missing or not a string"))
}

pub(super) fn bytes_len(tree: &FieldTree, path: &str) -> usize {
    match tree.get(path) {
        Some(Value::Bytes(summary)) => summary.len,
        other => panic!("{path}: {other:?}"),
    }
}

pub(super) fn array_len(tree: &FieldTree, path: &str) -> usize {
    match tree.get(path) {
        Some(Value::Array(array)) => array.len,
        other => panic!("{path}: {other:?}"),
    }
}

pub(super) fn check_header(tree: &FieldTree, h: &Header) {
    assert_eq!(num(tree, "header.stamp.sec"), (h.stamp_ns / 1_000_000_000) as f64);
    assert_eq!(num(tree, "header.stamp.nanosec"), (h.stamp_ns % 1_000_000_000) as f64);
    assert_eq!(text(tree, "header.frame_id"), h.frame_id);
}

/// Every cut of a message decodes to an error, never a panic.
pub(super) fn assert_truncations_fail(schema_name: &str, data: &[u8]) {
    for cut in 0..data.len() {
        let result = decode_message(schema_name, "ros2msg", &[], "cdr", &data[..cut]);
        assert!(result.is_err(), "{schema_name}: prefix of {cut}/{} bytes decoded", data.len());
    }
}
