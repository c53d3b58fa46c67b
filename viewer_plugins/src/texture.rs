//! GPU textures of the current frame, uploaded once per frame and shared by the plugins.
//! Owns texture handles only; decoding and downscaling happen before (see `view_frame`).

use std::sync::Arc;

use egui::{ColorImage, Rect, TextureHandle, TextureOptions};

use crate::view_frame::{ViewFrame, rgb_to_texture};

/// Textures keyed by what they show (the panorama of one frame, a plugin's image of one frame).
#[derive(Default)]
pub struct TextureCache {
    entries: Vec<(String, u64, TextureHandle)>,
}

impl std::fmt::Debug for TextureCache {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("TextureCache").field("entries", &self.entries.len()).finish()
    }
}

impl TextureCache {
    /// The panorama texture of `frame` (uploaded on first use for this frame stamp and decoded width: a
    /// sharper decode of the same frame replaces it).
    pub fn pano(&mut self, ctx: &egui::Context, frame: &ViewFrame) -> Option<TextureHandle> {
        let image = frame.pano_image.as_ref()?;
        let version = frame.frame.stamp_ns ^ ((frame.texture_width() as u64) << 48);
        Some(self.get_or_upload(ctx, "pano", version, TextureOptions::LINEAR, || image.clone()))
    }

    /// The texture of `frame`'s sharper rectangle, with where it lies in recorded-panorama px.
    pub fn pano_detail(&mut self, ctx: &egui::Context, frame: &ViewFrame) -> Option<(TextureHandle, Rect)> {
        let detail = frame.detail.as_ref()?;
        let image = detail.image.clone();
        let handle = self.get_or_upload(ctx, "pano detail", detail.serial, TextureOptions::LINEAR, || image);
        Some((handle, detail.rect_px))
    }

    /// A texture for key `name` at `version`, made by `make` when the version changed. An image larger
    /// than the GPU allows is box-downscaled rather than rejected.
    pub fn get_or_upload(
        &mut self,
        ctx: &egui::Context,
        name: &str,
        version: u64,
        options: TextureOptions,
        make: impl FnOnce() -> Arc<ColorImage>,
    ) -> TextureHandle {
        if let Some((_, v, handle)) = self.entries.iter().find(|(n, _, _)| n == name)
            && *v == version
        {
            return handle.clone();
        }
        let mut image = make();
        let max_side = ctx.input(|i| i.max_texture_side);
        if image.size[0] > max_side || image.size[1] > max_side {
            let rgb: Vec<u8> = image.pixels.iter().flat_map(|c| [c.r(), c.g(), c.b()]).collect();
            if let Some(small) = rgb_to_texture(image.size[0] as u32, image.size[1] as u32, &rgb, max_side) {
                image = Arc::new(small);
            }
        }
        let handle = ctx.load_texture(name, image, options);
        self.entries.retain(|(n, _, _)| n != name);
        self.entries.push((name.to_owned(), version, handle.clone()));
        handle
    }
}

/// A texture of a view's own making kept in `ctx`'s temporary data under `id` between UI passes: remade by
/// `make` when `key` (a hash of what it shows) changes, into the same handle. `make` gives the image and
/// what the caller keeps with it (e.g. where it is drawn), or `None` when there is nothing to draw (the
/// texture is then freed). Nearest-neighbour sampled: such images are drawn pixel for pixel.
pub fn keyed_texture<T: Clone + Send + Sync + 'static>(
    ctx: &egui::Context,
    id: egui::Id,
    name: &str,
    key: u64,
    make: impl FnOnce() -> Option<(ColorImage, T)>,
) -> Option<(TextureHandle, T)> {
    let kept: Option<(u64, Option<(TextureHandle, T)>)> = ctx.data(|d| d.get_temp(id));
    match kept {
        Some((k, shown)) if k == key => shown,
        kept => {
            let old = kept.and_then(|(_, shown)| shown).map(|(texture, _)| texture);
            let shown = make().map(|(image, with)| {
                let texture = match old {
                    Some(mut texture) => {
                        texture.set(image, TextureOptions::NEAREST);
                        texture
                    }
                    None => ctx.load_texture(name, image, TextureOptions::NEAREST),
                };
                (texture, with)
            });
            ctx.data_mut(|d| d.insert_temp(id, (key, shown.clone())));
            shown
        }
    }
}

/// How wide the views show the panorama this UI frame, in physical pixels of the whole 360-degree width:
/// what the app decodes ahead (`fit_px`, at zoom 1) and for the frame on screen (`shown_px`, zoomed in).
/// `visible`: the part of the panorama in view, in recorded-panorama px (columns may run past the seam).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct PanoNeed {
    pub fit_px: u32,
    pub shown_px: u32,
    pub visible: Option<Rect>,
}

impl PanoNeed {
    /// The larger of two needs, field by field (several views show the panorama; the visible parts are
    /// joined).
    pub fn max(self, other: PanoNeed) -> PanoNeed {
        let visible = match (self.visible, other.visible) {
            (Some(a), Some(b)) => Some(a.union(b)),
            (a, b) => a.or(b),
        };
        PanoNeed {
            fit_px: self.fit_px.max(other.fit_px),
            shown_px: self.shown_px.max(other.shown_px),
            visible,
        }
    }
}

fn need_id() -> egui::Id {
    egui::Id::unique("hpano_pano_need")
}

/// Notes what a view painting the panorama needs this UI frame (the app reads it with [`take_pano_need`]).
pub fn note_pano_need(ctx: &egui::Context, need: PanoNeed) {
    ctx.data_mut(|d| {
        let merged = d.get_temp::<PanoNeed>(need_id()).map_or(need, |old| old.max(need));
        d.insert_temp(need_id(), merged);
    });
}

/// What the views noted since the last call (`None`: no view showed the panorama).
pub fn take_pano_need(ctx: &egui::Context) -> Option<PanoNeed> {
    ctx.data_mut(|d| d.remove_temp::<PanoNeed>(need_id()))
}

#[cfg(test)]
mod tests {
    use egui::Color32;

    use super::*;

    #[test]
    fn an_image_above_the_gpu_limit_is_uploaded_downscaled() {
        let ctx = egui::Context::default();
        let mut cache = TextureCache::default();
        let image = Arc::new(ColorImage::new([5760, 2880], vec![Color32::from_rgb(10, 20, 30); 5760 * 2880]));
        let mut sizes = Vec::new();
        for limit in [8192, 2048] {
            let input = egui::RawInput { max_texture_side: Some(limit), ..Default::default() };
            let mut output = ctx.run_ui(input, |ui| {
                let handle =
                    cache.get_or_upload(ui.ctx(), "pano", limit as u64, TextureOptions::LINEAR, || {
                        image.clone()
                    });
                sizes.push(handle.size());
            });
            // No renderer here to apply the uploads (epaint asserts that deltas are not dropped).
            output.textures_delta.clear();
        }
        assert_eq!(sizes, [[5760, 2880], [1920, 960]]);
    }

    #[test]
    fn views_note_the_widest_need_and_the_app_takes_it_once() {
        let ctx = egui::Context::default();
        assert_eq!(take_pano_need(&ctx), None);
        let rect = |x0, y0, x1, y1| Some(Rect::from_min_max(egui::pos2(x0, y0), egui::pos2(x1, y1)));
        note_pano_need(
            &ctx,
            PanoNeed { fit_px: 1600, shown_px: 1600, visible: rect(0.0, 0.0, 5760.0, 2880.0) },
        );
        note_pano_need(
            &ctx,
            PanoNeed { fit_px: 900, shown_px: 7200, visible: rect(-10.0, 5.0, 20.0, 3000.0) },
        );
        assert_eq!(
            take_pano_need(&ctx),
            Some(PanoNeed { fit_px: 1600, shown_px: 7200, visible: rect(-10.0, 0.0, 5760.0, 3000.0) })
        );
        assert_eq!(take_pano_need(&ctx), None);
    }
}
