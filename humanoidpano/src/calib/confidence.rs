//! How far a refinement can be trusted: a per-parameter uncertainty from leaving each frame out of the cost's
//! local quadratic model (a jackknife over frames), how much the camera's time offset moves the points, and
//! a verdict with its reasons. No optimiser and no I/O.
//!
//! The cost is the NID of joint histograms (one per panorama region, see `CostOptions::regions`) pooled
//! over all frames. Around the estimate `x*` it is modelled as
//! the point-weighted sum of the frames' own NIDs, each a quadratic `c_k(x) ~ c_k + g_k.x + x.H_k.x / 2`
//! measured by one central-difference stencil (every stencil point scores all frames at once). Without frame
//! `k` the minimum moves to `x_-k = -(H - w_k H_k)^-1 (g - w_k g_k)`; the jackknife variance of those is the
//! frames' scatter, to which a resolution floor (a fraction of a pixel) is added: a bias all frames share is
//! not in their scatter. A direction the cost does not change along (the time offset of a robot standing
//! still) has no curvature: its parameters get an infinite uncertainty.

use serde::{Deserialize, Serialize};

use super::cost::{AlignmentCost, CameraTiming};
use super::optimise::{NelderMeadOptions, nelder_mead};
use super::perturb;
use crate::Isometry3;

/// What the assessment measures and when it calls a result weak.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct AssessOptions {
    /// Stencil steps: rotation in pixels of the working width, translation in metres, time in seconds.
    pub rotation_step_px: f64,
    pub translation_step_m: f64,
    pub time_step_s: f64,
    /// The floor of every uncertainty: an alignment is judged to about this fraction of a pixel of the
    /// working image whatever the frames agree on (a bias they share, from stitching seams, occlusions or
    /// reflectivity, is not in their scatter). Added in quadrature: rotation this many pixels' angle,
    /// translation that angle at the points' median range, time offset the time the points take to move
    /// it.
    pub resolution_floor_px: f64,
    /// Weak above these one-sigma uncertainties (any rotation axis, any translation axis, the time offset):
    /// the frames disagree or the cost hardly changes (see [`WeakReason`]).
    pub max_rotation_deg: f64,
    pub max_translation_m: f64,
    pub max_time_offset_s: f64,
    /// Weak when a 10 ms change of the time offset moves the points by less than this on average, pixels of
    /// a 2048-wide panorama (the robot hardly moved: the time offset cannot be seen).
    pub min_motion_px: f64,
    /// Fewest frames for the jackknife.
    pub min_frames: usize,
    /// Weak when the NID at the estimate is above this: image grey and LiDAR reflectivity share too little
    /// information for any alignment to stand out. Picked from the realistic bench (docs/calibration.md):
    /// the one scene whose result was wrong ended at 0.979 to 0.980, every other at 0.967 or below.
    pub max_nid: f64,
    /// Other starts tried around the camera's vertical axis, evenly spaced (0: none): each refined briefly
    /// (rotation only, on the coarsest level); one that ends at a lower cost than the estimate means the
    /// estimate is a local minimum, the start outside the basin of the best alignment.
    pub basin_probes: usize,
    /// Cost evaluations per probe.
    pub probe_evaluations: usize,
}

impl Default for AssessOptions {
    fn default() -> Self {
        Self {
            rotation_step_px: 1.0,
            translation_step_m: 0.01,
            time_step_s: 0.003,
            resolution_floor_px: 0.3,
            max_rotation_deg: 0.25,
            max_translation_m: 0.02,
            max_time_offset_s: 0.005,
            min_motion_px: 1.0,
            min_frames: 3,
            max_nid: 0.975,
            basin_probes: 11,
            probe_evaluations: 120,
        }
    }
}

/// One standard deviation of each estimated parameter (infinite: the frames do not constrain it): the
/// frames' scatter and the resolution floor in quadrature. Rotation as the rotation-vector components about
/// the camera's x, y, z axes (the axes of [`perturb`]).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Uncertainty {
    pub rotation_deg: [f64; 3],
    /// `None` when the translation was held fixed.
    pub translation_m: Option<[f64; 3]>,
    /// `None` when the time offset was held fixed.
    pub time_offset_s: Option<f64>,
    /// Frames the jackknife left out one at a time.
    pub frames: usize,
}

impl Uncertainty {
    /// The largest rotation-axis sigma, degrees.
    pub fn max_rotation_deg(&self) -> f64 {
        self.rotation_deg.iter().copied().fold(0.0, f64::max)
    }

    /// The largest translation-axis sigma, metres (0 when held fixed).
    pub fn max_translation_m(&self) -> f64 {
        self.translation_m.map_or(0.0, |t| t.iter().copied().fold(0.0, f64::max))
    }
}

/// Why a result is not to be trusted.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "reason", rename_all = "snake_case")]
pub enum WeakReason {
    /// The jackknife needs `needed` frames with points.
    TooFewFrames { frames: usize, needed: usize },
    /// The NID at the estimate is above the limit: too little shared information.
    LittleSharedInformation { nid: f64, limit: f64 },
    /// A 10 ms change of the time offset moves the points `pixels` on average (2048-wide panorama).
    TooLittleMotion { pixels: f64 },
    /// The time offset's sigma is above the limit.
    TimeOffsetUncertain { sigma_ms: f64 },
    /// Some rotation axis's sigma is above the limit.
    RotationUncertain { sigma_deg: f64 },
    /// Some translation axis's sigma is above the limit: too little structure near the robot.
    TranslationUncertain { sigma_cm: f64 },
    /// The cost is not at a minimum the frames agree on: the curvature is not positive, typically a start
    /// outside the basin of the true alignment.
    NotAMinimum,
    /// A start turned `yaw_deg` about the camera's vertical axis ends at a lower cost (coarsest level) than
    /// the estimate: the estimate is a local minimum.
    OutsideBasin { yaw_deg: f64, probe_cost: f64, cost: f64 },
    /// The refinement ended no better than the start; the start is returned.
    WorseThanStart { initial_cost: f64, final_cost: f64 },
}

impl std::fmt::Display for WeakReason {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Self::TooFewFrames { frames, needed } => {
                write!(f, "{frames} frames with points; the uncertainty needs {needed}")
            }
            Self::LittleSharedInformation { nid, limit } => write!(
                f,
                "image grey and LiDAR reflectivity share too little information: NID {nid:.4} > {limit}"
            ),
            Self::TooLittleMotion { pixels } => write!(
                f,
                "too little motion for the time offset: 10 ms moves the points {pixels:.2} px (2048-wide)"
            ),
            Self::TimeOffsetUncertain { sigma_ms } => {
                write!(f, "time offset uncertain: sigma {sigma_ms:.2} ms")
            }
            Self::RotationUncertain { sigma_deg } => {
                write!(f, "rotation uncertain: sigma {sigma_deg:.3} deg")
            }
            Self::TranslationUncertain { sigma_cm } => {
                write!(f, "too little structure for the translation: sigma {sigma_cm:.2} cm")
            }
            Self::OutsideBasin { yaw_deg, probe_cost, cost } => write!(
                f,
                "start outside the basin: a start turned {yaw_deg:.0} deg about the vertical ends at cost \
                 {probe_cost:.4} < {cost:.4}"
            ),
            Self::NotAMinimum => write!(
                f,
                "the cost is not at a minimum the frames agree on (start outside the basin of the alignment?)"
            ),
            Self::WorseThanStart { initial_cost, final_cost } => write!(
                f,
                "the refinement ended no better than the start (cost {initial_cost:.5} -> {final_cost:.5}); \
                 the start is returned"
            ),
        }
    }
}

/// The verdict on a refinement with its evidence.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Assessment {
    /// `None` when it could not be computed (too few frames).
    pub uncertainty: Option<Uncertainty>,
    /// Mean image motion of the points for a 10 ms change of the time offset, pixels of a 2048-wide
    /// panorama (`None` without motion in the frames).
    pub motion_px_per_10ms: Option<f64>,
    /// Empty: trustworthy.
    pub reasons: Vec<WeakReason>,
}

impl Assessment {
    pub fn trustworthy(&self) -> bool {
        self.reasons.is_empty()
    }

    /// "trustworthy" or "weak".
    pub fn verdict(&self) -> &'static str {
        if self.trustworthy() { "trustworthy" } else { "weak" }
    }
}

/// Which parameters were estimated: rotation always, then translation, then the time offset.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Estimated {
    pub translation: bool,
    pub time_offset: bool,
}

/// Assesses `estimate` (and `timing`, the camera timing it was found with) on `cost`; `coarse` (the same
/// frames at a coarse level) for the basin probes.
pub fn assess(
    cost: &AlignmentCost,
    coarse: Option<&AlignmentCost>,
    estimate: &Isometry3,
    timing: &CameraTiming,
    estimated: Estimated,
    options: &AssessOptions,
) -> Assessment {
    // How far 10 ms moves the points at the working width (once: the motion check and the time floor).
    let px_per_10ms = cost.time_sensitivity_px(estimate, timing, 0.010);
    let motion = px_per_10ms.map(|px| px * 2048.0 / cost_width(cost));
    let mut reasons = Vec::new();
    let nid = cost.terms_timed(estimate, Some(timing)).nid;
    if nid > options.max_nid {
        reasons.push(WeakReason::LittleSharedInformation { nid, limit: options.max_nid });
    }
    if estimated.time_offset
        && let Some(px) = motion
        && px < options.min_motion_px
    {
        reasons.push(WeakReason::TooLittleMotion { pixels: px });
    }
    let uncertainty = jackknife(cost, estimate, timing, estimated, options, px_per_10ms);
    match &uncertainty {
        None => reasons
            .push(WeakReason::TooFewFrames { frames: cost.frames_with_points(), needed: options.min_frames }),
        Some((u, minimum)) => {
            if !minimum {
                reasons.push(WeakReason::NotAMinimum);
            }
            if u.max_rotation_deg() > options.max_rotation_deg {
                reasons.push(WeakReason::RotationUncertain { sigma_deg: u.max_rotation_deg() });
            }
            if u.max_translation_m() > options.max_translation_m {
                reasons.push(WeakReason::TranslationUncertain { sigma_cm: 100.0 * u.max_translation_m() });
            }
            if let Some(s) = u.time_offset_s
                && s > options.max_time_offset_s
                && !reasons.iter().any(|r| matches!(r, WeakReason::TooLittleMotion { .. }))
            {
                reasons.push(WeakReason::TimeOffsetUncertain { sigma_ms: 1e3 * s });
            }
        }
    }
    if let Some(coarse) = coarse
        && let Some(reason) = basin_probe(coarse, estimate, timing, options)
    {
        reasons.push(reason);
    }
    Assessment { uncertainty: uncertainty.map(|(u, _)| u), motion_px_per_10ms: motion, reasons }
}

/// The first of `options.basin_probes` starts about the vertical that, refined briefly, ends lower than
/// the estimate.
fn basin_probe(
    coarse: &AlignmentCost,
    estimate: &Isometry3,
    timing: &CameraTiming,
    options: &AssessOptions,
) -> Option<WeakReason> {
    let at = |iso: &Isometry3| coarse.cost_timed(iso, Some(timing));
    let cost = at(estimate);
    let step = 2.0 * std::f64::consts::TAU / cost_width(coarse);
    let nm = NelderMeadOptions {
        max_evaluations: options.probe_evaluations,
        cost_tolerance: 1e-9,
        size_tolerance: 0.05,
        restarts: 0,
    };
    let probes = options.basin_probes;
    (1..=probes).find_map(|k| {
        let yaw = k as f64 * std::f64::consts::TAU / (probes + 1) as f64;
        let start = perturb(estimate, &[0.0, 0.0, yaw, 0.0, 0.0, 0.0]);
        let m = nelder_mead(
            |x| Some(at(&perturb(&start, &[x[0], x[1], x[2], 0.0, 0.0, 0.0]))),
            &[0.0; 3],
            &[step; 3],
            &nm,
        );
        (m.cost < cost - 1e-3).then(|| WeakReason::OutsideBasin {
            yaw_deg: yaw.to_degrees(),
            probe_cost: m.cost,
            cost,
        })
    })
}

fn cost_width(cost: &AlignmentCost) -> f64 {
    cost.equirect().width.max(1) as f64
}

/// The jackknife uncertainty and whether the estimate is a minimum (positive curvature in every direction
/// the cost changes along); `px_per_10ms` (how far 10 ms moves the points, working width) sets the time
/// offset's floor. `None` with fewer than `options.min_frames` frames with points.
fn jackknife(
    cost: &AlignmentCost,
    estimate: &Isometry3,
    timing: &CameraTiming,
    estimated: Estimated,
    options: &AssessOptions,
    px_per_10ms: Option<f64>,
) -> Option<(Uncertainty, bool)> {
    let weights = cost.frame_weights();
    let frames = weights.iter().filter(|&&w| w > 0.0).count();
    if frames < options.min_frames.max(2) {
        return None;
    }
    let rotation_step = options.rotation_step_px * std::f64::consts::TAU / cost_width(cost);
    let mut steps = vec![rotation_step; 3];
    if estimated.translation {
        steps.extend([options.translation_step_m; 3]);
    }
    let pose_dims = steps.len();
    if estimated.time_offset {
        steps.push(options.time_step_s);
    }
    let n = steps.len();
    // Per-frame NIDs at x* + sum_i e_i * steps_i (scaled coordinates: one step is one unit).
    let at = |offsets: &[(usize, f64)]| -> Vec<f64> {
        let mut d = [0.0; 6];
        let mut t = timing.offset_s;
        for &(i, e) in offsets {
            if i < pose_dims {
                d[i] += e * steps[i];
            } else {
                t += e * steps[i];
            }
        }
        cost.frame_nids_timed(&perturb(estimate, &d), &CameraTiming { offset_s: t, ..*timing })
    };
    let f0 = at(&[]);
    let plus: Vec<Vec<f64>> = (0..n).map(|i| at(&[(i, 1.0)])).collect();
    let minus: Vec<Vec<f64>> = (0..n).map(|i| at(&[(i, -1.0)])).collect();
    // Mixed second differences from the four corners (1 + 2n + 2n(n-1) evaluations: 99 for 7 parameters).
    let mut cross = vec![vec![Vec::new(); n]; n];
    for i in 0..n {
        for j in i + 1..n {
            let pp = at(&[(i, 1.0), (j, 1.0)]);
            let pm = at(&[(i, 1.0), (j, -1.0)]);
            let mp = at(&[(i, -1.0), (j, 1.0)]);
            let mm = at(&[(i, -1.0), (j, -1.0)]);
            cross[i][j] = (0..weights.len()).map(|k| (pp[k] - pm[k] - mp[k] + mm[k]) / 4.0).collect();
        }
    }
    let frame_model = |k: usize| -> (Vec<f64>, Vec<f64>) {
        let g: Vec<f64> = (0..n).map(|i| (plus[i][k] - minus[i][k]) / 2.0).collect();
        let mut h = vec![0.0; n * n];
        for i in 0..n {
            h[i * n + i] = plus[i][k] - 2.0 * f0[k] + minus[i][k];
            for j in i + 1..n {
                h[i * n + j] = cross[i][j][k];
                h[j * n + i] = cross[i][j][k];
            }
        }
        (g, h)
    };
    let models: Vec<(Vec<f64>, Vec<f64>)> = (0..weights.len()).map(frame_model).collect();
    let mut g = vec![0.0; n];
    let mut h = vec![0.0; n * n];
    for ((gk, hk), &w) in models.iter().zip(&weights) {
        g.iter_mut().zip(gk).for_each(|(a, b)| *a += w * b);
        h.iter_mut().zip(hk).for_each(|(a, b)| *a += w * b);
    }
    let (values, vectors) = symmetric_eigen(&h, n);
    let top = values.iter().copied().fold(0.0f64, f64::max);
    // Directions without curvature (relative to the stiffest one) are not constrained by the cost.
    let flat = |lambda: f64| lambda.abs() <= 1e-4 * top || top <= 0.0;
    let unconstrained: Vec<bool> =
        (0..n).map(|p| (0..n).any(|e| flat(values[e]) && vectors[p * n + e].powi(2) > 0.05)).collect();
    let minimum = top > 0.0 && values.iter().all(|&l| l > 0.0 || flat(l));
    // Leave-one-out minima, in scaled units, solved in the constrained directions.
    let mut leave_out = Vec::new();
    for ((gk, hk), &w) in models.iter().zip(&weights) {
        if w <= 0.0 {
            continue;
        }
        let hm: Vec<f64> = h.iter().zip(hk).map(|(a, b)| a - w * b).collect();
        let gm: Vec<f64> = g.iter().zip(gk).map(|(a, b)| a - w * b).collect();
        leave_out.push(solve_constrained(&hm, &gm, n, &flat));
    }
    let m = leave_out.len() as f64;
    // The floor per parameter (physical units).
    let floor_rad = options.resolution_floor_px * std::f64::consts::TAU / cost_width(cost);
    let px_per_s = px_per_10ms.map(|px| px / 0.010);
    let floor = |p: usize| {
        if p < 3 {
            floor_rad
        } else if p < pose_dims {
            floor_rad * cost.median_range_m()
        } else {
            px_per_s.map_or(f64::INFINITY, |v| options.resolution_floor_px / v.max(f64::MIN_POSITIVE))
        }
    };
    let sigma: Vec<f64> = (0..n)
        .map(|p| {
            if unconstrained[p] {
                return f64::INFINITY;
            }
            let mean = leave_out.iter().map(|x| x[p]).sum::<f64>() / m;
            let var = (m - 1.0) / m * leave_out.iter().map(|x| (x[p] - mean).powi(2)).sum::<f64>();
            (var * steps[p] * steps[p] + floor(p).powi(2)).sqrt()
        })
        .collect();
    let uncertainty = Uncertainty {
        rotation_deg: [sigma[0].to_degrees(), sigma[1].to_degrees(), sigma[2].to_degrees()],
        translation_m: estimated.translation.then(|| [sigma[3], sigma[4], sigma[5]]),
        time_offset_s: estimated.time_offset.then(|| sigma[n - 1]),
        frames,
    };
    Some((uncertainty, minimum))
}

/// `-A^-1 b` for symmetric `A` (n x n), over the eigen-directions that are not `flat` and have positive
/// curvature (the others contribute nothing).
fn solve_constrained(a: &[f64], b: &[f64], n: usize, flat: &dyn Fn(f64) -> bool) -> Vec<f64> {
    let (values, vectors) = symmetric_eigen(a, n);
    let mut x = vec![0.0; n];
    for e in 0..n {
        if flat(values[e]) || values[e] <= 0.0 {
            continue;
        }
        let along: f64 = (0..n).map(|i| vectors[i * n + e] * b[i]).sum();
        for i in 0..n {
            x[i] -= vectors[i * n + e] * along / values[e];
        }
    }
    x
}

/// Eigen-decomposition of a symmetric `n x n` matrix (row-major) by cyclic Jacobi rotations: the eigenvalues
/// and the eigenvectors as the columns of a row-major matrix.
pub fn symmetric_eigen(a: &[f64], n: usize) -> (Vec<f64>, Vec<f64>) {
    let mut m = a.to_vec();
    let mut v = vec![0.0; n * n];
    for i in 0..n {
        v[i * n + i] = 1.0;
    }
    for _sweep in 0..64 {
        let off: f64 = (0..n)
            .flat_map(|i| (0..n).filter(move |&j| j != i).map(move |j| (i, j)))
            .map(|(i, j)| m[i * n + j].powi(2))
            .sum();
        let scale: f64 = m.iter().map(|x| x * x).sum::<f64>();
        if off <= 1e-30 * scale.max(f64::MIN_POSITIVE) {
            break;
        }
        for p in 0..n {
            for q in p + 1..n {
                let apq = m[p * n + q];
                if apq == 0.0 {
                    continue;
                }
                let theta = (m[q * n + q] - m[p * n + p]) / (2.0 * apq);
                let t = theta.signum() / (theta.abs() + (theta * theta + 1.0).sqrt());
                let t = if theta == 0.0 { 1.0 } else { t };
                let c = 1.0 / (t * t + 1.0).sqrt();
                let s = t * c;
                for k in 0..n {
                    let (mkp, mkq) = (m[k * n + p], m[k * n + q]);
                    m[k * n + p] = c * mkp - s * mkq;
                    m[k * n + q] = s * mkp + c * mkq;
                }
                for k in 0..n {
                    let (mpk, mqk) = (m[p * n + k], m[q * n + k]);
                    m[p * n + k] = c * mpk - s * mqk;
                    m[q * n + k] = s * mpk + c * mqk;
                }
                for k in 0..n {
                    let (vkp, vkq) = (v[k * n + p], v[k * n + q]);
                    v[k * n + p] = c * vkp - s * vkq;
                    v[k * n + q] = s * vkp + c * vkq;
                }
            }
        }
    }
    ((0..n).map(|i| m[i * n + i]).collect(), v)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn jacobi_eigen_reconstructs_a_symmetric_matrix() {
        let a = [4.0, 1.0, -2.0, 1.0, 3.0, 0.5, -2.0, 0.5, 1.0];
        let (values, vectors) = symmetric_eigen(&a, 3);
        for i in 0..3 {
            for j in 0..3 {
                let r: f64 = (0..3).map(|e| vectors[i * 3 + e] * values[e] * vectors[j * 3 + e]).sum();
                assert!((r - a[i * 3 + j]).abs() < 1e-10, "{i},{j}: {r} vs {}", a[i * 3 + j]);
            }
        }
        // Trace and determinant are kept.
        assert!((values.iter().sum::<f64>() - 8.0).abs() < 1e-10);
        let det = 4.0 * (3.0 - 0.25) - (1.0 + 1.0) + (-2.0) * (0.5 + 6.0);
        assert!((values.iter().product::<f64>() - det).abs() < 1e-9);
    }

    #[test]
    fn a_flat_direction_is_skipped_by_the_solve() {
        // x0 curved, x1 flat: the solve moves x0 only.
        let a = [2.0, 0.0, 0.0, 0.0];
        let x = solve_constrained(&a, &[1.0, 5.0], 2, &|l: f64| l.abs() < 1e-9);
        assert_eq!(x, [-0.5, 0.0]);
    }
}
