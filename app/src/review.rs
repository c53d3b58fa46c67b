//! `hpano review`: many recordings reviewed at once into Parquet tables and an HTML report (`review` crate).
//! Parses options, finds the runs, shows progress per run and a summary; the measuring lives in `review`.

use std::path::PathBuf;
use std::sync::Mutex;
use std::sync::atomic::AtomicBool;

use anyhow::{Context as _, bail};
use humanoidpano::model::weights::Weights;
use indicatif::{MultiProgress, ProgressBar, ProgressStyle};
use review::batch::{Batch, Event, review_all, write_outputs};
use review::collect::collect_runs;
use review::flags::{Thresholds, explain};
use review::measure::{ModelRun, ReviewOptions};
use review::report::ReportContext;
use review::{Flag, RunReview};

use crate::train::{Accumulate, LogitAdjust};

#[derive(Debug, clap::Args)]
pub struct ReviewArgs {
    /// MCAP files, rosbag2 bag folders, or folders to search for both (never modified).
    pub paths: Vec<PathBuf>,
    /// Output folder: runs.parquet, frames.parquet, report.html and parts/ (one file per run, for resuming).
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Run this model on every frame with ground truth (else the predictions recorded in the file are scored).
    #[arg(long)]
    pub weights: Option<PathBuf>,
    #[command(flatten)]
    pub logit_adjust: LogitAdjust,
    #[command(flatten)]
    pub accumulate: Accumulate,
    /// Skip the quick refinement of the extrinsic (the NID and tracked rotation are still measured).
    #[arg(long)]
    pub no_refine: bool,
    /// Frames the calibration measures score, spread evenly over each run.
    #[arg(long, default_value_t = 20)]
    pub calib_frames: usize,
    /// Working width of the panoramas for the calibration measures, pixels.
    #[arg(long, default_value_t = ReviewOptions::default().calib_width_px)]
    pub calib_width: u32,
    /// Runs reviewed at once (default: the CPU count).
    #[arg(long)]
    pub jobs: Option<usize>,
    /// Memory the concurrent runs may use, GiB (a run is admitted with an estimate of its own).
    #[arg(long, default_value_t = 4.0)]
    pub memory_gb: f64,
    /// Flag |camera-LiDAR stamp offset| above this, ms.
    #[arg(long, default_value_t = Thresholds::default().max_offset_ms)]
    pub max_offset_ms: f64,
    /// Flag a recorded extrinsic off by more than this, degrees.
    #[arg(long, default_value_t = Thresholds::default().max_extrinsic_deg)]
    pub max_extrinsic_deg: f64,
    /// Flag a recorded extrinsic whose translation is off by more than this, metres.
    #[arg(long, default_value_t = Thresholds::default().max_extrinsic_m)]
    pub max_extrinsic_m: f64,
    /// Flag frames whose best rotation moves from the run's own by more than this, degrees.
    #[arg(long, default_value_t = Thresholds::default().max_drift_deg)]
    pub max_drift_deg: f64,
    /// Flag frames where the model's accuracy is below this (0..1).
    #[arg(long, default_value_t = Thresholds::default().min_frame_accuracy)]
    pub min_frame_accuracy: f64,
    /// Write only the parts (one per run), no tables or report (for a distributed driver).
    #[arg(long)]
    pub parts_only: bool,
    /// Make the tables and the report from every part in OUT/parts, reviewing nothing.
    #[arg(long, conflicts_with = "paths")]
    pub merge: bool,
    /// Print the runs PATH... holds (one absolute path per line) and exit.
    #[arg(long)]
    pub list: bool,
    /// Review every run again, ignoring up-to-date parts.
    #[arg(long)]
    pub fresh: bool,
    /// Print the run rows as JSON instead of the summary.
    #[arg(long)]
    pub json: bool,
}

fn thresholds(args: &ReviewArgs) -> anyhow::Result<Thresholds> {
    let t = Thresholds {
        max_offset_ms: args.max_offset_ms,
        max_extrinsic_deg: args.max_extrinsic_deg,
        max_extrinsic_m: args.max_extrinsic_m,
        max_drift_deg: args.max_drift_deg,
        min_frame_accuracy: args.min_frame_accuracy,
    };
    for (flag, value, max) in [
        ("--max-offset-ms", t.max_offset_ms, 10_000.0),
        ("--max-extrinsic-deg", t.max_extrinsic_deg, 180.0),
        ("--max-extrinsic-m", t.max_extrinsic_m, 10.0),
        ("--max-drift-deg", t.max_drift_deg, 180.0),
        ("--min-frame-accuracy", t.min_frame_accuracy, 1.0),
    ] {
        if !(value.is_finite() && (0.0..=max).contains(&value)) {
            bail!("{flag} {value}: must be within 0..={max}");
        }
    }
    Ok(t)
}

fn context(thresholds: &Thresholds) -> ReportContext {
    let command = std::env::args().map(|a| review::report::shell_quote(&a)).collect::<Vec<_>>().join(" ");
    ReportContext {
        title: "hpano review".into(),
        generated_at: utc_now(),
        command,
        thresholds: thresholds.named(),
    }
}

pub fn run(args: ReviewArgs) -> anyhow::Result<()> {
    let thresholds = thresholds(&args)?;
    if args.list {
        if args.paths.is_empty() {
            bail!("--list needs PATH...");
        }
        for run in collect_runs(&args.paths)? {
            println!("{}", run.display());
        }
        return Ok(());
    }
    let out = args.out.clone().context("--out DIR is required")?;
    if args.merge {
        let parts = review::parts::read_parts(&out)?;
        if parts.is_empty() {
            bail!("{}: no parts to merge", review::parts::parts_dir(&out).display());
        }
        let reviews: Vec<RunReview> = parts.into_iter().map(|p| p.review).collect();
        let paths = write_outputs(&out, &reviews, &context(&thresholds))?;
        return summarise(&reviews, &thresholds, &paths, args.json);
    }
    if args.paths.is_empty() {
        bail!("give PATH... (recordings or folders), or --merge");
    }
    if !(1..=100_000).contains(&args.calib_frames) {
        bail!("--calib-frames {}: must be within 1..=100000", args.calib_frames);
    }
    if !(64..=16384).contains(&args.calib_width) {
        bail!("--calib-width {}: must be within 64..=16384", args.calib_width);
    }
    if !(args.memory_gb.is_finite() && args.memory_gb > 0.0 && args.memory_gb <= 65536.0) {
        bail!("--memory-gb {}: must be above 0", args.memory_gb);
    }
    let jobs = args.jobs.unwrap_or_else(|| std::thread::available_parallelism().map_or(1, |n| n.get()));
    if jobs == 0 || jobs > 64 {
        bail!("--jobs {jobs}: must be within 1..=64");
    }
    let runs = collect_runs(&args.paths)?;
    let weights = match &args.weights {
        Some(p) => Some(Weights::load(p).with_context(|| format!("loading {}", p.display()))?),
        None => None,
    };
    let model = weights.as_ref().map(|w| w.model()).transpose()?;
    let adjustment = weights.as_ref().map(|w| args.logit_adjust.offsets(w)).transpose()?.flatten();
    let depth = args.accumulate.options(weights.as_ref())?;
    let model_run = match (&weights, &model, &args.weights) {
        (Some(w), Some(m), Some(path)) => Some(ModelRun {
            model: m,
            cfg: &w.config,
            adjustment: adjustment.as_deref(),
            depth,
            id: format!(
                "{}:{}:{}:{}",
                path.display(),
                std::fs::metadata(path).map_or(0, |m| m.len()),
                args.logit_adjust.tau,
                depth.accumulate_s
            ),
        }),
        _ => None,
    };
    let batch = Batch {
        runs,
        out: out.clone(),
        options: ReviewOptions {
            thresholds,
            calib_frames: args.calib_frames,
            calib_width_px: args.calib_width,
            refine: !args.no_refine,
            ..ReviewOptions::default()
        },
        model: model_run,
        jobs,
        memory_budget_bytes: (args.memory_gb * (1u64 << 30) as f64) as u64,
        fresh: args.fresh,
    };
    let bars = Bars::new(batch.runs.len());
    let cancel = AtomicBool::new(false);
    let outcome = review_all(&batch, &|event| bars.show(&event), &cancel)?;
    bars.overall.finish_and_clear();
    eprintln!(
        "reviewed {} run(s), {} reused from {}",
        outcome.reviewed,
        outcome.reused,
        review::parts::parts_dir(&out).display()
    );
    if args.parts_only {
        return Ok(());
    }
    let paths = write_outputs(&out, &outcome.reviews, &context(&thresholds))?;
    summarise(&outcome.reviews, &thresholds, &paths, args.json)
}

/// The overall bar and one bar per run in progress.
struct Bars {
    multi: MultiProgress,
    overall: ProgressBar,
    runs: Mutex<Vec<Option<ProgressBar>>>,
}

impl Bars {
    fn new(total: usize) -> Self {
        let multi = MultiProgress::new();
        let overall = multi.add(crate::progress::bar(total as u64, "runs"));
        Self { multi, overall, runs: Mutex::new(vec![None; total]) }
    }

    fn show(&self, event: &Event<'_>) {
        let Ok(mut runs) = self.runs.lock() else { return };
        match event {
            Event::Started { index, path } => {
                let bar = self.multi.add(ProgressBar::new(1));
                bar.set_style(
                    ProgressStyle::with_template("{prefix:>12} {msg:<12} [{bar:30.cyan/blue}] {pos}/{len}")
                        .unwrap_or_else(|_| ProgressStyle::default_bar())
                        .progress_chars("=> "),
                );
                let name = path.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
                bar.set_prefix(name.chars().take(12).collect::<String>());
                runs[*index] = Some(bar);
            }
            Event::Progress { index, progress } => {
                if let Some(bar) = &runs[*index] {
                    bar.set_message(progress.stage.as_str());
                    bar.set_length(progress.total as u64);
                    bar.set_position(progress.done as u64);
                }
            }
            Event::Finished { index, .. } => {
                if let Some(bar) = runs[*index].take() {
                    bar.finish_and_clear();
                    self.multi.remove(&bar);
                }
                self.overall.inc(1);
            }
        }
    }
}

fn summarise(
    reviews: &[RunReview],
    thresholds: &Thresholds,
    paths: &[PathBuf; 3],
    json: bool,
) -> anyhow::Result<()> {
    if json {
        let rows: Vec<_> = reviews.iter().map(|r| &r.run).collect();
        println!("{}", serde_json::to_string_pretty(&rows)?);
        return Ok(());
    }
    let frames: usize = reviews.iter().map(|r| r.frames.len()).sum();
    let flagged = reviews.iter().filter(|r| !r.run.flags.is_empty()).count();
    println!("{} runs, {frames} frames, {flagged} flagged", reviews.len());
    for review in reviews.iter().filter(|r| !r.run.flags.is_empty()) {
        println!("{}", review.run.path);
        for &flag in &review.run.flags {
            println!("  {:<15} {}", flag.as_str(), explain(flag, &review.run, &review.frames, thresholds));
            let at: Vec<String> = review
                .frames
                .iter()
                .filter(|f| f.flags.contains(&flag))
                .take(8)
                .map(|f| f.frame.to_string())
                .collect();
            if !at.is_empty() && flag != Flag::Unreadable {
                println!("  {:<15} frames {}{}", "", at.join(", "), if at.len() == 8 { ", ..." } else { "" });
            }
        }
    }
    for path in paths {
        println!("wrote {}", path.display());
    }
    Ok(())
}

/// The current UTC time as `YYYY-MM-DD HH:MM:SSZ` (civil-from-days, no time-zone database needed).
fn utc_now() -> String {
    let secs =
        std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).map_or(0, |d| d.as_secs()) as i64;
    let (days, rem) = (secs.div_euclid(86_400), secs.rem_euclid(86_400));
    let z = days + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z - era * 146_097;
    let yoe = (doe - doe / 1460 + doe / 36_524 - doe / 146_096) / 365;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let day = doy - (153 * mp + 2) / 5 + 1;
    let month = if mp < 10 { mp + 3 } else { mp - 9 };
    let year = yoe + era * 400 + i64::from(month <= 2);
    format!("{year:04}-{month:02}-{day:02} {:02}:{:02}:{:02}Z", rem / 3600, rem % 3600 / 60, rem % 60)
}
