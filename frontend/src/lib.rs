//! # zeroscene-frontend
//!
//! The ZeroScene browser app: a Leptos CSR shell around a WebGPU viewport (wasm32 only; built by
//! `cargo xtask web`, served from `target/web`).
//!
//! Invariants: components ([`app`]) never touch wgpu; the [`viewport`] module owns the canvas,
//! the input handling and the [`zeroscene_gpu::Renderer`]. The page reports its state in the DOM
//! for tests and tools: `<body data-app-state="loading|ready|no-webgpu|error">`, after each frame
//! `data-frames-rendered="N"`, and `data-adapter` with the WebGPU adapter's description.
//!
//! Until a scene is loaded the viewport shows the built-in test scene over the page's full width
//! (the side panel appears once there is a job or a scene); `tests/tests/browser_e2e.rs` relies
//! on that. The scene workflow ([`app`], [`api`]): upload (client checks, then `POST
//! /api/scenes`), progress over SSE, cancel, `scene.glb` imported with core `gltf_io` and handed
//! to the viewport, which owns the editable scene (core `edit`: undo/redo, gizmo math, ray
//! picking). More state attributes on `<body>`: `data-scene-state`
//! (`none|uploading|queued|running|loading|loaded|failed|cancelled`), `data-scene-error`,
//! `data-scene-id`, `data-asset-count`, `data-selected-asset`, `data-selected-pose`
//! (`tx,ty,tz,qx,qy,qz,qw,scale`, camera frame), `data-gizmo-mode`, `data-camera-view`.
//!
//! Server-side editing ([`edits`]): gizmo moves, deletes, undo and redo are saved to the
//! server (`PATCH` / `DELETE` of the object); adding a missed instance (a box drawn on the
//! photo), split, merge, a user mesh and re-running a stage are edit jobs followed on the event
//! stream, after which the scene is reloaded from the server.
//!
//! Physics ([`physics_panel`]): the outliner shows what each object rests on (editable), and
//! "Settle" runs the correction in the page (core `physics` in wasm), animates the objects into
//! place, highlights overlapping pairs and saves it with `POST /api/scenes/{id}/settle`.
//!
//! URL switches: `?no-mesh=1` renders the clear colour only (the browser test's negative
//! control: its pixel check must fail on that page); `?token=T` is passed on to the API.

#[cfg(target_arch = "wasm32")]
pub mod api;
#[cfg(target_arch = "wasm32")]
pub mod app;
pub mod dom;
#[cfg(target_arch = "wasm32")]
pub mod edits;
#[cfg(target_arch = "wasm32")]
pub mod gpu_layout;
#[cfg(target_arch = "wasm32")]
pub mod gpu_warmup;
#[cfg(target_arch = "wasm32")]
pub mod layout_modes;
#[cfg(target_arch = "wasm32")]
pub mod layout_panel;
#[cfg(target_arch = "wasm32")]
pub mod physics_panel;
#[cfg(target_arch = "wasm32")]
pub mod texture_panel;
#[cfg(target_arch = "wasm32")]
pub mod texture_preview;
#[cfg(target_arch = "wasm32")]
pub mod viewport;

/// Entry point called by the wasm-bindgen glue when the module loads.
#[cfg(target_arch = "wasm32")]
#[wasm_bindgen::prelude::wasm_bindgen(start)]
pub fn start() {
    console_error_panic_hook::set_once();
    leptos::mount::mount_to_body(app::App);
}
