//! Per-type round trips through the writer, the `mcap` crate's reader and both decoders, and the
//! dispatch by encoding and schema. Must not test the writer's file handling (that is `writer`).

use anyhow::Result;
use recording::Error;
use recording::msgs::decode::{Decoded, decode_generic, decode_message};
use recording::msgs::generic::Value;
use recording::msgs::ros2::{self, Ros2Message as _};
use recording::msgs::types::{
    BevMap, CameraInfo, CompressedImage, Image, LivoxCustomMsg, PointCloud2, SdaTrace, TfMessage,
};

use super::samples::*;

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
        let data = cloud_bytes(layout, &POINTS).data;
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
