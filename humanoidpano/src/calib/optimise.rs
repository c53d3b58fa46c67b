//! Derivative-free minimisation (Nelder-Mead with restarts) over small parameter vectors.
//! Owns the optimiser only; it knows nothing about cameras or costs.

/// When the search stops.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct NelderMeadOptions {
    /// Budget of cost evaluations (all restarts together).
    pub max_evaluations: usize,
    /// Stop when the spread of costs over the simplex falls below this.
    pub cost_tolerance: f64,
    /// Stop when every vertex lies within this many step units of the best (per coordinate,
    /// relative to the initial step of that coordinate).
    pub size_tolerance: f64,
    /// Times the simplex is rebuilt around the best point after convergence (escapes a collapsed simplex).
    pub restarts: usize,
}

impl Default for NelderMeadOptions {
    fn default() -> Self {
        Self { max_evaluations: 600, cost_tolerance: 1e-7, size_tolerance: 1e-2, restarts: 2 }
    }
}

/// Outcome of a minimisation.
#[derive(Clone, Debug, PartialEq)]
pub struct Minimum {
    pub x: Vec<f64>,
    pub cost: f64,
    pub evaluations: usize,
}

/// Minimises `cost` from `x0` with an initial simplex of `steps` along each axis. Non-finite costs count as
/// +infinity. `cost` is called with the evaluation index; it may return `None` to cancel (the best point so
/// far is returned).
pub fn nelder_mead(
    mut cost: impl FnMut(&[f64]) -> Option<f64>,
    x0: &[f64],
    steps: &[f64],
    options: &NelderMeadOptions,
) -> Minimum {
    let n = x0.len();
    let mut evaluations = 0usize;
    let mut cancelled = false;
    let mut eval = |x: &[f64], evaluations: &mut usize, cancelled: &mut bool| -> f64 {
        if *cancelled {
            return f64::INFINITY;
        }
        *evaluations += 1;
        match cost(x) {
            Some(c) if c.is_finite() => c,
            Some(_) => f64::INFINITY,
            None => {
                *cancelled = true;
                f64::INFINITY
            }
        }
    };
    let mut best_x = x0.to_vec();
    let mut best_cost = eval(x0, &mut evaluations, &mut cancelled);
    if n == 0 {
        return Minimum { x: best_x, cost: best_cost, evaluations };
    }
    let scale: Vec<f64> = steps.iter().map(|s| s.abs().max(f64::MIN_POSITIVE)).collect();
    let mut step_factor = 1.0;
    for _round in 0..=options.restarts {
        if cancelled || evaluations >= options.max_evaluations {
            break;
        }
        // Simplex around the best point.
        let mut simplex: Vec<(Vec<f64>, f64)> = Vec::with_capacity(n + 1);
        simplex.push((best_x.clone(), best_cost));
        for k in 0..n {
            let mut x = best_x.clone();
            x[k] += steps.get(k).copied().unwrap_or(1.0) * step_factor;
            let c = eval(&x, &mut evaluations, &mut cancelled);
            simplex.push((x, c));
        }
        loop {
            simplex.sort_by(|a, b| a.1.total_cmp(&b.1));
            let spread = simplex[n].1 - simplex[0].1;
            let size = simplex[1..]
                .iter()
                .flat_map(|(x, _)| {
                    x.iter().zip(&simplex[0].0).zip(&scale).map(|((a, b), s)| (a - b).abs() / s)
                })
                .fold(0.0f64, f64::max);
            if cancelled
                || evaluations >= options.max_evaluations
                || (spread.abs() <= options.cost_tolerance && size <= options.size_tolerance * 10.0)
                || size <= options.size_tolerance
            {
                break;
            }
            let centroid: Vec<f64> =
                (0..n).map(|k| simplex[..n].iter().map(|(x, _)| x[k]).sum::<f64>() / n as f64).collect();
            let worst = simplex[n].clone();
            let along = |t: f64| -> Vec<f64> {
                centroid.iter().zip(&worst.0).map(|(c, w)| c + t * (c - w)).collect()
            };
            let reflected = along(1.0);
            let fr = eval(&reflected, &mut evaluations, &mut cancelled);
            if fr < simplex[0].1 {
                let expanded = along(2.0);
                let fe = eval(&expanded, &mut evaluations, &mut cancelled);
                simplex[n] = if fe < fr { (expanded, fe) } else { (reflected, fr) };
            } else if fr < simplex[n - 1].1 {
                simplex[n] = (reflected, fr);
            } else {
                let (contracted, fc) = if fr < worst.1 {
                    let x = along(0.5);
                    let f = eval(&x, &mut evaluations, &mut cancelled);
                    (x, f)
                } else {
                    let x = along(-0.5);
                    let f = eval(&x, &mut evaluations, &mut cancelled);
                    (x, f)
                };
                if fc < worst.1.min(fr) {
                    simplex[n] = (contracted, fc);
                } else {
                    // Shrink towards the best vertex.
                    let best = simplex[0].0.clone();
                    for vertex in simplex.iter_mut().skip(1) {
                        let x: Vec<f64> =
                            best.iter().zip(&vertex.0).map(|(b, v)| b + 0.5 * (v - b)).collect();
                        let f = eval(&x, &mut evaluations, &mut cancelled);
                        *vertex = (x, f);
                    }
                }
            }
        }
        simplex.sort_by(|a, b| a.1.total_cmp(&b.1));
        if simplex[0].1 < best_cost {
            best_cost = simplex[0].1;
            best_x = simplex[0].0.clone();
        }
        // Restart smaller: the first round found the basin.
        step_factor *= 0.5;
    }
    Minimum { x: best_x, cost: best_cost, evaluations }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn finds_the_minimum_of_a_rotated_quadratic() {
        let target = [1.0, -2.0, 0.5, 3.0];
        let cost = |x: &[f64]| {
            let d: Vec<f64> = x.iter().zip(&target).map(|(a, b)| a - b).collect();
            Some(
                d[0] * d[0]
                    + 4.0 * d[1] * d[1]
                    + (d[2] + d[3]).powi(2)
                    + 2.0 * d[3] * d[3]
                    + 0.5 * d[0] * d[1],
            )
        };
        let options = NelderMeadOptions { max_evaluations: 4000, size_tolerance: 1e-7, ..Default::default() };
        let m = nelder_mead(cost, &[0.0; 4], &[1.0; 4], &options);
        for (a, b) in m.x.iter().zip(&target) {
            assert!((a - b).abs() < 1e-4, "{:?}", m.x);
        }
        assert!(m.evaluations <= 4000 + 8);
    }

    #[test]
    fn cancel_returns_the_best_so_far_and_nan_is_avoided() {
        let mut calls = 0;
        let cost = |x: &[f64]| {
            calls += 1;
            if calls > 20 {
                return None;
            }
            Some(if x[0] < -0.5 { f64::NAN } else { (x[0] - 2.0).powi(2) })
        };
        let m = nelder_mead(cost, &[0.0], &[1.0], &NelderMeadOptions::default());
        assert!(m.cost.is_finite() && m.cost < 4.0 && m.evaluations <= 21, "{m:?}");
    }
}
