//! Runs the perception system (`humanoidpano`) on recordings (`recording`): frames -> model inputs and labels,
//! calibration over a recording and its drift, calibration files, and the one background-job mechanism.
//! Must not draw, parse command lines or print: the `hpano` binary and the viewer do that.

pub mod calib;
pub mod compare;
pub mod deskew;
pub mod error;
pub mod eval;
pub mod infer;
pub mod info;
pub mod jobs;
pub mod model_io;
pub mod source;
pub mod train;

pub use error::{Error, Result};
