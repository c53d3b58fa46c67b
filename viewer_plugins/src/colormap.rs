//! Colour maps for scalar overlays: Google's turbo (range, intensity, weights) and a legend painter.
//! Pure colour arithmetic plus one small widget; knows nothing about frames.

use egui::{Color32, Rect, Sense, Ui, vec2};

/// Turbo (Mikhailov 2019) at `t` in [0, 1] (clamped; NaN maps to 0), by the published degree-5
/// polynomial approximation (within a few percent of the 256-entry table, a little darker at the ends).
pub fn turbo(t: f32) -> Color32 {
    let t = if t.is_nan() { 0.0 } else { t.clamp(0.0, 1.0) } as f64;
    let r = 0.135_725_47
        + t * (4.615_392_6
            + t * (-42.660_322_2 + t * (132.131_082_9 + t * (-152.942_393_2 + t * 59.286_379_8))));
    let g = 0.091_402_61
        + t * (2.194_188_4 + t * (4.842_966_6 + t * (-14.185_033_4 + t * (4.277_298_9 + t * 2.829_566))));
    let b = 0.106_673_3
        + t * (12.641_946_1
            + t * (-60.582_048_8 + t * (110.362_767_7 + t * (-89.903_109_1 + t * 27.348_249_3))));
    let q = |x: f64| (x.clamp(0.0, 1.0) * 255.0).round() as u8;
    Color32::from_rgb(q(r), q(g), q(b))
}

/// `value` mapped from [`min`, `max`] onto turbo (a degenerate range gives the low end).
pub fn turbo_range(value: f32, min: f32, max: f32) -> Color32 {
    let span = max - min;
    if span > 0.0 { turbo((value - min) / span) } else { turbo(0.0) }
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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn turbo_runs_blue_green_red() {
        let dominant = |c: Color32| {
            let v = [c.r(), c.g(), c.b()];
            (0..3).max_by_key(|&k| v[k]).unwrap()
        };
        assert_eq!(dominant(turbo(0.1)), 2, "{:?}", turbo(0.1));
        assert_eq!(dominant(turbo(0.5)), 1, "{:?}", turbo(0.5));
        assert_eq!(dominant(turbo(1.0)), 0, "{:?}", turbo(1.0));
        // The table's middle entry is (164, 252, 60); the fit lands close to it.
        let mid = turbo(0.5);
        assert!((mid.g() as i32 - 252).abs() <= 12 && (mid.r() as i32 - 164).abs() <= 20, "{mid:?}");
        assert_eq!(turbo(f32::NAN), turbo(0.0));
        assert_eq!(turbo(-3.0), turbo(0.0));
        assert_eq!(turbo_range(5.0, 5.0, 5.0), turbo(0.0));
        assert_eq!(turbo_range(10.0, 0.0, 10.0), turbo(1.0));
    }
}
