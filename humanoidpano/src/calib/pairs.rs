//! The point-pair solve: `pano_from_lidar` from picked (panorama pixel, LiDAR point) pairs by minimising
//! angular error on the sphere, robust (RANSAC over minimal samples + Huber IRLS), with per-pair residuals.
//! No picking UI and no image access.

use glam::{DMat3, DQuat, DVec3};
use rand::{Rng as _, SeedableRng as _};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use super::{Error, Result, perturb};
use crate::{Equirect, Isometry3};

/// A panorama pixel and the LiDAR point that shows the same thing.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct PointPair {
    /// Continuous pixel coordinates in the panorama the pair was picked on.
    pub u: f64,
    pub v: f64,
    /// The point in the LiDAR frame, metres.
    pub point_in_lidar: DVec3,
}

/// How the solve runs.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PairSolveOptions {
    /// A pair is an inlier when its angular residual is below this, degrees.
    pub inlier_threshold_deg: f64,
    /// Where the Huber loss turns linear, degrees.
    pub huber_deg: f64,
    /// RANSAC minimal samples drawn.
    pub ransac_iterations: usize,
    /// Seed of the sampler (the solve is deterministic).
    pub seed: u64,
    /// Solve the translation too (off: rotation only about the initial translation).
    pub translation: bool,
}

impl Default for PairSolveOptions {
    fn default() -> Self {
        Self {
            inlier_threshold_deg: 1.0,
            huber_deg: 0.25,
            ransac_iterations: 300,
            seed: 0,
            translation: true,
        }
    }
}

/// How well one pair fits a solution.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct PairResidual {
    /// Angle between the pixel's ray and the direction to the transformed point, degrees.
    pub angle_deg: f64,
    /// Distance between the picked pixel and the projected point, pixels (columns wrap).
    pub pixels: f64,
    pub inlier: bool,
}

/// The outcome of [`solve_pairs`].
#[derive(Clone, Debug, PartialEq)]
pub struct PairSolution {
    pub pano_from_lidar: Isometry3,
    pub residuals: Vec<PairResidual>,
    pub inliers: usize,
    /// Root mean square angular residual over the inliers, degrees.
    pub rms_inlier_deg: f64,
}

/// The fewest pairs that fix 6 degrees of freedom (each pair gives 2 constraints).
pub const MIN_PAIRS: usize = 3;

/// Residuals of every pair under `pano_from_lidar`.
pub fn residuals(
    pairs: &[PointPair],
    equirect: Equirect,
    pano_from_lidar: &Isometry3,
    inlier_threshold_deg: f64,
) -> Vec<PairResidual> {
    pairs
        .iter()
        .map(|p| {
            let bearing = equirect.pixel_to_direction(p.u, p.v);
            let q = pano_from_lidar.transform_point(p.point_in_lidar);
            let angle_deg = angle_between(bearing, q).to_degrees();
            let (u, v) = equirect.direction_to_pixel(q);
            let w = equirect.width as f64;
            let du = (u - p.u + 0.5 * w).rem_euclid(w) - 0.5 * w;
            let pixels = du.hypot(v - p.v);
            PairResidual { angle_deg, pixels, inlier: angle_deg <= inlier_threshold_deg }
        })
        .collect()
}

fn angle_between(a: DVec3, b: DVec3) -> f64 {
    a.cross(b).length().atan2(a.dot(b))
}

/// Rotation taking unit directions `from[i]` onto `to[i]` in the least-squares sense (Horn's quaternion
/// method: the top eigenvector of the 4 x 4 profile matrix).
pub fn align_directions(from: &[DVec3], to: &[DVec3]) -> DQuat {
    let mut s = DMat3::ZERO;
    for (a, b) in from.iter().zip(to) {
        let (a, b) = (a.normalize_or_zero(), b.normalize_or_zero());
        // s[r][c] = sum a_r b_c
        s.x_axis += b.x * a; // column 0: a * b_x -> s_rx
        s.y_axis += b.y * a;
        s.z_axis += b.z * a;
    }
    // With columns indexed by the target component: sxy = sum a_x b_y = s.y_axis.x.
    let g = |r: usize, c: usize| s.col(c)[r];
    let (sxx, sxy, sxz) = (g(0, 0), g(0, 1), g(0, 2));
    let (syx, syy, syz) = (g(1, 0), g(1, 1), g(1, 2));
    let (szx, szy, szz) = (g(2, 0), g(2, 1), g(2, 2));
    let n = [
        [sxx + syy + szz, syz - szy, szx - sxz, sxy - syx],
        [syz - szy, sxx - syy - szz, sxy + syx, szx + sxz],
        [szx - sxz, sxy + syx, -sxx + syy - szz, syz + szy],
        [sxy - syx, szx + sxz, syz + szy, -sxx - syy + szz],
    ];
    let (values, vectors) = jacobi_eigen4(n);
    let mut best = 0;
    for k in 1..4 {
        if values[k] > values[best] {
            best = k;
        }
    }
    let e = [vectors[0][best], vectors[1][best], vectors[2][best], vectors[3][best]];
    let q = DQuat::from_xyzw(e[1], e[2], e[3], e[0]);
    if q.length() > 0.0 { q.normalize() } else { DQuat::IDENTITY }
}

/// Eigen-decomposition of a symmetric 4 x 4 matrix by cyclic Jacobi rotations: (values, column vectors).
fn jacobi_eigen4(mut a: [[f64; 4]; 4]) -> ([f64; 4], [[f64; 4]; 4]) {
    let mut v = [[0.0; 4]; 4];
    for (k, row) in v.iter_mut().enumerate() {
        row[k] = 1.0;
    }
    for _sweep in 0..50 {
        let off: f64 =
            (0..4).flat_map(|p| ((p + 1)..4).map(move |q| (p, q))).map(|(p, q)| a[p][q] * a[p][q]).sum();
        if off < 1e-30 {
            break;
        }
        for p in 0..4 {
            for q in (p + 1)..4 {
                if a[p][q].abs() < 1e-300 {
                    continue;
                }
                let theta = (a[q][q] - a[p][p]) / (2.0 * a[p][q]);
                let t = theta.signum() / (theta.abs() + (theta * theta + 1.0).sqrt());
                let t = if theta == 0.0 { 1.0 } else { t };
                let c = 1.0 / (t * t + 1.0).sqrt();
                let s = t * c;
                for k in 0..4 {
                    let (akp, akq) = (a[k][p], a[k][q]);
                    a[k][p] = c * akp - s * akq;
                    a[k][q] = s * akp + c * akq;
                }
                for k in 0..4 {
                    let (apk, aqk) = (a[p][k], a[q][k]);
                    a[p][k] = c * apk - s * aqk;
                    a[q][k] = s * apk + c * aqk;
                }
                for row in v.iter_mut() {
                    let (vkp, vkq) = (row[p], row[q]);
                    row[p] = c * vkp - s * vkq;
                    row[q] = s * vkp + c * vkq;
                }
            }
        }
    }
    ([a[0][0], a[1][1], a[2][2], a[3][3]], v)
}

/// Solves a small dense system `m x = b` by Gaussian elimination with partial pivoting.
fn solve_dense<const N: usize>(mut m: [[f64; N]; N], mut b: [f64; N]) -> Option<[f64; N]> {
    for col in 0..N {
        let pivot = (col..N).max_by(|&i, &j| m[i][col].abs().total_cmp(&m[j][col].abs()))?;
        if m[pivot][col].abs() < 1e-300 {
            return None;
        }
        m.swap(col, pivot);
        b.swap(col, pivot);
        for row in (col + 1)..N {
            let f = m[row][col] / m[col][col];
            for k in col..N {
                m[row][k] -= f * m[col][k];
            }
            b[row] -= f * b[col];
        }
    }
    let mut x = [0.0; N];
    for row in (0..N).rev() {
        let s: f64 = ((row + 1)..N).map(|k| m[row][k] * x[k]).sum();
        x[row] = (b[row] - s) / m[row][row];
    }
    x.iter().all(|v| v.is_finite()).then_some(x)
}

/// Weight of the prior that keeps the translation near its start when pairs cannot fix it (a minimal
/// sample): one metre of change costs as much as 0.01 rad of angular residual.
const TRANSLATION_PRIOR: f64 = 0.01;

/// Robust Levenberg-Marquardt on the angular residuals (Huber IRLS) from `start`.
fn refine_lm(
    pairs: &[PointPair],
    bearings: &[DVec3],
    start: &Isometry3,
    huber_rad: f64,
    translation: bool,
) -> Isometry3 {
    let residual = |iso: &Isometry3, k: usize| -> DVec3 {
        let d = iso.transform_point(pairs[k].point_in_lidar).normalize_or_zero();
        bearings[k].cross(d)
    };
    let anchor = *start;
    let mut current = *start;
    let mut lambda = 1e-3;
    let n_params = if translation { 6 } else { 3 };
    let cost_of = |iso: &Isometry3| -> f64 {
        let mut c = 0.0;
        for k in 0..pairs.len() {
            let r = residual(iso, k).length();
            c += if r <= huber_rad { 0.5 * r * r } else { huber_rad * (r - 0.5 * huber_rad) };
        }
        let dt = (iso.translation - anchor.translation) * TRANSLATION_PRIOR;
        c + 0.5 * dt.length_squared()
    };
    let mut cost = cost_of(&current);
    for _ in 0..60 {
        let mut jtj = [[0.0; 6]; 6];
        let mut jtr = [0.0; 6];
        let h = 1e-7;
        for k in 0..pairs.len() {
            let r0 = residual(&current, k);
            let w = {
                let n = r0.length();
                if n <= huber_rad { 1.0 } else { huber_rad / n }
            };
            let mut jac = [DVec3::ZERO; 6];
            for (p, j) in jac.iter_mut().enumerate().take(n_params) {
                let mut d = [0.0; 6];
                d[p] = h;
                *j = (residual(&perturb(&current, &d), k) - r0) / h;
            }
            for a in 0..n_params {
                jtr[a] += w * jac[a].dot(r0);
                for b in 0..n_params {
                    jtj[a][b] += w * jac[a].dot(jac[b]);
                }
            }
        }
        if translation {
            let dt = current.translation - anchor.translation;
            for a in 0..3 {
                jtj[3 + a][3 + a] += TRANSLATION_PRIOR * TRANSLATION_PRIOR;
                jtr[3 + a] += TRANSLATION_PRIOR * TRANSLATION_PRIOR * dt[a];
            }
        } else {
            for a in 3..6 {
                jtj[a][a] = 1.0;
            }
        }
        let mut improved = false;
        for _ in 0..10 {
            let mut m = jtj;
            for (a, row) in m.iter_mut().enumerate() {
                row[a] += lambda * (jtj[a][a] + 1e-12);
            }
            let Some(step) = solve_dense(m, jtr.map(|x| -x)) else { break };
            let candidate = perturb(&current, &step);
            let c = cost_of(&candidate);
            if c < cost {
                let small = step.iter().map(|s| s.abs()).fold(0.0, f64::max) < 1e-12;
                current = candidate;
                cost = c;
                lambda = (lambda * 0.3).max(1e-9);
                improved = !small;
                break;
            }
            lambda *= 10.0;
        }
        if !improved {
            break;
        }
    }
    current
}

/// Solves `pano_from_lidar` from `pairs` picked on a panorama of size `equirect`. `init` (the current
/// extrinsic) seeds the translation and competes with the RANSAC hypotheses.
pub fn solve_pairs(
    pairs: &[PointPair],
    equirect: Equirect,
    init: Option<&Isometry3>,
    options: &PairSolveOptions,
) -> Result<PairSolution> {
    let usable: Vec<PointPair> = pairs
        .iter()
        .copied()
        .filter(|p| {
            p.u.is_finite()
                && p.v.is_finite()
                && p.point_in_lidar.is_finite()
                && p.point_in_lidar.length() > 1e-6
        })
        .collect();
    if usable.len() < MIN_PAIRS {
        return Err(Error::TooFewPairs { needed: MIN_PAIRS, got: usable.len() });
    }
    if equirect.width == 0 || equirect.height == 0 {
        return Err(Error::InvalidOption {
            name: "equirect",
            value: format!("{} x {}", equirect.width, equirect.height),
            reason: "panorama must not be empty",
        });
    }
    if !(options.inlier_threshold_deg > 0.0 && options.huber_deg > 0.0) {
        return Err(Error::InvalidOption {
            name: "inlier_threshold_deg",
            value: options.inlier_threshold_deg.to_string(),
            reason: "thresholds must be positive",
        });
    }
    let bearings: Vec<DVec3> = usable.iter().map(|p| equirect.pixel_to_direction(p.u, p.v)).collect();
    let start_translation = init.map_or(DVec3::ZERO, |i| i.translation);
    let huber = options.huber_deg.to_radians();
    let threshold = options.inlier_threshold_deg;
    // Score: inlier count, ties broken by the summed truncated squared angle.
    let score = |iso: &Isometry3| -> (usize, f64) {
        let r = residuals(&usable, equirect, iso, threshold);
        let n = r.iter().filter(|r| r.inlier).count();
        let s = r.iter().map(|r| r.angle_deg.min(threshold).powi(2)).sum::<f64>();
        (n, s)
    };
    let better = |a: (usize, f64), b: (usize, f64)| a.0 > b.0 || (a.0 == b.0 && a.1 < b.1);
    let hypothesis = |indices: &[usize]| -> Isometry3 {
        let sub: Vec<PointPair> = indices.iter().map(|&k| usable[k]).collect();
        let sub_bearings: Vec<DVec3> = indices.iter().map(|&k| bearings[k]).collect();
        // The lever arm is small against the point distances: align directions first, then solve all 6.
        let from: Vec<DVec3> = sub.iter().map(|p| p.point_in_lidar).collect();
        let rotation = align_directions(&from, &sub_bearings);
        let guess = Isometry3::new(rotation, start_translation);
        refine_lm(&sub, &sub_bearings, &guess, huber, options.translation)
    };
    let all: Vec<usize> = (0..usable.len()).collect();
    let mut best = hypothesis(&all);
    let mut best_score = score(&best);
    if let Some(init) = init {
        let s = score(init);
        if better(s, best_score) {
            best = *init;
            best_score = s;
        }
    }
    let mut rng = ChaCha8Rng::seed_from_u64(options.seed);
    if usable.len() > MIN_PAIRS {
        for _ in 0..options.ransac_iterations {
            let mut sample = [0usize; MIN_PAIRS];
            for k in 0..MIN_PAIRS {
                loop {
                    let candidate = rng.random_range(0..usable.len());
                    if !sample[..k].contains(&candidate) {
                        sample[k] = candidate;
                        break;
                    }
                }
            }
            let h = hypothesis(&sample);
            let s = score(&h);
            if better(s, best_score) {
                best = h;
                best_score = s;
            }
            if best_score.0 == usable.len() {
                break;
            }
        }
    }
    // Polish on the inliers (twice: the inlier set can grow once the fit improves).
    let mut solution = best;
    for _ in 0..2 {
        let r = residuals(&usable, equirect, &solution, threshold);
        let inliers: Vec<usize> = (0..usable.len()).filter(|&k| r[k].inlier).collect();
        if inliers.len() < MIN_PAIRS {
            break;
        }
        let sub: Vec<PointPair> = inliers.iter().map(|&k| usable[k]).collect();
        let sub_bearings: Vec<DVec3> = inliers.iter().map(|&k| bearings[k]).collect();
        solution = refine_lm(&sub, &sub_bearings, &solution, huber, options.translation);
    }
    // Residuals are reported for every pair given, in order (unusable ones are outliers at 180 deg).
    let mut out = Vec::with_capacity(pairs.len());
    for p in pairs {
        let usable_pair = p.u.is_finite()
            && p.v.is_finite()
            && p.point_in_lidar.is_finite()
            && p.point_in_lidar.length() > 1e-6;
        if usable_pair {
            out.extend(residuals(std::slice::from_ref(p), equirect, &solution, threshold));
        } else {
            out.push(PairResidual { angle_deg: 180.0, pixels: f64::INFINITY, inlier: false });
        }
    }
    let inlier_angles: Vec<f64> = out.iter().filter(|r| r.inlier).map(|r| r.angle_deg).collect();
    let rms_inlier_deg = if inlier_angles.is_empty() {
        f64::NAN
    } else {
        (inlier_angles.iter().map(|a| a * a).sum::<f64>() / inlier_angles.len() as f64).sqrt()
    };
    Ok(PairSolution {
        pano_from_lidar: solution,
        inliers: inlier_angles.len(),
        residuals: out,
        rms_inlier_deg,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::calib::error_deg_m;

    fn truth() -> Isometry3 {
        Isometry3::from_yaw_pitch_roll(0.6, 0.18, -0.05, DVec3::new(0.03, -0.01, -0.13))
    }

    /// Pairs of points 1-6 m away all around, picked on a 2048-wide panorama with `noise_px` pixel noise.
    fn pairs(n: usize, noise_px: f64, seed: u64) -> Vec<PointPair> {
        let eq = Equirect::new(2048, 1024);
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let t = truth();
        (0..n)
            .map(|_| {
                let d = DVec3::new(
                    rng.random_range(-1.0..1.0),
                    rng.random_range(-1.0..1.0),
                    rng.random_range(-0.6..0.9),
                );
                let point_in_lidar = d.normalize() * rng.random_range(1.0..6.0);
                let (u, v) = eq.direction_to_pixel(t * point_in_lidar);
                let (du, dv) =
                    (rng.random_range(-1.0..1.0) * noise_px, rng.random_range(-1.0..1.0) * noise_px);
                PointPair { u: u + du, v: v + dv, point_in_lidar }
            })
            .collect()
    }

    #[test]
    fn exact_pairs_give_the_exact_extrinsic() {
        let eq = Equirect::new(2048, 1024);
        let p = pairs(6, 0.0, 1);
        let s = solve_pairs(&p, eq, None, &PairSolveOptions::default()).unwrap();
        let (deg, m) = error_deg_m(&s.pano_from_lidar, &truth());
        assert!(deg < 1e-6 && m < 1e-6, "{deg} deg {m} m");
        assert_eq!(s.inliers, 6);
        assert!(s.residuals.iter().all(|r| r.pixels < 1e-4));
    }

    #[test]
    fn noisy_pairs_with_outliers_recover_the_extrinsic() {
        let eq = Equirect::new(2048, 1024);
        let mut p = pairs(30, 1.0, 2);
        // Five wrong picks: far from their true pixels.
        for (k, pair) in p.iter_mut().enumerate().take(5) {
            pair.u = (pair.u + 150.0 + 40.0 * k as f64) % 2048.0;
            pair.v = (pair.v + 60.0).min(1000.0);
        }
        let init = perturb(&truth(), &[0.05, -0.04, 0.03, 0.08, -0.05, 0.02]);
        let s = solve_pairs(&p, eq, Some(&init), &PairSolveOptions::default()).unwrap();
        let (deg, m) = error_deg_m(&s.pano_from_lidar, &truth());
        assert!(deg < 0.1 && m < 0.02, "{deg} deg {m} m");
        assert!(s.residuals[..5].iter().all(|r| !r.inlier && r.angle_deg > 2.0), "{:?}", &s.residuals[..5]);
        assert_eq!(s.inliers, 25);
        assert!(s.rms_inlier_deg < 0.15, "{}", s.rms_inlier_deg);
        // Without a robust loss the outliers would drag the answer: a plain fit over everything is worse.
        let all_in = PairSolveOptions { inlier_threshold_deg: 90.0, huber_deg: 90.0, ..Default::default() };
        let plain = solve_pairs(&p, eq, Some(&init), &all_in).unwrap();
        assert!(error_deg_m(&plain.pano_from_lidar, &truth()).0 > 3.0 * deg.max(0.01));
    }

    #[test]
    fn three_pairs_fix_the_rotation_and_fewer_are_an_error() {
        let eq = Equirect::new(2048, 1024);
        let p = pairs(3, 0.0, 3);
        let init = Isometry3::from_translation(truth().translation);
        let s = solve_pairs(&p, eq, Some(&init), &PairSolveOptions::default()).unwrap();
        assert!(error_deg_m(&s.pano_from_lidar, &truth()).0 < 0.01);
        assert!(matches!(
            solve_pairs(&p[..2], eq, None, &PairSolveOptions::default()),
            Err(Error::TooFewPairs { needed: 3, got: 2 })
        ));
        let mut bad = p.clone();
        bad[0].u = f64::NAN;
        assert!(matches!(
            solve_pairs(&bad, eq, None, &PairSolveOptions::default()),
            Err(Error::TooFewPairs { .. })
        ));
    }

    #[test]
    fn horn_alignment_recovers_a_rotation() {
        let r = DQuat::from_euler(glam::EulerRot::ZYX, 2.5, -0.7, 1.1);
        let from = [
            DVec3::X,
            DVec3::Y,
            DVec3::new(1.0, 1.0, 1.0).normalize(),
            DVec3::new(-0.3, 0.2, -0.9).normalize(),
        ];
        let to: Vec<DVec3> = from.iter().map(|&a| r * a).collect();
        let q = align_directions(&from, &to);
        assert!(q.angle_between(r) < 1e-9, "{q:?} vs {r:?}");
    }
}
