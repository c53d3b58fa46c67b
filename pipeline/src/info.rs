//! What a recording holds and what we understood of it (`hpano info`, a superset of `mcap info`): per topic
//! counts, decoding, rates, gaps and sensor layouts, and the camera-LiDAR stamp offsets. Builds the report only.

use std::path::Path;

use recording::file::{BagInfo, ChannelInfo, Recording};
use recording::frames::{self, FrameIndex, Topics};
use recording::image_decode;
use recording::msgs::decode::Decoded;
use recording::pointcloud;
use serde::Serialize;

/// The JSON document of `hpano info --json` (version 1; fields are only ever added).
#[derive(Debug, Serialize)]
pub struct InfoReport {
    pub version: u32,
    pub path: String,
    pub file_bytes: u64,
    pub profile: String,
    pub library: String,
    /// `summary` when the file's indexes were used, `summary+scan` when the data section had to fill in what
    /// the summary lacks, `linear` after a full scan.
    pub indexed_by: &'static str,
    /// The rosbag2 bag folder's parts, when `path` is one.
    pub bag: Option<BagInfo>,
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
    let max_gap = times.windows(2).map(|w| w[1].saturating_sub(w[0])).max();
    (max_gap.map(|g| g as f64 * 1e-6), missing_by_median_period(times).iter().sum())
}

/// For each interval between consecutive (sorted) `times`: the messages missing in it by the median
/// interval, round(interval / median) - 1; all 0 when the median is 0. `hpano info`'s `dropped` is their sum.
pub fn missing_by_median_period(times: &[u64]) -> Vec<u64> {
    let intervals: Vec<f64> = times.windows(2).map(|w| w[1].saturating_sub(w[0]) as f64).collect();
    let mut sorted = intervals.clone();
    sorted.sort_by(f64::total_cmp);
    match sorted.get(sorted.len() / 2) {
        Some(&period) if period > 0.0 => {
            intervals.iter().map(|i| ((i / period).round() as u64).saturating_sub(1)).collect()
        }
        _ => vec![0; intervals.len()],
    }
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
        let decoded = recording.read(message).and_then(|raw| {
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
                report.first_error.get_or_insert_with(|| error_chain(&err));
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
pub fn report(recording: &Recording, path: &Path) -> InfoReport {
    let topics: Vec<TopicReport> = recording
        .channels()
        .iter()
        .enumerate()
        .map(|(i, channel)| topic_report(recording, i as u32, channel))
        .collect();
    let (start_ns, end_ns) = recording.time_range_ns().map_or((None, None), |(a, b)| (Some(a), Some(b)));
    let mut offsets = Vec::new();
    let mut frame_count = 0;
    if let Ok(index) = FrameIndex::build(recording, &Topics::default(), frames::PAIRING_TOLERANCE_NS) {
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
                // The difference in integers: two ns stamps near 1.7e18 as f64 lose tens of ns each.
                offsets.push((lidar_ns as i64 - pano_ns as i64) as f64 * 1e-6);
            }
        }
    }
    // Taken after the topics were decoded: chunks that failed their CRC or decompression then are listed.
    let open = recording.report();
    InfoReport {
        version: 1,
        path: path.display().to_string(),
        file_bytes: open.file_bytes,
        profile: open.profile.clone(),
        library: open.library.clone(),
        indexed_by: open.indexed_by.as_str(),
        bag: recording.bag().cloned(),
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
    }
}

/// `err` and its sources, joined by ": " (the form the binary prints errors in).
pub fn error_chain(err: &dyn std::error::Error) -> String {
    let mut text = err.to_string();
    let mut cause = err.source();
    while let Some(c) = cause {
        text.push_str(": ");
        text.push_str(&c.to_string());
        cause = c.source();
    }
    text
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn messages_missing_by_the_median_period() {
        assert_eq!(missing_by_median_period(&[0, 100, 200, 400, 500, 800]), [0, 0, 1, 0, 2]);
        assert_eq!(gaps(&[0, 100, 200, 400, 500, 800]), (Some(300.0 * 1e-6), 3));
        assert_eq!(missing_by_median_period(&[5, 5, 5]), [0, 0], "a zero median counts nothing");
        assert!(missing_by_median_period(&[7]).is_empty());
        assert_eq!(gaps(&[7]), (None, 0));
    }
}
