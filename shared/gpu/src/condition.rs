//! Geometry-condition rendering on the GPU (paper Sec. 3.3): for a mesh and the texturing views
//! ([`zeroscene_core::texturing::views`]), per-pixel position + depth, normal and UV (one render pass per
//! view into array-texture layers), then the depth-edge map (a compute pass per view). The CPU
//! reference is [`zeroscene_core::texturing::backproject::render_conditions`]; conventions are documented
//! there (pixel (i, j) samples camera pixel coordinates (i, j): the projection is shifted by half
//! a pixel because the rasteriser samples framebuffer centres at i + 0.5).
//!
//! The API is async and never blocks on wasm: results stay on the GPU ([`ConditionTargets`],
//! consumed by [`crate::backproject`]) and [`ConditionTargets::read_maps`] reads them back.

use std::future::Future;
use std::pin::Pin;
use std::sync::{Arc, Mutex};
use std::task::{Context, Poll, Waker};

use wgpu::util::DeviceExt;
use zeroscene_core::geom::mesh::Mesh;
use zeroscene_core::texturing::backproject::{ConditionConfig, ConditionMaps};
use zeroscene_core::texturing::views::View;

use crate::gpu_types::{ConditionViewUniform, Vertex};
use crate::shaders;

/// Formats of the condition targets (their sum is 32 bytes per pixel, WebGPU's default limit).
pub const POSITION_DEPTH_FORMAT: wgpu::TextureFormat = wgpu::TextureFormat::Rgba32Float;
pub const NORMAL_FORMAT: wgpu::TextureFormat = wgpu::TextureFormat::Rgba16Float;
pub const UV_FORMAT: wgpu::TextureFormat = wgpu::TextureFormat::Rg32Float;
pub const EDGE_FORMAT: wgpu::TextureFormat = wgpu::TextureFormat::R32Float;
const DEPTH_FORMAT: wgpu::TextureFormat = wgpu::TextureFormat::Depth32Float;

/// Errors of the GPU texturing kernels.
#[derive(Debug, thiserror::Error)]
pub enum GpuTextureError {
    #[error("mesh is invalid: {0}")]
    InvalidMesh(#[from] zeroscene_core::geom::mesh::MeshError),
    #[error("mesh has no triangles")]
    EmptyMesh,
    #[error("mesh has no UVs")]
    NoUvs,
    #[error("no views given")]
    NoViews,
    #[error("views must share one image size; view {0} differs")]
    MixedViewSizes(usize),
    #[error("size {width}x{height} (x {layers} layers) exceeds the device limits or is zero")]
    BadSize { width: u32, height: u32, layers: u32 },
    #[error("{count} images for {views} views, or an image of the wrong size")]
    BadImages { count: usize, views: usize },
    #[error("reading back from the GPU failed: {0}")]
    ReadBack(String),
}

/// A mesh uploaded for the texturing kernels (missing normals computed, missing UVs zero).
#[derive(Debug)]
pub struct GpuMesh {
    pub vertex_buffer: wgpu::Buffer,
    pub index_buffer: wgpu::Buffer,
    pub index_count: u32,
    pub has_uvs: bool,
}

impl GpuMesh {
    /// Uploads `mesh`.
    ///
    /// # Errors
    /// [`GpuTextureError::InvalidMesh`] / [`GpuTextureError::EmptyMesh`].
    pub fn new(device: &wgpu::Device, mesh: &Mesh) -> Result<Self, GpuTextureError> {
        mesh.validate()?;
        if mesh.triangle_count() == 0 {
            return Err(GpuTextureError::EmptyMesh);
        }
        let normals = if mesh.normals.len() == mesh.positions.len() {
            mesh.normals.clone()
        } else {
            let mut m = mesh.clone();
            m.compute_normals();
            m.normals
        };
        let has_uvs = mesh.uvs.len() == mesh.positions.len() && !mesh.uvs.is_empty();
        let vertices: Vec<Vertex> = (0..mesh.positions.len())
            .map(|i| Vertex {
                position_in_object: mesh.positions[i].to_array(),
                normal_in_object: normals[i].to_array(),
                uv: if has_uvs { mesh.uvs[i].to_array() } else { [0.0, 0.0] },
            })
            .collect();
        let vertex_buffer = device.create_buffer_init(&wgpu::util::BufferInitDescriptor {
            label: Some("texturing vertices"),
            contents: bytemuck::cast_slice(&vertices),
            usage: wgpu::BufferUsages::VERTEX,
        });
        let index_buffer = device.create_buffer_init(&wgpu::util::BufferInitDescriptor {
            label: Some("texturing indices"),
            contents: bytemuck::cast_slice(&mesh.indices),
            usage: wgpu::BufferUsages::INDEX,
        });
        Ok(Self { vertex_buffer, index_buffer, index_count: mesh.indices.len() as u32, has_uvs })
    }
}

/// The condition maps of all views, on the GPU: array textures with one layer per view.
#[derive(Debug)]
pub struct ConditionTargets {
    pub width: u32,
    pub height: u32,
    pub layers: u32,
    /// xyz object-space position, w depth (0 = empty).
    pub position_depth: wgpu::Texture,
    /// xyz unit normal, w 1 where covered.
    pub normal: wgpu::Texture,
    pub uv: wgpu::Texture,
    /// 1 on depth edges.
    pub edge: wgpu::Texture,
}

/// Renders condition maps (holds the pipelines; create once, reuse).
#[derive(Debug)]
pub struct GpuConditionRenderer {
    render_pipeline: wgpu::RenderPipeline,
    edge_pipeline: wgpu::ComputePipeline,
    render_layout: wgpu::BindGroupLayout,
    edge_layout: wgpu::BindGroupLayout,
}

/// Bind group layout entries shared by the compute kernels (condition edges, back-projection,
/// layout): a uniform buffer of `size` bytes, a storage buffer, a sampled float texture.
pub(crate) fn uniform_entry(binding: u32, visibility: wgpu::ShaderStages, size: usize) -> wgpu::BindGroupLayoutEntry {
    wgpu::BindGroupLayoutEntry {
        binding,
        visibility,
        ty: wgpu::BindingType::Buffer {
            ty: wgpu::BufferBindingType::Uniform,
            has_dynamic_offset: false,
            min_binding_size: wgpu::BufferSize::new(size as u64),
        },
        count: None,
    }
}

pub(crate) fn storage_entry(binding: u32, read_only: bool) -> wgpu::BindGroupLayoutEntry {
    wgpu::BindGroupLayoutEntry {
        binding,
        visibility: wgpu::ShaderStages::COMPUTE,
        ty: wgpu::BindingType::Buffer {
            ty: wgpu::BufferBindingType::Storage { read_only },
            has_dynamic_offset: false,
            min_binding_size: None,
        },
        count: None,
    }
}

pub(crate) fn texture_entry(binding: u32, dimension: wgpu::TextureViewDimension) -> wgpu::BindGroupLayoutEntry {
    wgpu::BindGroupLayoutEntry {
        binding,
        visibility: wgpu::ShaderStages::COMPUTE,
        ty: wgpu::BindingType::Texture {
            sample_type: wgpu::TextureSampleType::Float { filterable: false },
            view_dimension: dimension,
            multisampled: false,
        },
        count: None,
    }
}

pub(crate) fn layer_view(texture: &wgpu::Texture, layer: u32) -> wgpu::TextureView {
    texture.create_view(&wgpu::TextureViewDescriptor {
        dimension: Some(wgpu::TextureViewDimension::D2),
        base_array_layer: layer,
        array_layer_count: Some(1),
        ..Default::default()
    })
}

pub(crate) fn array_view(texture: &wgpu::Texture) -> wgpu::TextureView {
    texture.create_view(&wgpu::TextureViewDescriptor {
        dimension: Some(wgpu::TextureViewDimension::D2Array),
        ..Default::default()
    })
}

/// The uniform of one view (projection shifted by half a pixel, see the module docs).
pub fn condition_view_uniform(view: &View, config: &ConditionConfig) -> ConditionViewUniform {
    let mut camera = view.camera;
    camera.cx += 0.5;
    camera.cy += 0.5;
    let clip_from_camera = camera.clip_from_camera(view.near_m, view.far_m);
    ConditionViewUniform {
        clip_from_object: (clip_from_camera * view.camera_from_object).to_cols_array_2d(),
        camera_from_object: view.camera_from_object.to_cols_array_2d(),
        params: [camera.width as f32, camera.height as f32, config.depth_edge_threshold_rel, 0.0],
    }
}

impl GpuConditionRenderer {
    pub fn new(device: &wgpu::Device) -> Self {
        let module = shaders::create_module(device, &shaders::CONDITION);
        let render_layout = device.create_bind_group_layout(&wgpu::BindGroupLayoutDescriptor {
            label: Some("condition view"),
            entries: &[uniform_entry(0, wgpu::ShaderStages::VERTEX, std::mem::size_of::<ConditionViewUniform>())],
        });
        let edge_layout = device.create_bind_group_layout(&wgpu::BindGroupLayoutDescriptor {
            label: Some("condition edges"),
            entries: &[
                uniform_entry(0, wgpu::ShaderStages::COMPUTE, std::mem::size_of::<ConditionViewUniform>()),
                texture_entry(1, wgpu::TextureViewDimension::D2),
                wgpu::BindGroupLayoutEntry {
                    binding: 2,
                    visibility: wgpu::ShaderStages::COMPUTE,
                    ty: wgpu::BindingType::StorageTexture {
                        access: wgpu::StorageTextureAccess::WriteOnly,
                        format: EDGE_FORMAT,
                        view_dimension: wgpu::TextureViewDimension::D2,
                    },
                    count: None,
                },
            ],
        });
        let render_pipeline_layout = device.create_pipeline_layout(&wgpu::PipelineLayoutDescriptor {
            label: Some("condition"),
            bind_group_layouts: &[Some(&render_layout)],
            immediate_size: 0,
        });
        let target = |format| Some(wgpu::ColorTargetState { format, blend: None, write_mask: wgpu::ColorWrites::ALL });
        let render_pipeline = device.create_render_pipeline(&wgpu::RenderPipelineDescriptor {
            label: Some("condition"),
            layout: Some(&render_pipeline_layout),
            vertex: wgpu::VertexState {
                module: &module,
                entry_point: Some(shaders::VERTEX_ENTRY),
                compilation_options: Default::default(),
                buffers: &[Some(Vertex::LAYOUT)],
            },
            primitive: wgpu::PrimitiveState {
                topology: wgpu::PrimitiveTopology::TriangleList,
                cull_mode: None,
                ..Default::default()
            },
            depth_stencil: Some(wgpu::DepthStencilState {
                format: DEPTH_FORMAT,
                depth_write_enabled: Some(true),
                depth_compare: Some(wgpu::CompareFunction::Less),
                stencil: Default::default(),
                bias: Default::default(),
            }),
            multisample: Default::default(),
            fragment: Some(wgpu::FragmentState {
                module: &module,
                entry_point: Some(shaders::FRAGMENT_ENTRY),
                compilation_options: Default::default(),
                targets: &[target(POSITION_DEPTH_FORMAT), target(NORMAL_FORMAT), target(UV_FORMAT)],
            }),
            multiview_mask: None,
            cache: None,
        });
        let edge_pipeline_layout = device.create_pipeline_layout(&wgpu::PipelineLayoutDescriptor {
            label: Some("condition edges"),
            bind_group_layouts: &[Some(&edge_layout)],
            immediate_size: 0,
        });
        let edge_pipeline = device.create_compute_pipeline(&wgpu::ComputePipelineDescriptor {
            label: Some("condition edges"),
            layout: Some(&edge_pipeline_layout),
            module: &module,
            entry_point: Some("cs_edges"),
            compilation_options: Default::default(),
            cache: None,
        });
        Self { render_pipeline, edge_pipeline, render_layout, edge_layout }
    }

    /// Renders the condition maps of `mesh` for every view and submits the work.
    ///
    /// # Errors
    /// [`GpuTextureError::NoViews`], [`GpuTextureError::MixedViewSizes`] when views differ in
    /// image size, [`GpuTextureError::BadSize`] beyond the device's texture limits.
    pub fn render(
        &self,
        device: &wgpu::Device,
        queue: &wgpu::Queue,
        mesh: &GpuMesh,
        views: &[View],
        config: &ConditionConfig,
    ) -> Result<ConditionTargets, GpuTextureError> {
        let first = views.first().ok_or(GpuTextureError::NoViews)?;
        let (width, height) = (first.camera.width, first.camera.height);
        if let Some(k) = views.iter().position(|v| v.camera.width != width || v.camera.height != height) {
            return Err(GpuTextureError::MixedViewSizes(k));
        }
        let layers = views.len() as u32;
        let limits = device.limits();
        if width == 0
            || height == 0
            || width > limits.max_texture_dimension_2d
            || height > limits.max_texture_dimension_2d
            || layers > limits.max_texture_array_layers
        {
            return Err(GpuTextureError::BadSize { width, height, layers });
        }
        let make = |label, format, usage| {
            device.create_texture(&wgpu::TextureDescriptor {
                label: Some(label),
                size: wgpu::Extent3d { width, height, depth_or_array_layers: layers },
                mip_level_count: 1,
                sample_count: 1,
                dimension: wgpu::TextureDimension::D2,
                format,
                usage,
                view_formats: &[],
            })
        };
        let rt = wgpu::TextureUsages::RENDER_ATTACHMENT
            | wgpu::TextureUsages::TEXTURE_BINDING
            | wgpu::TextureUsages::COPY_SRC;
        let targets = ConditionTargets {
            width,
            height,
            layers,
            position_depth: make("condition position+depth", POSITION_DEPTH_FORMAT, rt),
            normal: make("condition normal", NORMAL_FORMAT, rt),
            uv: make("condition uv", UV_FORMAT, rt),
            edge: make(
                "condition edge",
                EDGE_FORMAT,
                wgpu::TextureUsages::STORAGE_BINDING
                    | wgpu::TextureUsages::TEXTURE_BINDING
                    | wgpu::TextureUsages::COPY_SRC,
            ),
        };
        let depth = device.create_texture(&wgpu::TextureDescriptor {
            label: Some("condition depth buffer"),
            size: wgpu::Extent3d { width, height, depth_or_array_layers: 1 },
            mip_level_count: 1,
            sample_count: 1,
            dimension: wgpu::TextureDimension::D2,
            format: DEPTH_FORMAT,
            usage: wgpu::TextureUsages::RENDER_ATTACHMENT,
            view_formats: &[],
        });
        let depth_view = depth.create_view(&Default::default());
        let mut encoder = device.create_command_encoder(&wgpu::CommandEncoderDescriptor { label: Some("conditions") });
        for (layer, view) in views.iter().enumerate() {
            let layer = layer as u32;
            let uniform = device.create_buffer_init(&wgpu::util::BufferInitDescriptor {
                label: Some("condition view"),
                contents: bytemuck::bytes_of(&condition_view_uniform(view, config)),
                usage: wgpu::BufferUsages::UNIFORM,
            });
            let render_group = device.create_bind_group(&wgpu::BindGroupDescriptor {
                label: Some("condition view"),
                layout: &self.render_layout,
                entries: &[wgpu::BindGroupEntry { binding: 0, resource: uniform.as_entire_binding() }],
            });
            let (pd, nv, uvv) = (
                layer_view(&targets.position_depth, layer),
                layer_view(&targets.normal, layer),
                layer_view(&targets.uv, layer),
            );
            {
                let clear = |view| {
                    Some(wgpu::RenderPassColorAttachment {
                        view,
                        depth_slice: None,
                        resolve_target: None,
                        ops: wgpu::Operations {
                            load: wgpu::LoadOp::Clear(wgpu::Color::TRANSPARENT),
                            store: wgpu::StoreOp::Store,
                        },
                    })
                };
                let mut pass = encoder.begin_render_pass(&wgpu::RenderPassDescriptor {
                    label: Some("condition"),
                    color_attachments: &[clear(&pd), clear(&nv), clear(&uvv)],
                    depth_stencil_attachment: Some(wgpu::RenderPassDepthStencilAttachment {
                        view: &depth_view,
                        depth_ops: Some(wgpu::Operations {
                            load: wgpu::LoadOp::Clear(1.0),
                            store: wgpu::StoreOp::Store,
                        }),
                        stencil_ops: None,
                    }),
                    timestamp_writes: None,
                    occlusion_query_set: None,
                    multiview_mask: None,
                });
                pass.set_pipeline(&self.render_pipeline);
                pass.set_bind_group(0, &render_group, &[]);
                pass.set_vertex_buffer(0, mesh.vertex_buffer.slice(..));
                pass.set_index_buffer(mesh.index_buffer.slice(..), wgpu::IndexFormat::Uint32);
                pass.draw_indexed(0..mesh.index_count, 0, 0..1);
            }
            let edge_group = device.create_bind_group(&wgpu::BindGroupDescriptor {
                label: Some("condition edges"),
                layout: &self.edge_layout,
                entries: &[
                    wgpu::BindGroupEntry { binding: 0, resource: uniform.as_entire_binding() },
                    wgpu::BindGroupEntry { binding: 1, resource: wgpu::BindingResource::TextureView(&pd) },
                    wgpu::BindGroupEntry {
                        binding: 2,
                        resource: wgpu::BindingResource::TextureView(&layer_view(&targets.edge, layer)),
                    },
                ],
            });
            let mut pass = encoder.begin_compute_pass(&wgpu::ComputePassDescriptor {
                label: Some("condition edges"),
                timestamp_writes: None,
            });
            pass.set_pipeline(&self.edge_pipeline);
            pass.set_bind_group(0, &edge_group, &[]);
            pass.dispatch_workgroups(width.div_ceil(8), height.div_ceil(8), 1);
        }
        queue.submit([encoder.finish()]);
        Ok(targets)
    }
}

impl ConditionTargets {
    /// Reads every view's maps back (normals pass through f16).
    ///
    /// # Errors
    /// [`GpuTextureError::ReadBack`] when mapping fails.
    pub async fn read_maps(
        &self,
        device: &wgpu::Device,
        queue: &wgpu::Queue,
    ) -> Result<Vec<ConditionMaps>, GpuTextureError> {
        let pd = read_texture_layers(device, queue, &self.position_depth, 16).await?;
        let nr = read_texture_layers(device, queue, &self.normal, 8).await?;
        let uv = read_texture_layers(device, queue, &self.uv, 8).await?;
        let ed = read_texture_layers(device, queue, &self.edge, 4).await?;
        let n = (self.width as usize) * (self.height as usize);
        let mut out = Vec::with_capacity(self.layers as usize);
        for layer in 0..self.layers as usize {
            let f32s = |bytes: &[u8], stride: usize, k: usize| -> Vec<f32> {
                (0..n)
                    .map(|i| bytemuck::pod_read_unaligned::<f32>(&bytes[(layer * n + i) * stride + 4 * k..][..4]))
                    .collect()
            };
            let f16s = |bytes: &[u8], k: usize| -> Vec<f32> {
                (0..n)
                    .map(|i| {
                        f16_to_f32(u16::from_le_bytes([
                            bytes[(layer * n + i) * 8 + 2 * k],
                            bytes[(layer * n + i) * 8 + 2 * k + 1],
                        ]))
                    })
                    .collect()
            };
            let (px, py, pz, d) = (f32s(&pd, 16, 0), f32s(&pd, 16, 1), f32s(&pd, 16, 2), f32s(&pd, 16, 3));
            let (nx, ny, nz) = (f16s(&nr, 0), f16s(&nr, 1), f16s(&nr, 2));
            let (u, v) = (f32s(&uv, 8, 0), f32s(&uv, 8, 1));
            out.push(ConditionMaps {
                width: self.width,
                height: self.height,
                position: (0..n).map(|i| glam::Vec3::new(px[i], py[i], pz[i])).collect(),
                normal: (0..n).map(|i| glam::Vec3::new(nx[i], ny[i], nz[i])).collect(),
                depth: d,
                uv: (0..n).map(|i| glam::Vec2::new(u[i], v[i])).collect(),
                edge: f32s(&ed, 4, 0),
            });
        }
        Ok(out)
    }
}

/// IEEE half to single precision.
pub fn f16_to_f32(h: u16) -> f32 {
    let sign = if h & 0x8000 != 0 { -1.0 } else { 1.0 };
    let exp = i32::from((h >> 10) & 0x1f);
    let frac = f32::from(h & 0x3ff);
    match exp {
        0 => sign * frac * 2f32.powi(-24),
        31 => {
            if frac == 0.0 {
                sign * f32::INFINITY
            } else {
                f32::NAN
            }
        }
        _ => sign * (1.0 + frac / 1024.0) * 2f32.powi(exp - 15),
    }
}

/// Copies every layer of a 2D (array) texture to the CPU, tightly packed, layer after layer
/// (one staging buffer per layer, so that a layer, not the whole array, must fit the device's
/// buffer-size limit).
pub(crate) async fn read_texture_layers(
    device: &wgpu::Device,
    queue: &wgpu::Queue,
    texture: &wgpu::Texture,
    bytes_per_texel: u32,
) -> Result<Vec<u8>, GpuTextureError> {
    let (w, h, layers) = (texture.width(), texture.height(), texture.depth_or_array_layers());
    let unpadded = bytes_per_texel * w;
    let align = wgpu::COPY_BYTES_PER_ROW_ALIGNMENT;
    let padded = unpadded.div_ceil(align) * align;
    let layer_bytes = u64::from(padded) * u64::from(h);
    if layer_bytes > device.limits().max_buffer_size {
        return Err(GpuTextureError::BadSize { width: w, height: h, layers });
    }
    let mut out = Vec::with_capacity((unpadded as usize) * (h as usize) * (layers as usize));
    for layer in 0..layers {
        let staging = device.create_buffer(&wgpu::BufferDescriptor {
            label: Some("texture read-back"),
            size: layer_bytes,
            usage: wgpu::BufferUsages::COPY_DST | wgpu::BufferUsages::MAP_READ,
            mapped_at_creation: false,
        });
        let mut encoder =
            device.create_command_encoder(&wgpu::CommandEncoderDescriptor { label: Some("texture read-back") });
        encoder.copy_texture_to_buffer(
            wgpu::TexelCopyTextureInfo {
                texture,
                mip_level: 0,
                origin: wgpu::Origin3d { x: 0, y: 0, z: layer },
                aspect: wgpu::TextureAspect::All,
            },
            wgpu::TexelCopyBufferInfo {
                buffer: &staging,
                layout: wgpu::TexelCopyBufferLayout { offset: 0, bytes_per_row: Some(padded), rows_per_image: Some(h) },
            },
            wgpu::Extent3d { width: w, height: h, depth_or_array_layers: 1 },
        );
        queue.submit([encoder.finish()]);
        let data = map_read(device, &staging).await?;
        for row in data.chunks_exact(padded as usize) {
            out.extend_from_slice(&row[..unpadded as usize]);
        }
    }
    Ok(out)
}

/// A one-shot future completed by a `map_async` callback (works on native and on wasm, where
/// the browser drives the callback).
/// The map result (once the callback ran) and the waker of the task awaiting it.
type MapSlot = Arc<Mutex<(Option<Result<(), wgpu::BufferAsyncError>>, Option<Waker>)>>;

struct MapFuture {
    slot: MapSlot,
}

impl Future for MapFuture {
    type Output = Result<(), wgpu::BufferAsyncError>;
    fn poll(self: Pin<&mut Self>, cx: &mut Context<'_>) -> Poll<Self::Output> {
        let mut guard = match self.slot.lock() {
            Ok(g) => g,
            Err(poisoned) => poisoned.into_inner(),
        };
        if let Some(result) = guard.0.take() {
            Poll::Ready(result)
        } else {
            guard.1 = Some(cx.waker().clone());
            Poll::Pending
        }
    }
}

/// Maps a `MAP_READ` buffer and returns its bytes (the whole buffer).
///
/// # Errors
/// [`GpuTextureError::ReadBack`] when polling or mapping fails.
pub async fn map_read(device: &wgpu::Device, buffer: &wgpu::Buffer) -> Result<Vec<u8>, GpuTextureError> {
    let slot: MapSlot = Arc::new(Mutex::new((None, None)));
    let callback_slot = Arc::clone(&slot);
    buffer.map_async(wgpu::MapMode::Read, .., move |result| {
        let mut guard = match callback_slot.lock() {
            Ok(g) => g,
            Err(poisoned) => poisoned.into_inner(),
        };
        guard.0 = Some(result);
        if let Some(waker) = guard.1.take() {
            waker.wake();
        }
    });
    // Native: drive the device until the map completes. Web: a no-op, the browser polls.
    device.poll(wgpu::PollType::wait_indefinitely()).map_err(|e| GpuTextureError::ReadBack(e.to_string()))?;
    MapFuture { slot }.await.map_err(|e| GpuTextureError::ReadBack(e.to_string()))?;
    let bytes = {
        let view = buffer.get_mapped_range(..).map_err(|e| GpuTextureError::ReadBack(e.to_string()))?;
        view.to_vec()
    };
    buffer.unmap();
    Ok(bytes)
}
