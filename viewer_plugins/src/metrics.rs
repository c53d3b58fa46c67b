//! Metrics view: running Acc / mRecall / mPrecision / mIoU over the recording, per-class IoU bars, the
//! confusion matrix, per-frame mIoU over time (click seeks) and the worst frames. Scores come from the app.
//! Must not decode maps itself (each frame's confusion arrives in `RecordingInfo::scores`).

use egui::{Color32, Pos2, Rect, Sense, Ui, pos2, vec2};
use egui_plot::{Line, Plot, PlotPoints, Points, VLine};
use humanoidpano::classes::class_name;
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
    pub confusion: Option<ConfusionDrawable>,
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
        out.confusion = Some(ConfusionDrawable::new(&total));
    }
    out.per_frame_miou = per_frame.iter().map(|&(_, s, m)| [s, m]).collect();
    per_frame.sort_by(|a, b| a.2.total_cmp(&b.2).then(a.0.cmp(&b.0)));
    per_frame.truncate(settings.worst_count);
    out.worst = per_frame;
    out
}

/// A class id's display name: the class table's, else "class N".
pub fn class_label(id: u8) -> String {
    class_name(id).map_or_else(|| format!("class {id}"), str::to_owned)
}

/// One cell of the confusion matrix as drawn.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ConfusionCell {
    pub gt: u8,
    pub predicted: u8,
    /// BEV cells with ground truth `gt` predicted as `predicted`.
    pub count: u64,
    /// `count` over the ground-truth row's total (0 for an empty row).
    pub row_share: f64,
}

impl ConfusionCell {
    /// What hovering the cell says, e.g. "gt wall, predicted floor: 3 cells (75.0 % of the row)".
    pub fn hover_text(&self) -> String {
        let cells = if self.count == 1 { "cell" } else { "cells" };
        format!(
            "gt {}, predicted {}: {} {cells} ({:.1} % of the row)",
            class_label(self.gt),
            class_label(self.predicted),
            self.count,
            self.row_share * 100.0
        )
    }
}

/// The confusion matrix as drawn: the classes that occur as ground truth or prediction (ascending), which
/// name both the rows (ground truth) and the columns (prediction), and the cells, row-major.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct ConfusionDrawable {
    pub classes: Vec<u8>,
    pub cells: Vec<ConfusionCell>,
}

impl ConfusionDrawable {
    pub fn new(confusion: &ConfusionMatrix) -> Self {
        let n = confusion.num_classes().min(256);
        let ids = || (0..n).map(|k| k as u8);
        let classes: Vec<u8> =
            ids().filter(|&k| ids().any(|j| confusion.count(k, j) + confusion.count(j, k) > 0)).collect();
        let mut cells = Vec::with_capacity(classes.len() * classes.len());
        for &gt in &classes {
            let row_total: u64 = ids().map(|p| confusion.count(gt, p)).sum();
            for &predicted in &classes {
                let count = confusion.count(gt, predicted);
                let row_share = if row_total > 0 { count as f64 / row_total as f64 } else { 0.0 };
                cells.push(ConfusionCell { gt, predicted, count, row_share });
            }
        }
        Self { classes, cells }
    }

    /// The cell in row `row` (ground truth `classes[row]`) and column `col`.
    pub fn cell(&self, row: usize, col: usize) -> Option<&ConfusionCell> {
        let n = self.classes.len();
        (row < n && col < n).then(|| &self.cells[row * n + col])
    }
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

/// The row-normalised confusion matrix over the classes that occur: class names on both axes, the axis titles,
/// and the hovered cell's counts in a tooltip.
fn confusion_matrix(ui: &mut Ui, m: &ConfusionDrawable) {
    let n = m.classes.len();
    if n == 0 {
        return;
    }
    ui.label("confusion: share of each ground-truth row");
    let font = egui::FontId::proportional(9.0);
    let colour = ui.visuals().text_color();
    let layout = |text: String| ui.painter().layout_no_wrap(text, font.clone(), colour);
    let names: Vec<_> = m.classes.iter().map(|&k| layout(class_label(k))).collect();
    let (across, down) = (layout("predicted".into()), layout("ground truth".into()));
    // The names' column (row names) is as wide as the names' row (rotated column names) is tall.
    let names_w = names.iter().map(|g| g.size().x).fold(0.0, f32::max) + 3.0;
    let title_h = across.size().y + 2.0;
    let margin = title_h + names_w;
    let side = ((ui.available_width().min(280.0) - margin) / n as f32).clamp(4.0, 18.0);
    let grid_side = side * n as f32;
    let (rect, response) =
        ui.allocate_exact_size(vec2(margin + grid_side, margin + grid_side), Sense::hover());
    let painter = ui.painter_at(rect);
    let grid = Rect::from_min_size(rect.min + vec2(margin, margin), vec2(grid_side, grid_side));
    let up = -std::f32::consts::FRAC_PI_2;
    // A galley turned a quarter left at `pos` reads upwards from `pos` and lies to its right.
    let upwards = |pos: Pos2, galley: std::sync::Arc<egui::Galley>| {
        painter.add(egui::epaint::TextShape::new(pos, galley, colour).with_angle(up));
    };
    painter.galley(pos2(grid.center().x - across.size().x / 2.0, rect.top()), across, colour);
    upwards(pos2(rect.left(), grid.center().y + down.size().x / 2.0), down);
    for (k, name) in names.into_iter().enumerate() {
        let centre = k as f32 * side + side / 2.0;
        let size = name.size();
        painter.galley(
            pos2(grid.left() - 3.0 - size.x, grid.top() + centre - size.y / 2.0),
            name.clone(),
            colour,
        );
        upwards(pos2(grid.left() + centre - size.y / 2.0, grid.top() - 3.0), name);
    }
    let hovered = response.hover_pos().filter(|pos| grid.contains(*pos)).and_then(|pos| {
        let at = |x: f32| ((x / side) as usize).min(n - 1);
        m.cell(at(pos.y - grid.top()), at(pos.x - grid.left())).map(|cell| (pos, cell))
    });
    for (i, row) in m.cells.chunks(n).enumerate() {
        for (j, cell) in row.iter().enumerate() {
            let at = Rect::from_min_size(grid.min + vec2(j as f32 * side, i as f32 * side), vec2(side, side));
            let fill = if cell.count == 0 { Color32::from_gray(25) } else { turbo(cell.row_share as f32) };
            painter.rect_filled(at.shrink(0.5), 0.0, fill);
            if hovered.is_some_and(|(_, h)| h == cell) {
                painter.rect_stroke(
                    at,
                    0.0,
                    egui::Stroke::new(1.5, Color32::WHITE),
                    egui::StrokeKind::Inside,
                );
            }
        }
    }
    if let Some((_, cell)) = hovered {
        response.on_hover_text_at_pointer(cell.hover_text());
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
    fn confusion_names_its_classes_and_counts_per_row() {
        // Ground truth wall (1) x4: 3 predicted wall, 1 floor; floor (2) x1: predicted wall; void never occurs.
        let scores = vec![Some(score(0, &[(1, 1), (1, 1), (1, 2), (2, 1), (1, 1)]))];
        let input = MetricsInput { scores: &scores, current: 0, first_stamp_ns: 1_000_000_000 };
        let m = prepare(input, &MetricsSettings::default()).confusion.expect("a scored frame");
        assert_eq!(m.classes, [1, 2]);
        let cells: Vec<_> = m.cells.iter().map(|c| (c.gt, c.predicted, c.count, c.row_share)).collect();
        assert_eq!(cells, [(1, 1, 3, 0.75), (1, 2, 1, 0.25), (2, 1, 1, 1.0), (2, 2, 0, 0.0)]);
        assert_eq!(
            m.cell(0, 1).unwrap().hover_text(),
            "gt wall, predicted floor: 1 cell (25.0 % of the row)"
        );
        assert_eq!(
            m.cell(0, 0).unwrap().hover_text(),
            "gt wall, predicted wall: 3 cells (75.0 % of the row)"
        );
        assert_eq!(
            m.cell(1, 1).unwrap().hover_text(),
            "gt floor, predicted floor: 0 cells (0.0 % of the row)"
        );
        assert_eq!(m.cell(2, 0), None);
        assert_eq!(
            (class_label(20), class_label(21), class_label(255)),
            ("shelving".into(), "class 21".into(), "class 255".into())
        );
    }

    #[test]
    fn no_scores_gives_no_metrics() {
        let input = MetricsInput { scores: &[None, None], current: 1, first_stamp_ns: 0 };
        let d = prepare(input, &MetricsSettings::default());
        assert!(d.metrics.is_none() && d.per_frame_miou.is_empty() && d.worst.is_empty());
    }
}
