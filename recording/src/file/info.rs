//! What an opened recording describes: options, schemas, channels, message references, damage reports
//! and raw messages. Plain data only: must not read or parse the file (that is `records` and `summary`).

use std::{collections::BTreeMap, sync::Arc};

/// How strictly to treat damage while opening.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct OpenOptions {
    /// Fail on the first damage instead of recovering what can be read.
    pub strict: bool,
    /// Ignore the summary section and scan the whole file (slower; also checks every chunk's CRC).
    pub force_linear_scan: bool,
}

/// A schema record.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct SchemaInfo {
    pub id: u16,
    pub name: String,
    pub encoding: String,
    pub data: Arc<[u8]>,
}

/// A channel, with statistics from the index.
#[derive(Clone, Debug, PartialEq)]
pub struct ChannelInfo {
    pub id: u16,
    pub topic: String,
    pub message_encoding: String,
    pub metadata: BTreeMap<String, String>,
    pub schema_id: u16,
    /// `None` for schema id 0 (schemaless channels) or a schema the file never defines.
    pub schema: Option<Arc<SchemaInfo>>,
    pub message_count: u64,
    pub first_log_time_ns: Option<u64>,
    pub last_log_time_ns: Option<u64>,
}

impl ChannelInfo {
    pub fn schema_name(&self) -> &str {
        self.schema.as_ref().map_or("", |schema| schema.name.as_str())
    }

    pub fn schema_encoding(&self) -> &str {
        self.schema.as_ref().map_or("", |schema| schema.encoding.as_str())
    }

    /// Mean message rate in Hz over the channel's span, `None` with fewer than two messages.
    pub fn mean_rate_hz(&self) -> Option<f64> {
        let (first, last) = (self.first_log_time_ns?, self.last_log_time_ns?);
        (self.message_count >= 2 && last > first)
            .then(|| (self.message_count - 1) as f64 / ((last - first) as f64 * 1e-9))
    }
}

/// Where a message's record lives.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(super) enum Location {
    /// Offset of the record (its opcode) inside decompressed chunk `chunk`.
    Chunk { chunk: u32, offset: u64 },
    /// Offset of the record in the file (messages outside chunks).
    File { offset: u64 },
}

/// One indexed message: its log time and where to find it.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct MessageRef {
    pub log_time_ns: u64,
    /// Index into [`Recording::channels`](super::Recording::channels).
    pub channel: u32,
    pub(super) location: Location,
}

/// Something wrong with the file that opening worked around.
#[derive(Clone, Debug, PartialEq, Eq, serde::Serialize)]
pub enum Damage {
    /// The file ends mid-record (or without its footer): only a prefix was read.
    Truncated { readable_bytes: u64, total_bytes: u64 },
    /// The summary section could not be used; the file was scanned linearly instead.
    BadSummary { reason: String },
    /// A chunk was skipped.
    SkippedChunk { offset: u64, reason: String },
    /// Scanning stopped at a record that could not be parsed.
    CorruptRecord { offset: u64, reason: String },
}

impl std::fmt::Display for Damage {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Damage::Truncated { readable_bytes, total_bytes } => write!(
                f,
                "truncated: recovered the first {readable_bytes} of {total_bytes} bytes ({:.1} %)",
                100.0 * *readable_bytes as f64 / (*total_bytes).max(1) as f64
            ),
            Damage::BadSummary { reason } => write!(f, "summary unusable ({reason}); scanned linearly"),
            Damage::SkippedChunk { offset, reason } => write!(f, "skipped chunk at byte {offset}: {reason}"),
            Damage::CorruptRecord { offset, reason } => {
                write!(f, "stopped at corrupt record at byte {offset}: {reason}")
            }
        }
    }
}

/// How the file was opened.
#[derive(Clone, Debug, Default, PartialEq, Eq, serde::Serialize)]
pub struct OpenReport {
    pub file_bytes: u64,
    /// The summary's chunk and message indexes were used (no chunk was decompressed to open).
    pub used_summary: bool,
    pub profile: String,
    pub library: String,
    pub chunk_count: usize,
    pub attachment_count: usize,
    pub damage: Vec<Damage>,
}

/// A message's payload: borrowed from the file, or a range of a shared decompressed chunk.
#[derive(Clone, Debug)]
pub enum Payload<'a> {
    Borrowed(&'a [u8]),
    Chunk { chunk: Arc<Vec<u8>>, start: usize, end: usize },
}

impl std::ops::Deref for Payload<'_> {
    type Target = [u8];

    fn deref(&self) -> &[u8] {
        match self {
            Payload::Borrowed(slice) => slice,
            Payload::Chunk { chunk, start, end } => &chunk[*start..*end],
        }
    }
}

/// A raw message read from the file.
#[derive(Clone, Debug)]
pub struct RawMessage<'a> {
    pub channel: &'a ChannelInfo,
    pub sequence: u32,
    pub log_time_ns: u64,
    pub publish_time_ns: u64,
    pub data: Payload<'a>,
}
