//! The manual tab: 6-DoF nudges of `pano_from_lidar` by buttons, drag values and keys, with the overlay
//! redrawn live and this frame's score beside the recorded one. Edits through the editor only.

use egui::{Key, Modifiers, Ui};
use humanoidpano::Isometry3;
use humanoidpano::calib::cost::CostTerms;
use humanoidpano::calib::manual::{Axis, ManualEditor, StepSizes};

use super::overlay::{DEPTH_EDGE_COLOUR, OverlayMode, drawn_points, frame_terms};
use super::widgets::{background_texture, image_view, paint_dots};
use super::{CalibPlugin, CalibSettings};
use crate::colormap::legend;
use crate::context::ViewerContext;
use crate::view_frame::ViewFrame;

/// What [`ManualState`]'s terms were computed for: stamp, recorded extrinsic, time correction and offset
/// (its bits).
type TermsKey = (u64, Isometry3, bool, u64);

/// What the manual tab keeps between UI frames.
#[derive(Debug, Default)]
pub(super) struct ManualState {
    /// This frame's terms at the recorded extrinsic (the points timed as the overlay's).
    initial_terms: Option<(TermsKey, Option<CostTerms>)>,
}

impl ManualState {
    fn initial_terms(
        &mut self,
        frame: &ViewFrame,
        initial: Isometry3,
        time_correction: bool,
        time_offset_s: f64,
    ) -> Option<CostTerms> {
        let key = (frame.frame.stamp_ns, initial, time_correction, time_offset_s.to_bits());
        if self.initial_terms.as_ref().is_none_or(|(k, _)| *k != key) {
            let terms = drawn_points(frame, time_correction, &initial, time_offset_s)
                .and_then(|points| frame_terms(frame, &points, &initial));
            self.initial_terms = Some((key, terms));
        }
        self.initial_terms.as_ref().and_then(|(_, t)| *t)
    }
}

/// One step of the editor a key asks for.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Nudge {
    pub axis: Axis,
    /// Signed number of steps.
    pub steps: f64,
    /// The coarse step rather than the fine one.
    pub coarse: bool,
}

/// The nudge a key press asks for: J / L yaw (overlay left / right), I / K pitch (up / down), U / O roll;
/// with Alt the same keys move the LiDAR along y, z and x; Shift takes the coarse step.
pub fn key_nudge(key: Key, modifiers: Modifiers) -> Option<Nudge> {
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
    Some(Nudge { axis: if modifiers.alt { translation } else { rotation }, steps, coarse: modifiers.shift })
}

/// Applies the keys of this UI frame to `editor`: nudges, Ctrl+Z undo, Ctrl+Y / Ctrl+Shift+Z redo.
pub(super) fn apply_keys(ui: &Ui, editor: &mut ManualEditor, steps: &StepSizes) {
    ui.input(|i| {
        for event in &i.events {
            let egui::Event::Key { key, pressed: true, modifiers, .. } = event else { continue };
            if modifiers.command && (*key == Key::Y || (*key == Key::Z && modifiers.shift)) {
                editor.redo();
            } else if modifiers.command && *key == Key::Z {
                editor.undo();
            } else if let Some(n) = key_nudge(*key, *modifiers) {
                editor.nudge(n.axis, n.steps, n.coarse, steps);
            }
        }
    });
}

/// Overlay mode, point size, hidden points and the four step sizes.
fn display_controls(ui: &mut Ui, s: &mut CalibSettings) {
    ui.horizontal_wrapped(|ui| {
        egui::ComboBox::new("calib_overlay", "overlay").selected_text(s.overlay.label()).show_ui(ui, |ui| {
            for mode in OverlayMode::ALL {
                ui.selectable_value(&mut s.overlay, mode, mode.label());
            }
        });
        ui.add(egui::Slider::new(&mut s.point_size, 1.0..=8.0).text("size"));
        if s.overlay == OverlayMode::Range {
            ui.checkbox(&mut s.auto_range, "auto colours").on_hover_text(
                "colour scale from the 2nd to the 98th percentile of the drawn points' ranges",
            );
            if !s.auto_range {
                ui.add(
                    egui::DragValue::new(&mut s.max_range_m)
                        .range(0.1..=500.0)
                        .speed(0.1)
                        .prefix("0 to ")
                        .suffix(" m"),
                );
            }
        }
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
}

/// One row per group of axes (rotations, translations): a drag value and four step buttons each.
fn axis_rows(ui: &mut Ui, editor: &mut ManualEditor, steps: &StepSizes) {
    let (mut ypr, mut xyz) = editor.values();
    let mut edited = false;
    for group in [[Axis::Yaw, Axis::Pitch, Axis::Roll], [Axis::X, Axis::Y, Axis::Z]] {
        ui.horizontal(|ui| {
            for (k, axis) in group.into_iter().enumerate() {
                let (value, unit, speed) =
                    if axis.is_rotation() { (&mut ypr[k], "°", 0.01) } else { (&mut xyz[k], " m", 0.001) };
                ui.label(egui::RichText::new(axis.label()).strong());
                let decimals = if axis.is_rotation() { 3 } else { 4 };
                edited |= ui
                    .add(egui::DragValue::new(value).speed(speed).suffix(unit).fixed_decimals(decimals))
                    .changed();
                step_buttons(ui, editor, axis, steps);
                ui.add_space(8.0);
            }
        });
    }
    if edited {
        editor.set_values(ypr, xyz);
    }
}

/// `--`, `-`, `+`, `++`: coarse and fine steps of `axis` either way.
fn step_buttons(ui: &mut Ui, editor: &mut ManualEditor, axis: Axis, steps: &StepSizes) {
    for (text, amount, coarse) in
        [("--", -1.0, true), ("-", -1.0, false), ("+", 1.0, false), ("++", 1.0, true)]
    {
        let size = match (axis.is_rotation(), coarse) {
            (true, false) => format!("{}°", steps.fine_deg),
            (true, true) => format!("{}°", steps.coarse_deg),
            (false, false) => format!("{} m", steps.fine_m),
            (false, true) => format!("{} m", steps.coarse_m),
        };
        let hover = format!("{} by {}{size}", axis.label(), if amount < 0.0 { "-" } else { "+" });
        if ui.small_button(text).on_hover_text(hover).clicked() {
            editor.nudge(axis, amount, coarse, steps);
        }
    }
}

impl CalibPlugin {
    pub(super) fn manual_tab(&mut self, ui: &mut Ui, ctx: &mut ViewerContext<'_>, frame: &ViewFrame) {
        display_controls(ui, &mut self.settings);
        let steps = self.settings.steps;
        if let Some(editor) = &mut self.session.editor {
            axis_rows(ui, editor, &steps);
        }
        let Some(editor) = &self.session.editor else {
            ui.label("no pano_from_lidar in this recording's tf tree: nothing to edit");
            return;
        };
        let (current, initial) = (editor.current(), editor.initial());
        let offset = self.session.time_offset_s;
        let correction = self.settings.time_correction;
        let initial_terms = self.session.manual.initial_terms(frame, initial, correction, offset);
        let settings = self.settings.clone();
        let d = self.drawables_for(frame, current).clone();
        ui.horizontal_wrapped(|ui| {
            match settings.overlay {
                OverlayMode::Range => {
                    legend(ui, "range", d.range_scale_m.0, d.range_scale_m.1, " m");
                    ui.label(d.range_scale.label());
                }
                OverlayMode::Intensity => legend(ui, "intensity rank", 0.0, 1.0, ""),
                OverlayMode::Edges => {
                    ui.colored_label(DEPTH_EDGE_COLOUR, "magenta: depth-edge points");
                }
            }
            if let Some(terms) = d.terms {
                let before = initial_terms.map_or(String::new(), |t| format!(" (recorded {:.4})", t.nid));
                ui.label(format!("frame NID {:.4}{before}, edge {:.3}", terms.nid, terms.edge))
                    .on_hover_text(
                        "normalised information distance of image grey and LiDAR intensity on this frame \
                     (lower is better)",
                    );
            }
            ui.label(format!("{} points, {} hidden, {} depth edges", d.scan_points, d.hidden, d.depth_edges));
            if correction && !d.time_corrected {
                ui.label("drawn as recorded (no odometry or extrinsic to time-correct with)");
            }
            if let Some(note) = &d.note {
                ui.label(note);
            }
        });
        let texture = background_texture(ui, ctx, frame, settings.overlay);
        // The sharper rectangle is of the panorama itself, not of its edges or grey.
        let detail = if settings.overlay == OverlayMode::Range {
            ctx.textures.pano_detail(ui.ctx(), frame)
        } else {
            None
        };
        let height = (ui.available_height() - 20.0).max(60.0);
        let (response, mapping, painter) =
            image_view(ui, height, d.pano_size, &mut self.view, texture.as_ref(), detail.as_ref());
        paint_dots(&painter, &mapping, egui::Id::unique("calib manual dots"), &d.dots, settings.point_size);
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
}

#[cfg(test)]
mod tests {
    use glam::DVec3;
    use humanoidpano::Equirect;

    use super::*;

    fn nudge(axis: Axis, steps: f64, coarse: bool) -> Option<Nudge> {
        Some(Nudge { axis, steps, coarse })
    }

    #[test]
    fn keys_map_to_nudges() {
        assert_eq!(key_nudge(Key::L, Modifiers::NONE), nudge(Axis::Yaw, -1.0, false));
        assert_eq!(key_nudge(Key::J, Modifiers::SHIFT), nudge(Axis::Yaw, 1.0, true));
        assert_eq!(key_nudge(Key::I, Modifiers::NONE), nudge(Axis::Pitch, -1.0, false));
        assert_eq!(key_nudge(Key::I, Modifiers::ALT), nudge(Axis::Z, 1.0, false));
        assert_eq!(key_nudge(Key::O, Modifiers::ALT), nudge(Axis::X, 1.0, false));
        assert_eq!(key_nudge(Key::Z, Modifiers::NONE), None);
        assert_eq!(key_nudge(Key::J, Modifiers::COMMAND), None);
        // I moves the overlay up.
        let eq = Equirect::new(360, 180);
        let mut editor = ManualEditor::new(Isometry3::IDENTITY);
        let n = key_nudge(Key::I, Modifiers::NONE).unwrap();
        editor.nudge(n.axis, n.steps, n.coarse, &StepSizes::default());
        let (_, v) = eq.direction_to_pixel(editor.current().transform_point(DVec3::new(5.0, 0.0, 0.0)));
        assert!(v < 90.0, "{v}");
    }
}
