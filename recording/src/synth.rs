//! Records a `humanoidpano::synth::World` as a ROS 2 MCAP with the default topics of `conventions.md`
//! (JPEG panorama, livox_ros_driver2 PointCloud2, /tf, /tf_static, BEV ground truth, truth metadata).
//! Must not simulate anything itself: all geometry comes from the world.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use humanoidpano::Isometry3;
use humanoidpano::geometry::frames;
use humanoidpano::synth::{BevTruth, EPOCH_NS, Mid360Scan, World};

use crate::msgs::types::{
    BevMap, CompressedImage, FieldType, Header, PointCloud2, PointField, TfMessage, TransformStamped,
};
use crate::writer::RecordingWriter;
use crate::{Error, Result};

pub const PANO_TOPIC: &str = "/pano/image/compressed";
pub const LIDAR_TOPIC: &str = "/livox/lidar";
pub const TF_TOPIC: &str = "/tf";
pub const TF_STATIC_TOPIC: &str = "/tf_static";
pub const BEV_GT_TOPIC: &str = "/humanoidpano/bev/gt";
/// Per-frame true `pano_from_lidar` (header `pano`, child `livox_frame`), written when drift is on.
pub const TRUTH_TF_TOPIC: &str = "/synth/truth/tf";
/// Metadata record holding the true extrinsic (`pano_from_lidar`: `[qx, qy, qz, qw, tx, ty, tz]`).
pub const TRUTH_METADATA: &str = "hpano.truth";
/// Metadata record with the simulation options.
pub const SYNTH_METADATA: &str = "hpano.synth";

/// Largest panorama width `record` accepts (a typical GPU texture limit).
pub const MAX_PANO_WIDTH: u32 = 8192;

/// How a world is recorded.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RecordOptions {
    /// Panorama width (height is half of it); even, 16 ..= 8192.
    pub pano_width: u32,
    /// JPEG quality 1 ..= 100.
    pub jpeg_quality: u8,
    /// Error of the recorded extrinsic: recorded `pano_from_lidar` = `miscalibration * true`.
    /// `None` records the truth.
    pub miscalibration: Option<Isometry3>,
    /// Rate of `odom -> base_link` on `/tf`, Hz.
    pub tf_rate_hz: f64,
}

impl Default for RecordOptions {
    fn default() -> Self {
        Self { pano_width: 1024, jpeg_quality: 85, miscalibration: None, tf_rate_hz: 100.0 }
    }
}

impl RecordOptions {
    pub fn validate(&self) -> Result<()> {
        let bad = |what: &str, value: String| Err(Error::InvalidValue { what: what.to_owned(), value });
        if self.pano_width < 16 || self.pano_width > MAX_PANO_WIDTH || !self.pano_width.is_multiple_of(2) {
            return bad("panorama width (even, 16 ..= 8192)", self.pano_width.to_string());
        }
        if !(1..=100).contains(&self.jpeg_quality) {
            return bad("JPEG quality (1 ..= 100)", self.jpeg_quality.to_string());
        }
        if !(self.tf_rate_hz >= 1.0 && self.tf_rate_hz <= 1000.0) {
            return bad("/tf rate (Hz, 1 ..= 1000)", self.tf_rate_hz.to_string());
        }
        if let Some(m) = &self.miscalibration
            && !(m.rotation.is_finite() && m.translation.is_finite())
        {
            return bad("miscalibration", format!("{m:?}"));
        }
        Ok(())
    }
}

/// `[qx, qy, qz, qw, tx, ty, tz]` of a transform, the form of the `hpano.truth` record.
pub fn isometry_to_json(t: &Isometry3) -> String {
    let q = t.rotation;
    let p = t.translation;
    let values = [q.x, q.y, q.z, q.w, p.x, p.y, p.z];
    serde_json::to_string(&values).unwrap_or_default()
}

/// Parses `[qx, qy, qz, qw, tx, ty, tz]` (the `hpano.truth` form).
pub fn isometry_from_json(text: &str) -> Result<Isometry3> {
    let bad = || Error::InvalidValue {
        what: "transform [qx, qy, qz, qw, tx, ty, tz]".into(),
        value: text.to_owned(),
    };
    let v: Vec<f64> = serde_json::from_str(text).map_err(|_| bad())?;
    let [qx, qy, qz, qw, tx, ty, tz] = v[..] else { return Err(bad()) };
    let q = glam::DQuat::from_xyzw(qx, qy, qz, qw);
    if !q.is_finite() || q.length() <= 0.5 || !(tx.is_finite() && ty.is_finite() && tz.is_finite()) {
        return Err(bad());
    }
    Ok(Isometry3::new(q, glam::DVec3::new(tx, ty, tz)))
}

fn ypr_deg_xyz_m(t: &Isometry3) -> String {
    let (y, p, r) = t.yaw_pitch_roll();
    let v = t.translation;
    format!(
        "{:.4},{:.4},{:.4} deg; {:.4},{:.4},{:.4} m",
        y.to_degrees(),
        p.to_degrees(),
        r.to_degrees(),
        v.x,
        v.y,
        v.z
    )
}

/// The `livox_ros_driver2` PointCloud2 layout: x, y, z, intensity f32 at 0, 4, 8, 12; tag u8 at 16;
/// line u8 at 17; timestamp f64 (absolute ns) at 18; point_step 26.
pub fn livox_fields() -> Vec<PointField> {
    let f = |name: &str, offset, datatype| PointField { name: name.to_owned(), offset, datatype, count: 1 };
    vec![
        f("x", 0, FieldType::F32),
        f("y", 4, FieldType::F32),
        f("z", 8, FieldType::F32),
        f("intensity", 12, FieldType::F32),
        f("tag", 16, FieldType::U8),
        f("line", 17, FieldType::U8),
        f("timestamp", 18, FieldType::F64),
    ]
}

pub const LIVOX_POINT_STEP: u32 = 26;

/// Packs a scan in the livox_ros_driver2 layout (little endian).
pub fn livox_cloud_bytes(scan: &Mid360Scan) -> Vec<u8> {
    let mut data = Vec::with_capacity(scan.scan.points.len() * LIVOX_POINT_STEP as usize);
    for (point, &line) in scan.scan.points.iter().zip(&scan.lines) {
        for v in [point.position.x, point.position.y, point.position.z, point.intensity] {
            data.extend_from_slice(&v.to_le_bytes());
        }
        data.push(0);
        data.push(line);
        let abs_ns = scan.scan.stamp_ns as f64 + point.time_offset_ns as f64;
        data.extend_from_slice(&abs_ns.to_le_bytes());
    }
    data
}

/// Encodes an sRGB buffer as JPEG.
pub fn encode_jpeg(rgb: &[u8], width: u32, height: u32, quality: u8) -> Result<Vec<u8>> {
    let mut out = Vec::new();
    image::codecs::jpeg::JpegEncoder::new_with_quality(&mut out, quality)
        .encode(rgb, width, height, image::ExtendedColorType::Rgb8)
        .map_err(|e| Error::Write(format!("JPEG encoding: {e}")))?;
    Ok(out)
}

fn bev_message(truth: &BevTruth, stamp_ns: u64, odom_from_bev: Isometry3) -> BevMap {
    BevMap {
        header: Header { stamp_ns, frame_id: frames::ODOM.to_owned() },
        map_frame_id: frames::BEV.to_owned(),
        parent_from_bev: Some(odom_from_bev),
        rows: truth.spec.grid.rows,
        cols: truth.spec.grid.cols,
        resolution_m: truth.spec.grid.resolution_m,
        labels: truth.labels.clone(),
        observed: truth.observed.iter().map(|&o| u8::from(o)).collect(),
        heights: truth.heights_m.clone(),
        confidence: Vec::new(),
    }
}

fn tf(stamp_ns: u64, parent: &str, child: &str, parent_from_child: Isometry3) -> TransformStamped {
    TransformStamped {
        header: Header { stamp_ns, frame_id: parent.to_owned() },
        child_frame_id: child.to_owned(),
        parent_from_child,
    }
}

/// Records `world` to `out` (atomically: nothing appears under `out` unless this returns `Ok`).
/// `on_frame(k)` is called after frame `k` is written. Output depends only on the world and `options`.
pub fn record(
    world: &World,
    out: &Path,
    options: &RecordOptions,
    on_frame: &mut dyn FnMut(usize),
) -> Result<PathBuf> {
    options.validate()?;
    let start = world.frame_stamp_ns(0);
    let true_pano_from_lidar = world.pano_from_lidar(start);
    let recorded_pano_from_lidar = match &options.miscalibration {
        Some(error) => *error * true_pano_from_lidar,
        None => true_pano_from_lidar,
    };
    let base_from_pano = world.base_from_pano(start);
    let recorded_base_from_lidar = base_from_pano * recorded_pano_from_lidar;

    let mut writer = RecordingWriter::create(out)?;
    let config = &world.config;
    let mut truth = BTreeMap::new();
    truth.insert("pano_from_lidar".to_owned(), isometry_to_json(&true_pano_from_lidar));
    truth.insert("pano_from_lidar_ypr_xyz".to_owned(), ypr_deg_xyz_m(&true_pano_from_lidar));
    truth.insert("recorded_pano_from_lidar".to_owned(), isometry_to_json(&recorded_pano_from_lidar));
    truth.insert("miscalibrated".to_owned(), options.miscalibration.is_some().to_string());
    if let Some(error) = &options.miscalibration {
        truth.insert("miscalibration".to_owned(), isometry_to_json(error));
        truth.insert("miscalibration_ypr_xyz".to_owned(), ypr_deg_xyz_m(error));
    }
    truth.insert("base_from_pano".to_owned(), isometry_to_json(&base_from_pano));
    truth.insert("base_from_lidar".to_owned(), isometry_to_json(&world.rig.base_from_lidar));
    truth.insert("drift_deg".to_owned(), config.drift_deg.to_string());
    if config.drift_deg > 0.0 {
        truth.insert("drift_topic".to_owned(), TRUTH_TF_TOPIC.to_owned());
    }
    writer.write_metadata(TRUTH_METADATA, truth)?;
    let synth = BTreeMap::from([
        ("seed".to_owned(), config.seed.to_string()),
        ("seconds".to_owned(), config.duration_s.to_string()),
        ("frame_rate_hz".to_owned(), config.frame_rate_hz.to_string()),
        ("pano_width".to_owned(), options.pano_width.to_string()),
        ("jpeg_quality".to_owned(), options.jpeg_quality.to_string()),
        ("bev_rows".to_owned(), config.bev.grid.rows.to_string()),
        ("bev_cols".to_owned(), config.bev.grid.cols.to_string()),
        ("bev_resolution_m".to_owned(), config.bev.grid.resolution_m.to_string()),
        ("bev_z_clip_m".to_owned(), config.bev.z_clip_m.to_string()),
        ("lidar_points_per_second".to_owned(), config.lidar.points_per_second.to_string()),
        ("scene".to_owned(), format!("{:?}, {} rooms", world.scene.kind, world.scene.rooms.len())),
        ("walk_speed_mps".to_owned(), format!("{:.3}", world.walk.speed_mps)),
    ]);
    writer.write_metadata(SYNTH_METADATA, synth)?;

    let statics = TfMessage {
        transforms: vec![
            tf(start, frames::BASE_LINK, frames::PANO, base_from_pano),
            tf(start, frames::BASE_LINK, frames::LIDAR, recorded_base_from_lidar),
        ],
    };
    writer.write(TF_STATIC_TOPIC, &statics, start)?;

    let tf_period_ns = (1e9 / options.tf_rate_hz).round() as u64;
    let mut next_tf_ns = start;
    let frame_period = world.frame_period_ns();
    let width = options.pano_width;
    let height = width / 2;
    for k in 0..world.frame_count() {
        let stamp = world.frame_stamp_ns(k);
        let pano = world.render_panorama(k, width);
        let scan = world.lidar_scan(k);
        let bev = world.bev_truth(k);
        let jpeg = encode_jpeg(&pano.rgb, width, height, options.jpeg_quality)?;
        // /tf up to and including this frame's stamp, so a reader can interpolate the pose of every message.
        while next_tf_ns <= stamp {
            let msg = TfMessage {
                transforms: vec![tf(
                    next_tf_ns,
                    frames::ODOM,
                    frames::BASE_LINK,
                    world.odom_from_base(next_tf_ns),
                )],
            };
            writer.write(TF_TOPIC, &msg, next_tf_ns)?;
            next_tf_ns += tf_period_ns;
        }
        let header = |frame_id: &str| Header { stamp_ns: stamp, frame_id: frame_id.to_owned() };
        writer.write(
            PANO_TOPIC,
            &CompressedImage { header: header(frames::PANO), format: "jpeg".into(), data: &jpeg },
            stamp,
        )?;
        let data = livox_cloud_bytes(&scan);
        let width_points = scan.scan.points.len() as u32;
        let cloud = PointCloud2 {
            header: Header { stamp_ns: scan.scan.stamp_ns, frame_id: scan.scan.frame_id.clone() },
            height: 1,
            width: width_points,
            fields: livox_fields(),
            is_bigendian: false,
            point_step: LIVOX_POINT_STEP,
            row_step: LIVOX_POINT_STEP * width_points,
            data: &data,
            is_dense: true,
            pose: Isometry3::IDENTITY,
        };
        writer.write(LIDAR_TOPIC, &cloud, stamp)?;
        writer.write(BEV_GT_TOPIC, &bev_message(&bev, stamp, world.odom_from_bev(stamp)), stamp)?;
        if config.drift_deg > 0.0 {
            let msg = TfMessage {
                transforms: vec![tf(stamp, frames::PANO, frames::LIDAR, world.pano_from_lidar(stamp))],
            };
            writer.write(TRUTH_TF_TOPIC, &msg, stamp)?;
        }
        on_frame(k);
    }
    // Poses through the end of the last LiDAR frame (its points are fired until then).
    let end = world.frame_stamp_ns(world.frame_count() - 1) + frame_period;
    while next_tf_ns <= end {
        let msg = TfMessage {
            transforms: vec![tf(
                next_tf_ns,
                frames::ODOM,
                frames::BASE_LINK,
                world.odom_from_base(next_tf_ns),
            )],
        };
        writer.write(TF_TOPIC, &msg, next_tf_ns)?;
        next_tf_ns += tf_period_ns;
    }
    debug_assert!(start >= EPOCH_NS);
    writer.finish()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn truth_json_round_trips() {
        let t = Isometry3::from_yaw_pitch_roll(0.1, -0.2, 0.3, glam::DVec3::new(0.01, -0.02, -0.12));
        let back = isometry_from_json(&isometry_to_json(&t)).unwrap();
        assert!(t.distance_to(&back).0 < 1e-12 && t.distance_to(&back).1 < 1e-12);
        assert!(isometry_from_json("[1, 2]").is_err());
        assert!(isometry_from_json("[0, 0, 0, 0, 0, 0, 0]").is_err());
        assert!(isometry_from_json("not json").is_err());
    }

    #[test]
    fn livox_layout_is_packed_as_documented() {
        let scan = Mid360Scan {
            scan: humanoidpano::LidarScan {
                stamp_ns: EPOCH_NS,
                frame_id: frames::LIDAR.into(),
                points: vec![humanoidpano::LidarPoint {
                    position: glam::Vec3::new(1.0, -2.0, 0.5),
                    intensity: 42.0,
                    time_offset_ns: 5_000,
                }],
            },
            lines: vec![3],
        };
        let bytes = livox_cloud_bytes(&scan);
        assert_eq!(bytes.len(), 26);
        assert_eq!(f32::from_le_bytes(bytes[4..8].try_into().unwrap()), -2.0);
        assert_eq!(f32::from_le_bytes(bytes[12..16].try_into().unwrap()), 42.0);
        assert_eq!(bytes[16], 0);
        assert_eq!(bytes[17], 3);
        assert_eq!(f64::from_le_bytes(bytes[18..26].try_into().unwrap()), (EPOCH_NS + 5_000) as f64);
        let fields = livox_fields();
        assert_eq!(fields.iter().map(|f| f.offset).collect::<Vec<_>>(), [0, 4, 8, 12, 16, 17, 18]);
    }
}
