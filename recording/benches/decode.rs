//! Decode speed of big ROS 2 messages: an 8K JPEG-sized CompressedImage, a 500 x 500 BevMap, a 20 000-point
//! Livox CustomMsg and PointCloud2 (typed), and the generic decoder on the same BevMap and CustomMsg; and
//! of an Insta360 X4-sized panorama JPEG (5760 x 2880, q90, 4:2:0) in full and at 1/2, 1/4, 1/8.

use std::hint::black_box;
use std::time::Duration;

use criterion::{Criterion, criterion_group, criterion_main};
use recording::image_decode::{self, JpegBackend};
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

/// A textured 5760 x 2880 equirectangular-like image: smooth sky-to-ground gradients, sinusoidal
/// structure at several scales, 40 px edges and fine hash noise of +-4 levels (sensor-like grain), encoded
/// by libjpeg-turbo at q90 with 4:2:0 chroma as cameras write it.
fn panorama_jpeg(width: usize, height: usize) -> Vec<u8> {
    let mut pixels = Vec::with_capacity(width * height * 3);
    for y in 0..height {
        for x in 0..width {
            let (u, v) = (x as f32 / width as f32, y as f32 / height as f32);
            let waves = 24.0 * (u * 90.0).sin() * (v * 40.0).cos() + 12.0 * (u * 700.0 + v * 300.0).sin();
            let edge = if (x / 40 + y / 40) % 7 == 0 { 50.0 } else { 0.0 };
            let hash = (x as u32).wrapping_mul(0x9e37_79b1) ^ (y as u32).wrapping_mul(0x85eb_ca77);
            let noise = (hash >> 29) as f32 - 4.0;
            let base = [90.0 + 120.0 * v, 140.0 - 40.0 * v, 200.0 - 150.0 * v];
            for (c, b) in base.iter().enumerate() {
                pixels.push((b + waves * (1.0 - 0.3 * c as f32) + edge + noise).clamp(0.0, 255.0) as u8);
            }
        }
    }
    let image = turbojpeg::Image {
        pixels: &pixels[..],
        width,
        pitch: width * 3,
        height,
        format: turbojpeg::PixelFormat::RGB,
    };
    turbojpeg::compress(image, 90, turbojpeg::Subsamp::Sub2x2).unwrap().to_vec()
}

fn bench_panorama(c: &mut Criterion) {
    let jpeg = panorama_jpeg(5760, 2880);
    eprintln!("panorama JPEG 5760x2880 q90 4:2:0: {} bytes", jpeg.len());
    let image = CompressedImage { header: header(), format: "jpeg".into(), data: &jpeg };
    let mut group = c.benchmark_group("pano 5760x2880");
    group.sample_size(10).measurement_time(Duration::from_secs(4));
    group.bench_function("full image (zune-jpeg)", |b| {
        b.iter(|| image_decode::decode_rgb8(black_box(&image)).unwrap())
    });
    for denominator in [1, 2, 4, 8] {
        group.bench_function(format!("1/{denominator} libjpeg-turbo"), |b| {
            b.iter(|| {
                image_decode::decode_jpeg_with(JpegBackend::LibjpegTurbo, black_box(&jpeg), denominator)
                    .unwrap()
            })
        });
    }
    group.bench_function("1/4 jpeg-decoder", |b| {
        b.iter(|| image_decode::decode_jpeg_with(JpegBackend::JpegDecoder, black_box(&jpeg), 4).unwrap())
    });
    group.finish();
}

criterion_group!(benches, bench_decode, bench_panorama);
criterion_main!(benches);
