//! # zeroscene-gpu
//!
//! wgpu rendering (and later compute) shared by the browser app (WebGPU) and native code
//! (Vulkan; lavapipe on machines without a GPU).
//!
//! - [`shaders`]: the one registry of the WGSL files in `shaders/` (embedded with `include_str!`).
//! - [`gpu_types`]: `#[repr(C)]` twins of every struct uploaded to a shader, sizes asserted.
//! - [`camera`]: the orbit camera of the viewers.
//! - [`renderer`]: meshes + per-instance matrices + camera -> a colour target with depth.
//! - [`offscreen`]: an offscreen target with read-back; [`context`]: a headless device (native).
//! - [`physics`]: the contact metrics of the physics-aware correction (pairs of convex colliders, supports).
//! - [`test_scene`]: the deterministic built-in object; [`image_diff`]: golden-image comparison.
//!
//! ```no_run
//! # #[cfg(not(target_arch = "wasm32"))]
//! # fn main() -> Result<(), Box<dyn std::error::Error>> {
//! use zeroscene_gpu::{context::GpuContext, offscreen::{OffscreenTarget, OFFSCREEN_FORMAT}};
//! use zeroscene_gpu::{renderer::Renderer, test_scene::TestScene};
//! let gpu = pollster::block_on(GpuContext::new_headless())?;
//! let scene = TestScene::builtin();
//! let mut renderer = Renderer::new(&gpu.device, &gpu.queue, OFFSCREEN_FORMAT);
//! let ids = scene.meshes.iter().map(|m| renderer.upload_mesh(m)).collect::<Result<Vec<_>, _>>()?;
//! let target = OffscreenTarget::new(&gpu.device, 320, 240)?;
//! renderer.render(&target.view, 320, 240, &scene.camera, &scene.draws(&ids), &scene.settings)?;
//! let image = target.read_rgba8(&gpu.device, &gpu.queue)?;
//! assert_eq!(image.width, 320);
//! # Ok(()) }
//! # #[cfg(target_arch = "wasm32")] fn main() {}
//! ```

pub mod backproject;
pub mod camera;
pub mod condition;
#[cfg(not(target_arch = "wasm32"))]
pub mod context;
pub mod gpu_types;
pub mod image_diff;
pub mod layout;
pub mod layout_bench;
pub mod offscreen;
pub mod physics;
pub mod renderer;
pub mod shaders;
pub mod test_scene;

pub use camera::OrbitCamera;
pub use renderer::{FrameSettings, Lighting, MeshDraw, MeshId, RenderError, Renderer};
