//! The MCAP reader on a large recording (`scripts/bench_container` makes the files and runs this):
//! open + index with the summary and without one (linear fallback), seek latency, peak memory per phase, and
//! linear-scan throughput against `cat FILE > /dev/null` of the same file in the same run.
//!
//! `container_bench [--runs N] [--seeks N] [--json OUT.json] WITH_SUMMARY.mcap NO_SUMMARY.mcap`
//!
//! Every measured run is a child process (this binary again, `--phase ...`), so each phase's peak memory is
//! its own. Each measurement has one cold run, after the file's pages are dropped from the page cache
//! (`dd iflag=nocache`: no root needed; the host may still cache the virtual disk), and `--runs` warm runs
//! (default 5) whose median is reported; the seeks (`--seeks` per channel, default 200) run once with the
//! file's pages dropped after opening and once with the whole file cached. Prints a table on stderr and the
//! JSON on stdout.

use std::{
    path::{Path, PathBuf},
    process::{Command, Stdio},
    time::Instant,
};

use serde_json::{Value, json};

mod page_cache;
mod phase;
mod table;

type AnyResult<T> = Result<T, Box<dyn std::error::Error>>;

const USAGE: &str =
    "usage: container_bench [--runs N] [--seeks N] [--json OUT.json] WITH_SUMMARY.mcap NO_SUMMARY.mcap";

fn main() -> std::process::ExitCode {
    match run() {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(err) => {
            eprintln!("container_bench: {err}");
            std::process::ExitCode::FAILURE
        }
    }
}

fn run() -> AnyResult<()> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    if args.first().map(String::as_str) == Some("--phase") {
        let value = phase::run(&args[1..])?;
        println!("{value}");
        return Ok(());
    }
    let config = Config::parse(&args)?;
    let report = run_all(&config)?;
    table::print(&report);
    let text = serde_json::to_string_pretty(&report)?;
    if let Some(path) = &config.json {
        std::fs::write(path, &text)?;
    }
    println!("{text}");
    Ok(())
}

#[derive(Debug)]
struct Config {
    runs: usize,
    seeks: usize,
    json: Option<PathBuf>,
    with_summary: PathBuf,
    no_summary: PathBuf,
}

impl Config {
    fn parse(args: &[String]) -> AnyResult<Self> {
        let (mut runs, mut seeks, mut json, mut files) = (5, 200, None, Vec::new());
        let mut args = args.iter();
        while let Some(arg) = args.next() {
            let mut value = || args.next().ok_or(USAGE);
            match arg.as_str() {
                "--runs" => runs = value()?.parse()?,
                "--seeks" => seeks = value()?.parse()?,
                "--json" => json = Some(PathBuf::from(value()?)),
                _ if !arg.starts_with('-') => files.push(PathBuf::from(arg)),
                _ => return Err(format!("unexpected argument {arg:?}\n{USAGE}").into()),
            }
        }
        let [with_summary, no_summary]: [PathBuf; 2] = files.try_into().map_err(|_| USAGE)?;
        if runs == 0 || seeks == 0 {
            return Err("--runs and --seeks must be at least 1".into());
        }
        Ok(Self { runs, seeks, json, with_summary, no_summary })
    }
}

/// One measurement: its cold run and its warm runs.
#[derive(Debug)]
struct Measured {
    cold: Value,
    warm: Vec<Value>,
}

impl Measured {
    fn to_json(&self, bytes: u64) -> Value {
        let mut secs: Vec<f64> = self.warm.iter().filter_map(|run| run["secs"].as_f64()).collect();
        secs.sort_by(f64::total_cmp);
        let median = (!secs.is_empty()).then(|| median(&secs));
        let throughput = |secs: Option<f64>| secs.map(|secs| bytes as f64 / secs * 1e-6);
        let runs = || self.warm.iter().chain(std::iter::once(&self.cold));
        let peak = |key: &str| runs().filter_map(|run| run["memory"][key].as_u64()).max();
        let cold_secs = self.cold["secs"].as_f64();
        json!({
            "cold": self.cold,
            "warm": self.warm,
            "cold_secs": cold_secs,
            "cold_mb_per_s": throughput(cold_secs),
            "warm_runs": secs.len(),
            "warm_secs": secs,
            "warm_median_secs": median,
            "warm_median_mb_per_s": throughput(median),
            "vm_hwm_kb": peak("vm_hwm_kb"),
            "peak_rss_anon_kb": peak("peak_rss_anon_kb"),
            "peak_rss_file_kb": peak("peak_rss_file_kb"),
            "max_runqueue_wait_secs": runs().filter_map(|run| run["runqueue_wait_secs"].as_f64()).reduce(f64::max),
        })
    }
}

fn median(sorted: &[f64]) -> f64 {
    let mid = sorted.len() / 2;
    if sorted.len() % 2 == 1 { sorted[mid] } else { 0.5 * (sorted[mid - 1] + sorted[mid]) }
}

fn run_all(config: &Config) -> AnyResult<Value> {
    let (a, b) = (&config.with_summary, &config.no_summary);
    let bytes = |path: &Path| std::fs::metadata(path).map(|m| m.len());
    let (a_bytes, b_bytes) = (bytes(a)?, bytes(b)?);
    let mut resident = Vec::new();
    let load_start = load_average();

    eprintln!("open with the summary ...");
    let open_summary = measure(config, a, &mut resident, &["open"])?;
    let seeks = config.seeks.to_string();
    eprintln!("seeks, cold page cache ...");
    // The child drops the file's pages itself, after opening.
    let seek_cold = child(&["seek", &seeks, "--drop-cache"], a)?;
    // cat and the forced linear scan alternate, so both see the same page cache.
    eprintln!("linear scan of the file with a summary (force_linear_scan) and cat ...");
    let (cat_a, forced_linear) = measure_pair(config, a, &mut resident, &["open-linear"])?;
    eprintln!("seeks, warm page cache ...");
    let seek_warm = child(&["seek", &seeks], a)?;
    page_cache::drop(a)?; // Room for the other file.
    eprintln!("open without a summary (linear fallback) and cat ...");
    let (cat_b, open_no_summary) = measure_pair(config, b, &mut resident, &["open"])?;

    let (cat_a, forced_linear) = (cat_a.to_json(a_bytes), forced_linear.to_json(a_bytes));
    let (cat_b, open_no_summary) = (cat_b.to_json(b_bytes), open_no_summary.to_json(b_bytes));
    let linear_scan_over_cat = json!({
        "no_summary": throughput_ratio(&open_no_summary, &cat_b),
        "forced_linear": throughput_ratio(&forced_linear, &cat_a),
    });
    Ok(json!({
        "machine": machine(),
        "load_average": { "start": load_start, "end": load_average() },
        "unix_time": std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH)?.as_secs(),
        "runs": { "cold": 1, "warm": config.runs },
        "files": {
            "with_summary": { "path": a, "bytes": a_bytes },
            "no_summary": { "path": b, "bytes": b_bytes },
        },
        "open_with_summary": open_summary.to_json(a_bytes),
        "open_no_summary": open_no_summary,
        "open_forced_linear": forced_linear,
        "cat_with_summary": cat_a,
        "cat_no_summary": cat_b,
        "linear_scan_over_cat": linear_scan_over_cat,
        "seek_cold_page_cache": seek_cold,
        "seek_warm_page_cache": seek_warm,
        "page_cache_resident_before_cold_runs": resident,
    }))
}

/// The reader's linear-scan throughput over `cat`'s, cold and warm (medians).
fn throughput_ratio(reader: &Value, cat: &Value) -> Value {
    let ratio = |key: &str| Some(reader[key].as_f64()? / cat[key].as_f64()?);
    json!({ "warm": ratio("warm_median_mb_per_s"), "cold": ratio("cold_mb_per_s") })
}

/// The phase `phase` on `file`: a cold run (after dropping `file`'s pages), then `config.runs` warm ones.
fn measure(config: &Config, file: &Path, resident: &mut Vec<Value>, phase: &[&str]) -> AnyResult<Measured> {
    let cold = cold(file, resident, || child(phase, file))?;
    let warm = (0..config.runs).map(|_| child(phase, file)).collect::<AnyResult<_>>()?;
    Ok(Measured { cold, warm })
}

/// `cat FILE > /dev/null` and the phase `phase` on `file`: each cold once, then alternating warm runs.
fn measure_pair(
    config: &Config,
    file: &Path,
    resident: &mut Vec<Value>,
    phase: &[&str],
) -> AnyResult<(Measured, Measured)> {
    let mut cat = Measured { cold: cold(file, resident, || cat_secs(file))?, warm: Vec::new() };
    let mut reader = Measured { cold: cold(file, resident, || child(phase, file))?, warm: Vec::new() };
    for _ in 0..config.runs {
        cat.warm.push(cat_secs(file)?);
        reader.warm.push(child(phase, file)?);
    }
    Ok((cat, reader))
}

/// Runs `run` after dropping `file` from the page cache, noting how much of it was still resident.
fn cold(file: &Path, resident: &mut Vec<Value>, run: impl FnOnce() -> AnyResult<Value>) -> AnyResult<Value> {
    page_cache::drop(file)?;
    resident.push(json!({ "file": file, "resident_bytes": page_cache::resident_bytes(file) }));
    run()
}

fn cat_secs(file: &Path) -> AnyResult<Value> {
    let started = Instant::now();
    let status = Command::new("cat").arg(file).stdout(Stdio::null()).status()?;
    if !status.success() {
        return Err(format!("cat {} failed", file.display()).into());
    }
    Ok(json!({ "secs": started.elapsed().as_secs_f64() }))
}

/// Runs this binary with `--phase PHASE.. FILE` and parses its JSON.
fn child(phase: &[&str], file: &Path) -> AnyResult<Value> {
    let mut command = Command::new(std::env::current_exe()?);
    command.arg("--phase").arg(phase[0]).arg(file).args(&phase[1..]);
    let out = command.stderr(Stdio::inherit()).output()?;
    if !out.status.success() {
        return Err(format!("phase {phase:?} on {} failed ({})", file.display(), out.status).into());
    }
    Ok(serde_json::from_slice(&out.stdout)?)
}

/// The 1-minute load average (other work on the machine competes for its cores).
fn load_average() -> Option<f64> {
    std::fs::read_to_string("/proc/loadavg").ok()?.split_whitespace().next()?.parse().ok()
}

fn machine() -> Value {
    let meminfo = std::fs::read_to_string("/proc/meminfo").unwrap_or_default();
    let cpu = std::fs::read_to_string("/proc/cpuinfo").unwrap_or_default();
    let model = cpu
        .lines()
        .find_map(|line| line.strip_prefix("model name"))
        .map(|rest| rest.trim_start_matches([' ', '\t', ':']));
    json!({
        "cores": std::thread::available_parallelism().map(usize::from).ok(),
        "cpu": model,
        "mem_total_kb": phase::status_kb(&meminfo, "MemTotal"),
    })
}
