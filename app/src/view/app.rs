//! The viewer window: menu (File > Open, recent files, drag and drop), the plugin layout (resizable
//! panels, remembered between runs), the timeline, the error panel and the frame cache fed by the loader.
//! Paints nothing itself beyond chrome; the plugins draw the data.

use std::collections::BTreeMap;
use std::path::PathBuf;
use std::sync::mpsc::{Receiver, Sender};
use std::sync::{Arc, Mutex};

use egui::{Color32, RichText, Ui};
use viewer_plugins::{
    RecordingInfo, Selection, TextureCache, Timeline, ViewFrame, ViewerContext, ViewerPlugin,
};

use super::loader::{self, FrameCache, Loader, Reply, Source};
use super::timeline::{self, Playback};

const STORAGE_KEY: &str = "hpano_viewer";
const MAX_RECENT: usize = 8;

/// Where a plugin sits in the window.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub enum Slot {
    Left,
    Right,
    Top,
    CentreLeft,
    Centre,
    Hidden,
}

impl Slot {
    const ALL: [Slot; 6] = [Slot::Top, Slot::CentreLeft, Slot::Centre, Slot::Left, Slot::Right, Slot::Hidden];

    fn label(self) -> &'static str {
        match self {
            Slot::Left => "left panel",
            Slot::Right => "right panel",
            Slot::Top => "top",
            Slot::CentreLeft => "centre left",
            Slot::Centre => "centre",
            Slot::Hidden => "hidden",
        }
    }
}

fn default_slot(id: &str) -> Slot {
    match id {
        "panorama" => Slot::Top,
        "sphere" => Slot::CentreLeft,
        "bev" => Slot::Centre,
        "metrics" => Slot::Right,
        "calib" => Slot::Hidden,
        _ => Slot::Left,
    }
}

/// What survives between runs (egui remembers the panel sizes itself).
#[derive(Debug, Default, serde::Serialize, serde::Deserialize)]
#[serde(default)]
struct Persisted {
    recent: Vec<PathBuf>,
    /// Plugin id -> slot.
    layout: BTreeMap<String, Slot>,
    /// Plugin id -> its settings (JSON).
    plugin_settings: BTreeMap<String, String>,
    playback: Playback,
    selection: Selection,
}

/// A recording shown in the window.
struct Session {
    loader: Loader,
    cache: FrameCache,
    /// The frame on screen (the last one decoded if the wanted one is not ready yet).
    shown: Option<Arc<ViewFrame>>,
    info: RecordingInfo,
    last_inspect: Option<(String, u64)>,
    last_decode_ms: f64,
}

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
    error: Option<(PathBuf, String)>,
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

#[derive(Debug, Default, PartialEq)]
enum ScreenshotState {
    #[default]
    Waiting,
    Requested,
    Saved(Result<(), String>),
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
        let mut persisted: Persisted = match (storage, startup.fresh) {
            (Some(storage), false) => eframe::get_value(storage, STORAGE_KEY).unwrap_or_default(),
            _ => Persisted::default(),
        };
        if startup.fresh {
            // egui's own remembered state (panel sizes) goes too.
            ctx.memory_mut(|memory| *memory = Default::default());
        }
        let mut plugins = viewer_plugins::registry();
        for plugin in &mut plugins {
            if let Some(json) = persisted.plugin_settings.get(plugin.id()) {
                plugin.load_settings(json);
            }
            persisted.layout.entry(plugin.id().to_owned()).or_insert_with(|| default_slot(plugin.id()));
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

    /// Files only: bytes from a browser page cannot be opened again by name.
    fn remember_recent(&mut self, path: &std::path::Path) {
        if !path.is_file() {
            return;
        }
        let path = std::fs::canonicalize(path).unwrap_or_else(|_| path.to_owned());
        self.persisted.recent.retain(|p| p != &path);
        self.persisted.recent.insert(0, path);
        self.persisted.recent.truncate(MAX_RECENT);
    }

    /// Drains the background replies.
    fn drain(&mut self, ctx: &egui::Context) {
        while let Ok(reply) = self.replies_rx.try_recv() {
            match reply {
                Reply::Opened(result, path) => {
                    if self.opening.as_ref() != Some(&path) {
                        continue;
                    }
                    self.opening = None;
                    match *result {
                        Ok(opened) => {
                            self.remember_recent(&path);
                            if !opened.lossy_damage.is_empty() {
                                self.damaged = Some((path.clone(), opened.lossy_damage.clone()));
                            }
                            #[cfg(not(target_arch = "wasm32"))]
                            self.export.set_recording(&path, opened.recording.clone());
                            self.jobs.set_recording(&opened);
                            let wake_ctx = ctx.clone();
                            let wake: Arc<dyn Fn() + Send + Sync> =
                                Arc::new(move || wake_ctx.request_repaint());
                            let loader =
                                Loader::new(&opened, self.startup.workers, self.replies_tx.clone(), wake);
                            loader.max_texture_side.store(
                                ctx.input(|i| i.max_texture_side),
                                std::sync::atomic::Ordering::Relaxed,
                            );
                            let stamps = opened.frames.entries.iter().map(|e| e.stamp_ns).collect();
                            self.timeline = Timeline::new(stamps);
                            self.timeline.current =
                                self.startup.first_frame.min(self.timeline.len().saturating_sub(1));
                            self.startup.first_frame = 0;
                            self.persisted.playback.clock_s = self.timeline.seconds_of(self.timeline.current);
                            let info = RecordingInfo {
                                name: path.file_name().map_or_else(
                                    || path.display().to_string(),
                                    |n| n.to_string_lossy().into_owned(),
                                ),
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
                        Err(reason) => {
                            self.error = Some((path, reason));
                        }
                    }
                }
                Reply::Frame { index, result, decode_ms } => {
                    let Some(session) = &mut self.session else { continue };
                    match result {
                        Ok(frame) => {
                            session.last_decode_ms = decode_ms;
                            session.cache.insert(index, frame, self.timeline.current);
                        }
                        Err(reason) => {
                            session.info.damage.push(format!("frame {index}: {reason}"));
                        }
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

    /// Posts what the loader should decode next: the current frame, then those playback reaches next.
    fn schedule(&mut self) {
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

    fn menu(&mut self, ui: &mut Ui) {
        egui::MenuBar::new().ui(ui, |ui| {
            ui.menu_button("File", |ui| {
                if ui.button("Open…").clicked() {
                    #[cfg(not(target_arch = "wasm32"))]
                    {
                        self.open_dialog = Some(String::new());
                    }
                    #[cfg(target_arch = "wasm32")]
                    crate::web::pick_file();
                    ui.close();
                }
                #[cfg(not(target_arch = "wasm32"))]
                ui.menu_button("Recent", |ui| {
                    if self.persisted.recent.is_empty() {
                        ui.label("none yet");
                    }
                    for path in self.persisted.recent.clone() {
                        if ui.button(path.display().to_string()).clicked() {
                            self.open(ui.ctx(), path);
                            ui.close();
                        }
                    }
                });
                #[cfg(not(target_arch = "wasm32"))]
                self.export.menu_button(ui);
                #[cfg(target_arch = "wasm32")]
                ui.add_enabled(false, egui::Button::new("Export to Rerun…")).on_disabled_hover_text(
                    "the desktop app's (hpano export FILE --out FILE.rrd); \
                     calibration files download from the calibration panel",
                );
                #[cfg(not(target_arch = "wasm32"))]
                if ui.button("Quit").clicked() {
                    ui.ctx().send_viewport_cmd(egui::ViewportCommand::Close);
                }
            });
            ui.menu_button("View", |ui| {
                for plugin in &self.plugins {
                    let slot = self.persisted.layout.entry(plugin.id().to_owned()).or_insert(Slot::Hidden);
                    ui.menu_button(plugin.name(), |ui| {
                        for s in Slot::ALL {
                            ui.radio_value(slot, s, s.label());
                        }
                    });
                }
                if ui.button("Reset layout").clicked() {
                    for plugin in &self.plugins {
                        self.persisted.layout.insert(plugin.id().to_owned(), default_slot(plugin.id()));
                    }
                    ui.close();
                }
            });
            ui.menu_button("Help", |ui| {
                ui.label("space: play / pause\nleft / right arrow: previous / next frame\nHome / End: first / last frame");
                ui.label("drop an .mcap file on the window to open it");
                ui.label("panorama: scroll to zoom, drag to pan, double-click to reset");
                ui.label("sphere: drag to orbit, scroll to zoom; BEV: click a cell");
            });
            if let Some(session) = &self.session {
                ui.separator();
                ui.label(RichText::new(&session.info.name).strong());
                if let Some(frame) = &session.shown {
                    for warning in &frame.frame.warnings {
                        ui.colored_label(Color32::YELLOW, warning);
                    }
                }
                if !session.info.damage.is_empty() {
                    ui.colored_label(Color32::YELLOW, format!("{} problem(s)", session.info.damage.len()))
                        .on_hover_text(session.info.damage.join("\n"));
                }
                ui.label(format!(
                    "cache {} frames / {} MiB, decode {:.0} ms",
                    session.cache.len(),
                    session.cache.bytes() >> 20,
                    session.last_decode_ms
                ));
            }
        });
    }

    fn open_dialog(&mut self, ctx: &egui::Context) {
        let Some(mut text) = self.open_dialog.take() else { return };
        let mut keep = true;
        let mut open = None;
        egui::Window::new("Open recording").collapsible(false).show(ctx, |ui| {
            ui.label("path of an MCAP file (or drop one on the window)");
            let edit = ui.text_edit_singleline(&mut text);
            let enter = edit.lost_focus() && ui.input(|i| i.key_pressed(egui::Key::Enter));
            ui.horizontal(|ui| {
                if ui.button("Open").clicked() || enter {
                    open = Some(PathBuf::from(text.trim()));
                }
                if ui.button("Cancel").clicked() {
                    keep = false;
                }
            });
        });
        if let Some(path) = open {
            self.open(ctx, path);
        } else if keep {
            self.open_dialog = Some(text);
        }
    }

    fn error_panel(&mut self, ui: &mut Ui) {
        let Some((path, reason)) = &self.error else { return };
        let (path, reason) = (path.clone(), reason.clone());
        egui::Frame::new().fill(Color32::from_rgb(60, 20, 20)).inner_margin(12.0).corner_radius(4.0).show(
            ui,
            |ui| {
                ui.heading(RichText::new("Could not open the recording").color(Color32::WHITE));
                ui.label(RichText::new(path.display().to_string()).monospace());
                ui.label(RichText::new(&reason).color(Color32::from_rgb(255, 180, 180)));
                ui.horizontal(|ui| {
                    if ui.button("Open another…").clicked() {
                        self.open_dialog = Some(String::new());
                    }
                    if ui.button("Dismiss").clicked() {
                        self.error = None;
                    }
                });
            },
        );
    }

    /// What opening had to work around, so that missing frames are explained (dismissable).
    fn damage_panel(&mut self, ui: &mut Ui) {
        let Some((path, damage)) = &self.damaged else { return };
        let mut dismiss = false;
        egui::Frame::new().fill(Color32::from_rgb(60, 50, 10)).inner_margin(8.0).corner_radius(4.0).show(
            ui,
            |ui| {
                ui.horizontal(|ui| {
                    ui.label(
                        RichText::new("The recording is damaged; showing what could be read")
                            .color(Color32::WHITE)
                            .strong(),
                    );
                    ui.label(RichText::new(path.display().to_string()).monospace());
                    dismiss = ui.button("Dismiss").clicked();
                });
                for reason in damage {
                    ui.label(RichText::new(reason).color(Color32::from_rgb(255, 230, 150)));
                }
            },
        );
        if dismiss {
            self.damaged = None;
        }
    }

    fn plugins_ui(&mut self, ui: &mut Ui) {
        let Self { plugins, persisted, session, timeline, textures, panorama_rect, .. } = self;
        let empty = RecordingInfo::default();
        let (frame, info) = match session {
            Some(s) => (s.shown.as_deref(), &s.info),
            None => (None, &empty),
        };
        let slot_of = |id: &str| persisted.layout.get(id).copied().unwrap_or(Slot::Hidden);
        let used = |slot: Slot| plugins.iter().any(|p| slot_of(p.id()) == slot);
        let (left, right, top, centre_left) =
            (used(Slot::Left), used(Slot::Right), used(Slot::Top), used(Slot::CentreLeft));
        let mut show =
            |ui: &mut Ui, slot: Slot, persisted_selection: &mut Selection, timeline: &mut Timeline| {
                let mut first = true;
                for plugin in plugins.iter_mut().filter(|p| slot_of(p.id()) == slot) {
                    if !first {
                        ui.separator();
                    }
                    first = false;
                    let shown = ui.push_id(plugin.id(), |ui| {
                        ui.strong(plugin.name());
                        let mut ctx = ViewerContext {
                            frame,
                            timeline,
                            selection: persisted_selection,
                            recording: info,
                            textures: &mut *textures,
                        };
                        plugin.ui(ui, &mut ctx);
                    });
                    if plugin.id() == "panorama" {
                        *panorama_rect = Some(shown.response.rect);
                    }
                }
            };
        let selection = &mut persisted.selection;
        // Side panels grow to their widest content (a plot legend, a row of links) unless capped; the
        // panorama and the BEV maps need the middle.
        let side_max = (ui.available_width() * 0.28).max(200.0);
        if left {
            egui::Panel::left("slot_left").resizable(true).default_size(300.0).max_size(side_max).show(
                ui,
                |ui| {
                    egui::ScrollArea::vertical()
                        .id_salt("left_scroll")
                        .show(ui, |ui| show(ui, Slot::Left, selection, timeline));
                },
            );
        }
        if right {
            egui::Panel::right("slot_right").resizable(true).default_size(340.0).max_size(side_max).show(
                ui,
                |ui| {
                    egui::ScrollArea::vertical()
                        .id_salt("right_scroll")
                        .show(ui, |ui| show(ui, Slot::Right, selection, timeline));
                },
            );
        }
        if top {
            let height = ui.available_height() * 0.55;
            egui::Panel::top("slot_top").resizable(true).default_size(height).min_size(120.0).show(
                ui,
                |ui| {
                    // Claim the panel's size so that it is kept (and remembered) before the content grows.
                    ui.set_min_size(ui.available_size());
                    show(ui, Slot::Top, selection, timeline)
                },
            );
        }
        if centre_left {
            // The BEV view beside it shows three maps side by side: give it the larger share.
            let width = ui.available_width() * 0.36;
            egui::Panel::left("slot_centre_left").resizable(true).default_size(width).min_size(160.0).show(
                ui,
                |ui| {
                    // Claim the panel's size so that it is kept (and remembered) before the content grows.
                    ui.set_min_size(ui.available_size());
                    show(ui, Slot::CentreLeft, selection, timeline)
                },
            );
        }
        egui::CentralPanel::default().show(ui, |ui| show(ui, Slot::Centre, selection, timeline));
    }

    fn screenshot(&mut self, ctx: &egui::Context) {
        let Some(path) = self.startup.screenshot.clone() else { return };
        let mut state = match self.screenshot.lock() {
            Ok(state) => state,
            Err(_) => return,
        };
        match &*state {
            ScreenshotState::Waiting => {
                let ready =
                    self.session.as_ref().is_some_and(|s| s.shown.is_some() && s.info.scores_progress >= 1.0);
                if ready || self.error.is_some() {
                    self.frames_shown += 1;
                }
                // A few frames for textures, panel sizes and plots to settle.
                if self.frames_shown >= 10 {
                    *state = ScreenshotState::Requested;
                    let (shared, wake) = (self.screenshot.clone(), ctx.clone());
                    ctx.request_screenshot(move |image| {
                        let result = save_png(&path, &image);
                        if let Ok(mut s) = shared.lock() {
                            *s = ScreenshotState::Saved(result);
                        }
                        wake.request_repaint();
                    });
                }
                ctx.request_repaint();
            }
            ScreenshotState::Requested => ctx.request_repaint(),
            ScreenshotState::Saved(result) => {
                match result {
                    Ok(()) => eprintln!(
                        "screenshot saved to {}",
                        self.startup.screenshot.as_ref().map_or(String::new(), |p| p.display().to_string())
                    ),
                    Err(err) => eprintln!("error: screenshot: {err}"),
                }
                ctx.send_viewport_cmd(egui::ViewportCommand::Close);
            }
        }
    }
}

fn save_png(path: &std::path::Path, image: &egui::ColorImage) -> Result<(), String> {
    let [w, h] = image.size;
    let bytes: Vec<u8> = image.pixels.iter().flat_map(|c| c.to_srgba_unmultiplied()).collect();
    image::save_buffer(path, &bytes, w as u32, h as u32, image::ExtendedColorType::Rgba8)
        .map_err(|e| e.to_string())
}

impl eframe::App for ViewerApp {
    fn logic(&mut self, ctx: &egui::Context, _frame: &mut eframe::Frame) {
        self.frame_logic(ctx);
    }

    fn ui(&mut self, ui: &mut Ui, _frame: &mut eframe::Frame) {
        self.frame_ui(ui);
    }

    fn save(&mut self, storage: &mut dyn eframe::Storage) {
        self.persisted.plugin_settings =
            self.plugins.iter().map(|p| (p.id().to_owned(), p.save_settings())).collect();
        eframe::set_value(storage, STORAGE_KEY, &self.persisted);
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
        if self.error.is_some() || self.damaged.is_some() || self.opening.is_some() || self.session.is_none()
        {
            egui::Panel::top("status").show(ui, |ui| {
                self.error_panel(ui);
                self.damage_panel(ui);
                if let Some(path) = &self.opening {
                    ui.horizontal(|ui| {
                        ui.spinner();
                        ui.label(format!("opening {}", path.display()));
                    });
                } else if self.session.is_none() && self.error.is_none() {
                    ui.label("File > Open or drop an MCAP recording on the window");
                }
            });
        }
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
        let reason = &h.state().error.as_ref().expect("an error").1;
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
