//! The fast path of opening: the footer's summary section (schemas, channels, statistics, chunk indexes)
//! and each chunk's message indexes, without decompressing chunks. The summary is used only for what it
//! really holds: chunks it does not index, chunks without message indexes and definitions it does not
//! repeat are found in the data section (`recovery`'s walk), and decompressed only when nothing else
//! tells. Must fall back (return `None`), not guess.

use std::collections::BTreeSet;

use mcap::{
    MAGIC,
    records::{self, Record, op},
};

use super::{
    compression::decompress_chunk,
    index::{FoundMessage, IndexBuilder, missing_definitions},
    info::{Damage, IndexedBy, Location},
    records::{
        ChunkLoc, RECORD_PREFIX, parse_attachment, parse_checked, parse_chunk, read_record, record_body,
    },
};
use crate::{Error, Result};

/// What a usable summary section holds, beyond the schemas and channels it adds to the index directly.
pub(super) struct Summary {
    /// File offset of the summary section: the end of the data section.
    pub(super) start: u64,
    pub(super) chunk_indexes: Vec<records::ChunkIndex>,
    pub(super) statistics: Option<records::Statistics>,
    /// File offsets of the metadata and attachment records, from the metadata and attachment indexes.
    pub(super) metadata_offsets: Vec<u64>,
    pub(super) attachment_offsets: Vec<u64>,
}

impl IndexBuilder<'_> {
    /// Reads the footer and the summary section; `Ok(None)` when the file has no usable summary (then the
    /// caller scans linearly). Schemas and channels it repeats are added to the index.
    pub(super) fn read_summary(&mut self) -> Result<Option<Summary>> {
        let bytes = self.bytes;
        const FOOTER_RECORD: usize = RECORD_PREFIX + 20;
        let total = bytes.len();
        if total < MAGIC.len() * 2 + FOOTER_RECORD || &bytes[total - MAGIC.len()..] != MAGIC {
            return Ok(None); // No end magic: truncated or still being written. The linear scan says so.
        }
        // The footer cannot be padded (the specification fixes its length), so it sits at a fixed offset.
        let footer_at = (total - MAGIC.len() - FOOTER_RECORD) as u64;
        let footer = match read_record(bytes, footer_at)? {
            Some((op::FOOTER, body)) if body.len() == 20 => body,
            _ => {
                self.damage(Damage::BadSummary { reason: "no footer record before the end magic".into() })?;
                return Ok(None);
            }
        };
        let start = u64::from_le_bytes(footer[0..8].try_into().expect("8 bytes"));
        if start == 0 {
            return Ok(None); // A valid file without a summary.
        }
        if start < MAGIC.len() as u64 || start > footer_at {
            self.damage(Damage::BadSummary { reason: format!("summary offset {start} out of range") })?;
            return Ok(None);
        }
        let mut summary = Summary {
            start,
            chunk_indexes: Vec::new(),
            statistics: None,
            metadata_offsets: Vec::new(),
            attachment_offsets: Vec::new(),
        };
        let (mut schemas, mut channels) = (Vec::new(), Vec::new());
        let mut offset = start;
        while offset < footer_at {
            let Some((opcode, body)) = read_record(bytes, offset)? else {
                self.damage(Damage::BadSummary { reason: format!("summary record at {offset} overruns") })?;
                return Ok(None);
            };
            // Both indexes start with the record's offset (u64); the rest is not needed.
            if matches!(opcode, op::METADATA_INDEX | op::ATTACHMENT_INDEX) {
                let Some(at) = body.get(..8) else {
                    self.damage(Damage::BadSummary {
                        reason: format!("index record at {offset} too short"),
                    })?;
                    return Ok(None);
                };
                let at = u64::from_le_bytes(at.try_into().expect("8 bytes"));
                match opcode {
                    op::METADATA_INDEX => summary.metadata_offsets.push(at),
                    _ => summary.attachment_offsets.push(at),
                }
            }
            if matches!(opcode, op::SCHEMA | op::CHANNEL | op::CHUNK_INDEX | op::STATISTICS) {
                match parse_checked(opcode, body, offset) {
                    Ok(Record::Schema { header, data }) => schemas.push((header, data.into_owned())),
                    Ok(Record::Channel(channel)) => channels.push(channel),
                    Ok(Record::ChunkIndex(index)) => summary.chunk_indexes.push(index),
                    Ok(Record::Statistics(stats)) => summary.statistics = Some(stats),
                    Ok(_) => {}
                    Err(err) => {
                        self.damage(Damage::BadSummary { reason: err.to_string() })?;
                        return Ok(None);
                    }
                }
            }
            offset += (RECORD_PREFIX + body.len()) as u64;
        }
        for (header, data) in schemas {
            self.add_schema(header, &data);
        }
        for channel in channels {
            self.add_channel(channel);
        }
        Ok(Some(summary))
    }

    /// Indexes the file from its summary: the chunk indexes' message indexes, then the data section for
    /// what the summary does not hold, then the chunks for definitions still missing. Says how in the
    /// report's `indexed_by`.
    pub(super) fn index_from_summary(&mut self, summary: Summary) -> Result<()> {
        let mut indexed = BTreeSet::new();
        for index in &summary.chunk_indexes {
            let header_end = index.chunk_start_offset.saturating_add(256);
            self.file.prefetch(
                index.chunk_start_offset,
                header_end.min(index.chunk_start_offset + index.chunk_length),
            );
            let indexes_at = index.chunk_start_offset.saturating_add(index.chunk_length);
            self.file.prefetch(indexes_at, indexes_at.saturating_add(index.message_index_length));
        }
        for index in &summary.chunk_indexes {
            // Chunk headers and message indexes are a few bytes each, but a fault on a file held in the page
            // cache maps a whole large folio: release as the offsets advance (chunk indexes are in file order).
            self.release_before(index.chunk_start_offset);
            match self.index_chunk(index) {
                Ok(()) => {
                    indexed.insert(index.chunk_start_offset);
                }
                Err(err) => {
                    let reason = err.to_string();
                    self.damage(Damage::SkippedChunk { offset: index.chunk_start_offset, reason })?;
                    indexed.insert(index.chunk_start_offset); // Reported once; the walk must not retry it.
                }
            }
        }
        self.end_pass(summary.start);
        let message_count = |b: &Self| b.messages.values().map(Vec::len).sum::<usize>();
        let (chunks_from_index, messages_from_index) = (self.chunks.len(), message_count(self));
        if self.summary_is_complete(&summary, messages_from_index) {
            // Nothing outside the indexed chunks but the header, metadata and attachments, which the
            // indexes locate: no need to read the data section (seconds on a cold 10 GB file).
            if self.read_indexed_records(&summary).is_ok() {
                self.find_missing_definitions()?;
                self.report.indexed_by = if self.scanned_chunks.is_empty() {
                    IndexedBy::Summary
                } else {
                    IndexedBy::SummaryAndScan
                };
                return Ok(());
            }
            // An index that points at the wrong record: forget what it gave and read the data section.
            self.metadata.clear();
            self.attachments.clear();
        }
        self.walk_data_section(summary.start, &indexed)?;
        // Messages the walk found (outside chunks, or in chunks the summary does not index) came from
        // reading the data section record by record, not from the summary.
        let walk_found_more =
            self.chunks.len() > chunks_from_index || message_count(self) > messages_from_index;
        self.end_pass(summary.start);
        self.find_missing_definitions()?;
        self.report.indexed_by = if walk_found_more || !self.scanned_chunks.is_empty() {
            IndexedBy::SummaryAndScan
        } else {
            IndexedBy::Summary
        };
        Ok(())
    }

    /// Whether the statistics vouch that the chunk indexes hold every chunk and message, and the metadata
    /// and attachment indexes every metadata and attachment record.
    fn summary_is_complete(&self, summary: &Summary, indexed_messages: usize) -> bool {
        let Some(stats) = &summary.statistics else { return false };
        stats.chunk_count as usize == summary.chunk_indexes.len()
            && stats.message_count == indexed_messages as u64
            && stats.metadata_count as usize == summary.metadata_offsets.len()
            && stats.attachment_count as usize == summary.attachment_offsets.len()
            && summary
                .chunk_indexes
                .iter()
                .all(|index| self.chunks.iter().any(|c| c.record_offset == index.chunk_start_offset))
    }

    /// The header (right after the magic) and the records the metadata and attachment indexes locate.
    fn read_indexed_records(&mut self, summary: &Summary) -> Result<()> {
        let bytes = self.bytes;
        let at = MAGIC.len() as u64;
        if let Record::Header(header) = parse_checked(op::HEADER, record_body(bytes, at, op::HEADER)?, at)? {
            self.report.profile = header.profile;
            self.report.library = header.library;
        }
        for &offset in &summary.metadata_offsets {
            let body = record_body(bytes, offset, op::METADATA)?;
            if let Record::Metadata(metadata) = parse_checked(op::METADATA, body, offset)? {
                self.metadata.push(metadata);
            }
        }
        for &offset in &summary.attachment_offsets {
            let (mut attachment, _) = parse_attachment(record_body(bytes, offset, op::ATTACHMENT)?, offset)?;
            attachment.part = self.part;
            self.attachments.push(attachment);
        }
        Ok(())
    }

    /// Channels that messages name, and schemas that channels name, may be defined only inside the chunks
    /// (the summary need not repeat them): decompress chunks not yet read, in file order, until none is
    /// missing.
    fn find_missing_definitions(&mut self) -> Result<()> {
        let mut chunk = 0;
        while missing_definitions(self) && chunk < self.chunks.len() as u32 {
            if !self.scanned_chunks.contains(&chunk) {
                let loc = self.chunks[chunk as usize].clone();
                let scanned = decompress_chunk(self.bytes, &loc)
                    .and_then(|records| self.scan_chunk_records(chunk, &records).map(|_| ()));
                self.scanned_chunks.insert(chunk);
                if let Err(err) = scanned {
                    self.damage(Damage::BadChunk { offset: loc.record_offset, reason: err.to_string() })?;
                }
            }
            chunk += 1;
        }
        Ok(())
    }

    /// Adds a chunk's messages from its message indexes (or by decompressing it when it has none).
    fn index_chunk(&mut self, index: &records::ChunkIndex) -> Result<()> {
        let bytes = self.bytes;
        let body = record_body(bytes, index.chunk_start_offset, op::CHUNK)?;
        let loc = parse_chunk(body, index.chunk_start_offset)?;
        if index.message_index_offsets.is_empty() {
            let chunk = self.chunks.len() as u32;
            let records = decompress_chunk(bytes, &loc)?;
            let found = self.scan_chunk_records(chunk, &records)?;
            self.add_chunk(loc, found, true);
            return Ok(());
        }
        let chunk = self.chunks.len() as u32;
        let mut found = Vec::new();
        for (&channel_id, &offset) in &index.message_index_offsets {
            let body = record_body(bytes, offset, op::MESSAGE_INDEX)?;
            if body.len() < 2 || u16::from_le_bytes([body[0], body[1]]) != channel_id {
                return Err(Error::CorruptRecord {
                    offset,
                    reason: format!("message index does not match channel {channel_id}"),
                });
            }
            found.extend(message_index_entries(body, offset, &loc, chunk)?);
        }
        self.add_chunk(loc, found, false);
        Ok(())
    }
}

/// The messages a message index record lists (`body`, at file offset `offset`), inside chunk number
/// `chunk` (`loc`). Trailing bytes after the entries are skipped (forward compatibility).
pub(super) fn message_index_entries(
    body: &[u8],
    offset: u64,
    loc: &ChunkLoc,
    chunk: u32,
) -> Result<Vec<FoundMessage>> {
    let corrupt = |reason: String| Error::CorruptRecord { offset, reason };
    if body.len() < 6 {
        return Err(corrupt("message index shorter than its header".into()));
    }
    let channel_id = u16::from_le_bytes([body[0], body[1]]);
    let len = u32::from_le_bytes(body[2..6].try_into().expect("4 bytes")) as usize;
    let entries = body.get(6..6 + len).ok_or_else(|| corrupt("message index overruns".into()))?;
    if !len.is_multiple_of(16) {
        return Err(corrupt("message index has a partial entry".into()));
    }
    entries
        .chunks_exact(16)
        .map(|entry| {
            let log_time = u64::from_le_bytes(entry[0..8].try_into().expect("8 bytes"));
            let at = u64::from_le_bytes(entry[8..16].try_into().expect("8 bytes"));
            if at >= loc.uncompressed_size {
                return Err(corrupt(format!("message index entry points past the chunk ({at})")));
            }
            Ok((channel_id, log_time, Location::Chunk { chunk, offset: at }))
        })
        .collect()
}
