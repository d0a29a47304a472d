//! Contact metrics of the physics-aware correction (issue 16) on the GPU: for every pair of
//! convex colliders their separation along every face normal of either (the all-pairs part,
//! which grows with the square of the object count), and for every body the height of its
//! lowest mesh and collider vertex above its support. The CPU reference is
//! [`zeroscene_core::physics::ContactProblem`]; both feed
//! [`zeroscene_core::physics::combine_metrics`], so the page and the server score a scene the
//! same way (agreement test: `tests/physics_contact.rs`).
//!
//! ```no_run
//! # #[cfg(not(target_arch = "wasm32"))]
//! # fn main() -> Result<(), Box<dyn std::error::Error>> {
//! use zeroscene_core::physics::{contact_problem, Provenance, SettleConfig};
//! use zeroscene_gpu::{context::GpuContext, physics::GpuContacts};
//! # let scene = zeroscene_core::scene::Scene::default();
//! let gpu = pollster::block_on(GpuContext::new_headless())?;
//! let problem = contact_problem(&scene, &|_| Provenance::Generated, &SettleConfig::default());
//! let result = pollster::block_on(GpuContacts::new(&gpu.device).measure(&gpu.device, &gpu.queue, &problem))?;
//! println!("{:?}", result.metrics);
//! # Ok(()) }
//! # #[cfg(target_arch = "wasm32")] fn main() {}
//! ```

use wgpu::util::DeviceExt;
use zeroscene_core::physics::{combine_metrics, ContactMetrics, ContactProblem, SupportRef};

use crate::condition::{map_read, storage_entry, uniform_entry, GpuTextureError};
use crate::gpu_types::{ContactBodyGpu, ContactPairGpu, ContactParamsGpu};
use crate::shaders;

/// Values at or above this read back as "none" (+infinity): the shader's `NONE`.
const NONE_THRESHOLD: f32 = 1e38;
/// Threads per workgroup of every entry (`@workgroup_size(64)`).
const WORKGROUP: u32 = 64;

/// The contact-metric pipelines (create once, reuse).
#[derive(Debug)]
pub struct GpuContacts {
    layout: wgpu::BindGroupLayout,
    pair_axes: wgpu::ComputePipeline,
    pair_reduce: wgpu::ComputePipeline,
    support_lows: wgpu::ComputePipeline,
}

/// What the GPU measured, in the CPU reference's terms.
#[derive(Debug, Clone, PartialEq)]
pub struct GpuContactResult {
    /// [`ContactProblem::support_lows`].
    pub lows: Vec<(f32, f32)>,
    /// [`ContactProblem::pair_gaps`] (same pairs, same order).
    pub pair_gaps: Vec<((usize, usize), f32)>,
    /// [`ContactProblem::metrics`].
    pub metrics: Vec<ContactMetrics>,
}

fn none_to_inf(x: f32) -> f32 {
    if x >= NONE_THRESHOLD {
        f32::INFINITY
    } else if x <= -NONE_THRESHOLD {
        f32::NEG_INFINITY
    } else {
        x
    }
}

impl GpuContacts {
    pub fn new(device: &wgpu::Device) -> Self {
        let module = shaders::create_module(device, &shaders::PHYSICS_CONTACT);
        let mut entries = vec![uniform_entry(0, wgpu::ShaderStages::COMPUTE, std::mem::size_of::<ContactParamsGpu>())];
        entries.extend((1..=5).map(|b| storage_entry(b, true)));
        entries.extend((6..=8).map(|b| storage_entry(b, false)));
        let layout = device.create_bind_group_layout(&wgpu::BindGroupLayoutDescriptor {
            label: Some("physics contact"),
            entries: &entries,
        });
        let pipeline_layout = device.create_pipeline_layout(&wgpu::PipelineLayoutDescriptor {
            label: Some("physics contact"),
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
        Self {
            pair_axes: pipeline("cs_pair_axes"),
            pair_reduce: pipeline("cs_pair_reduce"),
            support_lows: pipeline("cs_support_lows"),
            layout,
        }
    }

    /// Measures `problem` on the GPU and reads the result back.
    ///
    /// # Errors
    /// [`GpuTextureError::BadSize`] for more pairs than one dispatch dimension holds (65,535),
    /// [`GpuTextureError::ReadBack`] when mapping fails.
    pub async fn measure(
        &self,
        device: &wgpu::Device,
        queue: &wgpu::Queue,
        problem: &ContactProblem,
    ) -> Result<GpuContactResult, GpuTextureError> {
        let n = problem.points.len();
        let mut points: Vec<[f32; 4]> = Vec::new();
        let mut normals: Vec<[f32; 4]> = Vec::new();
        let mut bodies = Vec::with_capacity(n);
        for i in 0..n {
            let mesh_offset = points.len() as u32;
            points.extend(problem.points[i].iter().map(|p| p.extend(0.0).to_array()));
            let hull_offset = points.len() as u32;
            let normal_offset = normals.len() as u32;
            if let Some(h) = &problem.colliders[i] {
                points.extend(h.vertices.iter().map(|p| p.extend(0.0).to_array()));
                normals.extend(h.planes.iter().map(|(nrm, d)| nrm.extend(*d).to_array()));
            }
            let (support_kind, support_index) = match problem.supports[i] {
                None => (0, 0),
                Some(SupportRef::Plane(k)) => (1, k as u32),
                Some(SupportRef::Object(k)) => (2, k as u32),
            };
            bodies.push(ContactBodyGpu {
                mesh_offset,
                mesh_count: hull_offset - mesh_offset,
                hull_offset,
                hull_count: points.len() as u32 - hull_offset,
                normal_offset,
                normal_count: normals.len() as u32 - normal_offset,
                support_kind,
                support_index,
            });
        }
        let mut pairs = Vec::new();
        let mut pair_ids = Vec::new();
        let mut axes = 0u32;
        let mut max_axes = 0u32;
        for i in 0..n {
            for j in i + 1..n {
                if problem.colliders[i].is_none() || problem.colliders[j].is_none() {
                    continue;
                }
                let axis_count = bodies[i].normal_count + bodies[j].normal_count;
                pairs.push(ContactPairGpu { i: i as u32, j: j as u32, axis_offset: axes, axis_count });
                pair_ids.push((i, j));
                axes += axis_count;
                max_axes = max_axes.max(axis_count);
            }
        }
        if pairs.len() > 65_535 {
            return Err(GpuTextureError::BadSize { width: pairs.len() as u32, height: 1, layers: 1 });
        }
        let planes: Vec<[f32; 4]> =
            problem.planes.iter().map(|p| p.plane.normal.extend(p.plane.offset).to_array()).collect();
        let params = ContactParamsGpu {
            down: problem.down.extend(0.0).to_array(),
            counts: [n as u32, pairs.len() as u32, 0, 0],
        };
        // Storage bindings may not be empty: pad every array with one zero element.
        fn padded<T: bytemuck::Pod + bytemuck::Zeroable>(v: &[T]) -> Vec<T> {
            let mut out = v.to_vec();
            if out.is_empty() {
                out.push(T::zeroed());
            }
            out
        }
        let init = |label: &str, bytes: &[u8], usage: wgpu::BufferUsages| {
            device.create_buffer_init(&wgpu::util::BufferInitDescriptor { label: Some(label), contents: bytes, usage })
        };
        let storage = wgpu::BufferUsages::STORAGE;
        let params_buffer = init("contact params", bytemuck::bytes_of(&params), wgpu::BufferUsages::UNIFORM);
        let points_buffer = init("contact points", bytemuck::cast_slice(&padded(&points)), storage);
        let normals_buffer = init("contact normals", bytemuck::cast_slice(&padded(&normals)), storage);
        let bodies_buffer = init("contact bodies", bytemuck::cast_slice(&padded(&bodies)), storage);
        let planes_buffer = init("contact planes", bytemuck::cast_slice(&padded(&planes)), storage);
        let pairs_buffer = init("contact pairs", bytemuck::cast_slice(&padded(&pairs)), storage);
        let out = |label: &str, size: u64| {
            device.create_buffer(&wgpu::BufferDescriptor {
                label: Some(label),
                size: size.max(16),
                usage: wgpu::BufferUsages::STORAGE | wgpu::BufferUsages::COPY_SRC,
                mapped_at_creation: false,
            })
        };
        let axis_buffer = out("contact axis gaps", 4 * u64::from(axes));
        let pair_buffer = out("contact pair gaps", 4 * pairs.len() as u64);
        let lows_buffer = out("contact lows", 8 * n as u64);
        let buffers = [
            &params_buffer,
            &points_buffer,
            &normals_buffer,
            &bodies_buffer,
            &planes_buffer,
            &pairs_buffer,
            &axis_buffer,
            &pair_buffer,
            &lows_buffer,
        ];
        let entries: Vec<wgpu::BindGroupEntry> = buffers
            .iter()
            .enumerate()
            .map(|(b, buf)| wgpu::BindGroupEntry { binding: b as u32, resource: buf.as_entire_binding() })
            .collect();
        let group = device.create_bind_group(&wgpu::BindGroupDescriptor {
            label: Some("physics contact"),
            layout: &self.layout,
            entries: &entries,
        });
        let mut encoder =
            device.create_command_encoder(&wgpu::CommandEncoderDescriptor { label: Some("physics contact") });
        {
            let mut pass = encoder.begin_compute_pass(&wgpu::ComputePassDescriptor {
                label: Some("physics contact"),
                timestamp_writes: None,
            });
            pass.set_bind_group(0, &group, &[]);
            if !pairs.is_empty() {
                pass.set_pipeline(&self.pair_axes);
                pass.dispatch_workgroups(max_axes.div_ceil(WORKGROUP).max(1), pairs.len() as u32, 1);
                pass.set_pipeline(&self.pair_reduce);
                pass.dispatch_workgroups((pairs.len() as u32).div_ceil(WORKGROUP), 1, 1);
            }
            if n > 0 {
                pass.set_pipeline(&self.support_lows);
                pass.dispatch_workgroups((n as u32).div_ceil(WORKGROUP), 1, 1);
            }
        }
        let staging = |src: &wgpu::Buffer, encoder: &mut wgpu::CommandEncoder| {
            let s = device.create_buffer(&wgpu::BufferDescriptor {
                label: Some("contact read-back"),
                size: src.size(),
                usage: wgpu::BufferUsages::COPY_DST | wgpu::BufferUsages::MAP_READ,
                mapped_at_creation: false,
            });
            encoder.copy_buffer_to_buffer(src, 0, &s, 0, src.size());
            s
        };
        let pair_staging = staging(&pair_buffer, &mut encoder);
        let lows_staging = staging(&lows_buffer, &mut encoder);
        queue.submit([encoder.finish()]);
        let pair_bytes = map_read(device, &pair_staging).await?;
        let lows_bytes = map_read(device, &lows_staging).await?;
        let pair_gaps: Vec<((usize, usize), f32)> = pair_ids
            .iter()
            .zip(pair_bytes.chunks_exact(4))
            .map(|(ids, b)| (*ids, none_to_inf(bytemuck::pod_read_unaligned::<f32>(b))))
            .collect();
        let lows: Vec<(f32, f32)> = lows_bytes
            .chunks_exact(8)
            .take(n)
            .map(|b| {
                let [m, h] = bytemuck::pod_read_unaligned::<[f32; 2]>(b);
                (none_to_inf(m), none_to_inf(h))
            })
            .collect();
        let metrics = combine_metrics(n, &lows, &pair_gaps);
        Ok(GpuContactResult { lows, pair_gaps, metrics })
    }
}
