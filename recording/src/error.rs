//! The one error type of the `recording` crate.

use std::path::PathBuf;

pub type Result<T, E = Error> = std::result::Result<T, E>;

#[derive(Debug, thiserror::Error)]
pub enum Error {
    #[error("cannot read {path}: {source}")]
    Io { path: PathBuf, source: std::io::Error },

    #[error("{path} is empty")]
    EmptyFile { path: PathBuf },

    #[error("not an MCAP file (first bytes {found:02x?}, expected the MCAP magic)")]
    NotMcap { found: Vec<u8> },

    #[error("MCAP: {0}")]
    Mcap(#[from] mcap::McapError),

    #[error("unsupported chunk compression {compression:?}")]
    UnknownCompression { compression: String },

    /// A CDR or protobuf buffer ended before a field could be read.
    #[error("{what}: needs {needed} bytes at offset {offset}, buffer has {len}")]
    Truncated { what: String, offset: usize, needed: usize, len: usize },

    /// A value in a message is impossible (a negative size, an absurd length, an unknown enum).
    #[error("{what}: invalid value {value}")]
    InvalidValue { what: String, value: String },

    #[error("PointCloud2 field {field:?} (offset {offset}, {size} bytes) overruns point_step {point_step}")]
    FieldOverrunsPoint { field: String, offset: u32, size: u32, point_step: u32 },

    #[error("point cloud layout: {width} x {height} points, more than the {max_points} this reader accepts")]
    TooManyPoints { width: u32, height: u32, max_points: u64 },

    #[error("point cloud layout: point_step {point_step} x width {width} bytes exceeds row_step {row_step}")]
    RowOverrunsRowStep { point_step: u32, width: u32, row_step: u32 },

    #[error("point cloud layout: no {field:?} field (fields: {available})")]
    MissingField { field: String, available: String },

    #[error("foxglove.PointCloud: point_stride 0 with {data_len} data bytes")]
    ZeroPointStride { data_len: usize },

    #[error("unsupported image encoding {encoding:?}")]
    UnsupportedEncoding { encoding: String },

    /// The bytes of a compressed image (JPEG, PNG) could not be decoded.
    #[error("cannot decode {format} image: {reason}")]
    ImageDecode { format: String, reason: String },

    #[error("no decoder for schema {schema:?} with message encoding {encoding:?}")]
    UnsupportedSchema { schema: String, encoding: String },

    #[error("ros2msg schema text of {schema:?}: {reason}")]
    BadSchemaText { schema: String, reason: String },

    #[error("topic {topic:?} not found in the recording")]
    MissingTopic { topic: String },

    #[error("{path} is truncated: only the first {readable_bytes} of {total_bytes} bytes hold whole records")]
    TruncatedFile { path: PathBuf, readable_bytes: u64, total_bytes: u64 },

    #[error(
        "chunk at byte {chunk_offset}: CRC mismatch (saved {saved:#010x}, calculated {calculated:#010x})"
    )]
    BadChunkCrc { chunk_offset: u64, saved: u32, calculated: u32 },

    #[error("{path} is not a readable rosbag2 bag folder: {reason}")]
    BadBag { path: PathBuf, reason: String },

    #[error("corrupt record at byte {offset}: {reason}")]
    CorruptRecord { offset: u64, reason: String },

    #[error("no transform {target}_from_{source_frame}: {reason}")]
    NoTransform { target: String, source_frame: String, reason: String },

    #[error("MCAP write: the writer was already finished")]
    WriterFinished,

    /// An image could not be encoded (JPEG, PNG) for writing.
    #[error("cannot encode {format} image: {reason}")]
    ImageEncode { format: String, reason: String },
}

impl Error {
    pub(crate) fn io(path: impl Into<PathBuf>, source: std::io::Error) -> Self {
        Error::Io { path: path.into(), source }
    }
}
