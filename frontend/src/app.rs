//! The app's components. They hold UI state only and talk to the GPU through [`crate::viewport`]
//! and to the server through [`crate::api`].
//!
//! Page state for tests and tools, on `<body>`: `data-scene-state` =
//! `none|uploading|queued|running|loading|loaded|failed|cancelled` (and `data-scene-error`
//! with the message), `data-scene-id`; the viewport adds `data-asset-count`,
//! `data-selected-asset`, `data-selected-pose`, `data-gizmo-mode` and `data-camera-view`.

use leptos::html;
use leptos::prelude::*;
use wasm_bindgen::JsCast;
use zeroscene_core::scene::edit::GizmoMode;

use crate::api::{self, JobEvent, Upload};
use crate::dom;
use crate::edits::{self, EditProgress, EditRequest, SyncStatus};
use crate::texture_panel::TexturePanel;
use crate::viewport::{self, Command, SceneInfo, ViewportOptions, ViewportStatus};

/// Progress of one pipeline stage as the server reported it.
#[derive(Debug, Clone, PartialEq)]
struct StageRow {
    stage: String,
    message: String,
    implementation: Option<String>,
}

/// The job being processed.
#[derive(Debug, Clone, PartialEq, Default)]
struct Job {
    id: Option<String>,
    /// `none`, `uploading`, `queued`, `running`, `loading`, `loaded`, `failed`, `cancelled`.
    state: String,
    fraction: f32,
    stages: Vec<StageRow>,
    error: Option<String>,
}

fn set_scene_state(state: &str) {
    dom::set_body_attribute("data-scene-state", state);
}

fn first_file(input: &NodeRef<html::Input>) -> Option<web_sys::File> {
    input.get().and_then(|i| i.files()).and_then(|f| f.get(0))
}

fn text_value(input: &NodeRef<html::Input>) -> Option<String> {
    input.get().map(|i| i.value()).filter(|v| !v.trim().is_empty())
}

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
    edits::install(sync);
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
                        <Outliner info=info />
                        <Tools info=info />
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

async fn run_job(upload: Upload, set_job: WriteSignal<Job>) {
    edits::set_server_scene(None);
    dom::set_body_attribute("data-scene-error", "");
    set_scene_state("uploading");
    set_job.set(Job { state: "uploading".to_owned(), ..Default::default() });
    let id = match api::create_scene(&upload).await {
        Ok(id) => id,
        Err(e) => {
            fail(set_job, None, &e.to_string());
            return;
        }
    };
    dom::set_body_attribute("data-scene-id", &id);
    set_job.update(|j| {
        j.id = Some(id.clone());
        j.state = "queued".to_owned();
    });
    set_scene_state("queued");
    let id2 = id.clone();
    let opened = api::open_events(&id, move |event| match event {
        JobEvent::Progress { stage, fraction, message, implementation } => set_job.update(|j| {
            j.fraction = fraction;
            match j.stages.iter_mut().find(|s| s.stage == stage) {
                Some(row) => {
                    row.message = message;
                    row.implementation = implementation.or(row.implementation.take());
                }
                None => j.stages.push(StageRow { stage, message, implementation }),
            }
        }),
        JobEvent::Status { status, error, code } => match status.as_str() {
            "done" => {
                set_job.update(|j| {
                    j.state = "loading".to_owned();
                    j.fraction = 1.0;
                });
                set_scene_state("loading");
                let id = id2.clone();
                wasm_bindgen_futures::spawn_local(async move { load_result(&id, set_job).await });
            }
            "failed" | "cancelled" => {
                let message = match (error, code) {
                    (Some(e), Some(c)) => format!("{e} ({c})"),
                    (Some(e), None) => e,
                    _ => status.clone(),
                };
                if status == "cancelled" {
                    set_job.update(|j| {
                        j.state = "cancelled".to_owned();
                        j.error = Some(message);
                    });
                    set_scene_state("cancelled");
                } else {
                    fail(set_job, Some(id2.clone()), &message);
                }
            }
            other => {
                set_job.update(|j| j.state = other.to_owned());
                set_scene_state(other);
            }
        },
    });
    if let Err(e) = opened {
        fail(set_job, Some(id), &e.to_string());
    }
}

fn fail(set_job: WriteSignal<Job>, id: Option<String>, message: &str) {
    dom::set_body_attribute("data-scene-error", message);
    set_scene_state("failed");
    set_job.update(|j| {
        j.state = "failed".to_owned();
        j.error = Some(message.to_owned());
        j.id = id.or(j.id.take());
    });
}

/// Opens a scene GLB written by ZeroScene (e.g. one downloaded earlier) without the server.
async fn open_glb(file: web_sys::File, set_job: WriteSignal<Job>) {
    edits::set_server_scene(None);
    set_job.set(Job { state: "loading".to_owned(), ..Default::default() });
    set_scene_state("loading");
    let buffer = match wasm_bindgen_futures::JsFuture::from(file.array_buffer()).await {
        Ok(b) => b,
        Err(e) => return fail(set_job, None, &format!("reading {}: {e:?}", file.name())),
    };
    let bytes = js_sys::Uint8Array::new(&buffer).to_vec();
    let scene = match zeroscene_core::formats::gltf::import_scene_glb(&bytes) {
        Ok(s) => s,
        Err(e) => return fail(set_job, None, &format!("{} is not a ZeroScene GLB: {e}", file.name())),
    };
    match viewport::load_scene(scene) {
        Ok(_) => {
            set_job.update(|j| j.state = "loaded".to_owned());
            set_scene_state("loaded");
        }
        Err(e) => fail(set_job, None, &e),
    }
}

async fn load_result(id: &str, set_job: WriteSignal<Job>) {
    let scene = match edits::fetch_scene(id).await {
        Ok(s) => s,
        Err(e) => return fail(set_job, Some(id.to_owned()), &e),
    };
    match viewport::load_scene(scene) {
        Ok(problems) => {
            edits::set_server_scene(Some(id.to_owned()));
            for p in &problems {
                dom::log(&format!("asset not shown: {p}"));
            }
            set_job.update(|j| j.state = "loaded".to_owned());
            set_scene_state("loaded");
        }
        Err(e) => fail(set_job, Some(id.to_owned()), &e),
    }
}

/// Photo (drag-and-drop or picker), optional depth map, depth scale and intrinsics.
#[component]
fn UploadForm(
    /// The current job.
    job: ReadSignal<Job>,
    /// Updated as the job progresses.
    set_job: WriteSignal<Job>,
    /// Object URL of the chosen photo (for the camera-view overlay).
    set_photo_url: WriteSignal<Option<String>>,
) -> impl IntoView {
    let photo_ref = NodeRef::<html::Input>::new();
    let depth_ref = NodeRef::<html::Input>::new();
    let scale_ref = NodeRef::<html::Input>::new();
    let intrinsics_ref = NodeRef::<html::Input>::new();
    let glb_ref = NodeRef::<html::Input>::new();
    let on_glb = move |_| {
        if let Some(f) = first_file(&glb_ref) {
            wasm_bindgen_futures::spawn_local(open_glb(f, set_job));
        }
    };
    let (dropped, set_dropped) = signal_local(None::<web_sys::File>);
    let (chosen, set_chosen) = signal(String::new());
    let (check, set_check) = signal(None::<String>);
    let busy = move || matches!(job.get().state.as_str(), "uploading" | "queued" | "running" | "loading");
    let on_pick = move |_| {
        set_dropped.set(None);
        set_chosen.set(first_file(&photo_ref).map(|f| f.name()).unwrap_or_default());
    };
    let on_drop = move |e: web_sys::DragEvent| {
        e.prevent_default();
        let Some(files) = e.data_transfer().and_then(|d| d.files()) else { return };
        // The first image dropped is the photo; pick a depth map with its own field.
        if let Some(f) = files.get(0) {
            set_chosen.set(f.name());
            set_dropped.set(Some(f));
        }
    };
    let submit = move |e: web_sys::SubmitEvent| {
        e.prevent_default();
        let Some(photo) = dropped.get_untracked().or_else(|| first_file(&photo_ref)) else {
            set_check.set(Some("choose a photo first".to_owned()));
            return;
        };
        let upload = Upload { photo, depth: first_file(&depth_ref), depth_scale: text_value(&scale_ref), intrinsics: text_value(&intrinsics_ref) };
        if let Err(msg) = api::check_upload(&upload) {
            dom::set_body_attribute("data-scene-error", &msg);
            set_check.set(Some(msg));
            return;
        }
        set_check.set(None);
        set_photo_url.set(web_sys::Url::create_object_url_with_blob(&upload.photo).ok());
        wasm_bindgen_futures::spawn_local(run_job(upload, set_job));
    };
    view! {
        <form id="upload-form" class="upload" on:submit=submit>
            <label
                class="drop"
                title="choose or drop a photo (PNG or JPEG)"
                on:dragover=|e: web_sys::DragEvent| e.prevent_default()
                on:drop=on_drop
            >
                <span class="chosen">{move || if chosen.get().is_empty() { "Photo:".to_owned() } else { chosen.get() }}</span>
                <input id="photo-input" type="file" accept="image/png,image/jpeg" node_ref=photo_ref on:change=on_pick />
            </label>
            <details class="more">
                <summary>"depth, camera…"</summary>
                <div class="popover">
                    <label>"Depth map (16-bit PNG) " <input id="depth-input" type="file" accept="image/png" node_ref=depth_ref /></label>
                    <label>"Depth scale (m per unit) " <input id="depth-scale" type="text" placeholder="0.001" node_ref=scale_ref /></label>
                    <label>"Intrinsics fx,fy,cx,cy (px) " <input id="intrinsics" type="text" placeholder="1066.8,1067.5,313.0,241.3" node_ref=intrinsics_ref /></label>
                    <label class="open-glb">"Or open a scene GLB "
                        <input id="glb-input" type="file" accept=".glb,model/gltf-binary" node_ref=glb_ref on:change=on_glb />
                    </label>
                </div>
            </details>
            <button id="upload-button" type="submit" disabled=busy>"Generate scene"</button>
            <Show when=move || check.get().is_some()>
                <p class="error toast" id="upload-error">{move || check.get().unwrap_or_default()}</p>
            </Show>
        </form>
    }
}

/// Live progress per stage (with the implementation that ran it), errors and a cancel button.
#[component]
fn ProgressView(
    /// The current job.
    job: ReadSignal<Job>,
) -> impl IntoView {
    let cancel = move |_| {
        if let Some(id) = job.get_untracked().id {
            wasm_bindgen_futures::spawn_local(async move {
                if let Err(e) = api::cancel_scene(&id).await {
                    dom::log(&format!("cancel: {e}"));
                }
            });
        }
    };
    let running = move || matches!(job.get().state.as_str(), "queued" | "running");
    view! {
        <Show when=move || job.get().state != "none">
            <section class="section" id="progress">
                <h2>"Progress: " <span id="job-state">{move || job.get().state}</span></h2>
                <progress max="1" value=move || job.get().fraction.to_string()></progress>
                <ul class="stages">
                    <For each=move || job.get().stages key=|s| s.stage.clone() let:row>
                        <li data-stage=row.stage.clone()>
                            <b>{row.stage.clone()}</b>
                            {row.implementation.clone().map(|i| view! { <code class="impl">{i}</code> })}
                            <div class="msg">{row.message.clone()}</div>
                        </li>
                    </For>
                </ul>
                <Show when=move || job.get().error.is_some()>
                    <p class="error" id="job-error">{move || job.get().error.unwrap_or_default()}</p>
                </Show>
                <Show when=running>
                    <button id="cancel-button" type="button" on:click=cancel>"Cancel"</button>
                </Show>
            </section>
        </Show>
    }
}

/// Every asset of the scene: visibility toggles and selection.
#[component]
fn Outliner(
    /// The viewport's scene state.
    info: ReadSignal<Option<SceneInfo>>,
) -> impl IntoView {
    let rows = move || info.get().map(|i| i.assets).unwrap_or_default();
    let selected = move || info.get().and_then(|i| i.selected);
    view! {
        <Show when=move || info.get().is_some()>
            <section class="section" id="outliner">
                <h2>"Assets (" {move || rows().len()} ")"</h2>
                <Show when=move || rows().is_empty()>
                    <p class="hint">"The pipeline produced no assets for this photo (see the stages above)."</p>
                </Show>
                <ul class="assets">
                    <For each=rows key=|r| (r.id.clone(), r.visible) let:row>
                        {
                            let id = row.id.clone();
                            let id_sel = row.id.clone();
                            let id_vis = row.id.clone();
                            let visible = row.visible;
                            view! {
                                <li
                                    data-asset=id.clone()
                                    class={
                                        let id = id.clone();
                                        move || if selected().as_deref() == Some(id.as_str()) { "asset selected" } else { "asset" }
                                    }
                                    data-selected=move || (selected().as_deref() == Some(id.as_str())).to_string()
                                >
                                    <input
                                        type="checkbox"
                                        title="visible"
                                        prop:checked=visible
                                        on:change=move |e| {
                                            let on = e.target().and_then(|t| t.dyn_into::<web_sys::HtmlInputElement>().ok()).is_some_and(|i| i.checked());
                                            viewport::command(Command::SetVisible(id_vis.clone(), on));
                                        }
                                    />
                                    <button type="button" class="asset-name" on:click=move |_| viewport::command(Command::Select(Some(id_sel.clone())))>
                                        {row.name.clone()}
                                    </button>
                                    <span class="kind">{row.kind}</span>
                                </li>
                            }
                        }
                    </For>
                </ul>
            </section>
        </Show>
    }
}

fn download_scene(only: Option<String>) {
    let Some(mut scene) = viewport::current_scene() else { return };
    let name = match &only {
        Some(id) => {
            scene.assets.retain(|a| &a.id == id);
            format!("{id}.glb")
        }
        None => "scene.glb".to_owned(),
    };
    let result = match &only {
        Some(_) => scene.assets.first().map(zeroscene_core::formats::gltf::export_asset_glb),
        None => Some(zeroscene_core::formats::gltf::export_glb(&scene)),
    };
    match result {
        Some(Ok(bytes)) => {
            if let Err(e) = api::download(&bytes, &name, "model/gltf-binary") {
                dom::log(&format!("download: {e}"));
            }
        }
        Some(Err(e)) => dom::log(&format!("export: {e}")),
        None => {}
    }
}

/// Gizmo mode, camera view, frame, undo/redo, delete, downloads.
#[component]
fn Tools(
    /// The viewport's scene state.
    info: ReadSignal<Option<SceneInfo>>,
) -> impl IntoView {
    let mode = move || info.get().map(|i| i.mode).unwrap_or_default();
    let selected = move || info.get().and_then(|i| i.selected);
    let mode_button = move |m: GizmoMode, label: &'static str| {
        view! {
            <button
                type="button"
                class=move || if mode() == m { "on" } else { "" }
                on:click=move |_| viewport::command(Command::SetMode(m))
            >{label}</button>
        }
    };
    view! {
        <Show when=move || info.get().is_some()>
            <section class="section" id="tools">
                <h2>"Edit"</h2>
                <p class="hint">"Click an asset to select it; drag it to move, rotate or scale along the axis. F frames it, Del deletes, Ctrl+Z / Ctrl+Shift+Z undo and redo."</p>
                <div class="row">
                    {mode_button(GizmoMode::Translate, "Move (W)")}
                    {mode_button(GizmoMode::Rotate, "Rotate (E)")}
                    {mode_button(GizmoMode::Scale, "Scale (R)")}
                </div>
                <div class="row">
                    "Axis: " <b id="gizmo-axis">{move || info.get().map(|i| i.axis.to_string()).unwrap_or_default()}</b>
                    " (X/Y/Z)"
                </div>
                <div class="row">
                    <button type="button" id="camera-view" disabled=move || !info.get().is_some_and(|i| i.has_camera)
                        class=move || if info.get().is_some_and(|i| i.camera_view) { "on" } else { "" }
                        on:click=|_| viewport::command(Command::ToggleCameraView)>"Camera view"</button>
                    <button type="button" on:click=|_| viewport::command(Command::FrameSelected)>"Frame (F)"</button>
                </div>
                <div class="row">
                    <button type="button" id="undo" disabled=move || !info.get().is_some_and(|i| i.can_undo) on:click=|_| viewport::command(Command::Undo)>"Undo"</button>
                    <button type="button" id="redo" disabled=move || !info.get().is_some_and(|i| i.can_redo) on:click=|_| viewport::command(Command::Redo)>"Redo"</button>
                    <button type="button" id="delete" disabled=move || selected().is_none() on:click=|_| viewport::command(Command::DeleteSelected)>"Delete"</button>
                </div>
                <div class="row">
                    <button type="button" id="download-scene" on:click=|_| download_scene(None)>"Download scene GLB"</button>
                    <button type="button" id="download-asset" disabled=move || selected().is_none() on:click=move |_| download_scene(selected())>"Download selected"</button>
                </div>
            </section>
        </Show>
    }
}

/// What a pointer on the photo does.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum InstanceMode {
    Off,
    /// Drag a box around a missed object.
    AddBox,
    /// Click one point per piece of the selected object.
    Split,
}

/// Photo pixel under a pointer event on the overlay (the photo is shown `contain`-fitted).
fn photo_xy(e: &web_sys::PointerEvent, (w, h): (u32, u32)) -> Option<[f64; 2]> {
    let el = e.current_target()?.dyn_into::<web_sys::Element>().ok()?;
    let r = el.get_bounding_client_rect();
    let (w, h) = (f64::from(w), f64::from(h));
    let scale = (r.width() / w).min(r.height() / h);
    if scale <= 0.0 {
        return None;
    }
    let (ox, oy) = ((r.width() - w * scale) / 2.0, (r.height() - h * scale) / 2.0);
    let x = (f64::from(e.client_x()) - r.left() - ox) / scale;
    let y = (f64::from(e.client_y()) - r.top() - oy) / scale;
    Some([x.clamp(0.0, w), y.clamp(0.0, h)])
}

/// Over the viewport while an instance mode is on: drag a box (add) or click points (split) on
/// the photo; shown in photo pixels (an SVG with the photo's view box, fitted like the photo).
#[component]
fn PhotoEditOverlay(
    /// The viewport's scene state.
    info: ReadSignal<Option<SceneInfo>>,
    /// The current job (the scene's server id).
    job: ReadSignal<Job>,
    /// The edit job's progress.
    progress: RwSignal<EditProgress>,
    /// What the pointer does.
    mode: RwSignal<InstanceMode>,
) -> impl IntoView {
    let size = move || info.get().and_then(|i| i.photo_size);
    let drag = RwSignal::new(None::<([f64; 2], [f64; 2])>);
    let points = RwSignal::new(Vec::<[f64; 2]>::new());
    // Leaving the mode forgets half-made input.
    Effect::new(move |_| {
        if mode.get() == InstanceMode::Off {
            drag.set(None);
            points.set(Vec::new());
        }
    });
    let down = move |e: web_sys::PointerEvent| {
        let Some(p) = size().and_then(|s| photo_xy(&e, s)) else { return };
        match mode.get_untracked() {
            InstanceMode::AddBox => drag.set(Some((p, p))),
            InstanceMode::Split => points.update(|v| v.push(p)),
            InstanceMode::Off => {}
        }
    };
    let moved = move |e: web_sys::PointerEvent| {
        if let (Some((a, _)), Some(p)) = (drag.get_untracked(), size().and_then(|s| photo_xy(&e, s))) {
            drag.set(Some((a, p)));
        }
    };
    let up = move |e: web_sys::PointerEvent| {
        let Some((a, _)) = drag.get_untracked() else { return };
        let b = size().and_then(|s| photo_xy(&e, s)).unwrap_or(a);
        drag.set(None);
        let r = [a[0].min(b[0]), a[1].min(b[1]), a[0].max(b[0]), a[1].max(b[1])];
        if r[2] - r[0] < 4.0 || r[3] - r[1] < 4.0 {
            return;
        }
        let Some(id) = job.get_untracked().id else { return };
        mode.set(InstanceMode::Off);
        wasm_bindgen_futures::spawn_local(edits::run_edit(id, EditRequest::AddBox(r.map(f64::round)), progress));
    };
    let apply_split = move |_| {
        let (Some(id), Some(object)) = (job.get_untracked().id, info.get_untracked().and_then(|i| i.selected)) else { return };
        let pts = points.get_untracked();
        mode.set(InstanceMode::Off);
        wasm_bindgen_futures::spawn_local(edits::run_edit(id, EditRequest::Split { object, points: pts.iter().map(|p| p.map(f64::round)).collect() }, progress));
    };
    let view_box = move || size().map(|(w, h)| format!("0 0 {w} {h}")).unwrap_or_default();
    let marks = move || points.get().into_iter().enumerate().collect::<Vec<(usize, [f64; 2])>>();
    view! {
        <Show when=move || mode.get() != InstanceMode::Off && size().is_some()>
            <div id="edit-overlay" class="edit-overlay" data-mode=move || if mode.get() == InstanceMode::AddBox { "add" } else { "split" }
                on:pointerdown=down on:pointermove=moved on:pointerup=up>
                <svg class="edit-marks" viewBox=view_box preserveAspectRatio="xMidYMid meet">
                    {move || drag.get().map(|(a, b)| view! {
                        <rect x=a[0].min(b[0]) y=a[1].min(b[1]) width=(a[0] - b[0]).abs() height=(a[1] - b[1]).abs() class="edit-box" />
                    })}
                    <For each=marks key=|(i, _)| *i let:pt>
                        <circle cx=pt.1[0] cy=pt.1[1] r="6" class="edit-point" />
                    </For>
                </svg>
                <div class="edit-hint" on:pointerdown=|e: web_sys::PointerEvent| e.stop_propagation()>
                    {move || if mode.get() == InstanceMode::AddBox {
                        "Drag a box around the missed object on the photo".to_owned()
                    } else {
                        format!("Click one point on each piece of the selected object ({} so far)", points.get().len())
                    }}
                    <Show when=move || mode.get() == InstanceMode::Split>
                        <button type="button" id="apply-split" disabled=move || points.get().len() < 2 on:click=apply_split>"Split"</button>
                    </Show>
                    <button type="button" id="cancel-instance-mode" on:click=move |_| mode.set(InstanceMode::Off)>"Cancel"</button>
                </div>
            </div>
        </Show>
    }
}

/// Edits the server runs: add a missed instance, split, merge, the user's mesh, re-run a stage;
/// their progress; and whether the viewport's edits were saved.
#[component]
fn ServerEdits(
    /// The viewport's scene state.
    info: ReadSignal<Option<SceneInfo>>,
    /// The current job (the scene's server id).
    job: ReadSignal<Job>,
    /// Saving of gizmo edits and deletes.
    sync: RwSignal<SyncStatus>,
    /// The edit job's progress.
    progress: RwSignal<EditProgress>,
    /// What a pointer on the photo does.
    mode: RwSignal<InstanceMode>,
) -> impl IntoView {
    let server = move || job.get().id.filter(|_| job.get().state == "loaded");
    let selected = move || info.get().and_then(|i| i.selected);
    let idle = move || server().is_some() && !progress.get().busy();
    let others = move || {
        let sel = selected();
        info.get()
            .map(|i| i.assets.into_iter().filter(|a| a.kind == "foreground" && Some(&a.id) != sel.as_ref()).map(|a| a.id).collect::<Vec<_>>())
            .unwrap_or_default()
    };
    let merge_ref = NodeRef::<html::Select>::new();
    let stage_ref = NodeRef::<html::Select>::new();
    let mesh_ref = NodeRef::<html::Input>::new();
    let start = move |request: EditRequest| {
        if let Some(id) = server() {
            wasm_bindgen_futures::spawn_local(edits::run_edit(id, request, progress));
        }
    };
    let enter = move |m: InstanceMode| {
        if !info.get_untracked().is_some_and(|i| i.camera_view) {
            viewport::command(Command::ToggleCameraView);
        }
        mode.set(if mode.get_untracked() == m { InstanceMode::Off } else { m });
    };
    let merge = move |_| {
        let other = merge_ref.get().map(|s| s.value()).filter(|v| !v.is_empty());
        if let (Some(a), Some(b)) = (selected(), other) {
            start(EditRequest::Merge(vec![a, b]));
        }
    };
    let rerun = move |_| {
        let stage = stage_ref.get().map(|s| s.value()).unwrap_or_else(|| "meshes".to_owned());
        if let Some(object) = selected() {
            start(EditRequest::Stage { object, stage });
        }
    };
    let on_mesh = move |_| {
        if let (Some(object), Some(file)) = (selected(), first_file(&mesh_ref)) {
            start(EditRequest::Mesh { object, file });
        }
        if let Some(i) = mesh_ref.get() {
            i.set_value("");
        }
    };
    view! {
        <Show when=move || server().is_some()>
            <section class="section" id="server-edits">
                <h2>"Redo with the server"</h2>
                <p class="hint">"Moves and deletes are saved to the server: "
                    <span id="sync-state" data-state=move || sync.get().state>{move || match sync.get().state.as_str() {
                        "saving" => "saving…".to_owned(),
                        "saved" => format!("saved ({} edits)", sync.get().saved),
                        "failed" | "local-only" => sync.get().message,
                        _ => "nothing to save yet".to_owned(),
                    }}</span>
                </p>
                <div class="row">
                    <button type="button" id="add-instance" disabled=move || !idle() || !info.get().is_some_and(|i| i.has_camera)
                        class=move || if mode.get() == InstanceMode::AddBox { "on" } else { "" }
                        on:click=move |_| enter(InstanceMode::AddBox)>"Add missed object (box)"</button>
                    <button type="button" id="split-instance" disabled=move || !idle() || selected().is_none() || !info.get().is_some_and(|i| i.has_camera)
                        class=move || if mode.get() == InstanceMode::Split { "on" } else { "" }
                        on:click=move |_| enter(InstanceMode::Split)>"Split selected"</button>
                </div>
                <div class="row">
                    "Merge selected with "
                    <select id="merge-with" node_ref=merge_ref>
                        <For each=others key=|id| id.clone() let:id>
                            <option value=id.clone()>{id.clone()}</option>
                        </For>
                    </select>
                    <button type="button" id="merge-instances" disabled=move || !idle() || selected().is_none() || others().is_empty() on:click=merge>"Merge"</button>
                </div>
                <div class="row">
                    <label class="file-button">"Replace mesh of selected… "
                        <input id="mesh-input" type="file" accept=".glb,.gltf,.obj,.ply" node_ref=mesh_ref disabled=move || !idle() || selected().is_none() on:change=on_mesh />
                    </label>
                </div>
                <div class="row">
                    "Redo "
                    <select id="stage-select" node_ref=stage_ref>
                        <option value="meshes">"mesh"</option>
                        <option value="layout">"layout"</option>
                        <option value="instances">"completion + mesh"</option>
                    </select>
                    <button type="button" id="rerun-stage" disabled=move || !idle() || selected().is_none() on:click=rerun>"for selected"</button>
                </div>
                <Show when=move || progress.get().state != "none">
                    <div id="edit-progress" data-state=move || progress.get().state>
                        <b>{move || format!("{} edit: {}", progress.get().kind, progress.get().state)}</b>
                        <progress max="1" value=move || progress.get().fraction.to_string()></progress>
                        <div class="msg">
                            {move || progress.get().stage}
                            {move || progress.get().implementation.map(|i| view! { " " <code class="impl">{i}</code> })}
                            " " {move || progress.get().message}
                        </div>
                        <Show when=move || progress.get().error.is_some()>
                            <p class="error" id="edit-error">{move || progress.get().error.unwrap_or_default()}</p>
                        </Show>
                    </div>
                </Show>
            </section>
        </Show>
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
