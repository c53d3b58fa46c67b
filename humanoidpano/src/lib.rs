//! The HumanoidPano perception system (panoramic camera + LiDAR -> BEV semantic map).
//! Owns geometry, the BEV grid, the model, metrics, augmentation, calibration maths and the shared colours
//! (`palette`); must not know about UI, file formats, the synthetic world or process-wide policy.
//!
//! # Conventions
//!
//! Everything follows `shared/conventions.md` (frames, `a_from_b` transforms, the equirectangular model,
//! the BEV grid, classes, metrics). Where this crate extends that page:
//!
//! - **Depth D is range.** [`image::DepthImage`] stores per pixel the Euclidean distance from the `pano`
//!   origin along the pixel's ray (not z-depth), 0 = empty. Rotations about the camera centre leave ranges
//!   unchanged, and the pseudo point cloud is `range * direction(pixel centre)`.
//! - **Continuous pixels.** u in [0, W), v in [0, H], pixel centres at i + 0.5; `u = W` folds onto 0.
//!   Bilinear samplers wrap columns and clamp rows ([`image`]).
//! - **Eq. 2 / Eq. 5.** [`equirect::SphericalCoords`] has phi = atan2(y, x) in (-pi, pi] and theta =
//!   polar angle from +z; [`equirect::Equirect::paper_index`] is the paper's exact ceil form (phi taken in
//!   [0, 2 pi)), [`equirect::Equirect::spherical_to_pixel`] our continuous form.
//! - **Fast projection.** [`projection::Projector`] runs in f32 with a polynomial atan2
//!   ([`fastmath::atan2_f32`]); its accuracy is documented there. Calibration code should use the f64
//!   [`equirect::Equirect::direction_to_pixel`].
//! - **Visibility.** A panorama sees the whole sphere: by default only a range gate (0.05 m .. 200 m) rejects
//!   points; [`projection::ProjectionOptions`] can mask a latitude band or an azimuth window ("behind").
//! - **Rotation order.** [`rotate::sphere_rotation`]`(pitch, roll, yaw)` = Rz(yaw) Ry(pitch) Rx(roll); the
//!   output pixel with direction d samples the input at R^T d. Sparse depth can be splatted instead.
//! - **Augmentation.** Flip first, then yaw (see [`augment`]); yaw is drawn in whole panorama columns by
//!   default; labels are rotated nearest; mixing keeps the dominant sample's depth and produces a
//!   [`augment::SoftBevTarget`] with a per-cell observed weight.
//! - **Metrics.** `exclude_void` is 360BEV's `ignore_index`: the void row and the void column leave the
//!   matrix (cells of void truth and cells predicted void), and void leaves the means
//!   ([`metrics::MetricOptions`]).
//! - **Errors.** One [`Error`] enum; buffers are capped at [`error::MAX_PIXELS`] elements.

pub mod augment;
pub mod bev;
pub mod calib;
pub mod classes;
pub mod deskew;
pub mod equirect;
pub mod error;
pub mod fastmath;
pub mod geometry;
pub mod image;
pub mod lidar;
pub mod metrics;
pub mod model;
pub mod palette;
pub mod projection;
pub mod rotate;

pub use equirect::{Equirect, SphericalCoords};
pub use error::{Error, Result};
pub use geometry::Isometry3;
pub use lidar::{LidarPoint, LidarScan};
