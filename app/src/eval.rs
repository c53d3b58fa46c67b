//! `hpano eval`: Acc, mRecall, mPrecision, mIoU and per-class IoU of a model (or a trivial baseline) on
//! recordings with ground truth, optionally under pitch/roll noise, printed as the paper's tables or JSON.

use std::path::PathBuf;

use anyhow::{Context as _, Result, bail};
use humanoidpano::bev::BevLabels;
use humanoidpano::classes::{CLASSES, NUM_CLASSES};
use humanoidpano::metrics::{ConfusionMatrix, MetricOptions, Metrics};
use humanoidpano::model::candle_core::{Device, Tensor};
use humanoidpano::model::input::{PreparedFrame, prepare_frame};
use humanoidpano::model::train::predict_adjusted;
use humanoidpano::model::weights::Weights;
use humanoidpano::rotate::{DepthResampling, rotate_depth, rotate_f32, sphere_rotation};
use recording::frames::load_frame;

use crate::progress;
use crate::train::{LogitAdjust, frame_gravity, frame_inputs, frame_labels, open};

#[derive(Debug, clap::Args)]
pub struct EvalArgs {
    /// Recordings with /humanoidpano/bev/gt.
    #[arg(required = true)]
    pub files: Vec<PathBuf>,
    /// Weights written by `hpano train`.
    #[arg(long, required_unless_present = "baseline")]
    pub weights: Option<PathBuf>,
    /// Rotate panorama and depth on the sphere by R(pitch, roll, 0), degrees (paper Table 3).
    #[arg(long, value_parser = parse_noise)]
    pub noise: Option<(f64, f64)>,
    /// Print JSON instead of the tables.
    #[arg(long)]
    pub json: bool,
    /// Score a trivial baseline instead of a model: every cell gets the most frequent ground-truth class of
    /// the evaluated frames (an optimistic majority baseline). Uses the tiny grid unless --weights is given.
    #[arg(long)]
    pub baseline: bool,
    /// Use every N-th frame.
    #[arg(long, default_value_t = 1)]
    pub frame_stride: usize,
    #[command(flatten)]
    pub logit_adjust: LogitAdjust,
    /// Ignore void cells (an option; the paper counts void as a class).
    #[arg(long)]
    pub exclude_void: bool,
}

fn parse_noise(s: &str) -> Result<(f64, f64), String> {
    let (a, b) = s.split_once(',').ok_or_else(|| format!("expected PITCH_DEG,ROLL_DEG, got {s:?}"))?;
    let p: f64 = a.trim().parse().map_err(|e| format!("pitch {a:?}: {e}"))?;
    let r: f64 = b.trim().parse().map_err(|e| format!("roll {b:?}: {e}"))?;
    if !(p.is_finite() && r.is_finite() && p.abs() <= 90.0 && r.abs() <= 90.0) {
        return Err(format!("noise angles must be within +-90 deg, got {p}, {r}"));
    }
    Ok((p, r))
}

#[derive(Debug, serde::Serialize)]
struct Report<'a> {
    method: String,
    frames: usize,
    noise_deg: Option<(f64, f64)>,
    metrics: &'a Metrics,
    class_names: Vec<&'static str>,
    /// Scored cells split by whether a depth point falls in them (model runs only).
    measured: Option<MeasuredSplit>,
}

/// How the scored (ground-truth observed) cells split into measured cells, which a depth (LiDAR) point
/// falls in, and the rest, which only a ground query (or, without them, the decoder's neighbourhood)
/// covers; accuracy on each.
#[derive(Clone, Copy, Debug, Default, serde::Serialize)]
struct MeasuredSplit {
    scored_cells: u64,
    measured_cells: u64,
    correct_measured: u64,
    correct_other: u64,
}

impl MeasuredSplit {
    fn add(&mut self, gt: &[u8], observed: &[bool], pred: &[u8], measured_mask: &[u8]) {
        for (((&g, &o), &p), &q) in gt.iter().zip(observed).zip(pred).zip(measured_mask) {
            if !o {
                continue;
            }
            self.scored_cells += 1;
            let hit = u64::from(g == p);
            if q != 0 {
                self.measured_cells += 1;
                self.correct_measured += hit;
            } else {
                self.correct_other += hit;
            }
        }
    }

    fn line(&self) -> String {
        let ratio = |a: u64, b: u64| {
            if b == 0 { "-".to_string() } else { format!("{:.1} %", 100.0 * a as f64 / b as f64) }
        };
        format!(
            "Measured cells: {} of the {} scored cells ({}) hold a depth point; Acc {} on those, {} on the rest",
            self.measured_cells,
            self.scored_cells,
            ratio(self.measured_cells, self.scored_cells),
            ratio(self.correct_measured, self.measured_cells),
            ratio(self.correct_other, self.scored_cells - self.measured_cells),
        )
    }
}

pub fn run(args: EvalArgs) -> Result<()> {
    let device = Device::Cpu;
    let weights = match &args.weights {
        Some(p) => Some(Weights::load(p).with_context(|| format!("loading {}", p.display()))?),
        None => None,
    };
    let (cfg, model) = match &weights {
        Some(w) => (w.config.clone(), Some(w.model()?)),
        None => (humanoidpano::model::ModelConfig::tiny(), None),
    };
    let model = if args.baseline { None } else { model };
    let adjustment = match (&weights, model.is_some()) {
        (Some(w), true) => args.logit_adjust.offsets(w)?,
        _ => None,
    };
    if !args.baseline && model.is_none() {
        bail!("--weights is required unless --baseline");
    }
    let rotation = args.noise.map(|(p, r)| sphere_rotation(p.to_radians(), r.to_radians(), 0.0));
    let mut cm = ConfusionMatrix::new(NUM_CLASSES)?;
    let mut gts: Vec<BevLabels> = Vec::new();
    let mut frames = 0usize;
    let mut coverage = MeasuredSplit::default();
    for path in &args.files {
        let (rec, index, tf) = open(path)?;
        let picked: Vec<usize> = (0..index.len()).step_by(args.frame_stride.max(1)).collect();
        let bar = progress::bar(picked.len() as u64, "eval");
        for i in picked {
            bar.inc(1);
            let frame =
                load_frame(&rec, &index, i, &tf).with_context(|| format!("{} frame {i}", path.display()))?;
            let Some(map) = &frame.bev_gt else { continue };
            let gt = frame_labels(map, &cfg)?;
            frames += 1;
            let Some(model) = &model else {
                gts.push(gt);
                continue;
            };
            let (mut pano, mut depth) = frame_inputs(&frame, &cfg)?;
            if let Some(r) = rotation {
                pano = rotate_f32(&pano, r);
                depth = rotate_depth(&depth, r, DepthResampling::Splat);
            }
            // The noise is an unknown camera rotation: the model keeps the recorded gravity.
            let (pano_from_bev, camera_height_m) = frame_gravity(&frame, &tf);
            let PreparedFrame { image, queries } =
                prepare_frame(&cfg, &pano, &depth, &pano_from_bev, camera_height_m, &device)?;
            let out =
                model.forward(&Tensor::stack(&[image], 0)?, &[queries.to_query_set(&device)?], false)?;
            let (pred, _) = predict_adjusted(&out.logits, adjustment.as_deref())?;
            cm.add_slices(&gt.labels, &pred[0], Some(&gt.observed))?;
            coverage.add(&gt.labels, &gt.observed, &pred[0], &queries.mask());
        }
        bar.finish_and_clear();
    }
    if frames == 0 {
        bail!("no frame with ground truth in {:?}", args.files);
    }
    let method = if model.is_some() { cfg.name.clone() } else { "majority baseline".to_string() };
    if model.is_none() {
        let mut counts = [0u64; NUM_CLASSES];
        for gt in &gts {
            gt.add_class_counts(&mut counts);
        }
        let majority = (0..NUM_CLASSES).max_by_key(|&k| counts[k]).unwrap_or(0) as u8;
        for gt in &gts {
            cm.add_slices(&gt.labels, &vec![majority; gt.labels.len()], Some(&gt.observed))?;
        }
    }
    let metrics = cm.metrics(MetricOptions { exclude_void: args.exclude_void });
    if args.json {
        let report = Report {
            method,
            frames,
            noise_deg: args.noise,
            metrics: &metrics,
            class_names: CLASSES.iter().map(|c| c.name).collect(),
            measured: model.is_some().then_some(coverage),
        };
        println!("{}", serde_json::to_string_pretty(&report)?);
        return Ok(());
    }
    print_tables(&method, frames, args.noise, &metrics);
    if model.is_some() {
        println!();
        println!("{}", coverage.line());
    }
    Ok(())
}

fn pct(x: f64) -> String {
    if x.is_nan() { "-".into() } else { format!("{:.2}", 100.0 * x) }
}

/// Table 1/3 row (Acc, mRecall, mPrecision, mIoU) and Table 5 row (mIoU and per-class IoU).
fn print_tables(method: &str, frames: usize, noise: Option<(f64, f64)>, m: &Metrics) {
    let (pitch, roll) = match noise {
        Some((p, r)) => (format!("{p}"), format!("{r}")),
        None => ("-".into(), "-".into()),
    };
    println!("{frames} frames");
    println!("| Method | Pitch | Roll | Acc | mRecall | mPrecision | mIoU |");
    println!("|---|---|---|---|---|---|---|");
    println!(
        "| {method} | {pitch} | {roll} | {} | {} | {} | {} |",
        pct(m.acc),
        pct(m.m_recall),
        pct(m.m_precision),
        pct(m.m_iou)
    );
    println!();
    let names: Vec<&str> = CLASSES.iter().map(|c| c.name).collect();
    println!("| Method | mIoU | {} |", names.join(" | "));
    println!("|---|---|{}", "---|".repeat(names.len()));
    let per: Vec<String> = m.iou.iter().map(|&v| pct(v)).collect();
    println!("| {method} | {} | {} |", pct(m.m_iou), per.join(" | "));
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn measured_split_divides_the_scored_cells() {
        let mut c = MeasuredSplit::default();
        // Cells: scored & measured & right, scored & measured & wrong, scored & unmeasured & right,
        // unscored (ignored), scored & unmeasured & wrong.
        c.add(&[1, 2, 3, 4, 5], &[true, true, true, false, true], &[1, 0, 3, 4, 0], &[1, 1, 0, 1, 0]);
        assert_eq!((c.scored_cells, c.measured_cells, c.correct_measured, c.correct_other), (4, 2, 1, 1));
        assert_eq!(
            c.line(),
            "Measured cells: 2 of the 4 scored cells (50.0 %) hold a depth point; Acc 50.0 % on those, 50.0 % \
             on the rest"
        );
        assert!(MeasuredSplit::default().line().contains("(-)"));
    }
}
