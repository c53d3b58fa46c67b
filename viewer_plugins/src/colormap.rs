//! The shared colours (`humanoidpano::palette`, the Rerun export's too) as egui colours, and a legend painter.
//! Defines no colour of its own; knows nothing about frames.

use egui::{Color32, Rect, Sense, Ui, vec2};
use humanoidpano::metrics::ErrorCell;
use humanoidpano::palette;

/// An sRGB triple as an opaque egui colour.
pub fn rgb([r, g, b]: [u8; 3]) -> Color32 {
    Color32::from_rgb(r, g, b)
}

/// [`palette::turbo`] at `t` in [0, 1].
pub fn turbo(t: f32) -> Color32 {
    rgb(palette::turbo(t))
}

/// [`palette::turbo_range`]: `value` mapped from [`min`, `max`] onto turbo.
pub fn turbo_range(value: f32, min: f32, max: f32) -> Color32 {
    rgb(palette::turbo_range(value, min, max))
}

/// [`palette::head_colour`] of attention head `head`.
pub fn head_colour(head: usize) -> Color32 {
    rgb(palette::head_colour(head))
}

/// [`palette::error_colour`] of an error-map cell.
pub fn error_colour(cell: ErrorCell) -> Color32 {
    rgb(palette::error_colour(cell))
}

/// [`humanoidpano::classes::class_rgb`] of class `id`.
pub fn class_colour(id: u8) -> Color32 {
    rgb(humanoidpano::classes::class_rgb(id))
}

/// A horizontal turbo bar labelled with its end values.
pub fn legend(ui: &mut Ui, label: &str, min: f32, max: f32, unit: &str) {
    ui.horizontal(|ui| {
        ui.label(format!("{label} {min:.1}{unit}"));
        let (rect, _) = ui.allocate_exact_size(vec2(120.0, 12.0), Sense::hover());
        let steps = 32;
        for k in 0..steps {
            let x0 = rect.left() + rect.width() * k as f32 / steps as f32;
            let x1 = rect.left() + rect.width() * (k + 1) as f32 / steps as f32;
            let cell = Rect::from_x_y_ranges(x0..=x1, rect.y_range());
            ui.painter().rect_filled(cell, 0.0, turbo((k as f32 + 0.5) / steps as f32));
        }
        ui.label(format!("{max:.1}{unit}"));
    });
}
