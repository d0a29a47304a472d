//! The built-in test scene: a deterministic lit object used by the frontend's start page, the
//! golden-image test (lavapipe) and the browser end-to-end test (SwiftShader), so all three
//! draw exactly the same thing and can predict where it lands on screen.

use glam::{Mat4, Vec2, Vec3};
use zeroscene_core::geom::mesh::{Mesh, PbrMaterial};

use crate::camera::OrbitCamera;
use crate::renderer::{FrameSettings, MeshDraw, MeshId};

/// Radius of the central sphere (metres).
pub const SPHERE_RADIUS_M: f32 = 0.7;
/// Half extent of the two side cubes (metres).
pub const CUBE_HALF_M: f32 = 0.3;
/// Centres of the side cubes (world frame).
pub const CUBE_CENTRES: [Vec3; 2] = [Vec3::new(-1.35, -0.2, 0.0), Vec3::new(1.35, -0.2, 0.0)];
/// Linear base colour of the sphere (orange).
pub const SPHERE_COLOR: [f32; 4] = [0.9, 0.35, 0.08, 1.0];
/// Linear base colour of the cubes (teal).
pub const CUBE_COLOR: [f32; 4] = [0.08, 0.55, 0.5, 1.0];

/// Meshes, instances and camera of the test scene.
#[derive(Debug, Clone)]
pub struct TestScene {
    /// `meshes[0]`: the sphere, `meshes[1]`: the unit cube used by both side instances.
    pub meshes: Vec<Mesh>,
    /// Instances per mesh index (world_from_object).
    pub instances: Vec<Vec<Mat4>>,
    pub camera: OrbitCamera,
    pub settings: FrameSettings,
}

impl TestScene {
    /// The fixed scene.
    pub fn builtin() -> Self {
        let mut sphere = Mesh::uv_sphere(SPHERE_RADIUS_M, 48, 24);
        sphere.material = PbrMaterial {
            name: "sphere".to_owned(),
            base_color_factor: SPHERE_COLOR,
            metallic_factor: 0.0,
            roughness_factor: 0.35,
            ..Default::default()
        };
        let mut cube = Mesh::cuboid(Vec3::splat(CUBE_HALF_M));
        cube.material = PbrMaterial {
            name: "cube".to_owned(),
            base_color_factor: CUBE_COLOR,
            metallic_factor: 0.2,
            roughness_factor: 0.6,
            ..Default::default()
        };
        let cube_instances = CUBE_CENTRES
            .iter()
            .enumerate()
            .map(|(i, &c)| Mat4::from_translation(c) * Mat4::from_rotation_y(0.4 + 0.5 * i as f32))
            .collect();
        Self {
            meshes: vec![sphere, cube],
            instances: vec![vec![Mat4::IDENTITY], cube_instances],
            camera: OrbitCamera { distance_m: 4.2, yaw_rad: 0.35, pitch_rad: 0.3, ..Default::default() },
            settings: FrameSettings::default(),
        }
    }

    /// Draw list for mesh ids returned by uploading `self.meshes` in order.
    pub fn draws(&self, ids: &[MeshId]) -> Vec<MeshDraw> {
        ids.iter().zip(&self.instances).map(|(&mesh, m)| MeshDraw { mesh, world_from_object: m.clone() }).collect()
    }

    /// Pixel position (x right, y down, pixel centres at +0.5) of a world point in a
    /// `width` x `height` target; `None` behind the camera.
    pub fn project_to_pixel(&self, p_in_world: Vec3, width: u32, height: u32) -> Option<Vec2> {
        let clip = self.camera.clip_from_world(width as f32 / height.max(1) as f32) * p_in_world.extend(1.0);
        if clip.w <= 0.0 {
            return None;
        }
        let ndc = clip.truncate() / clip.w;
        Some(Vec2::new((ndc.x + 1.0) * 0.5 * width as f32, (1.0 - ndc.y) * 0.5 * height as f32))
    }

    /// Projected radius in pixels of the sphere (approximate, at its centre's depth).
    pub fn sphere_radius_px(&self, height: u32) -> f32 {
        let d = self.camera.position_in_world().length();
        SPHERE_RADIUS_M / (d * (0.5 * self.camera.fov_y_rad).tan()) * 0.5 * height as f32
    }

    /// Clear colour as 8-bit sRGB.
    pub fn clear_color_rgba8(&self) -> [u8; 4] {
        self.settings.clear_color_srgb.map(|c| (c.clamp(0.0, 1.0) * 255.0).round() as u8)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn objects_are_in_view_and_corners_are_free() {
        let scene = TestScene::builtin();
        let (w, h) = (320, 240);
        let c = scene.project_to_pixel(Vec3::ZERO, w, h).unwrap_or_default();
        assert!((c.x - 160.0).abs() < 0.5 && (c.y - 120.0).abs() < 0.5);
        let r = scene.sphere_radius_px(h);
        assert!(r > 30.0 && r < 100.0, "sphere radius {r} px");
        for centre in CUBE_CENTRES {
            let p = scene.project_to_pixel(centre, w, h).unwrap_or_default();
            assert!(p.x > 20.0 && p.x < 300.0 && p.y > 20.0 && p.y < 220.0, "cube at {p}");
        }
    }
}
