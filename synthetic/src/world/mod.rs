//! The synthetic humanoid world: a seeded scene, the humanoid's walk and its sensor head, and what the
//! panorama, the Mid-360 and the BEV truth see at each frame. Deterministic from a seed; no file formats.

pub mod bev_truth;
#[cfg(test)]
mod fixtures;
pub mod mid360;
pub mod raycast;
pub mod realism;
pub mod render;
pub mod rig;
pub mod scene;
pub mod texture;
pub mod walk;

use rand::SeedableRng as _;
use rand_chacha::ChaCha8Rng;

pub use bev_truth::{BevSpec, BevTruth};
pub use mid360::{Mid360, Mid360Scan};
pub use realism::{Exposure, Realism};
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
    /// The rig's imperfections (camera clock, rolling shutter, lenses, exposure, LiDAR reflectivity); the
    /// default is the ideal rig.
    pub realism: Realism,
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
            realism: Realism::default(),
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
        self.realism.validate(1e3 / self.frame_rate_hz)
    }
}

/// The simulated world: a scene, the humanoid's walk and its sensor head.
#[derive(Clone, Debug)]
pub struct World {
    pub config: SynthConfig,
    pub scene: Scene,
    pub walk: Walk,
    pub rig: Rig,
    /// Auto-exposure and white balance over the walk, when `config.realism.exposure_drift` is on.
    pub exposure: Option<Exposure>,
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
const EXPOSURE_STREAM: u64 = 4;
const LIDAR_STREAM: u64 = 1 << 32;
const CAMERA_CLOCK_STREAM: u64 = 2 << 32;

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
        let exposure = config
            .realism
            .exposure_drift
            .then(|| Exposure::generate(&mut stream(config.seed, EXPOSURE_STREAM)));
        Ok(Self { config, scene, walk, rig, exposure })
    }

    pub fn frame_period_ns(&self) -> u64 {
        (1e9 / self.config.frame_rate_hz).round() as u64
    }

    pub fn frame_count(&self) -> usize {
        ((self.config.duration_s * self.config.frame_rate_hz).round() as usize).max(1)
    }

    /// Stamp of frame `k`: the start of its LiDAR frame and its panorama's header stamp (the camera's
    /// exposure with an ideal camera clock; see [`World::exposure_time_s`]).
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

    /// Camera stamp minus the true mid-exposure time of frame `k`, seconds: the offset and the frame's
    /// jitter (each frame's own random stream, so a frame's error does not depend on the others).
    pub fn camera_stamp_error_s(&self, k: usize) -> f64 {
        let r = &self.config.realism;
        let jitter = if r.time_jitter_ms > 0.0 {
            r.time_jitter_ms
                * f64::from(mid360::gaussian(&mut stream(self.config.seed, CAMERA_CLOCK_STREAM + k as u64)))
        } else {
            0.0
        };
        (r.time_offset_ms + jitter) * 1e-3
    }

    /// True mid-exposure time of frame `k`, seconds after [`EPOCH_NS`] (negative when the camera's latency
    /// puts it before the recording's start: the humanoid stands still until its walk begins at 0).
    pub fn exposure_time_s(&self, k: usize) -> f64 {
        Self::t_s(self.frame_stamp_ns(k)) - self.camera_stamp_error_s(k)
    }

    /// `odom_from_pano` at `t_s` seconds after [`EPOCH_NS`].
    pub fn odom_from_pano_at_s(&self, t_s: f64) -> Isometry3 {
        self.walk.odom_from_base(t_s) * self.rig.base_from_pano_at(t_s)
    }

    pub fn odom_from_base(&self, stamp_ns: u64) -> Isometry3 {
        self.walk.odom_from_base(Self::t_s(stamp_ns))
    }

    pub fn base_from_pano(&self, stamp_ns: u64) -> Isometry3 {
        self.rig.base_from_pano_at(Self::t_s(stamp_ns))
    }

    pub fn odom_from_pano(&self, stamp_ns: u64) -> Isometry3 {
        self.odom_from_pano_at_s(Self::t_s(stamp_ns))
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

    /// The panorama of frame `k` at `width` x `width / 2`: each row seen from where the camera was when it
    /// was exposed, through the rig's lenses, at the exposure of the moment.
    pub fn render_panorama(&self, k: usize, width: u32) -> Panorama {
        let equirect = Equirect::new(width, width / 2);
        let r = &self.config.realism;
        let mid_s = self.exposure_time_s(k);
        let gain = self.exposure.map_or(glam::Vec3::ONE, |e| e.gain(mid_s));
        let pose_of_row = |row: u32| self.odom_from_pano_at_s(mid_s + r.row_time_s(row, equirect.height));
        let camera =
            render::Camera { pose_of_row: &pose_of_row, lens_separation_m: r.seam_parallax_m as f32, gain };
        render::render_camera(&self.scene, &camera, equirect)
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
            self.config.realism.reflectivity_coupling as f32,
            &mut rng,
        )
    }

    /// BEV ground truth of frame `k` (from the scene, seen from the camera at the frame's stamp, as a
    /// labelled recording would be: with a camera time offset, not quite where the panorama was taken).
    pub fn bev_truth(&self, k: usize) -> BevTruth {
        bev_truth::bev_truth(&self.scene, &self.odom_from_bev(self.frame_stamp_ns(k)), self.config.bev)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn world(realism: Realism, seconds: f64) -> World {
        World::new(SynthConfig { seed: 7, duration_s: seconds, realism, ..SynthConfig::default() }).unwrap()
    }

    #[test]
    fn a_time_offset_renders_the_panorama_where_the_camera_was_that_much_earlier() {
        let offset = Realism { time_offset_ms: 50.0, ..Realism::default() };
        let (late, ideal) = (world(offset, 1.0), world(Realism::default(), 1.0));
        let k = 5;
        assert_eq!(late.frame_stamp_ns(k), ideal.frame_stamp_ns(k), "the stamps stay on the frame grid");
        assert!((late.camera_stamp_error_s(k) - 0.05).abs() < 1e-12);
        let t = World::t_s(late.frame_stamp_ns(k)) - 0.05;
        let expected =
            render::render_panorama(&late.scene, &late.odom_from_pano_at_s(t), Equirect::new(128, 64));
        assert!(late.render_panorama(k, 128) == expected);
        assert_ne!(ideal.render_panorama(k, 128).rgb, expected.rgb, "the humanoid moved in 50 ms");
        // The scan and the BEV truth stay on the LiDAR's clock.
        assert!(late.lidar_scan(k) == ideal.lidar_scan(k));
        let (a, b) = (late.bev_truth(k), ideal.bev_truth(k));
        assert!(a.labels == b.labels && a.observed == b.observed);
        // Before the walk begins the humanoid stands still.
        assert!(late.exposure_time_s(0) < 0.0);
        assert_eq!(late.odom_from_pano_at_s(late.exposure_time_s(0)), late.odom_from_pano(EPOCH_NS));
    }

    #[test]
    fn jitter_scatters_each_stamp_around_the_offset() {
        let r = Realism { time_offset_ms: 30.0, time_jitter_ms: 2.0, ..Realism::default() };
        let w = world(r, 40.0);
        let errors: Vec<f64> = (0..w.frame_count()).map(|k| 1e3 * w.camera_stamp_error_s(k)).collect();
        let n = errors.len() as f64;
        let mean = errors.iter().sum::<f64>() / n;
        let sd = (errors.iter().map(|e| (e - mean).powi(2)).sum::<f64>() / (n - 1.0)).sqrt();
        assert_eq!(errors.len(), 400);
        assert!((mean - 30.0).abs() < 3.0 * 2.0 / n.sqrt(), "mean {mean} ms");
        assert!((sd - 2.0).abs() < 0.3, "sd {sd} ms");
        assert_eq!(
            errors,
            (0..400).map(|k| 1e3 * world(r, 40.0).camera_stamp_error_s(k)).collect::<Vec<_>>()
        );
    }

    #[test]
    fn exposure_drift_scales_each_frame_by_its_gain() {
        let drift = Realism { exposure_drift: true, ..Realism::default() };
        let (w, ideal) = (world(drift, 10.0), world(Realism::default(), 10.0));
        let exposure = w.exposure.unwrap();
        let stops: Vec<f64> = (0..w.frame_count()).map(|k| exposure.stops(w.exposure_time_s(k))).collect();
        let range =
            stops.iter().fold(f64::MIN, |a, &b| a.max(b)) - stops.iter().fold(f64::MAX, |a, &b| a.min(b));
        assert!(range > 0.3, "exposure varies by {range} stops over the walk");
        let linear = |x: u8| (f64::from(x) / 255.0).powf(2.2);
        for k in [10, 60] {
            let (a, b) = (ideal.render_panorama(k, 256), w.render_panorama(k, 256));
            assert!(a.class_ids == b.class_ids, "exposure changes colours only");
            let ratios: Vec<f64> = a
                .rgb
                .chunks(3)
                .zip(b.rgb.chunks(3))
                .filter(|(p, q)| (40..220).contains(&p[1]) && (40..220).contains(&q[1]))
                .map(|(p, q)| linear(q[1]) / linear(p[1]))
                .collect();
            let mean = ratios.iter().sum::<f64>() / ratios.len() as f64;
            let gain = exposure.gain(w.exposure_time_s(k)).y as f64;
            assert!(ratios.len() > 5000 && (mean / gain - 1.0).abs() < 0.03, "frame {k}: {mean} not {gain}");
        }
    }

    #[test]
    fn the_ideal_rig_is_the_default_and_the_realistic_one_validates() {
        assert_eq!(SynthConfig::default().realism, Realism::default());
        let realistic = SynthConfig { realism: Realism::REALISTIC, ..SynthConfig::default() };
        assert!(realistic.validate().is_ok());
        let slow = SynthConfig { frame_rate_hz: 50.0, realism: Realism::REALISTIC, ..SynthConfig::default() };
        assert!(slow.validate().is_err(), "a 25 ms readout does not fit a 20 ms frame");
    }
}
