//! `hpano export` and the viewer's "Export to Rerun" dialog: a whole reviewed run, with our derived layers,
//! as a Rerun `.rrd` file. Options, progress and cancel only; the conversion is `rerun_export`'s.

use std::ops::ControlFlow;
use std::path::{Path, PathBuf};
use std::sync::Arc;

use anyhow::{Context as _, bail};
use pipeline::jobs::JobError;
use recording::file::Recording;
use rerun_export::{ExportJob, ExportOptions, ExportSummary};

#[derive(Debug, clap::Args)]
pub struct ExportArgs {
    /// The MCAP recording or rosbag2 bag folder to export (never modified).
    pub file: PathBuf,
    /// Output `.rrd` file (written to a temp file and renamed when complete).
    #[arg(long, value_name = "OUT.rrd")]
    pub rerun: PathBuf,
    /// First exported time, seconds after the recording start (the earliest message of any topic).
    #[arg(long, value_name = "T")]
    pub from: Option<f64>,
    /// Last exported time (inclusive), seconds after the recording start.
    #[arg(long, value_name = "T")]
    pub to: Option<f64>,
    /// Export every N-th frame of the range.
    #[arg(long, value_name = "N", default_value_t = 1)]
    pub every: usize,
    /// Root frame of the 3-D view (falls back to the panorama's frame when /tf does not reach it).
    #[arg(long, default_value = "base_link")]
    pub world_frame: String,
    /// Range at which the range colours saturate, metres.
    #[arg(long, default_value_t = 20.0)]
    pub max_range: f32,
}

pub fn options(args: &ExportArgs) -> anyhow::Result<ExportOptions> {
    if args.rerun.extension().and_then(|e| e.to_str()) != Some("rrd") {
        bail!("--rerun {}: the output must be an .rrd file", args.rerun.display());
    }
    let options = ExportOptions {
        from_secs: args.from,
        to_secs: args.to,
        every: args.every,
        world_frame: args.world_frame.clone(),
        max_range_m: args.max_range,
        ..ExportOptions::default()
    };
    options.validate()?;
    Ok(options)
}

pub fn run(args: ExportArgs) -> anyhow::Result<()> {
    let options = options(&args)?;
    let recording =
        Recording::open(&args.file).with_context(|| format!("opening {}", args.file.display()))?;
    let bar = crate::progress::bar(0, "export");
    let summary = rerun_export::export(&recording, &options, &args.rerun, &mut |done, total| {
        bar.set_length(total as u64);
        bar.set_position(done as u64);
        ControlFlow::Continue(())
    })
    .with_context(|| format!("exporting {} to {}", args.file.display(), args.rerun.display()))?;
    bar.finish_and_clear();
    println!("{}", describe(&summary));
    for (warning, count) in &summary.warnings {
        eprintln!("warning ({count} frames): {warning}");
    }
    Ok(())
}

/// One line about a finished export, for the CLI and the viewer.
pub fn describe(summary: &ExportSummary) -> String {
    let frames = match (summary.first_frame, summary.last_frame) {
        (Some(first), Some(last)) => format!("{} frames ({first}..={last})", summary.frames),
        _ => format!("{} frames", summary.frames),
    };
    let mut line = format!(
        "{}: {frames}, world frame {}, {} LiDAR scans ({} points), BEV {} gt / {} pred, {} SDA traces, {:.1} MB",
        summary.path.display(),
        summary.world_frame,
        summary.lidar_scans,
        summary.lidar_points,
        summary.bev_gt,
        summary.bev_pred,
        summary.sda_traces,
        summary.bytes as f64 / 1e6
    );
    if let (Some(acc), Some(m_iou)) = (summary.acc, summary.m_iou) {
        line.push_str(&format!("; scored {} frames: Acc {acc:.4}, mIoU {m_iou:.4}", summary.scored_frames));
    }
    line
}

/// The viewer's "Export to Rerun" action: a File-menu entry, then a window that asks for the output path,
/// runs the export on a background thread with a progress bar and a Cancel button, and shows the result.
#[derive(Debug, Default)]
pub struct ExportDialog {
    /// The open recording and its path.
    recording: Option<(PathBuf, Arc<Recording>)>,
    /// The output path being edited, while the dialog asks for it.
    target: Option<String>,
    every: usize,
    job: Option<ExportJob>,
    /// The last result, as painted.
    outcome: Option<Outcome>,
}

/// How the last export ended: the summary line, or why it failed.
#[derive(Debug)]
enum Outcome {
    Written(String),
    Failed(String),
}

impl ExportDialog {
    /// The recording the window shows now (the one "Export to Rerun" exports).
    pub fn set_recording(&mut self, path: &Path, recording: Arc<Recording>) {
        self.recording = Some((path.to_owned(), recording));
    }

    /// The File-menu entry.
    pub fn menu_button(&mut self, ui: &mut egui::Ui) {
        let enabled = self.recording.is_some() && self.job.is_none();
        if ui.add_enabled(enabled, egui::Button::new("Export to Rerun…")).clicked()
            && let Some((path, _)) = &self.recording
        {
            self.target = Some(path.with_extension("rrd").display().to_string());
            self.every = self.every.max(1);
            self.outcome = None;
            ui.close();
        }
    }

    /// The dialog window (call every frame).
    pub fn show(&mut self, ctx: &egui::Context) {
        let state = self.job.as_ref().map(|job| job.status().snapshot());
        if let Some(state) = state
            && let Some(finished) = state.finished
        {
            self.outcome = Some(match (finished, state.value) {
                (Ok(()), Some(summary)) => Outcome::Written(describe(&summary)),
                (Ok(()), None) => Outcome::Failed("the export ended without a summary".into()),
                (Err(JobError::Cancelled { .. }), _) => {
                    Outcome::Failed("cancelled; nothing was written".into())
                }
                (Err(err), _) => Outcome::Failed(err.to_string()),
            });
            self.job = None;
            self.target = None;
        }
        if self.target.is_none() && self.job.is_none() && self.outcome.is_none() {
            return;
        }
        let mut open = true;
        let mut close = false;
        egui::Window::new("Export to Rerun").collapsible(false).open(&mut open).show(ctx, |ui| {
            if let Some(job) = &self.job {
                let status = job.status();
                let state = status.snapshot();
                ui.label(job.out().display().to_string());
                ui.add(egui::ProgressBar::new(state.fraction).text(state.message));
                if ui.add_enabled(!status.is_cancelled(), egui::Button::new("Cancel")).clicked() {
                    status.cancel();
                }
                ctx.request_repaint_after(std::time::Duration::from_millis(100));
            } else if let (Some(out), Some((_, recording))) = (&mut self.target, &self.recording) {
                ui.label("output .rrd file (written atomically; the recording is not modified)");
                ui.text_edit_singleline(out);
                ui.add(egui::Slider::new(&mut self.every, 1..=100).text("every N-th frame"));
                let mut start = None;
                ui.horizontal(|ui| {
                    if ui.button("Export").clicked() {
                        start = Some(PathBuf::from(out.trim()));
                    }
                    if ui.button("Close").clicked() {
                        close = true;
                    }
                });
                if let Some(path) = start {
                    let options = ExportOptions { every: self.every.max(1), ..ExportOptions::default() };
                    self.job = Some(ExportJob::spawn_opened(recording.clone(), path, options));
                }
            }
            match &self.outcome {
                Some(Outcome::Written(line)) => {
                    ui.label(line);
                }
                Some(Outcome::Failed(reason)) => {
                    ui.colored_label(egui::Color32::from_rgb(255, 120, 120), reason);
                }
                None => {}
            }
            if self.job.is_none() && self.target.is_none() && ui.button("Close").clicked() {
                close = true;
            }
        });
        if !open || close {
            if let Some(job) = &self.job {
                job.status().cancel();
            }
            self.target = None;
            self.outcome = None;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn args(out: &str) -> ExportArgs {
        ExportArgs {
            file: "in.mcap".into(),
            rerun: out.into(),
            from: None,
            to: None,
            every: 1,
            world_frame: "base_link".into(),
            max_range: 20.0,
        }
    }

    #[test]
    fn bad_options_are_rejected() {
        assert!(options(&args("out.rrd")).is_ok());
        assert!(options(&args("out.mcap")).is_err());
        assert!(options(&ExportArgs { every: 0, ..args("out.rrd") }).is_err());
        assert!(options(&ExportArgs { from: Some(-1.0), ..args("out.rrd") }).is_err());
        assert!(options(&ExportArgs { from: Some(3.0), to: Some(2.0), ..args("out.rrd") }).is_err());
        assert!(options(&ExportArgs { to: Some(f64::NAN), ..args("out.rrd") }).is_err());
        assert!(options(&ExportArgs { max_range: 0.0, ..args("out.rrd") }).is_err());
    }
}
