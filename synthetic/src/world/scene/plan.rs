//! The floor plan of a scene: rectangles in the floor plane, building and room kinds, rooms and doors.
//! Plain data with geometric helpers; no randomness, no boxes.

use glam::{Vec2, Vec3};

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
