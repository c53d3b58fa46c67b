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

/// An attachment record: what it says of itself, and where its data lies.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct AttachmentInfo {
    pub name: String,
    pub media_type: String,
    pub log_time_ns: u64,
    pub create_time_ns: u64,
    pub data_len: u64,
    /// Which file of the recording holds it (0 for a single file).
    pub(super) part: u16,
    /// File offset of the record's opcode.
    pub(super) offset: u64,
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
    /// Which file of the recording holds it (0 for a single file).
    pub(super) part: u16,
    pub(super) location: Location,
}

/// Something wrong with the file that opening worked around.
#[derive(Clone, Debug, PartialEq, Eq, serde::Serialize)]
pub enum Damage {
    /// The file ends mid-record (or without its footer): only a prefix was read.
    Truncated { readable_bytes: u64, total_bytes: u64 },
    /// The summary section could not be used; the file was scanned linearly instead.
    BadSummary { reason: String },
    /// A chunk was skipped while opening (it failed its CRC, did not decompress or held broken records).
    SkippedChunk { offset: u64, reason: String },
    /// A chunk that failed its CRC or decompression when its messages were read (the summary path does not
    /// decompress chunks to open): its messages are listed but unreadable.
    BadChunk { offset: u64, reason: String },
    /// The file is the 8-byte magic and nothing else: no header, no records.
    NothingAfterMagic,
    /// Messages on a channel id that no channel record of the file defines (they are left out).
    UndefinedChannel { channel_id: u16, messages: u64 },
    /// A file that a bag's `metadata.yaml` lists is not there (the rest of the bag is read).
    MissingPart { file: String },
    /// A file of a bag could not be opened at all (the rest of the bag is read).
    UnreadablePart { file: String, reason: String },
    /// A bag folder without `metadata.yaml` (a recorder that did not finish writes none): its `.mcap`
    /// files were read in name order.
    NoBagMetadata { files: usize },
    /// Damage inside one file of a bag.
    InPart { file: String, damage: Box<Damage> },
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
            Damage::BadChunk { offset, reason } => {
                write!(f, "chunk at byte {offset} is unreadable ({reason}); its messages cannot be read")
            }
            Damage::NothingAfterMagic => write!(f, "the file holds nothing after its 8-byte MCAP magic"),
            Damage::MissingPart { file } => write!(f, "{file}: listed in metadata.yaml but missing; skipped"),
            Damage::UnreadablePart { file, reason } => write!(f, "{file}: unreadable ({reason}); skipped"),
            Damage::NoBagMetadata { files } => {
                write!(f, "no metadata.yaml: read the folder's {files} .mcap files in name order")
            }
            Damage::InPart { file, damage } => write!(f, "{file}: {damage}"),
            Damage::UndefinedChannel { channel_id, messages } => {
                write!(
                    f,
                    "{messages} messages on channel {channel_id}, which the file never defines, left out"
                )
            }
            Damage::CorruptRecord { offset, reason } => {
                write!(f, "stopped at corrupt record at byte {offset}: {reason}")
            }
        }
    }
}

/// How a file was indexed.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, serde::Serialize)]
pub enum IndexedBy {
    /// The summary's schemas, channels and chunk indexes, and the message indexes: no chunk was decompressed.
    #[serde(rename = "summary")]
    Summary,
    /// The summary for what it holds; the rest (chunks it does not index, chunks without message indexes,
    /// channels or schemas it does not repeat) read from the data section.
    #[serde(rename = "summary+scan")]
    SummaryAndScan,
    /// Record by record, every chunk decompressed: no summary, an unusable one, or asked for.
    #[default]
    #[serde(rename = "linear")]
    Linear,
}

impl IndexedBy {
    pub fn as_str(self) -> &'static str {
        match self {
            IndexedBy::Summary => "summary",
            IndexedBy::SummaryAndScan => "summary+scan",
            IndexedBy::Linear => "linear",
        }
    }
}

impl std::fmt::Display for IndexedBy {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.as_str())
    }
}

/// How the file was opened.
#[derive(Clone, Debug, Default, PartialEq, Eq, serde::Serialize)]
pub struct OpenReport {
    pub file_bytes: u64,
    pub indexed_by: IndexedBy,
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
