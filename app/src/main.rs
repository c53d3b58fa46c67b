//! `hpano`: the command line and the viewer window over the hpano libraries; built for wasm32, the viewer
//! in a browser page (`web`, `scripts/web`).
//! Each subcommand lives in its own module; this file only parses arguments and dispatches.

#[cfg(not(target_arch = "wasm32"))]
mod alloc;
#[cfg(all(test, not(target_arch = "wasm32")))]
mod bag_tests;
#[cfg(not(target_arch = "wasm32"))]
mod calib;
#[cfg(not(target_arch = "wasm32"))]
mod drift;
#[cfg(not(target_arch = "wasm32"))]
mod eval;
#[cfg(not(target_arch = "wasm32"))]
mod export;
#[cfg(not(target_arch = "wasm32"))]
mod infer;
#[cfg(not(target_arch = "wasm32"))]
mod info;
#[cfg(not(target_arch = "wasm32"))]
mod progress;
#[cfg(not(target_arch = "wasm32"))]
mod review;
#[cfg(not(target_arch = "wasm32"))]
mod serve;
#[cfg(not(target_arch = "wasm32"))]
mod synth;
#[cfg(not(target_arch = "wasm32"))]
mod train;
mod view;
#[cfg(target_arch = "wasm32")]
mod web;

#[cfg(not(target_arch = "wasm32"))]
use clap::{Parser, Subcommand};

/// The browser build's entry: eframe's web runner on the page's canvas.
#[cfg(target_arch = "wasm32")]
fn main() {
    web::start();
}

#[cfg(not(target_arch = "wasm32"))]
#[derive(Debug, Parser)]
#[command(name = "hpano", version, about = "HumanoidPano perception and visual debugging tool")]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[cfg(not(target_arch = "wasm32"))]
#[derive(Debug, Subcommand)]
enum Command {
    /// Summarise a recording: channels, decoded types, rates, sensor layouts, stamp offsets, gaps.
    Info(info::InfoArgs),
    /// Write a synthetic humanoid recording (panorama + Mid-360 + BEV ground truth).
    Synth(synth::SynthArgs),
    /// Train the HumanoidPano model on recordings with BEV ground truth.
    Train(train::TrainArgs),
    /// Run a trained model on a recording; writes a copy with BEV predictions and SDA traces.
    Infer(infer::InferArgs),
    /// Score a trained model (or a trivial baseline) on recordings with ground truth.
    Eval(eval::EvalArgs),
    /// Export a recording, with its derived layers (BEV, errors, attention, projections), to a Rerun .rrd.
    Export(export::ExportArgs),
    /// Refine the camera-LiDAR extrinsic automatically (headless) and export it.
    Calib(calib::CalibArgs),
    /// Per-frame alignment of a recording at an extrinsic; with --track, each frame's best rotation (drift).
    Drift(drift::DriftArgs),
    /// Review many recordings (files, bag folders, folders): Parquet tables and an HTML report.
    Review(review::ReviewArgs),
    /// Open the viewer window on a recording (default: the bundled sample walk).
    View(view::ViewArgs),
    /// Serve the browser build of the viewer (made by scripts/web) on localhost.
    Serve(serve::ServeArgs),
}

#[cfg(not(target_arch = "wasm32"))]
fn main() -> std::process::ExitCode {
    let cli = Cli::parse();
    // Model passes (train, infer, eval, the viewer's inspector) reuse freed memory instead of re-faulting it.
    alloc::keep_freed_memory();
    let result = match cli.command {
        Command::Info(args) => info::run(args),
        Command::Synth(args) => synth::run(args),
        Command::Train(args) => train::run(args),
        Command::Infer(args) => infer::run(args),
        Command::Eval(args) => eval::run(args),
        Command::Export(args) => export::run(args),
        Command::Calib(args) => calib::run(args),
        Command::Drift(args) => drift::run(args),
        Command::Review(args) => review::run(args),
        Command::View(args) => view::run(args),
        Command::Serve(args) => serve::run(args),
    };
    match result {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(err) => {
            eprintln!("error: {err:#}");
            std::process::ExitCode::FAILURE
        }
    }
}
