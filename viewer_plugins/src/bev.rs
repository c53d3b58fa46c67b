//! BEV view: predicted | ground truth | error maps side by side in class colours, with the observed mask,
//! the robot pose and heading, hover readout and the click that selects the cell the SDA views follow.
//! Must not score recordings (the metrics view does) or read files.

use std::sync::Arc;

use egui::{Color32, ColorImage, Pos2, Rect, Sense, Stroke, TextureOptions, Ui, pos2, vec2};
use humanoidpano::classes::class_name;
use pipeline::compare::{self, CompareError, MapRole};
use recording::msgs::BevMap;
use serde::{Deserialize, Serialize};

use crate::colormap::{class_colour, error_colour};
use crate::context::ViewerContext;
use crate::sda::layer_to_show;
use crate::view_frame::ViewFrame;
use crate::{ViewerPlugin, serde_settings};

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct BevSettings {
    pub show_error: bool,
    /// Dim cells outside the observed mask.
    pub dim_unobserved: bool,
    pub show_legend: bool,
    pub show_robot: bool,
}

impl Default for BevSettings {
    fn default() -> Self {
        Self { show_error: true, dim_unobserved: true, show_legend: true, show_robot: true }
    }
}

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum PanelKind {
    Predicted,
    GroundTruth,
    Error,
}

impl PanelKind {
    pub fn title(self) -> &'static str {
        match self {
            PanelKind::Predicted => "predicted",
            PanelKind::GroundTruth => "ground truth",
            PanelKind::Error => "error",
        }
    }
}

/// One of the side-by-side maps.
#[derive(Clone, Debug, PartialEq)]
pub struct BevPanel {
    pub kind: PanelKind,
    pub image: Option<Arc<ColorImage>>,
    /// Why there is no image.
    pub note: Option<String>,
}

/// What [`prepare`] produces.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct BevDrawables {
    pub rows: u32,
    pub cols: u32,
    pub resolution_m: f32,
    pub panels: Vec<BevPanel>,
    /// Classes present in either map, ascending.
    pub legend: Vec<u8>,
    /// Agreement on observed ground-truth cells.
    pub observed_accuracy: Option<f64>,
}

fn class_image(map: &BevMap, dim_unobserved: bool) -> ColorImage {
    let pixels = (0..map.cell_count())
        .map(|k| {
            let c = class_colour(map.labels[k]);
            if dim_unobserved && !map.is_observed(k) { c.gamma_multiply(0.3).to_opaque() } else { c }
        })
        .collect();
    ColorImage::new([map.cols as usize, map.rows as usize], pixels)
}

/// Class images, error map and legend of the frame's BEV maps (pure).
pub fn prepare(frame: &ViewFrame, settings: &BevSettings) -> BevDrawables {
    let gt = frame.frame.bev_gt.as_ref().map(|m| (m, compare::check_map(m, MapRole::GroundTruth)));
    let pred = frame.frame.bev_pred.as_ref().map(|m| (m, compare::check_map(m, MapRole::Prediction)));
    let mut out = BevDrawables::default();
    // Cells are picked on the prediction's grid: the model's queries (and SDA traces) live there.
    if let Some((m, _)) = pred.as_ref().or(gt.as_ref()) {
        (out.rows, out.cols, out.resolution_m) = (m.rows, m.cols, m.resolution_m);
    }
    let panel = |kind, map: &Option<(&BevMap, Result<(), CompareError>)>, missing: &str| match map {
        None => BevPanel { kind, image: None, note: Some(missing.into()) },
        Some((_, Err(why))) => BevPanel { kind, image: None, note: Some(format!("malformed map: {why}")) },
        Some((m, Ok(()))) => {
            BevPanel { kind, image: Some(Arc::new(class_image(m, settings.dim_unobserved))), note: None }
        }
    };
    out.panels.push(panel(
        PanelKind::Predicted,
        &pred,
        "no prediction in this frame (`hpano view FILE --weights W` predicts live in a recording without \
         predictions; `hpano infer FILE --weights W --out OUT.mcap` records them)",
    ));
    out.panels.push(panel(PanelKind::GroundTruth, &gt, "no ground truth in this frame"));
    if settings.show_error {
        let error = match (&gt, &pred) {
            (Some((g, Ok(()))), Some((p, Ok(())))) => match compare::error_map(g, p) {
                Ok(cells) => {
                    out.observed_accuracy = compare::observed_accuracy(&cells);
                    let pixels = cells.into_iter().map(error_colour).collect();
                    let size = [p.cols as usize, p.rows as usize];
                    BevPanel {
                        kind: PanelKind::Error,
                        image: Some(Arc::new(ColorImage::new(size, pixels))),
                        note: None,
                    }
                }
                Err(why) => BevPanel { kind: PanelKind::Error, image: None, note: Some(why.to_string()) },
            },
            _ => BevPanel { kind: PanelKind::Error, image: None, note: Some("needs both maps".into()) },
        };
        out.panels.push(error);
    }
    let mut present = [false; 256];
    for (m, ok) in gt.iter().chain(pred.iter()) {
        if ok.is_ok() {
            m.labels.iter().for_each(|&l| present[l as usize] = true);
        }
    }
    out.legend = (0..=255u8).filter(|&k| present[k as usize]).collect();
    out
}

/// The cell to select when a recording opens, so that the panorama and sphere views show an SDA trace
/// without a click. On the picking grid (the prediction's, else the ground truth's; see [`prepare`]): the
/// robot's cell (the one under the `bev` origin, conventions.md's BEV grid) when the default SDA layer (the
/// last) traced it, else the traced cell whose centre is nearest the robot (ties: trace order), else the
/// robot's cell. Without a BEV map, the first traced cell. `None` with neither a map nor a traced query.
pub fn initial_cell(frame: &ViewFrame) -> Option<(u32, u32)> {
    let f = &frame.frame;
    let traced: Vec<(u32, u32)> = f
        .sda
        .as_ref()
        .and_then(|trace| {
            let layer = layer_to_show(trace, None)?;
            Some(trace.queries.iter().filter(|q| q.layer == layer).map(|q| (q.row, q.col)).collect())
        })
        .unwrap_or_default();
    let Some(grid) = f.bev_pred.as_ref().or(f.bev_gt.as_ref()).filter(|m| m.rows > 0 && m.cols > 0) else {
        return traced.first().copied();
    };
    let robot = grid.cell_of(0.0, 0.0);
    if robot.is_some_and(|cell| traced.contains(&cell)) {
        return robot;
    }
    // Twice the cell centre's offset from the origin, in cells: (R - 2r - 1, C - 2c - 1); exact in integers.
    let distance2 = |(r, c): (u32, u32)| {
        let dr = grid.rows as i64 - 2 * r as i64 - 1;
        let dc = grid.cols as i64 - 2 * c as i64 - 1;
        dr * dr + dc * dc
    };
    traced
        .into_iter()
        .filter(|&(r, c)| r < grid.rows && c < grid.cols)
        .min_by_key(|&cell| distance2(cell))
        .or(robot)
}

/// The cell (row, col) under `pos` in a panel drawn in `rect`.
pub fn cell_at(rect: Rect, rows: u32, cols: u32, pos: Pos2) -> Option<(u32, u32)> {
    if !rect.contains(pos) || rows == 0 || cols == 0 {
        return None;
    }
    let c = ((pos.x - rect.left()) / rect.width() * cols as f32) as u32;
    let r = ((pos.y - rect.top()) / rect.height() * rows as f32) as u32;
    Some((r.min(rows - 1), c.min(cols - 1)))
}

/// Hover text of a cell: position, classes, height and confidence.
pub fn describe_cell(frame: &ViewFrame, cell: (u32, u32)) -> String {
    let (r, c) = cell;
    let mut text = format!("cell ({r}, {c})");
    let f = &frame.frame;
    // The cell is on the picking grid (see `prepare`); each map is read at the cell's centre.
    let Some(grid) = f.bev_pred.as_ref().or(f.bev_gt.as_ref()) else { return text };
    let (x, y) = grid.cell_centre(r, c);
    text.push_str(&format!("  x {x:.2} m, y {y:.2} m"));
    for (label, map) in [("ground truth", &f.bev_gt), ("predicted", &f.bev_pred)] {
        let Some(m) = map else { continue };
        let Some(k) = m.cell_of(x, y).and_then(|(r, c)| m.index(r, c)) else { continue };
        let Some(&class) = m.labels.get(k) else { continue };
        let observed = if m.is_observed(k) { "" } else { " (unobserved)" };
        text.push_str(&format!("\n{label}: {}{observed}", class_name(class).unwrap_or("unknown class")));
        if let Some(h) = m.heights.get(k).filter(|h| h.is_finite()) {
            text.push_str(&format!(", height {h:.2} m"));
        }
        if let Some(p) = m.confidence.get(k) {
            text.push_str(&format!(", confidence {p:.2}"));
        }
    }
    text
}

#[derive(Debug, Default, Serialize, Deserialize)]
#[serde(default)]
pub struct BevPlugin {
    pub settings: BevSettings,
    #[serde(skip)]
    cache: Option<(u64, BevSettings, BevDrawables)>,
    #[serde(skip)]
    panel_rects: Vec<(PanelKind, Rect)>,
}

impl BevPlugin {
    /// Where the last `ui()` drew each map (screen points), e.g. for tests that click a cell.
    pub fn panel_rects(&self) -> &[(PanelKind, Rect)] {
        &self.panel_rects
    }

    /// The screen centre of cell (row, col) in the last drawn panel of `kind`.
    pub fn cell_centre_on_screen(&self, kind: PanelKind, cell: (u32, u32)) -> Option<Pos2> {
        let (_, rect) = self.panel_rects.iter().find(|(k, _)| *k == kind)?;
        let (rows, cols) = self.cache.as_ref().map(|(_, _, d)| (d.rows, d.cols))?;
        (cell.0 < rows && cell.1 < cols).then(|| {
            rect.min
                + vec2(
                    (cell.1 as f32 + 0.5) * rect.width() / cols as f32,
                    (cell.0 as f32 + 0.5) * rect.height() / rows as f32,
                )
        })
    }

    fn drawables(&mut self, frame: &ViewFrame) -> &BevDrawables {
        let stale =
            !matches!(&self.cache, Some((stamp, s, _)) if *stamp == frame.revision() && *s == self.settings);
        if stale {
            self.cache = Some((frame.revision(), self.settings.clone(), prepare(frame, &self.settings)));
        }
        &self.cache.as_ref().expect("filled above").2
    }
}

impl ViewerPlugin for BevPlugin {
    fn id(&self) -> &'static str {
        "bev"
    }

    fn name(&self) -> &'static str {
        "BEV"
    }

    serde_settings!();

    fn ui(&mut self, ui: &mut Ui, ctx: &mut ViewerContext<'_>) {
        let s = &mut self.settings;
        ui.horizontal_wrapped(|ui| {
            ui.checkbox(&mut s.show_error, "error");
            ui.checkbox(&mut s.dim_unobserved, "dim unobserved");
            ui.checkbox(&mut s.show_robot, "robot");
            ui.checkbox(&mut s.show_legend, "legend");
        });
        let Some(frame) = ctx.frame else {
            ui.label("no frame loaded");
            return;
        };
        let settings = self.settings.clone();
        let stamp = frame.frame.stamp_ns;
        let d = self.drawables(frame);
        if d.rows == 0 {
            ui.label("no BEV maps in this frame");
            return;
        }
        ui.horizontal_wrapped(|ui| {
            ui.label(format!("{} x {} cells of {:.0} cm", d.rows, d.cols, d.resolution_m * 100.0));
            if let Some(acc) = d.observed_accuracy {
                ui.label(format!("observed accuracy {:.1} %", acc * 100.0));
            }
            match ctx.selection.bev_cell {
                Some(cell) => ui.label(format!("selected {cell:?}")),
                None => ui.label("click a cell to select it"),
            };
        });
        let legend_height = if settings.show_legend { 44.0 } else { 0.0 };
        let avail = ui.available_size() - vec2(0.0, legend_height + 20.0);
        let n = d.panels.len().max(1) as f32;
        let gap = 8.0;
        let aspect = d.cols as f32 / d.rows.max(1) as f32;
        let side_w = ((avail.x - gap * (n - 1.0)) / n).min(avail.y.max(32.0) * aspect).max(32.0);
        let size = vec2(side_w, side_w / aspect);
        let mut clicked = None;
        let mut hovered = None;
        let mut rects = Vec::new();
        ui.horizontal(|ui| {
            for panel in &d.panels {
                ui.vertical(|ui| {
                    ui.label(panel.kind.title());
                    let (rect, response) = ui.allocate_exact_size(size, Sense::click());
                    rects.push((panel.kind, rect));
                    let painter = ui.painter_at(rect);
                    match &panel.image {
                        Some(image) => {
                            let name = format!("bev_{}", panel.kind.title());
                            let tex = ctx.textures.get_or_upload(
                                ui.ctx(),
                                &name,
                                stamp,
                                TextureOptions::NEAREST,
                                || image.clone(),
                            );
                            painter.image(
                                tex.id(),
                                rect,
                                Rect::from_min_max(pos2(0.0, 0.0), pos2(1.0, 1.0)),
                                Color32::WHITE,
                            );
                        }
                        None => {
                            painter.rect_filled(rect, 0.0, Color32::from_gray(30));
                            let note = panel.note.as_deref().unwrap_or("");
                            // About 6 points per character at this size: keep the note inside its panel.
                            let chars = ((rect.width() - 8.0) / 6.0).max(8.0) as usize;
                            painter.text(
                                rect.center(),
                                egui::Align2::CENTER_CENTER,
                                wrap(note, chars),
                                egui::FontId::proportional(11.0),
                                Color32::LIGHT_GRAY,
                            );
                        }
                    }
                    let cell_size = vec2(rect.width() / d.cols as f32, rect.height() / d.rows as f32);
                    if settings.show_robot && panel.image.is_some() {
                        // The BEV origin is the camera; +x (forward) is up.
                        let o = rect.center();
                        let s = (rect.width() * 0.03).max(5.0);
                        painter.add(egui::Shape::convex_polygon(
                            vec![o + vec2(0.0, -1.6 * s), o + vec2(-s, s), o + vec2(s, s)],
                            Color32::WHITE,
                            Stroke::new(1.0, Color32::BLACK),
                        ));
                    }
                    if let Some((r, c)) = ctx.selection.bev_cell {
                        let min = rect.min + vec2(c as f32 * cell_size.x, r as f32 * cell_size.y);
                        painter.rect_stroke(
                            Rect::from_min_size(min, cell_size).expand(2.0),
                            0.0,
                            Stroke::new(2.0, Color32::YELLOW),
                            egui::StrokeKind::Outside,
                        );
                    }
                    if let Some(pos) = response.hover_pos() {
                        hovered = cell_at(rect, d.rows, d.cols, pos);
                    }
                    if response.clicked()
                        && let Some(pos) = response.interact_pointer_pos()
                    {
                        clicked = cell_at(rect, d.rows, d.cols, pos);
                    }
                });
                ui.add_space(gap);
            }
        });
        match hovered {
            Some(cell) => ui.label(describe_cell(frame, cell)),
            None => ui.label("hover a cell for its classes and height"),
        };
        if settings.show_legend {
            ui.horizontal_wrapped(|ui| {
                for &k in &d.legend {
                    let (rect, _) = ui.allocate_exact_size(vec2(10.0, 10.0), Sense::hover());
                    ui.painter().rect_filled(rect, 2.0, class_colour(k));
                    ui.label(class_name(k).unwrap_or("?"));
                }
            });
        }
        if let Some(cell) = clicked {
            ctx.selection.bev_cell = Some(cell);
        }
        self.panel_rects = rects;
    }
}

fn wrap(text: &str, width: usize) -> String {
    let mut out = String::new();
    let mut line = 0;
    for word in text.split_whitespace() {
        if line > 0 && line + word.len() > width {
            out.push('\n');
            line = 0;
        } else if line > 0 {
            out.push(' ');
            line += 1;
        }
        out.push_str(word);
        line += word.len();
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::panorama::tests::frame_with;

    fn map(labels: Vec<u8>, observed: Vec<u8>) -> BevMap {
        BevMap { rows: 2, cols: 2, resolution_m: 0.5, labels, observed, ..Default::default() }
    }

    #[test]
    fn error_map_compares_observed_cells() {
        let mut frame = frame_with(&[], None);
        frame.frame.bev_gt = Some(map(vec![1, 2, 3, 4], vec![1, 1, 1, 0]));
        frame.frame.bev_pred = Some(map(vec![1, 5, 3, 9], vec![]));
        let d = prepare(&frame, &BevSettings::default());
        assert_eq!((d.rows, d.cols), (2, 2));
        assert_eq!(d.panels.len(), 3);
        let error = d.panels[2].image.as_ref().unwrap();
        use humanoidpano::metrics::ErrorCell::{Correct, Unobserved, Wrong};
        assert_eq!(error.pixels, [Correct, Wrong, Correct, Unobserved].map(error_colour));
        assert_eq!(d.observed_accuracy, Some(2.0 / 3.0));
        assert_eq!(d.legend, [1, 2, 3, 4, 5, 9]);
        let gt = d.panels[1].image.as_ref().unwrap();
        assert_eq!(gt.pixels[0], class_colour(1));
        assert_ne!(gt.pixels[3], class_colour(4), "unobserved is dimmed");
    }

    #[test]
    fn missing_and_malformed_maps_are_explained() {
        let mut frame = frame_with(&[], None);
        frame.frame.bev_gt = Some(map(vec![1, 2, 3, 4], vec![]));
        let d = prepare(&frame, &BevSettings::default());
        assert!(
            d.panels[0].image.is_none() && d.panels[0].note.as_deref().unwrap().contains("no prediction")
        );
        assert!(d.panels[1].image.is_some());
        assert!(d.panels[2].note.is_some());
        frame.frame.bev_pred = Some(map(vec![1, 2], vec![]));
        let d = prepare(&frame, &BevSettings::default());
        assert!(d.panels[0].note.as_deref().unwrap().contains("malformed"));
        let empty = prepare(&frame_with(&[], None), &BevSettings::default());
        assert_eq!(empty.rows, 0);
    }

    fn traced(cells: &[(u32, u32, u32)]) -> recording::msgs::SdaTrace {
        let queries = cells
            .iter()
            .map(|&(layer, row, col)| recording::msgs::SdaQuery { layer, row, col, ..Default::default() })
            .collect();
        recording::msgs::SdaTrace { num_layers: 2, queries, ..Default::default() }
    }

    fn grid(rows: u32, cols: u32) -> BevMap {
        let labels = vec![0; (rows * cols) as usize];
        BevMap { rows, cols, resolution_m: 0.5, labels, ..Default::default() }
    }

    #[test]
    fn initial_cell_is_the_robots_without_a_trace() {
        let mut frame = frame_with(&[], None);
        assert_eq!(initial_cell(&frame), None, "no map, no trace");
        // Even sides: the origin is a cell corner; the cell below-right of it holds (0, 0).
        frame.frame.bev_gt = Some(grid(4, 4));
        assert_eq!(initial_cell(&frame), Some((2, 2)));
        // The prediction's grid is the picking grid; odd sides put the origin in the middle cell.
        frame.frame.bev_pred = Some(grid(5, 3));
        assert_eq!(initial_cell(&frame), Some((2, 1)));
        frame.frame.sda = Some(traced(&[]));
        assert_eq!(initial_cell(&frame), Some((2, 1)), "a trace without queries");
    }

    #[test]
    fn initial_cell_prefers_a_traced_cell_near_the_robot() {
        let mut frame = frame_with(&[], None);
        frame.frame.bev_pred = Some(grid(4, 4));
        // The robot's cell traced: chosen, though (1, 1) is as near the origin and comes first.
        frame.frame.sda = Some(traced(&[(1, 1, 1), (1, 2, 2), (1, 0, 0)]));
        assert_eq!(initial_cell(&frame), Some((2, 2)));
        // Not traced: the nearest traced centre. Doubled offsets (3, 3), (-3, 1), (1, -1): squares 18, 10, 2.
        frame.frame.sda = Some(traced(&[(1, 0, 0), (1, 3, 1), (1, 1, 2)]));
        assert_eq!(initial_cell(&frame), Some((1, 2)));
        // Ties go to trace order.
        frame.frame.sda = Some(traced(&[(1, 3, 3), (1, 0, 0)]));
        assert_eq!(initial_cell(&frame), Some((3, 3)));
        // Only the shown (last) layer counts: layer 0's robot cell is not drawn by default.
        frame.frame.sda = Some(traced(&[(0, 2, 2), (1, 0, 3)]));
        assert_eq!(initial_cell(&frame), Some((0, 3)));
        // Queries off the grid cannot be selected: the robot's cell instead.
        frame.frame.sda = Some(traced(&[(1, 9, 0)]));
        assert_eq!(initial_cell(&frame), Some((2, 2)));
    }

    #[test]
    fn initial_cell_without_a_map_is_the_first_traced_query() {
        let mut frame = frame_with(&[], None);
        frame.frame.sda = Some(traced(&[(0, 7, 7), (1, 3, 4), (1, 1, 1)]));
        assert_eq!(initial_cell(&frame), Some((3, 4)));
        frame.frame.bev_gt = Some(grid(0, 0));
        assert_eq!(initial_cell(&frame), Some((3, 4)), "an empty grid is no grid");
    }

    #[test]
    fn cell_picking_and_description() {
        let rect = Rect::from_min_size(pos2(10.0, 10.0), vec2(100.0, 100.0));
        assert_eq!(cell_at(rect, 2, 2, pos2(20.0, 90.0)), Some((1, 0)));
        assert_eq!(cell_at(rect, 2, 2, pos2(110.0, 110.0)), Some((1, 1)));
        assert_eq!(cell_at(rect, 2, 2, pos2(5.0, 50.0)), None);
        let mut frame = frame_with(&[], None);
        let mut gt = map(vec![1, 2, 3, 4], vec![]);
        gt.heights = vec![0.1, 0.2, 0.3, f32::NAN];
        frame.frame.bev_gt = Some(gt);
        let text = describe_cell(&frame, (0, 1));
        assert!(
            text.contains("floor") && text.contains("0.20 m") && text.contains("x 0.25 m, y -0.25 m"),
            "{text}"
        );
    }
}
