//! Drift over a run: per frame of a recording, the alignment score at a fixed extrinsic or, tracking, the
//! rotation that best aligns it (warm-started from the previous frame). Reports each frame; never plots.

use humanoidpano::Isometry3;
use humanoidpano::calib::cost::{CameraTiming, CostOptions, Stitch};
use humanoidpano::calib::drift::{FrameScore, frame_scores, track_windows};
use humanoidpano::calib::perturb;
use recording::file::Recording;
use recording::frames::FrameIndex;
use recording::tf::TfBuffer;

use super::frames::{evenly_spaced, load_calib_frames_at};
use crate::{Error, Result};

/// How a drift run samples and scores the recording.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct DriftOptions {
    /// Frames scored, spread evenly over the recording (clamped to 1..=100 000).
    pub frames: usize,
    /// Find each frame's best rotation (with its `neighbours`, warm-started) instead of
    /// scoring the given extrinsic only.
    pub track: bool,
    /// Working width of the panoramas, pixels.
    pub width_px: u32,
    /// The camera's time offset (stamp minus true mid-exposure), seconds: each scan is de-skewed to the
    /// panorama's true exposure time (`load_calib_frames_at`); 0 takes the stamps as they are.
    pub time_offset_s: f64,
    /// The camera's rolling-shutter readout, top row to bottom row, seconds (0: global shutter): tracking
    /// moves each point to when its row was exposed.
    pub readout_s: f64,
    /// Tracking aligns each frame with this many neighbours in the recording either side of it (1 by
    /// default: with 2, 3 or 5 the 1024-px drifting walks above tracked no better, the mount moving within
    /// the window).
    pub neighbours: usize,
    /// The NID's regions while tracking (see [`CostOptions::regions`]); the untracked scores use one
    /// histogram per frame, as the review's per-frame scores do. 16 x 8 by default: on 3 s drifting walks
    /// at 1024 px (1.5 deg drift, seeds 2 and 5, 10 frames each) the tracking error was median 0.057 and
    /// 0.069 deg, worst 0.095 and 0.133 deg, against 0.084 / 0.111 and 0.145 / 0.196 deg with 1 x 1.
    pub regions: (u8, u8),
    /// How the panoramas were stitched (see [`camera_stitch`](super::camera_stitch)).
    pub stitch: Stitch,
}

impl Default for DriftOptions {
    fn default() -> Self {
        Self {
            frames: 50,
            track: false,
            width_px: 1024,
            time_offset_s: 0.0,
            readout_s: 0.0,
            neighbours: 1,
            regions: (16, 8),
            stitch: Stitch::NONE,
        }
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
    let DriftOptions { frames, track, width_px, time_offset_s, readout_s, neighbours, regions, stitch } =
        *options;
    if !(time_offset_s.is_finite() && time_offset_s.abs() <= 1.0) {
        return Err(Error::InvalidTimeOffset { seconds: time_offset_s });
    }
    if !(readout_s.is_finite() && (0.0..=1.0).contains(&readout_s)) {
        return Err(Error::InvalidOption {
            what: "rolling-shutter readout".into(),
            value: format!("{readout_s} s: must be within 0..=1 s"),
        });
    }
    let timing = CameraTiming { offset_s: time_offset_s, readout_s };
    let indices = evenly_spaced(index.len(), frames.clamp(1, 100_000));
    let total = indices.len();
    let cost_options = CostOptions { stitch, ..CostOptions::default() };
    let track_options = CostOptions { regions, ..cost_options };
    // With tracking, each frame starts from the previous frame's best rotation.
    let mut previous = *pano_from_lidar;
    for (k, &i) in indices.iter().enumerate() {
        if cancelled() {
            return Err(Error::Cancelled { done: k, total });
        }
        let at_frame = |cause: Error| Error::AtFrame { index: i, cause: Box::new(cause) };
        let load = |indices: &[usize]| -> Result<Vec<_>> {
            let mut frames = load_calib_frames_at(
                recording,
                index,
                tf,
                indices,
                pano_from_lidar,
                odom_frame,
                time_offset_s,
            )
            .map_err(at_frame)?;
            for frame in &mut frames {
                frame.grey = frame.grey.at_most(width_px);
            }
            Ok(frames)
        };
        let Some(own) = load(&[i])?.pop() else { continue };
        let stamp_ns = own.stamp_ns;
        let mut loaded = vec![own];
        if track {
            // Tracking aligns the frame with its neighbours in the recording (a tenth of a second either way
            // at 10 Hz with one: the mount drifts over seconds): more points than one frame has.
            let around: Vec<usize> = (1..=neighbours.min(1000))
                .flat_map(|d| [i.checked_sub(d), Some(i + d).filter(|&n| n < index.len())])
                .flatten()
                .collect();
            loaded.extend(load(&around)?);
        }
        let score = if track {
            let mut scores = track_windows(
                1,
                &mut |_| std::mem::take(&mut loaded),
                pano_from_lidar,
                &previous,
                width_px,
                track_options,
                Some(&timing),
                &mut |_, _| true,
            )
            .map_err(|e| at_frame(e.into()))?;
            let Some(mut score) = scores.pop() else { continue };
            let v = score.rotation_vector_deg.unwrap_or_default().map(f64::to_radians);
            previous = perturb(pano_from_lidar, &[v[0], v[1], v[2], 0.0, 0.0, 0.0]);
            score.stamp_ns = stamp_ns;
            score
        } else {
            let one = &loaded[..1];
            let mut scores =
                frame_scores(one, pano_from_lidar, width_px, cost_options).map_err(|e| at_frame(e.into()))?;
            let Some(score) = scores.pop() else { continue };
            score
        };
        progress(DriftStep { done: k + 1, total, index: i, score });
    }
    Ok(())
}
