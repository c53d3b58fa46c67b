//! The viewer window: the app's state and its per-frame flow (replies, playback, scheduling, then the
//! chrome and the plugins); menus, layout, persistence, status, frames and screenshot are its modules.
//! Paints nothing itself beyond chrome; the plugins draw the data.

mod frames;
mod layout;
mod menu;
mod persist;
mod screenshot;
mod status;

use std::path::PathBuf;
use std::sync::mpsc::{Receiver, Sender};
use std::sync::{Arc, Mutex};

use egui::Ui;
use viewer_plugins::{TextureCache, Timeline, ViewerPlugin};

use super::loader::{self, Reply, Source};
use super::timeline;
use frames::Session;
use persist::Persisted;
use screenshot::ScreenshotState;

/// Options from the command line.
#[derive(Debug, Clone)]
pub struct Startup {
    pub file: Option<PathBuf>,
    pub first_frame: usize,
    pub screenshot: Option<PathBuf>,
    pub cache_bytes: usize,
    pub workers: usize,
    /// Reset the remembered layout and settings.
    pub fresh: bool,
}

pub struct ViewerApp {
    plugins: Vec<Box<dyn ViewerPlugin>>,
    persisted: Persisted,
    session: Option<Session>,
    opening: Option<PathBuf>,
    error: Option<(PathBuf, loader::OpenError)>,
    /// Damage of the open recording that left messages out (a truncated file, a skipped chunk), until
    /// dismissed.
    damaged: Option<(PathBuf, Vec<String>)>,
    timeline: Timeline,
    textures: TextureCache,
    replies_tx: Sender<Reply>,
    replies_rx: Receiver<Reply>,
    open_dialog: Option<String>,
    startup: Startup,
    screenshot: Arc<Mutex<ScreenshotState>>,
    frames_shown: u32,
    /// File > Export to Rerun (background export with progress and cancel).
    #[cfg(not(target_arch = "wasm32"))]
    export: crate::export::ExportDialog,
    /// The plugins' background jobs (calibration refinement, drift run, calibration files).
    jobs: super::jobs::JobRunner,
    /// Where the panorama plugin was drawn last frame (the browser test finds the panorama by it).
    panorama_rect: Option<egui::Rect>,
}

impl std::fmt::Debug for ViewerApp {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("ViewerApp").field("plugins", &self.plugins.len()).finish_non_exhaustive()
    }
}

impl ViewerApp {
    pub fn new(cc: &eframe::CreationContext<'_>, startup: Startup) -> Self {
        Self::with_storage(&cc.egui_ctx, cc.storage, startup)
    }

    /// The app on `ctx`, with the settings remembered in `storage` (none: the defaults).
    fn with_storage(ctx: &egui::Context, storage: Option<&dyn eframe::Storage>, startup: Startup) -> Self {
        let mut plugins = viewer_plugins::registry();
        let persisted = Persisted::load(storage, startup.fresh, &mut plugins);
        if startup.fresh {
            // egui's own remembered state (panel sizes) goes too.
            ctx.memory_mut(|memory| *memory = Default::default());
        }
        let (replies_tx, replies_rx) = loader::replies();
        let mut app = Self {
            plugins,
            persisted,
            session: None,
            opening: None,
            error: None,
            damaged: None,
            timeline: Timeline::default(),
            textures: TextureCache::default(),
            replies_tx,
            replies_rx,
            open_dialog: None,
            startup: startup.clone(),
            screenshot: Arc::default(),
            frames_shown: 0,
            #[cfg(not(target_arch = "wasm32"))]
            export: Default::default(),
            jobs: Default::default(),
            panorama_rect: None,
        };
        if let Some(path) = startup.file {
            app.open(ctx, path);
        }
        app
    }

    fn open(&mut self, ctx: &egui::Context, path: PathBuf) {
        self.open_source(ctx, Source::Path(path));
    }

    /// Opens a file, or bytes in memory (a file dropped on or picked in the browser page).
    pub fn open_source(&mut self, ctx: &egui::Context, source: Source) {
        self.opening = Some(source.name());
        self.error = None;
        self.damaged = None;
        let ctx = ctx.clone();
        loader::open_in_background(source, self.replies_tx.clone(), move || ctx.request_repaint());
    }
}

impl eframe::App for ViewerApp {
    fn logic(&mut self, ctx: &egui::Context, _frame: &mut eframe::Frame) {
        self.frame_logic(ctx);
    }

    fn ui(&mut self, ui: &mut Ui, _frame: &mut eframe::Frame) {
        self.frame_ui(ui);
    }

    fn save(&mut self, storage: &mut dyn eframe::Storage) {
        self.persisted.save(storage, &self.plugins);
    }
}

impl ViewerApp {
    /// Once per frame before the UI: background replies, dropped files, playback, scheduling.
    fn frame_logic(&mut self, ctx: &egui::Context) {
        self.drain(ctx);
        // Drag and drop opens the first dropped file (in the browser, once the page has read it).
        if let Some(file) = ctx.input(|i| i.raw.dropped_files.first().cloned()) {
            #[cfg(not(target_arch = "wasm32"))]
            self.open(ctx, file.path().to_owned());
            #[cfg(target_arch = "wasm32")]
            crate::web::read_dropped(file);
        }
        #[cfg(target_arch = "wasm32")]
        {
            for source in crate::web::take_opened() {
                self.open_source(ctx, source);
            }
            // The background work's share of this frame (the browser has no threads for it).
            if loader::pump(std::time::Duration::from_millis(12)) {
                ctx.request_repaint();
            }
        }
        let dt = ctx.input(|i| i.stable_dt) as f64;
        if let Some(index) = self.persisted.playback.advance(&self.timeline, dt) {
            self.timeline.current = index;
        }
        if let Some(index) = self.timeline.seek_request.take() {
            self.seek(index);
        }
        self.schedule();
        if let Some(session) = &self.session {
            session
                .loader
                .max_texture_side
                .store(ctx.input(|i| i.max_texture_side), std::sync::atomic::Ordering::Relaxed);
        }
        if self.persisted.playback.playing || self.opening.is_some() {
            ctx.request_repaint();
        }
        self.screenshot(ctx);
    }

    /// The window's contents.
    fn frame_ui(&mut self, ui: &mut Ui) {
        egui::Panel::top("menu").show(ui, |ui| self.menu(ui));
        let loading = self
            .session
            .as_ref()
            .is_some_and(|s| s.shown.as_ref().is_none_or(|f| f.frame.index != self.timeline.current))
            || self.opening.is_some();
        let mut seek = None;
        egui::Panel::bottom("timeline").show(ui, |ui| {
            let topics = self.session.as_ref().map_or(&[][..], |s| &s.info.topics[..]);
            seek = timeline::ui(ui, &mut self.persisted.playback, &self.timeline, topics, loading);
            if seek.is_none() {
                seek = timeline::keyboard(ui, &mut self.persisted.playback, &self.timeline);
            }
        });
        if let Some(index) = seek {
            self.seek(index);
        }
        self.status_panel(ui);
        self.plugins_ui(ui);
        for plugin in &mut self.plugins {
            for job in plugin.take_jobs() {
                let wake = ui.ctx().clone();
                self.jobs.run(job, move || wake.request_repaint());
            }
        }
        self.open_dialog(ui.ctx());
        #[cfg(not(target_arch = "wasm32"))]
        self.export.show(ui.ctx());
        #[cfg(target_arch = "wasm32")]
        if let Some(session) = &self.session
            && let Some(frame) = &session.shown
        {
            crate::web::frame_shown(&session.info.name, frame.frame.index, self.panorama_rect);
        }
        if let Some(index) = self.timeline.seek_request.take() {
            self.seek(index);
        }
    }

    fn seek(&mut self, index: usize) {
        if self.timeline.is_empty() {
            return;
        }
        self.timeline.current = index.min(self.timeline.len() - 1);
        self.persisted.playback.clock_s = self.timeline.seconds_of(self.timeline.current);
        self.schedule();
    }
}

#[cfg(test)]
mod tests {
    use std::path::Path;

    use egui_kittest::Harness;
    use egui_kittest::kittest::Queryable as _;

    use super::*;

    /// The window on `path`, stepped until a label containing `wanted` shows (or about 30 s pass).
    fn open_and_wait_for(path: &Path, wanted: &str) -> Harness<'static, ViewerApp> {
        open_source_and_wait_for(Source::Path(path.to_owned()), wanted)
    }

    /// [`open_and_wait_for`] of a file or of bytes in memory (the browser build's way in).
    fn open_source_and_wait_for(source: Source, wanted: &str) -> Harness<'static, ViewerApp> {
        let startup = Startup {
            file: None,
            first_frame: 0,
            screenshot: None,
            cache_bytes: 64 << 20,
            workers: 1,
            fresh: true,
        };
        let app = ViewerApp::with_storage(&egui::Context::default(), None, startup);
        let mut h = Harness::builder().with_size(egui::vec2(1200.0, 800.0)).build_ui_state(
            |ui, app: &mut ViewerApp| {
                app.frame_logic(ui.ctx());
                app.frame_ui(ui);
            },
            app,
        );
        let ctx = h.ctx.clone();
        h.state_mut().open_source(&ctx, source);
        for _ in 0..1500 {
            h.step();
            if h.query_by_label_contains(wanted).is_some() {
                break;
            }
            std::thread::sleep(std::time::Duration::from_millis(20));
        }
        h
    }

    fn sample_walk() -> PathBuf {
        Path::new(env!("CARGO_MANIFEST_DIR")).join("..").join(super::super::SAMPLE_WALK)
    }

    /// Writes `bytes` to `dir/name`.
    fn write_file(dir: &Path, name: &str, bytes: &[u8]) -> PathBuf {
        let path = dir.join(name);
        std::fs::write(&path, bytes).unwrap();
        path
    }

    #[test]
    fn a_non_mcap_file_shows_the_error_panel_with_the_reason() {
        let dir = tempfile::tempdir().unwrap();
        let path = write_file(dir.path(), "notes.mcap", b"these are not the bytes of a recording\n");
        let h = open_and_wait_for(&path, "Could not open the recording");
        h.get_by_label("Could not open the recording");
        h.get_by_label_contains("not an MCAP file");
        h.get_by_label(&path.display().to_string());
        assert!(h.state().session.is_none());
        assert_eq!(h.state().error.as_ref().map(|(p, _)| p), Some(&path));
    }

    #[test]
    fn a_file_cut_before_its_first_message_shows_the_error_panel_with_the_reason() {
        let walk = std::fs::read(sample_walk()).unwrap();
        let dir = tempfile::tempdir().unwrap();
        let path = write_file(dir.path(), "cut.mcap", &walk[..200]);
        let h = open_and_wait_for(&path, "Could not open the recording");
        h.get_by_label("Could not open the recording");
        // The reason names the damage, not only the missing panorama topic.
        let reason = &h.state().error.as_ref().expect("an error").1.to_string();
        assert!(
            reason.starts_with("truncated: recovered the first") && reason.contains("/pano/image"),
            "{reason}"
        );
        h.get_by_label(reason);
        assert!(h.state().session.is_none());
    }

    #[test]
    fn a_truncated_walk_opens_what_it_can_and_says_it_is_damaged() {
        let walk = std::fs::read(sample_walk()).unwrap();
        let dir = tempfile::tempdir().unwrap();
        let path = write_file(dir.path(), "half.mcap", &walk[..walk.len() / 2]);
        let h = open_and_wait_for(&path, "showing what could be read");
        h.get_by_label("The recording is damaged; showing what could be read");
        h.get_by_label_contains("truncated: recovered the first");
        assert!(h.state().error.is_none());
        let frames = h.state().timeline.len();
        assert!(frames > 0, "the readable half keeps its frames");
        assert!(h.query_by_label("Could not open the recording").is_none());
    }

    /// What the browser page does with a dropped, picked or fetched file: the same recording opened from
    /// bytes shows the same frames, and bytes that are not a recording get the error panel.
    #[test]
    fn a_recording_in_memory_opens_like_the_file() {
        let walk = std::fs::read(sample_walk()).unwrap();
        let source = Source::Bytes { name: "walk_clean.mcap".into(), bytes: walk };
        let mut h = open_source_and_wait_for(source, "frame 1 / 100");
        for _ in 0..1500 {
            if h.state().session.as_ref().is_some_and(|s| s.shown.is_some()) {
                break;
            }
            h.step();
            std::thread::sleep(std::time::Duration::from_millis(20));
        }
        let session = h.state().session.as_ref().expect("opened");
        assert_eq!(session.info.name, "walk_clean.mcap");
        assert_eq!(h.state().timeline.len(), 100);
        assert!(session.shown.as_ref().is_some_and(|f| f.frame.index == 0));
        // Bytes have no path to remember among the recent files.
        assert!(h.state().persisted.recent.is_empty());

        let junk = Source::Bytes { name: "junk.mcap".into(), bytes: b"not a recording".to_vec() };
        let h = open_source_and_wait_for(junk, "Could not open the recording");
        h.get_by_label_contains("not an MCAP file");
        assert!(h.state().session.is_none());
    }
}
