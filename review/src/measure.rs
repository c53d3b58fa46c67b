//! One run reviewed: opens the recording, measures sensors and clocks per frame, scores the recorded
//! extrinsic (NID, tracked best rotation, a quick refinement with its spread), the model where ground truth
//! and predictions exist, flags, and picks the moments to show. Never fails: what goes wrong is in the row.

use std::path::Path;
use std::time::Instant;

use humanoidpano::Isometry3;
use humanoidpano::calib::cost::CostOptions;
use humanoidpano::calib::drift::{frame_scores, track_windows};
use humanoidpano::calib::{CalibFrame, RefineOptions, error_deg_m, refine};
use humanoidpano::classes::NUM_CLASSES;
use humanoidpano::metrics::{ConfusionMatrix, MetricOptions};
use humanoidpano::model::candle_core::Device;
use humanoidpano::model::{HumanoidPano, ModelConfig};
use pipeline::calib::{evenly_spaced, load_calib_frames};
use pipeline::compare;
use pipeline::info::error_chain;
use pipeline::model_io::{DepthOptions, frame_gravity, frame_inputs, predict_frame};
use pipeline::source::Source;
use recording::file::Recording;
use recording::frames::{Frame, FrameIndex, PAIRING_TOLERANCE_NS, Topics, load_transforms};
use recording::msgs::BevMap;

use crate::collect::{run_bytes, run_id};
use crate::flags::{Thresholds, frame_flags, run_flags};
use crate::run::{Flag, FrameRow, Moment, RunReview, RunRow, SCHEMA_VERSION};
use crate::thumbs;

/// How a run is reviewed.
#[derive(Clone, Debug, PartialEq)]
pub struct ReviewOptions {
    pub thresholds: Thresholds,
    /// Frames the calibration measures score (NID, tracked rotation), spread evenly over the run.
    pub calib_frames: usize,
    /// Working width of the panoramas for the calibration measures, pixels.
    pub calib_width_px: u32,
    /// Frames on each side of a scored frame tracked with it (its window: more points, less noise; the
    /// drift is the same within a few tenths of a second). ±2 halved the largest scatter on the sample
    /// walks against the frame alone (docs/review.md).
    pub drift_window: usize,
    /// Run the quick refinement (three refinements: all frames, and each half apart for the spread).
    pub refine: bool,
    /// Frames the quick refinement uses (the first of the scored frames, evenly).
    pub refine_frames: usize,
    /// Moments shown per run at most.
    pub moments: usize,
    pub thumbnail_width_px: u32,
    /// Fixed frame of the robot's motion in /tf, for de-skewing the scans.
    pub odom_frame: String,
}

impl Default for ReviewOptions {
    fn default() -> Self {
        Self {
            thresholds: Thresholds::default(),
            calib_frames: 20,
            calib_width_px: 1024,
            drift_window: 2,
            refine: true,
            refine_frames: 8,
            moments: 6,
            thumbnail_width_px: 512,
            odom_frame: pipeline::calib::ODOM_FRAME.to_owned(),
        }
    }
}

impl ReviewOptions {
    /// What a part's results depend on (besides the file), for deciding whether a part is up to date.
    pub fn fingerprint(&self, model: Option<&ModelRun<'_>>) -> String {
        format!(
            "{:?};frames={};width={};window={};refine={}x{};moments={};thumb={};odom={};model={}",
            self.thresholds,
            self.calib_frames,
            self.calib_width_px,
            self.drift_window,
            self.refine,
            self.refine_frames,
            self.moments,
            self.thumbnail_width_px,
            self.odom_frame,
            model.map_or("recorded".to_owned(), |m| m.id.clone()),
        )
    }
}

/// A model the review runs on every frame with ground truth (`--weights`).
#[derive(Debug)]
pub struct ModelRun<'a> {
    pub model: &'a HumanoidPano,
    pub cfg: &'a ModelConfig,
    pub adjustment: Option<&'a [f32]>,
    /// Which scans each frame's depth is made of (the weights' `--accumulate` window, as `hpano eval`).
    pub depth: DepthOptions,
    /// Names the weights in the part fingerprint (path, size and the options, say).
    pub id: String,
}

/// Where a run's review is.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Progress {
    pub stage: Stage,
    pub done: usize,
    pub total: usize,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Stage {
    Frames,
    Calibration,
    Refinement,
    Thumbnails,
}

impl Stage {
    pub fn as_str(self) -> &'static str {
        match self {
            Stage::Frames => "frames",
            Stage::Calibration => "calibration",
            Stage::Refinement => "refinement",
            Stage::Thumbnails => "thumbnails",
        }
    }
}

/// Reviews the recording at `path`: the row, the frames and the moments. `cancelled` is asked between
/// frames; a cancelled review returns `None` (nothing half-measured is kept).
pub fn review_run(
    path: &Path,
    options: &ReviewOptions,
    model: Option<&ModelRun<'_>>,
    progress: &mut dyn FnMut(Progress),
    cancelled: &dyn Fn() -> bool,
) -> Option<RunReview> {
    let started = Instant::now();
    let mut run = RunRow {
        schema_version: SCHEMA_VERSION,
        run_id: run_id(path),
        path: path.display().to_string(),
        file_bytes: run_bytes(path),
        hpano_version: env!("CARGO_PKG_VERSION").to_owned(),
        ..Default::default()
    };
    let t = &options.thresholds;
    let source = match open(path) {
        Ok(source) => source,
        Err(err) => {
            run.error = Some(error_chain(&err));
            run.flags = run_flags(&run, &[], t);
            run.review_seconds = started.elapsed().as_secs_f64();
            return Some(RunReview { run, frames: Vec::new(), moments: Vec::new() });
        }
    };
    let mut review = RunReview { run, frames: Vec::new(), moments: Vec::new() };
    sensors(&source, path, &mut review.run);
    let mut matrix = ConfusionMatrix::new(NUM_CLASSES).ok();
    let (rows, recorded) = frames(&source, &mut review.run, model, matrix.as_mut(), progress, cancelled)?;
    review.frames = rows;
    if let Some(matrix) = matrix.filter(|m| m.total() > 0) {
        let metrics = matrix.metrics(MetricOptions::default());
        review.run.accuracy = Some(metrics.acc);
        review.run.miou = Some(metrics.m_iou);
        review.run.model = Some(if model.is_some() { "weights" } else { "recorded" }.to_owned());
    }
    if let Some(recorded) = &recorded {
        calibration(&source, recorded, options, &mut review, progress, cancelled)?;
    }
    for frame in &mut review.frames {
        frame.flags = frame_flags(frame, t);
    }
    // Damage found while reading frames is in the report now too.
    review.run.damage = source.recording.report().damage.iter().map(ToString::to_string).collect();
    review.run.flags = run_flags(&review.run, &review.frames, t);
    review.moments = moments(&source, &review, recorded.as_ref(), options, progress);
    review.run.review_seconds = started.elapsed().as_secs_f64();
    Some(review)
}

/// Opens the recording; one without a panorama topic (a recording of other sensors, or a truncated one of
/// which nothing was recovered) has no frames, and one without transforms an empty tf tree: only a
/// recording that cannot be opened at all is an error.
fn open(path: &Path) -> Result<Source, recording::Error> {
    let recording = Recording::open(path)?;
    let topics = Topics::default();
    let frames =
        FrameIndex::build(&recording, &topics, PAIRING_TOLERANCE_NS).unwrap_or_else(|_| FrameIndex {
            channels: Default::default(),
            pano_topic: String::new(),
            tolerance_ns: PAIRING_TOLERANCE_NS,
            entries: Vec::new(),
        });
    let tf = load_transforms(&recording, &topics).unwrap_or_default();
    Ok(Source { path: path.to_owned(), recording, frames, tf })
}

/// Topic-level measures, as `hpano info` reports them.
fn sensors(source: &Source, path: &Path, run: &mut RunRow) {
    let info = pipeline::info::report(&source.recording, path);
    run.indexed_by = Some(info.indexed_by.to_owned());
    run.bag_parts = info.bag.as_ref().map(|b| b.parts.len() as u32);
    run.start_ns = info.start_ns;
    run.duration_s = info.duration_secs;
    let channels = source.recording.channels();
    let lidar_topic =
        source.frames.channels.lidar.and_then(|id| channels.get(id as usize)).map(|c| c.topic.clone());
    run.pano_topic = (!source.frames.entries.is_empty()).then(|| source.frames.pano_topic.clone());
    for topic in &info.topics {
        if run.pano_topic.as_deref() == Some(topic.topic.as_str()) {
            run.pano_rate_hz = topic.rate_hz;
            run.pano_max_gap_ms = topic.max_gap_ms;
            run.pano_dropped = topic.dropped;
        }
        if lidar_topic.as_deref() == Some(topic.topic.as_str()) {
            run.lidar_rate_hz = topic.rate_hz;
            run.lidar_max_gap_ms = topic.max_gap_ms;
            run.lidar_dropped = topic.dropped;
            run.points_per_scan_median = topic.points_per_scan.map(|s| s.median);
        }
    }
    run.lidar_topic = lidar_topic;
    if let Some(offsets) = info.camera_lidar_offset_ms {
        run.offset_ms_median = Some(offsets.median);
        run.offset_ms_max_abs = Some(offsets.min.abs().max(offsets.max.abs()));
    }
}

/// Per-frame sensor, clock and model measures; the run's frame and scan counts and model confusion; and the
/// recorded `pano_from_lidar` at the first frame with a scan that has one.
fn frames(
    source: &Source,
    run: &mut RunRow,
    model: Option<&ModelRun<'_>>,
    mut matrix: Option<&mut ConfusionMatrix>,
    progress: &mut dyn FnMut(Progress),
    cancelled: &dyn Fn() -> bool,
) -> Option<(Vec<FrameRow>, Option<Isometry3>)> {
    let entries = &source.frames.entries;
    let total = entries.len();
    let stamps: Vec<u64> = entries.iter().map(|e| e.stamp_ns).collect();
    let missing = pipeline::info::missing_by_median_period(&stamps);
    let first_ns = stamps.first().copied().unwrap_or(0);
    let device = Device::Cpu;
    let mut rows = Vec::with_capacity(total);
    let mut recorded = None;
    for i in 0..total {
        if cancelled() {
            return None;
        }
        progress(Progress { stage: Stage::Frames, done: i, total });
        let stamp_ns = stamps[i];
        let gap_ns = (i > 0).then(|| stamp_ns.saturating_sub(stamps[i - 1]));
        let mut row = FrameRow {
            run_id: run.run_id.clone(),
            frame: i as u32,
            stamp_ns,
            time_s: stamp_ns.saturating_sub(first_ns) as f64 * 1e-9,
            gap_before_ms: gap_ns.map(|g| g as f64 * 1e-6),
            dropped_before: i.checked_sub(1).map_or(0, |k| missing[k] as u32),
            ..Default::default()
        };
        // A frame that does not load (a bad chunk) keeps its timing; the damage is in the run's report.
        if let Ok(frame) = source.frame(i) {
            row.offset_ms = frame.lidar_offset_ns.map(|o| o as f64 * 1e-6);
            row.points = frame.scan.as_ref().map(|s| s.points.len() as u32);
            run.scans += u32::from(frame.scan.is_some());
            if frame.scan.is_some() {
                recorded = recorded.or(frame.pano_from_lidar);
            }
            let prediction = match model {
                Some(m) if frame.bev_gt.is_some() => predicted_map(source, &frame, m, &device),
                Some(_) => None,
                None => frame.bev_pred.clone(),
            };
            if let (Some(gt), Some(pred)) = (&frame.bev_gt, &prediction)
                && let Ok(confusion) = compare::confusion(gt, pred)
            {
                let metrics = confusion.metrics(MetricOptions::default());
                row.accuracy = metrics.acc.is_finite().then_some(metrics.acc);
                row.miou = metrics.m_iou.is_finite().then_some(metrics.m_iou);
                if let Some(matrix) = matrix.as_deref_mut() {
                    let _merged = matrix.merge(&confusion).is_ok();
                }
            }
        }
        rows.push(row);
    }
    run.frames = total as u32;
    progress(Progress { stage: Stage::Frames, done: total, total });
    Some((rows, recorded))
}

fn predicted_map(source: &Source, frame: &Frame, m: &ModelRun<'_>, device: &Device) -> Option<BevMap> {
    let earlier = source.scans_before(frame.index, m.depth.accumulate_s);
    let inputs = frame_inputs(frame, &source.tf, &earlier, m.cfg).ok()?;
    let gravity = frame_gravity(frame, &source.tf);
    let prediction = predict_frame(m.model, m.cfg, &inputs, &gravity, m.adjustment, device).ok()?;
    Some(pipeline::infer::prediction_map(frame, m.cfg, &gravity, prediction))
}

/// NID at the recorded extrinsic on the scored frames; the quick refinement; then the best rotation of each
/// scored frame's window, tracked from the refined extrinsic (or the recorded one), and its drift from the
/// run's own.
fn calibration(
    source: &Source,
    recorded: &Isometry3,
    options: &ReviewOptions,
    review: &mut RunReview,
    progress: &mut dyn FnMut(Progress),
    cancelled: &dyn Fn() -> bool,
) -> Option<()> {
    let with_scan: Vec<usize> =
        review.frames.iter().filter(|r| r.points.is_some_and(|p| p > 0)).map(|r| r.frame as usize).collect();
    let picked: Vec<usize> =
        evenly_spaced(with_scan.len(), options.calib_frames).into_iter().map(|k| with_scan[k]).collect();
    let width = options.calib_width_px.max(64);
    let load = |i: usize| -> Option<CalibFrame> {
        let frames = load_calib_frames(
            &source.recording,
            &source.frames,
            &source.tf,
            &[i],
            recorded,
            &options.odom_frame,
        )
        .ok()?;
        let mut frame = frames.into_iter().next()?;
        frame.grey = frame.grey.at_most(width);
        Some(frame)
    };
    // Each scored frame's window: the frames with a scan within `drift_window` of it. Every frame is
    // loaded once, whatever the windows it is in.
    let reach = options.drift_window;
    let last = review.frames.len().saturating_sub(1);
    let has_scan = |j: usize| review.frames[j].points.is_some_and(|p| p > 0);
    let windows: Vec<Vec<usize>> = picked
        .iter()
        .map(|&i| (i.saturating_sub(reach)..=(i + reach).min(last)).filter(|&j| has_scan(j)).collect())
        .collect();
    let mut wanted: Vec<usize> = windows.iter().flatten().copied().collect();
    wanted.sort_unstable();
    wanted.dedup();
    let mut cache: std::collections::BTreeMap<usize, CalibFrame> = Default::default();
    for (k, &j) in wanted.iter().enumerate() {
        if cancelled() {
            return None;
        }
        progress(Progress { stage: Stage::Calibration, done: k, total: wanted.len() + picked.len() });
        if let Some(frame) = load(j) {
            cache.insert(j, frame);
        }
    }
    // The scored frames that loaded, with their windows.
    let (picked, windows): (Vec<usize>, Vec<Vec<usize>>) =
        picked.into_iter().zip(windows).filter(|(i, _)| cache.contains_key(i)).unzip();
    if picked.is_empty() {
        return Some(());
    }
    let centres: Vec<CalibFrame> = picked.iter().map(|i| cache[i].clone()).collect();
    let cost = CostOptions::default();
    // One frame at a time: the cost's prepared images of all of them at once would double the run's peak.
    let mut nids = Vec::with_capacity(centres.len());
    for (i, centre) in picked.iter().zip(&centres) {
        let score = frame_scores(std::slice::from_ref(centre), recorded, width, cost)
            .ok()
            .and_then(|s| s.first().copied());
        if let Some(nid) = score.map(|s| s.nid).filter(|n| n.is_finite()) {
            review.frames[*i].nid = Some(nid);
            nids.push(nid);
        }
    }
    review.run.nid_median = median(nids);
    let refined = if options.refine && centres.len() >= 2 {
        quick_refinement(
            &centres,
            recorded,
            width,
            options.refine_frames,
            &mut review.run,
            progress,
            cancelled,
        )?
    } else {
        None
    };
    let start = refined.unwrap_or(*recorded);
    let done = wanted.len();
    let total = wanted.len() + picked.len();
    // Windows are in time order: a frame before the next window's first is not needed again.
    let mut window = |k: usize| {
        let frames: Vec<CalibFrame> = windows[k].iter().filter_map(|j| cache.get(j).cloned()).collect();
        if let Some(&next_first) = windows.get(k + 1).and_then(|w| w.first()) {
            cache.retain(|&j, _| j >= next_first);
        }
        frames
    };
    let tracked =
        track_windows(picked.len(), &mut window, recorded, &start, width, cost, None, &mut |d, _| {
            progress(Progress { stage: Stage::Calibration, done: done + d, total });
            !cancelled()
        })
        .ok();
    if cancelled() {
        return None;
    }
    if let Some(tracked) = tracked {
        let vectors: Vec<(usize, [f64; 3])> =
            picked.iter().zip(&tracked).filter_map(|(i, s)| Some((*i, s.rotation_vector_deg?))).collect();
        let centre = [0, 1, 2].map(|a| median(vectors.iter().map(|(_, v)| v[a]).collect()).unwrap_or(0.0));
        for &(i, v) in &vectors {
            review.frames[i].extrinsic_offset_deg = Some(norm(v));
            review.frames[i].drift_deg = Some(norm([v[0] - centre[0], v[1] - centre[1], v[2] - centre[2]]));
        }
        if !vectors.is_empty() {
            review.run.extrinsic_offset_deg = Some(norm(centre));
            review.run.drift_deg =
                vectors.iter().map(|&(i, _)| review.frames[i].drift_deg.unwrap_or(0.0)).reduce(f64::max);
        }
    }
    Some(())
}

/// The quick refinement from `recorded` on `count` of `frames` (evenly), and on each half of them (alternate
/// frames) apart for the spread; fills the run's `refine_` columns and returns the refined extrinsic.
/// `None` when cancelled.
fn quick_refinement(
    frames: &[CalibFrame],
    recorded: &Isometry3,
    width: u32,
    count: usize,
    run: &mut RunRow,
    progress: &mut dyn FnMut(Progress),
    cancelled: &dyn Fn() -> bool,
) -> Option<Option<Isometry3>> {
    progress(Progress { stage: Stage::Refinement, done: 0, total: 3 });
    let chosen: Vec<&CalibFrame> =
        evenly_spaced(frames.len(), count.max(2)).into_iter().map(|k| &frames[k]).collect();
    let options = RefineOptions {
        coarsest_width: (width / 4).max(64),
        max_width: width,
        evaluations_per_level: 200,
        restarts: 1,
        cost: CostOptions { max_points_per_frame: 5_000, ..RefineOptions::default().cost },
        // The two halves' disagreement is this run's spread; the jackknife is not needed.
        assess: None,
        ..RefineOptions::default()
    };
    let run_one = |frames: Vec<CalibFrame>| refine(&frames, recorded, &options, &mut |_| !cancelled()).ok();
    let all = run_one(chosen.iter().map(|&f| f.clone()).collect());
    progress(Progress { stage: Stage::Refinement, done: 1, total: 3 });
    let half = |parity: usize| {
        chosen.iter().enumerate().filter(|(k, _)| k % 2 == parity).map(|(_, &f)| f.clone()).collect()
    };
    let a = run_one(half(0));
    progress(Progress { stage: Stage::Refinement, done: 2, total: 3 });
    let b = run_one(half(1));
    progress(Progress { stage: Stage::Refinement, done: 3, total: 3 });
    if cancelled() {
        return None;
    }
    let Some(all) = all.filter(|r| !r.cancelled) else { return Some(None) };
    let (deg, m) = error_deg_m(&all.pano_from_lidar, recorded);
    run.refine_rotation_deg = Some(deg);
    run.refine_translation_m = Some(m);
    run.refine_nid_before = Some(all.initial_terms.nid);
    run.refine_nid_after = Some(all.final_terms.nid);
    if let (Some(a), Some(b)) = (a, b) {
        let (deg, m) = error_deg_m(&a.pano_from_lidar, &b.pano_from_lidar);
        run.refine_rotation_sd_deg = Some(deg / 2.0);
        run.refine_translation_sd_m = Some(m / 2.0);
    }
    Some(Some(all.pano_from_lidar))
}

fn norm(v: [f64; 3]) -> f64 {
    (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt()
}

fn median(mut values: Vec<f64>) -> Option<f64> {
    if values.is_empty() {
        return None;
    }
    values.sort_by(f64::total_cmp);
    let n = values.len();
    Some(if n % 2 == 1 { values[n / 2] } else { 0.5 * (values[n / 2 - 1] + values[n / 2]) })
}

/// The frames to show: for each measure its worst frame, flagged measures first, one card per frame, at
/// most `options.moments`, each with its thumbnail.
fn moments(
    source: &Source,
    review: &RunReview,
    recorded: Option<&Isometry3>,
    options: &ReviewOptions,
    progress: &mut dyn FnMut(Progress),
) -> Vec<Moment> {
    type Measure = (&'static str, fn(&FrameRow) -> Option<f64>, bool, Option<Flag>);
    // (name, value, larger is worse, the flag it belongs to)
    let measures: [Measure; 7] = [
        ("drift_deg", |f| f.drift_deg, true, Some(Flag::Drift)),
        ("offset_ms", |f| f.offset_ms.map(f64::abs), true, Some(Flag::ClockOffset)),
        ("gap_before_ms", |f| f.gap_before_ms, true, Some(Flag::DroppedFrames)),
        ("accuracy", |f| f.accuracy, false, Some(Flag::ModelFailure)),
        ("extrinsic_offset_deg", |f| f.extrinsic_offset_deg, true, Some(Flag::Miscalibrated)),
        ("nid", |f| f.nid, true, None),
        ("points", |f| f.points.map(f64::from), false, None),
    ];
    let mut candidates: Vec<(bool, Moment)> = Vec::new();
    for (name, value, larger_is_worse, flag) in measures {
        let worst = review
            .frames
            .iter()
            .filter_map(|f| Some((f, value(f)?)))
            .filter(|(_, v)| v.is_finite())
            .max_by(|a, b| if larger_is_worse { a.1.total_cmp(&b.1) } else { b.1.total_cmp(&a.1) });
        let Some((frame, v)) = worst else { continue };
        let flagged = flag.is_some_and(|f| review.run.flags.contains(&f));
        candidates.push((
            flagged,
            Moment {
                frame: frame.frame,
                time_s: frame.time_s,
                measure: name.to_owned(),
                value: if name == "offset_ms" { frame.offset_ms.unwrap_or(v) } else { v },
                flags: frame.flags.clone(),
                thumbnail_jpeg_base64: String::new(),
            },
        ));
    }
    // Stable: flagged measures first, otherwise in the order above.
    candidates.sort_by_key(|(flagged, _)| !flagged);
    let mut chosen: Vec<Moment> = Vec::new();
    for (_, moment) in candidates {
        if chosen.len() < options.moments && !chosen.iter().any(|m| m.frame == moment.frame) {
            chosen.push(moment);
        }
    }
    let total = chosen.len();
    for (k, moment) in chosen.iter_mut().enumerate() {
        progress(Progress { stage: Stage::Thumbnails, done: k, total });
        if let Ok(frame) = source.frame(moment.frame as usize)
            && let Ok(image) = thumbs::thumbnail(
                &frame,
                frame.pano_from_lidar.as_ref().or(recorded),
                options.thumbnail_width_px,
            )
        {
            moment.thumbnail_jpeg_base64 = thumbs::jpeg_base64(&image).unwrap_or_default();
        }
    }
    chosen
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn medians() {
        assert_eq!(median(vec![3.0, 1.0, 2.0]), Some(2.0));
        assert_eq!(median(vec![4.0, 1.0, 2.0, 3.0]), Some(2.5));
        assert_eq!(median(Vec::new()), None);
    }
}
