//! Similarity transforms {T, R, S} (translation, rotation, isotropic scale): the pose of an asset.

use glam::{Mat3, Mat4, Quat, Vec3};
use serde::{Deserialize, Serialize};

/// `target_from_source * p = translation + scale * (rotation * p)`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Similarity {
    pub rotation: Quat,
    pub translation: Vec3,
    pub scale: f32,
}

impl Default for Similarity {
    fn default() -> Self {
        Self::IDENTITY
    }
}

impl Similarity {
    pub const IDENTITY: Self = Self { rotation: Quat::IDENTITY, translation: Vec3::ZERO, scale: 1.0 };

    pub fn new(rotation: Quat, translation: Vec3, scale: f32) -> Self {
        Self { rotation, translation, scale }
    }

    pub fn transform_point(&self, p: Vec3) -> Vec3 {
        self.translation + self.scale * (self.rotation * p)
    }

    /// Rotates a direction (no scale, no translation).
    pub fn transform_normal(&self, n: Vec3) -> Vec3 {
        self.rotation * n
    }

    pub fn inverse(&self) -> Self {
        let inv_rot = self.rotation.conjugate();
        let inv_scale = 1.0 / self.scale;
        Self { rotation: inv_rot, translation: -(inv_scale * (inv_rot * self.translation)), scale: inv_scale }
    }

    /// `self * other`: apply `other` first.
    pub fn compose(&self, other: &Self) -> Self {
        Self {
            rotation: (self.rotation * other.rotation).normalize(),
            translation: self.transform_point(other.translation),
            scale: self.scale * other.scale,
        }
    }

    pub fn to_mat4(&self) -> Mat4 {
        Mat4::from_scale_rotation_translation(Vec3::splat(self.scale), self.rotation, self.translation)
    }

    /// Row-major 4x4 (as written to JSON: 4 rows of 4 numbers).
    pub fn to_rows(&self) -> [[f32; 4]; 4] {
        self.to_mat4().transpose().to_cols_array_2d()
    }

    /// Decomposes a 4x4 matrix made of rotation x isotropic scale plus translation.
    /// Returns `None` when the upper 3x3 is not a (near) uniform-scaled rotation.
    pub fn from_mat4(m: Mat4) -> Option<Self> {
        let (scale, rotation, translation) = m.to_scale_rotation_translation();
        let s = (scale.x + scale.y + scale.z) / 3.0;
        if !(s.is_finite() && s > 0.0) || (scale - Vec3::splat(s)).abs().max_element() > 1e-3 * s {
            return None;
        }
        Some(Self { rotation, translation, scale: s })
    }

    /// From a row-major 3x3 rotation and a translation (e.g. BOP / YCB-Video ground truth).
    pub fn from_rotation_rows(r: [f32; 9], translation: Vec3, scale: f32) -> Self {
        let m = Mat3::from_cols_array(&r).transpose();
        Self { rotation: Quat::from_mat3(&m).normalize(), translation, scale }
    }
}

/// Angle in degrees between two rotations.
pub fn rotation_error_deg(a: Quat, b: Quat) -> f32 {
    let d = (a.conjugate() * b).normalize();
    (2.0 * d.w.abs().min(1.0).acos()).to_degrees()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn inverse_round_trip() {
        let s = Similarity::new(Quat::from_euler(glam::EulerRot::XYZ, 0.3, -0.7, 1.1), Vec3::new(1.0, 2.0, -3.0), 2.5);
        let p = Vec3::new(0.2, -0.4, 0.9);
        let q = s.inverse().transform_point(s.transform_point(p));
        assert!((p - q).length() < 1e-5);
        let m = Similarity::from_mat4(s.to_mat4()).unwrap();
        assert!((m.transform_point(p) - s.transform_point(p)).length() < 1e-4);
        assert!(rotation_error_deg(m.rotation, s.rotation) < 0.01);
    }

    #[test]
    fn rows_are_row_major() {
        let s = Similarity::new(Quat::IDENTITY, Vec3::new(1.0, 2.0, 3.0), 1.0);
        let r = s.to_rows();
        assert_eq!(r[0][3], 1.0);
        assert_eq!(r[2][3], 3.0);
        assert_eq!(r[3], [0.0, 0.0, 0.0, 1.0]);
    }
}
