//! The mesh renderer: uploads [`zeroscene_core::geom::mesh::Mesh`]es once, then draws any number of
//! instances of them (per-instance model matrices) from an [`OrbitCamera`] into a colour
//! target: a browser canvas's surface texture or an [`crate::offscreen::OffscreenTarget`].
//!
//! Over 700 lines since the 120-column formatting: the renderer's pipelines, uploads and
//! draw pass share one set of bind-group layouts; its types and GPU picking are in `types.rs`
//! and `pick.rs`.
//!
//! Shading (`shaders/mesh.wgsl`): glTF 2.0 metallic-roughness - Lambert + GGX from one
//! directional light plus an environment light (a sky/ground environment from
//! [`Lighting::ambient_sky`] / [`Lighting::ambient_ground`]: diffuse irradiance at the normal, and
//! specular reflection of the environment in the mirror direction, blurred with roughness and
//! weighted by the split-sum environment BRDF, so metals reflect the sky and the ground) - with the material's base colour (sRGB),
//! metallic-roughness (linear, G = roughness, B = metallic) and tangent-space normal (linear,
//! `normalTexture.scale` applied to X and Y) textures. Missing textures are bound as 1x1
//! defaults (white; flat [`FLAT_NORMAL_RGBA8`]) and flagged in the material uniform, so a mesh
//! without a normal map shades exactly as it did before normal mapping existed.
//!
//! Tangents are per vertex, computed on the CPU at upload by
//! [`zeroscene_core::geom::mesh::compute_tangents`] (handedness in w) and sent as their own vertex
//! buffer, rather than per pixel from screen-space derivatives (a cotangent frame): they are
//! the very tangents the GLB export writes as `TANGENT`, so the viewport, native renders and
//! external glTF viewers agree on a texture edit's relief; they are smooth across the triangles
//! of a chart (derivative frames are faceted per triangle and noisy under minification); and
//! the fragment shader needs no `dpdx`/`dpdy`, so it has no derivative uniformity
//! constraints beyond the unconditional `textureSample`s (WGSL requires uniform control flow
//! for those; the normal map is sampled unconditionally and only its use is gated). Meshes
//! without a normal map (or without UVs, which a normal map needs) get a zeroed tangent
//! buffer and skip the perturbation.
//!
//! GPU picking ([`Renderer::request_pick`]): an id-buffer pass draws every instance with its
//! index in the frame into an [`PICK_FORMAT`] target (same depth test and culling as the lit
//! pass) and copies the one pixel under the cursor back; the browser reads it when the map
//! promise resolves, native code after a device poll ([`Renderer::pick_blocking`]).
//!
//! Files: `types.rs` the public types, `pick.rs` GPU picking, this file the renderer itself.
//!
//! Invariant: the renderer knows nothing of the viewer (no DOM, no input, no app state); it
//! is reused unchanged by the scene viewer, the native tests and the headless CLI.

use glam::Vec3;
use wgpu::util::DeviceExt;
use zeroscene_core::geom::mesh::{compute_tangents, Mesh, Rgba8Image};

use crate::camera::OrbitCamera;
use crate::gpu_types::{CameraUniform, InstanceRaw, LineVertex, MaterialUniform, Vertex, TANGENT_LAYOUT};
use crate::shaders;

mod pick;
mod types;

pub use types::{
    FrameSettings, Lighting, MeshDraw, MeshId, PendingPick, PickHit, RenderError, ViewCamera, DEPTH_FORMAT,
    FLAT_NORMAL_RGBA8, PICK_FORMAT,
};

/// One `u32` pick id per instance (vertex buffer 2 of the pick pipeline, `@location(10)`).
const PICK_ID_LAYOUT: wgpu::VertexBufferLayout<'static> = wgpu::VertexBufferLayout {
    array_stride: 4,
    step_mode: wgpu::VertexStepMode::Instance,
    attributes: &[wgpu::VertexAttribute { format: wgpu::VertexFormat::Uint32, offset: 0, shader_location: 10 }],
};

struct GpuMesh {
    vertex_buffer: wgpu::Buffer,
    /// [`TANGENT_LAYOUT`] per vertex (zeros when the material has no normal map).
    tangent_buffer: wgpu::Buffer,
    index_buffer: wgpu::Buffer,
    index_count: u32,
    material_bind_group: wgpu::BindGroup,
    double_sided: bool,
}

/// Renders lit meshes with a depth buffer.
pub struct Renderer {
    device: wgpu::Device,
    queue: wgpu::Queue,
    color_format: wgpu::TextureFormat,
    pipeline_culled: wgpu::RenderPipeline,
    pipeline_double_sided: wgpu::RenderPipeline,
    camera_buffer: wgpu::Buffer,
    camera_bind_group: wgpu::BindGroup,
    material_layout: wgpu::BindGroupLayout,
    sampler: wgpu::Sampler,
    meshes: Vec<GpuMesh>,
    instance_buffer: wgpu::Buffer,
    instance_capacity: usize,
    depth: Option<(wgpu::TextureView, u32, u32)>,
    line_pipeline: wgpu::RenderPipeline,
    /// Line-list vertices drawn after the meshes (see [`Renderer::set_lines`]).
    lines: Option<(wgpu::Buffer, u32)>,
    /// The same line shader without depth test, drawn last (gizmo handles).
    overlay_line_pipeline: wgpu::RenderPipeline,
    overlay_lines: Option<(wgpu::Buffer, u32)>,
    pick_pipeline_culled: wgpu::RenderPipeline,
    pick_pipeline_double_sided: wgpu::RenderPipeline,
    /// Id buffer and its depth buffer, kept while the size stays.
    pick_target: Option<(wgpu::Texture, wgpu::TextureView, wgpu::TextureView, u32, u32)>,
}

impl std::fmt::Debug for Renderer {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Renderer")
            .field("color_format", &self.color_format)
            .field("meshes", &self.meshes.len())
            .finish()
    }
}

impl Renderer {
    /// Creates the pipelines for targets of `color_format` (use a non-sRGB format: the shader
    /// writes sRGB-encoded values).
    pub fn new(device: &wgpu::Device, queue: &wgpu::Queue, color_format: wgpu::TextureFormat) -> Self {
        let module = shaders::create_module(device, &shaders::MESH);
        let camera_layout = device.create_bind_group_layout(&wgpu::BindGroupLayoutDescriptor {
            label: Some("camera"),
            entries: &[wgpu::BindGroupLayoutEntry {
                binding: 0,
                visibility: wgpu::ShaderStages::VERTEX_FRAGMENT,
                ty: wgpu::BindingType::Buffer {
                    ty: wgpu::BufferBindingType::Uniform,
                    has_dynamic_offset: false,
                    min_binding_size: wgpu::BufferSize::new(std::mem::size_of::<CameraUniform>() as u64),
                },
                count: None,
            }],
        });
        let texture_entry = |binding| wgpu::BindGroupLayoutEntry {
            binding,
            visibility: wgpu::ShaderStages::FRAGMENT,
            ty: wgpu::BindingType::Texture {
                sample_type: wgpu::TextureSampleType::Float { filterable: true },
                view_dimension: wgpu::TextureViewDimension::D2,
                multisampled: false,
            },
            count: None,
        };
        let material_layout = device.create_bind_group_layout(&wgpu::BindGroupLayoutDescriptor {
            label: Some("material"),
            entries: &[
                wgpu::BindGroupLayoutEntry {
                    binding: 0,
                    visibility: wgpu::ShaderStages::FRAGMENT,
                    ty: wgpu::BindingType::Buffer {
                        ty: wgpu::BufferBindingType::Uniform,
                        has_dynamic_offset: false,
                        min_binding_size: wgpu::BufferSize::new(std::mem::size_of::<MaterialUniform>() as u64),
                    },
                    count: None,
                },
                texture_entry(1),
                texture_entry(2),
                wgpu::BindGroupLayoutEntry {
                    binding: 3,
                    visibility: wgpu::ShaderStages::FRAGMENT,
                    ty: wgpu::BindingType::Sampler(wgpu::SamplerBindingType::Filtering),
                    count: None,
                },
                texture_entry(4),
            ],
        });
        let layout = device.create_pipeline_layout(&wgpu::PipelineLayoutDescriptor {
            label: Some("mesh"),
            bind_group_layouts: &[Some(&camera_layout), Some(&material_layout)],
            immediate_size: 0,
        });
        let make_pipeline = |cull_mode| {
            device.create_render_pipeline(&wgpu::RenderPipelineDescriptor {
                label: Some("mesh"),
                layout: Some(&layout),
                vertex: wgpu::VertexState {
                    module: &module,
                    entry_point: Some(shaders::VERTEX_ENTRY),
                    compilation_options: Default::default(),
                    buffers: &[Some(Vertex::LAYOUT), Some(InstanceRaw::LAYOUT), Some(TANGENT_LAYOUT)],
                },
                primitive: wgpu::PrimitiveState {
                    topology: wgpu::PrimitiveTopology::TriangleList,
                    front_face: wgpu::FrontFace::Ccw,
                    cull_mode,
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
                    targets: &[Some(wgpu::ColorTargetState {
                        format: color_format,
                        blend: None,
                        write_mask: wgpu::ColorWrites::ALL,
                    })],
                }),
                multiview_mask: None,
                cache: None,
            })
        };
        let line_module = shaders::create_module(device, &shaders::LINES);
        let line_layout = device.create_pipeline_layout(&wgpu::PipelineLayoutDescriptor {
            label: Some("lines"),
            bind_group_layouts: &[Some(&camera_layout)],
            immediate_size: 0,
        });
        let make_line_pipeline = |depth_compare, depth_write| {
            device.create_render_pipeline(&wgpu::RenderPipelineDescriptor {
                label: Some("lines"),
                layout: Some(&line_layout),
                vertex: wgpu::VertexState {
                    module: &line_module,
                    entry_point: Some(shaders::VERTEX_ENTRY),
                    compilation_options: Default::default(),
                    buffers: &[Some(LineVertex::LAYOUT)],
                },
                primitive: wgpu::PrimitiveState { topology: wgpu::PrimitiveTopology::LineList, ..Default::default() },
                depth_stencil: Some(wgpu::DepthStencilState {
                    format: DEPTH_FORMAT,
                    depth_write_enabled: Some(depth_write),
                    depth_compare: Some(depth_compare),
                    stencil: Default::default(),
                    bias: Default::default(),
                }),
                multisample: Default::default(),
                fragment: Some(wgpu::FragmentState {
                    module: &line_module,
                    entry_point: Some(shaders::FRAGMENT_ENTRY),
                    compilation_options: Default::default(),
                    targets: &[Some(wgpu::ColorTargetState {
                        format: color_format,
                        blend: None,
                        write_mask: wgpu::ColorWrites::ALL,
                    })],
                }),
                multiview_mask: None,
                cache: None,
            })
        };
        let line_pipeline = make_line_pipeline(wgpu::CompareFunction::LessEqual, true);
        let overlay_line_pipeline = make_line_pipeline(wgpu::CompareFunction::Always, false);
        let pick_module = shaders::create_module(device, &shaders::PICK);
        let pick_layout = device.create_pipeline_layout(&wgpu::PipelineLayoutDescriptor {
            label: Some("pick"),
            bind_group_layouts: &[Some(&camera_layout)],
            immediate_size: 0,
        });
        let make_pick_pipeline = |cull_mode| {
            device.create_render_pipeline(&wgpu::RenderPipelineDescriptor {
                label: Some("pick"),
                layout: Some(&pick_layout),
                vertex: wgpu::VertexState {
                    module: &pick_module,
                    entry_point: Some(shaders::VERTEX_ENTRY),
                    compilation_options: Default::default(),
                    buffers: &[Some(Vertex::LAYOUT), Some(InstanceRaw::LAYOUT), Some(PICK_ID_LAYOUT)],
                },
                primitive: wgpu::PrimitiveState {
                    topology: wgpu::PrimitiveTopology::TriangleList,
                    front_face: wgpu::FrontFace::Ccw,
                    cull_mode,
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
                    module: &pick_module,
                    entry_point: Some(shaders::FRAGMENT_ENTRY),
                    compilation_options: Default::default(),
                    targets: &[Some(wgpu::ColorTargetState {
                        format: PICK_FORMAT,
                        blend: None,
                        write_mask: wgpu::ColorWrites::ALL,
                    })],
                }),
                multiview_mask: None,
                cache: None,
            })
        };
        let pick_pipeline_culled = make_pick_pipeline(Some(wgpu::Face::Back));
        let pick_pipeline_double_sided = make_pick_pipeline(None);
        let pipeline_culled = make_pipeline(Some(wgpu::Face::Back));
        let pipeline_double_sided = make_pipeline(None);
        let camera_buffer = device.create_buffer(&wgpu::BufferDescriptor {
            label: Some("camera"),
            size: std::mem::size_of::<CameraUniform>() as u64,
            usage: wgpu::BufferUsages::UNIFORM | wgpu::BufferUsages::COPY_DST,
            mapped_at_creation: false,
        });
        let camera_bind_group = device.create_bind_group(&wgpu::BindGroupDescriptor {
            label: Some("camera"),
            layout: &camera_layout,
            entries: &[wgpu::BindGroupEntry { binding: 0, resource: camera_buffer.as_entire_binding() }],
        });
        let sampler = device.create_sampler(&wgpu::SamplerDescriptor {
            label: Some("material"),
            address_mode_u: wgpu::AddressMode::Repeat,
            address_mode_v: wgpu::AddressMode::Repeat,
            mag_filter: wgpu::FilterMode::Linear,
            min_filter: wgpu::FilterMode::Linear,
            ..Default::default()
        });
        let instance_capacity = 64;
        let instance_buffer = Self::create_instance_buffer(device, instance_capacity);
        Self {
            device: device.clone(),
            queue: queue.clone(),
            color_format,
            pipeline_culled,
            pipeline_double_sided,
            camera_buffer,
            camera_bind_group,
            material_layout,
            sampler,
            meshes: Vec::new(),
            instance_buffer,
            instance_capacity,
            depth: None,
            line_pipeline,
            lines: None,
            overlay_line_pipeline,
            overlay_lines: None,
            pick_pipeline_culled,
            pick_pipeline_double_sided,
            pick_target: None,
        }
    }

    /// Sets line-list vertices drawn on top of everything (no depth test), e.g. gizmo handles;
    /// an empty slice draws none (the default).
    pub fn set_overlay_lines(&mut self, vertices: &[LineVertex]) {
        self.overlay_lines = Self::line_buffer(&self.device, vertices);
    }

    fn line_buffer(device: &wgpu::Device, vertices: &[LineVertex]) -> Option<(wgpu::Buffer, u32)> {
        let count = (vertices.len() / 2 * 2) as u32;
        (count > 0).then(|| {
            let buffer = device.create_buffer_init(&wgpu::util::BufferInitDescriptor {
                label: Some("lines"),
                contents: bytemuck::cast_slice(&vertices[..count as usize]),
                usage: wgpu::BufferUsages::VERTEX,
            });
            (buffer, count)
        })
    }

    /// Sets the line list (pairs of vertices, world frame) drawn after the meshes in every
    /// frame until replaced; an empty slice draws no lines (the default).
    pub fn set_lines(&mut self, vertices: &[LineVertex]) {
        self.lines = Self::line_buffer(&self.device, vertices);
    }

    /// The colour format the pipelines were built for.
    pub fn color_format(&self) -> wgpu::TextureFormat {
        self.color_format
    }

    fn create_instance_buffer(device: &wgpu::Device, capacity: usize) -> wgpu::Buffer {
        device.create_buffer(&wgpu::BufferDescriptor {
            label: Some("instances"),
            size: (capacity * std::mem::size_of::<InstanceRaw>()) as u64,
            usage: wgpu::BufferUsages::VERTEX | wgpu::BufferUsages::COPY_DST,
            mapped_at_creation: false,
        })
    }

    fn create_texture(
        &self,
        name: &'static str,
        image: &Rgba8Image,
        format: wgpu::TextureFormat,
    ) -> Result<wgpu::TextureView, RenderError> {
        let max = self.device.limits().max_texture_dimension_2d;
        let expected = (image.width as usize) * (image.height as usize);
        if image.width == 0
            || image.height == 0
            || image.width > max
            || image.height > max
            || image.pixels.len() != expected
        {
            return Err(RenderError::BadTexture {
                name,
                width: image.width,
                height: image.height,
                pixels: image.pixels.len(),
            });
        }
        let size = wgpu::Extent3d { width: image.width, height: image.height, depth_or_array_layers: 1 };
        let texture = self.device.create_texture(&wgpu::TextureDescriptor {
            label: Some(name),
            size,
            mip_level_count: 1,
            sample_count: 1,
            dimension: wgpu::TextureDimension::D2,
            format,
            usage: wgpu::TextureUsages::TEXTURE_BINDING | wgpu::TextureUsages::COPY_DST,
            view_formats: &[],
        });
        self.queue.write_texture(
            wgpu::TexelCopyTextureInfo {
                texture: &texture,
                mip_level: 0,
                origin: wgpu::Origin3d::ZERO,
                aspect: wgpu::TextureAspect::All,
            },
            bytemuck::cast_slice(&image.pixels),
            wgpu::TexelCopyBufferLayout {
                offset: 0,
                bytes_per_row: Some(4 * image.width),
                rows_per_image: Some(image.height),
            },
            size,
        );
        Ok(texture.create_view(&Default::default()))
    }

    /// Uploads a mesh (missing normals are computed, missing UVs are zero) and its material.
    ///
    /// # Errors
    /// [`RenderError::InvalidMesh`] / [`RenderError::EmptyMesh`] for a mesh that fails
    /// [`Mesh::validate`] or has no triangles; [`RenderError::BadTexture`] for a texture whose
    /// pixel count does not match its size or that exceeds the device limit.
    pub fn upload_mesh(&mut self, mesh: &Mesh) -> Result<MeshId, RenderError> {
        mesh.validate()?;
        if mesh.triangle_count() == 0 {
            return Err(RenderError::EmptyMesh);
        }
        let mut with_normals;
        let mesh = if mesh.normals.is_empty() {
            with_normals = mesh.clone();
            with_normals.compute_normals();
            &with_normals
        } else {
            mesh
        };
        let vertices: Vec<Vertex> = (0..mesh.positions.len())
            .map(|i| Vertex {
                position_in_object: mesh.positions[i].to_array(),
                normal_in_object: mesh.normals[i].to_array(),
                uv: mesh.uvs.get(i).map_or([0.0, 0.0], |uv| uv.to_array()),
            })
            .collect();
        let vertex_buffer = self.device.create_buffer_init(&wgpu::util::BufferInitDescriptor {
            label: Some("vertices"),
            contents: bytemuck::cast_slice(&vertices),
            usage: wgpu::BufferUsages::VERTEX,
        });
        let index_buffer = self.device.create_buffer_init(&wgpu::util::BufferInitDescriptor {
            label: Some("indices"),
            contents: bytemuck::cast_slice(&mesh.indices),
            usage: wgpu::BufferUsages::INDEX,
        });
        let material = &mesh.material;
        // A normal map needs UVs (as in the GLB export, which drops textures without them).
        let has_normal_texture = material.normal_texture.is_some() && !mesh.uvs.is_empty();
        let tangent_buffer = if has_normal_texture {
            let tangents = compute_tangents(&mesh.positions, &mesh.normals, &mesh.uvs, &mesh.indices);
            self.device.create_buffer_init(&wgpu::util::BufferInitDescriptor {
                label: Some("tangents"),
                contents: bytemuck::cast_slice(&tangents),
                usage: wgpu::BufferUsages::VERTEX,
            })
        } else {
            // The shader reads the attribute but ignores it; wgpu zero-fills new buffers.
            self.device.create_buffer(&wgpu::BufferDescriptor {
                label: Some("tangents (unused)"),
                size: TANGENT_LAYOUT.array_stride * mesh.positions.len() as u64,
                usage: wgpu::BufferUsages::VERTEX,
                mapped_at_creation: false,
            })
        };
        let white = Rgba8Image::new(1, 1, [255; 4]);
        let flat_normal = Rgba8Image::new(1, 1, FLAT_NORMAL_RGBA8);
        let base_color = self.create_texture(
            "base_color",
            material.base_color_texture.as_ref().unwrap_or(&white),
            wgpu::TextureFormat::Rgba8UnormSrgb,
        )?;
        let metallic_roughness = self.create_texture(
            "metallic_roughness",
            material.metallic_roughness_texture.as_ref().unwrap_or(&white),
            wgpu::TextureFormat::Rgba8Unorm,
        )?;
        let normal = self.create_texture(
            "normal",
            material.normal_texture.as_ref().filter(|_| has_normal_texture).unwrap_or(&flat_normal),
            wgpu::TextureFormat::Rgba8Unorm,
        )?;
        let uniform = MaterialUniform {
            base_color_factor: material.base_color_factor,
            metallic_factor: material.metallic_factor,
            roughness_factor: material.roughness_factor,
            has_base_color_texture: u32::from(material.base_color_texture.is_some()),
            double_sided: u32::from(material.double_sided),
            has_normal_texture: u32::from(has_normal_texture),
            normal_scale: if material.normal_scale.is_finite() { material.normal_scale } else { 1.0 },
            padding: [0; 2],
        };
        let material_buffer = self.device.create_buffer_init(&wgpu::util::BufferInitDescriptor {
            label: Some("material"),
            contents: bytemuck::bytes_of(&uniform),
            usage: wgpu::BufferUsages::UNIFORM,
        });
        let material_bind_group = self.device.create_bind_group(&wgpu::BindGroupDescriptor {
            label: Some("material"),
            layout: &self.material_layout,
            entries: &[
                wgpu::BindGroupEntry { binding: 0, resource: material_buffer.as_entire_binding() },
                wgpu::BindGroupEntry { binding: 1, resource: wgpu::BindingResource::TextureView(&base_color) },
                wgpu::BindGroupEntry { binding: 2, resource: wgpu::BindingResource::TextureView(&metallic_roughness) },
                wgpu::BindGroupEntry { binding: 3, resource: wgpu::BindingResource::Sampler(&self.sampler) },
                wgpu::BindGroupEntry { binding: 4, resource: wgpu::BindingResource::TextureView(&normal) },
            ],
        });
        self.meshes.push(GpuMesh {
            vertex_buffer,
            tangent_buffer,
            index_buffer,
            index_count: mesh.indices.len() as u32,
            material_bind_group,
            double_sided: material.double_sided,
        });
        Ok(MeshId(self.meshes.len() - 1))
    }

    /// Number of uploaded meshes.
    pub fn mesh_count(&self) -> usize {
        self.meshes.len()
    }

    /// Drops every uploaded mesh (ids become invalid).
    pub fn clear_meshes(&mut self) {
        self.meshes.clear();
    }

    /// The camera uniform for a target of `width` x `height`.
    pub fn camera_uniform(camera: &OrbitCamera, lighting: &Lighting, width: u32, height: u32) -> CameraUniform {
        let aspect = width as f32 / height.max(1) as f32;
        Self::view_uniform(
            &ViewCamera {
                clip_from_world: camera.clip_from_world(aspect),
                position_in_world: camera.position_in_world(),
            },
            lighting,
        )
    }

    /// The camera uniform for an explicit view (e.g. the input photo's pinhole camera).
    pub fn view_uniform(view: &ViewCamera, lighting: &Lighting) -> CameraUniform {
        let l = lighting.light_direction_in_world.normalize_or(Vec3::Y);
        CameraUniform {
            clip_from_world: view.clip_from_world.to_cols_array_2d(),
            position_in_world: view.position_in_world.extend(1.0).to_array(),
            light_direction_in_world: l.extend(0.0).to_array(),
            light_color: lighting.light_color.extend(lighting.light_intensity).to_array(),
            ambient_sky: lighting.ambient_sky.extend(lighting.ambient_intensity).to_array(),
            ambient_ground: lighting.ambient_ground.extend(lighting.ambient_intensity).to_array(),
        }
    }

    /// Draws `draws` into `target` (a view of a `width` x `height` texture of the renderer's
    /// colour format) and submits the work.
    ///
    /// # Errors
    /// [`RenderError::UnknownMesh`] for an id not returned by [`Renderer::upload_mesh`];
    /// [`RenderError::BadTargetSize`] for a zero-sized target.
    pub fn render(
        &mut self,
        target: &wgpu::TextureView,
        width: u32,
        height: u32,
        camera: &OrbitCamera,
        draws: &[MeshDraw],
        settings: &FrameSettings,
    ) -> Result<(), RenderError> {
        let aspect = width as f32 / height.max(1) as f32;
        let view = ViewCamera {
            clip_from_world: camera.clip_from_world(aspect),
            position_in_world: camera.position_in_world(),
        };
        self.render_view(target, width, height, &view, draws, settings)
    }

    /// As [`Renderer::render`], from an explicit view-projection.
    ///
    /// # Errors
    /// As [`Renderer::render`].
    pub fn render_view(
        &mut self,
        target: &wgpu::TextureView,
        width: u32,
        height: u32,
        view: &ViewCamera,
        draws: &[MeshDraw],
        settings: &FrameSettings,
    ) -> Result<(), RenderError> {
        self.prepare_frame(width, height, view, draws, &settings.lighting)?;

        let depth_view = match &self.depth {
            Some((view, w, h)) if *w == width && *h == height => view.clone(),
            _ => {
                let texture = self.device.create_texture(&wgpu::TextureDescriptor {
                    label: Some("depth"),
                    size: wgpu::Extent3d { width, height, depth_or_array_layers: 1 },
                    mip_level_count: 1,
                    sample_count: 1,
                    dimension: wgpu::TextureDimension::D2,
                    format: DEPTH_FORMAT,
                    usage: wgpu::TextureUsages::RENDER_ATTACHMENT,
                    view_formats: &[],
                });
                let view = texture.create_view(&Default::default());
                self.depth = Some((view.clone(), width, height));
                view
            }
        };

        let mut encoder = self.device.create_command_encoder(&wgpu::CommandEncoderDescriptor { label: Some("frame") });
        {
            let [r, g, b, a] = settings.clear_color_srgb;
            let mut pass = encoder.begin_render_pass(&wgpu::RenderPassDescriptor {
                label: Some("mesh"),
                color_attachments: &[Some(wgpu::RenderPassColorAttachment {
                    view: target,
                    depth_slice: None,
                    resolve_target: None,
                    ops: wgpu::Operations {
                        load: wgpu::LoadOp::Clear(wgpu::Color { r, g, b, a }),
                        store: wgpu::StoreOp::Store,
                    },
                })],
                depth_stencil_attachment: Some(wgpu::RenderPassDepthStencilAttachment {
                    view: &depth_view,
                    depth_ops: Some(wgpu::Operations { load: wgpu::LoadOp::Clear(1.0), store: wgpu::StoreOp::Store }),
                    stencil_ops: None,
                }),
                timestamp_writes: None,
                occlusion_query_set: None,
                multiview_mask: None,
            });
            pass.set_bind_group(0, &self.camera_bind_group, &[]);
            pass.set_vertex_buffer(1, self.instance_buffer.slice(..));
            let mut first_instance = 0u32;
            for draw in draws {
                let count = draw.world_from_object.len() as u32;
                let mesh = &self.meshes[draw.mesh.0];
                if count > 0 {
                    pass.set_pipeline(if mesh.double_sided {
                        &self.pipeline_double_sided
                    } else {
                        &self.pipeline_culled
                    });
                    pass.set_bind_group(1, &mesh.material_bind_group, &[]);
                    pass.set_vertex_buffer(0, mesh.vertex_buffer.slice(..));
                    pass.set_vertex_buffer(2, mesh.tangent_buffer.slice(..));
                    pass.set_index_buffer(mesh.index_buffer.slice(..), wgpu::IndexFormat::Uint32);
                    pass.draw_indexed(0..mesh.index_count, 0, first_instance..first_instance + count);
                }
                first_instance += count;
            }
            if let Some((buffer, count)) = &self.lines {
                pass.set_pipeline(&self.line_pipeline);
                pass.set_vertex_buffer(0, buffer.slice(..));
                pass.draw(0..*count, 0..1);
            }
            if let Some((buffer, count)) = &self.overlay_lines {
                pass.set_pipeline(&self.overlay_line_pipeline);
                pass.set_vertex_buffer(0, buffer.slice(..));
                pass.draw(0..*count, 0..1);
            }
        }
        self.queue.submit([encoder.finish()]);
        Ok(())
    }

    /// Checks the draws and uploads the camera uniform and the instance matrices of a frame.
    fn prepare_frame(
        &mut self,
        width: u32,
        height: u32,
        view: &ViewCamera,
        draws: &[MeshDraw],
        lighting: &Lighting,
    ) -> Result<(), RenderError> {
        if width == 0 || height == 0 {
            return Err(RenderError::BadTargetSize { width, height });
        }
        if let Some(bad) = draws.iter().find(|d| d.mesh.0 >= self.meshes.len()) {
            return Err(RenderError::UnknownMesh(bad.mesh.0));
        }
        let uniform = Self::view_uniform(view, lighting);
        self.queue.write_buffer(&self.camera_buffer, 0, bytemuck::bytes_of(&uniform));
        let instances: Vec<InstanceRaw> =
            draws.iter().flat_map(|d| d.world_from_object.iter().map(|&m| InstanceRaw::new(m))).collect();
        if instances.len() > self.instance_capacity {
            self.instance_capacity = instances.len().next_power_of_two();
            self.instance_buffer = Self::create_instance_buffer(&self.device, self.instance_capacity);
        }
        if !instances.is_empty() {
            self.queue.write_buffer(&self.instance_buffer, 0, bytemuck::cast_slice(&instances));
        }
        Ok(())
    }
}
