//! The HumanoidPano perception system (panoramic camera + LiDAR -> BEV semantic map).
//! Owns geometry, the BEV grid, metrics and augmentation; must not know about UI or file formats.

pub mod augment;
pub mod bev;
pub mod classes;
pub mod equirect;
pub mod error;
pub mod fastmath;
pub mod geometry;
pub mod image;
pub mod lidar;
pub mod metrics;
pub mod model;
pub mod synth;
pub mod projection;
pub mod rotate;

pub use equirect::{Equirect, SphericalCoords};
pub use error::{Error, Result};
pub use geometry::Isometry3;
pub use lidar::{LidarPoint, LidarScan};
