//! GPU picking ([`Renderer::request_pick`], [`Renderer::pick_blocking`]): the id-buffer pass and
//! the read-back of the pixel under the cursor.

#[cfg(not(target_arch = "wasm32"))]
use super::types::PickHit;
use super::types::{Lighting, MeshDraw, PendingPick, RenderError, ViewCamera, DEPTH_FORMAT, PICK_FORMAT};
use super::Renderer;
use wgpu::util::DeviceExt;

impl Renderer {
    /// GPU picking: draws `draws` seen through `view` into a `width` x `height` id buffer and
    /// copies the pixel `(x, y)` (pixels of that size, origin top left) for reading with
    /// [`PendingPick::read`]. Pixels outside the target read as "nothing".
    ///
    /// # Errors
    /// As [`Renderer::render`].
    pub fn request_pick(
        &mut self,
        width: u32,
        height: u32,
        view: &ViewCamera,
        draws: &[MeshDraw],
        x: u32,
        y: u32,
    ) -> Result<PendingPick, RenderError> {
        self.prepare_frame(width, height, view, draws, &Lighting::default())?;
        let max = self.device.limits().max_texture_dimension_2d;
        if width > max || height > max {
            return Err(RenderError::BadTargetSize { width, height });
        }
        let instances: Vec<(usize, usize)> = draws
            .iter()
            .enumerate()
            .flat_map(|(d, draw)| (0..draw.world_from_object.len()).map(move |i| (d, i)))
            .collect();
        let ids: Vec<u32> = (1..=instances.len() as u32).collect();
        let id_buffer = self.device.create_buffer_init(&wgpu::util::BufferInitDescriptor {
            label: Some("pick ids"),
            contents: bytemuck::cast_slice(if ids.is_empty() { &[0u32][..] } else { &ids }),
            usage: wgpu::BufferUsages::VERTEX,
        });
        let (texture, id_view, depth_view) = match &self.pick_target {
            Some((t, v, d, w, h)) if *w == width && *h == height => (t.clone(), v.clone(), d.clone()),
            _ => {
                let size = wgpu::Extent3d { width, height, depth_or_array_layers: 1 };
                let make = |label, format, usage| {
                    self.device.create_texture(&wgpu::TextureDescriptor {
                        label: Some(label),
                        size,
                        mip_level_count: 1,
                        sample_count: 1,
                        dimension: wgpu::TextureDimension::D2,
                        format,
                        usage,
                        view_formats: &[],
                    })
                };
                let texture = make(
                    "pick ids",
                    PICK_FORMAT,
                    wgpu::TextureUsages::RENDER_ATTACHMENT | wgpu::TextureUsages::COPY_SRC,
                );
                let depth = make("pick depth", DEPTH_FORMAT, wgpu::TextureUsages::RENDER_ATTACHMENT);
                let (v, d) = (texture.create_view(&Default::default()), depth.create_view(&Default::default()));
                self.pick_target = Some((texture.clone(), v.clone(), d.clone(), width, height));
                (texture, v, d)
            }
        };
        let staging = self.device.create_buffer(&wgpu::BufferDescriptor {
            label: Some("pick read-back"),
            size: u64::from(wgpu::COPY_BYTES_PER_ROW_ALIGNMENT),
            usage: wgpu::BufferUsages::COPY_DST | wgpu::BufferUsages::MAP_READ,
            mapped_at_creation: false,
        });
        let mut encoder = self.device.create_command_encoder(&wgpu::CommandEncoderDescriptor { label: Some("pick") });
        {
            let mut pass = encoder.begin_render_pass(&wgpu::RenderPassDescriptor {
                label: Some("pick"),
                color_attachments: &[Some(wgpu::RenderPassColorAttachment {
                    view: &id_view,
                    depth_slice: None,
                    resolve_target: None,
                    ops: wgpu::Operations {
                        load: wgpu::LoadOp::Clear(wgpu::Color::TRANSPARENT),
                        store: wgpu::StoreOp::Store,
                    },
                })],
                depth_stencil_attachment: Some(wgpu::RenderPassDepthStencilAttachment {
                    view: &depth_view,
                    depth_ops: Some(wgpu::Operations { load: wgpu::LoadOp::Clear(1.0), store: wgpu::StoreOp::Discard }),
                    stencil_ops: None,
                }),
                timestamp_writes: None,
                occlusion_query_set: None,
                multiview_mask: None,
            });
            pass.set_bind_group(0, &self.camera_bind_group, &[]);
            pass.set_vertex_buffer(1, self.instance_buffer.slice(..));
            pass.set_vertex_buffer(2, id_buffer.slice(..));
            let mut first_instance = 0u32;
            for draw in draws {
                let count = draw.world_from_object.len() as u32;
                let mesh = &self.meshes[draw.mesh.0];
                if count > 0 {
                    pass.set_pipeline(if mesh.double_sided {
                        &self.pick_pipeline_double_sided
                    } else {
                        &self.pick_pipeline_culled
                    });
                    pass.set_vertex_buffer(0, mesh.vertex_buffer.slice(..));
                    pass.set_index_buffer(mesh.index_buffer.slice(..), wgpu::IndexFormat::Uint32);
                    pass.draw_indexed(0..mesh.index_count, 0, first_instance..first_instance + count);
                }
                first_instance += count;
            }
        }
        if x < width && y < height {
            encoder.copy_texture_to_buffer(
                wgpu::TexelCopyTextureInfo {
                    texture: &texture,
                    mip_level: 0,
                    origin: wgpu::Origin3d { x, y, z: 0 },
                    aspect: wgpu::TextureAspect::All,
                },
                wgpu::TexelCopyBufferInfo {
                    buffer: &staging,
                    layout: wgpu::TexelCopyBufferLayout {
                        offset: 0,
                        bytes_per_row: Some(wgpu::COPY_BYTES_PER_ROW_ALIGNMENT),
                        rows_per_image: Some(1),
                    },
                },
                wgpu::Extent3d { width: 1, height: 1, depth_or_array_layers: 1 },
            );
        }
        self.queue.submit([encoder.finish()]);
        Ok(PendingPick { staging, instances })
    }

    /// [`Renderer::request_pick`] and waiting for the result (native only: the browser cannot
    /// block on the GPU).
    ///
    /// # Errors
    /// As [`Renderer::render`]; [`RenderError::ReadBack`] when the copy cannot be mapped.
    #[cfg(not(target_arch = "wasm32"))]
    pub fn pick_blocking(
        &mut self,
        width: u32,
        height: u32,
        view: &ViewCamera,
        draws: &[MeshDraw],
        x: u32,
        y: u32,
    ) -> Result<Option<PickHit>, RenderError> {
        let pending = self.request_pick(width, height, view, draws, x, y)?;
        let (sender, receiver) = std::sync::mpsc::channel();
        pending.read(move |r| {
            // The receiver waits below; a failed send only means it was dropped.
            let _ = sender.send(r);
        });
        self.device.poll(wgpu::PollType::wait_indefinitely()).map_err(|e| RenderError::ReadBack(e.to_string()))?;
        receiver.recv().map_err(|e| RenderError::ReadBack(e.to_string()))?
    }
}
