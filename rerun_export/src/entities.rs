//! The entity paths and timelines of an export (documented in `docs/rerun-entities.md`).
//! Names only; what is logged where is `export`'s.

/// Timeline of the panorama message's MCAP log time (a timestamp, ns since the epoch); the same name
/// Rerun's own MCAP importer uses, so an export lines up with `rerun mcap convert` of the same file.
pub const TIMELINE_LOG_TIME: &str = "log_time";
/// Timeline of the frame number (position in the recording's frame index, panorama order).
pub const TIMELINE_FRAME: &str = "frame";

/// 3-D space root, in the world frame (`base_link`, or `pano` when the tf tree has no `base_link`).
pub const WORLD: &str = "/world";
/// The camera body frame; its transform is `world_from_pano`.
pub const WORLD_PANO: &str = "/world/pano";
/// The LiDAR frame; its transform is the extrinsic `pano_from_lidar`.
pub const WORLD_LIDAR: &str = "/world/pano/lidar";
/// The scan in the LiDAR frame, coloured by range.
pub const WORLD_LIDAR_POINTS: &str = "/world/pano/lidar/points";
/// SDA sampling directions on the unit sphere in `pano`, radius by weight.
pub const WORLD_SDA_SAMPLES: &str = "/world/pano/sda/samples";
/// SGC reference directions on the unit sphere in `pano`.
pub const WORLD_SDA_REFERENCE: &str = "/world/pano/sda/reference";

/// The panorama as recorded (JPEG/PNG bytes untouched, or raw RGB).
pub const PANO: &str = "/pano";
/// LiDAR points projected on the panorama, coloured by range.
pub const PANO_LIDAR: &str = "/pano/lidar";
/// SDA sampling locations on the panorama, radius by weight, colour by head.
pub const PANO_SDA_SAMPLES: &str = "/pano/sda/samples";
/// SGC reference locations on the panorama.
pub const PANO_SDA_REFERENCE: &str = "/pano/sda/reference";

/// Holds the annotation context of the 21 classes (static).
pub const BEV: &str = "/bev";
pub const BEV_GT: &str = "/bev/gt";
pub const BEV_PRED: &str = "/bev/pred";
/// Holds the annotation context of the error map (static).
pub const BEV_ERROR: &str = "/bev/error";
/// 0 unobserved, 1 correct, 2 wrong.
pub const BEV_ERROR_MAP: &str = "/bev/error/map";

/// Per-frame scores of the prediction against the ground truth.
pub const METRICS_ACC: &str = "/metrics/frame/acc";
pub const METRICS_MIOU: &str = "/metrics/frame/miou";
/// Scores of the confusion matrix accumulated over the exported frames so far.
pub const METRICS_RUNNING_ACC: &str = "/metrics/running/acc";
pub const METRICS_RUNNING_MIOU: &str = "/metrics/running/miou";
