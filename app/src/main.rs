//! `hpano`: the command line (and, later, the window) over the hpano libraries.
//! Each subcommand lives in its own module; this file only parses arguments and dispatches.

mod info;
mod progress;
mod synth;

use clap::{Parser, Subcommand};

#[derive(Debug, Parser)]
#[command(name = "hpano", version, about = "HumanoidPano perception and visual debugging tool")]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Debug, Subcommand)]
enum Command {
    /// Summarise a recording: channels, decoded types, rates, sensor layouts, stamp offsets, gaps.
    Info(info::InfoArgs),
    /// Write a synthetic humanoid recording (panorama + Mid-360 + BEV ground truth).
    Synth(synth::SynthArgs),
}

fn main() -> std::process::ExitCode {
    let cli = Cli::parse();
    let result = match cli.command {
        Command::Info(args) => info::run(args),
        Command::Synth(args) => synth::run(args),
    };
    match result {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(err) => {
            eprintln!("error: {err:#}");
            std::process::ExitCode::FAILURE
        }
    }
}
