//! The viewer's decoded frame: a `recording::frames::Frame` plus its panorama as texture-ready pixels
//! (decoded once, downscaled under the GPU texture limit), and per-frame BEV scores. No I/O, no threads.

use std::sync::Arc;

use egui::{Color32, ColorImage, Rect, pos2};
use humanoidpano::metrics::ConfusionMatrix;
use pipeline::compare::{self, CompareError};
use recording::frames::Frame;
use recording::msgs::BevMap;

use crate::texture::PanoNeed;

/// A frame as the plugins see it. Built once per frame time by the app's frame cache.
#[derive(Clone, Debug)]
pub struct ViewFrame {
    pub frame: Frame,
    /// The panorama's size as recorded, px.
    pub pano_size: [u32; 2],
    /// The panorama as texture pixels (possibly downscaled, see [`Self::texture_scale`]); `None` when it
    /// failed to decode (the reason is in [`Self::pano_error`]).
    pub pano_image: Option<Arc<ColorImage>>,
    pub pano_error: Option<String>,
    /// The scan re-expressed in the LiDAR frame at the panorama stamp with the recording's odometry (`/tf`),
    /// filled by the app's loader; `None` without a scan, odometry or extrinsic.
    pub deskewed_points: Option<Arc<Vec<humanoidpano::LidarPoint>>>,
    /// The LiDAR's motion at the panorama stamp, in its own frame (from `/tf` and the recorded extrinsic),
    /// filled by the app's loader: what moves the de-skewed points to the camera's true time (a time offset,
    /// rolling-shutter rows). `None` without odometry or extrinsic.
    pub lidar_motion: Option<humanoidpano::calib::Motion>,
    /// The camera's rolling-shutter readout (top row to bottom row), seconds, when the recording says
    /// (`hpano.camera`); 0 otherwise.
    pub readout_s: f64,
    /// The JPEG scale the panorama was decoded at (1: full size; 2, 4, 8: that fraction of each side).
    pub decode_denominator: u32,
    /// A sharper rectangle where a zoomed-in view looks (the app's loader decodes it in the background).
    pub detail: Option<Arc<PanoDetail>>,
}

/// A rectangle of the panorama decoded sharper than the frame's texture: where a zoomed-in view looks
/// (see `recording::image_decode::decode_rgb8_region`), drawn over the texture.
#[derive(Debug)]
pub struct PanoDetail {
    /// Where it lies, in recorded-panorama px (inside the panorama).
    pub rect_px: Rect,
    pub image: Arc<ColorImage>,
    /// The JPEG scale it was decoded at.
    pub denominator: u32,
    /// Unique to this decode (the texture cache's version of it).
    pub serial: u64,
}

impl PanoDetail {
    pub fn new(rect_px: Rect, image: Arc<ColorImage>, denominator: u32) -> Self {
        static SERIAL: std::sync::atomic::AtomicU64 = std::sync::atomic::AtomicU64::new(1);
        let serial = SERIAL.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
        Self { rect_px, image, denominator, serial }
    }
}

/// The part of `visible` (recorded-panorama px, columns possibly beyond the seam at 0 and W) a detail
/// rectangle is decoded for: rows clipped to the panorama, columns wrapped into it; a view across the seam
/// takes the wider side. `None` when nothing of the panorama is in view.
pub fn visible_part(visible: Rect, pano_size: [u32; 2]) -> Option<Rect> {
    let (width, height) = (pano_size[0].max(1) as f32, pano_size[1].max(1) as f32);
    let shift = (visible.min.x / width).floor() * width;
    let (mut x0, mut x1) = (visible.min.x - shift, visible.max.x - shift);
    if x1 - x0 >= width {
        (x0, x1) = (0.0, width);
    } else if x1 > width {
        // Across the seam: [x0, W) and [0, x1 - W).
        if width - x0 >= x1 - width {
            x1 = width;
        } else {
            (x0, x1) = (0.0, x1 - width);
        }
    }
    let (y0, y1) = (visible.min.y.max(0.0), visible.max.y.min(height));
    (x1 > x0 && y1 > y0).then(|| Rect::from_min_max(pos2(x0, y0), pos2(x1, y1)))
}

impl ViewFrame {
    /// The de-skewed scan when the loader made one point per recorded point (so that indices still name the
    /// recorded points); `None` otherwise.
    pub fn deskewed_scan(&self) -> Option<&[humanoidpano::LidarPoint]> {
        let recorded = self.frame.scan.as_ref().map_or(0, |scan| scan.points.len());
        self.deskewed_points.as_deref().filter(|points| points.len() == recorded).map(|points| &points[..])
    }

    /// Decodes the panorama of `frame` at full resolution, fitted under `max_texture_side` (see
    /// [`Self::decode_at`]).
    pub fn decode(frame: Frame, max_texture_side: usize) -> Self {
        Self::decode_at(frame, u32::MAX, max_texture_side)
    }

    /// Decodes the panorama of `frame` at the resolution shown: at least `wanted_width` pixels wide when the
    /// recording has them (a JPEG decodes at 1/2, 1/4 or 1/8 scale in the DCT domain, see
    /// [`recording::image_decode::decode_rgb8_scaled`]), then fits it under `max_texture_side` by an integer
    /// box filter (panoramas above the GPU texture limit are downscaled, never rejected).
    pub fn decode_at(frame: Frame, wanted_width: u32, max_texture_side: usize) -> Self {
        let scaled = frame.pano.to_rgb8_scaled(wanted_width);
        Self::with_scaled(frame, scaled, max_texture_side)
    }

    /// The frame with its panorama decoded as `scaled` (or why not).
    fn with_scaled(
        frame: Frame,
        scaled: recording::Result<recording::image_decode::ScaledRgb8>,
        max_texture_side: usize,
    ) -> Self {
        let (width, height) = frame.pano.size();
        let (pano_image, pano_error, denominator) = match scaled {
            Ok(scaled) => {
                let rgb = scaled.image;
                match rgb_to_texture(rgb.width, rgb.height, &rgb.data, max_texture_side) {
                    Some(image) => (Some(Arc::new(image)), None, scaled.denominator),
                    None => {
                        (None, Some(format!("panorama {width}x{height}: pixel buffer does not match")), 1)
                    }
                }
            }
            Err(err) => (None, Some(format!("panorama: {err}")), 1),
        };
        Self {
            frame,
            pano_size: [width, height],
            pano_image,
            pano_error,
            deskewed_points: None,
            lidar_motion: None,
            readout_s: 0.0,
            decode_denominator: denominator,
            detail: None,
        }
    }

    /// This frame with `detail` over its texture (the rest shared or copied).
    pub fn with_detail(&self, detail: Arc<PanoDetail>) -> Self {
        Self { detail: Some(detail), ..self.clone() }
    }

    /// Whether the views, needing `need`, show this frame as sharp as the recording allows where they look:
    /// the texture is decoded at the scale the shown width calls for (or in full), or the detail rectangle
    /// holds the visible part at that scale.
    pub fn sharp_where_shown(&self, need: &PanoNeed) -> bool {
        let wanted = recording::image_decode::jpeg_scale_for(self.pano_size[0], need.shown_px);
        if self.is_full_resolution() || self.decode_denominator <= wanted {
            return true;
        }
        let Some(visible) = need.visible.and_then(|v| visible_part(v, self.pano_size)) else { return true };
        self.detail.as_ref().is_some_and(|d| d.denominator <= wanted && d.rect_px.contains_rect(visible))
    }

    /// What the frame holds, for the plugins' caches: its stamp, and whether it carries a prediction and an
    /// SDA trace (a live prediction replaces the frame at the same stamp, `hpano view --weights`).
    pub fn revision(&self) -> u64 {
        let content =
            u64::from(self.frame.bev_pred.is_some()) << 62 | u64::from(self.frame.sda.is_some()) << 63;
        self.frame.stamp_ns ^ content
    }

    /// Width of the decoded panorama texture, px (0 when it failed to decode).
    pub fn texture_width(&self) -> u32 {
        self.pano_image.as_ref().map_or(0, |image| image.size[0] as u32)
    }

    /// Whether the texture holds every recorded pixel (or as many as the GPU allows): nothing sharper to
    /// decode.
    pub fn is_full_resolution(&self) -> bool {
        self.pano_image.is_none() || self.decode_denominator == 1
    }

    /// Texture pixels per recorded panorama pixel (1 unless downscaled).
    pub fn texture_scale(&self) -> f32 {
        match &self.pano_image {
            Some(image) if self.pano_size[0] > 0 => image.size[0] as f32 / self.pano_size[0] as f32,
            _ => 1.0,
        }
    }

    /// Approximate heap size, for the memory-bounded frame cache.
    pub fn approx_bytes(&self) -> usize {
        let image = self.pano_image.as_ref().map_or(0, |i| i.pixels.len() * 4);
        let compressed = match &self.frame.pano {
            recording::frames::Panorama::Compressed { data, .. } => data.len(),
            recording::frames::Panorama::Raw(raw) => raw.data.len(),
        };
        let scan =
            self.frame.scan.as_ref().map_or(0, |s| s.points.len() * size_of::<humanoidpano::LidarPoint>());
        let deskewed =
            self.deskewed_points.as_ref().map_or(0, |p| p.len() * size_of::<humanoidpano::LidarPoint>());
        let bev = |m: &Option<BevMap>| m.as_ref().map_or(0, |m| m.cell_count() * 10);
        let detail = self.detail.as_ref().map_or(0, |d| d.image.pixels.len() * 4);
        image
            + detail
            + compressed
            + scan
            + deskewed
            + bev(&self.frame.bev_gt)
            + bev(&self.frame.bev_pred)
            + 4096
    }
}

/// The integer downscale factor that fits `width x height` under `max_side` (at least 1).
pub fn downscale_factor(width: u32, height: u32, max_side: usize) -> u32 {
    let max_side = max_side.max(1) as u32;
    width.max(height).div_ceil(max_side).max(1)
}

/// Packed RGB8 to an egui image, box-averaged by [`downscale_factor`]. `None` when `rgb` is not
/// `width * height * 3` bytes.
pub fn rgb_to_texture(width: u32, height: u32, rgb: &[u8], max_side: usize) -> Option<ColorImage> {
    let (w, h) = (width as usize, height as usize);
    if rgb.len() != w.checked_mul(h)?.checked_mul(3)? || w == 0 || h == 0 {
        return None;
    }
    let factor = downscale_factor(width, height, max_side) as usize;
    if factor == 1 {
        return Some(ColorImage::from_rgb([w, h], rgb));
    }
    let (tw, th) = (w.div_ceil(factor), h.div_ceil(factor));
    let mut pixels = Vec::with_capacity(tw * th);
    let mut sums = vec![[0u32; 4]; tw];
    for ty in 0..th {
        sums.iter_mut().for_each(|s| *s = [0; 4]);
        for y in ty * factor..((ty + 1) * factor).min(h) {
            let row = &rgb[y * w * 3..(y + 1) * w * 3];
            for (x, px) in row.chunks_exact(3).enumerate() {
                let s = &mut sums[x / factor];
                s[0] += px[0] as u32;
                s[1] += px[1] as u32;
                s[2] += px[2] as u32;
                s[3] += 1;
            }
        }
        pixels.extend(sums.iter().map(|s| {
            let n = s[3].max(1);
            Color32::from_rgb((s[0] / n) as u8, (s[1] / n) as u8, (s[2] / n) as u8)
        }));
    }
    Some(ColorImage::new([tw, th], pixels))
}

/// The BEV confusion of one frame (observed ground-truth cells only), for the metrics view.
#[derive(Clone, Debug, PartialEq)]
pub struct FrameScore {
    pub index: usize,
    pub stamp_ns: u64,
    pub confusion: ConfusionMatrix,
}

impl FrameScore {
    /// Scores `pred` against `gt` (resampled onto `pred`'s grid when they differ, see
    /// [`pipeline::compare::gt_on_grid_of`]); an error names the mismatch (grids, array lengths, class ids).
    pub fn from_maps(index: usize, stamp_ns: u64, gt: &BevMap, pred: &BevMap) -> Result<Self, CompareError> {
        Ok(Self { index, stamp_ns, confusion: compare::confusion(gt, pred)? })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn downscale_fits_the_limit() {
        assert_eq!(downscale_factor(5760, 2880, 8192), 1);
        assert_eq!(downscale_factor(11904, 5952, 8192), 2);
        assert_eq!(downscale_factor(11904, 5952, 2048), 6);
        assert_eq!(downscale_factor(1, 1, 0), 1);
    }

    #[test]
    fn a_5760x2880_panorama_above_the_texture_limit_is_downscaled_not_rejected() {
        let (w, h) = (5760u32, 2880u32);
        // Columns alternate two colours, so every 2x2 box averages to their mean.
        let data = (0..w * h).flat_map(|k| if k % 2 == 0 { [0, 100, 200] } else { [200, 100, 0] });
        let rgb = recording::image_decode::Rgb8Image { width: w, height: h, data: data.collect() };
        let mut frame = crate::panorama::tests::frame_with(&[], None).frame;
        frame.pano = recording::frames::Panorama::Raw(rgb);
        for (limit, factor) in [(8192, 1), (4096, 2), (2048, 3)] {
            let view = ViewFrame::decode(frame.clone(), limit);
            assert_eq!(view.pano_error, None);
            let image = view.pano_image.as_ref().expect("a texture image");
            assert_eq!(image.size, [(w / factor) as usize, (h / factor) as usize], "limit {limit}");
            assert!(image.size[0] <= limit && image.size[1] <= limit);
            assert_eq!(view.pano_size, [w, h], "the recorded size is kept for the projection");
            assert!((view.texture_scale() - 1.0 / factor as f32).abs() < 1e-6);
        }
        let halved = ViewFrame::decode(frame, 4096);
        assert_eq!(halved.pano_image.unwrap().pixels[0], Color32::from_rgb(100, 100, 100));
    }

    #[test]
    fn box_filter_averages_blocks() {
        // 4x2 image, factor 2 -> 2x1: left block mean 10,20,30 / right block mean 100,0,50.
        let mut rgb = Vec::new();
        for _ in 0..2 {
            rgb.extend_from_slice(&[0, 10, 20, 20, 30, 40, 100, 0, 50, 100, 0, 50]);
        }
        let image = rgb_to_texture(4, 2, &rgb, 2).unwrap();
        assert_eq!(image.size, [2, 1]);
        assert_eq!(image.pixels, [Color32::from_rgb(10, 20, 30), Color32::from_rgb(100, 0, 50)]);
        assert!(rgb_to_texture(4, 2, &rgb[1..], 2).is_none());
        assert!(rgb_to_texture(0, 0, &[], 2).is_none());
    }

    #[test]
    fn frame_score_resamples_ground_truth_onto_the_prediction_grid() {
        // 4x4 cells of 0.5 m against 2x2 of 1 m (the resampling itself is tested in pipeline::compare).
        let gt =
            BevMap { rows: 4, cols: 4, resolution_m: 0.5, labels: (0..16).collect(), ..Default::default() };
        let pred =
            BevMap { rows: 2, cols: 2, resolution_m: 1.0, labels: vec![5, 7, 13, 0], ..Default::default() };
        // Resampled ground truth is [5, 7, 13, 15]: three cells agree.
        let score = FrameScore::from_maps(0, 0, &gt, &pred).unwrap();
        assert_eq!(score.confusion.total(), 4);
        assert_eq!(
            score.confusion.count(5, 5) + score.confusion.count(7, 7) + score.confusion.count(13, 13),
            3
        );
    }

    #[test]
    fn frame_score_counts_observed_cells_and_rejects_mismatch() {
        let gt =
            BevMap { rows: 1, cols: 3, labels: vec![1, 2, 2], observed: vec![1, 1, 0], ..Default::default() };
        let pred = BevMap { rows: 1, cols: 3, labels: vec![1, 1, 5], ..Default::default() };
        let score = FrameScore::from_maps(0, 0, &gt, &pred).unwrap();
        assert_eq!(score.confusion.total(), 2);
        assert_eq!(score.confusion.count(1, 1), 1);
        assert_eq!(score.confusion.count(2, 1), 1);
        let other = BevMap { rows: 3, cols: 1, labels: vec![0; 3], ..Default::default() };
        assert!(FrameScore::from_maps(0, 0, &gt, &other).is_err());
        let bad = BevMap { rows: 1, cols: 3, labels: vec![1, 200, 2], ..Default::default() };
        assert!(FrameScore::from_maps(0, 0, &gt, &bad).is_err());
    }
}
