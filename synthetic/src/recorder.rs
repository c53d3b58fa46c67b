//! Records a [`World`] as a ROS 2 MCAP with the topics of `conventions.md` (JPEG panorama, Livox PointCloud2,
//! /tf, /tf_static, BEV ground truth) and its truth metadata. Simulates nothing: all comes from the world.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use humanoidpano::Isometry3;
use humanoidpano::geometry::frames;
use recording::msgs::types::{BevMap, CompressedImage, Header, TfMessage, TransformStamped};
use recording::pointcloud::{LIVOX_LAYOUT, livox_point_bytes};
use recording::writer::RecordingWriter;
use recording::{Error, Result};

use crate::truth::{PANO_FROM_LIDAR_KEY, TRUTH_METADATA, isometry_to_json};
use crate::world::realism::STITCH_RADIUS_M;
use crate::world::{BevTruth, EPOCH_NS, Mid360Scan, World};

pub const PANO_TOPIC: &str = "/pano/image/compressed";
pub const LIDAR_TOPIC: &str = "/livox/lidar";
pub const TF_TOPIC: &str = "/tf";
pub const TF_STATIC_TOPIC: &str = "/tf_static";
pub const BEV_GT_TOPIC: &str = "/humanoidpano/bev/gt";
/// Per-frame true `pano_from_lidar` (header `pano`, child `livox_frame`), written when drift is on.
pub const TRUTH_TF_TOPIC: &str = "/synth/truth/tf";
/// Metadata record with the simulation options.
pub const SYNTH_METADATA: &str = "hpano.synth";
/// The camera's data-sheet record, written when the camera has a rolling shutter (its readout time).
pub use recording::file::{CAMERA_METADATA, LENS_SEPARATION_M_KEY, READOUT_MS_KEY, STITCH_RADIUS_M_KEY};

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

/// Packs a scan in the livox_ros_driver2 layout ([`LIVOX_LAYOUT`]; tag 0, absolute ns timestamps).
fn livox_cloud_bytes(scan: &Mid360Scan) -> Vec<u8> {
    let mut data = Vec::with_capacity(scan.scan.points.len() * LIVOX_LAYOUT.point_step as usize);
    for (point, &line) in scan.scan.points.iter().zip(&scan.lines) {
        let abs_ns = scan.scan.stamp_ns as f64 + point.time_offset_ns as f64;
        data.extend_from_slice(&livox_point_bytes(point.position, point.intensity, 0, line, abs_ns));
    }
    data
}

/// Encodes an sRGB buffer as JPEG.
fn encode_jpeg(rgb: &[u8], width: u32, height: u32, quality: u8) -> Result<Vec<u8>> {
    let mut out = Vec::new();
    image::codecs::jpeg::JpegEncoder::new_with_quality(&mut out, quality)
        .encode(rgb, width, height, image::ExtendedColorType::Rgb8)
        .map_err(|e| Error::ImageEncode { format: "jpeg".into(), reason: e.to_string() })?;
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
    writer.write_metadata(
        TRUTH_METADATA,
        truth_record(world, options, &true_pano_from_lidar, &recorded_pano_from_lidar, &base_from_pano),
    )?;
    writer.write_metadata(SYNTH_METADATA, synth_record(world, options))?;
    // What the camera's data sheet and stitching software say (calibration reads it; not truth).
    let mut camera = BTreeMap::new();
    let readout_ms = world.config.realism.rolling_shutter_ms;
    if readout_ms > 0.0 {
        camera.insert(READOUT_MS_KEY.to_owned(), readout_ms.to_string());
    }
    let separation_m = world.config.realism.seam_parallax_m;
    if separation_m > 0.0 {
        camera.insert(LENS_SEPARATION_M_KEY.to_owned(), separation_m.to_string());
        camera.insert(STITCH_RADIUS_M_KEY.to_owned(), STITCH_RADIUS_M.to_string());
    }
    if !camera.is_empty() {
        writer.write_metadata(CAMERA_METADATA, camera)?;
    }

    let statics = TfMessage {
        transforms: vec![
            tf(start, frames::BASE_LINK, frames::PANO, base_from_pano),
            tf(start, frames::BASE_LINK, frames::LIDAR, recorded_base_from_lidar),
        ],
    };
    writer.write(TF_STATIC_TOPIC, &statics, start)?;

    let mut odom_tf = OdomTf { next_ns: start, period_ns: (1e9 / options.tf_rate_hz).round() as u64 };
    for k in 0..world.frame_count() {
        write_frame(&mut writer, world, options, k, &mut odom_tf)?;
        on_frame(k);
    }
    // Poses through the end of the last LiDAR frame (its points are fired until then) and the last row the
    // camera exposed, whichever is later.
    let last = world.frame_count() - 1;
    let last_row_s = world.exposure_time_s(last) + 0.5e-3 * world.config.realism.rolling_shutter_ms;
    let last_row_ns = EPOCH_NS + (last_row_s.max(0.0) * 1e9).ceil() as u64;
    let end = (world.frame_stamp_ns(last) + world.frame_period_ns()).max(last_row_ns);
    odom_tf.write_through(&mut writer, world, end)?;
    debug_assert!(start >= EPOCH_NS);
    writer.finish()
}

/// The `hpano.truth` record: the true and the recorded extrinsic, the mounting and the drift.
fn truth_record(
    world: &World,
    options: &RecordOptions,
    true_pano_from_lidar: &Isometry3,
    recorded_pano_from_lidar: &Isometry3,
    base_from_pano: &Isometry3,
) -> BTreeMap<String, String> {
    let config = &world.config;
    let mut truth = BTreeMap::new();
    truth.insert(PANO_FROM_LIDAR_KEY.to_owned(), isometry_to_json(true_pano_from_lidar));
    truth.insert("pano_from_lidar_ypr_xyz".to_owned(), ypr_deg_xyz_m(true_pano_from_lidar));
    truth.insert("recorded_pano_from_lidar".to_owned(), isometry_to_json(recorded_pano_from_lidar));
    truth.insert("miscalibrated".to_owned(), options.miscalibration.is_some().to_string());
    if let Some(error) = &options.miscalibration {
        truth.insert("miscalibration".to_owned(), isometry_to_json(error));
        truth.insert("miscalibration_ypr_xyz".to_owned(), ypr_deg_xyz_m(error));
    }
    truth.insert("base_from_pano".to_owned(), isometry_to_json(base_from_pano));
    truth.insert("base_from_lidar".to_owned(), isometry_to_json(&world.rig.base_from_lidar));
    truth.insert("drift_deg".to_owned(), config.drift_deg.to_string());
    if config.drift_deg > 0.0 {
        truth.insert("drift_topic".to_owned(), TRUTH_TF_TOPIC.to_owned());
    }
    realism_truth(world, &mut truth);
    truth
}

/// The rig's imperfections in the `hpano.truth` record: each option, and per frame the camera's stamp error
/// (when its clock is off) and exposure in stops (when it drifts), as JSON arrays in frame order. Nothing
/// for the ideal rig, so that its recordings stay byte for byte as they were before the options existed
/// ([`crate::truth::realism_from_truth`] reads missing keys as the ideal rig).
fn realism_truth(world: &World, truth: &mut BTreeMap<String, String>) {
    let r = &world.config.realism;
    if r.is_ideal() {
        return;
    }
    truth.insert("time_offset_ms".to_owned(), r.time_offset_ms.to_string());
    truth.insert("time_jitter_ms".to_owned(), r.time_jitter_ms.to_string());
    truth.insert("rolling_shutter_ms".to_owned(), r.rolling_shutter_ms.to_string());
    truth.insert("reflectivity_coupling".to_owned(), r.reflectivity_coupling.to_string());
    truth.insert("exposure_drift".to_owned(), r.exposure_drift.to_string());
    truth.insert("seam_parallax_m".to_owned(), r.seam_parallax_m.to_string());
    if r.seam_parallax_m > 0.0 {
        truth.insert("stitch_radius_m".to_owned(), STITCH_RADIUS_M.to_string());
    }
    let frames = 0..world.frame_count();
    if r.time_offset_ms != 0.0 || r.time_jitter_ms > 0.0 {
        let errors: Vec<f64> = frames.clone().map(|k| 1e3 * world.camera_stamp_error_s(k)).collect();
        truth.insert("camera_stamp_error_ms".to_owned(), serde_json::to_string(&errors).unwrap_or_default());
    }
    if let Some(exposure) = &world.exposure {
        let stops: Vec<f64> = frames.map(|k| exposure.stops(world.exposure_time_s(k))).collect();
        truth.insert("exposure_stops".to_owned(), serde_json::to_string(&stops).unwrap_or_default());
    }
}

/// The `hpano.synth` record: the simulation options and a summary of the scene and the walk.
fn synth_record(world: &World, options: &RecordOptions) -> BTreeMap<String, String> {
    let config = &world.config;
    BTreeMap::from([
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
    ])
}

/// The `odom -> base_link` stream on `/tf`, written at a fixed rate ahead of the frames that need it.
struct OdomTf {
    next_ns: u64,
    period_ns: u64,
}

impl OdomTf {
    /// Writes every pose up to and including `until_ns`.
    fn write_through(&mut self, writer: &mut RecordingWriter, world: &World, until_ns: u64) -> Result<()> {
        while self.next_ns <= until_ns {
            let msg = TfMessage {
                transforms: vec![tf(
                    self.next_ns,
                    frames::ODOM,
                    frames::BASE_LINK,
                    world.odom_from_base(self.next_ns),
                )],
            };
            writer.write(TF_TOPIC, &msg, self.next_ns)?;
            self.next_ns += self.period_ns;
        }
        Ok(())
    }
}

/// Frame `k`: the /tf poses up to its stamp, then its panorama, scan, BEV truth and (with drift) true
/// extrinsic.
fn write_frame(
    writer: &mut RecordingWriter,
    world: &World,
    options: &RecordOptions,
    k: usize,
    odom_tf: &mut OdomTf,
) -> Result<()> {
    let stamp = world.frame_stamp_ns(k);
    let width = options.pano_width;
    let pano = world.render_panorama(k, width);
    let scan = world.lidar_scan(k);
    let bev = world.bev_truth(k);
    let jpeg = encode_jpeg(&pano.rgb, width, width / 2, options.jpeg_quality)?;
    // /tf up to and including this frame's stamp, so a reader can interpolate the pose of every message.
    odom_tf.write_through(writer, world, stamp)?;
    let header = Header { stamp_ns: stamp, frame_id: frames::PANO.to_owned() };
    writer.write(PANO_TOPIC, &CompressedImage { header, format: "jpeg".into(), data: &jpeg }, stamp)?;
    let data = livox_cloud_bytes(&scan);
    let lidar_header = Header { stamp_ns: scan.scan.stamp_ns, frame_id: scan.scan.frame_id.clone() };
    writer.write(LIDAR_TOPIC, &LIVOX_LAYOUT.cloud(lidar_header, &data), stamp)?;
    writer.write(BEV_GT_TOPIC, &bev_message(&bev, stamp, world.odom_from_bev(stamp)), stamp)?;
    if world.config.drift_deg > 0.0 {
        let msg = TfMessage {
            transforms: vec![tf(stamp, frames::PANO, frames::LIDAR, world.pano_from_lidar(stamp))],
        };
        writer.write(TRUTH_TF_TOPIC, &msg, stamp)?;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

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
    }
}
