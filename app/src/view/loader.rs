//! The viewer's background work: opening a recording, decoding + preparing frames ahead of playback on
//! worker threads into a memory-bounded cache, scoring every frame's BEV maps, inspecting messages.
//! Owns threads and the file; the UI thread only posts wishes and drains replies (it never blocks here).
//! Natively each piece runs on a `pipeline::jobs` thread; the decoding pool and the scoring run stop through
//! a `pipeline::jobs::JobStatus` (the scoring also reports its progress there). In the browser, which has no
//! threads, the same work runs as short tasks between frames ([`pump`]).

use std::collections::{HashMap, VecDeque};
use std::fmt::Display;
use std::path::PathBuf;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::mpsc::{Receiver, Sender, channel};
use std::sync::{Arc, Condvar, Mutex};
#[cfg(target_arch = "wasm32")]
use std::{cell::RefCell, sync::atomic::AtomicBool, time::Duration};

use pipeline::jobs::JobStatus;

use recording::file::{Damage, Recording};
use recording::frames::{self, FrameIndex, Topics};
use recording::image_decode::PixelRect;
use recording::msgs::{BevMap, decode::Decoded};
use recording::tf::TfBuffer;
use viewer_plugins::view_frame::PanoDetail;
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

/// Where a recording comes from: a file, or bytes already in memory (a file dropped on or picked in the
/// browser page, the sample walk it fetched).
#[derive(Debug)]
pub enum Source {
    Path(PathBuf),
    /// Natively only the tests open bytes (the browser's way in).
    #[cfg_attr(not(target_arch = "wasm32"), allow(dead_code))]
    Bytes {
        name: String,
        bytes: Vec<u8>,
    },
}

impl Source {
    /// What the viewer calls it (the path, or the file name).
    pub fn name(&self) -> PathBuf {
        match self {
            Source::Path(path) => path.clone(),
            Source::Bytes { name, .. } => PathBuf::from(name),
        }
    }
}

/// Why a recording could not be opened for viewing.
#[derive(Debug, thiserror::Error)]
pub enum OpenError {
    #[error(transparent)]
    Open(#[from] recording::Error),
    /// Indexing failed; `damage` is what opening worked around (in a damaged file, the likely cause).
    #[error("{}", with_damage(damage, source))]
    Index { damage: Vec<String>, source: recording::Error },
    #[error("{}", with_damage(damage, format_args!("no panorama messages on {}", topics.join(" or "))))]
    NoPanorama { damage: Vec<String>, topics: Vec<String> },
    #[error("transforms: {0}")]
    Transforms(#[source] recording::Error),
}

/// In a truncated or corrupt file the damage is why, not a missing topic: it leads, `reason` follows.
fn with_damage(damage: &[String], reason: impl Display) -> String {
    if damage.is_empty() { reason.to_string() } else { format!("{} ({reason})", damage.join("; ")) }
}

/// Opens, indexes and pairs a recording, from a file or from bytes in memory (run off the UI thread:
/// indexing a large file takes a while).
pub fn open_source(source: Source) -> Result<Opened, OpenError> {
    let path = source.name();
    let recording = match source {
        Source::Path(path) => Recording::open(path),
        Source::Bytes { bytes, .. } => Recording::from_bytes(bytes, Default::default()),
    }?;
    let topics_cfg = Topics::default();
    let damage: Vec<String> = recording.report().damage.iter().map(|d| d.to_string()).collect();
    let lossy_damage = recording
        .report()
        .damage
        .iter()
        .filter(|d| !matches!(d, Damage::BadSummary { .. }))
        .map(|d| d.to_string())
        .collect();
    let frames = FrameIndex::build(&recording, &topics_cfg, frames::PAIRING_TOLERANCE_NS)
        .map_err(|source| OpenError::Index { damage: damage.clone(), source })?;
    if frames.is_empty() {
        return Err(OpenError::NoPanorama { damage, topics: topics_cfg.pano.clone() });
    }
    let tf = frames::load_transforms(&recording, &topics_cfg).map_err(OpenError::Transforms)?;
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
        path,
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
    Opened(Box<Result<Opened, OpenError>>, PathBuf),
    /// Frame `index` decoded for a panorama `width` px wide (the wish it answers), or why it failed.
    Frame {
        index: usize,
        result: Result<Arc<ViewFrame>, recording::Error>,
        decode_ms: f64,
    },
    /// A sharper rectangle of frame `index`'s panorama (a wish with a region), or why it failed.
    Detail {
        index: usize,
        result: Result<Arc<PanoDetail>, recording::Error>,
    },
    Scores {
        done: usize,
        total: usize,
        batch: Vec<(usize, Option<FrameScore>)>,
    },
    Inspected(InspectedMessage),
}

/// Runs `task` (`what`: what it does) off the UI path: on a thread of its own natively; in the browser, as
/// one of the short tasks [`pump`] runs between frames.
#[cfg(not(target_arch = "wasm32"))]
pub fn spawn(what: &'static str, task: impl FnOnce() + Send + 'static) {
    spawn_with(what, JobStatus::new(), move |_| task());
}

/// Runs `work` on a thread named after it (for debuggers and profilers), ending `status` when it returns.
#[cfg(not(target_arch = "wasm32"))]
fn spawn_with(
    what: &'static str,
    status: Arc<JobStatus<()>>,
    work: impl FnOnce(&JobStatus<()>) + Send + 'static,
) {
    let started = pipeline::jobs::spawn(what, status.clone(), move |status| {
        work(status);
        Ok(())
    });
    // The status says why no thread started; nobody else is told, so say it here.
    if started.is_none()
        && let Some(Err(err)) = status.snapshot().finished
    {
        eprintln!("hpano: {err}");
    }
}

#[cfg(target_arch = "wasm32")]
thread_local! {
    static TASKS: RefCell<VecDeque<(&'static str, Box<dyn FnOnce()>)>> = RefCell::new(VecDeque::new());
    /// The longest task so far and what it was: how long the page was held up at worst.
    static LONGEST_TASK: std::cell::Cell<(f64, &'static str)> = const { std::cell::Cell::new((0.0, "")) };
}

/// The longest task [`pump`] has run: milliseconds, and what it did.
#[cfg(target_arch = "wasm32")]
pub fn longest_task() -> (f64, &'static str) {
    LONGEST_TASK.with(|longest| longest.get())
}

/// Queues `task` for [`pump`] (the browser has no threads; long work is cut into tasks that queue their
/// own continuation).
#[cfg(target_arch = "wasm32")]
pub fn spawn(what: &'static str, task: impl FnOnce() + Send + 'static) {
    TASKS.with(|tasks| tasks.borrow_mut().push_back((what, Box::new(task))));
}

/// Runs queued tasks, oldest first, until `budget` is spent (at least one task); true when some remain.
#[cfg(target_arch = "wasm32")]
pub fn pump(budget: Duration) -> bool {
    let start = web_time::Instant::now();
    loop {
        let Some((what, task)) = TASKS.with(|tasks| tasks.borrow_mut().pop_front()) else { return false };
        let task_start = web_time::Instant::now();
        task();
        let ms = task_start.elapsed().as_secs_f64() * 1e3;
        LONGEST_TASK.with(|longest| {
            if ms > longest.get().0 {
                longest.set((ms, what));
            }
        });
        if start.elapsed() >= budget {
            return TASKS.with(|tasks| !tasks.borrow().is_empty());
        }
    }
}

/// Runs `open_source` off the UI path and posts the result.
pub fn open_in_background(source: Source, replies: Sender<Reply>, wake: impl Fn() + Send + 'static) {
    spawn("opening the recording", move || {
        let path = source.name();
        let result = open_source(source);
        let _ = replies.send(Reply::Opened(Box::new(result), path));
        wake();
    });
}

/// A frame to decode, for a panorama at least `width` px wide (the views' size in physical pixels); with a
/// `region` (recorded-panorama px), only that rectangle of the panorama of a frame already shown.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Wish {
    pub index: usize,
    pub width: u32,
    pub region: Option<PixelRect>,
}

impl Wish {
    /// The whole frame, its panorama at least `width` px wide.
    pub fn frame(index: usize, width: u32) -> Self {
        Self { index, width, region: None }
    }
}

#[derive(Default)]
struct Queue {
    /// Frames wanted, most urgent first, each with whether it is urgent (the frame on screen).
    wanted: VecDeque<(Wish, bool)>,
    in_flight: Vec<Wish>,
    /// Prefetch decodes (not urgent) under way.
    prefetching: usize,
    /// Urgent decodes under way.
    urgent_in_flight: usize,
    /// Prefetch decodes allowed at once: one worker fewer than the pool, so that a click's frame never
    /// waits behind a neighbour's decode (at least one).
    prefetch_limit: usize,
    /// The frame the window waits for (the cursor's): only its decode wakes the window. `None`: every
    /// urgent decode does.
    awaited: Option<usize>,
}

impl Queue {
    /// The next wish a worker may start: the first urgent one, else the first, while no urgent decode is
    /// under way (the frame on screen gets the cores) and below the prefetch limit.
    fn take(&mut self) -> Option<(Wish, bool)> {
        let at = match self.wanted.iter().position(|&(_, urgent)| urgent) {
            Some(at) => at,
            None if self.urgent_in_flight == 0
                && self.prefetching < self.prefetch_limit.max(1)
                && !self.wanted.is_empty() =>
            {
                0
            }
            None => return None,
        };
        let (wish, urgent) = self.wanted.remove(at)?;
        self.in_flight.push(wish);
        if urgent {
            self.urgent_in_flight += 1;
        } else {
            self.prefetching += 1;
        }
        Some((wish, urgent))
    }

    /// `wish` (taken as `urgent` or not) is decoded; whether the window waits for it (see `awaited`).
    fn done(&mut self, wish: Wish, urgent: bool) -> bool {
        if let Some(at) = self.in_flight.iter().position(|&k| k == wish) {
            self.in_flight.remove(at);
        }
        let count = if urgent { &mut self.urgent_in_flight } else { &mut self.prefetching };
        *count = count.saturating_sub(1);
        urgent && self.awaited.is_none_or(|index| index == wish.index)
    }
}

/// Decoding workers over one recording.
pub struct Loader {
    worker: Worker,
    /// The scoring run: its progress, and cancelled when the loader goes.
    scoring: Arc<JobStatus<()>>,
    pub max_texture_side: Arc<AtomicUsize>,
}

/// What a decoding worker needs: the wish list, the recording, where to reply.
#[derive(Clone)]
struct Worker {
    queue: Arc<(Mutex<Queue>, Condvar)>,
    /// The pool's status: cancelled when the loader goes (the pool reports no progress: wishes never end).
    pool: Arc<JobStatus<()>>,
    opened: Arc<OpenedShared>,
    replies: Sender<Reply>,
    wake: Arc<dyn Fn() + Send + Sync>,
    max_texture_side: Arc<AtomicUsize>,
    /// In the browser: a decoding task is queued.
    #[cfg(target_arch = "wasm32")]
    scheduled: Arc<AtomicBool>,
}

impl Worker {
    /// Decodes `wish` and posts it; false once nobody listens.
    fn decode(&self, wish: Wish, urgent: bool) -> bool {
        if let Some(region) = wish.region {
            let result =
                load_detail(&self.opened.recording, &self.opened.frames, wish.index, wish.width, region)
                    .map(Arc::new);
            let sent = self.replies.send(Reply::Detail { index: wish.index, result }).is_ok();
            self.finished(wish, urgent);
            if sent {
                (self.wake)();
            }
            return sent;
        }
        let start = web_time::Instant::now();
        let result = load_view_frame(
            &self.opened.recording,
            &self.opened.frames,
            &self.opened.tf,
            wish.index,
            wish.width,
            self.max_texture_side.load(Ordering::Relaxed),
        )
        .map(Arc::new);
        let decode_ms = start.elapsed().as_secs_f64() * 1e3;
        // Posted before the queue hears of it, so that a frame the window starts to wait for meanwhile is
        // either seen awaited here or already in the replies when the window drains them (`await_frame`).
        let sent = self.replies.send(Reply::Frame { index: wish.index, result, decode_ms }).is_ok();
        // A frame the window does not wait for changes nothing on screen: the next pass takes it in (waking
        // the window for it would spend the cores on a pass while the next frame decodes).
        let awaited = self.finished(wish, urgent);
        if sent && awaited {
            (self.wake)();
        }
        sent
    }

    /// Takes `wish` off the work under way; whether the window waits for it.
    fn finished(&self, wish: Wish, urgent: bool) -> bool {
        let Ok(mut q) = self.queue.0.lock() else { return false };
        let awaited = q.done(wish, urgent);
        // A worker held back by the prefetch limit may start now.
        self.queue.1.notify_all();
        awaited
    }

    /// A thread's loop: waits for wishes and decodes them until the loader goes.
    #[cfg(not(target_arch = "wasm32"))]
    fn run(self) {
        loop {
            let wish = {
                let (lock, cvar) = &*self.queue;
                let Ok(mut q) = lock.lock() else { return };
                loop {
                    if self.pool.is_cancelled() {
                        return;
                    }
                    if let Some(taken) = q.take() {
                        break taken;
                    }
                    q = match cvar.wait(q) {
                        Ok(q) => q,
                        Err(_) => return,
                    };
                }
            };
            if !self.decode(wish.0, wish.1) {
                return;
            }
        }
    }

    /// One task: decodes the most urgent wish and queues the next task while wishes remain.
    #[cfg(target_arch = "wasm32")]
    fn run(self) {
        let wish = match self.queue.0.lock() {
            Ok(mut q) if !self.pool.is_cancelled() => q.take(),
            _ => None,
        };
        match wish {
            Some((wish, urgent)) if self.decode(wish, urgent) => {
                spawn("decoding a frame", move || self.run())
            }
            _ => self.scheduled.store(false, Ordering::Relaxed),
        }
    }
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

/// Decodes frame `index` with its panorama at least `width` px wide (see [`ViewFrame::decode_at`]) and its
/// scan de-skewed to the panorama stamp (the per-frame path the benchmark measures).
pub fn load_view_frame(
    recording: &Recording,
    frames: &FrameIndex,
    tf: &TfBuffer,
    index: usize,
    width: u32,
    max_texture_side: usize,
) -> Result<ViewFrame, recording::Error> {
    let frame = frames::load_frame(recording, frames, index, tf)?;
    let odom = pipeline::deskew::DEFAULT_ODOM_FRAME;
    let deskewed = pipeline::deskew::deskew_to_pano_stamp(&frame, tf, odom);
    let motion = frame.pano_from_lidar.and_then(|pano_from_lidar| {
        pipeline::calib::frames::lidar_motion(
            tf,
            odom,
            frame.pano_frame(),
            frame.pano_stamp_ns,
            &pano_from_lidar,
        )
    });
    let mut view = ViewFrame::decode_at(frame, width, max_texture_side);
    view.deskewed_points = deskewed.map(Arc::new);
    view.lidar_motion = motion;
    view.readout_s = recording.camera_readout_s().unwrap_or(0.0);
    Ok(view)
}

/// Decodes the rectangle `region` (recorded-panorama px) of frame `index`'s panorama at the scale a view
/// `width` px wide calls for (see [`recording::image_decode::decode_rgb8_region`]).
pub fn load_detail(
    recording: &Recording,
    frames: &FrameIndex,
    index: usize,
    width: u32,
    region: PixelRect,
) -> Result<PanoDetail, recording::Error> {
    let pano = frames::load_panorama(recording, frames, index)?;
    let (full_width, full_height) = pano.size();
    let decoded = pano.to_rgb8_region(width, region)?;
    let image = egui::ColorImage::from_rgb(
        [decoded.image.width as usize, decoded.image.height as usize],
        &decoded.image.data,
    );
    let d = decoded.denominator as f32;
    let rect = decoded.rect;
    let rect_px = egui::Rect::from_min_max(
        egui::pos2(rect.x as f32 * d, rect.y as f32 * d),
        egui::pos2(
            ((rect.x + rect.width) as f32 * d).min(full_width as f32),
            ((rect.y + rect.height) as f32 * d).min(full_height as f32),
        ),
    );
    Ok(PanoDetail::new(rect_px, Arc::new(image), decoded.denominator))
}

impl Loader {
    pub fn new(
        opened: &Opened,
        workers: usize,
        replies: Sender<Reply>,
        wake: Arc<dyn Fn() + Send + Sync>,
    ) -> Self {
        let max_texture_side = Arc::new(AtomicUsize::new(8192));
        let worker = Worker {
            queue: Arc::new((
                Mutex::new(Queue { prefetch_limit: workers.saturating_sub(1).max(1), ..Queue::default() }),
                Condvar::new(),
            )),
            pool: JobStatus::new(),
            opened: Arc::new(OpenedShared {
                recording: opened.recording.clone(),
                frames: opened.frames.clone(),
                tf: opened.tf.clone(),
            }),
            replies,
            wake,
            max_texture_side: max_texture_side.clone(),
            #[cfg(target_arch = "wasm32")]
            scheduled: Arc::new(AtomicBool::new(false)),
        };
        // In the browser the wishes start the (single) decoding task.
        #[cfg(not(target_arch = "wasm32"))]
        for _ in 0..workers.max(1) {
            let worker = worker.clone();
            spawn_with("decoding frames", worker.pool.clone(), move |_| worker.run());
        }
        #[cfg(target_arch = "wasm32")]
        let _ = workers;
        let loader = Self { worker, scoring: JobStatus::new(), max_texture_side };
        loader.start_scoring();
        loader
    }

    /// Replaces the wish list (most urgent first), skipping frames already being decoded at least as wide:
    /// wishes for frames the user has left are dropped before a worker starts them. The first `urgent`
    /// wishes may take any worker; the others leave one free for the next urgent wish.
    pub fn want(&self, wishes: impl IntoIterator<Item = Wish>, urgent: usize) {
        let (lock, cvar) = &*self.worker.queue;
        if let Ok(mut q) = lock.lock() {
            let in_flight = q.in_flight.clone();
            q.wanted = wishes
                .into_iter()
                .enumerate()
                .map(|(k, wish)| (wish, k < urgent))
                .filter(|(w, _)| {
                    !in_flight
                        .iter()
                        .any(|f| f.index == w.index && f.width >= w.width && f.region == w.region)
                })
                .collect();
            cvar.notify_all();
            #[cfg(target_arch = "wasm32")]
            if !q.wanted.is_empty() && !self.worker.scheduled.swap(true, Ordering::Relaxed) {
                let worker = self.worker.clone();
                spawn("decoding a frame", move || worker.run());
            }
        }
    }

    /// The frame the window waits for from now on (the cursor's): of the frames decoded, only its wakes
    /// the window. A frame posted before this call woke nobody: drain the replies after it.
    pub fn await_frame(&self, index: usize) {
        if let Ok(mut q) = self.worker.queue.0.lock() {
            q.awaited = Some(index);
        }
    }

    /// Whether a decode is wanted or under way.
    #[cfg(not(target_arch = "wasm32"))]
    pub fn busy(&self) -> bool {
        self.worker.queue.0.lock().is_ok_and(|q| !q.wanted.is_empty() || !q.in_flight.is_empty())
    }

    /// Scores every frame with both BEV maps on a thread, in batches (reads only the BEV messages).
    fn start_scoring(&self) {
        let scoring = Scoring {
            shared: self.worker.opened.clone(),
            replies: self.worker.replies.clone(),
            wake: self.worker.wake.clone(),
            status: self.scoring.clone(),
            next: 0,
        };
        #[cfg(not(target_arch = "wasm32"))]
        spawn_with("scoring frames", self.scoring.clone(), move |_| scoring.run());
        #[cfg(target_arch = "wasm32")]
        spawn("scoring frames", move || scoring.run());
    }

    /// Decodes the message of `topic` at or before `time_ns` as a field tree, on a thread.
    pub fn inspect(&self, topic: String, time_ns: u64) {
        let (shared, replies, wake) =
            (self.worker.opened.clone(), self.worker.replies.clone(), self.worker.wake.clone());
        spawn("inspecting a message", move || {
            let recording = &shared.recording;
            let Some((channel, info)) = recording.channel_by_topic(&topic) else { return };
            let Some(message) = recording
                .message_at_or_before(channel, time_ns)
                .or_else(|| recording.messages(channel).first())
                .copied()
            else {
                return;
            };
            let tree = recording.read(&message).and_then(|raw| {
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
            });
            // The topics view paints the error (shared: the view keeps a copy).
            let tree = tree.map_err(Arc::new);
            let _ = replies.send(Reply::Inspected(InspectedMessage {
                topic,
                log_time_ns: message.log_time_ns,
                tree,
            }));
            wake();
        });
    }
}

/// The scores of every frame, a batch at a time.
struct Scoring {
    shared: Arc<OpenedShared>,
    replies: Sender<Reply>,
    wake: Arc<dyn Fn() + Send + Sync>,
    /// Progress, and the cancel that stops the run.
    status: Arc<JobStatus<()>>,
    /// The first frame not yet scored.
    next: usize,
}

/// Frames per posted batch of scores (in the browser, per task between two frames).
const SCORE_BATCH: usize = if cfg!(target_arch = "wasm32") { 4 } else { 32 };

impl Scoring {
    /// Scores the next batch and posts it; true while frames remain.
    fn step(&mut self) -> bool {
        let entries = &self.shared.frames.entries;
        let total = entries.len();
        if total == 0 {
            let _ = self.replies.send(Reply::Scores { done: 0, total: 0, batch: Vec::new() });
            return false;
        }
        if self.status.is_cancelled() {
            return false;
        }
        let read = |m: Option<recording::frames::Paired>| -> Option<BevMap> {
            let raw = self.shared.recording.read(&m?.message).ok()?;
            match frames::decode(&raw).ok()? {
                Decoded::BevMap(map) => Some(map),
                _ => None,
            }
        };
        let end = (self.next + SCORE_BATCH).min(total);
        let batch: Vec<_> = (self.next..end)
            .map(|index| {
                let entry = &entries[index];
                let score = match (read(entry.bev_gt), read(entry.bev_pred)) {
                    (Some(gt), Some(pred)) => FrameScore::from_maps(index, entry.stamp_ns, &gt, &pred).ok(),
                    _ => None,
                };
                (index, score)
            })
            .collect();
        self.next = end;
        self.status.update(|s| {
            s.fraction = end as f32 / total as f32;
            s.message = format!("{end} of {total} frames scored");
        });
        if self.replies.send(Reply::Scores { done: end, total, batch }).is_err() {
            return false;
        }
        (self.wake)();
        end < total
    }

    /// Natively the whole run on its thread (its status ends when it returns); in the browser one batch
    /// per task, and the last one ends the status.
    fn run(mut self) {
        #[cfg(not(target_arch = "wasm32"))]
        while self.step() {}
        #[cfg(target_arch = "wasm32")]
        if self.step() {
            spawn("scoring frames", move || self.run());
        } else {
            self.status.finish(Ok(()));
        }
    }
}

impl Drop for Loader {
    fn drop(&mut self) {
        self.scoring.cancel();
        self.worker.pool.cancel();
        // Under the lock: a worker checks the cancel under it before it waits, so none misses this wake-up.
        let (lock, cvar) = &*self.worker.queue;
        if let Ok(_queue) = lock.lock() {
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

    /// Frame `index` without marking it used.
    pub fn peek(&self, index: usize) -> Option<&Arc<ViewFrame>> {
        self.entries.get(&index).map(|(frame, _)| frame)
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

    /// The decoded width of frame `index`'s panorama, if cached.
    #[cfg(test)]
    pub fn width_of(&self, index: usize) -> Option<u32> {
        self.entries.get(&index).map(|(frame, _)| frame.texture_width())
    }

    /// Inserts a frame; evicts the oldest others until the budget holds (`keep` is never evicted). A frame
    /// already cached sharper than `frame` stays (a late prefetch never replaces a zoomed-in decode).
    pub fn insert(&mut self, index: usize, frame: Arc<ViewFrame>, keep: usize) {
        self.clock += 1;
        if let Some((old, used)) = self.entries.get_mut(&index)
            && old.texture_width() > frame.texture_width()
        {
            *used = self.clock;
            return;
        }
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

#[cfg(test)]
mod tests {
    use humanoidpano::{LidarPoint, LidarScan};
    use recording::frames::{Frame, Panorama};

    use super::*;

    #[test]
    fn the_frame_on_screen_takes_a_worker_while_prefetch_keeps_one_free() {
        // Two workers: one prefetch at a time, none while the frame on screen decodes.
        let mut q = Queue { prefetch_limit: 1, ..Queue::default() };
        let w = |index| Wish::frame(index, 720);
        q.wanted = [(w(1), false), (w(2), false)].into();
        assert_eq!(q.take(), Some((w(1), false)));
        assert_eq!(q.take(), None, "one prefetch at a time");
        q.wanted.push_front((w(7), true));
        assert_eq!(q.take(), Some((w(7), true)), "the frame on screen goes past the limit");
        q.done(w(1), false);
        assert_eq!(q.take(), None, "no prefetch while the frame on screen decodes");
        q.done(w(7), true);
        assert_eq!(q.take(), Some((w(2), false)));
        assert_eq!(q.in_flight, [w(2)]);
        assert_eq!(q.take(), None, "nothing left");
        // One worker: prefetch still runs.
        let mut single = Queue { prefetch_limit: 0, ..Queue::default() };
        single.wanted = [(w(3), false)].into();
        assert_eq!(single.take(), Some((w(3), false)));
    }

    #[test]
    fn only_the_awaited_frame_wakes_the_window() {
        let w = |index| Wish::frame(index, 720);
        let mut q = Queue { prefetch_limit: 1, ..Queue::default() };
        q.wanted = [(w(4), true), (w(5), true), (w(6), false)].into();
        let taken: Vec<_> = std::iter::from_fn(|| q.take()).collect();
        assert_eq!(taken.len(), 2, "the prefetch waits while urgent decodes run");
        assert!(q.done(w(5), true), "nothing awaited yet: every urgent decode wakes");
        q.awaited = Some(4);
        assert!(q.done(w(4), true), "the cursor's frame");
        q.wanted = [(w(5), true), (w(6), false)].into();
        let taken = q.take().unwrap();
        assert!(!q.done(taken.0, true), "playing, a frame ahead arrives silently");
        let taken = q.take().unwrap();
        assert_eq!(taken, (w(6), false));
        q.awaited = Some(6);
        assert!(!q.done(w(6), false), "a prefetch never wakes it");
    }

    /// A 5760 x 2880 JPEG at quality 90 with a 20 000-point scan: the frame size of an Insta360 X4 walk.
    fn full_size_frame() -> Frame {
        let (w, h) = (5760u32, 2880u32);
        let mut seed = 1u32;
        let image = image::RgbImage::from_fn(w, h, |x, y| {
            seed = seed.wrapping_mul(1_664_525).wrapping_add(1_013_904_223);
            let noise = (seed >> 28) as u8;
            let base = ((x / 7 + y / 5) % 200) as u8;
            image::Rgb([
                base.wrapping_add(noise),
                (y / 12) as u8 ^ noise,
                ((x / 23) as u8).wrapping_add(noise),
            ])
        });
        let mut data = Vec::new();
        image::codecs::jpeg::JpegEncoder::new_with_quality(&mut data, 90).encode_image(&image).unwrap();
        let pano = Panorama::Compressed { format: "jpeg".into(), data, width: w, height: h };
        let mut frame = Frame::new(0, 0, Default::default(), pano);
        let points = (0..20_000)
            .map(|k| LidarPoint {
                position: glam::Vec3::new(1.0 + k as f32 * 1e-4, 0.5, 0.2),
                ..Default::default()
            })
            .collect();
        frame.scan = Some(LidarScan { stamp_ns: 0, frame_id: "livox_frame".into(), points });
        frame
    }

    #[test]
    fn the_default_budget_holds_over_a_hundred_display_sized_5760_frames_but_not_full_sized_ones() {
        let frame = full_size_frame();
        let jpeg_bytes = match &frame.pano {
            Panorama::Compressed { data, .. } => data.len(),
            Panorama::Raw(_) => unreachable!(),
        };
        // An 800-point panel on a 2x display: 1600 px, so the 1/2 scale (2880 px) decodes; at 1x, 1/4.
        let budget = 1 << 30;
        for (panel_px, decoded, at_least) in [(800, 1440, 100), (1600, 2880, 40)] {
            let view = Arc::new(ViewFrame::decode_at(frame.clone(), panel_px, 8192));
            assert_eq!(view.texture_width(), decoded, "{panel_px} px panel");
            let mut cache = FrameCache::new(budget);
            for index in 0..300 {
                cache.insert(index, view.clone(), index);
            }
            assert!(cache.bytes() <= budget);
            assert!(cache.len() >= at_least, "{} frames of {} bytes", cache.len(), view.approx_bytes());
            // The least recently used went first: the newest frames stay.
            assert!(cache.contains(299) && !cache.contains(0));
        }
        let full = Arc::new(ViewFrame::decode(frame, 8192));
        assert_eq!(full.texture_width(), 5760);
        let mut cache = FrameCache::new(budget);
        for index in 0..100 {
            cache.insert(index, full.clone(), index);
        }
        assert!(cache.len() < 20, "full-size textures: {} frames", cache.len());
        // Camera noise makes it larger than the synthetic world's own render at this size (about 1 MB).
        assert!(jpeg_bytes > 2_500_000, "a JPEG of a camera's size ({jpeg_bytes} bytes)");
    }

    #[test]
    fn a_sharper_decode_replaces_a_cached_frame_and_a_late_blurrier_one_does_not() {
        let frame = full_size_frame();
        let quarter = Arc::new(ViewFrame::decode_at(frame.clone(), 1440, 8192));
        let full = Arc::new(ViewFrame::decode_at(frame, u32::MAX, 8192));
        let mut cache = FrameCache::new(1 << 30);
        cache.insert(3, quarter.clone(), 3);
        assert_eq!(cache.width_of(3), Some(1440));
        cache.insert(3, full, 3);
        assert_eq!(cache.width_of(3), Some(5760));
        cache.insert(3, quarter, 3);
        assert_eq!(cache.width_of(3), Some(5760), "a late prefetch keeps the zoomed-in decode");
        assert_eq!(cache.len(), 1);
    }
}
