//! De-skewing a recording's scans to their panorama's stamp with the recording's odometry (`/tf`): the one
//! path calibration, the viewer and the model pipeline share. Looks poses up only; the geometry is
//! [`humanoidpano::deskew`].

use humanoidpano::deskew::{POSE_BUCKET_NS, deskew};
use humanoidpano::{Isometry3, LidarPoint, LidarScan};
use recording::frames::Frame;
use recording::tf::TfBuffer;

/// The odometry frame the LiDAR's motion is looked up in unless told otherwise.
pub const DEFAULT_ODOM_FRAME: &str = crate::calib::ODOM_FRAME;

/// The frame's scan re-expressed in the LiDAR frame at the panorama stamp, the LiDAR's motion from /tf
/// (`odom_frame` -> the panorama's frame) and `frame.pano_from_lidar`; None without scan/odometry/extrinsic.
pub fn deskew_to_pano_stamp(frame: &Frame, tf: &TfBuffer, odom_frame: &str) -> Option<Vec<LidarPoint>> {
    let scan = frame.scan.as_ref()?;
    let pano_from_lidar = frame.pano_from_lidar?;
    deskew_with_extrinsic(scan, tf, odom_frame, frame.pano_frame(), frame.pano_stamp_ns, &pano_from_lidar)
}

/// [`deskew_to_pano_stamp`] with the extrinsic given: `scan` re-expressed in the LiDAR frame at
/// `pano_stamp_ns`, the LiDAR moving as `odom_from_pano(t) * pano_from_lidar` with `odom_from_pano` from
/// `tf`. Calibration passes its current estimate, so that a wrong recorded extrinsic does not bias the
/// motion. None when `tf` does not connect `odom_frame` and `pano_frame`. Firing times outside the `/tf`
/// samples get the nearest sample's pose (the tf buffer holds its ends).
pub fn deskew_with_extrinsic(
    scan: &LidarScan,
    tf: &TfBuffer,
    odom_frame: &str,
    pano_frame: &str,
    pano_stamp_ns: u64,
    pano_from_lidar: &Isometry3,
) -> Option<Vec<LidarPoint>> {
    deskew_scans_with_extrinsic([scan], tf, odom_frame, pano_frame, pano_stamp_ns, pano_from_lidar)
}

/// [`deskew_with_extrinsic`] for several scans moved to one stamp (`--accumulate`'s earlier scans beside
/// the frame's own), their points in the order of `scans`; the pose at the stamp is looked up once.
pub fn deskew_scans_with_extrinsic<'a>(
    scans: impl IntoIterator<Item = &'a LidarScan>,
    tf: &TfBuffer,
    odom_frame: &str,
    pano_frame: &str,
    pano_stamp_ns: u64,
    pano_from_lidar: &Isometry3,
) -> Option<Vec<LidarPoint>> {
    let odom_from_pano_at_stamp = tf.lookup(odom_frame, pano_frame, pano_stamp_ns).ok()?;
    // The tree's shape does not change with time, so a lookup that works once works at every time; should
    // one fail anyway, that point keeps the stamp's pose (it stays as recorded) rather than jumping.
    let odom_from_lidar =
        |ns: u64| tf.lookup(odom_frame, pano_frame, ns).unwrap_or(odom_from_pano_at_stamp) * *pano_from_lidar;
    let mut points = Vec::new();
    for scan in scans {
        points.extend(deskew(scan, pano_stamp_ns, &odom_from_lidar, POSE_BUCKET_NS));
    }
    Some(points)
}

#[cfg(test)]
mod tests {
    use glam::{DQuat, DVec3, Vec3};
    use recording::frames::Panorama;
    use recording::image_decode::Rgb8Image;
    use recording::msgs::{Header, TransformStamped};

    use super::*;

    /// A frame whose panorama (at x = 0) sees a wall point 5 m ahead, fired 50.5 ms after the stamp (the
    /// middle of a pose bucket) while the robot walks along +x at 1 m/s; the LiDAR sits 0.2 m below the
    /// panorama.
    fn walking_frame() -> (Frame, TfBuffer) {
        let mut tf = TfBuffer::new();
        for (stamp_ns, x) in [(1_000_000_000, 0.0), (1_100_000_000, 0.1)] {
            let odom_from_base =
                TransformStamped::new(stamp_ns, "odom", "base_link", DVec3::X * x, DQuat::IDENTITY);
            tf.insert(&odom_from_base, false);
        }
        let base_from_pano = TransformStamped::new(0, "base_link", "pano", DVec3::Z, DQuat::IDENTITY);
        tf.insert(&base_from_pano, true);
        let header = Header { stamp_ns: 1_000_000_000, frame_id: "pano".into() };
        let pano = Panorama::Raw(Rgb8Image { width: 2, height: 1, data: vec![0; 6] });
        let mut frame = Frame::new(0, 1_000_000_000, header, pano);
        frame.pano_from_lidar = Some(Isometry3::from_translation(DVec3::new(0.0, 0.0, -0.2)));
        frame.scan = Some(LidarScan {
            stamp_ns: 1_000_000_000,
            frame_id: "livox_frame".into(),
            points: vec![LidarPoint {
                position: Vec3::new(4.9495, 0.0, 0.0),
                intensity: 3.0,
                time_offset_ns: 50_500_000,
            }],
        });
        (frame, tf)
    }

    #[test]
    fn a_walking_scan_is_moved_to_the_pano_stamp() {
        let (frame, tf) = walking_frame();
        let out = deskew_to_pano_stamp(&frame, &tf, DEFAULT_ODOM_FRAME).expect("odometry and extrinsic");
        assert_eq!(out.len(), 1);
        assert!((out[0].position - Vec3::new(5.0, 0.0, 0.0)).length() < 1e-5, "{:?}", out[0]);
        assert_eq!(out[0].time_offset_ns, 0);
        assert_eq!(out[0].intensity, 3.0);
    }

    #[test]
    fn without_scan_extrinsic_or_odometry_there_is_nothing_to_deskew() {
        let (frame, tf) = walking_frame();
        assert!(deskew_to_pano_stamp(&frame, &tf, "map").is_none(), "no such odometry frame");
        let mut no_extrinsic = frame.clone();
        no_extrinsic.pano_from_lidar = None;
        assert!(deskew_to_pano_stamp(&no_extrinsic, &tf, DEFAULT_ODOM_FRAME).is_none());
        let mut no_scan = frame;
        no_scan.scan = None;
        assert!(deskew_to_pano_stamp(&no_scan, &tf, DEFAULT_ODOM_FRAME).is_none());
    }
}
