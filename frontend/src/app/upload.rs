//! The upload form (photo, depth map, intrinsics, or a scene GLB) and the job's progress panel.

use leptos::html;
use leptos::prelude::*;

use super::camera_preview::{camera_view, fov_intrinsics, publish, CameraPreview, CameraView};
use super::job::{open_glb, run_job};
use super::shared::{first_file, text_value, Job};
use crate::api::{self, Upload};
use crate::dom;

/// Photo (drag-and-drop or picker), optional depth map, depth scale and intrinsics.
#[component]
pub(super) fn UploadForm(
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
    let fov_ref = NodeRef::<html::Input>::new();
    let length_ref = NodeRef::<html::Input>::new();
    let known_points = RwSignal::new(Vec::<[f32; 2]>::new());
    let (camera, set_camera) = signal(None::<Result<CameraView, String>>);
    let (camera_mode, set_camera_mode) = signal("auto".to_owned());
    let (object_shape, set_object_shape) = signal("auto".to_owned());
    // The camera the photo's lines give, computed in the page as soon as a photo is chosen.
    let preview = move |f: web_sys::File| {
        wasm_bindgen_futures::spawn_local(async move {
            let view = camera_view(f).await;
            publish(&view);
            known_points.set(Vec::new());
            set_camera.set(Some(view));
        });
    };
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
        if let Some(f) = first_file(&photo_ref) {
            preview(f);
        }
    };
    let on_drop = move |e: web_sys::DragEvent| {
        e.prevent_default();
        let Some(files) = e.data_transfer().and_then(|d| d.files()) else { return };
        // The first image dropped is the photo; pick a depth map with its own field.
        if let Some(f) = files.get(0) {
            set_chosen.set(f.name());
            set_dropped.set(Some(f.clone()));
            preview(f);
        }
    };
    let submit = move |e: web_sys::SubmitEvent| {
        e.prevent_default();
        let Some(photo) = dropped.get_untracked().or_else(|| first_file(&photo_ref)) else {
            set_check.set(Some("choose a photo first".to_owned()));
            return;
        };
        let upload = Upload {
            photo,
            depth: first_file(&depth_ref),
            depth_scale: text_value(&scale_ref),
            intrinsics: text_value(&intrinsics_ref).or_else(|| {
                // "Manual field of view": intrinsics from it (typed intrinsics win).
                let fov = text_value(&fov_ref).and_then(|v| v.trim().parse::<f64>().ok())?;
                let size = camera.get_untracked().and_then(|c| c.ok()).map(|c| (c.width, c.height))?;
                (camera_mode.get_untracked() == "manual").then(|| fov_intrinsics(fov, size.0, size.1)).flatten()
            }),
            // Two points marked on the photo and their distance in metres.
            known_length: {
                let p = known_points.get_untracked();
                text_value(&length_ref)
                    .filter(|_| p.len() == 2)
                    .map(|m| format!("{:.1},{:.1},{:.1},{:.1},{}", p[0][0], p[0][1], p[1][0], p[1][1], m.trim()))
            },
            // The server's default is `auto`: only the slab is sent.
            object_shape: Some(object_shape.get_untracked()).filter(|s| s != "auto"),
        };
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
                    <CameraPreview view=camera points=known_points />
                    <label>"Known length: click two points on the photo, then "
                        <input id="known-length" type="text" size="5" placeholder="metres" node_ref=length_ref /> " m"
                    </label>
                    <label>"Camera "
                        <select id="camera-mode" on:change=move |e| set_camera_mode.set(event_target_value(&e))>
                            <option value="auto" selected=true>"auto (lines / EXIF)"</option>
                            <option value="manual">"manual field of view"</option>
                        </select>
                        " " <input id="camera-fov" type="text" size="4" value="60" node_ref=fov_ref disabled=move || camera_mode.get() != "manual" /> "° vertical"
                    </label>
                    <label>"Objects "
                        <select id="object-shape" title="how objects meshed from the photo get their volume" on:change=move |e| set_object_shape.set(event_target_value(&e))>
                            <option value="auto" selected=true>"shape from silhouette (round, box or inflated)"</option>
                            <option value="slab">"flat relief slab"</option>
                        </select>
                    </label>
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
pub(super) fn ProgressView(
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
