//! Progress bars for long commands (indicatif), hidden when stderr is not a terminal.

use indicatif::{ProgressBar, ProgressStyle};
use pipeline::model_io::FileProgress;

/// A bar over `len` steps with `what` as its message.
pub fn bar(len: u64, what: &str) -> ProgressBar {
    let bar = ProgressBar::new(len);
    bar.set_style(
        ProgressStyle::with_template("{msg:>12} [{bar:40.cyan/blue}] {pos}/{len} {per_sec} eta {eta}")
            .unwrap_or_else(|_| ProgressStyle::default_bar())
            .progress_chars("=> "),
    );
    bar.set_message(what.to_owned());
    bar
}

/// One bar per file of a pipeline run over files, labelled `what`: made when a file starts, cleared when
/// its last frame is done.
#[derive(Debug)]
pub struct FileBars {
    what: &'static str,
    bar: Option<ProgressBar>,
}

impl FileBars {
    pub fn new(what: &'static str) -> Self {
        Self { what, bar: None }
    }

    /// Shows `progress` (the run's progress callback).
    pub fn show(&mut self, progress: FileProgress) {
        let FileProgress { done, total, .. } = progress;
        let bar = self.bar.get_or_insert_with(|| bar(total as u64, self.what));
        bar.set_position(done as u64);
        if done == total {
            bar.finish_and_clear();
            self.bar = None;
        }
    }
}
