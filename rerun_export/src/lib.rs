//! Export of a recording, with the layers only hpano computes (equirectangular projection, BEV classes and
//! errors, attention), to a Rerun `.rrd` file. Owns the entity tree and the conversion; must not open
//! viewers or network connections.
//!
//! ```no_run
//! # fn main() -> Result<(), Box<dyn std::error::Error>> {
//! let recording = recording::file::Recording::open("walk.mcap")?;
//! let options = rerun_export::ExportOptions::default();
//! let summary = rerun_export::export(&recording, &options, "walk.rrd".as_ref(), &mut |_done, _total| {
//!     std::ops::ControlFlow::Continue(())
//! })?;
//! println!("{} frames, {} bytes", summary.frames, summary.bytes);
//! # Ok(()) }
//! ```

pub mod entities;
pub mod error;
pub mod export;
pub mod job;
pub mod layers;
pub mod sink;

pub use error::{Error, Result};
pub use export::{ExportOptions, ExportSummary, export, select_frames};
pub use job::ExportJob;

/// The Rerun crates this export is built against, for readers of the `.rrd` (tests, tools).
pub use re_log_encoding;
pub use rerun;
