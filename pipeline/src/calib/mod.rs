//! Camera-LiDAR calibration run on recordings: frames in, the two-pass refinement, drift over a run, the
//! corrected copy and the text files (ours, koide3, URDF, launch). The math stays in `humanoidpano::calib`.

pub mod correct;
pub mod drift;
pub mod files;
pub mod frames;
pub mod refine;

pub use correct::{CALIB_METADATA, TfCorrection, plan_correction, write_corrected_copy};
pub use drift::{DriftOptions, DriftStep, drift_over_recording};
pub use files::Extrinsic;
pub use frames::{
    RecordedExtrinsic, camera_stitch, evenly_spaced, lidar_motion, load_calib_frames, load_calib_frames_at,
    recorded_extrinsic, shifted_ns,
};
pub use refine::refine_recording;

/// Fixed frame of the robot's motion in `/tf` that scans are de-skewed in, unless told otherwise.
pub const ODOM_FRAME: &str = "odom";
