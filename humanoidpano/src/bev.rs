//! The BEV grid of `conventions.md`: cell <-> metric coordinates, height rasterisation with `z_clip`, the
//! observed mask, 3-D reference points P, spherical reference points S (Eq. 2) and their feature-map locations
//! (Eq. 5). No model code, no augmentation.

use glam::{DVec3, Vec2, Vec3};
use serde::{Deserialize, Serialize};

use crate::equirect::{Equirect, PaperIndex, SphericalCoords};
use crate::error::{Error, Result, checked_area};
use crate::geometry::Isometry3;
use crate::image::check_len;

/// A square-celled grid in the `bev` frame centred on its origin. Cell (r, c) has centre
/// x = (R/2 - r - 0.5) res, y = (C/2 - c - 0.5) res: forward is up, left is left.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct BevGrid {
    pub rows: u32,
    pub cols: u32,
    pub resolution_m: f32,
}

/// 360BEV's height clip: depth points more than this above the camera are dropped.
pub const DEFAULT_Z_CLIP_M: f32 = 0.8;

impl BevGrid {
    /// The paper's grid: 500 x 500 cells of 2 cm (10 m x 10 m).
    pub const PAPER: BevGrid = BevGrid { rows: 500, cols: 500, resolution_m: 0.02 };

    /// Errors on an empty or oversized grid or a non-positive resolution.
    pub fn new(rows: u32, cols: u32, resolution_m: f32) -> Result<Self> {
        let grid = Self { rows, cols, resolution_m };
        grid.validate()?;
        Ok(grid)
    }

    /// Checks a grid built from untrusted fields (e.g. a decoded message).
    pub fn validate(&self) -> Result<()> {
        checked_area("bev grid", self.rows as usize, self.cols as usize)?;
        if !(self.resolution_m.is_finite() && self.resolution_m > 0.0) {
            return Err(Error::InvalidParameter {
                name: "resolution_m",
                value: self.resolution_m as f64,
                reason: "must be finite and > 0",
            });
        }
        Ok(())
    }

    pub fn cell_count(&self) -> usize {
        self.rows as usize * self.cols as usize
    }

    /// Row-major index of (row, col).
    pub fn index(&self, row: u32, col: u32) -> usize {
        row as usize * self.cols as usize + col as usize
    }

    /// (row, col) of a row-major index, `None` outside the grid.
    pub fn cell_of_index(&self, index: usize) -> Option<(u32, u32)> {
        (index < self.cell_count())
            .then(|| ((index / self.cols as usize) as u32, (index % self.cols as usize) as u32))
    }

    /// Metric centre (x, y) of cell (row, col) in `bev`.
    pub fn cell_centre(&self, row: u32, col: u32) -> Vec2 {
        let c = self.cell_centre_f64(row as f64, col as f64);
        Vec2::new(c.0 as f32, c.1 as f32)
    }

    /// Metric (x, y) of fractional cell coordinates (row, col), where integers are cell centres.
    pub fn cell_centre_f64(&self, row: f64, col: f64) -> (f64, f64) {
        let res = self.resolution_m as f64;
        ((self.rows as f64 / 2.0 - row - 0.5) * res, (self.cols as f64 / 2.0 - col - 0.5) * res)
    }

    /// The cell containing metric (x, y), `None` outside the grid or for non-finite input.
    #[inline]
    pub fn cell_at(&self, x: f32, y: f32) -> Option<(u32, u32)> {
        let inv = 1.0 / self.resolution_m;
        let r = (self.rows as f32 * 0.5 - x * inv).floor();
        let c = (self.cols as f32 * 0.5 - y * inv).floor();
        // NaN fails both comparisons.
        if r >= 0.0 && r < self.rows as f32 && c >= 0.0 && c < self.cols as f32 {
            Some((r as u32, c as u32))
        } else {
            None
        }
    }

    /// Half extents (x, y) of the grid in metres.
    pub fn half_extent_m(&self) -> Vec2 {
        Vec2::new(self.rows as f32, self.cols as f32) * (0.5 * self.resolution_m)
    }
}

/// Per-cell heights rasterised from depth points, with the observed mask.
#[derive(Clone, Debug, PartialEq)]
pub struct BevHeights {
    pub grid: BevGrid,
    /// Max z (in `bev`, metres) of the points in each cell; 0 where unobserved.
    pub height_m: Vec<f32>,
    /// The cell received at least one point.
    pub observed: Vec<bool>,
}

impl BevHeights {
    /// An all-unobserved map.
    pub fn empty(grid: BevGrid) -> Result<Self> {
        grid.validate()?;
        let n = grid.cell_count();
        Ok(Self { grid, height_m: vec![0.0; n], observed: vec![false; n] })
    }

    /// Rasterises points given in `bev`: per cell the max z, after dropping points with z > `z_clip_m`
    /// (relative to the camera, the `bev` origin) and non-finite points.
    pub fn rasterise(grid: BevGrid, points_in_bev: &[Vec3], z_clip_m: f32) -> Result<Self> {
        let mut heights = Self::empty(grid)?;
        heights.accumulate(points_in_bev, z_clip_m);
        Ok(heights)
    }

    /// Adds more points to the map (max height per cell). Returns how many points fell in the grid.
    pub fn accumulate(&mut self, points_in_bev: &[Vec3], z_clip_m: f32) -> usize {
        let grid = self.grid;
        let inv = 1.0 / grid.resolution_m;
        let half_rows = grid.rows as f32 * 0.5;
        let half_cols = grid.cols as f32 * 0.5;
        let (rows, cols) = (grid.rows as f32, grid.cols as f32);
        let stride = grid.cols as usize;
        let mut used = 0;
        for p in points_in_bev {
            let r = (half_rows - p.x * inv).floor();
            let c = (half_cols - p.y * inv).floor();
            let inside =
                (r >= 0.0) & (r < rows) & (c >= 0.0) & (c < cols) & (p.z <= z_clip_m) & p.z.is_finite();
            if !inside {
                continue;
            }
            let k = r as usize * stride + c as usize;
            if let (Some(h), Some(o)) = (self.height_m.get_mut(k), self.observed.get_mut(k)) {
                if !*o || p.z > *h {
                    *h = p.z;
                }
                *o = true;
                used += 1;
            }
        }
        used
    }

    /// Number of observed cells.
    pub fn observed_count(&self) -> usize {
        self.observed.iter().filter(|&&o| o).count()
    }

    /// The 3-D reference points P: (x_centre, y_centre, height) of every observed cell, row-major order.
    pub fn reference_points(&self) -> Vec<BevReferencePoint> {
        let grid = self.grid;
        self.observed
            .iter()
            .zip(&self.height_m)
            .enumerate()
            .filter(|&(_, (&o, _))| o)
            .filter_map(|(k, (_, &h))| {
                let (row, col) = grid.cell_of_index(k)?;
                let c = grid.cell_centre(row, col);
                Some(BevReferencePoint { row, col, point_in_bev: Vec3::new(c.x, c.y, h) })
            })
            .collect()
    }
}

/// One 3-D reference point P of an observed BEV cell.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct BevReferencePoint {
    pub row: u32,
    pub col: u32,
    pub point_in_bev: Vec3,
}

/// A reference point carried onto the sphere and the feature map.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SphericalReference {
    pub row: u32,
    pub col: u32,
    pub point_in_bev: Vec3,
    /// Eq. 2 (Phi, Theta) of the point in `pano`.
    pub spherical: SphericalCoords,
    /// Continuous feature-map location in our convention (for bilinear sampling).
    pub u: f32,
    pub v: f32,
    /// The paper's exact Eq. 5 index, in the paper's own column labelling.
    pub paper_index: PaperIndex,
}

/// Spherical reference points S (Eq. 2) and feature-map locations (Eq. 5, both forms) of reference points
/// P. `pano_from_bev` is a pure rotation when gravity is known and the identity otherwise (`bev` = `pano`).
/// Points at the camera centre (no direction) are skipped.
pub fn spherical_references(
    points: &[BevReferencePoint],
    pano_from_bev: &Isometry3,
    feature_map: Equirect,
) -> Vec<SphericalReference> {
    points
        .iter()
        .filter_map(|p| {
            let point_in_pano = pano_from_bev.transform_point(p.point_in_bev.as_dvec3());
            let spherical = SphericalCoords::from_point(point_in_pano)?;
            let (u, v) = feature_map.spherical_to_pixel(spherical);
            let paper_index = feature_map.paper_index(spherical)?;
            Some(SphericalReference {
                row: p.row,
                col: p.col,
                point_in_bev: p.point_in_bev,
                spherical,
                u: u as f32,
                v: v as f32,
                paper_index,
            })
        })
        .collect()
}

/// `bev_from_pano` for a camera at `world_from_pano` (`world` = a gravity-aligned frame such as `odom`
/// or `map`): the `bev` frame keeps the camera's position and yaw and drops its roll and pitch
/// (`conventions.md`). Its translation is zero.
pub fn bev_from_pano(world_from_pano: &Isometry3) -> Isometry3 {
    let (yaw, _, _) = world_from_pano.yaw_pitch_roll();
    let world_from_bev = Isometry3::from_yaw_pitch_roll(yaw, 0.0, 0.0, world_from_pano.translation);
    world_from_bev.inverse() * *world_from_pano
}

/// Semantic labels on a BEV grid with their observed mask (ground truth or a prediction).
#[derive(Clone, Debug, PartialEq)]
pub struct BevLabels {
    pub grid: BevGrid,
    /// `u8` class ids, row-major, row 0 first.
    pub labels: Vec<u8>,
    pub observed: Vec<bool>,
}

impl BevLabels {
    /// Checks the lengths against the grid.
    pub fn new(grid: BevGrid, labels: Vec<u8>, observed: Vec<bool>) -> Result<Self> {
        grid.validate()?;
        check_len("bev labels", grid.cell_count(), labels.len())?;
        check_len("bev observed mask", grid.cell_count(), observed.len())?;
        Ok(Self { grid, labels, observed })
    }

    /// Every cell observed.
    pub fn fully_observed(grid: BevGrid, labels: Vec<u8>) -> Result<Self> {
        let n = grid.cell_count();
        Self::new(grid, labels, vec![true; n])
    }

    /// Adds the observed cells of each class to `counts[class]` (classes beyond `counts` are skipped).
    pub fn add_class_counts(&self, counts: &mut [u64]) {
        self.add_class_counts_in(&self.observed, counts);
    }

    /// Adds the cells of each class where `cells` is true to `counts[class]` (classes beyond `counts` are
    /// skipped; `cells` is zipped with the labels, so a shorter mask counts fewer cells).
    pub fn add_class_counts_in(&self, cells: &[bool], counts: &mut [u64]) {
        for (&l, &o) in self.labels.iter().zip(cells) {
            if o && let Some(c) = counts.get_mut(l as usize) {
                *c += 1;
            }
        }
    }

    /// Label at (row, col) if the cell exists and is observed.
    pub fn get(&self, row: u32, col: u32) -> Option<u8> {
        if row >= self.grid.rows || col >= self.grid.cols {
            return None;
        }
        let k = self.grid.index(row, col);
        if *self.observed.get(k)? { self.labels.get(k).copied() } else { None }
    }
}

/// Reference point P of a cell at an explicit height, in f64 (for tests and calibration tools).
pub fn cell_reference_point(grid: &BevGrid, row: u32, col: u32, height_m: f64) -> DVec3 {
    let (x, y) = grid.cell_centre_f64(row as f64, col as f64);
    DVec3::new(x, y, height_m)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn cell_centres_follow_conventions() {
        let g = BevGrid::new(4, 6, 0.5).unwrap();
        // Row 0 is forward (+x), column 0 is left (+y).
        assert_eq!(g.cell_centre(0, 0), Vec2::new(0.75, 1.25));
        assert_eq!(g.cell_centre(3, 5), Vec2::new(-0.75, -1.25));
        assert_eq!(g.cell_at(0.75, 1.25), Some((0, 0)));
        assert_eq!(g.cell_at(0.01, -0.01), Some((1, 3)));
        assert_eq!(g.cell_at(1.01, 0.0), None);
        assert_eq!(g.cell_at(f32::NAN, 0.0), None);
        for r in 0..4 {
            for c in 0..6 {
                let p = g.cell_centre(r, c);
                assert_eq!(g.cell_at(p.x, p.y), Some((r, c)));
            }
        }
        assert!(BevGrid::new(0, 4, 0.1).is_err());
        assert!(BevGrid::new(4, 4, 0.0).is_err());
    }

    #[test]
    fn rasterise_keeps_max_height_and_clips() {
        let g = BevGrid::new(2, 2, 1.0).unwrap();
        let points = [
            Vec3::new(0.5, 0.5, -1.2),
            Vec3::new(0.4, 0.6, -0.3),
            Vec3::new(0.5, 0.5, 2.0), // above z_clip: dropped
            Vec3::new(-0.5, -0.5, 0.1),
            Vec3::new(5.0, 0.0, 0.0), // outside
            Vec3::new(f32::NAN, 0.0, 0.0),
        ];
        let h = BevHeights::rasterise(g, &points, DEFAULT_Z_CLIP_M).unwrap();
        assert_eq!(h.observed, vec![true, false, false, true]);
        assert_eq!(h.height_m, vec![-0.3, 0.0, 0.0, 0.1]);
        let refs = h.reference_points();
        assert_eq!(refs.len(), 2);
        assert_eq!(refs[0], BevReferencePoint { row: 0, col: 0, point_in_bev: Vec3::new(0.5, 0.5, -0.3) });
        let e = Equirect::new(8, 4);
        let s = spherical_references(&refs, &Isometry3::IDENTITY, e);
        // Cell (0, 0) is forward-left: azimuth +45 deg, below the horizon.
        assert!((s[0].spherical.phi - std::f64::consts::FRAC_PI_4).abs() < 1e-6);
        assert!(s[0].spherical.theta > std::f64::consts::FRAC_PI_2);
        let (u, v) = e.direction_to_pixel(refs[0].point_in_bev);
        assert!((s[0].u as f64 - u).abs() < 1e-5 && (s[0].v as f64 - v).abs() < 1e-5);
    }

    #[test]
    fn labels_check_lengths() {
        let g = BevGrid::new(2, 3, 0.1).unwrap();
        assert!(BevLabels::new(g, vec![0; 5], vec![true; 6]).is_err());
        let l = BevLabels::new(g, vec![1, 2, 3, 4, 5, 6], vec![true, false, true, true, true, true]).unwrap();
        assert_eq!(l.get(0, 1), None);
        assert_eq!(l.get(1, 2), Some(6));
        assert_eq!(l.get(2, 0), None);
        // Observed cells only; class 6 lies beyond a 6-entry histogram and is skipped.
        let mut counts = [0u64; 6];
        l.add_class_counts(&mut counts);
        assert_eq!(counts, [0, 1, 0, 1, 1, 1]);
        l.add_class_counts(&mut counts);
        assert_eq!(counts, [0, 2, 0, 2, 2, 2]);
    }
}
