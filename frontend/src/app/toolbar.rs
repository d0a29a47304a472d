//! The edit tools: gizmo mode, camera view, frame, undo/redo, delete, GLB downloads.

use leptos::prelude::*;
use zeroscene_core::scene::edit::GizmoMode;

use crate::api;
use crate::dom;
use crate::viewport::{self, Command, SceneInfo};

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
pub(super) fn Tools(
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
