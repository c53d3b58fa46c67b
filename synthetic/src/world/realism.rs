//! Imperfections of a real rig, each off by default: the camera's clock offset and its jitter, rolling
//! shutter, the parallax of two stitched lenses, auto-exposure and white-balance drift, and LiDAR
//! reflectivity that only loosely follows visible colour. Owns the options and their laws over time;
//! `render` and `mid360` apply them, `World` wires them in.

use glam::{Vec2, Vec3};
use rand::Rng as _;
use rand_chacha::ChaCha8Rng;

use super::SynthError;
use super::texture::{Material, Pattern, fbm, hash_u, luminance};

/// Radius the two fisheye images are stitched at, metres: a point this far from the camera centre
/// lands where a single centre of projection would put it, nearer points break at the seams.
pub const STITCH_RADIUS_M: f32 = 2.0;

/// Half-width of the band either side of a seam over which the two lenses are blended, radians.
pub const SEAM_BLEND_RAD: f32 = 0.05;

/// What makes the simulated rig imperfect. `Realism::default()` is the ideal rig of the sample walks.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Realism {
    /// Camera stamp minus the true mid-exposure time, milliseconds (USB video latency makes it positive).
    pub time_offset_ms: f64,
    /// 1-sigma jitter of each frame's stamp on top of the offset, milliseconds.
    pub time_jitter_ms: f64,
    /// Rolling-shutter readout, top row to bottom row, milliseconds (0: every row at one instant). Rows are
    /// exposed in order, the middle row at the mid-exposure time.
    pub rolling_shutter_ms: f64,
    /// How much LiDAR reflectivity follows the visible albedo, 0 ..= 1. 1 is the ideal world (reflectivity
    /// from the texture the camera sees); below 1 the rest comes from a per-material 905 nm reflectance with
    /// its own texture and noise, and glass, mirrors and black surfaces lose returns.
    pub reflectivity_coupling: f64,
    /// Auto-exposure gain and white balance that change over the walk ([`Exposure`]).
    pub exposure_drift: bool,
    /// Distance between the two lens centres (front and back, along the camera's x axis), metres;
    /// 0: a single centre of projection. The images are stitched at [`STITCH_RADIUS_M`].
    pub seam_parallax_m: f64,
}

impl Default for Realism {
    fn default() -> Self {
        Self {
            time_offset_ms: 0.0,
            time_jitter_ms: 0.0,
            rolling_shutter_ms: 0.0,
            reflectivity_coupling: 1.0,
            exposure_drift: false,
            seam_parallax_m: 0.0,
        }
    }
}

impl Realism {
    /// Typical values of an Insta360-class camera on USB beside a Mid-360 (`hpano synth --realistic`):
    /// 35 ms latency with 1 ms jitter, a 25 ms readout, reflectivity 30 % coupled to colour, exposure
    /// drift, lens centres 3 cm apart.
    pub const REALISTIC: Self = Self {
        time_offset_ms: 35.0,
        time_jitter_ms: 1.0,
        rolling_shutter_ms: 25.0,
        reflectivity_coupling: 0.3,
        exposure_drift: true,
        seam_parallax_m: 0.03,
    };

    /// Whether every option is at its ideal value.
    pub fn is_ideal(&self) -> bool {
        *self == Self::default()
    }

    /// Checks the ranges (`frame_period_ms` bounds the readout: a frame is read before the next starts).
    pub fn validate(&self, frame_period_ms: f64) -> Result<(), SynthError> {
        let bad = |what, value: f64| Err(SynthError::InvalidConfig { what, value: value.to_string() });
        if !(self.time_offset_ms >= -100.0 && self.time_offset_ms <= 500.0) {
            return bad("camera time offset (ms, -100 ..= 500)", self.time_offset_ms);
        }
        if !(self.time_jitter_ms >= 0.0 && self.time_jitter_ms <= 20.0) {
            return bad("camera time jitter (ms, 0 ..= 20)", self.time_jitter_ms);
        }
        if !(self.rolling_shutter_ms >= 0.0 && self.rolling_shutter_ms <= frame_period_ms) {
            return bad("rolling-shutter readout (ms, 0 ..= the frame period)", self.rolling_shutter_ms);
        }
        if !(self.reflectivity_coupling >= 0.0 && self.reflectivity_coupling <= 1.0) {
            return bad("reflectivity coupling (0 ..= 1)", self.reflectivity_coupling);
        }
        if !(self.seam_parallax_m >= 0.0 && self.seam_parallax_m <= 0.2) {
            return bad("lens separation (m, 0 ..= 0.2)", self.seam_parallax_m);
        }
        Ok(())
    }

    /// Seconds from the mid-exposure time to the exposure of `row` of `height` (negative above the middle).
    pub fn row_time_s(&self, row: u32, height: u32) -> f64 {
        let fraction = (f64::from(row) + 0.5) / f64::from(height.max(1)) - 0.5;
        fraction * self.rolling_shutter_ms * 1e-3
    }
}

/// Auto-exposure and white balance over time: a gain of up to about +-0.8 stops and a warm/cool shift of
/// up to 8 % between red and blue, each a sum of slow sines drawn from the seed.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Exposure {
    periods_s: [f64; 4],
    phases_rad: [f64; 4],
}

impl Exposure {
    pub fn generate(rng: &mut ChaCha8Rng) -> Self {
        let mut periods_s = [0.0; 4];
        let mut phases_rad = [0.0; 4];
        for (p, f) in periods_s.iter_mut().zip(&mut phases_rad) {
            *p = rng.random_range(3.0..9.0);
            *f = rng.random_range(0.0..std::f64::consts::TAU);
        }
        Self { periods_s, phases_rad }
    }

    fn wave(&self, k: usize, t_s: f64) -> f64 {
        (std::f64::consts::TAU * t_s / self.periods_s[k] + self.phases_rad[k]).sin()
    }

    /// Exposure gain in stops at `t_s` (0: nominal).
    pub fn stops(&self, t_s: f64) -> f64 {
        0.55 * self.wave(0, t_s) + 0.25 * self.wave(1, t_s)
    }

    /// Linear RGB multiplier at `t_s`: the exposure gain times the white balance.
    pub fn gain(&self, t_s: f64) -> Vec3 {
        let g = 2f64.powf(self.stops(t_s)) as f32;
        let warm = (0.04 * self.wave(2, t_s) + 0.04 * self.wave(3, t_s)) as f32;
        g * Vec3::new(1.0 + warm, 1.0, 1.0 - warm)
    }
}

/// What the LiDAR reads from a surface: its reflectivity (Livox units, 0 ..= 150 for 0 ..= 100 %, before
/// noise) and the chance the return is lost.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Return {
    pub reflectivity: f32,
    pub loss: f32,
}

/// The 905 nm return of `material` at a point of its face: `texture` is the visible albedo there, `plane`
/// the point on the face's plane (metres), `material_index` the material's place in the scene (its 905 nm
/// reflectance is drawn from it). `coupling` 1 gives the ideal world's reflectivity (the material's
/// reflectivity scaled by the texture's contrast) and never loses a return.
pub fn lidar_return(
    material: &Material,
    material_index: u16,
    texture: Vec3,
    plane: Vec2,
    coupling: f32,
) -> Return {
    let contrast = (luminance(texture) / luminance(material.albedo).max(0.05)).clamp(0.3, 1.5);
    let visible = 150.0 * material.reflectivity * contrast;
    if coupling >= 1.0 {
        return Return { reflectivity: visible, loss: 0.0 };
    }
    let seed = u32::from(material_index);
    // Its own reflectance and its own texture: pigments that look alike can differ at 905 nm and back.
    let nir = 150.0 * (0.08 + 0.8 * hash_u(seed, 0x905)) * (0.8 + 0.4 * fbm(plane * 2.5, 0x905 + seed));
    let reflectivity = coupling * visible + (1.0 - coupling) * nir;
    let rest = 1.0 - coupling;
    let loss = if material.pattern == Pattern::Sky {
        // Glass: the beam passes to the outside and nothing comes back in range.
        0.95 * rest
    } else if material.mirror > 0.0 {
        // A mirror sends the beam away unless it meets it head on.
        material.mirror * rest
    } else {
        // Black surfaces absorb most of it.
        let dark = (1.0 - luminance(texture) / 0.06).clamp(0.0, 1.0);
        0.9 * dark * rest
    };
    Return { reflectivity: reflectivity.clamp(0.0, 150.0), loss }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng as _;

    #[test]
    fn defaults_are_ideal_and_ranges_are_checked() {
        assert!(Realism::default().is_ideal());
        assert!(!Realism::REALISTIC.is_ideal());
        assert!(Realism::REALISTIC.validate(100.0).is_ok());
        let bad = [
            Realism { time_offset_ms: f64::NAN, ..Realism::default() },
            Realism { time_offset_ms: 900.0, ..Realism::default() },
            Realism { time_jitter_ms: -1.0, ..Realism::default() },
            Realism { rolling_shutter_ms: 150.0, ..Realism::default() },
            Realism { reflectivity_coupling: 1.5, ..Realism::default() },
            Realism { seam_parallax_m: 1.0, ..Realism::default() },
        ];
        for r in bad {
            assert!(r.validate(100.0).is_err(), "{r:?} accepted");
        }
    }

    #[test]
    fn rows_are_read_top_to_bottom_around_the_middle() {
        let r = Realism { rolling_shutter_ms: 20.0, ..Realism::default() };
        assert!((r.row_time_s(0, 100) + 0.0099).abs() < 1e-12);
        assert!((r.row_time_s(99, 100) - 0.0099).abs() < 1e-12);
        assert!(r.row_time_s(49, 100) < 0.0 && r.row_time_s(50, 100) > 0.0);
        assert_eq!(Realism::default().row_time_s(0, 100), 0.0);
    }

    #[test]
    fn exposure_varies_within_its_bounds() {
        let e = Exposure::generate(&mut ChaCha8Rng::seed_from_u64(4));
        let stops: Vec<f64> = (0..200).map(|k| e.stops(0.05 * k as f64)).collect();
        let (lo, hi) = stops.iter().fold((f64::MAX, f64::MIN), |(a, b), &s| (a.min(s), b.max(s)));
        assert!(lo >= -0.8 && hi <= 0.8 && hi - lo > 0.3, "stops {lo} ..= {hi}");
        let g = e.gain(1.0);
        assert!(
            g.x > 0.0 && (g.x / g.y - 1.0).abs() <= 0.08 + 1e-6 && (g.z / g.y - 1.0).abs() <= 0.08 + 1e-6
        );
    }

    #[test]
    fn weak_coupling_decorrelates_reflectivity_and_loses_returns_on_glass_mirrors_and_black() {
        let grey = Material::new(1, Vec3::splat(0.5), Pattern::Plain, 0.5);
        let ideal = lidar_return(&grey, 3, Vec3::splat(0.25), Vec2::ZERO, 1.0);
        assert_eq!(ideal, Return { reflectivity: 150.0 * 0.5 * 0.5, loss: 0.0 });
        // Two materials the camera cannot tell apart differ at 905 nm once decoupled.
        let r: Vec<f32> =
            (0..8).map(|i| lidar_return(&grey, i, Vec3::splat(0.5), Vec2::ZERO, 0.0).reflectivity).collect();
        let spread = r.iter().fold(f32::MIN, |a, &b| a.max(b)) - r.iter().fold(f32::MAX, |a, &b| a.min(b));
        assert!(spread > 45.0, "905 nm reflectances {r:?}");
        let glass = Material::new(9, Vec3::splat(0.8), Pattern::Sky, 0.5);
        let mirror = Material { mirror: 0.9, ..grey };
        let black = Material::new(8, Vec3::splat(0.02), Pattern::Plain, 0.1);
        for (m, texture) in
            [(glass, Vec3::splat(0.8)), (mirror, Vec3::splat(0.5)), (black, Vec3::splat(0.01))]
        {
            assert!(lidar_return(&m, 0, texture, Vec2::ZERO, 0.0).loss > 0.5, "{m:?}");
            assert_eq!(lidar_return(&m, 0, texture, Vec2::ZERO, 1.0).loss, 0.0);
        }
        assert_eq!(lidar_return(&grey, 0, Vec3::splat(0.5), Vec2::ZERO, 0.0).loss, 0.0);
    }
}
