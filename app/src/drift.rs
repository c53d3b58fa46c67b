//! `hpano drift`: the per-frame alignment of a recording at an extrinsic, headless (the viewer's drift run):
//! each frame's NID or, tracking, the rotation that best aligns it; scored against `/synth/truth/tf` when a
//! synthetic recording carries it (for scoring only). Parses options and reports; the work is
//! `pipeline::calib::drift_over_recording`.

use std::path::PathBuf;

use anyhow::{Context as _, bail};
use humanoidpano::calib::rotation_vector_deg;
use pipeline::calib::{DriftOptions, drift_over_recording};
use serde_json::json;

use humanoidpano::calib::cost::Stitch;

use crate::calib::{Opened, Regions, open_for_calibration, parse_regions, parse_stitch, stitch_of};

#[derive(Debug, clap::Args)]
pub struct DriftArgs {
    /// The MCAP recording or rosbag2 bag folder (never modified).
    pub file: PathBuf,
    /// Frames scored, spread evenly over the recording.
    #[arg(long, default_value_t = DriftOptions::default().frames)]
    pub frames: usize,
    /// Find each frame's best rotation (the frame with its --neighbours in the recording, warm-started
    /// from the previous frame's) instead of scoring the extrinsic only.
    #[arg(long)]
    pub track: bool,
    /// The extrinsic to score (ours or koide3's calib.json) instead of the recorded /tf_static.
    #[arg(long)]
    pub init: Option<PathBuf>,
    /// The camera time offset (camera stamp minus true mid-exposure), ms; default: the --init JSON's
    /// `time_offset_ms`, else 0.
    #[arg(long, allow_hyphen_values = true)]
    pub time_offset_ms: Option<f64>,
    /// Working width of the panoramas, pixels.
    #[arg(long, default_value_t = DriftOptions::default().width_px)]
    pub width: u32,
    /// Tracking aligns each frame with this many neighbours in the recording either side of it.
    #[arg(long, default_value_t = DriftOptions::default().neighbours)]
    pub neighbours: usize,
    /// The NID's regions while tracking, COLSxROWS (1x1: one joint histogram per window).
    #[arg(long, default_value_t = Regions(DriftOptions::default().regions), value_parser = parse_regions)]
    pub regions: Regions,
    /// How the panoramas were stitched, LENS_SEPARATION_M,STITCH_RADIUS_M (0: one centre of projection).
    /// Default: the recording's hpano.camera record, else 0.
    #[arg(long, value_parser = parse_stitch)]
    pub stitch: Option<Stitch>,
    /// Fixed frame of the robot's motion in /tf, used to de-skew scans.
    #[arg(long, default_value = pipeline::calib::ODOM_FRAME)]
    pub odom_frame: String,
    /// Print the frames and the summary as JSON.
    #[arg(long)]
    pub json: bool,
}

/// Median and largest of `values` (None when empty).
fn median_max(mut values: Vec<f64>) -> Option<(f64, f64)> {
    values.retain(|x| x.is_finite());
    values.sort_by(f64::total_cmp);
    Some((*values.get(values.len() / 2)?, *values.last()?))
}

pub fn run(args: DriftArgs) -> anyhow::Result<()> {
    if args.frames == 0 || args.frames > 100_000 {
        bail!("--frames {}: must be within 1..=100000", args.frames);
    }
    if !(64..=16384).contains(&args.width) {
        bail!("--width {}: must be within 64..=16384", args.width);
    }
    let Opened { source, indices, pano_frame, lidar_frame, start: extrinsic, time_offset_ms } =
        open_for_calibration(&args.file, args.frames, args.init.as_deref(), args.time_offset_ms)?;
    let options = DriftOptions {
        frames: args.frames,
        track: args.track,
        width_px: args.width,
        time_offset_s: time_offset_ms * 1e-3,
        readout_s: source.recording.camera_readout_s().unwrap_or(0.0),
        neighbours: args.neighbours,
        regions: args.regions.0,
        stitch: stitch_of(args.stitch, &source.recording)?,
    };
    let truth = match synthetic::truth::truth_drift(&source.recording) {
        Some(t) => Some(t.context("reading /synth/truth/tf")?),
        None => None,
    };
    let bar = crate::progress::bar(indices.len() as u64, "drift");
    let mut rows = Vec::new();
    let mut errors = Vec::new();
    drift_over_recording(
        &source.recording,
        &source.frames,
        &source.tf,
        &extrinsic,
        &options,
        &args.odom_frame,
        &mut |step| {
            bar.set_position(step.done as u64);
            let s = step.score;
            let true_deg = truth
                .as_deref()
                .and_then(|t| synthetic::truth::truth_at(t, s.stamp_ns))
                .map(|t| rotation_vector_deg(&extrinsic, &t));
            let error_deg = match (s.rotation_vector_deg, true_deg) {
                (Some(v), Some(t)) => Some((0..3).map(|k| (v[k] - t[k]).powi(2)).sum::<f64>().sqrt()),
                _ => None,
            };
            errors.extend(error_deg);
            rows.push(Row {
                index: step.index,
                stamp_ns: s.stamp_ns,
                nid: s.nid,
                points: s.points,
                rotation_vector_deg: s.rotation_vector_deg,
                rotation_offset_deg: s.rotation_offset_deg,
                truth_rotation_vector_deg: true_deg,
                truth_error_deg: error_deg,
            });
        },
        &|| false,
    )
    .context("drift run")?;
    bar.finish_and_clear();
    let nids = rows.iter().map(|r| r.nid).collect();
    let offsets = rows.iter().filter_map(|r| r.rotation_offset_deg).collect();
    let summary = json!({
        "frames": rows.len(),
        "nid_median_max": median_max(nids),
        "rotation_offset_deg_median_max": median_max(offsets),
        "truth_error_deg_median_max": median_max(errors.clone()),
    });
    if args.json {
        let doc = json!({
            "source": args.file.display().to_string(),
            "pano_from_lidar_frames": [pano_frame, lidar_frame],
            "time_offset_ms": time_offset_ms,
            "tracked": args.track,
            "regions": args.track.then(|| args.regions.to_string()),
            "rows": rows,
            "summary": summary,
        });
        println!("{}", serde_json::to_string_pretty(&doc)?);
        return Ok(());
    }
    println!(
        "{pano_frame}_from_{lidar_frame} over {} frames (time offset {time_offset_ms:.2} ms):",
        rows.len()
    );
    for r in &rows {
        let mut line = format!("  frame {:>6}  NID {:.4}", r.index, r.nid);
        if let Some(v) = r.rotation_vector_deg {
            line += &format!("  rotation {:+.3} {:+.3} {:+.3} deg", v[0], v[1], v[2]);
        }
        if let Some(e) = r.truth_error_deg {
            line += &format!("  vs truth {e:.3} deg");
        }
        println!("{line}");
    }
    if let Some((median, max)) = median_max(errors) {
        println!("  tracked rotation vs /synth/truth/tf: median {median:.3} deg, worst {max:.3} deg");
    }
    Ok(())
}

/// One frame of the output (a row of the JSON's `rows`).
#[derive(serde::Serialize)]
struct Row {
    index: usize,
    stamp_ns: u64,
    nid: f64,
    points: usize,
    rotation_vector_deg: Option<[f64; 3]>,
    rotation_offset_deg: Option<f64>,
    truth_rotation_vector_deg: Option<[f64; 3]>,
    truth_error_deg: Option<f64>,
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn stitch_and_region_arguments() {
        assert_eq!(parse_stitch("0.03,2").unwrap(), Stitch::new(0.03, 2.0).unwrap());
        assert_eq!(parse_stitch("0").unwrap(), Stitch::NONE);
        for bad in ["0.03", "a,2", "0.03,0.01", "-1,2", "0.03,nan"] {
            assert!(parse_stitch(bad).is_err(), "{bad}");
        }
        assert_eq!(parse_regions("16x8").unwrap(), Regions((16, 8)));
        assert_eq!(Regions(DriftOptions::default().regions).to_string(), "16x8");
        assert!(parse_regions("0x8").is_err() && parse_regions("16").is_err());
        assert_eq!(median_max(vec![3.0, f64::NAN, 1.0, 2.0]), Some((2.0, 3.0)));
        assert_eq!(median_max(Vec::new()), None);
    }
}
