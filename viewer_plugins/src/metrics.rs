//! Metrics view: running Acc / mRecall / mPrecision / mIoU over the recording, per-class IoU bars, the
//! confusion matrix, per-frame mIoU over time (click seeks) and the worst frames. Scores come from the app.
//! Must not decode maps itself (each frame's confusion arrives in `RecordingInfo::scores`).

use egui::{Color32, Rect, Sense, Ui, pos2, vec2};
use egui_plot::{Line, Plot, PlotPoints, Points, VLine};
use humanoidpano::classes::{NUM_CLASSES, class_name};
use humanoidpano::metrics::{ConfusionMatrix, MetricOptions, Metrics};
use serde::{Deserialize, Serialize};

use crate::colormap::{class_colour, turbo};
use crate::context::{ViewerContext, clicked_plot_x};
use crate::view_frame::FrameScore;
use crate::{ViewerPlugin, serde_settings};

/// Which frames the headline numbers, bars and matrix cover.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub enum Scope {
    /// Frames up to and including the current one.
    #[default]
    Running,
    Recording,
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct MetricsSettings {
    pub scope: Scope,
    pub exclude_void: bool,
    pub worst_count: usize,
}

impl Default for MetricsSettings {
    fn default() -> Self {
        Self { scope: Scope::Running, exclude_void: false, worst_count: 5 }
    }
}

/// What [`prepare`] reads: the per-frame scores, the current frame and the first frame's stamp.
#[derive(Clone, Copy, Debug)]
pub struct MetricsInput<'a> {
    pub scores: &'a [Option<FrameScore>],
    pub current: usize,
    pub first_stamp_ns: u64,
}

/// What [`prepare`] produces.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct MetricsDrawables {
    /// Scores of the chosen scope (`None` when no frame in it has both maps).
    pub metrics: Option<Metrics>,
    pub confusion: Option<ConfusionMatrix>,
    pub frames_scored: usize,
    /// (seconds since the first frame, mIoU) of every scored frame.
    pub per_frame_miou: Vec<[f64; 2]>,
    /// (frame index, seconds, mIoU), worst first.
    pub worst: Vec<(usize, f64, f64)>,
}

/// Accumulates the scope's confusion and reads the per-frame series (pure).
pub fn prepare(input: MetricsInput<'_>, settings: &MetricsSettings) -> MetricsDrawables {
    let options = MetricOptions { exclude_void: settings.exclude_void };
    let mut out = MetricsDrawables::default();
    let mut total = ConfusionMatrix::default();
    let mut per_frame = Vec::new();
    for score in input.scores.iter().flatten() {
        let seconds = score.stamp_ns.saturating_sub(input.first_stamp_ns) as f64 * 1e-9;
        let in_scope = match settings.scope {
            Scope::Running => score.index <= input.current,
            Scope::Recording => true,
        };
        if in_scope && total.merge(&score.confusion).is_ok() {
            out.frames_scored += 1;
        }
        let m_iou = score.confusion.metrics(options).m_iou;
        if m_iou.is_finite() {
            per_frame.push((score.index, seconds, m_iou));
        }
    }
    if out.frames_scored > 0 {
        out.metrics = Some(total.metrics(options));
        out.confusion = Some(total);
    }
    out.per_frame_miou = per_frame.iter().map(|&(_, s, m)| [s, m]).collect();
    per_frame.sort_by(|a, b| a.2.total_cmp(&b.2).then(a.0.cmp(&b.0)));
    per_frame.truncate(settings.worst_count);
    out.worst = per_frame;
    out
}

#[derive(Debug, Default, Serialize, Deserialize)]
#[serde(default)]
pub struct MetricsPlugin {
    pub settings: MetricsSettings,
}

impl ViewerPlugin for MetricsPlugin {
    fn id(&self) -> &'static str {
        "metrics"
    }

    fn name(&self) -> &'static str {
        "Metrics"
    }

    serde_settings!();

    fn ui(&mut self, ui: &mut Ui, ctx: &mut ViewerContext<'_>) {
        let s = &mut self.settings;
        ui.horizontal_wrapped(|ui| {
            ui.selectable_value(&mut s.scope, Scope::Running, "up to this frame");
            ui.selectable_value(&mut s.scope, Scope::Recording, "whole recording");
            ui.checkbox(&mut s.exclude_void, "exclude void");
        });
        let info = ctx.recording;
        if info.scores_progress < 1.0 {
            ui.add(egui::ProgressBar::new(info.scores_progress).text("scoring frames").desired_height(12.0));
        }
        let input = MetricsInput {
            scores: &info.scores,
            current: ctx.timeline.current,
            first_stamp_ns: ctx.timeline.stamps_ns.first().copied().unwrap_or(0),
        };
        let d = prepare(input, &self.settings);
        let Some(m) = &d.metrics else {
            ui.label(
                "no frame with both a prediction and ground truth yet: metrics need /humanoidpano/bev/pred",
            );
            return;
        };
        let pct = |x: f64| if x.is_finite() { format!("{:.1}", x * 100.0) } else { "n/a".into() };
        ui.label(
            egui::RichText::new(format!(
                "Acc {}  mRecall {}  mPrecision {}  mIoU {}   ({} frames)",
                pct(m.acc),
                pct(m.m_recall),
                pct(m.m_precision),
                pct(m.m_iou),
                d.frames_scored
            ))
            .strong(),
        );
        // Per-frame mIoU over time; a click seeks.
        let current_s = ctx.timeline.seconds_of(ctx.timeline.current);
        let response = Plot::new("metrics_miou")
            .height(110.0)
            .include_y(0.0)
            .include_y(1.0)
            .allow_scroll(false)
            .allow_drag(false)
            .allow_zoom(false)
            .x_axis_label("s")
            .show(ui, |plot| {
                plot.line(Line::new("mIoU", PlotPoints::from(d.per_frame_miou.clone())));
                plot.points(Points::new("frames", PlotPoints::from(d.per_frame_miou.clone())).radius(2.0));
                plot.vline(VLine::new("current", current_s));
            });
        if let Some(index) = clicked_plot_x(&response).and_then(|s| ctx.timeline.index_at_seconds(s)) {
            ctx.timeline.seek(index);
        }
        // Wrapped: a row of links must not widen the panel it sits in.
        ui.horizontal_wrapped(|ui| {
            ui.label("worst:");
            for &(index, seconds, m_iou) in &d.worst {
                if ui.link(format!("#{index} ({seconds:.1} s) {}", pct(m_iou))).clicked() {
                    ctx.timeline.seek(index);
                }
            }
        });
        // One above the other: side by side they set a minimum width wider than a side panel.
        iou_bars(ui, m);
        if let Some(confusion) = &d.confusion {
            confusion_matrix(ui, confusion);
        }
    }
}

fn iou_bars(ui: &mut Ui, m: &Metrics) {
    ui.label("per-class IoU");
    let row_h = 11.0;
    for (k, &iou) in m.iou.iter().enumerate() {
        if !iou.is_finite() {
            continue;
        }
        ui.horizontal(|ui| {
            ui.add_sized(
                vec2(64.0, row_h),
                egui::Label::new(egui::RichText::new(class_name(k as u8).unwrap_or("?")).size(10.0)),
            );
            let (rect, _) =
                ui.allocate_exact_size(vec2(ui.available_width().min(160.0), row_h), Sense::hover());
            ui.painter().rect_filled(rect, 0.0, Color32::from_gray(40));
            let bar = Rect::from_min_size(rect.min, vec2(rect.width() * iou as f32, rect.height()));
            ui.painter().rect_filled(bar, 0.0, class_colour(k as u8));
            ui.label(egui::RichText::new(format!("{:.0}", iou * 100.0)).size(10.0));
        });
    }
}

/// The row-normalised confusion matrix over the classes that occur.
fn confusion_matrix(ui: &mut Ui, confusion: &ConfusionMatrix) {
    ui.label("confusion (rows: ground truth)");
    let n = confusion.num_classes().min(NUM_CLASSES);
    let used: Vec<usize> = (0..n)
        .filter(|&k| {
            (0..n).any(|j| confusion.count(k as u8, j as u8) + confusion.count(j as u8, k as u8) > 0)
        })
        .collect();
    let side = (ui.available_width().min(220.0) / used.len().max(1) as f32).clamp(4.0, 18.0);
    let (rect, response) = ui.allocate_exact_size(vec2(side, side) * used.len() as f32, Sense::hover());
    let mut hovered = None;
    for (i, &g) in used.iter().enumerate() {
        let row_total: u64 = (0..n).map(|p| confusion.count(g as u8, p as u8)).sum();
        for (j, &p) in used.iter().enumerate() {
            let count = confusion.count(g as u8, p as u8);
            let share = if row_total > 0 { count as f32 / row_total as f32 } else { 0.0 };
            let cell = Rect::from_min_size(
                pos2(rect.left() + j as f32 * side, rect.top() + i as f32 * side),
                vec2(side, side),
            );
            let colour = if count == 0 { Color32::from_gray(25) } else { turbo(share) };
            ui.painter().rect_filled(cell.shrink(0.5), 0.0, colour);
            if response.hover_pos().is_some_and(|pos| cell.contains(pos)) {
                hovered = Some((g, p, count, share));
            }
        }
    }
    if let Some((g, p, count, share)) = hovered {
        let name = |k: usize| class_name(k as u8).unwrap_or("?");
        ui.label(format!("{} -> {}: {count} cells ({:.1} % of the row)", name(g), name(p), share * 100.0));
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn score(index: usize, cells: &[(u8, u8)]) -> FrameScore {
        let mut confusion = ConfusionMatrix::default();
        for &(g, p) in cells {
            confusion.add(g, p).unwrap();
        }
        FrameScore { index, stamp_ns: 1_000_000_000 + index as u64 * 100_000_000, confusion }
    }

    #[test]
    fn running_scope_accumulates_up_to_the_current_frame() {
        let scores = vec![Some(score(0, &[(1, 1), (2, 2)])), None, Some(score(2, &[(1, 2), (2, 2)]))];
        let input = MetricsInput { scores: &scores, current: 1, first_stamp_ns: 1_000_000_000 };
        let running = prepare(input, &MetricsSettings::default());
        assert_eq!(running.frames_scored, 1);
        assert_eq!(running.metrics.as_ref().unwrap().acc, 1.0);
        let whole = prepare(input, &MetricsSettings { scope: Scope::Recording, ..Default::default() });
        assert_eq!(whole.frames_scored, 2);
        assert_eq!(whole.metrics.as_ref().unwrap().acc, 0.75);
        // Frame 2: class 1 IoU 0, class 2 IoU 1/2 -> mIoU 0.25.
        assert_eq!(whole.per_frame_miou, [[0.0, 1.0], [0.2, 0.25]]);
        assert_eq!(whole.worst[0].0, 2);
        assert!((whole.worst[0].1 - 0.2).abs() < 1e-12);
    }

    #[test]
    fn no_scores_gives_no_metrics() {
        let input = MetricsInput { scores: &[None, None], current: 1, first_stamp_ns: 0 };
        let d = prepare(input, &MetricsSettings::default());
        assert!(d.metrics.is_none() && d.per_frame_miou.is_empty() && d.worst.is_empty());
    }
}
