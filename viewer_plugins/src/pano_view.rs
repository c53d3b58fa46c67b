//! The equirectangular image widget the panorama and calibration views share: zoom / pan state, the
//! pano-pixel <-> screen mapping across the wrapping seam, the tiled image and point squares. No data.

use egui::{Color32, ColorImage, Id, Painter, Pos2, Rect, Response, TextureHandle, Ui, Vec2, pos2, vec2};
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
        let half = self.rect.size() / self.scale / 2.0;
        let visible = Rect::from_min_max(
            pos2(self.centre_px.x - half.x, (self.centre_px.y - half.y).max(0.0)),
            pos2(self.centre_px.x + half.x, (self.centre_px.y + half.y).min(self.size.y)),
        );
        crate::texture::PanoNeed {
            fit_px: px(fit),
            shown_px: px(self.scale.max(fit)),
            visible: Some(visible),
        }
    }

    /// The parts of the rect above and below the image (the copies tile it across): the backdrop is painted
    /// there only, since a software renderer shades every layer of every pixel.
    pub fn bars(&self) -> impl Iterator<Item = Rect> {
        let top = self.to_screen(0.0, 0.0).y;
        let bottom = self.to_screen(0.0, self.size.y).y;
        let r = self.rect;
        [
            Rect::from_min_max(r.min, pos2(r.max.x, top.min(r.max.y))),
            Rect::from_min_max(pos2(r.min.x, bottom.max(r.min.y)), r.max),
        ]
        .into_iter()
        .filter(|bar| bar.is_positive())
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
/// the sharper `detail` rectangle (recorded-panorama px) over it, and notes how many physical pixels wide
/// the view shows the panorama and which part (the app decodes at that size, and that part sharper).
pub fn paint_image(
    painter: &Painter,
    mapping: &PanoMapping,
    texture: Option<&TextureHandle>,
    detail: Option<&(TextureHandle, Rect)>,
) {
    crate::texture::note_pano_need(painter.ctx(), mapping.need(painter.ctx().pixels_per_point()));
    for bar in mapping.bars() {
        painter.rect_filled(bar, 0.0, Color32::from_gray(20));
    }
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
        if let Some((texture, rect)) = detail {
            let screen = Rect::from_two_pos(
                mapping.to_screen(offset + rect.min.x, rect.min.y),
                mapping.to_screen(offset + rect.max.x, rect.max.y),
            );
            let uv = Rect::from_min_max(pos2(0.0, 0.0), pos2(1.0, 1.0));
            painter.image(texture.id(), screen, uv, Color32::WHITE);
        }
    }
}

/// Paints a square of side `size` (screen points) at each (u, v, colour) in pano pixels, in every wrap copy:
/// drawn on the CPU into one texture of the painter's clip in physical pixels ([`splat_squares`]), cut to the
/// part they paint ([`painted_part`]) and shown as one quad, remade only when the points, the view or the
/// size change (`id` keeps it between UI passes).
/// Twenty thousand squares as a mesh cost a software renderer (llvmpipe, lavapipe) several milliseconds of
/// vertex work every pass; the texture costs a copy when it changes.
pub fn paint_squares(
    painter: &Painter,
    mapping: &PanoMapping,
    id: Id,
    points: impl Iterator<Item = (f32, f32, Color32)> + Clone,
    size: f32,
) {
    let ctx = painter.ctx();
    let ppp = ctx.pixels_per_point();
    let clip = painter.clip_rect().intersect(mapping.rect);
    if !clip.is_positive() {
        return;
    }
    let grid = PixelGrid::covering(clip, ppp);
    let mut key = Mix::default();
    for value in [grid.x0 as f32, grid.y0 as f32, grid.w as f32, grid.h as f32, ppp, size, mapping.scale] {
        key.add(value.to_bits());
    }
    key.add(mapping.to_screen(0.0, 0.0).x.to_bits());
    key.add(mapping.to_screen(0.0, 0.0).y.to_bits());
    for (u, v, colour) in points.clone() {
        key.add(u.to_bits());
        key.add(v.to_bits());
        key.add(u32::from_le_bytes(colour.to_array()));
    }
    let key = key.finish();
    let shown = crate::texture::keyed_texture(ctx, id, &format!("squares {id:?}"), key, || {
        let image = splat_squares(mapping, grid, points, size, ppp);
        painted_part(&image, grid).map(|(part, at)| (part, at.rect(ppp)))
    });
    if let Some((texture, rect)) = shown {
        painter.image(texture.id(), rect, Rect::from_min_max(pos2(0.0, 0.0), pos2(1.0, 1.0)), Color32::WHITE);
    }
}

/// The part of `image` (drawn over `grid`) that is not transparent, cut out, and the pixels it covers; `None`
/// when all of it is. What the renderer is handed: a software renderer shades every pixel of a quad, and the
/// points of a scan fill only a band of the panorama.
pub fn painted_part(image: &ColorImage, grid: PixelGrid) -> Option<(ColorImage, PixelGrid)> {
    let [w, h] = image.size;
    let painted = |x: usize, y: usize| image.pixels[y * w + x] != Color32::TRANSPARENT;
    let rows: Vec<usize> = (0..h).filter(|&y| (0..w).any(|x| painted(x, y))).collect();
    let (&y0, &y1) = (rows.first()?, rows.last()?);
    let x0 = (0..w).find(|&x| (y0..=y1).any(|y| painted(x, y)))?;
    let x1 = (0..w).rev().find(|&x| (y0..=y1).any(|y| painted(x, y)))?;
    let (pw, ph) = (x1 - x0 + 1, y1 - y0 + 1);
    let pixels = (y0..=y1).flat_map(|y| image.pixels[y * w + x0..=y * w + x1].iter().copied()).collect();
    let at = PixelGrid { x0: grid.x0 + x0 as i32, y0: grid.y0 + y0 as i32, w: pw, h: ph };
    Some((ColorImage::new([pw, ph], pixels), at))
}

/// Whole physical pixels covering a screen rect: the first pixel's column and row and the size.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct PixelGrid {
    pub x0: i32,
    pub y0: i32,
    pub w: usize,
    pub h: usize,
}

impl PixelGrid {
    /// The pixels `rect` (screen points) touches at `ppp` physical pixels per point.
    pub fn covering(rect: Rect, ppp: f32) -> Self {
        let x0 = (rect.min.x * ppp).floor();
        let y0 = (rect.min.y * ppp).floor();
        let w = ((rect.max.x * ppp).ceil() - x0).clamp(1.0, 16384.0);
        let h = ((rect.max.y * ppp).ceil() - y0).clamp(1.0, 16384.0);
        Self { x0: x0 as i32, y0: y0 as i32, w: w as usize, h: h as usize }
    }

    /// The grid's extent in screen points.
    pub fn rect(&self, ppp: f32) -> Rect {
        Rect::from_min_max(
            pos2(self.x0 as f32 / ppp, self.y0 as f32 / ppp),
            pos2((self.x0 + self.w as i32) as f32 / ppp, (self.y0 + self.h as i32) as f32 / ppp),
        )
    }
}

/// The squares drawn into a transparent image over `grid`: each covers the pixels whose centres lie in
/// [c - side / 2, c + side / 2) (side = `size` points), blended in order with premultiplied "over", as the
/// renderer blends a mesh.
pub fn splat_squares(
    mapping: &PanoMapping,
    grid: PixelGrid,
    points: impl Iterator<Item = (f32, f32, Color32)> + Clone,
    size: f32,
    ppp: f32,
) -> ColorImage {
    let mut pixels = vec![Color32::TRANSPARENT; grid.w * grid.h];
    let half = size.max(0.0) * ppp / 2.0;
    // The pixels with centre in [a, b): from ceil(a - 0.5) to ceil(b - 0.5) - 1, cut to [0, n).
    let span = |a: f32, b: f32, n: usize| {
        let first = (a - 0.5).ceil().clamp(0.0, n as f32) as usize;
        let end = (b - 0.5).ceil().clamp(0.0, n as f32) as usize;
        first..end
    };
    for k in mapping.copies() {
        let offset = k as f32 * mapping.size.x;
        for (u, v, colour) in points.clone() {
            let c = mapping.to_screen(u + offset, v);
            let (cx, cy) = (c.x * ppp - grid.x0 as f32, c.y * ppp - grid.y0 as f32);
            if !(cx.is_finite() && cy.is_finite()) {
                continue;
            }
            let keep = 255 - u16::from(colour.a());
            for row in span(cy - half, cy + half, grid.h) {
                for dst in &mut pixels[row * grid.w..][span(cx - half, cx + half, grid.w)] {
                    let under = |d: u8| ((u16::from(d) * keep + 127) / 255) as u8;
                    let [r, g, b, a] = dst.to_array();
                    *dst = Color32::from_rgba_premultiplied(
                        colour.r().saturating_add(under(r)),
                        colour.g().saturating_add(under(g)),
                        colour.b().saturating_add(under(b)),
                        colour.a().saturating_add(under(a)),
                    );
                }
            }
        }
    }
    ColorImage::new([grid.w, grid.h], pixels)
}

/// A quick 64-bit mix of 32-bit words (what a layer shows, to tell when it changed).
#[derive(Default)]
struct Mix(u64);

impl Mix {
    fn add(&mut self, word: u32) {
        self.0 = (self.0.rotate_left(5) ^ u64::from(word)).wrapping_mul(0x517c_c1b7_2722_0a95);
    }

    fn finish(&self) -> u64 {
        self.0 ^ (self.0 >> 29)
    }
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
    fn the_painted_part_is_the_smallest_box_holding_every_painted_pixel() {
        let grid = PixelGrid { x0: 10, y0: 20, w: 6, h: 5 };
        let mut pixels = vec![Color32::TRANSPARENT; 30];
        let red = Color32::from_rgb(255, 0, 0);
        let faint = Color32::from_rgba_premultiplied(0, 0, 1, 1);
        pixels[6 + 1] = red; // (1, 1)
        pixels[3 * 6 + 4] = faint; // (4, 3)
        let (part, at) = painted_part(&ColorImage::new([6, 5], pixels), grid).unwrap();
        assert_eq!(at, PixelGrid { x0: 11, y0: 21, w: 4, h: 3 });
        assert_eq!(part.size, [4, 3]);
        assert_eq!((part.pixels[0], part.pixels[2 * 4 + 3]), (red, faint));
        assert_eq!(part.pixels.iter().filter(|&&p| p != Color32::TRANSPARENT).count(), 2);
        assert!(painted_part(&ColorImage::new([6, 5], vec![Color32::TRANSPARENT; 30]), grid).is_none());
    }

    #[test]
    fn backdrop_bars_are_the_rect_outside_the_image() {
        // A 2:1 panorama in a 200 x 200 rect: fitted to the width, 100 tall, centred: bars of 50 above and below.
        let rect = Rect::from_min_size(pos2(0.0, 0.0), vec2(200.0, 200.0));
        let fitted = PanoMapping::new(rect, [400, 200], &PanoView::default());
        let bars: Vec<Rect> = fitted.bars().collect();
        assert_eq!(
            bars,
            [
                Rect::from_min_max(pos2(0.0, 0.0), pos2(200.0, 50.0)),
                Rect::from_min_max(pos2(0.0, 150.0), pos2(200.0, 200.0))
            ]
        );
        // Zoomed in, or in a rect wider than the image (the copies tile across): the image covers it all.
        let zoomed = PanoMapping::new(rect, [400, 200], &PanoView { zoom: 4.0, centre: [0.5, 0.5] });
        assert_eq!(zoomed.bars().count(), 0);
        let wide = Rect::from_min_size(pos2(0.0, 0.0), vec2(600.0, 100.0));
        assert_eq!(PanoMapping::new(wide, [400, 200], &PanoView::default()).bars().count(), 0);
    }

    #[test]
    fn squares_cover_the_pixels_whose_centres_they_hold_and_blend_over() {
        // A 100 x 50 panorama fitted to a 100 x 50 point rect: pano pixel (u, v) is screen point (u, v).
        let rect = Rect::from_min_size(pos2(0.0, 0.0), vec2(100.0, 50.0));
        let mapping = PanoMapping::new(rect, [100, 50], &PanoView::default());
        let grid = PixelGrid::covering(rect, 1.0);
        assert_eq!(grid, PixelGrid { x0: 0, y0: 0, w: 100, h: 50 });
        let red = Color32::from_rgb(255, 0, 0);
        let blue_half = Color32::from_rgba_premultiplied(0, 0, 128, 128);
        let points = [(10.5, 20.5, red), (10.5, 20.5, blue_half), (99.9, 49.9, red)];
        let image = splat_squares(&mapping, grid, points.into_iter(), 3.0, 1.0);
        let at = |x: usize, y: usize| image.pixels[y * 100 + x];
        // Side 3 about (10.5, 20.5): the pixels with centres in [9, 12) x [19, 22).
        for y in 19..22 {
            for x in 9..12 {
                assert_eq!(at(x, y), Color32::from_rgba_premultiplied(127, 0, 128, 255), "({x}, {y})");
            }
        }
        for (x, y) in [(8, 20), (12, 20), (10, 18), (10, 22), (50, 25)] {
            assert_eq!(at(x, y), Color32::TRANSPARENT, "({x}, {y}) is outside every square");
        }
        // A square over the corner is cut to the image; the wrap copy one width right lands outside.
        assert_eq!(at(99, 49), red);
        assert_eq!(at(98, 48), red);
        assert_eq!(at(97, 49), Color32::TRANSPARENT);
        // Fractional rects take every pixel they touch, at 2 physical pixels per point too.
        let grid = PixelGrid::covering(Rect::from_min_max(pos2(0.3, 1.6), pos2(10.2, 5.0)), 2.0);
        assert_eq!(grid, PixelGrid { x0: 0, y0: 3, w: 21, h: 7 });
        assert_eq!(grid.rect(2.0), Rect::from_min_max(pos2(0.0, 1.5), pos2(10.5, 5.0)));
    }

    #[test]
    fn the_need_is_the_whole_width_in_physical_pixels() {
        // An 800 x 500 point panel on a 5760 x 2880 panorama: fitted by width, 800 points = 1600 px at 2x.
        let rect = Rect::from_min_size(pos2(0.0, 0.0), vec2(800.0, 500.0));
        let fitted = PanoMapping::new(rect, [5760, 2880], &PanoView::default());
        let near = |a: Option<Rect>, b: Rect| {
            a.is_some_and(|a| (a.min - b.min).length() + (a.max - b.max).length() < 0.01)
        };
        let need = fitted.need(2.0);
        assert_eq!((need.fit_px, need.shown_px), (1600, 1600));
        assert!(near(need.visible, Rect::from_min_max(pos2(0.0, 0.0), pos2(5760.0, 2880.0))), "{need:?}");
        // Zoomed 4x: the visible part (a quarter of each side, about the centre) is shown at 4x the fitted
        // size; a tall panel fits by height.
        let zoomed = PanoMapping::new(rect, [5760, 2880], &PanoView { zoom: 4.0, centre: [0.5, 0.5] });
        let need = zoomed.need(1.0);
        assert_eq!((need.fit_px, need.shown_px), (800, 3200));
        assert!(
            near(need.visible, Rect::from_min_max(pos2(2160.0, 990.0), pos2(3600.0, 1890.0))),
            "{need:?}"
        );
        let tall = Rect::from_min_size(pos2(0.0, 0.0), vec2(800.0, 200.0));
        assert_eq!(PanoMapping::new(tall, [5760, 2880], &PanoView::default()).need(1.0).fit_px, 400);
    }
}
