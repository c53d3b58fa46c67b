//! The MCAP container: open (memory-mapped), index (summary + message indexes, or a linear scan),
//! recover the readable prefix of damaged files, and read raw messages by time. Decoding is `msgs`'s job.
//!
//! Every offset and length read from the file is checked against the file before use, so a damaged
//! recording yields an [`Error`] or a recovered prefix (reported in [`OpenReport`]), never a panic.
//! The input file is only ever mapped read-only.

use std::{
    collections::BTreeMap,
    path::{Path, PathBuf},
    sync::{Arc, Mutex},
};

use mcap::records::{self, Record};

use crate::{Error, Result};

/// The 8 magic bytes at both ends of an MCAP file.
pub const MAGIC: &[u8; 8] = b"\x89MCAP0\r\n";

/// Record opcodes of the MCAP specification.
mod op {
    pub const HEADER: u8 = 0x01;
    pub const FOOTER: u8 = 0x02;
    pub const SCHEMA: u8 = 0x03;
    pub const CHANNEL: u8 = 0x04;
    pub const MESSAGE: u8 = 0x05;
    pub const CHUNK: u8 = 0x06;
    pub const MESSAGE_INDEX: u8 = 0x07;
    pub const ATTACHMENT: u8 = 0x09;
    pub const METADATA: u8 = 0x0C;
    pub const CHUNK_INDEX: u8 = 0x08;
    pub const STATISTICS: u8 = 0x0B;
    pub const DATA_END: u8 = 0x0F;
}

/// Opcode (1) + record length (8).
const RECORD_PREFIX: usize = 9;
/// channel_id u16, sequence u32, log_time u64, publish_time u64.
const MESSAGE_HEADER: usize = 22;
/// A chunk larger than this when decompressed is refused rather than allocated.
const MAX_CHUNK_BYTES: u64 = 1 << 30;
/// Decompressed chunks kept for re-reads (playback reads neighbouring messages of one chunk).
const CHUNK_CACHE_BYTES: usize = 256 << 20;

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
enum Location {
    /// Offset of the record (its opcode) inside decompressed chunk `chunk`.
    Chunk { chunk: u32, offset: u64 },
    /// Offset of the record in the file (messages outside chunks).
    File { offset: u64 },
}

/// One indexed message: its log time and where to find it.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct MessageRef {
    pub log_time_ns: u64,
    /// Index into [`Recording::channels`].
    pub channel: u32,
    location: Location,
}

#[derive(Clone, Debug)]
struct ChunkLoc {
    /// File offset of the chunk record's opcode.
    record_offset: u64,
    /// File range of the compressed records.
    data_start: u64,
    data_len: u64,
    compression: String,
    uncompressed_size: u64,
    uncompressed_crc: u32,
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

/// The bytes of a recording: a read-only map of the file, or an owned buffer.
enum Bytes {
    Mapped(memmap2::Mmap),
    Owned(Vec<u8>),
}

impl std::ops::Deref for Bytes {
    type Target = [u8];

    fn deref(&self) -> &[u8] {
        match self {
            Bytes::Mapped(map) => map,
            Bytes::Owned(vec) => vec,
        }
    }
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

#[derive(Default)]
struct ChunkCache {
    entries: Vec<(u32, Arc<Vec<u8>>)>,
    bytes: usize,
}

/// An opened, indexed MCAP recording. `Send + Sync`: reads may come from several threads.
pub struct Recording {
    path: Option<PathBuf>,
    bytes: Bytes,
    schemas: BTreeMap<u16, Arc<SchemaInfo>>,
    channels: Vec<ChannelInfo>,
    /// Per channel (parallel to `channels`), messages sorted by log time.
    index: Vec<Vec<MessageRef>>,
    chunks: Vec<ChunkLoc>,
    metadata: Vec<records::Metadata>,
    report: OpenReport,
    cache: Mutex<ChunkCache>,
}

impl std::fmt::Debug for Recording {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Recording")
            .field("path", &self.path)
            .field("channels", &self.channels.len())
            .field("report", &self.report)
            .finish_non_exhaustive()
    }
}

impl Recording {
    /// Opens and indexes a file (memory-mapped, read-only), recovering what it can of a damaged one.
    pub fn open(path: impl AsRef<Path>) -> Result<Self> {
        Self::open_with(path, OpenOptions::default())
    }

    pub fn open_with(path: impl AsRef<Path>, options: OpenOptions) -> Result<Self> {
        let path = path.as_ref();
        let file = std::fs::File::open(path).map_err(|err| Error::io(path, err))?;
        let len = file.metadata().map_err(|err| Error::io(path, err))?.len();
        if len == 0 {
            return Err(Error::EmptyFile { path: path.to_owned() });
        }
        // SAFETY: the map is read-only and private to this process. Another process truncating the file
        // while it is open would fault, as with every mmap-based reader; recordings are not edited in place.
        let map = unsafe { memmap2::Mmap::map(&file) }.map_err(|err| Error::io(path, err))?;
        Self::index(Some(path.to_owned()), Bytes::Mapped(map), options)
    }

    /// Indexes an in-memory recording (the browser build, tests, fuzzing).
    pub fn from_bytes(bytes: Vec<u8>, options: OpenOptions) -> Result<Self> {
        if bytes.is_empty() {
            return Err(Error::EmptyFile { path: PathBuf::from("<memory>") });
        }
        Self::index(None, Bytes::Owned(bytes), options)
    }

    fn index(path: Option<PathBuf>, bytes: Bytes, options: OpenOptions) -> Result<Self> {
        if bytes.len() < MAGIC.len() || &bytes[..MAGIC.len()] != MAGIC {
            return Err(Error::NotMcap { found: bytes[..bytes.len().min(8)].to_vec() });
        }
        let mut builder = IndexBuilder {
            path: path.clone().unwrap_or_else(|| PathBuf::from("<memory>")),
            bytes: &bytes,
            options,
            schemas: BTreeMap::new(),
            channels: BTreeMap::new(),
            messages: BTreeMap::new(),
            chunks: Vec::new(),
            metadata: Vec::new(),
            report: OpenReport { file_bytes: bytes.len() as u64, ..Default::default() },
        };
        let summary_used = if options.force_linear_scan { false } else { builder.try_summary()? };
        if !summary_used {
            builder.linear_scan()?;
        }
        let IndexBuilder { schemas, channels, mut messages, chunks, metadata, mut report, .. } = builder;
        report.used_summary = summary_used;
        report.chunk_count = chunks.len();

        let mut channel_list = Vec::with_capacity(channels.len());
        let mut index = Vec::with_capacity(channels.len());
        // Channels ordered by topic, then id, for stable listings.
        let mut ordered: Vec<_> = channels.into_values().collect();
        ordered.sort_by(|a, b| (&a.topic, a.id).cmp(&(&b.topic, b.id)));
        for (position, mut channel) in ordered.into_iter().enumerate() {
            // A channel may precede its schema (in a summary, or across chunks).
            if channel.schema.is_none() {
                channel.schema = schemas.get(&channel.schema_id).cloned();
            }
            let mut refs = messages.remove(&channel.id).unwrap_or_default();
            refs.sort_by_key(|message| message.log_time_ns);
            for message in &mut refs {
                message.channel = position as u32;
            }
            channel.message_count = refs.len() as u64;
            channel.first_log_time_ns = refs.first().map(|m| m.log_time_ns);
            channel.last_log_time_ns = refs.last().map(|m| m.log_time_ns);
            channel_list.push(channel);
            index.push(refs);
        }
        Ok(Self {
            path,
            bytes,
            schemas,
            channels: channel_list,
            index,
            chunks,
            metadata,
            report,
            cache: Mutex::new(ChunkCache::default()),
        })
    }

    pub fn path(&self) -> Option<&Path> {
        self.path.as_deref()
    }

    pub fn report(&self) -> &OpenReport {
        &self.report
    }

    pub fn channels(&self) -> &[ChannelInfo] {
        &self.channels
    }

    pub fn schemas(&self) -> impl Iterator<Item = &SchemaInfo> {
        self.schemas.values().map(|schema| schema.as_ref())
    }

    /// The channel of a topic (the first, if several channels share it).
    pub fn channel_by_topic(&self, topic: &str) -> Option<(u32, &ChannelInfo)> {
        self.channels.iter().enumerate().find(|(_, c)| c.topic == topic).map(|(i, c)| (i as u32, c))
    }

    /// The channel's messages, sorted by log time.
    pub fn messages(&self, channel: u32) -> &[MessageRef] {
        self.index.get(channel as usize).map_or(&[], Vec::as_slice)
    }

    /// The last message of `channel` logged at or before `time_ns` (binary search, O(log n)).
    pub fn message_at_or_before(&self, channel: u32, time_ns: u64) -> Option<&MessageRef> {
        let messages = self.messages(channel);
        let after = messages.partition_point(|m| m.log_time_ns <= time_ns);
        after.checked_sub(1).map(|i| &messages[i])
    }

    /// The message of `channel` whose log time is nearest `time_ns`.
    pub fn message_nearest(&self, channel: u32, time_ns: u64) -> Option<&MessageRef> {
        let messages = self.messages(channel);
        let after = messages.partition_point(|m| m.log_time_ns < time_ns);
        let candidates = [after.checked_sub(1), (after < messages.len()).then_some(after)];
        candidates.into_iter().flatten().map(|i| &messages[i]).min_by_key(|m| m.log_time_ns.abs_diff(time_ns))
    }

    /// Every message of every channel in log-time order (ties by channel order).
    pub fn all_messages(&self) -> Vec<MessageRef> {
        let mut all: Vec<MessageRef> = self.index.iter().flatten().copied().collect();
        all.sort_by_key(|message| (message.log_time_ns, message.channel));
        all
    }

    /// First and last log time over all channels.
    pub fn time_range_ns(&self) -> Option<(u64, u64)> {
        let first = self.channels.iter().filter_map(|c| c.first_log_time_ns).min()?;
        let last = self.channels.iter().filter_map(|c| c.last_log_time_ns).max()?;
        Some((first, last))
    }

    /// Metadata records, in file order.
    pub fn metadata(&self) -> &[records::Metadata] {
        &self.metadata
    }

    /// The metadata record named `name`.
    pub fn metadata_named(&self, name: &str) -> Option<&BTreeMap<String, String>> {
        self.metadata.iter().find(|m| m.name == name).map(|m| &m.metadata)
    }

    /// Reads one indexed message.
    pub fn read(&self, message: &MessageRef) -> Result<RawMessage<'_>> {
        let channel = self
            .channels
            .get(message.channel as usize)
            .ok_or_else(|| Error::CorruptRecord { offset: 0, reason: "unknown channel index".into() })?;
        let (header, payload) = match message.location {
            Location::File { offset } => {
                let body = record_body(&self.bytes, offset, op::MESSAGE)?;
                let header = parse_message_header(body, offset)?;
                (header, Payload::Borrowed(&body[MESSAGE_HEADER..]))
            }
            Location::Chunk { chunk, offset } => {
                let records = self.chunk_records(chunk)?;
                let body = record_body(&records, offset, op::MESSAGE)?;
                let header = parse_message_header(body, offset)?;
                let start = body.as_ptr() as usize - records.as_ptr() as usize + MESSAGE_HEADER;
                let end = start + body.len() - MESSAGE_HEADER;
                (header, Payload::Chunk { chunk: records, start, end })
            }
        };
        Ok(RawMessage {
            channel,
            sequence: header.sequence,
            log_time_ns: header.log_time,
            publish_time_ns: header.publish_time,
            data: payload,
        })
    }

    /// The decompressed records of chunk `chunk`, from the cache when it was read recently.
    fn chunk_records(&self, chunk: u32) -> Result<Arc<Vec<u8>>> {
        if let Ok(cache) = self.cache.lock()
            && let Some((_, records)) = cache.entries.iter().find(|(id, _)| *id == chunk)
        {
            return Ok(records.clone());
        }
        let loc = self
            .chunks
            .get(chunk as usize)
            .ok_or_else(|| Error::CorruptRecord { offset: 0, reason: format!("no chunk {chunk}") })?;
        let records = Arc::new(decompress_chunk(&self.bytes, loc)?);
        if let Ok(mut cache) = self.cache.lock() {
            cache.bytes += records.len();
            cache.entries.push((chunk, records.clone()));
            while cache.bytes > CHUNK_CACHE_BYTES && cache.entries.len() > 1 {
                let (_, evicted) = cache.entries.remove(0);
                cache.bytes -= evicted.len();
            }
        }
        Ok(records)
    }
}

/// The body of the record at `offset` in `buf`, checked to be of opcode `expected`.
fn record_body(buf: &[u8], offset: u64, expected: u8) -> Result<&[u8]> {
    let (opcode, body) = read_record(buf, offset)?
        .ok_or(Error::CorruptRecord { offset, reason: "record runs past the end of its buffer".into() })?;
    if opcode != expected {
        return Err(Error::CorruptRecord {
            offset,
            reason: format!("expected opcode {expected:#04x}, found {opcode:#04x}"),
        });
    }
    Ok(body)
}

/// The record at `offset`: `Ok(None)` when it does not fit in `buf` (truncation).
fn read_record(buf: &[u8], offset: u64) -> Result<Option<(u8, &[u8])>> {
    let Ok(start) = usize::try_from(offset) else { return Ok(None) };
    let Some(prefix) = buf.get(start..start.saturating_add(RECORD_PREFIX)) else { return Ok(None) };
    let opcode = prefix[0];
    let len = u64::from_le_bytes(prefix[1..9].try_into().expect("8 bytes"));
    let body_start = start + RECORD_PREFIX;
    let Some(body_end) = usize::try_from(len).ok().and_then(|len| body_start.checked_add(len)) else {
        return Ok(None);
    };
    Ok(buf.get(body_start..body_end).map(|body| (opcode, body)))
}

/// `mcap::parse_record` after checking that every length prefix of the record fits inside it: the parser
/// reserves a prefix's length before reading, so a corrupt length would otherwise allocate gigabytes.
/// Only the record types we parse are accepted.
fn parse_checked(opcode: u8, body: &[u8]) -> std::result::Result<Record<'_>, String> {
    struct Cursor<'b> {
        body: &'b [u8],
        at: usize,
    }
    impl Cursor<'_> {
        fn skip(&mut self, n: usize) -> std::result::Result<(), String> {
            match self.at.checked_add(n) {
                Some(end) if end <= self.body.len() => {
                    self.at = end;
                    Ok(())
                }
                _ => Err(format!("field at byte {} runs past the record", self.at)),
            }
        }
        fn prefixed(&mut self) -> std::result::Result<usize, String> {
            let start = self.at;
            self.skip(4)?;
            let len = u32::from_le_bytes(self.body[start..start + 4].try_into().expect("4 bytes")) as usize;
            self.skip(len)?;
            Ok(len)
        }
        fn string_map(&mut self) -> std::result::Result<(), String> {
            let start = self.at + 4;
            let len = self.prefixed()?;
            let mut inner = Cursor { body: &self.body[start..start + len], at: 0 };
            while inner.at < len {
                inner.prefixed()?;
                inner.prefixed()?;
            }
            Ok(())
        }
    }
    let mut c = Cursor { body, at: 0 };
    match opcode {
        op::HEADER => {
            c.prefixed()?;
            c.prefixed()?;
        }
        op::SCHEMA => {
            c.skip(2)?;
            c.prefixed()?;
            c.prefixed()?;
            c.prefixed()?;
        }
        op::CHANNEL => {
            c.skip(4)?;
            c.prefixed()?;
            c.prefixed()?;
            c.string_map()?;
        }
        op::METADATA => {
            c.prefixed()?;
            c.string_map()?;
        }
        op::CHUNK_INDEX => {
            c.skip(32)?;
            if !c.prefixed()?.is_multiple_of(10) {
                return Err("chunk index offsets map has a partial entry".into());
            }
            c.skip(8)?;
            c.prefixed()?;
            c.skip(16)?;
        }
        op::STATISTICS => {
            c.skip(42)?;
            if !c.prefixed()?.is_multiple_of(10) {
                return Err("statistics channel counts map has a partial entry".into());
            }
        }
        other => return Err(format!("record type {other:#04x} is not parsed here")),
    }
    mcap::parse_record(opcode, body).map_err(|err| err.to_string())
}

fn parse_message_header(body: &[u8], offset: u64) -> Result<records::MessageHeader> {
    if body.len() < MESSAGE_HEADER {
        return Err(Error::CorruptRecord {
            offset,
            reason: format!("message record of {} bytes is shorter than its header", body.len()),
        });
    }
    let u64_at = |at: usize| u64::from_le_bytes(body[at..at + 8].try_into().expect("8 bytes"));
    Ok(records::MessageHeader {
        channel_id: u16::from_le_bytes([body[0], body[1]]),
        sequence: u32::from_le_bytes(body[2..6].try_into().expect("4 bytes")),
        log_time: u64_at(6),
        publish_time: u64_at(14),
    })
}

/// Parses a chunk record body into its location (data range relative to the file).
fn parse_chunk(body: &[u8], record_offset: u64) -> Result<ChunkLoc> {
    let corrupt = |reason: &str| Error::CorruptRecord { offset: record_offset, reason: reason.into() };
    let fixed = body.get(..28).ok_or_else(|| corrupt("chunk header too short"))?;
    let uncompressed_size = u64::from_le_bytes(fixed[16..24].try_into().expect("8 bytes"));
    let uncompressed_crc = u32::from_le_bytes(fixed[24..28].try_into().expect("4 bytes"));
    let name_len = body.get(28..32).ok_or_else(|| corrupt("chunk header too short"))?;
    let name_len = u32::from_le_bytes(name_len.try_into().expect("4 bytes")) as usize;
    let name =
        body.get(32..32 + name_len).ok_or_else(|| corrupt("chunk compression name runs past record"))?;
    let compression =
        std::str::from_utf8(name).map_err(|_| corrupt("chunk compression name is not UTF-8"))?.to_owned();
    let after = 32 + name_len;
    let records_len = body.get(after..after + 8).ok_or_else(|| corrupt("chunk header too short"))?;
    let records_len = u64::from_le_bytes(records_len.try_into().expect("8 bytes"));
    let data_rel = (after + 8) as u64;
    if data_rel.checked_add(records_len).is_none_or(|end| end > body.len() as u64) {
        return Err(corrupt("chunk records run past the chunk record"));
    }
    Ok(ChunkLoc {
        record_offset,
        data_start: record_offset + RECORD_PREFIX as u64 + data_rel,
        data_len: records_len,
        compression,
        uncompressed_size,
        uncompressed_crc,
    })
}

/// Appends at most `limit` decompressed bytes of a `kind` ("zstd" or "lz4") stream to `out`: the C
/// libraries on native targets.
#[cfg(not(target_arch = "wasm32"))]
fn decompress(kind: &str, data: &[u8], limit: u64, out: &mut Vec<u8>) -> std::io::Result<()> {
    use std::io::Read as _;
    match kind {
        "zstd" => zstd::stream::read::Decoder::new(data)?.take(limit).read_to_end(out)?,
        _ => lz4::Decoder::new(data)?.take(limit).read_to_end(out)?,
    };
    Ok(())
}

/// The browser build has no C toolchain: the pure-Rust decoders.
#[cfg(target_arch = "wasm32")]
fn decompress(kind: &str, data: &[u8], limit: u64, out: &mut Vec<u8>) -> std::io::Result<()> {
    decompress_pure(kind, data, limit, out)
}

/// [`decompress`] with pure-Rust decoders (ruzstd, lz4_flex): what the browser build reads chunks with,
/// compiled everywhere so that native tests check it against the C libraries.
#[cfg_attr(not(any(test, target_arch = "wasm32")), allow(dead_code))]
pub(crate) fn decompress_pure(kind: &str, data: &[u8], limit: u64, out: &mut Vec<u8>) -> std::io::Result<()> {
    use std::io::Read as _;
    match kind {
        "zstd" => {
            let decoder = ruzstd::decoding::StreamingDecoder::new(data)
                .map_err(|err| std::io::Error::new(std::io::ErrorKind::InvalidData, err.to_string()))?;
            decoder.take(limit).read_to_end(out)?
        }
        _ => lz4_flex::frame::FrameDecoder::new(data).take(limit).read_to_end(out)?,
    };
    Ok(())
}

/// Decompresses a chunk's records and checks their CRC (when the writer stored one).
fn decompress_chunk(file: &[u8], loc: &ChunkLoc) -> Result<Vec<u8>> {
    let corrupt = |reason: String| Error::CorruptRecord { offset: loc.record_offset, reason };
    let start = usize::try_from(loc.data_start).map_err(|_| corrupt("offset overflow".into()))?;
    let len = usize::try_from(loc.data_len).map_err(|_| corrupt("length overflow".into()))?;
    let data = file.get(start..start.saturating_add(len)).ok_or_else(|| corrupt("chunk past end".into()))?;
    if loc.uncompressed_size > MAX_CHUNK_BYTES {
        return Err(corrupt(format!("chunk claims {} uncompressed bytes", loc.uncompressed_size)));
    }
    let size = loc.uncompressed_size as usize;
    // Grow the output as data really decompresses: a corrupt header must not reserve gigabytes up front.
    let mut out = Vec::with_capacity(match loc.compression.as_str() {
        "" => 0,
        _ => size.min(data.len().saturating_mul(16).saturating_add(1 << 16)),
    });
    let records = match loc.compression.as_str() {
        "" => data.to_vec(),
        kind @ ("zstd" | "lz4") => {
            decompress(kind, data, size as u64 + 1, &mut out)
                .map_err(|err| corrupt(format!("{kind}: {err}")))?;
            out
        }
        other => return Err(Error::UnknownCompression { compression: other.to_owned() }),
    };
    if records.len() != size {
        return Err(corrupt(format!("chunk decompressed to {} bytes, header says {size}", records.len())));
    }
    if loc.uncompressed_crc != 0 {
        let calculated = crc32fast::hash(&records);
        if calculated != loc.uncompressed_crc {
            return Err(Error::BadChunkCrc {
                chunk_offset: loc.record_offset,
                saved: loc.uncompressed_crc,
                calculated,
            });
        }
    }
    Ok(records)
}

struct IndexBuilder<'b> {
    path: PathBuf,
    bytes: &'b [u8],
    options: OpenOptions,
    schemas: BTreeMap<u16, Arc<SchemaInfo>>,
    channels: BTreeMap<u16, ChannelInfo>,
    messages: BTreeMap<u16, Vec<MessageRef>>,
    chunks: Vec<ChunkLoc>,
    metadata: Vec<records::Metadata>,
    report: OpenReport,
}

impl IndexBuilder<'_> {
    fn damage(&mut self, damage: Damage) -> Result<()> {
        if self.options.strict {
            return Err(match damage {
                Damage::Truncated { readable_bytes, total_bytes } => {
                    Error::TruncatedFile { path: self.path.clone(), readable_bytes, total_bytes }
                }
                Damage::BadSummary { reason } | Damage::SkippedChunk { reason, .. } => {
                    Error::CorruptRecord { offset: 0, reason }
                }
                Damage::CorruptRecord { offset, reason } => Error::CorruptRecord { offset, reason },
            });
        }
        self.report.damage.push(damage);
        Ok(())
    }

    fn add_schema(&mut self, header: records::SchemaHeader, data: &[u8]) {
        let schema =
            SchemaInfo { id: header.id, name: header.name, encoding: header.encoding, data: data.into() };
        self.schemas.insert(schema.id, Arc::new(schema));
    }

    fn add_channel(&mut self, channel: records::Channel) {
        let schema = self.schemas.get(&channel.schema_id).cloned();
        self.channels.entry(channel.id).or_insert(ChannelInfo {
            id: channel.id,
            topic: channel.topic,
            message_encoding: channel.message_encoding,
            metadata: channel.metadata,
            schema_id: channel.schema_id,
            schema,
            message_count: 0,
            first_log_time_ns: None,
            last_log_time_ns: None,
        });
    }

    fn add_message(&mut self, channel_id: u16, log_time_ns: u64, location: Location) {
        self.messages.entry(channel_id).or_default().push(MessageRef { log_time_ns, channel: 0, location });
    }

    /// Uses the footer's summary section: schemas, channels, chunk indexes and each chunk's message
    /// indexes. `Ok(false)` when there is no usable summary (then the caller scans linearly).
    fn try_summary(&mut self) -> Result<bool> {
        let bytes = self.bytes;
        const FOOTER_RECORD: usize = RECORD_PREFIX + 20;
        let total = bytes.len();
        if total < MAGIC.len() * 2 + FOOTER_RECORD || &bytes[total - MAGIC.len()..] != MAGIC {
            return Ok(false); // No end magic: truncated or still being written. The linear scan says so.
        }
        let footer_at = (total - MAGIC.len() - FOOTER_RECORD) as u64;
        let footer = match read_record(bytes, footer_at)? {
            Some((op::FOOTER, body)) if body.len() == 20 => body,
            _ => {
                self.damage(Damage::BadSummary { reason: "no footer record before the end magic".into() })?;
                return Ok(false);
            }
        };
        let summary_start = u64::from_le_bytes(footer[0..8].try_into().expect("8 bytes"));
        if summary_start == 0 {
            return Ok(false); // A valid file without a summary.
        }
        if summary_start < MAGIC.len() as u64 || summary_start > footer_at {
            self.damage(Damage::BadSummary {
                reason: format!("summary offset {summary_start} out of range"),
            })?;
            return Ok(false);
        }
        let mut chunk_indexes = Vec::new();
        let mut offset = summary_start;
        while offset < footer_at {
            let Some((opcode, body)) = read_record(bytes, offset)? else {
                self.damage(Damage::BadSummary { reason: format!("summary record at {offset} overruns") })?;
                return Ok(false);
            };
            // Metadata, attachment indexes and summary offsets are not needed to index the file.
            if !matches!(opcode, op::SCHEMA | op::CHANNEL | op::CHUNK_INDEX | op::STATISTICS) {
                offset += (RECORD_PREFIX + body.len()) as u64;
                continue;
            }
            let record = match parse_checked(opcode, body) {
                Ok(record) => record,
                Err(err) => {
                    self.damage(Damage::BadSummary { reason: format!("record at {offset}: {err}") })?;
                    return Ok(false);
                }
            };
            match record {
                Record::Schema { header, data } => self.add_schema(header, &data),
                Record::Channel(channel) => self.add_channel(channel),
                Record::ChunkIndex(index) => chunk_indexes.push(index),
                Record::Statistics(stats) => self.report.attachment_count = stats.attachment_count as usize,
                _ => {}
            }
            offset += (RECORD_PREFIX + body.len()) as u64;
        }
        if chunk_indexes.is_empty() && self.has_data_records(summary_start) {
            return Ok(false); // Unchunked messages: only a scan finds them.
        }
        self.read_header_and_metadata(summary_start)?;
        for index in chunk_indexes {
            if let Err(reason) = self.index_chunk(&index) {
                self.damage(Damage::SkippedChunk { offset: index.chunk_start_offset, reason })?;
            }
        }
        Ok(true)
    }

    /// Whether the data section holds anything but the header, metadata and chunk-level records.
    fn has_data_records(&self, data_end: u64) -> bool {
        let mut offset = MAGIC.len() as u64;
        while offset < data_end {
            match read_record(self.bytes, offset) {
                Ok(Some((opcode, body))) => {
                    if opcode == op::MESSAGE {
                        return true;
                    }
                    if opcode == op::CHUNK || opcode == op::DATA_END {
                        return false;
                    }
                    offset += (RECORD_PREFIX + body.len()) as u64;
                }
                _ => return false,
            }
        }
        false
    }

    /// Header and metadata records of the data section (metadata lives there, not in the summary).
    fn read_header_and_metadata(&mut self, data_end: u64) -> Result<()> {
        let mut offset = MAGIC.len() as u64;
        while offset < data_end {
            let Some((opcode, body)) = read_record(self.bytes, offset)? else { break };
            match opcode {
                op::HEADER | op::METADATA => match parse_checked(opcode, body) {
                    Ok(Record::Header(header)) => {
                        self.report.profile = header.profile;
                        self.report.library = header.library;
                    }
                    Ok(Record::Metadata(metadata)) => self.metadata.push(metadata),
                    Ok(_) => {}
                    Err(err) => self.damage(Damage::CorruptRecord { offset, reason: err.to_string() })?,
                },
                op::ATTACHMENT => {}
                op::DATA_END => break,
                _ => {}
            }
            offset += (RECORD_PREFIX + body.len()) as u64;
        }
        Ok(())
    }

    /// Adds a chunk's messages from its message indexes (or by decompressing it when it has none).
    fn index_chunk(&mut self, index: &records::ChunkIndex) -> std::result::Result<(), String> {
        let bytes = self.bytes;
        let body = record_body(bytes, index.chunk_start_offset, op::CHUNK).map_err(|e| e.to_string())?;
        let loc = parse_chunk(body, index.chunk_start_offset).map_err(|e| e.to_string())?;
        let chunk = self.chunks.len() as u32;
        if index.message_index_offsets.is_empty() {
            let records = decompress_chunk(bytes, &loc).map_err(|e| e.to_string())?;
            let found = self.scan_chunk_records(chunk, &records).map_err(|e| e.to_string())?;
            self.chunks.push(loc);
            for (channel_id, log_time, location) in found {
                self.add_message(channel_id, log_time, location);
            }
            return Ok(());
        }
        let mut found = Vec::new();
        for (&channel_id, &offset) in &index.message_index_offsets {
            let body = record_body(bytes, offset, op::MESSAGE_INDEX).map_err(|e| e.to_string())?;
            if body.len() < 6 || u16::from_le_bytes([body[0], body[1]]) != channel_id {
                return Err(format!("message index at {offset} does not match channel {channel_id}"));
            }
            let len = u32::from_le_bytes(body[2..6].try_into().expect("4 bytes")) as usize;
            let entries =
                body.get(6..6 + len).ok_or_else(|| format!("message index at {offset} overruns"))?;
            if !len.is_multiple_of(16) {
                return Err(format!("message index at {offset} has a partial entry"));
            }
            for entry in entries.chunks_exact(16) {
                let log_time = u64::from_le_bytes(entry[0..8].try_into().expect("8 bytes"));
                let offset = u64::from_le_bytes(entry[8..16].try_into().expect("8 bytes"));
                if offset >= loc.uncompressed_size {
                    return Err(format!("message index entry points past the chunk ({offset})"));
                }
                found.push((channel_id, log_time, offset));
            }
        }
        self.chunks.push(loc);
        for (channel_id, log_time, offset) in found {
            self.add_message(channel_id, log_time, Location::Chunk { chunk, offset });
        }
        Ok(())
    }

    /// The messages inside a decompressed chunk (schemas and channels defined there are added).
    fn scan_chunk_records(&mut self, chunk: u32, records: &[u8]) -> Result<Vec<(u16, u64, Location)>> {
        let mut found = Vec::new();
        let mut offset = 0u64;
        while (offset as usize) < records.len() {
            let Some((opcode, body)) = read_record(records, offset)? else {
                return Err(Error::CorruptRecord { offset, reason: "record overruns its chunk".into() });
            };
            match opcode {
                op::MESSAGE => {
                    let header = parse_message_header(body, offset)?;
                    found.push((header.channel_id, header.log_time, Location::Chunk { chunk, offset }));
                }
                op::SCHEMA | op::CHANNEL => self.add_definition(opcode, body, offset)?,
                _ => {}
            }
            offset += (RECORD_PREFIX + body.len()) as u64;
        }
        Ok(found)
    }

    fn add_definition(&mut self, opcode: u8, body: &[u8], offset: u64) -> Result<()> {
        match parse_checked(opcode, body) {
            Ok(Record::Schema { header, data }) => self.add_schema(header, &data),
            Ok(Record::Channel(channel)) => self.add_channel(channel),
            Ok(_) => {}
            Err(err) => return Err(Error::CorruptRecord { offset, reason: err.to_string() }),
        }
        Ok(())
    }

    /// Reads the data section record by record, up to the first damage.
    fn linear_scan(&mut self) -> Result<()> {
        let bytes = self.bytes;
        let total = bytes.len() as u64;
        let mut offset = MAGIC.len() as u64;
        let mut clean_end = false;
        while offset < total {
            if total - offset == MAGIC.len() as u64 && &bytes[offset as usize..] == MAGIC {
                clean_end = true;
                break;
            }
            let Some((opcode, body)) = read_record(bytes, offset)? else { break };
            let next = offset + (RECORD_PREFIX + body.len()) as u64;
            let step = match opcode {
                op::HEADER | op::METADATA | op::SCHEMA | op::CHANNEL => match parse_checked(opcode, body) {
                    Ok(Record::Header(header)) => {
                        self.report.profile = header.profile;
                        self.report.library = header.library;
                        Ok(())
                    }
                    Ok(Record::Metadata(metadata)) => {
                        self.metadata.push(metadata);
                        Ok(())
                    }
                    Ok(Record::Schema { header, data }) => {
                        self.add_schema(header, &data);
                        Ok(())
                    }
                    Ok(Record::Channel(channel)) => {
                        self.add_channel(channel);
                        Ok(())
                    }
                    Ok(_) => Ok(()),
                    Err(err) => Err(err.to_string()),
                },
                op::MESSAGE => parse_message_header(body, offset)
                    .map(|header| {
                        self.add_message(header.channel_id, header.log_time, Location::File { offset })
                    })
                    .map_err(|e| e.to_string()),
                op::CHUNK => {
                    match parse_chunk(body, offset) {
                        Ok(loc) => match decompress_chunk(bytes, &loc) {
                            Ok(records) => {
                                let chunk = self.chunks.len() as u32;
                                // A chunk whose inner records are damaged is dropped whole.
                                match self.scan_chunk_records(chunk, &records) {
                                    Ok(found) => {
                                        self.chunks.push(loc);
                                        for (channel_id, log_time, location) in found {
                                            self.add_message(channel_id, log_time, location);
                                        }
                                    }
                                    Err(err) => {
                                        self.damage(Damage::SkippedChunk { offset, reason: err.to_string() })?
                                    }
                                }
                            }
                            Err(err) => {
                                self.damage(Damage::SkippedChunk { offset, reason: err.to_string() })?
                            }
                        },
                        Err(err) => self.damage(Damage::SkippedChunk { offset, reason: err.to_string() })?,
                    }
                    Ok(())
                }
                op::ATTACHMENT => {
                    self.report.attachment_count += 1;
                    Ok(())
                }
                op::FOOTER => {
                    clean_end = bytes.get(next as usize..) == Some(&MAGIC[..]);
                    Ok(())
                }
                // Indexes, statistics, data end, summary offsets and unknown opcodes need no action.
                _ => Ok(()),
            };
            if let Err(reason) = step {
                self.damage(Damage::CorruptRecord { offset, reason })?;
                self.report_truncation(offset)?;
                return Ok(());
            }
            offset = next;
            if opcode == op::FOOTER {
                break;
            }
        }
        if !clean_end {
            self.report_truncation(offset)?;
        }
        Ok(())
    }

    fn report_truncation(&mut self, readable: u64) -> Result<()> {
        self.damage(Damage::Truncated { readable_bytes: readable, total_bytes: self.bytes.len() as u64 })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// `data` compressed by the C zstd and lz4 libraries, as native writers store chunks.
    fn compressed_by_c(data: &[u8]) -> (Vec<u8>, Vec<u8>) {
        let zstd_bytes = zstd::encode_all(data, 3).unwrap();
        let mut lz4_bytes = Vec::new();
        let mut encoder = lz4::EncoderBuilder::new().build(&mut lz4_bytes).unwrap();
        std::io::Write::write_all(&mut encoder, data).unwrap();
        encoder.finish().1.unwrap();
        (zstd_bytes, lz4_bytes)
    }

    /// The browser's pure-Rust decoders read what the C libraries write, byte for byte, stop at the limit,
    /// and refuse garbage with an error.
    #[test]
    fn pure_rust_decoders_match_the_c_ones() {
        let data: Vec<u8> =
            (0..200_000u32).map(|k| (k.wrapping_mul(2_654_435_761) >> 13) as u8 % 7).collect();
        let (zstd_bytes, lz4_bytes) = compressed_by_c(&data);
        for (kind, bytes) in [("zstd", &zstd_bytes), ("lz4", &lz4_bytes)] {
            let (mut c, mut pure) = (Vec::new(), Vec::new());
            decompress(kind, bytes, u64::MAX, &mut c).unwrap();
            decompress_pure(kind, bytes, u64::MAX, &mut pure).unwrap();
            assert_eq!(c, data, "{kind}");
            assert_eq!(pure, data, "{kind}");
            let mut short = Vec::new();
            decompress_pure(kind, bytes, 1000, &mut short).unwrap();
            assert_eq!(short, data[..1000], "{kind}");
            let mut junk = Vec::new();
            assert!(
                decompress_pure(kind, b"definitely not compressed", u64::MAX, &mut junk).is_err(),
                "{kind}"
            );
        }
    }

    /// The browser's decoders on damaged streams (bits flipped, cut short): an error or at most `limit`
    /// bytes, never a panic or an unbounded output.
    #[test]
    fn pure_rust_decoders_survive_damaged_streams() {
        let data: Vec<u8> =
            (0..50_000u32).map(|k| (k.wrapping_mul(2_654_435_761) >> 11) as u8 % 13).collect();
        let (zstd_bytes, lz4_bytes) = compressed_by_c(&data);
        let mut state = 0x9e37_79b9_7f4a_7c15u64;
        let mut next = move || {
            state = state.wrapping_mul(6_364_136_223_846_793_005).wrapping_add(1_442_695_040_888_963_407);
            (state >> 33) as usize
        };
        let limit = data.len() as u64 + 1;
        for (kind, bytes) in [("zstd", &zstd_bytes), ("lz4", &lz4_bytes)] {
            let mut errors = 0;
            for round in 0..400 {
                let mut damaged = bytes.clone();
                if round % 2 == 0 {
                    for _ in 0..1 + next() % 4 {
                        let at = next() % damaged.len();
                        damaged[at] ^= 1 << (next() % 8);
                    }
                } else {
                    damaged.truncate(next() % bytes.len());
                }
                let mut out = Vec::new();
                errors += decompress_pure(kind, &damaged, limit, &mut out).is_err() as usize;
                assert!(out.len() as u64 <= limit, "{kind} round {round}: {} bytes", out.len());
            }
            // Most damage is noticed (the rest flips literal bytes, or cuts a trailing checksum).
            assert!(errors > 200, "{kind}: only {errors} of 400 damaged streams were refused");
        }
    }

    #[test]
    fn rejects_non_mcap_and_empty() {
        assert!(matches!(
            Recording::from_bytes(b"hello world".to_vec(), OpenOptions::default()),
            Err(Error::NotMcap { .. })
        ));
        assert!(matches!(
            Recording::from_bytes(Vec::new(), OpenOptions::default()),
            Err(Error::EmptyFile { .. })
        ));
        assert!(matches!(
            Recording::from_bytes(MAGIC[..4].to_vec(), OpenOptions::default()),
            Err(Error::NotMcap { .. })
        ));
    }

    #[test]
    fn read_record_never_overruns() {
        let mut buf = vec![op::MESSAGE];
        buf.extend_from_slice(&u64::MAX.to_le_bytes());
        assert_eq!(read_record(&buf, 0).unwrap(), None);
        assert_eq!(read_record(&buf, 5).unwrap(), None);
        assert_eq!(read_record(&buf, u64::MAX).unwrap(), None);
    }
}
