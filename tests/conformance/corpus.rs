//! The MCAP conformance corpus (`tests/fixtures/mcap-conformance`): each variant's JSON, read into its
//! feature set, the records its data section holds (typed) and its whole record list (as JSON, for the proof).

use std::{
    collections::{BTreeMap, BTreeSet},
    path::{Path, PathBuf},
};

use anyhow::{Context as _, bail};
use serde_json::Value;

/// A writer feature of `generate-inputs.ts` (`TestFeatures` in the corpus's `variants/types.ts`).
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord)]
pub enum Feature {
    Chunks,
    MessageIndex,
    Statistics,
    RepeatedSchemas,
    RepeatedChannels,
    AttachmentIndex,
    MetadataIndex,
    ChunkIndex,
    SummaryOffset,
    Pad,
}

impl Feature {
    /// The short names variants are named and listed by.
    const CODES: [(&str, Feature); 10] = [
        ("ch", Feature::Chunks),
        ("mx", Feature::MessageIndex),
        ("st", Feature::Statistics),
        ("rsh", Feature::RepeatedSchemas),
        ("rch", Feature::RepeatedChannels),
        ("ax", Feature::AttachmentIndex),
        ("mdx", Feature::MetadataIndex),
        ("chx", Feature::ChunkIndex),
        ("sum", Feature::SummaryOffset),
        ("pad", Feature::Pad),
    ];

    fn from_code(code: &str) -> anyhow::Result<Self> {
        Self::CODES
            .iter()
            .find(|(c, _)| *c == code)
            .map(|(_, feature)| *feature)
            .with_context(|| format!("unknown feature {code:?}"))
    }
}

#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Schema {
    pub id: u16,
    pub name: String,
    pub encoding: String,
    pub data: Vec<u8>,
}

#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Channel {
    pub id: u16,
    pub schema_id: u16,
    pub topic: String,
    pub message_encoding: String,
    pub metadata: BTreeMap<String, String>,
}

#[derive(Clone, Debug, PartialEq, Eq, PartialOrd, Ord)]
pub struct Message {
    // Field order is the comparison order: (log_time, channel id, sequence), as messages are matched.
    pub log_time: u64,
    pub channel_id: u16,
    pub sequence: u32,
    pub publish_time: u64,
    pub data: Vec<u8>,
}

#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Attachment {
    pub name: String,
    pub media_type: String,
    pub log_time: u64,
    pub create_time: u64,
    pub data: Vec<u8>,
}

#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Metadata {
    pub name: String,
    pub metadata: BTreeMap<String, String>,
}

/// One record of a variant's data section, the input `generate-inputs.ts` builds the file from.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum DataRecord {
    Schema(Schema),
    Channel(Channel),
    Message(Message),
    Attachment(Attachment),
    Metadata(Metadata),
}

/// A conformance variant: `<base>/<name>.json`.
#[derive(Clone, Debug)]
pub struct Variant {
    /// `<base>/<name>.json`, for messages.
    pub label: String,
    pub features: BTreeSet<Feature>,
    pub header_profile: String,
    pub header_library: String,
    /// The records before DataEnd, Header excluded, in file order.
    pub data: Vec<DataRecord>,
    /// Every record a streamed reader yields (chunks flattened, message indexes skipped), as in the JSON.
    pub records: Vec<Value>,
}

/// The corpus folder.
pub fn root() -> PathBuf {
    hpano_tests::fixture("mcap-conformance")
}

/// Every `<base>/<name>.json` under `root`, sorted.
pub fn variant_paths(root: &Path) -> anyhow::Result<Vec<PathBuf>> {
    let mut paths = Vec::new();
    for base in std::fs::read_dir(root).with_context(|| root.display().to_string())? {
        let base = base?.path();
        if !base.is_dir() {
            continue;
        }
        for file in std::fs::read_dir(&base)? {
            let file = file?.path();
            if file.extension().is_some_and(|ext| ext == "json") {
                paths.push(file);
            }
        }
    }
    paths.sort();
    Ok(paths)
}

impl Variant {
    pub fn load(path: &Path) -> anyhow::Result<Self> {
        let label = path.strip_prefix(root()).unwrap_or(path).to_string_lossy().into_owned();
        let text = std::fs::read_to_string(path).with_context(|| label.clone())?;
        let json: Value = serde_json::from_str(&text).with_context(|| label.clone())?;
        Self::from_json(label.clone(), json).with_context(|| label)
    }

    fn from_json(label: String, json: Value) -> anyhow::Result<Self> {
        let codes = json["meta"]["variant"]["features"].as_array().context("no meta.variant.features")?;
        let features = codes
            .iter()
            .map(|c| Feature::from_code(c.as_str().unwrap_or_default()))
            .collect::<Result<_, _>>()?;
        let records = json["records"].as_array().context("no records")?.clone();

        let mut header = None;
        let mut data = Vec::new();
        for record in &records {
            let fields = Fields::of(record)?;
            match fields.kind {
                "Header" => header = Some((fields.string("profile")?, fields.string("library")?)),
                "DataEnd" => break,
                kind => data.push(fields.data_record(kind)?),
            }
        }
        let (header_profile, header_library) = header.context("no Header record")?;
        Ok(Self { label, features, header_profile, header_library, data, records })
    }

    pub fn has(&self, feature: Feature) -> bool {
        self.features.contains(&feature)
    }

    /// The file name `generate-inputs.ts` gives this variant: base name, then the sorted feature codes.
    pub fn expected_label(&self, base: &str) -> String {
        let mut codes: Vec<&str> =
            Feature::CODES.iter().filter(|(_, f)| self.has(*f)).map(|(code, _)| *code).collect();
        codes.sort_unstable();
        let name = std::iter::once(base).chain(codes).collect::<Vec<_>>().join("-");
        format!("{base}/{name}.json")
    }
}

/// One JSON record: `{"type": KIND, "fields": [[name, value], ...]}`. Numbers are decimal strings.
#[derive(Debug)]
struct Fields<'a> {
    kind: &'a str,
    fields: &'a [Value],
}

impl<'a> Fields<'a> {
    fn of(record: &'a Value) -> anyhow::Result<Self> {
        let kind = record["type"].as_str().context("record without type")?;
        let fields = record["fields"].as_array().context("record without fields")?;
        Ok(Self { kind, fields })
    }

    fn get(&self, name: &str) -> anyhow::Result<&'a Value> {
        self.fields
            .iter()
            .find(|pair| pair[0] == name)
            .map(|pair| &pair[1])
            .with_context(|| format!("{} has no field {name:?}", self.kind))
    }

    fn string(&self, name: &str) -> anyhow::Result<String> {
        self.get(name)?
            .as_str()
            .map(str::to_owned)
            .with_context(|| format!("{}.{name} is not a string", self.kind))
    }

    fn number<T: std::str::FromStr>(&self, name: &str) -> anyhow::Result<T> {
        let text = self.string(name)?;
        text.parse()
            .map_err(|_| anyhow::anyhow!("{}.{name} = {text:?} is not a number of its type", self.kind))
    }

    fn bytes(&self, name: &str) -> anyhow::Result<Vec<u8>> {
        let list =
            self.get(name)?.as_array().with_context(|| format!("{}.{name} is not a list", self.kind))?;
        list.iter()
            .map(|byte| {
                byte.as_str().and_then(|s| s.parse().ok()).context("a byte that is not a decimal string")
            })
            .collect()
    }

    fn string_map(&self, name: &str) -> anyhow::Result<BTreeMap<String, String>> {
        let map =
            self.get(name)?.as_object().with_context(|| format!("{}.{name} is not a map", self.kind))?;
        map.iter()
            .map(|(key, value)| {
                Ok((key.clone(), value.as_str().context("a non-string map value")?.to_owned()))
            })
            .collect()
    }

    fn data_record(&self, kind: &str) -> anyhow::Result<DataRecord> {
        Ok(match kind {
            "Schema" => DataRecord::Schema(Schema {
                id: self.number("id")?,
                name: self.string("name")?,
                encoding: self.string("encoding")?,
                data: self.bytes("data")?,
            }),
            "Channel" => DataRecord::Channel(Channel {
                id: self.number("id")?,
                schema_id: self.number("schema_id")?,
                topic: self.string("topic")?,
                message_encoding: self.string("message_encoding")?,
                metadata: self.string_map("metadata")?,
            }),
            "Message" => DataRecord::Message(Message {
                log_time: self.number("log_time")?,
                channel_id: self.number("channel_id")?,
                sequence: self.number("sequence")?,
                publish_time: self.number("publish_time")?,
                data: self.bytes("data")?,
            }),
            "Attachment" => DataRecord::Attachment(Attachment {
                name: self.string("name")?,
                media_type: self.string("media_type")?,
                log_time: self.number("log_time")?,
                create_time: self.number("create_time")?,
                data: self.bytes("data")?,
            }),
            "Metadata" => DataRecord::Metadata(Metadata {
                name: self.string("name")?,
                metadata: self.string_map("metadata")?,
            }),
            other => bail!("{other} record in the data section"),
        })
    }
}
