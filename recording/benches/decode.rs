//! Decode speed of big ROS 2 messages: an 8K JPEG-sized CompressedImage, a 500 x 500 BevMap, a 20 000-point
//! Livox CustomMsg and PointCloud2 (typed), and the generic decoder on the same BevMap and CustomMsg.

use std::hint::black_box;

use criterion::{Criterion, criterion_group, criterion_main};
use recording::msgs::decode::{decode_generic, decode_message};
use recording::msgs::ros2::{self, Ros2Message};
use recording::msgs::types::{BevMap, CompressedImage, Header, LivoxCustomMsg, LivoxPoint, PointCloud2};
use recording::pointcloud::LIVOX_LAYOUT;

fn header() -> Header {
    Header { stamp_ns: 1_700_000_000_000_000_000, frame_id: "pano".into() }
}

fn bench_decode(c: &mut Criterion) {
    let jpeg = vec![0x5Au8; 6 << 20];
    let image =
        ros2::encode(&CompressedImage { header: header(), format: "jpeg".into(), data: &jpeg }).unwrap();

    let cells = 500 * 500;
    let bev = BevMap {
        header: header(),
        map_frame_id: "bev".into(),
        parent_from_bev: None,
        rows: 500,
        cols: 500,
        resolution_m: 0.02,
        labels: (0..cells).map(|i| (i % 21) as u8).collect(),
        observed: vec![1; cells],
        heights: (0..cells).map(|i| i as f32 * 1e-5).collect(),
        confidence: vec![0.9; cells],
    };
    let bev_bytes = ros2::encode(&bev).unwrap();

    let livox = LivoxCustomMsg {
        header: header(),
        timebase: 1,
        point_num: 20_000,
        lidar_id: 1,
        rsvd: [0; 3],
        points: (0..20_000)
            .map(|i| LivoxPoint { offset_time: i, x: 1.0, y: 2.0, z: 3.0, reflectivity: 9, tag: 0, line: 1 })
            .collect(),
    };
    let livox_bytes = ros2::encode(&livox).unwrap();

    let cloud_data = vec![0u8; LIVOX_LAYOUT.point_step as usize * 20_000];
    let cloud = LIVOX_LAYOUT.cloud(header(), &cloud_data);
    let cloud_bytes = ros2::encode(&cloud).unwrap();

    let typed = |name: &str, bytes: &[u8]| {
        decode_message(black_box(name), "ros2msg", &[], "cdr", black_box(bytes)).unwrap();
    };
    c.bench_function("typed CompressedImage 6 MiB", |b| {
        b.iter(|| typed(CompressedImage::SCHEMA_NAME, &image))
    });
    c.bench_function("typed BevMap 500x500", |b| b.iter(|| typed(BevMap::SCHEMA_NAME, &bev_bytes)));
    c.bench_function("typed Livox CustomMsg 20k", |b| {
        b.iter(|| typed(LivoxCustomMsg::SCHEMA_NAME, &livox_bytes))
    });
    c.bench_function("typed PointCloud2 20k", |b| b.iter(|| typed(PointCloud2::SCHEMA_NAME, &cloud_bytes)));
    let generic = |name: &str, text: &str, bytes: &[u8]| {
        decode_generic(black_box(name), "ros2msg", text.as_bytes(), "cdr", black_box(bytes)).unwrap();
    };
    c.bench_function("generic BevMap 500x500", |b| {
        b.iter(|| generic(BevMap::SCHEMA_NAME, BevMap::schema_text(), &bev_bytes))
    });
    c.bench_function("generic Livox CustomMsg 20k", |b| {
        b.iter(|| generic(LivoxCustomMsg::SCHEMA_NAME, LivoxCustomMsg::schema_text(), &livox_bytes))
    });
}

criterion_group!(benches, bench_decode);
criterion_main!(benches);
