//! The sensor head: how the panoramic camera and the Mid-360 are mounted on `base_link`, and the optional
//! joint-induced drift of the camera relative to the LiDAR. Owns extrinsics only; no rendering.

use glam::DVec3;
use rand::Rng as _;
use rand_chacha::ChaCha8Rng;

use humanoidpano::Isometry3;

/// Slow rotation of the camera on its mount: each Euler angle follows
/// `amplitude * (sin(2 pi t / period + phase) - sin(phase)) / 2`, zero at t = 0.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Drift {
    pub amplitude_rad: f64,
    pub periods_s: [f64; 3],
    pub phases_rad: [f64; 3],
}

impl Drift {
    /// The drift rotation `pano0_from_pano` at `t_s` seconds after the first frame.
    pub fn at(&self, t_s: f64) -> Isometry3 {
        let a = |k: usize| {
            let p = self.phases_rad[k];
            self.amplitude_rad * 0.5 * ((std::f64::consts::TAU * t_s / self.periods_s[k] + p).sin() - p.sin())
        };
        Isometry3::from_yaw_pitch_roll(a(0), a(1), a(2), DVec3::ZERO)
    }
}

/// The mounting of both sensors on the torso.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Rig {
    /// Camera mount at the first frame (head about 0.5 m above the torso: 1.5 m above the floor).
    pub base_from_pano: Isometry3,
    /// LiDAR mount: 10-15 cm below the camera, pitched forward 8-14 deg to see the floor ahead.
    pub base_from_lidar: Isometry3,
    pub drift: Option<Drift>,
}

impl Rig {
    pub fn generate(rng: &mut ChaCha8Rng, drift_deg: f64) -> Self {
        let deg = |rng: &mut ChaCha8Rng, lo: f64, hi: f64| rng.random_range(lo..hi).to_radians();
        let pano_t = DVec3::new(
            rng.random_range(0.03..0.07),
            rng.random_range(-0.01..0.01),
            rng.random_range(0.48..0.52),
        );
        let base_from_pano = Isometry3::from_yaw_pitch_roll(
            deg(rng, -2.0, 2.0),
            deg(rng, -1.0, 1.0),
            deg(rng, -1.0, 1.0),
            pano_t,
        );
        let lidar_t = pano_t
            + DVec3::new(
                rng.random_range(0.0..0.04),
                rng.random_range(-0.02..0.02),
                -rng.random_range(0.10..0.15),
            );
        let base_from_lidar = Isometry3::from_yaw_pitch_roll(
            deg(rng, -5.0, 5.0),
            deg(rng, 8.0, 14.0),
            deg(rng, -2.0, 2.0),
            lidar_t,
        );
        let drift = (drift_deg > 0.0).then(|| Drift {
            amplitude_rad: drift_deg.to_radians(),
            periods_s: [
                rng.random_range(5.0..12.0),
                rng.random_range(5.0..12.0),
                rng.random_range(5.0..12.0),
            ],
            phases_rad: [
                rng.random_range(0.0..std::f64::consts::TAU),
                rng.random_range(0.0..std::f64::consts::TAU),
                rng.random_range(0.0..std::f64::consts::TAU),
            ],
        });
        Self { base_from_pano, base_from_lidar, drift }
    }

    /// The camera mount at `t_s` seconds after the first frame (drift included).
    pub fn base_from_pano_at(&self, t_s: f64) -> Isometry3 {
        match &self.drift {
            Some(drift) => self.base_from_pano * drift.at(t_s),
            None => self.base_from_pano,
        }
    }

    /// The true extrinsic `pano_from_lidar` at `t_s`.
    pub fn pano_from_lidar_at(&self, t_s: f64) -> Isometry3 {
        self.base_from_pano_at(t_s).inverse() * self.base_from_lidar
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng as _;

    #[test]
    fn mounting_is_plausible() {
        for seed in 0..20 {
            let rig = Rig::generate(&mut ChaCha8Rng::seed_from_u64(seed), 0.0);
            let pano_from_lidar = rig.pano_from_lidar_at(3.0);
            assert_eq!(pano_from_lidar, rig.pano_from_lidar_at(0.0), "no drift by default");
            let below = -pano_from_lidar.translation.z;
            assert!((0.08..0.17).contains(&below), "LiDAR {below} m below the camera");
            let (angle, distance) = Isometry3::IDENTITY.distance_to(&pano_from_lidar);
            assert!(angle.to_degrees() < 20.0 && distance < 0.2);
            assert!((rig.base_from_pano.translation.z - 0.5).abs() < 0.03);
        }
    }

    #[test]
    fn drift_starts_at_zero_and_stays_within_its_amplitude() {
        let rig = Rig::generate(&mut ChaCha8Rng::seed_from_u64(1), 2.0);
        let undrifted = rig.base_from_pano.inverse() * rig.base_from_lidar;
        assert!(rig.pano_from_lidar_at(0.0).distance_to(&undrifted).0 < 1e-9);
        let mut largest = 0.0f64;
        for k in 0..200 {
            let t = k as f64 * 0.1;
            let (angle, _) = rig.pano_from_lidar_at(0.0).distance_to(&rig.pano_from_lidar_at(t));
            largest = largest.max(angle.to_degrees());
        }
        assert!(largest > 0.5 && largest < 2.0 * 3f64.sqrt() + 1e-9, "drift reached {largest} deg");
    }
}
