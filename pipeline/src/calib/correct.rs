//! A copy of a recording whose `/tf_static` carries a corrected LiDAR extrinsic, with an `hpano.calib`
//! metadata record. Never modifies its input; what the correction is comes from the caller.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use humanoidpano::Isometry3;
use recording::file::ChannelInfo;
use recording::file::Recording;
use recording::frames::{Topics, decode, load_transforms};
use recording::msgs::decode::Decoded;
use recording::msgs::ros2::shift_header_stamp;
use recording::msgs::schemas;
use recording::msgs::{TfMessage, TransformStamped};
use recording::tf::TfBuffer;
use recording::writer::{WriterOptions, copy_rewrite_and_add};

use crate::{Error, Result};

/// Metadata record written into a corrected copy.
pub const CALIB_METADATA: &str = "hpano.calib";

/// How the corrected extrinsic enters the tf tree.
#[derive(Clone, Debug, PartialEq)]
pub struct TfCorrection {
    /// The static edge that was replaced: `parent_from_child` with the LiDAR frame as child.
    pub parent_frame: String,
    pub child_frame: String,
    pub old_parent_from_child: Option<Isometry3>,
    pub new_parent_from_child: Isometry3,
}

/// The static edge to write so that `pano_frame <- lidar_frame` becomes `pano_from_lidar`: the LiDAR's own
/// static edge keeps its parent (`parent_from_lidar = parent_from_pano * pano_from_lidar`); a LiDAR frame
/// without a parent gets one from the camera.
pub fn plan_correction(
    tf: &TfBuffer,
    pano_frame: &str,
    lidar_frame: &str,
    pano_from_lidar: &Isometry3,
    time_ns: u64,
) -> Result<TfCorrection> {
    match tf.parent(lidar_frame) {
        None => Ok(TfCorrection {
            parent_frame: pano_frame.to_owned(),
            child_frame: lidar_frame.to_owned(),
            old_parent_from_child: None,
            new_parent_from_child: *pano_from_lidar,
        }),
        Some(parent) => {
            if tf.is_static(lidar_frame) != Some(true) {
                return Err(Error::EdgeNotStatic {
                    lidar_frame: lidar_frame.to_owned(),
                    parent: parent.to_owned(),
                });
            }
            let parent = parent.to_owned();
            let old = tf.lookup(&parent, lidar_frame, time_ns)?;
            let parent_from_pano = tf.lookup(&parent, pano_frame, time_ns)?;
            Ok(TfCorrection {
                parent_frame: parent,
                child_frame: lidar_frame.to_owned(),
                old_parent_from_child: Some(old),
                new_parent_from_child: parent_from_pano * *pano_from_lidar,
            })
        }
    }
}

/// Writes `output`: a copy of `input` whose `/tf_static` (topic `topics.tf_static`) has the LiDAR edge
/// replaced per [`plan_correction`], plus an `hpano.calib` metadata record (`metadata` merged in). With a
/// camera time offset `time_offset_s` (stamp minus true mid-exposure) other than 0, every panorama's
/// `header.stamp` (the `topics.pano` channels, ROS 2 CDR) is moved back by it, so that the copy's stamps
/// are the true exposure times; log and publish times are kept. A panorama channel in another encoding is
/// then an error.
#[allow(clippy::too_many_arguments)]
pub fn write_corrected_copy(
    input: &Path,
    output: &Path,
    topics: &Topics,
    pano_frame: &str,
    lidar_frame: &str,
    pano_from_lidar: &Isometry3,
    time_offset_s: f64,
    metadata: BTreeMap<String, String>,
) -> Result<(PathBuf, TfCorrection)> {
    if !(time_offset_s.is_finite() && time_offset_s.abs() <= 10.0) {
        return Err(Error::InvalidTimeOffset { seconds: time_offset_s });
    }
    let recording = Recording::open(input)?;
    let tf = load_transforms(&recording, topics)?;
    let start = recording.time_range_ns().map_or(0, |(a, _)| a);
    let correction = plan_correction(&tf, pano_frame, lidar_frame, pano_from_lidar, start)?;
    // The static messages, rewritten, to be re-inserted at their log times.
    let mut statics: Vec<(u64, TfMessage)> = Vec::new();
    if let Some((channel, _)) = recording.channel_by_topic(&topics.tf_static) {
        for message in recording.messages(channel) {
            let raw = recording.read(message)?;
            let Decoded::Tf(mut msg) = decode(&raw)? else {
                return Err(Error::NotTfMessage { topic: topics.tf_static.clone() });
            };
            for t in &mut msg.transforms {
                if t.child_frame_id == correction.child_frame {
                    t.header.frame_id = correction.parent_frame.clone();
                    t.parent_from_child = correction.new_parent_from_child;
                }
            }
            statics.push((message.log_time_ns, msg));
        }
    }
    if !statics.iter().any(|(_, m)| m.transforms.iter().any(|t| t.child_frame_id == correction.child_frame)) {
        let edge = TransformStamped::new(
            start,
            &correction.parent_frame,
            &correction.child_frame,
            correction.new_parent_from_child.translation,
            correction.new_parent_from_child.rotation,
        );
        statics.push((start, TfMessage { transforms: vec![edge] }));
    }
    statics.sort_by_key(|(t, _)| *t);
    let mut pending = statics.into_iter().peekable();
    let shift_ns = (-time_offset_s * 1e9).round() as i64;
    let mut shift_stamps = |channel: &ChannelInfo, data: &[u8]| -> recording::Result<Option<Vec<u8>>> {
        if shift_ns == 0 || !topics.pano.contains(&channel.topic) {
            return Ok(None);
        }
        if channel.message_encoding != schemas::MESSAGE_ENCODING {
            return Err(recording::Error::InvalidValue {
                what: format!(
                    "{} (panorama stamps can be shifted in ROS 2 CDR only, not {})",
                    channel.topic, channel.message_encoding
                ),
                value: channel.message_encoding.clone(),
            });
        }
        shift_header_stamp(data, shift_ns).map(Some)
    };
    let mut writer = copy_rewrite_and_add(
        input,
        output,
        &WriterOptions::default(),
        &[&topics.tf_static],
        &mut shift_stamps,
        |message, w| {
            while let Some((t, _)) = pending.peek() {
                if *t > message.log_time {
                    break;
                }
                let (t, msg) = pending.next().expect("peeked");
                w.write(&topics.tf_static, &msg, t)?;
            }
            Ok(())
        },
    )?;
    for (t, msg) in pending {
        writer.write(&topics.tf_static, &msg, t)?;
    }
    let q = pano_from_lidar.rotation;
    let p = pano_from_lidar.translation;
    let mut record = BTreeMap::from([
        (
            "pano_from_lidar".to_owned(),
            format!("[{}, {}, {}, {}, {}, {}, {}]", q.x, q.y, q.z, q.w, p.x, p.y, p.z),
        ),
        ("corrected_edge".to_owned(), format!("{}_from_{}", correction.parent_frame, correction.child_frame)),
        ("source".to_owned(), input.display().to_string()),
        ("pano_stamps_shifted_ms".to_owned(), format!("{}", -time_offset_s * 1e3)),
    ]);
    record.extend(metadata);
    writer.write_metadata(CALIB_METADATA, record)?;
    Ok((writer.finish()?, correction))
}
