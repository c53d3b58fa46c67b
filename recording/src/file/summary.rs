//! The fast path of opening: the footer's summary section (schemas, channels, chunk indexes) and each
//! chunk's message indexes, without decompressing chunks. Must fall back (return `false`), not guess.

use mcap::{
    MAGIC,
    records::{self, Record, op},
};

use super::{
    compression::decompress_chunk,
    index::{IndexBuilder, damage_reason},
    info::{Damage, Location},
    records::{RECORD_PREFIX, parse_checked, parse_chunk, read_record, record_body},
};
use crate::{Error, Result};

impl IndexBuilder<'_> {
    /// Uses the footer's summary section: schemas, channels, chunk indexes and each chunk's message
    /// indexes. `Ok(false)` when there is no usable summary (then the caller scans linearly).
    pub(super) fn try_summary(&mut self) -> Result<bool> {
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
            let record = match parse_checked(opcode, body, offset) {
                Ok(record) => record,
                Err(err) => {
                    self.damage(Damage::BadSummary { reason: err.to_string() })?;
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
            if let Err(err) = self.index_chunk(&index) {
                let reason = err.to_string();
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
                op::HEADER | op::METADATA => match parse_checked(opcode, body, offset) {
                    Ok(Record::Header(header)) => {
                        self.report.profile = header.profile;
                        self.report.library = header.library;
                    }
                    Ok(Record::Metadata(metadata)) => self.metadata.push(metadata),
                    Ok(_) => {}
                    Err(err) => self.damage(Damage::CorruptRecord { offset, reason: damage_reason(err) })?,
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
    fn index_chunk(&mut self, index: &records::ChunkIndex) -> Result<()> {
        let bytes = self.bytes;
        let body = record_body(bytes, index.chunk_start_offset, op::CHUNK)?;
        let loc = parse_chunk(body, index.chunk_start_offset)?;
        let chunk = self.chunks.len() as u32;
        if index.message_index_offsets.is_empty() {
            let records = decompress_chunk(bytes, &loc)?;
            let found = self.scan_chunk_records(chunk, &records)?;
            self.add_chunk(loc, found);
            return Ok(());
        }
        let mut found = Vec::new();
        for (&channel_id, &offset) in &index.message_index_offsets {
            let corrupt = |reason: String| Error::CorruptRecord { offset, reason };
            let body = record_body(bytes, offset, op::MESSAGE_INDEX)?;
            if body.len() < 6 || u16::from_le_bytes([body[0], body[1]]) != channel_id {
                return Err(corrupt(format!("message index does not match channel {channel_id}")));
            }
            let len = u32::from_le_bytes(body[2..6].try_into().expect("4 bytes")) as usize;
            let entries = body.get(6..6 + len).ok_or_else(|| corrupt("message index overruns".into()))?;
            if !len.is_multiple_of(16) {
                return Err(corrupt("message index has a partial entry".into()));
            }
            for entry in entries.chunks_exact(16) {
                let log_time = u64::from_le_bytes(entry[0..8].try_into().expect("8 bytes"));
                let offset = u64::from_le_bytes(entry[8..16].try_into().expect("8 bytes"));
                if offset >= loc.uncompressed_size {
                    return Err(corrupt(format!("message index entry points past the chunk ({offset})")));
                }
                found.push((channel_id, log_time, Location::Chunk { chunk, offset }));
            }
        }
        self.add_chunk(loc, found);
        Ok(())
    }
}
