//! The hpano viewer's plugins: each module turns a decoded frame into drawables and paints them.
//! Plugins never read files or spawn threads; the app hands them decoded frames (the web build runs them too).
//!
//! Every plugin is a `Default + serde` struct whose fields are its settings, behind the small
//! [`ViewerPlugin`] trait, and all of them are listed once in [`registry`]. Each has a pure
//! `prepare(..) -> Drawables` (unit-tested without a window) and a `ui()` that only paints and handles input.

pub mod bev;
pub mod calib;
pub mod colormap;
pub mod context;
pub mod jobs;
pub mod metrics;
pub mod pano_view;
pub mod panorama;
pub mod sda;
pub mod sphere;
pub mod texture;
pub mod topics;
pub mod view_frame;

pub use context::{
    HoveredPoint, InspectedMessage, RecordingInfo, Selection, Timeline, TopicRow, ViewerContext,
};
pub use texture::TextureCache;
pub use view_frame::{FrameScore, ViewFrame};

/// One view of the viewer.
///
/// `id()` is stable (persisted layouts and settings are keyed by it, never by the display name).
pub trait ViewerPlugin: std::fmt::Debug + Send {
    /// Stable identifier, `snake_case`.
    fn id(&self) -> &'static str;
    /// Display name.
    fn name(&self) -> &'static str;
    /// Paints the view into `ui` and handles its input.
    fn ui(&mut self, ui: &mut egui::Ui, ctx: &mut ViewerContext<'_>);
    /// The settings (the struct's serde fields) as JSON, for persistence between runs.
    fn save_settings(&self) -> String;
    /// Restores settings saved by [`Self::save_settings`]; unreadable text leaves the defaults.
    fn load_settings(&mut self, json: &str);
    /// Background work asked for since the last call (see [`jobs`]): the app runs it off the UI thread and
    /// reports through each job's status handle. Most plugins ask for none.
    fn take_jobs(&mut self) -> Vec<jobs::Job> {
        Vec::new()
    }
}

/// Implements the two persistence methods of [`ViewerPlugin`] through serde for a plugin struct.
macro_rules! serde_settings {
    () => {
        fn save_settings(&self) -> String {
            serde_json::to_string(self).unwrap_or_default()
        }

        fn load_settings(&mut self, json: &str) {
            if let Ok(settings) = serde_json::from_str(json) {
                *self = settings;
            }
        }
    };
}
pub(crate) use serde_settings;

/// Every plugin, in display order. The one list the app, the web build and the snapshot test share.
pub fn registry() -> Vec<Box<dyn ViewerPlugin>> {
    vec![
        Box::<panorama::PanoramaPlugin>::default(),
        Box::<sphere::SpherePlugin>::default(),
        Box::<bev::BevPlugin>::default(),
        Box::<metrics::MetricsPlugin>::default(),
        Box::<topics::TopicsPlugin>::default(),
        Box::<calib::CalibPlugin>::default(),
    ]
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn registry_ids_are_unique_and_stable() {
        let ids: Vec<_> = registry().iter().map(|p| p.id()).collect();
        assert_eq!(ids, ["panorama", "sphere", "bev", "metrics", "topics", "calib"]);
        for plugin in registry() {
            assert!(!plugin.name().is_empty());
        }
    }

    #[test]
    fn settings_round_trip_and_bad_json_keeps_defaults() {
        for mut plugin in registry() {
            let saved = plugin.save_settings();
            assert!(saved.starts_with('{'), "{}: {saved}", plugin.id());
            plugin.load_settings("not json");
            assert_eq!(plugin.save_settings(), saved);
            plugin.load_settings("{}");
            assert_eq!(plugin.save_settings(), saved, "{}: serde(default) fills every field", plugin.id());
        }
    }
}
