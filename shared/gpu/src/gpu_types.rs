//! `#[repr(C)]` twins of every struct uploaded to a shader. Each size is asserted at compile
//! time and matches the WGSL layout (naga's layouter is checked against these sizes in
//! `tests/naga_validate.rs`).

use bytemuck::{Pod, Zeroable};
use glam::{Mat3, Mat4, Vec3};

/// Twin of `Camera` in `shaders/common.wgsl`.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Pod, Zeroable)]
pub struct CameraUniform {
    pub clip_from_world: [[f32; 4]; 4],
    pub position_in_world: [f32; 4],
    /// Unit direction from the surface towards the light.
    pub light_direction_in_world: [f32; 4],
    /// RGB colour, intensity in `[3]`.
    pub light_color: [f32; 4],
    pub ambient_sky: [f32; 4],
    pub ambient_ground: [f32; 4],
}
const _: () = assert!(std::mem::size_of::<CameraUniform>() == 144);

/// Twin of `Material` in `shaders/common.wgsl`.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Pod, Zeroable)]
pub struct MaterialUniform {
    pub base_color_factor: [f32; 4],
    pub metallic_factor: f32,
    pub roughness_factor: f32,
    pub has_base_color_texture: u32,
    pub double_sided: u32,
    /// 1 when the bound normal texture is the material's, 0 for the flat default.
    pub has_normal_texture: u32,
    /// glTF `normalTexture.scale`.
    pub normal_scale: f32,
    /// WGSL rounds the struct up to its 16-byte alignment.
    pub padding: [u32; 2],
}
const _: () = assert!(std::mem::size_of::<MaterialUniform>() == 48);

/// Twin of `VertexInput` in `shaders/mesh.wgsl` (vertex buffer, step mode vertex).
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Pod, Zeroable)]
pub struct Vertex {
    pub position_in_object: [f32; 3],
    pub normal_in_object: [f32; 3],
    pub uv: [f32; 2],
}
const _: () = assert!(std::mem::size_of::<Vertex>() == 32);

/// Twin of `InstanceInput` in `shaders/mesh.wgsl` (vertex buffer, step mode instance): the
/// model matrix and its inverse-transpose (for normals), columns padded to `vec4`.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Pod, Zeroable)]
pub struct InstanceRaw {
    pub world_from_object: [[f32; 4]; 4],
    pub normal_from_object: [[f32; 4]; 3],
}
const _: () = assert!(std::mem::size_of::<InstanceRaw>() == 112);

impl InstanceRaw {
    /// Packs a model matrix; the normal matrix is the inverse-transpose of its 3x3 part.
    pub fn new(world_from_object: Mat4) -> Self {
        let normal = Mat3::from_mat4(world_from_object).inverse().transpose();
        let col = |v: Vec3| [v.x, v.y, v.z, 0.0];
        Self {
            world_from_object: world_from_object.to_cols_array_2d(),
            normal_from_object: [col(normal.x_axis), col(normal.y_axis), col(normal.z_axis)],
        }
    }
}

impl Vertex {
    /// The vertex buffer layout (locations 0-2).
    pub const LAYOUT: wgpu::VertexBufferLayout<'static> = wgpu::VertexBufferLayout {
        array_stride: std::mem::size_of::<Vertex>() as wgpu::BufferAddress,
        step_mode: wgpu::VertexStepMode::Vertex,
        attributes: &wgpu::vertex_attr_array![0 => Float32x3, 1 => Float32x3, 2 => Float32x2],
    };
}

/// Per-vertex tangents (xyz, handedness in w; [`zeroscene_core::geom::mesh::compute_tangents`]): a
/// separate vertex buffer (buffer 2 of the lit pipeline) so that [`Vertex`] stays the same for
/// the condition and back-projection pipelines, which do not need it. Location 11 (10 is the
/// pick pipeline's id).
pub const TANGENT_LAYOUT: wgpu::VertexBufferLayout<'static> = wgpu::VertexBufferLayout {
    array_stride: 16,
    step_mode: wgpu::VertexStepMode::Vertex,
    attributes: &wgpu::vertex_attr_array![11 => Float32x4],
};

impl InstanceRaw {
    /// The instance buffer layout (locations 3-9).
    pub const LAYOUT: wgpu::VertexBufferLayout<'static> = wgpu::VertexBufferLayout {
        array_stride: std::mem::size_of::<InstanceRaw>() as wgpu::BufferAddress,
        step_mode: wgpu::VertexStepMode::Instance,
        attributes: &wgpu::vertex_attr_array![
            3 => Float32x4, 4 => Float32x4, 5 => Float32x4, 6 => Float32x4,
            7 => Float32x4, 8 => Float32x4, 9 => Float32x4
        ],
    };
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn normal_matrix_of_non_uniform_scale_keeps_normals_perpendicular() {
        let m = Mat4::from_scale(Vec3::new(2.0, 1.0, 0.5));
        let raw = InstanceRaw::new(m);
        let n = Mat3::from_cols(
            Vec3::from_slice(&raw.normal_from_object[0][..3]),
            Vec3::from_slice(&raw.normal_from_object[1][..3]),
            Vec3::from_slice(&raw.normal_from_object[2][..3]),
        );
        // Plane x + y + z = 0 has normal (1,1,1); tangent (1,-1,0) lies in it.
        let tangent = m.transform_vector3(Vec3::new(1.0, -1.0, 0.0));
        let normal = n * Vec3::ONE;
        assert!(tangent.dot(normal).abs() < 1e-6);
    }
}

/// Twin of `ConditionView` in `shaders/condition.wgsl`.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Pod, Zeroable)]
pub struct ConditionViewUniform {
    pub clip_from_object: [[f32; 4]; 4],
    pub camera_from_object: [[f32; 4]; 4],
    /// Width, height (pixels), depth-edge threshold (fraction of depth), unused.
    pub params: [f32; 4],
}
const _: () = assert!(std::mem::size_of::<ConditionViewUniform>() == 144);

/// Twin of `BackprojectView` in `shaders/backproject.wgsl` (storage array element).
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Pod, Zeroable)]
pub struct BackprojectViewGpu {
    pub camera_from_object: [[f32; 4]; 4],
    /// fx, fy, cx, cy (pixels).
    pub intrinsics: [f32; 4],
    /// Camera position in the object frame, weight in `[3]`.
    pub camera_position_weight: [f32; 4],
    /// Width, height, near distance, unused.
    pub size_near: [f32; 4],
}
const _: () = assert!(std::mem::size_of::<BackprojectViewGpu>() == 112);

/// Twin of `BackprojectParams` in `shaders/backproject.wgsl`.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Pod, Zeroable)]
pub struct BackprojectParamsGpu {
    /// Texture width, height, number of views, unused.
    pub sizes: [u32; 4],
    /// cos(maximum angle), depth tolerance (pixel footprints), unused x2.
    pub thresholds: [f32; 4],
}
const _: () = assert!(std::mem::size_of::<BackprojectParamsGpu>() == 32);

/// Twin of `LayoutGlobals` in `shaders/layout_chamfer.wgsl`.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Pod, Zeroable)]
pub struct LayoutGlobalsGpu {
    /// Problems, max model points, max target points, iterations per epoch.
    pub sizes: [u32; 4],
    /// Start of the 2D term, step (1) or evaluate (0), distance kind (0 squared, 1 plain),
    /// total target points.
    pub schedule: [u32; 4],
    /// lambda_3d, lambda_2d, minimum depth, unused.
    pub weights: [f32; 4],
    /// Learning rates (translation, rotation, scale), eps.
    pub adam_lr: [f32; 4],
    /// beta1, beta2, unused x2.
    pub adam_beta: [f32; 4],
}
const _: () = assert!(std::mem::size_of::<LayoutGlobalsGpu>() == 80);

/// Twin of `LayoutProblem` in `shaders/layout_chamfer.wgsl`.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Pod, Zeroable)]
pub struct LayoutProblemGpu {
    pub base_rotation: [f32; 4],
    /// kx, ky, ox, oy of the 2D units.
    pub projection: [f32; 4],
    /// Model points, target points, first model point, first target point.
    pub counts: [u32; 4],
    /// S0, scale parameterisation (0 log, 1 linear), unused x2.
    pub scale: [f32; 4],
}
const _: () = assert!(std::mem::size_of::<LayoutProblemGpu>() == 64);

/// Twin of `LayoutState` in `shaders/layout_chamfer.wgsl`.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Pod, Zeroable)]
pub struct LayoutStateGpu {
    /// Translation, rho.
    pub t_rho: [f32; 4],
    /// Rotation increment, Adam step count.
    pub w_step: [f32; 4],
    pub m_a: [f32; 4],
    pub m_b: [f32; 4],
    pub v_a: [f32; 4],
    pub v_b: [f32; 4],
    /// Loss, CD3D model->target, CD3D target->model, CD2D model->target.
    pub loss_a: [f32; 4],
    /// CD2D target->model, unused x3.
    pub loss_b: [f32; 4],
    /// Iteration, unused x3.
    pub counters: [u32; 4],
}
const _: () = assert!(std::mem::size_of::<LayoutStateGpu>() == 144);

/// Twin of `Contribution` in `shaders/layout_chamfer.wgsl` (written and read on the GPU only).
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Pod, Zeroable)]
pub struct LayoutContributionGpu {
    pub g3: [f32; 4],
    pub t3: [f32; 4],
    pub g2: [f32; 4],
    pub t2: [f32; 4],
    pub extra: [f32; 4],
}
const _: () = assert!(std::mem::size_of::<LayoutContributionGpu>() == 80);

/// Twin of `LineInput` in `shaders/lines.wgsl` (vertex buffer, step mode vertex): a line-list
/// vertex in world coordinates with an sRGB-encoded colour.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Pod, Zeroable)]
pub struct LineVertex {
    pub position_in_world: [f32; 3],
    pub color: [f32; 4],
}
const _: () = assert!(std::mem::size_of::<LineVertex>() == 28);

impl LineVertex {
    /// The vertex buffer layout (locations 0 and 1).
    pub const LAYOUT: wgpu::VertexBufferLayout<'static> = wgpu::VertexBufferLayout {
        array_stride: std::mem::size_of::<LineVertex>() as u64,
        step_mode: wgpu::VertexStepMode::Vertex,
        attributes: &wgpu::vertex_attr_array![0 => Float32x3, 1 => Float32x4],
    };
}

/// Twin of `ContactParams` in `shaders/physics_contact.wgsl`.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Pod, Zeroable)]
pub struct ContactParamsGpu {
    /// Unit gravity in the scene frame, w unused.
    pub down: [f32; 4],
    /// Bodies, pairs, unused x2.
    pub counts: [u32; 4],
}
const _: () = assert!(std::mem::size_of::<ContactParamsGpu>() == 32);

/// Twin of `ContactBody` in `shaders/physics_contact.wgsl`: a body's ranges in the point and
/// normal buffers and its support (kind 0 none, 1 plane, 2 object; index).
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Pod, Zeroable)]
pub struct ContactBodyGpu {
    pub mesh_offset: u32,
    pub mesh_count: u32,
    pub hull_offset: u32,
    pub hull_count: u32,
    pub normal_offset: u32,
    pub normal_count: u32,
    pub support_kind: u32,
    pub support_index: u32,
}
const _: () = assert!(std::mem::size_of::<ContactBodyGpu>() == 32);

/// Twin of `ContactPair` in `shaders/physics_contact.wgsl`.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Pod, Zeroable)]
pub struct ContactPairGpu {
    pub i: u32,
    pub j: u32,
    pub axis_offset: u32,
    pub axis_count: u32,
}
const _: () = assert!(std::mem::size_of::<ContactPairGpu>() == 16);
