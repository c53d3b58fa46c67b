//! Branch-free single-precision atan2 for the per-point and per-pixel hot loops (projection, rotation).
//! Owns the approximation and its error bound only; geometry conventions live in `equirect`.

use std::f32::consts::{FRAC_PI_2, FRAC_PI_4, PI};

/// tan(pi / 8): above it the argument is reduced with the pi / 4 identity.
const TAN_PI_8: f32 = 0.414_213_57;

/// atan2(y, x) in [-pi, pi] with a maximum absolute error of about 2.5e-7 rad (measured over the full
/// circle in this module's tests; the f32 rounding of the result itself is up to 1.2e-7 near pi).
///
/// Range reduction to |t| <= tan(pi/8) (one division) and the Cephes `atanf` odd polynomial; written with
/// selects so that loops over it vectorise. (0, 0) gives 0 (or pi for x = -0), never NaN.
#[inline(always)]
pub fn atan2_f32(y: f32, x: f32) -> f32 {
    let ax = x.abs();
    let ay = y.abs();
    let mx = ax.max(ay);
    let mn = ax.min(ay);
    let big = mn > TAN_PI_8 * mx;
    let num = if big { mn - mx } else { mn };
    let den = if big { mn + mx } else { mx };
    let t = num / den.max(f32::MIN_POSITIVE);
    let z = t * t;
    let poly = (((8.053_744_5e-2 * z - 1.387_768_6e-1) * z + 1.997_771_1e-1) * z - 3.333_295e-1) * z * t + t;
    let mut r = poly + if big { FRAC_PI_4 } else { 0.0 };
    r = if ay > ax { FRAC_PI_2 - r } else { r };
    r = if x.is_sign_negative() { PI - r } else { r };
    r.copysign(y)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn matches_libm_atan2_over_the_circle() {
        let mut max_err = 0.0f64;
        let n = 200_000;
        for k in 0..n {
            let a = (k as f64 / n as f64) * std::f64::consts::TAU - std::f64::consts::PI;
            for radius in [1e-3f64, 1.0, 37.0] {
                let (y, x) = ((a.sin() * radius) as f32, (a.cos() * radius) as f32);
                let exact = (y as f64).atan2(x as f64);
                let err = (atan2_f32(y, x) as f64 - exact).abs();
                max_err = max_err.max(err);
            }
        }
        assert!(max_err < 4e-7, "max error {max_err}");
        assert_eq!(atan2_f32(0.0, 0.0), 0.0);
        assert_eq!(atan2_f32(0.0, -1.0), PI);
        assert_eq!(atan2_f32(-0.0, -1.0), -PI);
        assert_eq!(atan2_f32(1.0, 0.0), FRAC_PI_2);
        assert_eq!(atan2_f32(-1.0, 0.0), -FRAC_PI_2);
    }
}
