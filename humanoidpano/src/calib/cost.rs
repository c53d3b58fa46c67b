//! Alignment costs between a panorama and LiDAR points under a candidate `pano_from_lidar`: grey images and
//! their pyramid, normalised information distance (image grey vs LiDAR intensity), depth-edge alignment and
//! hidden-point culling. No optimiser and no I/O.

use std::f32::consts::{PI, TAU};

use glam::{Mat3, Vec3};
use rayon::prelude::*;

use super::{Error, Result};
use crate::error::checked_area;
use crate::fastmath::atan2_f32;
use crate::image::{RgbImage, bilinear_taps};
use crate::{Equirect, Isometry3, LidarPoint};

/// A single-channel equirectangular image with values in [0, 1].
#[derive(Clone, Debug, PartialEq)]
pub struct GreyImage {
    pub width: u32,
    pub height: u32,
    /// `width * height` values, row-major.
    pub data: Vec<f32>,
}

impl GreyImage {
    pub fn from_raw(width: u32, height: u32, data: Vec<f32>) -> Result<Self> {
        let n = checked_area("grey image", width as usize, height as usize)?;
        if data.len() != n {
            return Err(Error::LengthMismatch { what: "grey image data", expected: n, actual: data.len() });
        }
        Ok(Self { width, height, data })
    }

    /// Rec. 709 luma of the sRGB bytes, in [0, 1].
    pub fn from_rgb(rgb: &RgbImage) -> Self {
        let data = rgb
            .data
            .chunks_exact(3)
            .map(|p| (0.2126 * p[0] as f32 + 0.7152 * p[1] as f32 + 0.0722 * p[2] as f32) / 255.0)
            .collect();
        Self { width: rgb.width, height: rgb.height, data }
    }

    pub fn equirect(&self) -> Equirect {
        Equirect::new(self.width, self.height)
    }

    /// Bilinear sample at continuous (u, v): columns wrap, rows clamp; 0 for non-finite input.
    #[inline]
    pub fn sample(&self, u: f32, v: f32) -> f32 {
        let Some(taps) = bilinear_taps(self.width, self.height, u, v) else { return 0.0 };
        let mut s = 0.0;
        for (index, w) in taps {
            s += w * self.data.get(index).copied().unwrap_or(0.0);
        }
        s
    }

    /// Half the size by 2 x 2 box averaging (an odd last column or row is dropped); `None` below 2 x 2.
    pub fn half(&self) -> Option<Self> {
        let (w, h) = (self.width as usize / 2, self.height as usize / 2);
        if w == 0 || h == 0 {
            return None;
        }
        let src_w = self.width as usize;
        let mut data = vec![0.0f32; w * h];
        data.par_chunks_mut(w).enumerate().for_each(|(r, row)| {
            let a = &self.data[2 * r * src_w..];
            let b = &self.data[(2 * r + 1) * src_w..];
            for (c, out) in row.iter_mut().enumerate() {
                *out = 0.25 * (a[2 * c] + a[2 * c + 1] + b[2 * c] + b[2 * c + 1]);
            }
        });
        Some(Self { width: w as u32, height: h as u32, data })
    }

    /// The image halved until its width is at most `max_width` (at least one pixel).
    pub fn at_most(&self, max_width: u32) -> Self {
        let mut image = self.clone();
        while image.width > max_width.max(1) {
            match image.half() {
                Some(smaller) => image = smaller,
                None => break,
            }
        }
        image
    }

    /// Histogram equalisation (256 levels): every value replaced by its rank in [0, 1]. Makes the
    /// histogram binning of NID independent of exposure.
    pub fn equalised(&self) -> Self {
        let level = |x: f32| ((x.clamp(0.0, 1.0) * 255.0).round() as usize).min(255);
        let mut counts = [0usize; 256];
        for &x in &self.data {
            counts[level(x)] += 1;
        }
        let total = self.data.len().max(1) as f32;
        let mut lut = [0.0f32; 256];
        let mut below = 0usize;
        for (l, &c) in counts.iter().enumerate() {
            // Mid-rank of the level.
            lut[l] = (below as f32 + 0.5 * c as f32) / total;
            below += c;
        }
        Self {
            width: self.width,
            height: self.height,
            data: self.data.iter().map(|&x| lut[level(x)]).collect(),
        }
    }

    /// Gradient magnitude (Sobel, columns wrap, rows clamp), divided by its 98th percentile and clamped to
    /// [0, 1], then blurred by two 3 x 3 box passes so that the edge cost is smooth over a few pixels.
    pub fn edge_strength(&self) -> Self {
        let (w, h) = (self.width as usize, self.height as usize);
        let at = |c: isize, r: isize| {
            let c = c.rem_euclid(w as isize) as usize;
            let r = r.clamp(0, h as isize - 1) as usize;
            self.data[r * w + c]
        };
        let mut mag = vec![0.0f32; w * h];
        mag.par_chunks_mut(w).enumerate().for_each(|(r, row)| {
            let r = r as isize;
            for (c, out) in row.iter_mut().enumerate() {
                let c = c as isize;
                let gx = at(c + 1, r - 1) + 2.0 * at(c + 1, r) + at(c + 1, r + 1)
                    - at(c - 1, r - 1)
                    - 2.0 * at(c - 1, r)
                    - at(c - 1, r + 1);
                let gy = at(c - 1, r + 1) + 2.0 * at(c, r + 1) + at(c + 1, r + 1)
                    - at(c - 1, r - 1)
                    - 2.0 * at(c, r - 1)
                    - at(c + 1, r - 1);
                *out = (gx * gx + gy * gy).sqrt();
            }
        });
        let mut sorted: Vec<f32> = mag.iter().copied().step_by(7).collect();
        sorted.sort_by(f32::total_cmp);
        let p98 = sorted.get(sorted.len() * 98 / 100).copied().unwrap_or(1.0).max(1e-6);
        for m in &mut mag {
            *m = (*m / p98).min(1.0);
        }
        let mut image = Self { width: self.width, height: self.height, data: mag };
        image = image.box3();
        image.box3()
    }

    fn box3(&self) -> Self {
        let (w, h) = (self.width as usize, self.height as usize);
        let mut out = vec![0.0f32; w * h];
        out.par_chunks_mut(w).enumerate().for_each(|(r, row)| {
            for (c, o) in row.iter_mut().enumerate() {
                let mut s = 0.0;
                for dr in [-1isize, 0, 1] {
                    let rr = (r as isize + dr).clamp(0, h as isize - 1) as usize;
                    for dc in [w - 1, 0, 1] {
                        s += self.data[rr * w + (c + dc) % w];
                    }
                }
                *o = s / 9.0;
            }
        });
        Self { width: self.width, height: self.height, data: out }
    }
}

/// How the LiDAR moved at one instant, in its own frame then: metres and radians per second.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Motion {
    pub linear: Vec3,
    pub angular: Vec3,
}

impl Motion {
    /// Where a point fixed in the world, at `p` in the LiDAR frame at that instant, lies in the LiDAR frame
    /// `dt_s` seconds later (first order: exact enough for the few tens of ms calibration moves it).
    #[inline]
    pub fn moved(&self, p: Vec3, dt_s: f32) -> Vec3 {
        p - dt_s * (self.linear + self.angular.cross(p))
    }
}

/// One panorama and the LiDAR points captured with it, expressed in the LiDAR frame at one instant: the
/// panorama's stamp minus `reference_offset_s` (de-skewed by the caller; 0 without a time-offset estimate).
/// With the LiDAR's `motion` at that instant the cost can move the points to another camera time.
#[derive(Clone, Debug, PartialEq)]
pub struct CalibFrame {
    pub stamp_ns: u64,
    pub grey: GreyImage,
    pub points: Vec<LidarPoint>,
    /// The camera time offset (stamp minus true mid-exposure) the points were de-skewed for, seconds.
    pub reference_offset_s: f64,
    /// The LiDAR's motion at the points' instant (`None`: the time offset cannot be estimated).
    pub motion: Option<Motion>,
}

impl CalibFrame {
    /// A frame whose points are expressed at the panorama stamp, without motion.
    pub fn new(stamp_ns: u64, rgb: &RgbImage, points: Vec<LidarPoint>) -> Self {
        Self { stamp_ns, grey: GreyImage::from_rgb(rgb), points, reference_offset_s: 0.0, motion: None }
    }

    /// The frame with its points' instant (`stamp - reference_offset_s`) and the LiDAR's motion then.
    pub fn with_motion(self, reference_offset_s: f64, motion: Motion) -> Self {
        Self { reference_offset_s, motion: Some(motion), ..self }
    }
}

/// When the camera saw what it saw: the time offset (camera stamp minus the true mid-exposure time) and the
/// rolling-shutter readout (top row to bottom row), seconds.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct CameraTiming {
    pub offset_s: f64,
    pub readout_s: f64,
}

/// How a dual-fisheye panorama was stitched: the front and the back lens centre `lens_separation_m` apart
/// along the camera's x axis (the front one at +x), each lens's image mapped onto a sphere of `radius_m`
/// about the camera centre. A point at that radius lands where a single centre of projection puts it; a
/// nearer one is displaced away from its lens's axis and a farther one towards it, by up to about
/// `separation / 2 * |1/r - 1/R|` radians, most at the seams (longitudes +-90 deg), where the two lenses
/// disagree. Deviation from
/// conventions.md's single-centre equirectangular model, used only when the recording states it.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Stitch {
    pub lens_separation_m: f32,
    pub radius_m: f32,
}

impl Stitch {
    /// A single centre of projection.
    pub const NONE: Self = Self { lens_separation_m: 0.0, radius_m: 0.0 };

    /// The stitch, or an error unless the separation is in [0, 0.5] m and (with a separation) the radius
    /// finite and over the separation.
    pub fn new(lens_separation_m: f64, radius_m: f64) -> Result<Self> {
        let bad =
            |name, value: f64, reason| Err(Error::InvalidOption { name, value: value.to_string(), reason });
        if !(0.0..=0.5).contains(&lens_separation_m) {
            return bad("lens_separation_m", lens_separation_m, "must be within 0 ..= 0.5 m");
        }
        if lens_separation_m == 0.0 {
            return Ok(Self::NONE);
        }
        if !(radius_m.is_finite() && radius_m > lens_separation_m) {
            return bad("stitch_radius_m", radius_m, "must be finite and exceed the lens separation");
        }
        Ok(Self { lens_separation_m: lens_separation_m as f32, radius_m: radius_m as f32 })
    }

    fn is_none(&self) -> bool {
        !(self.lens_separation_m > 0.0)
    }

    /// The direction (not normalised) of the panorama pixel that shows camera-frame point `q`: the point of
    /// the stitch sphere on the ray from the lens that sees `q` (the front one for `q.x >= 0`) through it;
    /// `q` itself for one centre of projection.
    #[inline(always)]
    pub fn direction(&self, q: Vec3) -> Vec3 {
        if self.is_none() {
            return q;
        }
        let (c, a) = stitch_ray(0.5 * self.lens_separation_m, q.x);
        let s = stitch_scale(c, a, q.y, q.z, self.radius_m * self.radius_m);
        Vec3::new(c + s * a, s * q.y, s * q.z)
    }
}

/// The lens centre's x (`half` towards the side of `qx`) and the ray's x from it to the point.
#[inline(always)]
fn stitch_ray(half: f32, qx: f32) -> (f32, f32) {
    let c = half.copysign(qx);
    (c, qx - c)
}

/// Where the ray `(c, 0, 0) + s * (ax, y, z)` meets the sphere of squared radius `r2`: the positive root of
/// `|c + s a|^2 = r2`.
#[inline(always)]
fn stitch_scale(c: f32, ax: f32, y: f32, z: f32, r2: f32) -> f32 {
    let aa = ax * ax + y * y + z * z;
    let ca = c * ax;
    ((ca * ca - aa * (c * c - r2)).max(0.0).sqrt() - ca) / aa
}

/// Camera-side projection of one LiDAR-frame point: (u, v, range) in an equirect of `w` x `h`, through
/// `stitch`.
#[inline(always)]
fn project(m: &Mat3, t: Vec3, p: Vec3, w: f32, h: f32, stitch: &Stitch) -> (f32, f32, f32) {
    let q0 = *m * p + t;
    let q = if stitch.is_none() { q0 } else { stitch.direction(q0) };
    let horizontal = (q.x * q.x + q.y * q.y).sqrt();
    let phi = atan2_f32(q.y, q.x);
    let lat = atan2_f32(q.z, horizontal);
    let u_raw = w * (0.5 - phi * (1.0 / TAU));
    let u = if u_raw >= w { u_raw - w } else { u_raw };
    (u, h * (0.5 - lat * (1.0 / PI)), q0.length())
}

fn split(pano_from_lidar: &Isometry3) -> (Mat3, Vec3) {
    (pano_from_lidar.rotation_matrix().as_mat3(), pano_from_lidar.translation.as_vec3())
}

/// Which points the camera is taken to see and which lie on a depth discontinuity, judged on a z-buffer of
/// `grid_width` x `grid_width / 2` cells seen from the camera at `pano_from_lidar`.
#[derive(Clone, Debug, PartialEq)]
pub struct Visibility {
    /// Not occluded by a nearer point in the 3 x 3 neighbourhood (relative margin `occlusion_ratio`).
    pub visible: Vec<bool>,
    /// Visible and in front of a clearly farther neighbour: the near side of a depth edge.
    pub depth_edge: Vec<bool>,
}

/// Hidden-point culling and depth-edge detection. The LiDAR sits below the camera, so near an object's
/// outline it sees background the camera cannot: such a point has a neighbour (seen from the camera) much
/// nearer than itself. `occlusion_ratio` 0.8 hides a point with a neighbour nearer than 0.8 x its range
/// minus 5 cm; smooth slanted surfaces (a floor at grazing angle) stay visible.
pub fn visibility(
    points: &[LidarPoint],
    pano_from_lidar: &Isometry3,
    grid_width: u32,
    occlusion_ratio: f32,
) -> Visibility {
    let gw = grid_width.max(4) as usize;
    let gh = gw / 2;
    let (m, t) = split(pano_from_lidar);
    let cells: Vec<(usize, f32)> = points
        .iter()
        .map(|p| {
            let (u, v, r) = project(&m, t, p.position, gw as f32, gh as f32, &Stitch::NONE);
            let c = (u as usize).min(gw - 1);
            let row = (v.max(0.0) as usize).min(gh - 1);
            (row * gw + c, r)
        })
        .collect();
    let mut nearest = vec![f32::INFINITY; gw * gh];
    let mut farthest = vec![0.0f32; gw * gh];
    for &(cell, r) in &cells {
        if r.is_finite() && r > 0.0 {
            nearest[cell] = nearest[cell].min(r);
            farthest[cell] = farthest[cell].max(r);
        }
    }
    let mut visible = Vec::with_capacity(points.len());
    let mut depth_edge = Vec::with_capacity(points.len());
    for &(cell, r) in &cells {
        let (row, col) = (cell / gw, cell % gw);
        let (mut near, mut far) = (f32::INFINITY, 0.0f32);
        for dr in [-1isize, 0, 1] {
            let rr = row as isize + dr;
            if rr < 0 || rr >= gh as isize {
                continue;
            }
            for dc in [gw - 1, 0, 1] {
                let k = rr as usize * gw + (col + dc) % gw;
                near = near.min(nearest[k]);
                far = far.max(farthest[k]);
            }
        }
        let seen = r.is_finite() && r > 0.0 && near >= occlusion_ratio * r - 0.05;
        visible.push(seen);
        depth_edge.push(seen && far * occlusion_ratio - 0.05 > r);
    }
    Visibility { visible, depth_edge }
}

/// Quantile bin edges of `values` for `bins` equally populated bins (`bins - 1` edges).
pub fn quantile_edges(values: &[f32], bins: usize) -> Vec<f32> {
    let mut sorted: Vec<f32> = values.iter().copied().filter(|x| x.is_finite()).collect();
    sorted.sort_by(f32::total_cmp);
    if sorted.is_empty() || bins < 2 {
        return Vec::new();
    }
    (1..bins).map(|k| sorted[(k * sorted.len() / bins).min(sorted.len() - 1)]).collect()
}

/// One frame prepared for repeated cost evaluation at one pyramid level.
#[derive(Clone, Debug)]
struct PreparedFrame {
    grey: GreyImage,
    edges: GreyImage,
    /// The points in image order at the reference extrinsic (row-major), so that the samples of an
    /// evaluation walk the image nearly in memory order.
    positions: Vec<Vec3>,
    /// `positions` as plain arrays, for the vectorised projection.
    xyz: Vec<[f32; 3]>,
    intensity_bins: Vec<u8>,
    /// Per point its row's exposure relative to the middle row, as a fraction of the readout in
    /// [-0.5, 0.5], judged at the reference extrinsic (a few pixels' move changes it by < 1 %).
    row_phase: Vec<f32>,
    /// Per point its region's index (row-major, see [`CostOptions::regions`]).
    region: Vec<u16>,
    /// Indices into `positions` of the depth-edge points.
    edge_points: Vec<u32>,
    /// `grey` (equalised) in 1/255 steps: a quarter of the memory, so an evaluation's samples stay in
    /// cache (the 16-bin histogram does not resolve the difference).
    grey8: Vec<u8>,
    reference_offset_s: f32,
    motion: Option<Motion>,
}

/// How the alignment cost is built.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct CostOptions {
    /// Histogram bins per axis of the NID joint histogram.
    pub bins: usize,
    /// Weight of the depth-edge term (0: NID only, the default). Off by default because it is biased:
    /// the LiDAR sits below the camera, so the near-side edge points it finds lie just inside an outline
    /// and pull the estimate (measured on synthetic walks: minimum 1 deg / 6 cm off the truth).
    pub edge_weight: f64,
    /// Points used per frame at most (evenly subsampled).
    pub max_points_per_frame: usize,
    /// Cull points the camera cannot see (see [`visibility`]).
    pub cull_hidden: bool,
    pub occlusion_ratio: f32,
    /// Points nearer to the LiDAR than this are dropped (the robot's own body).
    pub min_range_m: f32,
    pub max_range_m: f32,
    /// The panorama's regions, columns x rows, each with its own joint histogram (1 x 1: one for the whole
    /// image). How LiDAR reflectivity follows the image grey varies with the material; a region sees few
    /// materials, so its histogram stays sharp where one global histogram mixes them. Each point's region
    /// is fixed where it lands at the level's reference extrinsic.
    pub regions: (u8, u8),
    /// How the panoramas were stitched ([`Stitch::NONE`]: one centre of projection).
    pub stitch: Stitch,
}

impl Default for CostOptions {
    fn default() -> Self {
        Self {
            bins: 16,
            edge_weight: 0.0,
            max_points_per_frame: 20_000,
            cull_hidden: true,
            occlusion_ratio: 0.8,
            min_range_m: 0.3,
            max_range_m: 30.0,
            regions: (1, 1),
            stitch: Stitch::NONE,
        }
    }
}

/// The two terms of the cost for one extrinsic.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct CostTerms {
    /// Normalised information distance in [0, 1] (0: image grey determines LiDAR intensity).
    pub nid: f64,
    /// 1 - mean edge strength under the depth-edge points, in [0, 1] (0: every depth edge on an image edge).
    pub edge: f64,
    /// Points that landed in the histogram.
    pub points: usize,
}

/// The alignment cost of a set of frames at one image resolution.
#[derive(Clone, Debug)]
pub struct AlignmentCost {
    frames: Vec<PreparedFrame>,
    options: CostOptions,
    equirect: Equirect,
}

impl AlignmentCost {
    /// Prepares `frames` at a working width of at most `max_width` pixels. Culling and depth edges are
    /// judged once at `reference` (the current estimate); they change little within a refinement step.
    pub fn new(
        frames: &[CalibFrame],
        reference: &Isometry3,
        max_width: u32,
        options: CostOptions,
    ) -> Result<Self> {
        if options.bins < 2 || options.bins > 256 {
            return Err(Error::InvalidOption {
                name: "bins",
                value: options.bins.to_string(),
                reason: "must be 2 ..= 256",
            });
        }
        if options.regions.0 == 0 || options.regions.1 == 0 {
            return Err(Error::InvalidOption {
                name: "regions",
                value: format!("{}x{}", options.regions.0, options.regions.1),
                reason: "must be at least 1x1",
            });
        }
        if !(options.min_range_m >= 0.0 && options.max_range_m > options.min_range_m) {
            return Err(Error::InvalidOption {
                name: "max_range_m",
                value: options.max_range_m.to_string(),
                reason: "must exceed min_range_m >= 0",
            });
        }
        if frames.is_empty() {
            return Err(Error::NothingUsable { what: "frames" });
        }
        // Range gate and subsampling first; intensity bins are global over all frames.
        let kept: Vec<Vec<LidarPoint>> = frames
            .iter()
            .map(|f| {
                let usable: Vec<LidarPoint> = f
                    .points
                    .iter()
                    .filter(|p| {
                        let r = p.position.length();
                        r.is_finite() && r >= options.min_range_m && r <= options.max_range_m
                    })
                    .copied()
                    .collect();
                let stride = usable.len().div_ceil(options.max_points_per_frame.max(1)).max(1);
                usable.into_iter().step_by(stride).collect()
            })
            .collect();
        let intensities: Vec<f32> = kept.iter().flatten().map(|p| p.intensity).step_by(3).collect();
        let edges = quantile_edges(&intensities, options.bins);
        let prepared: Vec<PreparedFrame> = frames
            .par_iter()
            .zip(kept)
            .map(|(frame, points)| {
                let grey_raw = frame.grey.at_most(max_width);
                let grid = (grey_raw.width / 4).clamp(64, 512);
                let vis = if options.cull_hidden {
                    visibility(&points, reference, grid, options.occlusion_ratio)
                } else {
                    Visibility { visible: vec![true; points.len()], depth_edge: vec![false; points.len()] }
                };
                let (m, t) = split(reference);
                let (w, h) = (grey_raw.width as f32, grey_raw.height as f32);
                let (rx, ry) = (u16::from(options.regions.0), u16::from(options.regions.1));
                let region_of = |u: f32, v: f32| {
                    let c = ((u / w * rx as f32).max(0.0) as u16).min(rx - 1);
                    let r = ((v / h * ry as f32).max(0.0) as u16).min(ry - 1);
                    r * rx + c
                };
                // (pixel key, row phase, point, depth edge, region) of the visible points, sorted by pixel.
                let mut seen: Vec<(u32, f32, &LidarPoint, bool, u16)> = points
                    .iter()
                    .enumerate()
                    .filter(|&(k, _)| vis.visible[k])
                    .map(|(k, p)| {
                        let (u, v, _) = project(&m, t, p.position, w, h, &options.stitch);
                        let row = v.clamp(0.0, h - 1.0) as u32;
                        let key = row * grey_raw.width + (u.clamp(0.0, w - 1.0) as u32);
                        (key, (v / h).clamp(0.0, 1.0) - 0.5, p, vis.depth_edge[k], region_of(u, v))
                    })
                    .collect();
                seen.sort_by_key(|s| s.0);
                let mut positions = Vec::with_capacity(seen.len());
                let mut intensity_bins = Vec::with_capacity(seen.len());
                let mut row_phase = Vec::with_capacity(seen.len());
                let mut edge_points = Vec::new();
                let mut region = Vec::with_capacity(seen.len());
                for (_, phase, p, edge, r) in seen {
                    region.push(r);
                    if edge {
                        edge_points.push(positions.len() as u32);
                    }
                    positions.push(p.position);
                    intensity_bins.push(edges.partition_point(|&e| e <= p.intensity) as u8);
                    row_phase.push(phase);
                }
                let grey = grey_raw.equalised();
                PreparedFrame {
                    edges: if options.edge_weight > 0.0 {
                        grey_raw.edge_strength()
                    } else {
                        grey_raw.clone()
                    },
                    grey8: grey.data.iter().map(|&x| (x.clamp(0.0, 1.0) * 255.0).round() as u8).collect(),
                    grey,
                    xyz: positions.iter().map(|p| p.to_array()).collect(),
                    positions,
                    intensity_bins,
                    row_phase,
                    region,
                    edge_points,
                    reference_offset_s: frame.reference_offset_s as f32,
                    motion: frame.motion,
                }
            })
            .collect();
        let points: usize = prepared.iter().map(|f| f.positions.len()).sum();
        if points == 0 {
            return Err(Error::NothingUsable { what: "LiDAR points in range" });
        }
        let equirect = prepared[0].grey.equirect();
        Ok(Self { frames: prepared, options, equirect })
    }

    /// How many regions (joint histograms) one evaluation fills.
    fn region_count(&self) -> usize {
        usize::from(self.options.regions.0) * usize::from(self.options.regions.1)
    }

    /// The working resolution.
    pub fn equirect(&self) -> Equirect {
        self.equirect
    }

    pub fn options(&self) -> CostOptions {
        self.options
    }

    /// Points used (after range gate, subsampling and culling).
    pub fn point_count(&self) -> usize {
        self.frames.iter().map(|f| f.positions.len()).sum()
    }

    pub fn edge_point_count(&self) -> usize {
        self.frames.iter().map(|f| f.edge_points.len()).sum()
    }

    /// The scalar cost `nid + edge_weight * edge` minimised by the refinement, each frame's points where
    /// they were de-skewed to.
    pub fn cost(&self, pano_from_lidar: &Isometry3) -> f64 {
        let terms = self.terms(pano_from_lidar);
        terms.nid + self.options.edge_weight * terms.edge
    }

    /// [`AlignmentCost::cost`] with the camera's timing: every point moved (with its frame's motion) to when
    /// the camera saw it. Frames without motion keep their points.
    pub fn cost_timed(&self, pano_from_lidar: &Isometry3, timing: Option<&CameraTiming>) -> f64 {
        let terms = self.terms_timed(pano_from_lidar, timing);
        terms.nid + self.options.edge_weight * terms.edge
    }

    /// Both terms over all frames (one joint histogram for all of them).
    pub fn terms(&self, pano_from_lidar: &Isometry3) -> CostTerms {
        self.terms_timed(pano_from_lidar, None)
    }

    /// [`AlignmentCost::terms`] with the camera's timing (see [`AlignmentCost::cost_timed`]).
    pub fn terms_timed(&self, pano_from_lidar: &Isometry3, timing: Option<&CameraTiming>) -> CostTerms {
        let (bins, regions) = (self.options.bins, self.region_count());
        let (hist, edge_sum, edge_n) = self
            .frames
            .par_iter()
            .map(|f| {
                frame_statistics(
                    f,
                    pano_from_lidar,
                    timing,
                    bins,
                    regions,
                    self.options.edge_weight > 0.0,
                    &self.options.stitch,
                )
            })
            .reduce(
                || (vec![0.0; regions * bins * bins], 0.0, 0usize),
                |(mut h, s, n), (h2, s2, n2)| {
                    h.iter_mut().zip(&h2).for_each(|(a, b)| *a += b);
                    (h, s + s2, n + n2)
                },
            );
        let points = hist.iter().sum::<f64>().round() as usize;
        CostTerms {
            nid: regional_nid(&hist, bins),
            edge: if edge_n > 0 { 1.0 - edge_sum / edge_n as f64 } else { 1.0 },
            points,
        }
    }

    /// Per-frame terms (for drift plots): one histogram per frame.
    pub fn frame_terms(&self, pano_from_lidar: &Isometry3) -> Vec<CostTerms> {
        self.frame_terms_timed(pano_from_lidar, None)
    }

    /// Each frame's NID alone, with the camera's timing (see [`AlignmentCost::cost_timed`]).
    pub fn frame_nids_timed(&self, pano_from_lidar: &Isometry3, timing: &CameraTiming) -> Vec<f64> {
        let (bins, regions) = (self.options.bins, self.region_count());
        self.frames
            .par_iter()
            .map(|f| {
                regional_nid(
                    &frame_statistics(
                        f,
                        pano_from_lidar,
                        Some(timing),
                        bins,
                        regions,
                        false,
                        &self.options.stitch,
                    )
                    .0,
                    bins,
                )
            })
            .collect()
    }

    /// Each frame's share of the points used (summing to 1; 0 for a frame without points).
    pub fn frame_weights(&self) -> Vec<f64> {
        let total = self.point_count().max(1) as f64;
        self.frames.iter().map(|f| f.positions.len() as f64 / total).collect()
    }

    /// Median distance of the points from the LiDAR, metres (0 without points).
    pub fn median_range_m(&self) -> f64 {
        let mut ranges: Vec<f32> =
            self.frames.iter().flat_map(|f| f.positions.iter().step_by(16).map(|p| p.length())).collect();
        if ranges.is_empty() {
            return 0.0;
        }
        let mid = ranges.len() / 2;
        let (_, median, _) = ranges.select_nth_unstable_by(mid, f32::total_cmp);
        *median as f64
    }

    pub fn frames_with_points(&self) -> usize {
        self.frames.iter().filter(|f| !f.positions.is_empty()).count()
    }

    /// How far, on average over the points, moving the camera's time offset by `ds_s` seconds moves them
    /// in the working image, pixels (`None` when no frame has motion). Large: the time offset is observable.
    pub fn time_sensitivity_px(
        &self,
        pano_from_lidar: &Isometry3,
        timing: &CameraTiming,
        ds_s: f64,
    ) -> Option<f64> {
        let (m, t) = split(pano_from_lidar);
        let stitch = &self.options.stitch;
        let shifted = CameraTiming { offset_s: timing.offset_s + ds_s, ..*timing };
        let (sum, count) = self
            .frames
            .par_iter()
            .filter_map(|f| {
                let motion = f.motion?;
                let (w, h) = (f.grey.width as f32, f.grey.height as f32);
                let at = |timing: &CameraTiming| (timing.offset_s as f32, timing.readout_s as f32);
                let mut sum = 0.0f64;
                for (&p, &phase) in f.positions.iter().zip(&f.row_phase).step_by(8) {
                    let (u0, v0, _) = project_timed(f, &motion, at(timing), phase, &m, t, p, w, h, stitch);
                    let (u1, v1, _) = project_timed(f, &motion, at(&shifted), phase, &m, t, p, w, h, stitch);
                    let du = (u1 - u0).abs();
                    let du = du.min(w - du);
                    sum += ((du * du + (v1 - v0) * (v1 - v0)) as f64).sqrt();
                }
                Some((sum, f.positions.len().div_ceil(8)))
            })
            .reduce(|| (0.0, 0), |a, b| (a.0 + b.0, a.1 + b.1));
        (count > 0).then(|| sum / count as f64)
    }

    /// Per-frame terms with the camera's timing.
    pub fn frame_terms_timed(
        &self,
        pano_from_lidar: &Isometry3,
        timing: Option<&CameraTiming>,
    ) -> Vec<CostTerms> {
        let (bins, regions) = (self.options.bins, self.region_count());
        self.frames
            .par_iter()
            .map(|f| {
                let (hist, s, n) =
                    frame_statistics(f, pano_from_lidar, timing, bins, regions, true, &self.options.stitch);
                CostTerms {
                    nid: regional_nid(&hist, bins),
                    edge: if n > 0 { 1.0 - s / n as f64 } else { 1.0 },
                    points: f.positions.len(),
                }
            })
            .collect()
    }
}

/// Where the camera saw point `p` of `frame`: `p` moved by the frame's motion from its instant to the
/// exposure of its row (`row_phase` of the readout from the middle row).
#[inline(always)]
#[allow(clippy::too_many_arguments)]
fn project_timed(
    frame: &PreparedFrame,
    motion: &Motion,
    timing: (f32, f32),
    row_phase: f32,
    m: &Mat3,
    t: Vec3,
    p: Vec3,
    w: f32,
    h: f32,
    stitch: &Stitch,
) -> (f32, f32, f32) {
    let (offset_s, readout_s) = timing;
    let dt = frame.reference_offset_s - offset_s + readout_s * row_phase;
    project(m, t, motion.moved(p, dt), w, h, stitch)
}

/// Bilinear sample in [0, 1] of a `width` x `height` image of 1/255 steps at (u, v), as
/// [`GreyImage::sample`] does (columns wrap, rows clamp; 0 for non-finite input) but without integer
/// division on the hot path: `u` in [0, width), as [`project`] gives it.
#[inline(always)]
fn sample_projected(data: &[u8], width: u32, height: u32, u: f32, v: f32) -> f32 {
    let (w, h) = (width as usize, height as usize);
    if !(u.is_finite() && v.is_finite()) || w == 0 || h == 0 || data.len() < w * h {
        return 0.0;
    }
    let wf = w as f32;
    let u = if (0.0..wf).contains(&u) { u } else { u.rem_euclid(wf) };
    let u = if u < wf { u } else { 0.0 };
    let x = u - 0.5;
    // x >= -0.5: truncating x + 1 is floor(x) + 1.
    let x0p = (x + 1.0) as usize;
    let fx = x + 1.0 - x0p as f32;
    let x0 = if x0p == 0 { w - 1 } else { x0p - 1 };
    let x1 = if x0 + 1 == w { 0 } else { x0 + 1 };
    // Clamping y to the outer row centres reads what clamping the rows does.
    let y = (v - 0.5).clamp(0.0, (h - 1) as f32);
    let y0 = y as usize;
    let fy = y - y0 as f32;
    let y1 = (y0 + 1).min(h - 1);
    let (r0, r1) = (y0 * w, y1 * w);
    let at = |k: usize| f32::from(data[k]);
    let (a, b, c, e) = (at(r0 + x0), at(r0 + x1), at(r1 + x0), at(r1 + x1));
    let top = a + fx * (b - a);
    let bottom = c + fx * (e - c);
    (top + fy * (bottom - top)) * (1.0 / 255.0)
}

/// One evaluation's projection of a frame's points: the extrinsic as plain numbers, the motion and the
/// timing (`base_dt` = reference offset - camera offset, `readout`), the image size.
#[derive(Clone, Copy)]
struct Sweep {
    m: [f32; 9],
    t: [f32; 3],
    /// linear, angular, base_dt, readout; all zero without timing.
    motion: [f32; 8],
    /// Half the lens separation and the squared stitch radius (see [`Stitch`]); 0, 0 for one centre.
    stitch: [f32; 2],
    w: f32,
    h: f32,
}

impl Sweep {
    fn new(m: &Mat3, t: Vec3, timed: Option<(Motion, f32, f32)>, stitch: &Stitch, w: f32, h: f32) -> Self {
        let c = m.to_cols_array();
        let motion = match timed {
            Some((mo, base_dt, readout)) => [
                mo.linear.x,
                mo.linear.y,
                mo.linear.z,
                mo.angular.x,
                mo.angular.y,
                mo.angular.z,
                base_dt,
                readout,
            ],
            None => [0.0; 8],
        };
        // Row-major rows of the rotation.
        let stitch = if stitch.is_none() {
            [0.0; 2]
        } else {
            [0.5 * stitch.lens_separation_m, stitch.radius_m * stitch.radius_m]
        };
        Self {
            m: [c[0], c[3], c[6], c[1], c[4], c[7], c[2], c[5], c[8]],
            t: t.to_array(),
            motion,
            stitch,
            w,
            h,
        }
    }
}

/// The pixel of every point (`xyz` interleaved, `phase` its row's exposure phase) under `sweep`: what
/// [`project_timed`] gives (and [`project`] without timing), written to `us`, `vs`; through the stitch when
/// `STITCHED`.
#[inline(always)]
fn project_points_body<const STITCHED: bool>(
    s: &Sweep,
    xyz: &[[f32; 3]],
    phase: &[f32],
    us: &mut [f32],
    vs: &mut [f32],
) {
    let [m0, m1, m2, m3, m4, m5, m6, m7, m8] = s.m;
    let [half, r2] = s.stitch;
    let [tx, ty, tz] = s.t;
    let [lx, ly, lz, ax, ay, az, base_dt, readout] = s.motion;
    let (w, h) = (s.w, s.h);
    for (((p, &ph), u), v) in xyz.iter().zip(phase).zip(us.iter_mut()).zip(vs.iter_mut()) {
        let [x, y, z] = *p;
        // Moved by the motion over dt (0 without timing): p - dt * (linear + angular x p).
        let dt = base_dt + readout * ph;
        let (cx, cy, cz) = (ay * z - az * y, az * x - ax * z, ax * y - ay * x);
        let (x, y, z) = (x - dt * (lx + cx), y - dt * (ly + cy), z - dt * (lz + cz));
        let qx = m0 * x + m1 * y + m2 * z + tx;
        let qy = m3 * x + m4 * y + m5 * z + ty;
        let qz = m6 * x + m7 * y + m8 * z + tz;
        let (qx, qy, qz) = if STITCHED {
            let (c, a) = stitch_ray(half, qx);
            let k = stitch_scale(c, a, qy, qz, r2);
            (c + k * a, k * qy, k * qz)
        } else {
            (qx, qy, qz)
        };
        let horizontal = (qx * qx + qy * qy).sqrt();
        let phi = atan2_f32(qy, qx);
        let lat = atan2_f32(qz, horizontal);
        let u_raw = w * (0.5 - phi * (1.0 / TAU));
        *u = if u_raw >= w { u_raw - w } else { u_raw };
        *v = h * (0.5 - lat * (1.0 / PI));
    }
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
fn project_points_avx2<const STITCHED: bool>(
    s: &Sweep,
    xyz: &[[f32; 3]],
    phase: &[f32],
    us: &mut [f32],
    vs: &mut [f32],
) {
    project_points_body::<STITCHED>(s, xyz, phase, us, vs)
}

/// [`project_points_body`], eight points at a time where the CPU has AVX2.
fn project_points(s: &Sweep, xyz: &[[f32; 3]], phase: &[f32], us: &mut [f32], vs: &mut [f32]) {
    #[cfg(target_arch = "x86_64")]
    if std::arch::is_x86_feature_detected!("avx2") && std::arch::is_x86_feature_detected!("fma") {
        // SAFETY: the CPU has the features the function is compiled for (checked just above).
        return unsafe {
            if s.stitch[0] > 0.0 {
                project_points_avx2::<true>(s, xyz, phase, us, vs)
            } else {
                project_points_avx2::<false>(s, xyz, phase, us, vs)
            }
        };
    }
    if s.stitch[0] > 0.0 {
        project_points_body::<true>(s, xyz, phase, us, vs)
    } else {
        project_points_body::<false>(s, xyz, phase, us, vs)
    }
}

/// Joint histogram (LiDAR intensity bin x image grey, soft-binned) and the edge sum of one frame.
fn frame_statistics(
    frame: &PreparedFrame,
    pano_from_lidar: &Isometry3,
    timing: Option<&CameraTiming>,
    bins: usize,
    regions: usize,
    with_edges: bool,
    stitch: &Stitch,
) -> (Vec<f64>, f64, usize) {
    let (m, t) = split(pano_from_lidar);
    let (w, h) = (frame.grey.width as f32, frame.grey.height as f32);
    // A timing that moves no point (the frame's own offset, global shutter) is the untimed projection.
    let timed = match (frame.motion, timing) {
        (Some(motion), Some(timing))
            if !(timing.offset_s as f32 == frame.reference_offset_s && timing.readout_s == 0.0) =>
        {
            Some((motion, (timing.offset_s as f32, timing.readout_s as f32)))
        }
        _ => None,
    };
    let at = |k: usize, p: Vec3| match &timed {
        Some((motion, timing)) => {
            let phase = frame.row_phase.get(k).copied().unwrap_or(0.0);
            project_timed(frame, motion, *timing, phase, &m, t, p, w, h, stitch)
        }
        None => project(&m, t, p, w, h, stitch),
    };
    let mut hist = vec![0.0f32; regions * bins * bins];
    let top = (bins - 1) as f32;
    // Two phases: every point's pixel first (a loop the compiler vectorises), then the samples and the
    // histogram (gathers and scatters, scalar).
    let n = frame.positions.len();
    let (mut us, mut vs) = (vec![0.0f32; n], vec![0.0f32; n]);
    let sweep = Sweep::new(
        &m,
        t,
        timed.map(|(motion, (offset_s, readout_s))| (motion, frame.reference_offset_s - offset_s, readout_s)),
        stitch,
        w,
        h,
    );
    project_points(&sweep, &frame.xyz, &frame.row_phase, &mut us, &mut vs);
    for (((&u, &v), &ib), &region) in us.iter().zip(&vs).zip(&frame.intensity_bins).zip(&frame.region) {
        let g =
            sample_projected(&frame.grey8, frame.grey.width, frame.grey.height, u, v).clamp(0.0, 1.0) * top;
        let g0 = (g as usize).min(bins - 2);
        let f = g - g0 as f32;
        let row = (region as usize * bins + ib as usize) * bins;
        if let Some(cells) = hist.get_mut(row + g0..row + g0 + 2) {
            cells[0] += 1.0 - f;
            cells[1] += f;
        }
    }
    let mut edge_sum = 0.0f64;
    if with_edges {
        for &k in &frame.edge_points {
            if let Some(p) = frame.positions.get(k as usize) {
                let (u, v, _) = at(k as usize, *p);
                edge_sum += frame.edges.sample(u, v) as f64;
            }
        }
    }
    let n = if with_edges { frame.edge_points.len() } else { 0 };
    (hist.into_iter().map(f64::from).collect(), edge_sum, n)
}

/// The point-weighted mean of the NIDs of consecutive `bins` x `bins` joint histograms (one per region), 1
/// without points.
pub fn regional_nid(hist: &[f64], bins: usize) -> f64 {
    let cells = bins * bins;
    if cells == 0 || !hist.len().is_multiple_of(cells) {
        return 1.0;
    }
    let (mut sum, mut total) = (0.0, 0.0);
    for region in hist.chunks_exact(cells) {
        let n: f64 = region.iter().sum();
        if n > 0.0 {
            sum += n * nid(region, bins);
            total += n;
        }
    }
    if total > 0.0 { sum / total } else { 1.0 }
}

/// Normalised information distance of a `bins` x `bins` joint histogram: (H(X,Y) - I(X;Y)) / H(X,Y).
pub fn nid(hist: &[f64], bins: usize) -> f64 {
    let total: f64 = hist.iter().sum();
    if total.is_nan() || total <= 0.0 || hist.len() != bins * bins {
        return 1.0;
    }
    let plogp = |c: f64| {
        if c > 0.0 {
            let p = c / total;
            -p * p.ln()
        } else {
            0.0
        }
    };
    let joint: f64 = hist.iter().map(|&c| plogp(c)).sum();
    let hx: f64 = (0..bins).map(|r| plogp(hist[r * bins..(r + 1) * bins].iter().sum())).sum();
    let hy: f64 = (0..bins).map(|c| plogp((0..bins).map(|r| hist[r * bins + c]).sum())).sum();
    if joint <= 0.0 {
        return 0.0;
    }
    let mi = hx + hy - joint;
    ((joint - mi) / joint).clamp(0.0, 1.0)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::calib::perturb;
    use glam::DVec3;

    #[test]
    fn nid_is_zero_for_dependence_and_one_for_independence() {
        // Diagonal: Y determined by X.
        let mut diag = vec![0.0; 16];
        for k in 0..4 {
            diag[k * 4 + k] = 10.0;
        }
        assert!(nid(&diag, 4).abs() < 1e-12);
        // Product of marginals: independent.
        let uniform = vec![1.0; 16];
        assert!((nid(&uniform, 4) - 1.0).abs() < 1e-12);
        assert_eq!(nid(&[0.0; 16], 4), 1.0);
        assert_eq!(nid(&[1.0; 3], 4), 1.0);
    }

    #[test]
    fn regional_nid_is_the_point_weighted_mean_of_the_regions() {
        let mut diag = vec![0.0; 16];
        for k in 0..4 {
            diag[k * 4 + k] = 30.0 / 4.0;
        }
        let uniform = vec![1.0; 16];
        // One region: the plain NID.
        assert_eq!(regional_nid(&uniform, 4), nid(&uniform, 4));
        // 30 points at NID 0 and 16 at NID 1; an empty region counts for nothing.
        let two: Vec<f64> = [diag.clone(), uniform.clone(), vec![0.0; 16]].concat();
        assert!((regional_nid(&two, 4) - 16.0 / 46.0).abs() < 1e-12);
        assert_eq!(regional_nid(&[0.0; 32], 4), 1.0);
        assert_eq!(regional_nid(&[1.0; 20], 4), 1.0);
        // Two materials, reflectivity following the grey in one and its inverse in the other: apart, each
        // region's Y is X's function (NID 0); pooled, every X has two Y values (H(X,Y) = 3, I = 1 bit).
        let mut anti = vec![0.0; 16];
        for k in 0..4 {
            anti[k * 4 + 3 - k] = 30.0 / 4.0;
        }
        let pooled: Vec<f64> = diag.iter().zip(&anti).map(|(a, b)| a + b).collect();
        assert!((nid(&pooled, 4) - 2.0 / 3.0).abs() < 1e-12);
        assert!(regional_nid(&[diag, anti].concat(), 4).abs() < 1e-12);
    }

    #[test]
    fn regions_keep_two_materials_apart_in_the_cost() {
        // A 128 x 64 panorama and one point per pixel 5 m away; reflectivity follows the grey in the left
        // half and its inverse in the right half (two materials).
        let (w, h) = (128u32, 64u32);
        let grey_at = |c: u32, r: u32| {
            let (x, y) = (c as f32 / w as f32 * TAU * 3.0, r as f32 / h as f32 * PI * 4.0);
            0.5 + 0.25 * x.sin() + 0.2 * y.cos()
        };
        let grey: Vec<f32> = (0..h).flat_map(|r| (0..w).map(move |c| grey_at(c, r))).collect();
        let mut points = Vec::new();
        for r in 6..h - 6 {
            for c in 0..w {
                let (u, v) = (c as f32 + 0.5, r as f32 + 0.5);
                let (phi, lat) = ((0.5 - u / w as f32) * TAU, (0.5 - v / h as f32) * PI);
                let dir = Vec3::new(lat.cos() * phi.cos(), lat.cos() * phi.sin(), lat.sin());
                let g = grey_at(c, r);
                let intensity = 255.0 * if c < w / 2 { g } else { 1.0 - g };
                points.push(LidarPoint { position: 5.0 * dir, intensity, ..Default::default() });
            }
        }
        let frame = CalibFrame {
            stamp_ns: 0,
            grey: GreyImage::from_raw(w, h, grey).unwrap(),
            points,
            reference_offset_s: 0.0,
            motion: None,
        };
        let id = Isometry3::IDENTITY;
        let options = |regions| CostOptions { regions, cull_hidden: false, ..CostOptions::default() };
        let cost =
            |regions| AlignmentCost::new(std::slice::from_ref(&frame), &id, w, options(regions)).unwrap();
        let (global, regional) = (cost((1, 1)), cost((2, 1)));
        let (g0, r0) = (global.terms(&id).nid, regional.terms(&id).nid);
        assert!(g0 > 0.5, "pooled: {g0}");
        assert!(r0 < g0 - 0.15, "regional {r0} vs pooled {g0}");
        // Aligned is the regional cost's minimum over a yaw sweep of +-4 pixels.
        for k in [-4.0, -2.0, -1.0, 1.0, 2.0, 4.0] {
            let yawed = perturb(&id, &[0.0, 0.0, k * TAU as f64 / w as f64, 0.0, 0.0, 0.0]);
            let nid = regional.terms(&yawed).nid;
            assert!(nid > r0, "{k} px: {nid} vs {r0}");
        }
        assert!(matches!(
            AlignmentCost::new(std::slice::from_ref(&frame), &id, w, options((0, 4))),
            Err(Error::InvalidOption { name: "regions", .. })
        ));
    }

    #[test]
    fn the_stitch_puts_a_point_on_its_lens_ray_and_the_vectorised_projection_agrees() {
        let stitch = Stitch::new(0.03, 2.0).unwrap();
        let points = [
            Vec3::new(0.0, 1.0, 0.0),
            Vec3::new(-0.3, 0.8, 0.2),
            Vec3::new(3.0, -4.0, 1.0),
            Vec3::new(-6.0, 0.5, -1.0),
            Vec3::new(0.05, -0.7, 0.1),
        ];
        for q in points {
            // On the stitch sphere, and on the ray from the lens of q's side through q.
            let d = stitch.direction(q);
            let c = Vec3::new(0.015f32.copysign(q.x), 0.0, 0.0);
            assert!((d.length() - 2.0).abs() < 1e-5, "{q}: {d}");
            assert!((d - c).normalize().cross((q - c).normalize()).length() < 1e-5, "{q}: {d}");
            assert!((d - c).dot(q - c) > 0.0, "{q}: {d}");
        }
        // A point at the stitch radius keeps its direction; one 1 m away at the seam moves towards the
        // back by about separation / 2 * (1/r - 1/R) = 7.5 mrad.
        let on_sphere = Vec3::new(1.2, -1.0, 0.9).normalize() * 2.0;
        assert!(stitch.direction(on_sphere).angle_between(on_sphere) < 1e-4);
        let seam = stitch.direction(Vec3::new(0.0, 1.0, 0.0));
        let shift = (seam.x / seam.length()).asin();
        assert!((shift + 0.0075).abs() < 0.0004, "{shift}");
        assert_eq!(Stitch::NONE.direction(on_sphere).normalize(), on_sphere.normalize());
        // The vectorised projection is the scalar one, with and without the stitch.
        let (m, t) = (Mat3::from_rotation_z(0.3) * Mat3::from_rotation_x(0.1), Vec3::new(0.01, -0.02, -0.1));
        let xyz: Vec<[f32; 3]> = points.iter().map(|p| p.to_array()).collect();
        for st in [stitch, Stitch::NONE] {
            let sweep = Sweep::new(&m, t, None, &st, 1024.0, 512.0);
            let (mut us, mut vs) = (vec![0.0; xyz.len()], vec![0.0; xyz.len()]);
            project_points(&sweep, &xyz, &vec![0.0; xyz.len()], &mut us, &mut vs);
            for (k, p) in points.iter().enumerate() {
                let (u, v, _) = project(&m, t, *p, 1024.0, 512.0, &st);
                assert!(
                    (u - us[k]).abs() < 1e-2 && (v - vs[k]).abs() < 1e-2,
                    "{p}: {u},{v} vs {},{}",
                    us[k],
                    vs[k]
                );
            }
        }
        // The stitch moves the seam points by pixels at this width, and the lens centres the most.
        let (u0, _, _) = project(&Mat3::IDENTITY, Vec3::ZERO, points[0], 1024.0, 512.0, &Stitch::NONE);
        let (u1, _, _) = project(&Mat3::IDENTITY, Vec3::ZERO, points[0], 1024.0, 512.0, &stitch);
        assert!((u1 - u0).abs() > 1.0, "{u0} vs {u1}");
        for (separation, radius) in
            [(-0.01, 2.0), (0.03, 0.02), (0.03, f64::NAN), (f64::NAN, 2.0), (0.6, 2.0)]
        {
            assert!(Stitch::new(separation, radius).is_err(), "{separation} {radius}");
        }
        assert_eq!(Stitch::new(0.0, f64::NAN).unwrap(), Stitch::NONE);
    }

    #[test]
    fn pyramid_equalisation_and_edges() {
        let data: Vec<f32> = (0..64 * 32).map(|k| ((k % 64) as f32 / 63.0).powi(2)).collect();
        let g = GreyImage::from_raw(64, 32, data).unwrap();
        let half = g.half().unwrap();
        assert_eq!((half.width, half.height), (32, 16));
        assert!((half.data[0] - 0.25 * (0.0 + 2.0 * (1.0f32 / 63.0).powi(2))).abs() < 1e-6);
        assert_eq!(g.at_most(16).width, 16);
        let eq = g.equalised();
        // Monotone in the input and spread over [0, 1].
        assert!(eq.data[1] >= eq.data[0] && eq.data[63] > 0.95 && eq.data[0] < 0.05);
        // A vertical step: the edge image peaks at the step (and at the wrap seam).
        let step: Vec<f32> = (0..64 * 32).map(|k| if (k % 64) < 32 { 0.0 } else { 1.0 }).collect();
        let e = GreyImage::from_raw(64, 32, step).unwrap().edge_strength();
        let row = &e.data[16 * 64..17 * 64];
        assert!(row[32] > 0.5 && row[31] > 0.5 && row[16] == 0.0, "{row:?}");
        assert!(GreyImage::from_raw(4, 4, vec![0.0; 3]).is_err());
    }

    #[test]
    fn the_projected_sampler_reads_what_the_general_one_does() {
        let bytes: Vec<u8> = (0..16 * 8).map(|k| ((k * 37) % 256) as u8).collect();
        let g = GreyImage::from_raw(16, 8, bytes.iter().map(|&b| b as f32 / 255.0).collect()).unwrap();
        let fast = |u: f32, v: f32| sample_projected(&bytes, 16, 8, u, v);
        // Across the wrap seam, the top and bottom rows and the interior.
        for k in 0..400 {
            let u = (k as f32 * 0.3917) % 16.0;
            let v = (k as f32 * 0.2113) % 8.0;
            assert!(
                (fast(u, v) - g.sample(u, v)).abs() < 1e-5,
                "({u}, {v}): {} vs {}",
                fast(u, v),
                g.sample(u, v)
            );
        }
        for (u, v) in
            [(0.0, 0.0), (15.99, 7.99), (0.2, 4.0), (15.7, 0.1), (16.0, 2.0), (-1.0, 2.0), (40.3, -3.0)]
        {
            assert!((fast(u, v) - g.sample(u, v)).abs() < 1e-5, "({u}, {v})");
        }
        assert_eq!(fast(f32::NAN, 1.0), 0.0);
        assert_eq!(sample_projected(&bytes[..10], 16, 8, 1.0, 1.0), 0.0);
    }

    #[test]
    fn a_point_behind_a_nearer_one_is_hidden_and_the_near_one_is_an_edge() {
        let p = |x: f32, y: f32, z: f32| LidarPoint { position: Vec3::new(x, y, z), ..Default::default() };
        // A near point and a far point along almost the same ray from the camera, plus a far lone point.
        let points = [p(1.0, 0.0, 0.0), p(4.0, 0.01, 0.0), p(-4.0, 0.0, 0.0)];
        let vis = visibility(&points, &Isometry3::from_translation(DVec3::new(0.0, 0.0, 0.0)), 64, 0.8);
        assert_eq!(vis.visible, [true, false, true]);
        assert_eq!(vis.depth_edge, [true, false, false]);
    }

    #[test]
    fn bad_options_and_empty_input_are_errors() {
        let frame = CalibFrame {
            stamp_ns: 0,
            grey: GreyImage::from_raw(8, 4, vec![0.5; 32]).unwrap(),
            points: vec![LidarPoint { position: Vec3::new(100.0, 0.0, 0.0), ..Default::default() }],
            reference_offset_s: 0.0,
            motion: None,
        };
        let id = Isometry3::IDENTITY;
        assert!(matches!(
            AlignmentCost::new(&[], &id, 8, CostOptions::default()),
            Err(Error::NothingUsable { .. })
        ));
        assert!(matches!(
            AlignmentCost::new(std::slice::from_ref(&frame), &id, 8, CostOptions::default()),
            Err(Error::NothingUsable { .. })
        ));
        let bad = CostOptions { bins: 1, ..Default::default() };
        assert!(matches!(AlignmentCost::new(&[frame], &id, 8, bad), Err(Error::InvalidOption { .. })));
    }
}
