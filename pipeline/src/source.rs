//! A recording opened for a pipeline run: the file, its panorama frame index and its transforms, with the
//! path in every error. Opens and indexes only; frames are loaded by the runs that need them.

use std::path::{Path, PathBuf};

use humanoidpano::LidarScan;
use recording::file::Recording;
use recording::frames::{Frame, FrameIndex, Topics, load_frame, load_scan, load_transforms};
use recording::tf::TfBuffer;

use crate::{Error, Result};

/// A recording with its frame index and tf tree.
#[derive(Debug)]
pub struct Source {
    pub path: PathBuf,
    pub recording: Recording,
    pub frames: FrameIndex,
    pub tf: TfBuffer,
}

impl Source {
    /// Opens `path` and indexes its frames on the default topics.
    pub fn open(path: &Path) -> Result<Self> {
        let recording =
            Recording::open(path).map_err(|source| Error::Open { path: path.to_owned(), source })?;
        let topics = Topics::default();
        let frames = FrameIndex::build(&recording, &topics, recording::frames::PAIRING_TOLERANCE_NS)
            .map_err(|source| Error::Index { path: path.to_owned(), source })?;
        let tf = load_transforms(&recording, &topics)
            .map_err(|source| Error::Transforms { path: path.to_owned(), source })?;
        Ok(Self { path: path.to_owned(), recording, frames, tf })
    }

    /// Frame `index` of the index, its errors naming the file.
    pub fn frame(&self, index: usize) -> Result<Frame> {
        load_frame(&self.recording, &self.frames, index, &self.tf).map_err(|source| Error::Frame {
            path: self.path.clone(),
            index,
            source,
        })
    }

    /// [`scans_before`] in this recording.
    pub fn scans_before(&self, index: usize, seconds: f64) -> Vec<LidarScan> {
        scans_before(&self.recording, &self.frames, index, seconds)
    }
}

/// The scans of the frames before frame `index` whose scan message lies less than `seconds` before the
/// frame's stamp, newest first, each once (a scan paired with several panoramas is not repeated) and
/// never the frame's own scan: what `--accumulate` adds to the frame's depth. Empty for 0 s. A scan
/// that does not decode is left out, as `load_frame` leaves a frame's own bad scan out.
pub fn scans_before(
    recording: &Recording,
    frames: &FrameIndex,
    index: usize,
    seconds: f64,
) -> Vec<LidarScan> {
    let Some(entry) = frames.entries.get(index) else { return Vec::new() };
    if !(seconds > 0.0) {
        return Vec::new();
    }
    let window_ns = (seconds * 1e9).min(u64::MAX as f64) as u64;
    let start_ns = entry.stamp_ns.saturating_sub(window_ns);
    let mut seen: Vec<u64> = entry.lidar.iter().map(|p| p.message.log_time_ns).collect();
    let mut scans = Vec::new();
    for earlier in frames.entries[..index].iter().rev() {
        if earlier.stamp_ns < start_ns {
            break;
        }
        let Some(paired) = earlier.lidar else { continue };
        let at = paired.message.log_time_ns;
        if at < start_ns || at > entry.stamp_ns || seen.contains(&at) {
            continue;
        }
        seen.push(at);
        if let Ok(scan) = load_scan(recording, &paired.message) {
            scans.push(scan);
        }
    }
    scans
}
