//! The index under construction while a file is opened: schemas, channels, message references, chunk
//! locations, metadata and the damage report. Must not decide how records are found (`summary`, `recovery`).

use std::{collections::BTreeMap, path::PathBuf, sync::Arc};

use mcap::records::{self, Record, op};

use super::{
    info::{ChannelInfo, Damage, Location, MessageRef, OpenOptions, OpenReport, SchemaInfo},
    records::{ChunkLoc, RECORD_PREFIX, parse_checked, parse_message_header, read_record},
};
use crate::{Error, Result};

/// A message found while indexing: its channel id, log time and record location.
pub(super) type FoundMessage = (u16, u64, Location);

pub(super) struct IndexBuilder<'b> {
    pub(super) path: PathBuf,
    pub(super) bytes: &'b [u8],
    pub(super) options: OpenOptions,
    pub(super) schemas: BTreeMap<u16, Arc<SchemaInfo>>,
    pub(super) channels: BTreeMap<u16, ChannelInfo>,
    pub(super) messages: BTreeMap<u16, Vec<MessageRef>>,
    pub(super) chunks: Vec<ChunkLoc>,
    pub(super) metadata: Vec<records::Metadata>,
    pub(super) report: OpenReport,
}

impl IndexBuilder<'_> {
    pub(super) fn damage(&mut self, damage: Damage) -> Result<()> {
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

    pub(super) fn add_schema(&mut self, header: records::SchemaHeader, data: &[u8]) {
        let schema =
            SchemaInfo { id: header.id, name: header.name, encoding: header.encoding, data: data.into() };
        self.schemas.insert(schema.id, Arc::new(schema));
    }

    pub(super) fn add_channel(&mut self, channel: records::Channel) {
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

    pub(super) fn add_message(&mut self, channel_id: u16, log_time_ns: u64, location: Location) {
        self.messages.entry(channel_id).or_default().push(MessageRef { log_time_ns, channel: 0, location });
    }

    /// The messages inside a decompressed chunk (schemas and channels defined there are added).
    pub(super) fn scan_chunk_records(&mut self, chunk: u32, records: &[u8]) -> Result<Vec<FoundMessage>> {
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
        match parse_checked(opcode, body, offset)? {
            Record::Schema { header, data } => self.add_schema(header, &data),
            Record::Channel(channel) => self.add_channel(channel),
            _ => {}
        }
        Ok(())
    }

    /// Records chunk `loc` and the messages found in it.
    pub(super) fn add_chunk(&mut self, loc: ChunkLoc, found: Vec<FoundMessage>) {
        self.chunks.push(loc);
        for (channel_id, log_time, location) in found {
            self.add_message(channel_id, log_time, location);
        }
    }
}

/// The text a [`Damage`] entry carries for `err`: the bare reason of a corrupt record (the entry names the
/// offset itself), the error's message otherwise.
pub(super) fn damage_reason(err: Error) -> String {
    match err {
        Error::CorruptRecord { reason, .. } => reason,
        other => other.to_string(),
    }
}
