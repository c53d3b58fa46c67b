//! The open recording's session and the loader's replies: a recording opened (a new session), frames
//! decoded into the cache, scores and inspected messages; and what to decode next. Decodes nothing here.

use std::path::PathBuf;
use std::sync::Arc;

use viewer_plugins::texture::PanoNeed;
use viewer_plugins::{RecordingInfo, TextureCache, Timeline, ViewFrame};

use super::ViewerApp;
use recording::image_decode::{PixelRect, jpeg_scale_for};

use crate::view::loader::{FrameCache, Loader, Opened, Reply, Wish};

/// Frames decoded on each side of a paused cursor (a step or a click nearby finds them ready).
const AROUND_CURSOR: usize = 2;

/// What the views need before any of them has painted a frame: a 960-pixel-wide panorama panel (the first
/// frame comes quickly; once the views say their size, a wider one is decoded again at that size).
pub(super) const FIRST_NEED: PanoNeed = PanoNeed { fit_px: 960, shown_px: 960, visible: None };

/// How long a seek while paused waits for its frame before the UI pass goes on with the one on screen (a
/// 10 Hz frame period). A decode finished in time is drawn by the same pass: otherwise one pass draws the old
/// frame while the new one decodes and a second pass draws it, and under a software renderer on two cores
/// the first pass slows the decode and the second adds its own length.
#[cfg(not(target_arch = "wasm32"))]
const SEEK_WAIT: std::time::Duration = std::time::Duration::from_millis(100);

/// A sharper rectangle is decoded this much larger than the view on each side, as a fraction of the view's
/// size (a short pan stays inside it).
const DETAIL_MARGIN: f32 = 0.5;

/// A recording shown in the window.
pub(super) struct Session {
    pub(super) loader: Loader,
    pub(super) cache: FrameCache,
    /// The frame on screen (the last one decoded if the wanted one is not ready yet).
    pub(super) shown: Option<Arc<ViewFrame>>,
    pub(super) info: RecordingInfo,
    /// The inspected topic and time last asked of the loader.
    last_inspect: Option<(String, u64)>,
    pub(super) last_decode_ms: f64,
    /// The last decode time of each frame decoded, ms (what the benchmark reports of the frame it seeked to).
    pub(super) decode_ms_of: std::collections::HashMap<usize, f64>,
    /// Width of the last decoded panorama, px.
    pub(super) last_decode_width: u32,
    /// A BEV cell was picked for the first frame (the SDA samples show without a click).
    cell_picked: bool,
}

impl ViewerApp {
    /// Drains the background replies.
    pub(super) fn drain(&mut self, ctx: &egui::Context) {
        while let Ok(reply) = self.replies_rx.try_recv() {
            self.take_reply(ctx, reply);
        }
    }

    /// After a seek while paused: waits up to [`SEEK_WAIT`] for the frame now current (taking in the replies
    /// that come meanwhile), so that this UI pass draws it.
    #[cfg(not(target_arch = "wasm32"))]
    pub(super) fn await_current(&mut self, ctx: &egui::Context) {
        if self.persisted.playback.playing {
            return;
        }
        let deadline = web_time::Instant::now() + SEEK_WAIT;
        let current = self.timeline.current;
        loop {
            let Some(session) = &self.session else { return };
            if session.cache.contains(current) {
                break;
            }
            let left = deadline.saturating_duration_since(web_time::Instant::now());
            let Ok(reply) = self.replies_rx.recv_timeout(left) else { break };
            // A frame that failed to decode ends the wait too.
            if self.take_reply(ctx, reply) == Some(current) {
                break;
            }
        }
        self.schedule();
    }

    /// Takes in one background reply; the index of the frame it brings, if it does.
    fn take_reply(&mut self, ctx: &egui::Context, reply: Reply) -> Option<usize> {
        match reply {
            Reply::Opened(result, path) => {
                if self.opening.as_ref() != Some(&path) {
                    return None;
                }
                self.opening = None;
                match *result {
                    Ok(opened) => self.start_session(ctx, &opened, path),
                    Err(reason) => self.error = Some((path, reason)),
                }
            }
            Reply::Frame { index, result, decode_ms } => {
                let Some(session) = &mut self.session else { return None };
                match result {
                    Ok(frame) => {
                        session.last_decode_ms = decode_ms;
                        session.decode_ms_of.insert(index, decode_ms);
                        session.last_decode_width = frame.texture_width();
                        if !session.cell_picked {
                            session.cell_picked = true;
                            let selection = &mut self.persisted.selection;
                            if selection.bev_cell.is_none() {
                                selection.bev_cell = viewer_plugins::bev::initial_cell(&frame);
                            }
                        }
                        session.cache.insert(index, frame, self.timeline.current);
                    }
                    Err(reason) => session.info.damage.push(format!("frame {index}: {reason}")),
                }
                return Some(index);
            }
            Reply::Detail { index, result } => {
                let Some(session) = &mut self.session else { return None };
                match result {
                    Ok(detail) => {
                        if let Some(cached) = session.cache.peek(index) {
                            let frame = Arc::new(cached.with_detail(detail));
                            if session.shown.as_ref().is_some_and(|f| f.frame.index == index) {
                                session.shown = Some(frame.clone());
                            }
                            session.cache.insert(index, frame, self.timeline.current);
                        }
                    }
                    Err(reason) => session.info.damage.push(format!("frame {index}, sharper part: {reason}")),
                }
            }
            Reply::Scores { done, total, batch } => {
                let Some(session) = &mut self.session else { return None };
                for (index, score) in batch {
                    if let Some(slot) = session.info.scores.get_mut(index) {
                        *slot = score;
                    }
                }
                session.info.scores_progress = if total == 0 { 1.0 } else { done as f32 / total as f32 };
            }
            Reply::Inspected(message) => {
                if let Some(session) = &mut self.session {
                    session.info.inspected = Some(message);
                }
            }
        }
        None
    }

    /// Shows the recording just opened: its loader, timeline, summaries and an empty cache.
    fn start_session(&mut self, ctx: &egui::Context, opened: &Opened, path: PathBuf) {
        self.remember_recent(&path);
        if !opened.lossy_damage.is_empty() {
            self.damaged = Some((path.clone(), opened.lossy_damage.clone()));
        }
        #[cfg(not(target_arch = "wasm32"))]
        self.export.set_recording(&path, opened.recording.clone());
        self.jobs.set_recording(opened);
        #[cfg(not(target_arch = "wasm32"))]
        self.predict_recording(opened);
        let wake_ctx = ctx.clone();
        let wake: Arc<dyn Fn() + Send + Sync> = Arc::new(move || wake_ctx.request_repaint());
        let loader = Loader::new(opened, self.startup.workers, self.replies_tx.clone(), wake);
        loader
            .max_texture_side
            .store(ctx.input(|i| i.max_texture_side), std::sync::atomic::Ordering::Relaxed);
        let stamps = opened.frames.entries.iter().map(|e| e.stamp_ns).collect();
        self.timeline = Timeline::new(stamps);
        self.timeline.current = self.startup.first_frame.min(self.timeline.len().saturating_sub(1));
        self.startup.first_frame = 0;
        self.persisted.playback.clock_s = self.timeline.seconds_of(self.timeline.current);
        let info = RecordingInfo {
            name: path
                .file_name()
                .map_or_else(|| path.display().to_string(), |n| n.to_string_lossy().into_owned()),
            topics: opened.topics.clone(),
            scores: vec![None; opened.frames.len()],
            scores_progress: 0.0,
            inspected: None,
            damage: opened.damage.clone(),
        };
        self.textures = TextureCache::default();
        self.session = Some(Session {
            loader,
            cache: FrameCache::new(self.startup.cache_bytes),
            shown: None,
            info,
            last_inspect: None,
            last_decode_ms: 0.0,
            decode_ms_of: Default::default(),
            last_decode_width: 0,
            cell_picked: false,
        });
    }

    /// Posts what the loader should decode next: the current frame at the views' size, then (paused) a
    /// sharper decode of it where the view is zoomed in, then the frames playback reaches next (paused: the
    /// frames around the cursor). Wishes for frames the user has left are replaced here every UI frame.
    pub(super) fn schedule(&mut self) {
        let Some(session) = &mut self.session else { return };
        let current = self.timeline.current;
        let len = self.timeline.len().max(1);
        let playback = &self.persisted.playback;
        // Look one second of playback ahead (at least 3 frames).
        let ahead = if playback.playing {
            let fps =
                if len > 1 { (len - 1) as f64 / self.timeline.seconds_of(len - 1).max(1e-3) } else { 1.0 };
            ((fps * playback.speed as f64).ceil() as usize).clamp(3, 64)
        } else {
            AROUND_CURSOR
        };
        let mut order: Vec<usize> = (1..=ahead).map(|k| (current + k) % len).collect();
        if !playback.playing {
            order.extend((1..=AROUND_CURSOR).filter_map(|k| current.checked_sub(k)));
        }
        let known_size = session.shown.as_ref().map(|f| f.pano_size);
        let mut wishes =
            wishes(&session.cache, current, &order, self.pano_need, playback.playing, known_size);
        // Paused, the frame on screen is urgent and the neighbours wait for a free worker; playing, the
        // frames ahead are what is needed next and take every worker.
        let urgent = if playback.playing {
            wishes.len()
        } else {
            wishes.iter().take_while(|w| w.index == current).count()
        };
        // Paused, the neighbours are not posted until the current frame is on screen (drawn by an earlier
        // pass): on two cores their decodes would slow the current one's and the pass that draws it.
        self.prefetch_held = !playback.playing && self.on_screen != Some(current) && wishes.len() > urgent;
        if self.prefetch_held {
            wishes.truncate(urgent);
        }
        session.loader.await_frame(current);
        session.loader.want(wishes, urgent);
        if let Some(frame) = session.cache.get(current) {
            session.shown = Some(frame);
        }
        // The inspected topic follows the current time.
        let time_ns = self.timeline.stamps_ns.get(current).copied().unwrap_or(0);
        let wanted_inspect = self.persisted.selection.inspect_topic.clone().map(|t| (t, time_ns));
        if wanted_inspect != session.last_inspect {
            if let Some((topic, time_ns)) = &wanted_inspect {
                session.loader.inspect(topic.clone(), *time_ns);
            }
            session.last_inspect = wanted_inspect;
        }
    }
}

/// The wish list: `current` at the fitted width when it is not cached, then (paused, where the view shows
/// it wider than decoded) a sharper rectangle of it where the view looks, then the frames of `order` not
/// cached yet. Playback keeps to the fitted width.
/// `known_size`: the panorama size of the frame on screen (a frame not decoded yet likely has it).
fn wishes(
    cache: &FrameCache,
    current: usize,
    order: &[usize],
    need: PanoNeed,
    playing: bool,
    known_size: Option<[u32; 2]>,
) -> Vec<Wish> {
    let fit = need.fit_px.max(1);
    let shown = PanoNeed { shown_px: need.shown_px.max(fit), ..need };
    let mut wishes = Vec::with_capacity(order.len() + 2);
    let cached = cache.peek(current);
    if cached.is_none() {
        wishes.push(Wish::frame(current, fit));
    }
    let size = cached.map(|f| f.pano_size).or(known_size);
    if !playing {
        let sharp = match (cached, size) {
            (Some(frame), _) => frame.sharp_where_shown(&shown),
            // What the fitted decode will hold.
            (None, Some([width, _])) => jpeg_scale_for(width, fit) <= jpeg_scale_for(width, shown.shown_px),
            (None, None) => true,
        };
        if !sharp && let Some(region) = detail_region(&shown, size) {
            wishes.push(Wish { index: current, width: shown.shown_px, region: Some(region) });
        }
    }
    let mut seen = vec![current];
    for &index in order {
        if !seen.contains(&index) && !cache.contains(index) {
            seen.push(index);
            wishes.push(Wish::frame(index, fit));
        }
    }
    wishes
}

/// The rectangle (recorded-panorama px) to decode sharper for a view needing `need` of a panorama of
/// `pano_size` (unknown before the frame's first decode: then nothing yet): the visible part widened by
/// [`DETAIL_MARGIN`] on each side, inside the panorama.
fn detail_region(need: &PanoNeed, pano_size: Option<[u32; 2]>) -> Option<PixelRect> {
    let size = pano_size?;
    let part = viewer_plugins::view_frame::visible_part(need.visible?, size)?;
    let grown = part.expand2(part.size() * DETAIL_MARGIN);
    let (x0, y0) = (grown.min.x.max(0.0).floor() as u32, grown.min.y.max(0.0).floor() as u32);
    let (x1, y1) =
        (grown.max.x.min(size[0] as f32).ceil() as u32, grown.max.y.min(size[1] as f32).ceil() as u32);
    (x1 > x0 && y1 > y0).then_some(PixelRect { x: x0, y: y0, width: x1 - x0, height: y1 - y0 })
}

#[cfg(test)]
mod tests {
    use recording::frames::{Frame, Panorama};
    use recording::image_decode::Rgb8Image;
    use viewer_plugins::view_frame::PanoDetail;

    use super::*;

    /// A cached frame whose panorama is `width` px of a `full`-px recording (decoded at 1/(full/width)).
    fn cached(width: u32, full: u32) -> Arc<ViewFrame> {
        let raw = Rgb8Image { width, height: width / 2, data: vec![0; (width * width / 2 * 3) as usize] };
        let mut view = ViewFrame::decode(Frame::new(0, 0, Default::default(), Panorama::Raw(raw)), 8192);
        view.pano_size = [full, full / 2];
        view.decode_denominator = full / width;
        Arc::new(view)
    }

    fn rect(x0: f32, y0: f32, x1: f32, y1: f32) -> egui::Rect {
        egui::Rect::from_min_max(egui::pos2(x0, y0), egui::pos2(x1, y1))
    }

    #[test]
    fn the_current_frame_comes_first_then_a_sharper_part_where_zoomed_then_the_frames_ahead() {
        let size = Some([5760, 2880]);
        let need = PanoNeed { fit_px: 800, shown_px: 800, visible: Some(rect(0.0, 0.0, 5760.0, 2880.0)) };
        // Zoomed in 8x: 720 x 360 px of the panorama in view.
        let view = rect(2000.0, 1000.0, 2720.0, 1360.0);
        let zoomed = PanoNeed { fit_px: 800, shown_px: 6400, visible: Some(view) };
        let f = Wish::frame;
        // The view widened by half its size on each side.
        let part = PixelRect { x: 1640, y: 820, width: 1440, height: 720 };
        let sharper = |index| Wish { index, width: 6400, region: Some(part) };
        let mut cache = FrameCache::new(1 << 30);
        let order = [6, 7, 4];
        assert_eq!(
            wishes(&cache, 5, &order, need, false, None),
            [f(5, 800), f(6, 800), f(7, 800), f(4, 800)]
        );
        // Zoomed in while paused: the fitted decode first (it is quick), then the part in view, sharp.
        assert_eq!(wishes(&cache, 5, &[6], zoomed, false, size), [f(5, 800), sharper(5), f(6, 800)]);
        // Not knowing the panorama's size yet, the part waits for the fitted decode.
        assert_eq!(wishes(&cache, 5, &[6], zoomed, false, None), [f(5, 800), f(6, 800)]);
        // Playing keeps to the fitted width.
        assert_eq!(wishes(&cache, 5, &[6], zoomed, true, size), [f(5, 800), f(6, 800)]);
        cache.insert(5, cached(1440, 5760), 5);
        cache.insert(6, cached(1440, 5760), 5);
        assert_eq!(wishes(&cache, 5, &[6, 7], need, false, None), [f(7, 800)]);
        assert_eq!(wishes(&cache, 5, &[6, 7], zoomed, false, None), [sharper(5), f(7, 800)]);
        // The part decoded: nothing more while the view stays inside it, a new part once it pans out.
        let detail = |rect_px, denominator| {
            let image = Arc::new(egui::ColorImage::new([4, 4], vec![egui::Color32::BLACK; 16]));
            Arc::new(PanoDetail::new(rect_px, image, denominator))
        };
        let with = cached(1440, 5760).with_detail(detail(rect(1640.0, 820.0, 3080.0, 1540.0), 1));
        cache.insert(5, Arc::new(with), 5);
        assert_eq!(wishes(&cache, 5, &[6, 7], zoomed, false, None), [f(7, 800)]);
        let panned = PanoNeed { visible: Some(view.translate(egui::vec2(400.0, 0.0))), ..zoomed };
        let moved = PixelRect { x: 2040, ..part };
        assert_eq!(
            wishes(&cache, 5, &[6, 7], panned, false, None),
            [Wish { index: 5, width: 6400, region: Some(moved) }, f(7, 800)]
        );
        // Too coarse a part does not count: at 1/2 for a view that shows full resolution.
        let coarse = cached(1440, 5760).with_detail(detail(rect(0.0, 0.0, 5760.0, 2880.0), 2));
        cache.insert(5, Arc::new(coarse), 5);
        assert_eq!(wishes(&cache, 5, &[6, 7], zoomed, false, None), [sharper(5), f(7, 800)]);
        // Once the frame is at full resolution there is nothing sharper to ask for.
        cache.insert(5, cached(5760, 5760), 5);
        assert_eq!(wishes(&cache, 5, &[6, 7], zoomed, false, None), [f(7, 800)]);
    }

    #[test]
    fn a_view_across_the_seam_takes_its_wider_side_and_the_part_stays_inside_the_panorama() {
        let size = Some([5760, 2880]);
        let need = |x0, x1| PanoNeed { fit_px: 800, shown_px: 6400, visible: Some(rect(x0, 0.0, x1, 360.0)) };
        // 5500..6220: 260 px left of the seam, 460 right of it (columns 0..460).
        assert_eq!(
            detail_region(&need(5500.0, 6220.0), size),
            Some(PixelRect { x: 0, y: 0, width: 690, height: 540 })
        );
        assert_eq!(
            detail_region(&need(-100.0, 620.0), size),
            Some(PixelRect { x: 0, y: 0, width: 930, height: 540 })
        );
        assert_eq!(detail_region(&need(0.0, 100.0), None), None);
    }
}
