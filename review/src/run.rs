//! What a review finds in one run: the per-run row, the per-frame rows and the flagged moments. These are
//! the part files' content (`parts`), the Parquet tables' rows (`tables`) and the report's data (`report`).

use serde::{Deserialize, Serialize};

/// The version of the part files and of both tables' schemas (docs/review.md); bumped on any change that
/// is not a new nullable column at the end.
pub const SCHEMA_VERSION: u32 = 1;

/// The review of one run (one MCAP file or one rosbag2 bag folder).
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct RunReview {
    pub run: RunRow,
    pub frames: Vec<FrameRow>,
    /// The worst frames by each measure and the flagged ones, each with a thumbnail.
    pub moments: Vec<Moment>,
}

/// Why a run or a frame is flagged. The names are the tables' `flags` values.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Flag {
    /// The recording could not be opened at all.
    Unreadable,
    /// Opening or decoding met damage (truncation, bad chunks, missing bag parts).
    Damaged,
    /// No panorama frames, or no LiDAR scan paired with any of them.
    MissingSensor,
    /// Panoramas or scans missing by the median period (run); a gap before this frame (frame).
    DroppedFrames,
    /// Camera-LiDAR header-stamp offset beyond the threshold.
    ClockOffset,
    /// The recorded extrinsic is off: the best rotation over the run, or the quick refinement's correction,
    /// beyond the threshold.
    Miscalibrated,
    /// The best rotation of frames moves away from the run's own by more than the threshold.
    Drift,
    /// The model's frame accuracy below the threshold.
    ModelFailure,
}

impl Flag {
    pub const ALL: [Flag; 8] = [
        Flag::Unreadable,
        Flag::Damaged,
        Flag::MissingSensor,
        Flag::DroppedFrames,
        Flag::ClockOffset,
        Flag::Miscalibrated,
        Flag::Drift,
        Flag::ModelFailure,
    ];

    /// The name in the tables and the report.
    pub fn as_str(self) -> &'static str {
        match self {
            Flag::Unreadable => "unreadable",
            Flag::Damaged => "damaged",
            Flag::MissingSensor => "missing_sensor",
            Flag::DroppedFrames => "dropped_frames",
            Flag::ClockOffset => "clock_offset",
            Flag::Miscalibrated => "miscalibrated",
            Flag::Drift => "drift",
            Flag::ModelFailure => "model_failure",
        }
    }

    pub fn parse(name: &str) -> Option<Flag> {
        Flag::ALL.into_iter().find(|f| f.as_str() == name)
    }
}

/// One row of `runs.parquet`.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct RunRow {
    pub schema_version: u32,
    /// The file or folder name and a hash of its absolute path: unique within a review, stable across runs.
    pub run_id: String,
    /// As given on the command line (made absolute).
    pub path: String,
    pub file_bytes: u64,
    /// Why the run could not be opened (then most measures are null).
    pub error: Option<String>,
    /// What opening and decoding met, one entry per damage.
    pub damage: Vec<String>,
    /// `summary`, `summary+scan` or `linear`.
    pub indexed_by: Option<String>,
    pub bag_parts: Option<u32>,
    pub start_ns: Option<u64>,
    pub duration_s: f64,
    /// Panorama frames, and those with a paired scan.
    pub frames: u32,
    pub scans: u32,
    pub pano_topic: Option<String>,
    pub lidar_topic: Option<String>,
    pub pano_rate_hz: Option<f64>,
    pub lidar_rate_hz: Option<f64>,
    pub pano_max_gap_ms: Option<f64>,
    pub lidar_max_gap_ms: Option<f64>,
    /// Messages missing by the median period (as `hpano info`).
    pub pano_dropped: u64,
    pub lidar_dropped: u64,
    /// Scan header stamp minus panorama header stamp over paired frames, ms.
    pub offset_ms_median: Option<f64>,
    pub offset_ms_max_abs: Option<f64>,
    pub points_per_scan_median: Option<f64>,
    /// NID at the recorded extrinsic over the scored frames (lower is better).
    pub nid_median: Option<f64>,
    /// The angle of the run's median best rotation (component-wise median over the scored frames of the
    /// rotation vector from the recorded extrinsic to each frame's best one).
    pub extrinsic_offset_deg: Option<f64>,
    /// Largest angle between a frame's best rotation and the run's median best rotation.
    pub drift_deg: Option<f64>,
    /// The quick refinement from the recorded extrinsic: its correction, the standard deviation of that
    /// correction estimated from the two halves of the frames refined apart (|A - B| / 2), and the NID
    /// (the refinement's cost) before and after.
    pub refine_rotation_deg: Option<f64>,
    pub refine_translation_m: Option<f64>,
    pub refine_rotation_sd_deg: Option<f64>,
    pub refine_translation_sd_m: Option<f64>,
    pub refine_nid_before: Option<f64>,
    pub refine_nid_after: Option<f64>,
    /// `recorded` (predictions in the file) or `weights` (the model run by the review), when scored.
    pub model: Option<String>,
    /// Over every scored frame's cells (one confusion matrix), the camera-visible protocol of `hpano eval`.
    pub accuracy: Option<f64>,
    pub miou: Option<f64>,
    pub flags: Vec<Flag>,
    /// Wall time of this run's review, seconds.
    pub review_seconds: f64,
    /// The hpano version that reviewed it.
    pub hpano_version: String,
}

/// One row of `frames.parquet`: one panorama frame of a run.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct FrameRow {
    pub run_id: String,
    /// Index in the run's frame index (`hpano view FILE --frame N`).
    pub frame: u32,
    /// Log time of the panorama, ns since the epoch.
    pub stamp_ns: u64,
    /// Seconds since the run's first frame.
    pub time_s: f64,
    /// Time since the previous panorama, ms (null on the first frame).
    pub gap_before_ms: Option<f64>,
    /// Panoramas missing before this one by the median period.
    pub dropped_before: u32,
    /// Scan header stamp minus panorama header stamp, ms (null without a paired scan).
    pub offset_ms: Option<f64>,
    pub points: Option<u32>,
    /// Calibration measures, on the scored frames only (evenly spaced, `--calib-frames`).
    /// NID at the recorded extrinsic.
    pub nid: Option<f64>,
    /// Angle of the rotation from the recorded extrinsic to this frame's best one (tracked, warm-started).
    pub extrinsic_offset_deg: Option<f64>,
    /// Angle between this frame's best rotation and the run's median best rotation.
    pub drift_deg: Option<f64>,
    /// The model's accuracy and mIoU on this frame (observed cells of the ground truth).
    pub accuracy: Option<f64>,
    pub miou: Option<f64>,
    pub flags: Vec<Flag>,
}

/// A moment the report shows: a frame, why, and its thumbnail.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Moment {
    pub frame: u32,
    pub time_s: f64,
    /// The measure it is worst or flagged by, e.g. `drift_deg`, and its value there.
    pub measure: String,
    pub value: f64,
    pub flags: Vec<Flag>,
    /// The panorama at thumbnail size with the LiDAR projected at the recorded extrinsic, JPEG, base64
    /// (empty when the frame could not be drawn).
    pub thumbnail_jpeg_base64: String,
}
