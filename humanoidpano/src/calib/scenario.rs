//! Calibration scenarios drawn from the synthetic world: frames with de-skewed scans, the true extrinsic,
//! and seeded miscalibrations, for tests and benchmarks. No MCAP (the same data as `hpano synth`, in memory).

use glam::DVec3;
use rand::{Rng as _, SeedableRng as _};
use rand_chacha::ChaCha8Rng;

use super::CalibFrame;
use crate::image::RgbImage;
use crate::synth::World;
use crate::{Isometry3, LidarPoint, LidarScan};

/// Re-expresses every point of `scan` (each in the LiDAR frame at its own firing time) in the LiDAR frame at
/// `reference_ns`, given the LiDAR's pose over time. Poses are evaluated once per `bucket_ns` of firing time.
pub fn deskew(
    scan: &LidarScan,
    reference_ns: u64,
    odom_from_lidar: &dyn Fn(u64) -> Isometry3,
    bucket_ns: u64,
) -> Vec<LidarPoint> {
    let bucket = bucket_ns.max(1) as i128;
    let reference_inv = odom_from_lidar(reference_ns).inverse();
    let mut cached: Option<(i128, Isometry3)> = None;
    scan.points
        .iter()
        .map(|p| {
            let t = scan.stamp_ns as i128 + p.time_offset_ns as i128;
            let key = t.div_euclid(bucket);
            let transform = match cached {
                Some((k, tr)) if k == key => tr,
                _ => {
                    let at = (key * bucket + bucket / 2).clamp(0, u64::MAX as i128) as u64;
                    let tr = reference_inv * odom_from_lidar(at);
                    cached = Some((key, tr));
                    tr
                }
            };
            LidarPoint {
                position: transform.transform_point(p.position.as_dvec3()).as_vec3(),
                intensity: p.intensity,
                time_offset_ns: (reference_ns as i128 - scan.stamp_ns as i128) as i64,
            }
        })
        .collect()
}

/// Frames `first, first + step, ...` (`count` of them) of `world` rendered at `width` x `width / 2`, with
/// their de-skewed scans, and the true `pano_from_lidar` of each frame.
pub fn world_frames(
    world: &World,
    first: usize,
    step: usize,
    count: usize,
    width: u32,
) -> crate::Result<(Vec<CalibFrame>, Vec<Isometry3>)> {
    let mut frames = Vec::with_capacity(count);
    let mut truths = Vec::with_capacity(count);
    let total = world.frame_count();
    for k in (first..total).step_by(step.max(1)).take(count) {
        let stamp = world.frame_stamp_ns(k);
        let pano = world.render_panorama(k, width);
        let rgb = RgbImage::from_raw(pano.equirect.width, pano.equirect.height, pano.rgb)?;
        let scan = world.lidar_scan(k).scan;
        let points = deskew(&scan, stamp, &|ns| world.odom_from_lidar(ns), 1_000_000);
        frames.push(CalibFrame::new(stamp, &rgb, points));
        truths.push(world.pano_from_lidar(stamp));
    }
    Ok((frames, truths))
}

/// A seeded miscalibration of exactly `rotation_deg` about a random axis and `translation_m` along a random
/// direction, applied as [`super::perturb`] does (rotation about the camera centre, translation in `pano`).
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
    super::perturb(truth, &[r.x, r.y, r.z, t.x, t.y, t.z])
}

#[cfg(test)]
mod tests {
    use super::*;
    use glam::Vec3;

    #[test]
    fn miscalibration_has_the_requested_size() {
        let truth = Isometry3::from_yaw_pitch_roll(0.1, 0.2, -0.1, DVec3::new(0.0, 0.0, -0.12));
        let bad = miscalibrate(&truth, 5, 3.0, 0.1);
        let (deg, m) = super::super::error_deg_m(&bad, &truth);
        assert!((deg - 3.0).abs() < 1e-9 && (m - 0.1).abs() < 1e-12, "{deg} {m}");
        assert_ne!(miscalibrate(&truth, 6, 3.0, 0.1), bad);
    }

    #[test]
    fn deskew_undoes_a_known_motion() {
        // The sensor moves along +x at 1 m/s; a wall point at x = 5 m seen 50 ms later is 4.95 m away then.
        let pose = |ns: u64| Isometry3::from_translation(DVec3::new(ns as f64 * 1e-9, 0.0, 0.0));
        let scan = LidarScan {
            stamp_ns: 0,
            frame_id: "livox_frame".into(),
            points: vec![LidarPoint {
                position: Vec3::new(4.95, 0.0, 0.0),
                intensity: 7.0,
                time_offset_ns: 50_000_000,
            }],
        };
        let out = deskew(&scan, 0, &pose, 1);
        assert!((out[0].position.x - 5.0).abs() < 1e-5, "{:?}", out[0]);
        assert_eq!(out[0].intensity, 7.0);
    }
}
