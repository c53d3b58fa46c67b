//! Speed of the synthetic world: panorama render at 1024 x 512 and 2048 x 1024, one Mid-360 scan, BEV truth.

use criterion::{Criterion, criterion_group, criterion_main};
use synthetic::{SynthConfig, World};

fn make_world() -> World {
    World::new(SynthConfig { seed: 1, duration_s: 2.0, ..SynthConfig::default() }).unwrap()
}

fn render(c: &mut Criterion) {
    let world = make_world();
    let mut group = c.benchmark_group("synth");
    group.sample_size(10);
    group.bench_function("panorama_1024x512", |b| b.iter(|| world.render_panorama(5, 1024)));
    group.bench_function("panorama_2048x1024", |b| b.iter(|| world.render_panorama(5, 2048)));
    group.bench_function("mid360_scan_20k", |b| b.iter(|| world.lidar_scan(5)));
    group.bench_function("bev_truth_200x200", |b| b.iter(|| world.bev_truth(5)));
    group.bench_function("world_new", |b| b.iter(make_world));
    group.finish();
}

criterion_group!(benches, render);
criterion_main!(benches);
