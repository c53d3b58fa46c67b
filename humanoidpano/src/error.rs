//! The crate's one error type and its `Result` alias.
//! Owns error variants only; callers add context (anyhow) at the binary edge.

/// Everything that can go wrong inside the perception system on bad input.
#[derive(Debug, thiserror::Error, Clone, PartialEq)]
pub enum Error {
    #[error("{what}: expected {expected} elements, got {actual}")]
    LengthMismatch { what: &'static str, expected: usize, actual: usize },
    #[error("{what}: size {width} x {height} is empty or above the cap of {max_pixels} elements")]
    BadSize { what: &'static str, width: usize, height: usize, max_pixels: usize },
    #[error("{what}: shapes differ ({a_width} x {a_height} vs {b_width} x {b_height})")]
    ShapeMismatch { what: &'static str, a_width: usize, a_height: usize, b_width: usize, b_height: usize },
    #[error("class id {class} is outside 0..{num_classes}")]
    ClassOutOfRange { class: u8, num_classes: usize },
    #[error("parameter {name} = {value} is invalid: {reason}")]
    InvalidParameter { name: &'static str, value: f64, reason: &'static str },
    #[error("model {what}: {message}")]
    Model { what: &'static str, message: String },
    /// Calibration from point pairs needs more of them.
    #[error("need at least {needed} point pairs, got {got}")]
    TooFewPairs { needed: usize, got: usize },
    /// Calibration found nothing to work on (no frames, no LiDAR points in range).
    #[error("no usable {what}")]
    NothingUsable { what: &'static str },
    #[error("option {name} = {value} is invalid: {reason}")]
    InvalidOption { name: &'static str, value: String, reason: &'static str },
}

pub type Result<T, E = Error> = std::result::Result<T, E>;

/// Largest number of pixels (or BEV cells) any image-like buffer may have: 2^28, above an 11904 x 5952 photo.
pub const MAX_PIXELS: usize = 1 << 28;

/// Checks a width x height against [`MAX_PIXELS`] and emptiness; returns the element count.
pub(crate) fn checked_area(what: &'static str, width: usize, height: usize) -> Result<usize> {
    match width.checked_mul(height) {
        Some(n) if n > 0 && n <= MAX_PIXELS => Ok(n),
        _ => Err(Error::BadSize { what, width, height, max_pixels: MAX_PIXELS }),
    }
}
