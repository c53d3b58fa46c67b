//! The MCAP container: open (mapped read-only), index, recover the readable prefix of damaged files, read
//! raw messages by time. Every offset is checked: damage is an [`Error`] or an [`OpenReport`], never a panic.

mod bag;
mod compression;
mod index;
mod info;
mod records;
mod recovery;
mod summary;

use std::{
    collections::BTreeMap,
    path::{Path, PathBuf},
    sync::{Arc, Mutex},
};

pub use bag::{BagInfo, PartReport, PartStatus};
pub use info::{
    AttachmentInfo, ChannelInfo, Damage, IndexedBy, MessageRef, OpenOptions, OpenReport, Payload, RawMessage,
    SchemaInfo,
};
/// The 8 magic bytes at both ends of an MCAP file (the `mcap` crate's).
pub use mcap::MAGIC;
/// The MCAP record opcodes (the `mcap` crate's).
pub use mcap::records::op;
use mcap::records::{self as mcap_records};

use self::{
    compression::decompress_chunk,
    index::IndexBuilder,
    info::Location,
    records::{ChunkLoc, MESSAGE_HEADER, parse_attachment, parse_message_header, record_body},
};
use crate::{Error, Result};

/// Decompressed chunks kept for re-reads (playback reads neighbouring messages of one chunk).
const CHUNK_CACHE_BYTES: usize = 256 << 20;

/// The bytes of a recording: a read-only map of the file, or an owned buffer.
enum Bytes {
    Mapped(memmap2::Mmap),
    Owned(Vec<u8>),
}

impl Bytes {
    /// Asks the kernel to start reading `start..end` of a mapped file now (`madvise(WILLNEED)`), so that
    /// many small reads scattered over a cold file (the message indexes after every chunk) are fetched
    /// in parallel rather than one page fault at a time. A no-op for owned buffers.
    fn prefetch(&self, start: u64, end: u64) {
        #[cfg(unix)]
        if let Bytes::Mapped(map) = self {
            let (Ok(start), Ok(end)) = (usize::try_from(start), usize::try_from(end)) else { return };
            let end = end.min(map.len());
            if end > start {
                let _ = map.advise_range(memmap2::Advice::WillNeed, start, end - start);
            }
        }
        #[cfg(not(unix))]
        let _ = (start, end);
    }

    /// Tells the kernel that the mapped pages of `start..end` are not needed any more, so that reading a
    /// large file through once (a linear scan, a chunk decompressed into the cache) does not keep it all
    /// resident: memory stays bounded by what is in use, not by the file size. The pages stay in the page
    /// cache; a later read of the range faults them in again with the same bytes (the map is private and
    /// read-only). A no-op for owned buffers and where `madvise` is missing.
    fn release(&self, start: u64, end: u64) {
        #[cfg(unix)]
        if let Bytes::Mapped(map) = self {
            let (Ok(start), Ok(end)) = (usize::try_from(start), usize::try_from(end)) else { return };
            let end = end.min(map.len());
            if end > start {
                // SAFETY: DONTNEED on a private, read-only file mapping drops clean pages only; the next
                // access reads the same file bytes back, so borrowed slices keep their contents.
                let _ = unsafe {
                    map.unchecked_advise_range(memmap2::UncheckedAdvice::DontNeed, start, end - start)
                };
            }
        }
        #[cfg(not(unix))]
        let _ = (start, end);
    }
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

/// One file of a recording: the only one, or a part of a rosbag2 bag folder.
struct Part {
    path: Option<PathBuf>,
    bytes: Bytes,
    chunks: Vec<ChunkLoc>,
}

#[derive(Default)]
struct ChunkCache {
    /// (part, chunk) and the chunk's decompressed records, oldest first.
    entries: Vec<((u16, u32), Arc<Vec<u8>>)>,
    bytes: usize,
}

/// What indexing one file found, before the files of a bag are merged into one timeline.
struct PartIndex {
    part: Part,
    schemas: BTreeMap<u16, Arc<SchemaInfo>>,
    channels: BTreeMap<u16, ChannelInfo>,
    messages: BTreeMap<u16, Vec<MessageRef>>,
    metadata: Vec<mcap_records::Metadata>,
    attachments: Vec<AttachmentInfo>,
    report: OpenReport,
}

/// An opened, indexed MCAP recording (one file, or the files of a rosbag2 bag folder as one timeline).
/// `Send + Sync`: reads may come from several threads.
pub struct Recording {
    /// The file, or the bag folder.
    path: Option<PathBuf>,
    parts: Vec<Part>,
    schemas: Vec<Arc<SchemaInfo>>,
    channels: Vec<ChannelInfo>,
    /// Per channel (parallel to `channels`), messages sorted by log time.
    index: Vec<Vec<MessageRef>>,
    metadata: Vec<mcap_records::Metadata>,
    attachments: Vec<AttachmentInfo>,
    bag: Option<BagInfo>,
    report: OpenReport,
    cache: Mutex<ChunkCache>,
    /// Chunks found damaged while their messages were read (the summary path opens without decompressing).
    late_damage: Mutex<Vec<Damage>>,
}

impl std::fmt::Debug for Recording {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Recording")
            .field("path", &self.path)
            .field("parts", &self.parts.len())
            .field("channels", &self.channels.len())
            .field("report", &self.report)
            .finish_non_exhaustive()
    }
}

/// Metadata record with what the camera's data sheet says (ours; `conventions.md` names none). Not truth:
/// calibration reads it.
pub const CAMERA_METADATA: &str = "hpano.camera";
/// Key of the rolling-shutter readout in [`CAMERA_METADATA`], milliseconds, top row to bottom row.
pub const READOUT_MS_KEY: &str = "rolling_shutter_readout_ms";
/// Key of the distance between the front and the back lens centre in [`CAMERA_METADATA`], metres, along
/// the camera's x axis (a dual-fisheye camera; 0 or absent: one centre of projection).
pub const LENS_SEPARATION_M_KEY: &str = "lens_separation_m";
/// Key of the radius the two lens images were stitched at in [`CAMERA_METADATA`], metres.
pub const STITCH_RADIUS_M_KEY: &str = "stitch_radius_m";

impl Recording {
    /// Opens and indexes a file (memory-mapped, read-only) or a rosbag2 bag folder (`metadata.yaml` and its
    /// MCAP files, as one timeline), recovering what it can of damaged ones.
    pub fn open(path: impl AsRef<Path>) -> Result<Self> {
        Self::open_with(path, OpenOptions::default())
    }

    pub fn open_with(path: impl AsRef<Path>, options: OpenOptions) -> Result<Self> {
        let path = path.as_ref();
        if path.is_dir() {
            return bag::open_bag(path, options);
        }
        let index = index_file(path, options, 0)?;
        Ok(Self::assemble(Some(path.to_owned()), vec![index], None))
    }

    /// Indexes an in-memory recording (the browser build, tests, fuzzing).
    pub fn from_bytes(bytes: Vec<u8>, options: OpenOptions) -> Result<Self> {
        if bytes.is_empty() {
            return Err(Error::EmptyFile { path: PathBuf::from("<memory>") });
        }
        let index = index_part(None, Bytes::Owned(bytes), options, 0)?;
        Ok(Self::assemble(None, vec![index], None))
    }

    /// Merges indexed files into one recording. Channels of several files are one channel when topic,
    /// message encoding and schema agree (rosbag2 defines them again in each file, with ids of its own).
    fn assemble(path: Option<PathBuf>, parts: Vec<PartIndex>, mut bag: Option<BagInfo>) -> Self {
        let single = parts.len() == 1 && bag.is_none();
        let mut schemas: Vec<Arc<SchemaInfo>> = Vec::new();
        let mut channels: Vec<ChannelInfo> = Vec::new();
        let mut refs: Vec<Vec<MessageRef>> = Vec::new();
        let mut keys = BTreeMap::new();
        let (mut metadata, mut attachments) = (Vec::new(), Vec::new());
        let mut report = OpenReport::default();
        let mut kept_parts = Vec::with_capacity(parts.len());
        for (number, index) in parts.into_iter().enumerate() {
            let PartIndex { part, schemas: part_schemas, channels: part_channels, mut messages, .. } = index;
            for schema in part_schemas.values() {
                if single || !schemas.iter().any(|known| known == schema) {
                    schemas.push(schema.clone());
                }
            }
            for (id, mut channel) in part_channels {
                // A channel may precede its schema (in a summary, or across chunks).
                if channel.schema.is_none() {
                    channel.schema = part_schemas.get(&channel.schema_id).cloned();
                }
                let key = (
                    channel.topic.clone(),
                    channel.message_encoding.clone(),
                    channel.schema_name().to_owned(),
                    channel.schema_encoding().to_owned(),
                );
                let position = *keys.entry(key).or_insert_with(|| {
                    channels.push(channel);
                    refs.push(Vec::new());
                    channels.len() - 1
                });
                refs[position].extend(messages.remove(&id).unwrap_or_default());
            }
            let mut part_report = index.report;
            for (channel_id, left) in messages {
                part_report.damage.push(Damage::UndefinedChannel { channel_id, messages: left.len() as u64 });
            }
            metadata.extend(index.metadata);
            attachments.extend(index.attachments);
            if single {
                report = part_report;
            } else {
                report.merge_part(number, &part, part_report, bag.as_mut());
            }
            kept_parts.push(part);
        }
        if let Some(bag) = &bag {
            report.damage.splice(0..0, bag.damage());
        }

        // Channels ordered by topic, then id, for stable listings.
        let mut order: Vec<usize> = (0..channels.len()).collect();
        order.sort_by(|&a, &b| {
            (&channels[a].topic, channels[a].id).cmp(&(&channels[b].topic, channels[b].id))
        });
        let mut channel_list = Vec::with_capacity(channels.len());
        let mut index = Vec::with_capacity(channels.len());
        let mut channels: Vec<Option<ChannelInfo>> = channels.into_iter().map(Some).collect();
        for (position, old) in order.into_iter().enumerate() {
            let mut channel = channels[old].take().expect("each channel once");
            let mut messages = std::mem::take(&mut refs[old]);
            messages.sort_by_key(|message| message.log_time_ns);
            for message in &mut messages {
                message.channel = position as u32;
            }
            channel.message_count = messages.len() as u64;
            channel.first_log_time_ns = messages.first().map(|m| m.log_time_ns);
            channel.last_log_time_ns = messages.last().map(|m| m.log_time_ns);
            channel_list.push(channel);
            index.push(messages);
        }
        report.chunk_count = kept_parts.iter().map(|part| part.chunks.len()).sum();
        report.attachment_count = attachments.len();
        Self {
            path,
            parts: kept_parts,
            schemas,
            channels: channel_list,
            index,
            metadata,
            attachments,
            bag,
            report,
            cache: Mutex::new(ChunkCache::default()),
            late_damage: Mutex::new(Vec::new()),
        }
    }

    /// The file, or the bag folder.
    pub fn path(&self) -> Option<&Path> {
        self.path.as_deref()
    }

    /// How the recording was opened, with what opening worked around and the damaged chunks found since
    /// (reading a message decompresses its chunk: a CRC or decompression failure there is listed too).
    pub fn report(&self) -> OpenReport {
        let mut report = self.report.clone();
        if let Ok(late) = self.late_damage.lock() {
            report.damage.extend(late.iter().cloned());
        }
        report
    }

    /// The rosbag2 bag this recording was opened from, with its parts; `None` for a single file.
    pub fn bag(&self) -> Option<&BagInfo> {
        self.bag.as_ref()
    }

    pub fn channels(&self) -> &[ChannelInfo] {
        &self.channels
    }

    pub fn schemas(&self) -> impl Iterator<Item = &SchemaInfo> {
        self.schemas.iter().map(|schema| schema.as_ref())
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
    pub fn metadata(&self) -> &[mcap_records::Metadata] {
        &self.metadata
    }

    /// The metadata record named `name`.
    pub fn metadata_named(&self, name: &str) -> Option<&BTreeMap<String, String>> {
        self.metadata.iter().find(|m| m.name == name).map(|m| &m.metadata)
    }

    /// The camera's rolling-shutter readout (top row to bottom row, seconds) its [`CAMERA_METADATA`] record
    /// states; `None` without one or when the value is not a finite number of at least 0 ms.
    pub fn camera_readout_s(&self) -> Option<f64> {
        let ms: f64 = self.metadata_named(CAMERA_METADATA)?.get(READOUT_MS_KEY)?.parse().ok()?;
        (ms.is_finite() && ms >= 0.0).then_some(ms * 1e-3)
    }

    /// The camera's stitch as its [`CAMERA_METADATA`] record states it: (lens separation, stitch radius),
    /// metres; `None` without a separation over 0 or a radius, or when either is not a finite number.
    pub fn camera_stitch_m(&self) -> Option<(f64, f64)> {
        let record = self.metadata_named(CAMERA_METADATA)?;
        let number = |key: &str| record.get(key)?.parse::<f64>().ok().filter(|x| x.is_finite());
        let separation = number(LENS_SEPARATION_M_KEY).filter(|&s| s > 0.0)?;
        Some((separation, number(STITCH_RADIUS_M_KEY)?))
    }

    /// Attachment records, in file order.
    pub fn attachments(&self) -> &[AttachmentInfo] {
        &self.attachments
    }

    /// The data of an attachment, checked against the record's CRC (when the writer stored one).
    pub fn attachment_data(&self, attachment: &AttachmentInfo) -> Result<&[u8]> {
        let part = self.part(attachment.part)?;
        let body = record_body(&part.bytes, attachment.offset, op::ATTACHMENT)?;
        let (_, found) = parse_attachment(body, attachment.offset)?;
        if found.crc != 0 {
            let calculated = crc32fast::hash(&body[..found.data.end]);
            if calculated != found.crc {
                return Err(Error::CorruptRecord {
                    offset: attachment.offset,
                    reason: format!(
                        "attachment {:?}: CRC mismatch (saved {:#010x}, calculated {calculated:#010x})",
                        attachment.name, found.crc
                    ),
                });
            }
        }
        Ok(&body[found.data])
    }

    fn part(&self, part: u16) -> Result<&Part> {
        self.parts
            .get(part as usize)
            .ok_or_else(|| Error::CorruptRecord { offset: 0, reason: format!("no part {part}") })
    }

    /// Reads one indexed message.
    pub fn read(&self, message: &MessageRef) -> Result<RawMessage<'_>> {
        let channel = self
            .channels
            .get(message.channel as usize)
            .ok_or_else(|| Error::CorruptRecord { offset: 0, reason: "unknown channel index".into() })?;
        let (header, payload) = match message.location {
            Location::File { offset } => {
                let body = record_body(&self.part(message.part)?.bytes, offset, op::MESSAGE)?;
                let header = parse_message_header(body, offset)?;
                (header, Payload::Borrowed(&body[MESSAGE_HEADER..]))
            }
            Location::Chunk { chunk, offset } => {
                let records = self.chunk_records(message.part, chunk)?;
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

    /// The decompressed records of chunk `chunk` of part `part`, from the cache when it was read recently.
    /// A chunk that fails is recorded in the report's damage (once).
    fn chunk_records(&self, part: u16, chunk: u32) -> Result<Arc<Vec<u8>>> {
        let key = (part, chunk);
        if let Ok(cache) = self.cache.lock()
            && let Some((_, records)) = cache.entries.iter().find(|(id, _)| *id == key)
        {
            return Ok(records.clone());
        }
        let file = self.part(part)?;
        let loc = file
            .chunks
            .get(chunk as usize)
            .ok_or_else(|| Error::CorruptRecord { offset: 0, reason: format!("no chunk {chunk}") })?;
        let decompressed = decompress_chunk(&file.bytes, loc);
        file.bytes.release(loc.data_start, loc.data_start + loc.data_len);
        let records = match decompressed {
            Ok(records) => Arc::new(records),
            Err(err) => {
                self.note_bad_chunk(part, loc.record_offset, &err);
                return Err(err);
            }
        };
        if let Ok(mut cache) = self.cache.lock() {
            cache.bytes += records.len();
            cache.entries.push((key, records.clone()));
            while cache.bytes > CHUNK_CACHE_BYTES && cache.entries.len() > 1 {
                let (_, evicted) = cache.entries.remove(0);
                cache.bytes -= evicted.len();
            }
        }
        Ok(records)
    }

    fn note_bad_chunk(&self, part: u16, offset: u64, err: &Error) {
        let mut damage = Damage::BadChunk { offset, reason: err.to_string() };
        if self.bag.is_some()
            && let Some(path) = self.parts.get(part as usize).and_then(|p| p.path.as_ref())
        {
            damage = Damage::InPart { file: bag::part_name(path), damage: Box::new(damage) };
        }
        if let Ok(mut late) = self.late_damage.lock()
            && !late.contains(&damage)
        {
            late.push(damage);
        }
    }
}

/// Maps and indexes one file as part `part` of a recording.
fn index_file(path: &Path, options: OpenOptions, part: u16) -> Result<PartIndex> {
    let file = std::fs::File::open(path).map_err(|err| Error::io(path, err))?;
    let len = file.metadata().map_err(|err| Error::io(path, err))?.len();
    if len == 0 {
        return Err(Error::EmptyFile { path: path.to_owned() });
    }
    // SAFETY: the map is read-only and private to this process. Another process truncating the file
    // while it is open would fault, as with every mmap-based reader; recordings are not edited in place.
    let map = unsafe { memmap2::Mmap::map(&file) }.map_err(|err| Error::io(path, err))?;
    index_part(Some(path.to_owned()), Bytes::Mapped(map), options, part)
}

fn index_part(path: Option<PathBuf>, bytes: Bytes, options: OpenOptions, part: u16) -> Result<PartIndex> {
    if bytes.len() < MAGIC.len() || &bytes[..MAGIC.len()] != MAGIC {
        return Err(Error::NotMcap { found: bytes[..bytes.len().min(8)].to_vec() });
    }
    let mut builder = IndexBuilder {
        path: path.clone().unwrap_or_else(|| PathBuf::from("<memory>")),
        bytes: &bytes,
        file: &bytes,
        released: 0,
        part,
        options,
        schemas: BTreeMap::new(),
        channels: BTreeMap::new(),
        messages: BTreeMap::new(),
        chunks: Vec::new(),
        scanned_chunks: Default::default(),
        metadata: Vec::new(),
        attachments: Vec::new(),
        report: OpenReport { file_bytes: bytes.len() as u64, ..Default::default() },
    };
    let summary = if options.force_linear_scan { None } else { builder.read_summary()? };
    match summary {
        Some(summary) => builder.index_from_summary(summary)?,
        None => {
            builder.report.indexed_by = IndexedBy::Linear;
            builder.linear_scan()?;
        }
    }
    let IndexBuilder { schemas, channels, messages, chunks, metadata, attachments, report, .. } = builder;
    Ok(PartIndex {
        part: Part { path, bytes, chunks },
        schemas,
        channels,
        messages,
        metadata,
        attachments,
        report,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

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
}
