//! Many runs at once: reviews them on worker threads within a memory budget, reusing up-to-date parts
//! (an interrupted review resumes), and writes the tables and the report. Reports events; prints nothing.

use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
use std::sync::{Condvar, Mutex};

use crate::measure::{ModelRun, Progress, ReviewOptions, review_run};
use crate::parts::{Fingerprint, Part, current_part, write_atomically, write_part};
use crate::report::{ReportContext, render};
use crate::run::{RunReview, SCHEMA_VERSION};
use crate::{Error, Result, tables};

/// The chunk cache a recording may fill (`recording::file`'s 256 MiB) and what a run's decoded frames,
/// calibration frames (1024 wide: 2 MiB each) and thumbnails need besides: a run peaked at 300 to 450 MB
/// (VmHWM, the process alone, glibc keeping freed memory) on 1024-wide walks (docs/review.md).
const CHUNK_CACHE_BYTES: u64 = 256 << 20;
const RUN_BASE_BYTES: u64 = 512 << 20;

/// The memory a run is admitted with: its chunk cache (at most the file) and the base.
pub fn run_estimate_bytes(run_bytes: u64) -> u64 {
    RUN_BASE_BYTES + run_bytes.min(CHUNK_CACHE_BYTES)
}

/// What a batch review does.
#[derive(Debug)]
pub struct Batch<'a> {
    pub runs: Vec<PathBuf>,
    pub out: PathBuf,
    pub options: ReviewOptions,
    pub model: Option<ModelRun<'a>>,
    /// Runs reviewed at once at most.
    pub jobs: usize,
    /// Runs start only while their estimates fit in this (a run larger than it runs alone).
    pub memory_budget_bytes: u64,
    /// Review every run again, ignoring the parts.
    pub fresh: bool,
}

/// What a batch review reports as it goes (`index` is the run's position in `Batch::runs`).
#[derive(Debug)]
pub enum Event<'e> {
    Started { index: usize, path: &'e Path },
    Progress { index: usize, progress: Progress },
    Finished { index: usize, review: &'e RunReview, reused: bool },
}

/// The reviews of a batch, sorted by run id.
#[derive(Debug, Default)]
pub struct Outcome {
    pub reviews: Vec<RunReview>,
    pub reused: usize,
    pub reviewed: usize,
}

/// Reviews `batch.runs`, writing each run's part as soon as it is done. `cancel` stops the batch between
/// frames (parts written so far stay, so the next review resumes from them).
pub fn review_all(
    batch: &Batch<'_>,
    events: &(dyn Fn(Event<'_>) + Sync),
    cancel: &AtomicBool,
) -> Result<Outcome> {
    let jobs = batch.jobs.clamp(1, 64).min(batch.runs.len().max(1));
    let next = AtomicUsize::new(0);
    let available = Mutex::new(batch.memory_budget_bytes);
    let freed = Condvar::new();
    let results: Mutex<Vec<Option<(RunReview, bool)>>> = Mutex::new(vec![None; batch.runs.len()]);
    let failure: Mutex<Option<Error>> = Mutex::new(None);
    let fingerprint_options = batch.options.fingerprint(batch.model.as_ref());
    std::thread::scope(|scope| {
        for _ in 0..jobs {
            scope.spawn(|| {
                loop {
                    let index = next.fetch_add(1, Ordering::SeqCst);
                    let Some(path) = batch.runs.get(index) else { break };
                    if cancel.load(Ordering::SeqCst) || failure.lock().is_ok_and(|f| f.is_some()) {
                        break;
                    }
                    let run_id = crate::collect::run_id(path);
                    let fingerprint = Fingerprint::of(path, fingerprint_options.clone());
                    if !batch.fresh
                        && let Some(review) = current_part(&batch.out, &run_id, &fingerprint)
                    {
                        events(Event::Finished { index, review: &review, reused: true });
                        if let Ok(mut r) = results.lock() {
                            r[index] = Some((review, true));
                        }
                        continue;
                    }
                    let need = run_estimate_bytes(fingerprint.bytes).min(batch.memory_budget_bytes);
                    {
                        let Ok(mut free) = available.lock() else { break };
                        while *free < need {
                            let Ok(guard) = freed.wait(free) else { return };
                            free = guard;
                        }
                        *free -= need;
                    }
                    events(Event::Started { index, path });
                    let review = review_run(
                        path,
                        &batch.options,
                        batch.model.as_ref(),
                        &mut |progress| events(Event::Progress { index, progress }),
                        &|| cancel.load(Ordering::SeqCst),
                    );
                    let release = || {
                        if let Ok(mut free) = available.lock() {
                            *free += need;
                        }
                        freed.notify_all();
                    };
                    let Some(review) = review else {
                        release();
                        break;
                    };
                    let part = Part { schema_version: SCHEMA_VERSION, fingerprint, review };
                    if let Err(err) = write_part(&batch.out, &part) {
                        if let Ok(mut f) = failure.lock() {
                            f.get_or_insert(err);
                        }
                        release();
                        break;
                    }
                    // Finished before the memory is given back: a run's events never overlap a run it kept
                    // waiting.
                    events(Event::Finished { index, review: &part.review, reused: false });
                    release();
                    if let Ok(mut r) = results.lock() {
                        r[index] = Some((part.review, false));
                    }
                }
            });
        }
    });
    if let Some(err) = failure.into_inner().ok().flatten() {
        return Err(err);
    }
    if cancel.load(Ordering::SeqCst) {
        return Err(Error::Cancelled);
    }
    let mut outcome = Outcome::default();
    for (review, reused) in results.into_inner().unwrap_or_default().into_iter().flatten() {
        if reused {
            outcome.reused += 1;
        } else {
            outcome.reviewed += 1;
        }
        outcome.reviews.push(review);
    }
    outcome.reviews.sort_by(|a, b| a.run.run_id.cmp(&b.run.run_id));
    Ok(outcome)
}

/// Writes `runs.parquet`, `frames.parquet` and `report.html` of `reviews` into `out` (each atomically).
pub fn write_outputs(out: &Path, reviews: &[RunReview], context: &ReportContext) -> Result<[PathBuf; 3]> {
    let mut sorted: Vec<&RunReview> = reviews.iter().collect();
    sorted.sort_by(|a, b| a.run.run_id.cmp(&b.run.run_id));
    let runs: Vec<_> = sorted.iter().map(|r| r.run.clone()).collect();
    let frames: Vec<&[crate::run::FrameRow]> = sorted.iter().map(|r| r.frames.as_slice()).collect();
    let paths = [out.join("runs.parquet"), out.join("frames.parquet"), out.join("report.html")];
    tables::write_runs(&paths[0], &runs)?;
    tables::write_frames(&paths[1], &frames)?;
    let owned: Vec<RunReview> = sorted.into_iter().cloned().collect();
    let html = render(&owned, context);
    write_atomically(&paths[2], |file| std::io::Write::write_all(file, html.as_bytes()))?;
    Ok(paths)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Runs overlap up to `jobs` when the budget allows, and never when it holds one run's estimate only;
    /// every run gets its part and a row.
    #[test]
    fn the_memory_budget_limits_how_many_runs_overlap() {
        let dir = tempfile::tempdir().unwrap();
        let runs: Vec<PathBuf> = (0..6)
            .map(|k| {
                let path = dir.path().join(format!("junk_{k}.mcap"));
                std::fs::write(&path, vec![b'x'; 1000 + k]).unwrap();
                path
            })
            .collect();
        let most_at_once = |budget: u64| {
            let batch = Batch {
                runs: runs.clone(),
                out: dir.path().join(format!("out_{budget}")),
                options: ReviewOptions::default(),
                model: None,
                jobs: 3,
                memory_budget_bytes: budget,
                fresh: false,
            };
            let (running, most) = (AtomicUsize::new(0), AtomicUsize::new(0));
            let outcome = review_all(
                &batch,
                &|event| match event {
                    Event::Started { .. } => {
                        let now = running.fetch_add(1, Ordering::SeqCst) + 1;
                        most.fetch_max(now, Ordering::SeqCst);
                        // Long enough for the other workers to try to start.
                        std::thread::sleep(std::time::Duration::from_millis(30));
                    }
                    Event::Finished { .. } => {
                        running.fetch_sub(1, Ordering::SeqCst);
                    }
                    Event::Progress { .. } => {}
                },
                &AtomicBool::new(false),
            )
            .unwrap();
            assert_eq!(outcome.reviews.len(), 6);
            assert!(outcome.reviews.iter().all(|r| r.run.error.is_some()), "junk is unreadable, and a row");
            most.load(Ordering::SeqCst)
        };
        let one = run_estimate_bytes(1005);
        assert_eq!(most_at_once(one), 1);
        assert_eq!(most_at_once(one * 3), 3);
    }
}
