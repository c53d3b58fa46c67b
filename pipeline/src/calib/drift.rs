//! Drift over a run: per frame of a recording, the alignment score at a fixed extrinsic or, tracking, the
//! rotation that best aligns it (warm-started from the previous frame). Reports each frame; never plots.

use humanoidpano::Isometry3;
use humanoidpano::calib::cost::CostOptions;
use humanoidpano::calib::drift::{FrameScore, frame_scores, track_drift};
use humanoidpano::calib::{delta_between, perturb};
use recording::file::Recording;
use recording::frames::FrameIndex;
use recording::tf::TfBuffer;

use super::frames::{evenly_spaced, load_calib_frames};
use crate::{Error, Result};

/// How a drift run samples and scores the recording.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct DriftOptions {
    /// Frames scored, spread evenly over the recording (clamped to 1..=100 000).
    pub frames: usize,
    /// Find each frame's best rotation (warm-started) instead of scoring the given extrinsic only.
    pub track: bool,
    /// Working width of the panoramas, pixels.
    pub width_px: u32,
}

impl Default for DriftOptions {
    fn default() -> Self {
        Self { frames: 50, track: false, width_px: 1024 }
    }
}

/// One scored frame of a drift run.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct DriftStep {
    /// Frames handled so far (this one included) and in all.
    pub done: usize,
    pub total: usize,
    /// The frame's index in the recording's frame index.
    pub index: usize,
    /// With tracking, the rotation fields are relative to the given extrinsic.
    pub score: FrameScore,
}

/// Scores `options.frames` frames of the recording at `pano_from_lidar` (scans de-skewed in `odom_frame`
/// with it), calling `progress` after each scored frame; frames without a scan are skipped. `cancelled` is
/// asked before each frame: a cancelled run ends with [`Error::Cancelled`] (the frames reported so far stand).
pub fn drift_over_recording(
    recording: &Recording,
    index: &FrameIndex,
    tf: &TfBuffer,
    pano_from_lidar: &Isometry3,
    options: &DriftOptions,
    odom_frame: &str,
    progress: &mut dyn FnMut(DriftStep),
    cancelled: &dyn Fn() -> bool,
) -> Result<()> {
    let DriftOptions { frames, track, width_px } = *options;
    let indices = evenly_spaced(index.len(), frames.clamp(1, 100_000));
    let total = indices.len();
    let cost_options = CostOptions::default();
    // With tracking, each frame starts from the previous frame's best rotation.
    let mut previous = *pano_from_lidar;
    for (k, &i) in indices.iter().enumerate() {
        if cancelled() {
            return Err(Error::Cancelled { done: k, total });
        }
        let at_frame = |cause: Error| Error::AtFrame { index: i, cause: Box::new(cause) };
        let loaded =
            load_calib_frames(recording, index, tf, &[i], pano_from_lidar, odom_frame).map_err(at_frame)?;
        let Some(mut frame) = loaded.into_iter().next() else { continue };
        frame.grey = frame.grey.at_most(width_px);
        let one = std::slice::from_ref(&frame);
        let score = if track {
            let mut scores = track_drift(one, &previous, width_px, cost_options, &mut |_, _| true)
                .map_err(|e| at_frame(e.into()))?;
            let Some(mut score) = scores.pop() else { continue };
            let v = score.rotation_vector_deg.unwrap_or_default().map(f64::to_radians);
            previous = perturb(&previous, &[v[0], v[1], v[2], 0.0, 0.0, 0.0]);
            let offset = delta_between(pano_from_lidar, &previous);
            let v = [offset[0].to_degrees(), offset[1].to_degrees(), offset[2].to_degrees()];
            score.rotation_vector_deg = Some(v);
            score.rotation_offset_deg = Some((v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt());
            score
        } else {
            let mut scores =
                frame_scores(one, pano_from_lidar, width_px, cost_options).map_err(|e| at_frame(e.into()))?;
            let Some(score) = scores.pop() else { continue };
            score
        };
        progress(DriftStep { done: k + 1, total, index: i, score });
    }
    Ok(())
}
