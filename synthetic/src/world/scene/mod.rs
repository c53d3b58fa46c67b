//! Procedural indoor scenes from a seed: the `Scene` (boxes with materials, rooms, doors) and its queries
//! (ray casts, heights, albedo). Generation lives in `generate`; nothing here knows about sensors.

mod generate;
mod plan;

use glam::{Vec2, Vec3};
use rand_chacha::ChaCha8Rng;

use super::raycast::{Aabb, Bvh, Hit, Ray};
use super::texture::Material;

pub use plan::{BuildingKind, Door, Rect, Room, RoomKind};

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
        generate::generate(rng)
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

    /// Index of the material of the surface at a hit (into `materials`).
    pub fn material_index(&self, hit: &SurfaceHit<'_>) -> u16 {
        self.boxes.get(hit.hit.box_index as usize).map_or(0, |b| b.material)
    }

    /// The hit point on its face's plane, metres (the coordinates textures are evaluated in).
    pub fn face_plane(&self, hit: &SurfaceHit<'_>) -> Vec2 {
        let (a, b) = face_axes(hit.hit.normal);
        Vec2::new(hit.hit.point[a], hit.hit.point[b])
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

#[cfg(test)]
mod tests {
    use super::*;
    use humanoidpano::classes::class_name;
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
