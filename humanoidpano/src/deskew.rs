//! De-skewing a LiDAR scan: every point re-expressed in the LiDAR frame at one reference time, given the
//! sensor's pose over time. Pure geometry on scans, shared by calibration, the viewer and the model
//! pipeline; it reads no recording (`pipeline::deskew` looks the poses up in `/tf`) and knows no synthetic
//! world.

use crate::{Isometry3, LidarPoint, LidarScan};

/// Firing time over which one pose serves, ns: at 1 m/s and 1 rad/s a point 10 m away moves under 5 mm
/// within half a bucket, while a 100 ms scan needs only 100 pose look-ups.
pub const POSE_BUCKET_NS: u64 = 1_000_000;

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

#[cfg(test)]
mod tests {
    use super::*;
    use glam::{DVec3, Vec3};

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
        assert_eq!(out[0].time_offset_ns, 0, "every point now carries the reference time");
    }

    #[test]
    fn bucketed_poses_undo_a_turn_within_half_a_bucket() {
        // Turning at 1 rad/s about z; a point fixed in the world at (10, 0, 0) relative to the reference.
        let pose = |ns: u64| Isometry3::from_yaw_pitch_roll(ns as f64 * 1e-9, 0.0, 0.0, DVec3::ZERO);
        let world_point = DVec3::new(10.0, 0.0, 0.0);
        let points = (0..100)
            .map(|k| {
                let t_ns = k * 1_000_000 + 250_000;
                LidarPoint {
                    position: pose(t_ns).inverse().transform_point(world_point).as_vec3(),
                    intensity: 0.0,
                    time_offset_ns: t_ns as i64,
                }
            })
            .collect();
        let scan = LidarScan { stamp_ns: 0, frame_id: "livox_frame".into(), points };
        let out = deskew(&scan, 0, &pose, POSE_BUCKET_NS);
        // Each pose is at most a quarter of a bucket off: 10 m * 1 rad/s * 0.25 ms = 2.5 mm.
        let worst = out.iter().map(|p| (p.position.as_dvec3() - world_point).length()).fold(0.0, f64::max);
        assert!(worst < 0.0026 && worst > 0.0024, "worst {worst} m");
    }
}
