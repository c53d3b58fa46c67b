//! Export speed (frames/s) on the sample walks when present, and on the committed Livox + Insta360
//! fixture. `scripts/bench_export.sh` compares the CLI with `rerun mcap convert` on the same files.

use std::ops::ControlFlow;
use std::path::{Path, PathBuf};

use criterion::{Criterion, Throughput, criterion_group, criterion_main};
use recording::file::Recording;
use recording::frames::{FrameIndex, Topics};
use rerun_export::{ExportOptions, export};

fn inputs() -> Vec<PathBuf> {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
    [
        "sample_logs/walk_clean.mcap",
        "sample_logs/walk_miscalibrated.mcap",
        "tests/fixtures/livox_insta360.mcap",
    ]
    .iter()
    .map(|p| root.join(p))
    .filter(|p| p.exists())
    .collect()
}

fn bench_export(c: &mut Criterion) {
    let mut group = c.benchmark_group("export");
    group.sample_size(10);
    let out = std::env::temp_dir().join(format!("hpano-bench-export-{}.rrd", std::process::id()));
    let options = ExportOptions::default();
    for input in inputs() {
        let recording = Recording::open(&input).expect("open");
        let frames =
            FrameIndex::build(&recording, &Topics::default(), options.tolerance_ns).expect("frames").len();
        let name = input.file_stem().map(|s| s.to_string_lossy().into_owned()).unwrap_or_default();
        group.throughput(Throughput::Elements(frames as u64));
        group.bench_function(name, |b| {
            b.iter(|| {
                export(&recording, &options, &out, &mut |_, _| ControlFlow::Continue(())).expect("export")
            })
        });
    }
    group.finish();
    if out.exists() {
        std::fs::remove_file(&out).expect("remove the benchmark output");
    }
}

criterion_group!(benches, bench_export);
criterion_main!(benches);
