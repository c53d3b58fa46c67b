//! The one background-job mechanism: a status handle that the asker polls and the worker fills in (progress,
//! a message, the partial value, cancel, the typed outcome), and [`spawn`], which runs work on a named thread.
//! Knows nothing of what the work is (no recordings, no UI); in the browser (wasm32) `spawn` refuses.

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};

/// Why a job ended without its result. The text is for the user; it is made at the point of failure.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
pub enum JobError {
    /// It stopped because [`JobStatus::cancel`] asked it to; `reason` says what that left.
    #[error("{reason}")]
    Cancelled { reason: String },
    /// It was never run (no recording open, a platform without threads or files).
    #[error("{reason}")]
    Refused { reason: String },
    /// The work failed; `reason` is the source error's text.
    #[error("{reason}")]
    Failed { reason: String },
}

impl JobError {
    pub fn cancelled(reason: impl Into<String>) -> Self {
        Self::Cancelled { reason: reason.into() }
    }

    pub fn refused(reason: impl Into<String>) -> Self {
        Self::Refused { reason: reason.into() }
    }

    /// A failure, from the error that caused it (the text is all a job's asker needs of it).
    pub fn failed(source: impl std::fmt::Display) -> Self {
        Self::Failed { reason: source.to_string() }
    }
}

/// A pipeline run's error as a job's outcome: [`crate::Error::Cancelled`] stays a cancel.
impl From<crate::Error> for JobError {
    fn from(err: crate::Error) -> Self {
        match err {
            crate::Error::Cancelled { .. } => Self::cancelled(err.to_string()),
            err => Self::failed(err),
        }
    }
}

/// What a job has done so far.
#[derive(Clone, Debug, PartialEq)]
pub struct JobState<T> {
    /// 0..=1, for a progress bar.
    pub fraction: f32,
    /// One line on what is happening now.
    pub message: String,
    /// The job's value: partial while it runs, final once [`Self::finished`] is set.
    pub value: Option<T>,
    /// `Some` once the job ended.
    pub finished: Option<Result<(), JobError>>,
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
}

impl<T> JobStatus<T> {
    /// Changes the state (the worker's side).
    pub fn update(&self, change: impl FnOnce(&mut JobState<T>)) {
        match self.state.lock() {
            Ok(mut state) => change(&mut state),
            Err(poisoned) => change(&mut poisoned.into_inner()),
        }
    }

    /// Ends the job with `result` (a failure keeps the partial value).
    pub fn finish(&self, result: Result<(), JobError>) {
        self.update(|s| {
            if result.is_ok() {
                s.fraction = 1.0;
            }
            s.finished = Some(result);
        });
    }

    pub fn is_finished(&self) -> bool {
        let mut finished = false;
        self.update(|s| finished = s.finished.is_some());
        finished
    }

    /// Asks the worker to stop at its next progress report.
    pub fn cancel(&self) {
        self.cancel.store(true, Ordering::Relaxed);
    }

    pub fn is_cancelled(&self) -> bool {
        self.cancel.load(Ordering::Relaxed)
    }
}

/// Runs `work` on a thread named `name` and ends `status` with its result (a panic ends it as
/// [`JobError::Failed`]). `None` when no thread could start: `status` then holds why. In the browser build
/// there are no threads: the job is refused ([`JobError::Refused`]) and `work` never runs.
pub fn spawn<T, F>(name: &str, status: Arc<JobStatus<T>>, work: F) -> Option<std::thread::JoinHandle<()>>
where
    T: Send + 'static,
    F: FnOnce(&JobStatus<T>) -> Result<(), JobError> + Send + 'static,
{
    #[cfg(target_arch = "wasm32")]
    {
        drop(work);
        status.finish(Err(JobError::refused(format!("{name}: the browser build has no threads"))));
        None
    }
    #[cfg(not(target_arch = "wasm32"))]
    {
        let worker_status = status.clone();
        let thread_name = name.to_owned();
        let started = std::thread::Builder::new().name(name.to_owned()).spawn(move || {
            let ran = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| work(&worker_status)));
            let result =
                ran.unwrap_or_else(|_| Err(JobError::failed(format!("the {thread_name} thread panicked"))));
            worker_status.finish(result);
        });
        match started {
            Ok(handle) => Some(handle),
            Err(err) => {
                status.finish(Err(JobError::failed(format!("could not start a thread for {name}: {err}"))));
                None
            }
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
        status.finish(Err(JobError::cancelled("cancelled")));
        let end = status.snapshot();
        assert_eq!(end.finished, Some(Err(JobError::cancelled("cancelled"))));
        assert_eq!(end.value, Some(vec![1, 2]), "a failed job keeps its partial value");
    }

    #[test]
    fn spawned_work_ends_its_status() {
        let status = JobStatus::<u32>::new();
        let handle = spawn("job test", status.clone(), |status| {
            status.update(|s| s.value = Some(7));
            Ok(())
        });
        handle.expect("a thread").join().unwrap();
        let end = status.snapshot();
        assert_eq!((end.value, end.finished, end.fraction), (Some(7), Some(Ok(())), 1.0));

        let status = JobStatus::<u32>::new();
        spawn("job test", status.clone(), |_| Err(JobError::failed("no such file"))).unwrap().join().unwrap();
        assert_eq!(status.snapshot().finished, Some(Err(JobError::failed("no such file"))));
    }

    #[test]
    fn a_panicking_job_still_ends() {
        let status = JobStatus::<u32>::new();
        let handle = spawn("panicking job", status.clone(), |_| panic!("boom"));
        handle.unwrap().join().unwrap();
        let Some(Err(JobError::Failed { reason })) = status.snapshot().finished else { panic!("not failed") };
        assert!(reason.contains("panicking job"), "{reason}");
    }
}
