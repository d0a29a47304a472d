//! Confidence-weighted back-projection into UV space on the GPU (paper Sec. 3.3): a UV-space
//! render pass gives each texel its surface point and normal, then one compute invocation per
//! texel gathers every view's colour with confidence = weight x cos(angle), zero beyond 60 deg,
//! zero on depth edges and where the view's depth test fails. The CPU reference is
//! [`zeroscene_core::texturing::backproject::backproject`]; unseen texels (confidence 0) are filled on the
//! CPU with [`zeroscene_core::texturing::backproject::fill_unseen_push_pull`].
//!
//! ```no_run
//! # #[cfg(not(target_arch = "wasm32"))]
//! # fn main() -> Result<(), Box<dyn std::error::Error>> {
//! use zeroscene_core::{texturing::backproject::*, geom::mesh::{Mesh, Rgba8Image}, texturing::views::*};
//! use zeroscene_gpu::{backproject::GpuBackprojector, condition::{GpuConditionRenderer, GpuMesh}, context::GpuContext};
//! let gpu = pollster::block_on(GpuContext::new_headless())?;
//! let mesh = Mesh::uv_sphere(1.0, 32, 16);
//! let views = default_views(&ViewSetConfig { resolution: 256, ..Default::default() }, glam::Vec3::splat(-1.0), glam::Vec3::splat(1.0))?;
//! let gpu_mesh = GpuMesh::new(&gpu.device, &mesh)?;
//! let targets = GpuConditionRenderer::new(&gpu.device).render(&gpu.device, &gpu.queue, &gpu_mesh, &views, &ConditionConfig::default())?;
//! let images = vec![Rgba8Image::new(256, 256, [200, 100, 50, 255]); views.len()];
//! let output = GpuBackprojector::new(&gpu.device).run(&gpu.device, &gpu.queue, &gpu_mesh, &targets, &views, &images, 512, 256, &TextureBackprojectConfig::default())?;
//! let result = pollster::block_on(output.read(&gpu.device, &gpu.queue))?;
//! let texture = fill_unseen_push_pull(&result);
//! # Ok(()) }
//! # #[cfg(target_arch = "wasm32")] fn main() {}
//! ```

use wgpu::util::DeviceExt;
use zeroscene_core::geom::mesh::Rgba8Image;
use zeroscene_core::texturing::backproject::{BackprojectResult, TextureBackprojectConfig};
use zeroscene_core::texturing::views::View;

use crate::condition::{
    array_view, map_read, storage_entry, texture_entry, uniform_entry, ConditionTargets, GpuMesh, GpuTextureError,
};
use crate::gpu_types::{BackprojectParamsGpu, BackprojectViewGpu, Vertex};
use crate::shaders;

/// Format of the texel atlas targets.
pub const ATLAS_FORMAT: wgpu::TextureFormat = wgpu::TextureFormat::Rgba32Float;

/// Holds the back-projection pipelines (create once, reuse).
#[derive(Debug)]
pub struct GpuBackprojector {
    atlas_pipeline: wgpu::RenderPipeline,
    gather_pipeline: wgpu::ComputePipeline,
    gather_layout: wgpu::BindGroupLayout,
}

/// The result on the GPU: colour (RGBA 0..1) and confidence per texel, row-major.
#[derive(Debug)]
pub struct GpuBackprojectOutput {
    pub width: u32,
    pub height: u32,
    pub color: wgpu::Buffer,
    pub confidence: wgpu::Buffer,
}

/// The shader's view record.
pub fn backproject_view_gpu(view: &View) -> BackprojectViewGpu {
    let c = &view.camera;
    BackprojectViewGpu {
        camera_from_object: view.camera_from_object.to_cols_array_2d(),
        intrinsics: [c.fx, c.fy, c.cx, c.cy],
        camera_position_weight: view.camera_position_in_object.extend(view.weight).to_array(),
        size_near: [c.width as f32, c.height as f32, view.near_m, 0.0],
    }
}

impl GpuBackprojector {
    pub fn new(device: &wgpu::Device) -> Self {
        let module = shaders::create_module(device, &shaders::BACKPROJECT);
        let atlas_layout = device.create_pipeline_layout(&wgpu::PipelineLayoutDescriptor {
            label: Some("uv atlas"),
            bind_group_layouts: &[],
            immediate_size: 0,
        });
        let target =
            Some(wgpu::ColorTargetState { format: ATLAS_FORMAT, blend: None, write_mask: wgpu::ColorWrites::ALL });
        let atlas_pipeline = device.create_render_pipeline(&wgpu::RenderPipelineDescriptor {
            label: Some("uv atlas"),
            layout: Some(&atlas_layout),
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
            depth_stencil: None,
            multisample: Default::default(),
            fragment: Some(wgpu::FragmentState {
                module: &module,
                entry_point: Some(shaders::FRAGMENT_ENTRY),
                compilation_options: Default::default(),
                targets: &[target.clone(), target],
            }),
            multiview_mask: None,
            cache: None,
        });
        let gather_layout = device.create_bind_group_layout(&wgpu::BindGroupLayoutDescriptor {
            label: Some("backproject"),
            entries: &[
                uniform_entry(0, wgpu::ShaderStages::COMPUTE, std::mem::size_of::<BackprojectParamsGpu>()),
                storage_entry(1, true),
                texture_entry(2, wgpu::TextureViewDimension::D2),
                texture_entry(3, wgpu::TextureViewDimension::D2),
                texture_entry(4, wgpu::TextureViewDimension::D2Array),
                texture_entry(5, wgpu::TextureViewDimension::D2Array),
                texture_entry(6, wgpu::TextureViewDimension::D2Array),
                storage_entry(7, false),
                storage_entry(8, false),
            ],
        });
        let gather_pipeline_layout = device.create_pipeline_layout(&wgpu::PipelineLayoutDescriptor {
            label: Some("backproject"),
            bind_group_layouts: &[Some(&gather_layout)],
            immediate_size: 0,
        });
        let gather_pipeline = device.create_compute_pipeline(&wgpu::ComputePipelineDescriptor {
            label: Some("backproject"),
            layout: Some(&gather_pipeline_layout),
            module: &module,
            entry_point: Some("cs_backproject"),
            compilation_options: Default::default(),
            cache: None,
        });
        Self { atlas_pipeline, gather_pipeline, gather_layout }
    }

    /// Uploads the views' images, rasterises the UV atlas (`width` x `height` texels) and runs the
    /// gather; the work is submitted, the result stays on the GPU.
    ///
    /// # Errors
    /// [`GpuTextureError::NoUvs`] for a mesh without UVs, [`GpuTextureError::BadImages`] when the
    /// images do not match the views, [`GpuTextureError::BadSize`] for an atlas size beyond the
    /// device limits (also the storage-buffer binding limit: 16 bytes per texel).
    #[allow(clippy::too_many_arguments)]
    pub fn run(
        &self,
        device: &wgpu::Device,
        queue: &wgpu::Queue,
        mesh: &GpuMesh,
        targets: &ConditionTargets,
        views: &[View],
        images: &[Rgba8Image],
        width: u32,
        height: u32,
        config: &TextureBackprojectConfig,
    ) -> Result<GpuBackprojectOutput, GpuTextureError> {
        if !mesh.has_uvs {
            return Err(GpuTextureError::NoUvs);
        }
        if views.is_empty() {
            return Err(GpuTextureError::NoViews);
        }
        let bad_image = |i: &Rgba8Image| {
            i.width != targets.width
                || i.height != targets.height
                || i.pixels.len() != (i.width as usize) * (i.height as usize)
        };
        if images.len() != views.len() || views.len() as u32 != targets.layers || images.iter().any(bad_image) {
            return Err(GpuTextureError::BadImages { count: images.len(), views: views.len() });
        }
        let limits = device.limits();
        let texels = u64::from(width) * u64::from(height);
        if width == 0
            || height == 0
            || width > limits.max_texture_dimension_2d
            || height > limits.max_texture_dimension_2d
            || 16 * texels > limits.max_storage_buffer_binding_size
        {
            return Err(GpuTextureError::BadSize { width, height, layers: 1 });
        }
        let layers = targets.layers;
        let color = device.create_texture(&wgpu::TextureDescriptor {
            label: Some("view colours"),
            size: wgpu::Extent3d { width: targets.width, height: targets.height, depth_or_array_layers: layers },
            mip_level_count: 1,
            sample_count: 1,
            dimension: wgpu::TextureDimension::D2,
            format: wgpu::TextureFormat::Rgba8Unorm,
            usage: wgpu::TextureUsages::TEXTURE_BINDING | wgpu::TextureUsages::COPY_DST,
            view_formats: &[],
        });
        for (layer, image) in images.iter().enumerate() {
            queue.write_texture(
                wgpu::TexelCopyTextureInfo {
                    texture: &color,
                    mip_level: 0,
                    origin: wgpu::Origin3d { x: 0, y: 0, z: layer as u32 },
                    aspect: wgpu::TextureAspect::All,
                },
                bytemuck::cast_slice(&image.pixels),
                wgpu::TexelCopyBufferLayout {
                    offset: 0,
                    bytes_per_row: Some(4 * image.width),
                    rows_per_image: Some(image.height),
                },
                wgpu::Extent3d { width: image.width, height: image.height, depth_or_array_layers: 1 },
            );
        }
        self.run_with_color_texture(device, queue, mesh, targets, views, &color, width, height, config)
    }

    /// As [`Self::run`], with the views' colours already in an `Rgba8Unorm` array texture (one
    /// layer per view, the size of the condition maps), e.g. generated on the GPU.
    ///
    /// # Errors
    /// As [`Self::run`].
    #[allow(clippy::too_many_arguments)]
    pub fn run_with_color_texture(
        &self,
        device: &wgpu::Device,
        queue: &wgpu::Queue,
        mesh: &GpuMesh,
        targets: &ConditionTargets,
        views: &[View],
        color: &wgpu::Texture,
        width: u32,
        height: u32,
        config: &TextureBackprojectConfig,
    ) -> Result<GpuBackprojectOutput, GpuTextureError> {
        if !mesh.has_uvs {
            return Err(GpuTextureError::NoUvs);
        }
        if views.is_empty() || views.len() as u32 != targets.layers || color.depth_or_array_layers() != targets.layers {
            return Err(GpuTextureError::BadImages {
                count: color.depth_or_array_layers() as usize,
                views: views.len(),
            });
        }
        let texels = u64::from(width) * u64::from(height);
        let atlas = |label| {
            device.create_texture(&wgpu::TextureDescriptor {
                label: Some(label),
                size: wgpu::Extent3d { width, height, depth_or_array_layers: 1 },
                mip_level_count: 1,
                sample_count: 1,
                dimension: wgpu::TextureDimension::D2,
                format: ATLAS_FORMAT,
                usage: wgpu::TextureUsages::RENDER_ATTACHMENT | wgpu::TextureUsages::TEXTURE_BINDING,
                view_formats: &[],
            })
        };
        let (atlas_position, atlas_normal) = (atlas("atlas position"), atlas("atlas normal"));
        let (apv, anv) =
            (atlas_position.create_view(&Default::default()), atlas_normal.create_view(&Default::default()));
        let view_records: Vec<BackprojectViewGpu> = views.iter().map(backproject_view_gpu).collect();
        let views_buffer = device.create_buffer_init(&wgpu::util::BufferInitDescriptor {
            label: Some("backproject views"),
            contents: bytemuck::cast_slice(&view_records),
            usage: wgpu::BufferUsages::STORAGE,
        });
        let params = BackprojectParamsGpu {
            sizes: [width, height, views.len() as u32, 0],
            thresholds: [config.max_angle_deg.to_radians().cos(), config.depth_tolerance_px, 0.0, 0.0],
        };
        let params_buffer = device.create_buffer_init(&wgpu::util::BufferInitDescriptor {
            label: Some("backproject params"),
            contents: bytemuck::bytes_of(&params),
            usage: wgpu::BufferUsages::UNIFORM,
        });
        let out_buffer = |label, size| {
            device.create_buffer(&wgpu::BufferDescriptor {
                label: Some(label),
                size,
                usage: wgpu::BufferUsages::STORAGE | wgpu::BufferUsages::COPY_SRC,
                mapped_at_creation: false,
            })
        };
        let out_color = out_buffer("backproject colour", 16 * texels);
        let out_confidence = out_buffer("backproject confidence", 4 * texels);
        let (pd, ed, cv) = (array_view(&targets.position_depth), array_view(&targets.edge), array_view(color));
        let group = device.create_bind_group(&wgpu::BindGroupDescriptor {
            label: Some("backproject"),
            layout: &self.gather_layout,
            entries: &[
                wgpu::BindGroupEntry { binding: 0, resource: params_buffer.as_entire_binding() },
                wgpu::BindGroupEntry { binding: 1, resource: views_buffer.as_entire_binding() },
                wgpu::BindGroupEntry { binding: 2, resource: wgpu::BindingResource::TextureView(&apv) },
                wgpu::BindGroupEntry { binding: 3, resource: wgpu::BindingResource::TextureView(&anv) },
                wgpu::BindGroupEntry { binding: 4, resource: wgpu::BindingResource::TextureView(&pd) },
                wgpu::BindGroupEntry { binding: 5, resource: wgpu::BindingResource::TextureView(&ed) },
                wgpu::BindGroupEntry { binding: 6, resource: wgpu::BindingResource::TextureView(&cv) },
                wgpu::BindGroupEntry { binding: 7, resource: out_color.as_entire_binding() },
                wgpu::BindGroupEntry { binding: 8, resource: out_confidence.as_entire_binding() },
            ],
        });
        let mut encoder = device.create_command_encoder(&wgpu::CommandEncoderDescriptor { label: Some("backproject") });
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
                label: Some("uv atlas"),
                color_attachments: &[clear(&apv), clear(&anv)],
                depth_stencil_attachment: None,
                timestamp_writes: None,
                occlusion_query_set: None,
                multiview_mask: None,
            });
            pass.set_pipeline(&self.atlas_pipeline);
            pass.set_vertex_buffer(0, mesh.vertex_buffer.slice(..));
            pass.set_index_buffer(mesh.index_buffer.slice(..), wgpu::IndexFormat::Uint32);
            pass.draw_indexed(0..mesh.index_count, 0, 0..1);
        }
        {
            let mut pass = encoder.begin_compute_pass(&wgpu::ComputePassDescriptor {
                label: Some("backproject"),
                timestamp_writes: None,
            });
            pass.set_pipeline(&self.gather_pipeline);
            pass.set_bind_group(0, &group, &[]);
            pass.dispatch_workgroups(width.div_ceil(8), height.div_ceil(8), 1);
        }
        queue.submit([encoder.finish()]);
        Ok(GpuBackprojectOutput { width, height, color: out_color, confidence: out_confidence })
    }
}

impl GpuBackprojectOutput {
    /// Reads the result back into the CPU reference's type.
    ///
    /// # Errors
    /// [`GpuTextureError::ReadBack`] when mapping fails.
    pub async fn read(&self, device: &wgpu::Device, queue: &wgpu::Queue) -> Result<BackprojectResult, GpuTextureError> {
        let copy = |src: &wgpu::Buffer| {
            let staging = device.create_buffer(&wgpu::BufferDescriptor {
                label: Some("backproject read-back"),
                size: src.size(),
                usage: wgpu::BufferUsages::COPY_DST | wgpu::BufferUsages::MAP_READ,
                mapped_at_creation: false,
            });
            let mut encoder =
                device.create_command_encoder(&wgpu::CommandEncoderDescriptor { label: Some("backproject read-back") });
            encoder.copy_buffer_to_buffer(src, 0, &staging, 0, src.size());
            queue.submit([encoder.finish()]);
            staging
        };
        let (cs, fs) = (copy(&self.color), copy(&self.confidence));
        let color_bytes = map_read(device, &cs).await?;
        let conf_bytes = map_read(device, &fs).await?;
        let color: Vec<[f32; 4]> = color_bytes.chunks_exact(16).map(bytemuck::pod_read_unaligned::<[f32; 4]>).collect();
        let confidence: Vec<f32> = conf_bytes.chunks_exact(4).map(bytemuck::pod_read_unaligned::<f32>).collect();
        Ok(BackprojectResult { width: self.width, height: self.height, color, confidence })
    }
}

/// The GPU back-projection as the texturing pipeline's
/// [`zeroscene_core::texturing::Backprojector`] (native: it blocks on the read-back), e.g.
/// `zeroscene texture --device gpu`. Each call uploads the mesh, renders the views' condition
/// maps on the GPU (their depth and edges decide visibility, as the CPU reference's maps do) and
/// gathers the views into an atlas of the CPU atlas's size.
#[cfg(not(target_arch = "wasm32"))]
#[derive(Debug)]
pub struct GpuTexturingBackprojector<'a> {
    pub device: &'a wgpu::Device,
    pub queue: &'a wgpu::Queue,
    /// The condition settings the CPU maps were rendered with.
    pub condition: zeroscene_core::texturing::backproject::ConditionConfig,
    /// Described in [`zeroscene_core::texturing::Backprojector::implementation`].
    pub adapter: String,
    conditions: crate::condition::GpuConditionRenderer,
    gather: GpuBackprojector,
}

#[cfg(not(target_arch = "wasm32"))]
impl<'a> GpuTexturingBackprojector<'a> {
    pub fn new(
        device: &'a wgpu::Device,
        queue: &'a wgpu::Queue,
        condition: zeroscene_core::texturing::backproject::ConditionConfig,
        adapter: String,
    ) -> Self {
        Self {
            device,
            queue,
            condition,
            adapter,
            conditions: crate::condition::GpuConditionRenderer::new(device),
            gather: GpuBackprojector::new(device),
        }
    }
}

#[cfg(not(target_arch = "wasm32"))]
impl zeroscene_core::texturing::Backprojector for GpuTexturingBackprojector<'_> {
    fn implementation(&self) -> String {
        format!("gpu:{}", self.adapter)
    }

    fn backproject(
        &self,
        mesh: &zeroscene_core::geom::mesh::Mesh,
        atlas: &zeroscene_core::texturing::backproject::TexelAtlas,
        views: &[zeroscene_core::texturing::backproject::ViewImage<'_>],
        config: &TextureBackprojectConfig,
    ) -> Result<BackprojectResult, zeroscene_core::texturing::backproject::BackprojectError> {
        use zeroscene_core::texturing::backproject::BackprojectError;
        let device_error = |e: GpuTextureError| match e {
            GpuTextureError::NoUvs => BackprojectError::NoUvs,
            other => BackprojectError::Device(other.to_string()),
        };
        let gpu_mesh = GpuMesh::new(self.device, mesh).map_err(device_error)?;
        let list: Vec<View> = views.iter().map(|v| *v.view).collect();
        let images: Vec<Rgba8Image> = views.iter().map(|v| v.image.clone()).collect();
        let targets =
            self.conditions.render(self.device, self.queue, &gpu_mesh, &list, &self.condition).map_err(device_error)?;
        let out = self
            .gather
            .run(self.device, self.queue, &gpu_mesh, &targets, &list, &images, atlas.width, atlas.height, config)
            .map_err(device_error)?;
        pollster::block_on(out.read(self.device, self.queue)).map_err(device_error)
    }
}

/// The texturing pipeline's condition maps G ([`zeroscene_core::texturing::ConditionRenderer`])
/// rendered on the GPU (native: it blocks on the read-back): what the generator of a texture
/// edit is conditioned on when the server has a GPU. Each call uploads the mesh and renders one
/// view.
#[cfg(not(target_arch = "wasm32"))]
#[derive(Debug)]
pub struct GpuTexturingConditions<'a> {
    pub device: &'a wgpu::Device,
    pub queue: &'a wgpu::Queue,
    conditions: crate::condition::GpuConditionRenderer,
}

#[cfg(not(target_arch = "wasm32"))]
impl<'a> GpuTexturingConditions<'a> {
    pub fn new(device: &'a wgpu::Device, queue: &'a wgpu::Queue) -> Self {
        Self { device, queue, conditions: crate::condition::GpuConditionRenderer::new(device) }
    }
}

#[cfg(not(target_arch = "wasm32"))]
impl zeroscene_core::texturing::ConditionRenderer for GpuTexturingConditions<'_> {
    fn render(
        &self,
        mesh: &zeroscene_core::geom::mesh::Mesh,
        view: &View,
        config: &zeroscene_core::texturing::backproject::ConditionConfig,
    ) -> Result<
        zeroscene_core::texturing::backproject::ConditionMaps,
        zeroscene_core::texturing::backproject::BackprojectError,
    > {
        use zeroscene_core::texturing::backproject::BackprojectError;
        let device_error = |e: GpuTextureError| BackprojectError::Device(e.to_string());
        let gpu_mesh = GpuMesh::new(self.device, mesh).map_err(device_error)?;
        let targets = self
            .conditions
            .render(self.device, self.queue, &gpu_mesh, std::slice::from_ref(view), config)
            .map_err(device_error)?;
        let mut maps = pollster::block_on(targets.read_maps(self.device, self.queue)).map_err(device_error)?;
        maps.pop().ok_or_else(|| BackprojectError::Device("the GPU returned no condition maps".to_owned()))
    }
}

#[cfg(all(test, not(target_arch = "wasm32")))]
#[allow(clippy::unwrap_used, clippy::expect_used)]
mod tests {
    use super::*;
    use zeroscene_core::geom::mesh::Mesh;
    use zeroscene_core::texturing::backproject::masked_psnr_rgb;
    use zeroscene_core::texturing::materials::ProceduralMaterial;
    use zeroscene_core::texturing::uv_atlas::{unwrap_uvs, UvAtlasConfig};
    use zeroscene_core::texturing::views::ViewSetConfig;
    use zeroscene_core::texturing::{
        texture_mesh_with, CpuBackprojector, CpuConditionRenderer, ProceduralGenerator, TexturingConfig,
        TexturingStages,
    };

    /// The whole progressive pipeline with the GPU back-projection plugged in gives the CPU
    /// reference's texture (lavapipe here).
    #[test]
    fn texturing_with_the_gpu_backprojector_matches_the_cpu_reference() {
        let gpu = pollster::block_on(crate::context::GpuContext::new_headless()).expect("a wgpu adapter (lavapipe)");
        let mut mesh = Mesh::uv_sphere(0.1, 32, 16);
        mesh.uvs.clear();
        let mesh = unwrap_uvs(&mesh, &UvAtlasConfig { texture_size: 256, ..UvAtlasConfig::default() }).unwrap().mesh;
        let procedural = ProceduralGenerator { material: ProceduralMaterial::from_prompt("green marble", 0.2) };
        let stages = TexturingStages {
            generator: &procedural,
            renderer: &CpuConditionRenderer,
            delight: None,
            super_resolve: None,
        };
        let mut config =
            TexturingConfig { texture_size: 256, super_resolution_size: None, ..TexturingConfig::default() };
        config.views = ViewSetConfig { resolution: 192, ..ViewSetConfig::default() };
        let bp = GpuTexturingBackprojector::new(&gpu.device, &gpu.queue, config.condition, gpu.adapter_summary());
        let on_gpu = texture_mesh_with(&mesh, "green marble", &stages, &bp, &config, &mut |_| true).unwrap();
        let on_cpu =
            texture_mesh_with(&mesh, "green marble", &stages, &CpuBackprojector, &config, &mut |_| true).unwrap();
        assert!(on_gpu.implementations[3].starts_with("gpu:"), "{:?}", on_gpu.implementations);
        let atlas = zeroscene_core::texturing::backproject::rasterize_uv_atlas(&mesh, 256, 256).unwrap();
        let psnr = masked_psnr_rgb(&on_gpu.base_color, &on_cpu.base_color, &atlas.covered).unwrap();
        assert!(psnr > 35.0, "GPU vs CPU texture: {psnr:.1} dB");
        assert!(
            (on_gpu.seen_fraction - on_cpu.seen_fraction).abs() < 0.01,
            "{} vs {}",
            on_gpu.seen_fraction,
            on_cpu.seen_fraction
        );
        assert!((on_gpu.view_disagreement - on_cpu.view_disagreement).abs() < 0.01);
        // Mask-guided progression on the GPU: later views paint less than the first.
        let painted: Vec<usize> = on_gpu.masks.iter().map(|m| m.iter().filter(|&&b| b).count()).collect();
        assert!(painted[1] < painted[0] && painted[4] < painted[0], "{painted:?}");
    }
}
