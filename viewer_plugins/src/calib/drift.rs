//! The drift tab: asks the app to score every frame of the run at the current extrinsic (a job) and plots
//! the score (and each frame's best rotation, beside a synthetic recording's truth) against time; a click
//! seeks. Runs nothing itself.

use std::sync::Arc;

use egui::Ui;
use egui_plot::{Line, Plot, PlotPoints, VLine};
use pipeline::jobs::JobStatus;

use super::CalibPlugin;
use super::widgets::progress_line;
use crate::context::{Timeline, ViewerContext, clicked_plot_x};
use crate::jobs::{DriftPoint, Job};

/// What the drift tab keeps between UI frames.
#[derive(Debug, Default)]
pub(super) struct DriftState {
    pub(super) status: Option<Arc<JobStatus<Vec<DriftPoint>>>>,
}

/// The tracked rotations against the synthetic truth: (frames compared, median and worst error, degrees).
pub(super) fn tracking_against_truth(points: &[DriftPoint]) -> Option<(usize, f64, f64)> {
    let mut errors: Vec<f64> = points.iter().filter_map(DriftPoint::tracking_error_deg).collect();
    if errors.is_empty() {
        return None;
    }
    errors.sort_by(f64::total_cmp);
    let n = errors.len();
    let median = if n % 2 == 1 { errors[n / 2] } else { 0.5 * (errors[n / 2 - 1] + errors[n / 2]) };
    Some((n, median, errors[n - 1]))
}

/// NID per frame and, when tracked, the best rotation offset per frame, against time; returns the seconds
/// of a click on either plot.
fn drift_plots(ui: &mut Ui, timeline: &Timeline, points: &[DriftPoint]) -> Option<f64> {
    let current_s = timeline.seconds_of(timeline.current);
    let nid: Vec<[f64; 2]> = points.iter().map(|p| [timeline.seconds_of(p.index), p.score.nid]).collect();
    let offsets: Vec<[f64; 2]> = points
        .iter()
        .filter_map(|p| Some([timeline.seconds_of(p.index), p.score.rotation_offset_deg?]))
        .collect();
    let norm = |v: [f64; 3]| (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt();
    let truth: Vec<[f64; 2]> = points
        .iter()
        .filter_map(|p| Some([timeline.seconds_of(p.index), norm(p.truth_rotation_deg?)]))
        .collect();
    let height = if offsets.is_empty() { 160.0 } else { 110.0 };
    let response = Plot::new("calib_drift_nid")
        .height(height)
        .allow_scroll(false)
        .x_axis_label("s")
        .y_axis_label("NID")
        .show(ui, |plot| {
            plot.line(Line::new("NID per frame", PlotPoints::from(nid)));
            plot.vline(VLine::new("current", current_s));
        });
    let mut clicked = clicked_plot_x(&response);
    if !offsets.is_empty() {
        let response = Plot::new("calib_drift_rotation")
            .height(height)
            .allow_scroll(false)
            .include_y(0.0)
            .x_axis_label("s")
            .y_axis_label("°")
            .show(ui, |plot| {
                plot.line(Line::new("best rotation offset (deg)", PlotPoints::from(offsets)));
                if !truth.is_empty() {
                    plot.line(Line::new("truth (/synth/truth/tf)", PlotPoints::from(truth)));
                }
                plot.vline(VLine::new("current", current_s));
            });
        clicked = clicked_plot_x(&response).or(clicked);
    }
    clicked
}

impl CalibPlugin {
    pub(super) fn drift_tab(&mut self, ui: &mut Ui, ctx: &mut ViewerContext<'_>) {
        let Some(current) = self.pano_from_lidar() else {
            ui.label("no pano_from_lidar in this recording's tf tree");
            return;
        };
        let state = self.session.drift.status.as_ref().map(|s| s.snapshot());
        let running = state.as_ref().is_some_and(|s| s.finished.is_none());
        self.drift_controls(ui, current, running);
        let Some(state) = state else {
            ui.label(
                "the per-frame alignment score over the whole run: joint-induced drift shows as a trend",
            );
            return;
        };
        progress_line(ui, &state);
        let Some(points) = state.value.as_ref().filter(|p| !p.is_empty()) else { return };
        if let Some((n, median, worst)) = tracking_against_truth(points) {
            ui.label(format!(
                "tracked rotation vs /synth/truth/tf over {n} frames: median {median:.3}°, worst {worst:.3}°"
            ))
            .on_hover_text("the recording's synthetic truth, for scoring only: the tracking never reads it");
        }
        let timeline = &mut *ctx.timeline;
        if let Some(seconds) = drift_plots(ui, timeline, points)
            && let Some(index) = timeline.index_at_seconds(seconds)
        {
            timeline.seek(index);
        }
    }

    /// Frames, tracking, and the score / cancel button.
    fn drift_controls(&mut self, ui: &mut Ui, current: humanoidpano::Isometry3, running: bool) {
        let Self { settings: s, session, .. } = self;
        ui.horizontal_wrapped(|ui| {
            ui.add_enabled(
                !running,
                egui::Slider::new(&mut s.drift_frames, 2..=1000).logarithmic(true).text("frames"),
            );
            ui.checkbox(&mut s.drift_track, "track each frame's rotation")
                .on_hover_text(
                "per frame, the rotation that aligns it and its two neighbours best: drift in degrees (slower)",
            );
            if running {
                if ui.button("cancel").clicked()
                    && let Some(status) = &session.drift.status
                {
                    status.cancel();
                }
            } else if ui
                .button("score the run at the current extrinsic")
                .on_hover_text("the scans de-skewed for the time offset above")
                .clicked()
            {
                let status = JobStatus::new();
                session.outbox.push(Job::CalibDrift {
                    pano_from_lidar: current,
                    time_offset_s: session.time_offset_s,
                    frames: s.drift_frames.max(2),
                    track: s.drift_track,
                    status: status.clone(),
                });
                session.drift.status = Some(status);
            }
        });
    }
}

#[cfg(test)]
mod tests {
    use humanoidpano::calib::drift::FrameScore;

    use super::*;

    #[test]
    fn tracking_is_scored_against_the_truth_where_both_exist() {
        let point = |tracked: Option<[f64; 3]>, truth: Option<[f64; 3]>| DriftPoint {
            index: 0,
            score: FrameScore {
                stamp_ns: 0,
                nid: 0.9,
                edge: 0.0,
                points: 100,
                rotation_offset_deg: None,
                rotation_vector_deg: tracked,
            },
            truth_rotation_deg: truth,
        };
        let points = [
            point(Some([0.3, 0.0, 0.0]), Some([0.0, 0.0, 0.0])),
            point(Some([0.0, 0.1, 0.0]), Some([0.0, 0.0, 0.0])),
            point(Some([0.0, 0.0, 0.2]), Some([0.0, 0.0, 0.0])),
            point(None, Some([1.0, 0.0, 0.0])),
            point(Some([5.0, 0.0, 0.0]), None),
        ];
        let (n, median, worst) = tracking_against_truth(&points).unwrap();
        assert_eq!(n, 3);
        assert!((median - 0.2).abs() < 1e-12 && (worst - 0.3).abs() < 1e-12);
        assert_eq!(tracking_against_truth(&points[3..]), None);
    }
}
