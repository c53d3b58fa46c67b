//! The viewer's service of the plugins' jobs (`viewer_plugins::jobs`): the calibration refinement, the drift
//! run and the calibration files, each on a thread over the open recording, reporting through the job's
//! status. Owns those threads and every file the plugins ask to write; the UI thread only hands jobs over.

#![cfg_attr(target_arch = "wasm32", allow(dead_code))]

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use web_time::Instant;

use humanoidpano::Isometry3;
use humanoidpano::calib::cost::CostOptions;
use humanoidpano::calib::drift::{frame_scores, track_drift};
use humanoidpano::calib::{RefineOptions, delta_between, perturb};
use recording::calib_export::{evenly_spaced, load_calib_frames, refine_recording, write_corrected_copy};
use recording::file::Recording;
use recording::frames::{FrameIndex, Topics};
use recording::tf::TfBuffer;
use viewer_plugins::jobs::{CurvePoint, DriftPoint, Job, JobStatus, RefineReport};

use super::loader::Opened;

/// Fixed frame of the robot's motion in `/tf`, used to de-skew scans (as `hpano calib`).
const ODOM_FRAME: &str = "odom";

/// Working width of the drift scores, pixels.
const DRIFT_WIDTH: u32 = 1024;

#[derive(Clone)]
struct Shared {
    path: PathBuf,
    recording: Arc<Recording>,
    frames: Arc<FrameIndex>,
    tf: Arc<TfBuffer>,
}

/// Runs plugin jobs against the recording on screen.
#[derive(Default)]
pub struct JobRunner {
    opened: Option<Shared>,
}

impl std::fmt::Debug for JobRunner {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("JobRunner").field("path", &self.opened.as_ref().map(|s| &s.path)).finish()
    }
}

impl JobRunner {
    /// The recording jobs run on from now on.
    pub fn set_recording(&mut self, opened: &Opened) {
        self.opened = Some(Shared {
            path: opened.path.clone(),
            recording: opened.recording.clone(),
            frames: opened.frames.clone(),
            tf: opened.tf.clone(),
        });
    }

    /// Starts `job` on a thread; `wake` repaints the window when it ends.
    pub fn run(&self, job: Job, wake: impl Fn() + Send + 'static) {
        let Some(shared) = self.opened.clone() else {
            job.refuse("no recording is open");
            return;
        };
        #[cfg(not(target_arch = "wasm32"))]
        std::thread::spawn(move || {
            service(&shared, job);
            wake();
        });
        #[cfg(target_arch = "wasm32")]
        {
            web_service(&shared, job);
            wake();
        }
    }
}

/// The browser build: files become downloads; the refinement, the drift run and the corrected copy (long
/// runs on worker threads, a recording written to disk) are the desktop app's.
#[cfg(target_arch = "wasm32")]
fn web_service(shared: &Shared, job: Job) {
    match job {
        Job::SaveText { suffix, text, status } => {
            let result = sibling(&shared.path, &suffix).and_then(|out| {
                let name = out.file_name().unwrap_or_default().to_string_lossy().into_owned();
                crate::web::download(&name, text.as_bytes(), "application/json")?;
                status.update(|s| s.value = Some(format!("downloaded as {name}")));
                Ok(())
            });
            status.finish(result);
        }
        job => job.refuse(
            "the browser build cannot run this (no worker threads, no files): use the desktop app, \
             hpano view or hpano calib",
        ),
    }
}

#[cfg_attr(target_arch = "wasm32", allow(dead_code))]
fn service(shared: &Shared, job: Job) {
    match job {
        Job::CalibRefine { init, frames, max_width, translation, status } => {
            let result = refine(shared, &init, frames, max_width, translation, &status);
            status.finish(result);
        }
        Job::CalibDrift { pano_from_lidar, frames, track, status } => {
            let result = drift(shared, &pano_from_lidar, frames, track, &status);
            status.finish(result);
        }
        Job::SaveText { suffix, text, status } => {
            let result = save_text(&shared.path, &suffix, &text).map(|path| {
                status.update(|s| s.value = Some(path.display().to_string()));
            });
            status.finish(result);
        }
        Job::CorrectedCopy { pano_frame, lidar_frame, pano_from_lidar, document, status } => {
            status.update(|s| s.message = "copying the recording".into());
            let result = sibling(&shared.path, ".calibrated.mcap").and_then(|out| {
                let metadata = BTreeMap::from([("calibration_json".to_owned(), document)]);
                let topics = Topics::default();
                write_corrected_copy(
                    &shared.path,
                    &out,
                    &topics,
                    &pano_frame,
                    &lidar_frame,
                    &pano_from_lidar,
                    metadata,
                )
                .map_err(|e| e.to_string())
            });
            let result = result.map(|(path, correction)| {
                let line = format!(
                    "{} (/tf_static {}_from_{} replaced)",
                    path.display(),
                    correction.parent_frame,
                    correction.child_frame
                );
                status.update(|s| s.value = Some(line));
            });
            status.finish(result);
        }
    }
}

fn refine(
    shared: &Shared,
    init: &Isometry3,
    frames: usize,
    max_width: u32,
    translation: bool,
    status: &JobStatus<RefineReport>,
) -> Result<(), String> {
    let indices = evenly_spaced(shared.frames.len(), frames.clamp(1, 2000));
    let options = RefineOptions { max_width: max_width.clamp(64, 16384), translation, ..Default::default() };
    let started = Instant::now();
    status.update(|s| {
        s.message = format!("loading and de-skewing {} frames", indices.len());
        s.value = Some(RefineReport { frames_used: indices.len(), ..Default::default() });
    });
    // Evaluations restart at every pass; the curve counts them over both.
    let (mut pass_offset, mut last_pass, mut last_evaluation) = (0, 0, 0);
    let (result, evaluations) = refine_recording(
        &shared.recording,
        &shared.frames,
        &shared.tf,
        &indices,
        init,
        &options,
        ODOM_FRAME,
        &mut |pass, p| {
            if pass != last_pass {
                pass_offset += last_evaluation;
                last_pass = pass;
            }
            last_evaluation = p.evaluation;
            let point = CurvePoint {
                pass,
                level: p.level,
                evaluation: pass_offset + p.evaluation,
                best_cost: p.best_cost,
            };
            let budget = p.evaluation_budget.max(1);
            status.update(|s| {
                s.fraction =
                    ((pass * budget + p.evaluation.min(budget)) as f32 / (2 * budget) as f32).min(1.0);
                s.message = format!(
                    "pass {} level {}/{} ({} px): cost {:.4}",
                    pass + 1,
                    p.level + 1,
                    p.levels,
                    p.width,
                    p.best_cost
                );
                if let Some(report) = &mut s.value {
                    report.curve.push(point);
                    report.best = Some(p.best);
                }
            });
            !status.is_cancelled()
        },
    )
    .map_err(|e| e.to_string())?;
    if result.cancelled {
        return Err("cancelled: the extrinsic is unchanged".into());
    }
    let seconds = started.elapsed().as_secs_f64();
    status.update(|s| {
        s.message = format!("NID {:.4} -> {:.4}", result.initial_terms.nid, result.final_terms.nid);
        if let Some(report) = &mut s.value {
            report.best = Some(result.pano_from_lidar);
            report.initial_nid = Some(result.initial_terms.nid);
            report.final_nid = Some(result.final_terms.nid);
            report.evaluations = evaluations;
            report.seconds = seconds;
        }
    });
    Ok(())
}

fn drift(
    shared: &Shared,
    pano_from_lidar: &Isometry3,
    frames: usize,
    track: bool,
    status: &JobStatus<Vec<DriftPoint>>,
) -> Result<(), String> {
    let indices = evenly_spaced(shared.frames.len(), frames.clamp(1, 100_000));
    status.update(|s| s.value = Some(Vec::new()));
    let options = CostOptions::default();
    // With tracking, each frame starts from the previous frame's best rotation.
    let mut previous = *pano_from_lidar;
    for (k, &index) in indices.iter().enumerate() {
        if status.is_cancelled() {
            return Err(format!("cancelled after {k} of {} frames", indices.len()));
        }
        let loaded = load_calib_frames(
            &shared.recording,
            &shared.frames,
            &shared.tf,
            &[index],
            pano_from_lidar,
            ODOM_FRAME,
        )
        .map_err(|e| format!("frame {index}: {e}"))?;
        let Some(mut frame) = loaded.into_iter().next() else { continue };
        frame.grey = frame.grey.at_most(DRIFT_WIDTH);
        let one = std::slice::from_ref(&frame);
        let score = if track {
            let mut scores = track_drift(one, &previous, DRIFT_WIDTH, options, &mut |_, _| true)
                .map_err(|e| format!("frame {index}: {e}"))?;
            let Some(mut score) = scores.pop() else { continue };
            let v = score.rotation_vector_deg.unwrap_or_default().map(f64::to_radians);
            previous = perturb(&previous, &[v[0], v[1], v[2], 0.0, 0.0, 0.0]);
            let offset = delta_between(pano_from_lidar, &previous);
            let v = [offset[0].to_degrees(), offset[1].to_degrees(), offset[2].to_degrees()];
            score.rotation_vector_deg = Some(v);
            score.rotation_offset_deg = Some((v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt());
            score
        } else {
            let mut scores = frame_scores(one, pano_from_lidar, DRIFT_WIDTH, options)
                .map_err(|e| format!("frame {index}: {e}"))?;
            let Some(score) = scores.pop() else { continue };
            score
        };
        status.update(|s| {
            s.fraction = (k + 1) as f32 / indices.len() as f32;
            s.message = format!("{} of {} frames", k + 1, indices.len());
            if let Some(points) = &mut s.value {
                points.push(DriftPoint { index, score });
            }
        });
    }
    Ok(())
}

/// `<dir>/<stem><suffix>` beside `recording`; never the recording itself.
fn sibling(recording: &Path, suffix: &str) -> Result<PathBuf, String> {
    let stem = recording.file_stem().ok_or_else(|| format!("{} has no file name", recording.display()))?;
    let mut name = stem.to_os_string();
    name.push(suffix);
    let out = recording.with_file_name(name);
    if out == recording {
        return Err(format!("{} would overwrite the recording", out.display()));
    }
    Ok(out)
}

/// Writes `text` beside the recording, atomically (temp file + rename).
fn save_text(recording: &Path, suffix: &str, text: &str) -> Result<PathBuf, String> {
    if suffix.contains(['/', '\\']) || suffix.is_empty() {
        return Err(format!("bad file suffix {suffix:?}"));
    }
    let out = sibling(recording, suffix)?;
    let mut tmp_name = out.file_name().unwrap_or_default().to_os_string();
    tmp_name.push(format!(".tmp-{}", std::process::id()));
    let tmp = out.with_file_name(tmp_name);
    let written = std::fs::write(&tmp, text).and_then(|()| std::fs::rename(&tmp, &out));
    if let Err(err) = written {
        let _ = std::fs::remove_file(&tmp);
        return Err(format!("writing {}: {err}", out.display()));
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn files_go_beside_the_recording_atomically() {
        let dir = std::env::temp_dir().join(format!("hpano_jobs_test_{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        let recording = dir.join("walk.mcap");
        std::fs::write(&recording, b"not touched").unwrap();
        let out = save_text(&recording, ".calib.json", "{}").unwrap();
        assert_eq!(out, dir.join("walk.calib.json"));
        assert_eq!(std::fs::read_to_string(&out).unwrap(), "{}");
        assert_eq!(std::fs::read(&recording).unwrap(), b"not touched");
        assert!(save_text(&recording, "/x", "").is_err());
        assert!(sibling(&recording, ".mcap").is_err(), "the recording itself is refused");
        let names: Vec<_> = std::fs::read_dir(&dir).unwrap().map(|e| e.unwrap().file_name()).collect();
        assert_eq!(names.len(), 2, "no temp file left: {names:?}");
        std::fs::remove_dir_all(&dir).unwrap();
    }

    fn wait<T: Clone>(status: &JobStatus<T>) -> viewer_plugins::jobs::JobState<T> {
        for _ in 0..1200 {
            if status.is_finished() {
                break;
            }
            std::thread::sleep(std::time::Duration::from_millis(50));
        }
        status.snapshot()
    }

    #[test]
    fn drift_and_refinement_run_on_the_sample_walk() {
        let walk = Path::new(env!("CARGO_MANIFEST_DIR")).join("..").join(super::super::SAMPLE_WALK);
        let opened = super::super::loader::open_source(super::super::loader::Source::Path(walk)).unwrap();
        let mut runner = JobRunner::default();
        runner.set_recording(&opened);
        let frame = recording::frames::load_frame(&opened.recording, &opened.frames, 0, &opened.tf).unwrap();
        let recorded = frame.pano_from_lidar.unwrap();
        let status = JobStatus::new();
        let job =
            Job::CalibDrift { pano_from_lidar: recorded, frames: 3, track: true, status: status.clone() };
        runner.run(job, || {});
        let state = wait(&status);
        assert_eq!(state.finished, Some(Ok(())));
        let points = state.value.unwrap();
        assert_eq!(points.len(), 3);
        assert!(points.windows(2).all(|w| w[0].index < w[1].index));
        for p in &points {
            assert!(p.score.nid > 0.0 && p.score.nid < 1.0 && p.score.points > 100, "{p:?}");
            // The clean walk has no drift: each frame's best rotation stays near the recorded one.
            let offset = p.score.rotation_offset_deg.unwrap();
            assert!(offset < 1.0, "{p:?}");
        }
        // A rotation-only refinement on one frame at a small width: a lower cost and a curve.
        let start = humanoidpano::calib::perturb(&recorded, &[0.0, 0.0, 0.01, 0.0, 0.0, 0.0]);
        let status = JobStatus::new();
        let job = Job::CalibRefine {
            init: start,
            frames: 1,
            max_width: 256,
            translation: false,
            status: status.clone(),
        };
        runner.run(job, || {});
        let state = wait(&status);
        assert_eq!(state.finished, Some(Ok(())));
        let report = state.value.unwrap();
        assert!(report.final_nid.unwrap() <= report.initial_nid.unwrap(), "{report:?}");
        assert!(report.best.is_some() && report.evaluations > 10);
        assert!(report.curve.windows(2).all(|w| w[0].evaluation < w[1].evaluation));
        assert!(report.curve.iter().any(|p| p.pass == 1), "both passes report");
    }

    #[test]
    fn jobs_without_a_recording_are_refused() {
        let status = JobStatus::new();
        JobRunner::default()
            .run(Job::SaveText { suffix: ".x".into(), text: String::new(), status: status.clone() }, || {});
        assert_eq!(status.snapshot().finished, Some(Err("no recording is open".into())));
    }
}
