//! The Foxglove protobuf decoder on bad input: round trips of all five types, truncation, garbage and
//! cloud poses. Must not test the point-cloud layout rules themselves (that is `clouds`).

use glam::{DQuat, DVec3, Vec3};
use humanoidpano::Isometry3;
use recording::Error;
use recording::msgs::foxglove::{self, FoxgloveMsg};
use recording::msgs::{
    CompressedImage, FieldType, Image, PointCloud2, PointField, TfMessage, TransformStamped,
};
use recording::pointcloud;

use super::{STAMP_NS, f32_le, garbage, header};

fn sample_transform(child: &str, yaw: f64) -> TransformStamped {
    TransformStamped::new(
        STAMP_NS,
        "base_link",
        child,
        DVec3::new(0.1, -0.2, 1.25),
        DQuat::from_rotation_z(yaw),
    )
}

#[test]
fn foxglove_round_trips_of_all_five_types() {
    let jpeg_bytes = [0xff, 0xd8, 0xff, 0xd9];
    let compressed = CompressedImage { header: header("pano"), format: "jpeg".into(), data: &jpeg_bytes };
    let bytes = foxglove::encode_compressed_image(&compressed);
    assert_eq!(
        foxglove::decode("foxglove.CompressedImage", &bytes).unwrap(),
        FoxgloveMsg::CompressedImage(compressed)
    );

    let pixels = [1u8, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12, 13, 14];
    let raw = Image {
        header: header("pano"),
        height: 2,
        width: 2,
        encoding: "rgb8".into(),
        is_bigendian: false,
        step: 7,
        data: &pixels,
    };
    let bytes = foxglove::encode_raw_image(&raw).unwrap();
    assert_eq!(foxglove::decode("foxglove.RawImage", &bytes).unwrap(), FoxgloveMsg::Image(raw));

    let points = f32_le(&[1.0, 2.0, 3.0, 0.5, -1.0, -2.0, -3.0, 0.25]);
    let pose = Isometry3::new(DQuat::from_rotation_z(0.5), DVec3::new(1.0, 2.0, 3.0));
    let cloud = PointCloud2 {
        header: header("livox_frame"),
        height: 1,
        width: 2,
        fields: ["x", "y", "z", "intensity"]
            .iter()
            .enumerate()
            .map(|(i, name)| PointField {
                name: (*name).into(),
                offset: 4 * i as u32,
                datatype: FieldType::F32,
                count: 1,
            })
            .collect(),
        is_bigendian: false,
        point_step: 16,
        row_step: 32,
        data: &points,
        is_dense: false,
        pose,
    };
    let bytes = foxglove::encode_point_cloud(&cloud).unwrap();
    let FoxgloveMsg::PointCloud2(decoded) = foxglove::decode("foxglove.PointCloud", &bytes).unwrap() else {
        panic!("not a point cloud");
    };
    assert_eq!(decoded.fields, cloud.fields);
    assert_eq!((decoded.width, decoded.height, decoded.point_step, decoded.row_step), (2, 1, 16, 32));
    assert_eq!(decoded.data, cloud.data);
    assert_eq!(decoded.header, cloud.header);
    let (angle, distance) = decoded.pose.distance_to(&pose);
    assert!(angle < 1e-12 && distance < 1e-12, "{angle} {distance}");

    let one = sample_transform("livox_frame", 0.3);
    let bytes = foxglove::encode_frame_transform(&one);
    let FoxgloveMsg::Tf(tf) = foxglove::decode("foxglove.FrameTransform", &bytes).unwrap() else {
        panic!("not a transform");
    };
    assert_eq!(tf.transforms.len(), 1);
    assert_eq!(tf.transforms[0].header, one.header);
    assert_eq!(tf.transforms[0].child_frame_id, "livox_frame");
    assert!(tf.transforms[0].parent_from_child.distance_to(&one.parent_from_child).0 < 1e-12);

    let many = TfMessage { transforms: vec![one.clone(), sample_transform("pano", -1.0)] };
    let bytes = foxglove::encode_frame_transforms(&many);
    let FoxgloveMsg::Tf(tf) = foxglove::decode("foxglove.FrameTransforms", &bytes).unwrap() else {
        panic!("not transforms");
    };
    let children: Vec<&str> = tf.transforms.iter().map(|t| t.child_frame_id.as_str()).collect();
    assert_eq!(children, ["livox_frame", "pano"]);
    let (angle, distance) =
        tf.transforms[1].parent_from_child.distance_to(&many.transforms[1].parent_from_child);
    assert!(angle < 1e-12 && distance < 1e-12);
}

#[test]
fn foxglove_truncated_blob_is_a_typed_error() {
    let data = [7u8; 40];
    let compressed = CompressedImage { header: header("pano"), format: "png".into(), data: &data };
    let bytes = foxglove::encode_compressed_image(&compressed);
    // Timestamp submessage (key, length, 11 bytes) at 0..13, key 0x12 at 13, length 40 at 14, data from 15:
    // cut inside the data.
    let cut = &bytes[..30];
    match foxglove::decode("foxglove.CompressedImage", cut) {
        Err(Error::Truncated { what, offset, needed, len }) => {
            assert_eq!(what, "foxglove.CompressedImage");
            assert_eq!((offset, needed, len), (15, 40, 30));
        }
        other => panic!("expected Truncated, got {other:?}"),
    }
}

#[test]
fn foxglove_every_prefix_decodes_or_fails_typed() {
    let tf = TfMessage { transforms: vec![sample_transform("a", 0.1), sample_transform("b", 0.2)] };
    let bytes = foxglove::encode_frame_transforms(&tf);
    let mut truncated = 0;
    for len in 0..bytes.len() {
        match foxglove::decode("foxglove.FrameTransforms", &bytes[..len]) {
            // A cut at the boundary of the outer repeated field is a valid shorter message.
            Ok(FoxgloveMsg::Tf(shorter)) => assert!(shorter.transforms.len() < 2, "prefix {len}"),
            Ok(other) => panic!("prefix {len} decoded as {other:?}"),
            Err(Error::Truncated { .. }) => truncated += 1,
            Err(other) => panic!("prefix {len}: unexpected error {other}"),
        }
    }
    assert_eq!(truncated, bytes.len() - 2, "only the empty and the one-transform prefixes are whole");
}

#[test]
fn foxglove_garbage_never_panics_and_unknown_schema_is_refused() {
    for seed in 0..2_000 {
        let bytes = garbage(seed, (seed % 97) as usize);
        for schema in foxglove::SCHEMA_NAMES {
            if let Ok(FoxgloveMsg::PointCloud2(cloud)) = foxglove::decode(schema, &bytes) {
                let _ = pointcloud::scan_from_cloud(&cloud);
            }
        }
    }
    assert!(matches!(
        foxglove::decode("foxglove.Grid", &[]),
        Err(Error::UnsupportedSchema { schema, encoding }) if schema == "foxglove.Grid" && encoding == "protobuf"
    ));
    // A nested length that runs past the outer message.
    let lying = [0x0a, 0x05, 0x12, 0x10, b'a'];
    assert!(matches!(foxglove::decode("foxglove.FrameTransforms", &lying), Err(Error::Truncated { .. })));
    // Non-UTF-8 frame id.
    assert!(matches!(
        foxglove::decode("foxglove.PointCloud", &[0x12, 0x02, 0xc3, 0x28]),
        Err(Error::InvalidValue { .. })
    ));
    // point_stride 0 with data.
    assert!(matches!(
        foxglove::decode("foxglove.PointCloud", &[0x25, 0, 0, 0, 0, 0x32, 0x01, 0x00]),
        Err(Error::ZeroPointStride { data_len: 1 })
    ));
}

#[test]
fn foxglove_cloud_pose_is_applied_to_the_scan() {
    let points = f32_le(&[1.0, 0.0, 0.0]);
    let cloud = PointCloud2 {
        header: header("base_link"),
        height: 1,
        width: 1,
        fields: vec![
            PointField { name: "x".into(), offset: 0, datatype: FieldType::F32, count: 1 },
            PointField { name: "y".into(), offset: 4, datatype: FieldType::F32, count: 1 },
            PointField { name: "z".into(), offset: 8, datatype: FieldType::F32, count: 1 },
        ],
        is_bigendian: false,
        point_step: 12,
        row_step: 12,
        data: &points,
        is_dense: true,
        pose: Isometry3::new(DQuat::from_rotation_z(std::f64::consts::FRAC_PI_2), DVec3::new(0.0, 0.0, 1.0)),
    };
    let bytes = foxglove::encode_point_cloud(&cloud).unwrap();
    let FoxgloveMsg::PointCloud2(decoded) = foxglove::decode("foxglove.PointCloud", &bytes).unwrap() else {
        panic!()
    };
    let scan = pointcloud::scan_from_cloud(&decoded).unwrap();
    assert_eq!(scan.frame_id, "base_link");
    assert!((scan.points[0].position - Vec3::new(0.0, 1.0, 1.0)).length() < 1e-6, "{:?}", scan.points[0]);
}

#[test]
fn foxglove_cloud_pose_out_of_f32_range_drops_points() {
    // Regression (fuzz/regressions/decode_message/crash-92e239b1...): a finite f64 pose translation of
    // 1e300 made the f32 positions infinite after the pose was applied.
    let points = f32_le(&[1.0, 2.0, 3.0]);
    let mut cloud = PointCloud2 {
        header: header("base_link"),
        height: 1,
        width: 1,
        fields: vec![
            PointField { name: "x".into(), offset: 0, datatype: FieldType::F32, count: 1 },
            PointField { name: "y".into(), offset: 4, datatype: FieldType::F32, count: 1 },
            PointField { name: "z".into(), offset: 8, datatype: FieldType::F32, count: 1 },
        ],
        is_bigendian: false,
        point_step: 12,
        row_step: 12,
        data: &points,
        is_dense: true,
        pose: Isometry3::from_translation(DVec3::new(1e300, 0.0, 0.0)),
    };
    let bytes = foxglove::encode_point_cloud(&cloud).unwrap();
    let FoxgloveMsg::PointCloud2(decoded) = foxglove::decode("foxglove.PointCloud", &bytes).unwrap() else {
        panic!()
    };
    assert!(pointcloud::scan_from_cloud(&decoded).unwrap().points.is_empty());
    cloud.pose = Isometry3::from_translation(DVec3::new(1e30, 0.0, 0.0));
    let scan = pointcloud::scan_from_cloud(&cloud).unwrap();
    assert_eq!(scan.points.len(), 1, "1e30 still fits an f32");
}
