//! Camera-LiDAR calibration view: edit `pano_from_lidar` by hand (6-DoF steps, keys, undo / redo) with the
//! LiDAR overlay on the panorama updating live, pick point pairs against a LiDAR intensity panorama and solve,
//! ask the app for the automatic refinement and the drift run (jobs), export the result as text.
//! The math is `humanoidpano::calib`'s; this module only prepares drawables and paints. No files, no threads.

use std::sync::Arc;

use egui::{
    Color32, ColorImage, Key, Mesh, Modifiers, Rect, Sense, Stroke, TextureHandle, Ui, Vec2, pos2, vec2,
};
use egui_plot::{Legend, Line, Plot, PlotPoints, VLine};
use glam::DVec3;
use humanoidpano::calib::cost::{AlignmentCost, CostOptions, CostTerms};
use humanoidpano::calib::export::{self, Extrinsic};
use humanoidpano::calib::manual::{Axis, ManualEditor, StepSizes};
use humanoidpano::calib::overlay::{IntensityPanorama, intensity_panorama, overlay_points};
use humanoidpano::calib::pairs::{PairResidual, PairSolveOptions, PointPair, residuals, solve_pairs};
use humanoidpano::calib::{CalibFrame, GreyImage, error_deg_m};
use humanoidpano::{Equirect, Isometry3};
use serde::{Deserialize, Serialize};

use crate::colormap::{legend, turbo, turbo_range};
use crate::context::{ViewerContext, clicked_plot_x};
use crate::jobs::{DriftPoint, Job, JobState, JobStatus, RefineReport};
use crate::panorama::{PanoMapping, PanoView};
use crate::view_frame::ViewFrame;
use crate::{ViewerPlugin, serde_settings};

/// The view's pages.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub enum Tab {
    #[default]
    Manual,
    Pairs,
    Refine,
    Drift,
    Export,
}

impl Tab {
    const ALL: [Tab; 5] = [Tab::Manual, Tab::Pairs, Tab::Refine, Tab::Drift, Tab::Export];

    fn label(self) -> &'static str {
        match self {
            Tab::Manual => "Manual",
            Tab::Pairs => "Point pairs",
            Tab::Refine => "Automatic",
            Tab::Drift => "Drift",
            Tab::Export => "Export / import",
        }
    }
}

/// What the overlay shows.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub enum OverlayMode {
    /// The panorama, points by range.
    #[default]
    Range,
    /// The panorama's edge strength, with the points on the near side of depth discontinuities.
    Edges,
    /// The panorama in grey, points by LiDAR intensity (what the NID cost compares).
    Intensity,
}

impl OverlayMode {
    const ALL: [OverlayMode; 3] = [OverlayMode::Range, OverlayMode::Edges, OverlayMode::Intensity];

    fn label(self) -> &'static str {
        match self {
            OverlayMode::Range => "range on panorama",
            OverlayMode::Edges => "depth edges on image edges",
            OverlayMode::Intensity => "intensity on image grey",
        }
    }
}

/// The view's settings.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct CalibSettings {
    pub overlay: OverlayMode,
    /// Square side, screen points.
    pub point_size: f32,
    pub opacity: f32,
    /// Colour scale end of the range mode, metres.
    pub max_range_m: f32,
    /// Draw the points the camera cannot see (culled by the cost) too, dimmed.
    pub show_hidden: bool,
    pub steps: StepSizes,
    /// Frames of the automatic refinement, spread evenly over the recording.
    pub refine_frames: usize,
    /// Finest working width of the refinement, pixels.
    pub refine_width: u32,
    pub refine_translation: bool,
    /// Frames of the drift run (at most; spread evenly).
    pub drift_frames: usize,
    /// Also find each frame's best rotation (slower), to see drift in degrees.
    pub drift_track: bool,
}

impl Default for CalibSettings {
    fn default() -> Self {
        Self {
            overlay: OverlayMode::Range,
            point_size: 2.0,
            opacity: 0.9,
            max_range_m: 15.0,
            show_hidden: false,
            steps: StepSizes::default(),
            refine_frames: 10,
            refine_width: 1024,
            refine_translation: true,
            drift_frames: 100,
            drift_track: false,
        }
    }
}

/// A LiDAR point as drawn on the panorama.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct OverlayDot {
    /// Recorded-panorama pixels.
    pub u: f32,
    pub v: f32,
    pub color: Color32,
}

/// One point pair as drawn.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PairDrawable {
    pub pair: PointPair,
    /// Where the pair's LiDAR point lands on the panorama under the current extrinsic.
    pub projected_uv: (f32, f32),
    pub residual: PairResidual,
}

/// What [`prepare`] produces for one frame, extrinsic and settings.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct CalibDrawables {
    pub pano_size: [u32; 2],
    pub dots: Vec<OverlayDot>,
    pub scan_points: usize,
    /// Points culled as hidden from the camera.
    pub hidden: usize,
    /// Points on the near side of a depth discontinuity.
    pub depth_edges: usize,
    /// This frame's alignment terms at the extrinsic (lower is better), when computable.
    pub terms: Option<CostTerms>,
    pub pairs: Vec<PairDrawable>,
    /// Why nothing is drawn.
    pub note: Option<String>,
}

/// Working width of the live score (the refinement's coarse levels are about this size).
pub const LIVE_SCORE_WIDTH: u32 = 512;

/// The inlier threshold of residuals and of the point-pair solve, degrees.
pub const PAIR_INLIER_DEG: f64 = 1.0;

/// Projects the frame's scan through `pano_from_lidar` (visibility, depth edges, colours by `settings`),
/// scores the frame at it and measures `pairs` against it (pure).
pub fn prepare(
    frame: &ViewFrame,
    settings: &CalibSettings,
    pano_from_lidar: &Isometry3,
    pairs: &[PointPair],
) -> CalibDrawables {
    let [width, height] = frame.pano_size;
    let mut out = CalibDrawables { pano_size: frame.pano_size, ..Default::default() };
    if width == 0 || height == 0 {
        out.note = Some("the panorama has no pixels".into());
        return out;
    }
    let equirect = Equirect::new(width, height);
    let projected = residuals(pairs, equirect, pano_from_lidar, PAIR_INLIER_DEG);
    out.pairs = pairs
        .iter()
        .zip(projected)
        .map(|(pair, residual)| {
            let (u, v) = equirect.direction_to_pixel(pano_from_lidar.transform_point(pair.point_in_lidar));
            PairDrawable { pair: *pair, projected_uv: (u as f32, v as f32), residual }
        })
        .collect();
    let Some(scan) = &frame.frame.scan else {
        out.note = Some("no LiDAR scan paired with this frame".into());
        return out;
    };
    out.scan_points = scan.points.len();
    let points = overlay_points(&scan.points, pano_from_lidar, equirect);
    let alpha = settings.opacity.clamp(0.0, 1.0);
    for p in &points {
        out.hidden += usize::from(!p.visible);
        out.depth_edges += usize::from(p.visible && p.depth_edge);
        if !p.visible && !settings.show_hidden {
            continue;
        }
        let color = match settings.overlay {
            OverlayMode::Range => turbo_range(p.range_m, 0.0, settings.max_range_m.max(0.1)),
            OverlayMode::Intensity => turbo(p.intensity),
            OverlayMode::Edges if p.depth_edge && p.visible => Color32::from_rgb(255, 40, 200),
            OverlayMode::Edges => continue,
        };
        let color = if p.visible { color.gamma_multiply(alpha) } else { color.gamma_multiply(alpha * 0.25) };
        out.dots.push(OverlayDot { u: p.u, v: p.v, color });
    }
    if out.dots.is_empty() {
        out.note = Some(match settings.overlay {
            OverlayMode::Edges => "no depth discontinuities visible at this extrinsic".into(),
            _ => format!("none of {} points can be drawn", scan.points.len()),
        });
    }
    out.terms = frame_terms(frame, pano_from_lidar);
    out
}

/// The alignment terms of this frame alone at `pano_from_lidar` (the refinement's cost on one frame; the
/// scan as recorded, not de-skewed), at [`LIVE_SCORE_WIDTH`]. `None` without an image or a scan.
pub fn frame_terms(frame: &ViewFrame, pano_from_lidar: &Isometry3) -> Option<CostTerms> {
    let scan = frame.frame.scan.as_ref()?;
    let grey = grey_image(frame.pano_image.as_deref()?, LIVE_SCORE_WIDTH * 2)?;
    let calib = CalibFrame { stamp_ns: frame.frame.stamp_ns, grey, points: scan.points.clone() };
    let cost = AlignmentCost::new(
        std::slice::from_ref(&calib),
        pano_from_lidar,
        LIVE_SCORE_WIDTH,
        CostOptions::default(),
    )
    .ok()?;
    Some(cost.terms(pano_from_lidar))
}

/// Rec. 709 luma of `image` box-averaged to at most `max_width` columns (kept 2:1 when the image is).
pub fn grey_image(image: &ColorImage, max_width: u32) -> Option<GreyImage> {
    let [w, h] = image.size;
    if w == 0 || h == 0 || image.pixels.len() != w * h {
        return None;
    }
    let factor = w.div_ceil(max_width.max(1) as usize).max(1);
    let gw = w / factor;
    let gh = if w == 2 * h { gw / 2 } else { h / factor };
    if gw == 0 || gh == 0 {
        return None;
    }
    let mut data = Vec::with_capacity(gw * gh);
    let norm = 1.0 / (255.0 * (factor * factor) as f32);
    for gy in 0..gh {
        for gx in 0..gw {
            let mut sum = 0.0f32;
            for y in gy * factor..(gy + 1) * factor {
                for c in &image.pixels[y * w + gx * factor..y * w + (gx + 1) * factor] {
                    sum += 0.2126 * c.r() as f32 + 0.7152 * c.g() as f32 + 0.0722 * c.b() as f32;
                }
            }
            data.push(sum * norm);
        }
    }
    GreyImage::from_raw(gw as u32, gh as u32, data).ok()
}

/// Largest width of the overlay backgrounds and of the LiDAR panorama, pixels.
pub const BACKGROUND_WIDTH: u32 = 1024;

/// The image under the points in `mode`: `None` for the panorama itself, else the edge strength or the
/// equalised grey of the panorama (pure; at most [`BACKGROUND_WIDTH`] wide).
pub fn background(frame: &ViewFrame, mode: OverlayMode) -> Option<ColorImage> {
    let grey = grey_image(frame.pano_image.as_deref()?, BACKGROUND_WIDTH)?;
    let (image, shade): (GreyImage, fn(f32) -> u8) = match mode {
        OverlayMode::Range => return None,
        // sqrt lifts the weak edges so that the outline of the scene reads.
        OverlayMode::Edges => (grey.edge_strength(), |x| (x.clamp(0.0, 1.0).sqrt() * 230.0) as u8),
        OverlayMode::Intensity => (grey.equalised(), |x| (x.clamp(0.0, 1.0) * 255.0) as u8),
    };
    let pixels = image.data.iter().map(|&x| Color32::from_gray(shade(x))).collect();
    Some(ColorImage::new([image.width as usize, image.height as usize], pixels))
}

/// The LiDAR intensity panorama (seen from the LiDAR, its +x at the centre column) for picking, cropped to
/// the rows that hold points.
#[derive(Clone, Debug, PartialEq)]
pub struct LidarPanorama {
    /// Rows `row0 ..` of the panorama, turbo by intensity rank, black where no point fell.
    pub image: Arc<ColorImage>,
    pub row0: u32,
    pub pano: IntensityPanorama,
}

impl LidarPanorama {
    pub fn equirect(&self) -> Equirect {
        Equirect::new(self.pano.image.width, self.pano.image.height)
    }

    /// Size of the cropped image, pixels.
    pub fn shown_size(&self) -> [u32; 2] {
        [self.image.size[0] as u32, self.image.size[1] as u32]
    }
}

/// Renders the frame's scan as an intensity panorama `width` wide (pure).
pub fn prepare_lidar_panorama(frame: &ViewFrame, width: u32) -> Result<LidarPanorama, String> {
    let scan = frame.frame.scan.as_ref().ok_or("no LiDAR scan paired with this frame")?;
    let width = width.max(16) & !1;
    let equirect = Equirect::new(width, width / 2);
    let pano = intensity_panorama(&scan.points, equirect, 3).map_err(|e| e.to_string())?;
    let (w, h) = (width as usize, (width / 2) as usize);
    let filled = |r: usize| pano.point_index[r * w..(r + 1) * w].iter().any(|&k| k != u32::MAX);
    let first = (0..h).find(|&r| filled(r)).ok_or("the scan has no finite points")?;
    let last = (0..h).rev().find(|&r| filled(r)).unwrap_or(first);
    // A margin of a few rows so that the picks at the band's edges are not on the border.
    let (row0, row1) = (first.saturating_sub(4), (last + 5).min(h));
    let pixels =
        (row0..row1)
            .flat_map(|r| (0..w).map(move |c| r * w + c))
            .map(|k| {
                if pano.point_index[k] == u32::MAX {
                    Color32::from_gray(12)
                } else {
                    turbo(pano.image.data[k])
                }
            })
            .collect();
    let image = Arc::new(ColorImage::new([w, row1 - row0], pixels));
    Ok(LidarPanorama { image, row0: row0 as u32, pano })
}

/// The nudge a key press asks for: J / L yaw (overlay left / right), I / K pitch (up / down), U / O roll;
/// with Alt the same keys move the LiDAR along y, z and x; Shift takes the coarse step.
pub fn key_nudge(key: Key, modifiers: Modifiers) -> Option<(Axis, f64, bool)> {
    if modifiers.command || modifiers.ctrl {
        return None;
    }
    let (rotation, translation, steps) = match key {
        Key::J => (Axis::Yaw, Axis::Y, 1.0),
        Key::L => (Axis::Yaw, Axis::Y, -1.0),
        // Positive pitch turns +x towards -z: the overlay goes down.
        Key::I => (Axis::Pitch, Axis::Z, -1.0),
        Key::K => (Axis::Pitch, Axis::Z, 1.0),
        Key::U => (Axis::Roll, Axis::X, -1.0),
        Key::O => (Axis::Roll, Axis::X, 1.0),
        _ => return None,
    };
    let steps = if modifiers.alt && matches!(key, Key::I | Key::K) { -steps } else { steps };
    Some((if modifiers.alt { translation } else { rotation }, steps, modifiers.shift))
}

/// The last point-pair solve.
#[derive(Clone, Debug, PartialEq)]
struct SolveSummary {
    inliers: usize,
    pairs: usize,
    rms_inlier_deg: f64,
}

type CacheKey = (u64, CalibSettings, Isometry3, Vec<PointPair>);

/// What the view holds between UI frames (none of it persisted).
#[derive(Debug, Default)]
struct Session {
    /// The recording the editor belongs to (its display name and frame count).
    recording: Option<(String, usize)>,
    editor: Option<ManualEditor>,
    pairs: Vec<PointPair>,
    /// The panorama side of the pair being picked.
    pending_pixel: Option<(f64, f64)>,
    /// The LiDAR side of the pair being picked.
    pending_point: Option<DVec3>,
    solve: Option<Result<SolveSummary, String>>,
    refine: Option<Arc<JobStatus<RefineReport>>>,
    refine_applied: bool,
    drift: Option<Arc<JobStatus<Vec<DriftPoint>>>>,
    save: Option<Arc<JobStatus<String>>>,
    import_text: String,
    import_outcome: Option<Result<String, String>>,
    outbox: Vec<Job>,
    cache: Option<(CacheKey, CalibDrawables)>,
    initial_terms: Option<(u64, Isometry3, Option<CostTerms>)>,
    lidar: Option<(u64, Result<LidarPanorama, String>)>,
}

/// The calibration plugin.
#[derive(Debug, Default, Serialize, Deserialize)]
#[serde(default)]
pub struct CalibPlugin {
    pub settings: CalibSettings,
    pub tab: Tab,
    pub view: PanoView,
    pub lidar_view: PanoView,
    #[serde(skip)]
    session: Session,
}

impl CalibPlugin {
    /// The extrinsic being edited (`None` until a frame with one was shown).
    pub fn pano_from_lidar(&self) -> Option<Isometry3> {
        self.session.editor.as_ref().map(ManualEditor::current)
    }

    /// The drawables of the last paint.
    pub fn drawables(&self) -> Option<&CalibDrawables> {
        self.session.cache.as_ref().map(|(_, d)| d)
    }

    /// The picked point pairs.
    pub fn pairs(&self) -> &[PointPair] {
        &self.session.pairs
    }

    /// Starts editing from the frame's recorded extrinsic when the recording changed.
    fn sync_editor(&mut self, ctx: &ViewerContext<'_>) {
        let key = (ctx.recording.name.clone(), ctx.timeline.len());
        if self.session.recording.as_ref() != Some(&key) || self.session.editor.is_none() {
            let recorded = ctx.frame.and_then(|f| f.frame.pano_from_lidar);
            if let Some(recorded) = recorded {
                self.session = Session {
                    recording: Some(key),
                    editor: Some(ManualEditor::new(recorded)),
                    ..Default::default()
                };
            }
        }
    }

    fn drawables_for(&mut self, frame: &ViewFrame, pano_from_lidar: Isometry3) -> &CalibDrawables {
        let key = (frame.frame.stamp_ns, self.settings.clone(), pano_from_lidar, self.session.pairs.clone());
        if self.session.cache.as_ref().is_none_or(|(k, _)| *k != key) {
            let d = prepare(frame, &self.settings, &pano_from_lidar, &self.session.pairs);
            self.session.cache = Some((key, d));
        }
        &self.session.cache.as_ref().expect("filled above").1
    }

    fn initial_terms(&mut self, frame: &ViewFrame, initial: Isometry3) -> Option<CostTerms> {
        let stamp = frame.frame.stamp_ns;
        if !matches!(&self.session.initial_terms, Some((s, i, _)) if *s == stamp && *i == initial) {
            self.session.initial_terms = Some((stamp, initial, frame_terms(frame, &initial)));
        }
        self.session.initial_terms.as_ref().and_then(|(_, _, t)| *t)
    }

    /// Applies a finished refinement once (undoable).
    fn poll_jobs(&mut self, ui: &Ui) {
        let running = [
            self.session.refine.as_ref().is_some_and(|s| !s.is_finished()),
            self.session.drift.as_ref().is_some_and(|s| !s.is_finished()),
            self.session.save.as_ref().is_some_and(|s| !s.is_finished()),
        ];
        if running.iter().any(|&r| r) {
            ui.ctx().request_repaint_after(std::time::Duration::from_millis(100));
        }
        if let Some(status) = &self.session.refine
            && !self.session.refine_applied
        {
            let state = status.snapshot();
            if let (Some(Ok(())), Some(best)) = (&state.finished, state.value.as_ref().and_then(|r| r.best)) {
                if let Some(editor) = &mut self.session.editor {
                    editor.set(best);
                }
                self.session.refine_applied = true;
            }
        }
    }

    /// The tabs, undo / redo / reset, and the extrinsic being edited.
    fn header(&mut self, ui: &mut Ui) {
        let Self { tab, session, .. } = self;
        ui.horizontal_wrapped(|ui| {
            for t in Tab::ALL {
                ui.selectable_value(tab, t, t.label());
            }
            let Some(editor) = &mut session.editor else { return };
            ui.separator();
            if ui.add_enabled(editor.can_undo(), egui::Button::new("undo")).on_hover_text("Ctrl+Z").clicked()
            {
                editor.undo();
            }
            if ui.add_enabled(editor.can_redo(), egui::Button::new("redo")).on_hover_text("Ctrl+Y").clicked()
            {
                editor.redo();
            }
            if ui.button("reset").on_hover_text("back to the recorded extrinsic (undoable)").clicked() {
                editor.reset();
            }
        });
        let Some(editor) = &session.editor else { return };
        let (ypr, xyz) = editor.values();
        let (deg, m) = error_deg_m(&editor.current(), &editor.initial());
        ui.label(
            egui::RichText::new(format!(
                "yaw {:.3}° pitch {:.3}° roll {:.3}°  xyz {:.4} {:.4} {:.4} m  \
                 ({deg:.3}° / {:.2} cm from recorded)",
                ypr[0],
                ypr[1],
                ypr[2],
                xyz[0],
                xyz[1],
                xyz[2],
                m * 100.0
            ))
            .monospace(),
        );
    }

    /// Keyboard nudges and undo / redo while the pointer is over the view and no text field has focus.
    fn keyboard(&mut self, ui: &Ui) {
        if !ui.rect_contains_pointer(ui.max_rect()) || ui.ctx().egui_wants_keyboard_input() {
            return;
        }
        let Some(editor) = &mut self.session.editor else { return };
        let steps = self.settings.steps;
        ui.input(|i| {
            for event in &i.events {
                let egui::Event::Key { key, pressed: true, modifiers, .. } = event else { continue };
                if modifiers.command && (*key == Key::Y || (*key == Key::Z && modifiers.shift)) {
                    editor.redo();
                } else if modifiers.command && *key == Key::Z {
                    editor.undo();
                } else if let Some((axis, amount, coarse)) = key_nudge(*key, *modifiers) {
                    editor.nudge(axis, amount, coarse, &steps);
                }
            }
        });
    }

    fn manual_controls(&mut self, ui: &mut Ui) {
        let s = &mut self.settings;
        ui.horizontal_wrapped(|ui| {
            egui::ComboBox::new("calib_overlay", "overlay").selected_text(s.overlay.label()).show_ui(
                ui,
                |ui| {
                    for mode in OverlayMode::ALL {
                        ui.selectable_value(&mut s.overlay, mode, mode.label());
                    }
                },
            );
            ui.add(egui::Slider::new(&mut s.point_size, 1.0..=8.0).text("size"));
            ui.checkbox(&mut s.show_hidden, "hidden points");
            ui.label("steps");
            ui.add(egui::DragValue::new(&mut s.steps.fine_deg).range(0.001..=1.0).speed(0.01).suffix("°"));
            ui.add(egui::DragValue::new(&mut s.steps.coarse_deg).range(0.01..=10.0).speed(0.1).suffix("°"));
            ui.add(
                egui::DragValue::new(&mut s.steps.fine_m)
                    .range(0.0001..=0.1)
                    .speed(0.001)
                    .suffix(" m")
                    .max_decimals(4),
            );
            ui.add(
                egui::DragValue::new(&mut s.steps.coarse_m)
                    .range(0.001..=1.0)
                    .speed(0.005)
                    .suffix(" m")
                    .max_decimals(3),
            );
        });
        let Some(editor) = &mut self.session.editor else { return };
        let steps = self.settings.steps;
        let (mut ypr, mut xyz) = editor.values();
        let mut edited = false;
        for group in [[Axis::Yaw, Axis::Pitch, Axis::Roll], [Axis::X, Axis::Y, Axis::Z]] {
            ui.horizontal(|ui| {
                for (k, axis) in group.into_iter().enumerate() {
                    let (value, unit, speed) = if axis.is_rotation() {
                        (&mut ypr[k], "°", 0.01)
                    } else {
                        (&mut xyz[k], " m", 0.001)
                    };
                    ui.label(egui::RichText::new(axis.label()).strong());
                    let decimals = if axis.is_rotation() { 3 } else { 4 };
                    edited |= ui
                        .add(egui::DragValue::new(value).speed(speed).suffix(unit).fixed_decimals(decimals))
                        .changed();
                    for (text, amount, coarse) in
                        [("--", -1.0, true), ("-", -1.0, false), ("+", 1.0, false), ("++", 1.0, true)]
                    {
                        let size = match (axis.is_rotation(), coarse) {
                            (true, false) => format!("{}°", steps.fine_deg),
                            (true, true) => format!("{}°", steps.coarse_deg),
                            (false, false) => format!("{} m", steps.fine_m),
                            (false, true) => format!("{} m", steps.coarse_m),
                        };
                        let hover =
                            format!("{} by {}{size}", axis.label(), if amount < 0.0 { "-" } else { "+" });
                        if ui.small_button(text).on_hover_text(hover).clicked() {
                            editor.nudge(axis, amount, coarse, &steps);
                        }
                    }
                    ui.add_space(8.0);
                }
            });
        }
        if edited {
            editor.set_values(ypr, xyz);
        }
    }

    fn manual_tab(&mut self, ui: &mut Ui, ctx: &mut ViewerContext<'_>, frame: &ViewFrame) {
        self.manual_controls(ui);
        let Some(editor) = &self.session.editor else {
            ui.label("no pano_from_lidar in this recording's tf tree: nothing to edit");
            return;
        };
        let (current, initial) = (editor.current(), editor.initial());
        let initial_terms = self.initial_terms(frame, initial);
        let settings = self.settings.clone();
        let d = self.drawables_for(frame, current).clone();
        ui.horizontal_wrapped(|ui| {
            match settings.overlay {
                OverlayMode::Range => legend(ui, "range", 0.0, settings.max_range_m, " m"),
                OverlayMode::Intensity => legend(ui, "intensity rank", 0.0, 1.0, ""),
                OverlayMode::Edges => {
                    ui.colored_label(Color32::from_rgb(255, 40, 200), "magenta: depth-edge points");
                }
            }
            if let Some(terms) = d.terms {
                let before = initial_terms.map_or(String::new(), |t| format!(" (recorded {:.4})", t.nid));
                ui.label(format!("frame NID {:.4}{before}, edge {:.3}", terms.nid, terms.edge))
                    .on_hover_text("normalised information distance of image grey and LiDAR intensity on this frame (lower is better)");
            }
            ui.label(format!("{} points, {} hidden, {} depth edges", d.scan_points, d.hidden, d.depth_edges));
            if let Some(note) = &d.note {
                ui.label(note);
            }
        });
        let texture = background_texture(ui, ctx, frame, settings.overlay);
        let height = (ui.available_height() - 20.0).max(60.0);
        let (response, mapping, painter) =
            image_view(ui, height, d.pano_size, &mut self.view, texture.as_ref());
        paint_dots(&painter, &mapping, &d.dots, settings.point_size);
        let hint =
            "J/L yaw · I/K pitch · U/O roll · Alt: translate y/z/x · Shift: coarse · Ctrl+Z/Y undo/redo";
        let readout = match response.hover_pos() {
            Some(pos) => {
                let (u, v) = mapping.to_pano(pos);
                format!("pixel ({u:.1}, {v:.1})   {hint}")
            }
            None => hint.to_owned(),
        };
        ui.label(egui::RichText::new(readout).small());
    }

    fn pairs_tab(&mut self, ui: &mut Ui, ctx: &mut ViewerContext<'_>, frame: &ViewFrame) {
        let Some(current) = self.pano_from_lidar() else {
            ui.label("no pano_from_lidar in this recording's tf tree");
            return;
        };
        ui.horizontal_wrapped(|ui| {
            let step = match (self.session.pending_pixel, self.session.pending_point) {
                (None, None) => {
                    "click a feature on the panorama, then the same feature on the LiDAR panorama".to_owned()
                }
                (Some((u, v)), None) => format!("pixel ({u:.1}, {v:.1}) picked: now click its LiDAR point"),
                (None, Some(p)) => {
                    format!("LiDAR point ({:.2}, {:.2}, {:.2}) picked: now click its pixel", p.x, p.y, p.z)
                }
                (Some(_), Some(_)) => String::new(),
            };
            ui.label(step);
            if ui.button("cancel pick").clicked() {
                self.session.pending_pixel = None;
                self.session.pending_point = None;
            }
            let n = self.session.pairs.len();
            let can_solve = n >= humanoidpano::calib::pairs::MIN_PAIRS;
            if ui
                .add_enabled(can_solve, egui::Button::new(format!("solve from {n} pairs")))
                .on_hover_text("RANSAC + Huber on the angular error; needs 3 pairs or more")
                .clicked()
            {
                self.solve_pairs(frame.pano_size);
            }
            if ui.add_enabled(n > 0, egui::Button::new("clear pairs")).clicked() {
                self.session.pairs.clear();
                self.session.solve = None;
            }
            match &self.session.solve {
                Some(Ok(s)) => {
                    ui.label(format!(
                        "solved: {} / {} inliers, rms {:.3}°",
                        s.inliers, s.pairs, s.rms_inlier_deg
                    ));
                }
                Some(Err(e)) => {
                    ui.colored_label(Color32::LIGHT_RED, e);
                }
                None => {}
            }
        });
        let d = self.drawables_for(frame, current).clone();
        let settings = self.settings.clone();
        let texture = ctx.textures.pano(ui.ctx(), frame);
        let total = (ui.available_height() - 20.0).max(120.0);
        let table_height = (22.0 * (d.pairs.len() as f32 + 1.0)).min(total * 0.3);
        let pano_height = (total - table_height) * 0.55;
        let (response, mapping, painter) =
            image_view(ui, pano_height, d.pano_size, &mut self.view, texture.as_ref());
        paint_dots(&painter, &mapping, &d.dots, settings.point_size.min(2.0));
        for (k, p) in d.pairs.iter().enumerate() {
            let picked = mapping.to_screen(p.pair.u as f32, p.pair.v as f32);
            let projected = mapping.to_screen(p.projected_uv.0, p.projected_uv.1);
            let colour =
                if p.residual.inlier { Color32::LIGHT_GREEN } else { Color32::from_rgb(255, 90, 90) };
            if (picked - projected).length() < mapping.size.x * mapping.scale / 2.0 {
                painter.line_segment([picked, projected], Stroke::new(1.5, colour));
            }
            painter.circle_stroke(picked, 5.0, Stroke::new(2.0, colour));
            painter.text(
                picked + vec2(6.0, -6.0),
                egui::Align2::LEFT_BOTTOM,
                format!("{}", k + 1),
                egui::FontId::proportional(12.0),
                colour,
            );
        }
        if let Some((u, v)) = self.session.pending_pixel {
            painter.circle_stroke(
                mapping.to_screen(u as f32, v as f32),
                6.0,
                Stroke::new(2.0, Color32::YELLOW),
            );
        }
        if response.clicked()
            && let Some(pos) = response.interact_pointer_pos()
        {
            let (u, v) = mapping.to_pano(pos);
            self.session.pending_pixel = Some((u as f64, v as f64));
            self.complete_pair();
        }
        // The LiDAR intensity panorama beside it (below: the window is wider than tall).
        let stamp = frame.frame.stamp_ns;
        if !matches!(&self.session.lidar, Some((s, _)) if *s == stamp) {
            self.session.lidar = Some((stamp, prepare_lidar_panorama(frame, BACKGROUND_WIDTH * 2)));
        }
        let mut picked_point = None;
        match &self.session.lidar {
            Some((_, Ok(lidar))) => {
                let image = lidar.image.clone();
                let lidar_texture = ctx.textures.get_or_upload(
                    ui.ctx(),
                    "calib_lidar",
                    stamp,
                    egui::TextureOptions::NEAREST,
                    || image,
                );
                let shown = lidar.shown_size();
                let lidar_height = total - table_height - pano_height - 8.0;
                let (response, mapping, painter) =
                    image_view(ui, lidar_height, shown, &mut self.lidar_view, Some(&lidar_texture));
                let eq = lidar.equirect();
                let at = |p: DVec3| {
                    let (u, v) = eq.direction_to_pixel(p);
                    mapping.to_screen(u as f32, v as f32 - lidar.row0 as f32)
                };
                for (k, p) in d.pairs.iter().enumerate() {
                    let c = at(p.pair.point_in_lidar);
                    painter.circle_stroke(c, 5.0, Stroke::new(2.0, Color32::WHITE));
                    painter.text(
                        c + vec2(6.0, -6.0),
                        egui::Align2::LEFT_BOTTOM,
                        format!("{}", k + 1),
                        egui::FontId::proportional(12.0),
                        Color32::WHITE,
                    );
                }
                if let Some(p) = self.session.pending_point {
                    painter.circle_stroke(at(p), 6.0, Stroke::new(2.0, Color32::YELLOW));
                }
                if response.clicked()
                    && let Some(pos) = response.interact_pointer_pos()
                {
                    let (u, v) = mapping.to_pano(pos);
                    let picked = lidar.pano.pick(u as f64, v as f64 + lidar.row0 as f64, 4);
                    picked_point = picked
                        .and_then(|k| frame.frame.scan.as_ref()?.points.get(k))
                        .map(|p| p.position.as_dvec3());
                }
            }
            Some((_, Err(reason))) => {
                ui.label(format!("LiDAR panorama: {reason}"));
            }
            None => {}
        }
        if let Some(point) = picked_point {
            self.session.pending_point = Some(point);
            self.complete_pair();
        }
        self.pair_table(ui, &d.pairs);
    }

    fn complete_pair(&mut self) {
        if let (Some((u, v)), Some(point_in_lidar)) = (self.session.pending_pixel, self.session.pending_point)
        {
            self.session.pairs.push(PointPair { u, v, point_in_lidar });
            self.session.pending_pixel = None;
            self.session.pending_point = None;
        }
    }

    fn solve_pairs(&mut self, pano_size: [u32; 2]) {
        let Some(editor) = &mut self.session.editor else { return };
        let equirect = Equirect::new(pano_size[0], pano_size[1]);
        let options = PairSolveOptions { inlier_threshold_deg: PAIR_INLIER_DEG, ..Default::default() };
        let current = editor.current();
        self.session.solve =
            Some(match solve_pairs(&self.session.pairs, equirect, Some(&current), &options) {
                Ok(solution) => {
                    editor.set(solution.pano_from_lidar);
                    Ok(SolveSummary {
                        inliers: solution.inliers,
                        pairs: solution.residuals.len(),
                        rms_inlier_deg: solution.rms_inlier_deg,
                    })
                }
                Err(err) => Err(err.to_string()),
            });
    }

    fn pair_table(&mut self, ui: &mut Ui, pairs: &[PairDrawable]) {
        if pairs.is_empty() {
            return;
        }
        let mut remove = None;
        egui::ScrollArea::vertical().id_salt("calib_pair_table").max_height(ui.available_height()).show(
            ui,
            |ui| {
                egui::Grid::new("calib_pairs").striped(true).show(ui, |ui| {
                    for header in ["#", "pixel", "LiDAR point (m)", "residual", "", ""] {
                        ui.strong(header);
                    }
                    ui.end_row();
                    for (k, p) in pairs.iter().enumerate() {
                        ui.label(format!("{}", k + 1));
                        ui.label(format!("({:.1}, {:.1})", p.pair.u, p.pair.v));
                        let q = p.pair.point_in_lidar;
                        ui.label(format!("({:.2}, {:.2}, {:.2})", q.x, q.y, q.z));
                        ui.label(format!("{:.1} px  {:.3}°", p.residual.pixels, p.residual.angle_deg));
                        if p.residual.inlier {
                            ui.colored_label(Color32::LIGHT_GREEN, "inlier");
                        } else {
                            ui.colored_label(Color32::from_rgb(255, 90, 90), "outlier");
                        }
                        if ui.small_button("remove").clicked() {
                            remove = Some(k);
                        }
                        ui.end_row();
                    }
                });
            },
        );
        if let Some(k) = remove {
            self.session.pairs.remove(k);
        }
    }

    fn refine_tab(&mut self, ui: &mut Ui) {
        let Some(current) = self.pano_from_lidar() else {
            ui.label("no pano_from_lidar in this recording's tf tree: nothing to refine from");
            return;
        };
        let state = self.session.refine.as_ref().map(|s| s.snapshot());
        let running = state.as_ref().is_some_and(|s| s.finished.is_none());
        ui.horizontal_wrapped(|ui| {
            let s = &mut self.settings;
            ui.add_enabled(!running, egui::Slider::new(&mut s.refine_frames, 1..=50).text("frames"));
            egui::ComboBox::new("calib_refine_width", "finest width")
                .selected_text(format!("{} px", s.refine_width))
                .show_ui(ui, |ui| {
                    for w in [512, 1024, 2048, 4096] {
                        ui.selectable_value(&mut s.refine_width, w, format!("{w} px"));
                    }
                });
            ui.checkbox(&mut s.refine_translation, "translation too");
            if running {
                if ui.button("cancel").clicked()
                    && let Some(status) = &self.session.refine
                {
                    status.cancel();
                }
            } else if ui
                .button("refine from the current extrinsic")
                .on_hover_text("NID of image grey vs LiDAR intensity over the frames, hidden points culled, coarse to fine")
                .clicked()
            {
                let status = JobStatus::new();
                self.session.outbox.push(Job::CalibRefine {
                    init: current,
                    frames: s.refine_frames.max(1),
                    max_width: s.refine_width,
                    translation: s.refine_translation,
                    status: status.clone(),
                });
                self.session.refine = Some(status);
                self.session.refine_applied = false;
            }
        });
        let Some(state) = state else {
            ui.label(
                "the refinement runs in the background; the result replaces the current extrinsic (undoable)",
            );
            return;
        };
        progress_line(ui, &state);
        if let Some(report) = &state.value {
            if let (Some(a), Some(b)) = (report.initial_nid, report.final_nid) {
                let moved = report.best.map(|best| error_deg_m(&best, &current));
                ui.label(format!(
                    "NID {a:.4} -> {b:.4} on {} frames, {} evaluations in {:.1} s{}",
                    report.frames_used,
                    report.evaluations,
                    report.seconds,
                    if self.session.refine_applied {
                        "; applied (undo restores the previous value)"
                    } else {
                        ""
                    }
                ));
                if let Some((deg, m)) = moved
                    && !self.session.refine_applied
                {
                    ui.label(format!("{deg:.3}° / {:.2} cm from the current extrinsic", m * 100.0));
                }
            }
            cost_plot(ui, report);
        }
    }

    fn drift_tab(&mut self, ui: &mut Ui, ctx: &mut ViewerContext<'_>) {
        let Some(current) = self.pano_from_lidar() else {
            ui.label("no pano_from_lidar in this recording's tf tree");
            return;
        };
        let state = self.session.drift.as_ref().map(|s| s.snapshot());
        let running = state.as_ref().is_some_and(|s| s.finished.is_none());
        ui.horizontal_wrapped(|ui| {
            let s = &mut self.settings;
            ui.add_enabled(
                !running,
                egui::Slider::new(&mut s.drift_frames, 2..=1000).logarithmic(true).text("frames"),
            );
            ui.checkbox(&mut s.drift_track, "track each frame's rotation")
                .on_hover_text("per frame, the rotation that aligns it best: drift in degrees (slower)");
            if running {
                if ui.button("cancel").clicked()
                    && let Some(status) = &self.session.drift
                {
                    status.cancel();
                }
            } else if ui.button("score the run at the current extrinsic").clicked() {
                let status = JobStatus::new();
                self.session.outbox.push(Job::CalibDrift {
                    pano_from_lidar: current,
                    frames: s.drift_frames.max(2),
                    track: s.drift_track,
                    status: status.clone(),
                });
                self.session.drift = Some(status);
            }
        });
        let Some(state) = state else {
            ui.label(
                "the per-frame alignment score over the whole run: joint-induced drift shows as a trend",
            );
            return;
        };
        progress_line(ui, &state);
        let Some(points) = state.value.as_ref().filter(|p| !p.is_empty()) else { return };
        let timeline = &mut *ctx.timeline;
        let current_s = timeline.seconds_of(timeline.current);
        let nid: Vec<[f64; 2]> = points.iter().map(|p| [timeline.seconds_of(p.index), p.score.nid]).collect();
        let offsets: Vec<[f64; 2]> = points
            .iter()
            .filter_map(|p| Some([timeline.seconds_of(p.index), p.score.rotation_offset_deg?]))
            .collect();
        let height = if offsets.is_empty() { 160.0 } else { 110.0 };
        let response = Plot::new("calib_drift_nid")
            .height(height)
            .allow_scroll(false)
            .x_axis_label("s")
            .y_axis_label("NID")
            .show(ui, |plot| {
                plot.line(Line::new("NID per frame", PlotPoints::from(nid)));
                plot.vline(VLine::new("current", current_s));
            });
        let mut clicked = clicked_plot_x(&response);
        if !offsets.is_empty() {
            let response = Plot::new("calib_drift_rotation")
                .height(height)
                .allow_scroll(false)
                .include_y(0.0)
                .x_axis_label("s")
                .y_axis_label("°")
                .show(ui, |plot| {
                    plot.line(Line::new("best rotation offset (deg)", PlotPoints::from(offsets)));
                    plot.vline(VLine::new("current", current_s));
                });
            clicked = clicked_plot_x(&response).or(clicked);
        }
        if let Some(seconds) = clicked
            && let Some(index) = timeline.index_at_seconds(seconds)
        {
            timeline.seek(index);
        }
    }

    fn export_tab(&mut self, ui: &mut Ui, frame: &ViewFrame) {
        let Some(current) = self.pano_from_lidar() else {
            ui.label("no pano_from_lidar in this recording's tf tree");
            return;
        };
        let extrinsic = extrinsic_of(frame, current);
        let extra = serde_json::json!({ "method": "hpano viewer calibration plugin" });
        let texts = [
            ("JSON (ours + koide3 T_lidar_camera)", export::to_json(&extrinsic, Some(&extra)), ".calib.json"),
            ("URDF joint", export::to_urdf_joint(&extrinsic), ".calib.urdf"),
            ("static_transform_publisher", export::to_static_transform_publisher(&extrinsic), ".calib.sh"),
        ];
        let busy = self.session.save.as_ref().is_some_and(|s| !s.is_finished());
        egui::ScrollArea::vertical().id_salt("calib_export").show(ui, |ui| {
            for (title, text, suffix) in &texts {
                ui.horizontal(|ui| {
                    ui.strong(*title);
                    if ui.small_button("copy").clicked() {
                        ui.ctx().copy_text(text.clone());
                    }
                    if ui.add_enabled(!busy, egui::Button::new(format!("save <recording>{suffix}")).small()).clicked() {
                        let status = JobStatus::new();
                        self.session.outbox.push(Job::SaveText { suffix: (*suffix).into(), text: text.clone(), status: status.clone() });
                        self.session.save = Some(status);
                    }
                });
                let rows = text.lines().count().clamp(1, 8);
                ui.add(egui::TextEdit::multiline(&mut text.as_str()).code_editor().desired_rows(rows).desired_width(f32::INFINITY));
            }
            ui.horizontal(|ui| {
                if ui
                    .add_enabled(!busy, egui::Button::new("write corrected MCAP copy"))
                    .on_hover_text("<recording>.calibrated.mcap with this extrinsic on /tf_static; the recording is not modified")
                    .clicked()
                {
                    let status = JobStatus::new();
                    self.session.outbox.push(Job::CorrectedCopy {
                        pano_frame: extrinsic.parent_frame.clone(),
                        lidar_frame: extrinsic.child_frame.clone(),
                        pano_from_lidar: current,
                        document: texts[0].1.clone(),
                        status: status.clone(),
                    });
                    self.session.save = Some(status);
                }
                if let Some(status) = &self.session.save {
                    let state = status.snapshot();
                    match &state.finished {
                        None => {
                            ui.spinner();
                            ui.label(&state.message);
                        }
                        Some(Ok(())) => {
                            ui.label(format!("written: {}", state.value.as_deref().unwrap_or("")));
                        }
                        Some(Err(e)) => {
                            ui.colored_label(Color32::LIGHT_RED, e);
                        }
                    }
                }
            });
            ui.separator();
            ui.strong("import: paste our JSON, koide3's calib.json, a URDF joint or a static_transform_publisher command");
            ui.add(egui::TextEdit::multiline(&mut self.session.import_text).code_editor().desired_rows(3).desired_width(f32::INFINITY));
            ui.horizontal(|ui| {
                if ui.add_enabled(!self.session.import_text.trim().is_empty(), egui::Button::new("import")).clicked() {
                    self.session.import_outcome = Some(match import(&self.session.import_text) {
                        Ok(e) => {
                            if let Some(editor) = &mut self.session.editor {
                                editor.set(e.parent_from_child);
                            }
                            Ok(format!("imported {}_from_{} (undoable)", e.parent_frame, e.child_frame))
                        }
                        Err(err) => Err(err),
                    });
                }
                match &self.session.import_outcome {
                    Some(Ok(line)) => {
                        ui.label(line);
                    }
                    Some(Err(e)) => {
                        ui.colored_label(Color32::LIGHT_RED, e);
                    }
                    None => {}
                }
            });
        });
    }
}

/// The extrinsic with the frame's names (`pano` / `livox_frame` where the recording has none).
pub fn extrinsic_of(frame: &ViewFrame, pano_from_lidar: Isometry3) -> Extrinsic {
    let mut e = Extrinsic::pano_from_lidar(pano_from_lidar);
    if !frame.frame.pano_frame_id.is_empty() {
        e.parent_frame = frame.frame.pano_frame_id.clone();
    }
    if let Some(scan) = frame.frame.scan.as_ref().filter(|s| !s.frame_id.is_empty()) {
        e.child_frame = scan.frame_id.clone();
    }
    e
}

/// Reads any of the export forms back.
pub fn import(text: &str) -> Result<Extrinsic, String> {
    let text = text.trim();
    let parsed = if text.starts_with('{') {
        export::from_json(text)
    } else if text.contains("<joint") {
        export::from_urdf_joint(text)
    } else {
        export::from_static_transform_publisher(text)
    };
    parsed.map_err(|e| e.to_string())
}

fn progress_line<T>(ui: &mut Ui, state: &JobState<T>) {
    ui.horizontal(|ui| match &state.finished {
        None => {
            ui.add(egui::ProgressBar::new(state.fraction).desired_width(220.0).show_percentage());
            ui.label(&state.message);
        }
        Some(Ok(())) => {
            ui.label(format!("done: {}", state.message));
        }
        Some(Err(reason)) => {
            ui.colored_label(Color32::LIGHT_RED, reason);
        }
    });
}

fn cost_plot(ui: &mut Ui, report: &RefineReport) {
    let mut lines: Vec<((usize, usize), Vec<[f64; 2]>)> = Vec::new();
    for p in &report.curve {
        match lines.last_mut() {
            Some((key, points)) if *key == (p.pass, p.level) => {
                points.push([p.evaluation as f64, p.best_cost])
            }
            _ => lines.push(((p.pass, p.level), vec![[p.evaluation as f64, p.best_cost]])),
        }
    }
    Plot::new("calib_cost_curve")
        .height(ui.available_height().clamp(80.0, 220.0))
        .legend(Legend::default())
        .allow_scroll(false)
        .x_axis_label("evaluation")
        .y_axis_label("best cost (NID)")
        .show(ui, |plot| {
            for ((pass, level), points) in lines {
                plot.line(Line::new(
                    format!("pass {} level {}", pass + 1, level + 1),
                    PlotPoints::from(points),
                ));
            }
        });
}

fn background_texture(
    ui: &Ui,
    ctx: &mut ViewerContext<'_>,
    frame: &ViewFrame,
    mode: OverlayMode,
) -> Option<TextureHandle> {
    let name = match mode {
        OverlayMode::Range => return ctx.textures.pano(ui.ctx(), frame),
        OverlayMode::Edges => "calib_edges",
        OverlayMode::Intensity => "calib_grey",
    };
    frame.pano_image.as_ref()?;
    let made =
        || Arc::new(background(frame, mode).unwrap_or_else(|| ColorImage::new([1, 1], vec![Color32::BLACK])));
    Some(ctx.textures.get_or_upload(ui.ctx(), name, frame.frame.stamp_ns, egui::TextureOptions::LINEAR, made))
}

/// An equirect image `size` px shown with zoom (scroll) and pan (drag, columns wrap); double-click resets.
fn image_view(
    ui: &mut Ui,
    height: f32,
    size: [u32; 2],
    view: &mut PanoView,
    texture: Option<&TextureHandle>,
) -> (egui::Response, PanoMapping, egui::Painter) {
    let aspect = size[0].max(1) as f32 / size[1].max(1) as f32;
    let width = ui.available_width().min(height.max(24.0) * aspect).max(32.0);
    let (rect, response) = ui.allocate_exact_size(vec2(width, height.max(24.0)), Sense::click_and_drag());
    let response = response.on_hover_cursor(egui::CursorIcon::Crosshair);
    if response.hovered() {
        let (scroll, zoom_delta) = ui.input(|i| (i.smooth_scroll_delta.y, i.zoom_delta()));
        let factor = zoom_delta * (scroll / 200.0).exp();
        if factor != 1.0
            && let Some(pointer) = response.hover_pos()
        {
            let before = PanoMapping::new(rect, size, view);
            let anchor = before.centre_px + (pointer - rect.center()) / before.scale;
            view.zoom = (view.zoom * factor).clamp(1.0, 64.0);
            let after = PanoMapping::new(rect, size, view);
            let centre = anchor - (pointer - rect.center()) / after.scale;
            view.centre = [centre.x / after.size.x, centre.y / after.size.y];
        }
    }
    if response.dragged() {
        let m = PanoMapping::new(rect, size, view);
        let delta = response.drag_delta() / m.scale;
        view.centre[0] = (view.centre[0] - delta.x / m.size.x).rem_euclid(1.0);
        view.centre[1] = (view.centre[1] - delta.y / m.size.y).clamp(0.0, 1.0);
    }
    if response.double_clicked() {
        *view = PanoView::default();
    }
    let mapping = PanoMapping::new(rect, size, view);
    let painter = ui.painter_at(rect);
    painter.rect_filled(rect, 0.0, Color32::from_gray(20));
    for k in mapping.copies() {
        let offset = k as f32 * mapping.size.x;
        let image_rect = Rect::from_two_pos(
            mapping.to_screen(offset, 0.0),
            mapping.to_screen(offset + mapping.size.x, mapping.size.y),
        );
        match texture {
            Some(t) => {
                painter.image(
                    t.id(),
                    image_rect,
                    Rect::from_min_max(pos2(0.0, 0.0), pos2(1.0, 1.0)),
                    Color32::WHITE,
                );
            }
            None => {
                painter.rect_filled(image_rect, 0.0, Color32::from_gray(40));
            }
        }
    }
    (response, mapping, painter)
}

fn paint_dots(painter: &egui::Painter, mapping: &PanoMapping, dots: &[OverlayDot], size: f32) {
    let mut mesh = Mesh::default();
    let half = size / 2.0;
    let clip = painter.clip_rect().expand(half);
    for k in mapping.copies() {
        let offset = k as f32 * mapping.size.x;
        for d in dots {
            let c = mapping.to_screen(d.u + offset, d.v);
            if clip.contains(c) {
                mesh.add_colored_rect(Rect::from_center_size(c, Vec2::splat(size)), d.color);
            }
        }
    }
    painter.add(mesh);
}

impl ViewerPlugin for CalibPlugin {
    fn id(&self) -> &'static str {
        "calib"
    }

    fn name(&self) -> &'static str {
        "Calibration"
    }

    serde_settings!();

    fn ui(&mut self, ui: &mut Ui, ctx: &mut ViewerContext<'_>) {
        self.sync_editor(ctx);
        self.poll_jobs(ui);
        self.keyboard(ui);
        self.header(ui);
        let Some(frame) = ctx.frame else {
            ui.label("no frame loaded");
            return;
        };
        match self.tab {
            Tab::Manual => self.manual_tab(ui, ctx, frame),
            Tab::Pairs => self.pairs_tab(ui, ctx, frame),
            Tab::Refine => self.refine_tab(ui),
            Tab::Drift => self.drift_tab(ui, ctx),
            Tab::Export => self.export_tab(ui, frame),
        }
    }

    fn take_jobs(&mut self) -> Vec<Job> {
        std::mem::take(&mut self.session.outbox)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::panorama::tests::frame_with;

    fn ring() -> Vec<[f32; 3]> {
        // A ring of points around the LiDAR at 4 m, with a near box ahead making a depth edge.
        let mut points: Vec<[f32; 3]> = (0..720)
            .map(|k| {
                let a = k as f32 * std::f32::consts::TAU / 720.0;
                [4.0 * a.cos(), 4.0 * a.sin(), 0.2]
            })
            .collect();
        points.extend((0..40).map(|k| [1.5, -0.2 + 0.01 * k as f32, 0.2]));
        points
    }

    #[test]
    fn a_yaw_nudge_moves_every_drawn_point_sideways() {
        let frame = frame_with(&ring(), Some(Isometry3::IDENTITY));
        let settings = CalibSettings { show_hidden: true, ..Default::default() };
        let before = prepare(&frame, &settings, &Isometry3::IDENTITY, &[]);
        let mut editor = ManualEditor::new(Isometry3::IDENTITY);
        let steps = StepSizes { coarse_deg: 5.625, ..Default::default() };
        editor.nudge(Axis::Yaw, 1.0, true, &steps);
        let after = prepare(&frame, &settings, &editor.current(), &[]);
        assert_eq!(before.dots.len(), after.dots.len());
        assert_eq!(before.scan_points, 760);
        // 64 px = 360 deg: 5.625 deg of yaw is 1 px to the left.
        for (a, b) in before.dots.iter().zip(&after.dots) {
            let du = (b.u - a.u + 32.0).rem_euclid(64.0) - 32.0;
            assert!((du + 1.0).abs() < 1e-3 && (b.v - a.v).abs() < 1e-3, "{a:?} -> {b:?}");
        }
    }

    #[test]
    fn overlay_modes_colour_cull_and_explain() {
        let frame = frame_with(&ring(), Some(Isometry3::IDENTITY));
        let range = prepare(&frame, &CalibSettings::default(), &Isometry3::IDENTITY, &[]);
        assert!(range.hidden > 0, "the ring behind the near box is hidden");
        assert_eq!(range.dots.len(), range.scan_points - range.hidden);
        assert!(range.depth_edges > 0);
        let shown = prepare(
            &frame,
            &CalibSettings { show_hidden: true, ..Default::default() },
            &Isometry3::IDENTITY,
            &[],
        );
        assert_eq!(shown.dots.len(), shown.scan_points);
        let edges = prepare(
            &frame,
            &CalibSettings { overlay: OverlayMode::Edges, ..Default::default() },
            &Isometry3::IDENTITY,
            &[],
        );
        assert_eq!(edges.dots.len(), edges.depth_edges, "edge mode draws the depth-edge points only");
        let intensity = prepare(
            &frame,
            &CalibSettings { overlay: OverlayMode::Intensity, ..Default::default() },
            &Isometry3::IDENTITY,
            &[],
        );
        assert_ne!(intensity.dots.first().map(|d| d.color), intensity.dots.last().map(|d| d.color));
        let no_scan = {
            let mut f = frame.clone();
            f.frame.scan = None;
            prepare(&f, &CalibSettings::default(), &Isometry3::IDENTITY, &[])
        };
        assert!(no_scan.dots.is_empty() && no_scan.note.as_deref().unwrap().contains("scan"));
        // A flat grey image carries no information: NID is 1 whatever the extrinsic.
        let terms = range.terms.expect("a frame with an image and a scan is scored");
        assert!(terms.nid > 0.99 && terms.points > 0, "{terms:?}");
    }

    #[test]
    fn pair_residuals_follow_the_extrinsic() {
        let frame = frame_with(&ring(), Some(Isometry3::IDENTITY));
        let eq = Equirect::new(64, 32);
        let truth = Isometry3::from_yaw_pitch_roll(0.1, 0.02, -0.03, DVec3::new(0.0, 0.0, -0.1));
        let pairs: Vec<PointPair> = [[3.0, 1.0, 0.5], [-2.0, 2.0, 0.2], [1.0, -3.0, -0.4], [0.5, 0.5, 2.0]]
            .iter()
            .map(|&p| {
                let point_in_lidar = DVec3::from_array(p);
                let (u, v) = eq.direction_to_pixel(truth.transform_point(point_in_lidar));
                PointPair { u, v, point_in_lidar }
            })
            .collect();
        let at_truth = prepare(&frame, &CalibSettings::default(), &truth, &pairs);
        assert_eq!(at_truth.pairs.len(), 4);
        for p in &at_truth.pairs {
            assert!(p.residual.angle_deg < 1e-6 && p.residual.inlier, "{p:?}");
            assert!((p.projected_uv.0 as f64 - p.pair.u).abs() < 1e-3);
        }
        let off = prepare(&frame, &CalibSettings::default(), &Isometry3::IDENTITY, &pairs);
        assert!(off.pairs.iter().all(|p| p.residual.angle_deg > 1.0 && !p.residual.inlier));
    }

    #[test]
    fn lidar_panorama_is_cropped_to_the_scan_and_picks_points() {
        let frame = frame_with(&ring(), Some(Isometry3::IDENTITY));
        let lidar = prepare_lidar_panorama(&frame, 256).unwrap();
        let [w, h] = lidar.shown_size();
        assert_eq!(w, 256);
        assert!(h < 20, "a flat ring fills a few rows of 128, got {h}");
        // The point straight ahead on the near box: the pick returns one of the box's points.
        let (u, v) = lidar.equirect().direction_to_pixel(DVec3::new(1.5, 0.0, 0.2));
        let k = lidar.pano.pick(u, v, 2).unwrap();
        assert!(k >= 720, "the near box hides the ring behind it, got point {k}");
        let mut empty = frame.clone();
        empty.frame.scan = None;
        assert!(prepare_lidar_panorama(&empty, 256).is_err());
    }

    #[test]
    fn keys_map_to_nudges() {
        assert_eq!(key_nudge(Key::L, Modifiers::NONE), Some((Axis::Yaw, -1.0, false)));
        assert_eq!(key_nudge(Key::J, Modifiers::SHIFT), Some((Axis::Yaw, 1.0, true)));
        assert_eq!(key_nudge(Key::I, Modifiers::NONE), Some((Axis::Pitch, -1.0, false)));
        assert_eq!(key_nudge(Key::I, Modifiers::ALT), Some((Axis::Z, 1.0, false)));
        assert_eq!(key_nudge(Key::O, Modifiers::ALT), Some((Axis::X, 1.0, false)));
        assert_eq!(key_nudge(Key::Z, Modifiers::NONE), None);
        assert_eq!(key_nudge(Key::J, Modifiers::COMMAND), None);
        // I moves the overlay up.
        let eq = Equirect::new(360, 180);
        let mut editor = ManualEditor::new(Isometry3::IDENTITY);
        let (axis, steps, coarse) = key_nudge(Key::I, Modifiers::NONE).unwrap();
        editor.nudge(axis, steps, coarse, &StepSizes::default());
        let (_, v) = eq.direction_to_pixel(editor.current().transform_point(DVec3::new(5.0, 0.0, 0.0)));
        assert!(v < 90.0, "{v}");
    }

    #[test]
    fn grey_and_backgrounds_and_import() {
        let frame = frame_with(&ring(), Some(Isometry3::IDENTITY));
        let grey = grey_image(frame.pano_image.as_deref().unwrap(), 16).unwrap();
        assert_eq!((grey.width, grey.height), (16, 8));
        assert!(grey.data.iter().all(|&x| (x - 100.0 / 255.0).abs() < 1e-4));
        assert!(background(&frame, OverlayMode::Range).is_none());
        let edges = background(&frame, OverlayMode::Edges).unwrap();
        assert_eq!(edges.size, [64, 32]);
        let e = extrinsic_of(&frame, Isometry3::from_translation(DVec3::new(0.1, 0.0, -0.2)));
        assert_eq!((e.parent_frame.as_str(), e.child_frame.as_str()), ("pano", "livox_frame"));
        for text in
            [export::to_json(&e, None), export::to_urdf_joint(&e), export::to_static_transform_publisher(&e)]
        {
            let back = import(&text).unwrap();
            assert!(
                back.parent_from_child.translation.distance(e.parent_from_child.translation) < 1e-9,
                "{text}"
            );
        }
        assert!(import("not a calibration").is_err());
    }
}
