//! `hpano infer`: runs a trained model on every panorama of a recording and writes a copy that adds
//! `/humanoidpano/bev/pred` (BevMap) and `/humanoidpano/sda` (SdaTrace of a stride subset of the queries).

use std::collections::HashMap;
use std::path::PathBuf;

use anyhow::{Context as _, Result, bail};
use humanoidpano::model::candle_core::{Device, Tensor};
use humanoidpano::model::input::{PreparedFrame, prepare_frame};
use humanoidpano::model::trace::{TraceSelection, build_trace};
use humanoidpano::model::train::predict_adjusted;
use humanoidpano::model::weights::Weights;
use recording::frames::{Topics, load_frame};
use recording::msgs::{BevMap, Header, SdaQuery, SdaTrace};
use recording::writer::{WriterOptions, copy_and_add};

use crate::progress;
use crate::train::{LogitAdjust, frame_gravity, frame_inputs, open};

#[derive(Debug, clap::Args)]
pub struct InferArgs {
    /// Input recording (never modified).
    pub input: PathBuf,
    /// Weights written by `hpano train`.
    #[arg(long)]
    pub weights: PathBuf,
    /// Output recording: a copy of the input plus the prediction topics (older ones are replaced).
    #[arg(long)]
    pub out: PathBuf,
    /// Trace the query cells (measured and, with ground queries, the others) whose row and column are
    /// multiples of N (every layer).
    #[arg(long, default_value_t = 10)]
    pub trace_stride: usize,
    #[command(flatten)]
    pub logit_adjust: LogitAdjust,
}

pub fn run(args: InferArgs) -> Result<()> {
    let device = Device::Cpu;
    let weights =
        Weights::load(&args.weights).with_context(|| format!("loading {}", args.weights.display()))?;
    let cfg = weights.config.clone();
    let model = weights.model()?;
    let adjustment = args.logit_adjust.offsets(&weights)?;
    let (rec, index, tf) = open(&args.input)?;
    if index.is_empty() {
        bail!("{}: no panorama frames", args.input.display());
    }
    let topics = Topics::default();
    // Predictions keyed by the log time of their panorama message.
    let mut outputs: HashMap<u64, (BevMap, SdaTrace)> = HashMap::new();
    let bar = progress::bar(index.len() as u64, "infer");
    let selection = TraceSelection::Stride(args.trace_stride.max(1));
    for i in 0..index.len() {
        bar.inc(1);
        let frame = load_frame(&rec, &index, i, &tf).with_context(|| format!("frame {i}"))?;
        let (pano, depth) = frame_inputs(&frame, &cfg)?;
        let (pano_from_bev, camera_height_m) = frame_gravity(&frame, &tf);
        let PreparedFrame { image, queries } =
            prepare_frame(&cfg, &pano, &depth, &pano_from_bev, camera_height_m, &device)?;
        let out = model.forward(&Tensor::stack(&[image], 0)?, &[queries.to_query_set(&device)?], false)?;
        let (labels, conf) = predict_adjusted(&out.logits, adjustment.as_deref())?;
        let mut heights = vec![f32::NAN; cfg.grid.cell_count()];
        // Heights of the measured cells only (ground queries' P is the assumed floor, not a measurement).
        for ((&c, p), &measured) in queries.cells.iter().zip(&queries.points_bev_m).zip(&queries.measured) {
            if measured {
                heights[c as usize] = p[2];
            }
        }
        // The grid lies in `bev`; its pose is given in the camera's frame (the tilt it was levelled by).
        let header = Header { stamp_ns: frame.pano_stamp_ns, frame_id: frame.pano_frame().to_string() };
        let map = BevMap {
            header: header.clone(),
            map_frame_id: "bev".into(),
            parent_from_bev: Some(pano_from_bev),
            rows: cfg.grid.rows as u32,
            cols: cfg.grid.cols as u32,
            resolution_m: cfg.grid.resolution_m,
            labels: labels.into_iter().next().unwrap_or_default(),
            observed: queries.mask(),
            heights,
            confidence: conf.into_iter().next().unwrap_or_default(),
        };
        let trace = build_trace(&out, &cfg.name, 0, &queries, &selection.indices(&queries))?;
        let msg = SdaTrace {
            header: Header { stamp_ns: frame.pano_stamp_ns, frame_id: "bev".into() },
            model: trace.model,
            num_layers: trace.num_layers,
            num_heads: trace.num_heads,
            num_points: trace.num_points,
            feature_width: trace.feature_width,
            feature_height: trace.feature_height,
            queries: trace
                .queries
                .into_iter()
                .map(|q| SdaQuery {
                    layer: q.layer,
                    row: q.row,
                    col: q.col,
                    point_bev_m: q.point_bev_m,
                    phi_rad: q.phi_rad,
                    theta_rad: q.theta_rad,
                    dphi_rad: q.dphi_rad,
                    dtheta_rad: q.dtheta_rad,
                    ref_u_px: q.ref_u_px,
                    ref_v_px: q.ref_v_px,
                    sample_u_px: q.sample_u_px,
                    sample_v_px: q.sample_v_px,
                    weights: q.weights,
                })
                .collect(),
        };
        outputs.insert(frame.stamp_ns, (map, msg));
    }
    bar.finish_and_clear();
    let pano_topic = index.pano_topic.clone();
    let mut written = 0usize;
    let writer = copy_and_add(
        &args.input,
        &args.out,
        &WriterOptions::default(),
        &[topics.bev_pred.as_str(), topics.sda.as_str()],
        |message, writer| {
            if message.channel.topic == pano_topic
                && let Some((map, trace)) = outputs.get(&message.log_time)
            {
                writer.write(&topics.bev_pred, map, message.log_time)?;
                writer.write(&topics.sda, trace, message.log_time)?;
                written += 1;
            }
            Ok(())
        },
    )?;
    let path = writer.finish()?;
    eprintln!(
        "wrote {} ({written} predictions, traces of the query cells on a {}-cell stride)",
        path.display(),
        args.trace_stride
    );
    Ok(())
}
