//! `hpano info`: what a recording holds and what we understood of it (a superset of `mcap info`).
//! Owns the report and its two renderings (table, stable JSON); reading and decoding are `recording`'s.

use std::path::PathBuf;

use std::io::Write as _;

use anyhow::Context as _;
use recording::{
    file::{ChannelInfo, Recording},
    frames::{self, Topics},
    image_decode,
    msgs::decode::Decoded,
    pointcloud,
};
use serde::Serialize;

#[derive(Debug, clap::Args)]
pub struct InfoArgs {
    /// The MCAP recording to summarise (never modified).
    pub file: PathBuf,
    /// Print stable JSON for scripts instead of the table (schema: docs/info-json.md).
    #[arg(long)]
    pub json: bool,
    /// Scan the whole file even when it has a summary (also verifies every chunk's CRC).
    #[arg(long)]
    pub linear: bool,
}

/// The JSON document of `hpano info --json` (version 1; fields are only ever added).
#[derive(Debug, Serialize)]
pub struct InfoReport {
    pub version: u32,
    pub path: String,
    pub file_bytes: u64,
    pub profile: String,
    pub library: String,
    /// `summary` when the file's indexes were used, `linear` after a full scan.
    pub indexed_by: &'static str,
    pub chunk_count: usize,
    pub attachment_count: usize,
    pub metadata: Vec<String>,
    pub message_count: u64,
    pub start_ns: Option<u64>,
    pub end_ns: Option<u64>,
    pub duration_secs: f64,
    /// What opening had to work around (truncation, skipped chunks), human-readable.
    pub damage: Vec<String>,
    pub topics: Vec<TopicReport>,
    /// Header-stamp offsets of each frame's paired LiDAR scan from its panorama, when both exist.
    pub camera_lidar_offset_ms: Option<Stats>,
    pub frame_count: usize,
}

#[derive(Debug, Serialize)]
pub struct TopicReport {
    pub topic: String,
    pub schema_name: String,
    pub schema_encoding: String,
    pub message_encoding: String,
    /// What we decode it as: `CompressedImage`, `PointCloud2`, ..., `generic` (schema-driven field tree).
    pub decoded_as: String,
    pub count: u64,
    pub decoded_ok: u64,
    pub decode_errors: u64,
    pub first_error: Option<String>,
    pub first_ns: Option<u64>,
    pub last_ns: Option<u64>,
    pub rate_hz: Option<f64>,
    /// Width x height of the first image.
    pub image_size: Option<[u32; 2]>,
    pub image_format: Option<String>,
    pub points_per_scan: Option<Stats>,
    pub field_layout: Option<String>,
    pub frame_ids: Vec<String>,
    /// Largest interval between consecutive messages, ms.
    pub max_gap_ms: Option<f64>,
    /// Messages missing by the median period: sum over intervals of round(interval / period) - 1.
    pub dropped: u64,
}

#[derive(Clone, Copy, Debug, Serialize, PartialEq)]
pub struct Stats {
    pub min: f64,
    pub median: f64,
    pub max: f64,
}

impl Stats {
    fn of(values: &mut [f64]) -> Option<Self> {
        if values.is_empty() {
            return None;
        }
        values.sort_by(f64::total_cmp);
        Some(Self { min: values[0], median: values[values.len() / 2], max: values[values.len() - 1] })
    }
}

fn gaps(times: &[u64]) -> (Option<f64>, u64) {
    let mut intervals: Vec<f64> = times.windows(2).map(|w| (w[1] - w[0]) as f64).collect();
    if intervals.is_empty() {
        return (None, 0);
    }
    let max_gap = intervals.iter().copied().fold(0.0, f64::max);
    let dropped = {
        let mut sorted = intervals.clone();
        sorted.sort_by(f64::total_cmp);
        let period = sorted[sorted.len() / 2];
        if period > 0.0 {
            intervals.iter().map(|i| ((i / period).round() as u64).saturating_sub(1)).sum()
        } else {
            0
        }
    };
    intervals.clear();
    (Some(max_gap * 1e-6), dropped)
}

fn topic_report(recording: &Recording, channel_index: u32, channel: &ChannelInfo) -> TopicReport {
    let mut report = TopicReport {
        topic: channel.topic.clone(),
        schema_name: channel.schema_name().to_owned(),
        schema_encoding: channel.schema_encoding().to_owned(),
        message_encoding: channel.message_encoding.clone(),
        decoded_as: String::new(),
        count: channel.message_count,
        decoded_ok: 0,
        decode_errors: 0,
        first_error: None,
        first_ns: channel.first_log_time_ns,
        last_ns: channel.last_log_time_ns,
        rate_hz: channel.mean_rate_hz(),
        image_size: None,
        image_format: None,
        points_per_scan: None,
        field_layout: None,
        frame_ids: Vec::new(),
        max_gap_ms: None,
        dropped: 0,
    };
    let messages = recording.messages(channel_index);
    let times: Vec<u64> = messages.iter().map(|m| m.log_time_ns).collect();
    (report.max_gap_ms, report.dropped) = gaps(&times);
    let mut points = Vec::new();
    for message in messages {
        let decoded = recording.read(message).map_err(anyhow::Error::from).and_then(|raw| {
            let decoded = frames::decode(&raw)?;
            let kind = frames::decoded_kind(&decoded);
            let frame_id = match &decoded {
                Decoded::CompressedImage(image) => {
                    if report.image_size.is_none() {
                        report.image_size = image_decode::image_size(image).ok().map(|(w, h)| [w, h]);
                        report.image_format = Some(image.format.clone());
                    }
                    Some(image.header.frame_id.clone())
                }
                Decoded::Image(image) => {
                    if report.image_size.is_none() {
                        report.image_size = Some([image.width, image.height]);
                        report.image_format = Some(image.encoding.clone());
                    }
                    Some(image.header.frame_id.clone())
                }
                Decoded::PointCloud2(cloud) => {
                    points.push(cloud.width as f64 * cloud.height as f64);
                    if report.field_layout.is_none() {
                        report.field_layout = Some(pointcloud::describe_layout(cloud));
                    }
                    Some(cloud.header.frame_id.clone())
                }
                Decoded::LivoxCustom(msg) => {
                    points.push(msg.points.len() as f64);
                    report.field_layout.get_or_insert_with(|| "livox_ros_driver2/CustomPoint".into());
                    Some(msg.header.frame_id.clone())
                }
                Decoded::CameraInfo(info) => Some(info.header.frame_id.clone()),
                Decoded::BevMap(map) => {
                    report.image_size.get_or_insert([map.cols, map.rows]);
                    Some(map.header.frame_id.clone())
                }
                Decoded::SdaTrace(trace) => Some(trace.header.frame_id.clone()),
                Decoded::Tf(tf) => {
                    for t in &tf.transforms {
                        let edge = format!("{}->{}", t.header.frame_id, t.child_frame_id);
                        if !report.frame_ids.contains(&edge) {
                            report.frame_ids.push(edge);
                        }
                    }
                    None
                }
                Decoded::Generic(_) => None,
            };
            Ok((kind, frame_id))
        });
        match decoded {
            Ok((kind, frame_id)) => {
                report.decoded_ok += 1;
                if report.decoded_as.is_empty() {
                    report.decoded_as = kind.to_owned();
                }
                if let Some(frame_id) = frame_id
                    && !report.frame_ids.contains(&frame_id)
                {
                    report.frame_ids.push(frame_id);
                }
            }
            Err(err) => {
                report.decode_errors += 1;
                report.first_error.get_or_insert_with(|| format!("{err:#}"));
            }
        }
    }
    if report.decoded_as.is_empty() {
        report.decoded_as = "undecodable".into();
    }
    report.points_per_scan = Stats::of(&mut points);
    report
}

/// Builds the report (decodes every message's header; chunk data is decompressed once each).
pub fn report(recording: &Recording, path: &std::path::Path) -> anyhow::Result<InfoReport> {
    let open = recording.report();
    let topics: Vec<TopicReport> = recording
        .channels()
        .iter()
        .enumerate()
        .map(|(i, channel)| topic_report(recording, i as u32, channel))
        .collect();
    let (start_ns, end_ns) = recording.time_range_ns().map_or((None, None), |(a, b)| (Some(a), Some(b)));
    let mut offsets = Vec::new();
    let mut frame_count = 0;
    if let Ok(index) = frames::FrameIndex::build(recording, &Topics::default(), 50_000_000) {
        frame_count = index.len();
        for entry in &index.entries {
            let Some(paired) = entry.lidar else { continue };
            let stamps = recording
                .read(&entry.pano)
                .ok()
                .and_then(|raw| frames::decode(&raw).ok().and_then(|d| frames::header_stamp_ns(&d)))
                .zip(
                    recording
                        .read(&paired.message)
                        .ok()
                        .and_then(|raw| frames::decode(&raw).ok().and_then(|d| frames::header_stamp_ns(&d))),
                );
            if let Some((pano_ns, lidar_ns)) = stamps {
                offsets.push((lidar_ns as f64 - pano_ns as f64) * 1e-6);
            }
        }
    }
    Ok(InfoReport {
        version: 1,
        path: path.display().to_string(),
        file_bytes: open.file_bytes,
        profile: open.profile.clone(),
        library: open.library.clone(),
        indexed_by: if open.used_summary { "summary" } else { "linear" },
        chunk_count: open.chunk_count,
        attachment_count: open.attachment_count,
        metadata: recording.metadata().iter().map(|m| m.name.clone()).collect(),
        message_count: topics.iter().map(|t| t.count).sum(),
        start_ns,
        end_ns,
        duration_secs: start_ns.zip(end_ns).map_or(0.0, |(a, b)| (b - a) as f64 * 1e-9),
        damage: open.damage.iter().map(ToString::to_string).collect(),
        topics,
        camera_lidar_offset_ms: Stats::of(&mut offsets),
        frame_count,
    })
}

fn print_table(out: &mut impl std::io::Write, report: &InfoReport) -> std::io::Result<()> {
    let mib = report.file_bytes as f64 / (1 << 20) as f64;
    writeln!(out, "file:        {} ({mib:.1} MiB)", report.path)?;
    writeln!(out, "profile:     {} (library: {})", report.profile, report.library)?;
    writeln!(
        out,
        "messages:    {} in {:.3} s, {} chunks, {} attachments, indexed by {}",
        report.message_count,
        report.duration_secs,
        report.chunk_count,
        report.attachment_count,
        report.indexed_by
    )?;
    if !report.metadata.is_empty() {
        writeln!(out, "metadata:    {}", report.metadata.join(", "))?;
    }
    for damage in &report.damage {
        writeln!(out, "DAMAGE:      {damage}")?;
    }
    writeln!(
        out,
        "frames:      {} (reference topic: first of /pano/image/compressed, /pano/image)",
        report.frame_count
    )?;
    if let Some(s) = report.camera_lidar_offset_ms {
        writeln!(
            out,
            "cam-LiDAR:   stamp offset min {:.2} / median {:.2} / max {:.2} ms",
            s.min, s.median, s.max
        )?;
    }
    writeln!(out)?;
    writeln!(
        out,
        "{:<28} {:<38} {:<16} {:>7} {:>8} {:>9} {:>7}  details",
        "topic", "schema", "decoded as", "count", "rate Hz", "max gap", "dropped"
    )?;
    for topic in &report.topics {
        let mut details = Vec::new();
        if let (Some([w, h]), Some(format)) = (topic.image_size, &topic.image_format) {
            details.push(format!("{w}x{h} {format}"));
        } else if let Some([w, h]) = topic.image_size {
            details.push(format!("{w}x{h} cells"));
        }
        if let Some(p) = topic.points_per_scan {
            details.push(format!("points/scan {:.0}/{:.0}/{:.0}", p.min, p.median, p.max));
        }
        if let Some(layout) = &topic.field_layout {
            details.push(format!("layout {layout}"));
        }
        if !topic.frame_ids.is_empty() {
            details.push(format!("frames {}", topic.frame_ids.join(" ")));
        }
        if topic.decode_errors > 0 {
            details.push(format!(
                "{} DECODE ERRORS, first: {}",
                topic.decode_errors,
                topic.first_error.as_deref().unwrap_or("")
            ));
        }
        writeln!(
            out,
            "{:<28} {:<38} {:<16} {:>7} {:>8} {:>9} {:>7}  {}",
            topic.topic,
            topic.schema_name,
            topic.decoded_as,
            topic.count,
            topic.rate_hz.map_or("-".into(), |r| format!("{r:.2}")),
            topic.max_gap_ms.map_or("-".into(), |g| format!("{g:.1} ms")),
            topic.dropped,
            details.join("; ")
        )?;
    }
    Ok(())
}

pub fn run(args: InfoArgs) -> anyhow::Result<()> {
    let options = recording::file::OpenOptions { force_linear_scan: args.linear, ..Default::default() };
    let recording = Recording::open_with(&args.file, options)
        .with_context(|| format!("opening {}", args.file.display()))?;
    let report = report(&recording, &args.file)?;
    let mut out = std::io::stdout().lock();
    let written = if args.json {
        writeln!(out, "{}", serde_json::to_string_pretty(&report)?)
    } else {
        print_table(&mut out, &report)
    };
    match written {
        // `hpano info x | head` closes the pipe early: that is not an error.
        Err(err) if err.kind() == std::io::ErrorKind::BrokenPipe => Ok(()),
        other => Ok(other?),
    }
}
