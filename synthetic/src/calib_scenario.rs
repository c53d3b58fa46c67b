//! Calibration scenarios drawn from the synthetic world: frames with de-skewed scans, the true extrinsic,
//! and seeded miscalibrations, for tests and benchmarks. No MCAP (the same data as `hpano synth`, in memory).

use glam::DVec3;
use rand::{Rng as _, SeedableRng as _};
use rand_chacha::ChaCha8Rng;

use humanoidpano::Isometry3;
use humanoidpano::calib::{CalibFrame, perturb};
use humanoidpano::deskew::{POSE_BUCKET_NS, deskew};
use humanoidpano::image::RgbImage;

use crate::world::World;

/// Frames `first, first + step, ...` (`count` of them) of `world` rendered at `width` x `width / 2`, with
/// their de-skewed scans, and the true `pano_from_lidar` of each frame.
pub fn world_frames(
    world: &World,
    first: usize,
    step: usize,
    count: usize,
    width: u32,
) -> humanoidpano::Result<(Vec<CalibFrame>, Vec<Isometry3>)> {
    let mut frames = Vec::with_capacity(count);
    let mut truths = Vec::with_capacity(count);
    let total = world.frame_count();
    for k in (first..total).step_by(step.max(1)).take(count) {
        let stamp = world.frame_stamp_ns(k);
        let pano = world.render_panorama(k, width);
        let rgb = RgbImage::from_raw(pano.equirect.width, pano.equirect.height, pano.rgb)?;
        let scan = world.lidar_scan(k).scan;
        let points = deskew(&scan, stamp, &|ns| world.odom_from_lidar(ns), POSE_BUCKET_NS);
        frames.push(CalibFrame::new(stamp, &rgb, points));
        truths.push(world.pano_from_lidar(stamp));
    }
    Ok((frames, truths))
}

/// A seeded miscalibration of exactly `rotation_deg` about a random axis and `translation_m` along a random
/// direction, applied as [`perturb`] does (rotation about the camera centre, translation in `pano`).
pub fn miscalibrate(truth: &Isometry3, seed: u64, rotation_deg: f64, translation_m: f64) -> Isometry3 {
    let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0x6361_6c69_6272_6174);
    let mut unit = || loop {
        let v =
            DVec3::new(rng.random_range(-1.0..1.0), rng.random_range(-1.0..1.0), rng.random_range(-1.0..1.0));
        let n = v.length();
        if n > 0.1 && n <= 1.0 {
            break v / n;
        }
    };
    let r = unit() * rotation_deg.to_radians();
    let t = unit() * translation_m;
    perturb(truth, &[r.x, r.y, r.z, t.x, t.y, t.z])
}

#[cfg(test)]
mod tests {
    use super::*;
    use humanoidpano::calib::error_deg_m;

    #[test]
    fn miscalibration_has_the_requested_size() {
        let truth = Isometry3::from_yaw_pitch_roll(0.1, 0.2, -0.1, DVec3::new(0.0, 0.0, -0.12));
        let bad = miscalibrate(&truth, 5, 3.0, 0.1);
        let (deg, m) = error_deg_m(&bad, &truth);
        assert!((deg - 3.0).abs() < 1e-9 && (m - 0.1).abs() < 1e-12, "{deg} {m}");
        assert_ne!(miscalibrate(&truth, 6, 3.0, 0.1), bad);
    }
}
