//! The slow path of opening, and the recovery of damaged files: read the data section record by record,
//! index what is whole, and report where and why reading stopped. Must not read past the first damage.

use mcap::{
    MAGIC,
    records::{Record, op},
};

use super::{
    compression::decompress_chunk,
    index::{IndexBuilder, damage_reason},
    info::{Damage, Location},
    records::{RECORD_PREFIX, parse_checked, parse_chunk, parse_message_header, read_record},
};
use crate::Result;

impl IndexBuilder<'_> {
    /// Reads the data section record by record, up to the first damage.
    pub(super) fn linear_scan(&mut self) -> Result<()> {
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
                op::HEADER | op::METADATA | op::SCHEMA | op::CHANNEL => self.add_record(opcode, body, offset),
                op::MESSAGE => parse_message_header(body, offset).map(|header| {
                    self.add_message(header.channel_id, header.log_time, Location::File { offset })
                }),
                // Only a strict open's refusal comes out of a chunk: it ends the scan as it is.
                op::CHUNK => {
                    self.add_scanned_chunk(body, offset)?;
                    Ok(())
                }
                op::ATTACHMENT => {
                    self.report.attachment_count += 1;
                    Ok(())
                }
                op::FOOTER => {
                    clean_end = bytes.get(next as usize..) == Some(MAGIC);
                    Ok(())
                }
                // Indexes, statistics, data end, summary offsets and unknown opcodes need no action.
                _ => Ok(()),
            };
            if let Err(err) = step {
                self.damage(Damage::CorruptRecord { offset, reason: damage_reason(err) })?;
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

    /// A header, metadata, schema or channel record of the data section.
    fn add_record(&mut self, opcode: u8, body: &[u8], offset: u64) -> Result<()> {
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
            Ok((loc, found)) => self.add_chunk(loc, found),
            Err(err) => self.damage(Damage::SkippedChunk { offset, reason: err.to_string() })?,
        }
        Ok(())
    }

    fn report_truncation(&mut self, readable: u64) -> Result<()> {
        self.damage(Damage::Truncated { readable_bytes: readable, total_bytes: self.bytes.len() as u64 })
    }
}
