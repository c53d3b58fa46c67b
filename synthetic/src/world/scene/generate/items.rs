//! Furniture items in their local frame (u along the wall, v away from it, z up): tables, chairs, sofas,
//! beds, shelving, bathroom and kitchen fittings, stairs. Each draws its own sizes and materials; no placing.

use glam::Vec3;
use rand::Rng as _;

use super::{Generator, Item, Part, part};
use crate::world::scene::class;
use crate::world::texture::{Material, Pattern};

impl Generator<'_> {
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

    pub(super) fn table_with_chairs(&mut self, tw: f32, td: f32) -> Item {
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

    pub(super) fn sofa_set(&mut self) -> Item {
        let w = self.range(1.7, 2.4);
        let mut parts = Vec::new();
        self.sofa_parts(&mut parts, 0.0, w, class::SOFA);
        let tw = (w - 0.6).max(0.8);
        self.table_parts(&mut parts, 0.3, 1.25, tw, 0.5, 0.42);
        self.clutter(&mut parts, 0.4, 1.3, tw - 0.2, 0.4, 0.42, 0.2, 2);
        Item::new(w, 1.75, parts)
    }

    pub(super) fn armchair(&mut self) -> Item {
        let mut parts = Vec::new();
        let seat = self.fabric(class::CHAIR);
        parts.push(part([0.0, 0.0, 0.0], [0.8, 0.8, 0.4], seat));
        parts.push(part([0.0, 0.0, 0.4], [0.8, 0.18, 0.9], seat));
        parts.push(part([0.0, 0.0, 0.4], [0.15, 0.8, 0.6], seat));
        parts.push(part([0.65, 0.0, 0.4], [0.8, 0.8, 0.6], seat));
        Item::new(0.8, 0.8, parts)
    }

    pub(super) fn tv_stand(&mut self) -> Item {
        let w = self.range(1.2, 1.8);
        let mut parts = Vec::new();
        let m = self.wood(class::FURNITURE);
        parts.push(part([0.0, 0.0, 0.0], [w, 0.45, 0.5], m));
        let tv = self.plain(class::OBJECTS, [0.03, 0.03, 0.04], 0.1);
        parts.push(part([0.1, 0.1, 0.5], [w - 0.1, 0.16, 0.5 + 0.56 * (w - 0.2)], tv));
        Item::new(w, 0.45, parts)
    }

    pub(super) fn shelving(&mut self) -> Item {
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

    pub(super) fn cabinet(&mut self) -> Item {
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

    pub(super) fn wardrobe(&mut self) -> Item {
        let w = self.range(1.0, 1.8);
        let mut parts = Vec::new();
        let m = self.wood(class::FURNITURE);
        parts.push(part([0.0, 0.0, 0.0], [w, 0.6, 2.05], m));
        let handle = self.plain(class::FURNITURE, [0.25, 0.25, 0.25], 0.5);
        parts.push(part([0.5 * w - 0.06, 0.6, 0.9], [0.5 * w - 0.03, 0.62, 1.3], handle));
        parts.push(part([0.5 * w + 0.03, 0.6, 0.9], [0.5 * w + 0.06, 0.62, 1.3], handle));
        Item::new(w, 0.62, parts)
    }

    pub(super) fn bed_set(&mut self) -> Item {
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

    pub(super) fn desk_set(&mut self) -> Item {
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

    pub(super) fn plant(&mut self) -> Item {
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

    pub(super) fn toilet(&mut self) -> Item {
        let m = self.ceramic(class::TOILET);
        let parts =
            vec![part([0.05, 0.15, 0.0], [0.45, 0.7, 0.4], m), part([0.0, 0.0, 0.0], [0.5, 0.2, 0.8], m)];
        Item::new(0.5, 0.7, parts)
    }

    pub(super) fn washbasin(&mut self) -> Item {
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

    pub(super) fn bath_or_shower(&mut self) -> Item {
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

    pub(super) fn counter_run(&mut self) -> Item {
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

    pub(super) fn fridge(&mut self) -> Item {
        let m = self.plain(class::FURNITURE, [0.85, 0.85, 0.85], 0.7);
        let handle = self.plain(class::FURNITURE, [0.4, 0.4, 0.4], 0.5);
        let parts = vec![
            part([0.0, 0.0, 0.0], [0.7, 0.68, 1.85], m),
            part([0.6, 0.68, 0.9], [0.63, 0.7, 1.6], handle),
        ];
        Item::new(0.7, 0.7, parts)
    }

    pub(super) fn stairs(&mut self) -> Item {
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
