//! Writes a benchmark recording (`synthetic::load`):
//!
//! `cargo run --release -p synthetic --example make_large_recording -- [--preset 1gb|10gb] [--frames N]
//! [--no-summary] OUT.mcap` (default preset 1gb, 2200 frames, about 1.04 GB; 10gb: 7680 x 3840 panoramas
//! and 20 000-point scans, about 10 GB). `--no-summary` writes the same recording without a summary
//! section (footer `summary_start` 0). `--strip-summary IN.mcap OUT.mcap` makes that copy of an existing
//! recording instead, without writing it anew.

use std::{path::Path, time::Instant};

use synthetic::load::{self, LoadSpec};

const USAGE: &str = "usage: make_large_recording [--preset 1gb|10gb] [--frames N] [--no-summary] OUT.mcap\n       \
                     make_large_recording --strip-summary IN.mcap OUT.mcap";

fn main() -> std::process::ExitCode {
    match run() {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(err) => {
            eprintln!("make_large_recording: {err}");
            std::process::ExitCode::FAILURE
        }
    }
}

fn run() -> Result<(), Box<dyn std::error::Error>> {
    let (mut preset, mut frames) = ("1gb".to_owned(), None);
    let (mut no_summary, mut strip_from, mut out) = (false, None, None);
    let mut args = std::env::args().skip(1);
    while let Some(arg) = args.next() {
        match arg.as_str() {
            "--preset" => preset = args.next().ok_or(USAGE)?,
            "--frames" => frames = Some(args.next().ok_or(USAGE)?.parse()?),
            "--no-summary" => no_summary = true,
            "--strip-summary" => strip_from = Some(args.next().ok_or(USAGE)?),
            "-h" | "--help" => {
                println!("{USAGE}");
                return Ok(());
            }
            _ if out.is_none() && !arg.starts_with('-') => out = Some(arg),
            _ => return Err(format!("unexpected argument {arg:?}\n{USAGE}").into()),
        }
    }
    let out = out.ok_or(USAGE)?;
    let mut spec = LoadSpec::preset(&preset).ok_or_else(|| format!("unknown preset {preset:?}\n{USAGE}"))?;
    spec.frames = frames.unwrap_or(spec.frames);
    let started = Instant::now();
    if let Some(input) = strip_from {
        let bytes = load::write_without_summary(input.as_ref(), out.as_ref())?;
        println!("{out}: {bytes} bytes, no summary ({:.1} s)", started.elapsed().as_secs_f64());
        return Ok(());
    }
    if no_summary {
        // Written with its summary beside the output first, then copied without it.
        let full = format!("{out}.with-summary");
        write(Path::new(&full), spec)?;
        let copied = load::write_without_summary(full.as_ref(), out.as_ref());
        std::fs::remove_file(&full)?;
        copied?;
    } else {
        write(out.as_ref(), spec)?;
    }
    let bytes = std::fs::metadata(&out)?.len();
    let secs = started.elapsed().as_secs_f64();
    println!(
        "{out}: {bytes} bytes, {} frames, {secs:.1} s ({:.0} MB/s)",
        spec.frames,
        bytes as f64 * 1e-6 / secs
    );
    Ok(())
}

/// Writes `spec` to `path`, with a progress line on stderr every 5 % of the frames.
fn write(path: &Path, spec: LoadSpec) -> recording::Result<()> {
    let started = Instant::now();
    let step = (spec.frames / 20).max(1);
    load::write_large_recording(path, spec, |frame| {
        let done = frame + 1;
        if done % step == 0 || done == spec.frames {
            let secs = started.elapsed().as_secs_f64();
            let left = secs / done as f64 * (spec.frames - done) as f64;
            eprintln!("frame {done}/{} ({:.0} %), {secs:.0} s, about {left:.0} s left", spec.frames, {
                100.0 * done as f64 / spec.frames as f64
            });
        }
    })
}
