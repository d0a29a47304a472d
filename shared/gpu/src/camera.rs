//! Orbit camera for the viewers (glTF world frame: y up, right-handed, metres).
//!
//! The camera looks at `target` from `distance_m` away; `yaw_rad` turns around world y,
//! `pitch_rad` raises the eye above the horizon. Projection is wgpu's (depth 0..1).

use glam::{Mat4, Vec3};

/// Smallest allowed distance to the target.
pub const MIN_DISTANCE_M: f32 = 0.05;
/// Largest allowed distance to the target.
pub const MAX_DISTANCE_M: f32 = 1000.0;
/// Pitch is kept this far from straight up/down so `look_at` stays defined.
pub const PITCH_LIMIT_RAD: f32 = 1.55;
/// Radians of orbit per pixel of mouse drag.
pub const ORBIT_RAD_PER_PX: f32 = 0.01;
/// Zoom factor per wheel "line" (one notch of 100 px delta).
pub const ZOOM_PER_WHEEL_NOTCH: f32 = 1.1;

/// An orbit/pan/zoom camera.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct OrbitCamera {
    pub target: Vec3,
    pub distance_m: f32,
    pub yaw_rad: f32,
    pub pitch_rad: f32,
    pub fov_y_rad: f32,
    pub near_m: f32,
    pub far_m: f32,
}

impl Default for OrbitCamera {
    fn default() -> Self {
        Self {
            target: Vec3::ZERO,
            distance_m: 3.0,
            yaw_rad: 0.0,
            pitch_rad: 0.0,
            fov_y_rad: 45f32.to_radians(),
            near_m: 0.01,
            far_m: 100.0,
        }
    }
}

impl OrbitCamera {
    /// Eye position in world coordinates.
    pub fn position_in_world(&self) -> Vec3 {
        let (sy, cy) = self.yaw_rad.sin_cos();
        let (sp, cp) = self.pitch_rad.sin_cos();
        // yaw 0, pitch 0 looks down -z from +z (like glTF's default camera).
        self.target + self.distance_m * Vec3::new(sy * cp, sp, cy * cp)
    }

    /// World-to-view transform (view space: x right, y up, looking down -z).
    pub fn view_from_world(&self) -> Mat4 {
        Mat4::look_at_rh(self.position_in_world(), self.target, Vec3::Y)
    }

    /// View-to-clip transform for the given aspect ratio (width / height).
    pub fn clip_from_view(&self, aspect: f32) -> Mat4 {
        Mat4::perspective_rh(self.fov_y_rad, aspect.max(1e-6), self.near_m, self.far_m)
    }

    /// World-to-clip transform.
    pub fn clip_from_world(&self, aspect: f32) -> Mat4 {
        self.clip_from_view(aspect) * self.view_from_world()
    }

    /// Orbits by a mouse drag of `(dx_px, dy_px)` (drag right turns the scene right, drag down
    /// tilts it towards the viewer).
    pub fn orbit(&mut self, dx_px: f32, dy_px: f32) {
        self.yaw_rad -= dx_px * ORBIT_RAD_PER_PX;
        self.pitch_rad = (self.pitch_rad + dy_px * ORBIT_RAD_PER_PX).clamp(-PITCH_LIMIT_RAD, PITCH_LIMIT_RAD);
    }

    /// Zooms by a wheel delta in pixels (positive = away, as `WheelEvent.deltaY`).
    pub fn zoom(&mut self, wheel_delta_px: f32) {
        let factor = ZOOM_PER_WHEEL_NOTCH.powf(wheel_delta_px / 100.0);
        self.distance_m = (self.distance_m * factor).clamp(MIN_DISTANCE_M, MAX_DISTANCE_M);
    }

    /// Pans so that the point under the cursor follows a drag of `(dx_px, dy_px)` on a viewport
    /// `viewport_height_px` tall (at the target's depth).
    pub fn pan(&mut self, dx_px: f32, dy_px: f32, viewport_height_px: f32) {
        let m_per_px = 2.0 * self.distance_m * (0.5 * self.fov_y_rad).tan() / viewport_height_px.max(1.0);
        let world_from_view = self.view_from_world().inverse();
        let right = world_from_view.transform_vector3(Vec3::X);
        let up = world_from_view.transform_vector3(Vec3::Y);
        self.target += (-dx_px * right + dy_px * up) * m_per_px;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn target_projects_to_centre() {
        let cam = OrbitCamera { yaw_rad: 0.7, pitch_rad: 0.3, target: Vec3::new(1.0, 2.0, 3.0), ..Default::default() };
        let clip = cam.clip_from_world(1.5) * cam.target.extend(1.0);
        assert!((clip.x / clip.w).abs() < 1e-5 && (clip.y / clip.w).abs() < 1e-5);
        let z = clip.z / clip.w;
        assert!((0.0..1.0).contains(&z));
    }

    #[test]
    fn zoom_round_trip_and_clamp() {
        let mut cam = OrbitCamera::default();
        cam.zoom(300.0);
        cam.zoom(-300.0);
        assert!((cam.distance_m - 3.0).abs() < 1e-4);
        cam.zoom(-1e6);
        assert_eq!(cam.distance_m, MIN_DISTANCE_M);
    }

    #[test]
    fn pan_moves_target_in_view_plane_by_pixel_scale() {
        let mut cam = OrbitCamera::default();
        let height = 600.0;
        cam.pan(-100.0, 0.0, height);
        // Default camera looks down -z, so view-right is +x; dragging left moves the target right.
        let expected = 100.0 * 2.0 * 3.0 * (0.5 * cam.fov_y_rad).tan() / height;
        assert!((cam.target.x - expected).abs() < 1e-5 && cam.target.y.abs() < 1e-6 && cam.target.z.abs() < 1e-6);
    }

    #[test]
    fn orbit_keeps_distance_and_clamps_pitch() {
        let mut cam = OrbitCamera::default();
        cam.orbit(123.0, 1e5);
        assert!((cam.position_in_world().distance(cam.target) - cam.distance_m).abs() < 1e-4);
        assert_eq!(cam.pitch_rad, PITCH_LIMIT_RAD);
    }
}
