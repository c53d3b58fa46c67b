//! The point-pairs tab: pick a feature on the panorama and the same feature on the LiDAR intensity
//! panorama, list the pairs with their residuals and solve the extrinsic from them. The solve is the library's.

use egui::{Color32, Stroke, Ui, vec2};
use glam::DVec3;
use humanoidpano::Equirect;
use humanoidpano::calib::pairs::{MIN_PAIRS, PairSolveOptions, PointPair, solve_pairs};

use super::CalibPlugin;
use super::lidar::{LidarPanorama, LidarPanoramaError, prepare_lidar_panorama};
use super::overlay::{BACKGROUND_WIDTH, CalibDrawables, PAIR_INLIER_DEG, PairDrawable};
use super::widgets::{image_view, paint_dots};
use crate::context::ViewerContext;
use crate::pano_view::PanoMapping;
use crate::view_frame::ViewFrame;

const OUTLIER_COLOUR: Color32 = Color32::from_rgb(255, 90, 90);

/// The last point-pair solve.
#[derive(Clone, Debug, PartialEq)]
struct SolveSummary {
    inliers: usize,
    pairs: usize,
    rms_inlier_deg: f64,
}

/// What the point-pairs tab keeps between UI frames.
#[derive(Debug, Default)]
pub(super) struct PairsState {
    pub(super) pairs: Vec<PointPair>,
    /// The panorama side of the pair being picked.
    pending_pixel: Option<(f64, f64)>,
    /// The LiDAR side of the pair being picked.
    pending_point: Option<DVec3>,
    solve: Option<Result<SolveSummary, humanoidpano::Error>>,
    /// The LiDAR panorama of the frame with this stamp.
    lidar: Option<(u64, Result<LidarPanorama, LidarPanoramaError>)>,
}

impl PairsState {
    /// Adds the pair once both of its sides are picked.
    fn complete_pair(&mut self) {
        if let (Some((u, v)), Some(point_in_lidar)) = (self.pending_pixel, self.pending_point) {
            self.pairs.push(PointPair { u, v, point_in_lidar });
            self.pending_pixel = None;
            self.pending_point = None;
        }
    }

    /// What to click next.
    fn step_text(&self) -> String {
        match (self.pending_pixel, self.pending_point) {
            (None, None) => {
                "click a feature on the panorama, then the same feature on the LiDAR panorama".to_owned()
            }
            (Some((u, v)), None) => format!("pixel ({u:.1}, {v:.1}) picked: now click its LiDAR point"),
            (None, Some(p)) => {
                format!("LiDAR point ({:.2}, {:.2}, {:.2}) picked: now click its pixel", p.x, p.y, p.z)
            }
            (Some(_), Some(_)) => String::new(),
        }
    }

    /// The LiDAR panorama of `frame`, made once per frame.
    fn lidar_of(&mut self, frame: &ViewFrame) -> &Result<LidarPanorama, LidarPanoramaError> {
        let stamp = frame.frame.stamp_ns;
        if !matches!(&self.lidar, Some((s, _)) if *s == stamp) {
            self.lidar = Some((stamp, prepare_lidar_panorama(frame, BACKGROUND_WIDTH * 2)));
        }
        &self.lidar.as_ref().expect("filled above").1
    }
}

/// The numbered ring of pair `k` at `at`.
fn paint_pair_marker(painter: &egui::Painter, at: egui::Pos2, k: usize, colour: Color32) {
    painter.circle_stroke(at, 5.0, Stroke::new(2.0, colour));
    painter.text(
        at + vec2(6.0, -6.0),
        egui::Align2::LEFT_BOTTOM,
        format!("{}", k + 1),
        egui::FontId::proportional(12.0),
        colour,
    );
}

/// Each pair's picked pixel, joined to where its LiDAR point projects when the two are near.
fn paint_pairs_on_panorama(painter: &egui::Painter, mapping: &PanoMapping, pairs: &[PairDrawable]) {
    for (k, p) in pairs.iter().enumerate() {
        let picked = mapping.to_screen(p.pair.u as f32, p.pair.v as f32);
        let projected = mapping.to_screen(p.projected_uv.0, p.projected_uv.1);
        let colour = if p.residual.inlier { Color32::LIGHT_GREEN } else { OUTLIER_COLOUR };
        if (picked - projected).length() < mapping.size.x * mapping.scale / 2.0 {
            painter.line_segment([picked, projected], Stroke::new(1.5, colour));
        }
        paint_pair_marker(painter, picked, k, colour);
    }
}

/// Screen heights of the panorama, the LiDAR panorama and the pair table.
struct Layout {
    pano: f32,
    lidar: f32,
}

impl Layout {
    fn new(available_height: f32, pairs: usize) -> Self {
        let total = (available_height - 20.0).max(120.0);
        let table = (22.0 * (pairs as f32 + 1.0)).min(total * 0.3);
        let pano = (total - table) * 0.55;
        Self { pano, lidar: total - table - pano - 8.0 }
    }
}

impl CalibPlugin {
    pub(super) fn pairs_tab(&mut self, ui: &mut Ui, ctx: &mut ViewerContext<'_>, frame: &ViewFrame) {
        let Some(current) = self.pano_from_lidar() else {
            ui.label("no pano_from_lidar in this recording's tf tree");
            return;
        };
        self.pick_bar(ui, frame.pano_size);
        let d = self.drawables_for(frame, current).clone();
        let layout = Layout::new(ui.available_height(), d.pairs.len());
        self.pano_side(ui, ctx, frame, &d, layout.pano);
        // The LiDAR intensity panorama beside it (below: the window is wider than tall).
        if let Some(point) = self.lidar_side(ui, ctx, frame, &d.pairs, layout.lidar) {
            self.session.pairs.pending_point = Some(point);
            self.session.pairs.complete_pair();
        }
        self.pair_table(ui, &d.pairs);
    }

    /// What to click next, cancel, solve, clear, and the last solve's outcome.
    fn pick_bar(&mut self, ui: &mut Ui, pano_size: [u32; 2]) {
        ui.horizontal_wrapped(|ui| {
            let state = &mut self.session.pairs;
            ui.label(state.step_text());
            if ui.button("cancel pick").clicked() {
                state.pending_pixel = None;
                state.pending_point = None;
            }
            let n = state.pairs.len();
            if ui
                .add_enabled(n >= MIN_PAIRS, egui::Button::new(format!("solve from {n} pairs")))
                .on_hover_text("RANSAC + Huber on the angular error; needs 3 pairs or more")
                .clicked()
            {
                self.solve_pairs(pano_size);
            }
            let state = &mut self.session.pairs;
            if ui.add_enabled(n > 0, egui::Button::new("clear pairs")).clicked() {
                state.pairs.clear();
                state.solve = None;
            }
            match &state.solve {
                Some(Ok(s)) => {
                    ui.label(format!(
                        "solved: {} / {} inliers, rms {:.3}°",
                        s.inliers, s.pairs, s.rms_inlier_deg
                    ));
                }
                Some(Err(e)) => {
                    ui.colored_label(Color32::LIGHT_RED, e.to_string());
                }
                None => {}
            }
        });
    }

    /// The panorama with the overlay and the pairs; a click picks a pair's pixel.
    fn pano_side(
        &mut self,
        ui: &mut Ui,
        ctx: &mut ViewerContext<'_>,
        frame: &ViewFrame,
        d: &CalibDrawables,
        height: f32,
    ) {
        let texture = ctx.textures.pano(ui.ctx(), frame);
        let detail = ctx.textures.pano_detail(ui.ctx(), frame);
        let (response, mapping, painter) =
            image_view(ui, height, d.pano_size, &mut self.view, texture.as_ref(), detail.as_ref());
        paint_dots(
            &painter,
            &mapping,
            egui::Id::unique("calib pair dots"),
            &d.dots,
            self.settings.point_size.min(2.0),
        );
        paint_pairs_on_panorama(&painter, &mapping, &d.pairs);
        let state = &mut self.session.pairs;
        if let Some((u, v)) = state.pending_pixel {
            painter.circle_stroke(
                mapping.to_screen(u as f32, v as f32),
                6.0,
                Stroke::new(2.0, Color32::YELLOW),
            );
        }
        if response.clicked()
            && let Some(pos) = response.interact_pointer_pos()
        {
            let (u, v) = mapping.to_pano(pos);
            state.pending_pixel = Some((u as f64, v as f64));
            state.complete_pair();
        }
    }

    /// The LiDAR panorama with the pairs' LiDAR points; returns the scan point a click picked.
    fn lidar_side(
        &mut self,
        ui: &mut Ui,
        ctx: &mut ViewerContext<'_>,
        frame: &ViewFrame,
        pairs: &[PairDrawable],
        height: f32,
    ) -> Option<DVec3> {
        let Self { session, lidar_view, .. } = self;
        let pending = session.pairs.pending_point;
        let lidar = match session.pairs.lidar_of(frame) {
            Ok(lidar) => lidar,
            Err(reason) => {
                ui.label(format!("LiDAR panorama: {reason}"));
                return None;
            }
        };
        let image = lidar.image.clone();
        let texture = ctx.textures.get_or_upload(
            ui.ctx(),
            "calib_lidar",
            frame.frame.stamp_ns,
            egui::TextureOptions::NEAREST,
            || image,
        );
        let (response, mapping, painter) =
            image_view(ui, height, lidar.shown_size(), lidar_view, Some(&texture), None);
        let eq = lidar.equirect();
        let at = |p: DVec3| {
            let (u, v) = eq.direction_to_pixel(p);
            mapping.to_screen(u as f32, v as f32 - lidar.row0 as f32)
        };
        for (k, p) in pairs.iter().enumerate() {
            paint_pair_marker(&painter, at(p.pair.point_in_lidar), k, Color32::WHITE);
        }
        if let Some(p) = pending {
            painter.circle_stroke(at(p), 6.0, Stroke::new(2.0, Color32::YELLOW));
        }
        let pos = response.interact_pointer_pos().filter(|_| response.clicked())?;
        let (u, v) = mapping.to_pano(pos);
        let picked = lidar.pano.pick(u as f64, v as f64 + lidar.row0 as f64, 4)?;
        frame.frame.scan.as_ref()?.points.get(picked).map(|p| p.position.as_dvec3())
    }

    fn solve_pairs(&mut self, pano_size: [u32; 2]) {
        let Some(editor) = &mut self.session.editor else { return };
        let state = &mut self.session.pairs;
        let equirect = Equirect::new(pano_size[0], pano_size[1]);
        let options = PairSolveOptions { inlier_threshold_deg: PAIR_INLIER_DEG, ..Default::default() };
        let current = editor.current();
        let solved = solve_pairs(&state.pairs, equirect, Some(&current), &options).map(|solution| {
            editor.set(solution.pano_from_lidar);
            SolveSummary {
                inliers: solution.inliers,
                pairs: solution.residuals.len(),
                rms_inlier_deg: solution.rms_inlier_deg,
            }
        });
        state.solve = Some(solved);
    }

    /// The pairs with their residuals and a remove button each.
    fn pair_table(&mut self, ui: &mut Ui, pairs: &[PairDrawable]) {
        if pairs.is_empty() {
            return;
        }
        let mut remove = None;
        egui::ScrollArea::vertical().id_salt("calib_pair_table").max_height(ui.available_height()).show(
            ui,
            |ui| {
                egui::Grid::new("calib_pairs").striped(true).show(ui, |ui| {
                    for header in ["#", "pixel", "LiDAR point (m)", "residual", "", ""] {
                        ui.strong(header);
                    }
                    ui.end_row();
                    for (k, p) in pairs.iter().enumerate() {
                        ui.label(format!("{}", k + 1));
                        ui.label(format!("({:.1}, {:.1})", p.pair.u, p.pair.v));
                        let q = p.pair.point_in_lidar;
                        ui.label(format!("({:.2}, {:.2}, {:.2})", q.x, q.y, q.z));
                        ui.label(format!("{:.1} px  {:.3}°", p.residual.pixels, p.residual.angle_deg));
                        if p.residual.inlier {
                            ui.colored_label(Color32::LIGHT_GREEN, "inlier");
                        } else {
                            ui.colored_label(OUTLIER_COLOUR, "outlier");
                        }
                        if ui.small_button("remove").clicked() {
                            remove = Some(k);
                        }
                        ui.end_row();
                    }
                });
            },
        );
        if let Some(k) = remove {
            self.session.pairs.pairs.remove(k);
        }
    }
}
