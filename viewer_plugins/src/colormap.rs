//! The shared colours (`humanoidpano::palette`, the Rerun export's too) as egui colours, a legend painter and
//! the automatic colour scale's percentiles.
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

/// The quantiles the viewers' automatic colour scales span: 2nd to 98th percentile, so that a few far (or
/// bright) points do not squeeze the rest of the scan into one colour.
pub const AUTO_SCALE_QUANTILES: (f64, f64) = (0.02, 0.98);

/// Where the ends of the points' colour scale come from.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum ScaleSource {
    /// The 2nd and 98th percentiles of the drawn points ([`AUTO_SCALE_QUANTILES`]).
    #[default]
    Percentiles,
    /// The view's range limits.
    RangeLimits,
    /// The smallest and largest value of the drawn points.
    Span,
}

impl ScaleSource {
    /// What the legend says about the scale.
    pub fn label(self) -> &'static str {
        match self {
            ScaleSource::Percentiles => "(auto: 2nd-98th percentile)",
            ScaleSource::RangeLimits => "(manual limits)",
            ScaleSource::Span => "(min-max)",
        }
    }
}

/// The `lo` and `hi` quantiles (fractions, 0 <= lo <= hi <= 1) of the finite `values`, each linearly
/// interpolated between the two nearest order statistics (numpy's default). Non-finite values are skipped;
/// `None` when none is left or the fractions are out of order or outside [0, 1]. O(n).
pub fn percentile_range(values: impl IntoIterator<Item = f32>, lo: f64, hi: f64) -> Option<(f32, f32)> {
    if !(0.0 <= lo && lo <= hi && hi <= 1.0) {
        return None;
    }
    let mut finite: Vec<f32> = values.into_iter().filter(|v| v.is_finite()).collect();
    if finite.is_empty() {
        return None;
    }
    Some((quantile(&mut finite, lo), quantile(&mut finite, hi)))
}

/// The `q` quantile of non-empty `values` (reorders them).
fn quantile(values: &mut [f32], q: f64) -> f32 {
    let pos = q * (values.len() - 1) as f64;
    // 0.98 * 100 is 97.99999999999999: an index that close to an integer is that integer.
    let pos = if (pos - pos.round()).abs() < 1e-9 { pos.round() } else { pos };
    let below = pos.floor() as usize;
    let frac = pos - below as f64;
    let (_, &mut at, above) = values.select_nth_unstable_by(below, f32::total_cmp);
    match above.iter().copied().min_by(f32::total_cmp) {
        Some(next) if frac > 0.0 => (at as f64 + frac * (next as f64 - at as f64)) as f32,
        _ => at,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn percentiles_interpolate_between_order_statistics() {
        // 0, 1, ..., 100 in a scrambled order: the k-th percentile is k.
        let values = (0..101).map(|k| ((k * 37) % 101) as f32);
        assert_eq!(percentile_range(values, 0.02, 0.98), Some((2.0, 98.0)));
        // Four values: positions 0.06 and 2.94 of [1, 2, 4, 8].
        let (lo, hi) = percentile_range([8.0, 1.0, 4.0, 2.0], 0.02, 0.98).unwrap();
        assert!((lo - 1.06).abs() < 1e-6 && (hi - 7.76).abs() < 1e-6, "{lo} {hi}");
        assert_eq!(percentile_range([3.0, 1.0, 2.0], 0.0, 1.0), Some((1.0, 3.0)));
        assert_eq!(percentile_range([3.0, 1.0, 2.0], 0.5, 0.5), Some((2.0, 2.0)));
        assert_eq!(percentile_range([5.0], 0.02, 0.98), Some((5.0, 5.0)));
    }

    #[test]
    fn percentiles_skip_non_finite_values_and_reject_bad_input() {
        let values = [f32::NAN, 4.0, f32::INFINITY, 2.0, f32::NEG_INFINITY];
        assert_eq!(percentile_range(values, 0.0, 1.0), Some((2.0, 4.0)));
        assert_eq!(percentile_range([], 0.02, 0.98), None);
        assert_eq!(percentile_range([f32::NAN], 0.02, 0.98), None);
        assert_eq!(percentile_range([1.0, 2.0], 0.9, 0.1), None);
        assert_eq!(percentile_range([1.0, 2.0], -0.1, 0.5), None);
        assert_eq!(percentile_range([1.0, 2.0], 0.5, f64::NAN), None);
    }
}
