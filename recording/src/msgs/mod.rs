//! Message decoding: typed messages, ROS 2 CDR, Foxglove protobuf, and the generic `ros2msg` decoder.

pub mod cdr;
pub mod decode;
pub mod foxglove;
pub mod generic;
pub mod ros2;
pub mod schemas;
pub mod types;

pub use types::*;
