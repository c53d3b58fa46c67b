//! Accuracy and time-to-converge of the automatic camera-LiDAR refinement on synthetic walks
//! (`cargo bench -p synthetic --bench calib -- [--seeds N] [--frames N] [--width W] [--step S]`).
//! Every seed starts 3 deg and 10 cm off the truth; prints the error distribution and the time per run.

use std::time::Instant;

use humanoidpano::calib::{RefineOptions, error_deg_m, refine};
use synthetic::calib_scenario::{miscalibrate, world_frames};
use synthetic::{SynthConfig, World};

fn arg(args: &[String], name: &str, default: usize) -> usize {
    args.iter()
        .position(|a| a == name)
        .and_then(|k| args.get(k + 1))
        .and_then(|v| v.parse().ok())
        .unwrap_or(default)
}

fn percentile(sorted: &[f64], p: f64) -> f64 {
    if sorted.is_empty() {
        return f64::NAN;
    }
    sorted[((sorted.len() - 1) as f64 * p).round() as usize]
}

/// Prints the cost terms along yaw and x around the truth, and at the start (a diagnostic).
fn sweep(
    frames: &[humanoidpano::calib::CalibFrame],
    truth: &humanoidpano::Isometry3,
    init: &humanoidpano::Isometry3,
    width: u32,
) {
    use humanoidpano::calib::cost::{AlignmentCost, CostOptions};
    use humanoidpano::calib::perturb;
    let cost = AlignmentCost::new(frames, truth, width, CostOptions::default()).expect("cost");
    let t = cost.terms(init);
    println!("start: nid {:.5} edge {:.5}", t.nid, t.edge);
    for k in -6..=6 {
        let a = k as f64 * 0.25f64.to_radians();
        let ty = cost.terms(&perturb(truth, &[0.0, 0.0, a, 0.0, 0.0, 0.0]));
        let tx = cost.terms(&perturb(truth, &[0.0, 0.0, 0.0, k as f64 * 0.01, 0.0, 0.0]));
        let tz = cost.terms(&perturb(truth, &[0.0, 0.0, 0.0, 0.0, 0.0, k as f64 * 0.01]));
        println!(
            "{:+.2} deg yaw: nid {:.5} edge {:.5} | {:+} cm x: nid {:.5} edge {:.5} | z: nid {:.5} edge {:.5}",
            a.to_degrees(),
            ty.nid,
            ty.edge,
            k,
            tx.nid,
            tx.edge,
            tz.nid,
            tz.edge
        );
    }
}

fn main() {
    let args: Vec<String> = std::env::args().collect();
    // `cargo bench` passes `--bench`; a plain `cargo test --benches` run passes nothing we need to honour.
    let seeds = arg(&args, "--seeds", 5);
    let frames = arg(&args, "--frames", 24);
    let width = arg(&args, "--width", 1024) as u32;
    let step = arg(&args, "--step", 4);
    let first_seed = arg(&args, "--first-seed", 0) as u64;
    let mut rotation_errors = Vec::new();
    let mut translation_errors = Vec::new();
    let mut times = Vec::new();
    println!("seed  frames width  start(deg, cm)  end(deg, cm)  evaluations  seconds");
    for seed in first_seed..first_seed + seeds as u64 {
        let config =
            SynthConfig { seed, duration_s: (frames * step) as f64 / 10.0 + 0.5, ..Default::default() };
        let world = match World::new(config) {
            Ok(w) => w,
            Err(err) => {
                println!("seed {seed}: {err}");
                continue;
            }
        };
        let (calib_frames, truths) = world_frames(&world, 0, step, frames, width).expect("frames");
        let truth = truths[0];
        let init = miscalibrate(&truth, seed, 3.0, 0.10);
        let (d0, m0) = error_deg_m(&init, &truth);
        if args.iter().any(|a| a == "--sweep") {
            sweep(&calib_frames, &truth, &init, width);
            continue;
        }
        let started = Instant::now();
        let mut options = RefineOptions::default();
        if let Some(w) = args.iter().position(|a| a == "--edge-weight").and_then(|k| args.get(k + 1)) {
            options.cost.edge_weight = w.parse().expect("--edge-weight");
        }
        options.cost.bins = arg(&args, "--bins", options.cost.bins);
        let result = refine(&calib_frames, &init, &options, &mut |_| true).expect("refine");
        let secs = started.elapsed().as_secs_f64();
        let (d1, m1) = error_deg_m(&result.pano_from_lidar, &truth);
        println!(
            "{seed:4}  {:6} {width:5}  {d0:5.2} {:5.1}     {d1:6.3} {:6.2}  {:11}  {secs:7.1}",
            calib_frames.len(),
            m0 * 100.0,
            m1 * 100.0,
            result.evaluations
        );
        for l in &result.levels {
            println!(
                "        level w={} points={} edges={} evals={} cost {:.5} -> {:.5}",
                l.width, l.points, l.edge_points, l.evaluations, l.cost_start, l.cost_end
            );
        }
        rotation_errors.push(d1);
        translation_errors.push(m1 * 100.0);
        times.push(secs);
    }
    for v in [&mut rotation_errors, &mut translation_errors, &mut times] {
        v.sort_by(f64::total_cmp);
    }
    let n = rotation_errors.len();
    let within =
        rotation_errors.iter().zip(&translation_errors).filter(|(d, c)| **d <= 0.1 && **c <= 1.0).count();
    println!(
        "rotation error deg: median {:.3} p90 {:.3} max {:.3}; translation error cm: median {:.2} p90 {:.2} max {:.2}",
        percentile(&rotation_errors, 0.5),
        percentile(&rotation_errors, 0.9),
        percentile(&rotation_errors, 1.0),
        percentile(&translation_errors, 0.5),
        percentile(&translation_errors, 0.9),
        percentile(&translation_errors, 1.0)
    );
    println!(
        "within 0.1 deg and 1 cm: {within} of {n}; seconds to converge: median {:.1} max {:.1}",
        percentile(&times, 0.5),
        percentile(&times, 1.0)
    );
}
