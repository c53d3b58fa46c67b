//! The equirectangular camera model of `conventions.md`: direction <-> continuous pixel, column wrap,
//! `pano_optical` conversions, the paper's Eq. 2 spherical coordinates and Eq. 5 indexing. No images, no I/O.

use std::f64::consts::{PI, TAU};

use glam::{DMat3, DVec3, Vec3};
use serde::{Deserialize, Serialize};

use crate::geometry::Isometry3;

/// Rotation `pano_from_pano_optical`: its columns are the optical axes in `pano`
/// (optical x = -y_pano, optical y = -z_pano, optical z = x_pano).
pub const PANO_FROM_PANO_OPTICAL: DMat3 =
    DMat3::from_cols(DVec3::new(0.0, -1.0, 0.0), DVec3::new(0.0, 0.0, -1.0), DVec3::new(1.0, 0.0, 0.0));

/// `pano_from_pano_optical` as a rigid transform (pure rotation, same origin).
pub fn pano_from_pano_optical() -> Isometry3 {
    Isometry3::from_rotation(glam::DQuat::from_mat3(&PANO_FROM_PANO_OPTICAL))
}

/// A direction or point expressed in `pano_optical`, mapped into `pano`.
pub fn optical_to_pano(point_in_optical: DVec3) -> DVec3 {
    PANO_FROM_PANO_OPTICAL * point_in_optical
}

/// A direction or point expressed in `pano`, mapped into `pano_optical`.
pub fn pano_to_optical(point_in_pano: DVec3) -> DVec3 {
    PANO_FROM_PANO_OPTICAL.transpose() * point_in_pano
}

/// The paper's Eq. 2 spherical coordinates of a point in `pano`.
///
/// `phi` is the azimuth atan2(y, x) in (-pi, pi] (counter-clockwise from +x, i.e. towards the robot's left),
/// `theta` the polar angle from +z, acos(z / rho) in [0, pi] (so theta = pi/2 - latitude). The literal
/// arctan form of Eq. 2 loses the quadrant; this is the quadrant-correct equivalent.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct SphericalCoords {
    pub phi: f64,
    pub theta: f64,
}

impl SphericalCoords {
    /// Spherical coordinates of `point_in_pano`; `None` for the origin or a non-finite point.
    pub fn from_point(point_in_pano: impl Into<DVec3>) -> Option<Self> {
        let p: DVec3 = point_in_pano.into();
        let rho = p.length();
        if !(rho.is_finite() && rho > 0.0) {
            return None;
        }
        let phi = p.y.atan2(p.x);
        // atan2 of (horizontal, z) equals acos(z / rho) but keeps full precision near the poles.
        let theta = p.x.hypot(p.y).atan2(p.z);
        Some(Self { phi, theta })
    }

    /// The unit direction in `pano` with these angles.
    pub fn to_direction(self) -> DVec3 {
        let (sin_t, cos_t) = self.theta.sin_cos();
        let (sin_p, cos_p) = self.phi.sin_cos();
        DVec3::new(sin_t * cos_p, sin_t * sin_p, cos_t)
    }

    /// The azimuth in the paper's Eq. 5 range [0, 2 pi).
    pub fn phi_0_2pi(self) -> f64 {
        let phi = self.phi.rem_euclid(TAU);
        if phi >= TAU { 0.0 } else { phi }
    }

    /// Latitude pi/2 - theta, as in `conventions.md`.
    pub fn latitude(self) -> f64 {
        PI / 2.0 - self.theta
    }
}

/// The paper's Eq. 5 feature-map index (I_h, I_w) = (row, column), exact ceil form.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct PaperIndex {
    pub i_h: i64,
    pub i_w: i64,
}

/// An equirectangular image (or feature map) of `width` x `height` pixels, normally `width = 2 * height`.
///
/// Pixel (i, j) = (column, row) covers [i, i+1) x [j, j+1). Columns are periodic (the 0 / W seam is the
/// robot's back), rows clamp. With zero width or height every coordinate is NaN or infinite, never a panic.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub struct Equirect {
    pub width: u32,
    pub height: u32,
}

impl Equirect {
    pub fn new(width: u32, height: u32) -> Self {
        Self { width, height }
    }

    /// A 2:1 image of the given height.
    pub fn from_height(height: u32) -> Self {
        Self { width: height.saturating_mul(2), height }
    }

    pub fn pixel_count(&self) -> usize {
        self.width as usize * self.height as usize
    }

    /// Continuous pixel (u, v) of a direction in `pano` (need not be unit). u is in [0, W), v in [0, H].
    /// The zero vector maps to the image centre (azimuth 0, latitude 0).
    pub fn direction_to_pixel(&self, direction_in_pano: impl Into<DVec3>) -> (f64, f64) {
        let d: DVec3 = direction_in_pano.into();
        let phi = d.y.atan2(d.x);
        let lat = d.z.atan2(d.x.hypot(d.y));
        (self.phi_to_u(phi), self.lat_to_v(lat))
    }

    /// Single-precision variant of [`Self::direction_to_pixel`] (same formulas, libm f32 functions).
    pub fn direction_to_pixel_f32(&self, direction_in_pano: Vec3) -> (f32, f32) {
        let d = direction_in_pano;
        let w = self.width as f32;
        let h = self.height as f32;
        let phi = d.y.atan2(d.x);
        let lat = d.z.atan2(d.x.hypot(d.y));
        let u = w * (0.5 - phi / std::f32::consts::TAU);
        let v = h * (0.5 - lat / std::f32::consts::PI);
        (wrap_f32(u, w), v)
    }

    /// Unit direction in `pano` of continuous pixel (u, v). u is taken modulo W; v is not clamped.
    pub fn pixel_to_direction(&self, u: f64, v: f64) -> DVec3 {
        let phi = self.u_to_phi(u);
        let lat = self.v_to_lat(v);
        let (sin_l, cos_l) = lat.sin_cos();
        let (sin_p, cos_p) = phi.sin_cos();
        DVec3::new(cos_l * cos_p, cos_l * sin_p, sin_l)
    }

    /// Unit direction of the centre of pixel (column i, row j).
    pub fn pixel_centre_direction(&self, column: u32, row: u32) -> DVec3 {
        self.pixel_to_direction(column as f64 + 0.5, row as f64 + 0.5)
    }

    /// u = W (0.5 - phi / 2 pi), wrapped into [0, W).
    pub fn phi_to_u(&self, phi: f64) -> f64 {
        self.wrap_u(self.width as f64 * (0.5 - phi / TAU))
    }

    /// v = H (0.5 - lat / pi).
    pub fn lat_to_v(&self, lat: f64) -> f64 {
        self.height as f64 * (0.5 - lat / PI)
    }

    /// phi = 2 pi (0.5 - u / W), in (-pi, pi] for u in [0, W).
    pub fn u_to_phi(&self, u: f64) -> f64 {
        TAU * (0.5 - self.wrap_u(u) / self.width as f64)
    }

    /// lat = pi (0.5 - v / H).
    pub fn v_to_lat(&self, v: f64) -> f64 {
        PI * (0.5 - v / self.height as f64)
    }

    /// u modulo W, in [0, W).
    pub fn wrap_u(&self, u: f64) -> f64 {
        wrap_f64(u, self.width as f64)
    }

    /// Column index modulo W (any integer, including negative).
    pub fn wrap_column(&self, column: i64) -> u32 {
        if self.width == 0 {
            return 0;
        }
        column.rem_euclid(self.width as i64) as u32
    }

    /// Row index clamped to [0, H - 1].
    pub fn clamp_row(&self, row: i64) -> u32 {
        row.clamp(0, self.height.saturating_sub(1) as i64) as u32
    }

    /// The pixel (column, row) containing continuous (u, v): column wraps, row clamps. `None` if either
    /// coordinate is not finite or the image is empty.
    pub fn pixel_of(&self, u: f64, v: f64) -> Option<(u32, u32)> {
        if !(u.is_finite() && v.is_finite()) || self.width == 0 || self.height == 0 {
            return None;
        }
        Some((self.wrap_column(u.floor() as i64), self.clamp_row(v.floor() as i64)))
    }

    /// Continuous pixel of Eq. 2 spherical coordinates in our convention: u = W (0.5 - phi / 2 pi),
    /// v = H theta / pi.
    pub fn spherical_to_pixel(&self, s: SphericalCoords) -> (f64, f64) {
        (self.phi_to_u(s.phi), self.height as f64 * s.theta / PI)
    }

    /// Eq. 2 spherical coordinates of a continuous pixel.
    pub fn pixel_to_spherical(&self, u: f64, v: f64) -> SphericalCoords {
        SphericalCoords { phi: self.u_to_phi(u), theta: PI * v / self.height as f64 }
    }

    /// Continuous pixel (u, v) of a direction given in `pano_optical`, by the optical formulas
    /// lon = atan2(x_o, z_o), lat = -asin(y_o), u = W (0.5 + lon / 2 pi), v = H (0.5 - lat / pi).
    /// Identical to `direction_to_pixel(optical_to_pano(d))`.
    pub fn optical_direction_to_pixel(&self, direction_in_optical: DVec3) -> (f64, f64) {
        let d = direction_in_optical;
        let lon = d.x.atan2(d.z);
        let lat = (-d.y).atan2(d.x.hypot(d.z));
        (self.wrap_u(self.width as f64 * (0.5 + lon / TAU)), self.lat_to_v(lat))
    }

    /// Unit direction in `pano_optical` of continuous pixel (u, v).
    pub fn pixel_to_optical_direction(&self, u: f64, v: f64) -> DVec3 {
        pano_to_optical(self.pixel_to_direction(u, v))
    }

    /// The paper's Eq. 5 continuous feature-map coordinates before the ceil, in its own labelling:
    /// (row, column) = (H Theta / pi, W Phi / (2 pi) - 0.5) with Phi in [0, 2 pi).
    pub fn paper_continuous(&self, s: SphericalCoords) -> (f64, f64) {
        let h = self.height as f64;
        let w = self.width as f64;
        (h * s.theta / PI, (s.phi_0_2pi() / PI - 1.0 / w) * w / 2.0)
    }

    /// The paper's exact Eq. 5 index: I_h = ceil(H Theta / pi), I_w = ceil((Phi / pi - 1 / W) W / 2), with
    /// Phi in [0, 2 pi). Use it only for checkpoints trained with it; it is biased by up to one pixel.
    /// `None` for non-finite input.
    pub fn paper_index(&self, s: SphericalCoords) -> Option<PaperIndex> {
        let (row, column) = self.paper_continuous(s);
        if !(row.is_finite() && column.is_finite()) {
            return None;
        }
        Some(PaperIndex { i_h: row.ceil() as i64, i_w: column.ceil() as i64 })
    }

    /// Converts a paper column coordinate (continuous, index space, `W Phi / 2 pi - 0.5`) into our u.
    /// The two labellings differ by a flip and a half-turn roll: u = W / 2 - (column + 0.5), modulo W.
    pub fn paper_column_to_u(&self, paper_column: f64) -> f64 {
        self.wrap_u(self.width as f64 / 2.0 - (paper_column + 0.5))
    }

    /// Converts a paper row coordinate (`H Theta / pi`) into our v (they coincide).
    pub fn paper_row_to_v(&self, paper_row: f64) -> f64 {
        paper_row
    }
}

/// x modulo period, in [0, period). Guards the float corner case where `rem_euclid` returns `period`.
pub fn wrap_f64(x: f64, period: f64) -> f64 {
    let r = x.rem_euclid(period);
    if r >= period { 0.0 } else { r }
}

/// f32 variant of [`wrap_f64`].
pub fn wrap_f32(x: f32, period: f32) -> f32 {
    let r = x.rem_euclid(period);
    if r >= period { 0.0 } else { r }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn axes_land_where_conventions_say() {
        let e = Equirect::new(2048, 1024);
        let close = |a: (f64, f64), b: (f64, f64)| (a.0 - b.0).abs() < 1e-9 && (a.1 - b.1).abs() < 1e-9;
        assert!(close(e.direction_to_pixel(DVec3::X), (1024.0, 512.0)));
        // Left of the robot is left of centre.
        assert!(close(e.direction_to_pixel(DVec3::Y), (512.0, 512.0)));
        assert!(close(e.direction_to_pixel(-DVec3::Y), (1536.0, 512.0)));
        // The back is the seam (phi = pi -> u = 0).
        assert!(close(e.direction_to_pixel(-DVec3::X), (0.0, 512.0)));
        assert!(close(e.direction_to_pixel(DVec3::Z), (1024.0, 0.0)));
        assert_eq!(e.direction_to_pixel(-DVec3::Z).1, 1024.0);
        assert!(close(e.direction_to_pixel(Vec3::X), (1024.0, 512.0)));
    }

    #[test]
    fn optical_frame_matches_pano_formulas() {
        let e = Equirect::new(400, 200);
        for d in [DVec3::new(0.3, -0.8, 0.2), DVec3::new(-1.0, 0.1, -0.4), DVec3::new(0.0, 1.0, 2.0)] {
            let a = e.direction_to_pixel(d);
            let b = e.optical_direction_to_pixel(pano_to_optical(d));
            assert!((a.0 - b.0).abs() < 1e-9 && (a.1 - b.1).abs() < 1e-9, "{a:?} {b:?}");
            assert!((optical_to_pano(pano_to_optical(d)) - d).length() < 1e-12);
        }
        // optical z looks along pano x; optical y (down) is -z_pano.
        assert!((optical_to_pano(DVec3::Z) - DVec3::X).length() < 1e-12);
        assert!((optical_to_pano(DVec3::Y) + DVec3::Z).length() < 1e-12);
        let t = pano_from_pano_optical();
        assert!((t.transform_point(DVec3::X) + DVec3::Y).length() < 1e-12);
    }

    #[test]
    fn paper_eq5_exact_small_cases() {
        let e = Equirect::new(8, 4);
        // Phi = 0 (forward), Theta = pi/2: I_h = ceil(2) = 2, I_w = ceil((0 - 1/8) * 4) = ceil(-0.5) = 0.
        let s = SphericalCoords::from_point(DVec3::X).unwrap();
        assert_eq!(e.paper_index(s), Some(PaperIndex { i_h: 2, i_w: 0 }));
        // Phi = pi/2 (left), Theta = pi/4: I_h = ceil(1) = 1, I_w = ceil((0.5 - 0.125) * 4) = ceil(1.5) = 2.
        let s = SphericalCoords::from_point(DVec3::new(0.0, 1.0, 1.0)).unwrap();
        assert!((s.theta - PI / 4.0).abs() < 1e-12);
        assert_eq!(e.paper_index(s), Some(PaperIndex { i_h: 1, i_w: 2 }));
        // Phi = -pi/2 (right) is 3 pi / 2 in the paper: I_w = ceil((1.5 - 0.125) * 4) = ceil(5.5) = 6.
        let s = SphericalCoords::from_point(DVec3::new(0.0, -1.0, 0.0)).unwrap();
        assert_eq!(e.paper_index(s).unwrap().i_w, 6);
        // The paper's continuous column maps onto ours.
        for p in [DVec3::new(0.2, 0.9, -0.3), DVec3::new(-0.7, -0.1, 0.5)] {
            let s = SphericalCoords::from_point(p).unwrap();
            let (row, col) = e.paper_continuous(s);
            let (u, v) = e.direction_to_pixel(p);
            assert!((e.paper_column_to_u(col) - u).abs() < 1e-9);
            assert!((e.paper_row_to_v(row) - v).abs() < 1e-9);
            assert!((s.to_direction() - p.normalize()).length() < 1e-12);
        }
        assert_eq!(SphericalCoords::from_point(DVec3::ZERO), None);
    }

    #[test]
    fn wrap_and_clamp() {
        let e = Equirect::new(10, 5);
        assert_eq!(e.wrap_column(-1), 9);
        assert_eq!(e.wrap_column(10), 0);
        assert_eq!(e.clamp_row(-3), 0);
        assert_eq!(e.clamp_row(7), 4);
        assert_eq!(e.wrap_u(-1e-18), 0.0);
        assert_eq!(e.pixel_of(-0.5, 5.0), Some((9, 4)));
        assert_eq!(e.pixel_of(f64::NAN, 1.0), None);
        assert_eq!(Equirect::new(0, 0).pixel_of(1.0, 1.0), None);
    }
}
