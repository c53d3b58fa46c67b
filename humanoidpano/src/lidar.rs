//! LiDAR points and scans as the perception system sees them (sensor frame, metres, ns offsets).
//! Owns the sensor-neutral point type; decoding from ROS / Livox / Foxglove layouts lives in `recording`.

use glam::Vec3;
use serde::{Deserialize, Serialize};

/// One LiDAR return in the sensor frame.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct LidarPoint {
    /// Position in the scan's frame, metres.
    pub position: Vec3,
    /// Intensity or reflectivity as the sensor reports it (Livox: 0..255 reflectivity).
    pub intensity: f32,
    /// Capture time relative to the scan's `stamp_ns` (may be negative).
    pub time_offset_ns: i64,
}

/// One sweep of a LiDAR.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct LidarScan {
    /// Stamp of the scan (header stamp), ns since the epoch.
    pub stamp_ns: u64,
    /// Frame the points are expressed in (e.g. `livox_frame`).
    pub frame_id: String,
    pub points: Vec<LidarPoint>,
}
