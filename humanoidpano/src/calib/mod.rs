//! Camera-LiDAR extrinsic calibration of `pano_from_lidar`: manual edits, point pairs, automatic refinement
//! (NID + edges) and drift scores. Pure math on images and scans; no UI, no MCAP I/O.

pub mod confidence;
pub mod cost;
pub mod deskew;
pub mod drift;
pub mod manual;
pub mod optimise;
pub mod overlay;
pub mod pairs;
pub mod refine;

use glam::{DQuat, DVec3};

use crate::Isometry3;

pub use cost::{CalibFrame, CameraTiming, GreyImage, Motion};
pub use refine::{RefineOptions, RefineProgress, RefineResult, refine};

pub use crate::error::{Error, Result};

/// The extrinsic moved by a 6-vector `[rx, ry, rz, tx, ty, tz]` (radians, metres): the rotation vector
/// rotates in `pano` about the camera centre (`exp(r) * R`), the translation is added in `pano`. Rotating
/// about the camera centre keeps the two groups decoupled: a rotation shifts every pixel alike, a
/// translation moves near points more than far ones.
pub fn perturb(pano_from_lidar: &Isometry3, delta: &[f64; 6]) -> Isometry3 {
    let rotation = DQuat::from_scaled_axis(DVec3::new(delta[0], delta[1], delta[2]));
    Isometry3::new(
        rotation * pano_from_lidar.rotation,
        pano_from_lidar.translation + DVec3::new(delta[3], delta[4], delta[5]),
    )
}

/// The inverse of [`perturb`]: the 6-vector that takes `from` to `to`.
pub fn delta_between(from: &Isometry3, to: &Isometry3) -> [f64; 6] {
    let r = (to.rotation * from.rotation.inverse()).normalize();
    // The shorter of the two equivalent quaternions, so the angle stays in [0, pi].
    let r = if r.w < 0.0 { -r } else { r };
    let axis = r.to_scaled_axis();
    let t = to.translation - from.translation;
    [axis.x, axis.y, axis.z, t.x, t.y, t.z]
}

/// The rotation part of [`delta_between`] in degrees: the rotation vector that turns `from` into `to`.
pub fn rotation_vector_deg(from: &Isometry3, to: &Isometry3) -> [f64; 3] {
    let d = delta_between(from, to);
    [d[0].to_degrees(), d[1].to_degrees(), d[2].to_degrees()]
}

/// Rotation (degrees) and translation (metres) error of an estimate against the truth.
pub fn error_deg_m(estimate: &Isometry3, truth: &Isometry3) -> (f64, f64) {
    let (angle, _) = truth.distance_to(estimate);
    (angle.to_degrees(), (estimate.translation - truth.translation).length())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn perturb_and_delta_are_inverse() {
        let base = Isometry3::from_yaw_pitch_roll(0.4, -0.1, 0.2, DVec3::new(0.05, -0.02, -0.12));
        let delta = [0.01, -0.03, 0.02, 0.004, -0.02, 0.05];
        let moved = perturb(&base, &delta);
        let back = delta_between(&base, &moved);
        for (a, b) in delta.iter().zip(&back) {
            assert!((a - b).abs() < 1e-12, "{delta:?} vs {back:?}");
        }
        let (deg, m) = error_deg_m(&moved, &base);
        let expected = DVec3::new(0.01, -0.03, 0.02).length().to_degrees();
        assert!((deg - expected).abs() < 1e-9 && (m - DVec3::new(0.004, -0.02, 0.05).length()).abs() < 1e-12);
        assert_eq!(perturb(&base, &[0.0; 6]), base);
        let v = rotation_vector_deg(&base, &moved);
        for (a, b) in v.iter().zip(&delta[..3]) {
            assert!((a - b.to_degrees()).abs() < 1e-9, "{v:?}");
        }
    }
}
