//! Calibration data in and out of recordings: de-skewed calibration frames from a recording, the truth of
//! synthetic ones, and a copy of the input MCAP whose `/tf_static` carries a corrected LiDAR extrinsic.
//! Never modifies its input; the calibration math lives in `humanoidpano::calib`.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use humanoidpano::Isometry3;
use humanoidpano::calib::scenario::deskew;
use humanoidpano::calib::{CalibError, CalibFrame, RefineOptions, RefineProgress, RefineResult, refine};
use humanoidpano::image::RgbImage;

use crate::file::Recording;
use crate::frames::{self, FrameIndex, Topics};
use crate::msgs::TfMessage;
use crate::msgs::decode::Decoded;
use crate::tf::TfBuffer;
use crate::writer::{WriterOptions, copy_and_add};
use crate::{Error, Result};

/// Metadata record written into a corrected copy.
pub const CALIB_METADATA: &str = "hpano.calib";

/// `count` frame indices spread evenly over `len` frames (all of them when `count >= len`).
pub fn evenly_spaced(len: usize, count: usize) -> Vec<usize> {
    if count == 0 || len == 0 {
        return Vec::new();
    }
    if count >= len {
        return (0..len).collect();
    }
    (0..count).map(|k| (k * len + len / 2) / count).map(|i| i.min(len - 1)).collect()
}

/// Loads frames `indices` as calibration frames: the decoded panorama and the frame's LiDAR scan
/// re-expressed in the LiDAR frame at the panorama stamp. The LiDAR's motion comes from the camera's pose
/// in `odom_frame` (from `/tf`) and `pano_from_lidar` (the current estimate: de-skewing with it rather than
/// the recorded extrinsic keeps a wrong recorded extrinsic from biasing the motion); without such poses
/// the points are used as recorded (static robot). Frames without a scan are skipped.
pub fn load_calib_frames(
    recording: &Recording,
    index: &FrameIndex,
    tf: &TfBuffer,
    indices: &[usize],
    pano_from_lidar: &Isometry3,
    odom_frame: &str,
) -> Result<Vec<CalibFrame>> {
    let mut out = Vec::with_capacity(indices.len());
    for &i in indices {
        let frame = frames::load_frame(recording, index, i, tf)?;
        let Some(scan) = &frame.scan else { continue };
        let rgb = frame.pano.to_rgb8()?;
        let rgb = RgbImage::from_raw(rgb.width, rgb.height, rgb.data).map_err(|e| Error::InvalidValue {
            what: format!("panorama of frame {i}"),
            value: e.to_string(),
        })?;
        let pano_frame = frame.pano_frame();
        let reference_ns = frame.pano_stamp_ns;
        let points = if tf.lookup(odom_frame, pano_frame, reference_ns).is_ok() {
            let odom_from_lidar = |ns: u64| match tf.lookup(odom_frame, pano_frame, ns) {
                Ok(odom_from_pano) => odom_from_pano * *pano_from_lidar,
                Err(_) => Isometry3::IDENTITY,
            };
            deskew(scan, reference_ns, &odom_from_lidar, 1_000_000)
        } else {
            scan.points.clone()
        };
        out.push(CalibFrame::new(reference_ns, &rgb, points));
    }
    Ok(out)
}

/// Refines `init` on frames `indices` in two passes: de-skew with `init` and refine, then de-skew again with
/// the refined extrinsic and polish from finer levels (the LiDAR's motion is derived from the extrinsic, so
/// a wrong start biases the first pass's de-skew: about 0.1 deg at 3 deg off on a walking robot).
/// `progress(pass, report)` returns `false` to cancel. Returns the polished result (its `initial` and
/// `initial_terms` are the first pass's) and the evaluations of both passes.
pub fn refine_recording(
    recording: &Recording,
    index: &FrameIndex,
    tf: &TfBuffer,
    indices: &[usize],
    init: &Isometry3,
    options: &RefineOptions,
    odom_frame: &str,
    progress: &mut dyn FnMut(usize, &RefineProgress) -> bool,
) -> Result<(RefineResult, usize)> {
    let calib = |e: CalibError| Error::InvalidValue { what: "calibration".into(), value: e.to_string() };
    let frames = load_calib_frames(recording, index, tf, indices, init, odom_frame)?;
    if frames.is_empty() {
        return Err(Error::InvalidValue {
            what: "calibration frames".into(),
            value: "no frame has both a panorama and a LiDAR scan".into(),
        });
    }
    let first = refine(&frames, init, options, &mut |p| progress(0, p)).map_err(calib)?;
    if first.cancelled {
        let evaluations = first.evaluations;
        return Ok((first, evaluations));
    }
    let frames = load_calib_frames(recording, index, tf, indices, &first.pano_from_lidar, odom_frame)?;
    let polish = RefineOptions {
        coarsest_width: (options.max_width / 2).max(options.coarsest_width),
        rotation_step_px: 1.0,
        translation_step_m: options.translation_step_m * 0.25,
        ..*options
    };
    let second = refine(&frames, &first.pano_from_lidar, &polish, &mut |p| progress(1, p)).map_err(calib)?;
    let evaluations = first.evaluations + second.evaluations;
    Ok((RefineResult { initial: *init, initial_terms: first.initial_terms, ..second }, evaluations))
}

/// The true `pano_from_lidar` a synthetic recording stores in its `hpano.truth` metadata, if any.
pub fn truth_pano_from_lidar(recording: &Recording) -> Option<Result<Isometry3>> {
    let truth = recording.metadata_named(crate::synth::TRUTH_METADATA)?;
    let text = truth.get("pano_from_lidar")?;
    Some(crate::synth::isometry_from_json(text))
}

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
                return Err(Error::InvalidValue {
                    what: format!("the {lidar_frame} edge (a /tf_static edge is needed to correct it)"),
                    value: format!("parent {parent} is on /tf"),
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
/// replaced per [`plan_correction`], plus an `hpano.calib` metadata record (`metadata` merged in).
pub fn write_corrected_copy(
    input: &Path,
    output: &Path,
    topics: &Topics,
    pano_frame: &str,
    lidar_frame: &str,
    pano_from_lidar: &Isometry3,
    metadata: BTreeMap<String, String>,
) -> Result<(PathBuf, TfCorrection)> {
    let recording = Recording::open(input)?;
    let tf = frames::load_transforms(&recording, topics)?;
    let start = recording.time_range_ns().map_or(0, |(a, _)| a);
    let correction = plan_correction(&tf, pano_frame, lidar_frame, pano_from_lidar, start)?;
    // The static messages, rewritten, to be re-inserted at their log times.
    let mut statics: Vec<(u64, TfMessage)> = Vec::new();
    if let Some((channel, _)) = recording.channel_by_topic(&topics.tf_static) {
        for message in recording.messages(channel) {
            let raw = recording.read(message)?;
            let Decoded::Tf(mut msg) = frames::decode(&raw)? else {
                return Err(Error::InvalidValue {
                    what: format!("topic {}", topics.tf_static),
                    value: "expected a TFMessage".into(),
                });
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
        let edge = crate::msgs::TransformStamped::new(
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
    let mut writer =
        copy_and_add(input, output, &WriterOptions::default(), &[&topics.tf_static], |message, w| {
            while let Some((t, _)) = pending.peek() {
                if *t > message.log_time {
                    break;
                }
                let (t, msg) = pending.next().expect("peeked");
                w.write(&topics.tf_static, &msg, t)?;
            }
            Ok(())
        })?;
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
    ]);
    record.extend(metadata);
    writer.write_metadata(CALIB_METADATA, record)?;
    Ok((writer.finish()?, correction))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn evenly_spaced_indices() {
        assert_eq!(evenly_spaced(10, 3), [1, 5, 8]);
        assert_eq!(evenly_spaced(3, 5), [0, 1, 2]);
        assert!(evenly_spaced(0, 5).is_empty() && evenly_spaced(5, 0).is_empty());
        let many = evenly_spaced(1000, 7);
        assert!(many.windows(2).all(|w| w[0] < w[1]) && *many.last().unwrap() < 1000);
    }
}
