//! The equirectangular image widget the panorama and calibration views share: zoom / pan state, the
//! pano-pixel <-> screen mapping across the wrapping seam, the tiled image and point squares. No data.

use egui::{Color32, Mesh, Painter, Pos2, Rect, Response, TextureHandle, Ui, Vec2, pos2, vec2};
use serde::{Deserialize, Serialize};

/// The zoom / pan state, in recorded-panorama pixels (the centre column wraps).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct PanoView {
    pub zoom: f32,
    /// View centre as fractions of width and height.
    pub centre: [f32; 2],
}

impl Default for PanoView {
    fn default() -> Self {
        Self { zoom: 1.0, centre: [0.5, 0.5] }
    }
}

/// Screen mapping of one paint: pano pixel (u + k W, v) <-> screen.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PanoMapping {
    pub rect: Rect,
    pub size: Vec2,
    /// Screen points per pano pixel.
    pub scale: f32,
    pub centre_px: Vec2,
}

impl PanoMapping {
    pub fn new(rect: Rect, pano_size: [u32; 2], view: &PanoView) -> Self {
        let size = vec2(pano_size[0].max(1) as f32, pano_size[1].max(1) as f32);
        let fit = (rect.width() / size.x).min(rect.height() / size.y).max(1e-6);
        let scale = fit * view.zoom.max(1.0);
        let half_visible_v = rect.height() / scale / 2.0;
        // Rows clamp: keep the image covering the view vertically when it can.
        let cv = (view.centre[1] * size.y)
            .clamp(half_visible_v.min(size.y / 2.0), (size.y - half_visible_v).max(size.y / 2.0));
        Self { rect, size, scale, centre_px: vec2(view.centre[0] * size.x, cv) }
    }

    pub fn to_screen(&self, u: f32, v: f32) -> Pos2 {
        self.rect.center() + (vec2(u, v) - self.centre_px) * self.scale
    }

    /// Pano pixel (u wrapped into [0, W)) under a screen position.
    pub fn to_pano(&self, pos: Pos2) -> (f32, f32) {
        let p = self.centre_px + (pos - self.rect.center()) / self.scale;
        (p.x.rem_euclid(self.size.x), p.y)
    }

    /// The panorama's whole width in physical pixels at zoom 1 (fitted in the rect) and as shown.
    pub fn need(&self, pixels_per_point: f32) -> crate::texture::PanoNeed {
        let fit = (self.rect.width() / self.size.x).min(self.rect.height() / self.size.y).max(1e-6);
        let px =
            |scale: f32| (self.size.x * scale * pixels_per_point).round().clamp(1.0, u32::MAX as f32) as u32;
        crate::texture::PanoNeed { fit_px: px(fit), shown_px: px(self.scale.max(fit)) }
    }

    /// The copies k (u + k W) that intersect the view.
    pub fn copies(&self) -> std::ops::RangeInclusive<i32> {
        let half = self.rect.width() / self.scale / 2.0;
        let first = ((self.centre_px.x - half) / self.size.x).floor() as i32;
        let last = ((self.centre_px.x + half) / self.size.x).floor() as i32;
        first..=last
    }
}

/// Zoom about the cursor (scroll, pinch), drag to pan (columns wrap), double-click to reset, on the image of
/// `pano_size` pixels shown in `response`'s rect.
pub fn interact(ui: &Ui, response: &Response, pano_size: [u32; 2], view: &mut PanoView) {
    let rect = response.rect;
    if response.hovered() {
        let (scroll, zoom_delta) = ui.input(|i| (i.smooth_scroll_delta.y, i.zoom_delta()));
        let factor = zoom_delta * (scroll / 200.0).exp();
        if factor != 1.0
            && let Some(pointer) = response.hover_pos()
        {
            let before = PanoMapping::new(rect, pano_size, view);
            let anchor = before.centre_px + (pointer - rect.center()) / before.scale;
            view.zoom = (view.zoom * factor).clamp(1.0, 64.0);
            let after = PanoMapping::new(rect, pano_size, view);
            let centre = anchor - (pointer - rect.center()) / after.scale;
            view.centre = [centre.x / after.size.x, centre.y / after.size.y];
        }
    }
    if response.dragged() {
        let m = PanoMapping::new(rect, pano_size, view);
        let delta = response.drag_delta() / m.scale;
        view.centre[0] = (view.centre[0] - delta.x / m.size.x).rem_euclid(1.0);
        view.centre[1] = (view.centre[1] - delta.y / m.size.y).clamp(0.0, 1.0);
    }
    if response.double_clicked() {
        *view = PanoView::default();
    }
}

/// Paints the dark backdrop and the image once per wrap copy in view (a grey placeholder without a texture),
/// and notes how many physical pixels wide the view shows the panorama (the app decodes at that size).
pub fn paint_image(painter: &Painter, mapping: &PanoMapping, texture: Option<&TextureHandle>) {
    crate::texture::note_pano_need(painter.ctx(), mapping.need(painter.ctx().pixels_per_point()));
    painter.rect_filled(mapping.rect, 0.0, Color32::from_gray(20));
    for k in mapping.copies() {
        let offset = k as f32 * mapping.size.x;
        let image_rect = Rect::from_two_pos(
            mapping.to_screen(offset, 0.0),
            mapping.to_screen(offset + mapping.size.x, mapping.size.y),
        );
        match texture {
            Some(t) => {
                painter.image(
                    t.id(),
                    image_rect,
                    Rect::from_min_max(pos2(0.0, 0.0), pos2(1.0, 1.0)),
                    Color32::WHITE,
                );
            }
            None => {
                painter.rect_filled(image_rect, 0.0, Color32::from_gray(40));
            }
        }
    }
}

/// Paints a square of side `size` (screen points) at each (u, v, colour) in pano pixels, in every wrap copy,
/// as one mesh; squares outside the painter's clip are left out.
pub fn paint_squares(
    painter: &Painter,
    mapping: &PanoMapping,
    points: impl Iterator<Item = (f32, f32, Color32)> + Clone,
    size: f32,
) {
    let mut mesh = Mesh::default();
    let clip = painter.clip_rect().expand(size / 2.0);
    for k in mapping.copies() {
        let offset = k as f32 * mapping.size.x;
        for (u, v, color) in points.clone() {
            let c = mapping.to_screen(u + offset, v);
            if clip.contains(c) {
                mesh.add_colored_rect(Rect::from_center_size(c, Vec2::splat(size)), color);
            }
        }
    }
    painter.add(mesh);
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn mapping_wraps_columns_and_round_trips() {
        let rect = Rect::from_min_size(pos2(0.0, 0.0), vec2(200.0, 100.0));
        let view = PanoView { zoom: 2.0, centre: [0.0, 0.5] };
        let m = PanoMapping::new(rect, [400, 200], &view);
        assert_eq!(m.copies(), -1..=0, "centred on the seam, both sides show");
        let (u, v) = m.to_pano(pos2(150.0, 50.0));
        assert!((u - 50.0).abs() < 1e-3 && (v - 100.0).abs() < 1e-3);
        let (u, _) = m.to_pano(pos2(50.0, 50.0));
        assert!((u - 350.0).abs() < 1e-3, "left of the seam is the last columns");
        let back = m.to_screen(350.0 - 400.0, 100.0);
        assert!((back.x - 50.0).abs() < 1e-3);
    }

    #[test]
    fn the_need_is_the_whole_width_in_physical_pixels() {
        // An 800 x 500 point panel on a 5760 x 2880 panorama: fitted by width, 800 points = 1600 px at 2x.
        let rect = Rect::from_min_size(pos2(0.0, 0.0), vec2(800.0, 500.0));
        let fitted = PanoMapping::new(rect, [5760, 2880], &PanoView::default());
        assert_eq!(fitted.need(2.0), crate::texture::PanoNeed { fit_px: 1600, shown_px: 1600 });
        // Zoomed 4x: the visible part is shown at 4x the fitted size; a tall panel fits by height.
        let zoomed = PanoMapping::new(rect, [5760, 2880], &PanoView { zoom: 4.0, centre: [0.5, 0.5] });
        assert_eq!(zoomed.need(1.0), crate::texture::PanoNeed { fit_px: 800, shown_px: 3200 });
        let tall = Rect::from_min_size(pos2(0.0, 0.0), vec2(800.0, 200.0));
        assert_eq!(PanoMapping::new(tall, [5760, 2880], &PanoView::default()).need(1.0).fit_px, 400);
    }
}
