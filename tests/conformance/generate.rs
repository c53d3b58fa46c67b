//! The corpus's `.mcap` files, rebuilt: a port of `tests/conformance/scripts/generate-inputs.ts` and of
//! `McapRecordBuilder.ts` / `ChunkBuilder.ts` (mcap commit 95d0673), byte for byte. The upstream files are Git
//! LFS objects; `replay` proves these bytes are theirs. Must not depend on our reader or writer.

use mcap::records::op;

use super::corpus::{Attachment, Channel, DataRecord, Feature, Message, Metadata, Schema, Variant};

/// What `padRecords` appends to every record type the spec lets grow (all but Footer, Message, Chunk and
/// DataEnd): readers must skip bytes after the fields they know.
const PADDING: [u8; 3] = [0x01, 0xff, 0xff];

/// `McapRecordBuilder`: appends records to one buffer and returns each record's length (opcode included).
struct RecordBuilder {
    buf: Vec<u8>,
    pad: bool,
}

impl RecordBuilder {
    fn new(pad: bool) -> Self {
        Self { buf: Vec::new(), pad }
    }

    fn len(&self) -> u64 {
        self.buf.len() as u64
    }

    /// Opcode, length placeholder, the fields, padding when `paddable`, then the length patched in.
    fn record(&mut self, opcode: u8, paddable: bool, fields: impl FnOnce(&mut Vec<u8>)) -> u64 {
        self.buf.push(opcode);
        let start = self.buf.len();
        self.buf.extend_from_slice(&0u64.to_le_bytes());
        fields(&mut self.buf);
        if paddable && self.pad {
            self.buf.extend_from_slice(&PADDING);
        }
        let body_len = (self.buf.len() - start - 8) as u64;
        self.buf[start..start + 8].copy_from_slice(&body_len.to_le_bytes());
        (self.buf.len() - start + 1) as u64
    }

    fn magic(&mut self) {
        self.buf.extend_from_slice(mcap::MAGIC);
    }

    fn header(&mut self, profile: &str, library: &str) {
        self.record(op::HEADER, true, |b| {
            string(b, profile);
            string(b, library);
        });
    }

    fn footer(&mut self, summary_start: u64, summary_offset_start: u64, summary_crc: u32) {
        self.record(op::FOOTER, false, |b| {
            b.extend_from_slice(&summary_start.to_le_bytes());
            b.extend_from_slice(&summary_offset_start.to_le_bytes());
            b.extend_from_slice(&summary_crc.to_le_bytes());
        });
    }

    fn schema(&mut self, schema: &Schema) {
        self.record(op::SCHEMA, true, |b| {
            b.extend_from_slice(&schema.id.to_le_bytes());
            string(b, &schema.name);
            string(b, &schema.encoding);
            b.extend_from_slice(&(schema.data.len() as u32).to_le_bytes());
            b.extend_from_slice(&schema.data);
        });
    }

    fn channel(&mut self, channel: &Channel) {
        self.record(op::CHANNEL, true, |b| {
            b.extend_from_slice(&channel.id.to_le_bytes());
            b.extend_from_slice(&channel.schema_id.to_le_bytes());
            string(b, &channel.topic);
            string(b, &channel.message_encoding);
            tuple_array(b, channel.metadata.iter(), |b, (key, value)| {
                string(b, key);
                string(b, value);
            });
        });
    }

    fn message(&mut self, message: &Message) {
        self.record(op::MESSAGE, false, |b| {
            b.extend_from_slice(&message.channel_id.to_le_bytes());
            b.extend_from_slice(&message.sequence.to_le_bytes());
            b.extend_from_slice(&message.log_time.to_le_bytes());
            b.extend_from_slice(&message.publish_time.to_le_bytes());
            b.extend_from_slice(&message.data);
        });
    }

    fn attachment(&mut self, attachment: &Attachment) -> u64 {
        self.record(op::ATTACHMENT, true, |b| {
            // The CRC covers the fields from log_time to the data, i.e. everything after the length.
            let crc_start = b.len();
            b.extend_from_slice(&attachment.log_time.to_le_bytes());
            b.extend_from_slice(&attachment.create_time.to_le_bytes());
            string(b, &attachment.name);
            string(b, &attachment.media_type);
            b.extend_from_slice(&(attachment.data.len() as u64).to_le_bytes());
            b.extend_from_slice(&attachment.data);
            let crc = crc32fast::hash(&b[crc_start..]);
            b.extend_from_slice(&crc.to_le_bytes());
        })
    }

    fn attachment_index(&mut self, index: &AttachmentIndex) {
        self.record(op::ATTACHMENT_INDEX, true, |b| {
            for value in [index.offset, index.length, index.log_time, index.create_time, index.data_size] {
                b.extend_from_slice(&value.to_le_bytes());
            }
            string(b, &index.name);
            string(b, &index.media_type);
        });
    }

    fn chunk(&mut self, chunk: &ChunkBuilder) -> u64 {
        let records = &chunk.records.buf;
        self.record(op::CHUNK, false, |b| {
            b.extend_from_slice(&chunk.message_start_time.to_le_bytes());
            b.extend_from_slice(&chunk.message_end_time.to_le_bytes());
            b.extend_from_slice(&(records.len() as u64).to_le_bytes());
            b.extend_from_slice(&crc32fast::hash(records).to_le_bytes());
            string(b, "");
            b.extend_from_slice(&(records.len() as u64).to_le_bytes());
            b.extend_from_slice(records);
        })
    }

    fn chunk_index(&mut self, index: &ChunkIndex) {
        self.record(op::CHUNK_INDEX, true, |b| {
            for value in [
                index.message_start_time,
                index.message_end_time,
                index.chunk_start_offset,
                index.chunk_length,
            ] {
                b.extend_from_slice(&value.to_le_bytes());
            }
            b.extend_from_slice(&(index.message_index_offsets.len() as u32 * 10).to_le_bytes());
            for (channel_id, offset) in &index.message_index_offsets {
                b.extend_from_slice(&channel_id.to_le_bytes());
                b.extend_from_slice(&offset.to_le_bytes());
            }
            b.extend_from_slice(&index.message_index_length.to_le_bytes());
            string(b, "");
            b.extend_from_slice(&index.records_size.to_le_bytes()); // compressed size: stored uncompressed
            b.extend_from_slice(&index.records_size.to_le_bytes());
        });
    }

    fn message_index(&mut self, index: &MessageIndex) -> u64 {
        self.record(op::MESSAGE_INDEX, true, |b| {
            b.extend_from_slice(&index.channel_id.to_le_bytes());
            b.extend_from_slice(&(index.entries.len() as u32 * 16).to_le_bytes());
            for (log_time, offset) in &index.entries {
                b.extend_from_slice(&log_time.to_le_bytes());
                b.extend_from_slice(&offset.to_le_bytes());
            }
        })
    }

    fn metadata(&mut self, metadata: &Metadata) -> u64 {
        self.record(op::METADATA, true, |b| {
            string(b, &metadata.name);
            tuple_array(b, metadata.metadata.iter(), |b, (key, value)| {
                string(b, key);
                string(b, value);
            });
        })
    }

    fn metadata_index(&mut self, index: &MetadataIndex) {
        self.record(op::METADATA_INDEX, true, |b| {
            b.extend_from_slice(&index.offset.to_le_bytes());
            b.extend_from_slice(&index.length.to_le_bytes());
            string(b, &index.name);
        });
    }

    fn summary_offset(&mut self, group_opcode: u8, group_start: u64, group_length: u64) {
        self.record(op::SUMMARY_OFFSET, true, |b| {
            b.push(group_opcode);
            b.extend_from_slice(&group_start.to_le_bytes());
            b.extend_from_slice(&group_length.to_le_bytes());
        });
    }

    fn statistics(&mut self, stats: &Statistics) {
        self.record(op::STATISTICS, true, |b| {
            b.extend_from_slice(&stats.message_count.to_le_bytes());
            b.extend_from_slice(&stats.schema_count.to_le_bytes());
            for count in
                [stats.channel_count, stats.attachment_count, stats.metadata_count, stats.chunk_count]
            {
                b.extend_from_slice(&count.to_le_bytes());
            }
            b.extend_from_slice(&stats.message_start_time.unwrap_or(0).to_le_bytes());
            b.extend_from_slice(&stats.message_end_time.unwrap_or(0).to_le_bytes());
            tuple_array(b, stats.channel_message_counts.iter(), |b, (channel_id, count)| {
                b.extend_from_slice(&channel_id.to_le_bytes());
                b.extend_from_slice(&count.to_le_bytes());
            });
        });
    }

    fn data_end(&mut self, data_section_crc: u32) {
        self.record(op::DATA_END, false, |b| b.extend_from_slice(&data_section_crc.to_le_bytes()));
    }
}

/// `BufferBuilder.string`: u32 byte length, then UTF-8.
fn string(b: &mut Vec<u8>, value: &str) {
    b.extend_from_slice(&(value.len() as u32).to_le_bytes());
    b.extend_from_slice(value.as_bytes());
}

/// `BufferBuilder.tupleArray`: u32 byte length of the entries, then the entries.
fn tuple_array<T>(b: &mut Vec<u8>, entries: impl Iterator<Item = T>, write: impl Fn(&mut Vec<u8>, T)) {
    let start = b.len();
    b.extend_from_slice(&0u32.to_le_bytes());
    for entry in entries {
        write(b, entry);
    }
    let len = (b.len() - start - 4) as u32;
    b[start..start + 4].copy_from_slice(&len.to_le_bytes());
}

struct MessageIndex {
    channel_id: u16,
    /// (log time, offset of the message inside the chunk's records).
    entries: Vec<(u64, u64)>,
}

struct ChunkIndex {
    message_start_time: u64,
    message_end_time: u64,
    chunk_start_offset: u64,
    chunk_length: u64,
    /// In the order the message indexes were written (a JS `Map` keeps insertion order).
    message_index_offsets: Vec<(u16, u64)>,
    message_index_length: u64,
    records_size: u64,
}

struct AttachmentIndex {
    offset: u64,
    length: u64,
    log_time: u64,
    create_time: u64,
    data_size: u64,
    name: String,
    media_type: String,
}

struct MetadataIndex {
    offset: u64,
    length: u64,
    name: String,
}

#[derive(Default)]
struct Statistics {
    message_count: u64,
    schema_count: u16,
    channel_count: u32,
    attachment_count: u32,
    metadata_count: u32,
    chunk_count: u32,
    message_start_time: Option<u64>,
    message_end_time: Option<u64>,
    /// In first-message order (a JS `Map`).
    channel_message_counts: Vec<(u16, u64)>,
}

/// `McapChunkBuilder`: unpadded records, message indexes per channel in first-seen order.
struct ChunkBuilder {
    records: RecordBuilder,
    /// `None` without feature `mx`.
    message_indexes: Option<Vec<MessageIndex>>,
    message_count: u64,
    message_start_time: u64,
    message_end_time: u64,
}

impl ChunkBuilder {
    fn new(use_message_index: bool) -> Self {
        Self {
            records: RecordBuilder::new(false),
            message_indexes: use_message_index.then(Vec::new),
            message_count: 0,
            message_start_time: 0,
            message_end_time: 0,
        }
    }

    /// The channel's message index, created when first seen.
    fn index_of(indexes: &mut Vec<MessageIndex>, channel_id: u16) -> &mut MessageIndex {
        let position = match indexes.iter().position(|index| index.channel_id == channel_id) {
            Some(position) => position,
            None => {
                indexes.push(MessageIndex { channel_id, entries: Vec::new() });
                indexes.len() - 1
            }
        };
        &mut indexes[position]
    }

    fn add_channel(&mut self, channel: &Channel) {
        if let Some(indexes) = &mut self.message_indexes {
            Self::index_of(indexes, channel.id);
        }
        self.records.channel(channel);
    }

    fn add_message(&mut self, message: &Message) {
        if self.message_count == 0 || message.log_time < self.message_start_time {
            self.message_start_time = message.log_time;
        }
        if self.message_count == 0 || message.log_time > self.message_end_time {
            self.message_end_time = message.log_time;
        }
        if let Some(indexes) = &mut self.message_indexes {
            let offset = self.records.len();
            Self::index_of(indexes, message.channel_id).entries.push((message.log_time, offset));
        }
        self.message_count += 1;
        self.records.message(message);
    }
}

/// Where the summary's groups went, for its Summary Offset records.
struct Group {
    opcode: u8,
    start: u64,
    length: u64,
}

/// `generateFile(features, records)`: the variant's file, as the upstream corpus holds it.
pub fn mcap_bytes(variant: &Variant) -> Vec<u8> {
    let mut builder = RecordBuilder::new(variant.has(Feature::Pad));
    builder.magic();
    builder.header(&variant.header_profile, &variant.header_library);

    let mut chunk =
        variant.has(Feature::Chunks).then(|| ChunkBuilder::new(variant.has(Feature::MessageIndex)));
    let mut stats = Statistics { chunk_count: u32::from(chunk.is_some()), ..Default::default() };
    let mut attachment_indexes = Vec::new();
    let mut metadata_indexes = Vec::new();
    for record in &variant.data {
        match record {
            DataRecord::Schema(schema) => {
                stats.schema_count += 1;
                match &mut chunk {
                    Some(chunk) => chunk.records.schema(schema),
                    None => builder.schema(schema),
                }
            }
            DataRecord::Channel(channel) => {
                stats.channel_count += 1;
                match &mut chunk {
                    Some(chunk) => chunk.add_channel(channel),
                    None => builder.channel(channel),
                }
            }
            DataRecord::Message(message) => {
                count_message(&mut stats, message);
                match &mut chunk {
                    Some(chunk) => chunk.add_message(message),
                    None => builder.message(message),
                }
            }
            DataRecord::Attachment(attachment) => {
                stats.attachment_count += 1;
                let offset = builder.len();
                let length = builder.attachment(attachment);
                if variant.has(Feature::AttachmentIndex) {
                    attachment_indexes.push(AttachmentIndex {
                        offset,
                        length,
                        log_time: attachment.log_time,
                        create_time: attachment.create_time,
                        data_size: attachment.data.len() as u64,
                        name: attachment.name.clone(),
                        media_type: attachment.media_type.clone(),
                    });
                }
            }
            DataRecord::Metadata(metadata) => {
                stats.metadata_count += 1;
                let offset = builder.len();
                let length = builder.metadata(metadata);
                if variant.has(Feature::MetadataIndex) {
                    metadata_indexes.push(MetadataIndex { offset, length, name: metadata.name.clone() });
                }
            }
        }
    }
    let mut chunk_indexes = Vec::new();
    if let Some(chunk) = &chunk {
        let index = write_chunk(&mut builder, chunk);
        if variant.has(Feature::ChunkIndex) {
            chunk_indexes.push(index);
        }
    }

    let data_section_crc = crc32fast::hash(&builder.buf);
    builder.data_end(data_section_crc);

    let summary_start = builder.len();
    let mut groups = Vec::new();
    let mut group = |builder: &mut RecordBuilder, opcode: u8, write: &dyn Fn(&mut RecordBuilder)| {
        let start = builder.len();
        write(builder);
        groups.push(Group { opcode, start, length: builder.len() - start });
    };
    group(&mut builder, op::SCHEMA, &|b| {
        if variant.has(Feature::RepeatedSchemas) {
            variant.data.iter().for_each(|r| {
                if let DataRecord::Schema(schema) = r {
                    b.schema(schema)
                }
            });
        }
    });
    group(&mut builder, op::CHANNEL, &|b| {
        if variant.has(Feature::RepeatedChannels) {
            variant.data.iter().for_each(|r| {
                if let DataRecord::Channel(channel) = r {
                    b.channel(channel)
                }
            });
        }
    });
    group(&mut builder, op::STATISTICS, &|b| {
        if variant.has(Feature::Statistics) {
            b.statistics(&stats);
        }
    });
    group(&mut builder, op::METADATA_INDEX, &|b| metadata_indexes.iter().for_each(|i| b.metadata_index(i)));
    group(&mut builder, op::ATTACHMENT_INDEX, &|b| {
        attachment_indexes.iter().for_each(|i| b.attachment_index(i))
    });
    group(&mut builder, op::CHUNK_INDEX, &|b| chunk_indexes.iter().for_each(|i| b.chunk_index(i)));
    let has_summary = builder.len() != summary_start;

    let mut summary_offset_start = 0;
    if variant.has(Feature::SummaryOffset) {
        summary_offset_start = builder.len();
        for group in groups.iter().filter(|group| group.length != 0) {
            builder.summary_offset(group.opcode, group.start, group.length);
        }
    }

    let footer_summary_start = if has_summary { summary_start } else { 0 };
    // The summary CRC runs from the summary start through the footer's fields before the CRC itself.
    let mut crc = crc32fast::Hasher::new();
    crc.update(&builder.buf[summary_start as usize..]);
    crc.update(&[op::FOOTER]);
    crc.update(&20u64.to_le_bytes());
    crc.update(&footer_summary_start.to_le_bytes());
    crc.update(&summary_offset_start.to_le_bytes());
    builder.footer(footer_summary_start, summary_offset_start, crc.finalize());
    builder.magic();
    builder.buf
}

fn count_message(stats: &mut Statistics, message: &Message) {
    stats.message_count += 1;
    match stats.channel_message_counts.iter_mut().find(|(id, _)| *id == message.channel_id) {
        Some((_, count)) => *count += 1,
        None => stats.channel_message_counts.push((message.channel_id, 1)),
    }
    stats.message_start_time =
        Some(stats.message_start_time.map_or(message.log_time, |t| t.min(message.log_time)));
    stats.message_end_time =
        Some(stats.message_end_time.map_or(message.log_time, |t| t.max(message.log_time)));
}

/// The chunk (uncompressed) and its message indexes; returns the chunk's index entry.
fn write_chunk(builder: &mut RecordBuilder, chunk: &ChunkBuilder) -> ChunkIndex {
    let chunk_start_offset = builder.len();
    let chunk_length = builder.chunk(chunk);
    let mut message_index_offsets = Vec::new();
    let mut message_index_length = 0;
    for index in chunk.message_indexes.iter().flatten() {
        message_index_offsets.push((index.channel_id, builder.len()));
        message_index_length += builder.message_index(index);
    }
    ChunkIndex {
        message_start_time: chunk.message_start_time,
        message_end_time: chunk.message_end_time,
        chunk_start_offset,
        chunk_length,
        message_index_offsets,
        message_index_length,
        records_size: chunk.records.len(),
    }
}
