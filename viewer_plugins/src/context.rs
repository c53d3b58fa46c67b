//! What every plugin is handed each UI frame: the current decoded frame, the timeline, the shared
//! selection and recording-wide summaries. Owns no data loading; the app fills it in.

use std::sync::Arc;

use recording::msgs::generic::FieldTree;

use crate::texture::TextureCache;
use crate::view_frame::{FrameScore, ViewFrame};

/// The frame timeline: every frame's stamp, the current one, and a seek a plugin may request.
#[derive(Clone, Debug, Default)]
pub struct Timeline {
    /// Log time of each frame, ns, ascending.
    pub stamps_ns: Vec<u64>,
    pub current: usize,
    /// Set by a plugin (a click on a plot, a worst-frame link); the app seeks and clears it.
    pub seek_request: Option<usize>,
}

impl Timeline {
    pub fn new(stamps_ns: Vec<u64>) -> Self {
        Self { stamps_ns, current: 0, seek_request: None }
    }

    pub fn len(&self) -> usize {
        self.stamps_ns.len()
    }

    pub fn is_empty(&self) -> bool {
        self.stamps_ns.is_empty()
    }

    /// Asks the app to show frame `index` (clamped to the timeline).
    pub fn seek(&mut self, index: usize) {
        if !self.stamps_ns.is_empty() {
            self.seek_request = Some(index.min(self.stamps_ns.len() - 1));
        }
    }

    /// Seconds of frame `index` since the first frame.
    pub fn seconds_of(&self, index: usize) -> f64 {
        match (self.stamps_ns.first(), self.stamps_ns.get(index)) {
            (Some(&first), Some(&at)) => at.saturating_sub(first) as f64 * 1e-9,
            _ => 0.0,
        }
    }

    /// The frame nearest to `seconds` since the first frame.
    pub fn index_at_seconds(&self, seconds: f64) -> Option<usize> {
        let &first = self.stamps_ns.first()?;
        let target = first.saturating_add((seconds.max(0.0) * 1e9) as u64);
        let after = self.stamps_ns.partition_point(|&s| s < target);
        let candidates = [after.checked_sub(1), (after < self.stamps_ns.len()).then_some(after)];
        candidates.into_iter().flatten().min_by_key(|&k| self.stamps_ns[k].abs_diff(target))
    }
}

/// The x value (seconds on a time plot) under a click on `plot`, `None` without a click.
pub fn clicked_plot_x<R>(plot: &egui_plot::PlotResponse<R>) -> Option<f64> {
    let pos = plot.response.interact_pointer_pos().filter(|_| plot.response.clicked())?;
    Some(plot.transform.value_from_position(pos).x)
}

/// A LiDAR point under the cursor.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct HoveredPoint {
    /// Index into the frame's scan.
    pub index: usize,
    pub point_in_lidar: [f32; 3],
    pub range_m: f32,
}

/// The selection every plugin shares.
#[derive(Clone, Debug, Default, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(default)]
pub struct Selection {
    /// The picked BEV cell (row, col): drives the SDA drawings of the panorama and sphere views.
    pub bev_cell: Option<(u32, u32)>,
    /// The picked panorama pixel (u, v), recorded-image pixels.
    pub pano_pixel: Option<(f32, f32)>,
    #[serde(skip)]
    pub hovered_point: Option<HoveredPoint>,
    /// The topic whose current message the topics view inspects.
    pub inspect_topic: Option<String>,
}

/// One channel of the open recording.
#[derive(Clone, Debug, PartialEq)]
pub struct TopicRow {
    pub topic: String,
    pub schema_name: String,
    pub schema_encoding: String,
    pub message_encoding: String,
    pub message_count: u64,
    pub rate_hz: Option<f64>,
    /// Log times of its messages, ns (for the timeline's ticks; may be thinned for huge topics).
    pub stamps_ns: Vec<u64>,
}

/// The message the topics view asked for, decoded by the app into a generic field tree.
#[derive(Clone, Debug)]
pub struct InspectedMessage {
    pub topic: String,
    pub log_time_ns: u64,
    /// The tree, or why the message could not be read or decoded (shared: the view keeps a copy).
    pub tree: Result<FieldTree, Arc<recording::Error>>,
}

/// Recording-wide summaries the app computes in the background.
#[derive(Clone, Debug, Default)]
pub struct RecordingInfo {
    /// File name (display only).
    pub name: String,
    pub topics: Vec<TopicRow>,
    /// Per-frame BEV scores (`None` for frames without both maps), in frame order; filled progressively.
    pub scores: Vec<Option<FrameScore>>,
    /// Fraction of frames scored so far, 0..=1.
    pub scores_progress: f32,
    pub inspected: Option<InspectedMessage>,
    /// Damage opening had to work around (truncated file, bad summary), for display.
    pub damage: Vec<String>,
}

/// Everything a plugin's `ui()` sees.
#[derive(Debug)]
pub struct ViewerContext<'a> {
    pub frame: Option<&'a ViewFrame>,
    pub timeline: &'a mut Timeline,
    pub selection: &'a mut Selection,
    pub recording: &'a RecordingInfo,
    pub textures: &'a mut TextureCache,
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn timeline_seconds_and_nearest_frame() {
        let mut t = Timeline::new(vec![1_000_000_000, 1_100_000_000, 1_300_000_000]);
        assert!((t.seconds_of(2) - 0.3).abs() < 1e-12);
        assert_eq!(t.seconds_of(9), 0.0);
        assert_eq!(t.index_at_seconds(0.0), Some(0));
        assert_eq!(t.index_at_seconds(0.14), Some(1));
        assert_eq!(t.index_at_seconds(0.21), Some(2));
        assert_eq!(t.index_at_seconds(99.0), Some(2));
        t.seek(7);
        assert_eq!(t.seek_request, Some(2));
        assert_eq!(Timeline::default().index_at_seconds(1.0), None);
    }
}
