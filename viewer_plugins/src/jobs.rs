//! Background work a plugin asks the app for (plugins have no files and no threads): a request with a shared
//! status handle (`pipeline::jobs::JobStatus`) the app's worker fills in and the plugin polls.
//!
//! The plugin never blocks on a job: it reads a snapshot of the status each UI frame and may cancel. The
//! app services each request however its platform allows (a thread natively, a web worker in a browser).

use std::sync::Arc;

use humanoidpano::Isometry3;
use humanoidpano::calib::drift::FrameScore as AlignmentScore;
use pipeline::jobs::{JobError, JobStatus};

/// One point of a refinement's cost curve.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct CurvePoint {
    /// 0: first pass, 1: the polish after re-deskewing with the first pass's estimate.
    pub pass: usize,
    /// Pyramid level of that pass (costs of different levels are not comparable).
    pub level: usize,
    /// Evaluations since the start, both passes.
    pub evaluation: usize,
    pub best_cost: f64,
}

/// What an automatic refinement reports.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct RefineReport {
    pub curve: Vec<CurvePoint>,
    /// The best estimate so far (the result once finished).
    pub best: Option<Isometry3>,
    pub frames_used: usize,
    /// NID over the frames at the start and at the result (finest level), when finished.
    pub initial_nid: Option<f64>,
    pub final_nid: Option<f64>,
    pub evaluations: usize,
    pub seconds: f64,
    /// The camera time offset (stamp minus true mid-exposure) found, seconds, when it was estimated.
    pub time_offset_s: Option<f64>,
    /// Uncertainty and verdict of the result, when finished.
    pub assessment: Option<humanoidpano::calib::confidence::Assessment>,
}

/// One frame of the drift run.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct DriftPoint {
    /// Frame index on the timeline.
    pub index: usize,
    pub score: AlignmentScore,
    /// A synthetic recording's true rotation at this frame relative to the run's extrinsic (rotation
    /// vector, degrees; from `/synth/truth/tf`), for scoring the tracked one: never an input.
    pub truth_rotation_deg: Option<[f64; 3]>,
}

impl DriftPoint {
    /// How far the tracked rotation is from the truth, degrees (both relative to the run's extrinsic).
    pub fn tracking_error_deg(&self) -> Option<f64> {
        let (a, b) = (self.score.rotation_vector_deg?, self.truth_rotation_deg?);
        Some(((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2) + (a[2] - b[2]).powi(2)).sqrt())
    }
}

/// Work a plugin asks the app to do.
#[derive(Debug)]
pub enum Job {
    /// Refine `init` automatically over `frames` frames spread evenly over the open recording
    /// (`pipeline::calib::refine_recording`).
    CalibRefine {
        init: Isometry3,
        /// The camera time offset to start from (or to keep, without `time_offset`), seconds.
        init_time_offset_s: f64,
        frames: usize,
        /// Finest working width, pixels.
        max_width: u32,
        /// Refine the translation too (off: rotation only).
        translation: bool,
        /// Estimate the camera's time offset too (from `init_time_offset_s`).
        time_offset: bool,
        status: Arc<JobStatus<RefineReport>>,
    },
    /// The per-frame alignment score at `pano_from_lidar` over up to `frames` frames of the run and,
    /// with `track`, each frame's best rotation (`humanoidpano::calib::drift`).
    CalibDrift {
        pano_from_lidar: Isometry3,
        /// The camera time offset the scans are de-skewed for (the slider's), seconds.
        time_offset_s: f64,
        frames: usize,
        track: bool,
        status: Arc<JobStatus<Vec<DriftPoint>>>,
    },
    /// Save `text` as a file named after the open recording with `suffix` (e.g. `.calib.json`); the value
    /// is where it went.
    SaveText { suffix: String, text: String, status: Arc<JobStatus<String>> },
    /// A copy of the open recording whose `/tf_static` carries `pano_from_lidar` and whose panorama stamps
    /// are moved back by `time_offset_s` (the input is never modified), with `document` (our calibration
    /// JSON) in its metadata; the value is where it went.
    CorrectedCopy {
        pano_frame: String,
        lidar_frame: String,
        pano_from_lidar: Isometry3,
        /// Camera stamp minus true mid-exposure, seconds (0: the stamps are copied as they are).
        time_offset_s: f64,
        document: String,
        status: Arc<JobStatus<String>>,
    },
}

impl Job {
    /// Ends the job unserviced (no recording open, a platform without files), with `reason`.
    pub fn refuse(&self, reason: &str) {
        let reason = Err(JobError::refused(reason));
        match self {
            Job::CalibRefine { status, .. } => status.finish(reason),
            Job::CalibDrift { status, .. } => status.finish(reason),
            Job::SaveText { status, .. } | Job::CorrectedCopy { status, .. } => status.finish(reason),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_refused_job_ends_with_the_reason() {
        let job = Job::SaveText { suffix: ".x".into(), text: String::new(), status: JobStatus::new() };
        job.refuse("no recording open");
        let Job::SaveText { status, .. } = job else { unreachable!() };
        assert_eq!(status.snapshot().finished, Some(Err(JobError::refused("no recording open"))));
    }
}
