//! The timeline bar: play/pause, speed, frame steps, keyboard, time display and a scrub strip with one
//! row of message ticks per topic. Owns playback state; loading is the loader's.

use egui::{Color32, Key, Rect, Sense, Stroke, Ui, pos2, vec2};
use viewer_plugins::{Timeline, TopicRow};

pub const SPEEDS: [f32; 7] = [0.1, 0.25, 0.5, 1.0, 2.0, 3.0, 5.0];

/// Playback state.
#[derive(Clone, Debug, serde::Serialize, serde::Deserialize)]
#[serde(default)]
pub struct Playback {
    #[serde(skip)]
    pub playing: bool,
    pub speed: f32,
    pub loop_at_end: bool,
    /// Playback clock, seconds since the first frame.
    #[serde(skip)]
    pub clock_s: f64,
}

impl Default for Playback {
    fn default() -> Self {
        Self { playing: false, speed: 1.0, loop_at_end: true, clock_s: 0.0 }
    }
}

impl Playback {
    /// Advances the clock by `dt_s` of wall time and returns the frame playback wants now.
    pub fn advance(&mut self, timeline: &Timeline, dt_s: f64) -> Option<usize> {
        if !self.playing || timeline.is_empty() {
            return None;
        }
        let end = timeline.seconds_of(timeline.len() - 1);
        // Looping, the last frame is shown for one mean frame period too before the first comes back.
        let period = if timeline.len() > 1 { end / (timeline.len() - 1) as f64 } else { 0.0 };
        let span = end + period;
        self.clock_s += dt_s.min(0.25) * self.speed as f64;
        if self.loop_at_end && self.clock_s >= span {
            self.clock_s = if span > 0.0 { self.clock_s.rem_euclid(span) } else { 0.0 };
        } else if !self.loop_at_end && self.clock_s > end {
            self.clock_s = end;
            self.playing = false;
        }
        let first = *timeline.stamps_ns.first()?;
        let at = first + (self.clock_s * 1e9) as u64;
        Some(timeline.stamps_ns.partition_point(|&s| s <= at).saturating_sub(1))
    }
}

/// Keyboard: space play/pause, left/right step, Home/End. Returns the frame to seek to.
pub fn keyboard(ui: &Ui, playback: &mut Playback, timeline: &Timeline) -> Option<usize> {
    if timeline.is_empty() || ui.ctx().egui_wants_keyboard_input() {
        return None;
    }
    let last = timeline.len() - 1;
    ui.input(|i| {
        if i.key_pressed(Key::Space) {
            playback.playing = !playback.playing;
        }
        if i.key_pressed(Key::ArrowRight) {
            return Some((timeline.current + 1).min(last));
        }
        if i.key_pressed(Key::ArrowLeft) {
            return Some(timeline.current.saturating_sub(1));
        }
        if i.key_pressed(Key::Home) {
            return Some(0);
        }
        if i.key_pressed(Key::End) {
            return Some(last);
        }
        None
    })
}

/// "decoding" with dots that step four times a second. egui's spinner asks for a new pass every frame: on a
/// software renderer those passes take the cores the frame's decode needs, and the frame comes later.
fn decoding_indicator(ui: &mut Ui) {
    let step = (ui.input(|i| i.time) * 4.0) as usize % 4;
    ui.weak(format!("decoding{:<3}", ".".repeat(step)));
    ui.ctx().request_repaint_after(std::time::Duration::from_millis(250));
}

/// Draws the bar; returns the frame the user asked for (click, drag, buttons).
pub fn ui(
    ui: &mut Ui,
    playback: &mut Playback,
    timeline: &Timeline,
    topics: &[TopicRow],
    loading: bool,
) -> Option<usize> {
    let mut seek = None;
    if timeline.is_empty() {
        ui.label("no recording");
        return None;
    }
    let last = timeline.len() - 1;
    ui.horizontal(|ui| {
        if ui.button("|<").on_hover_text("first frame (Home)").clicked() {
            seek = Some(0);
        }
        if ui.button("<").on_hover_text("previous frame (left arrow)").clicked() {
            seek = Some(timeline.current.saturating_sub(1));
        }
        let label = if playback.playing { "pause" } else { "play" };
        if ui.button(label).on_hover_text("space").clicked() {
            playback.playing = !playback.playing;
        }
        if ui.button(">").on_hover_text("next frame (right arrow)").clicked() {
            seek = Some((timeline.current + 1).min(last));
        }
        if ui.button(">|").on_hover_text("last frame (End)").clicked() {
            seek = Some(last);
        }
        egui::ComboBox::new("speed", "speed")
            .selected_text(format!("{}x", playback.speed))
            .width(60.0)
            .show_ui(ui, |ui| {
                for s in SPEEDS {
                    ui.selectable_value(&mut playback.speed, s, format!("{s}x"));
                }
            });
        ui.checkbox(&mut playback.loop_at_end, "loop");
        let now = timeline.seconds_of(timeline.current);
        let end = timeline.seconds_of(last);
        ui.monospace(format!(
            "{now:7.3} s / {end:.3} s   frame {} / {}",
            timeline.current + 1,
            timeline.len()
        ));
        if loading {
            decoding_indicator(ui);
        }
    });
    // Scrub strip: a row of ticks per topic under a frame cursor.
    let rows = topics.len().max(1);
    let row_h = 6.0;
    let height = 14.0 + rows as f32 * row_h;
    let (rect, response) =
        ui.allocate_exact_size(vec2(ui.available_width(), height), Sense::click_and_drag());
    let painter = ui.painter_at(rect);
    painter.rect_filled(rect, 2.0, Color32::from_gray(24));
    let first = timeline.stamps_ns[0];
    let span_ns = timeline.stamps_ns[last].saturating_sub(first).max(1) as f64;
    let x_of = |t: u64| rect.left() + ((t.saturating_sub(first)) as f64 / span_ns) as f32 * rect.width();
    for (k, topic) in topics.iter().enumerate() {
        let y0 = rect.top() + 12.0 + k as f32 * row_h;
        let colour = Color32::from_rgb(
            90 + (k * 53 % 160) as u8,
            140 + (k * 31 % 100) as u8,
            220 - (k * 41 % 120) as u8,
        );
        let mut last_x = f32::NEG_INFINITY;
        for &t in &topic.stamps_ns {
            let x = x_of(t);
            if x - last_x >= 1.0 && x >= rect.left() && x <= rect.right() {
                painter.line_segment([pos2(x, y0), pos2(x, y0 + row_h - 1.5)], Stroke::new(1.0, colour));
                last_x = x;
            }
        }
    }
    let cursor_x = x_of(timeline.stamps_ns[timeline.current]);
    painter.line_segment(
        [pos2(cursor_x, rect.top()), pos2(cursor_x, rect.bottom())],
        Stroke::new(2.0, Color32::YELLOW),
    );
    painter.rect_filled(
        Rect::from_center_size(pos2(cursor_x, rect.top() + 5.0), vec2(8.0, 8.0)),
        2.0,
        Color32::YELLOW,
    );
    if let Some(pos) = response.hover_pos() {
        let t = first + (((pos.x - rect.left()) / rect.width()).clamp(0.0, 1.0) as f64 * span_ns) as u64;
        let names: Vec<&str> = topics.iter().map(|t| t.topic.as_str()).collect();
        let row = ((pos.y - rect.top() - 12.0) / row_h).floor();
        let topic = if row >= 0.0 { names.get(row as usize).copied().unwrap_or("") } else { "" };
        response.clone().on_hover_text(format!("{:.3} s {topic}", (t - first) as f64 * 1e-9));
    }
    if (response.clicked() || response.dragged())
        && let Some(pos) = response.interact_pointer_pos()
    {
        let t = first + (((pos.x - rect.left()) / rect.width()).clamp(0.0, 1.0) as f64 * span_ns) as u64;
        let after = timeline.stamps_ns.partition_point(|&s| s < t);
        let nearest = [after.checked_sub(1), (after <= last).then_some(after)]
            .into_iter()
            .flatten()
            .min_by_key(|&k| timeline.stamps_ns[k].abs_diff(t));
        seek = nearest.or(seek);
    }
    seek
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn playback_advances_scaled_and_loops() {
        let timeline = Timeline::new((0..10).map(|k| 1_000 + k * 100_000_000).collect());
        let mut p = Playback { playing: true, speed: 2.0, ..Default::default() };
        assert_eq!(p.advance(&timeline, 0.1), Some(2));
        assert_eq!(p.advance(&timeline, 0.1), Some(4));
        p.clock_s = 0.85;
        assert_eq!(p.advance(&timeline, 0.05), Some(9), "the last frame is shown for its period too");
        assert_eq!(p.advance(&timeline, 0.05), Some(0), "then it loops");
        assert!((p.clock_s - 0.05).abs() < 1e-9, "keeping the time past the end: {}", p.clock_s);
        p.loop_at_end = false;
        p.clock_s = 0.85;
        assert_eq!(p.advance(&timeline, 0.05), Some(9));
        assert!(!p.playing);
        assert_eq!(p.advance(&timeline, 0.05), None);
    }
}
