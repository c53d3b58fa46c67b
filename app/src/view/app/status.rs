//! The status panel above the plugins: why a recording could not be opened, what damage opening worked
//! around (both dismissable), the file being opened, or how to open one. Shows state; loads nothing.

use egui::{Color32, RichText, Ui};

use super::ViewerApp;

impl ViewerApp {
    /// The status panel, when there is something to say.
    pub(super) fn status_panel(&mut self, ui: &mut Ui) {
        if self.error.is_none() && self.damaged.is_none() && self.opening.is_none() && self.session.is_some()
        {
            return;
        }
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

    fn error_panel(&mut self, ui: &mut Ui) {
        let Some((path, reason)) = &self.error else { return };
        let (path, reason) = (path.clone(), reason.to_string());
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
                    ui.label(RichText::new(reason.to_string()).color(Color32::from_rgb(255, 230, 150)));
                }
            },
        );
        if dismiss {
            self.damaged = None;
        }
    }
}
