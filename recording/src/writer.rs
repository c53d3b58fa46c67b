//! Writing ROS 2 MCAP recordings: typed messages as CDR with full `ros2msg` schemas, metadata, attachments,
//! atomic output (temp file + rename) and copy-and-add of an existing recording. Never modifies its input.

use std::borrow::Cow;
use std::collections::{BTreeMap, HashMap};
use std::fs::File;
use std::io::BufWriter;
use std::path::{Path, PathBuf};
use std::sync::Arc;

use mcap::records::{MessageHeader, Metadata};

use crate::file::{OpenOptions, Recording, SchemaInfo};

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

/// Copies every record of the recording `input` (an MCAP file or a rosbag2 bag folder) that a reader needs
/// (schemas, channels, messages with their sequences and times, attachments, metadata) into a new recording
/// at `output`, keeping the input's profile, and returns the unfinished writer so the caller can add
/// channels, messages and metadata before [`RecordingWriter::finish`]. Indexes and statistics are rebuilt.
/// Messages are copied in log-time order. Channel and schema ids are kept for a single file; the parts of a
/// bag number theirs independently, so a bag's are renumbered. Private records (opcode >= 0x80) are not
/// copied: the reader does not keep them.
///
/// The input is read through [`Recording`](crate::file::Recording), strictly: a damaged input is an error
/// (a copy of part of a recording would pass for the whole).
///
/// Channels whose topic is in `drop_topics` are left out (to replace, say, an older prediction).
/// `on_message` is called after each copied message, so new messages can be interleaved in time
/// (e.g. a prediction right after its panorama). The input is only read, and `output` must differ from it.
pub fn copy_and_add<F>(
    input: &Path,
    output: &Path,
    options: &WriterOptions,
    drop_topics: &[&str],
    on_message: F,
) -> Result<RecordingWriter>
where
    F: FnMut(&mcap::Message<'_>, &mut RecordingWriter) -> Result<()>,
{
    copy_rewrite_and_add(input, output, options, drop_topics, &mut |_, _| Ok(None), on_message)
}

/// [`copy_and_add`] with some messages' bytes replaced: `rewrite(channel, data)` returns the new bytes of a
/// message of input channel `channel`, or `None` to copy it as it is (log and publish times are kept).
pub fn copy_rewrite_and_add<F>(
    input: &Path,
    output: &Path,
    options: &WriterOptions,
    drop_topics: &[&str],
    rewrite: &mut dyn FnMut(&crate::file::ChannelInfo, &[u8]) -> Result<Option<Vec<u8>>>,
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
    let recording = Recording::open_with(input, OpenOptions { strict: true, force_linear_scan: false })?;
    let profile = recording.report().profile;
    let mut copier = Copier {
        writer: RecordingWriter::create_with_profile(output, options, &profile)?,
        drop_topics,
        schemas: Vec::new(),
        channels: Vec::new(),
    };
    // Register every schema and channel first, so that channels the callback adds never take an id that
    // the input uses.
    let renumber = recording.bag().is_some();
    for (position, channel) in recording.channels().iter().enumerate() {
        let id = if renumber { position as u16 + 1 } else { channel.id };
        copier.channel(channel, id, renumber)?;
    }
    for metadata in recording.metadata() {
        copier.writer.mcap()?.write_metadata(metadata)?;
    }
    for attachment in recording.attachments() {
        let data = recording.attachment_data(attachment)?;
        copier.writer.mcap()?.attach(&mcap::Attachment {
            log_time: attachment.log_time_ns,
            create_time: attachment.create_time_ns,
            name: attachment.name.clone(),
            media_type: attachment.media_type.clone(),
            data: Cow::Borrowed(data),
        })?;
    }
    for message in recording.all_messages() {
        let Some(channel) = copier.channels[message.channel as usize].clone() else { continue };
        let raw = recording.read(&message)?;
        let replaced = match recording.channels().get(message.channel as usize) {
            Some(input_channel) => rewrite(input_channel, &raw.data)?,
            None => None,
        };
        let data: &[u8] = replaced.as_deref().unwrap_or(&raw.data);
        let header = MessageHeader {
            channel_id: channel.id,
            sequence: raw.sequence,
            log_time: raw.log_time_ns,
            publish_time: raw.publish_time_ns,
        };
        let w = &mut copier.writer;
        w.mcap()?.write_to_known_channel(&header, data)?;
        if let Some(info) = w.channels.get_mut(&channel.topic)
            && info.id == channel.id
        {
            info.next_sequence = info.next_sequence.max(raw.sequence.wrapping_add(1));
        }
        let message = mcap::Message {
            channel,
            sequence: raw.sequence,
            log_time: raw.log_time_ns,
            publish_time: raw.publish_time_ns,
            data: Cow::Borrowed(data),
        };
        on_message(&message, w)?;
    }
    Ok(copier.writer)
}

/// The copy in progress: the output, and per input channel (by position) the output's channel (`None`:
/// dropped).
struct Copier<'d> {
    writer: RecordingWriter,
    drop_topics: &'d [&'d str],
    /// Input schemas already written, with their output id.
    schemas: Vec<(Arc<SchemaInfo>, Arc<mcap::Schema<'static>>)>,
    channels: Vec<Option<ChannelArc>>,
}

impl Copier<'_> {
    /// Writes `channel` (and its schema, the first time) under `id`; `renumber` numbers schemas anew too.
    fn channel(&mut self, channel: &crate::file::ChannelInfo, id: u16, renumber: bool) -> Result<()> {
        if self.drop_topics.contains(&channel.topic.as_str()) {
            self.channels.push(None);
            return Ok(());
        }
        let schema = match &channel.schema {
            None => None,
            Some(info) => Some(match self.schemas.iter().find(|(known, _)| known == info) {
                Some((_, schema)) => schema.clone(),
                None => {
                    let schema_id = if renumber { self.schemas.len() as u16 + 1 } else { info.id };
                    self.writer.mcap()?.add_schema_with_id(
                        schema_id,
                        &info.name,
                        &info.encoding,
                        &info.data,
                    )?;
                    let schema = Arc::new(mcap::Schema {
                        id: schema_id,
                        name: info.name.clone(),
                        encoding: info.encoding.clone(),
                        data: Cow::Owned(info.data.to_vec()),
                    });
                    self.schemas.push((info.clone(), schema.clone()));
                    schema
                }
            }),
        };
        let schema_id = schema.as_ref().map_or(0, |s| s.id);
        let w = &mut self.writer;
        w.mcap()?.add_channel_with_id(
            id,
            schema_id,
            &channel.topic,
            &channel.message_encoding,
            &channel.metadata,
        )?;
        if !w.channels.contains_key(&channel.topic) {
            let schema_name = schema.as_ref().map_or(String::new(), |s| s.name.clone());
            if let Some(schema) = &schema {
                w.schema_ids.entry(schema.name.clone()).or_insert(schema.id);
            }
            w.channels.insert(channel.topic.clone(), ChannelInfo { id, schema_name, next_sequence: 0 });
        }
        self.channels.push(Some(Arc::new(mcap::Channel {
            id,
            topic: channel.topic.clone(),
            schema,
            message_encoding: channel.message_encoding.clone(),
            metadata: channel.metadata.clone(),
        })));
        Ok(())
    }
}
