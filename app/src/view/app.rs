//! The viewer window: the app's state and its per-frame flow (replies, playback, scheduling, then the
//! chrome and the plugins); menus, layout, persistence, status, frames and screenshot are its modules.
//! Paints nothing itself beyond chrome; the plugins draw the data.

#[cfg(not(target_arch = "wasm32"))]
mod bench;
mod frames;
mod layout;
mod menu;
mod persist;
mod screenshot;
mod status;

use std::path::PathBuf;
use std::sync::mpsc::{Receiver, Sender};
use std::sync::{Arc, Mutex};

use egui::{Color32, Ui};
use viewer_plugins::{TextureCache, Timeline, ViewerPlugin};

use super::loader::{self, Reply, Source};
#[cfg(not(target_arch = "wasm32"))]
use super::predict::{LivePrediction, Prediction};
use super::timeline;
use frames::Session;
use persist::Persisted;
use screenshot::ScreenshotState;

#[cfg(not(target_arch = "wasm32"))]
pub use bench::BenchPlan;

/// Options from the command line.
#[derive(Debug, Clone, Default)]
pub struct Startup {
    pub file: Option<PathBuf>,
    pub first_frame: usize,
    pub screenshot: Option<PathBuf>,
    pub cache_bytes: usize,
    pub workers: usize,
    /// Reset the remembered layout and settings.
    pub fresh: bool,
    /// `--scrub-bench` / `--playback-bench`: measure, print, close.
    #[cfg(not(target_arch = "wasm32"))]
    pub bench: Option<BenchPlan>,
    /// `--weights`: the model run on the frame shown when the recording carries no prediction.
    #[cfg(not(target_arch = "wasm32"))]
    pub live_model: Option<Arc<super::predict::LiveModel>>,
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
    /// How wide the views showed the panorama last UI frame (what the loader decodes for).
    pano_need: viewer_plugins::texture::PanoNeed,
    /// The frame the last UI pass drew (on screen now).
    on_screen: Option<usize>,
    /// The frames around the cursor wait for the current one to be on screen (see `schedule`): the next
    /// pass posts them.
    prefetch_held: bool,
    #[cfg(not(target_arch = "wasm32"))]
    bench: Option<bench::Bench>,
    /// `--weights`: the model predicting the frame shown, and what it predicted.
    #[cfg(not(target_arch = "wasm32"))]
    live: Option<LivePrediction>,
}

impl std::fmt::Debug for ViewerApp {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("ViewerApp").field("plugins", &self.plugins.len()).finish_non_exhaustive()
    }
}

impl ViewerApp {
    pub fn new(cc: &eframe::CreationContext<'_>, startup: Startup) -> Self {
        clear_behind_panels(&cc.egui_ctx);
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
            pano_need: frames::FIRST_NEED,
            on_screen: None,
            prefetch_held: false,
            #[cfg(not(target_arch = "wasm32"))]
            bench: startup.bench.map(bench::Bench::new),
            #[cfg(not(target_arch = "wasm32"))]
            live: startup.live_model.map(|model| {
                let wake = ctx.clone();
                LivePrediction::start(model, move || wake.request_repaint())
            }),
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

/// The panels' fill of each theme, which the window is cleared to instead (see [`clear_behind_panels`]).
fn panel_fill(visuals: &egui::Visuals) -> Color32 {
    let theme = if visuals.dark_mode { egui::Theme::Dark } else { egui::Theme::Light };
    theme.default_visuals().panel_fill
}

/// The panels tile the window, and each painted its fill: a second full-window layer that a software
/// renderer (Mesa's llvmpipe, lavapipe) shades pixel by pixel, textured and blended, every frame. Clearing
/// the window to the panels' colour ([`eframe::App::clear_color`]) is nearly free, so the panels are made
/// transparent and the renderer's clear is their background. Only for a real window: the test harness clears
/// to transparent, so its pictures keep the painted panels.
fn clear_behind_panels(ctx: &egui::Context) {
    ctx.all_styles_mut(|style| style.visuals.panel_fill = Color32::TRANSPARENT);
}

impl eframe::App for ViewerApp {
    fn clear_color(&self, visuals: &egui::Visuals) -> [f32; 4] {
        panel_fill(visuals).to_normalized_gamma_f32()
    }

    fn logic(&mut self, ctx: &egui::Context, _frame: &mut eframe::Frame) {
        #[cfg(not(target_arch = "wasm32"))]
        self.bench_logic(ctx, _frame.info().cpu_usage.map(|s| s as f64 * 1e3));
        self.frame_logic(ctx);
    }

    fn ui(&mut self, ui: &mut Ui, _frame: &mut eframe::Frame) {
        self.frame_ui(ui);
        #[cfg(not(target_arch = "wasm32"))]
        self.bench_painted(ui.ctx());
    }

    fn save(&mut self, storage: &mut dyn eframe::Storage) {
        self.persisted.save(storage, &self.plugins);
    }
}

impl ViewerApp {
    /// Once per frame before the UI: background replies, dropped files, playback, scheduling.
    fn frame_logic(&mut self, ctx: &egui::Context) {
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
        let now_s = ctx.input(|i| i.time);
        if let Some(index) = self.persisted.playback.advance_to(&self.timeline, now_s) {
            self.timeline.current = index;
        }
        if let Some(index) = self.timeline.seek_request.take() {
            self.seek(ctx, index);
        }
        // The loader wakes the window only for the cursor's frame; told before the drain, so a frame that
        // came without waking it is taken in here.
        if let Some(session) = &self.session {
            session.loader.await_frame(self.timeline.current);
        }
        self.drain(ctx);
        self.schedule();
        #[cfg(not(target_arch = "wasm32"))]
        self.live_prediction();
        if let Some(session) = &self.session {
            session
                .loader
                .max_texture_side
                .store(ctx.input(|i| i.max_texture_side), std::sync::atomic::Ordering::Relaxed);
        }
        if self.opening.is_some() {
            ctx.request_repaint();
        }
        // Playing, the next pass is when the cursor moves on; a decoded frame's arrival wakes one sooner.
        if let Some(s) = self.persisted.playback.until_next_frame_s(&self.timeline) {
            ctx.request_repaint_after(std::time::Duration::from_secs_f64(s + 0.001));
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
            self.seek(&ui.ctx().clone(), index);
        }
        self.status_panel(ui);
        #[cfg(not(target_arch = "wasm32"))]
        self.prediction_panel(ui);
        self.plugins_ui(ui);
        // What this pass drew: on screen from the next pass on.
        self.on_screen = self.session.as_ref().and_then(|s| s.shown.as_ref()).map(|f| f.frame.index);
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
            self.seek(&ui.ctx().clone(), index);
        }
        if let Some(need) = viewer_plugins::texture::take_pano_need(ui.ctx()) {
            self.pano_need = need;
        }
        if self.prefetch_held {
            ui.ctx().request_repaint();
        }
    }

    /// Moves the cursor to frame `index`; paused, waits a little for it to decode (see
    /// `frames::SEEK_WAIT`) so that this pass draws it.
    fn seek(&mut self, ctx: &egui::Context, index: usize) {
        if self.timeline.is_empty() {
            return;
        }
        self.timeline.current = index.min(self.timeline.len() - 1);
        self.persisted.playback.clock_s = self.timeline.seconds_of(self.timeline.current);
        self.schedule();
        #[cfg(not(target_arch = "wasm32"))]
        self.await_current(ctx);
        #[cfg(target_arch = "wasm32")]
        let _ = ctx;
    }
}

/// `--weights`: the frame shown predicted live, merged into the cache and the scores.
#[cfg(not(target_arch = "wasm32"))]
impl ViewerApp {
    /// Sets live prediction up for the recording just opened (its transforms; none are made when it carries
    /// predictions). Called by `start_session`.
    fn predict_recording(&mut self, opened: &loader::Opened) {
        let Some(live) = &mut self.live else { return };
        let bev_pred = recording::frames::Topics::default().bev_pred;
        let recorded = opened.topics.iter().any(|t| t.topic == bev_pred && t.message_count > 0);
        let context = super::predict::RecordingContext {
            tf: opened.tf.clone(),
            scans: Some((opened.recording.clone(), opened.frames.clone())),
        };
        live.set_recording(Arc::new(context), recorded);
    }

    /// Merges the predictions that came back and asks for the current frame when it has none.
    fn live_prediction(&mut self) {
        let (Some(live), Some(session)) = (&mut self.live, &mut self.session) else { return };
        let current = self.timeline.current;
        while let Some(Prediction { index, frame }) = live.poll() {
            match frame {
                Ok(predicted) => {
                    let score = live.keep(index, &predicted);
                    if let Some(slot) = session.info.scores.get_mut(index) {
                        *slot = score;
                    }
                    // Onto the frame as cached now: a sharper decode may have come in meanwhile.
                    let frame = session
                        .cache
                        .peek(index)
                        .and_then(|cached| live.merged(index, cached))
                        .unwrap_or(predicted);
                    if session.shown.as_ref().is_some_and(|f| f.frame.index == index) {
                        session.shown = Some(frame.clone());
                    }
                    session.cache.insert(index, frame, current);
                }
                Err(err) => {
                    live.failed.insert(index, err);
                }
            }
        }
        // The recording's scoring run may post "no score" for a frame after its prediction came back.
        for (index, score) in live.scores() {
            if let Some(slot @ None) = session.info.scores.get_mut(index) {
                *slot = Some(score.clone());
            }
        }
        let Some(frame) = session.cache.get(current) else { return };
        if !live.wants(current, &frame) {
            return;
        }
        // A frame decoded again (the cache had let it go) gets its prediction back; a new one is asked for.
        match live.merged(current, &frame) {
            Some(merged) => {
                session.cache.insert(current, merged.clone(), current);
                session.shown = Some(merged);
            }
            None => live.ask(current, frame),
        }
    }

    /// One line on the live prediction: the frame being predicted, why the model failed, or whose
    /// predictions are shown.
    fn prediction_panel(&self, ui: &mut Ui) {
        let (Some(live), Some(_)) = (&self.live, &self.session) else { return };
        let path = &live.model.weights_path;
        let weights =
            path.file_name().map_or_else(|| path.display().to_string(), |n| n.to_string_lossy().into());
        egui::Panel::top("prediction").show(ui, |ui| {
            ui.horizontal(|ui| {
                if let Some(err) = live.predictor.failure() {
                    ui.colored_label(ERROR_TEXT, format!("live prediction stopped: {err}"));
                } else if live.recorded {
                    ui.weak(format!("the recording carries predictions: showing those, not {weights}'s"));
                } else if let Some(err) = live.failed.get(&self.timeline.current) {
                    let index = self.timeline.current;
                    ui.colored_label(ERROR_TEXT, format!("the model failed on frame {}: {err}", index + 1));
                } else if let Some(index) = live.predictor.busy() {
                    ui.spinner();
                    ui.label(format!("predicting frame {} with {weights}…", index + 1));
                } else {
                    let seconds = live.model.accumulate_s();
                    let depth = if seconds > 0.0 {
                        format!("the scans of the last {seconds} s")
                    } else {
                        "its own scan".to_string()
                    };
                    ui.weak(format!(
                        "predictions by {weights}, made live from each frame's panorama and {depth}"
                    ));
                }
            });
        });
    }
}

/// Text of an error line.
#[cfg(not(target_arch = "wasm32"))]
const ERROR_TEXT: egui::Color32 = egui::Color32::from_rgb(255, 140, 140);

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
        let startup = Startup { cache_bytes: 64 << 20, workers: 1, fresh: true, ..Default::default() };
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

    /// Steps `h` until `done` holds (or about 30 s pass); whether it did.
    fn step_until(h: &mut Harness<'static, ViewerApp>, done: impl Fn(&ViewerApp) -> bool) -> bool {
        for _ in 0..1500 {
            if done(h.state()) {
                return true;
            }
            h.step();
            std::thread::sleep(std::time::Duration::from_millis(20));
        }
        done(h.state())
    }

    /// A panorama wider than the panel decodes at a DCT scale; zooming in swaps in the part in view at full
    /// resolution (decoded in the background: the window keeps stepping meanwhile).
    #[test]
    fn zooming_in_swaps_in_the_full_resolution_panorama() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("wide.mcap");
        crate::synth::run(crate::synth::SynthArgs {
            out: path.clone(),
            seed: 5,
            seconds: 0.2,
            pano_width: 2048,
            bev_cells: 50,
            bev_res: 0.2,
            miscalibrate: None,
            drift_deg: 0.0,
            lidar_rate: 20_000,
            jpeg_quality: 85,
            ..crate::synth::SynthArgs::defaults()
        })
        .unwrap();
        let mut h = open_and_wait_for(&path, "frame 1 /");
        let shown = |app: &ViewerApp| app.session.as_ref().and_then(|s| s.shown.clone());
        assert!(step_until(&mut h, |app| shown(app).is_some()), "the first frame decodes");
        // Settled: decoded at least as wide as the panel asks (the first frame may come before the views
        // said their size).
        assert!(
            step_until(&mut h, |app| shown(app).is_some_and(|f| f.texture_width() >= app.pano_need.fit_px))
        );
        let first = shown(h.state()).unwrap();
        let need = h.state().pano_need;
        assert!(need.fit_px < 1024, "the panel is narrower than half the panorama: {need:?}");
        assert!(first.decode_denominator >= 2, "decoded at 1/{}", first.decode_denominator);
        assert!(first.texture_width() >= need.fit_px && first.texture_width() < 2048);
        h.state_mut().set_pano_zoom(8.0);
        assert!(
            step_until(&mut h, |app| app.pano_need.shown_px > 2048
                && shown(app).is_some_and(|f| f.sharp_where_shown(&app.pano_need))),
            "the sharp decode arrives"
        );
        let sharp = shown(h.state()).unwrap();
        let need = h.state().pano_need;
        assert!(need.shown_px > 2048, "zoomed 8x: {need:?}");
        assert_eq!(sharp.frame.index, first.frame.index);
        // The texture is the same; over it, the part in view (and a margin) at full resolution.
        assert_eq!(sharp.texture_width(), first.texture_width());
        let detail = sharp.detail.as_ref().expect("a sharper part");
        assert_eq!(detail.denominator, 1);
        let visible =
            viewer_plugins::view_frame::visible_part(need.visible.unwrap(), sharp.pano_size).unwrap();
        assert!(detail.rect_px.contains_rect(visible), "{:?} holds {visible:?}", detail.rect_px);
        assert!(detail.rect_px.width() < 2048.0 / 2.0, "only a part is decoded: {:?}", detail.rect_px);
        assert_eq!(
            [detail.image.size[0] as f32, detail.image.size[1] as f32],
            [detail.rect_px.width(), detail.rect_px.height()]
        );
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

    /// `hpano view FILE --weights W` on a recording without predictions: the frame shown is predicted in the
    /// background, as `hpano infer` predicted it, drawn (the map, and the SDA samples of a picked cell) and
    /// scored against its ground truth. `UPDATE_SNAPSHOTS=1` refreshes tests/snapshots/app_live_prediction.png.
    #[test]
    fn live_weights_predict_the_shown_frame_and_draw_its_sda_samples() {
        const FRAME: usize = 30;
        let dir = tempfile::tempdir().unwrap();
        // The sample walk as it was recorded, before `hpano infer` added its predictions.
        let topics = recording::frames::Topics::default();
        let bare = dir.path().join("walk_unpredicted.mcap");
        let drop = [topics.bev_pred.as_str(), topics.sda.as_str()];
        recording::writer::copy_and_add(&sample_walk(), &bare, &Default::default(), &drop, |_, _| Ok(()))
            .and_then(|writer| writer.finish())
            .unwrap();
        // The committed weights, with the logit adjustment and trace stride the sample walks were inferred with.
        let weights = Path::new(env!("CARGO_MANIFEST_DIR")).join("../sample_logs/tiny.safetensors");
        let model = super::super::predict::LiveModel::load(
            &weights,
            crate::train::LogitAdjust { tau: 1.0 },
            10,
            crate::train::Accumulate::default(),
        )
        .unwrap();
        let startup = Startup {
            first_frame: FRAME,
            cache_bytes: 64 << 20,
            workers: 1,
            fresh: true,
            live_model: Some(Arc::new(model)),
            ..Default::default()
        };
        let app = ViewerApp::with_storage(&egui::Context::default(), None, startup);
        let mut h = Harness::builder().with_size(egui::vec2(1200.0, 800.0)).wgpu().build_ui_state(
            |ui, app: &mut ViewerApp| {
                app.frame_logic(ui.ctx());
                app.frame_ui(ui);
            },
            app,
        );
        let ctx = h.ctx.clone();
        h.state_mut().open(&ctx, bare);
        let shown = |app: &ViewerApp| app.session.as_ref().and_then(|s| s.shown.clone());
        assert!(
            step_until(&mut h, |app| shown(app).is_some_and(|f| f.frame.bev_pred.is_some())),
            "the prediction of the frame shown arrives"
        );
        let frame = shown(h.state()).unwrap();
        assert_eq!(frame.frame.index, FRAME);
        let (pred, trace) =
            (frame.frame.bev_pred.as_ref().unwrap(), frame.frame.sda.as_ref().expect("a trace"));

        // The same prediction and trace as `hpano infer` recorded in the sample walk.
        let walk = pipeline::source::Source::open(&sample_walk()).unwrap();
        let recorded = walk.frame(FRAME).unwrap();
        let (recorded_pred, recorded_trace) = (recorded.bev_pred.unwrap(), recorded.sda.unwrap());
        assert_eq!((pred.rows, pred.cols), (recorded_pred.rows, recorded_pred.cols));
        assert_eq!(pred.labels, recorded_pred.labels);
        assert_eq!(trace.queries.len(), recorded_trace.queries.len());
        assert!(
            trace.queries.iter().zip(&recorded_trace.queries).all(|(a, b)| (a.row, a.col) == (b.row, b.col))
        );

        // Scored against the frame's ground truth, for the metrics view.
        let session = h.state().session.as_ref().unwrap();
        let gt = frame.frame.bev_gt.as_ref().expect("the walk has ground truth");
        let expected = viewer_plugins::FrameScore::from_maps(FRAME, frame.frame.stamp_ns, gt, pred).unwrap();
        assert_eq!(session.info.scores[FRAME], Some(expected));
        assert!(session.cache.contains(FRAME));
        // The weights were trained with 0.5 s of scans (`hpano.accumulate_s`), so the live depth uses them too.
        h.get_by_label(
            "predictions by tiny.safetensors, made live from each frame's panorama and the scans of the last 0.5 s",
        );

        // The SDA samples of a traced cell ahead-right of the robot, in the panorama and the sphere.
        let layer = viewer_plugins::sda::layer_to_show(trace, None).unwrap();
        let target = (0.35 * pred.rows as f32, 0.65 * pred.cols as f32);
        let cell = trace
            .queries
            .iter()
            .filter(|q| q.layer == layer)
            .map(|q| (q.row, q.col))
            .min_by(|a, b| {
                let d = |c: &(u32, u32)| (c.0 as f32 - target.0).hypot(c.1 as f32 - target.1);
                d(a).total_cmp(&d(b))
            })
            .unwrap();
        h.state_mut().persisted.selection.bev_cell = Some(cell);
        for _ in 0..5 {
            h.step();
        }
        assert!(shown(h.state()).is_some_and(|f| f.frame.bev_pred.is_some() && f.frame.sda.is_some()));
        // The views draw them (none says the frame has none).
        assert!(
            h.query_all_by_label_contains("no prediction in this frame").next().is_none(),
            "the BEV view's map"
        );
        assert!(
            h.query_all_by_label_contains("no SDA trace in this frame").next().is_none(),
            "the SDA samples"
        );
        h.get_by_label_contains("selected (");
        // lavapipe is deterministic on one machine; allow small differences across Mesa versions.
        let options = egui_kittest::SnapshotOptions::new()
            .threshold(1.0)
            .max_failed_pixels(400)
            .output_path(concat!(env!("CARGO_MANIFEST_DIR"), "/../tests/snapshots"));
        h.snapshot_options("app_live_prediction", &options);
    }
}
