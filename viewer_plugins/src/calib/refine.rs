//! The automatic tab: asks the app for the NID refinement from the current extrinsic (a job), shows its
//! progress and cost curve, and applies the result once (undoable). Runs nothing itself.

use std::sync::Arc;

use egui::Ui;
use egui_plot::{Legend, Line, Plot, PlotPoints};
use humanoidpano::calib::confidence::Assessment;
use humanoidpano::calib::error_deg_m;
use humanoidpano::calib::manual::ManualEditor;
use pipeline::jobs::JobStatus;

use super::CalibPlugin;
use super::widgets::progress_line;
use crate::jobs::{Job, RefineReport};

/// What the automatic tab keeps between UI frames.
#[derive(Debug, Default)]
pub(super) struct RefineState {
    status: Option<Arc<JobStatus<RefineReport>>>,
    /// The finished result was applied to the editor.
    applied: bool,
}

impl RefineState {
    pub(super) fn is_running(&self) -> bool {
        self.status.as_ref().is_some_and(|s| !s.is_finished())
    }

    /// Applies a finished refinement once (the extrinsic undoable; the time offset when it was estimated).
    pub(super) fn apply_finished(&mut self, editor: Option<&mut ManualEditor>, time_offset_s: &mut f64) {
        let Some(status) = &self.status else { return };
        if self.applied {
            return;
        }
        let state = status.snapshot();
        if let (Some(Ok(())), Some(report)) = (&state.finished, state.value.as_ref())
            && let Some(best) = report.best
        {
            if let Some(editor) = editor {
                editor.set(best);
            }
            if let Some(offset) = report.time_offset_s.filter(|s| s.is_finite()) {
                *time_offset_s = offset;
            }
            self.applied = true;
        }
    }
}

/// The best cost per evaluation, one line per pass and pyramid level.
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

/// The verdict (coloured), the one-sigma uncertainties and the reasons for a weak verdict.
fn assessment_lines(ui: &mut Ui, a: &Assessment) {
    let (text, colour) = if a.trustworthy() {
        ("trustworthy", egui::Color32::from_rgb(80, 200, 120))
    } else {
        ("weak", egui::Color32::from_rgb(240, 160, 40))
    };
    ui.horizontal(|ui| {
        ui.label("verdict:");
        ui.colored_label(colour, text).on_hover_text(
            "1 sigma: the frames' scatter (leaving each out) and a 0.3 px resolution floor; weak when a \
             parameter is poorly constrained or a start turned about the vertical ends lower",
        );
    });
    let finite = |x: f64, scale: f64, unit: &str| {
        if x.is_finite() { format!("{:.3}{unit}", x * scale) } else { "unconstrained".to_owned() }
    };
    if let Some(u) = &a.uncertainty {
        let r = u.rotation_deg.map(|x| finite(x, 1.0, "°"));
        let mut line = format!("1σ rotation {} / {} / {}", r[0], r[1], r[2]);
        if let Some(t) = u.translation_m {
            let t = t.map(|x| finite(x, 100.0, " cm"));
            line += &format!(", translation {} / {} / {}", t[0], t[1], t[2]);
        }
        if let Some(s) = u.time_offset_s {
            line += &format!(", time offset {}", finite(s, 1e3, " ms"));
        }
        ui.label(line);
    }
    for reason in &a.reasons {
        ui.colored_label(colour, format!("• {reason}"));
    }
}

impl CalibPlugin {
    pub(super) fn refine_tab(&mut self, ui: &mut Ui) {
        let Some(current) = self.pano_from_lidar() else {
            ui.label("no pano_from_lidar in this recording's tf tree: nothing to refine from");
            return;
        };
        let state = self.session.refine.status.as_ref().map(|s| s.snapshot());
        let running = state.as_ref().is_some_and(|s| s.finished.is_none());
        self.refine_controls(ui, current, running);
        let Some(state) = state else {
            ui.label(
                "the refinement runs in the background; the result replaces the current extrinsic (undoable)",
            );
            return;
        };
        progress_line(ui, &state);
        let Some(report) = &state.value else { return };
        let applied = self.session.refine.applied;
        if let (Some(a), Some(b)) = (report.initial_nid, report.final_nid) {
            ui.label(format!(
                "NID {a:.4} -> {b:.4} on {} frames, {} evaluations in {:.1} s{}",
                report.frames_used,
                report.evaluations,
                report.seconds,
                if applied { "; applied (undo restores the previous value)" } else { "" }
            ));
            if let Some((deg, m)) = report.best.map(|best| error_deg_m(&best, &current))
                && !applied
            {
                ui.label(format!("{deg:.3}° / {:.2} cm from the current extrinsic", m * 100.0));
            }
        }
        if let Some(offset) = report.time_offset_s {
            ui.label(format!("camera time offset {:.2} ms (stamp minus true mid-exposure)", offset * 1e3));
        }
        if let Some(assessment) = &report.assessment {
            assessment_lines(ui, assessment);
        }
        cost_plot(ui, report);
    }

    /// Frames, finest width, translation, and the refine / cancel button.
    fn refine_controls(&mut self, ui: &mut Ui, current: humanoidpano::Isometry3, running: bool) {
        let Self { settings: s, session, .. } = self;
        ui.horizontal_wrapped(|ui| {
            ui.add_enabled(!running, egui::Slider::new(&mut s.refine_frames, 1..=50).text("frames"));
            egui::ComboBox::new("calib_refine_width", "finest width")
                .selected_text(format!("{} px", s.refine_width))
                .show_ui(ui, |ui| {
                    for w in [512, 1024, 2048, 4096] {
                        ui.selectable_value(&mut s.refine_width, w, format!("{w} px"));
                    }
                });
            ui.checkbox(&mut s.refine_translation, "translation too");
            ui.checkbox(&mut s.refine_time_offset, "time offset too").on_hover_text(
                "estimate the camera's time offset (stamp minus true mid-exposure) with the extrinsic, from \
                 the slider's; off: the slider's is kept",
            );
            if running {
                if ui.button("cancel").clicked()
                    && let Some(status) = &session.refine.status
                {
                    status.cancel();
                }
            } else if ui
                .button("refine from the current extrinsic")
                .on_hover_text(
                    "NID of image grey vs LiDAR intensity over the frames, hidden points culled, coarse to fine",
                )
                .clicked()
            {
                let status = JobStatus::new();
                session.outbox.push(Job::CalibRefine {
                    init: current,
                    init_time_offset_s: session.time_offset_s,
                    frames: s.refine_frames.max(1),
                    max_width: s.refine_width,
                    translation: s.refine_translation,
                    time_offset: s.refine_time_offset,
                    status: status.clone(),
                });
                session.refine = RefineState { status: Some(status), applied: false };
            }
        });
    }
}
