//! When a run or a frame is flagged: the thresholds and the rules, as pure functions of the measured rows
//! (so a test states each rule on a hand-made row). Measures nothing itself.

use serde::{Deserialize, Serialize};

use crate::run::{Flag, FrameRow, RunRow};

/// The thresholds of the rules (the `hpano review` flags of the same names).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Thresholds {
    /// |scan stamp - panorama stamp| above this, ms.
    pub max_offset_ms: f64,
    /// The recorded extrinsic's offset (best rotation over the run, or the refinement's correction) above
    /// this, degrees.
    pub max_extrinsic_deg: f64,
    /// The refinement's translation correction above this, metres.
    pub max_extrinsic_m: f64,
    /// A frame's best rotation away from the run's own by more than this, degrees. A window's best rotation
    /// scatters by 0.1 deg (median) to 0.3 deg (largest) around a steady extrinsic on the synthetic walks
    /// (docs/review.md), so the default leaves that margin.
    pub max_drift_deg: f64,
    /// A frame's model accuracy below this (0..1).
    pub min_frame_accuracy: f64,
}

impl Default for Thresholds {
    fn default() -> Self {
        Self {
            max_offset_ms: 20.0,
            max_extrinsic_deg: 0.3,
            max_extrinsic_m: 0.02,
            max_drift_deg: 0.5,
            min_frame_accuracy: 0.5,
        }
    }
}

impl Thresholds {
    /// Name and value of each, for the report's header.
    pub fn named(&self) -> Vec<(String, String)> {
        use crate::report::{
            MAX_DRIFT_DEG, MAX_EXTRINSIC_DEG, MAX_EXTRINSIC_M, MAX_OFFSET_MS, MIN_FRAME_ACCURACY,
        };
        [
            (MAX_OFFSET_MS, self.max_offset_ms),
            (MAX_EXTRINSIC_DEG, self.max_extrinsic_deg),
            (MAX_EXTRINSIC_M, self.max_extrinsic_m),
            (MAX_DRIFT_DEG, self.max_drift_deg),
            (MIN_FRAME_ACCURACY, self.min_frame_accuracy),
        ]
        .into_iter()
        .map(|(k, v)| (k.to_owned(), v.to_string()))
        .collect()
    }
}

/// A correction is believed when it is at least this many of its standard deviations.
const SIGNIFICANCE: f64 = 2.0;

/// The flags of one frame from its measures.
pub fn frame_flags(frame: &FrameRow, t: &Thresholds) -> Vec<Flag> {
    let mut flags = Vec::new();
    if frame.dropped_before > 0 {
        flags.push(Flag::DroppedFrames);
    }
    if frame.offset_ms.is_some_and(|o| o.abs() > t.max_offset_ms) {
        flags.push(Flag::ClockOffset);
    }
    if frame.drift_deg.is_some_and(|d| d > t.max_drift_deg) {
        flags.push(Flag::Drift);
    }
    if frame.accuracy.is_some_and(|a| a < t.min_frame_accuracy) {
        flags.push(Flag::ModelFailure);
    }
    flags
}

/// The flags of a run from its row (measures filled in) and its frames (flags filled in).
pub fn run_flags(run: &RunRow, frames: &[FrameRow], t: &Thresholds) -> Vec<Flag> {
    let mut flags = Vec::new();
    if run.error.is_some() {
        flags.push(Flag::Unreadable);
        return flags;
    }
    if !run.damage.is_empty() {
        flags.push(Flag::Damaged);
    }
    if run.frames == 0 || run.scans == 0 {
        flags.push(Flag::MissingSensor);
    }
    if run.pano_dropped > 0 || run.lidar_dropped > 0 {
        flags.push(Flag::DroppedFrames);
    }
    let any = |flag: Flag| frames.iter().any(|f| f.flags.contains(&flag));
    if run.offset_ms_max_abs.is_some_and(|o| o > t.max_offset_ms) {
        flags.push(Flag::ClockOffset);
    }
    if miscalibrated(run, t) {
        flags.push(Flag::Miscalibrated);
    }
    if any(Flag::Drift) {
        flags.push(Flag::Drift);
    }
    if any(Flag::ModelFailure) {
        flags.push(Flag::ModelFailure);
    }
    flags
}

/// The quick refinement's correction, when there is one and it is significant, decides; without a
/// refinement the tracked best rotation over the run does.
fn miscalibrated(run: &RunRow, t: &Thresholds) -> bool {
    let significant = |value: Option<f64>, sd: Option<f64>, limit: f64| {
        value.is_some_and(|v| v > limit && sd.is_none_or(|sd| v > SIGNIFICANCE * sd))
    };
    if run.refine_rotation_deg.is_some() {
        significant(run.refine_rotation_deg, run.refine_rotation_sd_deg, t.max_extrinsic_deg)
            || significant(run.refine_translation_m, run.refine_translation_sd_m, t.max_extrinsic_m)
    } else {
        run.extrinsic_offset_deg.is_some_and(|d| d > t.max_extrinsic_deg)
    }
}

/// A flag's explanation in the report and the terminal summary, e.g. "7 panoramas missing (max gap 412 ms)".
pub fn explain(flag: Flag, run: &RunRow, frames: &[FrameRow], t: &Thresholds) -> String {
    let count = frames.iter().filter(|f| f.flags.contains(&flag)).count();
    let fmt = |v: Option<f64>, digits: usize| v.map_or("-".to_owned(), |v| format!("{v:.digits$}"));
    match flag {
        Flag::Unreadable => format!("could not be opened: {}", run.error.as_deref().unwrap_or("")),
        Flag::Damaged => format!("{} damage: {}", run.damage.len(), run.damage.join("; ")),
        Flag::MissingSensor => format!("{} panorama frames, {} with a LiDAR scan", run.frames, run.scans),
        Flag::DroppedFrames => format!(
            "{} panoramas and {} scans missing by the median period (max gap {} / {} ms)",
            run.pano_dropped,
            run.lidar_dropped,
            fmt(run.pano_max_gap_ms, 0),
            fmt(run.lidar_max_gap_ms, 0)
        ),
        Flag::ClockOffset => format!(
            "camera-LiDAR stamp offset up to {} ms (median {} ms) over {} ms on {count} frames",
            fmt(run.offset_ms_max_abs, 1),
            fmt(run.offset_ms_median, 1),
            t.max_offset_ms
        ),
        Flag::Miscalibrated => match run.refine_rotation_deg {
            Some(_) => format!(
                "the quick refinement corrects the recorded extrinsic by {} +- {} deg and {} +- {} cm (NID {} -> {})",
                fmt(run.refine_rotation_deg, 2),
                fmt(run.refine_rotation_sd_deg, 2),
                fmt(run.refine_translation_m.map(|m| m * 100.0), 1),
                fmt(run.refine_translation_sd_m.map(|m| m * 100.0), 1),
                fmt(run.refine_nid_before, 4),
                fmt(run.refine_nid_after, 4)
            ),
            None => format!(
                "the frames' best rotation is {} deg from the recorded extrinsic",
                fmt(run.extrinsic_offset_deg, 2)
            ),
        },
        Flag::Drift => format!(
            "the extrinsic moves up to {} deg from the run's own on {count} of the scored frames (over {} deg)",
            fmt(run.drift_deg, 2),
            t.max_drift_deg
        ),
        Flag::ModelFailure => format!(
            "model accuracy below {:.0} % on {count} frames (run accuracy {} %, mIoU {} %)",
            t.min_frame_accuracy * 100.0,
            fmt(run.accuracy.map(|a| a * 100.0), 1),
            fmt(run.miou.map(|a| a * 100.0), 1)
        ),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn healthy() -> RunRow {
        RunRow { frames: 10, scans: 10, offset_ms_max_abs: Some(3.0), ..Default::default() }
    }

    #[test]
    fn each_rule_on_its_own() {
        let t = Thresholds::default();
        assert!(run_flags(&healthy(), &[], &t).is_empty());
        let unreadable = RunRow { error: Some("not MCAP".into()), ..healthy() };
        assert_eq!(run_flags(&unreadable, &[], &t), [Flag::Unreadable]);
        let damaged = RunRow { damage: vec!["truncated".into()], ..healthy() };
        assert_eq!(run_flags(&damaged, &[], &t), [Flag::Damaged]);
        assert_eq!(run_flags(&RunRow { scans: 0, ..healthy() }, &[], &t), [Flag::MissingSensor]);
        assert_eq!(run_flags(&RunRow { lidar_dropped: 2, ..healthy() }, &[], &t), [Flag::DroppedFrames]);
        assert_eq!(
            run_flags(&RunRow { offset_ms_max_abs: Some(25.0), ..healthy() }, &[], &t),
            [Flag::ClockOffset]
        );

        // Without a refinement, the tracked rotation decides; with one, its significant correction.
        assert_eq!(
            run_flags(&RunRow { extrinsic_offset_deg: Some(0.5), ..healthy() }, &[], &t),
            [Flag::Miscalibrated]
        );
        let refined = |deg: f64, sd: f64, m: f64| RunRow {
            extrinsic_offset_deg: Some(0.5),
            refine_rotation_deg: Some(deg),
            refine_rotation_sd_deg: Some(sd),
            refine_translation_m: Some(m),
            refine_translation_sd_m: Some(0.001),
            ..healthy()
        };
        assert_eq!(run_flags(&refined(1.0, 0.1, 0.0), &[], &t), [Flag::Miscalibrated]);
        assert!(run_flags(&refined(1.0, 0.6, 0.0), &[], &t).is_empty(), "not significant");
        assert!(run_flags(&refined(0.1, 0.01, 0.005), &[], &t).is_empty());
        assert_eq!(run_flags(&refined(0.1, 0.01, 0.03), &[], &t), [Flag::Miscalibrated]);
    }

    #[test]
    fn frame_rules_and_their_run_flags() {
        let t = Thresholds::default();
        let frame = |f: FrameRow| FrameRow { flags: frame_flags(&f, &t), ..f };
        let frames = [
            frame(FrameRow { frame: 0, offset_ms: Some(-21.0), ..Default::default() }),
            frame(FrameRow { frame: 1, dropped_before: 1, drift_deg: Some(0.51), ..Default::default() }),
            frame(FrameRow { frame: 2, accuracy: Some(0.49), drift_deg: Some(0.49), ..Default::default() }),
        ];
        assert_eq!(frames[0].flags, [Flag::ClockOffset]);
        assert_eq!(frames[1].flags, [Flag::DroppedFrames, Flag::Drift]);
        assert_eq!(frames[2].flags, [Flag::ModelFailure]);
        assert_eq!(run_flags(&healthy(), &frames, &t), [Flag::Drift, Flag::ModelFailure]);
        let text = explain(Flag::Drift, &RunRow { drift_deg: Some(0.51), ..healthy() }, &frames, &t);
        assert!(text.contains("0.51 deg") && text.contains("on 1 of"), "{text}");
    }
}
