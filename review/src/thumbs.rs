//! The report's thumbnails: a frame's panorama at a small width with its LiDAR scan projected at the recorded
//! extrinsic, coloured by range with the viewer's turbo scale, as base64 JPEG. Draws into memory only.

use base64::Engine as _;
use humanoidpano::{Equirect, Isometry3, palette};
use image::{RgbImage, imageops};
use recording::frames::Frame;

/// JPEG quality of the thumbnails (small files in a self-contained report).
const JPEG_QUALITY: u8 = 80;

/// Why a thumbnail could not be drawn.
#[derive(Debug, thiserror::Error)]
pub enum ThumbError {
    #[error("decoding the panorama: {0}")]
    Decode(#[from] recording::Error),
    #[error("the decoded panorama's buffer does not match its size")]
    Size,
    #[error("encoding the thumbnail: {0}")]
    Encode(#[from] image::ImageError),
}

/// `frame`'s panorama at `width_px` (height half of it) with its scan drawn at `pano_from_lidar` (the
/// recorded extrinsic; without one, the panorama alone).
pub fn thumbnail(
    frame: &Frame,
    pano_from_lidar: Option<&Isometry3>,
    width_px: u32,
) -> Result<RgbImage, ThumbError> {
    let rgb = frame.pano.to_rgb8()?;
    let full = RgbImage::from_raw(rgb.width, rgb.height, rgb.data).ok_or(ThumbError::Size)?;
    let width = width_px.clamp(16, full.width().max(16));
    let mut small = imageops::thumbnail(&full, width, (width / 2).max(1));
    if let (Some(scan), Some(pano_from_lidar)) = (&frame.scan, pano_from_lidar) {
        draw_points(&mut small, &scan.points, pano_from_lidar);
    }
    Ok(small)
}

/// Projects `points` (in the LiDAR frame) into `image` (an equirectangular panorama), far points first so
/// near ones stay on top.
pub fn draw_points(image: &mut RgbImage, points: &[humanoidpano::LidarPoint], pano_from_lidar: &Isometry3) {
    let equirect = Equirect::new(image.width(), image.height());
    let (min_m, max_m) = palette::RANGE_LIMITS_M;
    let mut projected: Vec<(f32, u32, u32)> = points
        .iter()
        .filter_map(|p| {
            let in_pano = pano_from_lidar.transform_point(p.position.as_dvec3());
            let range_m = in_pano.length() as f32;
            if !(range_m.is_finite() && range_m > min_m) {
                return None;
            }
            let (u, v) = equirect.direction_to_pixel(in_pano);
            (u.is_finite() && v.is_finite()).then(|| {
                let col = equirect.wrap_column(u.floor() as i64);
                let row = (v.floor().max(0.0) as u32).min(image.height() - 1);
                (range_m, col, row)
            })
        })
        .collect();
    projected.sort_by(|a, b| b.0.total_cmp(&a.0));
    for (range_m, col, row) in projected {
        let colour = image::Rgb(palette::turbo_range(range_m, min_m, max_m));
        image.put_pixel(col, row, colour);
        if col + 1 < image.width() {
            image.put_pixel(col + 1, row, colour);
        }
    }
}

/// `image` as JPEG, base64 (the report's `data:image/jpeg;base64,` payload).
pub fn jpeg_base64(image: &RgbImage) -> Result<String, ThumbError> {
    let mut jpeg = Vec::new();
    image::codecs::jpeg::JpegEncoder::new_with_quality(&mut jpeg, JPEG_QUALITY).encode_image(image)?;
    Ok(base64::engine::general_purpose::STANDARD.encode(jpeg))
}

#[cfg(test)]
mod tests {
    use glam::{DVec3, Vec3};
    use humanoidpano::LidarPoint;

    use super::*;

    #[test]
    fn a_point_straight_ahead_lands_in_the_middle_column_in_range_colour() {
        let mut image = RgbImage::new(64, 32);
        let point = |x: f32, y: f32, z: f32| LidarPoint {
            position: Vec3::new(x, y, z),
            intensity: 0.0,
            time_offset_ns: 0,
        };
        // 5 m ahead on the horizon, and one inside the minimum range (the robot's body) that is not drawn.
        draw_points(&mut image, &[point(5.0, 0.0, 0.0), point(0.01, 0.0, 0.0)], &Isometry3::IDENTITY);
        let equirect = Equirect::new(64, 32);
        let (u, v) = equirect.direction_to_pixel(DVec3::X);
        let (col, row) = (u.floor() as u32, v.floor() as u32);
        let (min_m, max_m) = palette::RANGE_LIMITS_M;
        assert_eq!(image.get_pixel(col, row).0, palette::turbo_range(5.0, min_m, max_m));
        let drawn = image.pixels().filter(|p| p.0 != [0, 0, 0]).count();
        assert_eq!(drawn, 2, "one point, two pixels wide");
        let encoded = jpeg_base64(&image).unwrap();
        let bytes = base64::engine::general_purpose::STANDARD.decode(encoded).unwrap();
        assert_eq!(&bytes[..2], &[0xFF, 0xD8], "a JPEG");
    }
}
