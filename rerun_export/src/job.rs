//! An export on a background thread, for the viewer, through the one job mechanism (`pipeline::jobs`):
//! progress and cancel on its status, the summary as its value. Owns the thread; the export is `export`'s.

use std::ops::ControlFlow;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::thread::JoinHandle;

use pipeline::jobs::{self, JobError, JobStatus};
use recording::file::Recording;

use crate::error::{Error, Result};
use crate::export::{ExportOptions, ExportSummary, export};

/// A running export. Poll [`status`](Self::status) from the UI thread (fraction and "done / total frames"
/// while it runs, the summary as its value once finished), cancel through it (the partial file is removed,
/// the outcome is [`JobError::Cancelled`]). Dropping the job cancels it and waits for the thread.
#[derive(Debug)]
pub struct ExportJob {
    status: Arc<JobStatus<ExportSummary>>,
    thread: Option<JoinHandle<()>>,
    out: PathBuf,
}

impl ExportJob {
    /// Opens `input` and exports it to `out` on a new thread.
    pub fn spawn(input: PathBuf, out: PathBuf, options: ExportOptions) -> Self {
        Self::start(out, move |out, progress| {
            let recording = Recording::open(&input)?;
            export(&recording, &options, out, progress)
        })
    }

    /// Exports an already opened recording (the viewer's) to `out` on a new thread.
    pub fn spawn_opened(recording: Arc<Recording>, out: PathBuf, options: ExportOptions) -> Self {
        Self::start(out, move |out, progress| export(&recording, &options, out, progress))
    }

    fn start<F>(out: PathBuf, work: F) -> Self
    where
        F: FnOnce(&Path, &mut dyn FnMut(usize, usize) -> ControlFlow<()>) -> Result<ExportSummary>
            + Send
            + 'static,
    {
        let status = JobStatus::new();
        status.update(|s| s.message = progress_line(0, 0));
        let thread_out = out.clone();
        let thread = jobs::spawn("rerun-export", status.clone(), move |status| {
            let mut progress = |done: usize, total: usize| {
                status.update(|s| {
                    s.fraction = if total > 0 { done as f32 / total as f32 } else { 0.0 };
                    s.message = progress_line(done, total);
                });
                if status.is_cancelled() { ControlFlow::Break(()) } else { ControlFlow::Continue(()) }
            };
            match work(&thread_out, &mut progress) {
                Ok(summary) => {
                    status.update(|s| s.value = Some(summary));
                    Ok(())
                }
                Err(err @ Error::Cancelled) => Err(JobError::cancelled(err.to_string())),
                Err(err) => Err(JobError::failed(err)),
            }
        });
        Self { status, thread, out }
    }

    /// The output path.
    pub fn out(&self) -> &Path {
        &self.out
    }

    /// Progress, cancel and the outcome.
    pub fn status(&self) -> &Arc<JobStatus<ExportSummary>> {
        &self.status
    }

    /// Waits for the thread: the summary, or why there is none.
    pub fn wait(mut self) -> std::result::Result<ExportSummary, JobError> {
        self.join();
        let mut outcome = Err(JobError::failed("the export ended without a result"));
        self.status.update(|s| match (s.finished.clone(), s.value.take()) {
            (Some(Ok(())), Some(summary)) => outcome = Ok(summary),
            (Some(Err(err)), _) => outcome = Err(err),
            _ => {}
        });
        outcome
    }

    fn join(&mut self) {
        if let Some(thread) = self.thread.take() {
            // The job catches its own panics and reports them on the status; a failed join adds nothing.
            drop(thread.join());
        }
    }
}

/// What the progress bar says.
fn progress_line(done: usize, total: usize) -> String {
    format!("{done} / {total} frames")
}

impl Drop for ExportJob {
    fn drop(&mut self) {
        if self.thread.is_some() {
            self.status.cancel();
            self.join();
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn scratch(name: &str) -> PathBuf {
        std::env::temp_dir().join(format!("hpano_export_job_{}_{name}", std::process::id()))
    }

    #[test]
    fn a_missing_input_fails_with_the_reason() {
        let out = scratch("missing.rrd");
        let job = ExportJob::spawn(scratch("missing.mcap"), out.clone(), ExportOptions::default());
        let Err(JobError::Failed { reason }) = job.wait() else { panic!("a missing input must fail") };
        assert!(reason.contains("missing.mcap"), "{reason}");
        assert!(!out.exists());
    }

    #[test]
    fn a_cancelled_export_leaves_no_file() {
        let walk = Path::new(env!("CARGO_MANIFEST_DIR")).join("../sample_logs/walk_clean.mcap");
        let recording = Arc::new(Recording::open(&walk).unwrap());
        let out = scratch("cancelled.rrd");
        let job = ExportJob::spawn_opened(recording, out.clone(), ExportOptions::default());
        job.status().cancel();
        assert!(matches!(job.wait(), Err(JobError::Cancelled { .. })));
        assert!(!out.exists(), "the partial file is removed");
    }
}
