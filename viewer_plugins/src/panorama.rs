//! Panorama + LiDAR view: the equirectangular image with the scan projected through `pano_from_lidar`
//! (turbo by range or intensity, z-buffer occlusion), zoom/pan across the seam, hover readout, SDA samples.
//! Must not decode images or read files: the frame arrives decoded.

use egui::{Color32, Pos2, Sense, Stroke, Ui, vec2};
use humanoidpano::projection::{ProjectedPoint, ProjectionOptions, Projector, rasterise_depth};
use humanoidpano::{Equirect, image::DepthImage};
use serde::{Deserialize, Serialize};

use crate::colormap::{AUTO_SCALE_QUANTILES, ScaleSource, legend, percentile_range, turbo_range};
use crate::context::{HoveredPoint, ViewerContext};
use crate::pano_view;
pub use crate::pano_view::{PanoMapping, PanoView};
use crate::sda::{QueryGeometry, ShownQueries, head_colour, sample_radius, shown_queries};
use crate::view_frame::ViewFrame;
use crate::{ViewerPlugin, serde_settings};

/// What colours the points.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub enum ColorBy {
    #[default]
    Range,
    Intensity,
}

/// The view's settings.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct PanoramaSettings {
    pub show_points: bool,
    pub color_by: ColorBy,
    /// Square side, screen points.
    pub point_size: f32,
    pub opacity: f32,
    /// Range limits, metres: points outside are not drawn; with `auto_range` off they are the colour scale too.
    pub min_range_m: f32,
    pub max_range_m: f32,
    /// Colour scale from the 2nd to the 98th percentile of the drawn points' values (range or intensity) of
    /// this frame, instead of the range limits (range) or the full span (intensity).
    pub auto_range: bool,
    /// Hide points behind nearer ones (a z-buffer at 1/`occlusion_cell_px` of the panorama's resolution).
    pub occlusion: bool,
    pub occlusion_cell_px: u32,
    pub show_sda: bool,
    /// SDA layer to draw (`None`: the last).
    pub sda_layer: Option<u32>,
    /// Project the scan de-skewed to the panorama stamp (with the recording's odometry) when the frame has
    /// it, rather than as recorded.
    pub deskew: bool,
}

impl Default for PanoramaSettings {
    fn default() -> Self {
        Self {
            show_points: true,
            color_by: ColorBy::Range,
            point_size: 3.0,
            opacity: 0.9,
            min_range_m: humanoidpano::palette::RANGE_LIMITS_M.0,
            max_range_m: humanoidpano::palette::RANGE_LIMITS_M.1,
            auto_range: true,
            occlusion: true,
            occlusion_cell_px: 4,
            show_sda: true,
            sda_layer: None,
            deskew: true,
        }
    }
}

/// A projected LiDAR point ready to draw.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PanoPoint {
    /// Recorded-panorama pixels.
    pub u: f32,
    pub v: f32,
    pub range_m: f32,
    pub intensity: f32,
    /// Index in the frame's scan.
    pub scan_index: u32,
    pub color: Color32,
}

/// What [`prepare`] produces.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct PanoramaDrawables {
    pub pano_size: [u32; 2],
    pub points: Vec<PanoPoint>,
    /// Colour scale ends (metres or intensity units) and where they come from.
    pub color_range: (f32, f32),
    pub color_scale: ScaleSource,
    pub scan_points: usize,
    pub outside_range: usize,
    pub occluded: usize,
    /// Why there are no points, when there are none to show.
    pub points_note: Option<String>,
    /// Whether the frame has its scan de-skewed to the panorama stamp (it has odometry), and whether the
    /// projected points are that de-skewed scan.
    pub deskew_available: bool,
    pub deskewed: bool,
    /// Every traced query of the shown layer (the UI picks the selected cell's), or why there are none.
    pub sda: ShownQueries,
}

impl PanoramaDrawables {
    /// The SDA query of `cell`, if traced.
    pub fn sda_of(&self, cell: (u32, u32)) -> Option<&QueryGeometry> {
        self.sda.queries.iter().find(|q| q.cell == cell)
    }
}

/// Projects the frame's scan onto its panorama and reads its SDA trace (pure).
pub fn prepare(frame: &ViewFrame, settings: &PanoramaSettings) -> PanoramaDrawables {
    let [width, height] = frame.pano_size;
    let mut out = PanoramaDrawables { pano_size: frame.pano_size, ..Default::default() };
    let equirect = Equirect::new(width, height);
    match (&frame.frame.scan, frame.frame.pano_from_lidar) {
        (None, _) => out.points_note = Some("no LiDAR scan paired with this frame".into()),
        (Some(_), None) => {
            out.points_note = Some("no pano_from_lidar transform: the tf tree does not connect them".into())
        }
        (Some(scan), Some(pano_from_lidar)) => {
            out.scan_points = scan.points.len();
            let options = ProjectionOptions {
                min_range_m: settings.min_range_m.max(0.0),
                max_range_m: settings.max_range_m,
                ..Default::default()
            };
            match Projector::new(equirect, pano_from_lidar, options) {
                Err(err) => out.points_note = Some(format!("projection: {err}")),
                Ok(projector) => {
                    let projected = projector.project(shown_scan_points(frame, settings, &mut out));
                    project_points(&mut out, &projected, equirect, settings);
                }
            }
        }
    }
    out.sda = shown_queries(frame.frame.sda.as_ref(), settings.sda_layer, frame.pano_size);
    out
}

/// The scan points to project: de-skewed when `settings.deskew` and the frame has them (one per recorded
/// point, so that indices still name the recorded points), else as recorded. Notes which in `out`.
fn shown_scan_points<'a>(
    frame: &'a ViewFrame,
    settings: &PanoramaSettings,
    out: &mut PanoramaDrawables,
) -> &'a [humanoidpano::LidarPoint] {
    let recorded = frame.frame.scan.as_ref().map_or(&[][..], |scan| &scan.points[..]);
    let deskewed = frame.deskewed_scan();
    out.deskew_available = deskewed.is_some();
    match deskewed.filter(|_| settings.deskew) {
        Some(points) => {
            out.deskewed = true;
            points
        }
        None => recorded,
    }
}

fn project_points(
    out: &mut PanoramaDrawables,
    projected: &[ProjectedPoint],
    equirect: Equirect,
    settings: &PanoramaSettings,
) {
    let visible = projected.iter().filter(|p| p.visible).count();
    out.outside_range = projected.len() - visible;
    let depth = if settings.occlusion {
        let cell = settings.occlusion_cell_px.max(1);
        DepthImage::new(equirect.width.div_ceil(cell), equirect.height.div_ceil(cell)).ok().map(|mut d| {
            rasterise_depth(projected, equirect, &mut d);
            d
        })
    } else {
        None
    };
    let occluded = |p: &ProjectedPoint| {
        let Some(d) = &depth else { return false };
        let col = ((p.u * d.width as f32 / equirect.width as f32) as usize).min(d.width as usize - 1);
        let row = ((p.v * d.height as f32 / equirect.height as f32) as usize).min(d.height as usize - 1);
        // Keep points within 5 % (+ 10 cm) of the nearest range in their cell: the surface itself.
        d.depth_m.get(row * d.width as usize + col).is_some_and(|&z| z > 0.0 && p.range_m > z * 1.05 + 0.1)
    };
    let mut drawn = Vec::with_capacity(visible);
    for (k, p) in projected.iter().enumerate() {
        if !p.visible {
            continue;
        }
        if occluded(p) {
            out.occluded += 1;
            continue;
        }
        drawn.push((k, p));
    }
    let value = |p: &ProjectedPoint| match settings.color_by {
        ColorBy::Range => p.range_m,
        ColorBy::Intensity => p.intensity,
    };
    let ((lo, hi), source) = color_scale(drawn.iter().map(|(_, p)| value(p)), settings);
    (out.color_range, out.color_scale) = ((lo, hi), source);
    let alpha = settings.opacity.clamp(0.0, 1.0);
    out.points = drawn
        .into_iter()
        .map(|(k, p)| PanoPoint {
            u: p.u,
            v: p.v,
            range_m: p.range_m,
            intensity: p.intensity,
            scan_index: k as u32,
            color: turbo_range(value(p), lo, hi).gamma_multiply(alpha),
        })
        .collect();
    if out.points.is_empty() {
        out.points_note = Some(format!("none of {} points fall in the range limits", projected.len()));
    }
}

/// The colour scale of the drawn points' `values` (range or intensity, as `settings.color_by` says): their
/// 2nd-98th percentile with `auto_range`, else the range limits (range) or their span (intensity).
fn color_scale(values: impl Iterator<Item = f32>, settings: &PanoramaSettings) -> ((f32, f32), ScaleSource) {
    let (q_lo, q_hi) = AUTO_SCALE_QUANTILES;
    let limits = ((settings.min_range_m, settings.max_range_m), ScaleSource::RangeLimits);
    let found = match (settings.auto_range, settings.color_by) {
        (true, _) => percentile_range(values, q_lo, q_hi).map(|r| (r, ScaleSource::Percentiles)),
        (false, ColorBy::Intensity) => percentile_range(values, 0.0, 1.0).map(|r| (r, ScaleSource::Span)),
        (false, ColorBy::Range) => Some(limits),
    };
    match (found, settings.color_by) {
        (Some(scale), _) => scale,
        (None, ColorBy::Range) => limits,
        (None, ColorBy::Intensity) => ((0.0, 1.0), ScaleSource::Span),
    }
}

/// The panorama + LiDAR plugin.
#[derive(Debug, Default, Serialize, Deserialize)]
#[serde(default)]
pub struct PanoramaPlugin {
    pub settings: PanoramaSettings,
    pub view: PanoView,
    #[serde(skip)]
    cache: Option<(u64, PanoramaSettings, PanoramaDrawables)>,
}

impl PanoramaPlugin {
    fn drawables(&mut self, frame: &ViewFrame) -> &PanoramaDrawables {
        let stale =
            !matches!(&self.cache, Some((stamp, s, _)) if *stamp == frame.revision() && *s == self.settings);
        if stale {
            self.cache = Some((frame.revision(), self.settings.clone(), prepare(frame, &self.settings)));
        }
        &self.cache.as_ref().expect("filled above").2
    }

    fn controls(&mut self, ui: &mut Ui) {
        // From the last prepared frame: the controls are drawn before this frame's drawables.
        let deskew_available =
            self.cache.as_ref().is_none_or(|(_, _, d)| d.deskew_available || d.scan_points == 0);
        let s = &mut self.settings;
        ui.horizontal_wrapped(|ui| {
            ui.checkbox(&mut s.show_points, "LiDAR");
            egui::ComboBox::new("pano_color_by", "colour")
                .selected_text(match s.color_by {
                    ColorBy::Range => "range",
                    ColorBy::Intensity => "intensity",
                })
                .show_ui(ui, |ui| {
                    ui.selectable_value(&mut s.color_by, ColorBy::Range, "range");
                    ui.selectable_value(&mut s.color_by, ColorBy::Intensity, "intensity");
                });
            ui.add(egui::Slider::new(&mut s.point_size, 1.0..=10.0).text("size"));
            ui.add(egui::Slider::new(&mut s.opacity, 0.05..=1.0).text("opacity"));
            ui.add(
                egui::DragValue::new(&mut s.min_range_m)
                    .range(0.0..=s.max_range_m)
                    .speed(0.1)
                    .prefix("range ")
                    .suffix(" m"),
            );
            ui.add(
                egui::DragValue::new(&mut s.max_range_m)
                    .range(s.min_range_m + 0.1..=500.0)
                    .speed(0.1)
                    .prefix("to ")
                    .suffix(" m"),
            );
            ui.checkbox(&mut s.auto_range, "auto colours").on_hover_text(
                "colour scale from the 2nd to the 98th percentile of this frame's drawn points; off: the range \
                 limits (range) or the full span (intensity). The range limits always decide which points are drawn",
            );
            ui.checkbox(&mut s.occlusion, "occlusion");
            deskew_checkbox(ui, &mut s.deskew, deskew_available);
            ui.checkbox(&mut s.show_sda, "SDA");
            if ui.button("reset view").clicked() {
                self.view = PanoView::default();
            }
        });
    }
}

impl ViewerPlugin for PanoramaPlugin {
    fn id(&self) -> &'static str {
        "panorama"
    }

    fn name(&self) -> &'static str {
        "Panorama + LiDAR"
    }

    serde_settings!();

    fn ui(&mut self, ui: &mut Ui, ctx: &mut ViewerContext<'_>) {
        self.controls(ui);
        let Some(frame) = ctx.frame else {
            ui.label("no frame loaded");
            return;
        };
        let texture = ctx.textures.pano(ui.ctx(), frame);
        let detail = ctx.textures.pano_detail(ui.ctx(), frame);
        let settings = self.settings.clone();
        let mut view = self.view;
        let drawables = self.drawables(frame);
        status_line(ui, &settings, drawables);
        let readout_height = 2.0 * ui.text_style_height(&egui::TextStyle::Body) + 4.0;
        let size = ui.available_size() - vec2(0.0, readout_height);
        let (rect, response) = ui.allocate_exact_size(size.max(vec2(64.0, 32.0)), Sense::click_and_drag());
        pano_view::interact(ui, &response, drawables.pano_size, &mut view);
        let mapping = PanoMapping::new(rect, drawables.pano_size, &view);
        let painter = ui.painter_at(rect);
        pano_view::paint_image(&painter, &mapping, texture.as_ref(), detail.as_ref());
        if texture.is_none() {
            let why = frame.pano_error.as_deref().unwrap_or("panorama not decoded");
            painter.text(
                rect.center(),
                egui::Align2::CENTER_CENTER,
                why,
                egui::FontId::proportional(14.0),
                Color32::LIGHT_RED,
            );
        }
        if settings.show_points {
            let squares = drawables.points.iter().map(|p| (p.u, p.v, p.color));
            pano_view::paint_squares(
                &painter,
                &mapping,
                egui::Id::unique("panorama points"),
                squares,
                settings.point_size,
            );
        }
        if settings.show_sda
            && let Some(cell) = ctx.selection.bev_cell
            && let Some(q) = drawables.sda_of(cell)
        {
            paint_sda(&painter, &mapping, q);
        }
        let mut readout = String::from("hover the panorama for pixel, longitude/latitude and point readout");
        let mut hovered = None;
        if let Some(pos) = response.hover_pos() {
            (readout, hovered) = hover_readout(&painter, &mapping, pos, frame, drawables, &settings);
            if response.clicked() {
                ctx.selection.pano_pixel = Some(mapping.to_pano(pos));
            }
        }
        ctx.selection.hovered_point = hovered;
        ui.label(readout);
        self.view = view;
    }
}

/// The de-skew toggle; greyed, with the reason, when the frame has a scan but no odometry to de-skew it.
fn deskew_checkbox(ui: &mut Ui, deskew: &mut bool, available: bool) {
    const WHAT: &str = "Show every LiDAR point as seen from where the LiDAR was at the panorama's time, using \
                        the recording's odometry (/tf, odom -> the panorama's frame): a scan takes 100 ms, so \
                        while the robot walks the raw overlay smears and reads as a miscalibration. Off: the \
                        points as recorded, each from where the LiDAR was when it fired.";
    ui.add_enabled(available, egui::Checkbox::new(deskew, "de-skew"))
        .on_hover_text(WHAT)
        .on_disabled_hover_text(format!(
            "{WHAT}\nThis frame has no odometry (no odom frame in /tf): points as recorded."
        ));
    if !available {
        ui.weak("no odometry");
    }
}

/// The line above the image: the colour legend and point counts (or why there are none), the SDA note.
fn status_line(ui: &mut Ui, settings: &PanoramaSettings, drawables: &PanoramaDrawables) {
    ui.horizontal_wrapped(|ui| {
        if settings.show_points {
            match &drawables.points_note {
                Some(note) => {
                    ui.label(note);
                }
                None => {
                    let (label, unit) = match settings.color_by {
                        ColorBy::Range => ("range", " m"),
                        ColorBy::Intensity => ("intensity", ""),
                    };
                    legend(ui, label, drawables.color_range.0, drawables.color_range.1, unit);
                    ui.label(drawables.color_scale.label());
                    ui.label(format!(
                        "{} of {} points ({} occluded, {} outside range)",
                        drawables.points.len(),
                        drawables.scan_points,
                        drawables.occluded,
                        drawables.outside_range
                    ));
                }
            }
        }
        if let Some(note) = &drawables.sda.note {
            ui.label(note);
        }
    });
}

/// The readout under the cursor at `pos` (pixel, longitude / latitude, and the nearest drawn point, which is
/// ringed), and that point.
fn hover_readout(
    painter: &egui::Painter,
    mapping: &PanoMapping,
    pos: Pos2,
    frame: &ViewFrame,
    drawables: &PanoramaDrawables,
    settings: &PanoramaSettings,
) -> (String, Option<HoveredPoint>) {
    let (u, v) = mapping.to_pano(pos);
    let equirect = Equirect::new(drawables.pano_size[0].max(1), drawables.pano_size[1].max(1));
    let lon = equirect.u_to_phi(u as f64).to_degrees();
    let lat = equirect.v_to_lat(v as f64).to_degrees();
    let mut readout = format!("pixel ({u:.1}, {v:.1})  lon {lon:.2}°  lat {lat:.2}°");
    let scan = frame.frame.scan.as_ref();
    // The drawn point's own coordinates: de-skewed to the panorama stamp when the view projects those.
    let points = match (&frame.deskewed_points, drawables.deskewed) {
        (Some(deskewed), true) => Some(&deskewed[..]),
        _ => scan.map(|s| &s.points[..]),
    };
    let Some((p, lidar)) = nearest_point(&drawables.points, mapping, pos)
        .filter(|&(_, dist)| settings.show_points && dist <= settings.point_size.max(6.0))
        .and_then(|(p, _)| Some((p, points?.get(p.scan_index as usize)?)))
    else {
        return (readout, None);
    };
    let xyz = lidar.position;
    let frame_id = scan.map_or("", |s| s.frame_id.as_str());
    let frame_id =
        if drawables.deskewed { format!("{frame_id} at the panorama stamp") } else { frame_id.into() };
    readout.push_str(&format!(
        "\npoint #{}: range {:.2} m, xyz ({:.2}, {:.2}, {:.2}) in {frame_id}, intensity {:.0}",
        p.scan_index, p.range_m, xyz.x, xyz.y, xyz.z, p.intensity
    ));
    painter.circle_stroke(
        mapping.to_screen(p.u, p.v),
        settings.point_size + 2.0,
        Stroke::new(1.5, Color32::WHITE),
    );
    let hovered =
        HoveredPoint { index: p.scan_index as usize, point_in_lidar: xyz.to_array(), range_m: p.range_m };
    (readout, Some(hovered))
}

/// The drawn point nearest to `pos` (any wrap copy) and its screen distance.
fn nearest_point<'a>(
    points: &'a [PanoPoint],
    mapping: &PanoMapping,
    pos: Pos2,
) -> Option<(&'a PanoPoint, f32)> {
    let (u, v) = mapping.to_pano(pos);
    let width = mapping.size.x;
    points
        .iter()
        .map(|p| {
            let du = (p.u - u).abs();
            let du = du.min(width - du);
            (p, vec2(du, p.v - v).length() * mapping.scale)
        })
        .min_by(|a, b| a.1.total_cmp(&b.1))
}

fn paint_sda(painter: &egui::Painter, mapping: &PanoMapping, q: &QueryGeometry) {
    for k in mapping.copies() {
        let offset = k as f32 * mapping.size.x;
        let at = |(u, v): (f32, f32)| mapping.to_screen(u + offset, v);
        let s = at(q.s_pano_uv);
        let s_prime = at(q.s_prime_pano_uv);
        // Don't draw the S -> S' segment across the seam.
        if (q.s_pano_uv.0 - q.s_prime_pano_uv.0).abs() < mapping.size.x / 2.0 {
            painter.arrow(s, s_prime - s, Stroke::new(2.0, Color32::WHITE));
        }
        painter.circle_stroke(s, 6.0, Stroke::new(2.0, Color32::WHITE));
        painter.circle_filled(s_prime, 3.0, Color32::WHITE);
        for sample in &q.samples {
            painter.circle(
                at(sample.pano_uv),
                sample_radius(sample.weight),
                head_colour(sample.head).gamma_multiply(0.75),
                Stroke::new(1.0, Color32::BLACK),
            );
        }
    }
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use crate::view_frame::ViewFrame;
    use glam::{DQuat, DVec3, Vec3};
    use humanoidpano::{Isometry3, LidarPoint, LidarScan};
    use recording::frames::{Frame, Panorama};
    use recording::image_decode::Rgb8Image;
    use recording::msgs::Header;

    pub(crate) fn frame_with(points: &[[f32; 3]], pano_from_lidar: Option<Isometry3>) -> ViewFrame {
        let (w, h) = (64u32, 32u32);
        let pano = Panorama::Raw(Rgb8Image { width: w, height: h, data: vec![100; (w * h * 3) as usize] });
        let points = points
            .iter()
            .enumerate()
            .map(|(k, p)| LidarPoint {
                position: Vec3::from_array(*p),
                intensity: k as f32 * 10.0,
                time_offset_ns: 0,
            })
            .collect();
        let frame = Frame {
            scan: Some(LidarScan { stamp_ns: 5, frame_id: "livox_frame".into(), points }),
            pano_from_lidar,
            ..Frame::new(0, 5, Header { stamp_ns: 5, frame_id: "pano".into() }, pano)
        };
        ViewFrame::decode(frame, 4096)
    }

    #[test]
    fn projects_points_with_range_limits_and_colours() {
        let frame =
            frame_with(&[[2.0, 0.0, 0.0], [0.0, 5.0, 0.0], [50.0, 0.0, 0.0]], Some(Isometry3::IDENTITY));
        let settings = PanoramaSettings { occlusion: false, ..Default::default() };
        let d = prepare(&frame, &settings);
        assert_eq!(d.scan_points, 3);
        assert_eq!(d.outside_range, 1, "50 m is beyond max_range_m = 20");
        assert_eq!(d.points.len(), 2);
        // +x is the centre column; +y (left) is a quarter turn left of it.
        assert!((d.points[0].u - 32.0).abs() < 1e-3 && (d.points[0].v - 16.0).abs() < 1e-3);
        assert!((d.points[1].u - 16.0).abs() < 1e-3);
        assert_eq!(d.points[0].range_m, 2.0);
        assert_ne!(d.points[0].color, d.points[1].color, "different ranges, different colours");
        assert!(d.sda.note.is_some(), "a frame without a trace says so");
        assert!(d.points_note.is_none());
    }

    #[test]
    fn deskew_setting_picks_the_deskewed_or_the_recorded_points() {
        // Recorded 2 m ahead; de-skewed (as if the robot had moved) 3 m to the left.
        let mut frame = frame_with(&[[2.0, 0.0, 0.0]], Some(Isometry3::IDENTITY));
        let moved = LidarPoint { position: Vec3::new(0.0, 3.0, 0.0), intensity: 0.0, time_offset_ns: 0 };
        frame.deskewed_points = Some(std::sync::Arc::new(vec![moved]));
        let on = prepare(&frame, &PanoramaSettings::default());
        assert!(PanoramaSettings::default().deskew, "on by default");
        assert!(on.deskew_available && on.deskewed);
        assert_eq!((on.points[0].u, on.points[0].range_m, on.points[0].scan_index), (16.0, 3.0, 0));
        let off = prepare(&frame, &PanoramaSettings { deskew: false, ..Default::default() });
        assert!(off.deskew_available && !off.deskewed);
        assert_eq!((off.points[0].u, off.points[0].range_m), (32.0, 2.0));

        // Without odometry (or with a de-skewed scan that does not match the recorded one): as recorded.
        for deskewed_points in [None, Some(std::sync::Arc::new(Vec::new()))] {
            frame.deskewed_points = deskewed_points;
            let d = prepare(&frame, &PanoramaSettings::default());
            assert!(!d.deskew_available && !d.deskewed);
            assert_eq!(d.points[0].range_m, 2.0);
        }
    }

    #[test]
    fn occlusion_hides_points_behind_nearer_ones() {
        let frame =
            frame_with(&[[2.0, 0.0, 0.0], [6.0, 0.0, 0.0], [0.0, 4.0, 0.0]], Some(Isometry3::IDENTITY));
        let on = prepare(&frame, &PanoramaSettings::default());
        assert_eq!(on.occluded, 1);
        assert_eq!(on.points.iter().map(|p| p.scan_index).collect::<Vec<_>>(), [0, 2]);
        let off = prepare(&frame, &PanoramaSettings { occlusion: false, ..Default::default() });
        assert_eq!(off.points.len(), 3);
    }

    #[test]
    fn extrinsic_moves_points_and_missing_parts_are_explained() {
        let yaw = Isometry3::new(DQuat::from_rotation_z(std::f64::consts::FRAC_PI_2), DVec3::ZERO);
        let d = prepare(&frame_with(&[[3.0, 0.0, 0.0]], Some(yaw)), &PanoramaSettings::default());
        assert!((d.points[0].u - 16.0).abs() < 1e-3, "a +90 deg yaw puts +x of the LiDAR on the left");
        let none = prepare(&frame_with(&[[3.0, 0.0, 0.0]], None), &PanoramaSettings::default());
        assert!(none.points.is_empty() && none.points_note.as_deref().unwrap().contains("pano_from_lidar"));
        let bad = PanoramaSettings { min_range_m: 5.0, max_range_m: 1.0, ..Default::default() };
        let err = prepare(&frame_with(&[[3.0, 0.0, 0.0]], Some(Isometry3::IDENTITY)), &bad);
        assert!(err.points_note.as_deref().unwrap().contains("projection"));
    }

    #[test]
    fn intensity_colouring_uses_the_percentiles_or_the_scan_span() {
        let frame =
            frame_with(&[[2.0, 0.0, 0.0], [0.0, 2.0, 0.0], [0.0, -2.0, 0.0]], Some(Isometry3::IDENTITY));
        let span = PanoramaSettings { color_by: ColorBy::Intensity, auto_range: false, ..Default::default() };
        let d = prepare(&frame, &span);
        assert_eq!((d.color_range, d.color_scale), ((0.0, 20.0), ScaleSource::Span));
        // Intensities 0, 10, 20: the 2nd and 98th percentiles sit 0.04 of the way into each end gap.
        let d = prepare(&frame, &PanoramaSettings { color_by: ColorBy::Intensity, ..Default::default() });
        assert_eq!(d.color_scale, ScaleSource::Percentiles);
        assert_close(d.color_range, (0.4, 19.6));
    }

    /// Points on the horizon `range_m` away, each at its own azimuth (no two share a pixel).
    pub(crate) fn ring_at(ranges_m: &[f32]) -> ViewFrame {
        let points: Vec<[f32; 3]> = ranges_m
            .iter()
            .enumerate()
            .map(|(k, &r)| {
                let a = std::f32::consts::TAU * k as f32 / ranges_m.len() as f32;
                [r * a.cos(), r * a.sin(), 0.0]
            })
            .collect();
        frame_with(&points, Some(Isometry3::IDENTITY))
    }

    fn assert_close(got: (f32, f32), want: (f32, f32)) {
        assert!((got.0 - want.0).abs() < 1e-5 && (got.1 - want.1).abs() < 1e-5, "{got:?} != {want:?}");
    }

    #[test]
    fn auto_range_spans_an_indoor_scan_by_default() {
        // An indoor scan: 1 to 5 m. The fixed 0.1-20 m scale paints all of it in the blue fifth of turbo.
        let ranges = [1.0, 2.0, 3.0, 4.0, 5.0];
        let frame = ring_at(&ranges);
        let settings = PanoramaSettings { occlusion: false, ..Default::default() };
        assert!(settings.auto_range, "auto is the default");
        let d = prepare(&frame, &settings);
        assert_eq!(d.color_scale, ScaleSource::Percentiles);
        // Positions 0.08 and 3.92 of the five sorted ranges.
        assert_close(d.color_range, (1.08, 4.92));
        let colours: Vec<Color32> = d.points.iter().map(|p| p.color).collect();
        let alpha = settings.opacity;
        assert_eq!(
            colours[0],
            turbo_range(0.0, 0.0, 1.0).gamma_multiply(alpha),
            "below the 2nd: the low end"
        );
        assert_eq!(
            colours[4],
            turbo_range(1.0, 0.0, 1.0).gamma_multiply(alpha),
            "above the 98th: the high end"
        );
        assert_eq!(colours[2], turbo_range(3.0, 1.08, 4.92).gamma_multiply(alpha));
        // Auto off: the range limits are the scale again.
        let fixed = prepare(&frame, &PanoramaSettings { auto_range: false, ..settings });
        assert_eq!((fixed.color_range, fixed.color_scale), ((0.1, 20.0), ScaleSource::RangeLimits));
        assert_eq!(fixed.points[4].color, turbo_range(5.0, 0.1, 20.0).gamma_multiply(alpha));
    }

    #[test]
    fn auto_range_counts_only_the_drawn_points_and_the_limits_still_filter() {
        // 50 m is beyond max_range_m and 0.05 m under min_range_m: not drawn, not in the scale.
        let frame = ring_at(&[2.0, 50.0, 3.0, 0.05]);
        let settings = PanoramaSettings { occlusion: false, ..Default::default() };
        let d = prepare(&frame, &settings);
        assert_eq!((d.points.len(), d.outside_range), (2, 2));
        assert_close(d.color_range, (2.02, 2.98));
        // Tighter manual limits drop the 3 m point: one point left, a zero-width scale at its range.
        let d = prepare(&frame, &PanoramaSettings { max_range_m: 2.5, ..settings.clone() });
        assert_eq!(d.points.len(), 1);
        assert_eq!((d.color_range, d.color_scale), ((2.0, 2.0), ScaleSource::Percentiles));
        // Occluded points are not drawn and do not count: the 6 m point hides behind the 2 m one.
        let hidden =
            frame_with(&[[2.0, 0.0, 0.0], [6.0, 0.0, 0.0], [0.0, 4.0, 0.0]], Some(Isometry3::IDENTITY));
        let d = prepare(&hidden, &PanoramaSettings::default());
        assert_eq!(d.occluded, 1);
        assert_close(d.color_range, (2.04, 3.96));
        // Nothing drawn: the limits are reported, and the note says why.
        let none = prepare(&ring_at(&[50.0]), &settings);
        assert_eq!((none.color_range, none.color_scale), ((0.1, 20.0), ScaleSource::RangeLimits));
        assert!(none.points_note.is_some());
    }
}
