//! Background work a plugin asks the app for (plugins have no files and no threads): a request with a shared
//! status handle the app's worker fills in (progress, partial values, the outcome) and the plugin polls.
//!
//! The plugin never blocks on a job: it reads a snapshot of the status each UI frame and may cancel. The
//! app services each request however its platform allows (a thread natively, a web worker in a browser).

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};

use humanoidpano::Isometry3;
use humanoidpano::calib::drift::FrameScore as AlignmentScore;

/// What a job has done so far.
#[derive(Clone, Debug, PartialEq)]
pub struct JobState<T> {
    /// 0..=1, for a progress bar.
    pub fraction: f32,
    /// One line on what is happening now.
    pub message: String,
    /// The job's value: partial while it runs, final once [`Self::finished`] is set.
    pub value: Option<T>,
    /// `Some` once the job ended: `Ok` or the reason it failed (cancelling is an `Err` too).
    pub finished: Option<Result<(), String>>,
}

impl<T> Default for JobState<T> {
    fn default() -> Self {
        Self { fraction: 0.0, message: String::new(), value: None, finished: None }
    }
}

/// The handle both sides hold.
#[derive(Debug)]
pub struct JobStatus<T> {
    state: Mutex<JobState<T>>,
    cancel: AtomicBool,
}

impl<T> Default for JobStatus<T> {
    fn default() -> Self {
        Self { state: Mutex::new(JobState::default()), cancel: AtomicBool::new(false) }
    }
}

impl<T: Clone> JobStatus<T> {
    pub fn new() -> Arc<Self> {
        Arc::new(Self::default())
    }

    /// A copy of the current state (the lock is held only for the copy).
    pub fn snapshot(&self) -> JobState<T> {
        match self.state.lock() {
            Ok(state) => state.clone(),
            Err(poisoned) => poisoned.into_inner().clone(),
        }
    }

    /// Changes the state (the worker's side).
    pub fn update(&self, change: impl FnOnce(&mut JobState<T>)) {
        match self.state.lock() {
            Ok(mut state) => change(&mut state),
            Err(poisoned) => change(&mut poisoned.into_inner()),
        }
    }

    /// Ends the job with `result` (a failure keeps the partial value).
    pub fn finish(&self, result: Result<(), String>) {
        self.update(|s| {
            if result.is_ok() {
                s.fraction = 1.0;
            }
            s.finished = Some(result);
        });
    }

    pub fn is_finished(&self) -> bool {
        self.snapshot().finished.is_some()
    }

    /// Asks the worker to stop at its next progress report.
    pub fn cancel(&self) {
        self.cancel.store(true, Ordering::Relaxed);
    }

    pub fn is_cancelled(&self) -> bool {
        self.cancel.load(Ordering::Relaxed)
    }
}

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
}

/// One frame of the drift run.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct DriftPoint {
    /// Frame index on the timeline.
    pub index: usize,
    pub score: AlignmentScore,
}

/// Work a plugin asks the app to do.
#[derive(Debug)]
pub enum Job {
    /// Refine `init` automatically over `frames` frames spread evenly over the open recording
    /// (`recording::calib_export::refine_recording`).
    CalibRefine {
        init: Isometry3,
        frames: usize,
        /// Finest working width, pixels.
        max_width: u32,
        /// Refine the translation too (off: rotation only).
        translation: bool,
        status: Arc<JobStatus<RefineReport>>,
    },
    /// The per-frame alignment score at `pano_from_lidar` over up to `frames` frames of the run and,
    /// with `track`, each frame's best rotation (`humanoidpano::calib::drift`).
    CalibDrift {
        pano_from_lidar: Isometry3,
        frames: usize,
        track: bool,
        status: Arc<JobStatus<Vec<DriftPoint>>>,
    },
    /// Save `text` as a file named after the open recording with `suffix` (e.g. `.calib.json`); the value
    /// is where it went.
    SaveText { suffix: String, text: String, status: Arc<JobStatus<String>> },
    /// A copy of the open recording whose `/tf_static` carries `pano_from_lidar` (the input is never
    /// modified), with `document` (our calibration JSON) in its metadata; the value is where it went.
    CorrectedCopy {
        pano_frame: String,
        lidar_frame: String,
        pano_from_lidar: Isometry3,
        document: String,
        status: Arc<JobStatus<String>>,
    },
}

impl Job {
    /// Ends the job unserviced (no recording open, a platform without files), with `reason`.
    pub fn refuse(&self, reason: &str) {
        let reason = Err(reason.to_owned());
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
    fn status_reports_progress_cancel_and_outcome() {
        let status = JobStatus::<Vec<u32>>::new();
        assert!(!status.is_finished() && !status.is_cancelled());
        status.update(|s| {
            s.fraction = 0.5;
            s.value = Some(vec![1, 2]);
        });
        let seen = status.snapshot();
        assert_eq!((seen.fraction, seen.value.as_deref()), (0.5, Some(&[1, 2][..])));
        status.cancel();
        assert!(status.is_cancelled());
        status.finish(Err("cancelled".into()));
        let end = status.snapshot();
        assert_eq!(end.finished, Some(Err("cancelled".into())));
        assert_eq!(end.value, Some(vec![1, 2]), "a failed job keeps its partial value");
        let job = Job::SaveText { suffix: ".x".into(), text: String::new(), status: JobStatus::new() };
        job.refuse("no recording open");
        let Job::SaveText { status, .. } = job else { unreachable!() };
        assert_eq!(status.snapshot().finished, Some(Err("no recording open".into())));
    }
}
