//! The painting pieces the calibration tabs share: the zoomable image with the overlay dots, the overlay's
//! background texture and a job's progress line. Paint and input only; no state of their own.

use std::sync::Arc;

use egui::{Color32, ColorImage, Sense, TextureHandle, Ui, vec2};
use pipeline::jobs::JobState;

use super::overlay::{OverlayDot, OverlayMode, background};
use crate::context::ViewerContext;
use crate::pano_view::{self, PanoMapping, PanoView};
use crate::view_frame::ViewFrame;

/// An equirect image `size` px, `height` points tall, shown with zoom (scroll) and pan (drag, columns wrap);
/// double-click resets.
pub(super) fn image_view(
    ui: &mut Ui,
    height: f32,
    size: [u32; 2],
    view: &mut PanoView,
    texture: Option<&TextureHandle>,
    detail: Option<&(TextureHandle, egui::Rect)>,
) -> (egui::Response, PanoMapping, egui::Painter) {
    let aspect = size[0].max(1) as f32 / size[1].max(1) as f32;
    let width = ui.available_width().min(height.max(24.0) * aspect).max(32.0);
    let (rect, response) = ui.allocate_exact_size(vec2(width, height.max(24.0)), Sense::click_and_drag());
    let response = response.on_hover_cursor(egui::CursorIcon::Crosshair);
    pano_view::interact(ui, &response, size, view);
    let mapping = PanoMapping::new(rect, size, view);
    let painter = ui.painter_at(rect);
    pano_view::paint_image(&painter, &mapping, texture, detail);
    (response, mapping, painter)
}

/// The overlay dots as squares of side `size`.
pub(super) fn paint_dots(
    painter: &egui::Painter,
    mapping: &PanoMapping,
    id: egui::Id,
    dots: &[OverlayDot],
    size: f32,
) {
    pano_view::paint_squares(painter, mapping, id, dots.iter().map(|d| (d.u, d.v, d.color)), size);
}

/// The texture under the dots in `mode` (the panorama, its edges or its grey), `None` without an image.
pub(super) fn background_texture(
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

/// A running job's bar and message, or its outcome.
pub(super) fn progress_line<T>(ui: &mut Ui, state: &JobState<T>) {
    ui.horizontal(|ui| match &state.finished {
        None => {
            ui.add(egui::ProgressBar::new(state.fraction).desired_width(220.0).show_percentage());
            ui.label(&state.message);
        }
        Some(Ok(())) => {
            ui.label(format!("done: {}", state.message));
        }
        Some(Err(reason)) => {
            ui.colored_label(Color32::LIGHT_RED, reason.to_string());
        }
    });
}
