//! The menu bar (File: open, recent, export, quit; View: each plugin's slot; Help) with the open
//! recording's summary, and the Open dialog. Asks the app to open files; reads none itself.

use std::path::PathBuf;

use egui::{Color32, RichText, Ui};

use super::ViewerApp;
use super::layout::{Slot, default_slot};

impl ViewerApp {
    pub(super) fn menu(&mut self, ui: &mut Ui) {
        egui::MenuBar::new().ui(ui, |ui| {
            ui.menu_button("File", |ui| self.file_menu(ui));
            ui.menu_button("View", |ui| self.view_menu(ui));
            ui.menu_button("Help", help_menu);
            self.recording_summary(ui);
        });
    }

    fn file_menu(&mut self, ui: &mut Ui) {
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
            "the desktop app's (hpano export FILE --rerun OUT.rrd); \
             calibration files download from the calibration panel",
        );
        #[cfg(not(target_arch = "wasm32"))]
        if ui.button("Quit").clicked() {
            ui.ctx().send_viewport_cmd(egui::ViewportCommand::Close);
        }
    }

    /// A slot chooser per plugin, and the default layout back.
    fn view_menu(&mut self, ui: &mut Ui) {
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
    }

    /// The recording's name, the frame's warnings, the damage count and the cache's state.
    fn recording_summary(&self, ui: &mut Ui) {
        let Some(session) = &self.session else { return };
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
            "cache {} frames / {} MiB, decode {:.0} ms at {} px",
            session.cache.len(),
            session.cache.bytes() >> 20,
            session.last_decode_ms,
            session.last_decode_width
        ))
        .on_hover_text(
            "Frames are decoded at the width the views show the panorama (JPEG: 1/2, 1/4 or 1/8 scale); \
             zooming in decodes the part in view sharper in the background.",
        );
    }

    pub(super) fn open_dialog(&mut self, ctx: &egui::Context) {
        let Some(mut text) = self.open_dialog.take() else { return };
        let mut keep = true;
        let mut open = None;
        egui::Window::new("Open recording").collapsible(false).show(ctx, |ui| {
            ui.label("path of an MCAP file or a rosbag2 bag folder (or drop a file on the window)");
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
}

fn help_menu(ui: &mut Ui) {
    ui.label(
        "space: play / pause\nleft / right arrow: previous / next frame\nHome / End: first / last frame",
    );
    ui.label("drop an .mcap file on the window to open it");
    ui.label("panorama: scroll to zoom, drag to pan, double-click to reset");
    ui.label("sphere: drag to orbit, scroll to zoom; BEV: click a cell");
}
