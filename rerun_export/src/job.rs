//! An export on a background thread, for the viewer: progress to poll, cancel, and the result to collect.
//! Owns the thread and its shared counters; the export itself is `export`'s.

use std::ops::ControlFlow;
use std::path::PathBuf;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
use std::thread::JoinHandle;

use recording::file::Recording;

use crate::error::{Error, Result};
use crate::export::{ExportOptions, ExportSummary, export};

#[derive(Debug, Default)]
struct Shared {
    done: AtomicUsize,
    total: AtomicUsize,
    cancel: AtomicBool,
}

/// A running export. Poll [`progress`](Self::progress) from the UI thread, call
/// [`cancel`](Self::cancel) to stop it (the partial file is removed), and [`try_finish`](Self::try_finish)
/// until it yields the result. Dropping the job cancels it and waits for the thread.
#[derive(Debug)]
pub struct ExportJob {
    shared: Arc<Shared>,
    handle: Option<JoinHandle<Result<ExportSummary>>>,
    out: PathBuf,
}

impl ExportJob {
    /// Opens `input` and exports it to `out` on a new thread.
    pub fn spawn(input: PathBuf, out: PathBuf, options: ExportOptions) -> Result<Self> {
        Self::start(out, move |out, progress| {
            let recording = Recording::open(&input)?;
            export(&recording, &options, out, progress)
        })
    }

    /// Exports an already opened recording (the viewer's) to `out` on a new thread.
    pub fn spawn_opened(recording: Arc<Recording>, out: PathBuf, options: ExportOptions) -> Result<Self> {
        Self::start(out, move |out, progress| export(&recording, &options, out, progress))
    }

    fn start<F>(out: PathBuf, work: F) -> Result<Self>
    where
        F: FnOnce(&std::path::Path, &mut dyn FnMut(usize, usize) -> ControlFlow<()>) -> Result<ExportSummary>
            + Send
            + 'static,
    {
        let shared = Arc::new(Shared::default());
        let thread_shared = shared.clone();
        let thread_out = out.clone();
        let handle = std::thread::Builder::new()
            .name("rerun-export".into())
            .spawn(move || {
                let mut progress = |done: usize, total: usize| {
                    thread_shared.total.store(total, Ordering::Relaxed);
                    thread_shared.done.store(done, Ordering::Relaxed);
                    if thread_shared.cancel.load(Ordering::Relaxed) {
                        ControlFlow::Break(())
                    } else {
                        ControlFlow::Continue(())
                    }
                };
                work(&thread_out, &mut progress)
            })
            .map_err(|e| Error::io(&out, e))?;
        Ok(Self { shared, handle: Some(handle), out })
    }

    /// The output path.
    pub fn out(&self) -> &std::path::Path {
        &self.out
    }

    /// (frames done, frames to do); the total is 0 until the recording is indexed.
    pub fn progress(&self) -> (usize, usize) {
        (self.shared.done.load(Ordering::Relaxed), self.shared.total.load(Ordering::Relaxed))
    }

    /// Asks the export to stop after the frame it is on; the result becomes [`Error::Cancelled`].
    pub fn cancel(&self) {
        self.shared.cancel.store(true, Ordering::Relaxed);
    }

    pub fn is_cancelled(&self) -> bool {
        self.shared.cancel.load(Ordering::Relaxed)
    }

    /// The result once the thread is done (then `None` forever after); `None` while it runs.
    pub fn try_finish(&mut self) -> Option<Result<ExportSummary>> {
        if !self.handle.as_ref()?.is_finished() {
            return None;
        }
        self.join()
    }

    /// Waits for the thread.
    pub fn wait(mut self) -> Result<ExportSummary> {
        self.join().unwrap_or(Err(Error::Cancelled))
    }

    fn join(&mut self) -> Option<Result<ExportSummary>> {
        let handle = self.handle.take()?;
        Some(handle.join().unwrap_or_else(|_| {
            Err(Error::Encode { path: self.out.clone(), reason: "the export thread panicked".into() })
        }))
    }
}

impl Drop for ExportJob {
    fn drop(&mut self) {
        if self.handle.is_some() {
            self.cancel();
            // The result of a job nobody waits for is moot: it was cancelled.
            drop(self.join());
        }
    }
}
