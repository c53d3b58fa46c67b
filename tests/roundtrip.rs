//! Round trips of every message type through our ROS 2 MCAP writer, the `mcap` crate's reader and
//! `decode_message` / `decode_generic`; writer atomicity, determinism, metadata and copy-and-add.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use anyhow::{Context as _, Result, ensure};
use glam::{DQuat, DVec3};
use humanoidpano::Isometry3;
use recording::Error;
use recording::msgs::decode::{Decoded, decode_generic, decode_message};
use recording::msgs::generic::{FieldTree, Value};
use recording::msgs::ros2::{self, Ros2Message};
use recording::msgs::types::{
    BevMap, CameraInfo, CompressedImage, FieldType, Header, Image, LivoxCustomMsg, LivoxPoint, PointCloud2,
    PointField, RegionOfInterest, SdaQuery, SdaTrace, TfMessage, TransformStamped,
};
use recording::writer::{RecordingWriter, WriterOptions, copy_and_add};

// ---------------------------------------------------------------------------------------------------------
// Sample messages

fn header(stamp_ns: u64, frame: &str) -> Header {
    Header { stamp_ns, frame_id: frame.into() }
}

fn compressed_image(data: &[u8]) -> CompressedImage<'_> {
    CompressedImage { header: header(1_700_000_000_000_000_001, "pano"), format: "jpeg".into(), data }
}

fn image(data: &[u8]) -> Image<'_> {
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

fn field(name: &str, offset: u32, datatype: FieldType) -> PointField {
    PointField { name: name.into(), offset, datatype, count: 1 }
}

/// A cloud of `points` (x, y, z, intensity) in one of several layouts.
#[derive(Clone, Copy, Debug)]
enum Layout {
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

fn cloud_bytes(layout: Layout, points: &[[f32; 4]]) -> (Vec<PointField>, u32, u32, u32, u32, bool, Vec<u8>) {
    use FieldType::{F32, F64, U8};
    let xyzi =
        || vec![field("x", 0, F32), field("y", 4, F32), field("z", 8, F32), field("intensity", 12, F32)];
    let n = points.len() as u32;
    let mut data = Vec::new();
    match layout {
        Layout::Livox => {
            let mut fields = xyzi();
            fields.extend([field("tag", 16, U8), field("line", 17, U8), field("timestamp", 18, F64)]);
            for (i, p) in points.iter().enumerate() {
                p.iter().for_each(|v| data.extend_from_slice(&v.to_le_bytes()));
                data.extend_from_slice(&[0x10, i as u8 % 4]);
                data.extend_from_slice(&(1.7e18 + i as f64 * 1e4).to_le_bytes());
            }
            (fields, 1, n, 26, 26 * n, false, data)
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
            (fields, 1, n, 32, 32 * n, false, data)
        }
        Layout::Float64 => {
            let fields = vec![field("x", 0, F64), field("y", 8, F64), field("z", 16, F64)];
            for p in points {
                p[..3].iter().for_each(|&v| data.extend_from_slice(&f64::from(v).to_le_bytes()));
            }
            (fields, 1, n, 24, 24 * n, false, data)
        }
        Layout::BigEndian => {
            for p in points {
                p.iter().for_each(|v| data.extend_from_slice(&v.to_be_bytes()));
            }
            (xyzi(), 1, n, 16, 16 * n, true, data)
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
            (xyzi(), 2, width, 16, 16 * width + 8, false, data)
        }
    }
}

const POINTS: [[f32; 4]; 4] =
    [[1.0, 2.0, 3.0, 10.0], [-1.5, 0.25, 0.0, 20.0], [4.0, -4.0, 0.5, 30.0], [0.0, 0.0, -1.0, 0.0]];

fn point_cloud(layout: Layout, data: &[u8]) -> PointCloud2<'_> {
    let (fields, height, width, point_step, row_step, is_bigendian, _) = cloud_bytes(layout, &POINTS);
    PointCloud2 {
        header: header(1_700_000_000_100_000_000, "livox_frame"),
        height,
        width,
        fields,
        is_bigendian,
        point_step,
        row_step,
        data,
        is_dense: true,
        pose: Isometry3::IDENTITY,
    }
}

/// Reads field `name` of point (row, col) as f64, as any layout-aware consumer would.
fn read_point_field(cloud: &PointCloud2<'_>, row: u32, col: u32, name: &str) -> Option<f64> {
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

fn camera_info() -> CameraInfo {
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

fn tf_message() -> TfMessage {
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

fn livox_custom() -> LivoxCustomMsg {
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

fn bev_map(with_origin: bool, confidence: bool) -> BevMap {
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

fn sda_trace() -> SdaTrace {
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
fn write_one<M: Ros2Message>(dir: &Path, topic: &str, msg: &M) -> Result<Vec<u8>> {
    let path = dir.join(format!("{}.mcap", topic.trim_start_matches('/').replace('/', "_")));
    let mut writer = RecordingWriter::create(&path)?;
    writer.write(topic, msg, 42)?;
    let final_path = writer.finish()?;
    ensure!(final_path == path);
    Ok(std::fs::read(&path)?)
}

/// Checks the file's header, summary and single message, and returns the message decoded both ways.
fn read_back<'a>(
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

fn num(tree: &FieldTree, path: &str) -> f64 {
    tree.get(path)
        .and_then(Value::as_f64)
        .unwrap_or_else(|| panic!("{path} missing or not a number:\n{tree}"))
}

fn text<'t>(tree: &'t FieldTree, path: &str) -> &'t str {
    tree.get(path).and_then(Value::as_str).unwrap_or_else(|| panic!("{path} missing or not a string"))
}

fn bytes_len(tree: &FieldTree, path: &str) -> usize {
    match tree.get(path) {
        Some(Value::Bytes(summary)) => summary.len,
        other => panic!("{path}: {other:?}"),
    }
}

fn array_len(tree: &FieldTree, path: &str) -> usize {
    match tree.get(path) {
        Some(Value::Array(array)) => array.len,
        other => panic!("{path}: {other:?}"),
    }
}

fn check_header(tree: &FieldTree, h: &Header) {
    assert_eq!(num(tree, "header.stamp.sec"), (h.stamp_ns / 1_000_000_000) as f64);
    assert_eq!(num(tree, "header.stamp.nanosec"), (h.stamp_ns % 1_000_000_000) as f64);
    assert_eq!(text(tree, "header.frame_id"), h.frame_id);
}

/// Every cut of a message decodes to an error, never a panic.
fn assert_truncations_fail(schema_name: &str, data: &[u8]) {
    for cut in 0..data.len() {
        let result = decode_message(schema_name, "ros2msg", &[], "cdr", &data[..cut]);
        assert!(result.is_err(), "{schema_name}: prefix of {cut}/{} bytes decoded", data.len());
    }
}

// ---------------------------------------------------------------------------------------------------------
// Per-type round trips

#[test]
fn compressed_image_round_trip() -> Result<()> {
    let dir = tempfile::tempdir()?;
    let jpeg: Vec<u8> = (0..5000).map(|i| (i * 7) as u8).collect();
    let msg = compressed_image(&jpeg);
    let written = write_one(dir.path(), "/pano/image/compressed", &msg)?;
    let mut storage = Vec::new();
    let (typed, tree) = read_back(
        &written,
        "/pano/image/compressed",
        CompressedImage::SCHEMA_NAME,
        CompressedImage::schema_text(),
        &mut storage,
    )?;
    assert_eq!(typed, Decoded::CompressedImage(msg.clone()));
    check_header(&tree, &msg.header);
    assert_eq!(text(&tree, "format"), "jpeg");
    assert_eq!(bytes_len(&tree, "data"), 5000);
    assert_truncations_fail(CompressedImage::SCHEMA_NAME, &ros2::encode(&msg)?);
    Ok(())
}

#[test]
fn image_round_trip() -> Result<()> {
    let dir = tempfile::tempdir()?;
    let pixels: Vec<u8> = (0..18).collect();
    let msg = image(&pixels);
    let written = write_one(dir.path(), "/pano/image", &msg)?;
    let mut storage = Vec::new();
    let (typed, tree) =
        read_back(&written, "/pano/image", Image::SCHEMA_NAME, Image::schema_text(), &mut storage)?;
    assert_eq!(typed, Decoded::Image(msg.clone()));
    check_header(&tree, &msg.header);
    assert_eq!(num(&tree, "height"), 2.0);
    assert_eq!(num(&tree, "width"), 3.0);
    assert_eq!(num(&tree, "step"), 9.0);
    assert_eq!(num(&tree, "is_bigendian"), 0.0);
    assert_eq!(text(&tree, "encoding"), "rgb8");
    assert_eq!(
        tree.get("data"),
        Some(&Value::Bytes(recording::msgs::generic::ByteSummary { len: 18, head: pixels.clone() }))
    );
    // The short type name is accepted too.
    let encoded = ros2::encode(&msg)?;
    assert_eq!(decode_message("sensor_msgs/Image", "", &[], "cdr", &encoded)?, typed);
    assert_truncations_fail(Image::SCHEMA_NAME, &ros2::encode(&msg)?);
    Ok(())
}

#[test]
fn point_cloud2_round_trip_in_every_layout() -> Result<()> {
    let dir = tempfile::tempdir()?;
    for layout in [Layout::Livox, Layout::PaddedXyzi, Layout::Float64, Layout::BigEndian, Layout::RowPadding]
    {
        let (.., data) = cloud_bytes(layout, &POINTS);
        let msg = point_cloud(layout, &data);
        let written = write_one(dir.path(), &format!("/cloud/{layout:?}"), &msg)?;
        let mut storage = Vec::new();
        let (typed, tree) = read_back(
            &written,
            &format!("/cloud/{layout:?}"),
            PointCloud2::SCHEMA_NAME,
            PointCloud2::schema_text(),
            &mut storage,
        )?;
        let Decoded::PointCloud2(cloud) = &typed else { panic!("{layout:?}: {typed:?}") };
        assert_eq!(cloud, &msg, "{layout:?}");
        // The decoded blob still reads back as the original points.
        for (i, p) in POINTS.iter().enumerate() {
            let (row, col) = (i as u32 / cloud.width, i as u32 % cloud.width);
            for (axis, name) in ["x", "y", "z"].iter().enumerate() {
                assert_eq!(
                    read_point_field(cloud, row, col, name),
                    Some(f64::from(p[axis])),
                    "{layout:?} {i}"
                );
            }
        }
        check_header(&tree, &msg.header);
        assert_eq!(num(&tree, "point_step"), f64::from(msg.point_step));
        assert_eq!(num(&tree, "row_step"), f64::from(msg.row_step));
        assert_eq!(num(&tree, "is_bigendian"), f64::from(u8::from(msg.is_bigendian)));
        assert_eq!(array_len(&tree, "fields"), msg.fields.len());
        for (i, f) in msg.fields.iter().enumerate() {
            assert_eq!(text(&tree, &format!("fields[{i}].name")), f.name);
            assert_eq!(num(&tree, &format!("fields[{i}].offset")), f64::from(f.offset));
            let ros_type = ros2::field_type_to_ros(f.datatype).unwrap();
            assert_eq!(num(&tree, &format!("fields[{i}].datatype")), f64::from(ros_type));
        }
        assert_eq!(bytes_len(&tree, "data"), data.len());
        assert_truncations_fail(PointCloud2::SCHEMA_NAME, &ros2::encode(&msg)?);
    }
    Ok(())
}

#[test]
fn camera_info_round_trip() -> Result<()> {
    let dir = tempfile::tempdir()?;
    let msg = camera_info();
    let written = write_one(dir.path(), "/pano/camera_info", &msg)?;
    let mut storage = Vec::new();
    let (typed, tree) = read_back(
        &written,
        "/pano/camera_info",
        CameraInfo::SCHEMA_NAME,
        CameraInfo::schema_text(),
        &mut storage,
    )?;
    assert_eq!(typed, Decoded::CameraInfo(msg.clone()));
    check_header(&tree, &msg.header);
    assert_eq!(text(&tree, "distortion_model"), "equidistant");
    for (i, v) in msg.d.iter().enumerate() {
        assert_eq!(num(&tree, &format!("d[{i}]")), *v);
    }
    for (i, v) in msg.k.iter().enumerate() {
        assert_eq!(num(&tree, &format!("k[{i}]")), *v);
    }
    assert_eq!(num(&tree, "p[2]"), 1440.0);
    assert_eq!(num(&tree, "binning_y"), 2.0);
    assert_eq!(num(&tree, "roi.width"), 6.0);
    assert_eq!(tree.get("roi.do_rectify"), Some(&Value::Bool(true)));
    assert_truncations_fail(CameraInfo::SCHEMA_NAME, &ros2::encode(&msg)?);
    Ok(())
}

#[test]
fn tf_message_round_trip() -> Result<()> {
    let dir = tempfile::tempdir()?;
    let msg = tf_message();
    let written = write_one(dir.path(), "/tf_static", &msg)?;
    let mut storage = Vec::new();
    let (typed, tree) =
        read_back(&written, "/tf_static", TfMessage::SCHEMA_NAME, TfMessage::schema_text(), &mut storage)?;
    assert_eq!(typed, Decoded::Tf(msg.clone()));
    for (i, t) in msg.transforms.iter().enumerate() {
        let at = |p: &str| format!("transforms[{i}].{p}");
        assert_eq!(text(&tree, &at("header.frame_id")), t.header.frame_id);
        assert_eq!(text(&tree, &at("child_frame_id")), t.child_frame_id);
        assert_eq!(num(&tree, &at("header.stamp.nanosec")), t.header.stamp_ns as f64);
        let tr = t.parent_from_child.translation;
        let q = t.parent_from_child.rotation;
        assert_eq!(num(&tree, &at("transform.translation.x")), tr.x);
        assert_eq!(num(&tree, &at("transform.translation.z")), tr.z);
        assert_eq!(num(&tree, &at("transform.rotation.z")), q.z);
        assert_eq!(num(&tree, &at("transform.rotation.w")), q.w);
    }
    assert_truncations_fail(TfMessage::SCHEMA_NAME, &ros2::encode(&msg)?);
    Ok(())
}

#[test]
fn livox_custom_round_trip() -> Result<()> {
    let dir = tempfile::tempdir()?;
    let msg = livox_custom();
    let written = write_one(dir.path(), "/livox/lidar", &msg)?;
    let mut storage = Vec::new();
    let (typed, tree) = read_back(
        &written,
        "/livox/lidar",
        LivoxCustomMsg::SCHEMA_NAME,
        LivoxCustomMsg::schema_text(),
        &mut storage,
    )?;
    assert_eq!(typed, Decoded::LivoxCustom(msg.clone()));
    check_header(&tree, &msg.header);
    assert_eq!(num(&tree, "timebase"), msg.timebase as f64);
    assert_eq!(num(&tree, "lidar_id"), 1.0);
    assert_eq!(bytes_len(&tree, "rsvd"), 3);
    assert_eq!(array_len(&tree, "points"), 3);
    for (i, p) in msg.points.iter().enumerate() {
        let at = |f: &str| format!("points[{i}].{f}");
        assert_eq!(num(&tree, &at("offset_time")), f64::from(p.offset_time));
        assert_eq!(num(&tree, &at("x")), f64::from(p.x));
        assert_eq!(num(&tree, &at("y")), f64::from(p.y));
        assert_eq!(num(&tree, &at("reflectivity")), f64::from(p.reflectivity));
        assert_eq!(num(&tree, &at("line")), f64::from(p.line));
    }
    assert_truncations_fail(LivoxCustomMsg::SCHEMA_NAME, &ros2::encode(&msg)?);
    Ok(())
}

#[test]
fn bev_map_round_trip() -> Result<()> {
    let dir = tempfile::tempdir()?;
    for (with_origin, confidence) in [(true, true), (false, false)] {
        let msg = bev_map(with_origin, confidence);
        let topic = if confidence { "/humanoidpano/bev/pred" } else { "/humanoidpano/bev/gt" };
        let written = write_one(dir.path(), topic, &msg)?;
        let mut storage = Vec::new();
        let (typed, tree) =
            read_back(&written, topic, BevMap::SCHEMA_NAME, BevMap::schema_text(), &mut storage)?;
        assert_eq!(typed, Decoded::BevMap(msg.clone()));
        check_header(&tree, &msg.header);
        assert_eq!(text(&tree, "map_frame_id"), "bev");
        assert_eq!(tree.get("has_origin"), Some(&Value::Bool(with_origin)));
        if let Some(pose) = msg.parent_from_bev {
            assert_eq!(num(&tree, "origin.position.y"), pose.translation.y);
            assert_eq!(num(&tree, "origin.orientation.z"), pose.rotation.z);
        }
        assert_eq!(num(&tree, "rows"), 3.0);
        assert_eq!(num(&tree, "cols"), 4.0);
        assert_eq!(num(&tree, "resolution_m"), f64::from(0.02f32));
        assert_eq!(bytes_len(&tree, "labels"), 12);
        let Some(Value::Bytes(labels)) = tree.get("labels") else { unreachable!() };
        assert_eq!(labels.head, msg.labels);
        for (i, h) in msg.heights.iter().enumerate() {
            assert_eq!(num(&tree, &format!("heights[{i}]")), f64::from(*h));
        }
        assert_eq!(array_len(&tree, "confidence"), msg.confidence.len());
        assert_truncations_fail(BevMap::SCHEMA_NAME, &ros2::encode(&msg)?);
    }
    Ok(())
}

#[test]
fn sda_trace_round_trip() -> Result<()> {
    let dir = tempfile::tempdir()?;
    let msg = sda_trace();
    let written = write_one(dir.path(), "/humanoidpano/sda", &msg)?;
    let mut storage = Vec::new();
    let (typed, tree) = read_back(
        &written,
        "/humanoidpano/sda",
        SdaTrace::SCHEMA_NAME,
        SdaTrace::schema_text(),
        &mut storage,
    )?;
    assert_eq!(typed, Decoded::SdaTrace(msg.clone()));
    check_header(&tree, &msg.header);
    assert_eq!(text(&tree, "model"), msg.model);
    assert_eq!(num(&tree, "num_heads"), 4.0);
    assert_eq!(num(&tree, "feature_height"), 32.0);
    for (i, q) in msg.queries.iter().enumerate() {
        let at = |f: &str| format!("queries[{i}].{f}");
        assert_eq!(num(&tree, &at("layer")), f64::from(q.layer));
        assert_eq!(num(&tree, &at("col")), f64::from(q.col));
        assert_eq!(num(&tree, &at("point_bev_m[0]")), f64::from(q.point_bev_m[0]));
        assert_eq!(num(&tree, &at("dphi_rad")), f64::from(q.dphi_rad));
        assert_eq!(num(&tree, &at("ref_v_px")), f64::from(q.ref_v_px));
        for s in 0..q.weights.len() {
            assert_eq!(num(&tree, &at(&format!("sample_u_px[{s}]"))), f64::from(q.sample_u_px[s]));
            assert_eq!(num(&tree, &at(&format!("weights[{s}]"))), f64::from(q.weights[s]));
        }
    }
    // A query whose sample arrays disagree with num_heads * num_points is rejected both ways.
    let mut bad = msg.clone();
    bad.queries[1].weights.pop();
    assert!(matches!(ros2::encode(&bad), Err(Error::InvalidValue { .. })));
    assert_truncations_fail(SdaTrace::SCHEMA_NAME, &ros2::encode(&msg)?);
    Ok(())
}

// ---------------------------------------------------------------------------------------------------------
// Dispatch

#[test]
fn dispatch_by_encoding_and_schema() -> Result<()> {
    let data = ros2::encode(&tf_message())?;
    // Unknown ROS type with a ros2msg schema: generic.
    let schema = b"geometry_msgs/TransformStamped[] transforms\n";
    let renamed = decode_message("my_msgs/msg/Tf", "ros2msg", schema, "cdr", &data);
    let Err(Error::BadSchemaText { .. }) = renamed else { panic!("unresolvable nested type: {renamed:?}") };
    let full = recording::msgs::schemas::TF_MESSAGE.replace("geometry_msgs/TransformStamped[]", "Stamped[]");
    let full = full.replace("MSG: geometry_msgs/TransformStamped", "MSG: my_msgs/Stamped");
    let Decoded::Generic(tree) = decode_message("my_msgs/msg/Tf", "ros2msg", full.as_bytes(), "cdr", &data)?
    else {
        panic!("expected a generic tree");
    };
    assert_eq!(text(&tree, "transforms[1].child_frame_id"), "livox_frame");
    // No schema and unknown type, or an unknown encoding: unsupported.
    let none = decode_message("my_msgs/msg/Tf", "", &[], "cdr", &data);
    assert!(matches!(none, Err(Error::UnsupportedSchema { .. })), "{none:?}");
    let json = decode_message("foo", "jsonschema", &[], "json", b"{}");
    assert!(matches!(json, Err(Error::UnsupportedSchema { .. })), "{json:?}");
    let proto = decode_message("acme.Thing", "protobuf", &[], "protobuf", &[]);
    assert!(matches!(proto, Err(Error::UnsupportedSchema { .. })), "{proto:?}");
    // Foxglove protobuf goes to the Foxglove decoder and gives the same typed struct.
    let jpeg = [1u8, 2, 3];
    let fox = recording::msgs::foxglove::encode_compressed_image(&compressed_image(&jpeg));
    let decoded = decode_message("foxglove.CompressedImage", "protobuf", &[], "protobuf", &fox)?;
    assert_eq!(decoded, Decoded::CompressedImage(compressed_image(&jpeg)));
    // decode_generic falls back to our schema text for known types without a schema.
    let tree = decode_generic("tf2_msgs/msg/TFMessage", "", &[], "cdr", &data)?;
    assert_eq!(num(&tree, "transforms[0].transform.translation.z"), 0.3);
    Ok(())
}

// ---------------------------------------------------------------------------------------------------------
// The writer

/// Writes one of every type (plus metadata and an attachment) to `path`.
fn write_sample(path: &Path) -> Result<PathBuf> {
    let mut writer = RecordingWriter::create(path)?;
    let jpeg = vec![0xFFu8, 0xD8, 1, 2, 3];
    let pixels: Vec<u8> = (0..18).collect();
    let (.., cloud_data) = cloud_bytes(Layout::Livox, &POINTS);
    writer.write("/tf_static", &tf_message(), 0)?;
    for i in 0..3u64 {
        let t = 1_000_000 * i;
        writer.write("/pano/image/compressed", &compressed_image(&jpeg), t)?;
        writer.write("/pano/image", &image(&pixels), t)?;
        writer.write("/livox/lidar", &point_cloud(Layout::Livox, &cloud_data), t + 1)?;
        writer.write("/livox/custom", &livox_custom(), t + 2)?;
        writer.write("/humanoidpano/bev/gt", &bev_map(true, false), t + 3)?;
    }
    writer.write("/pano/camera_info", &camera_info(), 5)?;
    writer.write("/humanoidpano/sda", &sda_trace(), 6)?;
    let truth = BTreeMap::from([("pano_from_lidar".to_owned(), "[0, 0, 0, 1, 0.1, 0, 0.2]".to_owned())]);
    writer.write_metadata("hpano.truth", truth)?;
    writer.attach("calibration.json", "application/json", 7, b"{\"ok\": true}")?;
    Ok(writer.finish()?)
}

#[test]
fn same_calls_give_byte_identical_files() -> Result<()> {
    let dir = tempfile::tempdir()?;
    let a = std::fs::read(write_sample(&dir.path().join("a.mcap"))?)?;
    let b = std::fs::read(write_sample(&dir.path().join("b.mcap"))?)?;
    assert!(a == b, "two identical runs differ");
    Ok(())
}

#[test]
fn summary_metadata_and_attachments_read_back() -> Result<()> {
    let dir = tempfile::tempdir()?;
    let bytes = std::fs::read(write_sample(&dir.path().join("s.mcap"))?)?;
    let summary = mcap::Summary::read(&bytes)?.context("summary")?;
    let mut topics: Vec<&str> = summary.channels.values().map(|c| c.topic.as_str()).collect();
    topics.sort_unstable();
    assert_eq!(
        topics,
        [
            "/humanoidpano/bev/gt",
            "/humanoidpano/sda",
            "/livox/custom",
            "/livox/lidar",
            "/pano/camera_info",
            "/pano/image",
            "/pano/image/compressed",
            "/tf_static"
        ]
    );
    assert_eq!(summary.schemas.len(), 8);
    for schema in summary.schemas.values() {
        let text = std::str::from_utf8(&schema.data)?;
        assert_eq!(Some(text), recording::msgs::schemas::schema_text(&schema.name), "{}", schema.name);
    }
    assert_eq!(summary.stats.as_ref().map(|s| s.message_count), Some(18));
    assert_eq!(summary.metadata_indexes.len(), 1);
    let truth = mcap::read::metadata(&bytes, &summary.metadata_indexes[0])?;
    assert_eq!(truth.name, "hpano.truth");
    assert_eq!(truth.metadata["pano_from_lidar"], "[0, 0, 0, 1, 0.1, 0, 0.2]");
    assert_eq!(summary.attachment_indexes.len(), 1);
    let attachment = mcap::read::attachment(&bytes, &summary.attachment_indexes[0])?;
    assert_eq!(attachment.name, "calibration.json");
    assert_eq!(attachment.data.as_ref(), b"{\"ok\": true}");
    // Every message decodes to its typed struct; sequences count up per channel.
    let mut sequences: BTreeMap<String, Vec<u32>> = BTreeMap::new();
    for message in mcap::MessageStream::new(&bytes)? {
        let message = message?;
        let schema = message.channel.schema.as_ref().context("schema")?;
        let decoded = decode_message(
            &schema.name,
            &schema.encoding,
            &schema.data,
            &message.channel.message_encoding,
            &message.data,
        )?;
        assert!(!matches!(decoded, Decoded::Generic(_)), "{}", schema.name);
        sequences.entry(message.channel.topic.clone()).or_default().push(message.sequence);
    }
    assert_eq!(sequences["/pano/image"], [0, 1, 2]);
    Ok(())
}

#[test]
fn unfinished_writer_leaves_no_file() -> Result<()> {
    let dir = tempfile::tempdir()?;
    let path = dir.path().join("out.mcap");
    let mut writer = RecordingWriter::create(&path)?;
    let tmp = writer.tmp_path().to_path_buf();
    assert_eq!(tmp.file_name().unwrap().to_string_lossy(), format!("out.mcap.tmp-{}", std::process::id()));
    writer.write("/tf", &tf_message(), 1)?;
    assert!(tmp.exists() && !path.exists());
    drop(writer);
    assert!(!tmp.exists() && !path.exists());
    assert_eq!(std::fs::read_dir(dir.path())?.count(), 0);

    // A finished writer leaves exactly the final file.
    let mut writer = RecordingWriter::create(&path)?;
    writer.write("/tf", &tf_message(), 1)?;
    // One topic keeps one type.
    assert!(matches!(writer.write("/tf", &camera_info(), 2), Err(Error::InvalidValue { .. })));
    writer.finish()?;
    let names: Vec<_> = std::fs::read_dir(dir.path())?.map(|e| e.unwrap().file_name()).collect();
    assert_eq!(names, ["out.mcap"]);
    Ok(())
}

#[test]
fn writer_rejects_unencodable_messages() -> Result<()> {
    let dir = tempfile::tempdir()?;
    let mut writer = RecordingWriter::create(dir.path().join("x.mcap"))?;
    let mut late = tf_message();
    late.transforms[0].header.stamp_ns = u64::MAX;
    assert!(matches!(writer.write("/tf", &late, 0), Err(Error::InvalidValue { .. })));
    let mut bad = bev_map(false, false);
    bad.heights.pop();
    assert!(matches!(writer.write("/bev", &bad, 0), Err(Error::InvalidValue { .. })));
    // The writer is still usable after a rejected message.
    writer.write("/tf", &tf_message(), 0)?;
    let bytes = std::fs::read(writer.finish()?)?;
    assert_eq!(mcap::MessageStream::new(&bytes)?.count(), 1);
    Ok(())
}

/// Topic, sequence, log time, publish time, data.
type CopiedMessage = (String, u32, u64, u64, Vec<u8>);

#[test]
fn copy_and_add_keeps_everything_and_adds_channels() -> Result<()> {
    let dir = tempfile::tempdir()?;
    let input = write_sample(&dir.path().join("in.mcap"))?;
    let before = std::fs::read(&input)?;
    let output = dir.path().join("out.mcap");

    let pred = bev_map(false, true);
    let mut writer =
        copy_and_add(&input, &output, &WriterOptions::default(), &["/humanoidpano/sda"], |msg, w| {
            if msg.channel.topic == "/pano/image/compressed" {
                w.write("/humanoidpano/bev/pred", &pred, msg.log_time)?;
            }
            Ok(())
        })?;
    writer.write_metadata("hpano.infer", BTreeMap::from([("model".to_owned(), "tiny".to_owned())]))?;
    writer.finish()?;
    assert_eq!(std::fs::read(&input)?, before, "input modified");

    let after = std::fs::read(&output)?;
    let read_all = |bytes: &[u8]| -> Result<Vec<CopiedMessage>> {
        mcap::MessageStream::new(bytes)?
            .map(|m| {
                let m = m?;
                Ok((m.channel.topic.clone(), m.sequence, m.log_time, m.publish_time, m.data.to_vec()))
            })
            .collect()
    };
    let original: Vec<_> = read_all(&before)?.into_iter().filter(|m| m.0 != "/humanoidpano/sda").collect();
    let copied = read_all(&after)?;
    let (added, kept): (Vec<_>, Vec<_>) = copied.into_iter().partition(|m| m.0 == "/humanoidpano/bev/pred");
    assert_eq!(kept, original);
    assert_eq!(added.len(), 3);
    assert_eq!(
        added.iter().map(|m| (m.1, m.2)).collect::<Vec<_>>(),
        [(0, 0), (1, 1_000_000), (2, 2_000_000)]
    );
    let decoded = decode_message(BevMap::SCHEMA_NAME, "ros2msg", &[], "cdr", &added[0].4)?;
    assert_eq!(decoded, Decoded::BevMap(pred));

    let summary = mcap::Summary::read(&after)?.context("summary")?;
    assert!(summary.channels.values().all(|c| c.topic != "/humanoidpano/sda"));
    let names: Vec<String> = summary
        .metadata_indexes
        .iter()
        .map(|i| mcap::read::metadata(&after, i).map(|m| m.name))
        .collect::<Result<_, _>>()?;
    assert_eq!(names, ["hpano.truth", "hpano.infer"]);
    assert_eq!(summary.attachment_indexes.len(), 1);

    // Copying onto the input itself is refused and leaves it alone.
    let refused = copy_and_add(&input, &input, &WriterOptions::default(), &[], |_, _| Ok(()));
    assert!(matches!(refused, Err(Error::InvalidValue { .. })), "{refused:?}");
    assert_eq!(std::fs::read(&input)?, before);
    // A truncated input is an error and leaves no output.
    let cut = dir.path().join("cut.mcap");
    std::fs::write(&cut, &before[..before.len() / 2])?;
    let out2 = dir.path().join("out2.mcap");
    assert!(copy_and_add(&cut, &out2, &WriterOptions::default(), &[], |_, _| Ok(())).is_err());
    assert!(!out2.exists());
    Ok(())
}

#[test]
fn copy_and_add_of_a_foreign_file_without_summary() -> Result<()> {
    let dir = tempfile::tempdir()?;
    let input = dir.path().join("foreign.mcap");
    {
        let options = mcap::WriteOptions::new()
            .profile("")
            .compression(None)
            .repeat_channels(false)
            .repeat_schemas(false)
            .compression_threads(0);
        let mut w = options.create(std::io::BufWriter::new(std::fs::File::create(&input)?))?;
        // A schemaless JSON channel with a high id and a CDR channel with a non-default id.
        let json = w.add_channel_with_id(40, 0, "/notes", "json", &BTreeMap::new())?;
        let schema =
            w.add_schema_with_id(9, TfMessage::SCHEMA_NAME, "ros2msg", TfMessage::schema_text().as_bytes())?;
        let tf = w.add_channel_with_id(7, schema, "/tf", "cdr", &BTreeMap::new())?;
        let header = |channel_id, sequence, t| mcap::records::MessageHeader {
            channel_id,
            sequence,
            log_time: t,
            publish_time: t + 1,
        };
        w.write_to_known_channel(&header(json, 5, 10), b"{\"a\": 1}")?;
        w.write_to_known_channel(&header(tf, 9, 20), &ros2::encode(&tf_message())?)?;
        w.finish()?;
    }
    let bytes = std::fs::read(&input)?;
    let summary = mcap::Summary::read(&bytes)?.context("summary")?;
    assert!(summary.channels.is_empty(), "the input must exercise the no-summary path");

    let output = dir.path().join("copy.mcap");
    let mut seen = Vec::new();
    let writer = copy_and_add(&input, &output, &WriterOptions::default(), &[], |msg, w| {
        seen.push((msg.channel.topic.clone(), msg.channel.schema.as_ref().map(|s| s.name.clone())));
        w.write("/tf/added", &tf_message(), msg.log_time)
    })?;
    writer.finish()?;
    assert_eq!(
        seen,
        [("/notes".to_owned(), None), ("/tf".to_owned(), Some(TfMessage::SCHEMA_NAME.to_owned()))]
    );

    let copied = std::fs::read(&output)?;
    let summary = mcap::Summary::read(&copied)?.context("summary")?;
    let ids: BTreeMap<&str, u16> = summary.channels.values().map(|c| (c.topic.as_str(), c.id)).collect();
    assert_eq!(ids["/notes"], 40);
    assert_eq!(ids["/tf"], 7);
    assert!(![40, 7].contains(&ids["/tf/added"]));
    let messages: Vec<_> = mcap::MessageStream::new(&copied)?.collect::<Result<_, _>>()?;
    let summary_of =
        |m: &mcap::Message<'_>| (m.channel.topic.clone(), m.sequence, m.log_time, m.publish_time);
    assert_eq!(
        messages.iter().map(summary_of).collect::<Vec<_>>(),
        [
            ("/notes".to_owned(), 5, 10, 11),
            ("/tf/added".to_owned(), 0, 10, 10),
            ("/tf".to_owned(), 9, 20, 21),
            ("/tf/added".to_owned(), 1, 20, 20),
        ]
    );
    assert_eq!(messages[0].data.as_ref(), b"{\"a\": 1}");
    let Some(Ok(mcap::records::Record::Header(header))) = mcap::read::LinearReader::new(&copied)?.next()
    else {
        anyhow::bail!("no header");
    };
    assert_eq!(header.profile, "", "the input's profile is kept");
    Ok(())
}
