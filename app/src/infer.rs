//! `hpano infer`: runs a trained model on every panorama of a recording and writes a copy that adds
//! `/humanoidpano/bev/pred` (BevMap) and `/humanoidpano/sda` (SdaTrace of a stride subset of the queries).
//! Parses and reports; the run is `pipeline::infer`.

use std::path::PathBuf;

use anyhow::{Context as _, Result};
use humanoidpano::model::weights::Weights;
use pipeline::infer::{InferOptions, InferSummary, infer_recording};

use crate::progress;
use crate::train::{Accumulate, LogitAdjust};

#[derive(Debug, clap::Args)]
pub struct InferArgs {
    /// Input MCAP recording or rosbag2 bag folder (never modified; refused when damaged, e.g. a bag with a
    /// missing part).
    pub input: PathBuf,
    /// Weights written by `hpano train`.
    #[arg(long)]
    pub weights: PathBuf,
    /// Output recording (one MCAP file): a copy of the input plus the prediction topics (older ones are
    /// replaced).
    #[arg(long)]
    pub out: PathBuf,
    /// Trace the query cells (measured and, with ground queries, the others) whose row and column are
    /// multiples of N (every layer).
    #[arg(long, default_value_t = 10)]
    pub trace_stride: usize,
    #[command(flatten)]
    pub logit_adjust: LogitAdjust,
    #[command(flatten)]
    pub accumulate: Accumulate,
}

pub fn run(args: InferArgs) -> Result<()> {
    let weights =
        Weights::load(&args.weights).with_context(|| format!("loading {}", args.weights.display()))?;
    let model = weights.model()?;
    let adjustment = args.logit_adjust.offsets(&weights)?;
    let depth = args.accumulate.options(Some(&weights))?;
    let options = InferOptions { trace_stride: args.trace_stride, adjustment: adjustment.as_deref() };
    let mut bars = progress::FileBars::new("infer");
    let cfg = &weights.config;
    let InferSummary { path, predictions } =
        infer_recording(&args.input, &args.out, &model, cfg, &options, depth, &mut |p| bars.show(p))?;
    eprintln!(
        "wrote {} ({predictions} predictions, traces of the query cells on a {}-cell stride)",
        path.display(),
        args.trace_stride
    );
    Ok(())
}
