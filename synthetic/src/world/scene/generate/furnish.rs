//! Furnishing: which items each room kind gets, placing them along walls clear of doors and windows, and
//! the pictures and mirrors hung on free wall. Items' shapes are built in `items`.

use glam::{Vec2, Vec3};
use rand::Rng as _;

use super::{Block, Face, Frame, Generator, Item, ItemBuilder, faces_of};
use crate::world::scene::{Rect, Room, RoomKind, class};
use crate::world::texture::{Material, Pattern};

impl<'r> Generator<'r> {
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

    pub(super) fn furnish(&mut self, room: &Room, largest: bool, blocks: &mut Vec<Block>) {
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

    pub(super) fn decorate(&mut self, room: &Room, blocks: &mut Vec<Block>) {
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
}
