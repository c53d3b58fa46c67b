//! Opening and indexing a >= 1 GB recording, and seek latency to random times.
//! The recording is made once by `synthetic::load` under `target/bench-data/` (or
//! `HPANO_LARGE_MCAP=path` to use another file).

use std::{hint::black_box, path::PathBuf, time::Duration};

use criterion::{Criterion, criterion_group, criterion_main};
use rand::{Rng as _, SeedableRng as _};
use recording::file::Recording;
use synthetic::load;

fn large_recording() -> PathBuf {
    if let Some(path) = std::env::var_os("HPANO_LARGE_MCAP") {
        return path.into();
    }
    let dir = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../target/bench-data");
    let path = dir.join("large_1gb.mcap");
    if !path.exists() {
        std::fs::create_dir_all(&dir).expect("bench-data dir");
        eprintln!("writing {} (once)...", path.display());
        load::write_large_recording(&path, load::LoadSpec::GIGABYTE, |_| {}).expect("generator");
    }
    path
}

fn open_and_seek(c: &mut Criterion) {
    let path = large_recording();
    let bytes = std::fs::metadata(&path).expect("recording").len();
    eprintln!("{}: {:.2} GB", path.display(), bytes as f64 * 1e-9);

    let mut group = c.benchmark_group("container");
    group.sample_size(20).measurement_time(Duration::from_secs(10));
    group.bench_function("open_and_index_1gb", |b| {
        b.iter(|| black_box(Recording::open(&path).expect("open")))
    });

    let recording = Recording::open(&path).expect("open");
    let (lidar, info) = recording.channel_by_topic("/livox/lidar").expect("lidar topic");
    let (start, end) = (info.first_log_time_ns.expect("scans"), info.last_log_time_ns.expect("scans"));
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(1);
    // Random times: almost every seek lands in a chunk that is not cached, so this includes decompression.
    group.bench_function("seek_random_and_read_scan", |b| {
        b.iter(|| {
            let t = rng.random_range(start..=end);
            let message = recording.message_at_or_before(lidar, t).expect("a scan before t");
            black_box(recording.read(message).expect("read").data.len())
        })
    });
    group.bench_function("seek_index_only", |b| {
        b.iter(|| {
            black_box(
                recording.message_at_or_before(lidar, rng.random_range(start..=end)).map(|m| m.log_time_ns),
            )
        })
    });
    group.finish();

    // Without the summary (a truncated or index-less file): every chunk is decompressed and scanned.
    let mut group = c.benchmark_group("container_linear");
    group.sample_size(10).measurement_time(Duration::from_secs(30));
    let options = recording::file::OpenOptions { force_linear_scan: true, strict: false };
    group.bench_function("open_linear_scan_1gb", |b| {
        b.iter(|| black_box(Recording::open_with(&path, options).expect("open")))
    });
    group.finish();
}

criterion_group!(benches, open_and_seek);
criterion_main!(benches);
