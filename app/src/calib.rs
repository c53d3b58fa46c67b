//! `hpano calib`: the automatic camera-LiDAR refinement, headless, and the export files.
//! Parses options, runs `pipeline::calib` over the recording, reports; the math is `humanoidpano::calib`.

use std::path::PathBuf;
use std::time::Instant;

use anyhow::{Context as _, bail};
use humanoidpano::Isometry3;
use humanoidpano::calib::cost::Stitch;
use humanoidpano::calib::{RefineOptions, RefineResult, error_deg_m};
use pipeline::calib::files::{self, Extrinsic};
use pipeline::calib::{
    RecordedExtrinsic, camera_stitch, evenly_spaced, recorded_extrinsic, refine_recording,
    write_corrected_copy,
};
use pipeline::source::Source;
use recording::frames::Topics;
use serde_json::json;
use synthetic::truth_pano_from_lidar;

#[derive(Debug, clap::Args)]
pub struct CalibArgs {
    /// The MCAP recording or rosbag2 bag folder (never modified).
    pub file: PathBuf,
    /// Frames used, spread evenly over the recording.
    #[arg(long, default_value_t = 20)]
    pub frames: usize,
    /// Start from this calibration JSON (ours or koide3's calib.json) instead of the recorded /tf_static.
    #[arg(long)]
    pub init: Option<PathBuf>,
    /// Print the result as JSON (the document `--write-json` writes, plus timing and truth errors).
    #[arg(long)]
    pub json: bool,
    /// Finest working width of the panorama, pixels.
    #[arg(long, default_value_t = 2048)]
    pub max_width: u32,
    /// Width of the coarsest pyramid level, pixels (the first pass starts there; above --max-width: one
    /// level).
    #[arg(long, default_value_t = RefineOptions::default().coarsest_width)]
    pub coarsest_width: u32,
    /// The panorama's regions, COLSxROWS, each with its own joint histogram of the NID (1x1: one for the
    /// whole image). Reflectivity follows the image grey differently per material; regions keep that apart.
    #[arg(long, default_value_t = Regions(RefineOptions::default().cost.regions), value_parser = parse_regions)]
    pub regions: Regions,
    /// How the panoramas were stitched, LENS_SEPARATION_M,STITCH_RADIUS_M (a dual-fisheye camera: lens
    /// centres that far apart along its x axis, images stitched on a sphere of that radius); 0: one centre
    /// of projection. Default: the recording's hpano.camera record, else 0.
    #[arg(long, value_parser = parse_stitch)]
    pub stitch: Option<Stitch>,
    /// Keep the translation fixed (rotation only).
    #[arg(long)]
    pub rotation_only: bool,
    /// Write the calibration JSON here.
    #[arg(long)]
    pub write_json: Option<PathBuf>,
    /// Write a URDF joint snippet here.
    #[arg(long)]
    pub write_urdf: Option<PathBuf>,
    /// Write a copy of the recording with the corrected /tf_static here (one MCAP file, also from a bag
    /// folder; refused when the input is damaged, e.g. a bag with a missing part).
    #[arg(long)]
    pub write_mcap: Option<PathBuf>,
    /// Fixed frame of the robot's motion in /tf, used to de-skew scans.
    #[arg(long, default_value = pipeline::calib::ODOM_FRAME)]
    pub odom_frame: String,
    /// Keep the camera time offset (camera stamp minus true mid-exposure) fixed instead of estimating it
    /// with the extrinsic.
    #[arg(long)]
    pub fixed_time_offset: bool,
    /// The camera time offset to start from (or to keep, with --fixed-time-offset), ms; default: the
    /// --init JSON's `time_offset_ms`, else 0.
    #[arg(long, allow_hyphen_values = true)]
    pub time_offset_ms: Option<f64>,
    /// Starts of the time offset search at the coarsest level: the start offset, then 25 ms later,
    /// earlier, 50 ms later, ... (1..=9); the lowest cost at the next level goes on.
    #[arg(long, default_value_t = 3, value_parser = clap::value_parser!(u8).range(1..=9))]
    pub time_starts: u8,
}

/// The NID's regions, columns x rows, written `COLSxROWS`.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Regions(pub (u8, u8));

impl std::fmt::Display for Regions {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{}x{}", self.0.0, self.0.1)
    }
}

/// `SEPARATION,RADIUS` in metres, or `0`.
pub fn parse_stitch(text: &str) -> Result<Stitch, String> {
    if text.trim() == "0" {
        return Ok(Stitch::NONE);
    }
    let number = |s: &str| s.trim().parse::<f64>().map_err(|e| format!("{text:?}: {e}"));
    let (separation, radius) = text
        .split_once(',')
        .ok_or_else(|| format!("{text:?}: expected SEPARATION_M,RADIUS_M, e.g. 0.03,2"))?;
    Stitch::new(number(separation)?, number(radius)?).map_err(|e| format!("{text:?}: {e}"))
}

/// The stitch to calibrate with: `given`, else the recording's camera record.
pub fn stitch_of(given: Option<Stitch>, recording: &recording::file::Recording) -> anyhow::Result<Stitch> {
    match given {
        Some(s) => Ok(s),
        None => camera_stitch(recording).context("the recording's hpano.camera record (give --stitch)"),
    }
}

/// `COLSxROWS`, each 1..=64.
pub fn parse_regions(text: &str) -> Result<Regions, String> {
    let parse = |s: &str| s.trim().parse::<u8>().ok().filter(|n| (1..=64).contains(n));
    match text.split_once(['x', 'X']) {
        Some((c, r)) => match (parse(c), parse(r)) {
            (Some(c), Some(r)) => Ok(Regions((c, r))),
            _ => Err(format!("{text:?}: columns and rows must each be 1..=64")),
        },
        None => Err(format!("{text:?}: expected COLSxROWS, e.g. 16x8")),
    }
}

fn run_refinement(
    source: &Source,
    indices: &[usize],
    init: &Isometry3,
    init_time_offset_s: f64,
    args: &CalibArgs,
) -> anyhow::Result<(RefineResult, usize)> {
    let options = RefineOptions {
        max_width: args.max_width,
        coarsest_width: args.coarsest_width,
        cost: humanoidpano::calib::cost::CostOptions {
            regions: args.regions.0,
            stitch: stitch_of(args.stitch, &source.recording)?,
            ..RefineOptions::default().cost
        },
        translation: !args.rotation_only,
        time_offset: !args.fixed_time_offset,
        readout_s: source.recording.camera_readout_s().unwrap_or(0.0),
        time_starts: usize::from(args.time_starts),
        ..Default::default()
    };

    let bar = crate::progress::bar(1, "calib");
    let result = refine_recording(
        &source.recording,
        &source.frames,
        &source.tf,
        indices,
        init,
        init_time_offset_s,
        &options,
        &args.odom_frame,
        &mut |pass, p| {
            bar.set_length(p.evaluation_budget as u64 * 2);
            bar.set_position((pass * p.evaluation_budget + p.evaluation.min(p.evaluation_budget)) as u64);
            bar.set_message(format!(
                "pass {} level {}/{} w={} cost {:.4}",
                pass + 1,
                p.level + 1,
                p.levels,
                p.width,
                p.best_cost
            ));
            true
        },
    )
    .context("refining")?;
    bar.finish_and_clear();
    Ok(result)
}

fn pose_json(t: &Isometry3) -> serde_json::Value {
    let (y, p, r) = t.yaw_pitch_roll();
    json!({
        "translation_m": t.translation.to_array(),
        "rotation_xyzw": [t.rotation.x, t.rotation.y, t.rotation.z, t.rotation.w],
        "yaw_pitch_roll_deg": [y.to_degrees(), p.to_degrees(), r.to_degrees()],
    })
}

/// The uncertainty in the JSON's units (degrees, metres, ms); an unconstrained parameter is `null`.
fn uncertainty_json(u: &humanoidpano::calib::confidence::Uncertainty) -> serde_json::Value {
    let finite = |x: f64| x.is_finite().then_some(x);
    json!({
        "rotation_deg": u.rotation_deg.map(finite),
        "translation_m": u.translation_m.map(|t| t.map(finite)),
        "time_offset_ms": u.time_offset_s.map(|s| finite(s * 1e3)),
        "frames": u.frames,
        "method": "jackknife over frames on the cost's local quadratic model (1 sigma; null: unconstrained)",
    })
}

/// A recording opened for calibration work: its frames, `indices` spread over them, the names of the
/// extrinsic's frames, and where to start.
pub struct Opened {
    pub source: Source,
    pub indices: Vec<usize>,
    pub pano_frame: String,
    pub lidar_frame: String,
    /// The `init` JSON's extrinsic (ours or koide3's), else the recorded one.
    pub start: Isometry3,
    /// The given camera time offset, else the `init` JSON's, else 0; ms.
    pub time_offset_ms: f64,
}

/// Opens `file` and picks `frames` frames evenly and the starting point (see [`Opened`]).
pub fn open_for_calibration(
    file: &std::path::Path,
    frames: usize,
    init: Option<&std::path::Path>,
    time_offset_ms: Option<f64>,
) -> anyhow::Result<Opened> {
    if let Some(ms) = time_offset_ms
        && !(ms.is_finite() && ms.abs() <= 1000.0)
    {
        bail!("--time-offset-ms {ms}: must be within -1000..=1000");
    }
    let source = Source::open(file)?;
    if source.frames.is_empty() {
        bail!("{} has no panorama frames", file.display());
    }
    let indices = evenly_spaced(source.frames.len(), frames);
    let RecordedExtrinsic { pano_frame, lidar_frame, pano_from_lidar: recorded } =
        recorded_extrinsic(&source, &indices).context("no frame with a LiDAR scan")?;
    let mut offset_ms = time_offset_ms;
    let start = match init {
        Some(path) => {
            let text =
                std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
            let parsed = || format!("parsing {}", path.display());
            if offset_ms.is_none() {
                offset_ms = files::time_offset_ms_from_json(&text).with_context(parsed)?;
            }
            files::from_json(&text).with_context(parsed)?.parent_from_child
        }
        None => recorded.with_context(|| {
            format!("no {pano_frame}_from_{lidar_frame} in /tf_static (give --init calib.json)")
        })?,
    };
    Ok(Opened { source, indices, pano_frame, lidar_frame, start, time_offset_ms: offset_ms.unwrap_or(0.0) })
}

pub fn run(args: CalibArgs) -> anyhow::Result<()> {
    if args.frames == 0 || args.frames > 2000 {
        bail!("--frames {}: must be within 1..=2000", args.frames);
    }
    if !(64..=16384).contains(&args.max_width) {
        bail!("--max-width {}: must be within 64..=16384", args.max_width);
    }
    if !(16..=16384).contains(&args.coarsest_width) {
        bail!("--coarsest-width {}: must be within 16..=16384", args.coarsest_width);
    }
    let Opened { source, indices, pano_frame, lidar_frame, start: init, time_offset_ms: init_time_offset_ms } =
        open_for_calibration(&args.file, args.frames, args.init.as_deref(), args.time_offset_ms)?;
    let topics = Topics::default();
    let started = Instant::now();
    let init_time_offset_s = init_time_offset_ms * 1e-3;
    let (result, evaluations) = run_refinement(&source, &indices, &init, init_time_offset_s, &args)?;
    let time_offset_ms = result.time_offset_s * 1e3;
    let seconds = started.elapsed().as_secs_f64();
    let estimate = result.pano_from_lidar;
    let assessment = result.assessment.as_ref();
    let extrinsic = Extrinsic {
        parent_frame: pano_frame.clone(),
        child_frame: lidar_frame.clone(),
        parent_from_child: estimate,
    };
    let truth = truth_pano_from_lidar(&source.recording).transpose().context("reading hpano.truth")?;
    let true_time_offset_ms = source
        .recording
        .metadata_named(synthetic::truth::TRUTH_METADATA)
        .map(|m| synthetic::truth::realism_from_truth(m).map(|r| r.time_offset_ms))
        .transpose()
        .context("reading hpano.truth")?;
    let truth_errors = truth.map(|t| {
        let (d0, m0) = error_deg_m(&init, &t);
        let (d1, m1) = error_deg_m(&estimate, &t);
        let mut e =
            json!({"initial_deg": d0, "initial_m": m0, "final_deg": d1, "final_m": m1, "truth": pose_json(&t)});
        if let Some(true_ms) = true_time_offset_ms {
            e["time_offset_ms"] = json!(true_ms);
            e["time_offset_error_ms"] = json!(time_offset_ms - true_ms);
        }
        e
    });
    let extra = json!({
        "method": "hpano calib: NID(image grey, LiDAR intensity), hidden points culled, coarse-to-fine Nelder-Mead",
        "source": args.file.display().to_string(),
        "frames_used": indices.len(),
        "initial_pano_from_lidar": pose_json(&init),
        "time_offset_ms": time_offset_ms,
        "initial_time_offset_ms": result.initial_time_offset_s * 1e3,
        "time_offset_estimated": !args.fixed_time_offset,
        "time_offset_convention": "camera stamp minus the true mid-exposure time",
        "cost": {
            "initial_nid": result.initial_terms.nid, "final_nid": result.final_terms.nid,
            "initial_edge": result.initial_terms.edge, "final_edge": result.final_terms.edge,
        },
        "verdict": assessment.map_or("weak", |a| a.verdict()),
        "weak_reasons": assessment.map(|a| a.reasons.iter().map(ToString::to_string).collect::<Vec<_>>()),
        "uncertainty": assessment.and_then(|a| a.uncertainty.as_ref()).map(uncertainty_json),
        "motion_px_per_10ms": assessment.and_then(|a| a.motion_px_per_10ms),
    });
    let document = files::to_json(&extrinsic, Some(&extra));
    if let Some(path) = &args.write_json {
        std::fs::write(path, &document).with_context(|| format!("writing {}", path.display()))?;
    }
    if let Some(path) = &args.write_urdf {
        std::fs::write(path, files::to_urdf_joint(&extrinsic))
            .with_context(|| format!("writing {}", path.display()))?;
    }
    if let Some(path) = &args.write_mcap {
        let metadata = std::collections::BTreeMap::from([("calibration_json".to_owned(), document.clone())]);
        // The panorama stamps move by the estimated offset only (a kept one is the user's to apply).
        let shift_s = if args.fixed_time_offset { 0.0 } else { result.time_offset_s };
        write_corrected_copy(
            &args.file,
            path,
            &topics,
            &pano_frame,
            &lidar_frame,
            &estimate,
            shift_s,
            metadata,
        )
        .with_context(|| format!("writing {}", path.display()))?;
    }
    if args.json {
        let mut doc: serde_json::Value = serde_json::from_str(&document)?;
        doc["seconds"] = json!(seconds);
        doc["evaluations"] = json!(evaluations);
        doc["levels"] = serde_json::to_value(&result.levels)?;
        doc["static_transform_publisher"] = json!(files::to_static_transform_publisher(&extrinsic));
        if let Some(e) = truth_errors {
            doc["truth_error"] = e;
        }
        println!("{}", serde_json::to_string_pretty(&doc)?);
        return Ok(());
    }
    let (y, p, r) = estimate.yaw_pitch_roll();
    let t = estimate.translation;
    let (dd, dm) = error_deg_m(&estimate, &init);
    println!(
        "{pano_frame}_from_{lidar_frame} after {evaluations} evaluations on {} frames in {seconds:.1} s:",
        indices.len()
    );
    println!(
        "  yaw/pitch/roll {:.4} {:.4} {:.4} deg, xyz {:.4} {:.4} {:.4} m",
        y.to_degrees(),
        p.to_degrees(),
        r.to_degrees(),
        t.x,
        t.y,
        t.z
    );
    println!("  moved {dd:.3} deg, {:.2} cm from the start", dm * 100.0);
    let how = if args.fixed_time_offset { "kept" } else { "estimated" };
    println!("  camera time offset {time_offset_ms:.2} ms ({how}; stamp minus true mid-exposure)");
    println!("  NID {:.4} -> {:.4}", result.initial_terms.nid, result.final_terms.nid);
    match assessment {
        Some(a) => {
            if let Some(u) = &a.uncertainty {
                let finite = |x: f64, scale: f64, unit: &str| {
                    if x.is_finite() {
                        format!("{:.3} {unit}", x * scale)
                    } else {
                        "unconstrained".to_owned()
                    }
                };
                let r = u.rotation_deg.map(|x| finite(x, 1.0, "deg"));
                println!("  1-sigma rotation (x, y, z) {}, {}, {}", r[0], r[1], r[2]);
                if let Some(t) = u.translation_m {
                    let t = t.map(|x| finite(x, 100.0, "cm"));
                    println!("  1-sigma translation (x, y, z) {}, {}, {}", t[0], t[1], t[2]);
                }
                if let Some(s) = u.time_offset_s {
                    println!("  1-sigma time offset {}", finite(s, 1e3, "ms"));
                }
            }
            println!("  verdict: {}", a.verdict());
            for reason in &a.reasons {
                println!("    - {reason}");
            }
        }
        None => println!("  verdict: weak (not assessed)"),
    }
    if let Some(e) = truth_errors {
        println!(
            "  vs hpano.truth: start {:.3} deg {:.2} cm, end {:.3} deg {:.2} cm",
            e["initial_deg"].as_f64().unwrap_or(f64::NAN),
            100.0 * e["initial_m"].as_f64().unwrap_or(f64::NAN),
            e["final_deg"].as_f64().unwrap_or(f64::NAN),
            100.0 * e["final_m"].as_f64().unwrap_or(f64::NAN)
        );
        if let Some(err) = e.get("time_offset_error_ms").and_then(serde_json::Value::as_f64) {
            println!("  time offset vs hpano.truth: {err:+.2} ms");
        }
    }
    println!("  {}", files::to_static_transform_publisher(&extrinsic));
    Ok(())
}
