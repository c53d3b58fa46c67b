//! The synthetic humanoid world (scene, walk, Livox Mid-360 model, panorama renderer, BEV ground truth) and
//! the recorder that writes it as an MCAP recording. Its truth is for scoring only: no estimation path reads it.
//!
//! - [`world`]: the seeded world ([`World`] from a [`SynthConfig`]) and what its sensors see.
//! - [`recorder`]: writes a world as a ROS 2 MCAP recording ([`record`]).
//! - [`truth`]: the `hpano.truth` metadata record and reading it back ([`truth_pano_from_lidar`]).
//! - [`calib_scenario`]: calibration frames and miscalibrations drawn from a world, in memory.
//! - [`load`]: large pseudo-random recordings for container benchmarks.

pub mod calib_scenario;
pub mod load;
pub mod recorder;
pub mod truth;
pub mod world;

pub use recorder::{RecordOptions, record};
pub use truth::truth_pano_from_lidar;
pub use world::{
    BevSpec, BevTruth, EPOCH_NS, Exposure, MAX_DURATION_S, Mid360, Mid360Scan, Panorama, Realism, Rig, Scene,
    SynthConfig, SynthError, Walk, World,
};
