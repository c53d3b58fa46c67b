//! Camera-LiDAR calibration end to end on `hpano synth` recordings written inside the test: automatic
//! refinement back to the truth in the file, the robust point-pair solve, export round trips, and the
//! corrected-`/tf_static` copy (the input untouched).

use std::path::Path;
use std::time::Instant;

use anyhow::{Context as _, Result};
use humanoidpano::Isometry3;
use humanoidpano::calib::confidence::WeakReason;
use humanoidpano::calib::cost::CostOptions;
use humanoidpano::calib::pairs::{PairSolveOptions, PointPair, solve_pairs};
use humanoidpano::calib::{RefineOptions, error_deg_m};
use pipeline::calib::files::{self, Extrinsic};
use pipeline::calib::{camera_stitch, evenly_spaced, refine_recording, write_corrected_copy};
use rand::{Rng as _, SeedableRng as _};
use recording::file::Recording;
use recording::frames::{FrameIndex, Topics, load_frame, load_transforms};
use synthetic::calib_scenario::miscalibrate;
use synthetic::{Realism, RecordOptions, SynthConfig, World, record, truth_pano_from_lidar};

/// Writes a short synthetic walk whose recorded extrinsic is exactly `rotation_deg` / `translation_m` off.
fn miscalibrated_recording(
    path: &Path,
    seed: u64,
    seconds: f64,
    width: u32,
    rotation_deg: f64,
    translation_m: f64,
) -> Result<Isometry3> {
    imperfect_recording(path, seed, seconds, width, rotation_deg, translation_m, Realism::default())
}

/// [`miscalibrated_recording`] of a rig with the imperfections `realism`.
fn imperfect_recording(
    path: &Path,
    seed: u64,
    seconds: f64,
    width: u32,
    rotation_deg: f64,
    translation_m: f64,
    realism: Realism,
) -> Result<Isometry3> {
    let world = World::new(SynthConfig { seed, duration_s: seconds, realism, ..Default::default() })?;
    let truth = world.pano_from_lidar(world.frame_stamp_ns(0));
    let recorded = miscalibrate(&truth, seed, rotation_deg, translation_m);
    let options = RecordOptions {
        pano_width: width,
        miscalibration: Some(recorded * truth.inverse()),
        ..RecordOptions::default()
    };
    record(&world, path, &options, &mut |_| {})?;
    Ok(truth)
}

struct Opened {
    rec: Recording,
    index: FrameIndex,
    tf: recording::tf::TfBuffer,
    recorded: Isometry3,
}

fn open(path: &Path) -> Result<Opened> {
    let rec = Recording::open(path)?;
    let topics = Topics::default();
    let index = FrameIndex::build(&rec, &topics, recording::frames::PAIRING_TOLERANCE_NS)?;
    let tf = load_transforms(&rec, &topics)?;
    let recorded = load_frame(&rec, &index, 0, &tf)?.pano_from_lidar.context("recorded extrinsic")?;
    Ok(Opened { rec, index, tf, recorded })
}

#[test]
fn refinement_recovers_the_truth_of_miscalibrated_synth_recordings() -> Result<()> {
    let dir = tempfile::tempdir()?;
    let mut report = Vec::new();
    for seed in [1u64, 4] {
        let path = dir.path().join(format!("seed{seed}.mcap"));
        let truth = miscalibrated_recording(&path, seed, 1.2, 1024, 3.0, 0.10)?;
        let o = open(&path)?;
        let stored = truth_pano_from_lidar(&o.rec).context("hpano.truth")??;
        let (dt, mt) = error_deg_m(&stored, &truth);
        assert!(dt < 1e-9 && mt < 1e-12, "hpano.truth holds the world's extrinsic");
        let (d0, m0) = error_deg_m(&o.recorded, &truth);
        assert!((d0 - 3.0).abs() < 1e-6 && (m0 - 0.10).abs() < 1e-6, "recorded {d0} deg {m0} m off");
        let indices = evenly_spaced(o.index.len(), 12);
        let started = Instant::now();
        let mut last = (0, 0);
        let (result, evaluations) = refine_recording(
            &o.rec,
            &o.index,
            &o.tf,
            &indices,
            &o.recorded,
            0.0,
            &RefineOptions::default(),
            "odom",
            &mut |pass, p| {
                assert!((pass, p.evaluation) > last && p.best_cost.is_finite());
                last = (pass, p.evaluation);
                true
            },
        )?;
        let (d1, m1) = error_deg_m(&result.pano_from_lidar, &truth);
        report.push(format!(
            "seed {seed}: {d1:.3} deg {:.2} cm after {} evaluations, {:.1} s",
            m1 * 100.0,
            evaluations,
            started.elapsed().as_secs_f64()
        ));
        assert!(d1 <= 0.1 && m1 <= 0.01, "seed {seed}: ended {d1} deg {m1} m from the truth");
        assert!(result.final_terms.nid < result.initial_terms.nid);
        // The cost curve is the best-so-far: it never rises.
        assert!(
            result.curve.windows(2).all(|w| w[0].level != w[1].level || w[1].best_cost <= w[0].best_cost)
        );
    }
    eprintln!("{}", report.join("\n"));
    Ok(())
}

/// The camera's time offset estimated with the extrinsic, on a walk whose camera stamps run 35 ms late
/// (1 deg and 3 cm off at the start): within 2 ms, 0.1 deg and 1 cm of the truth, while the extrinsic alone,
/// with the offset taken as 0, ends farther off. The `--realistic` world is reported, not asserted
/// (issue 18 is open for it).
#[test]
fn spatiotemporal_refinement_recovers_the_camera_time_offset() -> Result<()> {
    let dir = tempfile::tempdir()?;
    let mut report = Vec::new();
    let late = Realism { time_offset_ms: 35.0, ..Realism::default() };
    for (name, realism, estimate) in [
        ("late camera", late, true),
        ("late camera, offset fixed at 0", late, false),
        ("realistic", Realism::REALISTIC, true),
    ] {
        let path = dir.path().join(format!("{}.mcap", report.len()));
        let truth = imperfect_recording(&path, 1, 2.0, 1024, 1.0, 0.03, realism)?;
        let started = Instant::now();
        let result = refine_timed(&path, estimate)?;
        let (deg, m) = error_deg_m(&result.pano_from_lidar, &truth);
        let dt_ms = result.time_offset_s * 1e3 - realism.time_offset_ms;
        report.push(format!(
            "{name}: {deg:.3} deg {:.2} cm, time offset {:.2} ms ({dt_ms:+.2} ms), {:.1} s",
            m * 100.0,
            result.time_offset_s * 1e3,
            started.elapsed().as_secs_f64()
        ));
        match (realism == late, estimate) {
            (true, true) => assert!(dt_ms.abs() <= 2.0 && deg <= 0.1 && m <= 0.01, "{}", report.join("\n")),
            (true, false) => {
                assert_eq!(result.time_offset_s, 0.0, "a fixed offset stays");
                assert!(deg > 0.1 || m > 0.01, "{}", report.join("\n"));
            }
            _ => assert!(result.final_terms.nid < result.initial_terms.nid),
        }
    }
    eprintln!("{}", report.join("\n"));
    Ok(())
}

/// Refines `path`'s recorded extrinsic over 10 frames, with the time offset (from 0) when `time_offset`
/// (else kept at 0), the readout as recorded.
fn refine_timed(path: &Path, time_offset: bool) -> Result<humanoidpano::calib::RefineResult> {
    let o = open(path)?;
    let indices = evenly_spaced(o.index.len(), 10);
    let options = RefineOptions {
        time_offset,
        readout_s: o.rec.camera_readout_s().unwrap_or(0.0),
        cost: CostOptions { stitch: camera_stitch(&o.rec)?, ..RefineOptions::default().cost },
        ..RefineOptions::default()
    };
    let (result, _) = refine_recording(
        &o.rec,
        &o.index,
        &o.tf,
        &indices,
        &o.recorded,
        0.0,
        &options,
        "odom",
        &mut |_, _| true,
    )?;
    Ok(result)
}

/// Records `world` with the extrinsic `recorded` on /tf_static (1024-wide panoramas).
fn record_with(world: &World, path: &Path, recorded: &Isometry3) -> Result<()> {
    let truth = world.pano_from_lidar(world.frame_stamp_ns(0));
    let options = RecordOptions {
        pano_width: 1024,
        miscalibration: Some(*recorded * truth.inverse()),
        ..RecordOptions::default()
    };
    record(world, path, &options, &mut |_| {})?;
    Ok(())
}

/// The verdict says "weak" for a robot standing still (the time offset moves no point: it gets no
/// uncertainty bound) and for a start turned 90 deg about the vertical (a local minimum that a start
/// elsewhere beats); a late camera on a walk is trustworthy, and its uncertainty covers the true error of
/// every parameter (within 3 sigma).
#[test]
fn the_verdict_is_weak_without_motion_or_far_from_the_basin() -> Result<()> {
    let dir = tempfile::tempdir()?;
    let late = Realism { time_offset_ms: 35.0, ..Realism::default() };
    let mut report = Vec::new();

    // A walk: trustworthy, and the sigmas cover the errors.
    let path = dir.path().join("walk.mcap");
    let truth = imperfect_recording(&path, 1, 2.0, 1024, 1.0, 0.03, late)?;
    let result = refine_timed(&path, true)?;
    let a = result.assessment.clone().context("assessed")?;
    let u = a.uncertainty.context("uncertainty")?;
    let e = humanoidpano::calib::delta_between(&truth, &result.pano_from_lidar);
    let dt = result.time_offset_s - 0.035;
    report.push(format!("walk: {a:?}, error {e:?}, {:+.2} ms", dt * 1e3));
    assert!(a.trustworthy(), "{}", report.join("\n"));
    let t = u.translation_m.context("translation sigma")?;
    let sigmas = [u.rotation_deg.map(f64::to_radians), t].concat();
    for (k, (err, sigma)) in e.iter().zip(&sigmas).enumerate() {
        assert!(err.abs() <= 3.0 * sigma, "parameter {k}: {err} vs sigma {sigma}\n{}", report.join("\n"));
    }
    let st = u.time_offset_s.context("time sigma")?;
    assert!(st.is_finite() && dt.abs() <= 3.0 * st, "{}", report.join("\n"));

    // Standing still: the time offset is unobservable.
    let path = dir.path().join("still.mcap");
    let mut world =
        World::new(SynthConfig { seed: 1, duration_s: 1.0, realism: late, ..Default::default() })?;
    world.walk.speed_mps = 0.0;
    world.walk.gait.step_hz = 0.0;
    let truth = world.pano_from_lidar(world.frame_stamp_ns(0));
    record_with(&world, &path, &miscalibrate(&truth, 1, 1.0, 0.03))?;
    let result = refine_timed(&path, true)?;
    let a = result.assessment.clone().context("assessed")?;
    report.push(format!("standing still: {a:?}"));
    assert!(
        a.reasons.iter().any(|r| matches!(r, WeakReason::TooLittleMotion { .. })),
        "{}",
        report.join("\n")
    );
    let st = a.uncertainty.and_then(|u| u.time_offset_s);
    assert!(st.is_some_and(f64::is_infinite), "{}", report.join("\n"));

    // Turned 90 deg about the vertical: the refinement ends in a local minimum, and says so.
    let path = dir.path().join("far.mcap");
    let world = World::new(SynthConfig { seed: 3, duration_s: 1.2, realism: late, ..Default::default() })?;
    let truth = world.pano_from_lidar(world.frame_stamp_ns(0));
    let far = humanoidpano::calib::perturb(&truth, &[0.0, 0.0, 90f64.to_radians(), 0.05, -0.05, 0.05]);
    record_with(&world, &path, &far)?;
    let result = refine_timed(&path, true)?;
    let a = result.assessment.clone().context("assessed")?;
    let (deg, m) = error_deg_m(&result.pano_from_lidar, &truth);
    report.push(format!("90 deg off: ended {deg:.2} deg {:.1} cm, {a:?}", m * 100.0));
    assert!(deg > 10.0, "the probe check needs a local minimum here: {}", report.join("\n"));
    assert!(a.reasons.iter().any(|r| matches!(r, WeakReason::OutsideBasin { .. })), "{}", report.join("\n"));
    eprintln!("{}", report.join("\n"));
    Ok(())
}

#[test]
fn point_pairs_from_a_synth_frame_recover_the_extrinsic_and_reject_outliers() -> Result<()> {
    let world = World::new(SynthConfig { seed: 2, duration_s: 0.2, ..Default::default() })?;
    let truth = world.pano_from_lidar(world.frame_stamp_ns(0));
    let scan = world.lidar_scan(0).scan;
    let eq = humanoidpano::Equirect::new(2048, 1024);
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(9);
    // 24 picks of real scan points with 1.5 px of picking noise, 6 of them gross mistakes.
    let mut pairs = Vec::new();
    for k in 0..24 {
        let p = scan.points[rng.random_range(0..scan.points.len())].position.as_dvec3();
        let (mut u, mut v) = eq.direction_to_pixel(truth * p);
        u += rng.random_range(-1.5..1.5);
        v += rng.random_range(-1.5..1.5);
        if k % 4 == 0 {
            u = (u + rng.random_range(60.0..400.0)) % 2048.0;
        }
        pairs.push(PointPair { u, v, point_in_lidar: p });
    }
    let init = miscalibrate(&truth, 2, 3.0, 0.1);
    let s = solve_pairs(&pairs, eq, Some(&init), &PairSolveOptions::default())?;
    let (deg, m) = error_deg_m(&s.pano_from_lidar, &truth);
    assert!(deg < 0.15, "{deg} deg {m} m");
    for (k, r) in s.residuals.iter().enumerate() {
        assert_eq!(r.inlier, k % 4 != 0, "pair {k}: {r:?}");
        if r.inlier {
            assert!(r.pixels < 4.0 && r.angle_deg < 0.7, "pair {k}: {r:?}");
        }
    }
    Ok(())
}

#[test]
fn exports_parse_back_and_the_corrected_copy_carries_the_new_extrinsic() -> Result<()> {
    let dir = tempfile::tempdir()?;
    let input = dir.path().join("in.mcap");
    let truth = miscalibrated_recording(&input, 3, 0.3, 64, 2.0, 0.05)?;
    let before = std::fs::read(&input)?;
    let estimate = humanoidpano::calib::perturb(&truth, &[1e-3, -2e-3, 5e-4, 0.002, -0.001, 0.003]);
    let e = Extrinsic::pano_from_lidar(estimate);
    let close = |a: &Isometry3| {
        let (deg, m) = error_deg_m(a, &estimate);
        deg < 1e-9 && m < 1e-12
    };
    assert!(close(&files::from_json(&files::to_json(&e, None))?.parent_from_child));
    assert!(close(&files::from_urdf_joint(&files::to_urdf_joint(&e))?.parent_from_child));
    assert!(close(
        &files::from_static_transform_publisher(&files::to_static_transform_publisher(&e))?.parent_from_child
    ));
    let koide = serde_json::json!({"results": {"T_lidar_camera": files::koide3_t_lidar_camera(&estimate)}});
    assert!(close(&files::from_json(&koide.to_string())?.parent_from_child));

    let output = dir.path().join("out.mcap");
    let (_, correction) = write_corrected_copy(
        &input,
        &output,
        &Topics::default(),
        "pano",
        "livox_frame",
        &estimate,
        0.0,
        Default::default(),
    )?;
    assert_eq!(std::fs::read(&input)?, before, "the input is never modified");
    assert_eq!(
        (correction.parent_frame.as_str(), correction.child_frame.as_str()),
        ("base_link", "livox_frame")
    );
    let o = open(&output)?;
    assert!(close(&o.recorded), "copy carries {:?}", o.recorded);
    assert!(o.rec.metadata_named("hpano.calib").is_some());
    // Everything else is as it was: same frames, the camera mount unchanged.
    let i = open(&input)?;
    assert_eq!(o.index.len(), i.index.len());
    let mount = |t: &recording::tf::TfBuffer| t.lookup("base_link", "pano", 0);
    assert_eq!(mount(&o.tf)?, mount(&i.tf)?);
    assert!(
        write_corrected_copy(
            &input,
            &input,
            &Topics::default(),
            "pano",
            "livox_frame",
            &estimate,
            0.0,
            Default::default()
        )
        .is_err()
    );
    assert_eq!(std::fs::read(&input)?, before);
    // With a time offset the panorama stamps move back by it; the scans and the log times stay.
    let shifted = dir.path().join("shifted.mcap");
    write_corrected_copy(
        &input,
        &shifted,
        &Topics::default(),
        "pano",
        "livox_frame",
        &estimate,
        0.035,
        Default::default(),
    )?;
    let s = open(&shifted)?;
    assert_eq!(s.index.len(), i.index.len());
    for k in 0..i.index.len() {
        let (a, b) = (load_frame(&i.rec, &i.index, k, &i.tf)?, load_frame(&s.rec, &s.index, k, &s.tf)?);
        assert_eq!(a.pano_stamp_ns - b.pano_stamp_ns, 35_000_000, "frame {k}");
        let stamp = |f: &recording::frames::Frame| f.scan.as_ref().map(|s| s.stamp_ns);
        assert_eq!(stamp(&a), stamp(&b));
    }
    let log_times = |r: &Recording| r.all_messages().iter().map(|m| m.log_time_ns).collect::<Vec<_>>();
    assert_eq!(log_times(&s.rec), log_times(&i.rec));
    assert!(
        write_corrected_copy(
            &input,
            &dir.path().join("x.mcap"),
            &Topics::default(),
            "pano",
            "livox_frame",
            &estimate,
            f64::NAN,
            Default::default()
        )
        .is_err()
    );
    Ok(())
}

/// Drift, scored: on walks whose camera mount drifts (`--drift-deg`), each frame's tracked rotation (the
/// viewer's drift run: each frame with its two neighbours, warm-started frame to frame) follows the true per-frame extrinsic
/// the recording carries on `/synth/truth/tf` (read back from the file, for scoring only). A realistic walk's
/// scans are de-skewed for the time offset a spatiotemporal refinement found first.
#[test]
fn tracked_drift_follows_the_truth_topic() -> Result<()> {
    use pipeline::calib::{DriftOptions, drift_over_recording};
    let dir = tempfile::tempdir()?;
    let mut report = Vec::new();
    let mut errors = Vec::new();
    let mut realistic_errors = Vec::new();
    for (seed, realism) in [(2, Realism::default()), (5, Realism::default()), (2, Realism::REALISTIC)] {
        let path = dir.path().join(format!("drift{seed}.mcap"));
        let world =
            World::new(SynthConfig { seed, duration_s: 3.0, drift_deg: 1.5, realism, ..Default::default() })?;
        let truth0 = world.pano_from_lidar(world.frame_stamp_ns(0));
        record_with(&world, &path, &truth0)?;
        let o = open(&path)?;
        let truth =
            synthetic::truth::truth_drift(&o.rec).context("a drift recording has its truth topic")??;
        assert_eq!(truth.len(), o.index.len(), "one truth per frame");
        // A realistic camera runs late: its offset comes from a spatiotemporal refinement first (as a user
        // calibrates before a drift run); the scans are then de-skewed for it.
        let time_offset_s =
            if realism == Realism::default() { 0.0 } else { refine_timed(&path, true)?.time_offset_s };
        let readout_s = o.rec.camera_readout_s().unwrap_or(0.0);
        let options = DriftOptions {
            frames: 10,
            track: true,
            width_px: 1024,
            time_offset_s,
            readout_s,
            stitch: camera_stitch(&o.rec)?,
            ..Default::default()
        };
        let mut steps = Vec::new();
        drift_over_recording(
            &o.rec,
            &o.index,
            &o.tf,
            &o.recorded,
            &options,
            "odom",
            &mut |s| steps.push(s),
            &|| false,
        )?;
        assert_eq!(steps.len(), 10);
        let mut largest_truth = 0.0f64;
        for step in &steps {
            let t = synthetic::truth::truth_at(&truth, step.score.stamp_ns).context("truth")?;
            let true_deg = humanoidpano::calib::rotation_vector_deg(&o.recorded, &t);
            let tracked = step.score.rotation_vector_deg.context("tracked")?;
            let err = (0..3).map(|k| (tracked[k] - true_deg[k]).powi(2)).sum::<f64>().sqrt();
            let size = true_deg.iter().map(|x| x * x).sum::<f64>().sqrt();
            largest_truth = largest_truth.max(size);
            report.push(format!(
                "seed {seed} frame {:>2}: truth {size:.3} deg, tracked {:.3} deg, error {err:.3} deg",
                step.index,
                step.score.rotation_offset_deg.unwrap_or(f64::NAN)
            ));
            if realism == Realism::default() { errors.push(err) } else { realistic_errors.push(err) }
        }
        assert!(largest_truth > 0.3, "the mount drifts: {largest_truth} deg\n{}", report.join("\n"));
    }
    errors.sort_by(f64::total_cmp);
    let (median, worst) = (errors[errors.len() / 2], errors[errors.len() - 1]);
    report.push(format!(
        "tracking error over {} frames: median {median:.3} deg, worst {worst:.3} deg",
        errors.len()
    ));
    realistic_errors.sort_by(f64::total_cmp);
    let (r_median, r_worst) =
        (realistic_errors[realistic_errors.len() / 2], realistic_errors[realistic_errors.len() - 1]);
    report.push(format!("realistic: median {r_median:.3} deg, worst {r_worst:.3} deg"));
    eprintln!("{}", report.join("\n"));
    // Measured on the realistic walk (16 x 8 regions, the rolling shutter and the stitch): median 0.154 deg,
    // worst 0.595 deg (the last frames lose part of the drift) with the 39.9 ms the refinement found on
    // this drifting walk; with the true 35 ms (by `hpano drift`) 0.107 / 0.167 deg. Before the regions,
    // the readout and the stitch: 0.198 / 0.889 deg.
    assert!(r_median <= 0.3, "{}", report.join("\n"));
    // Measured: median 0.061 deg, worst 0.133 deg with 16 x 8 regions (0.085 / 0.196 deg with one
    // histogram). Issue 18 asks 0.1 deg worst: not met.
    assert!(median <= 0.1 && worst <= 0.2, "{}", report.join("\n"));
    Ok(())
}
