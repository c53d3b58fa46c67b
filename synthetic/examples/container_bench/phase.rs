//! The child side: one phase of the benchmark on one file, measured in its own process, printed as one
//! JSON object. Must not know the order of phases or the page cache (that is `main`).

use std::{
    hint::black_box,
    path::Path,
    sync::{
        Arc,
        atomic::{AtomicBool, Ordering},
    },
    time::{Duration, Instant},
};

use rand::{Rng as _, SeedableRng as _};
use recording::file::{MessageRef, OpenOptions, Recording};
use serde_json::{Value, json};
use synthetic::recorder::{LIDAR_TOPIC, PANO_TOPIC};

use crate::{AnyResult, page_cache};

/// `--phase open FILE`, `--phase open-linear FILE` (force_linear_scan) or
/// `--phase seek FILE SEEKS [--drop-cache]`.
pub(crate) fn run(args: &[String]) -> AnyResult<Value> {
    let (phase, file) = match args {
        [phase, file, ..] => (phase.as_str(), Path::new(file)),
        _ => return Err("--phase NAME FILE [SEEKS]".into()),
    };
    let memory = PeakSampler::start();
    let mut value = match phase {
        "open" | "open-linear" => {
            let options = OpenOptions { force_linear_scan: phase == "open-linear", ..Default::default() };
            let (started, sched) = (Instant::now(), Schedstat::now());
            let recording = Recording::open_with(file, options)?;
            let secs = started.elapsed().as_secs_f64();
            let sched = sched.map(|before| Schedstat::now().map(|after| after.since(&before)));
            let messages: usize =
                (0..recording.channels().len()).map(|c| recording.messages(c as u32).len()).sum();
            let report = recording.report();
            let resident_after_bytes = page_cache::resident_bytes(file);
            json!({
                "secs": secs,
                "cpu_secs": sched.flatten().map(|s| s.on_cpu_secs),
                "runqueue_wait_secs": sched.flatten().map(|s| s.waiting_secs),
                "messages": messages,
                "report": serde_json::to_value(&report)?,
                "resident_after_bytes": resident_after_bytes,
            })
        }
        "seek" => {
            let seeks = args.get(2).ok_or("--phase seek FILE SEEKS [--drop-cache]")?.parse()?;
            seek_latencies(file, seeks, args.get(3).is_some_and(|arg| arg == "--drop-cache"))?
        }
        other => return Err(format!("unknown phase {other:?}").into()),
    };
    value["memory"] = memory.finish()?;
    Ok(value)
}

/// Random seeks on the panorama (nearest message) and LiDAR (message at or before) channels of one opened
/// recording, each followed by reading the message; with `drop_cache`, the file's pages are dropped from
/// the page cache after opening. No seek finds its chunk in the reader's chunk cache: a target within one
/// frame of an earlier one (on either channel) is drawn again, as a chunk of these recordings holds the
/// messages of at most two consecutive frames.
fn seek_latencies(file: &Path, seeks: usize, drop_cache: bool) -> AnyResult<Value> {
    let recording = Recording::open(file)?;
    let mut channels = [0; 2];
    for (channel, topic) in channels.iter_mut().zip(TOPICS) {
        *channel = recording.channel_by_topic(topic).ok_or_else(|| format!("no {topic} channel"))?.0;
    }
    let targets = seek_targets(&recording, channels, seeks)?;
    if drop_cache {
        page_cache::drop(file)?;
    }
    let resident_before = page_cache::resident_bytes(file);
    let sched = Schedstat::now();
    let mut latencies = [Vec::with_capacity(seeks), Vec::with_capacity(seeks)];
    let mut payload_bytes = [0u64; 2];
    for (which, stamp_ns) in targets {
        let started = Instant::now();
        let message =
            lookup(&recording, which, channels[which], stamp_ns).ok_or("no message at the stamp")?;
        let raw = recording.read(message)?;
        let len = black_box(raw.data.len());
        latencies[which].push(started.elapsed().as_secs_f64());
        payload_bytes[which] += len as u64;
    }
    let summary = |which: usize| {
        let mut secs = latencies[which].clone();
        secs.sort_by(f64::total_cmp);
        json!({
            "seeks": secs.len(),
            "p50_ms": 1e3 * percentile(&secs, 0.50),
            "p95_ms": 1e3 * percentile(&secs, 0.95),
            "max_ms": 1e3 * secs[secs.len() - 1],
            "mean_payload_bytes": payload_bytes[which] / secs.len() as u64,
        })
    };
    let sched = sched.and_then(|before| Some(Schedstat::now()?.since(&before)));
    Ok(json!({
        "pano": summary(0),
        "lidar": summary(1),
        "resident_before_bytes": resident_before,
        "cpu_secs": sched.map(|s| s.on_cpu_secs),
        "runqueue_wait_secs": sched.map(|s| s.waiting_secs),
    }))
}

/// The panorama channel first, then the LiDAR's.
const TOPICS: [&str; 2] = [PANO_TOPIC, LIDAR_TOPIC];

/// The timed lookup: the nearest panorama, the last scan at or before the stamp.
fn lookup(recording: &Recording, which: usize, channel: u32, stamp_ns: u64) -> Option<&MessageRef> {
    match which {
        0 => recording.message_nearest(channel, stamp_ns),
        _ => recording.message_at_or_before(channel, stamp_ns),
    }
}

/// `seeks` stamps per channel, alternating, whose messages are at least two frames from every other's.
fn seek_targets(recording: &Recording, channels: [u32; 2], seeks: usize) -> AnyResult<Vec<(usize, u64)>> {
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(1);
    let mut used = std::collections::BTreeSet::new();
    let mut targets = Vec::with_capacity(2 * seeks);
    for draw in 0..2 * seeks {
        let (which, channel) = (draw % 2, channels[draw % 2]);
        let messages = recording.messages(channel);
        let (first, last) = match (messages.first(), messages.last()) {
            (Some(first), Some(last)) => (first.log_time_ns, last.log_time_ns),
            _ => return Err(format!("no messages on {}", TOPICS[which]).into()),
        };
        let mut attempts = 0;
        let stamp_ns = loop {
            attempts += 1;
            if attempts > 100_000 {
                return Err(
                    format!("cannot find {seeks} seeks two frames apart: the file is too short").into()
                );
            }
            let stamp_ns = rng.random_range(first..=last);
            let Some(message) = lookup(recording, which, channel, stamp_ns) else { continue };
            let frame = messages.partition_point(|m| m.log_time_ns < message.log_time_ns);
            if (frame.saturating_sub(1)..=frame + 1).all(|near| !used.contains(&near)) {
                used.insert(frame);
                break stamp_ns;
            }
        };
        targets.push((which, stamp_ns));
    }
    Ok(targets)
}

/// The calling thread's time on a CPU and waiting for one (`/proc/thread-self/schedstat`): the wait says
/// whether other work on the machine slowed a measurement.
#[derive(Clone, Copy, Debug)]
struct Schedstat {
    on_cpu_secs: f64,
    waiting_secs: f64,
}

impl Schedstat {
    fn now() -> Option<Self> {
        let text = std::fs::read_to_string("/proc/thread-self/schedstat").ok()?;
        let mut fields = text.split_whitespace().map(|field| field.parse::<f64>().ok());
        Some(Self { on_cpu_secs: fields.next()?? * 1e-9, waiting_secs: fields.next()?? * 1e-9 })
    }

    fn since(&self, before: &Self) -> Self {
        Self {
            on_cpu_secs: self.on_cpu_secs - before.on_cpu_secs,
            waiting_secs: self.waiting_secs - before.waiting_secs,
        }
    }
}

/// The `q` quantile of sorted `values` (nearest rank).
fn percentile(sorted: &[f64], q: f64) -> f64 {
    let rank = (q * sorted.len() as f64).ceil() as usize;
    sorted[rank.clamp(1, sorted.len()) - 1]
}

/// The process's memory from `/proc/self/status`, kB: `VmHWM` (the kernel's peak resident set) at the
/// end, and the peaks of `RssAnon` and `RssFile` sampled every 2 ms by a thread (the kernel keeps no peak
/// of either). File pages of the mapped recording count in the resident set but are page cache.
struct PeakSampler {
    stop: Arc<AtomicBool>,
    thread: std::thread::JoinHandle<(u64, u64)>,
}

impl PeakSampler {
    fn start() -> Self {
        let stop = Arc::new(AtomicBool::new(false));
        let thread = std::thread::spawn({
            let stop = stop.clone();
            move || {
                let (mut anon, mut file) = (0, 0);
                loop {
                    if let Ok(status) = std::fs::read_to_string("/proc/self/status") {
                        anon = anon.max(status_kb(&status, "RssAnon").unwrap_or(0));
                        file = file.max(status_kb(&status, "RssFile").unwrap_or(0));
                    }
                    if stop.load(Ordering::Relaxed) {
                        return (anon, file);
                    }
                    std::thread::sleep(Duration::from_millis(2));
                }
            }
        });
        Self { stop, thread }
    }

    fn finish(self) -> AnyResult<Value> {
        self.stop.store(true, Ordering::Relaxed);
        let (peak_anon, peak_file) = self.thread.join().map_err(|_| "memory sampler panicked")?;
        let status = std::fs::read_to_string("/proc/self/status")?;
        let kb = |key| status_kb(&status, key).ok_or_else(|| format!("no {key} in /proc/self/status"));
        Ok(json!({
            "vm_hwm_kb": kb("VmHWM")?,
            "peak_rss_anon_kb": peak_anon.max(kb("RssAnon")?),
            "peak_rss_file_kb": peak_file.max(kb("RssFile")?),
        }))
    }
}

pub(crate) fn status_kb(status: &str, key: &str) -> Option<u64> {
    let line =
        status.lines().find(|line| line.strip_prefix(key).is_some_and(|rest| rest.starts_with(':')))?;
    line[key.len() + 1..].trim().trim_end_matches("kB").trim().parse().ok()
}
