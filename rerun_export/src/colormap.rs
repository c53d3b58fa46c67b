//! Colours of the exported layers: turbo for ranges, a fixed palette for attention heads.
//! Pure colour arithmetic; the same turbo fit as `viewer_plugins::colormap`, without egui.

/// Turbo (Mikhailov 2019) at `t` in [0, 1] (clamped; NaN maps to 0), by the published degree-5
/// polynomial approximation. Returns sRGB.
pub fn turbo(t: f32) -> [u8; 3] {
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
    [q(r), q(g), q(b)]
}

/// Colour of a range: turbo over [0, `max_range_m`] (near = blue, far = red).
pub fn range_colour(range_m: f32, max_range_m: f32) -> [u8; 3] {
    if max_range_m > 0.0 { turbo(range_m / max_range_m) } else { turbo(0.0) }
}

/// Colour of attention head `head` (Tableau 10, repeating).
pub fn head_colour(head: usize) -> [u8; 3] {
    const TABLEAU: [[u8; 3]; 10] = [
        [31, 119, 180],
        [255, 127, 14],
        [44, 160, 44],
        [214, 39, 40],
        [148, 103, 189],
        [140, 86, 75],
        [227, 119, 194],
        [127, 127, 127],
        [188, 189, 34],
        [23, 190, 207],
    ];
    TABLEAU[head % TABLEAU.len()]
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn turbo_runs_blue_green_red_and_clamps() {
        let dominant = |c: [u8; 3]| (0..3).max_by_key(|&k| c[k]).unwrap();
        // The fit is dark at both ends (turbo(0) = (35, 23, 27)); the hues show from 0.05 on.
        assert_eq!(turbo(0.0), [35, 23, 27]);
        assert_eq!(dominant(turbo(0.1)), 2);
        assert_eq!(dominant(turbo(0.5)), 1);
        assert_eq!(dominant(turbo(0.9)), 0);
        assert_eq!(turbo(f32::NAN), turbo(0.0));
        assert_eq!(turbo(-1.0), turbo(0.0));
        assert_eq!(turbo(7.0), turbo(1.0));
        assert_eq!(range_colour(20.0, 20.0), turbo(1.0));
        assert_eq!(range_colour(3.0, 0.0), turbo(0.0));
        assert_eq!(head_colour(0), head_colour(10));
        assert_ne!(head_colour(0), head_colour(1));
    }
}
