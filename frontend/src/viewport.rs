//! The viewport owns the canvas, the WebGPU device, the [`Renderer`] and the orbit-camera input.
//! Components start it with [`start`] and learn its state through the callback.
//!
//! Frames are drawn on demand (after start, input or a resize) from `requestAnimationFrame`.

use std::cell::RefCell;
use std::rc::Rc;

use wasm_bindgen::prelude::*;
use wasm_bindgen::JsCast;
use web_sys::HtmlCanvasElement;
use zeroscene_gpu::renderer::{MeshDraw, Renderer};
use zeroscene_gpu::test_scene::TestScene;
use zeroscene_gpu::{FrameSettings, OrbitCamera};

use crate::dom;

/// What the viewport reports to the UI.
#[derive(Debug, Clone, PartialEq)]
pub enum ViewportStatus {
    Loading,
    /// Rendering; `adapter` describes the WebGPU adapter.
    Ready { adapter: String },
    /// The browser has no WebGPU (or no adapter); the reason is shown to the user.
    NoWebGpu(String),
    /// WebGPU exists but setting up the renderer failed.
    Error(String),
}

impl ViewportStatus {
    /// The value of `<body data-app-state>`.
    pub fn key(&self) -> &'static str {
        match self {
            Self::Loading => "loading",
            Self::Ready { .. } => "ready",
            Self::NoWebGpu(_) => "no-webgpu",
            Self::Error(_) => "error",
        }
    }

    /// The text shown to the user.
    pub fn message(&self) -> String {
        match self {
            Self::Loading => "Starting WebGPU…".to_owned(),
            Self::Ready { adapter } => format!("WebGPU ready ({adapter})"),
            Self::NoWebGpu(reason) => format!(
                "WebGPU is not available in this browser, so the 3D viewer cannot start ({reason}). \
                 Use a current Chrome or Edge, or enable WebGPU in Firefox or Safari."
            ),
            Self::Error(e) => format!("The 3D viewer failed to start: {e}"),
        }
    }
}

/// Start-up options of the viewport.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ViewportOptions {
    /// Draw the built-in test scene (`false` with `?no-mesh=1`: clear colour only).
    pub draw_meshes: bool,
}

impl ViewportOptions {
    /// Reads the URL switches.
    pub fn from_url() -> Self {
        Self { draw_meshes: !dom::query_flag("no-mesh") }
    }
}

#[derive(Debug, Clone, Copy, PartialEq)]
enum Drag {
    None,
    Orbit { x: f32, y: f32 },
    Pan { x: f32, y: f32 },
}

struct Viewport {
    canvas: HtmlCanvasElement,
    surface: wgpu::Surface<'static>,
    device: wgpu::Device,
    queue: wgpu::Queue,
    config: wgpu::SurfaceConfiguration,
    renderer: Renderer,
    draws: Vec<MeshDraw>,
    camera: OrbitCamera,
    settings: FrameSettings,
    drag: Drag,
    frame_scheduled: bool,
    frames_rendered: u64,
}

type Shared = Rc<RefCell<Viewport>>;

/// Starts the viewport on `canvas`; `report` is called with each status change.
pub fn start(canvas: HtmlCanvasElement, options: ViewportOptions, report: impl Fn(ViewportStatus) + 'static) {
    wasm_bindgen_futures::spawn_local(async move {
        match init(canvas, options).await {
            Ok((shared, adapter)) => {
                dom::set_body_attribute("data-adapter", &adapter);
                report(ViewportStatus::Ready { adapter });
                install_input(&shared);
                request_frame(&shared);
            }
            Err(status) => {
                dom::log(&status.message());
                report(status);
            }
        }
    });
}

fn navigator_has_gpu() -> bool {
    web_sys::window()
        .and_then(|w| js_sys::Reflect::get(&w.navigator(), &JsValue::from_str("gpu")).ok())
        .is_some_and(|gpu| !gpu.is_undefined() && !gpu.is_null())
}

async fn init(canvas: HtmlCanvasElement, options: ViewportOptions) -> Result<(Shared, String), ViewportStatus> {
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
        frame_scheduled: false,
        frames_rendered: 0,
    };
    let adapter_text = if adapter_text.is_empty() { "WebGPU adapter".to_owned() } else { adapter_text };
    Ok((Rc::new(RefCell::new(viewport)), format!("{adapter_text}, {format:?}")))
}

/// The canvas's drawing-buffer size for its CSS size and the device pixel ratio (at least 1x1).
fn canvas_size(canvas: &HtmlCanvasElement) -> (u32, u32) {
    let dpr = web_sys::window().map_or(1.0, |w| w.device_pixel_ratio());
    let w = ((f64::from(canvas.client_width()) * dpr).round() as u32).clamp(1, 4096);
    let h = ((f64::from(canvas.client_height()) * dpr).round() as u32).clamp(1, 4096);
    canvas.set_width(w);
    canvas.set_height(h);
    (w, h)
}

fn request_frame(shared: &Shared) {
    {
        let mut v = shared.borrow_mut();
        if v.frame_scheduled {
            return;
        }
        v.frame_scheduled = true;
    }
    let shared = shared.clone();
    let callback = Closure::once_into_js(move || draw_frame(&shared));
    if let Some(window) = web_sys::window() {
        // Scheduling can only fail without a window; then nothing is drawn.
        let _ = window.request_animation_frame(callback.unchecked_ref());
    }
}

fn draw_frame(shared: &Shared) {
    let mut guard = shared.borrow_mut();
    let v = &mut *guard;
    v.frame_scheduled = false;
    let (width, height) = canvas_size(&v.canvas);
    if (width, height) != (v.config.width, v.config.height) {
        v.config.width = width;
        v.config.height = height;
        v.surface.configure(&v.device, &v.config);
    }
    let frame = match v.surface.get_current_texture() {
        wgpu::CurrentSurfaceTexture::Success(t) | wgpu::CurrentSurfaceTexture::Suboptimal(t) => t,
        wgpu::CurrentSurfaceTexture::Outdated | wgpu::CurrentSurfaceTexture::Lost => {
            v.surface.configure(&v.device, &v.config);
            drop(guard);
            request_frame(shared);
            return;
        }
        other => {
            dom::log(&format!("skipping a frame: {other:?}"));
            return;
        }
    };
    let view = frame.texture.create_view(&Default::default());
    match v.renderer.render(&view, width, height, &v.camera, &v.draws, &v.settings) {
        Ok(()) => {
            v.queue.present(frame);
            v.frames_rendered += 1;
            dom::set_body_attribute("data-frames-rendered", &v.frames_rendered.to_string());
        }
        Err(e) => dom::log(&format!("render failed: {e}")),
    }
}

fn listen<E: wasm_bindgen::convert::FromWasmAbi + 'static>(target: &web_sys::EventTarget, kind: &str, passive: bool, f: impl FnMut(E) + 'static) {
    let closure = Closure::<dyn FnMut(E)>::new(f);
    let options = web_sys::AddEventListenerOptions::new();
    options.set_passive(passive);
    // Adding a listener only fails for a detached target; input then just does nothing.
    let _ = target.add_event_listener_with_callback_and_add_event_listener_options(kind, closure.as_ref().unchecked_ref(), &options);
    // The viewport lives as long as the page.
    closure.forget();
}

fn install_input(shared: &Shared) {
    let canvas: web_sys::EventTarget = shared.borrow().canvas.clone().into();
    {
        let shared = shared.clone();
        listen(&canvas, "pointerdown", true, move |e: web_sys::PointerEvent| {
            let (x, y) = (e.client_x() as f32, e.client_y() as f32);
            let pan = e.button() == 2 || e.button() == 1 || e.shift_key();
            let mut v = shared.borrow_mut();
            v.drag = if pan { Drag::Pan { x, y } } else { Drag::Orbit { x, y } };
            // Capture keeps the drag alive outside the canvas; failure only loses that.
            let _ = v.canvas.set_pointer_capture(e.pointer_id());
        });
    }
    {
        let shared = shared.clone();
        listen(&canvas, "pointermove", true, move |e: web_sys::PointerEvent| {
            let (x, y) = (e.client_x() as f32, e.client_y() as f32);
            let changed = {
                let mut v = shared.borrow_mut();
                let height_css = v.canvas.client_height() as f32;
                match v.drag {
                    Drag::None => false,
                    Drag::Orbit { x: x0, y: y0 } => {
                        v.camera.orbit(x - x0, y - y0);
                        v.drag = Drag::Orbit { x, y };
                        true
                    }
                    Drag::Pan { x: x0, y: y0 } => {
                        v.camera.pan(x - x0, y - y0, height_css);
                        v.drag = Drag::Pan { x, y };
                        true
                    }
                }
            };
            if changed {
                request_frame(&shared);
            }
        });
    }
    for kind in ["pointerup", "pointercancel"] {
        let shared = shared.clone();
        listen(&canvas, kind, true, move |_: web_sys::PointerEvent| {
            shared.borrow_mut().drag = Drag::None;
        });
    }
    {
        let shared = shared.clone();
        listen(&canvas, "wheel", false, move |e: web_sys::WheelEvent| {
            e.prevent_default();
            // deltaMode 1 = lines, 2 = pages: convert to pixels.
            let scale = match e.delta_mode() {
                1 => 40.0,
                2 => 800.0,
                _ => 1.0,
            };
            shared.borrow_mut().camera.zoom((e.delta_y() * scale) as f32);
            request_frame(&shared);
        });
    }
    listen(&canvas, "contextmenu", false, |e: web_sys::Event| e.prevent_default());
    if let Some(window) = web_sys::window() {
        let shared = shared.clone();
        listen(&window.into(), "resize", true, move |_: web_sys::Event| request_frame(&shared));
    }
}
