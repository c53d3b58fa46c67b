//! Reviews many field runs: for each recording the sensors, clocks, calibration and model health per run and
//! per frame, the worst moments with thumbnails, then Parquet tables and one self-contained HTML report.
//! Must not parse command lines or print: the `hpano review` command does that.

pub mod batch;
pub mod collect;
pub mod error;
pub mod flags;
pub mod measure;
pub mod parts;
pub mod report;
pub mod run;
pub mod tables;
pub mod thumbs;

pub use error::{Error, Result};
pub use run::{Flag, FrameRow, Moment, RunReview, RunRow, SCHEMA_VERSION};
