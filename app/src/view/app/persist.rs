//! What the window remembers between runs (recent files, layout, plugin settings, playback, selection) and
//! how it is loaded and saved through eframe's storage. egui keeps the panel sizes itself.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use viewer_plugins::{Selection, ViewerPlugin};

use super::ViewerApp;
use super::layout::{Slot, default_slot};
use crate::view::timeline::Playback;

const STORAGE_KEY: &str = "hpano_viewer";
const MAX_RECENT: usize = 8;

/// What survives between runs (egui remembers the panel sizes itself).
#[derive(Debug, Default, serde::Serialize, serde::Deserialize)]
#[serde(default)]
pub(super) struct Persisted {
    pub(super) recent: Vec<PathBuf>,
    /// Plugin id -> slot.
    pub(super) layout: BTreeMap<String, Slot>,
    /// Plugin id -> its settings (JSON).
    plugin_settings: BTreeMap<String, String>,
    pub(super) playback: Playback,
    pub(super) selection: Selection,
}

impl Persisted {
    /// What `storage` remembers (none, or `fresh`: the defaults), applied to `plugins`: their settings, and a
    /// slot for each plugin the layout does not place yet.
    pub(super) fn load(
        storage: Option<&dyn eframe::Storage>,
        fresh: bool,
        plugins: &mut [Box<dyn ViewerPlugin>],
    ) -> Self {
        let mut persisted: Persisted = match (storage, fresh) {
            (Some(storage), false) => eframe::get_value(storage, STORAGE_KEY).unwrap_or_default(),
            _ => Persisted::default(),
        };
        for plugin in plugins {
            if let Some(json) = persisted.plugin_settings.get(plugin.id()) {
                plugin.load_settings(json);
            }
            persisted.layout.entry(plugin.id().to_owned()).or_insert_with(|| default_slot(plugin.id()));
        }
        persisted
    }

    /// Stores this with the plugins' current settings.
    pub(super) fn save(&mut self, storage: &mut dyn eframe::Storage, plugins: &[Box<dyn ViewerPlugin>]) {
        self.plugin_settings = plugins.iter().map(|p| (p.id().to_owned(), p.save_settings())).collect();
        eframe::set_value(storage, STORAGE_KEY, self);
    }
}

impl ViewerApp {
    /// Files and bag folders only: bytes from a browser page cannot be opened again by name.
    pub(super) fn remember_recent(&mut self, path: &Path) {
        if !path.exists() {
            return;
        }
        let path = std::fs::canonicalize(path).unwrap_or_else(|_| path.to_owned());
        self.persisted.recent.retain(|p| p != &path);
        self.persisted.recent.insert(0, path);
        self.persisted.recent.truncate(MAX_RECENT);
    }
}
