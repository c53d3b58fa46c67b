//! Shared helpers of the integration tests: the committed fixtures, how they are made, and how to open
//! them. `UPDATE_FIXTURES=1 cargo test -p hpano_tests` rewrites a fixture whose generator changed.

use std::path::{Path, PathBuf};

use glam::{DQuat, DVec3, Vec3};
use recording::{
    msgs::{CompressedImage, Header, LivoxCustomMsg, LivoxPoint, TfMessage, TransformStamped},
    pointcloud::{LIVOX_LAYOUT, livox_point_bytes},
    writer::RecordingWriter,
};

/// The repository root.
pub fn repo_root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).parent().expect("tests/ has a parent").to_owned()
}

/// `tests/fixtures/NAME`.
pub fn fixture(name: &str) -> PathBuf {
    repo_root().join("tests").join("fixtures").join(name)
}

/// Compares `made` with the committed fixture `name`; with `UPDATE_FIXTURES=1` rewrites it instead.
pub fn check_golden(name: &str, made: &[u8]) -> anyhow::Result<()> {
    let path = fixture(name);
    if std::env::var_os("UPDATE_FIXTURES").is_some() {
        std::fs::create_dir_all(path.parent().expect("fixture dir"))?;
        std::fs::write(&path, made)?;
        return Ok(());
    }
    let committed = std::fs::read(&path)
        .map_err(|e| anyhow::anyhow!("{}: {e} (run with UPDATE_FIXTURES=1 to create it)", path.display()))?;
    anyhow::ensure!(
        committed == made,
        "{} differs from what its generator makes now ({} vs {} bytes); rerun with UPDATE_FIXTURES=1 if intended",
        path.display(),
        committed.len(),
        made.len()
    );
    Ok(())
}

/// The recording-fixture's constants, shared by its generator and the tests that decode it exactly.
pub mod livox_insta360 {
    /// First panorama stamp: 2023-11-14T22:13:20Z.
    pub const START_NS: u64 = 1_700_000_000_000_000_000;
    pub const FRAMES: u64 = 3;
    pub const PERIOD_NS: u64 = 100_000_000;
    /// The LiDAR scan is stamped this long after its panorama (a typical unsynchronised offset).
    pub const LIDAR_DELAY_NS: u64 = 12_500_000;
    pub const PANO_WIDTH: u32 = 768;
    pub const PANO_HEIGHT: u32 = 384;
    pub const POINTS: u32 = 2_000;
    /// `base_link_from_livox_frame` translation and yaw.
    pub const LIDAR_XYZ: [f64; 3] = [0.05, 0.0, 1.32];
    pub const LIDAR_YAW: f64 = 0.01;
    /// `base_link_from_pano` translation.
    pub const PANO_XYZ: [f64; 3] = [0.0, 0.0, 1.45];
    /// Walking speed along odom x, m/s.
    pub const SPEED: f64 = 1.0;

    /// The deterministic point `i` of frame `frame`: (x, y, z, reflectivity, tag, line, offset_ns).
    pub fn point(frame: u64, i: u32) -> (f32, f32, f32, u8, u8, u8, u32) {
        let azimuth = i as f32 * 2.399_963; // golden angle: non-repetitive like a Mid-360
        let elevation = (-7.0 + 59.0 * ((i * 37 + frame as u32 * 11) % 1000) as f32 / 1000.0).to_radians();
        let range = 2.0 + (i % 50) as f32 * 0.1;
        let (x, y, z) = (
            range * elevation.cos() * azimuth.cos(),
            range * elevation.cos() * azimuth.sin(),
            range * elevation.sin(),
        );
        (x, y, z, (i % 256) as u8, 0x10, (i % 4) as u8, i * 50_000)
    }
}

/// Writes a recording that mimics livox_ros_driver2 + an Insta360 X4 stream: JPEG equirectangular
/// panoramas on `/pano/image/compressed`, PointCloud2 scans in the livox_ros_driver2 layout on
/// `/livox/lidar`, the same scans as `CustomMsg` on `/livox/custom`, extrinsics on `/tf_static` and the
/// walking pose on `/tf`.
pub fn write_livox_insta360(path: &Path) -> anyhow::Result<()> {
    use livox_insta360::*;
    let mut writer = RecordingWriter::create(path)?;
    let static_tf = TfMessage {
        transforms: vec![
            TransformStamped::new(
                START_NS,
                "base_link",
                "livox_frame",
                DVec3::from_array(LIDAR_XYZ),
                DQuat::from_rotation_z(LIDAR_YAW),
            ),
            TransformStamped::new(
                START_NS,
                "base_link",
                "pano",
                DVec3::from_array(PANO_XYZ),
                DQuat::IDENTITY,
            ),
        ],
    };
    writer.write("/tf_static", &static_tf, START_NS)?;
    for frame in 0..FRAMES {
        let stamp = START_NS + frame * PERIOD_NS;
        let odom = TfMessage {
            transforms: vec![TransformStamped::new(
                stamp,
                "odom",
                "base_link",
                DVec3::new(SPEED * (frame * PERIOD_NS) as f64 * 1e-9, 0.0, 0.0),
                DQuat::IDENTITY,
            )],
        };
        writer.write("/tf", &odom, stamp)?;

        let jpeg = pano_jpeg(frame)?;
        let image = CompressedImage {
            header: Header { stamp_ns: stamp, frame_id: "pano".into() },
            format: "jpeg".into(),
            data: &jpeg,
        };
        writer.write("/pano/image/compressed", &image, stamp)?;

        let lidar_stamp = stamp + LIDAR_DELAY_NS;
        let mut data = Vec::with_capacity(POINTS as usize * LIVOX_LAYOUT.point_step as usize);
        let mut custom = Vec::with_capacity(POINTS as usize);
        for i in 0..POINTS {
            let (x, y, z, reflectivity, tag, line, offset_ns) = point(frame, i);
            let timestamp_ns = (lidar_stamp + offset_ns as u64) as f64;
            let packed = livox_point_bytes(Vec3::new(x, y, z), reflectivity as f32, tag, line, timestamp_ns);
            data.extend_from_slice(&packed);
            custom.push(LivoxPoint { offset_time: offset_ns, x, y, z, reflectivity, tag, line });
        }
        let cloud =
            LIVOX_LAYOUT.cloud(Header { stamp_ns: lidar_stamp, frame_id: "livox_frame".into() }, &data);
        writer.write("/livox/lidar", &cloud, lidar_stamp)?;
        let custom = LivoxCustomMsg {
            header: Header { stamp_ns: lidar_stamp, frame_id: "livox_frame".into() },
            timebase: lidar_stamp,
            point_num: POINTS,
            lidar_id: 0,
            rsvd: [0; 3],
            points: custom,
        };
        writer.write("/livox/custom", &custom, lidar_stamp)?;
    }
    writer.finish()?;
    Ok(())
}

/// A textured 2:1 panorama: longitude/latitude bands whose phase moves with the frame.
fn pano_jpeg(frame: u64) -> anyhow::Result<Vec<u8>> {
    use livox_insta360::{PANO_HEIGHT, PANO_WIDTH};
    let mut rgb = Vec::with_capacity((PANO_WIDTH * PANO_HEIGHT * 3) as usize);
    for row in 0..PANO_HEIGHT {
        for col in 0..PANO_WIDTH {
            let band = ((col + frame as u32 * 8) / 32 + row / 32) % 2;
            rgb.extend_from_slice(&[
                (col * 255 / PANO_WIDTH) as u8,
                (row * 255 / PANO_HEIGHT) as u8,
                60 + 140 * band as u8,
            ]);
        }
    }
    let mut jpeg = Vec::new();
    image::codecs::jpeg::JpegEncoder::new_with_quality(&mut jpeg, 85).encode(
        &rgb,
        PANO_WIDTH,
        PANO_HEIGHT,
        image::ExtendedColorType::Rgb8,
    )?;
    Ok(jpeg)
}
