//! Rotation of panoramas on the sphere by R(pitch, roll, yaw) with bilinear resampling (the paper's Table 3
//! noise), for RGB, f32 and depth images. No augmentation policy, no randomness.

use glam::{DMat3, Vec3};
use rayon::prelude::*;

use crate::equirect::Equirect;
use crate::fastmath::atan2_f32;
use crate::image::{DepthImage, ImageF32, RgbImage, bilinear_taps, sample_bilinear_into};

/// R(pitch, roll, yaw) = Rz(yaw) Ry(pitch) Rx(roll), radians (the ZYX order of
/// [`crate::Isometry3::from_yaw_pitch_roll`]). The paper's noise is `sphere_rotation(alpha, beta, 0)`.
pub fn sphere_rotation(pitch_rad: f64, roll_rad: f64, yaw_rad: f64) -> DMat3 {
    DMat3::from_rotation_z(yaw_rad) * DMat3::from_rotation_y(pitch_rad) * DMat3::from_rotation_x(roll_rad)
}

/// How a depth panorama is resampled.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum DepthResampling {
    /// Bilinear over the valid neighbours only (weights renormalised): right for dense depth.
    #[default]
    ValidBilinear,
    /// Forward splatting of every valid source pixel's ray into the output with a z-buffer: keeps sparse
    /// LiDAR depth sparse instead of smearing or dropping points.
    Splat,
}

/// Per output pixel the source coordinate: output direction d samples the input at R^T d.
/// `f(row, us, vs)` receives one output row's source coordinates.
struct SourceMap {
    equirect: Equirect,
    /// Per column (cos phi, sin phi) of the output pixel centres.
    columns: Vec<(f32, f32)>,
    source_from_output: [Vec3; 3],
}

impl SourceMap {
    fn new(equirect: Equirect, rotation: DMat3) -> Self {
        let columns = (0..equirect.width)
            .map(|c| {
                let (s, co) = equirect.u_to_phi(c as f64 + 0.5).sin_cos();
                (co as f32, s as f32)
            })
            .collect();
        let rt = rotation.transpose().as_mat3();
        Self { equirect, columns, source_from_output: [rt.x_axis, rt.y_axis, rt.z_axis] }
    }

    /// Source coordinates (u, v) of output row `row` into `us`, `vs` (length W).
    fn row(&self, row: u32, us: &mut [f32], vs: &mut [f32]) {
        let (sin_l, cos_l) = self.equirect.v_to_lat(row as f64 + 0.5).sin_cos();
        let [a, b, c] = self.source_from_output;
        let a = a * cos_l as f32;
        let b = b * cos_l as f32;
        let c = c * sin_l as f32;
        let w = self.equirect.width as f32;
        let h = self.equirect.height as f32;
        for ((u, v), &(cp, sp)) in us.iter_mut().zip(vs.iter_mut()).zip(&self.columns) {
            let s = a * cp + b * sp + c;
            let phi = atan2_f32(s.y, s.x);
            let lat = atan2_f32(s.z, (s.x * s.x + s.y * s.y).sqrt());
            let u_raw = w * (0.5 - phi * (1.0 / std::f32::consts::TAU));
            *u = if u_raw >= w { u_raw - w } else { u_raw };
            *v = h * (0.5 - lat * (1.0 / std::f32::consts::PI));
        }
    }
}

/// Rotates an RGB panorama: output pixel with direction d takes the bilinear sample of `src` at R^T d.
pub fn rotate_rgb(src: &RgbImage, rotation: DMat3) -> RgbImage {
    let map = SourceMap::new(src.equirect(), rotation);
    let w = src.width as usize;
    let mut out = src.clone();
    out.data.par_chunks_mut(w * 3).enumerate().for_each(|(row, out_row)| {
        let mut us = vec![0.0; w];
        let mut vs = vec![0.0; w];
        map.row(row as u32, &mut us, &mut vs);
        for ((px, &u), &v) in out_row.chunks_exact_mut(3).zip(&us).zip(&vs) {
            let mut acc = [0.0f32; 3];
            if let Some(taps) = bilinear_taps(src.width, src.height, u, v) {
                for (index, weight) in taps {
                    if let Some(s) = src.data.get(index * 3..index * 3 + 3) {
                        acc[0] += weight * s[0] as f32;
                        acc[1] += weight * s[1] as f32;
                        acc[2] += weight * s[2] as f32;
                    }
                }
            }
            for (o, a) in px.iter_mut().zip(acc) {
                *o = (a + 0.5).clamp(0.0, 255.0) as u8;
            }
        }
    });
    out
}

/// Rotates an f32 panorama of any channel count (bilinear).
pub fn rotate_f32(src: &ImageF32, rotation: DMat3) -> ImageF32 {
    let map = SourceMap::new(src.equirect(), rotation);
    let w = src.width as usize;
    let ch = src.channels as usize;
    let mut out = src.clone();
    out.data.par_chunks_mut(w * ch).enumerate().for_each(|(row, out_row)| {
        let mut us = vec![0.0; w];
        let mut vs = vec![0.0; w];
        map.row(row as u32, &mut us, &mut vs);
        for ((px, &u), &v) in out_row.chunks_exact_mut(ch).zip(&us).zip(&vs) {
            sample_bilinear_into(&src.data, src.width, src.height, ch, u, v, px);
        }
    });
    out
}

/// Rotates a range panorama. Ranges are distances from the camera centre, which a rotation about that
/// centre leaves unchanged, so only the pixel positions move.
pub fn rotate_depth(src: &DepthImage, rotation: DMat3, mode: DepthResampling) -> DepthImage {
    match mode {
        DepthResampling::ValidBilinear => {
            let map = SourceMap::new(src.equirect(), rotation);
            let w = src.width as usize;
            let mut out = src.clone();
            out.depth_m.par_chunks_mut(w).enumerate().for_each(|(row, out_row)| {
                let mut us = vec![0.0; w];
                let mut vs = vec![0.0; w];
                map.row(row as u32, &mut us, &mut vs);
                for ((d, &u), &v) in out_row.iter_mut().zip(&us).zip(&vs) {
                    *d = src.sample_valid_bilinear(u, v);
                }
            });
            out
        }
        DepthResampling::Splat => {
            let e = src.equirect();
            let mut out = src.clone();
            out.clear();
            let w = src.width as usize;
            for (k, &r) in src.depth_m.iter().enumerate() {
                if !(r > 0.0 && r.is_finite()) {
                    continue;
                }
                let (col, row) = ((k % w) as u32, (k / w) as u32);
                let d = rotation * e.pixel_centre_direction(col, row);
                let (u, v) = e.direction_to_pixel(d);
                if let Some((c, rr)) = e.pixel_of(u, v)
                    && let Some(o) = out.depth_m.get_mut(rr as usize * w + c as usize)
                    && (*o == 0.0 || r < *o)
                {
                    *o = r;
                }
            }
            out
        }
    }
}

/// Peak signal-to-noise ratio (dB, peak 255) between two RGB images over rows `[row_start, row_end)`;
/// `None` if the shapes differ or the range is empty; infinite for identical images.
pub fn psnr_rows(a: &RgbImage, b: &RgbImage, row_start: u32, row_end: u32) -> Option<f64> {
    if a.width != b.width || a.height != b.height || row_start >= row_end.min(a.height) {
        return None;
    }
    let stride = a.width as usize * 3;
    let range = row_start as usize * stride..row_end.min(a.height) as usize * stride;
    let (pa, pb) = (a.data.get(range.clone())?, b.data.get(range)?);
    let sse: f64 = pa.iter().zip(pb).map(|(&x, &y)| (x as f64 - y as f64).powi(2)).sum();
    let mse = sse / pa.len() as f64;
    Some(10.0 * (255.0f64 * 255.0 / mse).log10())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn textured(width: u32, height: u32) -> RgbImage {
        let mut img = RgbImage::new(width, height).unwrap();
        let e = img.equirect();
        for row in 0..height {
            for col in 0..width {
                // A smooth texture defined on the sphere (so that it is continuous across seam and poles).
                let d = e.pixel_centre_direction(col, row);
                let k = (row as usize * width as usize + col as usize) * 3;
                img.data[k] = (127.5 + 100.0 * (5.0 * d.x + 3.0 * d.z).sin()) as u8;
                img.data[k + 1] = (127.5 + 100.0 * (4.0 * d.y - 2.0 * d.x).cos()) as u8;
                img.data[k + 2] = (127.5 + 100.0 * (6.0 * d.z * d.y).sin()) as u8;
            }
        }
        img
    }

    #[test]
    fn identity_rotation_is_exact_and_yaw_is_a_column_roll() {
        let img = textured(64, 32);
        assert_eq!(rotate_rgb(&img, DMat3::IDENTITY), img);
        // Yaw by +90 deg: content moves W/4 columns towards smaller u.
        let yawed = rotate_rgb(&img, sphere_rotation(0.0, 0.0, std::f64::consts::FRAC_PI_2));
        for row in 0..32 {
            for col in 0..64 {
                assert_eq!(yawed.get((col + 64 - 16) % 64, row), img.get(col, row), "({col}, {row})");
            }
        }
    }

    #[test]
    fn pitch_moves_the_forward_point_down() {
        // Pitch about +y by +30 deg tilts +x towards -z: the forward pixel appears below the horizon.
        let e = Equirect::new(360, 180);
        let mut depth = DepthImage::new(360, 180).unwrap();
        depth.depth_m[90 * 360 + 180] = 5.0;
        let r = sphere_rotation(30f64.to_radians(), 0.0, 0.0);
        let out = rotate_depth(&depth, r, DepthResampling::Splat);
        let (u, v) = e.direction_to_pixel(r * e.pixel_centre_direction(180, 90));
        assert!(v > 90.0 + 29.0);
        assert_eq!(out.get(u as u32, v as u32), Some(5.0));
        assert_eq!(out.valid_count(), 1);
        let dense = rotate_depth(
            &DepthImage::from_raw(360, 180, vec![2.0; 360 * 180]).unwrap(),
            r,
            Default::default(),
        );
        assert!(dense.depth_m.iter().all(|&d| (d - 2.0).abs() < 1e-5));
    }

    #[test]
    fn rotation_then_inverse_restores_the_panorama() {
        let img = textured(512, 256);
        let r = sphere_rotation(0.15, -0.1, 0.3);
        let back = rotate_rgb(&rotate_rgb(&img, r), r.transpose());
        let psnr = psnr_rows(&img, &back, 16, 240).unwrap();
        assert!(psnr >= 40.0, "interior PSNR {psnr:.1} dB");
        let f = img.to_f32();
        let back_f = rotate_f32(&rotate_f32(&f, r), r.transpose()).to_rgb8().unwrap();
        assert!(psnr_rows(&img, &back_f, 16, 240).unwrap() >= 40.0);
    }
}
