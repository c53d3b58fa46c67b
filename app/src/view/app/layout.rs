//! Where each plugin sits (the slots: side panels, top, centre) and the drawing of the plugins into the
//! resizable panels. Hands each plugin its context; draws no data itself.

use std::collections::BTreeMap;

use egui::Ui;
use viewer_plugins::{
    RecordingInfo, Selection, TextureCache, Timeline, ViewFrame, ViewerContext, ViewerPlugin,
};

use super::ViewerApp;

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
    pub(super) const ALL: [Slot; 6] =
        [Slot::Top, Slot::CentreLeft, Slot::Centre, Slot::Left, Slot::Right, Slot::Hidden];

    pub(super) fn label(self) -> &'static str {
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

/// The slot of a plugin the layout does not place yet.
pub(super) fn default_slot(id: &str) -> Slot {
    match id {
        "panorama" => Slot::Top,
        "sphere" => Slot::CentreLeft,
        "bev" => Slot::Centre,
        "metrics" => Slot::Right,
        "calib" => Slot::Hidden,
        _ => Slot::Left,
    }
}

/// What drawing the plugins of a slot needs besides the selection and the timeline (which the panels'
/// closures borrow in turn).
struct SlotPainter<'a> {
    plugins: &'a mut [Box<dyn ViewerPlugin>],
    layout: &'a BTreeMap<String, Slot>,
    frame: Option<&'a ViewFrame>,
    info: &'a RecordingInfo,
    textures: &'a mut TextureCache,
    /// Where the panorama plugin was drawn.
    panorama_rect: &'a mut Option<egui::Rect>,
}

impl SlotPainter<'_> {
    fn slot_of(&self, id: &str) -> Slot {
        self.layout.get(id).copied().unwrap_or(Slot::Hidden)
    }

    fn used(&self, slot: Slot) -> bool {
        self.plugins.iter().any(|p| self.slot_of(p.id()) == slot)
    }

    /// The plugins of `slot`, one under the other, each under its name.
    fn show(&mut self, ui: &mut Ui, slot: Slot, selection: &mut Selection, timeline: &mut Timeline) {
        let Self { plugins, layout, frame, info, textures, panorama_rect } = self;
        let slot_of = |id: &str| layout.get(id).copied().unwrap_or(Slot::Hidden);
        let mut first = true;
        for plugin in plugins.iter_mut().filter(|p| slot_of(p.id()) == slot) {
            if !first {
                ui.separator();
            }
            first = false;
            let shown = ui.push_id(plugin.id(), |ui| {
                ui.strong(plugin.name());
                let mut ctx = ViewerContext {
                    frame: *frame,
                    timeline: &mut *timeline,
                    selection: &mut *selection,
                    recording: info,
                    textures,
                };
                plugin.ui(ui, &mut ctx);
            });
            if plugin.id() == "panorama" {
                **panorama_rect = Some(shown.response.rect);
            }
        }
    }
}

impl ViewerApp {
    /// The plugins in their slots: side panels, top, centre left, then the centre.
    pub(super) fn plugins_ui(&mut self, ui: &mut Ui) {
        let Self { plugins, persisted, session, timeline, textures, panorama_rect, .. } = self;
        let empty = RecordingInfo::default();
        let (frame, info) = match session {
            Some(s) => (s.shown.as_deref(), &s.info),
            None => (None, &empty),
        };
        let mut painter =
            SlotPainter { plugins, layout: &persisted.layout, frame, info, textures, panorama_rect };
        let (left, right, top, centre_left) = (
            painter.used(Slot::Left),
            painter.used(Slot::Right),
            painter.used(Slot::Top),
            painter.used(Slot::CentreLeft),
        );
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
                        .show(ui, |ui| painter.show(ui, Slot::Left, selection, timeline));
                },
            );
        }
        if right {
            egui::Panel::right("slot_right").resizable(true).default_size(340.0).max_size(side_max).show(
                ui,
                |ui| {
                    egui::ScrollArea::vertical()
                        .id_salt("right_scroll")
                        .show(ui, |ui| painter.show(ui, Slot::Right, selection, timeline));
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
                    painter.show(ui, Slot::Top, selection, timeline)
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
                    painter.show(ui, Slot::CentreLeft, selection, timeline)
                },
            );
        }
        egui::CentralPanel::default().show(ui, |ui| painter.show(ui, Slot::Centre, selection, timeline));
    }
}
