//! The synthetic humanoid world: a seeded scene, the humanoid's walk and its sensor head, and what the
//! panorama, the Mid-360 and the BEV truth see at each frame. Deterministic from a seed; no file formats.

pub mod bev_truth;
#[cfg(test)]
mod fixtures;
pub mod mid360;
pub mod raycast;
pub mod render;
pub mod rig;
pub mod scene;
pub mod texture;
pub mod walk;

use rand::SeedableRng as _;
use rand_chacha::ChaCha8Rng;

pub use bev_truth::{BevSpec, BevTruth};
pub use mid360::{Mid360, Mid360Scan};
pub use render::Panorama;
pub use rig::Rig;
pub use scene::Scene;
pub use walk::Walk;

use humanoidpano::{Equirect, Isometry3, geometry::frames};

/// First stamp of every synthetic recording: 1 700 000 000 s after the Unix epoch, in ns.
pub const EPOCH_NS: u64 = 1_700_000_000_000_000_000;

/// Longest recording `World` accepts, seconds.
pub const MAX_DURATION_S: f64 = 3600.0;

#[derive(Debug, thiserror::Error)]
pub enum SynthError {
    #[error("invalid {what}: {value}")]
    InvalidConfig { what: &'static str, value: String },
    #[error("cannot plan a walk: {reason}")]
    NoWalk { reason: String },
}

/// What to simulate.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SynthConfig {
    /// Fixes the scene, the walk and the sensor mounting.
    pub seed: u64,
    pub duration_s: f64,
    /// Camera and LiDAR frame rate.
    pub frame_rate_hz: f64,
    /// Amplitude of the camera's joint-induced drift relative to the LiDAR, degrees (0: none).
    pub drift_deg: f64,
    pub lidar: Mid360,
    pub bev: BevSpec,
}

impl Default for SynthConfig {
    fn default() -> Self {
        Self {
            seed: 0,
            duration_s: 10.0,
            frame_rate_hz: 10.0,
            drift_deg: 0.0,
            lidar: Mid360::default(),
            bev: BevSpec::default(),
        }
    }
}

impl SynthConfig {
    pub fn validate(&self) -> Result<(), SynthError> {
        let bad = |what, value: String| Err(SynthError::InvalidConfig { what, value });
        if !(self.duration_s > 0.0 && self.duration_s <= MAX_DURATION_S) {
            return bad("duration (seconds, 0 < T <= 3600)", self.duration_s.to_string());
        }
        if !(self.frame_rate_hz >= 0.1 && self.frame_rate_hz <= 100.0) {
            return bad("frame rate (Hz, 0.1 ..= 100)", self.frame_rate_hz.to_string());
        }
        if !(self.drift_deg >= 0.0 && self.drift_deg <= 20.0) {
            return bad("drift amplitude (degrees, 0 ..= 20)", self.drift_deg.to_string());
        }
        let b = &self.bev.grid;
        if b.rows == 0 || b.cols == 0 || b.rows > 4096 || b.cols > 4096 {
            return bad("BEV grid (1 ..= 4096 cells a side)", format!("{} x {}", b.rows, b.cols));
        }
        if !(b.resolution_m >= 0.001 && b.resolution_m <= 1.0) {
            return bad("BEV resolution (metres, 0.001 ..= 1)", b.resolution_m.to_string());
        }
        if !(self.bev.z_clip_m.is_finite()) {
            return bad("BEV z clip", self.bev.z_clip_m.to_string());
        }
        if !(1_000..=2_000_000).contains(&self.lidar.points_per_second) || self.lidar.lines == 0 {
            return bad("LiDAR rate (points/s, 1000 ..= 2000000)", self.lidar.points_per_second.to_string());
        }
        Ok(())
    }
}

/// The simulated world: a scene, the humanoid's walk and its sensor head.
#[derive(Clone, Debug)]
pub struct World {
    pub config: SynthConfig,
    pub scene: Scene,
    pub walk: Walk,
    pub rig: Rig,
}

/// Independent random streams of one seed.
fn stream(seed: u64, stream: u64) -> ChaCha8Rng {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    rng.set_stream(stream);
    rng
}

const SCENE_STREAM: u64 = 1;
const WALK_STREAM: u64 = 2;
const RIG_STREAM: u64 = 3;
const LIDAR_STREAM: u64 = 1 << 32;

impl World {
    pub fn new(config: SynthConfig) -> Result<Self, SynthError> {
        config.validate()?;
        let mut scene_rng = stream(config.seed, SCENE_STREAM);
        let mut walk_rng = stream(config.seed, WALK_STREAM);
        let length_m = 1.1 * config.duration_s + 2.0;
        // A scene whose furniture leaves no tour is replaced by the stream's next scene.
        let mut attempt = 0;
        let (scene, walk) = loop {
            let scene = Scene::generate(&mut scene_rng);
            match Walk::plan(&scene, &mut walk_rng, length_m) {
                Ok(walk) => break (scene, walk),
                Err(err) if attempt >= 8 => return Err(err),
                Err(_) => attempt += 1,
            }
        };
        let rig = Rig::generate(&mut stream(config.seed, RIG_STREAM), config.drift_deg);
        Ok(Self { config, scene, walk, rig })
    }

    pub fn frame_period_ns(&self) -> u64 {
        (1e9 / self.config.frame_rate_hz).round() as u64
    }

    pub fn frame_count(&self) -> usize {
        ((self.config.duration_s * self.config.frame_rate_hz).round() as usize).max(1)
    }

    /// Stamp of frame `k` (camera exposure and the start of the LiDAR frame).
    pub fn frame_stamp_ns(&self, k: usize) -> u64 {
        EPOCH_NS + k as u64 * self.frame_period_ns()
    }

    /// End of the recording (stamp after the last frame).
    pub fn end_ns(&self) -> u64 {
        self.frame_stamp_ns(self.frame_count())
    }

    fn t_s(stamp_ns: u64) -> f64 {
        stamp_ns.saturating_sub(EPOCH_NS) as f64 * 1e-9
    }

    pub fn odom_from_base(&self, stamp_ns: u64) -> Isometry3 {
        self.walk.odom_from_base(Self::t_s(stamp_ns))
    }

    pub fn base_from_pano(&self, stamp_ns: u64) -> Isometry3 {
        self.rig.base_from_pano_at(Self::t_s(stamp_ns))
    }

    pub fn odom_from_pano(&self, stamp_ns: u64) -> Isometry3 {
        self.odom_from_base(stamp_ns) * self.base_from_pano(stamp_ns)
    }

    pub fn odom_from_lidar(&self, stamp_ns: u64) -> Isometry3 {
        self.odom_from_base(stamp_ns) * self.rig.base_from_lidar
    }

    /// The true extrinsic at `stamp_ns`.
    pub fn pano_from_lidar(&self, stamp_ns: u64) -> Isometry3 {
        self.rig.pano_from_lidar_at(Self::t_s(stamp_ns))
    }

    pub fn bev_from_pano(&self, stamp_ns: u64) -> Isometry3 {
        bev_truth::bev_from_pano(&self.odom_from_pano(stamp_ns))
    }

    /// Pose of the `bev` frame (the camera centre, gravity-aligned, the camera's yaw).
    pub fn odom_from_bev(&self, stamp_ns: u64) -> Isometry3 {
        self.odom_from_pano(stamp_ns) * self.bev_from_pano(stamp_ns).inverse()
    }

    /// The panorama of frame `k` at `width` x `width / 2`.
    pub fn render_panorama(&self, k: usize, width: u32) -> Panorama {
        let stamp = self.frame_stamp_ns(k);
        render::render_panorama(&self.scene, &self.odom_from_pano(stamp), Equirect::new(width, width / 2))
    }

    /// The Mid-360 scan of frame `k` (one frame period of firings from the frame's stamp).
    pub fn lidar_scan(&self, k: usize) -> Mid360Scan {
        let lidar = &self.config.lidar;
        let per_frame = lidar.firings_per_frame(self.frame_period_ns());
        let mut rng = stream(self.config.seed, LIDAR_STREAM + k as u64);
        lidar.scan(
            &self.scene,
            EPOCH_NS,
            k as u64 * per_frame,
            per_frame,
            frames::LIDAR,
            &|ns| self.odom_from_lidar(ns),
            &mut rng,
        )
    }

    /// BEV ground truth of frame `k` (from the scene, seen from the camera at the frame's stamp).
    pub fn bev_truth(&self, k: usize) -> BevTruth {
        bev_truth::bev_truth(&self.scene, &self.odom_from_bev(self.frame_stamp_ns(k)), self.config.bev)
    }
}
