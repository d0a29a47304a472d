//! Pinhole cameras in the OpenCV convention (x right, y down, z forward).

use glam::{Vec2, Vec3};
use serde::{Deserialize, Serialize};

/// Default assumed vertical field of view (degrees) when nothing is known: 60 deg, about a
/// 28 mm-equivalent lens in landscape, typical of phone main cameras (which range 24-28 mm).
pub const DEFAULT_FOV_Y_DEG: f32 = 60.0;

/// Smallest depth (metres) at which a point is considered in front of the camera.
pub const MIN_DEPTH_M: f32 = 1e-6;

/// A pinhole camera: intrinsics in pixels and the image size.
///
/// Pixel coordinates follow OpenCV: `u = fx * x / z + cx`, `v = fy * y / z + cy`, with the
/// centre of pixel (i, j) at integer coordinates (i, j).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct PinholeCamera {
    pub fx: f32,
    pub fy: f32,
    pub cx: f32,
    pub cy: f32,
    pub width: u32,
    pub height: u32,
}

impl PinholeCamera {
    pub fn new(fx: f32, fy: f32, cx: f32, cy: f32, width: u32, height: u32) -> Self {
        Self { fx, fy, cx, cy, width, height }
    }

    /// A camera with the principal point at the image centre and the given vertical field of view.
    pub fn from_fov_y(fov_y_rad: f32, width: u32, height: u32) -> Self {
        let fy = 0.5 * height as f32 / (0.5 * fov_y_rad).tan();
        Self::new(fy, fy, 0.5 * width as f32, 0.5 * height as f32, width, height)
    }

    /// Vertical field of view in radians.
    pub fn fov_y_rad(&self) -> f32 {
        2.0 * (0.5 * self.height as f32 / self.fy).atan()
    }

    /// Projects a camera-frame point to pixels; `None` when behind the camera.
    pub fn project(&self, p_in_camera: Vec3) -> Option<Vec2> {
        if p_in_camera.z <= MIN_DEPTH_M {
            return None;
        }
        Some(Vec2::new(
            self.fx * p_in_camera.x / p_in_camera.z + self.cx,
            self.fy * p_in_camera.y / p_in_camera.z + self.cy,
        ))
    }

    /// Back-projects pixel `(u, v)` at depth `z` (metres along the optical axis).
    pub fn unproject(&self, pixel: Vec2, z: f32) -> Vec3 {
        Vec3::new((pixel.x - self.cx) / self.fx * z, (pixel.y - self.cy) / self.fy * z, z)
    }

    /// True when the pixel lies inside the image.
    pub fn contains(&self, pixel: Vec2) -> bool {
        pixel.x >= 0.0 && pixel.y >= 0.0 && pixel.x < self.width as f32 && pixel.y < self.height as f32
    }

    /// The OpenGL-style projection matrix (clip space z in 0..1, as wgpu/WebGPU) for a camera
    /// whose view frame is OpenCV. Multiply a camera-frame (OpenCV) point to get clip coordinates.
    pub fn clip_from_camera(&self, near_m: f32, far_m: f32) -> glam::Mat4 {
        let w = self.width as f32;
        let h = self.height as f32;
        // x_ndc = (2 (fx x/z + cx) / w - 1), y_ndc = 1 - 2 (fy y/z + cy)/h  (y down in pixels, up in NDC)
        let a = far_m / (far_m - near_m);
        let b = -near_m * far_m / (far_m - near_m);
        glam::Mat4::from_cols_array(&[
            2.0 * self.fx / w,
            0.0,
            0.0,
            0.0,
            0.0,
            -2.0 * self.fy / h,
            0.0,
            0.0,
            2.0 * self.cx / w - 1.0,
            1.0 - 2.0 * self.cy / h,
            a,
            1.0,
            0.0,
            0.0,
            b,
            0.0,
        ])
    }
}

/// Converts a point in the OpenCV camera frame to glTF/OpenGL camera axes
/// (x right, y up, z towards the viewer): `(x, -y, -z)`.
pub fn gltf_from_opencv(p: Vec3) -> Vec3 {
    Vec3::new(p.x, -p.y, -p.z)
}

/// The 4x4 matrix of [`gltf_from_opencv`].
pub fn gltf_from_opencv_matrix() -> glam::Mat4 {
    glam::Mat4::from_diagonal(glam::Vec4::new(1.0, -1.0, -1.0, 1.0))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn project_unproject_round_trip() {
        let cam = PinholeCamera::new(600.0, 610.0, 318.0, 245.0, 640, 480);
        let p = Vec3::new(0.1, -0.2, 1.5);
        let px = cam.project(p).unwrap();
        let q = cam.unproject(px, p.z);
        assert!((p - q).length() < 1e-5);
    }

    #[test]
    fn clip_matrix_matches_projection() {
        let cam = PinholeCamera::new(600.0, 610.0, 318.0, 245.0, 640, 480);
        let p = Vec3::new(0.1, -0.2, 1.5);
        let clip = cam.clip_from_camera(0.01, 100.0) * p.extend(1.0);
        let ndc = clip.truncate() / clip.w;
        let px = cam.project(p).unwrap();
        let u = (ndc.x + 1.0) * 0.5 * 640.0;
        let v = (1.0 - ndc.y) * 0.5 * 480.0;
        assert!((u - px.x).abs() < 1e-3 && (v - px.y).abs() < 1e-3);
        assert!(ndc.z > 0.0 && ndc.z < 1.0);
    }

    #[test]
    fn fov_round_trip() {
        let cam = PinholeCamera::from_fov_y(1.0, 640, 480);
        assert!((cam.fov_y_rad() - 1.0).abs() < 1e-6);
    }
}
