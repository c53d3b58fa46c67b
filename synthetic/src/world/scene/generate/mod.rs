//! Scene generation: one seeded pass that lays out the floor plan, builds the room shells, furnishes and
//! decorates every room. Owns the draw order of the random stream; the queries live in `Scene`.

mod furnish;
mod items;
mod layout;

use glam::Vec3;
use rand::Rng as _;
use rand_chacha::ChaCha8Rng;

use super::{BuildingKind, Rect, Scene, SceneBox, class};
use crate::world::raycast::Aabb;
use crate::world::texture::{Material, Pattern};

/// The scene drawn from `rng`: the same stream always gives the same scene.
pub(super) fn generate(rng: &mut ChaCha8Rng) -> Scene {
    Generator::new(rng).run()
}

const DOOR_WIDTH_M: f32 = 1.0;
const DOOR_HEIGHT_M: f32 = 2.05;
const MIN_ROOM_SIDE_M: f32 = 2.6;
const EXTERIOR_WALL_M: f32 = 0.15;
const INTERIOR_HALF_WALL_M: f32 = 0.06;

/// A part of an item in its local frame: u along the wall, v away from it, z up.
#[derive(Clone, Copy, Debug)]
struct Part {
    lo: Vec3,
    hi: Vec3,
    material: u16,
}

fn part(lo: [f32; 3], hi: [f32; 3], material: u16) -> Part {
    Part { lo: Vec3::from(lo), hi: Vec3::from(hi), material }
}

/// Maps item-local (u, v, z) to the world: u runs along `along_axis` from `origin_along`, v runs from the
/// wall face `fixed` in direction `inward`.
#[derive(Clone, Copy, Debug)]
struct Frame {
    along_axis: usize,
    origin_along: f32,
    fixed: f32,
    inward: f32,
}

impl Frame {
    fn world(&self, lo: Vec3, hi: Vec3) -> Aabb {
        let (a0, a1) = (self.origin_along + lo.x, self.origin_along + hi.x);
        let (p0, p1) = (self.fixed + self.inward * lo.y, self.fixed + self.inward * hi.y);
        let (x0, x1, y0, y1) = if self.along_axis == 0 { (a0, a1, p0, p1) } else { (p0, p1, a0, a1) };
        Aabb::from_corners(Vec3::new(x0, y0, lo.z), Vec3::new(x1, y1, hi.z))
    }

    fn footprint(&self, width: f32, depth: f32) -> Rect {
        let b = self.world(Vec3::ZERO, Vec3::new(width, depth, 0.0));
        Rect::new(b.min.truncate(), b.max.truncate())
    }
}

/// One interior wall face of a room.
#[derive(Clone, Copy, Debug)]
struct Face {
    along_axis: usize,
    fixed: f32,
    inward: f32,
    lo: f32,
    hi: f32,
}

impl Face {
    fn frame(&self, u0: f32) -> Frame {
        Frame { along_axis: self.along_axis, origin_along: u0, fixed: self.fixed, inward: self.inward }
    }
}

fn faces_of(interior: &Rect) -> [Face; 4] {
    [
        Face { along_axis: 1, fixed: interior.min.x, inward: 1.0, lo: interior.min.y, hi: interior.max.y },
        Face { along_axis: 1, fixed: interior.max.x, inward: -1.0, lo: interior.min.y, hi: interior.max.y },
        Face { along_axis: 0, fixed: interior.min.y, inward: 1.0, lo: interior.min.x, hi: interior.max.x },
        Face { along_axis: 0, fixed: interior.max.y, inward: -1.0, lo: interior.min.x, hi: interior.max.x },
    ]
}

/// A furniture item ready to place: footprint (width along the wall, depth away from it), parts.
#[derive(Clone, Debug)]
struct Item {
    width: f32,
    depth: f32,
    height: f32,
    parts: Vec<Part>,
    /// Prefer a room corner (showers, bathtubs, stairs).
    corner: bool,
}

impl Item {
    fn new(width: f32, depth: f32, parts: Vec<Part>) -> Self {
        let height = parts.iter().map(|p| p.hi.z).fold(0.0, f32::max);
        Self { width, depth, height, parts, corner: false }
    }
}

/// Something occupying floor space between heights z0..z1 (furniture, reserved door zones, windows).
#[derive(Clone, Copy, Debug)]
struct Block {
    rect: Rect,
    z0: f32,
    z1: f32,
}

/// An opening in a wall edge: along-axis interval and height interval.
#[derive(Clone, Copy, Debug)]
struct Opening {
    lo: f32,
    hi: f32,
    bottom: f32,
    top: f32,
}

/// Builds one item (drawing its sizes and materials).
type ItemBuilder<'r> = fn(&mut Generator<'r>) -> Item;

struct Generator<'r> {
    rng: &'r mut ChaCha8Rng,
    materials: Vec<Material>,
    boxes: Vec<SceneBox>,
}

impl<'r> Generator<'r> {
    fn new(rng: &'r mut ChaCha8Rng) -> Self {
        Self { rng, materials: Vec::new(), boxes: Vec::new() }
    }

    fn range(&mut self, lo: f32, hi: f32) -> f32 {
        if hi <= lo { lo } else { self.rng.random_range(lo..hi) }
    }

    fn chance(&mut self, p: f32) -> bool {
        self.rng.random::<f32>() < p
    }

    fn material(&mut self, m: Material) -> u16 {
        if let Some(i) = self.materials.iter().position(|x| *x == m) {
            return i as u16;
        }
        self.materials.push(m);
        (self.materials.len() - 1) as u16
    }

    fn add(&mut self, aabb: Aabb, material: u16) {
        if aabb.is_valid() {
            self.boxes.push(SceneBox { aabb, material });
        }
    }

    fn tint(&mut self, base: [f32; 3], spread: f32) -> Vec3 {
        let v = Vec3::from(base);
        let d =
            Vec3::new(self.range(-spread, spread), self.range(-spread, spread), self.range(-spread, spread));
        (v + d).clamp(Vec3::splat(0.02), Vec3::splat(0.95))
    }

    fn paint(&mut self) -> u16 {
        let palettes =
            [[0.85, 0.82, 0.75], [0.75, 0.8, 0.85], [0.85, 0.78, 0.7], [0.8, 0.85, 0.78], [0.9, 0.9, 0.88]];
        let base = palettes[self.rng.random_range(0..palettes.len())];
        let albedo = self.tint(base, 0.04);
        let pattern = if self.chance(0.3) {
            Pattern::Stripes { period_m: self.range(0.1, 0.3), contrast: self.range(0.08, 0.2) }
        } else {
            Pattern::Plain
        };
        self.material(Material::new(class::WALL, albedo, pattern, 0.75))
    }

    fn wood(&mut self, class_id: u8) -> u16 {
        let tones = [[0.55, 0.38, 0.22], [0.42, 0.28, 0.16], [0.7, 0.55, 0.38], [0.3, 0.2, 0.12]];
        let base = tones[self.rng.random_range(0..tones.len())];
        let albedo = self.tint(base, 0.05);
        self.material(Material::new(class_id, albedo, Pattern::Planks { width_m: 0.12, length_m: 1.2 }, 0.35))
    }

    fn fabric(&mut self, class_id: u8) -> u16 {
        let tones =
            [[0.3, 0.35, 0.5], [0.55, 0.25, 0.2], [0.45, 0.45, 0.42], [0.25, 0.45, 0.3], [0.7, 0.65, 0.55]];
        let base = tones[self.rng.random_range(0..tones.len())];
        let albedo = self.tint(base, 0.05);
        self.material(Material::new(class_id, albedo, Pattern::Noise { scale_m: 0.12, amount: 0.1 }, 0.25))
    }

    fn plain(&mut self, class_id: u8, base: [f32; 3], reflectivity: f32) -> u16 {
        let albedo = self.tint(base, 0.03);
        self.material(Material::new(class_id, albedo, Pattern::Plain, reflectivity))
    }

    fn ceramic(&mut self, class_id: u8) -> u16 {
        self.material(Material::new(class_id, Vec3::new(0.88, 0.88, 0.86), Pattern::Plain, 0.8))
    }

    fn object_material(&mut self) -> u16 {
        let albedo = Vec3::new(self.range(0.05, 0.9), self.range(0.05, 0.9), self.range(0.05, 0.9));
        let pattern =
            if self.chance(0.5) { Pattern::Plain } else { Pattern::Noise { scale_m: 0.06, amount: 0.15 } };
        let reflectivity = self.range(0.1, 0.9);
        self.material(Material::new(class::OBJECTS, albedo, pattern, reflectivity))
    }

    fn run(mut self) -> Scene {
        let kind = if self.chance(0.5) { BuildingKind::Apartment } else { BuildingKind::Office };
        let height_m = match kind {
            BuildingKind::Apartment => self.range(2.6, 2.8),
            BuildingKind::Office => self.range(2.8, 3.0),
        };
        let (cells, doors) = self.floor_plan(kind);
        let rooms = self.assign_rooms(kind, &cells, height_m);
        let footprint =
            cells.iter().fold(cells[0], |acc, c| Rect { min: acc.min.min(c.min), max: acc.max.max(c.max) });
        let mut openings: Vec<[Vec<Opening>; 4]> = (0..rooms.len()).map(|_| Default::default()).collect();
        let mut blocks: Vec<Vec<Block>> = vec![Vec::new(); rooms.len()];
        for door in &doors {
            self.door(door, &rooms, &mut openings, &mut blocks);
        }
        for r in 0..rooms.len() {
            self.windows(r, &rooms[r], &footprint, &mut openings[r], &mut blocks[r]);
        }
        for (r, room) in rooms.iter().enumerate() {
            self.room_shell(room, &footprint, &openings[r], height_m);
        }
        let largest = (0..rooms.len())
            .max_by(|&a, &b| rooms[a].rect.area().total_cmp(&rooms[b].rect.area()).then(b.cmp(&a)))
            .unwrap_or(0);
        for (r, room) in rooms.iter().enumerate() {
            self.furnish(room, r == largest, &mut blocks[r]);
            self.decorate(room, &mut blocks[r]);
        }
        Scene::from_parts(kind, height_m, rooms, doors, self.materials, self.boxes)
    }
}
