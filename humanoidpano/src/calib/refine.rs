//! Automatic refinement of `pano_from_lidar` over many frames: coarse-to-fine over the image pyramid,
//! Nelder-Mead on the NID + depth-edge cost over the extrinsic and (optionally) the camera time offset, with
//! progress reports and the cost curve. No I/O, no UI.

use serde::{Deserialize, Serialize};

use super::confidence::{AssessOptions, Assessment, Estimated, WeakReason, assess};
use super::cost::{AlignmentCost, CameraTiming, CostOptions, CostTerms};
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
    /// The cost at every level. The default differs from [`CostOptions::default`] in its regions: 16 x 8,
    /// one joint histogram per 22.5 x 22.5 deg of the panorama (with one for the whole image, realistic walks
    /// whose reflectivity follows the visible grey only loosely ended up to 2 deg off; docs/calibration.md).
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
    /// Estimate the camera time offset too (frames without motion keep their points wherever it goes). The
    /// search starts at the offset the frames were de-skewed for (`CalibFrame::reference_offset_s`).
    pub time_offset: bool,
    /// Initial simplex step of the time offset at the coarsest level, seconds (halved at every finer level).
    pub time_step_s: f64,
    /// Starts of the time offset search: the reference offset and `time_starts - 1` more, alternately later
    /// and earlier by multiples of `time_start_spacing_s` (3: the reference, +spacing, -spacing). Each is
    /// refined with the extrinsic over the first `multi_start_levels` levels; the one with the lowest cost at
    /// the next level goes on (a 10-frame walk started 34 ms off ended in a wrong valley 24 ms off from one
    /// start; docs/calibration.md). 1: one start. Only with `time_offset`.
    pub time_starts: usize,
    pub time_start_spacing_s: f64,
    pub multi_start_levels: usize,
    /// Rolling-shutter readout, top row to bottom row, seconds (0: global shutter).
    pub readout_s: f64,
    /// Assess the result (uncertainty and verdict, see [`super::confidence`]) at the finest level; `None`
    /// skips it (a first pass that another refines).
    pub assess: Option<AssessOptions>,
}

impl Default for RefineOptions {
    fn default() -> Self {
        Self {
            coarsest_width: 256,
            max_width: 2048,
            cost: CostOptions { regions: (16, 8), ..CostOptions::default() },
            evaluations_per_level: 500,
            rotation_step_px: 2.0,
            translation_step_m: 0.04,
            translation: true,
            restarts: 2,
            time_offset: false,
            time_step_s: 0.01,
            time_starts: 3,
            time_start_spacing_s: 0.025,
            multi_start_levels: 1,
            readout_s: 0.0,
            assess: Some(AssessOptions::default()),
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
    pub best_time_offset_s: f64,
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
    /// The camera time offset at the start (the frames' de-skew offset) and at the end, seconds.
    pub initial_time_offset_s: f64,
    pub time_offset_s: f64,
    /// Terms at the finest level, before and after.
    pub initial_terms: CostTerms,
    pub final_terms: CostTerms,
    pub levels: Vec<LevelSummary>,
    pub curve: Vec<CostSample>,
    pub evaluations: usize,
    /// The progress callback asked to stop; the estimate is the best found so far.
    pub cancelled: bool,
    /// Uncertainty and verdict of the returned estimate (`None` when not asked for or cancelled).
    pub assessment: Option<Assessment>,
}

impl RefineResult {
    /// The scalar costs before and after (the refinement's own weighting of the terms).
    pub fn costs(&self, options: &CostOptions) -> (f64, f64) {
        let scalar = |t: &CostTerms| t.nid + options.edge_weight * t.edge;
        (scalar(&self.initial_terms), scalar(&self.final_terms))
    }

    /// Returns the start instead when the refinement ended no better than it, and says so in the
    /// assessment: a worse result is never returned silently.
    pub fn no_worse_than_start(mut self, options: &CostOptions) -> Self {
        let (initial_cost, final_cost) = self.costs(options);
        if self.cancelled || final_cost < initial_cost {
            return self;
        }
        self.pano_from_lidar = self.initial;
        self.time_offset_s = self.initial_time_offset_s;
        self.final_terms = self.initial_terms;
        let reason = WeakReason::WorseThanStart { initial_cost, final_cost };
        match &mut self.assessment {
            Some(a) => a.reasons.push(reason),
            None => {
                self.assessment =
                    Some(Assessment { uncertainty: None, motion_px_per_10ms: None, reasons: vec![reason] })
            }
        }
        self
    }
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

/// `count` starts of the time offset search: `reference`, then alternately later and earlier by multiples of
/// `spacing_s`.
pub fn time_starts(reference: f64, count: usize, spacing_s: f64) -> impl Iterator<Item = f64> {
    (0..count).map(move |k| {
        let ring = k.div_ceil(2) as f64;
        let sign = if k % 2 == 1 { 1.0 } else { -1.0 };
        reference + sign * ring * spacing_s
    })
}

/// The bookkeeping of one refinement: progress reports, the cost curve, the evaluation count.
struct Search<'a> {
    progress: &'a mut dyn FnMut(&RefineProgress) -> bool,
    curve: Vec<CostSample>,
    evaluations: usize,
    cancelled: bool,
    levels: usize,
    budget: usize,
    readout_s: f64,
}

impl Search<'_> {
    fn timing(&self, offset_s: f64) -> CameraTiming {
        CameraTiming { offset_s, readout_s: self.readout_s }
    }

    /// Nelder-Mead at one level from `base` and `base_offset`: the better of the minimum and the start, and
    /// what the level did.
    fn level(
        &mut self,
        cost: &AlignmentCost,
        level: usize,
        base: Isometry3,
        base_offset: f64,
        options: &RefineOptions,
    ) -> (Isometry3, f64, LevelSummary) {
        let width = cost.equirect().width;
        let rotation_step = options.rotation_step_px * std::f64::consts::TAU / width as f64;
        let translation_step = options.translation_step_m * 0.5f64.powi(level as i32);
        let mut steps = vec![rotation_step; 3];
        if options.translation {
            steps.extend([translation_step; 3]);
        }
        let pose_dims = steps.len();
        if options.time_offset {
            steps.push(options.time_step_s * 0.5f64.powi(level as i32));
        }
        let to_iso = |x: &[f64]| {
            let mut d = [0.0; 6];
            d[..pose_dims].copy_from_slice(&x[..pose_dims]);
            perturb(&base, &d)
        };
        let to_offset = |x: &[f64]| base_offset + x.get(pose_dims).copied().unwrap_or(0.0);
        let cost_start = cost.cost_timed(&base, Some(&self.timing(base_offset)));
        let mut best_here = f64::INFINITY;
        let mut best_iso = base;
        let mut best_offset = base_offset;
        let nm = NelderMeadOptions {
            max_evaluations: options.evaluations_per_level,
            cost_tolerance: 1e-9,
            size_tolerance: 0.02,
            restarts: options.restarts,
        };
        let minimum = nelder_mead(
            |x| {
                let (iso, time_offset) = (to_iso(x), to_offset(x));
                let c = cost.cost_timed(&iso, Some(&self.timing(time_offset)));
                self.evaluations += 1;
                if c < best_here {
                    best_here = c;
                    best_iso = iso;
                    best_offset = time_offset;
                }
                self.curve.push(CostSample { evaluation: self.evaluations, level, best_cost: best_here });
                let report = RefineProgress {
                    level,
                    levels: self.levels,
                    width,
                    evaluation: self.evaluations,
                    evaluation_budget: self.budget,
                    best_cost: best_here,
                    best: best_iso,
                    best_time_offset_s: best_offset,
                };
                if (self.progress)(&report) {
                    Some(c)
                } else {
                    self.cancelled = true;
                    None
                }
            },
            &vec![0.0; steps.len()],
            &steps,
            &nm,
        );
        let summary = LevelSummary {
            width,
            points: cost.point_count(),
            edge_points: cost.edge_point_count(),
            evaluations: minimum.evaluations,
            cost_start,
            cost_end: minimum.cost.min(cost_start),
        };
        if minimum.cost < cost_start {
            (to_iso(&minimum.x), to_offset(&minimum.x), summary)
        } else {
            (base, base_offset, summary)
        }
    }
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
    if options.time_offset && !(options.time_step_s > 0.0) {
        return Err(Error::InvalidOption {
            name: "time_step_s",
            value: options.time_step_s.to_string(),
            reason: "steps must be positive",
        });
    }
    if !(options.readout_s >= 0.0 && options.readout_s.is_finite()) {
        return Err(Error::InvalidOption {
            name: "readout_s",
            value: options.readout_s.to_string(),
            reason: "must be finite and at least 0",
        });
    }
    let widths = level_widths(first.grey.width, options.coarsest_width, options.max_width);
    let initial_offset = first.reference_offset_s;
    // The starts: the reference offset, then alternately later and earlier.
    let starts = if options.time_offset { options.time_starts.max(1) } else { 1 };
    let mut candidates: Vec<(Isometry3, f64)> =
        time_starts(initial_offset, starts, options.time_start_spacing_s).map(|t| (*init, t)).collect();
    let multi_levels = if starts > 1 { options.multi_start_levels.min(widths.len()) } else { 0 };
    let budget = (widths.len() + multi_levels * (starts - 1)) * options.evaluations_per_level;
    let mut search = Search {
        progress,
        curve: Vec::new(),
        evaluations: 0,
        cancelled: false,
        levels: widths.len(),
        budget,
        readout_s: options.readout_s,
    };
    let mut summaries = Vec::new();
    let mut finest_cost = None;
    let finest_width = *widths.last().unwrap_or(&1);
    for (level, &width) in widths.iter().enumerate() {
        // Coarser levels resolve less: their points per frame shrink with the width (at least 5000, or all
        // the cap allows).
        let mut level_cost = options.cost;
        let share = width as f64 / finest_width.max(1) as f64;
        let cap = options.cost.max_points_per_frame;
        level_cost.max_points_per_frame = ((cap as f64 * share).ceil() as usize).max(cap.min(5000));
        let mut cost = AlignmentCost::new(frames, &candidates[0].0, width, level_cost)?;
        if candidates.len() > 1 && level >= multi_levels {
            // The starts have had their levels: the lowest cost at this finer one goes on.
            let best = candidates
                .iter()
                .map(|(iso, offset)| cost.cost_timed(iso, Some(&search.timing(*offset))))
                .enumerate()
                .min_by(|a, b| a.1.total_cmp(&b.1))
                .map_or(0, |(k, _)| k);
            candidates = vec![candidates[best]];
            if best != 0 {
                cost = AlignmentCost::new(frames, &candidates[0].0, width, level_cost)?;
            }
        }
        if level + 1 == widths.len() {
            finest_cost = Some(cost.clone());
        }
        let mut summary = None;
        for candidate in &mut candidates {
            let (iso, offset, level_summary) = search.level(&cost, level, candidate.0, candidate.1, options);
            *candidate = (iso, offset);
            summary.get_or_insert(level_summary);
            if search.cancelled {
                break;
            }
        }
        summaries.extend(summary);
        if search.cancelled {
            break;
        }
    }
    if candidates.len() > 1 {
        // Every level had all the starts (or a cancel came): the lowest cost at the finest level.
        if let Some(cost) = &finest_cost {
            candidates.sort_by(|a, b| {
                let c =
                    |(iso, offset): &(Isometry3, f64)| cost.cost_timed(iso, Some(&search.timing(*offset)));
                c(a).total_cmp(&c(b))
            });
        }
    }
    let (estimate, offset) = candidates[0];
    let Search { curve, evaluations, cancelled, .. } = search;
    let timing_at = |offset_s: f64| CameraTiming { offset_s, readout_s: options.readout_s };
    let finest = match finest_cost {
        Some(c) => c,
        None => AlignmentCost::new(frames, &estimate, *widths.last().unwrap_or(&256), options.cost)?,
    };
    let estimated = Estimated { translation: options.translation, time_offset: options.time_offset };
    let assessment = match options.assess {
        Some(a) if !cancelled => {
            // The basin probes judge far-apart alignments with one joint histogram: a histogram per region
            // fits its own mapping to any alignment, which narrows the gap between a wrong alignment tens
            // of degrees off and the right one (a 90 deg start was not told from the truth with 8 x 4).
            let probe_cost = CostOptions { max_points_per_frame: 2000, regions: (1, 1), ..options.cost };
            let coarse = AlignmentCost::new(frames, &estimate, options.coarsest_width, probe_cost)?;
            Some(assess(&finest, Some(&coarse), &estimate, &timing_at(offset), estimated, &a))
        }
        _ => None,
    };
    let result = RefineResult {
        initial: *init,
        pano_from_lidar: estimate,
        initial_time_offset_s: initial_offset,
        time_offset_s: offset,
        initial_terms: finest.terms_timed(init, Some(&timing_at(initial_offset))),
        final_terms: finest.terms_timed(&estimate, Some(&timing_at(offset))),
        levels: summaries,
        curve,
        evaluations,
        cancelled,
        assessment,
    };
    Ok(result.no_worse_than_start(&options.cost))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_time_starts_alternate_later_and_earlier() {
        let starts: Vec<f64> = time_starts(0.01, 5, 0.025).collect();
        let expected = [0.01, 0.035, -0.015, 0.06, -0.04];
        assert_eq!(starts.len(), expected.len());
        for (a, b) in starts.iter().zip(expected) {
            assert!((a - b).abs() < 1e-12, "{starts:?}");
        }
        assert_eq!(time_starts(0.02, 1, 0.025).collect::<Vec<_>>(), vec![0.02]);
    }
}
