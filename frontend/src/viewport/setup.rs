//! WebGPU start-up: adapter, device, canvas surface and the renderer with the built-in test
//! scene.

use std::cell::RefCell;
use std::rc::Rc;

use wasm_bindgen::prelude::*;
use web_sys::HtmlCanvasElement;
use zeroscene_gpu::renderer::Renderer;
use zeroscene_gpu::test_scene::TestScene;

use super::frame::canvas_size;
use super::state::{Drag, Shared, Viewport};
use super::types::{ViewportOptions, ViewportStatus};

fn navigator_has_gpu() -> bool {
    web_sys::window()
        .and_then(|w| js_sys::Reflect::get(&w.navigator(), &JsValue::from_str("gpu")).ok())
        .is_some_and(|gpu| !gpu.is_undefined() && !gpu.is_null())
}

pub(super) async fn init(
    canvas: HtmlCanvasElement,
    options: ViewportOptions,
) -> Result<(Shared, String), ViewportStatus> {
    if !navigator_has_gpu() {
        let secure = web_sys::window().is_some_and(|w| w.is_secure_context());
        let reason = if secure {
            "navigator.gpu is undefined"
        } else {
            "navigator.gpu is undefined because this page is not a secure context: open it over https or from localhost"
        };
        return Err(ViewportStatus::NoWebGpu(reason.to_owned()));
    }
    let mut desc = wgpu::InstanceDescriptor::new_without_display_handle();
    desc.backends = wgpu::Backends::BROWSER_WEBGPU;
    let instance = wgpu::Instance::new(desc);
    let surface = instance
        .create_surface(wgpu::SurfaceTarget::Canvas(canvas.clone()))
        .map_err(|e| ViewportStatus::Error(format!("canvas surface: {e}")))?;
    let adapter = instance
        .request_adapter(&wgpu::RequestAdapterOptions {
            power_preference: wgpu::PowerPreference::HighPerformance,
            force_fallback_adapter: false,
            compatible_surface: Some(&surface),
            apply_limit_buckets: false,
        })
        .await
        .map_err(|e| ViewportStatus::NoWebGpu(format!("no WebGPU adapter: {e}")))?;
    let info = adapter.get_info();
    let adapter_text = [info.name.clone(), info.driver.clone(), info.driver_info.clone()]
        .into_iter()
        .filter(|s| !s.is_empty())
        .collect::<Vec<_>>()
        .join(" ");
    let (device, queue) = adapter
        .request_device(&wgpu::DeviceDescriptor { label: Some("zeroscene"), ..Default::default() })
        .await
        .map_err(|e| ViewportStatus::Error(format!("WebGPU device: {e}")))?;
    let caps = surface.get_capabilities(&adapter);
    // The shader writes sRGB-encoded values itself, so the target must be a non-sRGB format.
    let format = caps
        .formats
        .iter()
        .copied()
        .find(|f| !f.is_srgb())
        .or_else(|| caps.formats.first().copied())
        .ok_or_else(|| ViewportStatus::Error("the canvas offers no texture format".to_owned()))?;
    let (width, height) = canvas_size(&canvas);
    let config = wgpu::SurfaceConfiguration {
        usage: wgpu::TextureUsages::RENDER_ATTACHMENT,
        format,
        color_space: Default::default(),
        width,
        height,
        present_mode: wgpu::PresentMode::Fifo,
        desired_maximum_frame_latency: 2,
        alpha_mode: wgpu::CompositeAlphaMode::Opaque,
        view_formats: vec![],
    };
    surface.configure(&device, &config);

    let scene = TestScene::builtin();
    let mut renderer = Renderer::new(&device, &queue, format);
    let draws = if options.draw_meshes {
        let ids = scene
            .meshes
            .iter()
            .map(|m| renderer.upload_mesh(m))
            .collect::<Result<Vec<_>, _>>()
            .map_err(|e| ViewportStatus::Error(e.to_string()))?;
        scene.draws(&ids)
    } else {
        Vec::new()
    };
    let viewport = Viewport {
        canvas,
        surface,
        device,
        queue,
        config,
        renderer,
        draws,
        camera: scene.camera,
        settings: scene.settings,
        drag: Drag::None,
        down_at: None,
        frame_scheduled: false,
        frames_rendered: 0,
        loaded: None,
    };
    let adapter_text = if adapter_text.is_empty() { "WebGPU adapter".to_owned() } else { adapter_text };
    Ok((Rc::new(RefCell::new(viewport)), format!("{adapter_text}, {format:?}")))
}
