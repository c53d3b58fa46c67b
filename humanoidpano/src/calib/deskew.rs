//! De-skewing for calibration: the shared [`crate::deskew`] under its old path, so that calibration code
//! and the other users of [`deskew`] run one function.

pub use crate::deskew::deskew;
