//! Texture editing from a text prompt (paper Sec. 3.3): progressive, mask-guided multi-view
//! generation, then delighting, super-resolution, confidence-weighted back-projection into the
//! UV texture, filling of unseen texels and PBR maps.
//!
//! Over 700 lines only since the 120-column formatting: it is the one sequential pipeline
//! of Sec. 3.3 (generation, delight, super-resolution, back-projection, fill, PBR); its parts
//! already live in `views`, `backproject`, `materials`, `texels` and `uv_atlas`.
//!
//! The pipeline ([`texture_mesh`]):
//! 1. Render the 7-channel condition G (normal, position, depth edge) for the views of
//!    [`TexturingConfig::views`] with a [`ConditionRenderer`] (CPU reference:
//!    [`CpuConditionRenderer`]; a GPU one can be plugged in).
//! 2. View 0 is generated from its condition and the prompt. For each next view, the views
//!    generated so far are back-projected into UV space with the Sec. 3.3 confidence weights and
//!    that partial texture is rendered into the new view: a pixel is *known* when the texel it
//!    shows has confidence > 0. The mask of visible-but-unknown pixels goes to the generator with
//!    the known image; outside the mask its answer is replaced by the known projection
//!    (z = z_proj * m + z_gen * (1 - m) in image space, m = 1 where known).
//!    With `progressive = false` every view is generated independently (the paper's ablation).
//!    A view may instead come from the user ([`GivenView`], [`texture_mesh_given`]): their
//!    picture, fitted to the view ([`fit_view_image`]: centre-crop to the view's aspect, then
//!    resize), is that view's image wherever the mesh is visible in it (it wins over what earlier
//!    views projected there), so it is known to the later views and they are generated only
//!    where it did not reach. The generator is not called for a given view unless some visible
//!    pixels of the picture are transparent (alpha 0): only those are generated.
//! 3. Each view is delighted and super-resolved ([`ImageStage`]s; the backend plugs its roles
//!    in), then all views are back-projected at the super-resolved size, unseen texels are filled
//!    by push-pull, and metallic-roughness and normal maps are estimated ([`estimate_pbr_maps`]).
//!
//! The generator sees the views in the order of the view set (principal views first).

pub mod backproject;
pub mod materials;
mod texels;
pub mod uv_atlas;
pub mod views;

pub use texels::{dilate_seen, estimate_pbr_maps, view_disagreement, GUTTER_TEXELS};
use texels::{disagreement_of, to_u8};

use crate::geom::mesh::{Mesh, Rgba8Image};
use crate::texturing::backproject::{
    backproject, fill_unseen_push_pull, rasterize_uv_atlas, render_conditions, BackprojectError, BackprojectResult,
    ConditionConfig, ConditionMaps, TexelAtlas, TextureBackprojectConfig, ViewImage,
};
use crate::texturing::materials::ProceduralMaterial;
use crate::texturing::views::{default_views, View, ViewError, ViewSetConfig};
use glam::Vec2;
use serde::{Deserialize, Serialize};

/// What a generator is asked for one view.
#[derive(Debug, Clone, Copy)]
pub struct ViewRequest<'a> {
    /// Index of the view in the view set.
    pub view_index: usize,
    pub view: &'a View,
    /// The condition G of the view (plus depth and UV).
    pub condition: &'a ConditionMaps,
    /// The known views projected into this one (alpha 255 where known, 0 elsewhere).
    pub known: &'a Rgba8Image,
    /// True where the generator must paint: covered by the mesh and not known.
    pub mask: &'a [bool],
    pub prompt: &'a str,
    pub seed: u64,
}

/// A generator failed.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("{implementation}: {reason}")]
pub struct GeneratorError {
    pub implementation: String,
    pub reason: String,
}

/// The text-to-image role as the texturing pipeline uses it.
pub trait ViewGenerator {
    fn implementation(&self) -> String;
    /// An image of the view's size. Only the pixels inside `request.mask` are used.
    ///
    /// # Errors
    /// [`GeneratorError`] when generation fails.
    fn generate(&self, request: &ViewRequest<'_>) -> Result<Rgba8Image, GeneratorError>;
}

/// Renders condition maps (CPU reference or GPU).
pub trait ConditionRenderer {
    /// # Errors
    /// As [`render_conditions`].
    fn render(&self, mesh: &Mesh, view: &View, config: &ConditionConfig) -> Result<ConditionMaps, BackprojectError>;
}

/// [`render_conditions`], the CPU reference.
#[derive(Debug, Clone, Copy, Default)]
pub struct CpuConditionRenderer;

impl ConditionRenderer for CpuConditionRenderer {
    fn render(&self, mesh: &Mesh, view: &View, config: &ConditionConfig) -> Result<ConditionMaps, BackprojectError> {
        render_conditions(mesh, view, config)
    }
}

/// Confidence-weighted back-projection of views into a UV atlas (paper Sec. 3.3): the CPU
/// reference [`CpuBackprojector`], or a GPU one (`zeroscene_gpu::backproject::GpuTexturingBackprojector`).
pub trait Backprojector {
    fn implementation(&self) -> String;
    /// As [`backproject()`]: `mesh` is the mesh `atlas` was rasterised from (a GPU implementation
    /// rasterises both itself); each view's `maps` have the view's image size.
    ///
    /// # Errors
    /// As [`backproject()`].
    fn backproject(
        &self,
        mesh: &Mesh,
        atlas: &TexelAtlas,
        views: &[ViewImage<'_>],
        config: &TextureBackprojectConfig,
    ) -> Result<BackprojectResult, BackprojectError>;
}

/// [`backproject()`], the CPU reference.
#[derive(Debug, Clone, Copy, Default)]
pub struct CpuBackprojector;

impl Backprojector for CpuBackprojector {
    fn implementation(&self) -> String {
        "core:cpu".to_owned()
    }
    fn backproject(
        &self,
        _mesh: &Mesh,
        atlas: &TexelAtlas,
        views: &[ViewImage<'_>],
        config: &TextureBackprojectConfig,
    ) -> Result<BackprojectResult, BackprojectError> {
        backproject(atlas, views, config)
    }
}

/// An image-to-image stage (delighting, super-resolution).
pub trait ImageStage {
    fn implementation(&self) -> String;
    /// `output_size`: the side the result must have (square views).
    ///
    /// # Errors
    /// [`GeneratorError`] when the stage fails.
    fn apply(&self, image: &Rgba8Image, output_size: u32) -> Result<Rgba8Image, GeneratorError>;
}

/// Bilinear resampling: the super-resolution used when no stage is given.
#[derive(Debug, Clone, Copy, Default)]
pub struct BilinearResize;

impl ImageStage for BilinearResize {
    fn implementation(&self) -> String {
        "core:bilinear".to_owned()
    }
    fn apply(&self, image: &Rgba8Image, output_size: u32) -> Result<Rgba8Image, GeneratorError> {
        Ok(resize_bilinear(image, output_size, output_size))
    }
}

/// Bilinear resampling of an RGBA8 image (pixel centres aligned).
pub fn resize_bilinear(image: &Rgba8Image, width: u32, height: u32) -> Rgba8Image {
    let mut out = Rgba8Image::new(width, height, [0; 4]);
    if image.width == 0 || image.height == 0 {
        return out;
    }
    for y in 0..height {
        for x in 0..width {
            let uv = Vec2::new((x as f32 + 0.5) / width as f32, (y as f32 + 0.5) / height as f32);
            let c = image.sample_bilinear(uv);
            out.set(x, y, c.map(|v| v.round().clamp(0.0, 255.0) as u8));
        }
    }
    out
}

/// The embedded generator: a procedural solid material evaluated at the condition's position
/// channels (view-consistent by construction, see [`crate::texturing::materials`]).
#[derive(Debug, Clone, Copy)]
pub struct ProceduralGenerator {
    pub material: ProceduralMaterial,
}

impl ViewGenerator for ProceduralGenerator {
    fn implementation(&self) -> String {
        format!("embedded:procedural-{:?}", self.material.kind).to_lowercase()
    }
    fn generate(&self, r: &ViewRequest<'_>) -> Result<Rgba8Image, GeneratorError> {
        let c = r.condition;
        let mut out = Rgba8Image::new(c.width, c.height, [0, 0, 0, 0]);
        for (i, px) in out.pixels.iter_mut().enumerate() {
            if c.depth[i] > 0.0 {
                let a = self.material.albedo(c.position[i]);
                *px = [to_u8(a[0]), to_u8(a[1]), to_u8(a[2]), 255];
            }
        }
        Ok(out)
    }
}

/// Decodes a PNG or JPEG view image (e.g. a texture edit's `view-NN.png`) into RGBA8.
///
/// # Errors
/// A message when the bytes are not a readable image.
pub fn decode_view_image(bytes: &[u8]) -> Result<Rgba8Image, String> {
    let img = image::load_from_memory(bytes).map_err(|e| format!("not a readable image: {e}"))?.to_rgba8();
    let (width, height) = img.dimensions();
    let pixels = img.pixels().map(|p| p.0).collect();
    Ok(Rgba8Image { width, height, pixels })
}

/// Settings of the texturing pipeline (paper Sec. 3.3).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TexturingConfig {
    /// The cameras: default the paper's 10 views (6 principal, weight 1; 4 oblique, weight 0.1)
    /// at 1024 px, the generation resolution.
    pub views: ViewSetConfig,
    pub condition: ConditionConfig,
    /// Confidence: cos(angle), zero beyond 60 deg (paper), zero on depth edges, x view weight.
    pub backproject: TextureBackprojectConfig,
    /// Side of the output textures (texels).
    pub texture_size: u32,
    /// Side the views are super-resolved to before back-projection (paper: 2K with Real-ESRGAN);
    /// `None` or a size not above the view resolution skips the stage.
    pub super_resolution_size: Option<u32>,
    /// Mask-guided progressive generation (paper); `false` generates every view independently.
    pub progressive: bool,
    pub seed: u64,
    /// Strength of the bump-to-normal conversion (height = luminance 0..1, per texel).
    pub normal_strength: f32,
}

impl Default for TexturingConfig {
    fn default() -> Self {
        Self {
            views: ViewSetConfig::default(),
            condition: ConditionConfig::default(),
            backproject: TextureBackprojectConfig::default(),
            texture_size: 2048,
            super_resolution_size: Some(2048),
            progressive: true,
            seed: 0,
            normal_strength: 2.0,
        }
    }
}

/// The stages the caller plugs in (the backend's roles).
#[derive(Clone, Copy)]
pub struct TexturingStages<'a> {
    pub generator: &'a dyn ViewGenerator,
    pub renderer: &'a dyn ConditionRenderer,
    /// `None`: no delighting.
    pub delight: Option<&'a dyn ImageStage>,
    /// `None`: [`BilinearResize`].
    pub super_resolve: Option<&'a dyn ImageStage>,
}

/// What the pipeline produced.
#[derive(Debug, Clone, PartialEq)]
pub struct TexturingResult {
    pub base_color: Rgba8Image,
    /// glTF packing: G = roughness, B = metallic.
    pub metallic_roughness: Rgba8Image,
    /// Tangent-space normal map.
    pub normal: Rgba8Image,
    pub views: Vec<View>,
    /// The composited view images at the generation resolution (before delight / SR).
    pub view_images: Vec<Rgba8Image>,
    /// The mask each view's generator was given.
    pub masks: Vec<Vec<bool>>,
    /// Fraction of covered texels seen by a view.
    pub seen_fraction: f32,
    /// Mean per-texel standard deviation (0..1 RGB) of the views' colours over texels seen by at
    /// least two views: the multi-view consistency measure of the ablation.
    pub view_disagreement: f32,
    /// Implementations that ran: generator, delight, super-resolution, back-projection.
    pub implementations: Vec<String>,
}

/// Errors of the texturing pipeline.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum TexturingError {
    #[error(transparent)]
    Views(#[from] ViewError),
    #[error(transparent)]
    Backproject(#[from] BackprojectError),
    #[error(transparent)]
    Generator(#[from] GeneratorError),
    #[error("generator answered a {got_width}x{got_height} image for a {width}x{height} view")]
    GeneratorSize { width: u32, height: u32, got_width: u32, got_height: u32 },
    #[error("bad configuration: {0}")]
    BadConfig(&'static str),
    /// A [`GivenView`] for a view the configuration does not have, or two for the same view.
    #[error("an image is given for view {index}, but the views are 0..{count} (each at most once)")]
    GivenView { index: usize, count: usize },
    /// The observer of [`texture_mesh_observed`] asked to stop.
    #[error("cancelled")]
    Cancelled,
}

/// What [`texture_mesh_observed`] reports while it runs.
#[derive(Debug, Clone, Copy)]
pub enum TexturingEvent<'a> {
    /// View `index` of `count` is generated and composited (the image the later views see;
    /// before delighting and super-resolution), with the mask its generator was given.
    /// `given`: the image came from the user ([`GivenView`]), not (only) from the generator.
    View { index: usize, count: usize, view: &'a View, image: &'a Rgba8Image, mask: &'a [bool], given: bool },
    /// A later stage starts: `delight`, `super_resolution`, `backproject`, `pbr`.
    Stage(&'static str),
}

/// A view image the user gives instead of having it generated (paper Sec. 3.3's first view is
/// usually the one a user has a picture of: the front).
#[derive(Debug, Clone, PartialEq)]
pub struct GivenView {
    /// Index of the view in the view set.
    pub view_index: usize,
    /// Any size: fitted to the view with [`fit_view_image`]. Alpha 0 marks pixels to generate.
    pub image: Rgba8Image,
}

/// Fits a picture to a `width` x `height` view: the largest centred crop with the view's aspect
/// ratio (nothing is stretched, the borders of the longer side are cut), resized with a
/// triangle filter (area-averaging when shrinking). An image of the right size is returned as is.
pub fn fit_view_image(image: &Rgba8Image, width: u32, height: u32) -> Rgba8Image {
    if (image.width, image.height) == (width, height)
        || image.width == 0
        || image.height == 0
        || width == 0
        || height == 0
    {
        return if (image.width, image.height) == (width, height) {
            image.clone()
        } else {
            Rgba8Image::new(width, height, [0; 4])
        };
    }
    // Crop: keep the full extent of the side that limits, centre the other.
    let (iw, ih) = (u64::from(image.width), u64::from(image.height));
    let (cw, ch) = if iw * u64::from(height) > ih * u64::from(width) {
        (((ih * u64::from(width)) / u64::from(height)).max(1), ih)
    } else {
        (iw, ((iw * u64::from(height)) / u64::from(width)).max(1))
    };
    let (x0, y0) = ((iw - cw) / 2, (ih - ch) / 2);
    let raw: Vec<u8> = image.pixels.iter().flatten().copied().collect();
    let Some(full) = image::RgbaImage::from_raw(image.width, image.height, raw) else {
        return Rgba8Image::new(width, height, [0; 4]);
    };
    let crop = image::imageops::crop_imm(&full, x0 as u32, y0 as u32, cw as u32, ch as u32).to_image();
    let out = image::imageops::resize(&crop, width, height, image::imageops::FilterType::Triangle);
    Rgba8Image { width, height, pixels: out.pixels().map(|p| p.0).collect() }
}

/// Confidence-weighted colour sums over the atlas texels.
struct Accumulator {
    sum: Vec<[f32; 4]>,
    conf: Vec<f32>,
}

impl Accumulator {
    fn new(n: usize) -> Self {
        Self { sum: vec![[0.0; 4]; n], conf: vec![0.0; n] }
    }
    fn add(&mut self, r: &BackprojectResult) {
        for i in 0..self.conf.len() {
            let c = r.confidence[i];
            if c > 0.0 {
                for k in 0..4 {
                    self.sum[i][k] += r.color[i][k] * c;
                }
                self.conf[i] += c;
            }
        }
    }
}

#[allow(clippy::needless_range_loop)] // parallel per-pixel arrays
/// Projects the known texture into a view: per covered pixel, the texel its UV falls in; known
/// when that texel has confidence > 0. Returns the known image (alpha 255 where known) and the
/// mask of covered-but-unknown pixels.
pub fn project_known(
    maps: &ConditionMaps,
    texture: &[[f32; 4]],
    confidence: &[f32],
    texture_width: u32,
    texture_height: u32,
) -> (Rgba8Image, Vec<bool>) {
    let mut known = Rgba8Image::new(maps.width, maps.height, [0, 0, 0, 0]);
    let mut mask = vec![false; maps.depth.len()];
    let (tw, th) = (texture_width as f32, texture_height as f32);
    for i in 0..maps.depth.len() {
        if maps.depth[i] <= 0.0 {
            continue;
        }
        let uv = maps.uv[i];
        let tx = ((uv.x * tw).floor().max(0.0) as u32).min(texture_width - 1);
        let ty = ((uv.y * th).floor().max(0.0) as u32).min(texture_height - 1);
        let t = (ty * texture_width + tx) as usize;
        if confidence[t] > 0.0 {
            let c = texture[t];
            known.pixels[i] = [to_u8(c[0]), to_u8(c[1]), to_u8(c[2]), 255];
        } else {
            mask[i] = true;
        }
    }
    (known, mask)
}

/// Runs the pipeline on `mesh` (which must have UVs; see [`crate::texturing::uv_atlas::unwrap_uvs`]).
///
/// # Errors
/// [`TexturingError`] when the mesh, the configuration or a stage fails.
pub fn texture_mesh(
    mesh: &Mesh,
    prompt: &str,
    stages: &TexturingStages<'_>,
    config: &TexturingConfig,
) -> Result<TexturingResult, TexturingError> {
    texture_mesh_observed(mesh, prompt, stages, config, &mut |_| true)
}

#[allow(clippy::needless_range_loop)] // parallel per-pixel arrays
/// [`texture_mesh`], reporting each view as soon as it exists and each later stage to
/// `observe`; when `observe` answers `false` the pipeline stops with
/// [`TexturingError::Cancelled`] (the server's cancellation).
///
/// # Errors
/// As [`texture_mesh`], and [`TexturingError::Cancelled`].
pub fn texture_mesh_observed(
    mesh: &Mesh,
    prompt: &str,
    stages: &TexturingStages<'_>,
    config: &TexturingConfig,
    observe: &mut dyn FnMut(TexturingEvent<'_>) -> bool,
) -> Result<TexturingResult, TexturingError> {
    texture_mesh_with(mesh, prompt, stages, &CpuBackprojector, config, observe)
}

#[allow(clippy::needless_range_loop)] // parallel per-pixel arrays
/// [`texture_mesh_observed`] with the back-projection done by `backprojector` (every
/// back-projection of the pipeline: the progressive known texture, the final texture and the
/// per-view textures of the disagreement measure).
///
/// # Errors
/// As [`texture_mesh_observed`].
pub fn texture_mesh_with(
    mesh: &Mesh,
    prompt: &str,
    stages: &TexturingStages<'_>,
    backprojector: &dyn Backprojector,
    config: &TexturingConfig,
    observe: &mut dyn FnMut(TexturingEvent<'_>) -> bool,
) -> Result<TexturingResult, TexturingError> {
    texture_mesh_given(mesh, prompt, stages, backprojector, config, &[], observe)
}

#[allow(clippy::needless_range_loop)] // parallel per-pixel arrays
/// [`texture_mesh_with`] where the user gives the images of some views ([`GivenView`], see the
/// module docs): a given view's picture is fitted to the view and used wherever the mesh is
/// visible in it (its mask is empty and the generator is not called, unless the picture has
/// transparent visible pixels, which alone are generated); the later views' masks exclude what
/// it covers. Delighting, super-resolution and back-projection treat it like any view.
///
/// # Errors
/// As [`texture_mesh_with`], and [`TexturingError::GivenView`] for an index outside the views or
/// given twice.
pub fn texture_mesh_given(
    mesh: &Mesh,
    prompt: &str,
    stages: &TexturingStages<'_>,
    backprojector: &dyn Backprojector,
    config: &TexturingConfig,
    given: &[GivenView],
    observe: &mut dyn FnMut(TexturingEvent<'_>) -> bool,
) -> Result<TexturingResult, TexturingError> {
    let mut go = |e: TexturingEvent<'_>| if observe(e) { Ok(()) } else { Err(TexturingError::Cancelled) };
    let count = config.views.directions.len();
    for (k, g) in given.iter().enumerate() {
        if g.view_index >= count || given[..k].iter().any(|o| o.view_index == g.view_index) {
            return Err(TexturingError::GivenView { index: g.view_index, count });
        }
    }
    if mesh.uvs.len() != mesh.positions.len() {
        return Err(BackprojectError::NoUvs.into());
    }
    if config.texture_size == 0 || config.texture_size > crate::texturing::backproject::MAX_SIDE {
        return Err(TexturingError::BadConfig("texture_size must be in 1..=16384"));
    }
    if config.views.directions.is_empty() {
        return Err(TexturingError::BadConfig("at least one view is needed"));
    }
    let (lo, hi) = mesh.bounds().ok_or(ViewError::BadBounds)?;
    let views = default_views(&config.views, lo, hi)?;
    let maps: Vec<ConditionMaps> =
        views.iter().map(|v| stages.renderer.render(mesh, v, &config.condition)).collect::<Result<_, _>>()?;
    let ts = config.texture_size;
    let atlas = rasterize_uv_atlas(mesh, ts, ts)?;
    let n_tex = atlas.position.len();
    let mut acc = Accumulator::new(n_tex);
    let mut view_images = Vec::with_capacity(views.len());
    let mut masks = Vec::with_capacity(views.len());
    for (k, (view, m)) in views.iter().zip(&maps).enumerate() {
        let (known, mask) = if config.progressive {
            let color: Vec<[f32; 4]> = acc
                .sum
                .iter()
                .zip(&acc.conf)
                .map(|(s, &c)| if c > 0.0 { s.map(|v| v / c) } else { [0.0; 4] })
                .collect();
            project_known(m, &color, &acc.conf, ts, ts)
        } else {
            (Rgba8Image::new(m.width, m.height, [0, 0, 0, 0]), m.depth.iter().map(|&d| d > 0.0).collect())
        };
        let user = given.iter().find(|g| g.view_index == k).map(|g| fit_view_image(&g.image, m.width, m.height));
        // A given view: its opaque pixels are known wherever the mesh is visible; only its
        // transparent visible pixels (if any) are left to the generator.
        let (known, mask) = match &user {
            Some(u) => {
                let mut known = known;
                let mut mask = mask;
                for i in 0..mask.len() {
                    if m.depth[i] <= 0.0 {
                        continue;
                    }
                    // Transparent pixels keep what the view had: known, or in the mask.
                    if u.pixels[i][3] > 0 {
                        let p = u.pixels[i];
                        known.pixels[i] = [p[0], p[1], p[2], 255];
                        mask[i] = false;
                    }
                }
                (known, mask)
            }
            None => (known, mask),
        };
        let mut image = if user.is_some() && !mask.iter().any(|&b| b) {
            Rgba8Image::new(m.width, m.height, [0, 0, 0, 0])
        } else {
            let request = ViewRequest {
                view_index: k,
                view,
                condition: m,
                known: &known,
                mask: &mask,
                prompt,
                seed: config.seed.wrapping_add(k as u64),
            };
            let generated = stages.generator.generate(&request)?;
            if generated.width != m.width || generated.height != m.height || generated.pixels.len() != m.depth.len() {
                return Err(TexturingError::GeneratorSize {
                    width: m.width,
                    height: m.height,
                    got_width: generated.width,
                    got_height: generated.height,
                });
            }
            generated
        };
        // Outside the mask, the known projection (and the user's picture) wins.
        for i in 0..mask.len() {
            if !mask[i] && known.pixels[i][3] == 255 {
                image.pixels[i] = known.pixels[i];
            }
        }
        if config.progressive {
            acc.add(&backprojector.backproject(
                mesh,
                &atlas,
                &[ViewImage { view, maps: m, image: &image }],
                &config.backproject,
            )?);
        }
        go(TexturingEvent::View {
            index: k,
            count: views.len(),
            view,
            image: &image,
            mask: &mask,
            given: user.is_some(),
        })?;
        view_images.push(image);
        masks.push(mask);
    }
    // Delight and super-resolve, then back-project every view at the final size.
    let res = config.views.resolution;
    let sr = config.super_resolution_size.filter(|&s| s > res);
    let bilinear = BilinearResize;
    let upscale: &dyn ImageStage = stages.super_resolve.unwrap_or(&bilinear);
    let mut implementations = vec![stages.generator.implementation()];
    implementations.push(stages.delight.map(|d| d.implementation()).unwrap_or_else(|| "none".to_owned()));
    implementations.push(if sr.is_some() { upscale.implementation() } else { "none".to_owned() });
    implementations.push(backprojector.implementation());
    if sr.is_some() {
        go(TexturingEvent::Stage("super_resolution"))?;
    }
    let (final_views, final_maps) = match sr {
        Some(s) => {
            let cfg = ViewSetConfig { resolution: s, ..config.views.clone() };
            let v = default_views(&cfg, lo, hi)?;
            let m: Vec<ConditionMaps> =
                v.iter().map(|v| stages.renderer.render(mesh, v, &config.condition)).collect::<Result<_, _>>()?;
            (v, m)
        }
        None => (views.clone(), maps.clone()),
    };
    let mut final_images = Vec::with_capacity(views.len());
    if stages.delight.is_some() {
        go(TexturingEvent::Stage("delight"))?;
    }
    for img in &view_images {
        let mut im = match stages.delight {
            Some(d) => d.apply(img, res)?,
            None => img.clone(),
        };
        if let Some(s) = sr {
            im = upscale.apply(&im, s)?;
        }
        if im.width != final_maps[0].width || im.height != final_maps[0].height {
            return Err(TexturingError::GeneratorSize {
                width: final_maps[0].width,
                height: final_maps[0].height,
                got_width: im.width,
                got_height: im.height,
            });
        }
        final_images.push(im);
        if sr.is_some() || stages.delight.is_some() {
            // Once per image: lets the observer cancel between images.
            go(TexturingEvent::Stage(if sr.is_some() { "super_resolution" } else { "delight" }))?;
        }
    }
    go(TexturingEvent::Stage("backproject"))?;
    let inputs: Vec<ViewImage<'_>> = final_views
        .iter()
        .zip(&final_maps)
        .zip(&final_images)
        .map(|((view, maps), image)| ViewImage { view, maps, image })
        .collect();
    let result = backprojector.backproject(mesh, &atlas, &inputs, &config.backproject)?;
    let per_view: Vec<_> = inputs
        .iter()
        .map(|v| backprojector.backproject(mesh, &atlas, &[*v], &config.backproject))
        .collect::<Result<_, _>>()?;
    let view_disagreement = disagreement_of(&per_view, atlas.position.len());
    let covered = atlas.covered.iter().filter(|&&c| c).count().max(1);
    let seen_fraction = result.confidence.iter().filter(|&&c| c > 0.0).count() as f32 / covered as f32;
    let mut filled = result.clone();
    dilate_seen(&mut filled, GUTTER_TEXELS);
    let mut base_color = fill_unseen_push_pull(&filled);
    for px in &mut base_color.pixels {
        px[3] = 255;
    }
    go(TexturingEvent::Stage("pbr"))?;
    let object_size = (hi - lo).length();
    let (metallic_roughness, normal) = estimate_pbr_maps(
        &base_color,
        &atlas,
        &ProceduralMaterial::from_prompt(prompt, object_size),
        config.normal_strength,
    );
    Ok(TexturingResult {
        base_color,
        metallic_roughness,
        normal,
        views,
        view_images,
        masks,
        seen_fraction,
        view_disagreement,
        implementations,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use glam::Vec3;

    #[test]
    fn flat_albedo_gives_flat_normals_and_word_pbr() {
        let albedo = Rgba8Image::new(8, 8, [100, 100, 100, 255]);
        let atlas = TexelAtlas {
            width: 8,
            height: 8,
            position: vec![Vec3::ZERO; 64],
            normal: vec![Vec3::Z; 64],
            covered: vec![true; 64],
        };
        let m = ProceduralMaterial::from_prompt("gold metal", 1.0);
        let (mr, n) = estimate_pbr_maps(&albedo, &atlas, &m, 2.0);
        assert!(n.pixels.iter().all(|p| p[0] == 128 && p[1] == 128 && p[2] == 255));
        assert!(mr.pixels.iter().all(|p| p[2] == 255 && p[1] == to_u8(0.3)));
        // A ramp rising along +x tilts the normals towards -x.
        let mut ramp = albedo.clone();
        for y in 0..8 {
            for x in 0..8 {
                ramp.set(x, y, [(x * 30) as u8; 4]);
            }
        }
        let (_, n) = estimate_pbr_maps(&ramp, &atlas, &m, 2.0);
        assert!(n.get(4, 4)[0] < 120 && n.get(4, 4)[1] == 128);
    }
}
