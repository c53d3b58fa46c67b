//! Calibration frames from a recording: which frames to use, and each one's decoded panorama with its LiDAR
//! scan de-skewed to the panorama stamp. Reads the recording only; the calibration math is `humanoidpano::calib`.

use humanoidpano::Isometry3;
use humanoidpano::calib::CalibFrame;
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
    let mut out = Vec::with_capacity(indices.len());
    for &i in indices {
        let frame = load_frame(recording, index, i, tf)?;
        let Some(scan) = &frame.scan else { continue };
        let rgb = frame.pano.to_rgb8()?;
        let rgb = RgbImage::from_raw(rgb.width, rgb.height, rgb.data)
            .map_err(|source| Error::Panorama { index: i, source })?;
        let reference_ns = frame.pano_stamp_ns;
        let points =
            deskew_with_extrinsic(scan, tf, odom_frame, frame.pano_frame(), reference_ns, pano_from_lidar)
                .unwrap_or_else(|| scan.points.clone());
        out.push(CalibFrame::new(reference_ns, &rgb, points));
    }
    Ok(out)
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
}
