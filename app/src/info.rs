//! `hpano info`: what a recording holds and what we understood of it (a superset of `mcap info`).
//! Owns the report's two renderings (table, stable JSON); the report is `pipeline::info`'s.

use std::io::Write as _;
use std::path::PathBuf;

use anyhow::Context as _;
use pipeline::info::{InfoReport, report};
use recording::file::{PartStatus, Recording};

#[derive(Debug, clap::Args)]
pub struct InfoArgs {
    /// The MCAP recording or rosbag2 bag folder to summarise (never modified).
    pub file: PathBuf,
    /// Print stable JSON for scripts instead of the table (schema: docs/info-json.md).
    #[arg(long)]
    pub json: bool,
    /// Scan the whole file even when it has a summary (also verifies every chunk's CRC).
    #[arg(long)]
    pub linear: bool,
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
    if let Some(bag) = &report.bag {
        let storage = if bag.storage.is_empty() { "no metadata.yaml" } else { bag.storage.as_str() };
        writeln!(out, "bag:         {} parts ({storage})", bag.parts.len())?;
        for part in &bag.parts {
            let status = match &part.status {
                PartStatus::Read => format!(
                    "{} messages, {:.1} MiB, indexed by {}",
                    part.message_count,
                    part.bytes as f64 / (1 << 20) as f64,
                    part.indexed_by.map_or("?", |by| by.as_str())
                ),
                PartStatus::Missing => "MISSING".into(),
                PartStatus::Unreadable { reason } => format!("UNREADABLE: {reason}"),
            };
            writeln!(out, "  part:      {}: {status}", part.file)?;
        }
    }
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
    let report = report(&recording, &args.file);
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
