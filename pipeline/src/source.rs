//! A recording opened for a pipeline run: the file, its panorama frame index and its transforms, with the
//! path in every error. Opens and indexes only; frames are loaded by the runs that need them.

use std::path::{Path, PathBuf};

use recording::file::Recording;
use recording::frames::{Frame, FrameIndex, Topics, load_frame, load_transforms};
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
}
