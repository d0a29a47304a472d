//! Layout optimisation on the GPU (paper Sec. 3.1, schedule Sec. 4.1): every instance x every
//! epoch (restart) of a scene runs as one batch of problems; iterations are encoded
//! `iterations_per_submit` at a time into one command buffer (two dispatches each: exact
//! brute-force nearest neighbours with the per-workgroup gradient sums, then the per-problem
//! reduction, Adam step and posing; see `shaders/layout_chamfer.wgsl`), the phase (3D only, then
//! 3D + 2D) comes from a per-problem iteration counter on the GPU, and only the final state and
//! the loss history are read back.
//!
//! Same configuration ([`LayoutConfig`]) and same result type ([`LayoutResult`]) as the CPU
//! reference [`zeroscene_core::layout::optimize_layout`], with the same point subsets,
//! initialisation, parameterisation, gradients and Adam update; nearest neighbours are exact
//! (brute force) on both. Not supported on the GPU (an error, not a silent difference):
//! `visibility.enabled` and `early_stopping.enabled`.
//!
//! Async and wasm-compatible: [`optimize_layouts_gpu`] never blocks the browser;
//! [`optimize_layouts_gpu_driven`] lets a [`GpuLayoutDriver`] pace the chunks, read back live
//! [`LayoutSnapshot`]s (poses and losses) and stop early.

use glam::{Quat, Vec2, Vec3};
use wgpu::util::DeviceExt;
use zeroscene_core::geom::camera::{PinholeCamera, MIN_DEPTH_M};
use zeroscene_core::geom::chamfer::{ChamferTerms, DistanceKind};
use zeroscene_core::geom::pointcloud::{centroid, PointSet};
use zeroscene_core::geom::pose::Similarity;
use zeroscene_core::geom::sampling::subsample;
use zeroscene_core::layout::{
    epoch_rotations, initial_params, refine_layout, EpochReport, LayoutConfig, LayoutError, LayoutProblem,
    LayoutResult, ScaleParam, Units2d,
};

use crate::condition::{map_read, storage_entry, uniform_entry};
use crate::gpu_types::{LayoutContributionGpu, LayoutGlobalsGpu, LayoutProblemGpu, LayoutStateGpu};
use crate::shaders;

/// Errors of the GPU layout optimiser.
#[derive(Debug, thiserror::Error)]
pub enum GpuLayoutError {
    #[error(transparent)]
    Layout(#[from] LayoutError),
    #[error("not supported by the GPU optimiser: {0}")]
    Unsupported(&'static str),
    #[error("no problems given")]
    NoProblems,
    #[error("the batch needs a {0}-byte buffer, beyond the device limit")]
    TooLarge(u64),
    #[error("reading back from the GPU failed: {0}")]
    ReadBack(String),
}

/// How the batch is run.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GpuLayoutOptions {
    /// Iterations encoded per command buffer (progress is reported after each).
    pub iterations_per_submit: usize,
}

impl Default for GpuLayoutOptions {
    fn default() -> Self {
        Self { iterations_per_submit: 100 }
    }
}

/// Queries per `cs_nearest` workgroup (`QPW` in the shader).
const QUERIES_PER_GROUP: u32 = 512;

struct GpuPrepared {
    x: Vec<Vec3>,
    centroid: Vec3,
    target: Vec<Vec3>,
    target_2d: Vec<Vec2>,
    proj: [f32; 4],
    t0: Vec3,
    s0: f32,
}

fn projector(camera: &PinholeCamera, units: Units2d) -> [f32; 4] {
    match units {
        Units2d::Pixels => [camera.fx, camera.fy, camera.cx, camera.cy],
        Units2d::NormalizedImage => [1.0, 1.0, 0.0, 0.0],
        Units2d::Ndc => {
            let half = 0.5 * camera.width.min(camera.height) as f32;
            let (w2, h2) = (0.5 * camera.width as f32, 0.5 * camera.height as f32);
            [camera.fx / half, camera.fy / half, (camera.cx - w2) / half, (camera.cy - h2) / half]
        }
    }
}

/// The same subsets and initial values as the CPU reference (`layout::Prepared`).
fn prepare(problem: &LayoutProblem<'_>, config: &LayoutConfig) -> Result<GpuPrepared, GpuLayoutError> {
    let (params, s0) = initial_params(problem, config)?;
    let model = subsample(problem.model, config.model_points, config.seed ^ 0x6d6f_6465_6c00);
    let target =
        subsample(&PointSet::new(problem.target.to_vec()), config.target_points, config.seed ^ 0x7461_7267_6574).points;
    let c = centroid(&model.points).unwrap_or(Vec3::ZERO);
    let proj = projector(&problem.camera, config.units_2d);
    let target_2d =
        target.iter().map(|p| Vec2::new(proj[0] * p.x / p.z + proj[2], proj[1] * p.y / p.z + proj[3])).collect();
    Ok(GpuPrepared {
        x: model.points.iter().map(|&p| p - c).collect(),
        centroid: c,
        target,
        target_2d,
        proj,
        t0: params.translation,
        s0,
    })
}

/// The layout kernels' compute entry points: first posing, nearest neighbours + partial sums,
/// reduction + Adam step + posing.
pub const ENTRY_POINTS: [&str; 3] = ["cs_transform", "cs_nearest", "cs_reduce_step"];

/// The one bind group layout of the layout kernels (globals, problems, states, model points,
/// targets, posed points, partial sums, loss history). Public so that a page can compile the
/// same pipelines ahead of time (the browser app's `gpu_warmup`).
pub fn bind_group_layout_entries() -> [wgpu::BindGroupLayoutEntry; 8] {
    [
        uniform_entry(0, wgpu::ShaderStages::COMPUTE, std::mem::size_of::<LayoutGlobalsGpu>()),
        storage_entry(1, true),
        storage_entry(2, false),
        storage_entry(3, true),
        storage_entry(4, true),
        storage_entry(5, false),
        storage_entry(6, false),
        storage_entry(7, false),
    ]
}

/// Runs the whole schedule of `config` for every problem (instance) at once and returns one
/// [`LayoutResult`] per problem. `progress(iterations_done, iterations_per_epoch)` is called after
/// each submitted chunk.
///
/// # Errors
/// The CPU reference's input errors ([`GpuLayoutError::Layout`]), [`GpuLayoutError::Unsupported`]
/// for visibility-aware Chamfer or early stopping, [`GpuLayoutError::TooLarge`] when a buffer
/// exceeds the device limits, [`GpuLayoutError::ReadBack`] when mapping fails.
pub async fn optimize_layouts_gpu(
    device: &wgpu::Device,
    queue: &wgpu::Queue,
    problems: &[LayoutProblem<'_>],
    config: &LayoutConfig,
    options: &GpuLayoutOptions,
    progress: impl FnMut(usize, usize),
) -> Result<Vec<LayoutResult>, GpuLayoutError> {
    optimize_layouts_gpu_driven(device, queue, problems, config, options, &mut CallbackDriver(progress)).await
}

/// A snapshot of a running batch, read back between chunks when the driver asks for one.
#[derive(Debug, Clone, PartialEq)]
pub struct LayoutSnapshot {
    /// Iterations done in every epoch (all epochs run in lockstep).
    pub iterations_done: usize,
    pub iterations_per_epoch: usize,
    /// Per problem: the pose of the epoch with the lowest loss at the last iteration.
    pub poses: Vec<Similarity>,
    /// Per problem: that loss (squared Chamfer terms as in [`LayoutResult::loss`]).
    pub losses: Vec<f32>,
    /// Per problem: that epoch.
    pub best_epochs: Vec<usize>,
}

/// Steers [`optimize_layouts_gpu_driven`] between submitted chunks: pacing (iterations per
/// chunk), live snapshots of the poses, and stopping. The browser app paces the chunks by
/// frames; [`optimize_layouts_gpu`] uses a plain progress callback.
pub trait GpuLayoutDriver {
    /// Iterations to encode into the next command buffer (`suggested` is
    /// [`GpuLayoutOptions::iterations_per_submit`]; at least 1 is used).
    fn next_chunk(&mut self, suggested: usize) -> usize {
        suggested
    }
    /// Whether to read back a [`LayoutSnapshot`] after the chunk that ends at `done` iterations
    /// (reading back waits for the GPU to finish that chunk).
    fn wants_snapshot(&mut self, _done: usize) -> bool {
        false
    }
    /// Called after each chunk with the snapshot when one was asked for. Resolving to `false`
    /// stops the run early: the results then hold the parameters reached so far, with
    /// `cancelled: true`.
    fn after_chunk(
        &mut self,
        done: usize,
        total: usize,
        snapshot: Option<LayoutSnapshot>,
    ) -> impl std::future::Future<Output = bool>;
}

/// [`GpuLayoutDriver`] of a progress callback `(iterations_done, iterations_per_epoch)`.
pub struct CallbackDriver<F>(pub F);

impl<F: FnMut(usize, usize)> GpuLayoutDriver for CallbackDriver<F> {
    fn after_chunk(
        &mut self,
        done: usize,
        total: usize,
        _snapshot: Option<LayoutSnapshot>,
    ) -> impl std::future::Future<Output = bool> {
        (self.0)(done, total);
        std::future::ready(true)
    }
}

/// The camera-from-object pose of one GPU state.
fn state_pose(st: &LayoutStateGpu, base: Quat, p: &GpuPrepared, scale_param: ScaleParam) -> Similarity {
    let w = Vec3::new(st.w_step[0], st.w_step[1], st.w_step[2]);
    let r = (Quat::from_scaled_axis(w) * base).normalize();
    let rho = st.t_rho[3];
    let s = match scale_param {
        ScaleParam::Log => p.s0 * rho.exp(),
        ScaleParam::Linear => p.s0 * rho,
    };
    let t = Vec3::new(st.t_rho[0], st.t_rho[1], st.t_rho[2]);
    Similarity::new(r, t - s * (r * p.centroid), s)
}

/// [`optimize_layouts_gpu`] steered by a [`GpuLayoutDriver`] (chunk sizes, snapshots, stop).
///
/// # Errors
/// As [`optimize_layouts_gpu`].
pub async fn optimize_layouts_gpu_driven(
    device: &wgpu::Device,
    queue: &wgpu::Queue,
    problems: &[LayoutProblem<'_>],
    config: &LayoutConfig,
    options: &GpuLayoutOptions,
    driver: &mut impl GpuLayoutDriver,
) -> Result<Vec<LayoutResult>, GpuLayoutError> {
    if config.visibility.enabled {
        return Err(GpuLayoutError::Unsupported("visibility-aware Chamfer (visibility.enabled)"));
    }
    if config.early_stopping.enabled {
        return Err(GpuLayoutError::Unsupported("early stopping"));
    }
    if problems.is_empty() {
        return Err(GpuLayoutError::NoProblems);
    }
    let prepared: Vec<GpuPrepared> = problems.iter().map(|p| prepare(p, config)).collect::<Result<_, _>>()?;
    let bases = epoch_rotations(&config.rotation_init, config.epochs);
    let epochs = bases.len();
    let batch = prepared.len() * epochs;
    let max_model = prepared.iter().map(|p| p.x.len()).max().unwrap_or(1).max(1) as u32;
    let max_target = prepared.iter().map(|p| p.target.len()).max().unwrap_or(1).max(1) as u32;
    let iters = config.iterations_per_epoch as u32;
    let total_targets: usize = prepared.iter().map(|p| p.target.len()).sum();

    // Inputs.
    let mut model_points: Vec<[f32; 4]> = Vec::new();
    let mut targets: Vec<[f32; 4]> = Vec::new();
    let mut offsets = Vec::new();
    for p in &prepared {
        offsets.push((model_points.len() as u32, targets.len() as u32));
        model_points.extend(p.x.iter().map(|v| v.extend(v.length_squared()).to_array()));
        targets.extend(p.target.iter().map(|v| v.extend(0.0).to_array()));
    }
    for p in &prepared {
        targets.extend(p.target_2d.iter().map(|u| [u.x, u.y, 0.0, 0.0]));
    }
    // The frames the nearest-neighbour ranking works in (see the shader): targets minus their
    // centroid, with squared norms.
    let centres: Vec<(Vec3, Vec2)> = prepared.iter().map(|p| (mean3(&p.target), mean2(&p.target_2d))).collect();
    for (p, (c3, _)) in prepared.iter().zip(&centres) {
        targets.extend(p.target.iter().map(|&v| (v - *c3).extend((v - *c3).length_squared()).to_array()));
    }
    for (p, (_, c2)) in prepared.iter().zip(&centres) {
        targets.extend(p.target_2d.iter().map(|&u| {
            let d = u - *c2;
            [d.x, d.y, d.length_squared(), 0.0]
        }));
    }
    for (c3, c2) in &centres {
        for _ in 0..epochs {
            targets.push(c3.extend(0.0).to_array());
            targets.push([c2.x, c2.y, 0.0, 0.0]);
        }
    }
    let scale_kind = match config.scale_param {
        ScaleParam::Log => 0.0,
        ScaleParam::Linear => 1.0,
    };
    let initial_rho = scale_kind; // log: 0, linear: 1
    let mut problem_records = Vec::with_capacity(batch);
    let mut states = Vec::with_capacity(batch);
    for (k, p) in prepared.iter().enumerate() {
        for base in &bases {
            problem_records.push(LayoutProblemGpu {
                base_rotation: base.to_array(),
                projection: p.proj,
                counts: [p.x.len() as u32, p.target.len() as u32, offsets[k].0, offsets[k].1],
                scale: [p.s0, scale_kind, 0.0, 0.0],
            });
            let mut s = LayoutStateGpu::zeroed_state();
            s.t_rho = [p.t0.x, p.t0.y, p.t0.z, initial_rho];
            states.push(s);
        }
    }
    let limits = device.limits();
    let contrib_bytes = std::mem::size_of::<LayoutContributionGpu>() as u64;
    let groups = max_model.div_ceil(QUERIES_PER_GROUP) + max_target.div_ceil(QUERIES_PER_GROUP);
    let posed_bytes = 2 * 16 * (batch as u64) * u64::from(max_model);
    let partial_bytes = contrib_bytes * (batch as u64) * u64::from(groups);
    let largest =
        posed_bytes.max(partial_bytes).max(16 * targets.len() as u64).max(4 * (batch as u64) * u64::from(iters));
    if largest > limits.max_storage_buffer_binding_size || largest > limits.max_buffer_size {
        return Err(GpuLayoutError::TooLarge(largest));
    }
    if batch as u64 > u64::from(limits.max_compute_workgroups_per_dimension) {
        return Err(GpuLayoutError::TooLarge(batch as u64 * std::mem::size_of::<LayoutStateGpu>() as u64));
    }
    let globals = |step: u32| LayoutGlobalsGpu {
        sizes: [batch as u32, max_model, max_target, iters],
        schedule: [
            config.start_2d_iteration.min(u32::MAX as usize) as u32,
            step,
            u32::from(config.distance == DistanceKind::Plain),
            total_targets as u32,
        ],
        weights: [config.lambda_3d, config.lambda_2d, MIN_DEPTH_M, 0.0],
        adam_lr: [config.adam.lr_translation, config.adam.lr_rotation, config.adam.lr_scale, config.adam.eps],
        adam_beta: [config.adam.beta1, config.adam.beta2, 0.0, 0.0],
    };
    let init = |label, contents: &[u8], usage| {
        device.create_buffer_init(&wgpu::util::BufferInitDescriptor { label: Some(label), contents, usage })
    };
    let uniform_step = init("layout globals (step)", bytemuck::bytes_of(&globals(1)), wgpu::BufferUsages::UNIFORM);
    let uniform_eval = init("layout globals (evaluate)", bytemuck::bytes_of(&globals(0)), wgpu::BufferUsages::UNIFORM);
    let problems_buf = init("layout problems", bytemuck::cast_slice(&problem_records), wgpu::BufferUsages::STORAGE);
    let states_buf = init(
        "layout states",
        bytemuck::cast_slice(&states),
        wgpu::BufferUsages::STORAGE | wgpu::BufferUsages::COPY_SRC,
    );
    let model_buf = init("layout model points", bytemuck::cast_slice(&model_points), wgpu::BufferUsages::STORAGE);
    let targets_buf = init("layout targets", bytemuck::cast_slice(&targets), wgpu::BufferUsages::STORAGE);
    let empty = |label, size: u64, extra| {
        device.create_buffer(&wgpu::BufferDescriptor {
            label: Some(label),
            size: size.max(16),
            usage: wgpu::BufferUsages::STORAGE | extra,
            mapped_at_creation: false,
        })
    };
    let posed_buf = empty("layout posed", posed_bytes, wgpu::BufferUsages::empty());
    let partials = empty("layout partial sums", partial_bytes, wgpu::BufferUsages::empty());
    let history_buf = empty("layout history", 4 * (batch as u64) * u64::from(iters), wgpu::BufferUsages::COPY_SRC);

    let module = shaders::create_module(device, &shaders::LAYOUT_CHAMFER);
    let layout_entries = bind_group_layout_entries();
    let layout = device
        .create_bind_group_layout(&wgpu::BindGroupLayoutDescriptor { label: Some("layout"), entries: &layout_entries });
    let pipeline_layout = device.create_pipeline_layout(&wgpu::PipelineLayoutDescriptor {
        label: Some("layout"),
        bind_group_layouts: &[Some(&layout)],
        immediate_size: 0,
    });
    let pipeline = |entry: &str| {
        device.create_compute_pipeline(&wgpu::ComputePipelineDescriptor {
            label: Some(entry),
            layout: Some(&pipeline_layout),
            module: &module,
            entry_point: Some(entry),
            compilation_options: Default::default(),
            cache: None,
        })
    };
    let [transform, nearest, reduce_step] = ENTRY_POINTS.map(pipeline);
    let group = |uniform: &wgpu::Buffer| {
        device.create_bind_group(&wgpu::BindGroupDescriptor {
            label: Some("layout"),
            layout: &layout,
            entries: &[
                wgpu::BindGroupEntry { binding: 0, resource: uniform.as_entire_binding() },
                wgpu::BindGroupEntry { binding: 1, resource: problems_buf.as_entire_binding() },
                wgpu::BindGroupEntry { binding: 2, resource: states_buf.as_entire_binding() },
                wgpu::BindGroupEntry { binding: 3, resource: model_buf.as_entire_binding() },
                wgpu::BindGroupEntry { binding: 4, resource: targets_buf.as_entire_binding() },
                wgpu::BindGroupEntry { binding: 5, resource: posed_buf.as_entire_binding() },
                wgpu::BindGroupEntry { binding: 6, resource: partials.as_entire_binding() },
                wgpu::BindGroupEntry { binding: 7, resource: history_buf.as_entire_binding() },
            ],
        })
    };
    let (step_group, eval_group) = (group(&uniform_step), group(&uniform_eval));
    let b = batch as u32;
    // One iteration: nearest neighbours + partial sums, then reduction + Adam + posing for the
    // next iteration (the first posing is `cs_transform`, below).
    let encode_iteration = |pass: &mut wgpu::ComputePass<'_>, g: &wgpu::BindGroup| {
        pass.set_bind_group(0, g, &[]);
        pass.set_pipeline(&nearest);
        pass.dispatch_workgroups(groups, b, 1);
        pass.set_pipeline(&reduce_step);
        pass.dispatch_workgroups(b, 1, 1);
    };
    {
        let mut encoder =
            device.create_command_encoder(&wgpu::CommandEncoderDescriptor { label: Some("layout initial pose") });
        {
            let mut pass = encoder.begin_compute_pass(&wgpu::ComputePassDescriptor {
                label: Some("layout initial pose"),
                timestamp_writes: None,
            });
            pass.set_bind_group(0, &step_group, &[]);
            pass.set_pipeline(&transform);
            pass.dispatch_workgroups(max_model.div_ceil(256), b, 1);
        }
        queue.submit([encoder.finish()]);
    }
    let mut done = 0usize;
    let mut stopped = false;
    while done < config.iterations_per_epoch {
        let n = driver.next_chunk(options.iterations_per_submit).max(1).min(config.iterations_per_epoch - done);
        let mut encoder =
            device.create_command_encoder(&wgpu::CommandEncoderDescriptor { label: Some("layout iterations") });
        {
            let mut pass = encoder.begin_compute_pass(&wgpu::ComputePassDescriptor {
                label: Some("layout iterations"),
                timestamp_writes: None,
            });
            for _ in 0..n {
                encode_iteration(&mut pass, &step_group);
            }
        }
        queue.submit([encoder.finish()]);
        done += n;
        let snapshot = if driver.wants_snapshot(done) {
            Some(read_snapshot(device, queue, &states_buf, &prepared, &bases, config, done).await?)
        } else {
            None
        };
        if !driver.after_chunk(done, config.iterations_per_epoch, snapshot).await {
            stopped = done < config.iterations_per_epoch;
            break;
        }
    }
    // Final evaluation at the final parameters (no step), then read back.
    let mut encoder =
        device.create_command_encoder(&wgpu::CommandEncoderDescriptor { label: Some("layout final evaluation") });
    {
        let mut pass = encoder.begin_compute_pass(&wgpu::ComputePassDescriptor {
            label: Some("layout final evaluation"),
            timestamp_writes: None,
        });
        encode_iteration(&mut pass, &eval_group);
    }
    let read = |src: &wgpu::Buffer, encoder: &mut wgpu::CommandEncoder| {
        let staging = device.create_buffer(&wgpu::BufferDescriptor {
            label: Some("layout read-back"),
            size: src.size(),
            usage: wgpu::BufferUsages::COPY_DST | wgpu::BufferUsages::MAP_READ,
            mapped_at_creation: false,
        });
        encoder.copy_buffer_to_buffer(src, 0, &staging, 0, src.size());
        staging
    };
    let states_staging = read(&states_buf, &mut encoder);
    let history_staging = read(&history_buf, &mut encoder);
    queue.submit([encoder.finish()]);
    let state_bytes = map_read(device, &states_staging).await.map_err(|e| GpuLayoutError::ReadBack(e.to_string()))?;
    let history_bytes =
        map_read(device, &history_staging).await.map_err(|e| GpuLayoutError::ReadBack(e.to_string()))?;
    let final_states: Vec<LayoutStateGpu> =
        state_bytes.chunks_exact(std::mem::size_of::<LayoutStateGpu>()).map(bytemuck::pod_read_unaligned).collect();
    let history: Vec<f32> = history_bytes.chunks_exact(4).map(bytemuck::pod_read_unaligned).collect();

    let has_2d = config.lambda_2d > 0.0 && config.start_2d_iteration < config.iterations_per_epoch;
    let stride = config.history_stride.max(1);
    let mut results = Vec::with_capacity(prepared.len());
    for (k, p) in prepared.iter().enumerate() {
        let reports: Vec<EpochReport> = bases
            .iter()
            .enumerate()
            .map(|(e, &base)| {
                let idx = k * epochs + e;
                let st = &final_states[idx];
                let h = &history[idx * iters as usize..idx * iters as usize + done];
                EpochReport {
                    initial_rotation: base,
                    camera_from_object: state_pose(st, base, p, config.scale_param),
                    final_loss: st.loss_a[0],
                    final_cd3d: ChamferTerms { a_to_b: st.loss_a[1], b_to_a: st.loss_a[2] },
                    final_cd2d: ChamferTerms { a_to_b: st.loss_a[3], b_to_a: st.loss_b[0] },
                    iterations_run: done,
                    iterations_2d: if has_2d { done.saturating_sub(config.start_2d_iteration) } else { 0 },
                    loss_history: h.iter().step_by(stride).copied().collect(),
                    visible_points: p.x.len(),
                }
            })
            .collect();
        let (best_epoch, best) = reports
            .iter()
            .enumerate()
            .min_by(|a, b| a.1.final_loss.total_cmp(&b.1.final_loss))
            .ok_or(GpuLayoutError::NoProblems)?;
        results.push(LayoutResult {
            camera_from_object: best.camera_from_object,
            loss: best.final_loss,
            best_epoch,
            cancelled: stopped,
            model_points_used: p.x.len(),
            target_points_used: p.target.len(),
            unrefined_camera_from_object: None,
            epochs: reports.clone(),
        });
    }
    // The unbiased refinement (issue 19, `config.refine`) is a short CPU phase in core after the
    // kernel's schedule, the same code as the CPU path's (and the page's, in wasm).
    if config.refine.enabled && !stopped {
        results = results
            .into_iter()
            .zip(problems)
            .map(|(r, problem)| refine_layout(problem, config, r, None))
            .collect::<Result<_, _>>()
            .map_err(GpuLayoutError::Layout)?;
    }
    Ok(results)
}

/// Reads the states back after the submitted work and picks each problem's best epoch so far.
async fn read_snapshot(
    device: &wgpu::Device,
    queue: &wgpu::Queue,
    states_buf: &wgpu::Buffer,
    prepared: &[GpuPrepared],
    bases: &[Quat],
    config: &LayoutConfig,
    done: usize,
) -> Result<LayoutSnapshot, GpuLayoutError> {
    let staging = device.create_buffer(&wgpu::BufferDescriptor {
        label: Some("layout snapshot"),
        size: states_buf.size(),
        usage: wgpu::BufferUsages::COPY_DST | wgpu::BufferUsages::MAP_READ,
        mapped_at_creation: false,
    });
    let mut encoder = device.create_command_encoder(&wgpu::CommandEncoderDescriptor { label: Some("layout snapshot") });
    encoder.copy_buffer_to_buffer(states_buf, 0, &staging, 0, states_buf.size());
    queue.submit([encoder.finish()]);
    let bytes = map_read(device, &staging).await.map_err(|e| GpuLayoutError::ReadBack(e.to_string()))?;
    let states: Vec<LayoutStateGpu> =
        bytes.chunks_exact(std::mem::size_of::<LayoutStateGpu>()).map(bytemuck::pod_read_unaligned).collect();
    let epochs = bases.len();
    let mut snap = LayoutSnapshot {
        iterations_done: done,
        iterations_per_epoch: config.iterations_per_epoch,
        poses: Vec::new(),
        losses: Vec::new(),
        best_epochs: Vec::new(),
    };
    for (k, p) in prepared.iter().enumerate() {
        let best = (0..epochs)
            .filter_map(|e| states.get(k * epochs + e).map(|st| (e, st)))
            .min_by(|a, b| a.1.loss_a[0].total_cmp(&b.1.loss_a[0]))
            .ok_or_else(|| GpuLayoutError::ReadBack("snapshot shorter than the batch".to_owned()))?;
        snap.poses.push(state_pose(best.1, bases[best.0], p, config.scale_param));
        snap.losses.push(best.1.loss_a[0]);
        snap.best_epochs.push(best.0);
    }
    Ok(snap)
}

fn mean3(points: &[Vec3]) -> Vec3 {
    let sum = points.iter().fold(glam::DVec3::ZERO, |acc, p| acc + p.as_dvec3());
    (sum / points.len().max(1) as f64).as_vec3()
}

fn mean2(points: &[Vec2]) -> Vec2 {
    let sum = points.iter().fold(glam::DVec2::ZERO, |acc, p| acc + p.as_dvec2());
    (sum / points.len().max(1) as f64).as_vec2()
}

impl LayoutStateGpu {
    fn zeroed_state() -> Self {
        bytemuck::Zeroable::zeroed()
    }
}
