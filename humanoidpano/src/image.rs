//! Minimal in-memory images (interleaved RGB8, interleaved f32, sparse range depth) and a bilinear sampler
//! that wraps columns and clamps rows. No file formats, no colour management.

use crate::equirect::Equirect;
use crate::error::{Error, Result, checked_area};

/// An interleaved 8-bit RGB image, row-major, row 0 at the top.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct RgbImage {
    pub width: u32,
    pub height: u32,
    /// `width * height * 3` bytes.
    pub data: Vec<u8>,
}

/// An interleaved f32 image with `channels` channels per pixel, row-major.
#[derive(Clone, Debug, PartialEq)]
pub struct ImageF32 {
    pub width: u32,
    pub height: u32,
    pub channels: u32,
    /// `width * height * channels` values.
    pub data: Vec<f32>,
}

/// A panoramic range image: per pixel the Euclidean distance (metres) from the `pano` origin along the
/// pixel's ray; 0 means no measurement. This is the depth input D of the model.
#[derive(Clone, Debug, PartialEq)]
pub struct DepthImage {
    pub width: u32,
    pub height: u32,
    /// `width * height` ranges in metres, 0 = empty.
    pub depth_m: Vec<f32>,
}

impl RgbImage {
    /// A black image; errors if empty or above [`crate::error::MAX_PIXELS`].
    pub fn new(width: u32, height: u32) -> Result<Self> {
        let n = checked_area("rgb image", width as usize, height as usize)?;
        Ok(Self { width, height, data: vec![0; n * 3] })
    }

    /// Wraps existing bytes, checking their length.
    pub fn from_raw(width: u32, height: u32, data: Vec<u8>) -> Result<Self> {
        let n = checked_area("rgb image", width as usize, height as usize)?;
        check_len("rgb image data", n * 3, data.len())?;
        Ok(Self { width, height, data })
    }

    pub fn equirect(&self) -> Equirect {
        Equirect::new(self.width, self.height)
    }

    /// The pixel at (column, row), `None` outside the image.
    pub fn get(&self, column: u32, row: u32) -> Option<[u8; 3]> {
        if column >= self.width || row >= self.height {
            return None;
        }
        let k = (row as usize * self.width as usize + column as usize) * 3;
        let p = self.data.get(k..k + 3)?;
        Some([p[0], p[1], p[2]])
    }

    /// Converts to f32 channels in [0, 255].
    pub fn to_f32(&self) -> ImageF32 {
        ImageF32 {
            width: self.width,
            height: self.height,
            channels: 3,
            data: self.data.iter().map(|&b| b as f32).collect(),
        }
    }

    /// Bilinear sample at continuous (u, v) (pixel centres at i + 0.5), columns wrap, rows clamp.
    pub fn sample_bilinear(&self, u: f32, v: f32) -> [f32; 3] {
        let mut out = [0.0; 3];
        sample_bilinear_into(&self.data, self.width, self.height, 3, u, v, &mut out);
        out
    }
}

impl ImageF32 {
    /// A zero image; errors if empty, above the pixel cap, or with no channels.
    pub fn new(width: u32, height: u32, channels: u32) -> Result<Self> {
        let n = checked_area("f32 image", width as usize, height as usize)?;
        let len = checked_area("f32 image channels", n, channels as usize)?;
        Ok(Self { width, height, channels, data: vec![0.0; len] })
    }

    /// Wraps existing values, checking their length.
    pub fn from_raw(width: u32, height: u32, channels: u32, data: Vec<f32>) -> Result<Self> {
        let n = checked_area("f32 image", width as usize, height as usize)?;
        let len = checked_area("f32 image channels", n, channels as usize)?;
        check_len("f32 image data", len, data.len())?;
        Ok(Self { width, height, channels, data })
    }

    pub fn equirect(&self) -> Equirect {
        Equirect::new(self.width, self.height)
    }

    /// Converts a 3-channel image in [0, 255] to RGB8 (rounded, clamped).
    pub fn to_rgb8(&self) -> Result<RgbImage> {
        if self.channels != 3 {
            return Err(Error::InvalidParameter {
                name: "channels",
                value: self.channels as f64,
                reason: "RGB8 needs 3 channels",
            });
        }
        let data = self.data.iter().map(|&x| x.round().clamp(0.0, 255.0) as u8).collect();
        RgbImage::from_raw(self.width, self.height, data)
    }

    /// Bilinear sample of every channel into `out` (length `channels`), columns wrap, rows clamp.
    pub fn sample_bilinear_into(&self, u: f32, v: f32, out: &mut [f32]) {
        sample_bilinear_into(&self.data, self.width, self.height, self.channels as usize, u, v, out);
    }
}

impl DepthImage {
    /// An empty (all-zero) depth image; errors if empty or above the pixel cap.
    pub fn new(width: u32, height: u32) -> Result<Self> {
        let n = checked_area("depth image", width as usize, height as usize)?;
        Ok(Self { width, height, depth_m: vec![0.0; n] })
    }

    /// Wraps existing ranges, checking their length.
    pub fn from_raw(width: u32, height: u32, depth_m: Vec<f32>) -> Result<Self> {
        let n = checked_area("depth image", width as usize, height as usize)?;
        check_len("depth image data", n, depth_m.len())?;
        Ok(Self { width, height, depth_m })
    }

    pub fn equirect(&self) -> Equirect {
        Equirect::new(self.width, self.height)
    }

    /// Range at (column, row); `None` outside the image or where empty.
    pub fn get(&self, column: u32, row: u32) -> Option<f32> {
        if column >= self.width || row >= self.height {
            return None;
        }
        let d = *self.depth_m.get(row as usize * self.width as usize + column as usize)?;
        (d > 0.0).then_some(d)
    }

    /// Number of non-empty pixels.
    pub fn valid_count(&self) -> usize {
        self.depth_m.iter().filter(|&&d| d > 0.0).count()
    }

    /// Clears every pixel to empty, keeping the allocation.
    pub fn clear(&mut self) {
        self.depth_m.fill(0.0);
    }

    /// Bilinear sample over the valid neighbours only (weights renormalised), so that empty pixels do not
    /// pull the range towards 0; 0 when no neighbour is valid. Columns wrap, rows clamp.
    pub fn sample_valid_bilinear(&self, u: f32, v: f32) -> f32 {
        let Some(taps) = bilinear_taps(self.width, self.height, u, v) else {
            return 0.0;
        };
        let mut sum = 0.0;
        let mut weight = 0.0;
        for (index, w) in taps {
            let d = self.depth_m.get(index).copied().unwrap_or(0.0);
            if d > 0.0 && w > 0.0 {
                sum += w * d;
                weight += w;
            }
        }
        if weight > 1e-6 { sum / weight } else { 0.0 }
    }

    /// Range at the pixel containing (u, v) (columns wrap, rows clamp); 0 if empty.
    pub fn sample_nearest(&self, u: f32, v: f32) -> f32 {
        match self.equirect().pixel_of(u as f64, v as f64) {
            Some((c, r)) => self.get(c, r).unwrap_or(0.0),
            None => 0.0,
        }
    }
}

pub(crate) fn check_len(what: &'static str, expected: usize, actual: usize) -> Result<()> {
    if expected == actual { Ok(()) } else { Err(Error::LengthMismatch { what, expected, actual }) }
}

/// The four (pixel index, weight) taps of a bilinear sample at continuous (u, v) with pixel centres at
/// i + 0.5: columns wrap modulo `width`, rows clamp. `None` for non-finite input or an empty image.
#[inline]
pub(crate) fn bilinear_taps(width: u32, height: u32, u: f32, v: f32) -> Option<[(usize, f32); 4]> {
    if !(u.is_finite() && v.is_finite()) || width == 0 || height == 0 {
        return None;
    }
    let w = width as i64;
    let h = height as i64;
    let x = u - 0.5;
    let y = v - 0.5;
    let x0f = x.floor();
    let y0f = y.floor();
    let fx = x - x0f;
    let fy = y - y0f;
    let x0 = (x0f as i64).rem_euclid(w);
    let x1 = (x0 + 1) % w;
    let y0 = (y0f as i64).clamp(0, h - 1);
    let y1 = (y0f as i64 + 1).clamp(0, h - 1);
    let row0 = (y0 * w) as usize;
    let row1 = (y1 * w) as usize;
    Some([
        (row0 + x0 as usize, (1.0 - fx) * (1.0 - fy)),
        (row0 + x1 as usize, fx * (1.0 - fy)),
        (row1 + x0 as usize, (1.0 - fx) * fy),
        (row1 + x1 as usize, fx * fy),
    ])
}

/// Bilinear sample of an interleaved buffer; writes `out.len().min(channels)` channels, zeros when the
/// sample is undefined.
#[inline]
pub(crate) fn sample_bilinear_into<T: Copy + Into<f32>>(
    data: &[T],
    width: u32,
    height: u32,
    channels: usize,
    u: f32,
    v: f32,
    out: &mut [f32],
) {
    out.fill(0.0);
    let Some(taps) = bilinear_taps(width, height, u, v) else {
        return;
    };
    let n = out.len().min(channels);
    for (index, w) in taps {
        let base = index * channels;
        if let Some(px) = data.get(base..base + n) {
            for (o, &x) in out.iter_mut().zip(px) {
                *o += w * x.into();
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bilinear_wraps_columns_and_clamps_rows() {
        // 4 x 2 grey ramp 0, 10, 20, 30 on both rows.
        let data: Vec<u8> = [0u8, 10, 20, 30, 0, 10, 20, 30].iter().flat_map(|&g| [g, g, g]).collect();
        let img = RgbImage::from_raw(4, 2, data).unwrap();
        assert_eq!(img.sample_bilinear(0.5, 0.5), [0.0; 3]);
        assert_eq!(img.sample_bilinear(1.0, 0.5), [5.0; 3]);
        // Across the seam: halfway between column 3 (30) and column 0 (0).
        assert_eq!(img.sample_bilinear(4.0, 0.5), [15.0; 3]);
        assert_eq!(img.sample_bilinear(0.0, 1.5), [15.0; 3]);
        // Rows clamp above and below.
        assert_eq!(img.sample_bilinear(2.5, -3.0), [20.0; 3]);
        assert_eq!(img.sample_bilinear(2.5, 9.0), [20.0; 3]);
        assert_eq!(img.sample_bilinear(f32::NAN, 1.0), [0.0; 3]);
    }

    #[test]
    fn depth_sampling_ignores_empty_pixels() {
        let d = DepthImage::from_raw(4, 2, vec![2.0, 0.0, 0.0, 0.0, 4.0, 0.0, 0.0, 0.0]).unwrap();
        assert_eq!(d.sample_valid_bilinear(1.0, 1.0), 3.0);
        assert_eq!(d.sample_valid_bilinear(2.5, 0.5), 0.0);
        assert_eq!(d.sample_nearest(0.2, 1.7), 4.0);
        assert_eq!(d.valid_count(), 2);
    }

    #[test]
    fn sizes_are_checked() {
        assert!(RgbImage::new(0, 5).is_err());
        assert!(RgbImage::new(1 << 16, 1 << 16).is_err());
        assert!(RgbImage::from_raw(2, 2, vec![0; 11]).is_err());
        assert!(DepthImage::from_raw(2, 2, vec![0.0; 4]).is_ok());
        assert!(ImageF32::new(2, 2, 0).is_err());
    }
}
