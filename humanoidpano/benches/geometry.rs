//! Criterion benchmarks of the geometric core: projection, depth z-buffer, BEV rasterisation, sphere rotation.

use std::hint::black_box;

use criterion::{Criterion, Throughput, criterion_group, criterion_main};
use glam::{DVec3, Vec3};
use humanoidpano::bev::{BevGrid, BevHeights, DEFAULT_Z_CLIP_M};
use humanoidpano::equirect::Equirect;
use humanoidpano::geometry::Isometry3;
use humanoidpano::image::RgbImage;
use humanoidpano::lidar::LidarPoint;
use humanoidpano::projection::{DepthImage, ProjectionOptions, Projector, rasterise_depth};
use humanoidpano::rotate::{rotate_rgb, sphere_rotation};
use rand::{Rng as _, SeedableRng as _};

fn cloud(n: usize, seed: u64) -> Vec<LidarPoint> {
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    (0..n)
        .map(|k| LidarPoint {
            position: Vec3::new(
                rng.random_range(-20.0..20.0),
                rng.random_range(-20.0..20.0),
                rng.random_range(-2.0..5.0),
            ),
            intensity: rng.random_range(0.0..255.0),
            time_offset_ns: k as i64 * 500,
        })
        .collect()
}

fn projector(width: u32) -> Projector {
    let pano_from_lidar = Isometry3::from_yaw_pitch_roll(0.01, -0.02, 0.03, DVec3::new(0.02, -0.01, 0.15));
    Projector::new(Equirect::from_height(width / 2), pano_from_lidar, ProjectionOptions::default()).unwrap()
}

fn bench_projection(c: &mut Criterion) {
    let mut group = c.benchmark_group("projection");
    let projector = projector(7680);
    for (name, n) in [("livox_20k", 20_000usize), ("dense_1m", 1_000_000)] {
        let points = cloud(n, 1);
        let mut out = Vec::with_capacity(n);
        group.throughput(Throughput::Elements(n as u64));
        group.bench_function(format!("project_into/{name}"), |b| {
            b.iter(|| {
                projector.project_into(black_box(&points), &mut out);
                black_box(out.len())
            })
        });
        let mut depth = DepthImage::new(2048, 1024).unwrap();
        projector.project_into(&points, &mut out);
        group.bench_function(format!("zbuffer_2048/{name}"), |b| {
            b.iter(|| {
                depth.clear();
                black_box(rasterise_depth(black_box(&out), projector.equirect(), &mut depth))
            })
        });
    }
    group.finish();
}

fn bench_bev(c: &mut Criterion) {
    let mut group = c.benchmark_group("bev");
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(2);
    let points: Vec<Vec3> = (0..1_000_000)
        .map(|_| {
            Vec3::new(rng.random_range(-6.0..6.0), rng.random_range(-6.0..6.0), rng.random_range(-1.6..1.2))
        })
        .collect();
    let mut heights = BevHeights::empty(BevGrid::PAPER).unwrap();
    group.throughput(Throughput::Elements(points.len() as u64));
    group.bench_function("rasterise_1m/500x500", |b| {
        b.iter(|| {
            heights.height_m.fill(0.0);
            heights.observed.fill(false);
            black_box(heights.accumulate(black_box(&points), DEFAULT_Z_CLIP_M))
        })
    });
    group.finish();
}

fn bench_rotation(c: &mut Criterion) {
    let mut group = c.benchmark_group("rotate");
    group.sample_size(10);
    let rotation = sphere_rotation(0.1, -0.05, 0.0);
    for (w, h) in [(2048u32, 1024u32), (5760, 2880)] {
        let mut img = RgbImage::new(w, h).unwrap();
        for (k, b) in img.data.iter_mut().enumerate() {
            *b = (k * 7 % 251) as u8;
        }
        group.throughput(Throughput::Elements(w as u64 * h as u64));
        group.bench_function(format!("rgb/{w}x{h}"), |b| {
            b.iter(|| black_box(rotate_rgb(black_box(&img), rotation)))
        });
    }
    group.finish();
}

criterion_group!(benches, bench_projection, bench_bev, bench_rotation);
criterion_main!(benches);
