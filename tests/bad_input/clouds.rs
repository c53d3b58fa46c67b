//! `PointCloud2 -> LidarScan` on hand-built and random layouts: exact results, typed errors, no panics.
//! Must not test wire decoding (that is `protobuf` and the round trips).

use glam::Vec3;
use humanoidpano::Isometry3;
use recording::Error;
use recording::msgs::{FieldType, PointCloud2, PointField};
use recording::pointcloud::{self, CloudLayout, LIVOX_LAYOUT, TimeKind};

use super::{STAMP_NS, f32_le, garbage, header};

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
    let point =
        |timestamp: f64| pointcloud::livox_point_bytes(Vec3::new(1.0, 2.0, 3.0), 50.0, 0, 1, timestamp);
    let fields = LIVOX_LAYOUT.point_fields();
    let stamp_s = STAMP_NS as f64 / 1e9;
    let seconds = point(stamp_s + 0.01);
    let scan =
        pointcloud::scan_from_cloud(&cloud_of(fields.clone(), LIVOX_LAYOUT.point_step, 1, 1, &seconds))
            .unwrap();
    // f64 seconds near 1.7e9 resolve to ~240 ns.
    assert!((scan.points[0].time_offset_ns - 10_000_000).abs() < 1_000, "{}", scan.points[0].time_offset_ns);
    let ns = point((STAMP_NS + 20_000_000) as f64);
    let scan = pointcloud::scan_from_cloud(&cloud_of(fields, LIVOX_LAYOUT.point_step, 1, 1, &ns)).unwrap();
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
    assert!(matches!(
        pointcloud::scan_from_cloud(&cloud),
        Err(Error::RowOverrunsRowStep { point_step: 12, width: 4, row_step: 40 })
    ));

    let cloud = cloud_of(xyz(), 12, 6, 1, &data);
    assert!(matches!(pointcloud::scan_from_cloud(&cloud), Err(Error::Truncated { needed: 72, len: 64, .. })));

    let no_z = vec![field("x", 0, FieldType::F32), field("y", 4, FieldType::F32)];
    match pointcloud::scan_from_cloud(&cloud_of(no_z, 12, 1, 1, &data)) {
        Err(Error::MissingField { field, available }) => {
            assert_eq!((field.as_str(), available.as_str()), ("z", "x, y"))
        }
        other => panic!("expected MissingField, got {other:?}"),
    }

    // 2^32 - 1 squared points: refused before any allocation, whatever the data.
    let mut absurd = cloud_of(xyz(), 12, u32::MAX, u32::MAX, &data);
    absurd.row_step = u32::MAX;
    assert!(matches!(pointcloud::scan_from_cloud(&absurd), Err(Error::TooManyPoints { .. })));

    // An empty cloud is fine.
    let scan = pointcloud::scan_from_cloud(&cloud_of(xyz(), 12, 0, 0, &[])).unwrap();
    assert!(scan.points.is_empty());
}

#[test]
fn random_layouts_never_panic() {
    let names = ["x", "y", "z", "intensity", "t", "time", "timestamp", "offset_time"];
    for seed in 0..3_000u64 {
        let g = garbage(seed, 64);
        let fields = names
            .iter()
            .enumerate()
            .map(|(i, name)| PointField {
                name: (*name).into(),
                offset: u32::from(g[i] % 40),
                datatype: FieldType::ALL[usize::from(g[8 + i]) % FieldType::ALL.len()],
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
