//! Sphere view: the panorama on the unit sphere (orbit camera, latitude/longitude grid) with, for the
//! selected BEV cell, S, the SGC offset to S' and the SDA samples per head; optionally every query's offset.
//! Paints on the CPU-projected egui mesh; must not decode or read anything.

use egui::{Color32, Mesh, Pos2, Sense, Stroke, Ui, epaint::Vertex, pos2, vec2};
use glam::DVec3;
use serde::{Deserialize, Serialize};

use crate::context::ViewerContext;
use crate::sda::{ShownQueries, head_colour, sample_radius, shown_queries};
use crate::view_frame::ViewFrame;
use crate::{ViewerPlugin, serde_settings};

/// How a sample's attention weight is shown.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub enum WeightStyle {
    #[default]
    Size,
    Shade,
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct SphereSettings {
    /// Camera azimuth and elevation around the sphere, degrees (UI units).
    pub yaw_deg: f32,
    pub pitch_deg: f32,
    pub zoom: f32,
    pub show_grid: bool,
    pub grid_step_deg: f32,
    pub show_sda: bool,
    pub weight_style: WeightStyle,
    /// Per-head visibility (heads beyond the list are shown).
    pub heads_shown: Vec<bool>,
    /// Draw every traced query's S -> S' offset as a field.
    pub show_field: bool,
    pub sda_layer: Option<u32>,
    /// Sphere tessellation: longitude segments (latitude uses half).
    pub segments: u32,
}

impl Default for SphereSettings {
    fn default() -> Self {
        Self {
            yaw_deg: 0.0,
            pitch_deg: 20.0,
            zoom: 1.0,
            show_grid: true,
            grid_step_deg: 30.0,
            show_sda: true,
            weight_style: WeightStyle::Size,
            heads_shown: Vec::new(),
            show_field: false,
            sda_layer: None,
            segments: 72,
        }
    }
}

/// The textured sphere: unit directions with texture coordinates, and triangles.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct SphereMesh {
    pub directions: Vec<DVec3>,
    /// Texture coordinates in [0, 1]^2 (the equirectangular convention).
    pub uvs: Vec<[f32; 2]>,
    pub triangles: Vec<[u32; 3]>,
}

/// What [`prepare`] produces.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct SphereDrawables {
    pub mesh: SphereMesh,
    /// Latitude and longitude circles, as polylines of unit directions.
    pub grid: Vec<Vec<DVec3>>,
    /// The traced queries of the shown layer, or why there are none.
    pub sda: ShownQueries,
}

/// A UV sphere of `segments` longitudes (>= 8) whose texture coordinates follow `conventions.md`:
/// u = 0.5 - phi / 2 pi, v = 0.5 - lat / pi. The seam column is duplicated so that u runs 0..1.
pub fn sphere_mesh(segments: u32) -> SphereMesh {
    let cols = segments.clamp(8, 512);
    let rows = cols / 2;
    let mut mesh = SphereMesh::default();
    for r in 0..=rows {
        let v = r as f64 / rows as f64;
        let lat = std::f64::consts::PI * (0.5 - v);
        for c in 0..=cols {
            let u = c as f64 / cols as f64;
            let phi = std::f64::consts::TAU * (0.5 - u);
            mesh.directions.push(DVec3::new(lat.cos() * phi.cos(), lat.cos() * phi.sin(), lat.sin()));
            mesh.uvs.push([u as f32, v as f32]);
        }
    }
    let at = |r: u32, c: u32| r * (cols + 1) + c;
    for r in 0..rows {
        for c in 0..cols {
            mesh.triangles.push([at(r, c), at(r + 1, c), at(r, c + 1)]);
            mesh.triangles.push([at(r, c + 1), at(r + 1, c), at(r + 1, c + 1)]);
        }
    }
    mesh
}

/// The latitude/longitude grid every `step_deg` degrees.
pub fn grid_lines(step_deg: f32) -> Vec<Vec<DVec3>> {
    let step = (step_deg as f64).clamp(5.0, 90.0).to_radians();
    let dir = |phi: f64, lat: f64| DVec3::new(lat.cos() * phi.cos(), lat.cos() * phi.sin(), lat.sin());
    let n = 96;
    let mut lines = Vec::new();
    let mut lat = -std::f64::consts::FRAC_PI_2 + step;
    while lat < std::f64::consts::FRAC_PI_2 - 1e-9 {
        lines.push((0..=n).map(|k| dir(std::f64::consts::TAU * k as f64 / n as f64, lat)).collect());
        lat += step;
    }
    let mut phi = 0.0;
    while phi < std::f64::consts::TAU - 1e-9 {
        lines.push(
            (0..=n / 2)
                .map(|k| {
                    dir(phi, -std::f64::consts::FRAC_PI_2 + std::f64::consts::PI * k as f64 / (n / 2) as f64)
                })
                .collect(),
        );
        phi += step;
    }
    lines
}

/// Sphere, grid and the shown layer's traced queries (pure).
pub fn prepare(frame: &ViewFrame, settings: &SphereSettings) -> SphereDrawables {
    let mut out = SphereDrawables {
        mesh: sphere_mesh(settings.segments),
        grid: grid_lines(settings.grid_step_deg),
        ..Default::default()
    };
    out.sda = shown_queries(frame.frame.sda.as_ref(), settings.sda_layer, frame.pano_size);
    out
}

/// Orthographic orbit camera: screen position and depth (> 0 faces the camera) of a direction.
#[derive(Clone, Copy, Debug)]
struct Camera {
    towards_camera: DVec3,
    right: DVec3,
    up: DVec3,
    centre: Pos2,
    radius: f32,
}

impl Camera {
    fn new(settings: &SphereSettings, centre: Pos2, radius: f32) -> Self {
        let (yaw, pitch) = ((settings.yaw_deg as f64).to_radians(), (settings.pitch_deg as f64).to_radians());
        let towards_camera = DVec3::new(pitch.cos() * yaw.cos(), pitch.cos() * yaw.sin(), pitch.sin());
        let forward = -towards_camera;
        let right = forward.cross(DVec3::Z).normalize_or(DVec3::Y);
        let up = right.cross(forward);
        Self { towards_camera, right, up, centre, radius }
    }

    fn project(&self, d: DVec3) -> (Pos2, f64) {
        let x = d.dot(self.right) as f32;
        let y = d.dot(self.up) as f32;
        (self.centre + vec2(x, -y) * self.radius, d.dot(self.towards_camera))
    }
}

#[derive(Debug, Default, Serialize, Deserialize)]
#[serde(default)]
pub struct SpherePlugin {
    pub settings: SphereSettings,
    #[serde(skip)]
    cache: Option<(u64, SphereSettings, SphereDrawables)>,
}

impl SpherePlugin {
    fn drawables(&mut self, frame: &ViewFrame) -> &SphereDrawables {
        // Camera moves do not change the drawables: compare the settings without them.
        let key = SphereSettings { yaw_deg: 0.0, pitch_deg: 0.0, zoom: 1.0, ..self.settings.clone() };
        let stale = !matches!(&self.cache, Some((stamp, s, _)) if *stamp == frame.revision() && *s == key);
        if stale {
            self.cache = Some((frame.revision(), key, prepare(frame, &self.settings)));
        }
        &self.cache.as_ref().expect("filled above").2
    }
}

impl ViewerPlugin for SpherePlugin {
    fn id(&self) -> &'static str {
        "sphere"
    }

    fn name(&self) -> &'static str {
        "Sphere"
    }

    serde_settings!();

    fn ui(&mut self, ui: &mut Ui, ctx: &mut ViewerContext<'_>) {
        let Some(frame) = ctx.frame else {
            ui.label("no frame loaded");
            return;
        };
        let texture = ctx.textures.pano(ui.ctx(), frame);
        // The sphere shows about half the panorama's width across the view.
        let px = (2.0 * ui.available_width() * ui.ctx().pixels_per_point()).ceil() as u32;
        crate::texture::note_pano_need(
            ui.ctx(),
            crate::texture::PanoNeed { fit_px: px, shown_px: px, visible: None },
        );
        let heads = self.drawables(frame).sda.num_heads as usize;
        let s = &mut self.settings;
        if s.heads_shown.len() < heads {
            s.heads_shown.resize(heads, true);
        }
        ui.horizontal_wrapped(|ui| {
            ui.checkbox(&mut s.show_grid, "grid");
            ui.checkbox(&mut s.show_sda, "SDA");
            ui.checkbox(&mut s.show_field, "all offsets");
            egui::ComboBox::new("sphere_weight", "weight")
                .selected_text(match s.weight_style {
                    WeightStyle::Size => "size",
                    WeightStyle::Shade => "shade",
                })
                .show_ui(ui, |ui| {
                    ui.selectable_value(&mut s.weight_style, WeightStyle::Size, "weight: size");
                    ui.selectable_value(&mut s.weight_style, WeightStyle::Shade, "weight: shade");
                });
            for (h, shown) in s.heads_shown.iter_mut().take(heads).enumerate() {
                ui.checkbox(shown, egui::RichText::new(format!("head {h}")).color(head_colour(h)));
            }
        });
        let settings = self.settings.clone();
        let drawables = self.drawables(frame);
        let selected =
            ctx.selection.bev_cell.and_then(|cell| drawables.sda.queries.iter().find(|q| q.cell == cell));
        let status = match (&drawables.sda.note, ctx.selection.bev_cell, selected) {
            (Some(note), _, _) => note.clone(),
            (None, None, _) => "click a BEV cell to show its SDA sampling".into(),
            (None, Some(cell), None) => format!("cell {cell:?} is not traced in this frame"),
            (None, Some(cell), Some(q)) => {
                format!("cell {cell:?}, layer {}: {} samples", q.layer, q.samples.len())
            }
        };
        ui.label(status);
        let (rect, response) =
            ui.allocate_exact_size(ui.available_size().max(vec2(64.0, 64.0)), Sense::drag());
        let mut orbit = (settings.yaw_deg, settings.pitch_deg, settings.zoom);
        if response.dragged() {
            let d = response.drag_delta();
            orbit.0 = (orbit.0 - d.x * 0.4).rem_euclid(360.0);
            orbit.1 = (orbit.1 + d.y * 0.4).clamp(-89.0, 89.0);
        }
        if response.hovered() {
            let scroll = ui.input(|i| i.smooth_scroll_delta.y);
            orbit.2 = (orbit.2 * (scroll / 200.0).exp()).clamp(0.3, 8.0);
        }
        let radius = rect.width().min(rect.height()) * 0.45 * settings.zoom;
        let camera = Camera::new(&settings, rect.center(), radius);
        let painter = ui.painter_at(rect);
        painter.rect_filled(rect, 0.0, Color32::from_gray(16));
        // The textured front hemisphere.
        let mut mesh = match &texture {
            Some(t) => Mesh::with_texture(t.id()),
            None => Mesh::default(),
        };
        let projected: Vec<(Pos2, f64)> =
            drawables.mesh.directions.iter().map(|&d| camera.project(d)).collect();
        for (k, (pos, _)) in projected.iter().enumerate() {
            let [u, v] = drawables.mesh.uvs[k];
            let color = if texture.is_some() { Color32::WHITE } else { Color32::from_gray(60) };
            mesh.vertices.push(Vertex { pos: *pos, uv: pos2(u, v), color });
        }
        for tri in &drawables.mesh.triangles {
            if tri.iter().all(|&i| projected[i as usize].1 > -0.02) {
                mesh.indices.extend_from_slice(tri);
            }
        }
        painter.add(mesh);
        let polyline = |points: &[DVec3], stroke: Stroke| {
            for pair in points.windows(2) {
                let (a, da) = camera.project(pair[0]);
                let (b, db) = camera.project(pair[1]);
                if da > 0.0 && db > 0.0 {
                    painter.line_segment([a, b], stroke);
                }
            }
        };
        if settings.show_grid {
            for line in &drawables.grid {
                polyline(line, Stroke::new(1.0, Color32::from_white_alpha(70)));
            }
        }
        let arc = |a: DVec3, b: DVec3| -> Vec<DVec3> {
            (0..=12).map(|k| a.lerp(b, k as f64 / 12.0).normalize_or(a)).collect()
        };
        if settings.show_field {
            for q in &drawables.sda.queries {
                polyline(
                    &arc(q.s_direction, q.s_prime_direction),
                    Stroke::new(1.0, Color32::from_rgb(255, 255, 120)),
                );
            }
        }
        if settings.show_sda
            && let Some(q) = selected
        {
            polyline(&arc(q.s_direction, q.s_prime_direction), Stroke::new(2.5, Color32::WHITE));
            let (s, ds) = camera.project(q.s_direction);
            let (sp, dsp) = camera.project(q.s_prime_direction);
            let behind = |d: f64| if d > 0.0 { 1.0 } else { 0.3 };
            painter.circle_stroke(s, 6.0, Stroke::new(2.0, Color32::WHITE.gamma_multiply(behind(ds))));
            painter.circle_filled(sp, 3.5, Color32::WHITE.gamma_multiply(behind(dsp)));
            for sample in &q.samples {
                if !settings.heads_shown.get(sample.head).copied().unwrap_or(true) {
                    continue;
                }
                let (c, depth) = camera.project(sample.direction);
                let (radius, alpha) = match settings.weight_style {
                    WeightStyle::Size => (sample_radius(sample.weight), 0.85),
                    WeightStyle::Shade => (5.0, 0.15 + 0.85 * sample.weight.clamp(0.0, 1.0)),
                };
                let colour = head_colour(sample.head).gamma_multiply(alpha * behind(depth));
                painter.circle(
                    c,
                    radius,
                    colour,
                    Stroke::new(1.0, Color32::BLACK.gamma_multiply(behind(depth))),
                );
            }
        }
        let s = &mut self.settings;
        (s.yaw_deg, s.pitch_deg, s.zoom) = orbit;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn mesh_texture_coordinates_follow_the_convention() {
        let mesh = sphere_mesh(16);
        assert_eq!(mesh.directions.len(), 17 * 9);
        assert_eq!(mesh.triangles.len(), 16 * 8 * 2);
        let equirect = humanoidpano::Equirect::new(1000, 500);
        for (d, [u, v]) in mesh.directions.iter().zip(&mesh.uvs) {
            assert!((d.length() - 1.0).abs() < 1e-12);
            if u.abs() > 1e-6 && (u - 1.0).abs() > 1e-6 && v.abs() > 1e-6 && (v - 1.0).abs() > 1e-6 {
                let (pu, pv) = equirect.direction_to_pixel(*d);
                assert!((pu / 1000.0 - *u as f64).abs() < 1e-6, "{d:?}: {pu} vs {u}");
                assert!((pv / 500.0 - *v as f64).abs() < 1e-6);
            }
        }
        assert!(mesh.triangles.iter().flatten().all(|&i| (i as usize) < mesh.directions.len()));
    }

    #[test]
    fn grid_has_latitude_and_longitude_circles() {
        let lines = grid_lines(30.0);
        assert_eq!(lines.len(), 5 + 12);
        assert!(lines.iter().flatten().all(|d| (d.length() - 1.0).abs() < 1e-12));
    }

    #[test]
    fn camera_faces_the_front_of_the_sphere() {
        let settings = SphereSettings { pitch_deg: 0.0, ..Default::default() };
        let camera = Camera::new(&settings, pos2(0.0, 0.0), 100.0);
        let (centre, depth) = camera.project(DVec3::X);
        assert!(centre.distance(pos2(0.0, 0.0)) < 1e-3 && depth > 0.99);
        let (up, _) = camera.project(DVec3::Z);
        assert!(up.y < -99.0, "+z is up on screen");
        assert!(camera.project(-DVec3::X).1 < 0.0);
    }

    #[test]
    fn prepare_without_trace_explains() {
        let frame = crate::panorama::tests::frame_with(&[], None);
        let d = prepare(&frame, &SphereSettings::default());
        assert!(d.sda.queries.is_empty() && d.sda.note.is_some());
        assert!(!d.mesh.triangles.is_empty());
    }
}
