//! Automatic refinement of `pano_from_lidar` over many frames: coarse-to-fine over the image pyramid,
//! Nelder-Mead on the NID + depth-edge cost, with progress reports and the cost curve. No I/O, no UI.

use serde::{Deserialize, Serialize};

use super::cost::{AlignmentCost, CostOptions, CostTerms};
use super::optimise::{NelderMeadOptions, nelder_mead};
use super::{CalibFrame, Error, Result, perturb};
use crate::Isometry3;

/// How the refinement runs.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RefineOptions {
    /// Width of the coarsest pyramid level, pixels.
    pub coarsest_width: u32,
    /// Width of the finest level (capped by the panoramas' own width).
    pub max_width: u32,
    pub cost: CostOptions,
    /// Cost evaluations per level at most.
    pub evaluations_per_level: usize,
    /// Initial simplex rotation step, in pixels of each level.
    pub rotation_step_px: f64,
    /// Initial simplex translation step at the coarsest level, metres (halved at every finer level).
    pub translation_step_m: f64,
    /// Refine the translation too (off: rotation only, for a known lever arm).
    pub translation: bool,
    /// Nelder-Mead restarts per level.
    pub restarts: usize,
}

impl Default for RefineOptions {
    fn default() -> Self {
        Self {
            coarsest_width: 256,
            max_width: 2048,
            cost: CostOptions::default(),
            evaluations_per_level: 500,
            rotation_step_px: 2.0,
            translation_step_m: 0.04,
            translation: true,
            restarts: 2,
        }
    }
}

/// A progress report, sent after every cost evaluation.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RefineProgress {
    /// Pyramid level (0 = coarsest) and how many there are.
    pub level: usize,
    pub levels: usize,
    pub width: u32,
    /// Evaluations so far, all levels.
    pub evaluation: usize,
    /// Rough total (levels x budget) for a progress bar.
    pub evaluation_budget: usize,
    pub best_cost: f64,
    pub best: Isometry3,
}

/// One point of the cost curve: the best cost after an evaluation.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct CostSample {
    pub evaluation: usize,
    pub level: usize,
    pub best_cost: f64,
}

/// What one level did.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct LevelSummary {
    pub width: u32,
    pub points: usize,
    pub edge_points: usize,
    pub evaluations: usize,
    pub cost_start: f64,
    pub cost_end: f64,
}

/// The outcome of [`refine`].
#[derive(Clone, Debug, PartialEq)]
pub struct RefineResult {
    pub initial: Isometry3,
    pub pano_from_lidar: Isometry3,
    /// Terms at the finest level, before and after.
    pub initial_terms: CostTerms,
    pub final_terms: CostTerms,
    pub levels: Vec<LevelSummary>,
    pub curve: Vec<CostSample>,
    pub evaluations: usize,
    /// The progress callback asked to stop; the estimate is the best found so far.
    pub cancelled: bool,
}

/// The pyramid widths from `coarsest` doubling up to the finest available (at most `max_width`).
pub fn level_widths(image_width: u32, coarsest: u32, max_width: u32) -> Vec<u32> {
    let finest = image_width.min(max_width).max(1);
    let mut widths = vec![finest];
    while let Some(&w) = widths.last() {
        if w / 2 < coarsest.max(8) {
            break;
        }
        widths.push(w / 2);
    }
    widths.reverse();
    widths
}

/// Refines `init` to maximise agreement between the panoramas and the LiDAR points of `frames`.
/// `progress` is called after every evaluation; returning `false` cancels.
pub fn refine(
    frames: &[CalibFrame],
    init: &Isometry3,
    options: &RefineOptions,
    progress: &mut dyn FnMut(&RefineProgress) -> bool,
) -> Result<RefineResult> {
    let first = frames.first().ok_or(Error::NothingUsable { what: "frames" })?;
    if !(options.rotation_step_px > 0.0 && options.translation_step_m >= 0.0) {
        return Err(Error::InvalidOption {
            name: "rotation_step_px",
            value: options.rotation_step_px.to_string(),
            reason: "steps must be positive",
        });
    }
    let widths = level_widths(first.grey.width, options.coarsest_width, options.max_width);
    let budget = widths.len() * options.evaluations_per_level;
    let mut estimate = *init;
    let mut curve = Vec::new();
    let mut summaries = Vec::new();
    let mut evaluations = 0usize;
    let mut cancelled = false;
    let mut finest_cost = None;
    for (level, &width) in widths.iter().enumerate() {
        let cost = AlignmentCost::new(frames, &estimate, width, options.cost)?;
        let width = cost.equirect().width;
        let rotation_step = options.rotation_step_px * std::f64::consts::TAU / width as f64;
        let translation_step = options.translation_step_m * 0.5f64.powi(level as i32);
        let mut steps = vec![rotation_step; 3];
        if options.translation {
            steps.extend([translation_step; 3]);
        }
        let base = estimate;
        let to_iso = |x: &[f64]| {
            let mut d = [0.0; 6];
            d[..x.len()].copy_from_slice(x);
            perturb(&base, &d)
        };
        let cost_start = cost.cost(&base);
        if level + 1 == widths.len() {
            finest_cost = Some(cost.clone());
        }
        let mut best_here = f64::INFINITY;
        let mut best_iso = base;
        let nm = NelderMeadOptions {
            max_evaluations: options.evaluations_per_level,
            cost_tolerance: 1e-9,
            size_tolerance: 0.02,
            restarts: options.restarts,
        };
        let minimum = nelder_mead(
            |x| {
                let iso = to_iso(x);
                let c = cost.cost(&iso);
                evaluations += 1;
                if c < best_here {
                    best_here = c;
                    best_iso = iso;
                }
                curve.push(CostSample { evaluation: evaluations, level, best_cost: best_here });
                let report = RefineProgress {
                    level,
                    levels: widths.len(),
                    width,
                    evaluation: evaluations,
                    evaluation_budget: budget,
                    best_cost: best_here,
                    best: best_iso,
                };
                if progress(&report) {
                    Some(c)
                } else {
                    cancelled = true;
                    None
                }
            },
            &vec![0.0; steps.len()],
            &steps,
            &nm,
        );
        if minimum.cost < cost_start {
            estimate = to_iso(&minimum.x);
        }
        summaries.push(LevelSummary {
            width,
            points: cost.point_count(),
            edge_points: cost.edge_point_count(),
            evaluations: minimum.evaluations,
            cost_start,
            cost_end: minimum.cost.min(cost_start),
        });
        if cancelled {
            break;
        }
    }
    let finest = match finest_cost {
        Some(c) => c,
        None => AlignmentCost::new(frames, &estimate, *widths.last().unwrap_or(&256), options.cost)?,
    };
    Ok(RefineResult {
        initial: *init,
        pano_from_lidar: estimate,
        initial_terms: finest.terms(init),
        final_terms: finest.terms(&estimate),
        levels: summaries,
        curve,
        evaluations,
        cancelled,
    })
}
