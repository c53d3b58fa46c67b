//! Decode throughput of `PointCloud2 -> LidarScan` for the livox_ros_driver2 layout (20 000-point scans,
//! the Mid-360's 10 Hz frame) and for the same points through the generic path (a 16-byte padded cloud).

use criterion::{Criterion, Throughput, criterion_group, criterion_main};
use glam::Vec3;
use humanoidpano::Isometry3;
use rand::{Rng as _, SeedableRng as _};
use rand_chacha::ChaCha8Rng;
use recording::msgs::{FieldType, Header, PointCloud2, PointField};
use recording::pointcloud::{LIVOX_LAYOUT, livox_point_bytes, scan_from_cloud};
use std::hint::black_box;

const POINTS: usize = 20_000;
const STAMP_NS: u64 = 1_700_000_000_000_000_000;

fn field(name: &str, offset: u32, datatype: FieldType) -> PointField {
    PointField { name: name.into(), offset, datatype, count: 1 }
}

fn livox_data() -> Vec<u8> {
    let mut rng = ChaCha8Rng::seed_from_u64(7);
    let mut data = Vec::with_capacity(POINTS * LIVOX_LAYOUT.point_step as usize);
    for i in 0..POINTS {
        let position = Vec3::from_array(std::array::from_fn(|_| rng.random_range(-40.0f32..40.0)));
        let intensity = rng.random_range(0..=255u8) as f32;
        let timestamp_ns = (STAMP_NS + 5_000 * i as u64) as f64;
        data.extend_from_slice(&livox_point_bytes(position, intensity, 0x10, (i % 4) as u8, timestamp_ns));
    }
    data
}

fn padded_data() -> Vec<u8> {
    let mut rng = ChaCha8Rng::seed_from_u64(8);
    let mut data = Vec::with_capacity(POINTS * 16);
    for _ in 0..POINTS {
        for _ in 0..4 {
            data.extend_from_slice(&rng.random_range(-40.0f32..40.0).to_le_bytes());
        }
    }
    data
}

fn cloud(fields: Vec<PointField>, point_step: u32, data: &[u8]) -> PointCloud2<'_> {
    PointCloud2 {
        header: Header { stamp_ns: STAMP_NS, frame_id: "livox_frame".into() },
        height: 1,
        width: POINTS as u32,
        fields,
        is_bigendian: false,
        point_step,
        row_step: point_step * POINTS as u32,
        data,
        is_dense: true,
        pose: Isometry3::IDENTITY,
    }
}

fn bench_decode(c: &mut Criterion) {
    let livox = livox_data();
    let livox_cloud = cloud(LIVOX_LAYOUT.point_fields(), LIVOX_LAYOUT.point_step, &livox);
    let padded = padded_data();
    let padded_cloud = cloud(
        vec![
            field("x", 0, FieldType::F32),
            field("y", 4, FieldType::F32),
            field("z", 8, FieldType::F32),
            field("intensity", 12, FieldType::F32),
        ],
        16,
        &padded,
    );
    let mut group = c.benchmark_group("pointcloud_decode");
    group.throughput(Throughput::Elements(POINTS as u64));
    group.bench_function("livox_ros_driver2_20k", |b| {
        b.iter(|| scan_from_cloud(black_box(&livox_cloud)).unwrap())
    });
    group.bench_function("generic_xyzi_16B_20k", |b| {
        b.iter(|| scan_from_cloud(black_box(&padded_cloud)).unwrap())
    });
    group.finish();
}

criterion_group!(benches, bench_decode);
criterion_main!(benches);
