//! `hpano eval`: Acc, mRecall, mPrecision, mIoU and per-class IoU of a model (or a trivial baseline) on
//! recordings with ground truth, optionally under pitch/roll noise, printed as the paper's tables or JSON.
//! Parses and prints; the scoring is `pipeline::eval`.

use std::path::PathBuf;

use anyhow::{Context as _, Result, bail};
use humanoidpano::classes::CLASSES;
use humanoidpano::metrics::Metrics;
use humanoidpano::model::weights::Weights;
use pipeline::eval::{EvalOptions, Evaluation, MeasuredSplit, Protocol, evaluate};

use crate::progress;
use crate::train::{Accumulate, LogitAdjust};

#[derive(Debug, clap::Args)]
pub struct EvalArgs {
    /// Recordings (MCAP files or rosbag2 bag folders) with /humanoidpano/bev/gt.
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
    /// Leave void out as 360BEV's `ignore_index` does: cells of void truth and cells predicted void (an
    /// option; the paper counts void as a class).
    #[arg(long)]
    pub exclude_void: bool,
    /// Which cells the tables score: `depth-observed` (360BEV's: the cells the frame's depth points fall
    /// in) or `camera-visible` (every cell of the ground truth the camera sees). `--json` gives both.
    #[arg(long, default_value = "camera-visible", value_parser = parse_protocol)]
    pub protocol: Protocol,
    #[command(flatten)]
    pub accumulate: Accumulate,
}

fn parse_protocol(s: &str) -> Result<Protocol> {
    Protocol::from_name(s).with_context(|| {
        let names: Vec<&str> = Protocol::ALL.iter().map(|p| p.name()).collect();
        format!("expected one of {}, got {s:?}", names.join(", "))
    })
}

fn parse_noise(s: &str) -> Result<(f64, f64)> {
    let (a, b) = s.split_once(',').with_context(|| format!("expected PITCH_DEG,ROLL_DEG, got {s:?}"))?;
    let p: f64 = a.trim().parse().map_err(|e| anyhow::anyhow!("pitch {a:?}: {e}"))?;
    let r: f64 = b.trim().parse().map_err(|e| anyhow::anyhow!("roll {b:?}: {e}"))?;
    if !(p.is_finite() && r.is_finite() && p.abs() <= 90.0 && r.abs() <= 90.0) {
        bail!("noise angles must be within +-90 deg, got {p}, {r}");
    }
    Ok((p, r))
}

#[derive(Debug, serde::Serialize)]
struct Report<'a> {
    method: String,
    frames: usize,
    noise_deg: Option<(f64, f64)>,
    /// The accumulation window of the depth, seconds.
    accumulate_s: f64,
    /// The metrics of `--protocol` (the same object as one of the two below).
    protocol: Protocol,
    metrics: &'a Metrics,
    #[serde(rename = "depth-observed")]
    depth_observed: &'a Metrics,
    #[serde(rename = "camera-visible")]
    camera_visible: &'a Metrics,
    class_names: Vec<&'static str>,
    /// The camera-visible cells split by whether a depth point falls in them (the observed-cell fraction).
    measured: MeasuredSplit,
}

/// One line on how the scored cells split into measured ones and the rest.
fn measured_line(split: &MeasuredSplit) -> String {
    let ratio = |a: u64, b: u64| {
        if b == 0 { "-".to_string() } else { format!("{:.1} %", 100.0 * a as f64 / b as f64) }
    };
    format!(
        "Measured cells: {} of the {} scored cells ({}) hold a depth point; Acc {} on those, {} on the rest",
        split.measured_cells,
        split.scored_cells,
        ratio(split.measured_cells, split.scored_cells),
        ratio(split.correct_measured, split.measured_cells),
        ratio(split.correct_other, split.scored_cells - split.measured_cells),
    )
}

pub fn run(args: EvalArgs) -> Result<()> {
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
    let depth = args.accumulate.options(weights.as_ref())?;
    let options = EvalOptions {
        noise_deg: args.noise,
        frame_stride: args.frame_stride,
        adjustment: adjustment.as_deref(),
        exclude_void: args.exclude_void,
        depth,
    };
    let mut bars = progress::FileBars::new("eval");
    let evaluation = evaluate(&args.files, &cfg, model.as_ref(), &options, &mut |p| bars.show(p))?;
    let Evaluation { frames, measured, .. } = evaluation;
    let method = if model.is_some() { cfg.name.clone() } else { "majority baseline".to_string() };
    let metrics = evaluation.metrics(args.protocol);
    if args.json {
        let report = Report {
            method,
            frames,
            noise_deg: args.noise,
            accumulate_s: depth.accumulate_s,
            protocol: args.protocol,
            metrics,
            depth_observed: &evaluation.depth_observed,
            camera_visible: &evaluation.camera_visible,
            class_names: CLASSES.iter().map(|c| c.name).collect(),
            measured,
        };
        println!("{}", serde_json::to_string_pretty(&report)?);
        return Ok(());
    }
    let scope = format!(
        "{frames} frames, protocol {}, depth from the scans of {} s",
        args.protocol.name(),
        depth.accumulate_s
    );
    print_tables(&method, &scope, args.noise, metrics);
    println!();
    println!("{}", measured_line(&measured));
    Ok(())
}

fn pct(x: f64) -> String {
    if x.is_nan() { "-".into() } else { format!("{:.2}", 100.0 * x) }
}

/// Table 1/3 row (Acc, mRecall, mPrecision, mIoU) and Table 5 row (mIoU and per-class IoU).
fn print_tables(method: &str, scope: &str, noise: Option<(f64, f64)>, m: &Metrics) {
    let (pitch, roll) = match noise {
        Some((p, r)) => (format!("{p}"), format!("{r}")),
        None => ("-".into(), "-".into()),
    };
    println!("{scope}");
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
    fn the_measured_line_gives_both_accuracies() {
        let c = MeasuredSplit { scored_cells: 4, measured_cells: 2, correct_measured: 1, correct_other: 1 };
        assert_eq!(
            measured_line(&c),
            "Measured cells: 2 of the 4 scored cells (50.0 %) hold a depth point; Acc 50.0 % on those, 50.0 % \
             on the rest"
        );
        assert!(measured_line(&MeasuredSplit::default()).contains("(-)"));
    }
}
