//! The MCAP container: open (mapped read-only), index, recover the readable prefix of damaged files, read
//! raw messages by time. Every offset is checked: damage is an [`Error`] or an [`OpenReport`], never a panic.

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

pub use info::{ChannelInfo, Damage, MessageRef, OpenOptions, OpenReport, Payload, RawMessage, SchemaInfo};
/// The 8 magic bytes at both ends of an MCAP file (the `mcap` crate's).
pub use mcap::MAGIC;
use mcap::records::{self as mcap_records, op};

use self::{
    compression::decompress_chunk,
    index::IndexBuilder,
    info::Location,
    records::{ChunkLoc, MESSAGE_HEADER, parse_message_header, record_body},
};
use crate::{Error, Result};

/// Decompressed chunks kept for re-reads (playback reads neighbouring messages of one chunk).
const CHUNK_CACHE_BYTES: usize = 256 << 20;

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
    metadata: Vec<mcap_records::Metadata>,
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
    pub fn metadata(&self) -> &[mcap_records::Metadata] {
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
