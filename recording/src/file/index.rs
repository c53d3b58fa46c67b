//! The index under construction while a file is opened: schemas, channels, message references, chunk
//! locations, metadata and the damage report. Must not decide how records are found (`summary`, `recovery`).

use std::{
    collections::{BTreeMap, BTreeSet},
    path::PathBuf,
    sync::Arc,
};

use mcap::records::{self, Record, op};

use super::{
    info::{AttachmentInfo, ChannelInfo, Damage, Location, MessageRef, OpenOptions, OpenReport, SchemaInfo},
    records::{ChunkLoc, RECORD_PREFIX, parse_checked, parse_message_header, read_record},
};
use crate::{Error, Result};

/// A message found while indexing: its channel id, log time and record location.
pub(super) type FoundMessage = (u16, u64, Location);

pub(super) struct IndexBuilder<'b> {
    pub(super) path: PathBuf,
    pub(super) bytes: &'b [u8],
    /// The same bytes, to release what a pass has read ([`Bytes::release`](super::Bytes)).
    pub(super) file: &'b super::Bytes,
    /// Everything before this offset has been released.
    pub(super) released: u64,
    /// Which file of the recording this is (0 for a single file).
    pub(super) part: u16,
    pub(super) options: OpenOptions,
    pub(super) schemas: BTreeMap<u16, Arc<SchemaInfo>>,
    pub(super) channels: BTreeMap<u16, ChannelInfo>,
    pub(super) messages: BTreeMap<u16, Vec<MessageRef>>,
    pub(super) chunks: Vec<ChunkLoc>,
    /// Chunks (indexes into `chunks`) whose records were decompressed and scanned while opening.
    pub(super) scanned_chunks: BTreeSet<u32>,
    pub(super) metadata: Vec<records::Metadata>,
    pub(super) attachments: Vec<AttachmentInfo>,
    pub(super) report: OpenReport,
}

impl IndexBuilder<'_> {
    pub(super) fn damage(&mut self, damage: Damage) -> Result<()> {
        if self.options.strict {
            return Err(match damage {
                Damage::Truncated { readable_bytes, total_bytes } => {
                    Error::TruncatedFile { path: self.path.clone(), readable_bytes, total_bytes }
                }
                Damage::BadSummary { reason }
                | Damage::SkippedChunk { reason, .. }
                | Damage::BadChunk { reason, .. } => Error::CorruptRecord { offset: 0, reason },
                Damage::CorruptRecord { offset, reason } => Error::CorruptRecord { offset, reason },
                Damage::NothingAfterMagic => Error::CorruptRecord {
                    offset: mcap::MAGIC.len() as u64,
                    reason: "nothing after the magic".into(),
                },
                other @ (Damage::MissingPart { .. }
                | Damage::UnreadablePart { .. }
                | Damage::NoBagMetadata { .. }
                | Damage::InPart { .. }) => Error::CorruptRecord { offset: 0, reason: other.to_string() },
                Damage::UndefinedChannel { channel_id, messages } => Error::CorruptRecord {
                    offset: 0,
                    reason: format!(
                        "{messages} messages on channel {channel_id}, which the file never defines"
                    ),
                },
            });
        }
        self.report.damage.push(damage);
        Ok(())
    }

    /// Releases what a front-to-back pass has read before `offset`, in steps of 64 MiB.
    pub(super) fn release_before(&mut self, offset: u64) {
        const STEP: u64 = 64 << 20;
        if offset >= self.released + STEP {
            self.file.release(self.released, offset);
            self.released = offset;
        }
    }

    /// Ends a front-to-back pass that read up to `offset`: releases the rest, and the next pass starts
    /// releasing from the beginning of the data section.
    pub(super) fn end_pass(&mut self, offset: u64) {
        self.file.release(self.released, offset);
        self.released = mcap::MAGIC.len() as u64;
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
        self.messages.entry(channel_id).or_default().push(MessageRef {
            log_time_ns,
            channel: 0,
            part: self.part,
            location,
        });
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

    /// Records chunk `loc` and the messages found in it; `scanned` when its records were decompressed.
    pub(super) fn add_chunk(&mut self, loc: ChunkLoc, found: Vec<FoundMessage>, scanned: bool) {
        if scanned {
            self.scanned_chunks.insert(self.chunks.len() as u32);
        }
        self.chunks.push(loc);
        for (channel_id, log_time, location) in found {
            self.add_message(channel_id, log_time, location);
        }
    }
}

/// Channel ids that messages name but no channel record defines, and channels whose (non-zero) schema no
/// schema record defines: what the summary path must still look for inside the chunks.
pub(super) fn missing_definitions(builder: &IndexBuilder<'_>) -> bool {
    builder.messages.keys().any(|id| !builder.channels.contains_key(id))
        || builder.channels.values().any(|c| c.schema_id != 0 && !builder.schemas.contains_key(&c.schema_id))
}

/// The text a [`Damage`] entry carries for `err`: the bare reason of a corrupt record (the entry names the
/// offset itself), the error's message otherwise.
pub(super) fn damage_reason(err: Error) -> String {
    match err {
        Error::CorruptRecord { reason, .. } => reason,
        other => other.to_string(),
    }
}
