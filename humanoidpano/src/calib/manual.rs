//! Manual editing of `pano_from_lidar`: 6-DoF nudges in degrees and metres (fine / coarse steps), direct
//! entry, undo / redo and reset. Pure state; the plugin maps keys and widgets onto it.

use glam::DVec3;
use serde::{Deserialize, Serialize};

use super::perturb;
use crate::Isometry3;

/// One degree of freedom. Rotations turn about the `pano` axes through the camera centre (yaw about z
/// moves the overlay sideways, pitch about y up and down, roll about x tilts it); translations move the
/// LiDAR along the `pano` axes.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub enum Axis {
    Yaw,
    Pitch,
    Roll,
    X,
    Y,
    Z,
}

impl Axis {
    pub const ALL: [Axis; 6] = [Axis::Yaw, Axis::Pitch, Axis::Roll, Axis::X, Axis::Y, Axis::Z];

    pub fn is_rotation(self) -> bool {
        matches!(self, Axis::Yaw | Axis::Pitch | Axis::Roll)
    }

    pub fn label(self) -> &'static str {
        match self {
            Axis::Yaw => "yaw",
            Axis::Pitch => "pitch",
            Axis::Roll => "roll",
            Axis::X => "x",
            Axis::Y => "y",
            Axis::Z => "z",
        }
    }
}

/// Step sizes of one nudge.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct StepSizes {
    pub fine_deg: f64,
    pub coarse_deg: f64,
    pub fine_m: f64,
    pub coarse_m: f64,
}

impl Default for StepSizes {
    fn default() -> Self {
        Self { fine_deg: 0.05, coarse_deg: 1.0, fine_m: 0.002, coarse_m: 0.02 }
    }
}

/// The edit state with its history.
#[derive(Clone, Debug, PartialEq)]
pub struct ManualEditor {
    initial: Isometry3,
    current: Isometry3,
    undo: Vec<Isometry3>,
    redo: Vec<Isometry3>,
}

/// Longest undo history kept.
pub const MAX_HISTORY: usize = 500;

impl ManualEditor {
    pub fn new(initial: Isometry3) -> Self {
        Self { initial, current: initial, undo: Vec::new(), redo: Vec::new() }
    }

    pub fn current(&self) -> Isometry3 {
        self.current
    }

    pub fn initial(&self) -> Isometry3 {
        self.initial
    }

    /// Replaces the current value (one undo step). A non-finite value is ignored.
    pub fn set(&mut self, pano_from_lidar: Isometry3) {
        let finite = pano_from_lidar.translation.is_finite() && pano_from_lidar.rotation.is_finite();
        if !finite || pano_from_lidar == self.current {
            return;
        }
        self.undo.push(self.current);
        if self.undo.len() > MAX_HISTORY {
            self.undo.remove(0);
        }
        self.redo.clear();
        self.current = pano_from_lidar;
    }

    /// Moves one axis by `steps` steps (negative: the other way) of the fine or coarse size.
    pub fn nudge(&mut self, axis: Axis, steps: f64, coarse: bool, sizes: &StepSizes) {
        let size = match (axis.is_rotation(), coarse) {
            (true, false) => sizes.fine_deg.to_radians(),
            (true, true) => sizes.coarse_deg.to_radians(),
            (false, false) => sizes.fine_m,
            (false, true) => sizes.coarse_m,
        };
        let amount = steps * size;
        let mut delta = [0.0; 6];
        match axis {
            Axis::Roll => delta[0] = amount,
            Axis::Pitch => delta[1] = amount,
            Axis::Yaw => delta[2] = amount,
            Axis::X => delta[3] = amount,
            Axis::Y => delta[4] = amount,
            Axis::Z => delta[5] = amount,
        }
        self.set(perturb(&self.current, &delta));
    }

    /// The current value as [yaw, pitch, roll] degrees (ZYX Euler) and [x, y, z] metres.
    pub fn values(&self) -> ([f64; 3], [f64; 3]) {
        let (yaw, pitch, roll) = self.current.yaw_pitch_roll();
        let t = self.current.translation;
        ([yaw.to_degrees(), pitch.to_degrees(), roll.to_degrees()], [t.x, t.y, t.z])
    }

    /// Sets the value from [yaw, pitch, roll] degrees and [x, y, z] metres (direct entry).
    pub fn set_values(&mut self, ypr_deg: [f64; 3], xyz_m: [f64; 3]) {
        let [yaw, pitch, roll] = ypr_deg.map(f64::to_radians);
        self.set(Isometry3::from_yaw_pitch_roll(yaw, pitch, roll, DVec3::from_array(xyz_m)));
    }

    pub fn can_undo(&self) -> bool {
        !self.undo.is_empty()
    }

    pub fn can_redo(&self) -> bool {
        !self.redo.is_empty()
    }

    pub fn undo(&mut self) -> bool {
        match self.undo.pop() {
            Some(previous) => {
                self.redo.push(self.current);
                self.current = previous;
                true
            }
            None => false,
        }
    }

    pub fn redo(&mut self) -> bool {
        match self.redo.pop() {
            Some(next) => {
                self.undo.push(self.current);
                self.current = next;
                true
            }
            None => false,
        }
    }

    /// Back to the initial value (undoable).
    pub fn reset(&mut self) {
        self.set(self.initial);
    }

    /// Makes `pano_from_lidar` the new initial value and clears the history (a different recording).
    pub fn rebase(&mut self, pano_from_lidar: Isometry3) {
        *self = Self::new(pano_from_lidar);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::Equirect;

    #[test]
    fn nudges_undo_redo_and_reset() {
        let start = Isometry3::from_translation(DVec3::new(0.0, 0.0, -0.1));
        let mut e = ManualEditor::new(start);
        let sizes = StepSizes::default();
        e.nudge(Axis::Yaw, 2.0, true, &sizes);
        let (ypr, _) = e.values();
        assert!((ypr[0] - 2.0).abs() < 1e-9, "{ypr:?}");
        e.nudge(Axis::Z, -1.0, false, &sizes);
        assert!((e.values().1[2] + 0.102).abs() < 1e-12);
        assert!(e.undo());
        assert!((e.values().1[2] + 0.1).abs() < 1e-12);
        assert!(e.redo());
        assert!(!e.redo());
        e.reset();
        assert_eq!(e.current(), start);
        assert!(e.undo() && e.current() != start);
        e.set_values([10.0, -3.0, 1.0], [0.1, 0.2, 0.3]);
        let (ypr, xyz) = e.values();
        assert!((ypr[0] - 10.0).abs() < 1e-9 && (ypr[1] + 3.0).abs() < 1e-9 && (ypr[2] - 1.0).abs() < 1e-9);
        assert_eq!(xyz, [0.1, 0.2, 0.3]);
        assert!(!e.can_redo());
        e.set(Isometry3::from_translation(DVec3::NAN));
        assert_eq!(e.values().1, [0.1, 0.2, 0.3]);
    }

    #[test]
    fn a_yaw_nudge_moves_the_overlay_sideways_by_the_step() {
        let mut e = ManualEditor::new(Isometry3::IDENTITY);
        let eq = Equirect::new(3600, 1800);
        let p = DVec3::new(3.0, 0.0, 0.0);
        let (u0, v0) = eq.direction_to_pixel(e.current() * p);
        e.nudge(Axis::Yaw, 1.0, true, &StepSizes::default());
        let (u1, v1) = eq.direction_to_pixel(e.current() * p);
        // +1 deg of yaw turns the point left: 10 px left at 10 px / deg.
        assert!((u1 - (u0 - 10.0)).abs() < 1e-6 && (v1 - v0).abs() < 1e-9, "{u0} -> {u1}");
    }

    #[test]
    fn history_is_bounded() {
        let mut e = ManualEditor::new(Isometry3::IDENTITY);
        for _ in 0..MAX_HISTORY + 50 {
            e.nudge(Axis::X, 1.0, false, &StepSizes::default());
        }
        let mut n = 0;
        while e.undo() {
            n += 1;
        }
        assert_eq!(n, MAX_HISTORY);
    }
}
