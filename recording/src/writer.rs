//! Writing ROS 2 MCAP recordings: typed messages as CDR with full `ros2msg` schemas, metadata, attachments,
//! atomic output (temp file + rename) and copy-and-add of an existing recording. Never modifies its input.

use std::borrow::Cow;
use std::collections::{BTreeMap, HashMap, HashSet};
use std::fs::File;
use std::io::BufWriter;
use std::path::{Path, PathBuf};
use std::sync::Arc;

use mcap::records::{MessageHeader, Metadata, Record};

use crate::msgs::cdr::CdrWriter;
use crate::msgs::ros2::Ros2Message;
use crate::msgs::schemas;
use crate::{Error, Result};

/// The MCAP header profile of the recordings we write.
pub const PROFILE: &str = "ros2";

/// The MCAP header library string of the recordings we write.
pub const LIBRARY: &str = concat!("hpano-recording/", env!("CARGO_PKG_VERSION"));

/// How the MCAP container is written.
#[derive(Clone, Debug)]
pub struct WriterOptions {
    pub library: String,
    /// Chunk compression (zstd by default; none in the browser build, which has no zstd encoder).
    pub compression: Option<mcap::Compression>,
    /// Target uncompressed chunk size, bytes.
    pub chunk_size: u64,
    /// zstd worker threads; 0 compresses on the calling thread.
    pub compression_threads: u32,
}

impl Default for WriterOptions {
    fn default() -> Self {
        Self {
            library: LIBRARY.to_owned(),
            #[cfg(not(target_arch = "wasm32"))]
            compression: Some(mcap::Compression::Zstd),
            #[cfg(target_arch = "wasm32")]
            compression: None,
            chunk_size: mcap::WriteOptions::DEFAULT_CHUNK_SIZE,
            compression_threads: 0,
        }
    }
}

#[derive(Debug)]
struct ChannelInfo {
    id: u16,
    schema_name: String,
    next_sequence: u32,
}

/// A channel of a copied input, as handed to the `copy_and_add` callback.
type ChannelArc = Arc<mcap::Channel<'static>>;

/// Writes one MCAP file atomically: everything goes to `<out>.tmp-<pid>`, which [`finish`](Self::finish)
/// renames to `<out>`. Dropping the writer without `finish` deletes the temp file, so a half-written
/// recording never appears under the final name.
///
/// The output depends only on the calls made (no wall-clock time, single-threaded compression by default):
/// the same calls give a byte-identical file.
pub struct RecordingWriter {
    mcap: Option<mcap::Writer<BufWriter<File>>>,
    tmp_path: PathBuf,
    final_path: PathBuf,
    /// Schema name -> id, for the types we write.
    schema_ids: HashMap<String, u16>,
    channels: HashMap<String, ChannelInfo>,
    cdr: CdrWriter,
}

impl std::fmt::Debug for RecordingWriter {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("RecordingWriter")
            .field("tmp_path", &self.tmp_path)
            .field("final_path", &self.final_path)
            .field("channels", &self.channels)
            .finish_non_exhaustive()
    }
}

fn tmp_path_for(path: &Path) -> Result<PathBuf> {
    let name = path.file_name().ok_or_else(|| Error::InvalidValue {
        what: "output path (needs a file name)".into(),
        value: path.display().to_string(),
    })?;
    let mut tmp = name.to_os_string();
    tmp.push(format!(".tmp-{}", std::process::id()));
    Ok(path.with_file_name(tmp))
}

impl RecordingWriter {
    /// Starts a ROS 2 recording at `path` with the default options.
    pub fn create(path: impl AsRef<Path>) -> Result<Self> {
        Self::create_with(path, &WriterOptions::default())
    }

    pub fn create_with(path: impl AsRef<Path>, options: &WriterOptions) -> Result<Self> {
        Self::create_with_profile(path.as_ref(), options, PROFILE)
    }

    fn create_with_profile(path: &Path, options: &WriterOptions, profile: &str) -> Result<Self> {
        let final_path = path.to_path_buf();
        let tmp_path = tmp_path_for(path)?;
        let file = File::create(&tmp_path).map_err(|e| Error::io(&tmp_path, e))?;
        let mcap_options = mcap::WriteOptions::new()
            .profile(profile)
            .library(options.library.clone())
            .compression(options.compression)
            .chunk_size(Some(options.chunk_size));
        #[cfg(not(target_arch = "wasm32"))]
        let mcap_options = mcap_options.compression_threads(options.compression_threads);
        // From here on, Drop removes the temp file if anything fails.
        let mut writer = Self {
            mcap: None,
            tmp_path,
            final_path,
            schema_ids: HashMap::new(),
            channels: HashMap::new(),
            cdr: CdrWriter::with_capacity(1 << 16),
        };
        writer.mcap = Some(mcap_options.create(BufWriter::with_capacity(1 << 20, file))?);
        Ok(writer)
    }

    /// The path the recording gets on [`finish`](Self::finish).
    pub fn path(&self) -> &Path {
        &self.final_path
    }

    /// The temp file being written.
    pub fn tmp_path(&self) -> &Path {
        &self.tmp_path
    }

    fn mcap(&mut self) -> Result<&mut mcap::Writer<BufWriter<File>>> {
        self.mcap.as_mut().ok_or_else(|| Error::WriterFinished)
    }

    fn schema_id(&mut self, name: &str, encoding: &str, data: &[u8]) -> Result<u16> {
        if let Some(&id) = self.schema_ids.get(name) {
            return Ok(id);
        }
        let id = self.mcap()?.add_schema(name, encoding, data)?;
        self.schema_ids.insert(name.to_owned(), id);
        Ok(id)
    }

    /// Declares `topic` with message type `M` (and channel metadata such as rosbag2's
    /// `offered_qos_profiles`). [`write`](Self::write) declares topics on first use; call this first only to
    /// give metadata or to have a channel without messages. Returns the channel id.
    pub fn add_channel<M: Ros2Message>(
        &mut self,
        topic: &str,
        metadata: &BTreeMap<String, String>,
    ) -> Result<u16> {
        self.add_raw_channel(
            topic,
            M::SCHEMA_NAME,
            schemas::SCHEMA_ENCODING,
            M::schema_text().as_bytes(),
            schemas::MESSAGE_ENCODING,
            metadata,
        )
    }

    /// Declares a channel of any type and encoding. A topic keeps one type: declaring it again with the same
    /// schema name returns the existing channel, with another is an error.
    pub fn add_raw_channel(
        &mut self,
        topic: &str,
        schema_name: &str,
        schema_encoding: &str,
        schema_data: &[u8],
        message_encoding: &str,
        metadata: &BTreeMap<String, String>,
    ) -> Result<u16> {
        if let Some(channel) = self.channels.get(topic) {
            if channel.schema_name != schema_name {
                return Err(Error::InvalidValue {
                    what: format!("topic {topic:?} already carries {}", channel.schema_name),
                    value: schema_name.to_owned(),
                });
            }
            return Ok(channel.id);
        }
        let schema_id = self.schema_id(schema_name, schema_encoding, schema_data)?;
        let id = self.mcap()?.add_channel(schema_id, topic, message_encoding, metadata)?;
        self.channels.insert(
            topic.to_owned(),
            ChannelInfo { id, schema_name: schema_name.to_owned(), next_sequence: 0 },
        );
        Ok(id)
    }

    /// Writes `msg` on `topic` at `log_time_ns` (also its publish time).
    pub fn write<M: Ros2Message>(&mut self, topic: &str, msg: &M, log_time_ns: u64) -> Result<()> {
        self.add_channel::<M>(topic, &BTreeMap::new())?;
        let mut cdr = std::mem::take(&mut self.cdr);
        cdr.clear();
        let result = msg
            .encode(&mut cdr)
            .and_then(|()| self.write_bytes(topic, cdr.as_bytes(), log_time_ns, log_time_ns));
        self.cdr = cdr;
        result
    }

    /// Writes already-encoded message bytes on a declared topic.
    pub fn write_bytes(
        &mut self,
        topic: &str,
        data: &[u8],
        log_time_ns: u64,
        publish_time_ns: u64,
    ) -> Result<()> {
        let channel =
            self.channels.get_mut(topic).ok_or_else(|| Error::MissingTopic { topic: topic.to_owned() })?;
        let header = MessageHeader {
            channel_id: channel.id,
            sequence: channel.next_sequence,
            log_time: log_time_ns,
            publish_time: publish_time_ns,
        };
        channel.next_sequence = channel.next_sequence.wrapping_add(1);
        self.mcap()?.write_to_known_channel(&header, data)?;
        Ok(())
    }

    /// A metadata record (e.g. `hpano.truth`).
    pub fn write_metadata(&mut self, name: &str, metadata: BTreeMap<String, String>) -> Result<()> {
        self.mcap()?.write_metadata(&Metadata { name: name.to_owned(), metadata })?;
        Ok(())
    }

    /// An attachment; its create time is `log_time_ns` too (no wall clock in our files).
    pub fn attach(&mut self, name: &str, media_type: &str, log_time_ns: u64, data: &[u8]) -> Result<()> {
        self.mcap()?.attach(&mcap::Attachment {
            log_time: log_time_ns,
            create_time: log_time_ns,
            name: name.to_owned(),
            media_type: media_type.to_owned(),
            data: Cow::Borrowed(data),
        })?;
        Ok(())
    }

    /// Writes the summary, syncs the file and renames it to its final name. Returns the final path.
    pub fn finish(mut self) -> Result<PathBuf> {
        let mut mcap = self.mcap.take().ok_or_else(|| Error::WriterFinished)?;
        mcap.finish()?;
        let file = mcap.into_inner().into_inner().map_err(|e| Error::io(&self.tmp_path, e.into_error()))?;
        file.sync_all().map_err(|e| Error::io(&self.tmp_path, e))?;
        // Closed before the rename (on wasm32 `File` has nothing to close).
        #[cfg_attr(target_arch = "wasm32", allow(clippy::drop_non_drop))]
        drop(file);
        std::fs::rename(&self.tmp_path, &self.final_path).map_err(|e| Error::io(&self.final_path, e))?;
        // Renamed: nothing left for Drop to clean up.
        self.tmp_path = PathBuf::new();
        Ok(std::mem::take(&mut self.final_path))
    }
}

impl Drop for RecordingWriter {
    /// An unfinished writer is abandoned: its temp file is deleted (the final path is never touched).
    fn drop(&mut self) {
        if let Some(mcap) = self.mcap.take() {
            // into_inner skips writing a summary for a file we are about to delete.
            drop(mcap.into_inner());
        }
        if !self.tmp_path.as_os_str().is_empty() {
            // Nothing to report to: the temp file either goes or stays as `<out>.tmp-<pid>`, never `<out>`.
            std::fs::remove_file(&self.tmp_path).ok();
        }
    }
}

/// Whether `a` and `b` name the same file (`b` may not exist yet).
fn same_file(a: &Path, b: &Path) -> bool {
    let canonical = |p: &Path| -> Option<PathBuf> {
        if let Ok(c) = p.canonicalize() {
            return Some(c);
        }
        let parent = match p.parent() {
            Some(parent) if !parent.as_os_str().is_empty() => parent.canonicalize().ok()?,
            _ => std::env::current_dir().ok()?,
        };
        Some(parent.join(p.file_name()?))
    };
    matches!((canonical(a), canonical(b)), (Some(x), Some(y)) if x == y)
}

/// Copies every record of the MCAP `input` that a reader needs (schemas, channels, messages with their ids,
/// sequences and times, attachments, metadata, private records) into a new recording at `output`, keeping
/// the input's profile, and returns the unfinished writer so the caller can add channels, messages and
/// metadata before [`RecordingWriter::finish`]. Indexes and statistics are rebuilt.
///
/// Channels whose topic is in `drop_topics` are left out (to replace, say, an older prediction).
/// `on_message` is called after each copied message, so new messages can be interleaved in time
/// (e.g. a prediction right after its panorama). The input is only read, and `output` must differ from it.
pub fn copy_and_add<F>(
    input: &Path,
    output: &Path,
    options: &WriterOptions,
    drop_topics: &[&str],
    mut on_message: F,
) -> Result<RecordingWriter>
where
    F: FnMut(&mcap::Message<'_>, &mut RecordingWriter) -> Result<()>,
{
    if same_file(input, output) {
        return Err(Error::InvalidValue {
            what: "copy output (must differ from the input, which is never modified)".into(),
            value: output.display().to_string(),
        });
    }
    let file = File::open(input).map_err(|e| Error::io(input, e))?;
    // SAFETY: the map is only read; like every mmap-based reader we rely on nobody truncating the input
    // while we copy it.
    let map = unsafe { memmap2::Mmap::map(&file) }.map_err(|e| Error::io(input, e))?;
    if map.is_empty() {
        return Err(Error::EmptyFile { path: input.to_path_buf() });
    }

    let mut records = mcap::read::ChunkFlattener::new(&map)?;
    let profile = match records.next() {
        Some(Ok(Record::Header(header))) => header.profile,
        Some(Err(e)) => return Err(e.into()),
        _ => return Err(Error::NotMcap { found: map.iter().take(8).copied().collect() }),
    };
    let mut copier = Copier {
        writer: RecordingWriter::create_with_profile(output, options, &profile)?,
        drop_topics,
        schemas_by_id: HashMap::new(),
        channels_by_id: HashMap::new(),
        dropped: HashSet::new(),
    };
    // Register the input's schemas and channels first, so that channels the callback adds never take
    // an id that a later record of the input uses.
    let (schemas, channels) = input_schemas_and_channels(&map)?;
    for schema in &schemas {
        copier.schema(schema.id, &schema.name, &schema.encoding, &schema.data)?;
    }
    for channel in channels {
        copier.channel(channel)?;
    }

    for record in records {
        let Copier { writer: w, channels_by_id, dropped, .. } = &mut copier;
        match record? {
            Record::Schema { header, data } => {
                copier.schema(header.id, &header.name, &header.encoding, &data)?
            }
            Record::Channel(channel) => copier.channel(channel)?,
            Record::Message { header, data } => {
                if dropped.contains(&header.channel_id) {
                    continue;
                }
                w.mcap()?.write_to_known_channel(&header, &data)?;
                let channel = channels_by_id
                    .get(&header.channel_id)
                    .ok_or(mcap::McapError::UnknownChannel(header.sequence, header.channel_id))?;
                if let Some(info) = w.channels.get_mut(&channel.topic)
                    && info.id == channel.id
                {
                    info.next_sequence = info.next_sequence.max(header.sequence.wrapping_add(1));
                }
                let message = mcap::Message {
                    channel: channel.clone(),
                    sequence: header.sequence,
                    log_time: header.log_time,
                    publish_time: header.publish_time,
                    data,
                };
                on_message(&message, w)?;
            }
            Record::Attachment { header, data, .. } => {
                w.mcap()?.attach(&mcap::Attachment {
                    log_time: header.log_time,
                    create_time: header.create_time,
                    name: header.name,
                    media_type: header.media_type,
                    data,
                })?;
            }
            Record::Metadata(metadata) => w.mcap()?.write_metadata(&metadata)?,
            Record::Unknown { opcode, data } if opcode >= 0x80 => {
                w.mcap()?.write_private_record(opcode, &data, Default::default())?;
            }
            // Chunks arrive flattened; indexes, statistics, summary offsets and the footer are rebuilt.
            _ => {}
        }
    }
    Ok(copier.writer)
}

/// The copy in progress: the output and what it knows of the input's schemas and channels.
struct Copier<'d> {
    writer: RecordingWriter,
    drop_topics: &'d [&'d str],
    schemas_by_id: HashMap<u16, Arc<mcap::Schema<'static>>>,
    channels_by_id: HashMap<u16, ChannelArc>,
    dropped: HashSet<u16>,
}

impl Copier<'_> {
    fn schema(&mut self, id: u16, name: &str, encoding: &str, data: &[u8]) -> Result<()> {
        self.writer.mcap()?.add_schema_with_id(id, name, encoding, data)?;
        self.schemas_by_id.entry(id).or_insert_with(|| {
            Arc::new(mcap::Schema {
                id,
                name: name.to_owned(),
                encoding: encoding.to_owned(),
                data: Cow::Owned(data.to_vec()),
            })
        });
        Ok(())
    }

    fn channel(&mut self, channel: mcap::records::Channel) -> Result<()> {
        if self.drop_topics.contains(&channel.topic.as_str()) {
            self.dropped.insert(channel.id);
            return Ok(());
        }
        let schema = match channel.schema_id {
            0 => None,
            id => Some(
                self.schemas_by_id
                    .get(&id)
                    .cloned()
                    .ok_or(mcap::McapError::UnknownSchema(channel.topic.clone(), id))?,
            ),
        };
        let w = &mut self.writer;
        w.mcap()?.add_channel_with_id(
            channel.id,
            channel.schema_id,
            &channel.topic,
            &channel.message_encoding,
            &channel.metadata,
        )?;
        if !w.channels.contains_key(&channel.topic) {
            let schema_name = schema.as_ref().map_or(String::new(), |s| s.name.clone());
            if let Some(schema) = &schema {
                w.schema_ids.entry(schema.name.clone()).or_insert(schema.id);
            }
            w.channels
                .insert(channel.topic.clone(), ChannelInfo { id: channel.id, schema_name, next_sequence: 0 });
        }
        self.channels_by_id.entry(channel.id).or_insert_with(|| {
            Arc::new(mcap::Channel {
                id: channel.id,
                topic: channel.topic,
                schema,
                message_encoding: channel.message_encoding,
                metadata: channel.metadata,
            })
        });
        Ok(())
    }
}

/// Every schema and channel of an MCAP, sorted by id: from its summary, or by reading the whole file
/// when it has none.
fn input_schemas_and_channels(
    map: &[u8],
) -> Result<(Vec<Arc<mcap::Schema<'static>>>, Vec<mcap::records::Channel>)> {
    let mut schemas: BTreeMap<u16, Arc<mcap::Schema<'static>>> = BTreeMap::new();
    let mut channels: BTreeMap<u16, mcap::records::Channel> = BTreeMap::new();
    match mcap::Summary::read(map) {
        Ok(Some(summary)) if !summary.channels.is_empty() => {
            schemas.extend(summary.schemas.iter().map(|(&id, s)| (id, s.clone())));
            channels.extend(summary.channels.iter().map(|(&id, c)| {
                let channel = mcap::records::Channel {
                    id,
                    schema_id: c.schema.as_ref().map_or(0, |s| s.id),
                    topic: c.topic.clone(),
                    message_encoding: c.message_encoding.clone(),
                    metadata: c.metadata.clone(),
                };
                (id, channel)
            }));
        }
        _ => {
            for record in mcap::read::ChunkFlattener::new(map)? {
                match record? {
                    Record::Schema { header, data } => {
                        schemas.entry(header.id).or_insert_with(|| {
                            Arc::new(mcap::Schema {
                                id: header.id,
                                name: header.name,
                                encoding: header.encoding,
                                data: Cow::Owned(data.into_owned()),
                            })
                        });
                    }
                    Record::Channel(channel) => {
                        channels.entry(channel.id).or_insert(channel);
                    }
                    _ => {}
                }
            }
        }
    }
    Ok((schemas.into_values().collect(), channels.into_values().collect()))
}
