//! Layout optimisation in the page on the GPU (issue 7.4; paper Sec. 3.1, schedule Sec. 4.1),
//! with the shared wgpu implementation (`zeroscene_gpu::layout`) on the viewport's WebGPU device.
//!
//! Inputs, as the server's layout stage builds them: targets are the scene's `points.ply` (OpenCV
//! camera frame, metres) filtered by each asset's `label` (the per-point `instance` property)
//! and cleaned by the same statistical outlier filter (16 neighbours, 2 standard deviations);
//! model points are 2,048 area-weighted samples of the asset's mesh (`zeroscene_core::geom::sampling`;
//! from the current pose: of the part of the mesh that faces the camera, `camera_facing_part`);
//! the camera of the 2D term is the scene's.
//!
//! Two starts: [`Start::Restarts`] is the paper's multi-start (the configured epochs from
//! super-Fibonacci rotations, translation at the target centroid, bounding-box scale);
//! [`Start::CurrentPose`] runs one epoch from the pose shown (the model points are posed first
//! and the optimiser starts at the identity: `RotationInit::Identity`, `ScaleInit::Fixed(1)`,
//! `TranslationInit::AssetFrame`), which is what the server does for its relief meshes.
//!
//! Responsiveness: the schedule runs in chunks of iterations, one command buffer per animation
//! frame ([`FramePacer`]): after each chunk the states are read back (a small snapshot: the live
//! poses and losses), the caller updates the viewport and the loss curve, and the next chunk is
//! submitted on the next `requestAnimationFrame`. The chunk size adapts so that a chunk takes
//! about [`FramePacer::TARGET_CHUNK_MS`].

pub use crate::dom::{next_frame, now_ms};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;

use glam::Vec3;
use zeroscene_core::geom::pointcloud::{statistical_outlier_filter, PointSet};
use zeroscene_core::geom::pose::Similarity;
use zeroscene_core::geom::sampling::sample_surface;
use zeroscene_core::layout::{LayoutConfig, LayoutProblem, Occlusion, RotationInit, ScaleInit, TranslationInit};
use zeroscene_core::scene::{AssetKind, Scene};
use zeroscene_gpu::layout::{optimize_layouts_gpu_driven, GpuLayoutDriver, GpuLayoutOptions, LayoutSnapshot};

/// Neighbours and standard-deviation ratio of the target outlier filter (the server's
/// `scene_stages::OUTLIER_NEIGHBOURS` / `OUTLIER_STD_RATIO`).
const OUTLIER_NEIGHBOURS: usize = 16;
const OUTLIER_STD_RATIO: f32 = 2.0;
/// Fewest target points an asset needs (the server keeps the mesh's pose below 8).
const MIN_TARGET_POINTS: usize = 8;

/// Where the optimisation starts.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Start {
    /// One epoch from the pose shown in the viewport.
    CurrentPose,
    /// The paper's restarts (super-Fibonacci rotations), the pose shown is ignored.
    Restarts,
}

/// The schedules the panel offers; [`Schedule::Paper`] is the default.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Schedule {
    /// 20 epochs x 2,000 iterations, 2D term from 1,200 (paper Sec. 4.1), 2,048 / 4,096 points.
    Paper,
    /// 4 epochs x 400 iterations, 1,024 / 2,048 points: seconds on a real GPU.
    Short,
    /// 2 epochs x 150 iterations, 512 / 1,024 points: interactive on a software rasteriser.
    Quick,
}

impl Schedule {
    pub const ALL: [Schedule; 3] = [Schedule::Paper, Schedule::Short, Schedule::Quick];

    pub fn key(self) -> &'static str {
        match self {
            Schedule::Paper => "paper",
            Schedule::Short => "short",
            Schedule::Quick => "quick",
        }
    }

    pub fn parse(s: &str) -> Option<Self> {
        Self::ALL.into_iter().find(|k| k.key() == s)
    }

    pub fn label(self) -> &'static str {
        match self {
            Schedule::Paper => "paper: 20 × 2000 it, 2048/4096 pts",
            Schedule::Short => "short: 4 × 400 it, 1024/2048 pts",
            Schedule::Quick => "quick: 2 × 150 it, 512/1024 pts",
        }
    }

    /// The layout config (with the 2D term from 60 % of each epoch, as the paper's 1,200 / 2,000).
    pub fn config(self, start: Start) -> LayoutConfig {
        let (epochs, iterations, model, target) = match self {
            Schedule::Paper => (20, 2000, 2048, 4096),
            Schedule::Short => (4, 400, 1024, 2048),
            Schedule::Quick => (2, 150, 512, 1024),
        };
        // The users' default (issue 19): the paper's loss and schedule on the GPU, then core's
        // unbiased refinement of each result (CPU, in wasm).
        let mut c = LayoutConfig::user();
        if self != Schedule::Paper {
            c = c.with_schedule(epochs, iterations);
        }
        c.model_points = model;
        c.target_points = target;
        if start == Start::CurrentPose {
            c.epochs = 1;
            c.rotation_init = RotationInit::Identity;
            c.scale_init = ScaleInit::Fixed(1.0);
            c.translation_init = TranslationInit::AssetFrame;
            // From where the user put it: no other stable poses (its nearest face still counts).
            c.refine.support_faces = 0;
        }
        c
    }
}

/// One asset to optimise.
#[derive(Debug, Clone)]
pub struct Target {
    pub id: String,
    /// Model points: object frame ([`Start::Restarts`]) or posed by `pose0` ([`Start::CurrentPose`]).
    pub model: PointSet,
    pub target: Vec<Vec3>,
    /// The pose shown when the run started.
    pub pose0: Similarity,
    /// Its instance label in the scene's points.
    pub label: u32,
}

impl Target {
    /// The asset's camera-from-object pose for a pose found by the optimiser.
    pub fn camera_from_object(&self, found: Similarity, start: Start) -> Similarity {
        match start {
            Start::CurrentPose => found.compose(&self.pose0),
            Start::Restarts => found,
        }
    }
}

/// Points of a `points.ply` with their instance id.
#[derive(Debug, Clone, Default)]
pub struct ScenePoints {
    pub points: Vec<Vec3>,
    pub instances: Vec<u16>,
}

/// Parses the server's binary little-endian `points.ply` (`x y z` floats, any other scalar
/// properties, and the `instance` ushort).
///
/// # Errors
/// Anything else (ASCII PLY, missing properties, truncated data), with a message.
pub fn parse_points_ply(bytes: &[u8]) -> Result<ScenePoints, String> {
    let end = bytes.windows(11).position(|w| w == b"end_header\n").ok_or("points.ply: no end_header")? + 11;
    let header = std::str::from_utf8(&bytes[..end]).map_err(|_| "points.ply: the header is not text")?;
    if !header.contains("format binary_little_endian 1.0") {
        return Err("points.ply: expected binary_little_endian".to_owned());
    }
    let mut count = None;
    let mut props: Vec<(String, usize)> = Vec::new();
    let mut in_vertex = false;
    for line in header.lines() {
        let w: Vec<&str> = line.split_whitespace().collect();
        match w.as_slice() {
            ["element", "vertex", n] => {
                count = n.parse::<usize>().ok();
                in_vertex = true;
            }
            ["element", ..] => in_vertex = false,
            ["property", ty, name] if in_vertex => {
                let size = match *ty {
                    "char" | "uchar" | "int8" | "uint8" => 1,
                    "short" | "ushort" | "int16" | "uint16" => 2,
                    "int" | "uint" | "float" | "int32" | "uint32" | "float32" => 4,
                    "double" | "float64" => 8,
                    other => return Err(format!("points.ply: unsupported property type {other}")),
                };
                props.push(((*name).to_owned(), size));
            }
            _ => {}
        }
    }
    let count = count.ok_or("points.ply: no vertex element")?;
    let offset = |name: &str| -> Option<usize> {
        let i = props.iter().position(|(n, _)| n == name)?;
        Some(props[..i].iter().map(|(_, s)| s).sum())
    };
    let stride: usize = props.iter().map(|(_, s)| s).sum();
    let (ox, oy, oz) = (
        offset("x").ok_or("points.ply: no x")?,
        offset("y").ok_or("points.ply: no y")?,
        offset("z").ok_or("points.ply: no z")?,
    );
    let oi = offset("instance").ok_or(
        "this scene's points.ply has no per-point instance ids (it was made by an older server); regenerate the scene to optimise in the browser",
    )?;
    let data = &bytes[end..];
    if data.len() < count * stride {
        return Err(format!("points.ply: {} bytes of data for {count} points of {stride} bytes", data.len()));
    }
    let f = |at: usize| f32::from_le_bytes([data[at], data[at + 1], data[at + 2], data[at + 3]]);
    let mut out = ScenePoints { points: Vec::with_capacity(count), instances: Vec::with_capacity(count) };
    for k in 0..count {
        let b = k * stride;
        out.points.push(Vec3::new(f(b + ox), f(b + oy), f(b + oz)));
        out.instances.push(u16::from_le_bytes([data[b + oi], data[b + oi + 1]]));
    }
    Ok(out)
}

/// Builds the problem of each asset in `ids` (foreground assets with a label).
///
/// # Errors
/// An unknown or background asset, one without a label or with too few target points, a mesh
/// that cannot be sampled.
pub fn build_targets(
    scene: &Scene,
    points: &ScenePoints,
    ids: &[String],
    config: &LayoutConfig,
    start: Start,
) -> Result<Vec<Target>, String> {
    let mut out = Vec::new();
    for id in ids {
        let asset = scene.assets.iter().find(|a| &a.id == id).ok_or_else(|| format!("no asset {id}"))?;
        if asset.kind != AssetKind::Foreground {
            return Err(format!("{id} is a background plane: the layout places foreground objects"));
        }
        let label = asset.label.ok_or_else(|| format!("{id} has no instance label"))?;
        let raw: Vec<Vec3> = points
            .points
            .iter()
            .zip(&points.instances)
            .filter(|(_, i)| u32::from(**i) == label)
            .map(|(p, _)| *p)
            .collect();
        let target = if raw.len() > OUTLIER_NEIGHBOURS + 1 {
            match statistical_outlier_filter(&raw, OUTLIER_NEIGHBOURS, OUTLIER_STD_RATIO) {
                Ok(keep) => keep.into_iter().map(|i| raw[i]).collect(),
                Err(_) => raw,
            }
        } else {
            raw
        };
        if target.len() < MIN_TARGET_POINTS {
            return Err(format!("{id}: only {} depth points in its instance, too few to optimise", target.len()));
        }
        let pose0 = asset.camera_from_object;
        // From the current pose, the model is the side of the mesh that faces the camera (what
        // the depth target sees), as the server does for its relief meshes.
        let facing = if start == Start::CurrentPose {
            zeroscene_core::geom::sampling::camera_facing_part(&asset.mesh, &pose0)
        } else {
            None
        };
        let samples = sample_surface(facing.as_ref().unwrap_or(&asset.mesh), config.model_points, config.seed)
            .map_err(|e| format!("{id}: sampling its mesh: {e}"))?;
        let model = match start {
            // (The server also drops the samples that its mask shows hidden by other objects; the
            // page has no mask of the pose the mesh was built in, and filtering at a moved pose
            // would cut the model lopsided.)
            Start::CurrentPose => PointSet::new(samples.points.iter().map(|&p| pose0.transform_point(p)).collect()),
            Start::Restarts => PointSet::new(samples.points),
        };
        out.push(Target { id: id.clone(), model, target, pose0, label });
    }
    Ok(out)
}

/// Waits (up to ~30 s of frames) for the viewport's WebGPU device; `None` when the page has no
/// WebGPU or the viewport failed.
pub async fn wait_for_gpu() -> Option<(wgpu::Device, wgpu::Queue)> {
    for _ in 0..1800 {
        if let Some(gpu) = crate::viewport::gpu() {
            return Some(gpu);
        }
        let state = web_sys::window()
            .and_then(|w| w.document())
            .and_then(|d| d.body())
            .and_then(|b| b.get_attribute("data-app-state"));
        if matches!(state.as_deref(), Some("no-webgpu" | "error")) {
            return None;
        }
        next_frame().await;
    }
    None
}

/// Paces the GPU schedule by animation frames: one chunk per frame, a snapshot after each,
/// chunk sizes adapted to [`FramePacer::TARGET_CHUNK_MS`], a stop flag.
pub struct FramePacer<F: FnMut(&LayoutSnapshot)> {
    pub on_snapshot: F,
    pub stop: Arc<AtomicBool>,
    chunk: usize,
    submitted_at: f64,
    /// Chunks run and the longest chunk (submit to snapshot read back), ms.
    pub chunks: usize,
    pub longest_chunk_ms: f64,
    /// When the first chunk was submitted and when its snapshot came back ([`now_ms`]).
    pub first_submit_ms: Option<f64>,
    pub first_snapshot_ms: Option<f64>,
}

impl<F: FnMut(&LayoutSnapshot)> FramePacer<F> {
    /// About one frame at 30 Hz per chunk, so the renderer keeps drawing in between.
    pub const TARGET_CHUNK_MS: f64 = 30.0;
    /// The most iterations in one chunk.
    pub const MAX_CHUNK: usize = 100;

    pub fn new(on_snapshot: F, stop: Arc<AtomicBool>) -> Self {
        Self {
            on_snapshot,
            stop,
            chunk: 1,
            submitted_at: now_ms(),
            chunks: 0,
            longest_chunk_ms: 0.0,
            first_submit_ms: None,
            first_snapshot_ms: None,
        }
    }
}

impl<F: FnMut(&LayoutSnapshot)> GpuLayoutDriver for FramePacer<F> {
    fn next_chunk(&mut self, _suggested: usize) -> usize {
        self.submitted_at = now_ms();
        self.first_submit_ms.get_or_insert(self.submitted_at);
        self.chunk
    }

    fn wants_snapshot(&mut self, _done: usize) -> bool {
        true
    }

    fn after_chunk(
        &mut self,
        _done: usize,
        _total: usize,
        snapshot: Option<LayoutSnapshot>,
    ) -> impl std::future::Future<Output = bool> {
        // The snapshot's read-back waited for the chunk: this is its time on the GPU (+ map).
        let now = now_ms();
        self.first_snapshot_ms.get_or_insert(now);
        let took = (now - self.submitted_at).max(0.01);
        self.chunks += 1;
        self.longest_chunk_ms = self.longest_chunk_ms.max(took);
        let scaled = (self.chunk as f64 * Self::TARGET_CHUNK_MS / took).floor() as usize;
        // Grow at most 2x per chunk, shrink at once.
        self.chunk = scaled.clamp(1, (self.chunk * 2).min(Self::MAX_CHUNK));
        if let Some(s) = &snapshot {
            (self.on_snapshot)(s);
        }
        let stop = self.stop.clone();
        async move {
            next_frame().await;
            !stop.load(Ordering::Relaxed)
        }
    }
}

/// The outcome of one asset.
#[derive(Debug, Clone, PartialEq)]
pub struct Outcome {
    pub id: String,
    pub camera_from_object: Similarity,
    pub loss: f32,
    pub iterations: usize,
    pub cancelled: bool,
}

/// Runs `targets` as one batch on `device`, paced by frames; `on_snapshot` gets the live
/// per-asset camera-from-object poses and losses after every chunk.
///
/// # Errors
/// The GPU optimiser's errors, as text.
// Each argument is a separate input of the one call in `layout_panel`; bundling them would only
// move the list into a struct built at that call.
#[allow(clippy::too_many_arguments)]
pub async fn optimise(
    device: &wgpu::Device,
    queue: &wgpu::Queue,
    targets: &[Target],
    points: &ScenePoints,
    camera: zeroscene_core::geom::camera::PinholeCamera,
    config: &LayoutConfig,
    start: Start,
    stop: Arc<AtomicBool>,
    mut on_snapshot: impl FnMut(usize, usize, &[(String, Similarity, f32)]),
) -> Result<(Vec<Outcome>, f64), String> {
    // The users' refinement after the GPU schedule sees the scene as the server's does (issue
    // 19): the depth map and each instance's mask, rebuilt from the scene's grid of points.
    let labels: Vec<u32> = points.instances.iter().map(|&i| u32::from(i)).collect();
    let (depth, label_image) = zeroscene_core::geom::depth::splat_grid_points(&camera, &points.points, &labels);
    let masks: Vec<Vec<bool>> = targets.iter().map(|t| label_image.mask(t.label)).collect();
    let background = label_image.mask(0);
    let problems: Vec<LayoutProblem<'_>> = targets
        .iter()
        .zip(&masks)
        .map(|(t, mask)| LayoutProblem {
            model: &t.model,
            target: &t.target,
            camera,
            occlusion: mask.iter().any(|&m| m).then(|| Occlusion {
                depth: &depth,
                instance_mask: mask,
                support: zeroscene_core::layout::support_plane(&depth, &camera, mask, &background),
            }),
        })
        .collect();
    let mut pacer = FramePacer::new(
        |s: &LayoutSnapshot| {
            let live: Vec<(String, Similarity, f32)> = targets
                .iter()
                .zip(&s.poses)
                .zip(&s.losses)
                .map(|((t, p), l)| (t.id.clone(), t.camera_from_object(*p, start), *l))
                .collect();
            on_snapshot(s.iterations_done, s.iterations_per_epoch, &live);
        },
        stop,
    );
    // A kernel the browser's WebGPU refuses (limits, WGSL) shows up as a validation error, not as
    // a failed call: catch it instead of reporting zeros as a result.
    // The kernels compiled off the GPU process's main thread first (see `gpu_warmup`).
    crate::gpu_warmup::layout_ready(device).await;
    let scope = device.push_error_scope(wgpu::ErrorFilter::Validation);
    let results =
        optimize_layouts_gpu_driven(device, queue, &problems, config, &GpuLayoutOptions::default(), &mut pacer).await;
    if let Some(e) = scope.pop().await {
        return Err(format!("WebGPU refused the layout kernels: {e}"));
    }
    let results = results.map_err(|e| e.to_string())?;
    let longest = pacer.longest_chunk_ms;
    Ok((
        targets
            .iter()
            .zip(results)
            .map(|(t, r)| Outcome {
                id: t.id.clone(),
                camera_from_object: t.camera_from_object(r.camera_from_object, start),
                loss: r.loss,
                iterations: r.epochs.first().map_or(0, |e| e.iterations_run),
                cancelled: r.cancelled,
            })
            .collect(),
        longest,
    ))
}
