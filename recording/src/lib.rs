//! MCAP recordings in and out: container reading (indexed, linear, truncated recovery), ROS 2 CDR and
//! Foxglove protobuf decoding into typed messages, the ROS 2 writer, transforms and frame assembly.
//! Must not know about UI, the model or the synthetic world; geometry and sensor models live in `humanoidpano`.

pub mod error;
pub mod file;
pub mod frames;
pub mod image_decode;
pub mod msgs;
pub mod pointcloud;
pub mod tf;
pub mod writer;

pub use error::{Error, Result};
