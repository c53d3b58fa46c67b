//! LiDAR -> panorama projection through `pano_from_lidar`: per-point pixels, the z-buffered depth image D,
//! per-point motion compensation, and depth -> pseudo point cloud. No file formats, no BEV logic.

use std::f32::consts::{PI, TAU};

use glam::{DVec3, Mat3, Vec3};

use crate::equirect::Equirect;
use crate::error::{Error, Result};
use crate::fastmath::atan2_f32;
use crate::geometry::Isometry3;
use crate::lidar::{LidarPoint, LidarScan};

pub use crate::image::DepthImage;

/// One LiDAR point seen from the panoramic camera.
///
/// `u`, `v` are continuous pixel coordinates of the projector's [`Equirect`] (u in [0, W)); `range_m` is the
/// distance from the `pano` origin. A rejected point has `visible == false`; its fields are still finite
/// (zeros where they cannot be computed).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct ProjectedPoint {
    pub u: f32,
    pub v: f32,
    pub range_m: f32,
    pub intensity: f32,
    pub visible: bool,
}

/// Which points the camera is taken to see.
///
/// A panorama sees the whole sphere, so by default only the range gate rejects points. The angular limits
/// let a caller mask a blind region (the mount below the camera, a robot head behind it): a point outside
/// `[min_latitude_rad, max_latitude_rad]` or with |azimuth| > `max_abs_azimuth_rad` is "behind the sensor".
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ProjectionOptions {
    /// Points closer than this to the camera centre (including zero range) are rejected.
    pub min_range_m: f32,
    pub max_range_m: f32,
    pub min_latitude_rad: f32,
    pub max_latitude_rad: f32,
    /// Half-width of the accepted azimuth window around +x (pi = everything).
    pub max_abs_azimuth_rad: f32,
}

impl Default for ProjectionOptions {
    fn default() -> Self {
        Self {
            min_range_m: 0.05,
            max_range_m: 200.0,
            min_latitude_rad: -PI / 2.0,
            max_latitude_rad: PI / 2.0,
            max_abs_azimuth_rad: PI,
        }
    }
}

impl ProjectionOptions {
    fn validate(&self) -> Result<()> {
        let Self { min_range_m, max_range_m, min_latitude_rad, max_latitude_rad, max_abs_azimuth_rad } =
            *self;
        let bad =
            |name, value: f32, reason| Err(Error::InvalidParameter { name, value: value as f64, reason });
        if !(min_range_m.is_finite() && min_range_m >= 0.0) {
            return bad("min_range_m", min_range_m, "must be finite and >= 0");
        }
        if max_range_m.is_nan() || max_range_m <= min_range_m {
            return bad("max_range_m", max_range_m, "must exceed min_range_m");
        }
        if min_latitude_rad.is_nan() || max_latitude_rad.is_nan() || min_latitude_rad > max_latitude_rad {
            return bad("min_latitude_rad", min_latitude_rad, "must not exceed max_latitude_rad");
        }
        if max_abs_azimuth_rad.is_nan() || max_abs_azimuth_rad <= 0.0 {
            return bad("max_abs_azimuth_rad", max_abs_azimuth_rad, "must be > 0");
        }
        Ok(())
    }
}

/// Projects LiDAR points into one equirectangular panorama.
///
/// The hot path is f32 with the polynomial [`atan2_f32`] (about 2.5e-7 rad). Together with the f32
/// transform (which loses relative precision for points close to the camera) and the f32 rounding of `u`
/// (half an ulp = 2.4e-4 px above u = 4096), the ray of (u, v) is within 1e-6 rad of the true one: measured
/// worst 6.7e-7 rad, i.e. 8.2e-4 px along a row and 4.2e-4 px in v at 7680 px width, over 300 000 random
/// points and extrinsics. Use [`Equirect::direction_to_pixel`] (f64) where calibration needs more.
#[derive(Clone, Copy, Debug)]
pub struct Projector {
    equirect: Equirect,
    pano_from_lidar: Isometry3,
    rotation: Mat3,
    translation: Vec3,
    options: ProjectionOptions,
}

impl Projector {
    pub fn new(equirect: Equirect, pano_from_lidar: Isometry3, options: ProjectionOptions) -> Result<Self> {
        options.validate()?;
        if equirect.width == 0 || equirect.height == 0 {
            return Err(Error::BadSize {
                what: "projector panorama",
                width: equirect.width as usize,
                height: equirect.height as usize,
                max_pixels: crate::error::MAX_PIXELS,
            });
        }
        let rotation = pano_from_lidar.rotation_matrix().as_mat3();
        let translation = pano_from_lidar.translation.as_vec3();
        Ok(Self { equirect, pano_from_lidar, rotation, translation, options })
    }

    pub fn equirect(&self) -> Equirect {
        self.equirect
    }

    pub fn pano_from_lidar(&self) -> Isometry3 {
        self.pano_from_lidar
    }

    pub fn options(&self) -> ProjectionOptions {
        self.options
    }

    /// The same projector for another panorama resolution.
    pub fn with_equirect(&self, equirect: Equirect) -> Result<Self> {
        Self::new(equirect, self.pano_from_lidar, self.options)
    }

    /// Projects one point given in the LiDAR frame.
    #[inline(always)]
    pub fn project_point(&self, point_in_lidar: Vec3, intensity: f32) -> ProjectedPoint {
        let (u, v, range_m, visible) = self.project_xyz(point_in_lidar.x, point_in_lidar.y, point_in_lidar.z);
        ProjectedPoint {
            u,
            v,
            range_m,
            intensity: if intensity.is_finite() { intensity } else { 0.0 },
            visible,
        }
    }

    /// The branch-free kernel: (u, v, range_m, visible) of one LiDAR-frame point, NaN-free.
    #[inline(always)]
    fn project_xyz(&self, x: f32, y: f32, z: f32) -> (f32, f32, f32, bool) {
        let w = self.equirect.width as f32;
        let h = self.equirect.height as f32;
        let m = &self.rotation;
        let t = self.translation;
        let px = m.x_axis.x * x + m.y_axis.x * y + m.z_axis.x * z + t.x;
        let py = m.x_axis.y * x + m.y_axis.y * y + m.z_axis.y * z + t.y;
        let pz = m.x_axis.z * x + m.y_axis.z * y + m.z_axis.z * z + t.z;
        let horizontal2 = px * px + py * py;
        let range_m = (horizontal2 + pz * pz).sqrt();
        let horizontal = horizontal2.sqrt();
        let phi = atan2_f32(py, px);
        let lat = atan2_f32(pz, horizontal);
        let u_raw = w * (0.5 - phi * (1.0 / TAU));
        // phi = -pi gives u = W exactly: fold it onto the seam column 0.
        let u = if u_raw >= w { u_raw - w } else { u_raw };
        let v = h * (0.5 - lat * (1.0 / PI));
        let o = &self.options;
        // Non-short-circuit `&` keeps the kernel branch-free (and vectorisable); NaN fails every comparison.
        let visible = (range_m >= o.min_range_m)
            & (range_m <= o.max_range_m)
            & (lat >= o.min_latitude_rad)
            & (lat <= o.max_latitude_rad)
            & (phi.abs() <= o.max_abs_azimuth_rad)
            & (u >= 0.0)
            & (u < w)
            & (v >= 0.0)
            & (v <= h);
        let finite = (range_m <= f32::MAX) & (u.abs() <= f32::MAX) & (v.abs() <= f32::MAX);
        (
            if finite { u } else { 0.0 },
            if finite { v } else { 0.0 },
            if finite { range_m } else { 0.0 },
            visible,
        )
    }

    /// Projects `points` into `out` (cleared first, allocation reused), one entry per input point.
    pub fn project_into(&self, points: &[LidarPoint], out: &mut Vec<ProjectedPoint>) {
        out.clear();
        out.reserve(points.len());
        // Gather into structure-of-arrays chunks so that the kernel runs over SIMD lanes.
        const CHUNK: usize = 16;
        let mut chunks = points.chunks_exact(CHUNK);
        for chunk in &mut chunks {
            let mut xs = [0.0f32; CHUNK];
            let mut ys = [0.0f32; CHUNK];
            let mut zs = [0.0f32; CHUNK];
            for (k, p) in chunk.iter().enumerate() {
                xs[k] = p.position.x;
                ys[k] = p.position.y;
                zs[k] = p.position.z;
            }
            let mut us = [0.0f32; CHUNK];
            let mut vs = [0.0f32; CHUNK];
            let mut rs = [0.0f32; CHUNK];
            let mut vis = [false; CHUNK];
            for k in 0..CHUNK {
                (us[k], vs[k], rs[k], vis[k]) = self.project_xyz(xs[k], ys[k], zs[k]);
            }
            for (k, p) in chunk.iter().enumerate() {
                let intensity = if p.intensity.is_finite() { p.intensity } else { 0.0 };
                out.push(ProjectedPoint { u: us[k], v: vs[k], range_m: rs[k], intensity, visible: vis[k] });
            }
        }
        out.extend(chunks.remainder().iter().map(|p| self.project_point(p.position, p.intensity)));
    }

    /// Projects bare positions into `out` (cleared first); intensity is 0.
    pub fn project_positions_into(&self, points_in_lidar: &[Vec3], out: &mut Vec<ProjectedPoint>) {
        out.clear();
        out.reserve(points_in_lidar.len());
        out.extend(points_in_lidar.iter().map(|&p| self.project_point(p, 0.0)));
    }

    pub fn project(&self, points: &[LidarPoint]) -> Vec<ProjectedPoint> {
        let mut out = Vec::new();
        self.project_into(points, &mut out);
        out
    }

    /// The z-buffered sparse depth image of `points` at this projector's resolution.
    pub fn depth_image(&self, points: &[LidarPoint]) -> Result<DepthImage> {
        let mut depth = DepthImage::new(self.equirect.width, self.equirect.height)?;
        let projected = self.project(points);
        rasterise_depth(&projected, self.equirect, &mut depth);
        Ok(depth)
    }
}

/// Z-buffers visible projected points (coordinates of `source`) into `depth`, which may have any
/// resolution: coordinates are rescaled to it. Each pixel keeps the nearest range; existing content is kept
/// (clear it first for a fresh image). Returns the number of points that won their pixel when written.
pub fn rasterise_depth(projected: &[ProjectedPoint], source: Equirect, depth: &mut DepthImage) -> usize {
    if source.width == 0 || source.height == 0 || depth.width == 0 || depth.height == 0 {
        return 0;
    }
    let sx = depth.width as f32 / source.width as f32;
    let sy = depth.height as f32 / source.height as f32;
    let w = depth.width as usize;
    let max_row = depth.height as usize - 1;
    let mut written = 0;
    for p in projected {
        if !(p.visible && p.range_m > 0.0) {
            continue;
        }
        let col = ((p.u * sx) as usize).min(w - 1);
        let row = ((p.v * sy) as usize).min(max_row);
        if let Some(d) = depth.depth_m.get_mut(row * w + col)
            && (*d == 0.0 || p.range_m < *d)
        {
            *d = p.range_m;
            written += 1;
        }
    }
    written
}

/// A LiDAR pose at a time, `odom_from_lidar` (any fixed world frame works as "odom").
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct StampedPose {
    pub stamp_ns: u64,
    pub odom_from_lidar: Isometry3,
}

/// Per-point motion compensation: the LiDAR pose is interpolated (slerp / lerp, extrapolated outside the
/// interval) between two stamped poses at each point's capture time, and every point is re-expressed in the
/// LiDAR frame at one reference time.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct MotionCompensation {
    start: StampedPose,
    end: StampedPose,
}

impl MotionCompensation {
    /// Errors unless `end` is strictly later than `start`.
    pub fn new(start: StampedPose, end: StampedPose) -> Result<Self> {
        if end.stamp_ns <= start.stamp_ns {
            return Err(Error::InvalidParameter {
                name: "end.stamp_ns",
                value: end.stamp_ns as f64,
                reason: "must be later than start.stamp_ns",
            });
        }
        Ok(Self { start, end })
    }

    /// `odom_from_lidar` at `stamp_ns` (nanoseconds since the epoch, may lie outside the interval).
    pub fn pose_at(&self, stamp_ns: i128) -> Isometry3 {
        let t0 = self.start.stamp_ns as i128;
        let span = (self.end.stamp_ns as i128 - t0) as f64;
        let t = (stamp_ns - t0) as f64 / span;
        self.start.odom_from_lidar.interpolate(&self.end.odom_from_lidar, t)
    }

    /// `lidar_ref_from_lidar_t`: maps a point captured at `stamp_ns` into the LiDAR frame at `reference_ns`.
    pub fn reference_from_capture(&self, reference_ns: i128, stamp_ns: i128) -> Isometry3 {
        self.pose_at(reference_ns).inverse() * self.pose_at(stamp_ns)
    }

    /// Writes the compensated points of `scan` into `out` (cleared first): positions in the LiDAR frame at
    /// `reference_ns`, `time_offset_ns` rewritten to `reference_ns - scan.stamp_ns` so that they stay
    /// consistent with the scan stamp.
    pub fn compensate_into(&self, scan: &LidarScan, reference_ns: u64, out: &mut Vec<LidarPoint>) {
        out.clear();
        out.reserve(scan.points.len());
        let reference = reference_ns as i128;
        let reference_offset = (reference - scan.stamp_ns as i128).clamp(i64::MIN as i128, i64::MAX as i128);
        let odom_from_reference_inv = self.pose_at(reference).inverse();
        // Consecutive points often share a timestamp (Livox packets): reuse the transform.
        let mut cached: Option<(i64, Isometry3)> = None;
        for p in &scan.points {
            let transform = match cached {
                Some((t, tr)) if t == p.time_offset_ns => tr,
                _ => {
                    let tr = odom_from_reference_inv
                        * self.pose_at(scan.stamp_ns as i128 + p.time_offset_ns as i128);
                    cached = Some((p.time_offset_ns, tr));
                    tr
                }
            };
            let position = transform.transform_point(p.position.as_dvec3()).as_vec3();
            out.push(LidarPoint {
                position,
                intensity: p.intensity,
                time_offset_ns: reference_offset as i64,
            });
        }
    }
}

/// Back-projects a depth panorama into its pseudo point cloud (the paper's D -> 3-D points): every non-empty
/// pixel gives `target_from_pano * (range * direction(pixel centre))`. Writes into `out` (cleared first).
/// The pixel centre stands for the original ray, so a point moves by up to half a pixel's angle.
pub fn depth_to_points_into(depth: &DepthImage, target_from_pano: &Isometry3, out: &mut Vec<Vec3>) {
    out.clear();
    let e = depth.equirect();
    let w = depth.width as usize;
    if w == 0 || depth.height == 0 {
        return;
    }
    let columns: Vec<(f32, f32)> = (0..depth.width)
        .map(|c| {
            let (s, co) = e.u_to_phi(c as f64 + 0.5).sin_cos();
            (co as f32, s as f32)
        })
        .collect();
    let rotation = target_from_pano.rotation_matrix().as_mat3();
    let translation = target_from_pano.translation.as_vec3();
    for (row, ranges) in depth.depth_m.chunks_exact(w).enumerate() {
        let (sin_l, cos_l) = e.v_to_lat(row as f64 + 0.5).sin_cos();
        let (sin_l, cos_l) = (sin_l as f32, cos_l as f32);
        for (&r, &(cos_p, sin_p)) in ranges.iter().zip(&columns) {
            if r > 0.0 && r.is_finite() {
                let d = Vec3::new(cos_l * cos_p, cos_l * sin_p, sin_l);
                out.push(rotation * (d * r) + translation);
            }
        }
    }
}

/// [`depth_to_points_into`] into a fresh vector, in the `pano` frame.
pub fn depth_to_points(depth: &DepthImage) -> Vec<Vec3> {
    let mut out = Vec::new();
    depth_to_points_into(depth, &Isometry3::IDENTITY, &mut out);
    out
}

/// Back-projects one projected point (its continuous pixel at its range) into the `pano` frame, in f64.
pub fn back_project(equirect: Equirect, u: f64, v: f64, range_m: f64) -> DVec3 {
    equirect.pixel_to_direction(u, v) * range_m
}

#[cfg(test)]
mod tests {
    use super::*;

    fn pt(x: f32, y: f32, z: f32) -> LidarPoint {
        LidarPoint { position: Vec3::new(x, y, z), intensity: 7.0, time_offset_ns: 0 }
    }

    #[test]
    fn z_buffer_keeps_the_nearest_and_rejects_bad_points() {
        let e = Equirect::new(64, 32);
        let projector = Projector::new(e, Isometry3::IDENTITY, ProjectionOptions::default()).unwrap();
        let points = [pt(4.0, 0.0, 0.0), pt(2.0, 0.0, 0.0), pt(6.0, 0.0, 0.0), pt(0.0, 0.0, 0.0)];
        let depth = projector.depth_image(&points).unwrap();
        assert_eq!(depth.valid_count(), 1);
        assert_eq!(depth.get(32, 16), Some(2.0));
        // Order does not matter.
        let reversed: Vec<_> = points.iter().rev().copied().collect();
        assert_eq!(projector.depth_image(&reversed).unwrap(), depth);

        let projected =
            projector.project(&[pt(0.0, 0.0, 0.0), pt(f32::NAN, 1.0, 0.0), pt(f32::INFINITY, 0.0, 0.0)]);
        for p in &projected {
            assert!(!p.visible);
            assert!(p.u.is_finite() && p.v.is_finite() && p.range_m.is_finite() && p.intensity.is_finite());
        }
        assert_eq!(projected[0].range_m, 0.0);

        // A front-hemisphere camera: a point behind it is rejected, one in front is kept.
        let options = ProjectionOptions { max_abs_azimuth_rad: PI / 2.0, ..Default::default() };
        let front = Projector::new(e, Isometry3::IDENTITY, options).unwrap();
        let p = front.project(&[pt(-3.0, 0.5, 0.0), pt(3.0, 0.5, 0.0)]);
        assert!(!p[0].visible && p[1].visible);
        assert_eq!(front.depth_image(&[pt(-3.0, 0.5, 0.0)]).unwrap().valid_count(), 0);
    }

    #[test]
    fn extrinsic_is_applied_and_depth_rescales() {
        // Camera 1 m above the LiDAR, rotated 90 deg about z: LiDAR +y appears straight ahead.
        let pano_from_lidar =
            Isometry3::from_yaw_pitch_roll(-PI as f64 / 2.0, 0.0, 0.0, DVec3::new(0.0, 0.0, -1.0));
        let e = Equirect::new(400, 200);
        let projector = Projector::new(e, pano_from_lidar, ProjectionOptions::default()).unwrap();
        let p = projector.project_point(Vec3::new(0.0, 5.0, 1.0), 1.0);
        assert!((p.u - 200.0).abs() < 1e-3 && (p.v - 100.0).abs() < 1e-3 && (p.range_m - 5.0).abs() < 1e-5);
        let mut small = DepthImage::new(40, 20).unwrap();
        rasterise_depth(&[p], e, &mut small);
        assert_eq!(small.get(20, 10), Some(p.range_m));
        assert!(
            Projector::new(e, pano_from_lidar, ProjectionOptions { min_range_m: -1.0, ..Default::default() })
                .is_err()
        );
    }

    #[test]
    fn motion_compensation_undoes_a_known_motion() {
        // The LiDAR moves 1 m along x in 100 ms; a static world point seen at t = 50 ms must land, in the
        // frame at t = 0, at its world position.
        let start = StampedPose { stamp_ns: 1_000_000_000, odom_from_lidar: Isometry3::IDENTITY };
        let end = StampedPose {
            stamp_ns: 1_100_000_000,
            odom_from_lidar: Isometry3::from_yaw_pitch_roll(0.2, 0.0, 0.0, DVec3::new(1.0, 0.0, 0.0)),
        };
        let mc = MotionCompensation::new(start, end).unwrap();
        let world = DVec3::new(5.0, 2.0, 0.5);
        let at_mid = mc.pose_at(1_050_000_000);
        let seen = at_mid.inverse() * world;
        let scan = LidarScan {
            stamp_ns: 1_000_000_000,
            frame_id: "livox_frame".into(),
            points: vec![LidarPoint { position: seen.as_vec3(), intensity: 1.0, time_offset_ns: 50_000_000 }],
        };
        let mut out = Vec::new();
        mc.compensate_into(&scan, 1_000_000_000, &mut out);
        assert!((out[0].position.as_dvec3() - world).length() < 1e-5);
        assert_eq!(out[0].time_offset_ns, 0);
        assert!(MotionCompensation::new(end, start).is_err());
    }

    #[test]
    fn depth_round_trips_through_the_pseudo_point_cloud() {
        let e = Equirect::new(32, 16);
        let mut depth = DepthImage::new(32, 16).unwrap();
        depth.depth_m[5 * 32 + 7] = 3.0;
        let points = depth_to_points(&depth);
        assert_eq!(points.len(), 1);
        let expected = e.pixel_centre_direction(7, 5) * 3.0;
        assert!((points[0].as_dvec3() - expected).length() < 1e-5);
        let projector = Projector::new(e, Isometry3::IDENTITY, ProjectionOptions::default()).unwrap();
        let back = projector.project_positions_into_vec(&points);
        assert_eq!(rasterise_depth(&back, e, &mut DepthImage::new(32, 16).unwrap()), 1);
    }

    impl Projector {
        fn project_positions_into_vec(&self, p: &[Vec3]) -> Vec<ProjectedPoint> {
            let mut out = Vec::new();
            self.project_positions_into(p, &mut out);
            out
        }
    }
}
