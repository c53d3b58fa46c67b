//! The open recording's session and the loader's replies: a recording opened (a new session), frames
//! decoded into the cache, scores and inspected messages; and what to decode next. Decodes nothing here.

use std::path::PathBuf;
use std::sync::Arc;

use viewer_plugins::{RecordingInfo, TextureCache, Timeline, ViewFrame};

use super::ViewerApp;
use crate::view::loader::{FrameCache, Loader, Opened, Reply};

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
        });
    }

    /// Posts what the loader should decode next: the current frame, then those playback reaches next.
    pub(super) fn schedule(&mut self) {
        let Some(session) = &mut self.session else { return };
        let current = self.timeline.current;
        let len = self.timeline.len();
        let playback = &self.persisted.playback;
        // Look one second of playback ahead (at least 3 frames), plus one frame on each side when paused.
        let ahead = if playback.playing {
            let fps =
                if len > 1 { (len - 1) as f64 / self.timeline.seconds_of(len - 1).max(1e-3) } else { 1.0 };
            ((fps * playback.speed as f64).ceil() as usize).clamp(3, 64)
        } else {
            1
        };
        let mut wanted = vec![current];
        wanted.extend((1..=ahead).map(|k| (current + k) % len.max(1)));
        if !playback.playing && current > 0 {
            wanted.push(current - 1);
        }
        wanted.dedup();
        session.loader.want(wanted.into_iter().filter(|&k| !session.cache.contains(k)));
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
