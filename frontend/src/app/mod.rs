//! The app's components. They hold UI state only and talk to the GPU through [`crate::viewport`]
//! and to the server through [`crate::api`].
//!
//! Page state for tests and tools, on `<body>`: `data-scene-state` =
//! `none|uploading|queued|running|loading|loaded|failed|cancelled` (and `data-scene-error`
//! with the message), `data-scene-id`; the viewport adds `data-asset-count`,
//! `data-selected-asset`, `data-selected-pose`, `data-gizmo-mode` and `data-camera-view`; the
//! camera preview of a chosen photo sets `data-camera-segments`, `data-camera-focal`,
//! `data-camera-focal-used`, `data-camera-pitch`, `data-camera-gravity-used` and
//! `data-camera-horizon`.
//!
//! One file per part of the page: [`upload`] (the upload form and the progress panel), [`job`]
//! (the job's workflow: upload, events, loading the result), [`outliner`], [`toolbar`] (the edit
//! tools), [`photo_overlay`] (boxes and points drawn on the photo), [`camera_preview`] (the
//! chosen photo's lines, horizon and camera before upload) and [`server_edits`].

mod camera_preview;
mod job;
mod outliner;
mod photo_overlay;
mod server_edits;
mod shared;
mod toolbar;
mod upload;

use leptos::html;
use leptos::prelude::*;

use crate::dom;
use crate::edits::{self, EditProgress, SyncStatus};
use crate::physics_panel::{self, PhysicsPanel, SettleView};
use crate::texture_panel::TexturePanel;
use crate::viewport::{self, SceneInfo, ViewportOptions, ViewportStatus};
use outliner::Outliner;
use photo_overlay::PhotoEditOverlay;
use server_edits::ServerEdits;
use shared::*;
use toolbar::Tools;
use upload::{ProgressView, UploadForm};

/// The page: side panel (upload, progress, outliner, tools) and the 3D viewport.
#[component]
pub fn App() -> impl IntoView {
    let canvas_ref = NodeRef::<html::Canvas>::new();
    let (status, set_status) = signal(ViewportStatus::Loading);
    let (job, set_job) = signal(Job { state: "none".to_owned(), ..Default::default() });
    let (info, set_info) = signal(None::<SceneInfo>);
    let (photo_url, set_photo_url) = signal(None::<String>);
    let sync = RwSignal::new(SyncStatus::default());
    let edit_progress = RwSignal::new(EditProgress { state: "none".to_owned(), ..Default::default() });
    let instance_mode = RwSignal::new(InstanceMode::Off);
    let physics = RwSignal::new(None::<zeroscene_api::pipeline::PhysicsDoc>);
    let settle_view = RwSignal::new(SettleView { state: "idle".to_owned(), ..Default::default() });
    edits::install(sync);
    physics_panel::install(physics, settle_view, edit_progress);
    dom::set_body_attribute("data-app-state", ViewportStatus::Loading.key());
    set_scene_state("none");
    viewport::on_scene_change(move |i| set_info.set(Some(i)));
    crate::layout_modes::start_page_modes();
    // Compile the GPU layout kernels in the background as soon as WebGPU is up, so the first
    // in-page optimisation neither waits for nor stalls on them (`gpu_warmup`).
    wasm_bindgen_futures::spawn_local(async {
        if let Some((device, _)) = crate::gpu_layout::wait_for_gpu().await {
            crate::gpu_warmup::start(&device);
        }
    });
    canvas_ref.on_load(move |canvas| {
        viewport::start(canvas, ViewportOptions::from_url(), move |s: ViewportStatus| {
            dom::set_body_attribute("data-app-state", s.key());
            set_status.set(s);
        });
    });
    let unavailable = move || matches!(status.get(), ViewportStatus::NoWebGpu(_) | ViewportStatus::Error(_));
    let camera_view = move || info.get().is_some_and(|i| i.camera_view);
    view! {
        <main class="app">
            <header class="bar">
                <h1>"ZeroScene"</h1>
                <UploadForm job=job set_job=set_job set_photo_url=set_photo_url />
                <span class="hint">"drag: orbit · wheel: zoom · shift-drag or right-drag: pan"</span>
                <StatusMessage status=status />
            </header>
            <div class="main-row">
                // The side panel appears once there is a job or a scene: until then the canvas
                // keeps the whole width (the built-in test scene's browser test relies on it).
                <Show when=move || job.get().state != "none" || info.get().is_some()>
                    <aside class="panel">
                        <ProgressView job=job />
                        <Outliner info=info physics=physics />
                        <Tools info=info />
                        <PhysicsPanel info=info view=settle_view progress=edit_progress />
                        <ServerEdits info=info job=job sync=sync progress=edit_progress mode=instance_mode />
                        <TexturePanel info=info scene_id=Signal::derive(move || job.get().id) />
                        <crate::layout_panel::LayoutPanel info=info scene_id=Signal::derive(move || job.get().id) />
                    </aside>
                </Show>
                <div class="viewport-wrap">
                    <canvas
                        id="viewport"
                        node_ref=canvas_ref
                        class=move || if unavailable() { "viewport hidden" } else { "viewport" }
                    ></canvas>
                    <Show when=move || camera_view() && photo_url.get().is_some()>
                        <img id="photo-overlay" class="photo-overlay" alt="input photo" src=move || photo_url.get().unwrap_or_default() />
                    </Show>
                    <PhotoEditOverlay info=info job=job progress=edit_progress mode=instance_mode />
                </div>
            </div>
        </main>
    }
}

/// The viewport's status line; a prominent panel when WebGPU is missing or failed.
#[component]
fn StatusMessage(
    /// What the viewport reports.
    status: ReadSignal<ViewportStatus>,
) -> impl IntoView {
    let class = move || match status.get() {
        ViewportStatus::NoWebGpu(_) | ViewportStatus::Error(_) => "status status-problem",
        ViewportStatus::Loading => "status status-loading",
        ViewportStatus::Ready { .. } => "status status-ready",
    };
    view! {
        <div id="status-message" class=class role="status" data-state=move || status.get().key()>
            {move || status.get().message()}
        </div>
    }
}
