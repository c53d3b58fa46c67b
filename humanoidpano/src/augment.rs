//! Joint augmentation of a training sample (paper Sec. 3.4 and appendix): flip, yaw rotation and mixing
//! applied together to the panorama, its depth and the BEV target so that they stay aligned. No model code.
//!
//! Geometry (`conventions.md`): flip maps u -> W - u (y -> -y) and BEV column c -> C - 1 - c; yaw by psi rolls
//! the panorama's columns by s = -W psi / (2 pi) and rotates the BEV by psi about its origin (nearest, cells
//! from outside become unobserved). Flip is applied first, then yaw.

use std::f64::consts::TAU;

use glam::{DMat3, DQuat, DVec3};
use rand::Rng;
use serde::{Deserialize, Serialize};

use crate::bev::{BevGrid, BevLabels};
use crate::equirect::{Equirect, wrap_f64};
use crate::error::{Error, Result, checked_area};
use crate::geometry::Isometry3;
use crate::image::{DepthImage, ImageF32, RgbImage};

/// A flip followed by a yaw rotation, applied consistently to every representation.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct JointTransform {
    pub flip: bool,
    /// Rotation of the scene about +z (counter-clockwise seen from above), radians.
    pub yaw_rad: f64,
}

impl JointTransform {
    pub const IDENTITY: Self = Self { flip: false, yaw_rad: 0.0 };

    /// The yaw that shifts a `width`-column panorama by exactly `columns` columns (content moves to larger u).
    pub fn yaw_for_columns(columns: i64, width: u32) -> f64 {
        -TAU * columns as f64 / width as f64
    }

    /// Column shift s = -W psi / (2 pi) of the panorama content.
    pub fn column_shift(&self, width: u32) -> f64 {
        -(width as f64) * self.yaw_rad / TAU
    }

    /// Where the content at continuous pixel (u, v) goes.
    pub fn apply_to_pixel(&self, e: Equirect, u: f64, v: f64) -> (f64, f64) {
        let w = e.width as f64;
        let u = if self.flip { w - u } else { u };
        (wrap_f64(u + self.column_shift(e.width), w), v)
    }

    /// The source pixel of output pixel (u, v) (inverse of [`Self::apply_to_pixel`]).
    pub fn source_of_pixel(&self, e: Equirect, u: f64, v: f64) -> (f64, f64) {
        let w = e.width as f64;
        let u = wrap_f64(u - self.column_shift(e.width), w);
        (if self.flip { wrap_f64(w - u, w) } else { u }, v)
    }

    /// Where a point (or direction) in `bev` / `pano` goes: y -> -y if flipped, then Rz(yaw).
    pub fn apply_to_point(&self, p: DVec3) -> DVec3 {
        let p = if self.flip { DVec3::new(p.x, -p.y, p.z) } else { p };
        let (s, c) = self.yaw_rad.sin_cos();
        DVec3::new(c * p.x - s * p.y, s * p.x + c * p.y, p.z)
    }

    /// `pano_from_bev` after the transform: T is applied in both frames, so the transformed sample's
    /// `pano'_from_bev' = T pano_from_bev T^-1` (a rotation again, also under the flip's mirror).
    pub fn apply_to_pano_from_bev(&self, pano_from_bev: &Isometry3) -> Isometry3 {
        let t = DMat3::from_cols(
            self.apply_to_point(DVec3::X),
            self.apply_to_point(DVec3::Y),
            self.apply_to_point(DVec3::Z),
        );
        let r = t * pano_from_bev.rotation_matrix() * t.inverse();
        Isometry3::new(DQuat::from_mat3(&r).normalize(), self.apply_to_point(pano_from_bev.translation))
    }

    /// Inverse of [`Self::apply_to_point`].
    pub fn source_of_point(&self, p: DVec3) -> DVec3 {
        let (s, c) = self.yaw_rad.sin_cos();
        let q = DVec3::new(c * p.x + s * p.y, -s * p.x + c * p.y, p.z);
        if self.flip { DVec3::new(q.x, -q.y, q.z) } else { q }
    }

    /// Per output column, (source column, fraction towards the next column); exact integers for whole
    /// column shifts.
    fn column_sources(&self, e: Equirect) -> Vec<(usize, f32)> {
        let w = e.width as i64;
        (0..e.width)
            .map(|col| {
                let (u, _) = self.source_of_pixel(e, col as f64 + 0.5, 0.0);
                let x = u - 0.5;
                let mut x0 = x.floor();
                let mut f = x - x0;
                // Snap float noise so that whole-column shifts copy pixels exactly.
                if f > 1.0 - 1e-9 {
                    x0 += 1.0;
                    f = 0.0;
                } else if f < 1e-9 {
                    f = 0.0;
                }
                ((x0 as i64).rem_euclid(w) as usize, f as f32)
            })
            .collect()
    }

    /// Transforms an interleaved f32 panorama (linear interpolation along rows for fractional shifts).
    pub fn apply_to_f32(&self, img: &ImageF32) -> ImageF32 {
        let sources = self.column_sources(img.equirect());
        let (w, ch) = (img.width as usize, img.channels as usize);
        let mut out = img.clone();
        for (src_row, out_row) in img.data.chunks_exact(w * ch).zip(out.data.chunks_exact_mut(w * ch)) {
            for (px, &(c0, f)) in out_row.chunks_exact_mut(ch).zip(&sources) {
                let c1 = (c0 + 1) % w;
                for (k, o) in px.iter_mut().enumerate() {
                    let a = src_row[c0 * ch + k];
                    *o = if f == 0.0 { a } else { a + f * (src_row[c1 * ch + k] - a) };
                }
            }
        }
        out
    }

    /// Transforms an RGB panorama (linear interpolation along rows for fractional shifts, rounded).
    pub fn apply_to_rgb(&self, img: &RgbImage) -> RgbImage {
        let sources = self.column_sources(img.equirect());
        let w = img.width as usize;
        let mut out = img.clone();
        for (src_row, out_row) in img.data.chunks_exact(w * 3).zip(out.data.chunks_exact_mut(w * 3)) {
            for (px, &(c0, f)) in out_row.chunks_exact_mut(3).zip(&sources) {
                let c1 = (c0 + 1) % w;
                for (k, o) in px.iter_mut().enumerate() {
                    let a = src_row[c0 * 3 + k] as f32;
                    let b = src_row[c1 * 3 + k] as f32;
                    *o = (a + f * (b - a) + 0.5) as u8;
                }
            }
        }
        out
    }

    /// Transforms a depth panorama: nearest column (ranges of different surfaces must not be blended).
    pub fn apply_to_depth(&self, depth: &DepthImage) -> DepthImage {
        let sources = self.column_sources(depth.equirect());
        let w = depth.width as usize;
        let mut out = depth.clone();
        for (src_row, out_row) in depth.depth_m.chunks_exact(w).zip(out.depth_m.chunks_exact_mut(w)) {
            for (o, &(c0, f)) in out_row.iter_mut().zip(&sources) {
                *o = src_row[if f < 0.5 { c0 } else { (c0 + 1) % w }];
            }
        }
        out
    }

    /// Transforms BEV labels: each output cell takes the label of the cell containing its centre's source
    /// point; cells whose source lies outside the grid become unobserved.
    pub fn apply_to_bev(&self, bev: &BevLabels) -> BevLabels {
        let grid = bev.grid;
        let mut out = bev.clone();
        for row in 0..grid.rows {
            for col in 0..grid.cols {
                let (x, y) = grid.cell_centre_f64(row as f64, col as f64);
                let s = self.source_of_point(DVec3::new(x, y, 0.0));
                let k = grid.index(row, col);
                let source = cell_at_f64(&grid, s.x, s.y).map(|(r, c)| grid.index(r, c));
                match source {
                    Some(j) => {
                        out.labels[k] = bev.labels[j];
                        out.observed[k] = bev.observed[j];
                    }
                    None => {
                        out.labels[k] = 0;
                        out.observed[k] = false;
                    }
                }
            }
        }
        out
    }
}

/// f64 cell lookup, so that rotated cell centres are not misplaced by f32 rounding.
fn cell_at_f64(grid: &BevGrid, x: f64, y: f64) -> Option<(u32, u32)> {
    let res = grid.resolution_m as f64;
    let r = (grid.rows as f64 / 2.0 - x / res).floor();
    let c = (grid.cols as f64 / 2.0 - y / res).floor();
    (r >= 0.0 && r < grid.rows as f64 && c >= 0.0 && c < grid.cols as f64).then_some((r as u32, c as u32))
}

/// A per-cell class distribution with a per-cell weight (the observed mass).
///
/// For one sample it is the one-hot of the labels with weight 1 on observed cells. Mixing two samples with
/// factor l gives weight l obs1 + (1 - l) obs2 and the distribution (l obs1 onehot(S1) + (1 - l) obs2
/// onehot(S2)) / weight: where both are observed that is the appendix's l onehot(S1) + (1 - l) onehot(S2).
#[derive(Clone, Debug, PartialEq)]
pub struct SoftBevTarget {
    pub grid: BevGrid,
    pub num_classes: usize,
    /// `cells * num_classes`, cell-major; zeros where `weight` is 0.
    pub probs: Vec<f32>,
    pub weight: Vec<f32>,
}

impl SoftBevTarget {
    /// One-hot target of BEV labels; errors on labels outside `num_classes` in observed cells.
    pub fn one_hot(bev: &BevLabels, num_classes: usize) -> Result<Self> {
        let cells = bev.grid.cell_count();
        let len = checked_area("soft bev target", cells, num_classes)?;
        crate::image::check_len("bev labels", cells, bev.labels.len())?;
        crate::image::check_len("bev observed mask", cells, bev.observed.len())?;
        let mut probs = vec![0.0; len];
        let mut weight = vec![0.0; cells];
        for (k, (&label, &obs)) in bev.labels.iter().zip(&bev.observed).enumerate() {
            if !obs {
                continue;
            }
            if label as usize >= num_classes {
                return Err(Error::ClassOutOfRange { class: label, num_classes });
            }
            probs[k * num_classes + label as usize] = 1.0;
            weight[k] = 1.0;
        }
        Ok(Self { grid: bev.grid, num_classes, probs, weight })
    }

    /// `lambda * self + (1 - lambda) * other`, renormalised per cell (see the type's docs).
    pub fn mix(&self, other: &Self, lambda: f32) -> Result<Self> {
        if self.grid != other.grid || self.num_classes != other.num_classes {
            return Err(Error::ShapeMismatch {
                what: "soft bev targets",
                a_width: self.grid.cols as usize,
                a_height: self.grid.rows as usize,
                b_width: other.grid.cols as usize,
                b_height: other.grid.rows as usize,
            });
        }
        check_lambda(lambda)?;
        let n = self.num_classes;
        let mut out = self.clone();
        for (k, w) in out.weight.iter_mut().enumerate() {
            let (wa, wb) = (lambda * self.weight[k], (1.0 - lambda) * other.weight[k]);
            *w = wa + wb;
            for j in 0..n {
                let i = k * n + j;
                out.probs[i] = if *w > 0.0 { (wa * self.probs[i] + wb * other.probs[i]) / *w } else { 0.0 };
            }
        }
        Ok(out)
    }

    /// The distribution of cell (row, col), `None` outside the grid.
    pub fn cell(&self, row: u32, col: u32) -> Option<&[f32]> {
        if row >= self.grid.rows || col >= self.grid.cols {
            return None;
        }
        let k = self.grid.index(row, col) * self.num_classes;
        self.probs.get(k..k + self.num_classes)
    }
}

fn check_lambda(lambda: f32) -> Result<()> {
    if (0.0..=1.0).contains(&lambda) {
        Ok(())
    } else {
        Err(Error::InvalidParameter { name: "lambda", value: lambda as f64, reason: "must be in [0, 1]" })
    }
}

/// One training sample: panorama I (f32, any channels), depth D and the BEV ground truth.
#[derive(Clone, Debug, PartialEq)]
pub struct TrainingSample {
    pub pano: ImageF32,
    pub depth: DepthImage,
    pub bev: BevLabels,
    /// The camera's tilt against gravity (`pano_from_bev`, a rotation; identity when unknown).
    pub pano_from_bev: Isometry3,
    /// The camera's height above the floor, metres, when the recording gives it.
    pub camera_height_m: Option<f32>,
}

/// The random draws of one augmentation.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct AugmentParams {
    pub transform: JointTransform,
    /// Mixing factor l for the first sample, when mixing.
    pub mix_lambda: Option<f32>,
}

/// Augmentation probabilities and ranges. The paper gives no values; these defaults are ours.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct AugmentConfig {
    pub flip_prob: f64,
    /// Yaw is drawn uniformly in [-max_yaw_rad, max_yaw_rad].
    pub max_yaw_rad: f64,
    /// Round the yaw to whole panorama columns, so that the pano and depth are shifted without resampling.
    pub whole_columns: bool,
    pub mix_prob: f64,
    /// l is drawn uniformly in [min, max] (within [0, 1]).
    pub mix_lambda_range: (f32, f32),
}

impl Default for AugmentConfig {
    fn default() -> Self {
        Self {
            flip_prob: 0.5,
            max_yaw_rad: std::f64::consts::PI,
            whole_columns: true,
            mix_prob: 0.25,
            mix_lambda_range: (0.5, 1.0),
        }
    }
}

impl AugmentConfig {
    /// Draws the parameters for a panorama of `width` columns.
    pub fn sample(&self, rng: &mut impl Rng, width: u32) -> AugmentParams {
        let flip = rng.random_bool(self.flip_prob.clamp(0.0, 1.0));
        let max_yaw = self.max_yaw_rad.abs();
        let mut yaw_rad = if max_yaw > 0.0 { rng.random_range(-max_yaw..=max_yaw) } else { 0.0 };
        if self.whole_columns && width > 0 {
            let columns = (-yaw_rad * width as f64 / TAU).round() as i64;
            yaw_rad = JointTransform::yaw_for_columns(columns, width);
        }
        let mix = rng.random_bool(self.mix_prob.clamp(0.0, 1.0));
        let (lo, hi) = self.mix_lambda_range;
        let (lo, hi) = (lo.clamp(0.0, 1.0), hi.clamp(0.0, 1.0));
        let mix_lambda = mix.then(|| if hi > lo { rng.random_range(lo..=hi) } else { lo });
        AugmentParams { transform: JointTransform { flip, yaw_rad }, mix_lambda }
    }
}

/// An augmented sample: panorama, depth and soft BEV target.
#[derive(Clone, Debug, PartialEq)]
pub struct AugmentedSample {
    pub pano: ImageF32,
    pub depth: DepthImage,
    pub target: SoftBevTarget,
    /// `pano_from_bev` of the transformed sample (of the depth's sample when mixing).
    pub pano_from_bev: Isometry3,
    /// The camera height of the depth's sample (flips and yaw rotations keep it).
    pub camera_height_m: Option<f32>,
    pub params: AugmentParams,
}

/// Applies `params` to `a` (and mixes in `b` when `params.mix_lambda` is set; `b` is then required). The
/// same geometric transform is applied to both samples before mixing. Mixed depth is the depth of the
/// dominant sample (l >= 0.5 picks `a`): a blend of two ranges is no surface, and P comes from D.
pub fn augment(
    a: &TrainingSample,
    b: Option<&TrainingSample>,
    params: &AugmentParams,
    num_classes: usize,
) -> Result<AugmentedSample> {
    check_sample(a)?;
    let t = params.transform;
    let pano_a = t.apply_to_f32(&a.pano);
    let depth_a = t.apply_to_depth(&a.depth);
    let target_a = SoftBevTarget::one_hot(&t.apply_to_bev(&a.bev), num_classes)?;
    let gravity_a = t.apply_to_pano_from_bev(&a.pano_from_bev);
    let Some(lambda) = params.mix_lambda else {
        return Ok(AugmentedSample {
            pano: pano_a,
            depth: depth_a,
            target: target_a,
            pano_from_bev: gravity_a,
            camera_height_m: a.camera_height_m,
            params: *params,
        });
    };
    check_lambda(lambda)?;
    let b = b.ok_or(Error::InvalidParameter {
        name: "mix_lambda",
        value: lambda as f64,
        reason: "mixing needs a second sample",
    })?;
    check_sample(b)?;
    same_shape("panoramas", (a.pano.width, a.pano.height), (b.pano.width, b.pano.height))?;
    same_shape("pano channels", (a.pano.channels, 1), (b.pano.channels, 1))?;
    same_shape("depth images", (a.depth.width, a.depth.height), (b.depth.width, b.depth.height))?;
    let pano_b = t.apply_to_f32(&b.pano);
    let target_b = SoftBevTarget::one_hot(&t.apply_to_bev(&b.bev), num_classes)?;
    let mut pano = pano_a;
    for (x, &y) in pano.data.iter_mut().zip(&pano_b.data) {
        *x = lambda * *x + (1.0 - lambda) * y;
    }
    let (depth, pano_from_bev, camera_height_m) = if lambda >= 0.5 {
        (depth_a, gravity_a, a.camera_height_m)
    } else {
        (t.apply_to_depth(&b.depth), t.apply_to_pano_from_bev(&b.pano_from_bev), b.camera_height_m)
    };
    let target = target_a.mix(&target_b, lambda)?;
    Ok(AugmentedSample { pano, depth, target, pano_from_bev, camera_height_m, params: *params })
}

fn check_sample(s: &TrainingSample) -> Result<()> {
    let n = checked_area("pano", s.pano.width as usize, s.pano.height as usize)?;
    crate::image::check_len("pano data", n * s.pano.channels as usize, s.pano.data.len())?;
    let n = checked_area("depth", s.depth.width as usize, s.depth.height as usize)?;
    crate::image::check_len("depth data", n, s.depth.depth_m.len())?;
    s.bev.grid.validate()?;
    crate::image::check_len("bev labels", s.bev.grid.cell_count(), s.bev.labels.len())?;
    crate::image::check_len("bev observed mask", s.bev.grid.cell_count(), s.bev.observed.len())
}

fn same_shape(what: &'static str, a: (u32, u32), b: (u32, u32)) -> Result<()> {
    if a == b {
        Ok(())
    } else {
        Err(Error::ShapeMismatch {
            what,
            a_width: a.0 as usize,
            a_height: a.1 as usize,
            b_width: b.0 as usize,
            b_height: b.1 as usize,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng as _;

    fn ramp(width: u32, height: u32) -> ImageF32 {
        let data = (0..width * height).map(|k| (k % width) as f32).collect();
        ImageF32::from_raw(width, height, 1, data).unwrap()
    }

    #[test]
    fn flip_and_whole_column_yaw_are_exact_permutations() {
        let img = ramp(8, 2);
        let flipped = JointTransform { flip: true, yaw_rad: 0.0 }.apply_to_f32(&img);
        assert_eq!(&flipped.data[..8], &[7.0, 6.0, 5.0, 4.0, 3.0, 2.0, 1.0, 0.0]);
        // Yaw +90 deg: content moves 2 columns to smaller u.
        let t = JointTransform { flip: false, yaw_rad: std::f64::consts::FRAC_PI_2 };
        assert_eq!(t.column_shift(8), -2.0);
        assert_eq!(&t.apply_to_f32(&img).data[..8], &[2.0, 3.0, 4.0, 5.0, 6.0, 7.0, 0.0, 1.0]);
        let half = JointTransform { flip: false, yaw_rad: JointTransform::yaw_for_columns(1, 8) / 2.0 };
        assert_eq!(half.apply_to_f32(&img).data[1], 0.5);
    }

    #[test]
    fn the_camera_tilt_follows_the_transform_in_both_frames() {
        // A camera tilted 3 deg in roll and 2 in pitch: a bev point X is seen at R X in pano. After the
        // transform T (applied in both frames) the same scene point is T X in bev and T R X in pano.
        let tilt = Isometry3::from_yaw_pitch_roll(0.0, 2f64.to_radians(), 3f64.to_radians(), DVec3::ZERO);
        for (flip, yaw) in [(false, 0.0), (true, 0.0), (false, 0.7), (true, -2.1)] {
            let t = JointTransform { flip, yaw_rad: yaw };
            let moved = t.apply_to_pano_from_bev(&tilt);
            assert!((moved.rotation.length() - 1.0).abs() < 1e-12);
            for x in [DVec3::new(1.0, 2.0, -0.5), DVec3::new(-3.0, 0.5, 1.0)] {
                let want = t.apply_to_point(tilt.transform_point(x));
                let got = moved.transform_point(t.apply_to_point(x));
                assert!((want - got).length() < 1e-12, "flip {flip} yaw {yaw}: {want} vs {got}");
            }
        }
        // No tilt stays no tilt.
        let id = JointTransform { flip: true, yaw_rad: 1.0 }.apply_to_pano_from_bev(&Isometry3::IDENTITY);
        assert!(id.rotation.angle_between(DQuat::IDENTITY) < 1e-12);
    }

    #[test]
    fn bev_flip_mirrors_columns_and_yaw_rotates_about_the_origin() {
        let grid = BevGrid::new(4, 4, 1.0).unwrap();
        let labels: Vec<u8> = (0..16).collect();
        let bev = BevLabels::fully_observed(grid, labels).unwrap();
        let f = JointTransform { flip: true, yaw_rad: 0.0 }.apply_to_bev(&bev);
        assert_eq!(&f.labels[..4], &[3, 2, 1, 0]);
        // +90 deg about z: forward (row 0) content moves to the left (column 0).
        let r = JointTransform { flip: false, yaw_rad: std::f64::consts::FRAC_PI_2 }.apply_to_bev(&bev);
        assert_eq!(r.get(3, 0), Some(0));
        assert_eq!(r.get(0, 0), Some(3));
        assert!(r.observed.iter().all(|&o| o));
        // 45 deg: corners come from outside the grid.
        let d = JointTransform { flip: false, yaw_rad: std::f64::consts::FRAC_PI_4 }.apply_to_bev(&bev);
        assert_eq!(d.get(0, 0), None);
    }

    #[test]
    fn mixing_gives_soft_targets_and_checks_inputs() {
        let grid = BevGrid::new(1, 2, 1.0).unwrap();
        let sample = |label: u8, value: f32, observed: Vec<bool>| TrainingSample {
            pano: ImageF32::from_raw(4, 2, 1, vec![value; 8]).unwrap(),
            depth: DepthImage::from_raw(4, 2, vec![value; 8]).unwrap(),
            bev: BevLabels::new(grid, vec![label; 2], observed).unwrap(),
            pano_from_bev: Isometry3::from_yaw_pitch_roll(0.0, value as f64 * 1e-3, 0.0, DVec3::ZERO),
            camera_height_m: Some(value / 10.0),
        };
        let a = sample(1, 10.0, vec![true, true]);
        let b = sample(2, 20.0, vec![true, false]);
        let params = AugmentParams { transform: JointTransform::IDENTITY, mix_lambda: Some(0.75) };
        let out = augment(&a, Some(&b), &params, 3).unwrap();
        assert!(out.pano.data.iter().all(|&x| (x - 12.5).abs() < 1e-5));
        assert_eq!(out.depth, a.depth);
        // The depth's sample gives the tilt.
        let tilt_of = |o: &AugmentedSample, s: &TrainingSample| {
            o.pano_from_bev.rotation.angle_between(s.pano_from_bev.rotation)
        };
        assert!(tilt_of(&out, &a) < 1e-9);
        let under = AugmentParams { mix_lambda: Some(0.25), ..params };
        let mixed_under = augment(&a, Some(&b), &under, 3).unwrap();
        assert!(tilt_of(&mixed_under, &b) < 1e-9);
        assert_eq!((out.camera_height_m, mixed_under.camera_height_m), (Some(1.0), Some(2.0)));
        assert_eq!(out.target.cell(0, 0), Some(&[0.0, 0.75, 0.25][..]));
        assert_eq!(out.target.weight, vec![1.0, 0.75]);
        assert_eq!(out.target.cell(0, 1), Some(&[0.0, 1.0, 0.0][..]));
        assert!(augment(&a, None, &params, 3).is_err());
        let bad = AugmentParams { mix_lambda: Some(1.5), ..params };
        assert!(augment(&a, Some(&b), &bad, 3).is_err());
        assert!(augment(&a, None, &AugmentParams::default(), 1).is_err());
    }

    #[test]
    fn sampled_yaw_is_whole_columns() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
        let cfg = AugmentConfig::default();
        for _ in 0..50 {
            let p = cfg.sample(&mut rng, 64);
            let s = p.transform.column_shift(64);
            assert!((s - s.round()).abs() < 1e-9);
            if let Some(l) = p.mix_lambda {
                assert!((0.5..=1.0).contains(&l));
            }
        }
    }
}
