//! Rigid transforms named `a_from_b` (f64, for calibration precision) and frame names.
//! Owns the transform algebra only; no sensors, no file formats.

use glam::{DMat3, DQuat, DVec3};
use serde::{Deserialize, Serialize};

/// A rigid transform `a_from_b`: `p_a = a_from_b * p_b` (rotate, then translate).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Isometry3 {
    pub rotation: DQuat,
    pub translation: DVec3,
}

impl Default for Isometry3 {
    fn default() -> Self {
        Self::IDENTITY
    }
}

impl Isometry3 {
    pub const IDENTITY: Self = Self { rotation: DQuat::IDENTITY, translation: DVec3::ZERO };

    pub fn new(rotation: DQuat, translation: DVec3) -> Self {
        Self { rotation: rotation.normalize(), translation }
    }

    pub fn from_translation(translation: DVec3) -> Self {
        Self { rotation: DQuat::IDENTITY, translation }
    }

    pub fn from_rotation(rotation: DQuat) -> Self {
        Self::new(rotation, DVec3::ZERO)
    }

    /// Rotation from yaw (about z), pitch (about y), roll (about x), applied as R = Rz(yaw) Ry(pitch) Rx(roll)
    /// (the ROS / aerospace ZYX convention). Radians.
    pub fn from_yaw_pitch_roll(yaw: f64, pitch: f64, roll: f64, translation: DVec3) -> Self {
        Self::new(DQuat::from_euler(glam::EulerRot::ZYX, yaw, pitch, roll), translation)
    }

    /// (yaw, pitch, roll) in radians, the inverse of [`Self::from_yaw_pitch_roll`].
    pub fn yaw_pitch_roll(&self) -> (f64, f64, f64) {
        self.rotation.to_euler(glam::EulerRot::ZYX)
    }

    pub fn rotation_matrix(&self) -> DMat3 {
        DMat3::from_quat(self.rotation)
    }

    pub fn inverse(&self) -> Self {
        let rotation = self.rotation.inverse();
        Self { rotation, translation: -(rotation * self.translation) }
    }

    pub fn transform_point(&self, point: DVec3) -> DVec3 {
        self.rotation * point + self.translation
    }

    pub fn transform_vector(&self, vector: DVec3) -> DVec3 {
        self.rotation * vector
    }

    /// Interpolates between `self` (t = 0) and `other` (t = 1): slerp on rotation, lerp on translation.
    pub fn interpolate(&self, other: &Self, t: f64) -> Self {
        Self::new(self.rotation.slerp(other.rotation, t), self.translation.lerp(other.translation, t))
    }

    /// Rotation angle of `self.inverse() * other` in radians and translation distance in metres.
    pub fn distance_to(&self, other: &Self) -> (f64, f64) {
        let delta = self.inverse() * *other;
        (delta.rotation.normalize().angle_between(DQuat::IDENTITY), delta.translation.length())
    }
}

impl std::ops::Mul for Isometry3 {
    type Output = Isometry3;

    /// `a_from_b * b_from_c = a_from_c`.
    fn mul(self, rhs: Isometry3) -> Isometry3 {
        Isometry3::new(self.rotation * rhs.rotation, self.rotation * rhs.translation + self.translation)
    }
}

impl std::ops::Mul<DVec3> for Isometry3 {
    type Output = DVec3;

    fn mul(self, rhs: DVec3) -> DVec3 {
        self.transform_point(rhs)
    }
}

/// The frame names of `conventions.md`.
pub mod frames {
    pub const BASE_LINK: &str = "base_link";
    pub const LIDAR: &str = "livox_frame";
    pub const PANO: &str = "pano";
    pub const PANO_OPTICAL: &str = "pano_optical";
    pub const BEV: &str = "bev";
    pub const ODOM: &str = "odom";
    pub const MAP: &str = "map";
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn compose_and_invert() {
        let a_from_b = Isometry3::from_yaw_pitch_roll(0.3, -0.2, 0.1, DVec3::new(1.0, 2.0, 3.0));
        let b_from_c = Isometry3::from_yaw_pitch_roll(-1.0, 0.4, 0.7, DVec3::new(-0.5, 0.2, 0.0));
        let p_c = DVec3::new(0.3, -4.0, 2.0);
        let direct = a_from_b.transform_point(b_from_c.transform_point(p_c));
        assert!(((a_from_b * b_from_c) * p_c - direct).length() < 1e-12);
        let round = (a_from_b * b_from_c).inverse() * direct;
        assert!((round - p_c).length() < 1e-12);
        let (yaw, pitch, roll) = a_from_b.yaw_pitch_roll();
        assert!((yaw - 0.3).abs() < 1e-12 && (pitch + 0.2).abs() < 1e-12 && (roll - 0.1).abs() < 1e-12);
    }
}
