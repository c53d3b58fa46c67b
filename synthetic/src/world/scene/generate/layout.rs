//! The building shell: a binary space partition of the footprint into rooms, doors, windows, and each
//! room's floor, ceiling, lamp and walls with their openings cut out. No furniture.

use glam::{Vec2, Vec3};
use rand::Rng as _;

use super::{
    Block, DOOR_HEIGHT_M, DOOR_WIDTH_M, EXTERIOR_WALL_M, Frame, Generator, INTERIOR_HALF_WALL_M,
    MIN_ROOM_SIDE_M, Opening, faces_of,
};
use crate::world::raycast::Aabb;
use crate::world::scene::{BuildingKind, Door, Rect, Room, RoomKind, class};
use crate::world::texture::{Material, Pattern};

impl Generator<'_> {
    /// Binary space partition of a rectangular footprint into rooms, one door per split.
    pub(super) fn floor_plan(&mut self, kind: BuildingKind) -> (Vec<Rect>, Vec<Door>) {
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

    pub(super) fn assign_rooms(&mut self, kind: BuildingKind, cells: &[Rect], height_m: f32) -> Vec<Room> {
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

    pub(super) fn door(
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

    pub(super) fn windows(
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
    pub(super) fn room_shell(
        &mut self,
        room: &Room,
        footprint: &Rect,
        openings: &[Vec<Opening>; 4],
        height_m: f32,
    ) {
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
}
