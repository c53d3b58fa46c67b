//! Drift over a run: the per-frame alignment score at a fixed extrinsic and, optionally, the per-frame
//! rotation that best aligns each frame (warm-started), so joint-induced camera drift shows up. No plotting.

use serde::{Deserialize, Serialize};

use super::cost::{AlignmentCost, CameraTiming, CostOptions};
use super::optimise::{NelderMeadOptions, nelder_mead};
use super::{CalibFrame, Result, perturb};
use crate::Isometry3;

/// The alignment of one frame.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct FrameScore {
    pub stamp_ns: u64,
    /// NID of this frame alone at the given extrinsic (lower is better).
    pub nid: f64,
    /// Depth-edge term of this frame alone (lower is better).
    pub edge: f64,
    pub points: usize,
    /// With tracking: the rotation (degrees) from the given extrinsic to this frame's best one.
    pub rotation_offset_deg: Option<f64>,
    /// With tracking: that rotation as [roll, pitch, yaw]-axis components (rotation vector, degrees).
    pub rotation_vector_deg: Option<[f64; 3]>,
}

/// Per-frame scores of `frames` at `pano_from_lidar`, images at most `max_width` wide.
pub fn frame_scores(
    frames: &[CalibFrame],
    pano_from_lidar: &Isometry3,
    max_width: u32,
    options: CostOptions,
) -> Result<Vec<FrameScore>> {
    let cost = AlignmentCost::new(frames, pano_from_lidar, max_width, options)?;
    Ok(cost
        .frame_terms(pano_from_lidar)
        .into_iter()
        .zip(frames)
        .map(|(t, f)| FrameScore {
            stamp_ns: f.stamp_ns,
            nid: t.nid,
            edge: t.edge,
            points: t.points,
            rotation_offset_deg: None,
            rotation_vector_deg: None,
        })
        .collect())
}

/// Rotation-only alignment (the lever arm held at `start`'s) over `count` windows of frames, `window(k)`
/// giving the frames of the k-th (made one at a time, so overlapping windows share their frames' memory
/// until then): each step aligns the frames of one window together (a frame and its neighbours, whose drift is the same within a few tenths of a second:
/// more points, less noise), starting from `start` and then from the previous window's best. Rotations are
/// reported relative to `pano_from_lidar`; a score's stamp is its window's middle frame's. With `timing`
/// every point is moved to when the camera saw it (the time offset and rolling-shutter readout, see
/// [`AlignmentCost::cost_timed`]).
#[allow(clippy::too_many_arguments)]
pub fn track_windows(
    count: usize,
    window: &mut dyn FnMut(usize) -> Vec<CalibFrame>,
    pano_from_lidar: &Isometry3,
    start: &Isometry3,
    max_width: u32,
    options: CostOptions,
    timing: Option<&CameraTiming>,
    progress: &mut dyn FnMut(usize, usize) -> bool,
) -> Result<Vec<FrameScore>> {
    let mut out = Vec::with_capacity(count);
    let mut previous = *start;
    for k in 0..count {
        let frames = window(k);
        let Some(middle) = frames.get(frames.len() / 2) else { continue };
        let cost = AlignmentCost::new(&frames, &previous, max_width, options)?;
        let step = 1.5 * std::f64::consts::TAU / cost.equirect().width as f64;
        let base = previous;
        let nm = NelderMeadOptions {
            max_evaluations: 150,
            cost_tolerance: 1e-9,
            size_tolerance: 0.05,
            restarts: 1,
        };
        let m = nelder_mead(
            |x| Some(cost.cost_timed(&perturb(&base, &[x[0], x[1], x[2], 0.0, 0.0, 0.0]), timing)),
            &[0.0; 3],
            &[step; 3],
            &nm,
        );
        let best = perturb(&base, &[m.x[0], m.x[1], m.x[2], 0.0, 0.0, 0.0]);
        let terms = cost.terms_timed(&best, timing);
        let offset = super::delta_between(pano_from_lidar, &best);
        let v = [offset[0].to_degrees(), offset[1].to_degrees(), offset[2].to_degrees()];
        out.push(FrameScore {
            stamp_ns: middle.stamp_ns,
            nid: terms.nid,
            edge: terms.edge,
            points: cost.point_count(),
            rotation_offset_deg: Some((v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt()),
            rotation_vector_deg: Some(v),
        });
        previous = best;
        if !progress(k + 1, count) {
            break;
        }
    }
    Ok(out)
}
