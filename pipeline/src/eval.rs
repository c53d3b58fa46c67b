//! Evaluation over recordings with ground truth: one confusion matrix over all frames (a model's
//! predictions, or a majority baseline), optionally under pitch/roll noise. Scores only; prints nothing.

use std::path::PathBuf;

use humanoidpano::bev::BevLabels;
use humanoidpano::classes::NUM_CLASSES;
use humanoidpano::metrics::{ConfusionMatrix, MetricOptions, Metrics};
use humanoidpano::model::candle_core::Device;
use humanoidpano::model::{HumanoidPano, ModelConfig};
use humanoidpano::rotate::{DepthResampling, rotate_depth, rotate_f32, sphere_rotation};

use crate::model_io::{FileProgress, frame_gravity, frame_inputs, frame_labels, predict_frame};
use crate::source::Source;
use crate::{Error, Result};

/// How an evaluation runs.
#[derive(Clone, Copy, Debug, Default)]
pub struct EvalOptions<'a> {
    /// Rotate panorama and depth on the sphere by R(pitch, roll, 0), degrees (paper Table 3).
    pub noise_deg: Option<(f64, f64)>,
    /// Use every N-th frame.
    pub frame_stride: usize,
    /// Per-class logit offsets (logit adjustment), if any.
    pub adjustment: Option<&'a [f32]>,
    /// Leave void out (`MetricOptions::exclude_void`).
    pub exclude_void: bool,
}

/// How the scored (ground-truth observed) cells split into measured cells, which a depth (LiDAR) point
/// falls in, and the rest, which only a ground query (or, without them, the decoder's neighbourhood)
/// covers; accuracy on each.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, serde::Serialize)]
pub struct MeasuredSplit {
    pub scored_cells: u64,
    pub measured_cells: u64,
    pub correct_measured: u64,
    pub correct_other: u64,
}

impl MeasuredSplit {
    /// Adds one frame: ground truth, its observed mask, the prediction and the measured-cell mask.
    pub fn add(&mut self, gt: &[u8], observed: &[bool], pred: &[u8], measured_mask: &[u8]) {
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
}

/// The result of an evaluation.
#[derive(Clone, Debug)]
pub struct Evaluation {
    /// Frames with ground truth that were scored.
    pub frames: usize,
    pub metrics: Metrics,
    /// The measured / other split of a model's scored cells (None for the baseline).
    pub measured: Option<MeasuredSplit>,
}

/// Scores `model` (of config `cfg`), or without one the majority baseline (every cell the most frequent
/// ground-truth class of the evaluated frames), on every `frame_stride`-th frame with ground truth of `paths`.
/// The noise is an unknown camera rotation: the model keeps the recorded gravity.
pub fn evaluate(
    paths: &[PathBuf],
    cfg: &ModelConfig,
    model: Option<&HumanoidPano>,
    options: &EvalOptions<'_>,
    progress: &mut dyn FnMut(FileProgress),
) -> Result<Evaluation> {
    let device = Device::Cpu;
    let rotation = options.noise_deg.map(|(p, r)| sphere_rotation(p.to_radians(), r.to_radians(), 0.0));
    let mut cm = ConfusionMatrix::new(NUM_CLASSES)?;
    let mut gts: Vec<BevLabels> = Vec::new();
    let mut frames = 0usize;
    let mut coverage = MeasuredSplit::default();
    for (file, path) in paths.iter().enumerate() {
        let source = Source::open(path)?;
        let picked: Vec<usize> = (0..source.frames.len()).step_by(options.frame_stride.max(1)).collect();
        let total = picked.len();
        progress(FileProgress { file, done: 0, total });
        for (k, i) in picked.into_iter().enumerate() {
            progress(FileProgress { file, done: k + 1, total });
            let frame = source.frame(i)?;
            let Some(map) = &frame.bev_gt else { continue };
            let gt = frame_labels(map, cfg)?;
            frames += 1;
            let Some(model) = model else {
                gts.push(gt);
                continue;
            };
            let mut inputs = frame_inputs(&frame, cfg)?;
            if let Some(r) = rotation {
                inputs.pano = rotate_f32(&inputs.pano, r);
                inputs.depth = rotate_depth(&inputs.depth, r, DepthResampling::Splat);
            }
            let gravity = frame_gravity(&frame, &source.tf);
            let prediction = predict_frame(model, cfg, &inputs, &gravity, options.adjustment, &device)?;
            cm.add_slices(&gt.labels, &prediction.labels, Some(&gt.observed))?;
            coverage.add(&gt.labels, &gt.observed, &prediction.labels, &prediction.queries.mask());
        }
    }
    if frames == 0 {
        return Err(Error::NoGroundTruth { paths: paths.to_vec() });
    }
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
    let metrics = cm.metrics(MetricOptions { exclude_void: options.exclude_void });
    Ok(Evaluation { frames, metrics, measured: model.is_some().then_some(coverage) })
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
    }
}
