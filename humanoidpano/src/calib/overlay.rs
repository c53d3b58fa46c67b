//! Drawables of the calibration views: LiDAR points projected onto the panorama (with visibility and depth
//! edges), the LiDAR intensity panorama used for picking, and pick lookup. Pixels only; no painting.

use serde::{Deserialize, Serialize};

use super::cost::{CameraTiming, GreyImage, Motion, quantile_edges, visibility};
use crate::{Equirect, Isometry3, LidarPoint};

/// One LiDAR point as drawn on the panorama.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct OverlayPoint {
    pub u: f32,
    pub v: f32,
    pub range_m: f32,
    /// Intensity rank in [0, 1] over the drawn points (for colouring).
    pub intensity: f32,
    /// Seen by the camera (not culled as hidden).
    pub visible: bool,
    /// On the near side of a depth discontinuity.
    pub depth_edge: bool,
}

/// Projects `points` (LiDAR frame) into a panorama of `equirect` through `pano_from_lidar`.
pub fn overlay_points(
    points: &[LidarPoint],
    pano_from_lidar: &Isometry3,
    equirect: Equirect,
) -> Vec<OverlayPoint> {
    if equirect.width == 0 || equirect.height == 0 {
        return Vec::new();
    }
    let vis = visibility(points, pano_from_lidar, (equirect.width / 4).clamp(64, 512), 0.8);
    let intensities: Vec<f32> = points.iter().map(|p| p.intensity).collect();
    let edges = quantile_edges(&intensities, 64);
    points
        .iter()
        .zip(vis.visible.iter().zip(&vis.depth_edge))
        .map(|(p, (&visible, &depth_edge))| {
            let q = pano_from_lidar.transform_point(p.position.as_dvec3());
            let (u, v) = equirect.direction_to_pixel(q);
            let rank = edges.partition_point(|&e| e <= p.intensity) as f32 / edges.len().max(1) as f32;
            OverlayPoint {
                u: u as f32,
                v: v as f32,
                range_m: q.length() as f32,
                intensity: rank,
                visible,
                depth_edge,
            }
        })
        .collect()
}

/// `points` (LiDAR frame at the panorama stamp) moved with the LiDAR's `motion` to when the camera saw each
/// one under `timing`: the stamp minus the time offset, plus the readout's share of the row it lands on
/// through `pano_from_lidar` (top row first). The cost's model (`CalibFrame` with `reference_offset_s` 0),
/// so that an overlay drawn from these shows what the refinement scores.
pub fn at_camera_time(
    points: &[LidarPoint],
    pano_from_lidar: &Isometry3,
    motion: &Motion,
    timing: CameraTiming,
) -> Vec<LidarPoint> {
    let rotation = pano_from_lidar.rotation.as_quat();
    let translation = pano_from_lidar.translation.as_vec3();
    let (offset_s, readout_s) = (timing.offset_s as f32, timing.readout_s as f32);
    points
        .iter()
        .map(|p| {
            let q = rotation * p.position + translation;
            // Row phase from the middle row: -1/2 at the top (latitude +90 deg), +1/2 at the bottom.
            let lat = q.z.atan2((q.x * q.x + q.y * q.y).sqrt());
            let phase = if lat.is_finite() { (-lat / std::f32::consts::PI).clamp(-0.5, 0.5) } else { 0.0 };
            let dt = -offset_s + readout_s * phase;
            LidarPoint { position: motion.moved(p.position, dt), ..*p }
        })
        .collect()
}

/// A panorama of LiDAR intensity seen from the LiDAR itself (its +x at the centre column), for picking the
/// LiDAR side of a point pair: every pixel remembers the nearest point splatted onto it.
#[derive(Clone, Debug, PartialEq)]
pub struct IntensityPanorama {
    /// Intensity rank in [0, 1]; 0 where no point fell.
    pub image: GreyImage,
    /// Per pixel the index into the input points, `u32::MAX` where none.
    pub point_index: Vec<u32>,
}

/// Renders `points` into an intensity panorama of `equirect` in the LiDAR frame, splatting each point on a
/// `splat` x `splat` square (odd; 1 = single pixel) with a z-buffer.
pub fn intensity_panorama(
    points: &[LidarPoint],
    equirect: Equirect,
    splat: u32,
) -> crate::Result<IntensityPanorama> {
    let (w, h) = (equirect.width as usize, equirect.height as usize);
    let n = crate::error::checked_area("intensity panorama", w, h)?;
    let mut depth = vec![f32::INFINITY; n];
    let mut point_index = vec![u32::MAX; n];
    let intensities: Vec<f32> = points.iter().map(|p| p.intensity).collect();
    let edges = quantile_edges(&intensities, 256);
    let half = (splat.max(1) / 2) as i64;
    for (k, p) in points.iter().enumerate().take(u32::MAX as usize - 1) {
        let r = p.position.length();
        if !(r.is_finite() && r > 0.0) {
            continue;
        }
        let (u, v) = equirect.direction_to_pixel(p.position.as_dvec3());
        let (c0, r0) = (u.floor() as i64, v.floor() as i64);
        for dr in -half..=half {
            let row = r0 + dr;
            if row < 0 || row >= h as i64 {
                continue;
            }
            for dc in -half..=half {
                let col = (c0 + dc).rem_euclid(w as i64) as usize;
                let cell = row as usize * w + col;
                if r < depth[cell] {
                    depth[cell] = r;
                    point_index[cell] = k as u32;
                }
            }
        }
    }
    let data = point_index
        .iter()
        .map(|&k| match points.get(k as usize) {
            Some(p) => {
                (edges.partition_point(|&e| e <= p.intensity) as f32 + 1.0) / (edges.len() as f32 + 1.0)
            }
            None => 0.0,
        })
        .collect();
    Ok(IntensityPanorama {
        image: GreyImage { width: equirect.width, height: equirect.height, data },
        point_index,
    })
}

impl IntensityPanorama {
    /// The point nearest to pixel (u, v) within `radius_px` pixels (columns wrap), if any.
    pub fn pick(&self, u: f64, v: f64, radius_px: u32) -> Option<usize> {
        let (w, h) = (self.image.width as i64, self.image.height as i64);
        if w == 0 || h == 0 || !(u.is_finite() && v.is_finite()) {
            return None;
        }
        let (c0, r0) = (u.floor() as i64, v.floor() as i64);
        let r = radius_px as i64;
        let mut best: Option<(i64, usize)> = None;
        for dr in -r..=r {
            let row = r0 + dr;
            if row < 0 || row >= h {
                continue;
            }
            for dc in -r..=r {
                let col = (c0 + dc).rem_euclid(w);
                let k = self.point_index[(row * w + col) as usize];
                let d2 = dr * dr + dc * dc;
                if k != u32::MAX && best.is_none_or(|(b, _)| d2 < b) {
                    best = Some((d2, k as usize));
                }
            }
        }
        best.map(|(_, k)| k)
    }
}

/// The LiDAR point `index` of `points` as a double-precision position, if it exists.
pub fn point_position(points: &[LidarPoint], index: usize) -> Option<glam::DVec3> {
    points.get(index).map(|p| p.position.as_dvec3())
}

#[cfg(test)]
mod tests {
    use super::*;
    use glam::Vec3;

    #[test]
    fn intensity_panorama_picks_the_nearest_point_of_a_pixel() {
        let eq = Equirect::new(64, 32);
        let p = |x: f32, y: f32, z: f32, i: f32| LidarPoint {
            position: Vec3::new(x, y, z),
            intensity: i,
            time_offset_ns: 0,
        };
        // Two points straight ahead (the nearer wins the pixel) and one to the left.
        let points = [p(4.0, 0.0, 0.0, 10.0), p(2.0, 0.0, 0.0, 50.0), p(0.0, 3.0, 0.0, 90.0)];
        let pano = intensity_panorama(&points, eq, 1).unwrap();
        let (u, v) = eq.direction_to_pixel(glam::DVec3::X);
        assert_eq!(pano.pick(u, v, 0), Some(1));
        let (ul, vl) = eq.direction_to_pixel(glam::DVec3::Y);
        assert_eq!(pano.pick(ul + 1.5, vl, 2), Some(2));
        assert_eq!(pano.pick(ul + 5.0, vl, 1), None);
        assert!(pano.image.data.iter().filter(|&&x| x > 0.0).count() == 2);
        assert!(intensity_panorama(&points, Equirect::new(0, 0), 1).is_err());
    }

    #[test]
    fn overlay_projects_through_the_extrinsic() {
        let eq = Equirect::new(360, 180);
        let points = [LidarPoint { position: Vec3::new(5.0, 0.0, 0.0), intensity: 1.0, time_offset_ns: 0 }];
        let yaw = Isometry3::from_yaw_pitch_roll(10f64.to_radians(), 0.0, 0.0, glam::DVec3::ZERO);
        let o = overlay_points(&points, &yaw, eq);
        assert!((o[0].u - 170.0).abs() < 1e-3 && (o[0].v - 90.0).abs() < 1e-3, "{o:?}");
        assert!(o[0].visible && (o[0].range_m - 5.0).abs() < 1e-5);
    }

    #[test]
    fn points_move_to_the_camera_time_of_their_row() {
        let at = |x: f32, y: f32, z: f32| LidarPoint {
            position: Vec3::new(x, y, z),
            intensity: 1.0,
            time_offset_ns: 0,
        };
        // Walking forward at 1 m/s along the LiDAR's +x; the camera shares the LiDAR's axes.
        let motion = Motion { linear: Vec3::X, angular: Vec3::ZERO };
        let points = [at(4.0, 0.0, 0.0), at(0.0, 0.0, 3.0), at(0.0, 0.0, -3.0)];
        let late = CameraTiming { offset_s: 0.02, readout_s: 0.0 };
        let moved = at_camera_time(&points, &Isometry3::IDENTITY, &motion, late);
        // Stamped 20 ms late: the camera saw the world 20 mm earlier on the walk, the point 20 mm farther.
        for (a, b) in points.iter().zip(&moved) {
            assert!((b.position - a.position - Vec3::new(0.02, 0.0, 0.0)).length() < 1e-6, "{b:?}");
        }
        // A 30 ms rolling shutter: the top row 15 ms before the middle one, the bottom row 15 ms after.
        let rolling = CameraTiming { offset_s: 0.0, readout_s: 0.03 };
        let moved = at_camera_time(&points, &Isometry3::IDENTITY, &motion, rolling);
        assert!((moved[0].position - points[0].position).length() < 1e-6, "the middle row");
        assert!((moved[1].position.x - 0.015).abs() < 1e-6, "the top row: {:?}", moved[1]);
        assert!((moved[2].position.x + 0.015).abs() < 1e-6, "the bottom row: {:?}", moved[2]);
        // Turning at 1 rad/s about z, 10 ms late: a point ahead swings by 10 mrad the other way.
        let turning = Motion { linear: Vec3::ZERO, angular: Vec3::Z };
        let moved = at_camera_time(
            &points[..1],
            &Isometry3::IDENTITY,
            &turning,
            CameraTiming { offset_s: 0.01, readout_s: 0.0 },
        );
        assert!((moved[0].position - Vec3::new(4.0, 0.04, 0.0)).length() < 1e-6, "{:?}", moved[0]);
    }
}
