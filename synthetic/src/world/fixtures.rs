//! Hand-made scenes for unit tests: a closed 4 x 4 x 3 m box room centred on the origin.
//! Test-only; generated scenes come from `scene::Scene::generate`.

use glam::{Vec2, Vec3};

use super::raycast::Aabb;
use super::scene::{BuildingKind, Rect, Room, RoomKind, Scene, SceneBox};
use super::texture::Material;

/// A box of the scene from its two corners.
pub(crate) fn scene_box(lo: [f32; 3], hi: [f32; 3], material: u16) -> SceneBox {
    SceneBox { aabb: Aabb::from_corners(lo.into(), hi.into()), material }
}

/// The room with walls 2.0 ..= 2.1 m from the centre, the floor at z = 0, the ceiling at 3 m; `walls` are
/// the materials of the +x, -x, +y and -y walls, `extra` boxes stand inside.
pub(crate) fn box_room(
    materials: Vec<Material>,
    floor: u16,
    ceiling: u16,
    walls: [u16; 4],
    extra: Vec<SceneBox>,
) -> Scene {
    let mut boxes = vec![
        scene_box([-2.1, -2.1, -0.1], [2.1, 2.1, 0.0], floor),
        scene_box([-2.1, -2.1, 3.0], [2.1, 2.1, 3.1], ceiling),
        scene_box([2.0, -2.1, 0.0], [2.1, 2.1, 3.0], walls[0]),
        scene_box([-2.1, -2.1, 0.0], [-2.0, 2.1, 3.0], walls[1]),
        scene_box([-2.1, 2.0, 0.0], [2.1, 2.1, 3.0], walls[2]),
        scene_box([-2.1, -2.1, 0.0], [2.1, -2.0, 3.0], walls[3]),
    ];
    boxes.extend(extra);
    let rect = Rect::new(Vec2::splat(-2.1), Vec2::splat(2.1));
    let room = Room {
        rect,
        interior: rect,
        kind: RoomKind::Living,
        light_m: Vec3::new(0.0, 0.0, 2.8),
        light_power: 5.0,
    };
    Scene::from_parts(BuildingKind::Apartment, 3.0, vec![room], vec![], materials, boxes)
}
