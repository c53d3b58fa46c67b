//! Model speed: the tiny forward pass per frame on CPU, and the SDA kernel alone on the paper's grid
//! (250 000 queries x 4 heads x 2 points) for comparison with `scripts/torch_reference.py bench`.

use candle_core::{DType, Device, Tensor};
use candle_nn::{VarBuilder, VarMap};
use criterion::{Criterion, criterion_group, criterion_main};
use humanoidpano::geometry::Isometry3;
use humanoidpano::model::input::BevQueries;
use humanoidpano::model::sampler::{SamplerPadding, sda_sample};
use humanoidpano::model::{HumanoidPano, ModelConfig};

fn tiny_forward(c: &mut Criterion) {
    let dev = Device::Cpu;
    let cfg = ModelConfig::tiny();
    let varmap = VarMap::new();
    let model = HumanoidPano::new(&cfg, VarBuilder::from_varmap(&varmap, DType::F32, &dev)).unwrap();
    // A room-like set of observed cells: floor everywhere within 4.5 m, walls on a 4 m square.
    let mut pts = Vec::new();
    for i in 0..400 {
        for j in 0..400 {
            let (x, y) = (-5.0 + i as f32 * 0.025, -5.0 + j as f32 * 0.025);
            let r = x.hypot(y);
            if r < 4.5 {
                pts.push(glam::Vec3::new(x, y, -1.2));
            }
            if (x.abs() - 4.0).abs() < 0.03 || (y.abs() - 4.0).abs() < 0.03 {
                pts.push(glam::Vec3::new(x, y, 0.7));
            }
        }
    }
    let queries = BevQueries::from_points(cfg.grid, &pts, &Isometry3::IDENTITY).unwrap();
    let qs = [queries.to_query_set(&dev).unwrap()];
    let images =
        Tensor::randn(0f32, 1.0, (1, cfg.input_channels(), cfg.image_height, cfg.image_width), &dev).unwrap();
    let mut group = c.benchmark_group("model");
    group.sample_size(20);
    group.bench_function(format!("tiny_forward_{}_queries", queries.len()), |b| {
        b.iter(|| model.forward(&images, &qs, false).unwrap())
    });
    group.finish();
}

fn sda_kernel(c: &mut Criterion) {
    let dev = Device::Cpu;
    let (fh, fw, heads, dh, points, nq) = (128usize, 256usize, 4usize, 32usize, 2usize, 250_000usize);
    let value = Tensor::randn(0f32, 1.0, (1, fh * fw, heads, dh), &dev).unwrap();
    let u = (Tensor::rand(0f32, 1.0, (1, nq, heads, points, 1), &dev).unwrap() * fw as f64).unwrap();
    let v = (Tensor::rand(0f32, 1.0, (1, nq, heads, points, 1), &dev).unwrap() * fh as f64).unwrap();
    let locations = Tensor::cat(&[u, v], 4).unwrap().contiguous().unwrap();
    let weights = Tensor::rand(0f32, 1.0, (1, nq, heads, points), &dev).unwrap();
    let mut group = c.benchmark_group("sda_kernel");
    group.sample_size(10);
    for pad in [SamplerPadding::Zeros, SamplerPadding::WrapColumns] {
        group.bench_function(format!("{pad:?}_250k_queries_4_heads_2_points"), |b| {
            b.iter(|| sda_sample(&value, &locations, &weights, fh, fw, pad).unwrap())
        });
    }
    group.finish();
}

criterion_group!(benches, tiny_forward, sda_kernel);
criterion_main!(benches);
