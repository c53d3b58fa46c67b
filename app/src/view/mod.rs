//! `hpano view [FILE]`: the egui window over OpenGL (glow) or wgpu (no FILE: the bundled sample walk).
//! Owns the window's arguments and start-up; the layout is `app`'s, background work `loader`'s.

mod app;
mod jobs;
pub mod loader;
#[cfg(not(target_arch = "wasm32"))]
mod predict;
mod timeline;

#[cfg(target_arch = "wasm32")]
pub use app::{Startup, ViewerApp};

#[cfg(not(target_arch = "wasm32"))]
pub use desktop::*;

/// The window's command line and start-up (the browser build starts in `web`).
#[cfg(not(target_arch = "wasm32"))]
mod desktop {
    use std::path::PathBuf;
    use std::sync::Arc;

    use anyhow::Context as _;

    use super::app;
    use super::predict::LiveModel;
    use crate::train::{Accumulate, LogitAdjust};

    /// The sample walk opened when no file is given.
    pub const SAMPLE_WALK: &str = "sample_logs/walk_clean.mcap";

    #[derive(Debug, clap::Args)]
    pub struct ViewArgs {
        /// The MCAP recording or rosbag2 bag folder to show (default: the bundled sample walk,
        /// sample_logs/walk_clean.mcap).
        pub file: Option<PathBuf>,
        /// Frame to show first.
        #[arg(long, default_value_t = 0)]
        pub frame: usize,
        /// Save a PNG of the window once the first frame is drawn and the recording scored, then exit.
        #[arg(long)]
        pub screenshot: Option<PathBuf>,
        /// Window size in points, WIDTHxHEIGHT (default 1600x1000, or the size the window last had; given,
        /// it wins over the remembered size).
        #[arg(long)]
        pub size: Option<String>,
        /// How the window is drawn: `glow` (OpenGL) or `wgpu` (Vulkan, Metal, DX12). Both draw the same
        /// picture; under Mesa's software rasterizers (no GPU: llvmpipe, lavapipe) glow's pass is about
        /// 4-5x cheaper (docs/benchmarks.md).
        #[arg(long, value_enum, default_value_t = Renderer::Glow)]
        pub renderer: Renderer,
        /// Memory for decoded frames, MiB.
        #[arg(long, default_value_t = 1024)]
        pub cache_mb: usize,
        /// Frame-decoding threads.
        #[arg(long, default_value_t = 2)]
        pub workers: usize,
        /// Ignore the remembered layout, settings and window size.
        #[arg(long)]
        pub fresh: bool,
        /// Benchmark the window: seek to N random frames one after another and print each click -> frame
        /// drawn latency (p50, p95, max) and the decoded width, then the full-resolution zoom, idle UI frames
        /// and the `--playback-bench`; closes the window when done (works under Xvfb).
        #[arg(long, value_name = "N")]
        pub scrub_bench: Option<usize>,
        /// Benchmark 1x playback for SECONDS (frames due, drawn on time, dropped), after any --scrub-bench.
        #[arg(long, value_name = "SECONDS")]
        pub playback_bench: Option<f64>,
        /// Print the benchmark's figures as one JSON object.
        #[arg(long)]
        pub json: bool,
        /// Weights written by `hpano train`: when the recording carries no prediction, the model runs on the
        /// frame shown (in the background, as `hpano infer` does), drawing its prediction and SDA trace.
        #[arg(long)]
        pub weights: Option<PathBuf>,
        /// With --weights: trace the query cells (measured and, with ground queries, the others) whose row
        /// and column are multiples of N (every layer).
        #[arg(long, default_value_t = 10)]
        pub trace_stride: usize,
        #[command(flatten)]
        pub logit_adjust: LogitAdjust,
        /// With --weights.
        #[command(flatten)]
        pub accumulate: Accumulate,
    }

    /// The window's renderer (`--renderer`).
    #[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
    pub enum Renderer {
        Glow,
        Wgpu,
    }

    impl From<Renderer> for eframe::Renderer {
        fn from(renderer: Renderer) -> Self {
            match renderer {
                Renderer::Glow => eframe::Renderer::Glow,
                Renderer::Wgpu => eframe::Renderer::Wgpu,
            }
        }
    }

    /// The sample walk: relative to the working directory, else to the repository this binary was built in.
    fn default_file() -> PathBuf {
        let here = PathBuf::from(SAMPLE_WALK);
        if here.exists() {
            return here;
        }
        let built = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("..").join(SAMPLE_WALK);
        if built.exists() { built } else { here }
    }

    fn parse_size(text: &str) -> anyhow::Result<[f32; 2]> {
        let (w, h) = text.split_once('x').context("--size must look like 1600x1000")?;
        let w: f32 = w.trim().parse().context("--size width")?;
        let h: f32 = h.trim().parse().context("--size height")?;
        anyhow::ensure!(
            (200.0..=16384.0).contains(&w) && (200.0..=16384.0).contains(&h),
            "--size {w}x{h} out of range"
        );
        Ok([w, h])
    }

    /// The benchmark the flags ask for, if any.
    fn bench_plan(args: &ViewArgs) -> anyhow::Result<Option<app::BenchPlan>> {
        let playback_s = args.playback_bench.unwrap_or(0.0);
        anyhow::ensure!(
            playback_s.is_finite() && (0.0..=3600.0).contains(&playback_s),
            "--playback-bench {playback_s}: seconds from 0 to 3600"
        );
        let seeks = args.scrub_bench.unwrap_or(0);
        anyhow::ensure!(seeks <= 100_000, "--scrub-bench {seeks}: at most 100000 seeks");
        if args.scrub_bench.is_none() && args.playback_bench.is_none() {
            anyhow::ensure!(!args.json, "--json goes with --scrub-bench or --playback-bench");
            return Ok(None);
        }
        let renderer = match args.renderer {
            Renderer::Glow => "glow",
            Renderer::Wgpu => "wgpu",
        };
        Ok(Some(app::BenchPlan { seeks, playback_s, json: args.json, renderer }))
    }

    /// The window's size in points and whether eframe may remember it (and restore it over the size asked
    /// for): only when neither `--size` nor `--fresh` is given.
    fn window_size(size: Option<&str>, fresh: bool) -> anyhow::Result<([f32; 2], bool)> {
        Ok((parse_size(size.unwrap_or("1600x1000"))?, size.is_none() && !fresh))
    }

    pub fn run(args: ViewArgs) -> anyhow::Result<()> {
        let (size, persist_window) = window_size(args.size.as_deref(), args.fresh)?;
        // A bad weights file is refused here, before the window opens.
        let live_model = match &args.weights {
            Some(path) => {
                Some(Arc::new(LiveModel::load(path, args.logit_adjust, args.trace_stride, args.accumulate)?))
            }
            None => None,
        };
        let bench = bench_plan(&args)?;
        let startup = app::Startup {
            file: Some(args.file.unwrap_or_else(default_file)),
            first_frame: args.frame,
            screenshot: args.screenshot,
            cache_bytes: args.cache_mb.max(64) << 20,
            workers: args.workers.clamp(1, 16),
            fresh: args.fresh,
            bench,
            live_model,
        };
        let options = eframe::NativeOptions {
            viewport: egui::ViewportBuilder::default()
                .with_title("hpano viewer")
                .with_inner_size(size)
                .with_drag_and_drop(true),
            renderer: args.renderer.into(),
            persist_window,
            // egui's dithering adds up to half a level of noise to every interpolated pixel: the panorama
            // should show its own pixels (a calibration is judged on them), and the noise costs a software
            // renderer a little shading per pixel.
            dithering: false,
            ..Default::default()
        };
        eframe::run_native(
            "hpano",
            options,
            Box::new(move |cc| Ok(Box::new(app::ViewerApp::new(cc, startup)))),
        )
        .map_err(|err| anyhow::anyhow!("the viewer window failed: {err}"))
    }

    #[cfg(test)]
    mod tests {
        use super::*;

        #[test]
        fn size_parses_and_rejects_nonsense() {
            assert_eq!(parse_size("800x500").unwrap(), [800.0, 500.0]);
            assert!(parse_size("800").is_err());
            assert!(parse_size("0x500").is_err());
            assert!(parse_size("axb").is_err());
        }

        #[test]
        fn a_size_asked_for_or_fresh_wins_over_the_remembered_one() {
            assert_eq!(window_size(None, false).unwrap(), ([1600.0, 1000.0], true));
            assert_eq!(window_size(Some("800x500"), false).unwrap(), ([800.0, 500.0], false));
            assert_eq!(window_size(None, true).unwrap(), ([1600.0, 1000.0], false));
            assert!(window_size(Some("0x0"), false).is_err());
        }
    }
}
