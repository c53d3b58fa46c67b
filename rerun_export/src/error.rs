//! The one error type of the `rerun_export` crate.
//! Every failure of an export is one of these; none of them leaves a file under the output name.

use std::path::PathBuf;

pub type Result<T, E = Error> = std::result::Result<T, E>;

#[derive(Debug, thiserror::Error)]
pub enum Error {
    /// Reading or decoding the input recording failed.
    #[error(transparent)]
    Recording(#[from] recording::Error),

    /// Projection or metrics refused their input.
    #[error(transparent)]
    Geometry(#[from] humanoidpano::Error),

    /// The Rerun SDK refused the data (serialization, batcher, thread start).
    #[error("Rerun: {0}")]
    Stream(#[from] rerun::RecordingStreamError),

    /// Encoding or flushing the `.rrd` stream failed.
    #[error("writing {path}: {reason}")]
    Encode { path: PathBuf, reason: String },

    #[error("{path}: {source}")]
    Io { path: PathBuf, source: std::io::Error },

    /// `--from` / `--to` do not select a usable part of the recording.
    #[error("bad time range: {reason}")]
    BadRange { reason: String },

    /// A derived layer cannot be built from what the recording holds (a BEV label array that does not
    /// match its size, maps of different sizes, an empty SDA feature map).
    #[error("{layer}: {reason}")]
    BadLayer { layer: &'static str, reason: String },

    #[error("invalid export option {name}: {reason}")]
    InvalidOption { name: &'static str, reason: String },

    /// Nothing could be exported (no frame in range, or every selected frame failed to load).
    #[error("nothing to export: {reason}")]
    NoFrames { reason: String },

    /// The progress callback asked to stop; the partial file was removed.
    #[error("export cancelled")]
    Cancelled,
}

impl Error {
    pub(crate) fn io(path: impl Into<PathBuf>, source: std::io::Error) -> Self {
        Error::Io { path: path.into(), source }
    }
}
