//! MCAP's own conformance corpus (416 variants of six inputs over every writer feature) read by our reader,
//! on the indexed and the strict linear path. Files are rebuilt from the JSON (`generate`, proven by `replay`).

mod corpus;
mod generate;
mod replay;

use std::collections::BTreeMap;

use recording::file::{IndexedBy, OpenOptions, Recording};

use self::corpus::{Attachment, Channel, DataRecord, Message, Metadata, Schema, Variant};

/// Variants upstream generates: a reader that sees fewer would pass by skipping some.
const VARIANTS: usize = 416;

/// What a reader must find in a variant: its data section's records, deduplicated where the summary
/// repeats them.
#[derive(Debug, Default, PartialEq)]
struct Contents {
    profile: String,
    library: String,
    /// By id.
    schemas: BTreeMap<u16, Schema>,
    /// By id.
    channels: BTreeMap<u16, Channel>,
    /// Sorted by (log time, channel id, sequence).
    messages: Vec<Message>,
    /// File order.
    attachments: Vec<Attachment>,
    /// File order.
    metadata: Vec<Metadata>,
}

impl Contents {
    fn expected(variant: &Variant) -> Self {
        let mut contents = Contents {
            profile: variant.header_profile.clone(),
            library: variant.header_library.clone(),
            ..Default::default()
        };
        for record in &variant.data {
            match record {
                DataRecord::Schema(schema) => {
                    contents.schemas.insert(schema.id, schema.clone());
                }
                DataRecord::Channel(channel) => {
                    contents.channels.insert(channel.id, channel.clone());
                }
                DataRecord::Message(message) => contents.messages.push(message.clone()),
                DataRecord::Attachment(attachment) => contents.attachments.push(attachment.clone()),
                DataRecord::Metadata(metadata) => contents.metadata.push(metadata.clone()),
            }
        }
        contents.messages.sort();
        contents
    }

    /// Everything `recording` offers, read through its public API.
    fn read(recording: &Recording) -> anyhow::Result<Self> {
        let report = recording.report();
        let schemas = recording
            .schemas()
            .map(|s| {
                let schema = Schema {
                    id: s.id,
                    name: s.name.clone(),
                    encoding: s.encoding.clone(),
                    data: s.data.to_vec(),
                };
                (s.id, schema)
            })
            .collect();
        let channels = recording
            .channels()
            .iter()
            .map(|c| {
                let channel = Channel {
                    id: c.id,
                    schema_id: c.schema_id,
                    topic: c.topic.clone(),
                    message_encoding: c.message_encoding.clone(),
                    metadata: c.metadata.clone(),
                };
                (c.id, channel)
            })
            .collect();
        let mut messages = Vec::new();
        for message in recording.all_messages() {
            let raw = recording.read(&message)?;
            messages.push(Message {
                log_time: raw.log_time_ns,
                channel_id: raw.channel.id,
                sequence: raw.sequence,
                publish_time: raw.publish_time_ns,
                data: raw.data.to_vec(),
            });
        }
        messages.sort();
        let mut attachments = Vec::new();
        for info in recording.attachments() {
            let data = recording.attachment_data(info)?.to_vec();
            anyhow::ensure!(
                info.data_len == data.len() as u64,
                "attachment {:?} says {} bytes, its data has {}",
                info.name,
                info.data_len,
                data.len()
            );
            attachments.push(Attachment {
                name: info.name.clone(),
                media_type: info.media_type.clone(),
                log_time: info.log_time_ns,
                create_time: info.create_time_ns,
                data,
            });
        }
        let metadata = recording
            .metadata()
            .iter()
            .map(|m| Metadata { name: m.name.clone(), metadata: m.metadata.clone() })
            .collect();
        Ok(Self {
            profile: report.profile.clone(),
            library: report.library.clone(),
            schemas,
            channels,
            messages,
            attachments,
            metadata,
        })
    }

    /// One line per part that differs from `expected`.
    fn differences(&self, expected: &Self) -> Vec<String> {
        let Self { profile, library, schemas, channels, messages, attachments, metadata } = self;
        let mut out = Vec::new();
        let mut compare = |part: &str, ours: String, theirs: String| {
            if ours != theirs {
                out.push(format!("{part}: read {ours}, expected {theirs}"));
            }
        };
        compare("header profile", format!("{profile:?}"), format!("{:?}", expected.profile));
        compare("header library", format!("{library:?}"), format!("{:?}", expected.library));
        compare("schemas", format!("{:?}", schemas.values()), format!("{:?}", expected.schemas.values()));
        compare("channels", format!("{:?}", channels.values()), format!("{:?}", expected.channels.values()));
        compare("messages", format!("{messages:?}"), format!("{:?}", expected.messages));
        compare("attachments", format!("{attachments:?}"), format!("{:?}", expected.attachments));
        compare("metadata", format!("{metadata:?}"), format!("{:?}", expected.metadata));
        out
    }
}

/// The two ways a file is opened.
const PATHS: [(&str, OpenOptions); 2] = [
    ("indexed", OpenOptions { strict: false, force_linear_scan: false }),
    ("linear", OpenOptions { strict: true, force_linear_scan: true }),
];

/// How the indexed path must have opened `variant`: from the summary alone only when its chunk indexes
/// and message indexes locate every message and it repeats every definition the messages need; with a
/// summary that lacks any of these, summary plus the data section; without a summary, linearly.
fn expected_indexed_by(variant: &Variant) -> IndexedBy {
    use corpus::Feature::*;
    let has_summary =
        [RepeatedSchemas, RepeatedChannels, Statistics, ChunkIndex, AttachmentIndex, MetadataIndex]
            .into_iter()
            .any(|f| variant.has(f));
    let has = |kind: fn(&DataRecord) -> bool| variant.data.iter().any(kind);
    let messages = has(|r| matches!(r, DataRecord::Message(_)));
    let channels = has(|r| matches!(r, DataRecord::Channel(_)));
    let schemas = has(|r| matches!(r, DataRecord::Schema(_)));
    let all_from_summary = if variant.has(Chunks) {
        variant.has(ChunkIndex)
            && variant.has(MessageIndex)
            && (!channels || variant.has(RepeatedChannels))
            && (!schemas || variant.has(RepeatedSchemas))
    } else {
        !messages
    };
    match (has_summary, all_from_summary) {
        (false, _) => IndexedBy::Linear,
        (true, true) => IndexedBy::Summary,
        (true, false) => IndexedBy::SummaryAndScan,
    }
}

/// Every difference for one variant: its file name, the generator proof, then each opening path.
fn check_variant(variant: &Variant, base: &str) -> Vec<String> {
    let mut failures = Vec::new();
    let expected_label = variant.expected_label(base);
    if variant.label != expected_label {
        failures.push(format!("features say the file should be {expected_label}"));
    }
    let bytes = generate::mcap_bytes(variant);
    failures.extend(replay::differences(variant, &bytes).into_iter().map(|d| format!("generator: {d}")));

    let expected = Contents::expected(variant);
    for (path, options) in PATHS {
        let recording = match Recording::from_bytes(bytes.clone(), options) {
            Ok(recording) => recording,
            Err(err) => {
                failures.push(format!("{path}: open failed: {err}"));
                continue;
            }
        };
        match Contents::read(&recording) {
            Ok(read) => {
                failures.extend(read.differences(&expected).into_iter().map(|d| format!("{path}: {d}")))
            }
            Err(err) => failures.push(format!("{path}: reading failed: {err:#}")),
        }
        // After reading: the report includes damage found while reading.
        let report = recording.report();
        if !report.damage.is_empty() {
            failures.push(format!("{path}: damage reported: {:?}", report.damage));
        }
        let expected_by =
            if options.force_linear_scan { IndexedBy::Linear } else { expected_indexed_by(variant) };
        if report.indexed_by != expected_by {
            failures.push(format!("{path}: indexed by {}, expected {expected_by}", report.indexed_by));
        }
    }
    failures
}

#[test]
fn every_conformance_variant_reads_back_exactly_on_both_paths() -> anyhow::Result<()> {
    let root = corpus::root();
    let paths = corpus::variant_paths(&root)?;
    let mut failures = Vec::new();
    for path in &paths {
        let base = path.parent().and_then(|p| p.file_name()).map(|n| n.to_string_lossy().into_owned());
        let result = Variant::load(path).map(|variant| check_variant(&variant, &base.unwrap_or_default()));
        let label = path.strip_prefix(&root).unwrap_or(path).display().to_string();
        match result {
            Ok(differences) => failures.extend(differences.into_iter().map(|d| format!("{label}: {d}"))),
            Err(err) => failures.push(format!("{label}: {err:#}")),
        }
    }
    anyhow::ensure!(
        paths.len() == VARIANTS,
        "{} variants found under {}, expected {VARIANTS}",
        paths.len(),
        root.display()
    );
    anyhow::ensure!(
        failures.is_empty(),
        "{} failures over {} variants:\n{}",
        failures.len(),
        paths.len(),
        failures.join("\n")
    );
    Ok(())
}
