//! The timeline bar: play/pause, speed, frame steps, keyboard, time display and a scrub strip with one
//! row of message ticks per topic. Owns playback state; loading is the loader's.

use egui::{Color32, Key, Rect, Sense, Stroke, Ui, pos2, vec2};
use viewer_plugins::{Timeline, TopicRow};

pub const SPEEDS: [f32; 7] = [0.1, 0.25, 0.5, 1.0, 2.0, 3.0, 5.0];

/// The message ticks, a row per topic, as one texture over `rect` (remade when the window, the topics or
/// the time span change): a thousand feathered line segments are some 8000 vertices that a software
/// renderer (Mesa's llvmpipe) transforms and bins on the UI thread every pass.
fn paint_ticks(
    painter: &egui::Painter,
    rect: Rect,
    topics: &[TopicRow],
    first_ns: u64,
    span_ns: f64,
    row_h: f32,
) {
    use std::hash::{Hash, Hasher};
    let ctx = painter.ctx();
    let ppp = ctx.pixels_per_point();
    let (w, h) =
        ((rect.width() * ppp).round().max(1.0) as usize, (rect.height() * ppp).round().max(1.0) as usize);
    let mut key = std::collections::hash_map::DefaultHasher::new();
    (w, h, ppp.to_bits(), row_h.to_bits(), first_ns, span_ns.to_bits()).hash(&mut key);
    for topic in topics {
        let stamps = &topic.stamps_ns;
        (stamps.len(), stamps.first(), stamps.get(stamps.len() / 2), stamps.last()).hash(&mut key);
    }
    let key = key.finish();
    let id = egui::Id::unique("timeline ticks");
    let shown = viewer_plugins::texture::keyed_texture(ctx, id, "timeline ticks", key, || {
        Some((tick_image(topics, first_ns, span_ns, [w, h], ppp, row_h), ()))
    });
    let Some((texture, ())) = shown else { return };
    painter.image(texture.id(), rect, Rect::from_min_max(pos2(0.0, 0.0), pos2(1.0, 1.0)), Color32::WHITE);
}

/// The ticks drawn into a transparent `size` px image at `ppp` px per point: topic k's row spans
/// [12 + 6k, 12 + 6k + row_h - 1.5) points from the top; a message at time t is the pixel column under
/// x = (t - first) / span of the width.
fn tick_image(
    topics: &[TopicRow],
    first_ns: u64,
    span_ns: f64,
    size: [usize; 2],
    ppp: f32,
    row_h: f32,
) -> egui::ColorImage {
    let [w, h] = size;
    let mut pixels = vec![Color32::TRANSPARENT; w * h];
    for (k, topic) in topics.iter().enumerate() {
        let colour = tick_colour(k);
        let top = (12.0 + k as f32 * row_h) * ppp;
        let rows = (top.round() as usize).min(h)..(((top + (row_h - 1.5) * ppp).round()) as usize).min(h);
        for &t in &topic.stamps_ns {
            // A message after the last frame is off the strip; one at its very end is in the last column.
            let Some(x) = t.checked_sub(first_ns).map(|dt| dt as f64 / span_ns * w as f64) else { continue };
            if x > w as f64 {
                continue;
            }
            let x = (x.floor() as usize).min(w - 1);
            for row in rows.clone() {
                pixels[row * w + x] = colour;
            }
        }
    }
    egui::ColorImage::new([w, h], pixels)
}

/// Topic k's tick colour.
fn tick_colour(k: usize) -> Color32 {
    Color32::from_rgb(90 + (k * 53 % 160) as u8, 140 + (k * 31 % 100) as u8, 220 - (k * 41 % 120) as u8)
}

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
    /// Wall time of the last `advance_to` while playing (egui's `input.time`, s).
    #[serde(skip)]
    wall_s: Option<f64>,
}

impl Default for Playback {
    fn default() -> Self {
        Self { playing: false, speed: 1.0, loop_at_end: true, clock_s: 0.0, wall_s: None }
    }
}

impl Playback {
    /// Advances the clock to wall time `now_s` (egui's `input.time`, which keeps counting between passes):
    /// by the time since the last call while playing, none on the first call of a play. egui's `stable_dt`
    /// is not wall time once passes are paced (`until_next_frame_s`): after a pass that asked for no
    /// immediate repaint it is a guess of 1/60 s.
    pub fn advance_to(&mut self, timeline: &Timeline, now_s: f64) -> Option<usize> {
        let dt_s = match self.wall_s {
            Some(last) if self.playing => (now_s - last).max(0.0),
            _ => 0.0,
        };
        let index = self.advance(timeline, dt_s);
        self.wall_s = self.playing.then_some(now_s);
        index
    }

    /// Playing, the wall time in seconds until the cursor moves to another frame (at the current speed,
    /// across the loop); `None` when paused. Passes are paced by it: a window that repaints continuously
    /// under a software renderer takes the cores the next frame's decode needs.
    pub fn until_next_frame_s(&self, timeline: &Timeline) -> Option<f64> {
        if !self.playing || timeline.is_empty() || self.speed <= 0.0 {
            return None;
        }
        let last = timeline.len() - 1;
        let current = frame_under(timeline, self.clock_s)?;
        let next_s = if current < last {
            timeline.seconds_of(current + 1)
        } else if self.loop_at_end {
            // The last frame's period, as `advance` keeps it on screen before the loop.
            timeline.seconds_of(last) + last_frame_period_s(timeline)
        } else {
            return None;
        };
        Some(((next_s - self.clock_s) / self.speed as f64).max(0.0))
    }

    /// Advances the clock by `dt_s` of wall time and returns the frame playback wants now.
    pub fn advance(&mut self, timeline: &Timeline, dt_s: f64) -> Option<usize> {
        if !self.playing || timeline.is_empty() {
            return None;
        }
        let end = timeline.seconds_of(timeline.len() - 1);
        let span = end + last_frame_period_s(timeline);
        self.clock_s += dt_s.min(0.25) * self.speed as f64;
        if self.loop_at_end && self.clock_s >= span {
            self.clock_s = if span > 0.0 { self.clock_s.rem_euclid(span) } else { 0.0 };
        } else if !self.loop_at_end && self.clock_s > end {
            self.clock_s = end;
            self.playing = false;
        }
        frame_under(timeline, self.clock_s)
    }
}

/// The frame on screen at playback clock `clock_s` (seconds since the first frame): the last one stamped
/// at or before it. None for an empty timeline.
fn frame_under(timeline: &Timeline, clock_s: f64) -> Option<usize> {
    let first = *timeline.stamps_ns.first()?;
    let at = first + (clock_s.max(0.0) * 1e9) as u64;
    Some(timeline.stamps_ns.partition_point(|&s| s <= at).saturating_sub(1))
}

/// Looping, how long the last frame stays on screen before the first comes back: one mean frame period
/// (0 for a single frame).
fn last_frame_period_s(timeline: &Timeline) -> f64 {
    let last = timeline.len().saturating_sub(1);
    if last > 0 { timeline.seconds_of(last) / last as f64 } else { 0.0 }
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
    paint_ticks(&painter, rect, topics, first, span_ns, row_h);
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

    #[test]
    fn playback_runs_on_wall_time_and_says_when_the_next_frame_is_due() {
        let timeline = Timeline::new((0..10).map(|k| 1_000 + k * 100_000_000).collect());
        let mut p = Playback { playing: true, speed: 2.0, ..Default::default() };
        assert_eq!(p.advance_to(&timeline, 50.0), Some(0), "a play starts where the clock is");
        let due = p.until_next_frame_s(&timeline).unwrap();
        assert!((due - 0.05).abs() < 1e-6, "frame 1 is 0.1 s on, at 2x: {due}");
        assert_eq!(p.advance_to(&timeline, 50.25), Some(5), "0.25 s of wall time at 2x");
        let due = p.until_next_frame_s(&timeline).unwrap();
        assert!((due - 0.05).abs() < 1e-6, "{due}");
        p.clock_s = 0.95;
        let due = p.until_next_frame_s(&timeline).unwrap();
        assert!((due - 0.025).abs() < 1e-6, "the last frame keeps its period before the loop: {due}");
        p.playing = false;
        assert_eq!(p.until_next_frame_s(&timeline), None);
        assert_eq!(p.advance_to(&timeline, 60.0), None);
        p.playing = true;
        p.clock_s = 0.0;
        assert_eq!(p.advance_to(&timeline, 70.0), Some(0), "paused time does not count");
        p.loop_at_end = false;
        p.clock_s = 0.95;
        assert_eq!(p.until_next_frame_s(&timeline), None, "no loop: nothing is due after the last frame");
    }

    #[test]
    fn ticks_are_pixel_columns_in_their_topics_rows() {
        let topic = |stamps_ns: Vec<u64>| TopicRow {
            topic: "/t".into(),
            schema_name: String::new(),
            schema_encoding: String::new(),
            message_encoding: String::new(),
            message_count: stamps_ns.len() as u64,
            rate_hz: None,
            stamps_ns,
        };
        // 1 s over 10 px; rows of 6 points from 12 points down, 4.5 points tall, at 1 px per point.
        let topics = [topic(vec![0, 250_000_000, 1_000_000_000, 2_000_000_000]), topic(vec![550_000_000])];
        let image = tick_image(&topics, 0, 1e9, [10, 30], 1.0, 6.0);
        let painted: Vec<(usize, usize)> = (0..30)
            .flat_map(|y| (0..10).map(move |x| (x, y)))
            .filter(|&(x, y)| image.pixels[y * 10 + x] != Color32::TRANSPARENT)
            .collect();
        // Topic 0: columns 0, 2 and 9 (the end of the span), rows 12..17 (12 + 4.5 rounds to 17); the
        // message past the end is left out. Topic 1: column 5, rows 18..23.
        let mut expected: Vec<(usize, usize)> =
            (12..17).flat_map(|y| [0, 2, 9].map(|x| (x, y))).chain((18..23).map(|y| (5, y))).collect();
        expected.sort_by_key(|&(x, y)| (y, x));
        assert_eq!(painted, expected);
        assert_eq!(image.pixels[12 * 10], tick_colour(0));
        assert_eq!(image.pixels[18 * 10 + 5], tick_colour(1));
    }
}
