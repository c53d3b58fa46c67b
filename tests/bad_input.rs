//! Bad input is expected input: the Foxglove decoder, point-cloud layouts and image helpers give typed
//! errors on truncated or garbage bytes and exact results on small hand-built cases.

use std::io::Cursor;

use glam::{DQuat, DVec3, Vec3};
use humanoidpano::Isometry3;
use recording::Error;
use recording::image_decode::{self, MAX_SIDE, Rgb8Image};
use recording::msgs::foxglove::{self, FoxgloveMsg};
use recording::msgs::{
    CompressedImage, FieldType, Header, Image, PointCloud2, PointField, TfMessage, TransformStamped,
};
use recording::pointcloud::{self, CloudLayout, TimeKind};

const STAMP_NS: u64 = 1_700_000_000_123_456_789;

fn header(frame_id: &str) -> Header {
    Header { stamp_ns: STAMP_NS, frame_id: frame_id.to_owned() }
}

/// A deterministic byte stream (64-bit LCG), so garbage tests are reproducible without a rand dependency.
fn garbage(seed: u64, len: usize) -> Vec<u8> {
    let mut state = seed.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
    (0..len)
        .map(|_| {
            state = state.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
            (state >> 56) as u8
        })
        .collect()
}

// =========================================================================================================
// Foxglove protobuf

fn sample_transform(child: &str, yaw: f64) -> TransformStamped {
    TransformStamped::new(
        STAMP_NS,
        "base_link",
        child,
        DVec3::new(0.1, -0.2, 1.25),
        DQuat::from_rotation_z(yaw),
    )
}

fn f32_le(values: &[f32]) -> Vec<u8> {
    values.iter().flat_map(|v| v.to_le_bytes()).collect()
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
        Err(Error::BadLayout(_))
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

// =========================================================================================================
// PointCloud2 layouts

fn field(name: &str, offset: u32, datatype: FieldType) -> PointField {
    PointField { name: name.into(), offset, datatype, count: 1 }
}

fn cloud_of<'a>(
    fields: Vec<PointField>,
    point_step: u32,
    width: u32,
    height: u32,
    data: &'a [u8],
) -> PointCloud2<'a> {
    PointCloud2 {
        header: header("livox_frame"),
        height,
        width,
        fields,
        is_bigendian: false,
        point_step,
        row_step: point_step.saturating_mul(width),
        data,
        is_dense: true,
        pose: Isometry3::IDENTITY,
    }
}

#[test]
fn pcl_padded_xyzi_cloud() {
    // pcl::PointXYZI: x, y, z, pad at 0..16, intensity at 16, pad to 32.
    let mut data = Vec::new();
    for (xyz, intensity) in [([1.0f32, 2.0, 3.0], 10.0f32), ([-1.0, 0.5, 0.0], 20.0)] {
        data.extend(f32_le(&xyz));
        data.extend([0xee; 4]);
        data.extend(intensity.to_le_bytes());
        data.extend([0xee; 12]);
    }
    let fields = vec![
        field("x", 0, FieldType::F32),
        field("y", 4, FieldType::F32),
        field("z", 8, FieldType::F32),
        field("intensity", 16, FieldType::F32),
    ];
    let cloud = cloud_of(fields, 32, 2, 1, &data);
    let scan = pointcloud::scan_from_cloud(&cloud).unwrap();
    assert_eq!(scan.stamp_ns, STAMP_NS);
    let got: Vec<(Vec3, f32, i64)> =
        scan.points.iter().map(|p| (p.position, p.intensity, p.time_offset_ns)).collect();
    assert_eq!(got, [(Vec3::new(1.0, 2.0, 3.0), 10.0, 0), (Vec3::new(-1.0, 0.5, 0.0), 20.0, 0)]);
    assert_eq!(pointcloud::describe_layout(&cloud), "x:f32@0 y:f32@4 z:f32@8 intensity:f32@16 step 32");
}

#[test]
fn float64_cloud_with_velodyne_time_in_seconds() {
    let mut data = Vec::new();
    for (xyz, time_s) in [([1.5f64, -2.25, 0.125], -0.05f32), ([10.0, 20.0, 30.0], 0.025)] {
        data.extend(xyz.iter().flat_map(|v| v.to_le_bytes()));
        data.extend(time_s.to_le_bytes());
        data.extend(7u16.to_le_bytes());
    }
    let fields = vec![
        field("x", 0, FieldType::F64),
        field("y", 8, FieldType::F64),
        field("z", 16, FieldType::F64),
        field("time", 24, FieldType::F32),
        field("ring", 28, FieldType::U16),
    ];
    let cloud = cloud_of(fields, 30, 2, 1, &data);
    let layout = CloudLayout::of(&cloud).unwrap();
    assert_eq!(
        layout.time.as_ref().map(|(name, _, kind)| (name.as_str(), *kind)),
        Some(("time", TimeKind::OffsetSeconds))
    );
    let scan = pointcloud::scan_from_cloud(&cloud).unwrap();
    assert_eq!(scan.points[0].position, Vec3::new(1.5, -2.25, 0.125));
    assert_eq!(scan.points[0].intensity, 0.0, "no intensity field");
    // f32 seconds: -0.05 is -0.0500000007 s.
    assert_eq!(scan.points[0].time_offset_ns, -50_000_001);
    assert_eq!(scan.points[1].time_offset_ns, 25_000_000);
}

#[test]
fn big_endian_cloud_with_integer_fields() {
    // x, y, z int16 (any numeric type is a coordinate), reflectivity u16, t u32 ns; all big-endian.
    let mut data = Vec::new();
    for (xyz, refl, t) in [([1i16, -2, 300], 1000u16, 5u32), ([-7, 8, 9], 65535, 100_000)] {
        data.extend(xyz.iter().flat_map(|v| v.to_be_bytes()));
        data.extend(refl.to_be_bytes());
        data.extend(t.to_be_bytes());
    }
    let fields = vec![
        field("x", 0, FieldType::I16),
        field("y", 2, FieldType::I16),
        field("z", 4, FieldType::I16),
        field("reflectivity", 6, FieldType::U16),
        field("t", 8, FieldType::U32),
    ];
    let mut cloud = cloud_of(fields, 12, 2, 1, &data);
    cloud.is_bigendian = true;
    let scan = pointcloud::scan_from_cloud(&cloud).unwrap();
    let got: Vec<(Vec3, f32, i64)> =
        scan.points.iter().map(|p| (p.position, p.intensity, p.time_offset_ns)).collect();
    assert_eq!(
        got,
        [(Vec3::new(1.0, -2.0, 300.0), 1000.0, 5), (Vec3::new(-7.0, 8.0, 9.0), 65535.0, 100_000)]
    );
    assert!(pointcloud::describe_layout(&cloud).ends_with("step 12 big-endian"));
}

#[test]
fn row_step_padding_and_height() {
    // 2 rows of 2 points (x, y, z f32), each row padded by 5 bytes.
    let mut data = Vec::new();
    for row in 0..2 {
        for col in 0..2 {
            data.extend(f32_le(&[row as f32, col as f32, 1.0]));
        }
        data.extend([0xab; 5]);
    }
    data.truncate(data.len() - 5); // The last row's padding may be absent.
    let fields =
        vec![field("x", 0, FieldType::F32), field("y", 4, FieldType::F32), field("z", 8, FieldType::F32)];
    let mut cloud = cloud_of(fields, 12, 2, 2, &data);
    cloud.row_step = 29;
    let scan = pointcloud::scan_from_cloud(&cloud).unwrap();
    let xy: Vec<(f32, f32)> = scan.points.iter().map(|p| (p.position.x, p.position.y)).collect();
    assert_eq!(xy, [(0.0, 0.0), (0.0, 1.0), (1.0, 0.0), (1.0, 1.0)]);
    assert_eq!(pointcloud::describe_layout(&cloud), "x:f32@0 y:f32@4 z:f32@8 step 12 row_step 29 height 2");
    // One byte less and the last point is cut.
    cloud.data = &data[..data.len() - 1];
    assert!(matches!(pointcloud::scan_from_cloud(&cloud), Err(Error::Truncated { needed: 53, len: 52, .. })));
}

#[test]
fn livox_timestamp_in_seconds_or_ns() {
    let point = |timestamp: f64| {
        let mut p = f32_le(&[1.0, 2.0, 3.0, 50.0]);
        p.extend([0, 1]);
        p.extend(timestamp.to_le_bytes());
        p
    };
    let fields = vec![
        field("x", 0, FieldType::F32),
        field("y", 4, FieldType::F32),
        field("z", 8, FieldType::F32),
        field("intensity", 12, FieldType::F32),
        field("tag", 16, FieldType::U8),
        field("line", 17, FieldType::U8),
        field("timestamp", 18, FieldType::F64),
    ];
    let stamp_s = STAMP_NS as f64 / 1e9;
    let seconds = point(stamp_s + 0.01);
    let scan = pointcloud::scan_from_cloud(&cloud_of(fields.clone(), 26, 1, 1, &seconds)).unwrap();
    // f64 seconds near 1.7e9 resolve to ~240 ns.
    assert!((scan.points[0].time_offset_ns - 10_000_000).abs() < 1_000, "{}", scan.points[0].time_offset_ns);
    let ns = point((STAMP_NS + 20_000_000) as f64);
    let scan = pointcloud::scan_from_cloud(&cloud_of(fields, 26, 1, 1, &ns)).unwrap();
    assert!((scan.points[0].time_offset_ns - 20_000_000).abs() <= 256, "{}", scan.points[0].time_offset_ns);
}

#[test]
fn infinite_absolute_time_saturates() {
    // Regression (found by random_layouts_never_panic): an infinite `timestamp` overflowed the i128
    // subtraction of the stamp.
    let mut data = f32_le(&[1.0, 2.0, 3.0]);
    data.extend(f64::NEG_INFINITY.to_le_bytes());
    data.extend(f32_le(&[4.0, 5.0, 6.0]));
    data.extend(f64::INFINITY.to_le_bytes());
    let fields = vec![
        field("x", 0, FieldType::F32),
        field("y", 4, FieldType::F32),
        field("z", 8, FieldType::F32),
        field("timestamp", 12, FieldType::F64),
    ];
    let scan = pointcloud::scan_from_cloud(&cloud_of(fields, 20, 2, 1, &data)).unwrap();
    let times: Vec<i64> = scan.points.iter().map(|p| p.time_offset_ns).collect();
    assert_eq!(times, [i64::MIN, i64::MAX]);
}

#[test]
fn bad_layouts_are_typed_errors() {
    let data = [0u8; 64];
    let xyz =
        || vec![field("x", 0, FieldType::F32), field("y", 4, FieldType::F32), field("z", 8, FieldType::F32)];

    let mut fields = xyz();
    fields.push(field("intensity", 10, FieldType::F32));
    match pointcloud::scan_from_cloud(&cloud_of(fields, 12, 1, 1, &data)) {
        Err(Error::FieldOverrunsPoint { field, offset, size, point_step }) => {
            assert_eq!((field.as_str(), offset, size, point_step), ("intensity", 10, 4, 12));
        }
        other => panic!("expected FieldOverrunsPoint, got {other:?}"),
    }
    // count 3 of f64 at 0 is 24 bytes.
    let fields = vec![PointField { name: "x".into(), offset: 0, datatype: FieldType::F64, count: 3 }];
    assert!(matches!(
        pointcloud::scan_from_cloud(&cloud_of(fields, 16, 1, 1, &data)),
        Err(Error::FieldOverrunsPoint { size: 24, point_step: 16, .. })
    ));
    // Offsets near u32::MAX must not wrap.
    let fields = vec![field("x", u32::MAX, FieldType::F64)];
    assert!(matches!(
        pointcloud::scan_from_cloud(&cloud_of(fields, 12, 1, 1, &data)),
        Err(Error::FieldOverrunsPoint { .. })
    ));

    let mut cloud = cloud_of(xyz(), 12, 4, 1, &data);
    cloud.row_step = 40;
    assert!(matches!(pointcloud::scan_from_cloud(&cloud), Err(Error::BadLayout(_))));

    let cloud = cloud_of(xyz(), 12, 6, 1, &data);
    assert!(matches!(pointcloud::scan_from_cloud(&cloud), Err(Error::Truncated { needed: 72, len: 64, .. })));

    let no_z = vec![field("x", 0, FieldType::F32), field("y", 4, FieldType::F32)];
    match pointcloud::scan_from_cloud(&cloud_of(no_z, 12, 1, 1, &data)) {
        Err(Error::BadLayout(message)) => assert!(message.contains("\"z\""), "{message}"),
        other => panic!("expected BadLayout, got {other:?}"),
    }

    // 2^32 - 1 squared points: refused before any allocation, whatever the data.
    let mut absurd = cloud_of(xyz(), 12, u32::MAX, u32::MAX, &data);
    absurd.row_step = u32::MAX;
    assert!(matches!(pointcloud::scan_from_cloud(&absurd), Err(Error::BadLayout(_))));

    // An empty cloud is fine.
    let scan = pointcloud::scan_from_cloud(&cloud_of(xyz(), 12, 0, 0, &[])).unwrap();
    assert!(scan.points.is_empty());
}

#[test]
fn random_layouts_never_panic() {
    let types = [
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
    let names = ["x", "y", "z", "intensity", "t", "time", "timestamp", "offset_time"];
    for seed in 0..3_000u64 {
        let g = garbage(seed, 64);
        let fields = names
            .iter()
            .enumerate()
            .map(|(i, name)| PointField {
                name: (*name).into(),
                offset: u32::from(g[i] % 40),
                datatype: types[usize::from(g[8 + i]) % types.len()],
                count: u32::from(g[16 + i] % 3),
            })
            .collect();
        let data = garbage(seed + 1, usize::from(g[30]) * 4);
        let mut cloud =
            cloud_of(fields, u32::from(g[24] % 48), u32::from(g[25] % 9), u32::from(g[26] % 4), &data);
        cloud.row_step = cloud.point_step * cloud.width + u32::from(g[27] % 5);
        cloud.is_bigendian = g[28] & 1 == 1;
        if let Ok(scan) = pointcloud::scan_from_cloud(&cloud) {
            assert!(scan.points.len() <= (cloud.width * cloud.height) as usize);
            assert!(scan.points.iter().all(|p| p.position.is_finite()));
        }
    }
}

// =========================================================================================================
// Images

fn encode(width: u32, height: u32, rgb: &[u8], format: image::ImageFormat) -> Vec<u8> {
    let buffer = image::RgbImage::from_raw(width, height, rgb.to_vec()).unwrap();
    let mut out = Cursor::new(Vec::new());
    buffer.write_to(&mut out, format).unwrap();
    out.into_inner()
}

fn compressed<'a>(format: &str, data: &'a [u8]) -> CompressedImage<'a> {
    CompressedImage { header: header("pano"), format: format.into(), data }
}

#[test]
fn png_size_and_exact_decode() {
    let rgb: Vec<u8> = (0..18).map(|v| v * 13).collect();
    let png = encode(3, 2, &rgb, image::ImageFormat::Png);
    let image = compressed("png", &png);
    assert_eq!(image_decode::image_size(&image).unwrap(), (3, 2));
    assert_eq!(image_decode::decode_rgb8(&image).unwrap(), Rgb8Image { width: 3, height: 2, data: rgb });
}

#[test]
fn jpeg_size_and_decode() {
    let rgb: Vec<u8> = [200u8, 100, 50].repeat(32 * 16);
    let jpeg = encode(32, 16, &rgb, image::ImageFormat::Jpeg);
    // The ROS format string style does not matter: the bytes are sniffed.
    let image = compressed("rgb8; jpeg compressed bgr8", &jpeg);
    assert_eq!(image_decode::image_size(&image).unwrap(), (32, 16));
    let decoded = image_decode::decode_rgb8(&image).unwrap();
    assert_eq!((decoded.width, decoded.height, decoded.data.len()), (32, 16, 32 * 16 * 3));
    let worst = decoded.data.iter().zip(&rgb).map(|(a, b)| a.abs_diff(*b)).max().unwrap();
    assert!(worst <= 8, "flat colour through JPEG off by {worst}");

    // Header intact, entropy-coded data cut off.
    let cut = compressed("jpeg", &jpeg[..jpeg.len() / 2]);
    assert_eq!(image_decode::image_size(&cut).unwrap(), (32, 16));
    let result = image_decode::decode_rgb8(&cut);
    assert!(matches!(result, Err(Error::ImageDecode { .. }) | Ok(_)), "{result:?}");
}

#[test]
fn compressed_garbage_is_typed() {
    let png = encode(3, 2, &[9; 18], image::ImageFormat::Png);
    assert!(matches!(image_decode::image_size(&compressed("png", &png[..18])), Err(Error::Truncated { .. })));
    assert!(matches!(image_decode::image_size(&compressed("png", &[])), Err(Error::Truncated { .. })));
    let noise = garbage(1, 64);
    assert!(matches!(image_decode::image_size(&compressed("jpeg", &noise)), Err(Error::InvalidValue { .. })));
    assert!(matches!(
        image_decode::decode_rgb8(&compressed("tiff", &noise)),
        Err(Error::UnsupportedEncoding { encoding }) if encoding == "tiff"
    ));
    // A PNG whose pixel data is garbage.
    let mut broken = png.clone();
    let len = broken.len();
    broken[33..len - 12].iter_mut().for_each(|b| *b = 0x5a);
    assert!(matches!(image_decode::decode_rgb8(&compressed("png", &broken)), Err(Error::ImageDecode { .. })));
    for seed in 0..500 {
        let mut bytes = if seed % 2 == 0 { png.clone() } else { vec![0xff, 0xd8] };
        bytes.extend(garbage(seed, (seed % 200) as usize));
        let _ = image_decode::decode_rgb8(&compressed("", &bytes));
    }
}

#[test]
fn absurd_dimensions_are_refused_before_allocating() {
    // JPEG SOF0 claiming 40000 x 8.
    let jpeg = [0xff, 0xd8, 0xff, 0xc0, 0x00, 0x11, 0x08, 0x00, 0x08, 0x9c, 0x40, 0x03];
    assert!(matches!(image_decode::decode_rgb8(&compressed("jpeg", &jpeg)), Err(Error::InvalidValue { .. })));
    // PNG IHDR claiming 20000 x 20000 (each side fine, too many pixels).
    let mut png = vec![0x89, b'P', b'N', b'G', 0x0d, 0x0a, 0x1a, 0x0a, 0, 0, 0, 13];
    png.extend(b"IHDR");
    png.extend(20_000u32.to_be_bytes());
    png.extend(20_000u32.to_be_bytes());
    png.extend([8, 2, 0, 0, 0, 0, 0, 0, 0]);
    assert!(matches!(image_decode::image_size(&compressed("png", &png)), Err(Error::InvalidValue { .. })));

    let raw = Image {
        header: header("pano"),
        height: 1,
        width: MAX_SIDE + 1,
        encoding: "mono8".into(),
        is_bigendian: false,
        step: MAX_SIDE + 1,
        data: &[],
    };
    assert!(matches!(image_decode::image_to_rgb8(&raw), Err(Error::InvalidValue { .. })));
}

fn raw<'a>(encoding: &str, width: u32, height: u32, step: u32, data: &'a [u8]) -> Image<'a> {
    Image {
        header: header("pano"),
        height,
        width,
        encoding: encoding.into(),
        is_bigendian: false,
        step,
        data,
    }
}

#[test]
fn raw_encodings_exact() {
    let rgba = [1, 2, 3, 255, 4, 5, 6, 0];
    assert_eq!(image_decode::image_to_rgb8(&raw("rgba8", 2, 1, 8, &rgba)).unwrap().data, [1, 2, 3, 4, 5, 6]);
    assert_eq!(image_decode::image_to_rgb8(&raw("bgra8", 2, 1, 8, &rgba)).unwrap().data, [3, 2, 1, 6, 5, 4]);
    assert_eq!(image_decode::image_to_rgb8(&raw("rgb8", 1, 1, 3, &[9, 8, 7])).unwrap().data, [9, 8, 7]);
    assert_eq!(
        image_decode::image_to_rgb8(&raw("mono8", 2, 1, 2, &[0, 200])).unwrap().data,
        [0, 0, 0, 200, 200, 200]
    );
    // 32FC1 depth: NaN and 0 are invalid (0), 1 m -> 1, 3 m -> 255, 2 m -> 128.
    let depth: Vec<u8> = [f32::NAN, 1.0, 3.0, 2.0, 0.0].iter().flat_map(|v| v.to_le_bytes()).collect();
    let grey: Vec<u8> = image_decode::image_to_rgb8(&raw("32FC1", 5, 1, 20, &depth))
        .unwrap()
        .data
        .chunks(3)
        .map(|p| p[0])
        .collect();
    assert_eq!(grey, [0, 1, 255, 128, 0]);
}

#[test]
fn raw_bad_step_size_and_encoding() {
    let data = [0u8; 12];
    assert!(matches!(
        image_decode::image_to_rgb8(&raw("rgb8", 2, 2, 5, &data)),
        Err(Error::InvalidValue { .. })
    ));
    assert!(matches!(
        image_decode::image_to_rgb8(&raw("rgb8", 2, 3, 6, &data)),
        Err(Error::Truncated { needed: 18, len: 12, .. })
    ));
    assert!(matches!(
        image_decode::image_to_rgb8(&raw("yuv422", 2, 2, 4, &data)),
        Err(Error::UnsupportedEncoding { encoding }) if encoding == "yuv422"
    ));
    assert!(matches!(
        image_decode::image_to_rgb8(&raw("mono16", 0, 2, 0, &data)),
        Err(Error::InvalidValue { .. })
    ));
}

// =========================================================================================================
// MCAP containers (the lead adds truncated / corrupt container cases here)
