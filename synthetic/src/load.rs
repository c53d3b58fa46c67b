//! Large benchmark recordings in the livox_ros_driver2 + Insta360 layout (opening, indexing, seeking):
//! deterministic pseudo-random payloads of realistic sizes. Not a scene: `crate::world` simulates one.

use std::path::Path;

use glam::{DQuat, DVec3, Vec3};
use rand::{Rng as _, SeedableRng as _};

use recording::{
    Result,
    msgs::{CompressedImage, Header, TfMessage, TransformStamped},
    pointcloud::{LIVOX_LAYOUT, livox_point_bytes},
    writer::RecordingWriter,
};

/// What [`write_large_recording`] writes.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct LoadSpec {
    /// 10 Hz panorama + LiDAR frames.
    pub frames: u64,
    /// Points per LiDAR scan (Mid-360: about 20 000).
    pub points_per_scan: u32,
    /// Bytes of each (pseudo-)JPEG panorama (an Insta360 X4 2880 x 1440 stream frame is about 400 kB).
    pub pano_bytes: usize,
}

impl LoadSpec {
    /// About 1.04 GB (zstd chunks): 3 min 40 s of a Mid-360 and a live Insta360 stream.
    pub const GIGABYTE: Self = Self { frames: 2_200, points_per_scan: 20_000, pano_bytes: 100_000 };
}

/// First stamp, the same epoch as the synthetic world's.
pub const START_NS: u64 = crate::world::EPOCH_NS;
pub const FRAME_PERIOD_NS: u64 = 100_000_000;

/// Writes the recording; `progress(frame)` is called after each frame.
pub fn write_large_recording(path: &Path, spec: LoadSpec, mut progress: impl FnMut(u64)) -> Result<()> {
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
    let mut writer = RecordingWriter::create(path)?;
    let extrinsic =
        TransformStamped::new(START_NS, "pano", "livox_frame", DVec3::new(0.0, 0.0, -0.13), DQuat::IDENTITY);
    writer.write("/tf_static", &TfMessage { transforms: vec![extrinsic] }, START_NS)?;
    let point_step = LIVOX_LAYOUT.point_step as usize;
    let mut cloud_data = vec![0u8; spec.points_per_scan as usize * point_step];
    let mut pano = vec![0u8; spec.pano_bytes];
    for frame in 0..spec.frames {
        let stamp = START_NS + frame * FRAME_PERIOD_NS;
        for tick in 0..10 {
            let t = stamp + tick * FRAME_PERIOD_NS / 10;
            let pose = TransformStamped::new(
                t,
                "odom",
                "base_link",
                DVec3::new(t as f64 * 1e-9, 0.0, 0.0),
                DQuat::IDENTITY,
            );
            writer.write("/tf", &TfMessage { transforms: vec![pose] }, t)?;
        }
        rng.fill(&mut pano[..]);
        pano[..2].copy_from_slice(&[0xFF, 0xD8]);
        let image = CompressedImage {
            header: Header { stamp_ns: stamp, frame_id: "pano".into() },
            format: "jpeg".into(),
            data: &pano,
        };
        writer.write("/pano/image/compressed", &image, stamp)?;
        for (i, point) in cloud_data.chunks_exact_mut(point_step).enumerate() {
            let azimuth = i as f32 * 2.399_963;
            let range = rng.random_range(0.5f32..20.0);
            let position =
                Vec3::new(range * azimuth.cos(), range * azimuth.sin(), rng.random_range(-1.0f32..3.0));
            let intensity = rng.random_range(0.0f32..255.0);
            let timestamp_ns = (stamp + i as u64 * 5_000) as f64;
            point.copy_from_slice(&livox_point_bytes(position, intensity, 0x10, (i % 4) as u8, timestamp_ns));
        }
        let header = Header { stamp_ns: stamp + 3_000_000, frame_id: "livox_frame".into() };
        let cloud = LIVOX_LAYOUT.cloud(header, &cloud_data);
        writer.write("/livox/lidar", &cloud, stamp + 3_000_000)?;
        progress(frame);
    }
    writer.finish()?;
    Ok(())
}
