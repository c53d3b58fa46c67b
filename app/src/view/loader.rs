//! The viewer's background work: opening a recording, decoding + preparing frames ahead of playback on
//! worker threads into a memory-bounded cache, scoring every frame's BEV maps, inspecting messages.
//! Owns threads and the file; the UI thread only posts wishes and drains replies (it never blocks here).

use std::collections::{HashMap, VecDeque};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
use std::sync::mpsc::{Receiver, Sender, channel};
use std::sync::{Arc, Condvar, Mutex};

use recording::file::{Damage, Recording};
use recording::frames::{self, FrameIndex, Topics};
use recording::msgs::{BevMap, decode::Decoded};
use recording::tf::TfBuffer;
use viewer_plugins::{FrameScore, InspectedMessage, TopicRow, ViewFrame};

/// Most message ticks kept per topic for the timeline.
const MAX_TICKS: usize = 20_000;

/// An opened recording and its frame timeline.
pub struct Opened {
    pub path: PathBuf,
    pub recording: Arc<Recording>,
    pub frames: Arc<FrameIndex>,
    pub tf: Arc<TfBuffer>,
    pub topics: Vec<TopicRow>,
    /// Everything opening had to work around.
    pub damage: Vec<String>,
    /// The part of `damage` that leaves messages out (all but a summary rebuilt by a linear scan).
    pub lossy_damage: Vec<String>,
}

impl std::fmt::Debug for Opened {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Opened").field("path", &self.path).field("frames", &self.frames.len()).finish()
    }
}

/// Opens, indexes and pairs a recording (run off the UI thread: indexing a large file takes a while).
pub fn open(path: &Path) -> Result<Opened, String> {
    let recording = Recording::open(path).map_err(|e| e.to_string())?;
    let topics_cfg = Topics::default();
    let damage: Vec<String> = recording.report().damage.iter().map(|d| d.to_string()).collect();
    let lossy_damage = recording
        .report()
        .damage
        .iter()
        .filter(|d| !matches!(d, Damage::BadSummary { .. }))
        .map(|d| d.to_string())
        .collect();
    // In a truncated or corrupt file the damage is why, not a missing topic.
    let explain =
        |reason: String| if damage.is_empty() { reason } else { format!("{} ({reason})", damage.join("; ")) };
    let frames =
        FrameIndex::build(&recording, &topics_cfg, 50_000_000).map_err(|e| explain(e.to_string()))?;
    if frames.is_empty() {
        return Err(explain(format!("no panorama messages on {}", topics_cfg.pano.join(" or "))));
    }
    let tf = frames::load_transforms(&recording, &topics_cfg).map_err(|e| format!("transforms: {e}"))?;
    let topics = recording
        .channels()
        .iter()
        .enumerate()
        .map(|(k, c)| {
            let messages = recording.messages(k as u32);
            let step = messages.len().div_ceil(MAX_TICKS).max(1);
            TopicRow {
                topic: c.topic.clone(),
                schema_name: c.schema_name().to_owned(),
                schema_encoding: c.schema_encoding().to_owned(),
                message_encoding: c.message_encoding.clone(),
                message_count: c.message_count,
                rate_hz: c.mean_rate_hz(),
                stamps_ns: messages.iter().step_by(step).map(|m| m.log_time_ns).collect(),
            }
        })
        .collect();
    Ok(Opened {
        path: path.to_owned(),
        recording: Arc::new(recording),
        frames: Arc::new(frames),
        tf: Arc::new(tf),
        topics,
        damage,
        lossy_damage,
    })
}

/// What the background threads send back.
#[derive(Debug)]
pub enum Reply {
    Opened(Box<Result<Opened, String>>, PathBuf),
    Frame { index: usize, result: Result<Arc<ViewFrame>, String>, decode_ms: f64 },
    Scores { done: usize, total: usize, batch: Vec<(usize, Option<FrameScore>)> },
    Inspected(InspectedMessage),
}

/// Runs `open` on a thread and posts the result.
pub fn open_in_background(path: PathBuf, replies: Sender<Reply>, wake: impl Fn() + Send + 'static) {
    std::thread::spawn(move || {
        let result = open(&path);
        let _ = replies.send(Reply::Opened(Box::new(result), path));
        wake();
    });
}

#[derive(Default)]
struct Queue {
    /// Frames wanted, most urgent first.
    wanted: VecDeque<usize>,
    in_flight: Vec<usize>,
    stop: bool,
}

/// Decoding workers over one recording.
pub struct Loader {
    queue: Arc<(Mutex<Queue>, Condvar)>,
    stop_scoring: Arc<AtomicBool>,
    pub max_texture_side: Arc<AtomicUsize>,
    opened: Arc<OpenedShared>,
    replies: Sender<Reply>,
    wake: Arc<dyn Fn() + Send + Sync>,
}

struct OpenedShared {
    recording: Arc<Recording>,
    frames: Arc<FrameIndex>,
    tf: Arc<TfBuffer>,
}

impl std::fmt::Debug for Loader {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Loader").finish_non_exhaustive()
    }
}

/// Decodes frame `index` and its panorama (the per-frame path the benchmark measures).
pub fn load_view_frame(
    recording: &Recording,
    frames: &FrameIndex,
    tf: &TfBuffer,
    index: usize,
    max_texture_side: usize,
) -> Result<ViewFrame, String> {
    let frame = frames::load_frame(recording, frames, index, tf).map_err(|e| e.to_string())?;
    Ok(ViewFrame::decode(frame, max_texture_side))
}

impl Loader {
    pub fn new(
        opened: &Opened,
        workers: usize,
        replies: Sender<Reply>,
        wake: Arc<dyn Fn() + Send + Sync>,
    ) -> Self {
        let queue = Arc::new((Mutex::new(Queue::default()), Condvar::new()));
        let max_texture_side = Arc::new(AtomicUsize::new(8192));
        let shared = Arc::new(OpenedShared {
            recording: opened.recording.clone(),
            frames: opened.frames.clone(),
            tf: opened.tf.clone(),
        });
        for _ in 0..workers.max(1) {
            let (queue, shared, replies, wake, side) =
                (queue.clone(), shared.clone(), replies.clone(), wake.clone(), max_texture_side.clone());
            std::thread::spawn(move || {
                loop {
                    let index = {
                        let (lock, cvar) = &*queue;
                        let Ok(mut q) = lock.lock() else { return };
                        loop {
                            if q.stop {
                                return;
                            }
                            if let Some(index) = q.wanted.pop_front() {
                                q.in_flight.push(index);
                                break index;
                            }
                            q = match cvar.wait(q) {
                                Ok(q) => q,
                                Err(_) => return,
                            };
                        }
                    };
                    let start = std::time::Instant::now();
                    let result = load_view_frame(
                        &shared.recording,
                        &shared.frames,
                        &shared.tf,
                        index,
                        side.load(Ordering::Relaxed),
                    )
                    .map(Arc::new);
                    let decode_ms = start.elapsed().as_secs_f64() * 1e3;
                    if let Ok(mut q) = queue.0.lock() {
                        q.in_flight.retain(|&k| k != index);
                    }
                    if replies.send(Reply::Frame { index, result, decode_ms }).is_err() {
                        return;
                    }
                    wake();
                }
            });
        }
        let stop_scoring = Arc::new(AtomicBool::new(false));
        let loader = Self { queue, stop_scoring, max_texture_side, opened: shared, replies, wake };
        loader.start_scoring();
        loader
    }

    /// Replaces the wish list (most urgent first), skipping frames already being decoded.
    pub fn want(&self, indices: impl IntoIterator<Item = usize>) {
        let (lock, cvar) = &*self.queue;
        if let Ok(mut q) = lock.lock() {
            let in_flight = q.in_flight.clone();
            q.wanted = indices.into_iter().filter(|k| !in_flight.contains(k)).collect();
            cvar.notify_all();
        }
    }

    /// Scores every frame with both BEV maps on a thread, in batches (reads only the BEV messages).
    fn start_scoring(&self) {
        let (shared, replies, wake, stop) =
            (self.opened.clone(), self.replies.clone(), self.wake.clone(), self.stop_scoring.clone());
        std::thread::spawn(move || {
            let total = shared.frames.len();
            let mut batch = Vec::new();
            for (index, entry) in shared.frames.entries.iter().enumerate() {
                if stop.load(Ordering::Relaxed) {
                    return;
                }
                let read = |m: Option<recording::frames::Paired>| -> Option<BevMap> {
                    let raw = shared.recording.read(&m?.message).ok()?;
                    match frames::decode(&raw).ok()? {
                        Decoded::BevMap(map) => Some(map),
                        _ => None,
                    }
                };
                let score = match (read(entry.bev_gt), read(entry.bev_pred)) {
                    (Some(gt), Some(pred)) => FrameScore::from_maps(index, entry.stamp_ns, &gt, &pred).ok(),
                    _ => None,
                };
                batch.push((index, score));
                if batch.len() >= 32 || index + 1 == total {
                    let done = index + 1;
                    if replies.send(Reply::Scores { done, total, batch: std::mem::take(&mut batch) }).is_err()
                    {
                        return;
                    }
                    wake();
                }
            }
            if total == 0 {
                let _ = replies.send(Reply::Scores { done: 0, total: 0, batch: Vec::new() });
            }
        });
    }

    /// Decodes the message of `topic` at or before `time_ns` as a field tree, on a thread.
    pub fn inspect(&self, topic: String, time_ns: u64) {
        let (shared, replies, wake) = (self.opened.clone(), self.replies.clone(), self.wake.clone());
        std::thread::spawn(move || {
            let recording = &shared.recording;
            let Some((channel, info)) = recording.channel_by_topic(&topic) else { return };
            let Some(message) = recording
                .message_at_or_before(channel, time_ns)
                .or_else(|| recording.messages(channel).first())
                .copied()
            else {
                return;
            };
            let tree = recording.read(&message).map_err(|e| e.to_string()).and_then(|raw| {
                let (name, encoding, data) = match &info.schema {
                    Some(s) => (s.name.as_str(), s.encoding.as_str(), &s.data[..]),
                    None => ("", "", &[][..]),
                };
                recording::msgs::decode::decode_generic(
                    name,
                    encoding,
                    data,
                    &info.message_encoding,
                    &raw.data,
                )
                .map_err(|e| e.to_string())
            });
            let _ = replies.send(Reply::Inspected(InspectedMessage {
                topic,
                log_time_ns: message.log_time_ns,
                tree,
            }));
            wake();
        });
    }
}

impl Drop for Loader {
    fn drop(&mut self) {
        self.stop_scoring.store(true, Ordering::Relaxed);
        let (lock, cvar) = &*self.queue;
        if let Ok(mut q) = lock.lock() {
            q.stop = true;
            cvar.notify_all();
        }
    }
}

/// Decoded frames kept for replay, evicting the least recently used beyond a byte budget.
#[derive(Debug)]
pub struct FrameCache {
    budget_bytes: usize,
    bytes: usize,
    entries: HashMap<usize, (Arc<ViewFrame>, u64)>,
    clock: u64,
}

impl FrameCache {
    pub fn new(budget_bytes: usize) -> Self {
        Self { budget_bytes, bytes: 0, entries: HashMap::new(), clock: 0 }
    }

    pub fn get(&mut self, index: usize) -> Option<Arc<ViewFrame>> {
        self.clock += 1;
        let clock = self.clock;
        self.entries.get_mut(&index).map(|(frame, used)| {
            *used = clock;
            frame.clone()
        })
    }

    pub fn contains(&self, index: usize) -> bool {
        self.entries.contains_key(&index)
    }

    /// Inserts a frame; evicts the oldest others until the budget holds (`keep` is never evicted).
    pub fn insert(&mut self, index: usize, frame: Arc<ViewFrame>, keep: usize) {
        self.clock += 1;
        self.bytes += frame.approx_bytes();
        if let Some((old, _)) = self.entries.insert(index, (frame, self.clock)) {
            self.bytes -= old.approx_bytes();
        }
        while self.bytes > self.budget_bytes && self.entries.len() > 1 {
            let Some(oldest) = self
                .entries
                .iter()
                .filter(|(k, _)| **k != keep && **k != index)
                .min_by_key(|(_, (_, used))| *used)
                .map(|(k, _)| *k)
            else {
                break;
            };
            if let Some((old, _)) = self.entries.remove(&oldest) {
                self.bytes -= old.approx_bytes();
            }
        }
    }

    pub fn bytes(&self) -> usize {
        self.bytes
    }

    pub fn len(&self) -> usize {
        self.entries.len()
    }
}

/// A reply channel pair.
pub fn replies() -> (Sender<Reply>, Receiver<Reply>) {
    channel()
}
