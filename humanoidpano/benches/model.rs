//! Model speed: the tiny forward pass per frame on CPU (with its stages: backbone, view transform, decoder),
//! the MiT-B0 preset's beside it, one tiny training step, and the SDA kernel alone on the paper's grid (250 000 queries x 4 heads x 2
//! points) for comparison with `scripts/torch_reference.py bench`.
//!
//! On a shared machine wall time mostly measures the other processes; the `model_cpu` group reports the
//! CPU time the process itself spent per iteration (Linux schedstat, summed over its threads; run it with
//! `RAYON_NUM_THREADS=1` for the single-core cost).

use candle_core::{DType, Device, Tensor};
use candle_nn::{VarBuilder, VarMap};
use std::time::{Duration, Instant};

use criterion::{Criterion, criterion_group, criterion_main};
use humanoidpano::geometry::Isometry3;
use humanoidpano::model::input::BevQueries;
use humanoidpano::model::sampler::{SamplerPadding, sda_sample};
use humanoidpano::model::train::{Example, Trainer, TrainerParams, one_hot_targets};
use humanoidpano::model::{HumanoidPano, ModelConfig};

/// A room-like set of observed cells: floor everywhere within 4.5 m, walls on a 4 m square; the tiny
/// preset's ground queries (floor 1.2 m below the camera) fill the rest of the grid.
fn room_queries(cfg: &ModelConfig) -> BevQueries {
    room_queries_every(cfg, 0.025)
}

/// [`room_queries`] from points `step_m` apart (a step below the cell size observes every cell of the
/// room, as 360BEV's dense depth does).
fn room_queries_every(cfg: &ModelConfig, step_m: f32) -> BevQueries {
    let mut pts = Vec::new();
    let n = (10.0 / step_m).round() as usize;
    for i in 0..n {
        for j in 0..n {
            let (x, y) = (-5.0 + i as f32 * step_m, -5.0 + j as f32 * step_m);
            let r = x.hypot(y);
            if r < 4.5 {
                pts.push(glam::Vec3::new(x, y, -1.2));
            }
            if (x.abs() - 4.0).abs() < 0.03 || (y.abs() - 4.0).abs() < 0.03 {
                pts.push(glam::Vec3::new(x, y, 0.7));
            }
        }
    }
    BevQueries::from_points(cfg.grid, &pts, &Isometry3::IDENTITY, cfg.ground_queries.then_some(-1.2)).unwrap()
}

/// CPU time of this process so far (sum of its threads' run time), if the kernel reports it.
fn process_cpu_time() -> Option<Duration> {
    let mut total = 0u64;
    for task in std::fs::read_dir("/proc/self/task").ok()? {
        let stat = std::fs::read_to_string(task.ok()?.path().join("schedstat")).ok()?;
        total += stat.split_whitespace().next()?.parse::<u64>().ok()?;
    }
    Some(Duration::from_nanos(total))
}

/// Runs `f` `iters` times; returns the CPU time it took (wall time where schedstat is missing).
fn cpu_time_of(iters: u64, mut f: impl FnMut()) -> Duration {
    let (cpu0, wall0) = (process_cpu_time(), Instant::now());
    for _ in 0..iters {
        f();
    }
    match (cpu0, process_cpu_time()) {
        (Some(a), Some(b)) => b.saturating_sub(a),
        _ => wall0.elapsed(),
    }
}

/// The allocator policy `hpano` sets at start (app/src/alloc.rs has the why): glibc keeps freed memory mapped
/// (mmap threshold at its 32 MiB maximum, heap-top trim at 1 GiB). Set here after the default-malloc peer
/// ran, since it cannot be undone within the process.
fn keep_freed_memory() {
    // SAFETY: mallopt only sets one of glibc's malloc parameters; it takes no pointers.
    #[cfg(all(target_os = "linux", target_env = "gnu"))]
    unsafe {
        libc::mallopt(libc::M_MMAP_THRESHOLD, 32 << 20);
        libc::mallopt(libc::M_TRIM_THRESHOLD, 1 << 30);
    }
}

/// What the forward pass and its stages take: the query set, a random image, the flattened features, zero
/// BEV queries and a random BEV memory.
struct Inputs {
    qs: [humanoidpano::model::QuerySet; 1],
    images: Tensor,
    flat: Tensor,
    feature_hw: (usize, usize),
    bev_query: Tensor,
    memory: Tensor,
}

fn inputs(cfg: &ModelConfig, model: &HumanoidPano, queries: &BevQueries) -> Inputs {
    let dev = Device::Cpu;
    let qs = [queries.to_query_set(&dev).unwrap()];
    let images =
        Tensor::randn(0f32, 1.0, (1, cfg.input_channels(), cfg.image_height, cfg.image_width), &dev).unwrap();
    let features = model.features(&images, false).unwrap();
    let (_, e, fh, fw) = features.dims4().unwrap();
    let flat = features.flatten_from(2).unwrap().transpose(1, 2).unwrap().contiguous().unwrap();
    let (rows, cols) = (cfg.grid.rows, cfg.grid.cols);
    let bev_query = Tensor::zeros((1, rows * cols, e), DType::F32, &dev).unwrap();
    let memory = Tensor::randn(0f32, 1.0, (1, rows, cols, e), &dev).unwrap();
    Inputs { qs, images, flat, feature_hw: (fh, fw), bev_query, memory }
}

fn tiny_forward(c: &mut Criterion) {
    let dev = Device::Cpu;
    let cfg = ModelConfig::tiny();
    let varmap = VarMap::new();
    let model = HumanoidPano::new(&cfg, VarBuilder::from_varmap(&varmap, DType::F32, &dev)).unwrap();
    let queries = room_queries(&cfg);
    let Inputs { qs, images, flat, feature_hw: (fh, fw), bev_query, memory } = inputs(&cfg, &model, &queries);
    // The peer of the allocator setting `hpano` makes at start: the same pass under glibc's defaults,
    // measured before the setting (it cannot be undone within the process).
    let mut group = c.benchmark_group("model_cpu");
    group.sample_size(10);
    group.bench_function("tiny_forward_default_malloc", |b| {
        b.iter_custom(|n| cpu_time_of(n, || drop(model.forward(&images, &qs, false).unwrap())))
    });
    group.finish();
    keep_freed_memory();
    let mut group = c.benchmark_group("model");
    group.sample_size(20);
    group.bench_function(format!("tiny_forward_{}_queries", queries.len()), |b| {
        b.iter(|| model.forward(&images, &qs, false).unwrap())
    });
    group.bench_function("tiny_stage_backbone", |b| b.iter(|| model.features(&images, false).unwrap()));
    group.bench_function("tiny_stage_view_transform", |b| {
        b.iter(|| model.encoder.forward(&bev_query, &flat, &qs, (fh, fw), false).unwrap())
    });
    group.bench_function("tiny_stage_decoder", |b| b.iter(|| model.decoder.forward(&memory, false).unwrap()));
    group.finish();
    let mut group = c.benchmark_group("model_cpu");
    group.sample_size(10);
    group.bench_function("tiny_forward", |b| {
        b.iter_custom(|n| cpu_time_of(n, || drop(model.forward(&images, &qs, false).unwrap())))
    });
    group.bench_function("tiny_stage_backbone", |b| {
        b.iter_custom(|n| cpu_time_of(n, || drop(model.features(&images, false).unwrap())))
    });
    group.bench_function("tiny_stage_view_transform", |b| {
        b.iter_custom(|n| {
            cpu_time_of(n, || drop(model.encoder.forward(&bev_query, &flat, &qs, (fh, fw), false).unwrap()))
        })
    });
    group.bench_function("tiny_stage_decoder", |b| {
        b.iter_custom(|n| cpu_time_of(n, || drop(model.decoder.forward(&memory, false).unwrap())))
    });
    // The peer: 360BEV's undilated decoder of the same widths (the tiny preset before its dilations).
    let mut plain = cfg.decoder.clone();
    plain.dilations = [1; 4];
    let plain_decoder = humanoidpano::model::decoder::Decoder::new(
        &plain,
        cfg.embed_dims,
        cfg.n_classes,
        VarBuilder::from_varmap(&VarMap::new(), DType::F32, &dev),
    )
    .unwrap();
    group.bench_function("tiny_stage_decoder_undilated", |b| {
        b.iter_custom(|n| cpu_time_of(n, || drop(plain_decoder.forward(&memory, false).unwrap())))
    });
    group.finish();
}

/// The paper's MiT-B0 preset (1024 x 512 RGB, 500 x 500 cells of 0.02 m, 128-d queries, two PD layers,
/// 360BEV's decoder) on a room its dense depth observes nearly everywhere within 4.5 m (about 160 000 query
/// cells), CPU time of one forward pass and of its stages, beside the tiny preset's in the same run.
fn mit_b0_forward(c: &mut Criterion) {
    keep_freed_memory();
    let dev = Device::Cpu;
    let mut group = c.benchmark_group("model_cpu");
    group.sample_size(10);
    for cfg in [ModelConfig::tiny(), ModelConfig::mit_b0()] {
        let model =
            HumanoidPano::new(&cfg, VarBuilder::from_varmap(&VarMap::new(), DType::F32, &dev)).unwrap();
        let queries = room_queries_every(&cfg, cfg.grid.resolution_m * 0.9);
        let Inputs { qs, images, flat, feature_hw: (fh, fw), bev_query, memory } =
            inputs(&cfg, &model, &queries);
        let name = format!("{}_dense_{}_queries", cfg.name, queries.len());
        group.bench_function(format!("{name}/forward"), |b| {
            b.iter_custom(|n| cpu_time_of(n, || drop(model.forward(&images, &qs, false).unwrap())))
        });
        group.bench_function(format!("{name}/backbone"), |b| {
            b.iter_custom(|n| cpu_time_of(n, || drop(model.features(&images, false).unwrap())))
        });
        group.bench_function(format!("{name}/view_transform"), |b| {
            b.iter_custom(|n| {
                cpu_time_of(n, || {
                    drop(model.encoder.forward(&bev_query, &flat, &qs, (fh, fw), false).unwrap())
                })
            })
        });
        group.bench_function(format!("{name}/decoder"), |b| {
            b.iter_custom(|n| cpu_time_of(n, || drop(model.decoder.forward(&memory, false).unwrap())))
        });
    }
    group.finish();
}

fn tiny_train_step(c: &mut Criterion) {
    let dev = Device::Cpu;
    let cfg = ModelConfig::tiny();
    let mut trainer = Trainer::new(&cfg, TrainerParams::default()).unwrap();
    let queries = room_queries(&cfg);
    let labels: Vec<Option<u8>> = (0..cfg.grid.cell_count()).map(|k| Some((k % 3) as u8)).collect();
    let (target, mask) = one_hot_targets(&labels, cfg.n_classes, cfg.grid.rows, cfg.grid.cols, &dev).unwrap();
    let image =
        Tensor::randn(0f32, 1.0, (cfg.input_channels(), cfg.image_height, cfg.image_width), &dev).unwrap();
    let example = Example { image, queries: queries.to_query_set(&dev).unwrap(), target, mask };
    let mut group = c.benchmark_group("model");
    group.sample_size(10);
    group.bench_function("tiny_train_step_1_frame", |b| {
        b.iter(|| trainer.train_step(std::slice::from_ref(&example)).unwrap())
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

criterion_group!(benches, tiny_forward, tiny_train_step, sda_kernel, mit_b0_forward);
criterion_main!(benches);
