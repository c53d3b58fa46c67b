//! The automatic refinement over a recording: two passes of `humanoidpano::calib::refine`, the second on
//! frames de-skewed again with the first pass's extrinsic. Reports progress; writes nothing.

use humanoidpano::Isometry3;
use humanoidpano::calib::{RefineOptions, RefineProgress, RefineResult, refine};
use recording::file::Recording;
use recording::frames::FrameIndex;
use recording::tf::TfBuffer;

use super::frames::load_calib_frames_at;
use crate::{Error, Result};

/// Refines `init` (and, with `options.time_offset`, the camera time offset from `init_time_offset_s`) on
/// frames `indices` in two passes: de-skew with `init` and refine, then de-skew again with the refined
/// extrinsic and time offset and polish from finer levels (the LiDAR's motion is derived from the extrinsic, so
/// a wrong start biases the first pass's de-skew: about 0.1 deg at 3 deg off on a walking robot).
/// `progress(pass, report)` returns `false` to cancel. Returns the polished result (its `initial` and
/// `initial_terms` are the first pass's; its assessment the second's) and the evaluations of both passes.
/// A result no better than the start is replaced by the start, with the reason in its assessment.
#[allow(clippy::too_many_arguments)]
pub fn refine_recording(
    recording: &Recording,
    index: &FrameIndex,
    tf: &TfBuffer,
    indices: &[usize],
    init: &Isometry3,
    init_time_offset_s: f64,
    options: &RefineOptions,
    odom_frame: &str,
    progress: &mut dyn FnMut(usize, &RefineProgress) -> bool,
) -> Result<(RefineResult, usize)> {
    let frames = load_calib_frames_at(recording, index, tf, indices, init, odom_frame, init_time_offset_s)?;
    if frames.is_empty() {
        return Err(Error::NoCalibFrames);
    }
    // The first pass stops a level short of the finest: the second pass, on frames de-skewed again, works
    // there.
    let finest = frames[0].grey.width.min(options.max_width);
    let first_options = RefineOptions {
        assess: None,
        max_width: (finest / 2).max(options.coarsest_width.min(finest)),
        ..*options
    };
    let first = refine(&frames, init, &first_options, &mut |p| progress(0, p))?;
    if first.cancelled {
        let evaluations = first.evaluations;
        return Ok((first, evaluations));
    }
    let frames = load_calib_frames_at(
        recording,
        index,
        tf,
        indices,
        &first.pano_from_lidar,
        odom_frame,
        first.time_offset_s,
    )?;
    let polish = RefineOptions {
        coarsest_width: (options.max_width / 2).max(options.coarsest_width),
        rotation_step_px: 1.0,
        translation_step_m: options.translation_step_m * 0.25,
        time_step_s: options.time_step_s * 0.25,
        // The first pass chose among the time offset's starts.
        time_starts: 1,
        ..*options
    };
    let second = refine(&frames, &first.pano_from_lidar, &polish, &mut |p| progress(1, p))?;
    let evaluations = first.evaluations + second.evaluations;
    // The start's cost on frames de-skewed with the start, against the end's on frames de-skewed with it.
    let result = RefineResult {
        initial: *init,
        initial_terms: first.initial_terms,
        initial_time_offset_s: first.initial_time_offset_s,
        ..second
    };
    Ok((result.no_worse_than_start(&options.cost), evaluations))
}
