//! Large benchmark recordings in the livox_ros_driver2 + Insta360 layout (opening, indexing, seeking):
//! deterministic pseudo-random payloads of realistic sizes, and a copy without the summary section (what a
//! reader must index by scanning). Not a scene: `crate::world` simulates one.

use std::{
    fs::File,
    io::{Read as _, Seek as _, SeekFrom, Write as _},
    path::Path,
};

use glam::{DQuat, DVec3, Vec3};
use rand::{Rng as _, SeedableRng as _};

use recording::{
    Error, Result,
    file::{MAGIC, op},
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

    /// About 10 GB (zstd chunks): 3 min 49 s of 7680 x 3840 panoramas and 20 000-point scans at 10 Hz.
    ///
    /// A panorama is 4.0 MB (1.09 bits per pixel), the size of a 7680 x 3840 JPEG at quality 90 from a real
    /// camera. Its basis: the synthetic world's frame 0 at 7680 x 3840, encoded by the `image` crate at
    /// quality 90, is 1.80 MB (0.49 bits/px), a lower bound (flat shading, no sensor noise); with Gaussian
    /// noise of sigma 2 and 3 (8-bit levels) added, as a small-sensor camera has, it is 3.13 and 4.45 MB.
    pub const TEN_GIGABYTES: Self = Self { frames: 2_290, points_per_scan: 20_000, pano_bytes: 4_000_000 };

    /// The presets by command-line name.
    pub const PRESETS: [(&str, Self); 2] = [("1gb", Self::GIGABYTE), ("10gb", Self::TEN_GIGABYTES)];

    pub fn preset(name: &str) -> Option<Self> {
        Self::PRESETS.iter().find(|(preset, _)| *preset == name).map(|(_, spec)| *spec)
    }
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

/// Copies the recording at `input` without its summary section: the data section up to and including the
/// Data End record, then a Footer whose `summary_start` is 0, then the end magic. The result is a valid MCAP
/// file that a reader can index only by scanning it. `output` appears whole or not at all (a temp file
/// renamed into place); `input` is only read. Returns the bytes written.
pub fn write_without_summary(input: &Path, output: &Path) -> Result<u64> {
    if output.canonicalize().ok().is_some_and(|out| input.canonicalize().ok() == Some(out)) {
        let value = output.display().to_string();
        return Err(Error::InvalidValue { what: "output (it is the input)".into(), value });
    }
    let data_end = summary_start(input)?;
    let mut tmp_name = output
        .file_name()
        .ok_or_else(|| Error::InvalidValue {
            what: "output path (needs a file name)".into(),
            value: output.display().to_string(),
        })?
        .to_os_string();
    tmp_name.push(format!(".tmp-{}", std::process::id()));
    let tmp = output.with_file_name(tmp_name);
    let written = copy_prefix_with_empty_summary(input, &tmp, data_end).and_then(|written| {
        std::fs::rename(&tmp, output).map_err(|source| Error::Io { path: output.to_owned(), source })?;
        Ok(written)
    });
    if written.is_err() {
        // The first error is the one to report; a temp file that cannot be removed is left behind.
        std::fs::remove_file(&tmp).ok();
    }
    written
}

/// MCAP record sizes (specification: a Footer has a 20-byte body, a Data End 4).
const OP_FOOTER: u8 = op::FOOTER;
const OP_DATA_END: u8 = op::DATA_END;
const RECORD_PREFIX: u64 = 9;
const FOOTER_RECORD: u64 = RECORD_PREFIX + 20;
const DATA_END_RECORD: u64 = RECORD_PREFIX + 4;

/// The footer's `summary_start` of the file at `path`, checked to follow a Data End record.
fn summary_start(path: &Path) -> Result<u64> {
    let io = |source| Error::Io { path: path.to_owned(), source };
    let mut file = File::open(path).map_err(io)?;
    let len = file.metadata().map_err(io)?.len();
    let tail_len = FOOTER_RECORD + MAGIC.len() as u64;
    let corrupt = |offset, reason: &str| Error::CorruptRecord { offset, reason: reason.to_owned() };
    if len < MAGIC.len() as u64 + DATA_END_RECORD + tail_len {
        return Err(corrupt(0, "too short for a data end, a footer and the end magic"));
    }
    let footer_at = len - tail_len;
    let mut tail = [0u8; (FOOTER_RECORD as usize) + MAGIC.len()];
    file.seek(SeekFrom::Start(footer_at)).and_then(|_| file.read_exact(&mut tail)).map_err(io)?;
    if &tail[FOOTER_RECORD as usize..] != MAGIC || tail[0] != OP_FOOTER || tail[1..9] != 20u64.to_le_bytes() {
        return Err(corrupt(footer_at, "no footer record before the end magic"));
    }
    let start = u64::from_le_bytes(tail[9..17].try_into().expect("8 bytes"));
    if start == 0 {
        let what = format!("footer summary_start of {}", path.display());
        return Err(Error::InvalidValue { what, value: "0 (the file has no summary to leave out)".into() });
    }
    if start < MAGIC.len() as u64 + DATA_END_RECORD || start > footer_at {
        return Err(corrupt(footer_at, &format!("summary offset {start} out of range")));
    }
    let mut data_end = [0u8; DATA_END_RECORD as usize];
    let data_end_at = start - DATA_END_RECORD;
    file.seek(SeekFrom::Start(data_end_at)).and_then(|_| file.read_exact(&mut data_end)).map_err(io)?;
    if data_end[0] != OP_DATA_END || data_end[1..9] != 4u64.to_le_bytes() {
        return Err(corrupt(data_end_at, "the summary does not follow a data end record"));
    }
    Ok(start)
}

/// Writes `input[..data_end]`, a Footer without a summary and the end magic to `out`.
fn copy_prefix_with_empty_summary(input: &Path, out: &Path, data_end: u64) -> Result<u64> {
    let in_io = |source| Error::Io { path: input.to_owned(), source };
    let out_io = |source| Error::Io { path: out.to_owned(), source };
    let source = File::open(input).map_err(in_io)?;
    let mut sink = File::create(out).map_err(out_io)?;
    // Linux copies a File's `take` into a File in the kernel (copy_file_range).
    let copied = std::io::copy(&mut source.take(data_end), &mut sink).map_err(out_io)?;
    if copied != data_end {
        return Err(in_io(std::io::ErrorKind::UnexpectedEof.into()));
    }
    // Footer: summary_start 0, summary_offset_start 0, summary_crc 0 (none).
    let mut tail = vec![OP_FOOTER];
    tail.extend_from_slice(&20u64.to_le_bytes());
    tail.extend_from_slice(&[0u8; 20]);
    tail.extend_from_slice(MAGIC);
    sink.write_all(&tail).and_then(|()| sink.sync_all()).map_err(out_io)?;
    Ok(data_end + tail.len() as u64)
}

#[cfg(test)]
mod tests {
    use recording::file::{IndexedBy, Recording};

    use super::*;

    #[test]
    fn copy_without_summary_indexes_linearly_to_the_same_messages() {
        let dir = std::env::temp_dir().join(format!("hpano-load-test-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let (with, without) = (dir.join("with.mcap"), dir.join("without.mcap"));
        let spec = LoadSpec { frames: 3, points_per_scan: 100, pano_bytes: 2_000 };
        write_large_recording(&with, spec, |_| {}).unwrap();
        let input_before = std::fs::read(&with).unwrap();

        let written = write_without_summary(&with, &without).unwrap();
        assert_eq!(std::fs::read(&with).unwrap(), input_before, "the input is never modified");
        assert_eq!(written, std::fs::metadata(&without).unwrap().len());
        let (indexed, scanned) = (Recording::open(&with).unwrap(), Recording::open(&without).unwrap());
        assert_eq!(indexed.report().indexed_by, IndexedBy::Summary);
        assert_eq!(scanned.report().indexed_by, IndexedBy::Linear);
        assert!(scanned.report().damage.is_empty(), "{:?}", scanned.report().damage);
        assert_eq!(scanned.all_messages().len(), indexed.all_messages().len());
        assert_eq!(scanned.all_messages().len(), 1 + 3 * 12);

        // A file without a summary has nothing to strip; the output is left alone.
        assert!(matches!(
            write_without_summary(&without, &dir.join("again.mcap")),
            Err(Error::InvalidValue { .. })
        ));
        assert!(!dir.join("again.mcap").exists());
        assert!(write_without_summary(&with, &with).is_err());
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
