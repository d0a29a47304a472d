//! The server-side edits panel: add, split, merge, replace a mesh, re-run a stage, and whether
//! the viewport's edits were saved.

use leptos::html;
use leptos::prelude::*;

use super::shared::{first_file, InstanceMode, Job};
use crate::edits::{self, EditProgress, EditRequest, SyncStatus};
use crate::viewport::{self, Command, SceneInfo};

/// Edits the server runs: add a missed instance, split, merge, the user's mesh, re-run a stage;
/// their progress; and whether the viewport's edits were saved.
#[component]
pub(super) fn ServerEdits(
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
            .map(|i| {
                i.assets
                    .into_iter()
                    .filter(|a| a.kind == "foreground" && Some(&a.id) != sel.as_ref())
                    .map(|a| a.id)
                    .collect::<Vec<_>>()
            })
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
