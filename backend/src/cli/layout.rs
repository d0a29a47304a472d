//! `zeroscene layout`: bring your own assets. Given an RGB-D frame, intrinsics, an instance label
//! image and one asset per label, fit each asset's pose {T, R, S} with the paper's layout
//! optimisation (`zeroscene_core::layout`) and write the poses (and optionally a posed GLB).
//!
//! ```text
//! zeroscene layout --image RGB.png --depth DEPTH.png --depth-scale METERS_PER_UNIT \
//!   --intrinsics fx,fy,cx,cy --labels LABELS.png --asset VALUE=PATH [--asset ...] \
//!   --out RESULT.json [--glb SCENE.glb] [--device cpu|gpu|auto] [--config layout.toml] \
//!   [--epochs N] [--iterations N] [--visibility-aware] [--paper]
//! ```
//!
//! The layout is the users' default (`LayoutConfig::user`: the paper's loss and schedule, then
//! the unbiased refinement of issue 19); `--paper` runs the paper's configuration exactly.
//!
//! RESULT.json: `{"objects": [{"label", "name", "camera_from_object" (4 rows of 4), "scale",
//! "loss", ...}]}`; `camera_from_object` maps asset-file points (own units) to OpenCV camera
//! metres. The optional `--config` file (TOML, or JSON by extension) has two optional tables,
//! `[layout]` (fields of `LayoutConfig`) and `[backproject]` (fields of `BackprojectConfig`);
//! flags override it.
//!
//! `--device gpu` runs every instance x every epoch as one batch on the GPU
//! (`zeroscene_gpu::layout`, same config and result types as the CPU reference) on whatever
//! adapter wgpu finds (lavapipe on a machine without a GPU; `WGPU_ADAPTER_NAME` /
//! `WGPU_BACKEND` choose); the visibility-aware option is CPU-only. RESULT.json then says
//! `"device": "gpu"` and names the adapter, and each object's `seconds` is the whole batch's.

use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::{bail, Context};
use glam::Vec3;
use serde::{Deserialize, Serialize};
use zeroscene_core::formats::{self, AssetGeometry};
use zeroscene_core::geom::camera::PinholeCamera;
use zeroscene_core::geom::depth::{backproject_mask, BackprojectConfig, DepthImage, LabelImage};
use zeroscene_core::geom::mesh::Mesh;
use zeroscene_core::geom::pointcloud::{median_spacing, PointSet};
use zeroscene_core::geom::sampling::sample_surface;
use zeroscene_core::layout::{
    optimize_layout, support_plane, LayoutConfig, LayoutControl, LayoutProblem, LayoutProgress, LayoutResult, Occlusion,
};
use zeroscene_core::scene::{Asset, AssetKind, Scene};

#[derive(Debug, Clone, clap::Args)]
pub struct LayoutArgs {
    /// The RGB photo (PNG/JPEG); its size must match the depth and label images.
    #[arg(long)]
    pub image: PathBuf,
    /// Depth map: single-channel 8- or 16-bit PNG, same size as the photo.
    #[arg(long)]
    pub depth: PathBuf,
    /// Metres per depth unit (e.g. 0.001 for millimetres).
    #[arg(long)]
    pub depth_scale: String,
    /// Intrinsics `fx,fy,cx,cy` in pixels.
    #[arg(long)]
    pub intrinsics: String,
    /// Instance labels: single-channel 8- or 16-bit PNG, one integer per instance, 0 = background.
    #[arg(long)]
    pub labels: PathBuf,
    /// `VALUE=PATH`: the asset (GLB, glTF, OBJ, PLY, or XYZ points) for label VALUE. Repeatable.
    #[arg(long = "asset", required = true)]
    pub assets: Vec<String>,
    /// Output JSON with one pose per asset.
    #[arg(long)]
    pub out: PathBuf,
    /// Also write the posed assets as one GLB (scene frame = input camera in glTF axes).
    #[arg(long)]
    pub glb: Option<PathBuf>,
    /// Compute device: `cpu` (the reference, one object after the other), `gpu` (all objects
    /// and restarts in one batch on the wgpu adapter found, e.g. lavapipe) or `auto` (a
    /// hardware GPU if there is one, else the CPU).
    #[arg(long, default_value = "cpu")]
    pub device: String,
    /// Config file (TOML, or JSON when it ends in .json) with `[layout]` and `[backproject]`.
    #[arg(long)]
    pub config: Option<PathBuf>,
    #[command(flatten)]
    pub overrides: LayoutOverrides,
}

/// Flags that override the layout config (shared with `zeroscene eval`).
#[derive(Debug, Clone, Default, clap::Args)]
pub struct LayoutOverrides {
    /// Number of epochs (restarts); paper: 20.
    #[arg(long)]
    pub epochs: Option<usize>,
    /// Iterations per epoch; paper: 2000. The 2D term then starts at 60 % (paper: 1200 of 2000)
    /// unless --start-2d is given.
    #[arg(long)]
    pub iterations: Option<usize>,
    /// First iteration with the 2D term.
    #[arg(long)]
    pub start_2d: Option<usize>,
    /// Count only model points visible under the current pose in the model-to-target halves.
    #[arg(long)]
    pub visibility_aware: bool,
    /// The paper's configuration exactly (Sec. 3.1, 4.1): no unbiased refinement (issue 19;
    /// `layout.refine` in the config file). Without it the users' default refines each result.
    #[arg(long)]
    pub paper: bool,
    /// Seed of the point sampling.
    #[arg(long)]
    pub seed: Option<u64>,
}

/// The config file's contents. Without a file, or when the file does not set
/// `layout.refine.enabled`, the layout is the users' default ([`LayoutConfig::user`]).
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(default)]
pub struct LayoutFileConfig {
    pub layout: LayoutConfig,
    pub backproject: BackprojectConfig,
}

impl Default for LayoutFileConfig {
    fn default() -> Self {
        Self { layout: LayoutConfig::user(), backproject: BackprojectConfig::default() }
    }
}

impl LayoutFileConfig {
    /// Reads a TOML (or `.json`) config file.
    ///
    /// # Errors
    /// Unreadable or invalid files, with the path in the message.
    pub fn load(path: &Path) -> anyhow::Result<Self> {
        let text = std::fs::read_to_string(path).with_context(|| format!("reading config {}", path.display()))?;
        let value: serde_json::Value = if path.extension().is_some_and(|e| e.eq_ignore_ascii_case("json")) {
            serde_json::from_str(&text).with_context(|| format!("parsing JSON config {}", path.display()))?
        } else {
            let t: toml::Value =
                toml::from_str(&text).with_context(|| format!("parsing TOML config {}", path.display()))?;
            serde_json::to_value(t).with_context(|| format!("parsing TOML config {}", path.display()))?
        };
        let refine_set = value.pointer("/layout/refine/enabled").is_some();
        let mut cfg: Self =
            serde_json::from_value(value).with_context(|| format!("invalid config {}", path.display()))?;
        if !refine_set {
            cfg.layout.refine.enabled = true;
        }
        Ok(cfg)
    }

    pub fn apply(&mut self, o: &LayoutOverrides) {
        if let Some(e) = o.epochs {
            self.layout.epochs = e;
        }
        if let Some(i) = o.iterations {
            self.layout = self.layout.clone().with_schedule(self.layout.epochs, i);
        }
        if let Some(s) = o.start_2d {
            self.layout.start_2d_iteration = s;
        }
        if o.visibility_aware {
            self.layout.visibility.enabled = true;
        }
        if o.paper {
            self.layout.refine.enabled = false;
        }
        if let Some(s) = o.seed {
            self.layout.seed = s;
        }
    }
}

/// One asset to place.
#[derive(Debug, Clone)]
pub struct ModelAsset {
    pub label: u32,
    pub name: String,
    /// The mesh, when the file has one (for the GLB).
    pub mesh: Option<Mesh>,
    /// Surface samples (object frame, file units), with normals when known.
    pub points: PointSet,
}

/// What the optimiser needs for one frame.
#[derive(Debug, Clone)]
pub struct FrameInput {
    pub camera: PinholeCamera,
    pub depth: DepthImage,
    pub labels: LabelImage,
    pub assets: Vec<ModelAsset>,
}

/// Result of one object.
#[derive(Debug, Clone)]
pub struct ObjectOutcome {
    pub label: u32,
    pub name: String,
    pub result: LayoutResult,
    pub target_points: usize,
    pub seconds: f64,
}

/// JSON record of one object in RESULT.json.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct ObjectRecord {
    pub label: u32,
    pub name: String,
    pub camera_from_object: [[f32; 4]; 4],
    pub scale: f32,
    pub loss: f32,
    pub best_epoch: usize,
    pub iterations: usize,
    pub target_points: usize,
    pub seconds: f64,
}

#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct LayoutOutput {
    pub objects: Vec<ObjectRecord>,
    pub visibility_aware: bool,
    /// Whether the unbiased refinement ran (false with `--paper`).
    #[serde(default)]
    pub refined: bool,
    pub epochs: usize,
    pub iterations_per_epoch: usize,
    /// `cpu` or `gpu`.
    #[serde(default = "default_device")]
    pub device: String,
    /// The GPU adapter (`--device gpu`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub adapter: Option<String>,
}

fn default_device() -> String {
    "cpu".to_owned()
}

/// Where the layout runs (`--device`, shared with `serve` and `generate`).
pub use crate::compute::ComputeDevice as Device;

/// Parses `fx,fy,cx,cy`.
///
/// # Errors
/// A message when there are not four positive finite numbers (fx, fy > 0).
pub fn parse_intrinsics(s: &str, width: u32, height: u32) -> anyhow::Result<PinholeCamera> {
    let v: Vec<f32> = s
        .split(',')
        .map(|p| p.trim().parse::<f32>())
        .collect::<Result<_, _>>()
        .with_context(|| format!("--intrinsics {s:?}: expected four numbers fx,fy,cx,cy"))?;
    if v.len() != 4 || v.iter().any(|x| !x.is_finite()) || v[0] <= 0.0 || v[1] <= 0.0 {
        bail!("--intrinsics {s:?}: expected four finite numbers fx,fy,cx,cy with fx, fy > 0");
    }
    Ok(PinholeCamera::new(v[0], v[1], v[2], v[3], width, height))
}

/// Reads a single-channel 8/16-bit PNG as raw integers.
///
/// # Errors
/// Unreadable files or images with more than one channel.
pub fn read_integer_png(path: &Path) -> anyhow::Result<(u32, u32, Vec<u32>)> {
    let img = image::open(path).with_context(|| format!("reading {}", path.display()))?;
    let (w, h) = (img.width(), img.height());
    let data: Vec<u32> = match img {
        image::DynamicImage::ImageLuma8(b) => b.into_raw().into_iter().map(u32::from).collect(),
        image::DynamicImage::ImageLuma16(b) => b.into_raw().into_iter().map(u32::from).collect(),
        other => bail!("{}: expected a single-channel 8- or 16-bit PNG, got {:?}", path.display(), other.color()),
    };
    Ok((w, h, data))
}

/// Loads an asset file into surface samples (meshes: area-weighted, `count` points).
///
/// # Errors
/// Unreadable or unsupported files, empty geometry.
pub fn load_model(label: u32, path: &Path, count: usize, seed: u64) -> anyhow::Result<ModelAsset> {
    let bytes = std::fs::read(path).with_context(|| format!("reading asset {}", path.display()))?;
    let dir = path.parent().map(Path::to_path_buf).unwrap_or_default();
    let resolver = move |uri: &str| -> Result<Vec<u8>, String> {
        if uri.contains("..") || Path::new(uri).is_absolute() {
            return Err(format!("refusing path {uri:?} outside the asset's folder"));
        }
        std::fs::read(dir.join(uri)).map_err(|e| format!("{uri}: {e}"))
    };
    let file_name = path.to_string_lossy().to_string();
    let loaded = formats::load_asset(&bytes, &file_name, &resolver)
        .with_context(|| format!("loading asset {}", path.display()))?;
    let name = loaded.name.clone();
    match &loaded.geometry {
        AssetGeometry::Meshes(_) => {
            let mesh = loaded.merged_mesh().context("asset has no mesh")?;
            let points = sample_surface(&mesh, count, seed).with_context(|| format!("sampling {}", path.display()))?;
            Ok(ModelAsset { label, name, mesh: Some(mesh), points })
        }
        AssetGeometry::Points(p) => {
            if p.positions.is_empty() {
                bail!("asset {} has no points", path.display());
            }
            let normals = if p.normals.len() == p.positions.len() { p.normals.clone() } else { Vec::new() };
            Ok(ModelAsset { label, name, mesh: None, points: PointSet::with_normals(p.positions.clone(), normals) })
        }
    }
}

/// Runs the layout for every asset of the frame.
///
/// # Errors
/// Labels without pixels/depth, optimiser errors.
pub fn run_frame(frame: &FrameInput, cfg: &LayoutFileConfig, quiet: bool) -> anyhow::Result<Vec<ObjectOutcome>> {
    let mut out = Vec::new();
    let background = frame.labels.mask(0);
    for asset in &frame.assets {
        let (mask, target) = asset_target(frame, asset, cfg)?;
        let problem = LayoutProblem {
            model: &asset.points,
            target: &target,
            camera: frame.camera,
            occlusion: Some(asset_occlusion(frame, &mask, &background)),
        };
        let started = Instant::now();
        let (label, name, epochs) = (asset.label, asset.name.clone(), cfg.layout.epochs);
        let mut last_done = 0usize;
        let mut report = |p: LayoutProgress| {
            if !quiet && p.epochs_done > last_done {
                last_done = p.epochs_done;
                eprintln!(
                    "[layout] label {label} ({name}): epoch {}/{epochs} done, loss {:.3e}",
                    p.epochs_done, p.loss
                );
            }
        };
        let control = LayoutControl { progress: Some(&mut report), cancel: None };
        let result = optimize_layout(&problem, &cfg.layout, control)
            .with_context(|| format!("label {} ({}): layout optimisation", asset.label, asset.name))?;
        let seconds = started.elapsed().as_secs_f64();
        if !quiet {
            eprintln!(
                "[layout] label {} ({}): best epoch {} loss {:.3e}, scale {:.4}, {:.1} s",
                asset.label, asset.name, result.best_epoch, result.loss, result.camera_from_object.scale, seconds
            );
        }
        out.push(ObjectOutcome {
            label: asset.label,
            name: asset.name.clone(),
            result,
            target_points: target.len(),
            seconds,
        });
    }
    Ok(out)
}

/// The instance mask and target points (back-projected depth) of one asset.
fn asset_target(
    frame: &FrameInput,
    asset: &ModelAsset,
    cfg: &LayoutFileConfig,
) -> anyhow::Result<(Vec<bool>, Vec<Vec3>)> {
    let mask = frame.labels.mask(asset.label);
    let pixels = mask.iter().filter(|&&m| m).count();
    if pixels == 0 {
        bail!("label {} ({}) has no pixels in the label image", asset.label, asset.name);
    }
    let target = backproject_mask(&frame.depth, &frame.camera, &mask, &cfg.backproject)
        .with_context(|| format!("label {} ({}): back-projecting its depth", asset.label, asset.name))?;
    Ok((mask, target))
}

/// What the users' refinement sees of the scene around one asset: the frame's depth, the
/// asset's mask, and the plane it stands on (`background`: label 0).
fn asset_occlusion<'a>(frame: &'a FrameInput, mask: &'a [bool], background: &[bool]) -> Occlusion<'a> {
    Occlusion {
        depth: &frame.depth,
        instance_mask: mask,
        support: support_plane(&frame.depth, &frame.camera, mask, background),
    }
}

/// Runs the layout of every asset of the frame as one batch on `gpu` (`--device gpu`, or
/// `auto` on a machine with a hardware GPU); also returns the adapter's description.
///
/// # Errors
/// The visibility-aware option (CPU only), labels without pixels/depth,
/// optimiser or read-back errors.
pub fn run_frame_gpu(
    frame: &FrameInput,
    cfg: &LayoutFileConfig,
    gpu: &zeroscene_gpu::context::GpuContext,
    quiet: bool,
) -> anyhow::Result<(Vec<ObjectOutcome>, String)> {
    use zeroscene_gpu::layout::{optimize_layouts_gpu, GpuLayoutOptions};
    if cfg.layout.visibility.enabled {
        bail!("--device gpu: the visibility-aware layout (--visibility-aware / visibility.enabled) runs on the CPU only; use --device cpu");
    }
    if cfg.layout.early_stopping.enabled {
        bail!("--device gpu: early stopping (early_stopping.enabled) runs on the CPU only; use --device cpu");
    }
    let adapter = gpu.adapter_summary();
    if !quiet {
        eprintln!("[layout] GPU adapter: {adapter}");
    }
    let (masks, targets): (Vec<Vec<bool>>, Vec<Vec<Vec3>>) = frame
        .assets
        .iter()
        .map(|a| asset_target(frame, a, cfg))
        .collect::<anyhow::Result<Vec<_>>>()?
        .into_iter()
        .unzip();
    // The GPU runs the paper schedule; the users' refinement after it (on the CPU) sees the
    // scene as the CPU path's does: depth, mask and support.
    let background = frame.labels.mask(0);
    let problems: Vec<LayoutProblem<'_>> = frame
        .assets
        .iter()
        .zip(&targets)
        .zip(&masks)
        .map(|((a, t), mask)| LayoutProblem {
            model: &a.points,
            target: t,
            camera: frame.camera,
            occlusion: Some(asset_occlusion(frame, mask, &background)),
        })
        .collect();
    let started = Instant::now();
    let mut last_report = Instant::now();
    let progress = |done: usize, total: usize| {
        if !quiet && (last_report.elapsed().as_secs_f64() >= 1.0 || done == total) {
            last_report = Instant::now();
            eprintln!(
                "[layout] GPU batch of {} object(s) x {} epochs: iteration {done}/{total}",
                frame.assets.len(),
                cfg.layout.epochs
            );
        }
    };
    let results = pollster::block_on(optimize_layouts_gpu(
        &gpu.device,
        &gpu.queue,
        &problems,
        &cfg.layout,
        &GpuLayoutOptions::default(),
        progress,
    ))
    .context("GPU layout optimisation")?;
    let seconds = started.elapsed().as_secs_f64();
    let mut out = Vec::new();
    for ((asset, target), result) in frame.assets.iter().zip(&targets).zip(results) {
        if !quiet {
            eprintln!(
                "[layout] label {} ({}): best epoch {} loss {:.3e}, scale {:.4} (GPU batch {:.1} s)",
                asset.label, asset.name, result.best_epoch, result.loss, result.camera_from_object.scale, seconds
            );
        }
        out.push(ObjectOutcome {
            label: asset.label,
            name: asset.name.clone(),
            result,
            target_points: target.len(),
            seconds,
        });
    }
    Ok((out, adapter))
}

/// A small octahedron per point, so point assets show up in the GLB.
fn points_as_mesh(points: &[Vec3]) -> Mesh {
    let r = 0.5 * median_spacing(points).unwrap_or(0.0).max(1e-6);
    let mut m = Mesh::default();
    let dirs = [Vec3::X, -Vec3::X, Vec3::Y, -Vec3::Y, Vec3::Z, -Vec3::Z];
    let faces: [[usize; 3]; 8] =
        [[0, 2, 4], [2, 1, 4], [1, 3, 4], [3, 0, 4], [2, 0, 5], [1, 2, 5], [3, 1, 5], [0, 3, 5]];
    for &p in points {
        let base = m.positions.len() as u32;
        for d in dirs {
            m.positions.push(p + d * r);
            m.normals.push(d);
        }
        for f in faces {
            m.indices.extend(f.iter().map(|&k| base + k as u32));
        }
    }
    m
}

/// Builds the posed scene (for the GLB).
pub fn posed_scene(frame: &FrameInput, outcomes: &[ObjectOutcome]) -> Scene {
    let mut scene = Scene { camera: Some(frame.camera), assets: Vec::new() };
    for (asset, o) in frame.assets.iter().zip(outcomes) {
        let mesh = asset.mesh.clone().unwrap_or_else(|| points_as_mesh(&asset.points.points));
        scene.assets.push(Asset {
            id: format!("object-{}", asset.label),
            name: asset.name.clone(),
            kind: AssetKind::Foreground,
            label: Some(asset.label),
            mesh,
            camera_from_object: o.result.camera_from_object,
        });
    }
    scene
}

fn write_atomic(path: &Path, bytes: &[u8]) -> anyhow::Result<()> {
    let tmp = path.with_extension("tmp-write");
    std::fs::write(&tmp, bytes).with_context(|| format!("writing {}", tmp.display()))?;
    std::fs::rename(&tmp, path).with_context(|| format!("renaming to {}", path.display()))?;
    Ok(())
}

/// The RESULT.json document.
pub fn output_document(outcomes: &[ObjectOutcome], cfg: &LayoutFileConfig) -> LayoutOutput {
    LayoutOutput {
        objects: outcomes
            .iter()
            .map(|o| ObjectRecord {
                label: o.label,
                name: o.name.clone(),
                camera_from_object: o.result.camera_from_object.to_rows(),
                scale: o.result.camera_from_object.scale,
                loss: o.result.loss,
                best_epoch: o.result.best_epoch,
                iterations: o.result.total_iterations(),
                target_points: o.target_points,
                seconds: o.seconds,
            })
            .collect(),
        visibility_aware: cfg.layout.visibility.enabled,
        refined: cfg.layout.refine.enabled,
        epochs: cfg.layout.epochs,
        iterations_per_epoch: cfg.layout.iterations_per_epoch,
        device: default_device(),
        adapter: None,
    }
}

/// # Errors
/// Bad input (missing files, malformed intrinsics or assets, size mismatches), optimiser or write
/// failures, with a readable message.
pub fn run(args: LayoutArgs) -> anyhow::Result<()> {
    let device = Device::parse(&args.device)?;
    let mut cfg = match &args.config {
        Some(p) => LayoutFileConfig::load(p)?,
        None => LayoutFileConfig::default(),
    };
    cfg.apply(&args.overrides);
    let depth_scale: f32 =
        args.depth_scale.trim().parse().ok().filter(|s: &f32| s.is_finite() && *s > 0.0).with_context(|| {
            format!("--depth-scale {:?}: expected a positive number of metres per unit", args.depth_scale)
        })?;
    let rgb =
        image::image_dimensions(&args.image).with_context(|| format!("reading image {}", args.image.display()))?;
    let (dw, dh, draw) = read_integer_png(&args.depth)?;
    let (lw, lh, labels) = read_integer_png(&args.labels)?;
    if (dw, dh) != rgb || (lw, lh) != rgb {
        bail!("image sizes differ: photo {}x{}, depth {dw}x{dh}, labels {lw}x{lh}", rgb.0, rgb.1);
    }
    let camera = parse_intrinsics(&args.intrinsics, dw, dh)?;
    let depth = DepthImage { width: dw, height: dh, depth_m: draw.iter().map(|&d| d as f32 * depth_scale).collect() };
    let labels = LabelImage { width: lw, height: lh, labels };
    let mut assets = Vec::new();
    for spec in &args.assets {
        let (value, path) = spec.split_once('=').with_context(|| format!("--asset {spec:?}: expected VALUE=PATH"))?;
        let label: u32 =
            value.trim().parse().with_context(|| format!("--asset {spec:?}: VALUE must be a label integer"))?;
        if label == 0 {
            bail!("--asset {spec:?}: label 0 is the background");
        }
        if assets.iter().any(|a: &ModelAsset| a.label == label) {
            bail!("--asset {spec:?}: label {label} given twice");
        }
        assets.push(load_model(label, Path::new(path), cfg.layout.model_points, cfg.layout.seed)?);
    }
    eprintln!(
        "[layout] {} object(s), {} epochs x {} iterations, visibility-aware: {}, refinement: {}, device: {}",
        assets.len(),
        cfg.layout.epochs,
        cfg.layout.iterations_per_epoch,
        cfg.layout.visibility.enabled,
        if cfg.layout.refine.enabled { "on (users' default)" } else { "off (--paper)" },
        device.name()
    );
    let frame = FrameInput { camera, depth, labels, assets };
    let (outcomes, adapter) = match device.open("[layout]")? {
        None => (run_frame(&frame, &cfg, false)?, None),
        Some(gpu) => {
            let (o, a) = run_frame_gpu(&frame, &cfg, &gpu, false)?;
            (o, Some(a))
        }
    };
    let mut doc = output_document(&outcomes, &cfg);
    if let Some(a) = adapter {
        doc.device = "gpu".to_owned();
        doc.adapter = Some(a);
    }
    write_atomic(&args.out, &serde_json::to_vec_pretty(&doc)?)?;
    eprintln!("[layout] wrote {}", args.out.display());
    if let Some(glb) = &args.glb {
        let scene = posed_scene(&frame, &outcomes);
        let bytes = zeroscene_core::formats::gltf::export_glb(&scene).context("exporting the GLB")?;
        write_atomic(glb, &bytes)?;
        eprintln!("[layout] wrote {}", glb.display());
    }
    Ok(())
}
