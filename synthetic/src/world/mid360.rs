//! The Livox Mid-360 model: a non-repetitive four-line pattern over 360 x (-7, +52) deg, 200 000 points/s,
//! range noise, reflectivity from material ([`lidar_return`]) and per-point times (motion distortion). No file
//! layouts.

use glam::{DVec3, Vec3};
use rand::Rng as _;
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;

use super::raycast::Ray;
use super::realism::lidar_return;
use super::scene::Scene;
use humanoidpano::{Isometry3, LidarPoint, LidarScan};

/// Sensor parameters (defaults: the Mid-360 data sheet).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Mid360 {
    pub points_per_second: u32,
    pub lines: u8,
    pub elevation_min_rad: f64,
    pub elevation_max_rad: f64,
    pub range_min_m: f32,
    pub range_max_m: f32,
    /// Range noise, 1 sigma, metres.
    pub range_noise_m: f32,
    /// Coordinate resolution of the reported points, metres (the Livox protocol sends integer mm).
    pub resolution_m: f32,
    /// Azimuth turns per second of the scanning head.
    pub rotation_hz: f64,
    /// Elevation zig-zags per turn; irrational, so that every frame shifts the pattern.
    pub oscillations_per_turn: f64,
}

impl Default for Mid360 {
    fn default() -> Self {
        Self {
            points_per_second: 200_000,
            lines: 4,
            elevation_min_rad: (-7.0f64).to_radians(),
            elevation_max_rad: 52.0f64.to_radians(),
            range_min_m: 0.1,
            range_max_m: 40.0,
            range_noise_m: 0.02,
            resolution_m: 0.001,
            rotation_hz: 10.0,
            // 100 / golden ratio: the zig-zag phase advances by the golden fraction every turn.
            oscillations_per_turn: 61.803_398_874_989_48,
        }
    }
}

/// One laser firing: which line, when (after the pattern's origin) and where to (in `livox_frame`).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Firing {
    pub line: u8,
    pub offset_ns: u64,
    pub direction: Vec3,
}

/// A simulated scan: the points and the laser line of each.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Mid360Scan {
    /// Points in `livox_frame` at their own firing time; `intensity` is the Livox reflectivity 0..150.
    pub scan: LidarScan,
    pub lines: Vec<u8>,
}

impl Mid360 {
    /// Time between firings, ns (5 000 at 200 000 points/s).
    pub fn period_ns(&self) -> u64 {
        1_000_000_000 / u64::from(self.points_per_second.max(1))
    }

    /// Firings in a frame of `frame_period_ns`.
    pub fn firings_per_frame(&self, frame_period_ns: u64) -> u64 {
        frame_period_ns / self.period_ns()
    }

    /// The `k`-th firing since the pattern's origin. Lines take turns; each sweeps azimuth once per turn
    /// while zig-zagging in sin(elevation) (uniform over the band's solid angle).
    pub fn firing(&self, k: u64) -> Firing {
        let lines = u64::from(self.lines.max(1));
        let line = (k % lines) as u8;
        let offset_ns = k * self.period_ns();
        let t = offset_ns as f64 * 1e-9;
        let turns = self.rotation_hz * t;
        let lf = f64::from(line) / lines as f64;
        let azimuth = std::f64::consts::TAU * (turns.fract() + lf);
        let x = (self.oscillations_per_turn * turns + lf * 0.5).fract();
        let tri = 1.0 - (2.0 * x - 1.0).abs();
        let (s0, s1) = (self.elevation_min_rad.sin(), self.elevation_max_rad.sin());
        let elevation = (s0 + tri * (s1 - s0)).asin();
        let (se, ce) = elevation.sin_cos();
        let (sa, ca) = azimuth.sin_cos();
        Firing { line, offset_ns, direction: DVec3::new(ce * ca, ce * sa, se).as_vec3() }
    }

    /// Rounds a position to the reported resolution.
    fn quantise(&self, p: Vec3) -> Vec3 {
        if self.resolution_m > 0.0 { (p / self.resolution_m).round() * self.resolution_m } else { p }
    }

    /// Fires `count` lasers from index `first` (pattern origin at `origin_ns`) into `scene`, the sensor
    /// moving as `odom_from_lidar(abs_ns)`; points are kept in the sensor frame of their own firing time,
    /// as the hardware reports them (no de-skew). `rng` draws the noise. `coupling` is how much the
    /// reflectivity follows the visible albedo ([`lidar_return`]; 1: the ideal world, no lost returns).
    #[allow(clippy::too_many_arguments)]
    pub fn scan(
        &self,
        scene: &Scene,
        origin_ns: u64,
        first: u64,
        count: u64,
        frame_id: &str,
        odom_from_lidar: &(dyn Fn(u64) -> Isometry3 + Sync),
        coupling: f32,
        rng: &mut ChaCha8Rng,
    ) -> Mid360Scan {
        let stamp_ns = origin_ns + first * self.period_ns();
        // Noise is drawn in firing order before the parallel cast, so that output does not depend on threads.
        // The draw deciding a lost return is made only when returns can be lost (the ideal world's streams
        // stay as they were).
        let decoupled = coupling < 1.0;
        let noise: Vec<(f32, f32, f32)> = (0..count)
            .map(|_| {
                let (range, refl) = (gaussian(rng), rng.random_range(-1.5f32..1.5));
                (range, refl, if decoupled { rng.random::<f32>() } else { 1.0 })
            })
            .collect();
        // Reflectivity read off a decoupled surface is noisier (up to +-6 units at coupling 0).
        let refl_noise_scale = 1.0 + 3.0 * (1.0 - coupling.clamp(0.0, 1.0));
        let points: Vec<Option<(LidarPoint, u8)>> = noise
            .par_iter()
            .enumerate()
            .map(|(i, &(range_noise, refl_noise, loss_draw))| {
                let firing = self.firing(first + i as u64);
                let abs_ns = origin_ns + firing.offset_ns;
                let pose = odom_from_lidar(abs_ns);
                let direction = pose.transform_vector(firing.direction.as_dvec3()).as_vec3();
                let ray = Ray::new(pose.translation.as_vec3(), direction);
                let surface = scene.cast(&ray, 1e-4, self.range_max_m)?;
                let range = surface.hit.distance_m;
                if range < self.range_min_m {
                    return None;
                }
                let measured = (range + self.range_noise_m * range_noise).max(self.range_min_m);
                let texture = scene.albedo_at(&surface);
                let seen = lidar_return(
                    surface.material,
                    scene.material_index(&surface),
                    texture,
                    scene.face_plane(&surface),
                    coupling,
                );
                if loss_draw < seen.loss {
                    return None;
                }
                let reflectivity =
                    (seen.reflectivity + refl_noise_scale * refl_noise).round().clamp(0.0, 150.0);
                let point = LidarPoint {
                    position: self.quantise(firing.direction * measured),
                    intensity: reflectivity,
                    time_offset_ns: (abs_ns - stamp_ns) as i64,
                };
                Some((point, firing.line))
            })
            .collect();
        let (points, lines): (Vec<LidarPoint>, Vec<u8>) = points.into_iter().flatten().unzip();
        Mid360Scan { scan: LidarScan { stamp_ns, frame_id: frame_id.to_owned(), points }, lines }
    }
}

/// A standard normal draw (Box-Muller).
pub(crate) fn gaussian(rng: &mut ChaCha8Rng) -> f32 {
    let u1: f64 = rng.random_range(f64::MIN_POSITIVE..1.0);
    let u2: f64 = rng.random();
    ((-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()) as f32
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng as _;

    fn elevation_deg(d: Vec3) -> f32 {
        d.z.atan2(d.truncate().length()).to_degrees()
    }

    #[test]
    fn pattern_stays_in_the_field_of_view_at_the_data_sheet_rate() {
        let m = Mid360::default();
        assert_eq!(m.period_ns(), 5_000);
        assert_eq!(m.firings_per_frame(100_000_000), 20_000);
        let (mut lo, mut hi) = (f32::MAX, f32::MIN);
        for k in 0..100_000 {
            let f = m.firing(k);
            assert!((f.direction.length() - 1.0).abs() < 1e-5);
            let e = elevation_deg(f.direction);
            lo = lo.min(e);
            hi = hi.max(e);
        }
        assert!((-7.001..-6.5).contains(&lo), "lowest {lo}");
        assert!(hi <= 52.001 && hi > 51.5, "highest {hi}");
    }

    /// Share of 2 x 2 deg cells of the field of view hit by `frames` frames of firings.
    fn coverage(m: &Mid360, frames: u64) -> f64 {
        let (az_bins, el_bins) = (180, 29);
        let mut hit = vec![false; az_bins * el_bins];
        for k in 0..frames * 20_000 {
            let d = m.firing(k).direction;
            let az = (d.y.atan2(d.x).to_degrees() + 180.0) / 2.0;
            let el = (elevation_deg(d) + 7.0) / 2.0;
            let (a, e) = ((az as usize).min(az_bins - 1), (el as usize).min(el_bins - 1));
            hit[e * az_bins + a] = true;
        }
        hit.iter().filter(|&&h| h).count() as f64 / hit.len() as f64
    }

    #[test]
    fn pattern_is_non_repetitive_and_fills_the_field_of_view() {
        let m = Mid360::default();
        let frame = |f: u64| (0..20_000).map(|i| m.firing(f * 20_000 + i).direction).collect::<Vec<_>>();
        let (a, b) = (frame(0), frame(1));
        let same = a.iter().zip(&b).filter(|(p, q)| (**p - **q).length() < 1e-3).count();
        assert!(same < 200, "{same} of 20000 directions repeat in the next frame");
        let one = coverage(&m, 1);
        let ten = coverage(&m, 10);
        assert!(ten > 0.99 && ten > one, "coverage one frame {one}, ten frames {ten}");
    }

    #[test]
    fn gaussian_has_unit_variance() {
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let xs: Vec<f64> = (0..20_000).map(|_| gaussian(&mut rng) as f64).collect();
        let mean = xs.iter().sum::<f64>() / xs.len() as f64;
        let var = xs.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / xs.len() as f64;
        assert!(mean.abs() < 0.03 && (var - 1.0).abs() < 0.05, "mean {mean} var {var}");
    }

    #[test]
    fn decoupled_reflectivity_loses_returns_on_glass_mirrors_and_black_walls_only() {
        use crate::world::fixtures::box_room;
        use crate::world::texture::{Material, Pattern};
        let grey = Material::new(1, Vec3::splat(0.5), Pattern::Plain, 0.5);
        let glass = Material::new(9, Vec3::splat(0.8), Pattern::Sky, 0.5);
        let mirror = Material { mirror: 0.9, ..Material::new(16, Vec3::splat(0.6), Pattern::Plain, 0.5) };
        let black = Material::new(8, Vec3::splat(0.02), Pattern::Plain, 0.1);
        // +x glass, -x mirror, +y black, -y grey.
        let scene = box_room(vec![grey, glass, mirror, black], 0, 0, [1, 2, 3, 0], vec![]);
        let m = Mid360::default();
        let pose = Isometry3::from_translation(DVec3::new(0.0, 0.0, 1.5));
        let scan = |coupling: f32| {
            let mut rng = ChaCha8Rng::seed_from_u64(1);
            m.scan(&scene, 0, 0, 20_000, "livox_frame", &|_| pose, coupling, &mut rng).scan.points
        };
        // Points on each wall (the sensor sits at the room's centre, walls 2 m away).
        let walls = |points: &[LidarPoint]| {
            let on = |f: &dyn Fn(Vec3) -> bool| points.iter().filter(|p| f(p.position)).count();
            [
                on(&|p| (p.x - 2.0).abs() < 0.1),
                on(&|p| (p.x + 2.0).abs() < 0.1),
                on(&|p| (p.y - 2.0).abs() < 0.1),
                on(&|p| (p.y + 2.0).abs() < 0.1),
            ]
        };
        let (ideal, real) = (walls(&scan(1.0)), walls(&scan(0.0)));
        assert!(ideal.iter().all(|&n| n > 2000), "{ideal:?}");
        let kept = |i: usize| real[i] as f64 / ideal[i] as f64;
        assert!(kept(0) < 0.1 && kept(1) < 0.2 && kept(2) < 0.5, "kept {:?}", [kept(0), kept(1), kept(2)]);
        assert!(kept(3) > 0.97, "the grey wall keeps its returns: {}", kept(3));
    }
}
