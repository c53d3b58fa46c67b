//! The open recording's session and the loader's replies: a recording opened (a new session), frames
//! decoded into the cache, scores and inspected messages; and what to decode next. Decodes nothing here.

use std::path::PathBuf;
use std::sync::Arc;

use viewer_plugins::texture::PanoNeed;
use viewer_plugins::{RecordingInfo, TextureCache, Timeline, ViewFrame};

use super::ViewerApp;
use crate::view::loader::{FrameCache, Loader, Opened, Reply, Wish};

/// Frames decoded on each side of a paused cursor (a step or a click nearby finds them ready).
const AROUND_CURSOR: usize = 2;

/// What the views need before any of them has painted a frame: a 960-pixel-wide panorama panel (the first
/// frame comes quickly; once the views say their size, a wider one is decoded again at that size).
pub(super) const FIRST_NEED: PanoNeed = PanoNeed { fit_px: 960, shown_px: 960 };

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
    /// Width of the last decoded panorama, px.
    pub(super) last_decode_width: u32,
    /// A BEV cell was picked for the first frame (the SDA samples show without a click).
    cell_picked: bool,
}

impl ViewerApp {
    /// Drains the background replies.
    pub(super) fn drain(&mut self, ctx: &egui::Context) {
        while let Ok(reply) = self.replies_rx.try_recv() {
            match reply {
                Reply::Opened(result, path) => {
                    if self.opening.as_ref() != Some(&path) {
                        continue;
                    }
                    self.opening = None;
                    match *result {
                        Ok(opened) => self.start_session(ctx, &opened, path),
                        Err(reason) => self.error = Some((path, reason)),
                    }
                }
                Reply::Frame { index, result, decode_ms } => {
                    let Some(session) = &mut self.session else { continue };
                    match result {
                        Ok(frame) => {
                            session.last_decode_ms = decode_ms;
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
                }
                Reply::Scores { done, total, batch } => {
                    let Some(session) = &mut self.session else { continue };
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
        }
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
        let wishes = wishes(&session.cache, current, &order, self.pano_need, playback.playing);
        // Paused, the frame on screen is urgent and the neighbours wait for a free worker; playing, the
        // frames ahead are what is needed next and take every worker.
        let urgent = if playback.playing {
            wishes.len()
        } else {
            wishes.iter().take_while(|w| w.index == current).count()
        };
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

/// The wish list: `current` at the fitted width when it is not cached, a sharper `current` when the view
/// shows it wider than decoded (not while playing: playback keeps to the fitted width), then the frames of
/// `order` not cached yet.
fn wishes(cache: &FrameCache, current: usize, order: &[usize], need: PanoNeed, playing: bool) -> Vec<Wish> {
    let fit = need.fit_px.max(1);
    let shown = need.shown_px.max(fit);
    let mut wishes = Vec::with_capacity(order.len() + 2);
    let sharper = |width: u32| !playing && shown > width;
    match cache.peek(current) {
        None => {
            wishes.push(Wish { index: current, width: fit });
            if sharper(fit) {
                wishes.push(Wish { index: current, width: shown });
            }
        }
        Some(frame) if !frame.is_full_resolution() && sharper(frame.texture_width()) => {
            wishes.push(Wish { index: current, width: shown });
        }
        Some(_) => {}
    }
    let mut seen = vec![current];
    for &index in order {
        if !seen.contains(&index) && !cache.contains(index) {
            seen.push(index);
            wishes.push(Wish { index, width: fit });
        }
    }
    wishes
}

#[cfg(test)]
mod tests {
    use recording::frames::{Frame, Panorama};
    use recording::image_decode::Rgb8Image;

    use super::*;

    /// A cached frame whose panorama is `width` px of a `full`-px recording (decoded at 1/(full/width)).
    fn cached(width: u32, full: u32) -> Arc<ViewFrame> {
        let raw = Rgb8Image { width, height: width / 2, data: vec![0; (width * width / 2 * 3) as usize] };
        let mut view = ViewFrame::decode(Frame::new(0, 0, Default::default(), Panorama::Raw(raw)), 8192);
        view.pano_size = [full, full / 2];
        view.decode_denominator = full / width;
        Arc::new(view)
    }

    #[test]
    fn the_current_frame_comes_first_then_sharper_when_zoomed_then_the_frames_ahead() {
        let need = PanoNeed { fit_px: 800, shown_px: 800 };
        let zoomed = PanoNeed { fit_px: 800, shown_px: 6400 };
        let w = |index, width| Wish { index, width };
        let mut cache = FrameCache::new(1 << 30);
        assert_eq!(wishes(&cache, 5, &[6, 7, 4], need, false), [w(5, 800), w(6, 800), w(7, 800), w(4, 800)]);
        // Zoomed in while paused: the fitted decode first (it is quick), then the sharp one.
        assert_eq!(wishes(&cache, 5, &[6], zoomed, false), [w(5, 800), w(5, 6400), w(6, 800)]);
        // Playing keeps to the fitted width.
        assert_eq!(wishes(&cache, 5, &[6], zoomed, true), [w(5, 800), w(6, 800)]);
        cache.insert(5, cached(1440, 5760), 5);
        cache.insert(6, cached(1440, 5760), 5);
        assert_eq!(wishes(&cache, 5, &[6, 7], need, false), [w(7, 800)]);
        assert_eq!(wishes(&cache, 5, &[6, 7], zoomed, false), [w(5, 6400), w(7, 800)]);
        // Once the frame is at full resolution there is nothing sharper to ask for.
        cache.insert(5, cached(5760, 5760), 5);
        assert_eq!(wishes(&cache, 5, &[6, 7], zoomed, false), [w(7, 800)]);
    }
}
