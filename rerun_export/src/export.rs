//! The export driver: selects frames, turns each into Rerun archetypes on the entity tree of `entities`,
//! and streams them into an atomically written `.rrd`. Must not spawn viewers or open connections.

use std::collections::BTreeMap;
use std::ops::ControlFlow;
use std::path::{Path, PathBuf};

use humanoidpano::metrics::{ConfusionMatrix, ErrorCell};
use humanoidpano::{Isometry3, classes::CLASSES, palette};
use pipeline::compare::{self, MapRole};
use recording::{
    file::Recording,
    frames::{self, Frame, FrameIndex, Panorama, Topics},
    image_decode::{self, CompressedFormat},
    msgs::{BevMap, CompressedImage},
    tf::TfBuffer,
};
use rerun::components::{MediaType, Radius};
use rerun::{RecordingStream, RecordingStreamBuilder, TimeCell};

use crate::entities as path;
use crate::error::{Error, Result};
use crate::layers::{self, Points2, Points3};
use crate::sink::RrdFile;

/// What to export and how.
#[derive(Clone, Debug, PartialEq)]
pub struct ExportOptions {
    /// Topics of the frame assembly (conventions.md defaults).
    pub topics: Topics,
    /// Pairing tolerance of the frame assembly, ns.
    pub tolerance_ns: u64,
    /// First exported time, seconds after the recording start (the earliest log time of any channel).
    pub from_secs: Option<f64>,
    /// Last exported time (inclusive), seconds after the recording start.
    pub to_secs: Option<f64>,
    /// Export every N-th frame of the selected range (1 = all).
    pub every: usize,
    /// Root of the 3-D space; falls back to the panorama's frame when the tf tree does not reach it.
    pub world_frame: String,
    /// Range at which the range colour map starts (blue), metres.
    pub min_range_m: f32,
    /// Range at which the range colour map saturates (red), metres.
    pub max_range_m: f32,
    /// Rerun application id of the recording.
    pub application_id: String,
    /// Rerun recording name (default: the input file's stem).
    pub recording_name: Option<String>,
}

impl Default for ExportOptions {
    fn default() -> Self {
        Self {
            topics: Topics::default(),
            tolerance_ns: frames::PAIRING_TOLERANCE_NS,
            from_secs: None,
            to_secs: None,
            every: 1,
            world_frame: "base_link".into(),
            min_range_m: palette::RANGE_LIMITS_M.0,
            max_range_m: palette::RANGE_LIMITS_M.1,
            application_id: "hpano".into(),
            recording_name: None,
        }
    }
}

impl ExportOptions {
    /// Checks the options that do not depend on the recording.
    pub fn validate(&self) -> Result<()> {
        if self.every == 0 {
            return Err(Error::InvalidOption { name: "every", reason: "must be at least 1".into() });
        }
        if !(self.max_range_m.is_finite() && self.max_range_m > 0.0) {
            return Err(Error::InvalidOption {
                name: "max_range_m",
                reason: format!("{} is not a positive length", self.max_range_m),
            });
        }
        if !(self.min_range_m.is_finite() && (0.0..self.max_range_m).contains(&self.min_range_m)) {
            return Err(Error::InvalidOption {
                name: "min_range_m",
                reason: format!("{} is not a length in [0, {})", self.min_range_m, self.max_range_m),
            });
        }
        for (name, value) in [("--from", self.from_secs), ("--to", self.to_secs)] {
            if let Some(secs) = value
                && !(secs.is_finite() && secs >= 0.0)
            {
                return Err(Error::BadRange {
                    reason: format!("{name} {secs} s: times are seconds >= 0 after the recording start"),
                });
            }
        }
        if let (Some(from), Some(to)) = (self.from_secs, self.to_secs)
            && to < from
        {
            return Err(Error::BadRange { reason: format!("--to {to} s is before --from {from} s") });
        }
        Ok(())
    }
}

/// What an export wrote.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct ExportSummary {
    pub path: PathBuf,
    pub bytes: u64,
    /// Frames written (each has the panorama).
    pub frames: usize,
    /// Frame numbers of the first and last written frame.
    pub first_frame: Option<usize>,
    pub last_frame: Option<usize>,
    /// The frame the `/world` entity stands for.
    pub world_frame: String,
    pub lidar_scans: usize,
    pub lidar_points: u64,
    pub bev_gt: usize,
    pub bev_pred: usize,
    pub sda_traces: usize,
    /// Frames with both BEV maps, scored.
    pub scored_frames: usize,
    /// Accuracy and mIoU of the confusion matrix over all scored frames (NaN where undefined).
    pub acc: Option<f64>,
    pub m_iou: Option<f64>,
    /// Problems that left a layer out of some frames, with the number of frames each hit.
    pub warnings: Vec<(String, usize)>,
}

/// Frames of `frames` (indices) inside the options' time range, thinned by `every`. `start_ns`/`end_ns` is
/// the recording's time range.
pub fn select_frames(
    frames: &FrameIndex,
    start_ns: u64,
    end_ns: u64,
    options: &ExportOptions,
) -> Result<Vec<usize>> {
    options.validate()?;
    let duration_secs = end_ns.saturating_sub(start_ns) as f64 * 1e-9;
    let at = |secs: f64| start_ns.saturating_add((secs * 1e9).round().min(u64::MAX as f64) as u64);
    if let Some(from) = options.from_secs
        && from > duration_secs
    {
        return Err(Error::BadRange {
            reason: format!("--from {from} s is after the end of the recording ({duration_secs:.3} s long)"),
        });
    }
    let from_ns = options.from_secs.map_or(start_ns, at);
    let to_ns = options.to_secs.map_or(u64::MAX, at);
    let in_range: Vec<usize> = frames
        .entries
        .iter()
        .enumerate()
        .filter(|(_, e)| (from_ns..=to_ns).contains(&e.stamp_ns))
        .map(|(i, _)| i)
        .collect();
    if in_range.is_empty() {
        let range = |v: Option<f64>, default: &str| v.map_or(default.to_owned(), |s| format!("{s} s"));
        return Err(Error::BadRange {
            reason: format!(
                "no panorama on {} between {} and {} (the recording is {duration_secs:.3} s long, {} frames)",
                frames.pano_topic,
                range(options.from_secs, "the start"),
                range(options.to_secs, "the end"),
                frames.len()
            ),
        });
    }
    Ok(in_range.into_iter().step_by(options.every).collect())
}

/// Exports the frames of `recording` chosen by `options` to the `.rrd` file `out` (written to a temp file
/// and renamed when complete). `progress(done, total)` is called before the first and after every frame;
/// returning `ControlFlow::Break` cancels: the temp file is removed and the result is
/// [`Error::Cancelled`]. Runs on the calling thread (the Rerun SDK encodes on its own threads).
pub fn export(
    recording: &Recording,
    options: &ExportOptions,
    out: &Path,
    progress: &mut dyn FnMut(usize, usize) -> ControlFlow<()>,
) -> Result<ExportSummary> {
    options.validate()?;
    if let Some(input) = recording.path()
        && same_file(input, out)
    {
        return Err(Error::InvalidOption {
            name: "output path",
            reason: format!("{} is the input recording", out.display()),
        });
    }
    let index = FrameIndex::build(recording, &options.topics, options.tolerance_ns)?;
    let (start_ns, end_ns) = recording
        .time_range_ns()
        .ok_or_else(|| Error::NoFrames { reason: "the recording has no messages".into() })?;
    let selected = select_frames(&index, start_ns, end_ns, options)?;
    let tf = frames::load_transforms(recording, &options.topics)?;

    let application_id = rerun::ApplicationId::try_new(options.application_id.clone())
        .map_err(|e| Error::InvalidOption { name: "application_id", reason: e.to_string() })?;
    let (file, sink) = RrdFile::create(out)?;
    let name = options.recording_name.clone().unwrap_or_else(|| {
        recording
            .path()
            .and_then(|p| p.file_stem())
            .map_or_else(|| "recording".to_owned(), |s| s.to_string_lossy().into_owned())
    });
    let (_enabled, store_info, properties, batcher_config, batcher_hooks, _blueprint) =
        RecordingStreamBuilder::new(application_id)
            .recording_name(name)
            .recording_started(rerun::components::Timestamp::from(clamp_i64(start_ns)))
            .into_args();
    let stream = RecordingStream::new(store_info, properties, batcher_config, batcher_hooks, sink)?;
    // Our `log_time` is the MCAP log time; the SDK's wall-clock `log_time` would collide with it.
    stream.set_log_time_enabled(false);
    stream.set_log_tick_enabled(false);

    let mut exporter = Exporter::new(stream, options);
    exporter.log_static()?;
    let total = selected.len();
    if progress(0, total).is_break() {
        return Err(Error::Cancelled);
    }
    for (done, &frame_index) in selected.iter().enumerate() {
        match frames::load_frame(recording, &index, frame_index, &tf) {
            Ok(frame) => exporter.log_frame(&frame, &tf)?,
            Err(err) => exporter.warn(format!("frame left out: {err}")),
        }
        if progress(done + 1, total).is_break() {
            return Err(Error::Cancelled);
        }
    }
    let Exporter { stream, mut summary, warnings, running, .. } = exporter;
    if summary.frames == 0 {
        return Err(Error::NoFrames {
            reason: format!("none of the {total} selected frames could be loaded"),
        });
    }
    stream.flush_blocking().map_err(|e| Error::Encode { path: out.to_owned(), reason: e.to_string() })?;
    // Dropping the last handle joins the SDK's threads: everything has reached the sink afterwards.
    drop(stream);
    summary.bytes = file.finish()?;
    summary.path = out.to_owned();
    summary.warnings = warnings.into_iter().collect();
    if summary.scored_frames > 0 {
        let scores = layers::scores(&running);
        summary.acc = Some(scores.acc);
        summary.m_iou = Some(scores.m_iou);
    }
    Ok(summary)
}

fn clamp_i64(ns: u64) -> i64 {
    i64::try_from(ns).unwrap_or(i64::MAX)
}

/// Whether `a` and `b` name the same file (`b` may not exist yet).
fn same_file(a: &Path, b: &Path) -> bool {
    match (a.canonicalize(), b.canonicalize()) {
        (Ok(x), Ok(y)) => x == y,
        _ => false,
    }
}

/// Where `/world` stands, decided at the first frame.
#[derive(Clone, Debug)]
enum World {
    /// `/world` is this tf frame and `/world/pano` carries `world_from_pano`.
    Frame(String),
    /// The tf tree does not reach the world frame: `/world` is the panorama's own frame.
    Pano(String),
}

struct Exporter<'a> {
    stream: RecordingStream,
    options: &'a ExportOptions,
    world: Option<World>,
    summary: ExportSummary,
    warnings: BTreeMap<String, usize>,
    running: ConfusionMatrix,
}

fn rgb(c: [u8; 3]) -> rerun::Color {
    rerun::Color::from_rgb(c[0], c[1], c[2])
}

fn transform_of(iso: &Isometry3) -> rerun::Transform3D {
    let q = iso.rotation.as_quat();
    rerun::Transform3D::from_translation_rotation(
        iso.translation.as_vec3().to_array(),
        rerun::Quaternion::from_xyzw([q.x, q.y, q.z, q.w]),
    )
}

fn points2(points: &Points2) -> rerun::Points2D {
    let p = rerun::Points2D::new(points.positions_px.iter().copied())
        .with_colors(points.colours.iter().copied().map(rgb));
    if points.radii_px.is_empty() {
        p.with_radii([Radius::new_ui_points(1.5)])
    } else {
        p.with_radii(points.radii_px.iter().copied().map(Radius::new_scene_units))
    }
}

fn points3(points: &Points3) -> rerun::Points3D {
    let p = rerun::Points3D::new(points.positions_m.iter().copied())
        .with_colors(points.colours.iter().copied().map(rgb));
    if points.radii_m.is_empty() {
        p.with_radii([Radius::new_ui_points(1.5)])
    } else {
        p.with_radii(points.radii_m.iter().copied().map(Radius::new_scene_units))
    }
}

fn segmentation(map: &BevMap, labels: &[u8]) -> rerun::SegmentationImage {
    rerun::SegmentationImage::new(
        labels.to_vec(),
        rerun::datatypes::ImageFormat::segmentation([map.cols, map.rows], rerun::ChannelDatatype::U8),
    )
}

impl<'a> Exporter<'a> {
    fn new(stream: RecordingStream, options: &'a ExportOptions) -> Self {
        Self {
            stream,
            options,
            world: None,
            summary: ExportSummary::default(),
            warnings: BTreeMap::new(),
            running: ConfusionMatrix::default(),
        }
    }

    fn warn(&mut self, message: String) {
        *self.warnings.entry(message).or_default() += 1;
    }

    fn log_static(&self) -> Result<()> {
        let s = &self.stream;
        s.log_static(path::WORLD, &rerun::ViewCoordinates::FLU())?;
        let classes = CLASSES
            .iter()
            .map(|c| (c.id as u16, c.name, rerun::Rgba32::from_rgb(c.rgb[0], c.rgb[1], c.rgb[2])));
        s.log_static(path::BEV, &rerun::AnnotationContext::new(classes))?;
        let errors = ErrorCell::ALL.map(|cell| {
            let [r, g, b] = palette::error_colour(cell);
            (cell as u16, cell.name(), rerun::Rgba32::from_rgb(r, g, b))
        });
        s.log_static(path::BEV_ERROR, &rerun::AnnotationContext::new(errors))?;
        Ok(())
    }

    fn world_for(&mut self, pano_frame: &str, stamp_ns: u64, tf: &TfBuffer) -> World {
        if let Some(world) = &self.world {
            return world.clone();
        }
        let wanted = &self.options.world_frame;
        let world = if wanted == pano_frame || tf.lookup(wanted, pano_frame, stamp_ns).is_err() {
            World::Pano(pano_frame.to_owned())
        } else {
            World::Frame(wanted.clone())
        };
        self.summary.world_frame = match &world {
            World::Frame(f) | World::Pano(f) => f.clone(),
        };
        self.world = Some(world.clone());
        world
    }

    fn log_frame(&mut self, frame: &Frame, tf: &TfBuffer) -> Result<()> {
        let s = self.stream.clone();
        s.set_time(
            path::TIMELINE_LOG_TIME,
            TimeCell::from_timestamp_nanos_since_epoch(clamp_i64(frame.stamp_ns)),
        );
        s.set_time_sequence(path::TIMELINE_FRAME, frame.index as i64);
        let pano_frame = frame.pano_frame();

        match self.world_for(pano_frame, frame.pano_stamp_ns, tf) {
            World::Frame(world) => match tf.lookup(&world, pano_frame, frame.pano_stamp_ns) {
                Ok(world_from_pano) => s.log(path::WORLD_PANO, &transform_of(&world_from_pano))?,
                Err(err) => self.warn(format!("{world}_from_{pano_frame} left out: {err}")),
            },
            World::Pano(_) => s.log(path::WORLD_PANO, &transform_of(&Isometry3::IDENTITY))?,
        }

        // The panorama, as recorded.
        let (width, height) = frame.pano.size();
        match &frame.pano {
            Panorama::Compressed { format, data, .. } => {
                let image = CompressedImage { header: Default::default(), format: format.clone(), data };
                let media_type = match image_decode::compressed_format(&image)? {
                    CompressedFormat::Jpeg => MediaType::jpeg(),
                    CompressedFormat::Png => MediaType::png(),
                };
                s.log(
                    path::PANO,
                    &rerun::EncodedImage::new(data.clone()).with_media_type(media_type).with_draw_order(0.0),
                )?;
            }
            Panorama::Raw(image) => {
                s.log(
                    path::PANO,
                    &rerun::Image::from_rgb24(image.data.clone(), [image.width, image.height])
                        .with_draw_order(0.0),
                )?;
            }
        }
        self.summary.frames += 1;
        self.summary.first_frame.get_or_insert(frame.index);
        self.summary.last_frame = Some(frame.index);

        // LiDAR: the scan in its own frame under the extrinsic, and its projection on the panorama.
        if let Some(scan) = &frame.scan {
            match &frame.pano_from_lidar {
                Some(pano_from_lidar) => {
                    let range_limits_m = (self.options.min_range_m, self.options.max_range_m);
                    let lidar = layers::lidar_layers(scan, width, height, pano_from_lidar, range_limits_m)?;
                    s.log(path::WORLD_LIDAR, &transform_of(pano_from_lidar))?;
                    s.log(path::WORLD_LIDAR_POINTS, &points3(&lidar.points_in_lidar))?;
                    s.log(path::PANO_LIDAR, &points2(&lidar.on_pano).with_draw_order(10.0))?;
                    self.summary.lidar_scans += 1;
                    self.summary.lidar_points += lidar.points_in_lidar.positions_m.len() as u64;
                }
                None => {
                    self.warn(format!("LiDAR left out: no transform {pano_frame}_from_{}", scan.frame_id))
                }
            }
        }

        // BEV maps, their error map and scores.
        for (map, role, entity, count) in [
            (&frame.bev_gt, MapRole::GroundTruth, path::BEV_GT, &mut self.summary.bev_gt),
            (&frame.bev_pred, MapRole::Prediction, path::BEV_PRED, &mut self.summary.bev_pred),
        ] {
            let Some(map) = map else { continue };
            match compare::check_map(map, role) {
                Ok(()) => {
                    s.log(entity, &segmentation(map, &map.labels))?;
                    *count += 1;
                }
                Err(err) => *self.warnings.entry(format!("{entity} left out: {err}")).or_default() += 1,
            }
        }
        if let (Some(gt), Some(pred)) = (&frame.bev_gt, &frame.bev_pred) {
            // Compared on the prediction's grid (the ground truth resampled when the grids differ).
            let scored = compare::error_map(gt, pred).and_then(|e| Ok((e, compare::confusion(gt, pred)?)));
            match scored {
                Ok((error, matrix)) => {
                    let error: Vec<u8> = error.into_iter().map(|cell| cell as u8).collect();
                    s.log(path::BEV_ERROR_MAP, &segmentation(pred, &error))?;
                    let frame_scores = layers::scores(&matrix);
                    self.running.merge(&matrix)?;
                    let running = layers::scores(&self.running);
                    for (entity, value) in [
                        (path::METRICS_ACC, frame_scores.acc),
                        (path::METRICS_MIOU, frame_scores.m_iou),
                        (path::METRICS_RUNNING_ACC, running.acc),
                        (path::METRICS_RUNNING_MIOU, running.m_iou),
                    ] {
                        if value.is_finite() {
                            s.log(entity, &rerun::Scalars::single(value))?;
                        }
                    }
                    self.summary.scored_frames += 1;
                }
                Err(err) => self.warn(format!("BEV error map and scores left out: {err}")),
            }
        }

        // Attention: sampling and reference locations on the panorama and on the unit sphere.
        if let Some(trace) = &frame.sda {
            match layers::sda_layers(trace, width, height) {
                Ok(sda) => {
                    s.log(path::PANO_SDA_REFERENCE, &points2(&sda.reference_on_pano).with_draw_order(20.0))?;
                    s.log(path::PANO_SDA_SAMPLES, &points2(&sda.samples_on_pano).with_draw_order(30.0))?;
                    s.log(path::WORLD_SDA_REFERENCE, &points3(&sda.reference_on_sphere))?;
                    s.log(path::WORLD_SDA_SAMPLES, &points3(&sda.samples_on_sphere))?;
                    self.summary.sda_traces += 1;
                    if sda.skipped_queries > 0 {
                        self.warn("SDA queries left out: per-sample vectors of unequal length".into());
                    }
                }
                Err(err) => self.warn(format!("left out: {err}")),
            }
        }

        for warning in &frame.warnings {
            self.warn(warning.clone());
        }
        Ok(())
    }
}
