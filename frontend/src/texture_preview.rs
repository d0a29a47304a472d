//! Back-projection of a texture edit's views on the page's WebGPU device (paper Sec. 3.3): the
//! server proposes views (`view-NN.png` with their cameras in the edit's result) and a mesh with
//! UVs (`mesh.glb`); this module renders their condition maps and gathers them into the UV
//! texture with `zeroscene_gpu::{condition, backproject}` (the same kernels that are tested
//! against the CPU reference on lavapipe), then fills unseen texels on the CPU like the server
//! (gutter dilation + push-pull). Like [`crate::viewport`], this is a GPU module: components call
//! [`backproject_views`] and never touch wgpu.
//!
//! Only the base colour is made here: the rest of the proposal's material - its
//! metallic-roughness map and its tangent-space normal map (`PbrMaterial::normal_texture`,
//! `normal_scale`) - comes with `mesh.glb`, and the texture panel hands that whole mesh with the
//! page's base colour to [`crate::viewport::set_asset_mesh`], so the viewport's renderer shades the
//! preview with the proposed relief (tangents are computed at upload, the same ones the GLB's
//! `TANGENT` holds).

use zeroscene_core::geom::mesh::{Mesh, Rgba8Image};
use zeroscene_core::texturing::backproject::{
    fill_unseen_push_pull, masked_psnr_rgb, ConditionConfig, TextureBackprojectConfig,
};
use zeroscene_core::texturing::views::View;
use zeroscene_core::texturing::{dilate_seen, GUTTER_TEXELS};
use zeroscene_gpu::backproject::GpuBackprojector;
use zeroscene_gpu::condition::{GpuConditionRenderer, GpuMesh};

/// What the page back-projected.
#[derive(Debug, Clone)]
pub struct PagePreview {
    /// The filled base-colour texture (alpha 255).
    pub base_color: Rgba8Image,
    /// Texels some view sees (confidence > 0).
    pub seen: Vec<bool>,
    /// Seen texels over the texels the mesh covers (as the server's `metrics.seen_fraction`).
    pub seen_fraction: f32,
}

impl PagePreview {
    /// PSNR (dB) against the server's base colour over the texels the page saw; `None` when the
    /// sizes differ or nothing was seen.
    pub fn psnr_against(&self, server: &Rgba8Image) -> Option<f64> {
        masked_psnr_rgb(&self.base_color, server, &self.seen)
    }
}

/// Back-projects `images` (one per view, each the view's size) onto `mesh`'s UV atlas of
/// `texture_size`² texels on the viewport's device.
///
/// # Errors
/// A message when WebGPU is not running, the inputs do not match, or the GPU work fails.
pub async fn backproject_views(
    mesh: &Mesh,
    views: &[View],
    images: &[Rgba8Image],
    texture_size: u32,
    config: &TextureBackprojectConfig,
) -> Result<PagePreview, String> {
    let (device, queue) = crate::viewport::gpu().ok_or("WebGPU is not running in this page")?;
    let gpu_mesh = GpuMesh::new(&device, mesh).map_err(|e| format!("mesh upload: {e}"))?;
    let targets = GpuConditionRenderer::new(&device)
        .render(&device, &queue, &gpu_mesh, views, &ConditionConfig::default())
        .map_err(|e| format!("condition maps: {e}"))?;
    let output = GpuBackprojector::new(&device)
        .run(&device, &queue, &gpu_mesh, &targets, views, images, texture_size, texture_size, config)
        .map_err(|e| format!("back-projection: {e}"))?;
    let mut result = output.read(&device, &queue).await.map_err(|e| format!("reading the texture back: {e}"))?;
    let seen: Vec<bool> = result.confidence.iter().map(|&c| c > 0.0).collect();
    // Covered texels: the CPU rasteriser of the same UV atlas (the GPU's stays on the GPU).
    let covered = zeroscene_core::texturing::backproject::rasterize_uv_atlas(mesh, texture_size, texture_size)
        .map(|a| a.covered.iter().filter(|&&c| c).count())
        .map_err(|e| format!("UV atlas: {e}"))?;
    let seen_fraction = seen.iter().filter(|&&s| s).count() as f32 / covered.max(1) as f32;
    dilate_seen(&mut result, GUTTER_TEXELS);
    let mut base_color = fill_unseen_push_pull(&result);
    for p in &mut base_color.pixels {
        p[3] = 255;
    }
    Ok(PagePreview { base_color, seen, seen_fraction })
}
