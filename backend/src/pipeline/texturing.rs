//! The texturing stages of a texture edit (paper Sec. 3.3) on the configured model roles: the
//! text-to-image role (or the procedural materials) as the view generator, the delight and
//! super-resolution roles as image stages, core's multi-view progressive generation and
//! confidence-weighted back-projection on the CPU or on zeroscene-gpu's kernels. Used by the
//! server's texture edits ([`super::texture_edit`]) and by `zeroscene texture`.

use std::sync::Arc;

use image::RgbImage;
use zeroscene_core::geom::mesh::{Mesh, Rgba8Image};
use zeroscene_core::texturing::materials::ProceduralMaterial;
use zeroscene_core::texturing::{
    texture_mesh_given, Backprojector, ConditionRenderer, CpuBackprojector, CpuConditionRenderer, GeneratorError,
    GivenView, ImageStage, ProceduralGenerator, TexturingConfig, TexturingError, TexturingEvent, TexturingResult,
    TexturingStages, ViewGenerator, ViewRequest,
};

use crate::models::comfyui::{request_images, to_rgba8};
use crate::models::{Delighter, SuperResolver, TextToImage};

/// A configured text-to-image role as a texturing generator.
pub struct RoleGenerator(pub Arc<dyn TextToImage>);

impl ViewGenerator for RoleGenerator {
    fn implementation(&self) -> String {
        self.0.implementation()
    }
    fn generate(&self, r: &ViewRequest<'_>) -> Result<Rgba8Image, GeneratorError> {
        let (condition, known, mask) = request_images(r);
        self.0
            .generate(r.prompt, &condition, Some((&known, &mask)))
            .map(|img| to_rgba8(&img))
            .map_err(|e| GeneratorError { implementation: self.0.implementation(), reason: e.to_string() })
    }
}

fn rgb_of(image: &Rgba8Image) -> RgbImage {
    RgbImage::from_fn(image.width, image.height, |x, y| {
        let p = image.get(x, y);
        image::Rgb([p[0], p[1], p[2]])
    })
}

fn with_alpha_of(rgb: &RgbImage, like: &Rgba8Image) -> Rgba8Image {
    let mut out = to_rgba8(rgb);
    if out.width == like.width && out.height == like.height {
        for (o, l) in out.pixels.iter_mut().zip(&like.pixels) {
            o[3] = l[3];
        }
    }
    out
}

/// The delight role as a texturing stage.
pub struct DelightStage(pub Arc<dyn Delighter>);

impl ImageStage for DelightStage {
    fn implementation(&self) -> String {
        self.0.implementation()
    }
    fn apply(&self, image: &Rgba8Image, _output_size: u32) -> Result<Rgba8Image, GeneratorError> {
        let out = self
            .0
            .delight(&rgb_of(image))
            .map_err(|e| GeneratorError { implementation: self.0.implementation(), reason: e.to_string() })?;
        Ok(with_alpha_of(&out, image))
    }
}

/// The super-resolution role as a texturing stage: upscale by the smallest integer factor that
/// reaches the size, then Lanczos to the exact size.
pub struct SuperResolutionStage(pub Arc<dyn SuperResolver>);

impl ImageStage for SuperResolutionStage {
    fn implementation(&self) -> String {
        self.0.implementation()
    }
    fn apply(&self, image: &Rgba8Image, output_size: u32) -> Result<Rgba8Image, GeneratorError> {
        let factor = output_size.div_ceil(image.width.max(1)).max(1);
        let up = self
            .0
            .upscale(&rgb_of(image), factor)
            .map_err(|e| GeneratorError { implementation: self.0.implementation(), reason: e.to_string() })?;
        let up = if up.dimensions() == (output_size, output_size) {
            up
        } else {
            image::imageops::resize(&up, output_size, output_size, image::imageops::FilterType::Lanczos3)
        };
        Ok(to_rgba8(&up))
    }
}

/// Runs the texturing of `mesh` with the configured roles.
///
/// # Errors
/// A failing stage.
pub fn texture_with_models(
    mesh: &Mesh,
    prompt: &str,
    models: &crate::models::Models,
    config: &TexturingConfig,
) -> anyhow::Result<TexturingResult> {
    Ok(texture_with_models_observed(mesh, prompt, models, config, &CpuBackprojector, &mut |_| true)?)
}

/// [`texture_with_models`] with an observer (each view as soon as it exists; `false` stops it,
/// see [`zeroscene_core::texturing::texture_mesh_observed`]): the server's texture edits.
///
/// # Errors
/// As [`texture_mesh_observed`].
pub fn texture_with_models_observed(
    mesh: &Mesh,
    prompt: &str,
    models: &crate::models::Models,
    config: &TexturingConfig,
    backprojector: &dyn Backprojector,
    observe: &mut dyn FnMut(TexturingEvent<'_>) -> bool,
) -> Result<TexturingResult, TexturingError> {
    texture_with_models_given(
        mesh,
        prompt,
        models,
        config,
        &TexturingKernels { backprojector, renderer: &CpuConditionRenderer },
        &[],
        observe,
    )
}

/// Where the condition maps and the back-projection of a texturing run: the CPU references or
/// zeroscene-gpu's kernels (`--device`).
pub struct TexturingKernels<'a> {
    pub backprojector: &'a dyn Backprojector,
    pub renderer: &'a dyn ConditionRenderer,
}

/// [`texture_with_models_observed`] with the user's pictures of some views
/// ([`zeroscene_core::texturing::texture_mesh_given`]).
///
/// # Errors
/// As [`texture_mesh_given`].
pub fn texture_with_models_given(
    mesh: &Mesh,
    prompt: &str,
    models: &crate::models::Models,
    config: &TexturingConfig,
    kernels: &TexturingKernels<'_>,
    given: &[GivenView],
    observe: &mut dyn FnMut(TexturingEvent<'_>) -> bool,
) -> Result<TexturingResult, TexturingError> {
    let size = mesh.bounds().map(|(lo, hi)| (hi - lo).length()).unwrap_or(1.0);
    let procedural = ProceduralGenerator { material: ProceduralMaterial::from_prompt(prompt, size) };
    let role = RoleGenerator(models.text_to_image.clone());
    let embedded = models.text_to_image.implementation().starts_with("embedded:");
    let generator: &dyn ViewGenerator = if embedded { &procedural } else { &role };
    let delight = DelightStage(models.delight.clone());
    let sr = SuperResolutionStage(models.super_resolution.clone());
    let stages = TexturingStages {
        generator,
        renderer: kernels.renderer,
        delight: if embedded { None } else { Some(&delight) },
        super_resolve: Some(&sr),
    };
    texture_mesh_given(mesh, prompt, &stages, kernels.backprojector, config, given, observe)
}

/// Puts the pipeline's maps on `mesh` as its glTF PBR material (factors 1, the maps carry the
/// values), computing normals when missing.
pub fn apply_textured_material(mesh: &mut Mesh, prompt: &str, result: &TexturingResult) {
    mesh.material.name = format!("texture: {}", prompt.chars().take(60).collect::<String>());
    mesh.material.base_color_factor = [1.0; 4];
    mesh.material.metallic_factor = 1.0;
    mesh.material.roughness_factor = 1.0;
    mesh.material.base_color_texture = Some(result.base_color.clone());
    mesh.material.metallic_roughness_texture = Some(result.metallic_roughness.clone());
    mesh.material.normal_texture = Some(result.normal.clone());
    if mesh.normals.len() != mesh.positions.len() {
        mesh.compute_normals();
    }
}
