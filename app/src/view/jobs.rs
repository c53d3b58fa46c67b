//! The viewer's service of the plugins' jobs (`viewer_plugins::jobs`): the calibration refinement, the drift
//! run and the calibration files, each on a `pipeline::jobs` thread over the open recording, reporting
//! through the job's status. Owns every file the plugins ask to write; the UI thread only hands jobs over.

#![cfg_attr(target_arch = "wasm32", allow(dead_code))]

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use web_time::Instant;

use humanoidpano::Isometry3;
use humanoidpano::calib::RefineOptions;
use humanoidpano::calib::cost::{CostOptions, Stitch};
use pipeline::calib::{
    DriftOptions, ODOM_FRAME, camera_stitch, drift_over_recording, evenly_spaced, refine_recording,
    write_corrected_copy,
};
use pipeline::jobs::{JobError, JobStatus};
use recording::file::Recording;
use recording::frames::{FrameIndex, Topics};
use recording::tf::TfBuffer;
use viewer_plugins::jobs::{CurvePoint, DriftPoint, Job, RefineReport};

use super::loader::Opened;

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

    /// Starts `job` on a thread; `wake` repaints the window when its work is done (a plugin also polls its
    /// running jobs, so a repaint just before the status reads finished is caught up).
    pub fn run(&self, job: Job, wake: impl Fn() + Send + 'static) {
        let Some(shared) = self.opened.clone() else {
            job.refuse("no recording is open");
            return;
        };
        #[cfg(not(target_arch = "wasm32"))]
        service(shared, job, wake);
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
            let result = sibling(&shared.path, &suffix).map_err(JobError::failed).and_then(|out| {
                let name = out.file_name().unwrap_or_default().to_string_lossy().into_owned();
                crate::web::download(&name, text.as_bytes(), "application/json").map_err(JobError::failed)?;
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

/// Starts `job` on a thread of its own; `wake` is called when the work is done.
#[cfg(not(target_arch = "wasm32"))]
fn service(shared: Shared, job: Job, wake: impl Fn() + Send + 'static) {
    match job {
        Job::CalibRefine {
            init,
            init_time_offset_s,
            frames,
            max_width,
            translation,
            time_offset,
            status,
        } => {
            let request =
                RefineRequest { init, init_time_offset_s, frames, max_width, translation, time_offset };
            on_thread("calibration refinement", status, wake, move |status| {
                refine(&shared, &request, status)
            });
        }
        Job::CalibDrift { pano_from_lidar, time_offset_s, frames, track, status } => {
            let options = DriftOptions { frames, track, time_offset_s, ..DriftOptions::default() };
            on_thread("drift run", status, wake, move |status| {
                drift(&shared, &pano_from_lidar, &options, status)
            });
        }
        Job::SaveText { suffix, text, status } => {
            on_thread("saving a calibration file", status, wake, move |status| {
                let path = save_text(&shared.path, &suffix, &text).map_err(JobError::failed)?;
                status.update(|s| s.value = Some(path.display().to_string()));
                Ok(())
            });
        }
        Job::CorrectedCopy { pano_frame, lidar_frame, pano_from_lidar, time_offset_s, document, status } => {
            let copy = CorrectedCopy { pano_frame, lidar_frame, pano_from_lidar, time_offset_s, document };
            on_thread("corrected copy", status, wake, move |status| {
                corrected_copy(&shared.path, copy, status)
            });
        }
    }
}

/// Runs `work` as a `pipeline::jobs` job named `name`, then `wake`s the window.
#[cfg(not(target_arch = "wasm32"))]
fn on_thread<T: Send + 'static>(
    name: &str,
    status: Arc<JobStatus<T>>,
    wake: impl Fn() + Send + 'static,
    work: impl FnOnce(&JobStatus<T>) -> Result<(), JobError> + Send + 'static,
) {
    // A thread that cannot start ends the status with why; the plugin shows it.
    pipeline::jobs::spawn(name, status, move |status| {
        let result = work(status);
        wake();
        result
    });
}

/// What [`Job::CorrectedCopy`] asks for.
struct CorrectedCopy {
    pano_frame: String,
    lidar_frame: String,
    pano_from_lidar: Isometry3,
    time_offset_s: f64,
    document: String,
}

fn corrected_copy(recording: &Path, copy: CorrectedCopy, status: &JobStatus<String>) -> Result<(), JobError> {
    let CorrectedCopy { pano_frame, lidar_frame, pano_from_lidar, time_offset_s, document } = copy;
    status.update(|s| s.message = "copying the recording".into());
    let out = sibling(recording, ".calibrated.mcap").map_err(JobError::failed)?;
    let metadata = BTreeMap::from([("calibration_json".to_owned(), document)]);
    let (path, correction) = write_corrected_copy(
        recording,
        &out,
        &Topics::default(),
        &pano_frame,
        &lidar_frame,
        &pano_from_lidar,
        time_offset_s,
        metadata,
    )
    .map_err(JobError::from)?;
    let line = format!(
        "{} (/tf_static {}_from_{} replaced)",
        path.display(),
        correction.parent_frame,
        correction.child_frame
    );
    status.update(|s| s.value = Some(line));
    Ok(())
}

/// What [`Job::CalibRefine`] asks for.
struct RefineRequest {
    init: Isometry3,
    init_time_offset_s: f64,
    frames: usize,
    max_width: u32,
    translation: bool,
    time_offset: bool,
}

fn refine(
    shared: &Shared,
    request: &RefineRequest,
    status: &JobStatus<RefineReport>,
) -> Result<(), JobError> {
    let &RefineRequest { ref init, init_time_offset_s, frames, max_width, translation, time_offset } =
        request;
    if !(init_time_offset_s.is_finite() && init_time_offset_s.abs() <= 1.0) {
        return Err(JobError::refused(format!(
            "time offset {:.1} ms: must be within -1000..=1000 ms",
            init_time_offset_s * 1e3
        )));
    }
    let indices = evenly_spaced(shared.frames.len(), frames.clamp(1, 2000));
    let (readout_s, stitch) = camera_model(&shared.recording)?;
    let options = RefineOptions {
        max_width: max_width.clamp(64, 16384),
        cost: CostOptions { stitch, ..RefineOptions::default().cost },
        translation,
        time_offset,
        readout_s,
        ..Default::default()
    };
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
        init_time_offset_s,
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
    )?;
    if result.cancelled {
        return Err(JobError::cancelled("cancelled: the extrinsic is unchanged"));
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
            report.assessment = result.assessment.clone();
            report.time_offset_s = time_offset.then_some(result.time_offset_s);
        }
    });
    Ok(())
}

/// The recording's rolling-shutter readout (s, 0 without one) and stitch; a camera record out of range
/// refuses the job.
fn camera_model(recording: &Recording) -> Result<(f64, Stitch), JobError> {
    let stitch = camera_stitch(recording)
        .map_err(|e| JobError::refused(format!("the recording's hpano.camera record: {e}")))?;
    Ok((recording.camera_readout_s().unwrap_or(0.0), stitch))
}

fn drift(
    shared: &Shared,
    pano_from_lidar: &Isometry3,
    options: &DriftOptions,
    status: &JobStatus<Vec<DriftPoint>>,
) -> Result<(), JobError> {
    let (readout_s, stitch) = camera_model(&shared.recording)?;
    let options = &DriftOptions { readout_s, stitch, ..*options };
    status.update(|s| s.value = Some(Vec::new()));
    let (truth_at, truth_note) = drift_truth(&shared.recording);
    let truth_deg = |stamp_ns: u64| {
        truth_at(stamp_ns).map(|t| humanoidpano::calib::rotation_vector_deg(pano_from_lidar, &t))
    };
    drift_over_recording(
        &shared.recording,
        &shared.frames,
        &shared.tf,
        pano_from_lidar,
        options,
        ODOM_FRAME,
        &mut |step| {
            status.update(|s| {
                s.fraction = step.done as f32 / step.total as f32;
                s.message = format!("{} of {} frames{truth_note}", step.done, step.total);
                if let Some(points) = &mut s.value {
                    let truth_rotation_deg = truth_deg(step.score.stamp_ns);
                    points.push(DriftPoint { index: step.index, score: step.score, truth_rotation_deg });
                }
            })
        },
        &|| status.is_cancelled(),
    )?;
    Ok(())
}

/// The true extrinsic at a stamp of a synthetic drifting recording (`/synth/truth/tf`), for scoring the
/// drift run's tracked rotations (never an input of the estimate), and a note for the progress line when the
/// truth topic is there but unreadable (only the comparison is lost).
type TruthAt = Box<dyn Fn(u64) -> Option<Isometry3>>;

#[cfg(not(target_arch = "wasm32"))]
fn drift_truth(recording: &recording::file::Recording) -> (TruthAt, String) {
    match synthetic::truth::truth_drift(recording) {
        Some(Ok(truth)) => (Box::new(move |ns| synthetic::truth::truth_at(&truth, ns)), String::new()),
        Some(Err(e)) => (Box::new(|_| None), format!("; truth unreadable: {e}")),
        None => (Box::new(|_| None), String::new()),
    }
}

/// The browser build has no synthetic crate: no truth to compare with.
#[cfg(target_arch = "wasm32")]
fn drift_truth(_: &recording::file::Recording) -> (TruthAt, String) {
    (Box::new(|_| None), String::new())
}

/// Why a calibration file could not be written beside the recording.
#[derive(Debug, thiserror::Error)]
enum SaveError {
    #[error("{} has no file name", path.display())]
    NoFileName { path: PathBuf },
    #[error("{} would overwrite the recording", path.display())]
    WouldOverwrite { path: PathBuf },
    #[error("bad file suffix {suffix:?}")]
    BadSuffix { suffix: String },
    #[error("writing {}: {source}", path.display())]
    Write { path: PathBuf, source: std::io::Error },
}

/// `<dir>/<stem><suffix>` beside `recording`; never the recording itself.
fn sibling(recording: &Path, suffix: &str) -> Result<PathBuf, SaveError> {
    let stem = recording.file_stem().ok_or_else(|| SaveError::NoFileName { path: recording.to_owned() })?;
    let mut name = stem.to_os_string();
    name.push(suffix);
    let out = recording.with_file_name(name);
    if out == recording {
        return Err(SaveError::WouldOverwrite { path: out });
    }
    Ok(out)
}

/// Writes `text` beside the recording, atomically (temp file + rename).
fn save_text(recording: &Path, suffix: &str, text: &str) -> Result<PathBuf, SaveError> {
    if suffix.contains(['/', '\\']) || suffix.is_empty() {
        return Err(SaveError::BadSuffix { suffix: suffix.to_owned() });
    }
    let out = sibling(recording, suffix)?;
    let mut tmp_name = out.file_name().unwrap_or_default().to_os_string();
    tmp_name.push(format!(".tmp-{}", std::process::id()));
    let tmp = out.with_file_name(tmp_name);
    let written = std::fs::write(&tmp, text).and_then(|()| std::fs::rename(&tmp, &out));
    if let Err(source) = written {
        // Best effort: the temp file may not exist; the write error is the one to report.
        let _ = std::fs::remove_file(&tmp);
        return Err(SaveError::Write { path: out, source });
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

    fn wait<T: Clone>(status: &JobStatus<T>) -> pipeline::jobs::JobState<T> {
        for _ in 0..1200 {
            if status.is_finished() {
                break;
            }
            std::thread::sleep(std::time::Duration::from_millis(50));
        }
        status.snapshot()
    }

    /// The loader gives the calibration view what it needs to time-correct the overlay (de-skewed points and
    /// the LiDAR's motion), and the slider's offset moves the drawn points by about the walk's motion.
    #[test]
    fn the_loaded_sample_frame_can_be_drawn_at_the_camera_time() {
        let walk = Path::new(env!("CARGO_MANIFEST_DIR")).join("..").join(super::super::SAMPLE_WALK);
        let opened = super::super::loader::open_source(super::super::loader::Source::Path(walk)).unwrap();
        let view = super::super::loader::load_view_frame(
            &opened.recording,
            &opened.frames,
            &opened.tf,
            20,
            1024,
            8192,
        )
        .unwrap();
        let motion = view.lidar_motion.expect("the walk has odometry and an extrinsic");
        let speed = motion.linear.length();
        assert!(speed > 0.2 && speed < 3.0, "walking: {speed} m/s");
        let extrinsic = view.frame.pano_from_lidar.unwrap();
        let settings = viewer_plugins::calib::CalibSettings { show_hidden: true, ..Default::default() };
        let at_stamp = viewer_plugins::calib::prepare(&view, &settings, &extrinsic, 0.0, &[]);
        let late = viewer_plugins::calib::prepare(&view, &settings, &extrinsic, 0.05, &[]);
        assert!(at_stamp.time_corrected && late.time_corrected);
        assert_eq!(at_stamp.dots.len(), late.dots.len());
        let width = view.pano_size[0] as f32;
        let moved: Vec<f32> = at_stamp
            .dots
            .iter()
            .zip(&late.dots)
            .map(|(a, b)| {
                let du = (b.u - a.u + width / 2.0).rem_euclid(width) - width / 2.0;
                (du * du + (b.v - a.v).powi(2)).sqrt()
            })
            .collect();
        let mean = moved.iter().sum::<f32>() / moved.len() as f32;
        eprintln!("walking {speed:.2} m/s: 50 ms moves the drawn points {mean:.2} px on average");
        // 50 ms of walking: a few centimetres, so a few pixels at a few metres on a 1024-wide panorama.
        assert!(mean > 0.05 && mean < 20.0, "mean move {mean} px");
        let off = viewer_plugins::calib::CalibSettings { time_correction: false, ..settings };
        let recorded = viewer_plugins::calib::prepare(&view, &off, &extrinsic, 0.05, &[]);
        assert!(!recorded.time_corrected);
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
        let job = Job::CalibDrift {
            pano_from_lidar: recorded,
            time_offset_s: 0.0,
            frames: 3,
            track: true,
            status: status.clone(),
        };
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
            init_time_offset_s: 0.0,
            frames: 1,
            max_width: 256,
            translation: false,
            time_offset: false,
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
        assert_eq!(status.snapshot().finished, Some(Err(JobError::refused("no recording is open"))));
    }
}
