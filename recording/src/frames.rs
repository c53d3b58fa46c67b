//! Frame assembly: at each stamp of the reference (panorama) topic, the nearest LiDAR scan, BEV maps and
//! SDA trace, the transforms at that time, and the time offsets that pairing had to accept.
//! Owns pairing and loading; decoding is `msgs`'s, geometry is `humanoidpano`'s.

use humanoidpano::{Isometry3, LidarScan};

use crate::{
    Error, Result,
    file::{MessageRef, RawMessage, Recording},
    image_decode::{self, Rgb8Image, ScaledRgb8},
    msgs::{BevMap, CompressedImage, Header, SdaTrace, decode::Decoded},
    pointcloud,
    tf::TfBuffer,
};

/// The pairing tolerance for [`FrameIndex::build`]: half the LiDAR period of 10 Hz sensors (the Livox
/// Mid-360), so each panorama pairs with the scan nearest in time and never with one a whole period away.
pub const PAIRING_TOLERANCE_NS: u64 = 50_000_000;

/// The topics frame assembly reads (defaults from `conventions.md`).
#[derive(Clone, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(default)]
pub struct Topics {
    /// Reference topics, tried in order: the first present one drives the frames.
    pub pano: Vec<String>,
    pub lidar: String,
    pub tf: String,
    pub tf_static: String,
    pub bev_gt: String,
    pub bev_pred: String,
    pub sda: String,
}

impl Default for Topics {
    fn default() -> Self {
        Self {
            pano: vec!["/pano/image/compressed".into(), "/pano/image".into()],
            lidar: "/livox/lidar".into(),
            tf: "/tf".into(),
            tf_static: "/tf_static".into(),
            bev_gt: "/humanoidpano/bev/gt".into(),
            bev_pred: "/humanoidpano/bev/pred".into(),
            sda: "/humanoidpano/sda".into(),
        }
    }
}

/// A paired message and its log-time offset from the frame's reference stamp (`other - reference`).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Paired {
    pub message: MessageRef,
    pub offset_ns: i64,
}

/// The messages that make up one frame.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct FrameEntry {
    /// Log time of the reference (panorama) message.
    pub stamp_ns: u64,
    pub pano: MessageRef,
    pub lidar: Option<Paired>,
    pub bev_gt: Option<Paired>,
    pub bev_pred: Option<Paired>,
    pub sda: Option<Paired>,
}

/// Channel indexes of the resolved topics (`None` where the recording lacks the topic).
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct Channels {
    pub pano: u32,
    pub lidar: Option<u32>,
    pub bev_gt: Option<u32>,
    pub bev_pred: Option<u32>,
    pub sda: Option<u32>,
}

/// The frame timeline of a recording.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct FrameIndex {
    pub channels: Channels,
    pub pano_topic: String,
    /// Pairs further apart than this are left out of a frame.
    pub tolerance_ns: u64,
    pub entries: Vec<FrameEntry>,
}

impl FrameIndex {
    /// Pairs every message of the first present panorama topic with the nearest message of each other
    /// topic within `tolerance_ns` ([`PAIRING_TOLERANCE_NS`] suits 10 Hz sensors).
    pub fn build(recording: &Recording, topics: &Topics, tolerance_ns: u64) -> Result<Self> {
        let (pano, pano_topic) = topics
            .pano
            .iter()
            .find_map(|topic| recording.channel_by_topic(topic).map(|(id, _)| (id, topic.clone())))
            .ok_or_else(|| Error::MissingTopic { topic: topics.pano.join(" or ") })?;
        let channel = |topic: &str| recording.channel_by_topic(topic).map(|(id, _)| id);
        let channels = Channels {
            pano,
            lidar: channel(&topics.lidar),
            bev_gt: channel(&topics.bev_gt),
            bev_pred: channel(&topics.bev_pred),
            sda: channel(&topics.sda),
        };
        let pair = |channel: Option<u32>, stamp_ns: u64| {
            let message = *recording.message_nearest(channel?, stamp_ns)?;
            let offset_ns = message.log_time_ns as i64 - stamp_ns as i64;
            (offset_ns.unsigned_abs() <= tolerance_ns).then_some(Paired { message, offset_ns })
        };
        let entries = recording
            .messages(pano)
            .iter()
            .map(|&message| FrameEntry {
                stamp_ns: message.log_time_ns,
                pano: message,
                lidar: pair(channels.lidar, message.log_time_ns),
                bev_gt: pair(channels.bev_gt, message.log_time_ns),
                bev_pred: pair(channels.bev_pred, message.log_time_ns),
                sda: pair(channels.sda, message.log_time_ns),
            })
            .collect();
        Ok(Self { channels, pano_topic, tolerance_ns, entries })
    }

    pub fn len(&self) -> usize {
        self.entries.len()
    }

    pub fn is_empty(&self) -> bool {
        self.entries.is_empty()
    }

    /// The last frame at or before `time_ns` (the first frame before the recording starts).
    pub fn frame_at_or_before(&self, time_ns: u64) -> Option<usize> {
        if self.entries.is_empty() {
            return None;
        }
        Some(self.entries.partition_point(|e| e.stamp_ns <= time_ns).saturating_sub(1))
    }
}

/// Decodes a raw message with its channel's schema.
pub fn decode<'a>(raw: &'a RawMessage<'_>) -> Result<Decoded<'a>> {
    let channel = raw.channel;
    let (schema_name, schema_encoding, schema_data) = match &channel.schema {
        Some(schema) => (schema.name.as_str(), schema.encoding.as_str(), &schema.data[..]),
        None => ("", "", &[][..]),
    };
    crate::msgs::decode::decode_message(
        schema_name,
        schema_encoding,
        schema_data,
        &channel.message_encoding,
        &raw.data,
    )
}

/// The short type name of a decoded message, for reports and errors.
pub fn decoded_kind(decoded: &Decoded<'_>) -> &'static str {
    match decoded {
        Decoded::CompressedImage(_) => "CompressedImage",
        Decoded::Image(_) => "Image",
        Decoded::PointCloud2(_) => "PointCloud2",
        Decoded::CameraInfo(_) => "CameraInfo",
        Decoded::Tf(_) => "TFMessage",
        Decoded::LivoxCustom(_) => "LivoxCustomMsg",
        Decoded::BevMap(_) => "BevMap",
        Decoded::SdaTrace(_) => "SdaTrace",
        Decoded::Generic(_) => "generic",
    }
}

/// The header stamp of a decoded message that has one (a TFMessage's first transform's).
pub fn header_stamp_ns(decoded: &Decoded<'_>) -> Option<u64> {
    match decoded {
        Decoded::CompressedImage(m) => Some(m.header.stamp_ns),
        Decoded::Image(m) => Some(m.header.stamp_ns),
        Decoded::PointCloud2(m) => Some(m.header.stamp_ns),
        Decoded::CameraInfo(m) => Some(m.header.stamp_ns),
        Decoded::Tf(m) => m.transforms.first().map(|t| t.header.stamp_ns),
        Decoded::LivoxCustom(m) => Some(m.header.stamp_ns),
        Decoded::BevMap(m) => Some(m.header.stamp_ns),
        Decoded::SdaTrace(m) => Some(m.header.stamp_ns),
        Decoded::Generic(_) => None,
    }
}

/// Every transform of the `/tf` and `/tf_static` topics, in one buffer.
pub fn load_transforms(recording: &Recording, topics: &Topics) -> Result<TfBuffer> {
    let mut buffer = TfBuffer::new();
    for (topic, is_static) in [(&topics.tf_static, true), (&topics.tf, false)] {
        let Some((channel, _)) = recording.channel_by_topic(topic) else { continue };
        for message in recording.messages(channel) {
            let raw = recording.read(message)?;
            match decode(&raw)? {
                Decoded::Tf(tf) => {
                    for transform in &tf.transforms {
                        buffer.insert(transform, is_static);
                    }
                }
                other => {
                    return Err(Error::InvalidValue {
                        what: format!("topic {topic}"),
                        value: format!("expected a TFMessage, found {}", decoded_kind(&other)),
                    });
                }
            }
        }
    }
    Ok(buffer)
}

/// The panorama of a frame: still encoded (decoding is left to whoever draws it, off the UI thread), or
/// raw pixels converted to RGB.
#[derive(Clone, Debug, PartialEq)]
pub enum Panorama {
    Compressed { format: String, data: Vec<u8>, width: u32, height: u32 },
    Raw(Rgb8Image),
}

impl Panorama {
    pub fn size(&self) -> (u32, u32) {
        match self {
            Panorama::Compressed { width, height, .. } => (*width, *height),
            Panorama::Raw(image) => (image.width, image.height),
        }
    }

    /// RGB pixels (decodes a compressed panorama).
    pub fn to_rgb8(&self) -> Result<Rgb8Image> {
        match self {
            Panorama::Compressed { format, data, .. } => image_decode::decode_rgb8(&CompressedImage {
                header: Default::default(),
                format: format.clone(),
                data,
            }),
            Panorama::Raw(image) => Ok(image.clone()),
        }
    }

    /// The RGB pixels of `rect` (full-size px) at 1/d of full size, d as in [`Self::to_rgb8_scaled`]: see
    /// [`image_decode::decode_rgb8_region`] (a raw panorama is box-downscaled, then cut).
    pub fn to_rgb8_region(
        &self,
        wanted_width: u32,
        rect: image_decode::PixelRect,
    ) -> Result<image_decode::RegionRgb8> {
        match self {
            Panorama::Compressed { format, data, .. } => image_decode::decode_rgb8_region(
                &CompressedImage { header: Default::default(), format: format.clone(), data },
                wanted_width,
                rect,
            ),
            Panorama::Raw(image) => {
                let denominator = image_decode::jpeg_scale_for(image.width, wanted_width);
                let scaled = image_decode::scaled_region(rect, image.width, image.height, denominator)?;
                let whole = image_decode::box_downscale(image, denominator)?;
                let pixels = image_decode::crop(&whole, scaled)?;
                Ok(image_decode::RegionRgb8 { image: pixels, rect: scaled, denominator, decoder: "raw" })
            }
        }
    }

    /// RGB pixels at 1/d of full size, d = [`image_decode::jpeg_scale_for`]`(width, wanted_width)` (at least
    /// `wanted_width` wide where the panorama is): see [`image_decode::decode_rgb8_scaled`]. A raw panorama
    /// is box-downscaled (decoder `"raw"`).
    pub fn to_rgb8_scaled(&self, wanted_width: u32) -> Result<ScaledRgb8> {
        match self {
            Panorama::Compressed { format, data, .. } => image_decode::decode_rgb8_scaled(
                &CompressedImage { header: Default::default(), format: format.clone(), data },
                wanted_width,
            ),
            Panorama::Raw(image) => {
                let denominator = image_decode::jpeg_scale_for(image.width, wanted_width);
                let image = image_decode::box_downscale(image, denominator)?;
                Ok(ScaledRgb8 { image, denominator, decoder: "raw" })
            }
        }
    }
}

/// One synchronised frame.
#[derive(Clone, Debug)]
pub struct Frame {
    /// Position in the [`FrameIndex`].
    pub index: usize,
    /// Log time of the panorama message.
    pub stamp_ns: u64,
    /// Header stamp of the panorama.
    pub pano_stamp_ns: u64,
    pub pano_frame_id: String,
    pub pano: Panorama,
    pub scan: Option<LidarScan>,
    /// `pano_from_<scan frame>` at the panorama stamp, when the tf tree connects them.
    pub pano_from_lidar: Option<Isometry3>,
    pub bev_gt: Option<BevMap>,
    pub bev_pred: Option<BevMap>,
    pub sda: Option<SdaTrace>,
    /// Header-stamp offsets (`other - panorama`) that pairing accepted.
    pub lidar_offset_ns: Option<i64>,
    pub bev_gt_offset_ns: Option<i64>,
    pub bev_pred_offset_ns: Option<i64>,
    pub sda_offset_ns: Option<i64>,
    /// What could not be loaded (a missing transform, a scan that failed to decode), for the UI.
    pub warnings: Vec<String>,
}

impl Frame {
    /// The frame of a panorama alone (logged at `stamp_ns`, with its message `header`); the paired
    /// data, transforms and offsets are left empty for [`load_frame`] (or a test) to fill.
    pub fn new(index: usize, stamp_ns: u64, header: Header, pano: Panorama) -> Self {
        Frame {
            index,
            stamp_ns,
            pano_stamp_ns: header.stamp_ns,
            pano_frame_id: header.frame_id,
            pano,
            scan: None,
            pano_from_lidar: None,
            bev_gt: None,
            bev_pred: None,
            sda: None,
            lidar_offset_ns: None,
            bev_gt_offset_ns: None,
            bev_pred_offset_ns: None,
            sda_offset_ns: None,
            warnings: Vec::new(),
        }
    }

    /// The panorama's tf frame: its header's `frame_id`, or `pano` when the header leaves it empty.
    pub fn pano_frame(&self) -> &str {
        if self.pano_frame_id.is_empty() { "pano" } else { &self.pano_frame_id }
    }
}

/// Only the panorama of frame `index` (its message read and checked, nothing decoded): what a sharper decode
/// of a frame already shown needs.
pub fn load_panorama(recording: &Recording, frames: &FrameIndex, index: usize) -> Result<Panorama> {
    let entry = entry(frames, index)?;
    Ok(read_panorama(recording, frames, &entry.pano)?.0)
}

/// Frame `index`'s entry, or why there is none.
fn entry(frames: &FrameIndex, index: usize) -> Result<&FrameEntry> {
    frames.entries.get(index).ok_or_else(|| Error::InvalidValue {
        what: "frame index".into(),
        value: format!("{index} of {}", frames.entries.len()),
    })
}

/// The panorama message `message` as a [`Panorama`], with its header.
fn read_panorama(
    recording: &Recording,
    frames: &FrameIndex,
    message: &MessageRef,
) -> Result<(Panorama, Header)> {
    let raw = recording.read(message)?;
    Ok(match decode(&raw)? {
        Decoded::CompressedImage(image) => {
            let (width, height) = image_decode::image_size(&image)?;
            let pano = Panorama::Compressed {
                format: image.format.clone(),
                data: image.data.to_vec(),
                width,
                height,
            };
            (pano, image.header)
        }
        Decoded::Image(image) => (Panorama::Raw(image_decode::image_to_rgb8(&image)?), image.header),
        other => {
            return Err(Error::InvalidValue {
                what: format!("panorama topic {}", frames.pano_topic),
                value: format!("expected an image, found {}", decoded_kind(&other)),
            });
        }
    })
}

/// Loads and decodes frame `index`. The panorama must decode; the other parts degrade to warnings.
pub fn load_frame(recording: &Recording, frames: &FrameIndex, index: usize, tf: &TfBuffer) -> Result<Frame> {
    let entry = entry(frames, index)?;
    let (pano, header) = read_panorama(recording, frames, &entry.pano)?;
    let mut frame = Frame::new(index, entry.stamp_ns, header, pano);
    let offset = |stamp_ns: u64| stamp_ns as i64 - frame.pano_stamp_ns as i64;
    if let Some(paired) = entry.lidar {
        match load_scan(recording, &paired.message) {
            Ok(scan) => {
                frame.lidar_offset_ns = Some(offset(scan.stamp_ns));
                match tf.lookup(frame.pano_frame(), &scan.frame_id, frame.pano_stamp_ns) {
                    Ok(pano_from_lidar) => frame.pano_from_lidar = Some(pano_from_lidar),
                    Err(err) => frame.warnings.push(err.to_string()),
                }
                frame.scan = Some(scan);
            }
            Err(err) => frame.warnings.push(format!("LiDAR scan: {err}")),
        }
    }
    for (slot, is_pred) in [(entry.bev_gt, false), (entry.bev_pred, true)] {
        let Some(paired) = slot else { continue };
        match recording.read(&paired.message).and_then(|raw| match decode(&raw)? {
            Decoded::BevMap(map) => Ok(map),
            other => {
                Err(Error::InvalidValue { what: "BEV topic".into(), value: decoded_kind(&other).into() })
            }
        }) {
            Ok(map) => {
                let at = Some(offset(map.header.stamp_ns));
                if is_pred {
                    frame.bev_pred_offset_ns = at;
                    frame.bev_pred = Some(map);
                } else {
                    frame.bev_gt_offset_ns = at;
                    frame.bev_gt = Some(map);
                }
            }
            Err(err) => frame.warnings.push(format!("BEV map: {err}")),
        }
    }
    if let Some(paired) = entry.sda {
        match recording.read(&paired.message).and_then(|raw| match decode(&raw)? {
            Decoded::SdaTrace(trace) => Ok(trace),
            other => {
                Err(Error::InvalidValue { what: "SDA topic".into(), value: decoded_kind(&other).into() })
            }
        }) {
            Ok(trace) => {
                frame.sda_offset_ns = Some(offset(trace.header.stamp_ns));
                frame.sda = Some(trace);
            }
            Err(err) => frame.warnings.push(format!("SDA trace: {err}")),
        }
    }
    Ok(frame)
}

/// Decodes a LiDAR message of any supported type (PointCloud2, Foxglove PointCloud, Livox CustomMsg).
pub fn load_scan(recording: &Recording, message: &MessageRef) -> Result<LidarScan> {
    let raw = recording.read(message)?;
    match decode(&raw)? {
        // `scan_from_cloud` applies a Foxglove cloud's pose itself.
        Decoded::PointCloud2(cloud) => pointcloud::scan_from_cloud(&cloud),
        Decoded::LivoxCustom(msg) => Ok(pointcloud::scan_from_livox(&msg)),
        other => Err(Error::InvalidValue {
            what: "LiDAR topic".into(),
            value: format!("expected a point cloud, found {}", decoded_kind(&other)),
        }),
    }
}
