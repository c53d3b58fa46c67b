//! A generator of large recordings in the livox_ros_driver2 + Insta360 layout, for benchmarks of opening,
//! indexing and seeking (`cargo run --release -p recording --example make_large_recording`).
//! Payloads are deterministic pseudo-random bytes of realistic sizes, not a scene: use `hpano synth` for that.

use std::path::Path;

use glam::{DQuat, DVec3};
use rand::{Rng as _, SeedableRng as _};

use crate::{
    Result,
    msgs::{CompressedImage, FieldType, Header, PointCloud2, PointField, TfMessage, TransformStamped},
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

pub const START_NS: u64 = 1_700_000_000_000_000_000;
pub const FRAME_PERIOD_NS: u64 = 100_000_000;

/// Writes the recording; `progress(frame)` is called after each frame.
pub fn write_large_recording(path: &Path, spec: LoadSpec, mut progress: impl FnMut(u64)) -> Result<()> {
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
    let mut writer = RecordingWriter::create(path)?;
    let extrinsic =
        TransformStamped::new(START_NS, "pano", "livox_frame", DVec3::new(0.0, 0.0, -0.13), DQuat::IDENTITY);
    writer.write("/tf_static", &TfMessage { transforms: vec![extrinsic] }, START_NS)?;
    let field = |name: &str, offset, datatype| PointField { name: name.into(), offset, datatype, count: 1 };
    let fields = vec![
        field("x", 0, FieldType::F32),
        field("y", 4, FieldType::F32),
        field("z", 8, FieldType::F32),
        field("intensity", 12, FieldType::F32),
        field("tag", 16, FieldType::U8),
        field("line", 17, FieldType::U8),
        field("timestamp", 18, FieldType::F64),
    ];
    let mut cloud_data = vec![0u8; spec.points_per_scan as usize * 26];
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
        for (i, point) in cloud_data.chunks_exact_mut(26).enumerate() {
            let azimuth = i as f32 * 2.399_963;
            let range = rng.random_range(0.5f32..20.0);
            let xyz = [range * azimuth.cos(), range * azimuth.sin(), rng.random_range(-1.0f32..3.0)];
            for (k, v) in xyz.into_iter().chain([rng.random_range(0.0f32..255.0)]).enumerate() {
                point[k * 4..k * 4 + 4].copy_from_slice(&v.to_le_bytes());
            }
            point[16] = 0x10;
            point[17] = (i % 4) as u8;
            point[18..26].copy_from_slice(&((stamp + i as u64 * 5_000) as f64).to_le_bytes());
        }
        let cloud = PointCloud2 {
            header: Header { stamp_ns: stamp + 3_000_000, frame_id: "livox_frame".into() },
            height: 1,
            width: spec.points_per_scan,
            fields: fields.clone(),
            is_bigendian: false,
            point_step: 26,
            row_step: spec.points_per_scan * 26,
            data: &cloud_data,
            is_dense: true,
            pose: Default::default(),
        };
        writer.write("/livox/lidar", &cloud, stamp + 3_000_000)?;
        progress(frame);
    }
    writer.finish()?;
    Ok(())
}
