//! The HumanoidPano perception system (panoramic camera + LiDAR -> BEV semantic map).
//! Owns geometry, the BEV grid, metrics and augmentation; must not know about UI or file formats.

pub mod geometry;
pub mod lidar;

pub use geometry::Isometry3;
pub use lidar::{LidarPoint, LidarScan};
