//! The review's HTML report: one self-contained page (inline CSS and SVG, thumbnails as data URIs, nothing
//! fetched) over many runs' reviews. It only lays out what `run` holds; it measures and flags nothing.

use std::collections::BTreeSet;
use std::fmt::Write as _;
use std::path::Path;

use crate::flags::{self, Thresholds};
use crate::run::{Flag, FrameRow, Moment, RunReview, RunRow};

/// The names in [`ReportContext::thresholds`] that draw a plot's threshold line (those of
/// [`Thresholds::named`]).
pub const MAX_OFFSET_MS: &str = "max_offset_ms";
pub const MAX_EXTRINSIC_DEG: &str = "max_extrinsic_deg";
pub const MAX_EXTRINSIC_M: &str = "max_extrinsic_m";
pub const MAX_DRIFT_DEG: &str = "max_drift_deg";
pub const MIN_FRAME_ACCURACY: &str = "min_frame_accuracy";

/// How the report was made, for its header.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct ReportContext {
    pub title: String,
    /// ISO 8601 date and time, as the caller has it.
    pub generated_at: String,
    /// The command line that made the report.
    pub command: String,
    /// Name and value of each threshold, e.g. `("max_offset_ms", "20")` ([`Thresholds::named`]).
    pub thresholds: Vec<(String, String)>,
}

impl ReportContext {
    /// The named threshold, when given and a number.
    fn threshold(&self, name: &str) -> Option<f64> {
        let (_, value) = self.thresholds.iter().find(|(n, _)| n == name)?;
        value.trim().parse::<f64>().ok().filter(|v| v.is_finite())
    }

    /// The thresholds the flags' explanations quote: those given, the defaults for the others.
    fn rules(&self) -> Thresholds {
        let mut t = Thresholds::default();
        for (name, field) in [
            (MAX_OFFSET_MS, &mut t.max_offset_ms),
            (MAX_EXTRINSIC_DEG, &mut t.max_extrinsic_deg),
            (MAX_EXTRINSIC_M, &mut t.max_extrinsic_m),
            (MAX_DRIFT_DEG, &mut t.max_drift_deg),
            (MIN_FRAME_ACCURACY, &mut t.min_frame_accuracy),
        ] {
            if let Some(v) = self.threshold(name) {
                *field = v;
            }
        }
        t
    }
}

/// Appends formatted text to a `String` (which cannot fail).
macro_rules! put {
    ($out:expr, $($arg:tt)*) => {
        $out.write_fmt(format_args!($($arg)*)).expect("writing to a String")
    };
}

/// What a null value shows.
const DASH: &str = "\u{2013}";

/// The whole report: header and summary, the runs table (flagged runs first, most flags first), then one
/// section per run in the same order with its flags explained, its per-frame plots and its moments.
pub fn render(reviews: &[RunReview], context: &ReportContext) -> String {
    let mut order: Vec<&RunReview> = reviews.iter().collect();
    order.sort_by(|a, b| b.run.flags.len().cmp(&a.run.flags.len()).then_with(|| a.run.path.cmp(&b.run.path)));
    let anchors = anchors(&order);
    let rules = context.rules();

    let mut out = String::with_capacity(64 * 1024);
    write_head(&mut out, context);
    if order.is_empty() {
        out.push_str(
            "<p class=\"none\">No runs were reviewed: no recording was found, or no part file to merge.</p>\n",
        );
    } else {
        write_summary(&mut out, &order);
        write_runs_table(&mut out, &order, &anchors);
        for (review, anchor) in order.iter().zip(&anchors) {
            write_run_section(&mut out, review, anchor, context, &rules);
        }
    }
    out.push_str(SORT_SCRIPT);
    out.push_str("</body>\n</html>\n");
    out
}

/// Escapes text for HTML content and attribute values alike.
fn escape(text: &str) -> String {
    let mut out = String::with_capacity(text.len());
    for c in text.chars() {
        match c {
            '&' => out.push_str("&amp;"),
            '<' => out.push_str("&lt;"),
            '>' => out.push_str("&gt;"),
            '"' => out.push_str("&quot;"),
            '\'' => out.push_str("&#39;"),
            c => out.push(c),
        }
    }
    out
}

/// Quotes a word for a POSIX shell when it holds anything but the usual path characters.
pub fn shell_quote(word: &str) -> String {
    let plain =
        !word.is_empty() && word.chars().all(|c| c.is_ascii_alphanumeric() || "/._-+,:=@%".contains(c));
    if plain { word.to_owned() } else { format!("'{}'", word.replace('\'', "'\\''")) }
}

/// The command that opens a frame in the viewer.
fn view_command(path: &str, frame: u32) -> String {
    format!("hpano view {} --frame {frame}", shell_quote(path))
}

/// One fragment id per run, from its id (stable across reports), unique within this one.
fn anchors(order: &[&RunReview]) -> Vec<String> {
    let mut taken = BTreeSet::new();
    order
        .iter()
        .enumerate()
        .map(|(i, review)| {
            let id: String = review
                .run
                .run_id
                .chars()
                .map(|c| if c.is_ascii_alphanumeric() || c == '-' || c == '_' { c } else { '_' })
                .collect();
            let mut anchor = format!("run-{id}");
            if id.is_empty() || !taken.insert(anchor.clone()) {
                anchor = format!("run-{id}-{i}");
                taken.insert(anchor.clone());
            }
            anchor
        })
        .collect()
}

/// The last component of a file or folder path (a bag folder may end in a slash).
fn file_name(path: &str) -> &str {
    Path::new(path).file_name().and_then(|n| n.to_str()).unwrap_or(path)
}

/// A number with `decimals` digits, an en dash when not finite; never "-0.0".
fn num(value: f64, decimals: usize) -> String {
    if !value.is_finite() {
        return DASH.to_owned();
    }
    let text = format!("{value:.decimals$}");
    match text.strip_prefix('-') {
        Some(rest) if rest.chars().all(|c| c == '0' || c == '.') => rest.to_owned(),
        _ => text,
    }
}

fn finite(value: Option<f64>) -> Option<f64> {
    value.filter(|v| v.is_finite())
}

fn opt(value: Option<f64>, decimals: usize) -> String {
    value.map_or_else(|| DASH.to_owned(), |v| num(v, decimals))
}

/// About three significant digits of a value of that magnitude.
fn decimals_for(magnitude: f64) -> usize {
    let magnitude = magnitude.abs();
    if !magnitude.is_finite() || magnitude == 0.0 {
        return 2;
    }
    (2.0 - magnitude.log10().floor()).clamp(0.0, 4.0) as usize
}

fn duration(seconds: f64) -> String {
    if !seconds.is_finite() || seconds <= 0.0 {
        return DASH.to_owned();
    }
    let whole = seconds.round() as u64;
    match whole {
        _ if seconds < 60.0 => format!("{seconds:.1} s"),
        _ if whole < 3600 => format!("{} min {:02} s", whole / 60, whole % 60),
        _ => format!("{} h {:02} min", whole / 3600, whole / 60 % 60),
    }
}

fn plural(count: usize, one: &str, many: &str) -> String {
    format!("{count} {}", if count == 1 { one } else { many })
}

fn flag_meaning(flag: Flag) -> &'static str {
    match flag {
        Flag::Unreadable => "the recording could not be opened",
        Flag::Damaged => "opening or decoding met damage",
        Flag::MissingSensor => "no panoramas, or no LiDAR scan paired with any",
        Flag::DroppedFrames => "panoramas or scans missing by the median period",
        Flag::ClockOffset => "camera-LiDAR stamp offset beyond the threshold",
        Flag::Miscalibrated => "the recorded extrinsic is off",
        Flag::Drift => "the best rotation moves away from the run's own",
        Flag::ModelFailure => "the model's frame accuracy below the threshold",
    }
}

/// A flag as a coloured badge (the colours are the `.f-*` classes of the style sheet).
fn badge(flag: Flag) -> String {
    let name = flag.as_str();
    format!("<span class=\"b f-{name}\" title=\"{}\">{name}</span>", flag_meaning(flag))
}

fn badges(flags: &[Flag]) -> String {
    flags.iter().map(|&f| badge(f)).collect::<Vec<_>>().join(" ")
}

fn write_head(out: &mut String, context: &ReportContext) {
    let title = escape(&context.title);
    put!(
        out,
        "<!DOCTYPE html>\n<html lang=\"en\">\n<head>\n<meta charset=\"utf-8\">\n\
         <meta name=\"viewport\" content=\"width=device-width, initial-scale=1\">\n\
         <meta http-equiv=\"Content-Security-Policy\" content=\"default-src 'none'; img-src data:; \
         style-src 'unsafe-inline'; script-src 'unsafe-inline'\">\n<title>{title}</title>\n\
         <style>{STYLE}</style>\n</head>\n<body>\n<header id=\"top\">\n<h1>{title}</h1>\n"
    );
    put!(
        out,
        "<p class=\"meta\">Generated {} by <code>{}</code></p>\n",
        escape(&context.generated_at),
        escape(&context.command)
    );
    if !context.thresholds.is_empty() {
        out.push_str("<p class=\"meta\">Thresholds: ");
        for (name, value) in &context.thresholds {
            put!(out, "<span class=\"th\">{} = {}</span> ", escape(name), escape(value));
        }
        out.push_str("</p>\n");
    }
    out.push_str("</header>\n");
}

/// Totals, and per flag (the badges' legend) how many runs and frames carry it.
fn write_summary(out: &mut String, order: &[&RunReview]) {
    let frames: u64 = order.iter().map(|r| u64::from(r.run.frames)).sum();
    let flagged_runs = order.iter().filter(|r| !r.run.flags.is_empty()).count();
    let all_frames = || order.iter().flat_map(|r| &r.frames);
    let flagged_frames = all_frames().filter(|f| !f.flags.is_empty()).count();
    put!(
        out,
        "<section class=\"summary\">\n<h2>Summary</h2>\n<p><b>{}</b>, <b>{frames}</b> panorama frames; \
         <b>{}</b> flagged, <b>{}</b> flagged.</p>\n",
        plural(order.len(), "run", "runs"),
        plural(flagged_runs, "run", "runs"),
        plural(flagged_frames, "frame", "frames"),
    );
    out.push_str(
        "<table class=\"legend\"><thead><tr><th class=\"l\">flag</th><th class=\"l\">meaning</th>\
         <th>runs</th><th>frames</th></tr></thead>\n<tbody>\n",
    );
    for flag in Flag::ALL {
        let runs = order.iter().filter(|r| r.run.flags.contains(&flag)).count();
        let frames = all_frames().filter(|f| f.flags.contains(&flag)).count();
        let quiet = if runs == 0 && frames == 0 { " class=\"quiet\"" } else { "" };
        put!(
            out,
            "<tr{quiet}><td class=\"l\">{}</td><td class=\"l\">{}</td><td>{runs}</td><td>{frames}</td></tr>\n",
            badge(flag),
            flag_meaning(flag)
        );
    }
    out.push_str("</tbody></table>\n</section>\n");
}

/// The runs table's columns: header text and title.
const COLUMNS: [(&str, &str); 15] = [
    ("run", "file or bag folder; the full path is its tooltip"),
    ("flags", "why the run is flagged"),
    ("duration", "first to last panorama"),
    ("frames", "panorama frames / with a paired LiDAR scan"),
    ("rate Hz", "panorama / LiDAR message rate"),
    ("dropped", "panoramas / scans missing by the median period"),
    ("max gap ms", "largest time between panoramas / scans"),
    ("offset ms", "camera-LiDAR stamp offset: median / largest magnitude"),
    ("points", "LiDAR points per scan, median"),
    ("NID", "NID at the recorded extrinsic, median over the scored frames (lower is better)"),
    ("extrinsic °", "rotation from the recorded extrinsic to the frames' best, median"),
    ("drift °", "largest rotation of a frame's best from the run's median best"),
    ("refine", "the quick refinement's correction ± its spread between the two halves of the frames"),
    ("model", "accuracy / mIoU over the scored frames"),
    ("damage / error", "what opening and decoding met"),
];

fn write_runs_table(out: &mut String, order: &[&RunReview], anchors: &[String]) {
    out.push_str(
        "<section>\n<h2>Runs</h2>\n<p class=\"meta\">Flagged runs first. Click a column to sort (with \
         JavaScript); a run's name leads to its section.</p>\n<div class=\"scroll\"><table class=\"runs sort\">\
         <thead><tr>",
    );
    for (i, (name, title)) in COLUMNS.iter().enumerate() {
        let class = if i <= 1 || i == COLUMNS.len() - 1 { " class=\"l\"" } else { "" };
        put!(out, "<th{class} title=\"{}\">{name}</th>", escape(title));
    }
    out.push_str("</tr></thead>\n<tbody>\n");
    for (review, anchor) in order.iter().zip(anchors) {
        write_run_row(out, &review.run, anchor);
    }
    out.push_str("</tbody></table></div>\n</section>\n");
}

/// A numeric cell: its text, and the value the sort script orders it by (empty when null).
fn cell(out: &mut String, sort_by: Option<f64>, text: &str) {
    let key = sort_by.filter(|v| v.is_finite()).map_or(String::new(), |v| v.to_string());
    put!(out, "<td data-v=\"{key}\">{text}</td>");
}

fn pair(a: String, b: String) -> String {
    format!("{a} / {b}")
}

/// A value ± its spread, then the unit (with its space, if any).
fn plus_minus(value: Option<f64>, sd: Option<f64>, decimals: usize, unit: &str) -> String {
    match (value, sd) {
        (None, _) => DASH.to_owned(),
        (Some(v), None) => format!("{}{unit}", num(v, decimals)),
        (Some(v), Some(sd)) => format!("{} ± {}{unit}", num(v, decimals), num(sd, decimals)),
    }
}

fn write_run_row(out: &mut String, run: &RunRow, anchor: &str) {
    let row_class = if run.flags.is_empty() { "" } else { " class=\"flagged\"" };
    put!(
        out,
        "<tr{row_class}><td class=\"l\"><a href=\"#{anchor}\" title=\"{}\">{}</a></td>",
        escape(&run.path),
        escape(file_name(&run.path))
    );
    put!(out, "<td class=\"l fl\" data-v=\"{}\">{}</td>", run.flags.len(), badges(&run.flags));
    let has_frames = run.frames > 0;
    cell(out, Some(run.duration_s), &if has_frames { duration(run.duration_s) } else { DASH.to_owned() });
    cell(out, Some(f64::from(run.frames)), &format!("{} / {}", run.frames, run.scans));
    cell(out, run.pano_rate_hz, &pair(opt(run.pano_rate_hz, 1), opt(run.lidar_rate_hz, 1)));
    let dropped = (run.pano_dropped + run.lidar_dropped) as f64;
    cell(out, Some(dropped), &format!("{} / {}", run.pano_dropped, run.lidar_dropped));
    cell(out, run.pano_max_gap_ms, &pair(opt(run.pano_max_gap_ms, 0), opt(run.lidar_max_gap_ms, 0)));
    cell(out, run.offset_ms_max_abs, &pair(opt(run.offset_ms_median, 1), opt(run.offset_ms_max_abs, 1)));
    cell(out, run.points_per_scan_median, &opt(run.points_per_scan_median, 0));
    cell(out, run.nid_median, &opt(run.nid_median, 3));
    cell(out, run.extrinsic_offset_deg, &opt(run.extrinsic_offset_deg, 2));
    cell(out, run.drift_deg, &opt(run.drift_deg, 2));
    let refine = match run.refine_rotation_deg {
        None => DASH.to_owned(),
        Some(_) => format!(
            "{}<br>{}",
            plus_minus(run.refine_rotation_deg, run.refine_rotation_sd_deg, 2, "°"),
            plus_minus(run.refine_translation_m, run.refine_translation_sd_m, 3, " m")
        ),
    };
    cell(out, run.refine_rotation_deg, &refine);
    cell(out, run.accuracy, &pair(opt(run.accuracy, 3), opt(run.miou, 3)));
    write_damage_cell(out, run);
    out.push_str("</tr>\n");
}

/// The error, or the first damage and how many more (all of it in the tooltip).
fn write_damage_cell(out: &mut String, run: &RunRow) {
    let all: Vec<&str> = run.error.iter().chain(&run.damage).map(String::as_str).collect();
    let Some(first) = all.first() else {
        out.push_str("<td class=\"l dmg\"></td>");
        return;
    };
    const SHOWN_CHARS: usize = 120;
    let mut shown: String = first.chars().take(SHOWN_CHARS).collect();
    if first.chars().count() > SHOWN_CHARS {
        shown.push('…');
    }
    let more = if all.len() > 1 { format!(" (+{} more)", all.len() - 1) } else { String::new() };
    put!(out, "<td class=\"l dmg\" title=\"{}\">{}{more}</td>", escape(&all.join("\n")), escape(&shown));
}

fn write_run_section(
    out: &mut String,
    review: &RunReview,
    anchor: &str,
    context: &ReportContext,
    rules: &Thresholds,
) {
    let run = &review.run;
    put!(
        out,
        "<section class=\"run\" id=\"{anchor}\">\n<h2>{} <a class=\"up\" href=\"#top\" title=\"to the top\">↑</a></h2>\n\
         <p class=\"path\"><code>{}</code></p>\n",
        escape(file_name(&run.path)),
        escape(&run.path)
    );
    write_facts(out, run);
    if run.flags.is_empty() {
        out.push_str("<p class=\"ok\">No flags.</p>\n");
    } else {
        out.push_str("<ul class=\"why\">\n");
        for &flag in &run.flags {
            let why = flags::explain(flag, run, &review.frames, rules);
            put!(out, "<li>{} {}</li>\n", badge(flag), escape(&why));
        }
        out.push_str("</ul>\n");
    }
    write_plots(out, &review.frames, context);
    write_moments(out, run, &review.moments);
    out.push_str("</section>\n");
}

/// One line of what the run is: size, length, topics, index, model, review time.
fn write_facts(out: &mut String, run: &RunRow) {
    let mut facts = vec![format!("{:.1} MB", run.file_bytes as f64 / 1e6)];
    if run.frames > 0 {
        facts.push(duration(run.duration_s));
    }
    facts.push(format!("{} panorama frames, {} with a scan", run.frames, run.scans));
    for (what, value) in [
        ("panoramas", &run.pano_topic),
        ("LiDAR", &run.lidar_topic),
        ("indexed by", &run.indexed_by),
        ("model", &run.model),
    ] {
        if let Some(value) = value {
            facts.push(format!("{what} {value}"));
        }
    }
    if let Some(parts) = run.bag_parts {
        facts.push(plural(parts as usize, "bag part", "bag parts"));
    }
    if !run.hpano_version.is_empty() {
        facts.push(format!("reviewed in {:.1} s by hpano {}", run.review_seconds, run.hpano_version));
    }
    put!(out, "<p class=\"meta\">{}</p>\n", escape(&facts.join(" · ")));
}

/// A per-frame measure the run sections plot.
struct Measure {
    name: &'static str,
    caption: &'static str,
    value: fn(&FrameRow) -> Option<f64>,
    /// A frame carrying one of these is drawn red on this plot.
    flags: &'static [Flag],
    /// The threshold's name in the context, and whether it bounds the magnitude (a line at ± the value).
    threshold: Option<(&'static str, bool)>,
}

const MEASURES: [Measure; 8] = [
    Measure {
        name: "gap_before_ms",
        caption: "time since the previous panorama, ms",
        value: |f| f.gap_before_ms,
        flags: &[Flag::DroppedFrames],
        threshold: None,
    },
    Measure {
        name: "offset_ms",
        caption: "scan minus panorama header stamp, ms",
        value: |f| f.offset_ms,
        flags: &[Flag::ClockOffset],
        threshold: Some((MAX_OFFSET_MS, true)),
    },
    Measure {
        name: "points",
        caption: "LiDAR points in the paired scan",
        value: |f| f.points.map(f64::from),
        flags: &[Flag::MissingSensor],
        threshold: None,
    },
    Measure {
        name: "nid",
        caption: "NID at the recorded extrinsic (lower is better)",
        value: |f| f.nid,
        flags: &[Flag::Miscalibrated],
        threshold: None,
    },
    Measure {
        name: "extrinsic_offset_deg",
        caption: "the frame's best rotation from the recorded extrinsic, °",
        value: |f| f.extrinsic_offset_deg,
        flags: &[Flag::Miscalibrated],
        threshold: Some((MAX_EXTRINSIC_DEG, false)),
    },
    Measure {
        name: "drift_deg",
        caption: "the frame's best rotation from the run's median, °",
        value: |f| f.drift_deg,
        flags: &[Flag::Drift],
        threshold: Some((MAX_DRIFT_DEG, false)),
    },
    Measure {
        name: "accuracy",
        caption: "model accuracy on the frame",
        value: |f| f.accuracy,
        flags: &[Flag::ModelFailure],
        threshold: Some((MIN_FRAME_ACCURACY, false)),
    },
    Measure {
        name: "miou",
        caption: "model mIoU on the frame",
        value: |f| f.miou,
        flags: &[Flag::ModelFailure],
        threshold: None,
    },
];

/// One plot per measure that any frame has, over the run's time.
fn write_plots(out: &mut String, frames: &[FrameRow], context: &ReportContext) {
    let mut frames: Vec<&FrameRow> = frames.iter().collect();
    frames.sort_by_key(|f| f.frame);
    let mut figures = String::new();
    for measure in &MEASURES {
        let points: Vec<(f64, Option<f64>)> = frames
            .iter()
            .filter(|f| f.time_s.is_finite())
            .map(|f| (f.time_s, finite((measure.value)(f))))
            .collect();
        if points.iter().all(|(_, y)| y.is_none()) {
            continue;
        }
        let flagged: Vec<bool> = frames
            .iter()
            .filter(|f| f.time_s.is_finite())
            .map(|f| f.flags.iter().any(|g| measure.flags.contains(g)))
            .collect();
        let mut thresholds = Vec::new();
        let mut caption = format!("<b>{}</b>", measure.name);
        if let Some((name, magnitude)) = measure.threshold
            && let Some(t) = context.threshold(name)
        {
            let ys = || points.iter().filter_map(|(_, y)| *y);
            if !magnitude || ys().any(|y| y >= 0.0) {
                thresholds.push(t);
            }
            if magnitude && ys().any(|y| y < 0.0) {
                thresholds.push(-t);
            }
            put!(caption, " · threshold {}{t}", if magnitude { "±" } else { "" });
        }
        put!(
            figures,
            "<figure><figcaption>{caption}<span>{}</span></figcaption>{}</figure>\n",
            escape(measure.caption),
            line_plot(&points, &flagged, &thresholds)
        );
    }
    if figures.is_empty() {
        out.push_str("<p class=\"meta\">No per-frame measures.</p>\n");
    } else {
        put!(
            out,
            "<h3>Over the run</h3>\n<p class=\"meta\">Blue: the measure per frame (s since the first \
             frame); red: frames flagged by it; dashed: the threshold.</p>\n<div class=\"plots\">\n{figures}</div>\n"
        );
    }
}

/// The plots' size and margins, px.
const PLOT_W: f64 = 360.0;
const PLOT_H: f64 = 120.0;
const LEFT: f64 = 46.0;
const RIGHT: f64 = 8.0;
const TOP: f64 = 6.0;
const BOTTOM: f64 = 18.0;

/// A coordinate to one decimal, without a trailing ".0".
fn coord(out: &mut String, v: f64) {
    let tenths = (v * 10.0).round() as i64;
    if tenths % 10 == 0 {
        put!(out, "{}", tenths / 10);
    } else {
        put!(out, "{:.1}", tenths as f64 / 10.0);
    }
}

/// Maps data to pixels in the plot's frame.
struct Axes {
    x_min: f64,
    x_span: f64,
    y_min: f64,
    y_span: f64,
}

impl Axes {
    /// The x range of all points; the y range of the values and the thresholds (a flat series gets a
    /// margin around its value).
    fn fit(points: &[(f64, Option<f64>)], thresholds: &[f64]) -> Self {
        let (mut y_min, mut y_max) = (f64::INFINITY, f64::NEG_INFINITY);
        for y in points.iter().filter_map(|p| p.1).chain(thresholds.iter().copied()) {
            y_min = y_min.min(y);
            y_max = y_max.max(y);
        }
        if !(y_max > y_min) {
            let pad = if y_min.is_finite() && y_min != 0.0 { y_min.abs() * 0.1 } else { 1.0 };
            (y_min, y_max) = (y_min - pad, y_min + pad);
        }
        let x_min = points.iter().map(|p| p.0).fold(f64::INFINITY, f64::min);
        let x_max = points.iter().map(|p| p.0).fold(f64::NEG_INFINITY, f64::max);
        let x_span = if x_max > x_min { x_max - x_min } else { 1.0 };
        Self { x_min, x_span, y_min, y_span: y_max - y_min }
    }

    fn px(&self, x: f64, y: f64) -> (f64, f64) {
        let plot_w = PLOT_W - LEFT - RIGHT;
        let plot_h = PLOT_H - TOP - BOTTOM;
        (
            LEFT + (x - self.x_min) / self.x_span * plot_w,
            TOP + (1.0 - (y - self.y_min) / self.y_span) * plot_h,
        )
    }

    /// The pixel a dot of this value sits on (dots on one pixel are drawn once).
    fn pixel(&self, x: f64, y: f64) -> (i64, i64) {
        let (x, y) = self.px(x, y);
        (x.round() as i64, y.round() as i64)
    }
}

/// An SVG line plot of `(x, y)` points in x order (x finite): lines through consecutive values, broken
/// where y is None; where values are sparse (under half the points, e.g. the calibration measures on a few
/// frames) dots joined by a faint line instead. Points with `flagged` set are red dots; `thresholds` are
/// dashed lines.
fn line_plot(points: &[(f64, Option<f64>)], flagged: &[bool], thresholds: &[f64]) -> String {
    let axes = Axes::fit(points, thresholds);
    let mut svg = format!(
        "<svg width=\"{PLOT_W}\" height=\"{PLOT_H}\" viewBox=\"0 0 {PLOT_W} {PLOT_H}\" role=\"img\">\
         <rect class=\"ax\" x=\"{LEFT}\" y=\"{TOP}\" width=\"{}\" height=\"{}\"/>",
        PLOT_W - LEFT - RIGHT,
        PLOT_H - TOP - BOTTOM
    );
    write_ticks(&mut svg, &axes);
    for &t in thresholds {
        let (_, y) = axes.px(axes.x_min, t);
        put!(svg, "<line class=\"th\" x1=\"{LEFT}\" x2=\"{}\" y1=\"", PLOT_W - RIGHT);
        coord(&mut svg, y);
        svg.push_str("\" y2=\"");
        coord(&mut svg, y);
        svg.push_str("\"/>");
    }
    write_series(&mut svg, &axes, points);
    let red: BTreeSet<(i64, i64)> = points
        .iter()
        .zip(flagged)
        .filter_map(|(&(x, y), &flagged)| Some(axes.pixel(x, y.filter(|_| flagged)?)))
        .collect();
    for (x, y) in red {
        put!(svg, "<circle class=\"red\" cx=\"{x}\" cy=\"{y}\" r=\"2.5\"/>");
    }
    svg.push_str("</svg>");
    svg
}

/// The values as lines and dots (see [`line_plot`]).
fn write_series(svg: &mut String, axes: &Axes, points: &[(f64, Option<f64>)]) {
    let values = || values_of(points);
    let sparse = values().count() * 2 < points.len();
    let runs: Vec<Vec<(f64, f64)>> = if sparse {
        vec![values().collect()]
    } else {
        points.split(|p| p.1.is_none()).map(|run| values_of(run).collect()).collect()
    };
    let line_class = if sparse { "sp" } else { "ln" };
    let mut dots = BTreeSet::new();
    for run in &runs {
        if run.len() == 1 || sparse {
            dots.extend(run.iter().map(|&(x, y)| axes.pixel(x, y)));
        }
        if run.len() > 1 {
            put!(svg, "<polyline class=\"{line_class}\" points=\"");
            let line: Vec<(f64, f64)> = run.iter().map(|&(x, y)| axes.px(x, y)).collect();
            for (i, &(x, y)) in thin_columns(&line).iter().enumerate() {
                if i > 0 {
                    svg.push(' ');
                }
                coord(svg, x);
                svg.push(',');
                coord(svg, y);
            }
            svg.push_str("\"/>");
        }
    }
    for (x, y) in dots {
        put!(svg, "<circle class=\"pt\" cx=\"{x}\" cy=\"{y}\" r=\"2\"/>");
    }
}

fn values_of(points: &[(f64, Option<f64>)]) -> impl Iterator<Item = (f64, f64)> + '_ {
    points.iter().filter_map(|&(x, y)| Some((x, y?)))
}

/// The min and max of both axes as labels.
fn write_ticks(svg: &mut String, axes: &Axes) {
    let x_max = axes.x_min + axes.x_span;
    // Enough digits to tell the two apart by about a tenth of the span.
    let y_decimals = (1.0 - axes.y_span.log10().floor()).clamp(0.0, 6.0) as usize;
    let y_max = axes.y_min + axes.y_span;
    let bottom = PLOT_H - BOTTOM;
    let label_x = LEFT - 4.0;
    put!(
        svg,
        "<text x=\"{label_x}\" y=\"{}\" text-anchor=\"end\">{}</text>\
         <text x=\"{label_x}\" y=\"{bottom}\" text-anchor=\"end\">{}</text>",
        TOP + 8.0,
        num(y_max, y_decimals),
        num(axes.y_min, y_decimals),
    );
    let x_decimals = if x_max - axes.x_min >= 10.0 { 0 } else { 1 };
    put!(
        svg,
        "<text x=\"{LEFT}\" y=\"{}\">{}</text><text x=\"{}\" y=\"{}\" text-anchor=\"middle\">time, s</text>\
         <text x=\"{}\" y=\"{}\" text-anchor=\"end\">{}</text>",
        PLOT_H - 5.0,
        num(axes.x_min, x_decimals),
        (LEFT + PLOT_W - RIGHT) / 2.0,
        PLOT_H - 5.0,
        PLOT_W - RIGHT,
        PLOT_H - 5.0,
        num(x_max, x_decimals),
    );
}

/// Of each run of points in one pixel column, keeps the first, the lowest, the highest and the last (in
/// order), so a long run draws as its envelope at a few points per pixel.
fn thin_columns(run: &[(f64, f64)]) -> Vec<(f64, f64)> {
    let mut out = Vec::with_capacity(run.len().min(4 * PLOT_W as usize));
    let mut start = 0;
    while start < run.len() {
        let column = run[start].0.floor();
        let end = start + run[start..].iter().take_while(|p| p.0.floor() == column).count();
        let group = &run[start..end];
        if group.len() <= 4 {
            out.extend_from_slice(group);
        } else {
            let (mut lo, mut hi) = (0, 0);
            for (i, p) in group.iter().enumerate() {
                if p.1 < group[lo].1 {
                    lo = i;
                }
                if p.1 > group[hi].1 {
                    hi = i;
                }
            }
            let mut keep = vec![0, lo, hi, group.len() - 1];
            keep.sort_unstable();
            keep.dedup();
            out.extend(keep.into_iter().map(|i| group[i]));
        }
        start = end;
    }
    out
}

/// A card per moment: the thumbnail, when and why, and the command that opens it.
fn write_moments(out: &mut String, run: &RunRow, moments: &[Moment]) {
    if moments.is_empty() {
        return;
    }
    out.push_str("<h3>Moments</h3>\n<div class=\"moments\">\n");
    for moment in moments {
        out.push_str("<div class=\"card\">");
        if moment.thumbnail_jpeg_base64.is_empty() {
            out.push_str("<div class=\"nothumb\">no thumbnail</div>");
        } else {
            put!(
                out,
                "<img alt=\"frame {}\" src=\"data:image/jpeg;base64,{}\">",
                moment.frame,
                escape(&moment.thumbnail_jpeg_base64)
            );
        }
        let measure = MEASURES.iter().find(|m| m.name == moment.measure);
        put!(
            out,
            "<p><b>frame {} at {} s</b> · <span title=\"{}\">{} = {}</span></p>",
            moment.frame,
            num(moment.time_s, 1),
            escape(measure.map_or("", |m| m.caption)),
            escape(&moment.measure),
            num(moment.value, decimals_for(moment.value))
        );
        if !moment.flags.is_empty() {
            put!(out, "<p>{}</p>", badges(&moment.flags));
        }
        put!(out, "<code>{}</code></div>\n", escape(&view_command(&run.path, moment.frame)));
    }
    out.push_str("</div>\n");
}

const STYLE: &str = "\
:root{--fg:#1f2328;--muted:#59636e;--line:#d1d9e0;--alt:#f6f8fa}
*{box-sizing:border-box}
body{margin:0;padding:16px 24px 40px;font:13px/1.45 system-ui,-apple-system,'Segoe UI',Roboto,'Noto Sans',\
'DejaVu Sans',sans-serif;color:var(--fg);background:#fff}
h1{font-size:22px;margin:0 0 4px}
h2{font-size:17px;margin:28px 0 6px;padding-bottom:4px;border-bottom:1px solid var(--line)}
h3{font-size:14px;margin:14px 0 4px}
p{margin:4px 0}
a{color:#0550ae;text-decoration:none}
a:hover{text-decoration:underline}
a.up{font-size:13px;font-weight:normal;margin-left:6px}
code{font:12px ui-monospace,SFMono-Regular,Menlo,Consolas,'DejaVu Sans Mono',monospace;background:var(--alt);\
padding:1px 4px;border-radius:3px;word-break:break-all}
.meta{color:var(--muted)}
.th{display:inline-block;margin-right:10px;font-family:ui-monospace,Consolas,'DejaVu Sans Mono',monospace;font-size:12px}
.path code{background:none;padding:0;color:var(--muted)}
.none{font-size:15px;margin:24px 0}
table{border-collapse:collapse;font-variant-numeric:tabular-nums}
th,td{padding:3px 6px;border-bottom:1px solid var(--line);text-align:right;vertical-align:top;white-space:nowrap}
th{background:var(--alt);font-weight:600;position:sticky;top:0;cursor:default}
table.sort th{cursor:pointer}
.l{text-align:left}
.scroll{overflow-x:auto}
tbody tr:hover{background:#f3f7fc}
tr.flagged td:first-child{box-shadow:inset 3px 0 #cf222e}
tr.quiet{color:#8c959f}
tr.quiet .b{opacity:.45}
td.fl{white-space:normal;min-width:8em;max-width:15em}
td.dmg{white-space:normal;min-width:14em;max-width:26em;color:#82071e}
.b{display:inline-block;padding:0 7px;margin:1px 0;border-radius:9px;color:#fff;font-size:11px;line-height:18px;\
white-space:nowrap;font-weight:600}
.f-unreadable{background:#24292f}.f-damaged{background:#cf222e}.f-missing_sensor{background:#8250df}
.f-dropped_frames{background:#bc4c00}.f-clock_offset{background:#1b7c83}.f-miscalibrated{background:#bf3989}
.f-drift{background:#0969da}.f-model_failure{background:#4d7c0f}
.why{margin:6px 0;padding-left:18px}
.why li{margin:3px 0}
.ok{color:#1a7f37}
.plots{display:grid;grid-template-columns:repeat(auto-fill,362px);gap:10px 16px;margin:6px 0}
figure{margin:0}
figcaption{font-size:12px;color:var(--muted);white-space:nowrap}
figcaption span{display:block;overflow:hidden;text-overflow:ellipsis}
figcaption b{color:var(--fg);font-weight:600}
svg{display:block;overflow:visible}
svg text{font:10px system-ui,'DejaVu Sans',sans-serif;fill:#59636e}
.ax{fill:#fcfdfe;stroke:#d1d9e0}
.ln{fill:none;stroke:#0969da;stroke-width:1.2;stroke-linejoin:round}
.sp{fill:none;stroke:#8cb8f0;stroke-width:1}
.pt{fill:#0969da}
.red{fill:#cf222e}
line.th{stroke:#cf222e;stroke-width:1;stroke-dasharray:4 3}
.moments{display:grid;grid-template-columns:repeat(auto-fill,minmax(320px,1fr));gap:12px}
.card{border:1px solid var(--line);border-radius:6px;padding:8px;background:var(--alt)}
.card img{display:block;max-width:100%;border-radius:3px;margin-bottom:4px}
.card code{display:block;margin-top:4px;background:#fff;padding:3px 6px}
.nothumb{height:60px;display:flex;align-items:center;justify-content:center;color:#8c959f;border:1px dashed var(--line)}
";

/// Sorts a table by the clicked column (numbers by `data-v`, nulls last); the page reads the same without.
const SORT_SCRIPT: &str = "<script>
for(const t of document.querySelectorAll('table.sort'))t.tHead.addEventListener('click',e=>{
const th=e.target.closest('th');if(!th)return;const i=th.cellIndex,b=t.tBodies[0];
const up=th.dataset.d=th.dataset.d==='up'?'down':'up',s=up==='up'?1:-1;
const key=r=>{const c=r.cells[i],v=c.dataset.v;return v===undefined?c.textContent.toLowerCase():v===''?NaN:+v};
[...b.rows].map(r=>[key(r),r]).sort(([p],[q])=>{if(typeof p==='string')return s*p.localeCompare(q);
if(isNaN(p))return isNaN(q)?0:1;if(isNaN(q))return -1;return s*(p-q)}).forEach(([,r])=>b.appendChild(r))});
</script>
";

#[cfg(test)]
mod tests {
    use super::*;

    fn context() -> ReportContext {
        ReportContext {
            title: "Review of <field> & \"lab\"".into(),
            generated_at: "2025-06-01T12:00:00Z".into(),
            command: "hpano review /data --out /tmp/r".into(),
            thresholds: Thresholds::default().named(),
        }
    }

    fn frame(i: u32) -> FrameRow {
        FrameRow {
            run_id: "walk-1".into(),
            frame: i,
            time_s: f64::from(i) * 0.1,
            gap_before_ms: (i > 0).then_some(100.0),
            offset_ms: Some(2.0),
            points: Some(20_000),
            drift_deg: i.is_multiple_of(10).then_some(0.1),
            ..Default::default()
        }
    }

    fn review(path: &str, frames: u32) -> RunReview {
        RunReview {
            run: RunRow {
                run_id: "walk-1".into(),
                path: path.into(),
                frames,
                scans: frames,
                duration_s: f64::from(frames) * 0.1,
                pano_rate_hz: Some(10.0),
                ..Default::default()
            },
            frames: (0..frames).map(frame).collect(),
            moments: Vec::new(),
        }
    }

    #[test]
    fn escape_covers_markup_and_quotes() {
        assert_eq!(
            escape(r#"<a href="x">Tom & Jerry's</a>"#),
            "&lt;a href=&quot;x&quot;&gt;Tom &amp; Jerry&#39;s&lt;/a&gt;"
        );
        assert_eq!(escape("plain ünïcode"), "plain ünïcode");
        let mut run = review("/data/<script>alert('x')</script>.mcap", 3);
        run.run.damage = vec!["chunk at 12 <bad> & \"short\"".into()];
        run.run.flags = vec![Flag::Damaged];
        let html = render(&[run], &context());
        assert!(!html.contains("<script>alert"), "a path is escaped");
        assert!(!html.contains("<bad>"), "a damage text is escaped");
        assert!(html.contains("&lt;bad&gt; &amp; &quot;short&quot;"));
        assert!(html.contains("Review of &lt;field&gt; &amp; &quot;lab&quot;"));
    }

    #[test]
    fn a_null_measure_shows_an_en_dash() {
        let html = render(&[review("/data/walk.mcap", 5)], &context());
        let row = html.split("<tbody>").nth(2).and_then(|t| t.split("</tr>").next()).unwrap();
        assert!(row.contains("walk.mcap"), "{row}");
        // nid_median is null: its cell (and others) shows the dash; pano rate is set.
        assert!(row.contains(&format!("<td data-v=\"\">{DASH}</td>")), "{row}");
        assert!(row.contains("10.0 / \u{2013}"), "{row}");
    }

    #[test]
    fn a_flagged_frame_is_a_red_point() {
        let mut run = review("/data/walk.mcap", 40);
        run.frames[20].drift_deg = Some(0.9);
        run.frames[20].flags = vec![Flag::Drift];
        run.run.flags = vec![Flag::Drift];
        let html = render(&[run.clone()], &context());
        assert_eq!(html.matches("class=\"red\"").count(), 1, "only on the drift plot");
        let drift = html.split("<b>drift_deg</b>").nth(1).unwrap().split("</figure>").next().unwrap();
        assert!(drift.contains("class=\"red\""), "{drift}");
        assert!(drift.contains("class=\"th\""), "the threshold line");
        run.frames[20].flags.clear();
        assert!(!render(&[run], &context()).contains("class=\"red\""));
    }

    #[test]
    fn the_plot_breaks_at_nulls_and_dots_sparse_values() {
        let dense = [(0.0, Some(1.0)), (1.0, Some(2.0)), (2.0, None), (3.0, Some(1.5)), (4.0, Some(1.0))];
        let svg = line_plot(&dense, &[false; 5], &[]);
        assert_eq!(svg.matches("<polyline class=\"ln\"").count(), 2);
        assert_eq!(svg.matches("<circle").count(), 0);
        let sparse: Vec<_> = (0..20).map(|i| (f64::from(i), (i % 5 == 0).then_some(f64::from(i)))).collect();
        let svg = line_plot(&sparse, &[false; 20], &[2.5]);
        assert_eq!(svg.matches("class=\"pt\"").count(), 4);
        assert_eq!(svg.matches("<polyline class=\"sp\"").count(), 1);
        assert_eq!(svg.matches("<line class=\"th\"").count(), 1);
    }

    #[test]
    fn a_moment_names_its_view_command() {
        let mut run = review("/data/field day/it's.mcap", 5);
        run.moments = vec![Moment {
            frame: 3,
            time_s: 0.3,
            measure: "drift_deg".into(),
            value: 0.42,
            flags: vec![Flag::Drift],
            thumbnail_jpeg_base64: "/9j/4AAQ".into(),
        }];
        let html = render(&[run], &context());
        assert!(html.contains("src=\"data:image/jpeg;base64,/9j/4AAQ\""));
        assert_eq!(
            view_command("/data/field day/it's.mcap", 3),
            r#"hpano view '/data/field day/it'\''s.mcap' --frame 3"#
        );
        assert!(
            html.contains(&format!("<code>{}</code>", escape(&view_command("/data/field day/it's.mcap", 3))))
        );
        assert_eq!(view_command("/data/walk_1.mcap", 7), "hpano view /data/walk_1.mcap --frame 7");
        assert!(html.contains("frame 3 at 0.3 s") && html.contains("drift_deg = 0.420"));
    }

    #[test]
    fn the_document_is_self_contained() {
        let mut run = review("/data/walk.mcap", 30);
        run.moments = vec![Moment { frame: 1, thumbnail_jpeg_base64: "AAAA".into(), ..Default::default() }];
        let html = render(&[run], &context());
        for reference in ["http://", "https://", "src=\"//", "href=\"//", "url("] {
            assert!(!html.contains(reference), "{reference}");
        }
        assert!(html.starts_with("<!DOCTYPE html>") && html.ends_with("</html>\n"));
    }

    #[test]
    fn zero_runs_still_render() {
        let html = render(&[], &context());
        assert!(html.contains("No runs were reviewed"));
        assert!(html.ends_with("</html>\n"));
    }

    #[test]
    fn flagged_runs_come_first_and_link_to_their_sections() {
        let mut bad = review("/data/b.mcap", 3);
        bad.run.run_id = "b.mcap-1f".into();
        bad.run.flags = vec![Flag::DroppedFrames, Flag::Drift];
        bad.run.pano_dropped = 7;
        bad.run.pano_max_gap_ms = Some(412.0);
        let good = review("/data/a.mcap", 3);
        let html = render(&[good, bad], &context());
        let b = html.find("href=\"#run-b_mcap-1f\"").unwrap();
        assert!(b < html.find("href=\"#run-walk-1\"").unwrap());
        assert!(html.contains("id=\"run-b_mcap-1f\""));
        assert!(html.contains("7 panoramas"), "the flag explained");
    }

    #[test]
    fn a_hundred_runs_of_a_hundred_frames_stay_small() {
        let reviews: Vec<RunReview> = (0..100)
            .map(|i| {
                let mut r = review(&format!("/data/run_{i}.mcap"), 100);
                r.run.run_id = format!("run-{i}");
                for f in &mut r.frames {
                    f.nid = Some(0.9);
                    f.accuracy = Some(0.8);
                    f.miou = Some(0.5);
                    f.extrinsic_offset_deg = Some(0.1);
                }
                r
            })
            .collect();
        let html = render(&reviews, &context());
        assert!(html.len() < 3_000_000, "{} bytes", html.len());
    }

    #[test]
    fn long_runs_are_thinned_to_the_pixel_columns() {
        let points: Vec<_> = (0..100_000).map(|i| (f64::from(i), Some(f64::from(i % 7)))).collect();
        let svg = line_plot(&points, &vec![false; points.len()], &[]);
        assert!(svg.len() < 40_000, "{} bytes", svg.len());
    }
}
