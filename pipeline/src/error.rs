//! The crate's one error type and its `Result` alias: what can go wrong running the perception system on a
//! recording. Owns error variants only; text is made where it is shown (the binary's anyhow, the viewer).

use std::path::PathBuf;

use humanoidpano::model::candle_core;

/// Everything that can go wrong in a pipeline run on bad input.
#[derive(Debug, thiserror::Error)]
pub enum Error {
    #[error(transparent)]
    Recording(#[from] recording::Error),
    #[error(transparent)]
    Perception(#[from] humanoidpano::Error),
    #[error(transparent)]
    Model(#[from] candle_core::Error),
    #[error("opening {path}")]
    Open { path: PathBuf, source: recording::Error },
    #[error("indexing {path}")]
    Index { path: PathBuf, source: recording::Error },
    #[error("transforms of {path}")]
    Transforms { path: PathBuf, source: recording::Error },
    #[error("{path} frame {index}")]
    Frame { path: PathBuf, index: usize, source: recording::Error },
    #[error("{path}: no panorama frames")]
    NoFrames { path: PathBuf },
    #[error("no frame with ground truth in {paths:?}")]
    NoGroundTruth { paths: Vec<PathBuf> },
    #[error("decoding the panorama")]
    DecodePanorama { source: recording::Error },
    #[error("panorama of frame {index}")]
    Panorama { index: usize, source: humanoidpano::Error },
    #[error("ground-truth grid")]
    GroundTruthGrid { source: humanoidpano::Error },
    #[error("no calibration frame: no frame has both a panorama and a LiDAR scan")]
    NoCalibFrames,
    #[error("the {lidar_frame} edge is on /tf (parent {parent}): only a /tf_static edge can be corrected")]
    EdgeNotStatic { lidar_frame: String, parent: String },
    #[error("topic {topic}: expected a TFMessage")]
    NotTfMessage { topic: String },
    #[error("camera time offset {seconds} s: must be finite and within +-10 s")]
    InvalidTimeOffset { seconds: f64 },
    #[error("frame {index}: {cause}")]
    AtFrame { index: usize, cause: Box<Error> },
    #[error("cancelled after {done} of {total} frames")]
    Cancelled { done: usize, total: usize },
    #[error("{what}: {value}")]
    InvalidOption { what: String, value: String },
    #[error("cannot read {format}: {message}")]
    Parse { format: &'static str, message: String },
}

pub type Result<T, E = Error> = std::result::Result<T, E>;
