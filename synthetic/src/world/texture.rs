//! Materials of the synthetic world: class id, procedural texture, LiDAR reflectivity, mirror weight.
//! Owns surface appearance only (albedo at a point); lighting and ray casting live in `render`/`raycast`.

use glam::{Vec2, Vec3};

/// A procedural texture, evaluated on the plane of the face it is seen on.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Pattern {
    /// Uniform colour with a faint large-scale blotchiness (paint, plaster).
    Plain,
    /// Value noise of the given feature size (fabric, carpet, stone).
    Noise { scale_m: f32, amount: f32 },
    /// Wooden planks: boards of `width_m` along one axis with grain and per-board tone.
    Planks { width_m: f32, length_m: f32 },
    /// Square tiles with dark grout lines.
    Tiles { size_m: f32, grout_m: f32 },
    /// Vertical stripes (wallpaper).
    Stripes { period_m: f32, contrast: f32 },
    /// A random painting filling the face (pictures): `seed` picks its shapes and colours.
    Art { seed: u32 },
    /// Bright outdoor view (windows); emissive, not lit.
    Sky,
    /// Emissive light fixture.
    Lamp,
}

/// A surface material.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Material {
    /// Semantic class id of `conventions.md` (1 wall, 2 floor, ...).
    pub class_id: u8,
    /// Linear RGB base albedo in [0, 1].
    pub albedo: Vec3,
    pub pattern: Pattern,
    /// Diffuse reflectivity the LiDAR sees, [0, 1] (Livox reports 0..150 for 0..100 %).
    pub reflectivity: f32,
    /// Weight of the mirror reflection in the rendered colour, [0, 1].
    pub mirror: f32,
}

impl Material {
    pub fn new(class_id: u8, albedo: Vec3, pattern: Pattern, reflectivity: f32) -> Self {
        Self { class_id, albedo, pattern, reflectivity, mirror: 0.0 }
    }

    pub fn is_emissive(&self) -> bool {
        matches!(self.pattern, Pattern::Sky | Pattern::Lamp)
    }

    /// Linear albedo (or emitted radiance for emissive patterns) at `plane` (metres on the face's plane)
    /// with `unit` the position normalised to the face's extent in [0, 1]^2.
    pub fn albedo_at(&self, plane: Vec2, unit: Vec2) -> Vec3 {
        let base = self.albedo;
        match self.pattern {
            Pattern::Plain => base * (0.94 + 0.06 * fbm(plane * 1.5, 11)),
            Pattern::Noise { scale_m, amount } => {
                let n = fbm(plane / scale_m.max(1e-3), 23);
                base * (1.0 - amount + 2.0 * amount * n)
            }
            Pattern::Planks { width_m, length_m } => planks(base, plane, width_m, length_m),
            Pattern::Tiles { size_m, grout_m } => {
                let cell = plane / size_m.max(1e-3);
                let f = cell - cell.floor();
                let g = grout_m / size_m.max(1e-3);
                if f.x < g || f.y < g {
                    Vec3::splat(0.12)
                } else {
                    let tone = 0.9 + 0.1 * hash2(cell.floor().as_ivec2().x, cell.floor().as_ivec2().y, 5);
                    base * tone
                }
            }
            Pattern::Stripes { period_m, contrast } => {
                let phase = plane.x / period_m.max(1e-3);
                let s = if phase - phase.floor() < 0.5 { 1.0 } else { 1.0 - contrast };
                base * s * (0.95 + 0.05 * fbm(plane * 4.0, 3))
            }
            Pattern::Art { seed } => art(seed, unit),
            Pattern::Sky => {
                // A horizon: bright sky above, a greyish-green ground band below, soft cloud noise.
                let v = unit.y;
                let sky = Vec3::new(0.55, 0.75, 1.0) * (0.8 + 0.2 * fbm(plane * 2.0, 41));
                let ground = Vec3::new(0.25, 0.32, 0.2) * (0.8 + 0.4 * fbm(plane * 6.0, 43));
                if v > 0.35 { sky } else { ground }
            }
            Pattern::Lamp => Vec3::splat(1.0),
        }
    }
}

fn planks(base: Vec3, plane: Vec2, width_m: f32, length_m: f32) -> Vec3 {
    let w = width_m.max(1e-3);
    let row = (plane.y / w).floor();
    // Boards of a row are staggered by a per-row offset.
    let offset = hash1(row as i32, 17) * length_m;
    let along = (plane.x + offset) / length_m.max(1e-3);
    let board = along.floor();
    let f_across = plane.y / w - row;
    let f_along = along - board;
    if f_across < 0.08 || f_along < 0.01 {
        return base * 0.45;
    }
    let tone = 0.8 + 0.35 * hash2(row as i32, board as i32, 29);
    let grain = 0.9 + 0.1 * (plane.y * 60.0 + 3.0 * fbm(plane * Vec2::new(0.5, 8.0), 31)).sin();
    base * tone * grain
}

fn art(seed: u32, unit: Vec2) -> Vec3 {
    let colour = |k: u32| {
        Vec3::new(hash_u(seed, k * 3), hash_u(seed, k * 3 + 1), hash_u(seed, k * 3 + 2)) * 0.85
            + Vec3::splat(0.05)
    };
    // Background gradient, then a few discs and bars painted over it.
    let mut c = colour(0).lerp(colour(1), unit.y);
    let shapes = 3 + (hash_u(seed, 100) * 4.0) as u32;
    for s in 0..shapes {
        let centre = Vec2::new(hash_u(seed, 200 + s), hash_u(seed, 300 + s));
        let size = 0.1 + 0.3 * hash_u(seed, 400 + s);
        let inside = if hash_u(seed, 500 + s) < 0.5 {
            (unit - centre).length() < size
        } else {
            let d = (unit - centre).abs();
            d.x < size && d.y < 0.4 * size
        };
        if inside {
            c = colour(2 + s);
        }
    }
    // A frame.
    if unit.x < 0.04 || unit.x > 0.96 || unit.y < 0.04 || unit.y > 0.96 { Vec3::splat(0.08) } else { c }
}

/// Luminance of a linear colour.
pub fn luminance(c: Vec3) -> f32 {
    0.2126 * c.x + 0.7152 * c.y + 0.0722 * c.z
}

/// Integer hash to [0, 1).
pub(crate) fn hash_u(seed: u32, k: u32) -> f32 {
    let mut h = seed.wrapping_mul(0x9E37_79B9) ^ k.wrapping_mul(0x85EB_CA6B);
    h ^= h >> 16;
    h = h.wrapping_mul(0x7FEB_352D);
    h ^= h >> 15;
    h = h.wrapping_mul(0x846C_A68B);
    h ^= h >> 16;
    (h >> 8) as f32 / (1u32 << 24) as f32
}

fn hash1(x: i32, seed: u32) -> f32 {
    hash_u(seed, x as u32)
}

fn hash2(x: i32, y: i32, seed: u32) -> f32 {
    hash_u(seed ^ (y as u32).wrapping_mul(0x27D4_EB2F), x as u32)
}

/// Smooth value noise in [0, 1].
fn value_noise(p: Vec2, seed: u32) -> f32 {
    let i = p.floor();
    let f = p - i;
    let (x, y) = (i.x as i32, i.y as i32);
    let s = f * f * (Vec2::splat(3.0) - 2.0 * f);
    let a = hash2(x, y, seed);
    let b = hash2(x + 1, y, seed);
    let c = hash2(x, y + 1, seed);
    let d = hash2(x + 1, y + 1, seed);
    let top = a + (b - a) * s.x;
    let bottom = c + (d - c) * s.x;
    top + (bottom - top) * s.y
}

/// Two octaves of value noise in [0, 1].
pub(crate) fn fbm(p: Vec2, seed: u32) -> f32 {
    (2.0 * value_noise(p, seed) + value_noise(2.03 * p, seed + 1)) / 3.0
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn noise_is_bounded_and_varies() {
        let mut lo = f32::MAX;
        let mut hi = f32::MIN;
        for i in 0..1000 {
            let p = Vec2::new(i as f32 * 0.137, i as f32 * 0.071);
            let n = fbm(p, 9);
            assert!((0.0..=1.0).contains(&n));
            lo = lo.min(n);
            hi = hi.max(n);
        }
        assert!(hi - lo > 0.4, "noise range {lo}..{hi}");
    }

    #[test]
    fn textures_have_edges() {
        let tiles = Material::new(2, Vec3::splat(0.8), Pattern::Tiles { size_m: 0.3, grout_m: 0.01 }, 0.5);
        let grout = tiles.albedo_at(Vec2::new(0.305, 0.15), Vec2::ZERO);
        let face = tiles.albedo_at(Vec2::new(0.45, 0.15), Vec2::ZERO);
        assert!(luminance(face) > 3.0 * luminance(grout));
        let art = Material::new(6, Vec3::ONE, Pattern::Art { seed: 3 }, 0.5);
        let samples: Vec<Vec3> = (0..100)
            .map(|i| {
                art.albedo_at(
                    Vec2::ZERO,
                    Vec2::new((i % 10) as f32 / 10.0 + 0.05, (i / 10) as f32 / 10.0 + 0.05),
                )
            })
            .collect();
        let distinct = samples.iter().filter(|c| (**c - samples[0]).length() > 0.05).count();
        assert!(distinct > 10);
    }
}
