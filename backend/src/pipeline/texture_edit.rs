//! Texture edits of one scene asset from a text prompt (paper Sec. 3.3): the server side of
//! `POST /api/scenes/{id}/objects/{object}/texture`. It runs the same progressive, mask-guided
//! pipeline as `zeroscene texture` ([`super::texturing::texture_with_models_observed`]) on
//! the asset's mesh in its own frame and proposes the result; the edit job (`crate::jobs`)
//! stores the files and applies the material only when the user accepts.
//!
//! What it produces:
//! - one `view-NN.png` per view, announced by a [`TextureEditEvent`] as soon as the view is
//!   generated (the composited image the next views were conditioned on, at the generation
//!   resolution, alpha 0 where the mesh is not seen);
//! - `base_color.png`, `metallic_roughness.png` (glTF packing, G roughness, B metallic),
//!   `normal.png` (tangent space), `mesh.glb` (the mesh in its own frame with UVs and the proposed
//!   PBR material, exported with `zeroscene_core::formats::gltf`) and `views.json` (the result's
//!   `views`);
//! - the result JSON of the API contract: `{object, prompt, status: "proposed", views: [...],
//!   texture_size, maps, mesh, metrics}`. Each view carries everything a client needs to
//!   back-project it on the GPU itself: `camera_from_object` and `world_from_camera` (row-major
//!   4x4, "world" = the mesh's own frame, OpenCV camera axes), intrinsics `fx fy cx cy`,
//!   `fov_y_deg`, `width`/`height`, `near_m`/`far_m`, `camera_position`, `weight`, and the
//!   back-projection settings in `backproject` (max angle, depth tolerance).
//!
//! User images: [`TextureEditParams::view_images`] gives the pictures of some views (the route
//! takes them as multipart parts; the job stores them as [`input_view_file_name`] files of the
//! edit, so a restarted server runs the edit again from them). Each is centre-cropped to the
//! view's aspect and resized to the generation resolution
//! ([`zeroscene_core::texturing::fit_view_image`]) and is that view's image where the mesh is
//! visible; the generator paints only the later views' unknown regions. Such a view's event and
//! JSON say `implementation` / `source` `user-image`. The prompt may be empty when every view
//! requested has a picture (the generator is never called; PBR values then use the default
//! material).
//!
//! Choices: the mesh is always re-unwrapped (chart atlas of `zeroscene_core::texturing::uv_atlas`): the
//! asset's own UVs map its photo crop and may overlap (relief meshes map front and back onto the
//! same crop), which back-projection cannot use. Views are generated at
//! `min(1024, texture_size)` pixels (paper: 1024) and super-resolved to `min(2048, 2 x that)`
//! (paper: 2K); the defaults (`texture_size` 2048, 10 views) are the paper's.

use zeroscene_api::edits::{
    BackprojectInfo, PbrMaps, ProposalStatus, TextureImplementations, TextureMetrics, TextureResult, ViewInfo,
};
use zeroscene_core::geom::mesh::{Mesh, Rgba8Image};
use zeroscene_core::scene::Asset;
use zeroscene_core::texturing::uv_atlas::{unwrap_uvs, UvAtlasConfig};
use zeroscene_core::texturing::views::{View, ViewSetConfig};
use zeroscene_core::texturing::{GivenView, TexturingConfig, TexturingError, TexturingEvent};

use super::scene_stages::StageError;
use super::types::{CancelToken, PipelineError};
use crate::models::{ModelError, Models};

/// What a texture edit runs with: the route's body ([`zeroscene_api::TextureParams`]) and the
/// user's pictures of views.
#[derive(Clone, Debug, serde::Deserialize)]
#[serde(from = "zeroscene_api::TextureParams")]
pub struct TextureEditParams {
    pub prompt: String,
    pub seed: u64,
    /// The first N of the paper's 10 views (default 10).
    pub views: Option<usize>,
    /// Side of the output textures (default 2048).
    pub texture_size: Option<u32>,
    /// The user's pictures of some views, used instead of generating them (see the module
    /// docs). Not part of the JSON body: the route reads them from multipart parts `view-NN`.
    pub view_images: Vec<GivenView>,
}

impl From<zeroscene_api::TextureParams> for TextureEditParams {
    fn from(p: zeroscene_api::TextureParams) -> Self {
        Self { prompt: p.prompt, seed: p.seed, views: p.views, texture_size: p.texture_size, view_images: Vec::new() }
    }
}

/// The implementation (and view `source`) named for a view that came from the user's picture.
pub const USER_IMAGE_IMPLEMENTATION: &str = "user-image";

/// File name of the user's picture for view `k` in the edit's folder (fitted to the view).
pub fn input_view_file_name(k: usize) -> String {
    format!("input-view-{k:02}.png")
}

/// Default texture side of an edit (texels).
pub const DEFAULT_TEXTURE_SIZE: u32 = 2048;
/// Smallest and largest texture side an edit accepts.
pub const TEXTURE_SIZE_RANGE: (u32, u32) = (64, 4096);
/// Longest prompt accepted (characters).
pub const MAX_PROMPT_CHARS: usize = 1000;
/// Generation resolution of the views (paper Sec. 4.1: 1024).
pub const VIEW_RESOLUTION: u32 = 1024;
/// Super-resolution target (paper Sec. 3.3: 2K).
pub const SUPER_RESOLUTION: u32 = 2048;

/// A bad request body (the route answers 422 with the message).
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum TextureEditParamsError {
    #[error("the prompt is empty")]
    EmptyPrompt,
    #[error("the prompt is longer than {MAX_PROMPT_CHARS} characters")]
    LongPrompt,
    #[error("views must be in 1..={max}, not {got}")]
    Views { got: usize, max: usize },
    #[error("texture_size must be in {}..={}, not {got}", TEXTURE_SIZE_RANGE.0, TEXTURE_SIZE_RANGE.1)]
    TextureSize { got: u32 },
    #[error("an image is given for view {index}, but the edit has views 0..{count}")]
    ViewIndex { index: usize, count: usize },
    #[error("two images are given for view {index}")]
    DuplicateView { index: usize },
}

impl TextureEditParams {
    /// Checks the request (call it in the route, before queueing, to answer 4xx).
    ///
    /// # Errors
    /// [`TextureEditParamsError`] with what is wrong.
    pub fn validate(&self) -> Result<(), TextureEditParamsError> {
        let given: Vec<usize> = self.view_images.iter().map(|g| g.view_index).collect();
        self.validate_with_views(&given)
    }

    /// The number of views the edit renders.
    pub fn view_count(&self) -> usize {
        self.views.unwrap_or_else(|| ViewSetConfig::default().directions.len())
    }

    /// [`Self::validate`] with `given` the indices of the views that have a user picture (the
    /// route checks them before decoding the pictures). The prompt may be empty only when every
    /// view has one.
    ///
    /// # Errors
    /// [`TextureEditParamsError`] with what is wrong.
    pub fn validate_with_views(&self, given: &[usize]) -> Result<(), TextureEditParamsError> {
        let max = ViewSetConfig::default().directions.len();
        if let Some(n) = self.views {
            if n == 0 || n > max {
                return Err(TextureEditParamsError::Views { got: n, max });
            }
        }
        let count = self.view_count();
        for (k, &index) in given.iter().enumerate() {
            if index >= count {
                return Err(TextureEditParamsError::ViewIndex { index, count });
            }
            if given[..k].contains(&index) {
                return Err(TextureEditParamsError::DuplicateView { index });
            }
        }
        let all_given = (0..count).all(|k| given.contains(&k));
        if self.prompt.trim().is_empty() && !all_given {
            return Err(TextureEditParamsError::EmptyPrompt);
        }
        if self.prompt.chars().count() > MAX_PROMPT_CHARS {
            return Err(TextureEditParamsError::LongPrompt);
        }
        if let Some(s) = self.texture_size {
            if !(TEXTURE_SIZE_RANGE.0..=TEXTURE_SIZE_RANGE.1).contains(&s) {
                return Err(TextureEditParamsError::TextureSize { got: s });
            }
        }
        Ok(())
    }

    /// The pipeline configuration: the paper's defaults, the requested views and texture size.
    pub fn config(&self) -> TexturingConfig {
        let texture_size = self.texture_size.unwrap_or(DEFAULT_TEXTURE_SIZE);
        let resolution = VIEW_RESOLUTION.min(texture_size);
        let mut views = ViewSetConfig { resolution, ..ViewSetConfig::default() };
        if let Some(n) = self.views {
            views.directions.truncate(n.max(1));
        }
        TexturingConfig {
            views,
            texture_size,
            super_resolution_size: Some(SUPER_RESOLUTION.min(2 * resolution)),
            seed: self.seed,
            ..TexturingConfig::default()
        }
    }
}

/// Progress of a texture edit. `file` is `(name, PNG bytes)` for each view as it is generated.
#[derive(Debug, Clone)]
pub struct TextureEditEvent {
    /// `uv_atlas`, `views`, `super_resolution`, `delight`, `backproject`, `pbr`, `export`.
    pub stage: String,
    /// 0..1 over the whole edit, non-decreasing.
    pub fraction: f32,
    pub message: String,
    pub implementation: Option<String>,
    pub file: Option<(String, Vec<u8>)>,
}

/// What a finished texture edit proposes.
#[derive(Debug, Clone)]
pub struct TextureEditOutput {
    /// The contract's result JSON (`status: "proposed"`).
    pub result: serde_json::Value,
    /// `base_color.png`, `metallic_roughness.png`, `normal.png`, `views.json`, `mesh.glb` and
    /// the `view-NN.png` files (also sent with their events).
    pub files: Vec<(String, Vec<u8>)>,
    /// The retextured mesh in the asset's own frame, with UVs and the PBR material.
    pub mesh: Mesh,
}

/// File name of view `k`.
pub fn view_file_name(k: usize) -> String {
    format!("view-{k:02}.png")
}

fn png(image: &Rgba8Image) -> Result<Vec<u8>, PipelineError> {
    let raw: Vec<u8> = image.pixels.iter().flatten().copied().collect();
    let img = image::RgbaImage::from_raw(image.width, image.height, raw).ok_or_else(|| {
        PipelineError::Encode(format!("image of {}x{} has {} pixels", image.width, image.height, image.pixels.len()))
    })?;
    crate::input::to_png(&image::DynamicImage::ImageRgba8(img)).map_err(|e| PipelineError::Encode(e.to_string()))
}

/// The contract's form of view `k`: its camera, file and how many pixels its generator painted;
/// `given` views (the user's picture) say `source` `user-image` and name their stored picture in
/// `user_image`, the others `source` `generator`.
pub fn view_info(k: usize, view: &View, generated_pixels: usize, given: bool) -> ViewInfo {
    ViewInfo::new(k, view, generated_pixels, given.then(|| input_view_file_name(k)))
}

fn stage_error(asset: &Asset, e: TexturingError) -> PipelineError {
    match e {
        TexturingError::Cancelled => PipelineError::Cancelled,
        TexturingError::Generator(g) => {
            PipelineError::Model(ModelError::Remote { service: g.implementation, reason: g.reason })
        }
        other => {
            PipelineError::Stage(StageError::Asset { object: asset.id.clone(), reason: format!("texturing: {other}") })
        }
    }
}

/// Runs a texture edit of `asset` (see the module docs).
///
/// # Errors
/// [`PipelineError::Cancelled`] when `cancel` is set (checked after every view and stage),
/// [`PipelineError::Stage`] for bad parameters or a mesh that cannot be textured (no triangles),
/// [`PipelineError::Model`] when the generator fails, [`PipelineError::Encode`] for PNG/GLB
/// encoding failures.
pub fn run_texture_edit(
    models: &Models,
    asset: &Asset,
    params: &TextureEditParams,
    cancel: &CancelToken,
    gpu: Option<&zeroscene_gpu::context::GpuContext>,
    on_event: &mut dyn FnMut(TextureEditEvent),
) -> Result<TextureEditOutput, PipelineError> {
    let bad = |reason: String| PipelineError::Stage(StageError::Asset { object: asset.id.clone(), reason });
    params.validate().map_err(|e| bad(e.to_string()))?;
    let config = params.config();
    let started = std::time::Instant::now();
    let mut emit = |stage: &str,
                    fraction: f32,
                    message: String,
                    implementation: Option<String>,
                    file: Option<(String, Vec<u8>)>| {
        on_event(TextureEditEvent { stage: stage.to_owned(), fraction, message, implementation, file });
    };
    cancel.check()?;
    if asset.mesh.triangle_count() == 0 {
        return Err(bad("the asset has no triangles to texture".to_owned()));
    }
    emit(
        "uv_atlas",
        0.0,
        format!("unwrapping {} triangles into a {}² atlas", asset.mesh.triangle_count(), config.texture_size),
        Some("core:uv_atlas".to_owned()),
        None,
    );
    let mut source = asset.mesh.clone();
    source.material = Default::default();
    source.uvs.clear();
    let atlas = unwrap_uvs(&source, &UvAtlasConfig { texture_size: config.texture_size, ..UvAtlasConfig::default() })
        .map_err(|e| bad(format!("UV unwrapping: {e}")))?;
    let mut mesh = atlas.mesh;
    if mesh.normals.len() != mesh.positions.len() {
        mesh.compute_normals();
    }
    cancel.check()?;
    let generator = if models.text_to_image.implementation().starts_with("embedded:") {
        format!(
            "embedded:procedural-{:?}",
            zeroscene_core::texturing::materials::ProceduralMaterial::from_prompt(&params.prompt, 1.0).kind
        )
        .to_lowercase()
    } else {
        models.text_to_image.implementation()
    };
    emit("uv_atlas", 0.1, format!("{} charts", atlas.chart_count), Some("core:uv_atlas".to_owned()), None);
    let mut encode_error = None;
    let mut view_files = Vec::new();
    let mut generated = Vec::new();
    let mut given_views = Vec::new();
    // With a GPU (`--device`), the condition maps and the back-projection run there.
    let gpu_stages = gpu.map(|g| {
        (
            zeroscene_gpu::backproject::GpuTexturingBackprojector::new(
                &g.device,
                &g.queue,
                config.condition,
                g.adapter_summary(),
            ),
            zeroscene_gpu::backproject::GpuTexturingConditions::new(&g.device, &g.queue),
        )
    });
    let kernels = match &gpu_stages {
        Some((b, r)) => super::texturing::TexturingKernels { backprojector: b, renderer: r },
        None => super::texturing::TexturingKernels {
            backprojector: &zeroscene_core::texturing::CpuBackprojector,
            renderer: &zeroscene_core::texturing::CpuConditionRenderer,
        },
    };
    let result = super::texturing::texture_with_models_given(
        &mesh,
        &params.prompt,
        models,
        &config,
        &kernels,
        &params.view_images,
        &mut |e| {
            if cancel.is_cancelled() {
                return false;
            }
            match e {
                TexturingEvent::View { index, count, image, mask, given, .. } => {
                    let name = view_file_name(index);
                    match png(image) {
                        Ok(bytes) => {
                            let painted = mask.iter().filter(|&&m| m).count();
                            generated.push(painted);
                            given_views.push(given);
                            view_files.push((name.clone(), bytes.clone()));
                            let (message, implementation) = match (given, painted) {
                            (false, _) => (format!("view {} of {count} generated ({painted} new pixels)", index + 1), generator.clone()),
                            (true, 0) => (format!("view {} of {count} from the user's image", index + 1), USER_IMAGE_IMPLEMENTATION.to_owned()),
                            (true, _) => (
                                format!("view {} of {count} from the user's image, {painted} transparent pixels generated", index + 1),
                                format!("{USER_IMAGE_IMPLEMENTATION}+{generator}"),
                            ),
                        };
                            emit(
                                "views",
                                0.1 + 0.7 * (index + 1) as f32 / count as f32,
                                message,
                                Some(implementation),
                                Some((name, bytes)),
                            );
                        }
                        Err(err) => {
                            encode_error = Some(err);
                            return false;
                        }
                    }
                }
                TexturingEvent::Stage(stage) => {
                    let fraction = match stage {
                        "super_resolution" | "delight" => 0.82,
                        "backproject" => 0.88,
                        _ => 0.94,
                    };
                    emit(stage, fraction, stage.replace('_', "-"), None, None);
                }
            }
            true
        },
    );
    if let Some(e) = encode_error {
        return Err(e);
    }
    let result = result.map_err(|e| stage_error(asset, e))?;
    cancel.check()?;
    super::texturing::apply_textured_material(&mut mesh, &params.prompt, &result);
    let proposed = Asset {
        id: asset.id.clone(),
        name: asset.name.clone(),
        kind: asset.kind,
        label: asset.label,
        mesh,
        camera_from_object: asset.camera_from_object,
    };
    let glb = zeroscene_core::formats::gltf::export_asset_glb(&proposed)
        .map_err(|e| PipelineError::Encode(format!("mesh.glb: {e}")))?;
    let views: Vec<ViewInfo> = result
        .views
        .iter()
        .enumerate()
        .map(|(k, v)| {
            view_info(k, v, generated.get(k).copied().unwrap_or(0), given_views.get(k).copied().unwrap_or(false))
        })
        .collect();
    let views_json = serde_json::to_vec_pretty(&views).map_err(|e| PipelineError::Encode(e.to_string()))?;
    let mut files = vec![
        ("base_color.png".to_owned(), png(&result.base_color)?),
        ("metallic_roughness.png".to_owned(), png(&result.metallic_roughness)?),
        ("normal.png".to_owned(), png(&result.normal)?),
        ("views.json".to_owned(), views_json),
        ("mesh.glb".to_owned(), glb),
    ];
    files.extend(view_files);
    let material = zeroscene_core::texturing::materials::ProceduralMaterial::from_prompt(&params.prompt, 1.0);
    let typed = TextureResult {
        object: asset.id.clone(),
        prompt: params.prompt.clone(),
        seed: params.seed,
        status: ProposalStatus::Proposed,
        views,
        texture_size: config.texture_size,
        view_resolution: config.views.resolution,
        super_resolution: config.super_resolution_size,
        backproject: BackprojectInfo {
            max_angle_deg: config.backproject.max_angle_deg,
            depth_tolerance_px: config.backproject.depth_tolerance_px,
        },
        maps: PbrMaps {
            base_color: "base_color.png".to_owned(),
            metallic_roughness: "metallic_roughness.png".to_owned(),
            normal: "normal.png".to_owned(),
        },
        mesh: "mesh.glb".to_owned(),
        views_file: "views.json".to_owned(),
        metrics: TextureMetrics {
            seen_fraction: result.seen_fraction,
            view_disagreement: result.view_disagreement,
            generated_pixels: generated.iter().sum::<usize>(),
            user_views: given_views.iter().enumerate().filter(|(_, &g)| g).map(|(k, _)| k).collect(),
            charts: atlas.chart_count,
            material: format!("{:?}", material.kind).to_lowercase(),
            implementations: TextureImplementations {
                generator: result.implementations.first().cloned(),
                delight: result.implementations.get(1).cloned(),
                super_resolution: result.implementations.get(2).cloned(),
                backproject: result.implementations.get(3).cloned(),
            },
            duration_ms: started.elapsed().as_millis() as u64,
        },
    };
    let result_json = serde_json::to_value(&typed).map_err(|e| PipelineError::Encode(e.to_string()))?;
    emit(
        "export",
        1.0,
        format!("proposed: {} views, {:.1} % of texels seen", result.views.len(), 100.0 * result.seen_fraction),
        None,
        None,
    );
    Ok(TextureEditOutput { result: result_json, files, mesh: proposed.mesh })
}

#[cfg(test)]
#[allow(clippy::unwrap_used, clippy::expect_used)]
mod tests {
    use super::*;
    use serde_json::json;
    use zeroscene_core::geom::pose::Similarity;
    use zeroscene_core::scene::AssetKind;

    fn asset() -> Asset {
        let mut mesh = Mesh::cuboid(glam::Vec3::new(0.05, 0.08, 0.04));
        mesh.material.base_color_factor = [0.2, 0.4, 0.9, 1.0];
        Asset {
            id: "object-1".to_owned(),
            name: "box".to_owned(),
            kind: AssetKind::Foreground,
            label: Some(1),
            mesh,
            camera_from_object: Similarity::new(glam::Quat::from_rotation_y(0.3), glam::Vec3::new(0.0, 0.0, 0.7), 1.0),
        }
    }

    fn small(views: usize) -> TextureEditParams {
        TextureEditParams {
            prompt: "red marble".to_owned(),
            seed: 3,
            views: Some(views),
            texture_size: Some(128),
            view_images: Vec::new(),
        }
    }

    #[test]
    fn views_arrive_in_order_and_the_files_decode() {
        let models = Models::embedded();
        let mut events = Vec::new();
        let out =
            run_texture_edit(&models, &asset(), &small(4), &CancelToken::default(), None, &mut |e| events.push(e))
                .unwrap();
        let view_events: Vec<&String> = events.iter().filter_map(|e| e.file.as_ref().map(|f| &f.0)).collect();
        assert_eq!(view_events, ["view-00.png", "view-01.png", "view-02.png", "view-03.png"]);
        for w in events.windows(2) {
            assert!(w[1].fraction >= w[0].fraction, "fractions go back: {} -> {}", w[0].fraction, w[1].fraction);
        }
        assert_eq!(events.last().map(|e| e.fraction), Some(1.0));
        for e in events.iter().filter(|e| e.file.is_some()) {
            let img = image::load_from_memory(&e.file.as_ref().unwrap().1).unwrap();
            assert_eq!((img.width(), img.height()), (128, 128));
        }
        let file =
            |n: &str| out.files.iter().find(|f| f.0 == n).map(|f| f.1.clone()).unwrap_or_else(|| panic!("{n} missing"));
        let base = image::load_from_memory(&file("base_color.png")).unwrap().to_rgb8();
        assert_eq!(base.dimensions(), (128, 128));
        // Red marble: the texture is red on average.
        let mean = base
            .pixels()
            .fold([0f64; 3], |a, p| [a[0] + f64::from(p[0]), a[1] + f64::from(p[1]), a[2] + f64::from(p[2])]);
        assert!(mean[0] > 1.3 * mean[1] && mean[0] > 1.3 * mean[2], "not red: {mean:?}");
        for n in ["metallic_roughness.png", "normal.png", "view-03.png"] {
            image::load_from_memory(&file(n)).unwrap();
        }
        let scene = zeroscene_core::formats::gltf::import_scene_glb(&file("mesh.glb")).unwrap();
        let m = &scene.assets[0].mesh;
        assert_eq!(m.uvs.len(), m.positions.len());
        assert!(
            m.material.base_color_texture.is_some()
                && m.material.metallic_roughness_texture.is_some()
                && m.material.normal_texture.is_some()
        );
        assert_eq!(out.mesh.positions.len(), m.positions.len());
        let r = &out.result;
        assert_eq!(r["status"], "proposed");
        assert_eq!(r["object"], "object-1");
        assert_eq!(r["texture_size"], 128);
        assert_eq!(r["maps"]["base_color"], "base_color.png");
        let views = r["views"].as_array().unwrap();
        assert_eq!(views.len(), 4);
        assert_eq!(views[0]["file"], "view-00.png");
        assert_eq!(views[0]["weight"], 1.0);
        assert_eq!(views[0]["width"], 128);
        let m: Vec<Vec<f64>> = serde_json::from_value(views[1]["world_from_camera"].clone()).unwrap();
        let p: Vec<f64> = serde_json::from_value(views[1]["camera_position"].clone()).unwrap();
        for k in 0..3 {
            assert!(
                (m[k][3] - p[k]).abs() < 1e-4,
                "world_from_camera is row-major with the camera position as translation"
            );
        }
        assert!(r["metrics"]["seen_fraction"].as_f64().unwrap() > 0.5);
        let json_views: serde_json::Value = serde_json::from_slice(&file("views.json")).unwrap();
        let names = |v: &serde_json::Value| v.as_array().unwrap().iter().map(|x| x["file"].clone()).collect::<Vec<_>>();
        assert_eq!(names(&json_views), names(&r["views"]));
    }

    #[test]
    fn cancellation_stops_after_the_current_view() {
        let models = Models::embedded();
        let cancel = CancelToken::default();
        let mut files = 0;
        let r = run_texture_edit(&models, &asset(), &small(6), &cancel, None, &mut |e| {
            if e.file.is_some() {
                files += 1;
                if files == 2 {
                    cancel.cancel();
                }
            }
        });
        assert!(matches!(r, Err(PipelineError::Cancelled)), "{r:?}");
        assert_eq!(files, 2, "no view is generated after cancelling");
    }

    #[test]
    fn bad_parameters_are_refused() {
        let p = |prompt: &str, views, size| TextureEditParams {
            prompt: prompt.to_owned(),
            seed: 0,
            views,
            texture_size: size,
            view_images: Vec::new(),
        };
        assert_eq!(p(" ", None, None).validate(), Err(TextureEditParamsError::EmptyPrompt));
        assert!(matches!(p("wood", Some(0), None).validate(), Err(TextureEditParamsError::Views { .. })));
        assert!(matches!(p("wood", Some(11), None).validate(), Err(TextureEditParamsError::Views { .. })));
        assert!(matches!(p("wood", None, Some(8)).validate(), Err(TextureEditParamsError::TextureSize { .. })));
        assert_eq!(p("wood", None, None).validate(), Ok(()));
        let c = p("wood", None, None).config();
        assert_eq!(
            (c.views.directions.len(), c.views.resolution, c.texture_size, c.super_resolution_size),
            (10, 1024, 2048, Some(2048))
        );
        let r = run_texture_edit(
            &Models::embedded(),
            &asset(),
            &p("", None, None),
            &CancelToken::default(),
            None,
            &mut |_| {},
        );
        assert!(matches!(r, Err(PipelineError::Stage(_))), "{r:?}");
        let params: TextureEditParams = serde_json::from_str(r#"{"prompt":"oak"}"#).unwrap();
        assert_eq!((params.seed, params.views, params.texture_size), (0, None, None));
        assert!(params.view_images.is_empty());
        // User pictures: indices inside the views, each once; an empty prompt needs them all.
        assert_eq!(p("wood", Some(3), None).validate_with_views(&[0, 2]), Ok(()));
        assert_eq!(
            p("wood", Some(3), None).validate_with_views(&[3]),
            Err(TextureEditParamsError::ViewIndex { index: 3, count: 3 })
        );
        assert_eq!(
            p("wood", None, None).validate_with_views(&[10]),
            Err(TextureEditParamsError::ViewIndex { index: 10, count: 10 })
        );
        assert_eq!(
            p("wood", Some(3), None).validate_with_views(&[1, 1]),
            Err(TextureEditParamsError::DuplicateView { index: 1 })
        );
        assert_eq!(p("", Some(2), None).validate_with_views(&[0]), Err(TextureEditParamsError::EmptyPrompt));
        assert_eq!(p("", Some(2), None).validate_with_views(&[1, 0]), Ok(()));
    }

    #[test]
    fn a_user_picture_is_view_zero_and_is_reported_as_such() {
        let models = Models::embedded();
        let mut params = small(3);
        params.view_images = vec![GivenView { view_index: 0, image: Rgba8Image::new(300, 200, [10, 200, 30, 255]) }];
        let mut events = Vec::new();
        let out = run_texture_edit(&models, &asset(), &params, &CancelToken::default(), None, &mut |e| events.push(e))
            .unwrap();
        let v0 = events.iter().find(|e| e.file.as_ref().is_some_and(|f| f.0 == "view-00.png")).unwrap();
        assert_eq!(v0.implementation.as_deref(), Some(USER_IMAGE_IMPLEMENTATION));
        let img = image::load_from_memory(&v0.file.as_ref().unwrap().1).unwrap().to_rgba8();
        let opaque: Vec<_> = img.pixels().filter(|p| p[3] == 255).collect();
        assert!(
            opaque.len() > 1000 && opaque.iter().all(|p| p.0 == [10, 200, 30, 255]),
            "{} opaque pixels",
            opaque.len()
        );
        let v1 = events.iter().find(|e| e.file.as_ref().is_some_and(|f| f.0 == "view-01.png")).unwrap();
        assert!(
            v1.implementation.as_deref().is_some_and(|i| i.starts_with("embedded:procedural")),
            "{:?}",
            v1.implementation
        );
        let views = out.result["views"].as_array().unwrap();
        assert_eq!((views[0]["source"].as_str(), views[0]["generated_pixels"].as_u64()), (Some("user-image"), Some(0)));
        assert_eq!(views[0]["user_image"], "input-view-00.png");
        assert_eq!(views[1]["source"], "generator");
        assert!(views[1].get("user_image").is_none());
        assert_eq!(out.result["metrics"]["user_views"], json!([0]));
        // A picture for a view the edit does not have is refused before anything runs.
        params.view_images[0].view_index = 3;
        let r = run_texture_edit(&models, &asset(), &params, &CancelToken::default(), None, &mut |_| {});
        assert!(matches!(r, Err(PipelineError::Stage(_))), "{r:?}");
    }
}
