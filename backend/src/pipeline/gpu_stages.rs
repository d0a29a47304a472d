//! The pipeline's stages on the GPU (`--device gpu`, or `auto` on a machine with a hardware
//! GPU; see [`crate::compute`]): the layout of every object of a scene in one
//! [`optimize_layouts_gpu_driven`] batch per distinct layout config (a relief mesh runs one
//! epoch from its own pose, a generated mesh the configured restarts: two configs at most), and
//! the placement of the background planes in one more batch.
//!
//! The problems are built by the same code as the CPU path ([`scene_stages::layout_setup`],
//! [`zeroscene_core::scene::planes::plane_placement_problem`]), and the GPU kernel is matched against
//! the CPU reference. A config the kernel does not support ([`GpuLayoutError::Unsupported`],
//! e.g. the visibility-aware loss) or any other GPU failure is no job failure: the caller runs
//! the CPU path and says so ([`GpuRun::Fallback`]).

use std::sync::atomic::{AtomicBool, Ordering};

use glam::Vec3;
use zeroscene_core::geom::camera::PinholeCamera;
use zeroscene_core::geom::pose::Similarity;
use zeroscene_core::layout::{LayoutConfig, LayoutProblem, LayoutResult, Occlusion};
use zeroscene_core::scene::planes::{apply_plane_placement, plane_placement_problem, BackgroundResult, PlanePlacement};
use zeroscene_gpu::context::GpuContext;
use zeroscene_gpu::layout::{
    optimize_layouts_gpu_driven, GpuLayoutDriver, GpuLayoutError, GpuLayoutOptions, LayoutSnapshot,
};

use super::scene_stages::{self, layout_pose, layout_setup, ObjectMesh, StageError};

/// One object of the layout batch.
#[derive(Debug, Clone)]
pub struct GpuLayoutItem<'a> {
    pub object: String,
    pub mesh: &'a ObjectMesh,
    pub target: &'a [Vec3],
    /// What the refinement after the GPU schedule learns of the scene
    /// ([`scene_stages::layout_occlusion`]); the GPU schedule itself does not use it.
    pub occlusion: Option<Occlusion<'a>>,
}

/// Progress of a batch, after each submitted chunk of iterations.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct GpuChunk {
    /// Batch (one per distinct config) and how many there are.
    pub batch: usize,
    pub batches: usize,
    /// Objects and epochs (restarts) of this batch.
    pub objects: usize,
    pub epochs: usize,
    pub iterations_done: usize,
    pub iterations_per_epoch: usize,
}

impl GpuChunk {
    /// Fraction of all batches done (batches count equally).
    pub fn fraction(&self) -> f32 {
        let local = self.iterations_done as f32 / self.iterations_per_epoch.max(1) as f32;
        (self.batch as f32 + local.min(1.0)) / self.batches.max(1) as f32
    }
}

/// What a GPU stage came to.
#[derive(Debug, Clone, PartialEq)]
pub enum GpuRun<T> {
    Done(T),
    /// Stopped by the cancel flag.
    Cancelled,
    /// The GPU could not run it (why): run the CPU path instead.
    Fallback(String),
}

/// Paces nothing, reports every chunk, stops on the cancel flag.
struct Driver<'a, F: FnMut(usize, usize)> {
    progress: F,
    cancel: Option<&'a AtomicBool>,
}

impl<F: FnMut(usize, usize)> GpuLayoutDriver for Driver<'_, F> {
    fn after_chunk(
        &mut self,
        done: usize,
        total: usize,
        _snapshot: Option<LayoutSnapshot>,
    ) -> impl std::future::Future<Output = bool> {
        (self.progress)(done, total);
        std::future::ready(!self.cancel.is_some_and(|c| c.load(Ordering::SeqCst)))
    }
}

fn why(e: &GpuLayoutError) -> String {
    match e {
        GpuLayoutError::Unsupported(what) => format!("the GPU layout does not support {what}"),
        other => format!("GPU layout failed: {other}"),
    }
}

/// One batch on the GPU; `None` result vector when cancelled.
fn run_batch(
    gpu: &GpuContext,
    problems: &[LayoutProblem<'_>],
    config: &LayoutConfig,
    progress: impl FnMut(usize, usize),
    cancel: Option<&AtomicBool>,
) -> Result<Option<Vec<LayoutResult>>, GpuLayoutError> {
    let mut driver = Driver { progress, cancel };
    let results = pollster::block_on(optimize_layouts_gpu_driven(
        &gpu.device,
        &gpu.queue,
        problems,
        config,
        &GpuLayoutOptions::default(),
        &mut driver,
    ))?;
    if results.iter().any(|r| r.cancelled) || cancel.is_some_and(|c| c.load(Ordering::SeqCst)) {
        return Ok(None);
    }
    Ok(Some(results))
}

/// Lays out every item on the GPU: `(pose, loss)` per item, in order (poses as
/// [`scene_stages::layout_object`] returns them). Items whose setup config is the same run in
/// one batch.
///
/// # Errors
/// [`StageError::Layout`] when an object's mesh cannot be sampled (as on the CPU path).
pub fn layout_objects_gpu(
    gpu: &GpuContext,
    items: &[GpuLayoutItem<'_>],
    camera: &PinholeCamera,
    config: &LayoutConfig,
    progress: &mut dyn FnMut(GpuChunk),
    cancel: &AtomicBool,
) -> Result<GpuRun<Vec<(Similarity, f32)>>, StageError> {
    let setups: Vec<scene_stages::LayoutSetup> = items
        .iter()
        .map(|it| layout_setup(&it.object, it.mesh, it.target, camera, config))
        .collect::<Result<_, _>>()?;
    // Distinct configs, in order of first appearance.
    let mut groups: Vec<(LayoutConfig, Vec<usize>)> = Vec::new();
    for (i, s) in setups.iter().enumerate() {
        match groups.iter_mut().find(|(c, _)| *c == s.config) {
            Some((_, members)) => members.push(i),
            None => groups.push((s.config.clone(), vec![i])),
        }
    }
    let mut out: Vec<Option<(Similarity, f32)>> = vec![None; items.len()];
    let batches = groups.len();
    for (batch, (cfg, members)) in groups.iter().enumerate() {
        let problems: Vec<LayoutProblem<'_>> = members
            .iter()
            .map(|&i| LayoutProblem {
                model: &setups[i].model,
                target: items[i].target,
                camera: *camera,
                occlusion: items[i].occlusion,
            })
            .collect();
        let report = |done: usize, total: usize| {
            progress(GpuChunk {
                batch,
                batches,
                objects: members.len(),
                epochs: cfg.epochs,
                iterations_done: done,
                iterations_per_epoch: total,
            })
        };
        let results = match run_batch(gpu, &problems, cfg, report, Some(cancel)) {
            Ok(Some(r)) => r,
            Ok(None) => return Ok(GpuRun::Cancelled),
            Err(e) => return Ok(GpuRun::Fallback(why(&e))),
        };
        for (&i, r) in members.iter().zip(results) {
            out[i] = Some((layout_pose(items[i].mesh, &r.camera_from_object), r.loss));
        }
    }
    Ok(GpuRun::Done(out.into_iter().flatten().collect()))
}

/// [`zeroscene_core::scene::planes::place_background_planes`] with every plane in one GPU batch.
///
/// # Errors
/// [`StageError::Background`] for a plane without enough inliers or a loss that cannot be
/// evaluated (as on the CPU path).
pub fn place_background_planes_gpu(
    gpu: &GpuContext,
    result: &mut BackgroundResult,
    scene_points: &[Vec3],
    camera: &PinholeCamera,
    config: &LayoutConfig,
    cancel: Option<&AtomicBool>,
) -> Result<GpuRun<Vec<PlanePlacement>>, StageError> {
    let bg = |e: zeroscene_core::scene::planes::PlanesError| StageError::Background(e.to_string());
    let setups = result
        .planes
        .iter()
        .enumerate()
        .map(|(k, p)| plane_placement_problem(p, k, scene_points, config))
        .collect::<Result<Vec<_>, _>>()
        .map_err(bg)?;
    if setups.is_empty() {
        return Ok(GpuRun::Done(Vec::new()));
    }
    let before: Vec<f32> =
        setups.iter().map(|s| s.loss_before(camera, config)).collect::<Result<_, _>>().map_err(bg)?;
    let problems: Vec<LayoutProblem<'_>> = setups
        .iter()
        .map(|s| LayoutProblem { model: &s.model, target: &s.target, camera: *camera, occlusion: None })
        .collect();
    let results = match run_batch(gpu, &problems, config, |_, _| {}, cancel) {
        Ok(Some(r)) => r,
        Ok(None) => return Ok(GpuRun::Cancelled),
        Err(e) => return Ok(GpuRun::Fallback(why(&e))),
    };
    Ok(GpuRun::Done(
        result
            .planes
            .iter_mut()
            .zip(&results)
            .zip(before)
            .map(|((plane, r), b)| apply_plane_placement(plane, r, b))
            .collect(),
    ))
}

impl scene_stages::PlanePlacementDevice for GpuContext {
    fn place(
        &self,
        result: &mut BackgroundResult,
        points: &[Vec3],
        camera: &PinholeCamera,
        layout: &LayoutConfig,
        cancel: Option<&AtomicBool>,
    ) -> Result<Result<(Vec<PlanePlacement>, String), String>, StageError> {
        Ok(match place_background_planes_gpu(self, result, points, camera, layout, cancel)? {
            GpuRun::Done(p) => Ok((p, format!("gpu:{}", self.adapter_summary()))),
            GpuRun::Cancelled => return Err(StageError::Background("cancelled".to_owned())),
            GpuRun::Fallback(why) => Err(format!("core:cpu ({why}; ran on the CPU)")),
        })
    }
}
