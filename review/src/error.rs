//! The review's one error type: what stops a review as a whole (an input path that does not exist, an
//! output that cannot be written). A damaged recording is not an error: it is a reviewed run with its damage.

use std::path::PathBuf;

#[derive(Debug, thiserror::Error)]
pub enum Error {
    #[error("{path}: {source}")]
    Io { path: PathBuf, source: std::io::Error },
    #[error("{path}: no such file or folder")]
    NotFound { path: PathBuf },
    #[error("no recordings (.mcap files or rosbag2 bag folders) found under {}", display_paths(.paths))]
    NoRuns { paths: Vec<PathBuf> },
    #[error("{path}: {source}")]
    Json { path: PathBuf, source: serde_json::Error },
    #[error(
        "{path}: part of schema version {found}, this hpano writes {expected} (review again with --fresh)"
    )]
    PartVersion { path: PathBuf, found: u32, expected: u32 },
    #[error("{path}: {source}")]
    Parquet { path: PathBuf, source: parquet::errors::ParquetError },
    #[error("{path}: {what}")]
    BadTable { path: PathBuf, what: String },
    #[error("cancelled")]
    Cancelled,
}

fn display_paths(paths: &[PathBuf]) -> String {
    paths.iter().map(|p| p.display().to_string()).collect::<Vec<_>>().join(", ")
}

pub type Result<T, E = Error> = std::result::Result<T, E>;

impl Error {
    pub(crate) fn io(path: impl Into<PathBuf>) -> impl FnOnce(std::io::Error) -> Error {
        let path = path.into();
        move |source| Error::Io { path, source }
    }
}
