//! The LiDAR intensity panorama the point-pairs tab picks LiDAR points on (pure): the scan seen from the
//! LiDAR, cropped to the rows that hold points. No UI, no pairing logic.

use std::sync::Arc;

use egui::{Color32, ColorImage};
use humanoidpano::Equirect;
use humanoidpano::calib::overlay::{IntensityPanorama, intensity_panorama};

use crate::colormap::turbo;
use crate::view_frame::ViewFrame;

/// Why a frame has no LiDAR panorama.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum LidarPanoramaError {
    #[error("no LiDAR scan paired with this frame")]
    NoScan,
    #[error("the scan has no finite points")]
    NoFinitePoints,
    #[error(transparent)]
    Render(#[from] humanoidpano::Error),
}

/// The LiDAR intensity panorama (seen from the LiDAR, its +x at the centre column) for picking, cropped to
/// the rows that hold points.
#[derive(Clone, Debug, PartialEq)]
pub struct LidarPanorama {
    /// Rows `row0 ..` of the panorama, turbo by intensity rank, black where no point fell.
    pub image: Arc<ColorImage>,
    pub row0: u32,
    pub pano: IntensityPanorama,
}

impl LidarPanorama {
    pub fn equirect(&self) -> Equirect {
        Equirect::new(self.pano.image.width, self.pano.image.height)
    }

    /// Size of the cropped image, pixels.
    pub fn shown_size(&self) -> [u32; 2] {
        [self.image.size[0] as u32, self.image.size[1] as u32]
    }
}

/// Renders the frame's scan as an intensity panorama `width` wide (pure).
pub fn prepare_lidar_panorama(frame: &ViewFrame, width: u32) -> Result<LidarPanorama, LidarPanoramaError> {
    let scan = frame.frame.scan.as_ref().ok_or(LidarPanoramaError::NoScan)?;
    let width = width.max(16) & !1;
    let equirect = Equirect::new(width, width / 2);
    let pano = intensity_panorama(&scan.points, equirect, 3)?;
    let (w, h) = (width as usize, (width / 2) as usize);
    let filled = |r: usize| pano.point_index[r * w..(r + 1) * w].iter().any(|&k| k != u32::MAX);
    let first = (0..h).find(|&r| filled(r)).ok_or(LidarPanoramaError::NoFinitePoints)?;
    let last = (0..h).rev().find(|&r| filled(r)).unwrap_or(first);
    // A margin of a few rows so that the picks at the band's edges are not on the border.
    let (row0, row1) = (first.saturating_sub(4), (last + 5).min(h));
    let pixels =
        (row0..row1)
            .flat_map(|r| (0..w).map(move |c| r * w + c))
            .map(|k| {
                if pano.point_index[k] == u32::MAX {
                    Color32::from_gray(12)
                } else {
                    turbo(pano.image.data[k])
                }
            })
            .collect();
    let image = Arc::new(ColorImage::new([w, row1 - row0], pixels));
    Ok(LidarPanorama { image, row0: row0 as u32, pano })
}

#[cfg(test)]
mod tests {
    use glam::DVec3;
    use humanoidpano::Isometry3;

    use super::super::tests::ring;
    use super::*;
    use crate::panorama::tests::frame_with;

    #[test]
    fn lidar_panorama_is_cropped_to_the_scan_and_picks_points() {
        let frame = frame_with(&ring(), Some(Isometry3::IDENTITY));
        let lidar = prepare_lidar_panorama(&frame, 256).unwrap();
        let [w, h] = lidar.shown_size();
        assert_eq!(w, 256);
        assert!(h < 20, "a flat ring fills a few rows of 128, got {h}");
        // The point straight ahead on the near box: the pick returns one of the box's points.
        let (u, v) = lidar.equirect().direction_to_pixel(DVec3::new(1.5, 0.0, 0.2));
        let k = lidar.pano.pick(u, v, 2).unwrap();
        assert!(k >= 720, "the near box hides the ring behind it, got point {k}");
        let mut empty = frame.clone();
        empty.frame.scan = None;
        assert_eq!(prepare_lidar_panorama(&empty, 256), Err(LidarPanoramaError::NoScan));
    }
}
