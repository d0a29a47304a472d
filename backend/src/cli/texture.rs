//! `zeroscene texture MESH --prompt TEXT -o OUT.glb`: texture editing from a text prompt (paper
//! Sec. 3.3), headless. Loads the mesh (GLB, glTF, OBJ, PLY), unwraps UVs when it has none,
//! runs [`zeroscene_core::texturing::texture_mesh`] with the configured roles (text-to-image,
//! delight, super-resolution) and writes the base colour, metallic-roughness and normal textures
//! into a GLB. `--device gpu` does every back-projection of the pipeline with zeroscene-gpu's
//! kernels ([`zeroscene_gpu::backproject::GpuTexturingBackprojector`] through the
//! [`zeroscene_core::texturing::Backprojector`] trait) instead of the CPU reference.
//!
//! `--view-image INDEX=PATH` (repeatable) gives the user's picture for a view instead of
//! generating it ([`zeroscene_core::texturing::texture_mesh_given`]: centre-cropped to the view
//! and resized; the later views are generated only where it does not reach).
//!
//! Roles: `text_to_image` configured (ComfyUI, OpenAI-compatible, ONNX) is used through
//! [`crate::pipeline::texturing::RoleGenerator`]; otherwise the embedded procedural materials
//! ([`zeroscene_core::texturing::ProceduralGenerator`]). The procedural generator paints albedo
//! with no baked lighting, so the delight role runs only for real generators.

use std::path::{Path, PathBuf};

use anyhow::Context;
use zeroscene_core::formats::load_asset;
use zeroscene_core::geom::mesh::Mesh;
use zeroscene_core::geom::pose::Similarity;
use zeroscene_core::scene::{Asset, AssetKind};
use zeroscene_core::texturing::materials::ProceduralMaterial;
use zeroscene_core::texturing::uv_atlas::{has_usable_uvs, unwrap_uvs, UvAtlasConfig};
use zeroscene_core::texturing::views::ViewSetConfig;
use zeroscene_core::texturing::{
    Backprojector, ConditionRenderer, CpuBackprojector, CpuConditionRenderer, GivenView, TexturingConfig,
};

use crate::models::comfyui::to_rgba8;
use crate::pipeline::texturing::{apply_textured_material, texture_with_models_given, TexturingKernels};

#[derive(Debug, Clone, clap::Args)]
pub struct TextureArgs {
    /// The mesh (GLB, glTF, OBJ, PLY).
    pub mesh: PathBuf,
    /// What the texture should look like (material and colour words drive the embedded default).
    #[arg(long)]
    pub prompt: String,
    /// Output GLB.
    #[arg(short, long)]
    pub output: PathBuf,
    /// Number of views, the first N of the paper's 10 (6 principal, then 4 oblique).
    #[arg(long, default_value_t = 10)]
    pub views: usize,
    /// Generation resolution of each view (pixels).
    #[arg(long, default_value_t = 1024)]
    pub resolution: u32,
    /// Output texture size (texels).
    #[arg(long, default_value_t = 2048)]
    pub texture_size: u32,
    /// Super-resolve the views to this size before back-projection (paper: 2K); 0 = off.
    #[arg(long, default_value_t = 2048)]
    pub super_resolution: u32,
    /// Generate every view independently (the paper's ablation) instead of mask-guided progression.
    #[arg(long)]
    pub no_progressive: bool,
    /// Multiply positions by this factor first (e.g. 0.001 for meshes in millimetres).
    #[arg(long, default_value_t = 1.0)]
    pub scale: f32,
    /// Confidence is zero beyond this angle between normal and view direction (paper: 60).
    #[arg(long, default_value_t = 60.0)]
    pub max_angle_deg: f32,
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// The user's picture for a view, used instead of generating it: `INDEX=PATH` (view index
    /// 0..views, 0 = front; PNG or JPEG, centre-cropped to the view and resized). Repeatable.
    #[arg(long = "view-image", value_name = "INDEX=PATH")]
    pub view_image: Vec<String>,
    /// Back-projection device: `cpu` (the reference), `gpu` (zeroscene-gpu's kernels on
    /// whatever adapter wgpu finds; lavapipe without a GPU) or `auto` (a hardware GPU if any).
    #[arg(long, default_value = "cpu")]
    pub device: String,
    #[arg(long)]
    pub data_dir: Option<PathBuf>,
    #[arg(long)]
    pub models: Option<PathBuf>,
}

/// Reads files next to the mesh (MTL, textures); refuses absolute paths and `..`.
fn sibling_resolver(dir: &Path) -> impl Fn(&str) -> Result<Vec<u8>, String> + '_ {
    move |uri: &str| {
        let rel = Path::new(uri);
        if rel.is_absolute() || rel.components().any(|c| matches!(c, std::path::Component::ParentDir)) {
            return Err(format!("refusing {uri}"));
        }
        std::fs::read(dir.join(rel)).map_err(|e| format!("{uri}: {e}"))
    }
}

/// Loads a mesh file as one mesh (scaled), with UVs (unwrapped when missing).
///
/// # Errors
/// Unreadable files, point sets, meshes that cannot be unwrapped.
pub fn load_mesh_for_texturing(path: &Path, scale: f32, texture_size: u32) -> anyhow::Result<(Mesh, bool)> {
    let bytes = std::fs::read(path).with_context(|| format!("reading {}", path.display()))?;
    let name = path.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
    let dir = path.parent().map(Path::to_path_buf).unwrap_or_else(|| PathBuf::from("."));
    let resolver = sibling_resolver(&dir);
    let asset = load_asset(&bytes, &name, &resolver).with_context(|| format!("loading {}", path.display()))?;
    let mut mesh = asset.merged_mesh().with_context(|| format!("{} holds points, not a mesh", path.display()))?;
    if !(scale.is_finite() && scale > 0.0) {
        anyhow::bail!("--scale must be a positive number");
    }
    if scale != 1.0 {
        for p in &mut mesh.positions {
            *p *= scale;
        }
    }
    let unwrapped = !has_usable_uvs(&mesh);
    if unwrapped {
        let r = unwrap_uvs(&mesh, &UvAtlasConfig { texture_size, ..UvAtlasConfig::default() })?;
        mesh = r.mesh;
    }
    Ok((mesh, unwrapped))
}

/// The pipeline configuration from the arguments.
///
/// # Errors
/// Zero or too many views.
pub fn config_from_args(args: &TextureArgs) -> anyhow::Result<TexturingConfig> {
    let mut views = ViewSetConfig { resolution: args.resolution, ..ViewSetConfig::default() };
    if args.views == 0 || args.views > views.directions.len() {
        anyhow::bail!("--views must be in 1..={}", views.directions.len());
    }
    views.directions.truncate(args.views);
    let mut config = TexturingConfig {
        views,
        texture_size: args.texture_size,
        super_resolution_size: (args.super_resolution > 0).then_some(args.super_resolution),
        progressive: !args.no_progressive,
        seed: args.seed,
        ..TexturingConfig::default()
    };
    config.backproject.max_angle_deg = args.max_angle_deg;
    Ok(config)
}

/// Parses and loads the `--view-image INDEX=PATH` arguments (index checked against `views`).
///
/// # Errors
/// A malformed argument, an index outside the views or given twice, an unreadable image.
pub fn load_view_images(specs: &[String], views: usize) -> anyhow::Result<Vec<GivenView>> {
    let mut out: Vec<GivenView> = Vec::new();
    for spec in specs {
        let (index, path) =
            spec.split_once('=').with_context(|| format!("--view-image {spec:?}: expected INDEX=PATH"))?;
        let index: usize =
            index.trim().parse().with_context(|| format!("--view-image {spec:?}: the index must be a number"))?;
        if index >= views {
            anyhow::bail!("--view-image {spec:?}: view {index} is not among the {views} views (0..{views})");
        }
        if out.iter().any(|g| g.view_index == index) {
            anyhow::bail!("--view-image: view {index} is given twice");
        }
        let bytes = std::fs::read(path).with_context(|| format!("reading {path}"))?;
        let rgb = crate::input::decode_photo(&bytes, &crate::input::InputLimits::default())
            .with_context(|| format!("--view-image {path}"))?;
        out.push(GivenView { view_index: index, image: to_rgba8(&rgb) });
    }
    Ok(out)
}

/// # Errors
/// Bad input, model failures, or write failures, with a readable message.
pub fn run(args: TextureArgs) -> anyhow::Result<()> {
    let data_dir = args.data_dir.clone().unwrap_or_else(super::default_data_dir);
    let models = super::load_models(args.models.as_deref(), &data_dir)?;
    let config = config_from_args(&args)?;
    let given = load_view_images(&args.view_image, config.views.directions.len())?;
    let (mut mesh, unwrapped) = load_mesh_for_texturing(&args.mesh, args.scale, args.texture_size)?;
    let gpu = crate::compute::ComputeDevice::parse(&args.device)?.open("zeroscene texture")?;
    let gpu_bp = gpu.as_ref().map(|g| {
        zeroscene_gpu::backproject::GpuTexturingBackprojector::new(
            &g.device,
            &g.queue,
            config.condition,
            g.adapter_summary(),
        )
    });
    let backprojector: &dyn Backprojector = match &gpu_bp {
        Some(b) => b,
        None => &CpuBackprojector,
    };
    let started = std::time::Instant::now();
    let gpu_maps = gpu.as_ref().map(|g| zeroscene_gpu::backproject::GpuTexturingConditions::new(&g.device, &g.queue));
    let renderer: &dyn ConditionRenderer = match &gpu_maps {
        Some(r) => r,
        None => &CpuConditionRenderer,
    };
    let result = texture_with_models_given(
        &mesh,
        &args.prompt,
        &models,
        &config,
        &TexturingKernels { backprojector, renderer },
        &given,
        &mut |_| true,
    )?;
    let size = mesh.bounds().map(|(lo, hi)| (hi - lo).length()).unwrap_or(1.0);
    let material = ProceduralMaterial::from_prompt(&args.prompt, size);
    apply_textured_material(&mut mesh, &args.prompt, &result);
    let name = args.mesh.file_stem().map(|s| s.to_string_lossy().into_owned()).unwrap_or_else(|| "asset".to_owned());
    let asset = Asset {
        id: "object-0".to_owned(),
        name,
        kind: AssetKind::Foreground,
        label: None,
        mesh,
        camera_from_object: Similarity::IDENTITY,
    };
    let glb =
        zeroscene_core::formats::gltf::export_asset_glb(&asset).map_err(|e| anyhow::anyhow!("GLB export: {e}"))?;
    crate::jobs::store::write_atomic(&args.output, &glb)?;
    let masked: usize = result.masks.iter().map(|m| m.iter().filter(|&&b| b).count()).sum();
    println!(
        "textured {} ({}UVs) with {} [delight {}, super-resolution {}, back-projection {}]: material {:?} (metallic {}, roughness {:.2}), {} views ({} from the user's images), {} generated pixels, {:.1} % of texels seen, view disagreement {:.4}, {:.1} s",
        args.mesh.display(),
        if unwrapped { "unwrapped " } else { "own " },
        result.implementations[0],
        result.implementations[1],
        result.implementations[2],
        result.implementations[3],
        material.kind,
        material.metallic,
        material.roughness,
        result.views.len(),
        given.len(),
        masked,
        100.0 * result.seen_fraction,
        result.view_disagreement,
        started.elapsed().as_secs_f64()
    );
    println!("GLB: {}", args.output.display());
    Ok(())
}
