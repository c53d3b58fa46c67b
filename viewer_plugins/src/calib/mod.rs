//! Camera-LiDAR calibration view: the plugin, its settings and the extrinsic being edited, with one module
//! per tab; the math is `humanoidpano::calib`'s, heavy runs are app jobs. No files, no threads.

mod drift;
mod export;
mod lidar;
mod manual;
mod overlay;
mod pairs;
mod refine;
mod widgets;

use egui::Ui;
use humanoidpano::Isometry3;
use humanoidpano::calib::error_deg_m;
use humanoidpano::calib::manual::{ManualEditor, StepSizes};
use humanoidpano::calib::pairs::PointPair;
use serde::{Deserialize, Serialize};

pub use export::{extrinsic_of, import, import_time_offset_ms};
pub use lidar::{LidarPanorama, LidarPanoramaError, prepare_lidar_panorama};
pub use manual::{Nudge, key_nudge};
pub use overlay::{
    BACKGROUND_WIDTH, CalibDrawables, LIVE_SCORE_WIDTH, OverlayDot, OverlayMode, PAIR_INLIER_DEG,
    PairDrawable, background, drawn_points, frame_terms, grey_image, prepare, scan_at_camera_time,
};

use crate::context::ViewerContext;
use crate::jobs::Job;
use crate::pano_view::PanoView;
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

/// The view's settings.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct CalibSettings {
    pub overlay: OverlayMode,
    /// Square side, screen points.
    pub point_size: f32,
    pub opacity: f32,
    /// Colour scale end of the range mode without `auto_range`, metres (the scale starts at 0).
    pub max_range_m: f32,
    /// Range mode: colour scale from the 2nd to the 98th percentile of the drawn points' ranges.
    pub auto_range: bool,
    /// Draw the points the camera cannot see (culled by the cost) too, dimmed.
    pub show_hidden: bool,
    /// Draw (and score) the scan as the camera saw it: de-skewed to the panorama stamp and moved with the
    /// odometry by the time offset (and the rolling-shutter rows); off: as recorded.
    pub time_correction: bool,
    pub steps: StepSizes,
    /// Frames of the automatic refinement, spread evenly over the recording.
    pub refine_frames: usize,
    /// Finest working width of the refinement, pixels.
    pub refine_width: u32,
    pub refine_translation: bool,
    /// Estimate the camera's time offset too (from 0; rolling-shutter aware when the recording says).
    pub refine_time_offset: bool,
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
            auto_range: true,
            show_hidden: false,
            time_correction: true,
            steps: StepSizes::default(),
            refine_frames: 10,
            refine_width: 1024,
            refine_translation: true,
            refine_time_offset: true,
            drift_frames: 100,
            drift_track: false,
        }
    }
}

/// What the drawables were prepared for: frame stamp, settings, extrinsic, time offset (its bits) and
/// pairs.
type CacheKey = (u64, CalibSettings, Isometry3, u64, Vec<PointPair>);

/// What the view holds between UI frames (none of it persisted): the editor all tabs share, and each
/// tab's own state.
#[derive(Debug, Default)]
struct Session {
    /// The recording the editor belongs to (its display name and frame count).
    recording: Option<(String, usize)>,
    editor: Option<ManualEditor>,
    /// The camera time offset being edited (stamp minus true mid-exposure), seconds: set by the slider, a
    /// refinement that estimated it or an imported calibration; 0 when the recording changes.
    time_offset_s: f64,
    /// Jobs asked for since the app last took them.
    outbox: Vec<Job>,
    /// The overlay of the manual and point-pairs tabs.
    cache: Option<(CacheKey, CalibDrawables)>,
    manual: manual::ManualState,
    pairs: pairs::PairsState,
    refine: refine::RefineState,
    drift: drift::DriftState,
    export: export::ExportState,
}

/// Largest time offset the slider reaches, ms (USB video latency is tens of ms).
pub const MAX_TIME_OFFSET_MS: f64 = 200.0;

/// The time-offset slider and the overlay's time-correction toggle.
fn time_offset_row(ui: &mut Ui, time_offset_s: &mut f64, time_correction: &mut bool) {
    ui.horizontal_wrapped(|ui| {
        let mut ms = *time_offset_s * 1e3;
        let slider = egui::Slider::new(&mut ms, -MAX_TIME_OFFSET_MS..=MAX_TIME_OFFSET_MS)
            .text("time offset")
            .suffix(" ms")
            .fixed_decimals(1)
            .clamping(egui::SliderClamping::Never);
        if ui
            .add(slider)
            .on_hover_text(
                "camera stamp minus the true mid-exposure time: the overlay moves the points with the \
                 odometry to when the camera saw them; exported with the extrinsic",
            )
            .changed()
            && ms.is_finite()
        {
            *time_offset_s = ms * 1e-3;
        }
        ui.checkbox(time_correction, "time correction").on_hover_text(
            "draw and score the scan as the camera saw it (de-skewed, moved by the time offset and the \
             rolling-shutter rows); off: the scan as recorded",
        );
    });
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

    /// The camera time offset being edited, seconds (stamp minus true mid-exposure).
    pub fn time_offset_s(&self) -> f64 {
        self.session.time_offset_s
    }

    /// The drawables of the last paint.
    pub fn drawables(&self) -> Option<&CalibDrawables> {
        self.session.cache.as_ref().map(|(_, d)| d)
    }

    /// The picked point pairs.
    pub fn pairs(&self) -> &[PointPair] {
        &self.session.pairs.pairs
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
        let pairs = &self.session.pairs.pairs;
        let offset = self.session.time_offset_s;
        let key =
            (frame.frame.stamp_ns, self.settings.clone(), pano_from_lidar, offset.to_bits(), pairs.clone());
        if self.session.cache.as_ref().is_none_or(|(k, _)| *k != key) {
            let d = prepare(frame, &self.settings, &pano_from_lidar, offset, pairs);
            self.session.cache = Some((key, d));
        }
        &self.session.cache.as_ref().expect("filled above").1
    }

    /// Repaints while a job runs; applies a finished refinement once (undoable).
    fn poll_jobs(&mut self, ui: &Ui) {
        let session = &mut self.session;
        let drift_running = session.drift.status.as_ref().is_some_and(|s| !s.is_finished());
        if session.refine.is_running() || drift_running || session.export.is_busy() {
            ui.ctx().request_repaint_after(std::time::Duration::from_millis(100));
        }
        session.refine.apply_finished(session.editor.as_mut(), &mut session.time_offset_s);
    }

    /// The tabs, undo / redo / reset, and the extrinsic being edited.
    fn header(&mut self, ui: &mut Ui) {
        let Self { tab, session, settings, .. } = self;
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
            if ui
                .button("reset")
                .on_hover_text("back to the recorded extrinsic (undoable) and a time offset of 0")
                .clicked()
            {
                editor.reset();
                session.time_offset_s = 0.0;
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
        time_offset_row(ui, &mut session.time_offset_s, &mut settings.time_correction);
    }

    /// Keyboard nudges and undo / redo while the pointer is over the view and no text field has focus.
    fn keyboard(&mut self, ui: &Ui) {
        if !ui.rect_contains_pointer(ui.max_rect()) || ui.ctx().egui_wants_keyboard_input() {
            return;
        }
        let Some(editor) = &mut self.session.editor else { return };
        manual::apply_keys(ui, editor, &self.settings.steps);
    }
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
pub(crate) mod tests {
    /// A ring of points around the LiDAR at 4 m, with a near box ahead making a depth edge.
    pub(crate) fn ring() -> Vec<[f32; 3]> {
        let mut points: Vec<[f32; 3]> = (0..720)
            .map(|k| {
                let a = k as f32 * std::f32::consts::TAU / 720.0;
                [4.0 * a.cos(), 4.0 * a.sin(), 0.2]
            })
            .collect();
        points.extend((0..40).map(|k| [1.5, -0.2 + 0.01 * k as f32, 0.2]));
        points
    }
}
