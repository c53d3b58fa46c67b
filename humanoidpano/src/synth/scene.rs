//! Procedural indoor scenes from a seed: apartments and offices of rooms joined by doors, with walls,
//! windows, pictures, mirrors and furniture of every class. Owns geometry and materials; no sensors.

use glam::{Vec2, Vec3};
use rand::Rng as _;
use rand_chacha::ChaCha8Rng;

use super::raycast::{Aabb, Bvh, Hit, Ray};
use super::texture::{Material, Pattern};

/// Class ids of `conventions.md` used by the generator.
pub mod class {
    pub const WALL: u8 = 1;
    pub const FLOOR: u8 = 2;
    pub const CHAIR: u8 = 3;
    pub const DOOR: u8 = 4;
    pub const TABLE: u8 = 5;
    pub const PICTURE: u8 = 6;
    pub const FURNITURE: u8 = 7;
    pub const OBJECTS: u8 = 8;
    pub const WINDOW: u8 = 9;
    pub const SOFA: u8 = 10;
    pub const BED: u8 = 11;
    pub const SINK: u8 = 12;
    pub const STAIRS: u8 = 13;
    pub const CEILING: u8 = 14;
    pub const TOILET: u8 = 15;
    pub const MIRROR: u8 = 16;
    pub const SHOWER: u8 = 17;
    pub const BATHTUB: u8 = 18;
    pub const COUNTER: u8 = 19;
    pub const SHELVING: u8 = 20;
}

/// An axis-aligned rectangle in the floor plane (x, y), metres.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Rect {
    pub min: Vec2,
    pub max: Vec2,
}

impl Rect {
    pub fn new(min: Vec2, max: Vec2) -> Self {
        Self { min: min.min(max), max: min.max(max) }
    }

    pub fn size(&self) -> Vec2 {
        self.max - self.min
    }

    pub fn centre(&self) -> Vec2 {
        0.5 * (self.min + self.max)
    }

    pub fn area(&self) -> f32 {
        let s = self.size();
        s.x * s.y
    }

    pub fn contains(&self, p: Vec2) -> bool {
        p.cmpge(self.min).all() && p.cmple(self.max).all()
    }

    pub fn contains_rect(&self, other: &Rect) -> bool {
        other.min.cmpge(self.min).all() && other.max.cmple(self.max).all()
    }

    pub fn expand(&self, margin: f32) -> Rect {
        Rect { min: self.min - Vec2::splat(margin), max: self.max + Vec2::splat(margin) }
    }

    pub fn overlaps(&self, other: &Rect) -> bool {
        self.min.cmplt(other.max).all() && other.min.cmplt(self.max).all()
    }

    /// Distance from `p` to the rectangle (zero inside).
    pub fn distance(&self, p: Vec2) -> f32 {
        (self.min - p).max(p - self.max).max(Vec2::ZERO).length()
    }
}

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum BuildingKind {
    Apartment,
    Office,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum RoomKind {
    Living,
    Bedroom,
    Bathroom,
    Kitchen,
    Office,
    Meeting,
}

/// One room: its cell of the floor plan (walls centred on the cell's edges) and its ceiling light.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Room {
    pub rect: Rect,
    /// Free floor inside the walls.
    pub interior: Rect,
    pub kind: RoomKind,
    pub light_m: Vec3,
    pub light_power: f32,
}

/// A doorway between two rooms on the wall line they share.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Door {
    pub rooms: [usize; 2],
    /// Centre of the opening on the wall line.
    pub centre: Vec2,
    /// Whether the wall runs along x (the line is y = const).
    pub along_x: bool,
    pub width_m: f32,
}

/// A box of the scene with its material.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SceneBox {
    pub aabb: Aabb,
    pub material: u16,
}

/// A ray hit with the surface it landed on.
#[derive(Clone, Copy, Debug)]
pub struct SurfaceHit<'a> {
    pub hit: Hit,
    pub material: &'a Material,
}

/// A generated world: boxes in `odom` (z up, floor at z = 0), materials, rooms and doors.
#[derive(Clone, Debug)]
pub struct Scene {
    pub kind: BuildingKind,
    pub height_m: f32,
    pub rooms: Vec<Room>,
    pub doors: Vec<Door>,
    pub materials: Vec<Material>,
    pub boxes: Vec<SceneBox>,
    bvh: Bvh,
}

impl Scene {
    /// Assembles a scene from parts (tests build small hand-made scenes this way).
    pub fn from_parts(
        kind: BuildingKind,
        height_m: f32,
        rooms: Vec<Room>,
        doors: Vec<Door>,
        materials: Vec<Material>,
        boxes: Vec<SceneBox>,
    ) -> Self {
        let boxes: Vec<SceneBox> = boxes
            .into_iter()
            .filter(|b| (b.material as usize) < materials.len() && b.aabb.is_valid())
            .collect();
        let bvh = Bvh::new(boxes.iter().map(|b| b.aabb).collect());
        Self { kind, height_m, rooms, doors, materials, boxes, bvh }
    }

    /// The scene of `seed`: the same seed always gives the same scene.
    pub fn generate(rng: &mut ChaCha8Rng) -> Self {
        Generator::new(rng).run()
    }

    /// Nearest surface along `ray` in (t_min, t_max).
    pub fn cast(&self, ray: &Ray, t_min: f32, t_max: f32) -> Option<SurfaceHit<'_>> {
        let hit = self.bvh.cast(ray, t_min, t_max)?;
        let scene_box = self.boxes.get(hit.box_index as usize)?;
        let material = self.materials.get(scene_box.material as usize)?;
        Some(SurfaceHit { hit, material })
    }

    pub fn occluded(&self, ray: &Ray, t_min: f32, t_max: f32) -> bool {
        self.bvh.occluded(ray, t_min, t_max)
    }

    /// Top of the scene on the vertical line through (x, y), cut off at `z_max`: `z_max` where that point is
    /// inside (or on) a box, else the top face of the highest box below it; `None` where no box is below.
    pub fn top_below(&self, x: f32, y: f32, z_max: f32) -> Option<f32> {
        let start = Vec3::new(x, y, z_max);
        if self.bvh.contains(start) {
            return Some(z_max);
        }
        let down = Ray { origin: start, direction: Vec3::NEG_Z };
        let hit = self.bvh.cast(&down, 0.0, f32::MAX)?;
        let top = self.bvh.boxes().get(hit.box_index as usize)?.max.z;
        Some(top.min(z_max))
    }

    /// Linear albedo of the surface at a hit (texture evaluated on the face's plane).
    pub fn albedo_at(&self, hit: &SurfaceHit<'_>) -> Vec3 {
        let Some(scene_box) = self.boxes.get(hit.hit.box_index as usize) else {
            return hit.material.albedo;
        };
        let (a, b) = face_axes(hit.hit.normal);
        let p = hit.hit.point;
        let size = scene_box.aabb.size();
        let rel = p - scene_box.aabb.min;
        let plane = Vec2::new(p[a], p[b]);
        let unit = Vec2::new(rel[a] / size[a].max(1e-6), rel[b] / size[b].max(1e-6));
        hit.material.albedo_at(plane, unit)
    }

    /// The room whose cell contains `p` (first match on shared edges).
    pub fn room_at(&self, p: Vec2) -> Option<usize> {
        self.rooms.iter().position(|r| r.rect.contains(p))
    }

    /// Bounding rectangle of all rooms.
    pub fn footprint(&self) -> Rect {
        self.rooms
            .iter()
            .fold(Rect { min: Vec2::splat(f32::INFINITY), max: Vec2::splat(f32::NEG_INFINITY) }, |acc, r| {
                Rect { min: acc.min.min(r.rect.min), max: acc.max.max(r.rect.max) }
            })
    }

    /// Boxes a walking body (feet above 5 cm, head below 1.9 m) collides with.
    pub fn body_obstacles(&self) -> impl Iterator<Item = &Aabb> {
        self.boxes.iter().map(|b| &b.aabb).filter(|a| a.max.z > 0.05 && a.min.z < 1.9)
    }

    /// The class ids present in the scene, ascending.
    pub fn classes(&self) -> Vec<u8> {
        let mut ids: Vec<u8> =
            self.boxes.iter().map(|b| self.materials[b.material as usize].class_id).collect();
        ids.sort_unstable();
        ids.dedup();
        ids
    }
}

/// The two in-plane axes of a face with this (axis) normal: horizontal first, then vertical.
fn face_axes(normal: Vec3) -> (usize, usize) {
    if normal.z.abs() > 0.5 {
        (0, 1)
    } else if normal.x.abs() > 0.5 {
        (1, 2)
    } else {
        (0, 2)
    }
}

// ---------------------------------------------------------------------------------------------------------
// Generation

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

    /// Binary space partition of a rectangular footprint into rooms, one door per split.
    fn floor_plan(&mut self, kind: BuildingKind) -> (Vec<Rect>, Vec<Door>) {
        loop {
            let (w, d, target) = match kind {
                BuildingKind::Apartment => {
                    (self.range(8.0, 12.0), self.range(7.0, 10.0), self.rng.random_range(4..=6))
                }
                BuildingKind::Office => {
                    (self.range(10.0, 14.0), self.range(8.0, 11.0), self.rng.random_range(4..=7))
                }
            };
            let w = (w * 10.0).round() / 10.0;
            let d = (d * 10.0).round() / 10.0;
            let mut leaves = vec![Rect::new(Vec2::ZERO, Vec2::new(w, d))];
            let mut splits: Vec<(usize, f32, Rect)> = Vec::new();
            while leaves.len() < target {
                let Some(i) = (0..leaves.len())
                    .filter(|&i| leaves[i].size().max_element() >= 2.0 * MIN_ROOM_SIDE_M)
                    .max_by(|&a, &b| leaves[a].area().total_cmp(&leaves[b].area()).then(b.cmp(&a)))
                else {
                    break;
                };
                let leaf = leaves[i];
                let size = leaf.size();
                let axis = if size.x >= size.y { 0 } else { 1 };
                let (lo, hi) = (leaf.min[axis], leaf.max[axis]);
                let frac = self.range(0.35, 0.65);
                let pos = ((lo + frac * (hi - lo)) * 10.0).round() / 10.0;
                let pos = pos.clamp(lo + MIN_ROOM_SIDE_M, hi - MIN_ROOM_SIDE_M);
                let mut a = leaf;
                let mut b = leaf;
                a.max[axis] = pos;
                b.min[axis] = pos;
                leaves[i] = a;
                leaves.push(b);
                splits.push((axis, pos, leaf));
            }
            if let Some(doors) = self.doors_for(&leaves, &splits) {
                return (leaves, doors);
            }
        }
    }

    fn doors_for(&mut self, leaves: &[Rect], splits: &[(usize, f32, Rect)]) -> Option<Vec<Door>> {
        let mut doors = Vec::new();
        for &(axis, pos, parent) in splits {
            let other = 1 - axis;
            let mut candidates = Vec::new();
            for (i, a) in leaves.iter().enumerate() {
                for (j, b) in leaves.iter().enumerate() {
                    let touching = (a.max[axis] - pos).abs() < 1e-3 && (b.min[axis] - pos).abs() < 1e-3;
                    let inside = parent.contains_rect(a) && parent.contains_rect(b);
                    if !touching || !inside {
                        continue;
                    }
                    let lo = a.min[other].max(b.min[other]);
                    let hi = a.max[other].min(b.max[other]);
                    if hi - lo >= DOOR_WIDTH_M + 0.6 {
                        candidates.push((i, j, lo, hi));
                    }
                }
            }
            if candidates.is_empty() {
                return None;
            }
            let (i, j, lo, hi) = candidates[self.rng.random_range(0..candidates.len())];
            let half = 0.5 * DOOR_WIDTH_M;
            let c = self.range(lo + 0.3 + half, hi - 0.3 - half);
            let c = (c * 20.0).round() / 20.0;
            let centre = if axis == 0 { Vec2::new(pos, c) } else { Vec2::new(c, pos) };
            doors.push(Door { rooms: [i, j], centre, along_x: axis == 1, width_m: DOOR_WIDTH_M });
        }
        Some(doors)
    }

    fn assign_rooms(&mut self, kind: BuildingKind, cells: &[Rect], height_m: f32) -> Vec<Room> {
        let mut by_area: Vec<usize> = (0..cells.len()).collect();
        by_area.sort_by(|&a, &b| cells[b].area().total_cmp(&cells[a].area()).then(a.cmp(&b)));
        let mut kinds = vec![RoomKind::Office; cells.len()];
        let sequence: &[RoomKind] = match kind {
            BuildingKind::Apartment => {
                &[RoomKind::Living, RoomKind::Kitchen, RoomKind::Bedroom, RoomKind::Bedroom]
            }
            BuildingKind::Office => {
                &[RoomKind::Office, RoomKind::Meeting, RoomKind::Kitchen, RoomKind::Office]
            }
        };
        for (rank, &i) in by_area.iter().enumerate() {
            kinds[i] = if rank + 1 == cells.len() {
                RoomKind::Bathroom
            } else {
                sequence[rank.min(sequence.len() - 1)]
            };
        }
        let footprint =
            cells.iter().fold(cells[0], |acc, c| Rect { min: acc.min.min(c.min), max: acc.max.max(c.max) });
        cells
            .iter()
            .zip(kinds)
            .map(|(rect, kind)| {
                let t = |on_boundary: bool| if on_boundary { EXTERIOR_WALL_M } else { INTERIOR_HALF_WALL_M };
                let interior = Rect {
                    min: Vec2::new(
                        rect.min.x + t((rect.min.x - footprint.min.x).abs() < 1e-3),
                        rect.min.y + t((rect.min.y - footprint.min.y).abs() < 1e-3),
                    ),
                    max: Vec2::new(
                        rect.max.x - t((rect.max.x - footprint.max.x).abs() < 1e-3),
                        rect.max.y - t((rect.max.y - footprint.max.y).abs() < 1e-3),
                    ),
                };
                let c = rect.centre();
                Room {
                    rect: *rect,
                    interior,
                    kind,
                    light_m: Vec3::new(c.x, c.y, height_m - 0.15),
                    light_power: self.range(4.0, 6.0),
                }
            })
            .collect()
    }

    /// Edge index of a room touching a wall line: 0 west, 1 east, 2 south, 3 north.
    fn edge_index(room: &Room, along_x: bool, line: f32) -> Option<usize> {
        let r = &room.rect;
        if along_x {
            if (r.min.y - line).abs() < 1e-3 {
                Some(2)
            } else if (r.max.y - line).abs() < 1e-3 {
                Some(3)
            } else {
                None
            }
        } else if (r.min.x - line).abs() < 1e-3 {
            Some(0)
        } else if (r.max.x - line).abs() < 1e-3 {
            Some(1)
        } else {
            None
        }
    }

    fn door(
        &mut self,
        door: &Door,
        rooms: &[Room],
        openings: &mut [[Vec<Opening>; 4]],
        blocks: &mut [Vec<Block>],
    ) {
        let (line, c) =
            if door.along_x { (door.centre.y, door.centre.x) } else { (door.centre.x, door.centre.y) };
        let half = 0.5 * door.width_m;
        for &r in &door.rooms {
            if let Some(e) = Self::edge_index(&rooms[r], door.along_x, line) {
                openings[r][e].push(Opening { lo: c - half, hi: c + half, bottom: 0.0, top: DOOR_HEIGHT_M });
            }
            // Keep the approach free on both sides.
            let zone = if door.along_x {
                Rect::new(Vec2::new(c - half - 0.3, line - 1.3), Vec2::new(c + half + 0.3, line + 1.3))
            } else {
                Rect::new(Vec2::new(line - 1.3, c - half - 0.3), Vec2::new(line + 1.3, c + half + 0.3))
            };
            blocks[r].push(Block { rect: zone, z0: 0.0, z1: 3.5 });
        }
        // The open leaf stands beside the hinge jamb, perpendicular to the wall, in one of the rooms.
        let into = door.rooms[self.rng.random_range(0..2)];
        let room = &rooms[into];
        let inward = if door.along_x {
            if room.rect.centre().y > line { 1.0 } else { -1.0 }
        } else if room.rect.centre().x > line {
            1.0
        } else {
            -1.0
        };
        let hinge_low = self.chance(0.5);
        let (u0, u1) =
            if hinge_low { (c - half - 0.05, c - half - 0.01) } else { (c + half + 0.01, c + half + 0.05) };
        let frame =
            Frame { along_axis: if door.along_x { 0 } else { 1 }, origin_along: 0.0, fixed: line, inward };
        let leaf =
            frame.world(Vec3::new(u0, INTERIOR_HALF_WALL_M, 0.0), Vec3::new(u1, door.width_m - 0.05, 2.0));
        let m = if self.chance(0.5) {
            self.plain(class::DOOR, [0.92, 0.92, 0.9], 0.7)
        } else {
            let albedo = self.tint([0.5, 0.33, 0.2], 0.05);
            self.material(Material::new(
                class::DOOR,
                albedo,
                Pattern::Planks { width_m: 0.3, length_m: 2.5 },
                0.4,
            ))
        };
        self.add(leaf, m);
        // A handle.
        let handle_u = if hinge_low { u1 } else { u0 };
        let handle = frame.world(
            Vec3::new(handle_u - 0.03, door.width_m - 0.15, 0.95),
            Vec3::new(handle_u + 0.03, door.width_m - 0.1, 1.05),
        );
        let metal = self.plain(class::DOOR, [0.6, 0.6, 0.62], 0.6);
        self.add(handle, metal);
    }

    fn windows(
        &mut self,
        _r: usize,
        room: &Room,
        footprint: &Rect,
        openings: &mut [Vec<Opening>; 4],
        blocks: &mut Vec<Block>,
    ) {
        let r = room.rect;
        let exterior = [
            (r.min.x - footprint.min.x).abs() < 1e-3,
            (r.max.x - footprint.max.x).abs() < 1e-3,
            (r.min.y - footprint.min.y).abs() < 1e-3,
            (r.max.y - footprint.max.y).abs() < 1e-3,
        ];
        let mut first = true;
        for e in 0..4 {
            if !exterior[e] {
                continue;
            }
            let (lo, hi) = if e < 2 {
                (room.interior.min.y, room.interior.max.y)
            } else {
                (room.interior.min.x, room.interior.max.x)
            };
            let len = hi - lo;
            let p = if room.kind == RoomKind::Bathroom { 0.4 } else { 0.75 };
            if len < 2.0 || !(first || self.chance(p)) {
                continue;
            }
            first = false;
            let width = self.range(0.9, (len - 1.0).min(2.2));
            let c = self.range(lo + 0.5 + 0.5 * width, hi - 0.5 - 0.5 * width);
            let sill = if room.kind == RoomKind::Bathroom { 1.2 } else { 0.85 };
            openings[e].push(Opening { lo: c - 0.5 * width, hi: c + 0.5 * width, bottom: sill, top: 2.15 });
            let face = faces_of(&room.interior)[e];
            let strip = face.frame(c - 0.5 * width).footprint(width, 0.3);
            blocks.push(Block { rect: strip, z0: sill - 0.05, z1: 3.5 });
        }
    }

    /// Floor, ceiling, lamp and the walls of one room (openings cut out, panes in windows).
    fn room_shell(&mut self, room: &Room, footprint: &Rect, openings: &[Vec<Opening>; 4], height_m: f32) {
        let r = room.rect;
        let floor = match room.kind {
            RoomKind::Bathroom | RoomKind::Kitchen => {
                let albedo = self.tint([0.75, 0.75, 0.72], 0.08);
                let size_m = self.range(0.2, 0.45);
                self.material(Material::new(
                    class::FLOOR,
                    albedo,
                    Pattern::Tiles { size_m, grout_m: 0.012 },
                    0.6,
                ))
            }
            RoomKind::Bedroom | RoomKind::Office if self.chance(0.5) => {
                let albedo = self.tint([0.4, 0.4, 0.42], 0.1);
                self.material(Material::new(
                    class::FLOOR,
                    albedo,
                    Pattern::Noise { scale_m: 0.15, amount: 0.12 },
                    0.2,
                ))
            }
            _ => self.wood(class::FLOOR),
        };
        self.add(Aabb::from_corners(r.min.extend(-0.05), r.max.extend(0.0)), floor);
        let ceiling = self.plain(class::CEILING, [0.92, 0.92, 0.9], 0.8);
        self.add(Aabb::from_corners(r.min.extend(height_m), r.max.extend(height_m + 0.05)), ceiling);
        let lamp = self.material(Material::new(class::CEILING, Vec3::ONE, Pattern::Lamp, 0.9));
        let c = r.centre();
        self.add(
            Aabb::from_corners(
                (c - Vec2::splat(0.25)).extend(height_m - 0.04),
                (c + Vec2::splat(0.25)).extend(height_m),
            ),
            lamp,
        );

        let wall = if room.kind == RoomKind::Bathroom {
            let albedo = self.tint([0.8, 0.85, 0.88], 0.05);
            self.material(Material::new(
                class::WALL,
                albedo,
                Pattern::Tiles { size_m: 0.3, grout_m: 0.012 },
                0.7,
            ))
        } else {
            self.paint()
        };
        let pane = self.material(Material::new(class::WINDOW, Vec3::ONE, Pattern::Sky, 0.05));
        let frame_m = self.plain(class::WINDOW, [0.9, 0.9, 0.9], 0.6);
        for e in 0..4 {
            let exterior = match e {
                0 => (r.min.x - footprint.min.x).abs() < 1e-3,
                1 => (r.max.x - footprint.max.x).abs() < 1e-3,
                2 => (r.min.y - footprint.min.y).abs() < 1e-3,
                _ => (r.max.y - footprint.max.y).abs() < 1e-3,
            };
            let t = if exterior { EXTERIOR_WALL_M } else { INTERIOR_HALF_WALL_M };
            let (along_axis, fixed, inward, lo, hi) = match e {
                0 => (1, r.min.x, 1.0, r.min.y, r.max.y),
                1 => (1, r.max.x, -1.0, r.min.y, r.max.y),
                2 => (0, r.min.y, 1.0, r.min.x, r.max.x),
                _ => (0, r.max.y, -1.0, r.min.x, r.max.x),
            };
            let frame = Frame { along_axis, origin_along: 0.0, fixed, inward };
            let mut ops = openings[e].clone();
            ops.sort_by(|a, b| a.lo.total_cmp(&b.lo));
            let mut cursor = lo;
            for op in &ops {
                if op.lo > cursor {
                    self.add(frame.world(Vec3::new(cursor, 0.0, 0.0), Vec3::new(op.lo, t, height_m)), wall);
                }
                if op.bottom > 0.0 {
                    self.add(frame.world(Vec3::new(op.lo, 0.0, 0.0), Vec3::new(op.hi, t, op.bottom)), wall);
                    // Window: a pane in the middle of the wall and a sill.
                    self.add(
                        frame.world(
                            Vec3::new(op.lo, 0.5 * t - 0.01, op.bottom),
                            Vec3::new(op.hi, 0.5 * t + 0.01, op.top),
                        ),
                        pane,
                    );
                    self.add(
                        frame.world(
                            Vec3::new(op.lo - 0.05, 0.0, op.bottom - 0.03),
                            Vec3::new(op.hi + 0.05, t + 0.04, op.bottom),
                        ),
                        frame_m,
                    );
                }
                self.add(frame.world(Vec3::new(op.lo, 0.0, op.top), Vec3::new(op.hi, t, height_m)), wall);
                cursor = cursor.max(op.hi);
            }
            if cursor < hi {
                self.add(frame.world(Vec3::new(cursor, 0.0, 0.0), Vec3::new(hi, t, height_m)), wall);
            }
            // Skirting board along the wall (wall class, darker): a horizontal edge for calibration.
            let skirting = self.plain(class::WALL, [0.35, 0.3, 0.25], 0.4);
            let mut cursor = lo;
            for op in ops.iter().filter(|o| o.bottom == 0.0) {
                if op.lo > cursor {
                    self.add(
                        frame.world(Vec3::new(cursor, t, 0.0), Vec3::new(op.lo, t + 0.015, 0.08)),
                        skirting,
                    );
                }
                cursor = cursor.max(op.hi);
            }
            if cursor < hi {
                self.add(frame.world(Vec3::new(cursor, t, 0.0), Vec3::new(hi, t + 0.015, 0.08)), skirting);
            }
        }
    }

    fn place(&mut self, room: &Room, item: &Item, blocks: &mut Vec<Block>, tries: usize) -> Option<Frame> {
        let faces = faces_of(&room.interior);
        for _ in 0..tries {
            let face = faces[self.rng.random_range(0..4)];
            if face.hi - face.lo < item.width + 0.1 {
                continue;
            }
            let u0 = if item.corner {
                if self.chance(0.5) { face.lo + 0.01 } else { face.hi - item.width - 0.01 }
            } else {
                self.range(face.lo + 0.05, face.hi - item.width - 0.05)
            };
            let frame = face.frame(u0);
            let rect = frame.footprint(item.width, item.depth);
            if !room.interior.expand(1e-3).contains_rect(&rect) {
                continue;
            }
            let shrunk = rect.expand(0.05);
            if blocks.iter().any(|b| b.rect.overlaps(&shrunk) && b.z0 < item.height && b.z1 > 0.0) {
                continue;
            }
            self.emit(&frame, item);
            blocks.push(Block { rect, z0: 0.0, z1: item.height });
            return Some(frame);
        }
        None
    }

    fn emit(&mut self, frame: &Frame, item: &Item) {
        for p in &item.parts {
            self.add(frame.world(p.lo, p.hi), p.material);
        }
    }

    fn furnish(&mut self, room: &Room, largest: bool, blocks: &mut Vec<Block>) {
        let size = room.interior.size();
        let centre = room.interior.centre();
        // A central table (with chairs) in large rooms; otherwise the centre stays free.
        let wants_table =
            matches!(room.kind, RoomKind::Meeting | RoomKind::Kitchen | RoomKind::Office | RoomKind::Living);
        let mut central = false;
        if wants_table && size.min_element() >= 4.0 && !largest
            || room.kind == RoomKind::Meeting && size.min_element() >= 3.4
        {
            let (tw, td) = if room.kind == RoomKind::Meeting {
                ((size.x - 2.4).clamp(1.2, 3.0), (size.y - 2.4).clamp(0.8, 1.4))
            } else {
                (self.range(1.0, 1.6), self.range(0.8, 1.0))
            };
            let item = self.table_with_chairs(tw, td);
            let rect = Rect::new(
                centre - 0.5 * Vec2::new(item.width, item.depth),
                centre + 0.5 * Vec2::new(item.width, item.depth),
            );
            if room.interior.expand(-0.9).contains_rect(&rect)
                && !blocks.iter().any(|b| b.rect.overlaps(&rect))
            {
                let frame = Frame { along_axis: 0, origin_along: rect.min.x, fixed: rect.min.y, inward: 1.0 };
                self.emit(&frame, &item);
                blocks.push(Block { rect, z0: 0.0, z1: item.height });
                central = true;
            }
        }
        if !central {
            blocks.push(Block {
                rect: Rect::new(centre - Vec2::splat(0.6), centre + Vec2::splat(0.6)),
                z0: 0.0,
                z1: 3.5,
            });
        }
        if largest && room.kind != RoomKind::Bathroom {
            let stairs = self.stairs();
            self.place(room, &stairs, blocks, 40);
        }
        let plan: Vec<(ItemBuilder<'r>, usize)> = match room.kind {
            RoomKind::Living => vec![
                (Self::sofa_set, 1),
                (Self::tv_stand, 1),
                (Self::shelving, 2),
                (Self::armchair, 1),
                (Self::plant, 2),
                (Self::cabinet, 1),
            ],
            RoomKind::Bedroom => {
                vec![
                    (Self::bed_set, 1),
                    (Self::wardrobe, 1),
                    (Self::desk_set, 1),
                    (Self::shelving, 1),
                    (Self::plant, 1),
                ]
            }
            RoomKind::Bathroom => {
                vec![(Self::toilet, 1), (Self::washbasin, 1), (Self::bath_or_shower, 1), (Self::cabinet, 1)]
            }
            RoomKind::Kitchen => {
                vec![
                    (Self::counter_run, 2),
                    (Self::fridge, 1),
                    (Self::shelving, 1),
                    (Self::plant, 1),
                    (Self::cabinet, 1),
                ]
            }
            RoomKind::Office => vec![
                (Self::desk_set, 6),
                (Self::shelving, 2),
                (Self::cabinet, 2),
                (Self::plant, 2),
                (Self::sofa_set, 1),
            ],
            RoomKind::Meeting => {
                vec![(Self::shelving, 1), (Self::cabinet, 1), (Self::plant, 1), (Self::tv_stand, 1)]
            }
        };
        for (build, count) in plan {
            let count = if count > 1 { self.rng.random_range(1..=count) } else { 1 };
            for _ in 0..count {
                let item = build(self);
                self.place(room, &item, blocks, 25);
            }
        }
    }

    fn decorate(&mut self, room: &Room, blocks: &mut Vec<Block>) {
        let faces = faces_of(&room.interior);
        let pictures = if room.kind == RoomKind::Bathroom { 0 } else { self.rng.random_range(1..=3) };
        for _ in 0..pictures {
            let w = self.range(0.4, 1.2);
            let h = self.range(0.3, 0.9);
            let zc = self.range(1.4, 1.75);
            let seed = self.rng.random::<u32>();
            let m = self.material(Material::new(class::PICTURE, Vec3::ONE, Pattern::Art { seed }, 0.45));
            self.hang(&faces, blocks, w, h, zc, 0.025, m);
        }
        let mirror_p = match room.kind {
            RoomKind::Bedroom => 0.6,
            RoomKind::Living => 0.3,
            _ => 0.0,
        };
        if self.chance(mirror_p) {
            let mut m = Material::new(class::MIRROR, Vec3::new(0.8, 0.85, 0.85), Pattern::Plain, 0.1);
            m.mirror = 0.85;
            let m = self.material(m);
            let (w, h) = (self.range(0.5, 0.8), self.range(1.2, 1.5));
            self.hang(&faces, blocks, w, h, 1.15, 0.02, m);
        }
    }

    /// A thin panel on a wall (picture, mirror), away from openings and taller furniture.
    fn hang(
        &mut self,
        faces: &[Face; 4],
        blocks: &mut Vec<Block>,
        w: f32,
        h: f32,
        zc: f32,
        thick: f32,
        material: u16,
    ) {
        for _ in 0..20 {
            let face = faces[self.rng.random_range(0..4)];
            if face.hi - face.lo < w + 0.4 {
                continue;
            }
            let u0 = self.range(face.lo + 0.2, face.hi - w - 0.2);
            let frame = face.frame(u0);
            let rect = frame.footprint(w, thick);
            let (z0, z1) = (zc - 0.5 * h, zc + 0.5 * h);
            if blocks.iter().any(|b| b.rect.overlaps(&rect.expand(0.05)) && b.z0 < z1 && b.z1 > z0) {
                continue;
            }
            self.add(frame.world(Vec3::new(0.0, 0.0, z0), Vec3::new(w, thick, z1)), material);
            blocks.push(Block { rect, z0, z1 });
            return;
        }
    }

    // --- items -------------------------------------------------------------------------------------------

    fn legs(parts: &mut Vec<Part>, w: f32, d: f32, u0: f32, v0: f32, h: f32, m: u16) {
        let s = 0.05;
        for (u, v) in [(u0, v0), (u0 + w - s, v0), (u0, v0 + d - s), (u0 + w - s, v0 + d - s)] {
            parts.push(part([u, v, 0.0], [u + s, v + s, h], m));
        }
    }

    fn table_parts(&mut self, parts: &mut Vec<Part>, u0: f32, v0: f32, w: f32, d: f32, h: f32) {
        let m = if self.chance(0.6) {
            self.wood(class::TABLE)
        } else {
            self.plain(class::TABLE, [0.85, 0.85, 0.85], 0.7)
        };
        parts.push(part([u0, v0, h - 0.04], [u0 + w, v0 + d, h], m));
        let legs = self.plain(class::TABLE, [0.2, 0.2, 0.2], 0.3);
        Self::legs(parts, w - 0.06, d - 0.06, u0 + 0.03, v0 + 0.03, h - 0.04, legs);
    }

    /// Objects standing on a surface rectangle at height `z`.
    fn clutter(
        &mut self,
        parts: &mut Vec<Part>,
        u0: f32,
        v0: f32,
        w: f32,
        d: f32,
        z: f32,
        max_h: f32,
        count: usize,
    ) {
        for _ in 0..count {
            let ow = self.range(0.06, (0.3f32).min(0.5 * w));
            let od = self.range(0.06, (0.25f32).min(0.8 * d));
            let oh = self.range(0.05, max_h);
            let u = self.range(u0, u0 + w - ow);
            let v = self.range(v0, v0 + d - od);
            let m = self.object_material();
            parts.push(part([u, v, z], [u + ow, v + od, z + oh], m));
        }
    }

    /// A chair at (u0, v0) of side 0.45 with its back on side `back` (0 low v, 1 high v, 2 low u, 3 high u).
    fn chair_parts(&mut self, parts: &mut Vec<Part>, u0: f32, v0: f32, back: u8, seat_m: u16, frame_m: u16) {
        let s = 0.45;
        parts.push(part([u0, v0, 0.42], [u0 + s, v0 + s, 0.47], seat_m));
        Self::legs(parts, s, s, u0, v0, 0.42, frame_m);
        let (lo, hi) = match back {
            0 => ([u0, v0, 0.47], [u0 + s, v0 + 0.05, 0.92]),
            1 => ([u0, v0 + s - 0.05, 0.47], [u0 + s, v0 + s, 0.92]),
            2 => ([u0, v0, 0.47], [u0 + 0.05, v0 + s, 0.92]),
            _ => ([u0 + s - 0.05, v0, 0.47], [u0 + s, v0 + s, 0.92]),
        };
        parts.push(part(lo, hi, seat_m));
    }

    fn table_with_chairs(&mut self, tw: f32, td: f32) -> Item {
        let mut parts = Vec::new();
        let margin = 0.6;
        self.table_parts(&mut parts, margin, margin, tw, td, 0.74);
        self.clutter(&mut parts, margin + 0.1, margin + 0.1, tw - 0.2, td - 0.2, 0.74, 0.25, 3);
        let seat = self.fabric(class::CHAIR);
        let frame = self.plain(class::CHAIR, [0.15, 0.15, 0.15], 0.3);
        let per_side = ((tw / 0.7).floor() as usize).max(1);
        for k in 0..per_side {
            let u = margin + (k as f32 + 0.5) * tw / per_side as f32 - 0.225;
            self.chair_parts(&mut parts, u, margin - 0.5, 0, seat, frame);
            self.chair_parts(&mut parts, u, margin + td + 0.05, 1, seat, frame);
        }
        let v = margin + 0.5 * td - 0.225;
        self.chair_parts(&mut parts, margin - 0.5, v, 2, seat, frame);
        self.chair_parts(&mut parts, margin + tw + 0.05, v, 3, seat, frame);
        Item::new(tw + 2.0 * margin, td + 2.0 * margin, parts)
    }

    fn sofa_parts(&mut self, parts: &mut Vec<Part>, u0: f32, w: f32, class_id: u8) {
        let m = self.fabric(class_id);
        let d = 0.9;
        parts.push(part([u0, 0.0, 0.0], [u0 + w, d, 0.42], m));
        parts.push(part([u0, 0.0, 0.42], [u0 + w, 0.22, 0.85], m));
        parts.push(part([u0, 0.0, 0.42], [u0 + 0.2, d, 0.62], m));
        parts.push(part([u0 + w - 0.2, 0.0, 0.42], [u0 + w, d, 0.62], m));
    }

    fn sofa_set(&mut self) -> Item {
        let w = self.range(1.7, 2.4);
        let mut parts = Vec::new();
        self.sofa_parts(&mut parts, 0.0, w, class::SOFA);
        let tw = (w - 0.6).max(0.8);
        self.table_parts(&mut parts, 0.3, 1.25, tw, 0.5, 0.42);
        self.clutter(&mut parts, 0.4, 1.3, tw - 0.2, 0.4, 0.42, 0.2, 2);
        Item::new(w, 1.75, parts)
    }

    fn armchair(&mut self) -> Item {
        let mut parts = Vec::new();
        let seat = self.fabric(class::CHAIR);
        parts.push(part([0.0, 0.0, 0.0], [0.8, 0.8, 0.4], seat));
        parts.push(part([0.0, 0.0, 0.4], [0.8, 0.18, 0.9], seat));
        parts.push(part([0.0, 0.0, 0.4], [0.15, 0.8, 0.6], seat));
        parts.push(part([0.65, 0.0, 0.4], [0.8, 0.8, 0.6], seat));
        Item::new(0.8, 0.8, parts)
    }

    fn tv_stand(&mut self) -> Item {
        let w = self.range(1.2, 1.8);
        let mut parts = Vec::new();
        let m = self.wood(class::FURNITURE);
        parts.push(part([0.0, 0.0, 0.0], [w, 0.45, 0.5], m));
        let tv = self.plain(class::OBJECTS, [0.03, 0.03, 0.04], 0.1);
        parts.push(part([0.1, 0.1, 0.5], [w - 0.1, 0.16, 0.5 + 0.56 * (w - 0.2)], tv));
        Item::new(w, 0.45, parts)
    }

    fn shelving(&mut self) -> Item {
        let w = self.range(0.8, 1.4);
        let h = self.range(1.6, 2.1);
        let d = 0.35;
        let mut parts = Vec::new();
        let m = if self.chance(0.5) {
            self.wood(class::SHELVING)
        } else {
            self.plain(class::SHELVING, [0.9, 0.9, 0.88], 0.7)
        };
        parts.push(part([0.0, 0.0, 0.0], [0.02, d, h], m));
        parts.push(part([w - 0.02, 0.0, 0.0], [w, d, h], m));
        parts.push(part([0.0, 0.0, 0.0], [w, 0.02, h], m));
        let shelves = (h / 0.4).floor() as usize;
        for k in 0..=shelves {
            let z = (k as f32 * 0.4).min(h - 0.02);
            parts.push(part([0.02, 0.02, z], [w - 0.02, d, z + 0.02], m));
            if k < shelves {
                let n = self.rng.random_range(1..=4);
                self.clutter(&mut parts, 0.04, 0.04, w - 0.08, d - 0.06, z + 0.02, 0.3, n);
            }
        }
        Item::new(w, d, parts)
    }

    fn cabinet(&mut self) -> Item {
        let w = self.range(0.6, 1.2);
        let h = self.range(0.7, 1.1);
        let mut parts = Vec::new();
        let m = if self.chance(0.5) {
            self.wood(class::FURNITURE)
        } else {
            self.plain(class::FURNITURE, [0.7, 0.7, 0.72], 0.6)
        };
        parts.push(part([0.0, 0.0, 0.0], [w, 0.45, h], m));
        let handle = self.plain(class::FURNITURE, [0.3, 0.3, 0.3], 0.5);
        parts.push(part([0.5 * w - 0.1, 0.45, h - 0.15], [0.5 * w + 0.1, 0.47, h - 0.12], handle));
        let n = self.rng.random_range(0..=3);
        self.clutter(&mut parts, 0.05, 0.05, w - 0.1, 0.35, h, 0.35, n);
        Item::new(w, 0.47, parts)
    }

    fn wardrobe(&mut self) -> Item {
        let w = self.range(1.0, 1.8);
        let mut parts = Vec::new();
        let m = self.wood(class::FURNITURE);
        parts.push(part([0.0, 0.0, 0.0], [w, 0.6, 2.05], m));
        let handle = self.plain(class::FURNITURE, [0.25, 0.25, 0.25], 0.5);
        parts.push(part([0.5 * w - 0.06, 0.6, 0.9], [0.5 * w - 0.03, 0.62, 1.3], handle));
        parts.push(part([0.5 * w + 0.03, 0.6, 0.9], [0.5 * w + 0.06, 0.62, 1.3], handle));
        Item::new(w, 0.62, parts)
    }

    fn bed_set(&mut self) -> Item {
        let bw = if self.chance(0.5) { 1.6 } else { 1.0 };
        let n = 0.45;
        let mut parts = Vec::new();
        let frame = self.wood(class::BED);
        let sheets = self.fabric(class::BED);
        let l = 2.05;
        parts.push(part([n, 0.0, 0.0], [n + bw, l, 0.3], frame));
        parts.push(part([n + 0.03, 0.06, 0.3], [n + bw - 0.03, l - 0.03, 0.52], sheets));
        parts.push(part([n, 0.0, 0.0], [n + bw, 0.06, 1.0], frame));
        let pillow = self.plain(class::BED, [0.92, 0.92, 0.9], 0.6);
        parts.push(part([n + 0.1, 0.1, 0.52], [n + 0.5 * bw - 0.05, 0.5, 0.64], pillow));
        let stand = self.wood(class::FURNITURE);
        for u in [0.0, n + bw] {
            parts.push(part([u, 0.0, 0.0], [u + n, 0.4, 0.55], stand));
            let lamp = self.object_material();
            parts.push(part([u + 0.15, 0.1, 0.55], [u + 0.3, 0.25, 0.9], lamp));
        }
        Item::new(bw + 2.0 * n, l, parts)
    }

    fn desk_set(&mut self) -> Item {
        let w = self.range(1.1, 1.6);
        let mut parts = Vec::new();
        self.table_parts(&mut parts, 0.0, 0.0, w, 0.7, 0.74);
        let screen = self.plain(class::OBJECTS, [0.05, 0.05, 0.06], 0.15);
        parts.push(part([0.5 * w - 0.3, 0.1, 0.74], [0.5 * w + 0.3, 0.15, 1.12], screen));
        self.clutter(&mut parts, 0.05, 0.3, w - 0.1, 0.35, 0.74, 0.15, 2);
        let seat = self.fabric(class::CHAIR);
        let frame = self.plain(class::CHAIR, [0.1, 0.1, 0.1], 0.3);
        self.chair_parts(&mut parts, 0.5 * w - 0.225, 0.75, 1, seat, frame);
        Item::new(w, 1.2, parts)
    }

    fn plant(&mut self) -> Item {
        let mut parts = Vec::new();
        let pot = self.plain(class::OBJECTS, [0.6, 0.35, 0.25], 0.3);
        parts.push(part([0.07, 0.07, 0.0], [0.43, 0.43, 0.35], pot));
        let leaves = {
            let albedo = self.tint([0.15, 0.4, 0.12], 0.05);
            self.material(Material::new(
                class::OBJECTS,
                albedo,
                Pattern::Noise { scale_m: 0.08, amount: 0.3 },
                0.3,
            ))
        };
        let h = self.range(0.8, 1.4);
        parts.push(part([0.0, 0.0, 0.35], [0.5, 0.5, h], leaves));
        Item::new(0.5, 0.5, parts)
    }

    fn toilet(&mut self) -> Item {
        let m = self.ceramic(class::TOILET);
        let parts =
            vec![part([0.05, 0.15, 0.0], [0.45, 0.7, 0.4], m), part([0.0, 0.0, 0.0], [0.5, 0.2, 0.8], m)];
        Item::new(0.5, 0.7, parts)
    }

    fn washbasin(&mut self) -> Item {
        let m = self.ceramic(class::SINK);
        let mut parts = Vec::new();
        let mut mirror = Material::new(class::MIRROR, Vec3::new(0.8, 0.85, 0.85), Pattern::Plain, 0.1);
        mirror.mirror = 0.85;
        let mirror = self.material(mirror);
        let w = if self.chance(0.5) {
            let w = self.range(0.9, 1.4);
            let c = self.plain(class::COUNTER, [0.3, 0.3, 0.32], 0.4);
            parts.push(part([0.0, 0.0, 0.0], [w, 0.5, 0.85], c));
            parts.push(part([0.5 * w - 0.3, 0.05, 0.85], [0.5 * w + 0.3, 0.45, 0.9], m));
            w
        } else {
            parts.push(part([0.2, 0.05, 0.0], [0.35, 0.2, 0.8], m));
            parts.push(part([0.0, 0.0, 0.8], [0.55, 0.45, 0.9], m));
            0.55
        };
        let tap = self.plain(class::SINK, [0.7, 0.7, 0.72], 0.7);
        parts.push(part([0.5 * w - 0.03, 0.02, 0.9], [0.5 * w + 0.03, 0.12, 1.0], tap));
        parts.push(part([0.0, 0.0, 1.15], [w, 0.02, 1.85], mirror));
        Item::new(w, 0.5, parts)
    }

    fn bath_or_shower(&mut self) -> Item {
        let mut item = if self.chance(0.5) {
            let m = self.ceramic(class::BATHTUB);
            let (l, d, h, t) = (1.7, 0.75, 0.55, 0.07);
            let parts = vec![
                part([0.0, 0.0, 0.0], [l, d, 0.1], m),
                part([0.0, 0.0, 0.0], [l, t, h], m),
                part([0.0, d - t, 0.0], [l, d, h], m),
                part([0.0, 0.0, 0.0], [t, d, h], m),
                part([l - t, 0.0, 0.0], [l, d, h], m),
            ];
            Item::new(l, d, parts)
        } else {
            let s = 0.9;
            let tray = self.ceramic(class::SHOWER);
            let glass =
                self.material(Material::new(class::SHOWER, Vec3::new(0.6, 0.7, 0.72), Pattern::Plain, 0.15));
            let chrome = self.plain(class::SHOWER, [0.75, 0.75, 0.78], 0.7);
            let parts = vec![
                part([0.0, 0.0, 0.0], [s, s, 0.06], tray),
                part([0.0, s - 0.02, 0.06], [s - 0.35, s, 2.0], glass),
                part([s - 0.02, 0.0, 0.06], [s, s, 2.0], glass),
                part([0.4, 0.0, 1.0], [0.45, 0.05, 1.95], chrome),
            ];
            Item::new(s, s, parts)
        };
        item.corner = true;
        item
    }

    fn counter_run(&mut self) -> Item {
        let w = self.range(1.4, 3.0);
        let mut parts = Vec::new();
        let body = self.plain(class::COUNTER, [0.85, 0.85, 0.82], 0.7);
        let top = {
            let albedo = self.tint([0.3, 0.3, 0.3], 0.05);
            self.material(Material::new(
                class::COUNTER,
                albedo,
                Pattern::Noise { scale_m: 0.06, amount: 0.15 },
                0.4,
            ))
        };
        parts.push(part([0.0, 0.0, 0.0], [w, 0.6, 0.88], body));
        parts.push(part([0.0, 0.0, 0.88], [w, 0.62, 0.92], top));
        let sink = self.plain(class::SINK, [0.7, 0.7, 0.72], 0.7);
        let s = self.range(0.1, w - 0.7);
        parts.push(part([s, 0.08, 0.92], [s + 0.6, 0.5, 0.935], sink));
        parts.push(part([s + 0.27, 0.02, 0.92], [s + 0.33, 0.08, 1.2], sink));
        let n = self.rng.random_range(1..=3);
        self.clutter(&mut parts, s + 0.7, 0.1, (w - s - 0.8).max(0.2), 0.4, 0.92, 0.3, n);
        let upper = self.wood(class::FURNITURE);
        parts.push(part([0.0, 0.0, 1.45], [w, 0.35, 2.15], upper));
        Item::new(w, 0.62, parts)
    }

    fn fridge(&mut self) -> Item {
        let m = self.plain(class::FURNITURE, [0.85, 0.85, 0.85], 0.7);
        let handle = self.plain(class::FURNITURE, [0.4, 0.4, 0.4], 0.5);
        let parts = vec![
            part([0.0, 0.0, 0.0], [0.7, 0.68, 1.85], m),
            part([0.6, 0.68, 0.9], [0.63, 0.7, 1.6], handle),
        ];
        Item::new(0.7, 0.7, parts)
    }

    fn stairs(&mut self) -> Item {
        let m = self.wood(class::STAIRS);
        let (run, rise, width, steps) = (0.28, 0.18, 1.0, 8);
        let mut parts = Vec::new();
        for k in 0..steps {
            let u = k as f32 * run;
            parts.push(part([u, 0.0, 0.0], [u + run, width, (k + 1) as f32 * rise], m));
        }
        let landing = steps as f32 * run;
        parts.push(part([landing, 0.0, 0.0], [landing + 1.0, width, steps as f32 * rise], m));
        let mut item = Item::new(landing + 1.0, width, parts);
        item.corner = true;
        item
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::classes::class_name;
    use rand::SeedableRng as _;

    #[test]
    fn class_constants_match_the_table() {
        let expected = [
            (class::WALL, "wall"),
            (class::FLOOR, "floor"),
            (class::CHAIR, "chair"),
            (class::DOOR, "door"),
            (class::TABLE, "table"),
            (class::PICTURE, "picture"),
            (class::FURNITURE, "furniture"),
            (class::OBJECTS, "objects"),
            (class::WINDOW, "window"),
            (class::SOFA, "sofa"),
            (class::BED, "bed"),
            (class::SINK, "sink"),
            (class::STAIRS, "stairs"),
            (class::CEILING, "ceiling"),
            (class::TOILET, "toilet"),
            (class::MIRROR, "mirror"),
            (class::SHOWER, "shower"),
            (class::BATHTUB, "bathtub"),
            (class::COUNTER, "counter"),
            (class::SHELVING, "shelving"),
        ];
        for (id, name) in expected {
            assert_eq!(class_name(id), Some(name));
        }
    }

    fn scene(seed: u64) -> Scene {
        Scene::generate(&mut ChaCha8Rng::seed_from_u64(seed))
    }

    #[test]
    fn scenes_are_deterministic_and_differ_by_seed() {
        let a = scene(3);
        let b = scene(3);
        let c = scene(4);
        assert_eq!(a.boxes, b.boxes);
        assert_eq!(a.materials, b.materials);
        assert_ne!(a.boxes, c.boxes);
    }

    #[test]
    fn scenes_have_rooms_doors_and_many_classes() {
        for seed in 0..12 {
            let s = scene(seed);
            assert!(s.rooms.len() >= 3, "seed {seed}: {} rooms", s.rooms.len());
            assert_eq!(s.doors.len(), s.rooms.len() - 1, "a door per split joins every room");
            let classes = s.classes();
            for must in [class::WALL, class::FLOOR, class::CEILING, class::DOOR, class::WINDOW, class::TOILET]
            {
                assert!(classes.contains(&must), "seed {seed} lacks class {must}: {classes:?}");
            }
            assert!(classes.len() >= 14, "seed {seed}: only {classes:?}");
            // The rooms tile the footprint.
            let area: f32 = s.rooms.iter().map(|r| r.rect.area()).sum();
            assert!((area - s.footprint().area()).abs() < 1e-2);
        }
    }

    #[test]
    fn every_seed_family_covers_all_classes() {
        let mut seen = [false; 21];
        for seed in 0..20 {
            for c in scene(seed).classes() {
                seen[c as usize] = true;
            }
        }
        assert!(seen[1..].iter().all(|&s| s), "{seen:?}");
    }

    #[test]
    fn rooms_are_closed_except_at_doors() {
        // A horizontal ray from a room centre at knee height never escapes the building.
        let s = scene(5);
        for room in &s.rooms {
            let c = room.interior.centre().extend(0.3);
            for k in 0..64 {
                let a = k as f32 / 64.0 * std::f32::consts::TAU;
                let ray = Ray::new(c, Vec3::new(a.cos(), a.sin(), 0.0));
                assert!(s.cast(&ray, 1e-3, 100.0).is_some());
            }
        }
    }
}
