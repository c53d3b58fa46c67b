//! `hpano view FILE --scrub-bench N` / `--playback-bench SECONDS`: the real window measuring itself. Seeks
//! to N random frames one after another (click -> frame drawn), zooms in to full resolution, idles, plays;
//! prints the figures (`--json`: one JSON object) and closes the window. Reads the app's state; decodes
//! nothing itself except the reference full-size decodes at the end.

use std::sync::Arc;

use serde::Serialize;
use viewer_plugins::ViewFrame;
use web_time::Instant;

use super::ViewerApp;

/// What `--scrub-bench`, `--playback-bench` and `--json` asked for.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct BenchPlan {
    /// Random seeks (0: none).
    pub seeks: usize,
    /// Seconds of playback at 1x (0: none).
    pub playback_s: f64,
    pub json: bool,
    /// The window's renderer (`--renderer`), as reported.
    pub renderer: &'static str,
}

/// Idle UI frames measured (continuous repaint, nothing changing).
const IDLE_FRAMES: usize = 120;
/// Frames whose JPEG is decoded at full size with the same decoder, for the reference figure.
const REFERENCE_DECODES: usize = 5;
/// Zoom of the panorama view for the full-resolution step (fitted width x this > any recorded width).
const ZOOM: f64 = 8.0;
/// A phase not done in this long is given up (a frame that never decodes), seconds.
const PHASE_TIMEOUT_S: f64 = 30.0;

enum Phase {
    /// Until the first frame is on screen and the recording's scoring run is over.
    Opening,
    /// Seek `k` asked for `index` at `at`; `painted` once a UI pass drew it (timed at the next pass);
    /// `cold`: the frame was not in the cache at the click.
    Seeking {
        k: usize,
        index: usize,
        at: Instant,
        painted: bool,
        cold: bool,
    },
    Zooming {
        at: Instant,
        painted: bool,
    },
    Idle {
        left: usize,
    },
    /// `last`: the cursor at the last pass.
    Playing {
        at: Instant,
    },
    Done,
}

/// The figures, as printed.
#[derive(Debug, Default, Serialize)]
pub struct BenchReport {
    pub recording: String,
    pub frames: usize,
    pub pano_size: [u32; 2],
    pub cores: usize,
    pub workers: usize,
    /// `glow` or `wgpu` (`--renderer`).
    pub renderer: String,
    /// Every seek, click -> frame drawn, ms.
    pub scrub: Option<Latencies>,
    /// The seeks to a frame not in the cache at the click (the prefetch around the cursor fills the cache of
    /// a short recording, after which the seeks find their frame decoded), ms.
    pub scrub_cold: Option<Latencies>,
    /// The loader's work on those frames (read, panorama decoded at the scale, scan, de-skew), ms.
    pub scrub_cold_decode_ms: Option<Latencies>,
    /// CPU time of the UI pass that drew each seeked frame (its drawables made, textures uploaded), ms.
    pub scrub_draw_cpu_ms: Option<Latencies>,
    /// Width of the panoramas decoded for the view, px (the DCT scale the panel's size picked).
    pub decoded_width: u32,
    pub decode_denominator: u32,
    /// Click -> full-resolution frame drawn after zooming in, ms.
    pub zoom_full_resolution_ms: Option<f64>,
    /// The panorama's width at the scale the zoomed view was drawn at, px (the recorded width: full
    /// resolution).
    pub zoom_width: u32,
    /// The sharper rectangle decoded for it (width, height), px: the part in view and a margin.
    pub zoom_part_px: [u32; 2],
    /// CPU time of an idle UI frame (eframe's `cpu_usage`: UI, tessellation and handing the frame to the
    /// renderer; not the rasterizing that a software renderer does on its own threads), ms.
    pub idle_frame_ms: Option<Latencies>,
    /// Wall time from one idle UI pass to the next with continuous repaint (the renderer's drawing, by the
    /// CPU under Mesa's llvmpipe or lavapipe, and the present included), ms.
    pub idle_frame_interval_ms: Option<Latencies>,
    pub playback: Option<PlaybackReport>,
    /// The same decoder's full-size decode of the seeked frames' panoramas in this run, ms (median).
    pub full_decode_ms: Option<f64>,
    pub full_decoder: String,
    pub errors: Vec<String>,
}

/// Milliseconds, each measurement and their order statistics.
#[derive(Debug, Default, Serialize)]
pub struct Latencies {
    pub ms: Vec<f64>,
    pub p50: f64,
    pub p95: f64,
    pub max: f64,
}

impl Latencies {
    fn of(ms: Vec<f64>) -> Option<Self> {
        let mut sorted = ms.clone();
        sorted.sort_by(f64::total_cmp);
        let at = |q: f64| sorted[((sorted.len() - 1) as f64 * q).round() as usize];
        (!sorted.is_empty()).then(|| Latencies { p50: at(0.5), p95: at(0.95), max: at(1.0), ms })
    }
}

#[derive(Debug, Default, Serialize)]
pub struct PlaybackReport {
    pub seconds: f64,
    /// Frames the playback cursor passed.
    pub frames_due: usize,
    /// Frames drawn while the cursor was on them.
    pub drawn_on_time: usize,
    /// Frames the cursor passed that were never drawn.
    pub dropped: usize,
    /// Their indices, in the order they were due.
    pub dropped_frames: Vec<usize>,
    /// UI frames in the playback, and the longest gap between two, ms.
    pub ui_frames: usize,
    pub longest_ui_gap_ms: f64,
}

/// The running benchmark.
pub(super) struct Bench {
    plan: BenchPlan,
    phase: Phase,
    phase_started: Instant,
    rng: u64,
    seek_ms: Vec<f64>,
    cold_ms: Vec<f64>,
    cold_decode_ms: Vec<f64>,
    draw_cpu_ms: Vec<f64>,
    idle_ms: Vec<f64>,
    /// Wall time between idle UI passes (continuous repaint), ms.
    idle_interval_ms: Vec<f64>,
    /// Playback: frames the cursor passed (each visit counts; the walk loops) and those drawn in their slot.
    slots: Slots,
    ui_frames: usize,
    last_ui: Option<Instant>,
    longest_gap_ms: f64,
    report: BenchReport,
}

impl Bench {
    pub(super) fn new(plan: BenchPlan) -> Self {
        Self {
            plan,
            phase: Phase::Opening,
            phase_started: Instant::now(),
            rng: 0x5eed_1234_abcd_0001,
            seek_ms: Vec::new(),
            cold_ms: Vec::new(),
            cold_decode_ms: Vec::new(),
            draw_cpu_ms: Vec::new(),
            idle_ms: Vec::new(),
            idle_interval_ms: Vec::new(),
            slots: Slots::default(),
            ui_frames: 0,
            last_ui: None,
            longest_gap_ms: 0.0,
            report: BenchReport::default(),
        }
    }

    /// A random frame index below `len` (splitmix64).
    fn random(&mut self, len: usize) -> usize {
        self.rng = self.rng.wrapping_add(0x9e37_79b9_7f4a_7c15);
        let mut z = self.rng;
        z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
        ((z ^ (z >> 31)) % len.max(1) as u64) as usize
    }
}

impl ViewerApp {
    /// Before the UI pass: times what the last pass drew and starts the next step. `cpu_ms`: eframe's CPU
    /// time of the previous frame.
    pub(super) fn bench_logic(&mut self, ctx: &egui::Context, cpu_ms: Option<f64>) {
        let Some(mut bench) = self.bench.take() else { return };
        let now = Instant::now();
        if bench.phase_started.elapsed().as_secs_f64() > PHASE_TIMEOUT_S
            && !matches!(bench.phase, Phase::Done)
        {
            bench.report.errors.push(format!("a step took over {PHASE_TIMEOUT_S} s; stopped there"));
            bench.phase = Phase::Done;
        }
        match bench.phase {
            Phase::Opening => {
                if self.error.is_some() {
                    bench.report.errors.push("the recording did not open".into());
                    bench.phase = Phase::Done;
                } else if self.drawn_index().is_some()
                    && self.session.as_ref().is_some_and(|s| s.info.scores_progress >= 1.0)
                {
                    // Settled: the first frame is on screen and the scoring run over the recording's BEV
                    // maps (a background job at open) is over.
                    self.start_seeks(&mut bench, ctx);
                } else {
                    // The scoring run's progress does not wake the window.
                    ctx.request_repaint_after(std::time::Duration::from_millis(50));
                }
            }
            Phase::Seeking { k, index, at, painted: true, cold } => {
                let ms = now.duration_since(at).as_secs_f64() * 1e3;
                bench.seek_ms.push(ms);
                bench.draw_cpu_ms.extend(cpu_ms);
                if cold && let Some(session) = &self.session {
                    bench.cold_ms.push(ms);
                    bench.cold_decode_ms.extend(session.decode_ms_of.get(&index));
                }
                if k + 1 < bench.plan.seeks {
                    // As a click: this pass moves the cursor and waits a little for the frame's decode (a
                    // cached frame, or one decoded in time, is drawn by this very pass).
                    self.seek_random(&mut bench, ctx, k + 1);
                } else {
                    self.start_zoom(&mut bench);
                    ctx.request_repaint();
                }
            }
            Phase::Zooming { at, painted: true } => {
                bench.report.zoom_full_resolution_ms = Some(now.duration_since(at).as_secs_f64() * 1e3);
                if let Some(frame) = self.session.as_ref().and_then(|s| s.shown.as_ref()) {
                    let (denominator, part) = match &frame.detail {
                        Some(d) => (d.denominator, [d.image.size[0] as u32, d.image.size[1] as u32]),
                        None => (frame.decode_denominator, [frame.texture_width(), 0]),
                    };
                    bench.report.zoom_width = frame.pano_size[0].div_ceil(denominator.max(1));
                    bench.report.zoom_part_px = part;
                }
                self.set_pano_zoom(1.0);
                bench.phase = Phase::Idle { left: IDLE_FRAMES + 2 };
                bench.phase_started = now;
                ctx.request_repaint();
            }
            Phase::Idle { left } => {
                // The first two frames after the zoom still upload and settle.
                if left <= IDLE_FRAMES
                    && let Some(ms) = cpu_ms
                {
                    bench.idle_ms.push(ms);
                }
                if left <= IDLE_FRAMES
                    && let Some(last) = bench.last_ui
                {
                    bench.idle_interval_ms.push(now.duration_since(last).as_secs_f64() * 1e3);
                }
                bench.last_ui = Some(now);
                bench.phase_started = now;
                if left == 0 {
                    bench.last_ui = None;
                    self.start_playback(&mut bench);
                } else {
                    bench.phase = Phase::Idle { left: left - 1 };
                }
                ctx.request_repaint();
            }
            Phase::Playing { at, .. } => {
                if let Some(last) = bench.last_ui {
                    bench.longest_gap_ms =
                        bench.longest_gap_ms.max(now.duration_since(last).as_secs_f64() * 1e3);
                }
                bench.last_ui = Some(now);
                bench.ui_frames += 1;
                bench.phase_started = now;
                if now.duration_since(at).as_secs_f64() >= bench.plan.playback_s {
                    self.persisted.playback.playing = false;
                    bench.report.playback =
                        Some(playback_report(&bench, now.duration_since(at).as_secs_f64()));
                    bench.phase = Phase::Done;
                }
            }
            _ => {}
        }
        if matches!(bench.phase, Phase::Done) {
            self.finish_bench(bench, ctx);
            return;
        }
        self.bench = Some(bench);
    }

    /// After the UI pass: notes whether the frame (or sharpness) the step waits for was drawn.
    pub(super) fn bench_painted(&mut self, ctx: &egui::Context) {
        let drawn = self.drawn_index();
        let need = self.pano_need;
        let full =
            self.session.as_ref().and_then(|s| s.shown.as_ref()).is_some_and(|f| f.sharp_where_shown(&need));
        let current = self.timeline.current;
        let Some(bench) = &mut self.bench else { return };
        match &mut bench.phase {
            Phase::Seeking { index, painted, .. } if drawn == Some(*index) => *painted = true,
            Phase::Zooming { painted, .. } if full && drawn == Some(current) => *painted = true,
            Phase::Playing { .. } => {
                bench.slots.pass(current, drawn, self.timeline.len());
                return;
            }
            _ => return,
        }
        // Time it at the next pass, after this one is rendered.
        ctx.request_repaint();
    }

    /// The index of the frame on screen.
    fn drawn_index(&self) -> Option<usize> {
        self.session.as_ref()?.shown.as_ref().map(|f| f.frame.index)
    }

    fn start_seeks(&mut self, bench: &mut Bench, ctx: &egui::Context) {
        if let Some(frame) = self.session.as_ref().and_then(|s| s.shown.as_ref()) {
            bench.report.pano_size = frame.pano_size;
        }
        if bench.plan.seeks > 0 {
            self.seek_random(bench, ctx, 0);
        } else {
            self.start_playback(bench);
            ctx.request_repaint();
        }
    }

    /// Seek `k`: a frame not in the cache when there is one (a cold seek, as a click far away is).
    fn seek_random(&mut self, bench: &mut Bench, ctx: &egui::Context, k: usize) {
        let len = self.timeline.len();
        let mut index = bench.random(len);
        let mut cold = false;
        if let Some(session) = &self.session {
            for _ in 0..64 {
                cold = !session.cache.contains(index);
                if cold && index != self.timeline.current {
                    break;
                }
                index = bench.random(len);
            }
            cold = !session.cache.contains(index);
        }
        bench.phase = Phase::Seeking { k, index, at: Instant::now(), painted: false, cold };
        bench.phase_started = Instant::now();
        self.seek(ctx, index);
    }

    fn start_zoom(&mut self, bench: &mut Bench) {
        if let Some(frame) = self.session.as_ref().and_then(|s| s.shown.as_ref()) {
            bench.report.decoded_width = frame.texture_width();
            bench.report.decode_denominator = frame.decode_denominator;
        }
        self.set_pano_zoom(ZOOM);
        bench.phase = Phase::Zooming { at: Instant::now(), painted: false };
        bench.phase_started = Instant::now();
    }

    fn start_playback(&mut self, bench: &mut Bench) {
        if bench.plan.playback_s <= 0.0 {
            bench.phase = Phase::Done;
            return;
        }
        bench.slots = Slots::default();
        self.persisted.playback.speed = 1.0;
        self.persisted.playback.loop_at_end = true;
        self.persisted.playback.playing = true;
        bench.phase = Phase::Playing { at: Instant::now() };
        bench.phase_started = Instant::now();
    }

    /// Zooms the panorama view about its centre as a scroll would (through its settings).
    pub(super) fn set_pano_zoom(&mut self, zoom: f64) {
        let Some(plugin) = self.plugins.iter_mut().find(|p| p.id() == "panorama") else { return };
        let Ok(mut settings) = serde_json::from_str::<serde_json::Value>(&plugin.save_settings()) else {
            return;
        };
        settings["view"] = serde_json::json!({ "zoom": zoom, "centre": [0.5, 0.5] });
        plugin.load_settings(&settings.to_string());
    }

    fn finish_bench(&mut self, mut bench: Bench, ctx: &egui::Context) {
        let report = &mut bench.report;
        report.scrub = Latencies::of(std::mem::take(&mut bench.seek_ms));
        report.scrub_cold = Latencies::of(std::mem::take(&mut bench.cold_ms));
        report.scrub_cold_decode_ms = Latencies::of(std::mem::take(&mut bench.cold_decode_ms));
        report.scrub_draw_cpu_ms = Latencies::of(std::mem::take(&mut bench.draw_cpu_ms));
        report.idle_frame_ms = Latencies::of(std::mem::take(&mut bench.idle_ms));
        report.idle_frame_interval_ms = Latencies::of(std::mem::take(&mut bench.idle_interval_ms));
        report.frames = self.timeline.len();
        report.cores = std::thread::available_parallelism().map_or(1, |n| n.get());
        report.workers = self.startup.workers;
        report.renderer = bench.plan.renderer.to_owned();
        if let Some(session) = &self.session {
            // The reference decodes run alone: no wishes left, the decodes under way finished (or 2 s).
            session.loader.want([], 0);
            let start = Instant::now();
            while session.loader.busy() && start.elapsed().as_secs_f64() < 2.0 {
                std::thread::sleep(std::time::Duration::from_millis(5));
            }
            report.recording = session.info.name.clone();
            let frames: Vec<Arc<ViewFrame>> = (0..self.timeline.len())
                .filter_map(|k| session.cache.peek(k).cloned())
                .take(REFERENCE_DECODES)
                .collect();
            let mut ms = Vec::new();
            for frame in frames {
                let start = Instant::now();
                match frame.frame.pano.to_rgb8_scaled(u32::MAX) {
                    Ok(full) => {
                        ms.push(start.elapsed().as_secs_f64() * 1e3);
                        report.full_decoder = full.decoder.to_owned();
                    }
                    Err(err) => report.errors.push(format!("reference decode: {err}")),
                }
            }
            report.full_decode_ms = Latencies::of(ms).map(|l| l.p50);
        }
        print_report(report, bench.plan.json);
        ctx.send_viewport_cmd(egui::ViewportCommand::Close);
    }
}

fn playback_report(bench: &Bench, seconds: f64) -> PlaybackReport {
    let mut slots = bench.slots.clone();
    slots.close();
    PlaybackReport {
        seconds,
        frames_due: slots.due(),
        drawn_on_time: slots.on_time,
        dropped: slots.dropped.len(),
        dropped_frames: slots.dropped,
        ui_frames: bench.ui_frames,
        longest_ui_gap_ms: bench.longest_gap_ms,
    }
}

/// Playback's frame slots: while the cursor is on a frame, that frame is due; it was drawn on time when a
/// UI pass drew it before the cursor moved on. Frames the cursor jumped over were due and never drawn.
#[derive(Clone, Debug, Default, PartialEq)]
struct Slots {
    /// The frame the cursor is on, and whether a pass drew it yet.
    open: Option<(usize, bool)>,
    on_time: usize,
    /// The frames due and not drawn, in order.
    dropped: Vec<usize>,
}

impl Slots {
    /// One UI pass: the cursor on `current` of `len` frames, `drawn` on screen.
    fn pass(&mut self, current: usize, drawn: Option<usize>, len: usize) {
        match self.open {
            Some((at, _)) if at == current => {}
            Some((at, _)) => {
                self.close();
                // The frames strictly between the last slot and this one (forward, across the loop).
                let len = len.max(1);
                let skipped = (current + len - at - 1) % len;
                self.dropped.extend((1..=skipped).map(|k| (at + k) % len));
                self.open = Some((current, false));
            }
            None => self.open = Some((current, false)),
        }
        if drawn == Some(current)
            && let Some((_, shown)) = &mut self.open
        {
            *shown = true;
        }
    }

    /// Frames due: drawn on time or dropped.
    fn due(&self) -> usize {
        self.on_time + self.dropped.len()
    }

    fn close(&mut self) {
        if let Some((at, shown)) = self.open.take() {
            self.on_time += usize::from(shown);
            if !shown {
                self.dropped.push(at);
            }
        }
    }
}

fn print_report(report: &BenchReport, json: bool) {
    if json {
        match serde_json::to_string_pretty(report) {
            Ok(text) => println!("{text}"),
            Err(err) => eprintln!("hpano: the benchmark report: {err}"),
        }
        return;
    }
    println!(
        "{} ({} frames, {}x{}, drawn by {})",
        report.recording, report.frames, report.pano_size[0], report.pano_size[1], report.renderer
    );
    if let Some(s) = &report.scrub {
        println!(
            "scrub: {} seeks, click -> frame drawn p50 {:.1} ms, p95 {:.1} ms, max {:.1} ms, decoded at {} px (1/{})",
            s.ms.len(),
            s.p50,
            s.p95,
            s.max,
            report.decoded_width,
            report.decode_denominator
        );
    }
    if let (Some(s), Some(d)) = (&report.scrub_cold, &report.scrub_cold_decode_ms) {
        println!(
            "scrub, frames not cached at the click: {} seeks, p50 {:.1} ms, p95 {:.1} ms, max {:.1} ms; their \
             decode p50 {:.1} ms, p95 {:.1} ms",
            s.ms.len(),
            s.p50,
            s.p95,
            s.max,
            d.p50,
            d.p95
        );
    }
    if let Some(ms) = report.zoom_full_resolution_ms {
        println!(
            "zoom: full resolution ({} px wide; the {} x {} px in and around the view decoded) drawn in {ms:.1} ms",
            report.zoom_width, report.zoom_part_px[0], report.zoom_part_px[1]
        );
    }
    if let Some(idle) = &report.idle_frame_ms {
        println!("idle UI frame: p50 {:.2} ms, p95 {:.2} ms (CPU)", idle.p50, idle.p95);
    }
    if let Some(gap) = &report.idle_frame_interval_ms {
        println!("idle UI pass to pass: p50 {:.1} ms, p95 {:.1} ms (wall)", gap.p50, gap.p95);
    }
    if let Some(p) = &report.playback {
        println!(
            "playback: {:.1} s, {} frames due, {} drawn on time, {} dropped; longest UI gap {:.1} ms",
            p.seconds, p.frames_due, p.drawn_on_time, p.dropped, p.longest_ui_gap_ms
        );
    }
    if let Some(ms) = report.full_decode_ms {
        println!("reference: one full-size decode ({}) {ms:.1} ms", report.full_decoder);
    }
    for err in &report.errors {
        println!("error: {err}");
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn order_statistics_of_latencies() {
        let l = Latencies::of((1..=20).map(f64::from).collect()).unwrap();
        assert_eq!((l.p50, l.p95, l.max), (11.0, 19.0, 20.0));
        assert!(Latencies::of(Vec::new()).is_none());
    }

    #[test]
    fn playback_slots_count_skipped_and_late_frames_across_the_loop() {
        let mut slots = Slots::default();
        slots.pass(8, Some(7), 10); // 8 due, not drawn yet
        slots.pass(8, Some(8), 10); // drawn in its slot
        slots.pass(9, Some(8), 10); // 9 due; the previous frame still on screen
        slots.pass(1, Some(1), 10); // 9 never drawn, 0 jumped over, 1 drawn at once
        slots.close();
        assert_eq!((slots.due(), slots.on_time), (4, 2));
        assert_eq!(slots.dropped, [9, 0]);
    }

    #[test]
    fn random_seeks_stay_in_range_and_vary() {
        let mut bench = Bench::new(BenchPlan::default());
        let picks: Vec<usize> = (0..50).map(|_| bench.random(10)).collect();
        assert!(picks.iter().all(|&k| k < 10));
        assert!(picks.iter().collect::<std::collections::HashSet<_>>().len() >= 8);
    }
}
