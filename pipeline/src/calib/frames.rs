//! Calibration frames from a recording: which frames to use, and each one's decoded panorama with its LiDAR
//! scan de-skewed to the panorama stamp. Reads the recording only; the calibration math is `humanoidpano::calib`.

use humanoidpano::Isometry3;
use humanoidpano::calib::cost::Stitch;
use humanoidpano::calib::{CalibFrame, Motion};
use humanoidpano::geometry::frames;
use humanoidpano::image::RgbImage;
use recording::file::Recording;
use recording::frames::{FrameIndex, load_frame};
use recording::tf::TfBuffer;

use crate::deskew::deskew_with_extrinsic;
use crate::source::Source;
use crate::{Error, Result};

/// The frames a recording's extrinsic connects, and its recorded value.
#[derive(Clone, Debug, PartialEq)]
pub struct RecordedExtrinsic {
    pub pano_frame: String,
    /// The scan's frame (`livox_frame` when the scan names none).
    pub lidar_frame: String,
    /// `pano_from_lidar` in the tf tree at the frame, if it connects them.
    pub pano_from_lidar: Option<Isometry3>,
}

/// The extrinsic as recorded at the first of `indices` that loads with a LiDAR scan (None without one).
pub fn recorded_extrinsic(source: &Source, indices: &[usize]) -> Option<RecordedExtrinsic> {
    let first = indices.iter().find_map(|&i| source.frame(i).ok().filter(|f| f.scan.is_some()))?;
    Some(RecordedExtrinsic {
        pano_frame: first.pano_frame().to_owned(),
        lidar_frame: first
            .scan
            .as_ref()
            .map(|s| s.frame_id.clone())
            .unwrap_or_else(|| frames::LIDAR.to_owned()),
        pano_from_lidar: first.pano_from_lidar,
    })
}

/// How the recording's panoramas were stitched, as its camera record states it ([`Stitch::NONE`] without
/// one); an error for a stated stitch out of range.
pub fn camera_stitch(recording: &Recording) -> Result<Stitch> {
    match recording.camera_stitch_m() {
        Some((separation_m, radius_m)) => Ok(Stitch::new(separation_m, radius_m)?),
        None => Ok(Stitch::NONE),
    }
}

/// `count` frame indices spread evenly over `len` frames (all of them when `count >= len`).
pub fn evenly_spaced(len: usize, count: usize) -> Vec<usize> {
    if count == 0 || len == 0 {
        return Vec::new();
    }
    if count >= len {
        return (0..len).collect();
    }
    (0..count).map(|k| (k * len + len / 2) / count).map(|i| i.min(len - 1)).collect()
}

/// Loads frames `indices` as calibration frames: the decoded panorama and the frame's LiDAR scan
/// re-expressed in the LiDAR frame at the panorama stamp by [`deskew_with_extrinsic`] (the viewer's and the
/// model pipeline's path too). The LiDAR's motion comes from the camera's pose in `odom_frame` (from `/tf`)
/// and `pano_from_lidar` (the current estimate: de-skewing with it rather than the recorded extrinsic keeps
/// a wrong recorded extrinsic from biasing the motion); without such poses the points are used as recorded
/// (static robot). Frames without a scan are skipped.
pub fn load_calib_frames(
    recording: &Recording,
    index: &FrameIndex,
    tf: &TfBuffer,
    indices: &[usize],
    pano_from_lidar: &Isometry3,
    odom_frame: &str,
) -> Result<Vec<CalibFrame>> {
    load_calib_frames_at(recording, index, tf, indices, pano_from_lidar, odom_frame, 0.0)
}

/// [`load_calib_frames`] for a camera whose stamps run `time_offset_s` ahead of its true mid-exposure times:
/// each scan de-skewed to `stamp - time_offset_s`, and the LiDAR's motion then attached
/// ([`lidar_motion`]), so that the cost can move the points to other camera times.
pub fn load_calib_frames_at(
    recording: &Recording,
    index: &FrameIndex,
    tf: &TfBuffer,
    indices: &[usize],
    pano_from_lidar: &Isometry3,
    odom_frame: &str,
    time_offset_s: f64,
) -> Result<Vec<CalibFrame>> {
    let mut out = Vec::with_capacity(indices.len());
    for &i in indices {
        let frame = load_frame(recording, index, i, tf)?;
        let Some(scan) = &frame.scan else { continue };
        let rgb = frame.pano.to_rgb8()?;
        let rgb = RgbImage::from_raw(rgb.width, rgb.height, rgb.data)
            .map_err(|source| Error::Panorama { index: i, source })?;
        let reference_ns = shifted_ns(frame.pano_stamp_ns, -time_offset_s);
        let points =
            deskew_with_extrinsic(scan, tf, odom_frame, frame.pano_frame(), reference_ns, pano_from_lidar)
                .unwrap_or_else(|| scan.points.clone());
        let calib = CalibFrame::new(frame.pano_stamp_ns, &rgb, points);
        out.push(match lidar_motion(tf, odom_frame, frame.pano_frame(), reference_ns, pano_from_lidar) {
            Some(motion) => calib.with_motion(time_offset_s, motion),
            None => calib,
        });
    }
    Ok(out)
}

/// `stamp_ns` moved by `seconds` (saturating at the ends of the u64 range).
pub fn shifted_ns(stamp_ns: u64, seconds: f64) -> u64 {
    let shifted = stamp_ns as f64 + seconds * 1e9;
    if shifted <= 0.0 {
        0
    } else if shifted >= u64::MAX as f64 {
        u64::MAX
    } else {
        shifted.round() as u64
    }
}

/// Half the span over which [`lidar_motion`] differences the odometry, ns.
const MOTION_HALF_SPAN_NS: u64 = 5_000_000;

/// The LiDAR's velocity at `at_ns` in its own frame then: the odometry (`odom_frame` -> `pano_frame` from
/// `tf`, times `pano_from_lidar`) differenced over 10 ms around it. None when `tf` does not connect the
/// frames.
pub fn lidar_motion(
    tf: &TfBuffer,
    odom_frame: &str,
    pano_frame: &str,
    at_ns: u64,
    pano_from_lidar: &Isometry3,
) -> Option<Motion> {
    let (before, after) =
        (at_ns.saturating_sub(MOTION_HALF_SPAN_NS), at_ns.saturating_add(MOTION_HALF_SPAN_NS));
    let pose = |ns: u64| tf.lookup(odom_frame, pano_frame, ns).ok().map(|p| p * *pano_from_lidar);
    let delta = pose(before)?.inverse() * pose(after)?;
    let span_s = (after - before) as f64 * 1e-9;
    Some(Motion {
        linear: (delta.translation / span_s).as_vec3(),
        angular: (delta.rotation.to_scaled_axis() / span_s).as_vec3(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn evenly_spaced_indices() {
        assert_eq!(evenly_spaced(10, 3), [1, 5, 8]);
        assert_eq!(evenly_spaced(3, 5), [0, 1, 2]);
        assert!(evenly_spaced(0, 5).is_empty() && evenly_spaced(5, 0).is_empty());
        let many = evenly_spaced(1000, 7);
        assert!(many.windows(2).all(|w| w[0] < w[1]) && *many.last().unwrap() < 1000);
    }

    #[test]
    fn lidar_motion_is_the_odometry_differenced_in_the_lidar_frame() {
        use glam::{DQuat, DVec3};
        use recording::msgs::TransformStamped;
        // The robot drives along odom +x at 1 m/s while yawing at 0.5 rad/s; the LiDAR is yawed 90 deg on
        // the camera, so the forward motion is along the LiDAR's -y.
        let mut tf = TfBuffer::new();
        for k in 0..=20u64 {
            let t = k as f64 * 0.01;
            let pose = TransformStamped::new(
                k * 10_000_000,
                "odom",
                "pano",
                DVec3::new(t, 0.0, 0.0),
                DQuat::from_rotation_z(0.5 * t),
            );
            tf.insert(&pose, false);
        }
        let pano_from_lidar =
            Isometry3::from_yaw_pitch_roll(std::f64::consts::FRAC_PI_2, 0.0, 0.0, DVec3::ZERO);
        let m = lidar_motion(&tf, "odom", "pano", 100_000_000, &pano_from_lidar).unwrap();
        // At t = 0.1 s the camera heads 0.05 rad left of odom +x: in the LiDAR frame the motion is about
        // (-sin 0.05, -cos 0.05) m/s, and the yaw rate is about the LiDAR's z.
        assert!((m.linear - glam::Vec3::new(-0.05f32.sin(), -0.05f32.cos(), 0.0)).length() < 0.01, "{m:?}");
        assert!((m.angular - glam::Vec3::new(0.0, 0.0, 0.5)).length() < 1e-3, "{m:?}");
        assert!(lidar_motion(&tf, "odom", "nowhere", 100_000_000, &pano_from_lidar).is_none());
        assert_eq!(shifted_ns(1_000, -2e-6), 0);
        assert_eq!(shifted_ns(1_000_000_000, 0.035), 1_035_000_000);
    }
}
