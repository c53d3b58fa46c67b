//! Inference over a recording: the model on every panorama, written as a copy of the input that adds the
//! BEV prediction (`BevMap`) and the SDA trace (`SdaTrace`) after each panorama. Never modifies the input.

use std::collections::HashMap;
use std::path::{Path, PathBuf};

use humanoidpano::LidarScan;
use humanoidpano::model::candle_core::Device;
use humanoidpano::model::trace::{self, TraceSelection, build_trace};
use humanoidpano::model::{HumanoidPano, ModelConfig};
use recording::frames::{Frame, Topics};
use recording::msgs::{BevMap, Header, SdaQuery, SdaTrace};
use recording::tf::TfBuffer;
use recording::writer::{WriterOptions, copy_and_add};

use crate::model_io::{
    DepthOptions, FileProgress, FramePrediction, Gravity, frame_gravity, frame_inputs, predict_frame,
};
use crate::source::Source;
use crate::{Error, Result};

/// How `infer_recording` and `infer_frame` run the model.
#[derive(Clone, Copy, Debug, Default)]
pub struct InferOptions<'a> {
    /// Trace the query cells whose row and column are multiples of this (every layer).
    pub trace_stride: usize,
    /// Per-class logit offsets (logit adjustment), if any.
    pub adjustment: Option<&'a [f32]>,
}

/// What `infer_recording` wrote.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct InferSummary {
    pub path: PathBuf,
    /// Panoramas that got a prediction and a trace.
    pub predictions: usize,
}

/// Runs `model` (of config `cfg`) on every panorama of `input` and writes `output`: a copy of `input` whose
/// prediction topics (older ones dropped) hold a `BevMap` and an `SdaTrace` right after each panorama.
/// `depth` says which scans each frame's depth is made of. `progress` is called before the first frame and
/// after each one.
pub fn infer_recording(
    input: &Path,
    output: &Path,
    model: &HumanoidPano,
    cfg: &ModelConfig,
    options: &InferOptions<'_>,
    depth: DepthOptions,
    progress: &mut dyn FnMut(FileProgress),
) -> Result<InferSummary> {
    let device = Device::Cpu;
    let source = Source::open(input)?;
    if source.frames.is_empty() {
        return Err(Error::NoFrames { path: input.to_owned() });
    }
    let topics = Topics::default();
    // Predictions keyed by the log time of their panorama message.
    let mut outputs: HashMap<u64, InferredFrame> = HashMap::new();
    let total = source.frames.len();
    progress(FileProgress { file: 0, done: 0, total });
    for i in 0..total {
        progress(FileProgress { file: 0, done: i + 1, total });
        let frame = source.frame(i)?;
        let earlier = source.scans_before(i, depth.accumulate_s);
        outputs
            .insert(frame.stamp_ns, infer_frame(&frame, &source.tf, &earlier, model, cfg, options, &device)?);
    }
    let pano_topic = source.frames.pano_topic.clone();
    let mut predictions = 0usize;
    let writer = copy_and_add(
        input,
        output,
        &WriterOptions::default(),
        &[topics.bev_pred.as_str(), topics.sda.as_str()],
        |message, writer| {
            if message.channel.topic == pano_topic
                && let Some(InferredFrame { bev_pred, sda }) = outputs.get(&message.log_time)
            {
                writer.write(&topics.bev_pred, bev_pred, message.log_time)?;
                writer.write(&topics.sda, sda, message.log_time)?;
                predictions += 1;
            }
            Ok(())
        },
    )?;
    Ok(InferSummary { path: writer.finish()?, predictions })
}

/// The model's answer on one frame, as the recorded messages `infer_recording` writes.
#[derive(Clone, Debug)]
pub struct InferredFrame {
    /// The prediction (`/humanoidpano/bev/pred`).
    pub bev_pred: BevMap,
    /// The SDA trace of the query cells on the `trace_stride` grid (`/humanoidpano/sda`).
    pub sda: SdaTrace,
}

/// Runs `model` (of config `cfg`) on `frame`, its gravity reference from `tf` and `earlier` scans added to
/// its depth (`Source::scans_before`): the prediction and the SDA trace `infer_recording` writes for it (the
/// viewer's live prediction runs this too).
pub fn infer_frame(
    frame: &Frame,
    tf: &TfBuffer,
    earlier: &[LidarScan],
    model: &HumanoidPano,
    cfg: &ModelConfig,
    options: &InferOptions<'_>,
    device: &Device,
) -> Result<InferredFrame> {
    let inputs = frame_inputs(frame, tf, earlier, cfg)?;
    let gravity = frame_gravity(frame, tf);
    let prediction = predict_frame(model, cfg, &inputs, &gravity, options.adjustment, device)?;
    let selection = TraceSelection::Stride(options.trace_stride.max(1));
    let trace = build_trace(
        &prediction.output,
        &cfg.name,
        0,
        &prediction.queries,
        &selection.indices(&prediction.queries),
    )?;
    let bev_pred = prediction_map(frame, cfg, &gravity, prediction);
    Ok(InferredFrame { bev_pred, sda: trace_message(frame.pano_stamp_ns, trace) })
}

/// The prediction as a recorded BEV map: the grid lies in `bev`, its pose given in the camera's frame (the
/// tilt it was levelled by); heights of the measured cells only (a ground query's P is the assumed floor,
/// not a measurement).
pub fn prediction_map(
    frame: &Frame,
    cfg: &ModelConfig,
    gravity: &Gravity,
    prediction: FramePrediction,
) -> BevMap {
    let FramePrediction { queries, labels, confidence, .. } = prediction;
    let mut heights = vec![f32::NAN; cfg.grid.cell_count()];
    for ((&c, p), &measured) in queries.cells.iter().zip(&queries.points_bev_m).zip(&queries.measured) {
        if measured {
            heights[c as usize] = p[2];
        }
    }
    BevMap {
        header: Header { stamp_ns: frame.pano_stamp_ns, frame_id: frame.pano_frame().to_string() },
        map_frame_id: "bev".into(),
        parent_from_bev: Some(gravity.pano_from_bev),
        rows: cfg.grid.rows as u32,
        cols: cfg.grid.cols as u32,
        resolution_m: cfg.grid.resolution_m,
        labels,
        observed: queries.mask(),
        heights,
        confidence,
    }
}

/// The model's SDA trace as a recorded message stamped `stamp_ns` in `bev`.
fn trace_message(stamp_ns: u64, trace: trace::SdaTrace) -> SdaTrace {
    SdaTrace {
        header: Header { stamp_ns, frame_id: "bev".into() },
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
    }
}
