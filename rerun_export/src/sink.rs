//! An `.rrd` file written atomically: a Rerun log sink that encodes into `<out>.tmp-<pid>` and renames it to
//! `<out>` only on [`RrdFile::finish`]. Must not be shared between recordings; reports every write error.

use std::fs::File;
use std::io::{BufWriter, Write as _};
use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex, MutexGuard};
use std::time::Duration;

use re_log_encoding::{Encoder, rrd::EncodingOptions};
use rerun::external::re_build_info::CrateVersion;
use rerun::log::LogMsg;
use rerun::sink::{LogSink, SinkFlushError};

use crate::error::{Error, Result};

type FileEncoder = Encoder<BufWriter<File>>;

#[derive(Default)]
struct State {
    encoder: Option<FileEncoder>,
    /// The first failure; later messages are dropped and `finish` reports it.
    error: Option<String>,
}

#[derive(Default)]
struct Shared {
    state: Mutex<State>,
}

impl Shared {
    fn lock(&self) -> MutexGuard<'_, State> {
        // A panic while encoding poisons the lock; the state itself stays consistent (the error is kept).
        self.state.lock().unwrap_or_else(|poisoned| poisoned.into_inner())
    }
}

/// The sink half, owned by the `RecordingStream`.
struct RrdFileSink {
    shared: Arc<Shared>,
}

impl LogSink for RrdFileSink {
    fn send(&self, msg: LogMsg) {
        let mut state = self.shared.lock();
        if state.error.is_some() {
            return;
        }
        let result = match state.encoder.as_mut() {
            Some(encoder) => encoder.append(&msg).map(|_| ()).map_err(|e| e.to_string()),
            None => Err("a message arrived after the file was finished".to_owned()),
        };
        if let Err(err) = result {
            state.error = Some(err);
        }
    }

    fn flush_blocking(&self, _timeout: Duration) -> Result<(), SinkFlushError> {
        let mut state = self.shared.lock();
        if let Some(message) = &state.error {
            return Err(SinkFlushError::Failed { message: message.clone() });
        }
        if let Some(encoder) = state.encoder.as_mut() {
            encoder.flush_blocking().map_err(|e| SinkFlushError::Failed { message: e.to_string() })?;
        }
        Ok(())
    }

    fn defers_finalization_to_shutdown(&self) -> bool {
        true
    }
}

/// The file half: owns the temp file until [`finish`](Self::finish) renames it. Dropping it unfinished
/// (an error, a cancel) deletes the temp file.
pub struct RrdFile {
    shared: Arc<Shared>,
    tmp_path: PathBuf,
    final_path: PathBuf,
    finished: bool,
}

impl std::fmt::Debug for RrdFile {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("RrdFile")
            .field("tmp_path", &self.tmp_path)
            .field("final_path", &self.final_path)
            .finish_non_exhaustive()
    }
}

fn tmp_path_for(path: &Path) -> Result<PathBuf> {
    let name = path.file_name().ok_or_else(|| Error::InvalidOption {
        name: "output path",
        reason: format!("{} has no file name", path.display()),
    })?;
    let mut tmp = name.to_os_string();
    tmp.push(format!(".tmp-{}", std::process::id()));
    Ok(path.with_file_name(tmp))
}

impl RrdFile {
    /// Creates the temp file next to `path` and writes the stream header. Returns the file and the sink
    /// to hand to a `RecordingStream`.
    pub fn create(path: &Path) -> Result<(Self, Box<dyn LogSink>)> {
        let tmp_path = tmp_path_for(path)?;
        let file = File::create(&tmp_path).map_err(|e| Error::io(&tmp_path, e))?;
        let shared = Arc::new(Shared::default());
        let this = Self { shared: shared.clone(), tmp_path, final_path: path.to_owned(), finished: false };
        let encoder = Encoder::new_eager(
            CrateVersion::LOCAL,
            EncodingOptions::PROTOBUF_COMPRESSED,
            BufWriter::with_capacity(1 << 20, file),
        )
        .map_err(|e| this.encode_error(e))?;
        shared.lock().encoder = Some(encoder);
        Ok((this, Box::new(RrdFileSink { shared })))
    }

    fn encode_error(&self, reason: impl ToString) -> Error {
        Error::Encode { path: self.tmp_path.clone(), reason: reason.to_string() }
    }

    /// Writes the footer, syncs and renames the temp file to the output path. Call after the stream was
    /// flushed and dropped. Returns the size of the file.
    pub fn finish(mut self) -> Result<u64> {
        let (encoder, error) = {
            let mut state = self.shared.lock();
            (state.encoder.take(), state.error.take())
        };
        if let Some(reason) = error {
            return Err(self.encode_error(reason));
        }
        let mut encoder = encoder.ok_or_else(|| self.encode_error("the file was already finished"))?;
        encoder.finish().map_err(|e| self.encode_error(e))?;
        let mut writer = encoder.into_inner().map_err(|e| self.encode_error(e))?;
        writer.flush().map_err(|e| Error::io(&self.tmp_path, e))?;
        let file = writer.into_inner().map_err(|e| Error::io(&self.tmp_path, e.into_error()))?;
        file.sync_all().map_err(|e| Error::io(&self.tmp_path, e))?;
        let bytes = file.metadata().map_err(|e| Error::io(&self.tmp_path, e))?.len();
        drop(file);
        std::fs::rename(&self.tmp_path, &self.final_path).map_err(|e| Error::io(&self.final_path, e))?;
        self.finished = true;
        Ok(bytes)
    }
}

impl Drop for RrdFile {
    fn drop(&mut self) {
        if self.finished {
            return;
        }
        // Close the file before removing it; the half-written stream is discarded, not finished.
        if let Some(encoder) = self.shared.lock().encoder.take() {
            drop(encoder.into_inner());
        }
        // Best effort: the error that got us here is what the caller reports.
        std::fs::remove_file(&self.tmp_path).ok();
    }
}
