//! An offscreen colour target with CPU read-back (native tests, headless CLI).

#[cfg(not(target_arch = "wasm32"))]
use zeroscene_core::geom::mesh::Rgba8Image;

use crate::renderer::RenderError;

/// Format of offscreen targets (non-sRGB: the shaders encode sRGB themselves).
pub const OFFSCREEN_FORMAT: wgpu::TextureFormat = wgpu::TextureFormat::Rgba8Unorm;

/// A `width` x `height` RGBA8 render target that can be copied back to the CPU.
#[derive(Debug)]
pub struct OffscreenTarget {
    pub texture: wgpu::Texture,
    pub view: wgpu::TextureView,
    pub width: u32,
    pub height: u32,
}

impl OffscreenTarget {
    /// Creates the target.
    ///
    /// # Errors
    /// [`RenderError::BadTargetSize`] when a side is zero or beyond the device limit.
    pub fn new(device: &wgpu::Device, width: u32, height: u32) -> Result<Self, RenderError> {
        let max = device.limits().max_texture_dimension_2d;
        if width == 0 || height == 0 || width > max || height > max {
            return Err(RenderError::BadTargetSize { width, height });
        }
        let texture = device.create_texture(&wgpu::TextureDescriptor {
            label: Some("offscreen"),
            size: wgpu::Extent3d { width, height, depth_or_array_layers: 1 },
            mip_level_count: 1,
            sample_count: 1,
            dimension: wgpu::TextureDimension::D2,
            format: OFFSCREEN_FORMAT,
            usage: wgpu::TextureUsages::RENDER_ATTACHMENT | wgpu::TextureUsages::COPY_SRC,
            view_formats: &[],
        });
        let view = texture.create_view(&Default::default());
        Ok(Self { texture, view, width, height })
    }

    /// Copies the target to the CPU, blocking until the GPU is done (native only: the browser
    /// cannot block on the GPU).
    ///
    /// # Errors
    /// [`RenderError::ReadBack`] when mapping the staging buffer or polling the device fails.
    #[cfg(not(target_arch = "wasm32"))]
    pub fn read_rgba8(&self, device: &wgpu::Device, queue: &wgpu::Queue) -> Result<Rgba8Image, RenderError> {
        let unpadded = 4 * self.width;
        let align = wgpu::COPY_BYTES_PER_ROW_ALIGNMENT;
        let padded = unpadded.div_ceil(align) * align;
        let staging = device.create_buffer(&wgpu::BufferDescriptor {
            label: Some("read-back"),
            size: u64::from(padded) * u64::from(self.height),
            usage: wgpu::BufferUsages::COPY_DST | wgpu::BufferUsages::MAP_READ,
            mapped_at_creation: false,
        });
        let mut encoder = device.create_command_encoder(&wgpu::CommandEncoderDescriptor { label: Some("read-back") });
        encoder.copy_texture_to_buffer(
            wgpu::TexelCopyTextureInfo {
                texture: &self.texture,
                mip_level: 0,
                origin: wgpu::Origin3d::ZERO,
                aspect: wgpu::TextureAspect::All,
            },
            wgpu::TexelCopyBufferInfo {
                buffer: &staging,
                layout: wgpu::TexelCopyBufferLayout {
                    offset: 0,
                    bytes_per_row: Some(padded),
                    rows_per_image: Some(self.height),
                },
            },
            wgpu::Extent3d { width: self.width, height: self.height, depth_or_array_layers: 1 },
        );
        queue.submit([encoder.finish()]);
        let (sender, receiver) = std::sync::mpsc::channel();
        staging.map_async(wgpu::MapMode::Read, .., move |result| {
            // The receiver outlives the poll below; a failed send only means it was dropped.
            let _ = sender.send(result);
        });
        device.poll(wgpu::PollType::wait_indefinitely()).map_err(|e| RenderError::ReadBack(e.to_string()))?;
        receiver
            .recv()
            .map_err(|e| RenderError::ReadBack(e.to_string()))?
            .map_err(|e| RenderError::ReadBack(e.to_string()))?;
        let mut image = Rgba8Image::new(self.width, self.height, [0; 4]);
        {
            let data = staging.get_mapped_range(..).map_err(|e| RenderError::ReadBack(e.to_string()))?;
            for (y, row) in data.chunks_exact(padded as usize).enumerate() {
                let out = &mut image.pixels[y * self.width as usize..(y + 1) * self.width as usize];
                for (px, chunk) in out.iter_mut().zip(row[..unpadded as usize].chunks_exact(4)) {
                    *px = [chunk[0], chunk[1], chunk[2], chunk[3]];
                }
            }
        }
        staging.unmap();
        Ok(image)
    }
}
