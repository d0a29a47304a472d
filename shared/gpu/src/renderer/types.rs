//! The renderer's public types: formats, frame settings and lighting, mesh handles and draws,
//! pick results and errors (re-exported by [`crate::renderer`]).

use glam::{Mat4, Vec3};
use zeroscene_core::geom::mesh::MeshError;

/// The flat tangent-space normal (0, 0, 1) as a linear RGBA8 texel: bound where a material has
/// no normal map (the shader then ignores it: 128 decodes to 0.0039, not 0).
pub const FLAT_NORMAL_RGBA8: [u8; 4] = [128, 128, 255, 255];

/// Depth buffer format.
pub const DEPTH_FORMAT: wgpu::TextureFormat = wgpu::TextureFormat::Depth32Float;

/// Format of the GPU-picking id buffer: `0` where nothing is drawn, else instance index + 1.
pub const PICK_FORMAT: wgpu::TextureFormat = wgpu::TextureFormat::R32Uint;

/// What GPU picking found under a pixel: the index into the `draws` slice and the instance
/// within that draw.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct PickHit {
    pub draw: usize,
    pub instance: usize,
}

/// A submitted pick pass whose pixel is being copied back ([`PendingPick::read`]).
#[derive(Debug)]
pub struct PendingPick {
    pub(super) staging: wgpu::Buffer,
    /// `(draw, instance)` of each pick id - 1.
    pub(super) instances: Vec<(usize, usize)>,
}

impl PendingPick {
    /// Maps the copied pixel and calls `on_done` with what it names (`None`: no mesh there).
    /// In the browser the callback runs when the map promise resolves; natively it runs during
    /// a later `device.poll` (see [`Renderer::pick_blocking`](super::Renderer::pick_blocking)).
    pub fn read(self, on_done: impl FnOnce(Result<Option<PickHit>, RenderError>) + wgpu::WasmNotSend + 'static) {
        let Self { staging, instances } = self;
        let buffer = staging.clone();
        staging.map_async(wgpu::MapMode::Read, ..4, move |mapped| {
            let result = mapped.map_err(|e| RenderError::ReadBack(e.to_string())).and_then(|()| {
                let id = {
                    let view = buffer.get_mapped_range(..4).map_err(|e| RenderError::ReadBack(e.to_string()))?;
                    u32::from_le_bytes([view[0], view[1], view[2], view[3]])
                };
                buffer.unmap();
                Ok(id
                    .checked_sub(1)
                    .and_then(|i| instances.get(i as usize))
                    .map(|&(draw, instance)| PickHit { draw, instance }))
            });
            on_done(result);
        });
    }
}

/// Errors of the renderer.
#[derive(Debug, thiserror::Error)]
pub enum RenderError {
    #[error("mesh is invalid: {0}")]
    InvalidMesh(#[from] MeshError),
    #[error("mesh has no triangles")]
    EmptyMesh,
    #[error("unknown mesh id {0}")]
    UnknownMesh(usize),
    #[error("texture {name} is {width}x{height} with {pixels} pixels")]
    BadTexture { name: &'static str, width: u32, height: u32, pixels: usize },
    #[error("target size {width}x{height} is not drawable")]
    BadTargetSize { width: u32, height: u32 },
    #[error("reading the render target back failed: {0}")]
    ReadBack(String),
}

/// A directional light plus the environment light (all colours linear RGB): the environment is
/// the sky colour above the horizon and the ground colour below it, times `ambient_intensity`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Lighting {
    /// Direction from the surface towards the light, world frame (normalised on upload).
    pub light_direction_in_world: Vec3,
    pub light_color: Vec3,
    pub light_intensity: f32,
    pub ambient_sky: Vec3,
    pub ambient_ground: Vec3,
    pub ambient_intensity: f32,
}

impl Default for Lighting {
    fn default() -> Self {
        Self {
            light_direction_in_world: Vec3::new(0.4, 0.8, 0.6),
            light_color: Vec3::ONE,
            light_intensity: 3.0,
            ambient_sky: Vec3::new(0.6, 0.7, 0.9),
            ambient_ground: Vec3::new(0.35, 0.3, 0.25),
            ambient_intensity: 0.35,
        }
    }
}

/// Settings of one frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FrameSettings {
    /// Clear colour as stored in the target (sRGB-encoded 0..1; targets are non-sRGB formats
    /// and the shader encodes sRGB itself).
    pub clear_color_srgb: [f64; 4],
    pub lighting: Lighting,
}

impl Default for FrameSettings {
    fn default() -> Self {
        Self { clear_color_srgb: [0.09, 0.10, 0.13, 1.0], lighting: Lighting::default() }
    }
}

/// An explicit camera: world-to-clip (wgpu depth 0..1) and the eye position for shading.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ViewCamera {
    pub clip_from_world: Mat4,
    pub position_in_world: Vec3,
}

/// Handle of an uploaded mesh.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct MeshId(pub usize);

/// Instances of one mesh to draw this frame.
#[derive(Debug, Clone, PartialEq)]
pub struct MeshDraw {
    pub mesh: MeshId,
    pub world_from_object: Vec<Mat4>,
}
