//! BEV ground truth from a rendered panorama's depth and classes: per cell the top-most point's class,
//! the observed mask and the height, in the gravity-aligned `bev` frame. No rendering, no file formats.

use glam::DVec3;

use super::render::Panorama;
use crate::Isometry3;

/// The BEV grid of `conventions.md`: R x C cells of `resolution_m`, centred on the `bev` origin; cell
/// (r, c) has centre x = (R/2 - r - 0.5) res, y = (C/2 - c - 0.5) res.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct BevSpec {
    pub rows: u32,
    pub cols: u32,
    pub resolution_m: f64,
    /// Points more than this above the camera are dropped (360BEV: 0.8 m).
    pub z_clip_m: f64,
}

impl Default for BevSpec {
    fn default() -> Self {
        Self { rows: 200, cols: 200, resolution_m: 0.05, z_clip_m: 0.8 }
    }
}

impl BevSpec {
    pub fn cell_count(&self) -> usize {
        self.rows as usize * self.cols as usize
    }

    /// Centre (x, y) in `bev` of cell (row, col).
    pub fn cell_centre(&self, row: u32, col: u32) -> (f64, f64) {
        let res = self.resolution_m;
        ((0.5 * self.rows as f64 - row as f64 - 0.5) * res, (0.5 * self.cols as f64 - col as f64 - 0.5) * res)
    }

    /// The cell containing (x, y) in `bev`, `None` outside the grid.
    pub fn cell_of(&self, x: f64, y: f64) -> Option<(u32, u32)> {
        let r = (0.5 * self.rows as f64 - x / self.resolution_m).floor();
        let c = (0.5 * self.cols as f64 - y / self.resolution_m).floor();
        (r >= 0.0 && c >= 0.0 && r < self.rows as f64 && c < self.cols as f64).then_some((r as u32, c as u32))
    }
}

/// One BEV ground-truth map; buffers row-major, row 0 first.
#[derive(Clone, Debug, PartialEq)]
pub struct BevTruth {
    pub spec: BevSpec,
    /// Class of the top-most depth point of each observed cell, void (0) elsewhere.
    pub labels: Vec<u8>,
    pub observed: Vec<bool>,
    /// Max z in `bev` of the cell's depth points, metres; NaN where unobserved.
    pub heights_m: Vec<f32>,
}

impl BevTruth {
    pub fn observed_count(&self) -> usize {
        self.observed.iter().filter(|&&o| o).count()
    }
}

/// `bev_from_pano` for a camera at `odom_from_pano`: the `bev` frame keeps the camera's position and yaw
/// and drops its roll and pitch.
pub fn bev_from_pano(odom_from_pano: &Isometry3) -> Isometry3 {
    let (yaw, _, _) = odom_from_pano.yaw_pitch_roll();
    let odom_from_bev = Isometry3::from_yaw_pitch_roll(yaw, 0.0, 0.0, odom_from_pano.translation);
    odom_from_bev.inverse() * *odom_from_pano
}

/// Projects every pixel with depth into `bev` and keeps, per cell, the highest point below the clip.
pub fn bev_truth(pano: &Panorama, bev_from_pano: &Isometry3, spec: BevSpec) -> BevTruth {
    let n = spec.cell_count();
    let mut labels = vec![0u8; n];
    let mut observed = vec![false; n];
    let mut heights_m = vec![f32::NAN; n];
    let eq = pano.equirect;
    let (w, h) = (eq.width as usize, eq.height as usize);
    for row in 0..h {
        for col in 0..w {
            let i = row * w + col;
            let depth = pano.depth_m[i];
            if depth.is_nan() || depth <= 0.0 {
                continue;
            }
            let d = eq.pixel_centre_direction(col as u32, row as u32);
            let p: DVec3 = bev_from_pano.transform_point(d * depth as f64);
            if p.z > spec.z_clip_m {
                continue;
            }
            let Some((r, c)) = spec.cell_of(p.x, p.y) else { continue };
            let cell = r as usize * spec.cols as usize + c as usize;
            let z = p.z as f32;
            if !observed[cell] || z > heights_m[cell] {
                observed[cell] = true;
                heights_m[cell] = z;
                labels[cell] = pano.class_ids[i];
            }
        }
    }
    BevTruth { spec, labels, observed, heights_m }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::Equirect;

    #[test]
    fn cell_centres_round_trip() {
        let spec = BevSpec { rows: 10, cols: 6, resolution_m: 0.5, z_clip_m: 0.8 };
        assert_eq!(spec.cell_centre(0, 0), (2.25, 1.25));
        for r in 0..10 {
            for c in 0..6 {
                let (x, y) = spec.cell_centre(r, c);
                assert_eq!(spec.cell_of(x, y), Some((r, c)));
            }
        }
        assert_eq!(spec.cell_of(2.6, 0.0), None);
        assert_eq!(spec.cell_of(0.0, -1.6), None);
    }

    #[test]
    fn bev_frame_removes_roll_and_pitch_but_keeps_yaw() {
        let odom_from_pano = Isometry3::from_yaw_pitch_roll(0.7, 0.05, -0.04, DVec3::new(1.0, 2.0, 1.5));
        let bev_from_pano = bev_from_pano(&odom_from_pano);
        assert!(bev_from_pano.translation.length() < 1e-12);
        let (yaw, pitch, roll) = bev_from_pano.yaw_pitch_roll();
        assert!(yaw.abs() < 1e-12 && (pitch - 0.05).abs() < 1e-12 && (roll + 0.04).abs() < 1e-12);
    }

    #[test]
    fn top_most_point_wins_and_clip_drops_high_points() {
        // Two pixels looking at the same cell: one at a floor point, one higher up; a third above the clip.
        let eq = Equirect::new(8, 4);
        let mut pano =
            Panorama { equirect: eq, rgb: vec![0; 96], depth_m: vec![0.0; 32], class_ids: vec![0; 32] };
        let spec = BevSpec { rows: 4, cols: 4, resolution_m: 1.0, z_clip_m: 0.8 };
        // Row 3 looks 67.5 deg down, row 2 22.5 deg down, row 0 67.5 deg up; column 4 looks 22.5 deg right.
        let place = |pano: &mut Panorama, row: u32, x: f64, class_id: u8| {
            let d = eq.pixel_centre_direction(4, row);
            let i = (row * 8 + 4) as usize;
            pano.depth_m[i] = (x / d.x) as f32;
            pano.class_ids[i] = class_id;
        };
        place(&mut pano, 3, 0.5, 2);
        place(&mut pano, 2, 0.6, 5);
        place(&mut pano, 0, 0.4, 14);
        let truth = bev_truth(&pano, &Isometry3::IDENTITY, spec);
        let (r, c) = spec.cell_of(0.5, 0.0).unwrap();
        let cell = (r * 4 + c) as usize;
        assert_eq!(truth.observed_count(), 1);
        assert_eq!(truth.labels[cell], 5);
        let d = eq.pixel_centre_direction(4, 2);
        let expected_z = 0.6 / d.x * d.z;
        assert!((truth.heights_m[cell] as f64 - expected_z).abs() < 1e-5);
    }
}
