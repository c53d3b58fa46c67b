//! Reading the data section record by record: the slow path of opening (no summary, a damaged one, or
//! asked for), the recovery of damaged files, and the part of the summary path that finds what the summary
//! does not hold. Index what is whole, and report where and why reading stopped. Must not read past the
//! first damage.

use std::collections::BTreeSet;

use mcap::{
    MAGIC,
    records::{Record, op},
};

use super::{
    compression::decompress_chunk,
    index::{FoundMessage, IndexBuilder, damage_reason},
    info::{Damage, Location},
    records::{
        ChunkLoc, RECORD_PREFIX, parse_attachment, parse_checked, parse_chunk, parse_message_header,
        read_record,
    },
    summary::message_index_entries,
};
use crate::Result;

/// A chunk met in the data section whose message indexes (the records right after it) are being read.
struct PendingChunk {
    loc: ChunkLoc,
    found: Vec<FoundMessage>,
    message_indexes: usize,
    /// A message index after it could not be read: its records must be scanned instead.
    broken_index: bool,
}

impl IndexBuilder<'_> {
    /// Reads the data section record by record, decompressing every chunk, up to the first damage.
    pub(super) fn linear_scan(&mut self) -> Result<()> {
        let bytes = self.bytes;
        let total = bytes.len() as u64;
        if total == MAGIC.len() as u64 {
            return self.damage(Damage::NothingAfterMagic);
        }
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
                // Only a strict open's refusal comes out of a chunk: it ends the scan as it is.
                op::CHUNK => {
                    self.add_scanned_chunk(body, offset)?;
                    Ok(())
                }
                op::FOOTER => {
                    clean_end = bytes.get(next as usize..) == Some(MAGIC);
                    Ok(())
                }
                // Message indexes, statistics, data end, summary offsets and unknown opcodes need no action.
                _ => self.add_top_level(opcode, body, offset),
            };
            if let Err(err) = step {
                self.damage(Damage::CorruptRecord { offset, reason: damage_reason(err) })?;
                self.report_truncation(offset)?;
                return Ok(());
            }
            offset = next;
            self.release_before(offset);
            if opcode == op::FOOTER {
                break;
            }
        }
        self.end_pass(offset);
        if !clean_end {
            self.report_truncation(offset)?;
        }
        Ok(())
    }

    /// The data section up to `data_end` (the summary's start), for what the summary does not hold: the
    /// header, metadata, attachments, messages outside chunks, definitions, and chunks that are not in
    /// `indexed` (the chunk indexes' offsets), indexed from the message indexes that follow them, or by
    /// decompressing them when none do.
    pub(super) fn walk_data_section(&mut self, data_end: u64, indexed: &BTreeSet<u64>) -> Result<()> {
        let bytes = self.bytes;
        let mut offset = MAGIC.len() as u64;
        let mut pending: Option<PendingChunk> = None;
        while offset < data_end {
            let Some((opcode, body)) = read_record(bytes, offset)? else {
                let reason = "record runs into the summary section".into();
                self.damage(Damage::CorruptRecord { offset, reason })?;
                break;
            };
            let next = offset + (RECORD_PREFIX + body.len()) as u64;
            if opcode != op::MESSAGE_INDEX
                && let Some(chunk) = pending.take()
            {
                self.finish_chunk(chunk)?;
            }
            let step = match opcode {
                op::CHUNK if indexed.contains(&offset) => Ok(()),
                op::CHUNK => {
                    match parse_chunk(body, offset) {
                        Ok(loc) => {
                            pending = Some(PendingChunk {
                                loc,
                                found: Vec::new(),
                                message_indexes: 0,
                                broken_index: false,
                            })
                        }
                        Err(err) => self.damage(Damage::SkippedChunk { offset, reason: err.to_string() })?,
                    }
                    Ok(())
                }
                op::MESSAGE_INDEX => {
                    if let Some(chunk) = pending.as_mut() {
                        let number = self.chunks.len() as u32;
                        match message_index_entries(body, offset, &chunk.loc, number) {
                            Ok(found) => {
                                chunk.found.extend(found);
                                chunk.message_indexes += 1;
                            }
                            Err(_) => chunk.broken_index = true,
                        }
                    }
                    Ok(())
                }
                op::DATA_END => break,
                _ => self.add_top_level(opcode, body, offset),
            };
            if let Err(err) = step {
                self.damage(Damage::CorruptRecord { offset, reason: damage_reason(err) })?;
                break;
            }
            offset = next;
            self.release_before(offset);
        }
        if let Some(chunk) = pending.take() {
            self.finish_chunk(chunk)?;
        }
        Ok(())
    }

    /// A chunk of the data section walk: from its message indexes when it had whole ones, else scanned.
    fn finish_chunk(&mut self, chunk: PendingChunk) -> Result<()> {
        if chunk.message_indexes > 0 && !chunk.broken_index {
            self.add_chunk(chunk.loc, chunk.found, false);
            return Ok(());
        }
        let number = self.chunks.len() as u32;
        let offset = chunk.loc.record_offset;
        let scanned = decompress_chunk(self.bytes, &chunk.loc)
            .and_then(|records| self.scan_chunk_records(number, &records));
        match scanned {
            Ok(found) => self.add_chunk(chunk.loc, found, true),
            Err(err) => self.damage(Damage::SkippedChunk { offset, reason: err.to_string() })?,
        }
        Ok(())
    }

    /// A record outside chunks: header, metadata, schema, channel, message or attachment (others are
    /// skipped).
    fn add_top_level(&mut self, opcode: u8, body: &[u8], offset: u64) -> Result<()> {
        match opcode {
            op::HEADER | op::METADATA | op::SCHEMA | op::CHANNEL => {
                match parse_checked(opcode, body, offset)? {
                    Record::Header(header) => {
                        self.report.profile = header.profile;
                        self.report.library = header.library;
                    }
                    Record::Metadata(metadata) => self.metadata.push(metadata),
                    Record::Schema { header, data } => self.add_schema(header, &data),
                    Record::Channel(channel) => self.add_channel(channel),
                    _ => {}
                }
            }
            op::MESSAGE => {
                let header = parse_message_header(body, offset)?;
                self.add_message(header.channel_id, header.log_time, Location::File { offset });
            }
            op::ATTACHMENT => {
                let (mut attachment, _) = parse_attachment(body, offset)?;
                attachment.part = self.part;
                self.attachments.push(attachment);
            }
            _ => {}
        }
        Ok(())
    }

    /// Decompresses and indexes the chunk record at `offset`. A chunk that cannot be read, or whose inner
    /// records are damaged, is dropped whole and reported; scanning goes on after it. Errs only when the
    /// damage is refused (a strict open).
    fn add_scanned_chunk(&mut self, body: &[u8], offset: u64) -> Result<()> {
        let chunk = self.chunks.len() as u32;
        let scanned = parse_chunk(body, offset).and_then(|loc| {
            let records = decompress_chunk(self.bytes, &loc)?;
            let found = self.scan_chunk_records(chunk, &records)?;
            Ok((loc, found))
        });
        match scanned {
            Ok((loc, found)) => self.add_chunk(loc, found, true),
            Err(err) => self.damage(Damage::SkippedChunk { offset, reason: err.to_string() })?,
        }
        Ok(())
    }

    fn report_truncation(&mut self, readable: u64) -> Result<()> {
        self.damage(Damage::Truncated { readable_bytes: readable, total_bytes: self.bytes.len() as u64 })
    }
}
