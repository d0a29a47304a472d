//! Texture editing of the selected asset from a prompt (paper Sec. 3.3; issue 8), against the
//! edit API of `backend/README.md`:
//! 1. Generate: `POST /api/scenes/{id}/objects/{object}/texture` `{prompt, seed, views,
//!    texture_size}`; the scene's SSE stream is reopened and every `edit` event of this edit
//!    with a `file` shows that view's thumbnail as soon as it exists (the edit row is also polled,
//!    so a missed event only delays the thumbnails).
//! 2. When the edit is proposed, the page fetches `mesh.glb` and the views and back-projects
//!    them on its own WebGPU device ([`crate::texture_preview`]); the asset is shown with that
//!    texture and the proposed metallic-roughness map in the viewport (PBR renderer), and the
//!    panel reports the PSNR of the page's texture against the server's `base_color.png` over
//!    the texels the views see.
//! 3. Accept: `POST .../edits/{edit}/accept`, then the asset is reloaded from the updated
//!    `scene.glb`. Revert: `POST .../edits/{edit}/revert`; the viewport shows the asset as it
//!    was (reloaded from `scene.glb` after an accepted edit).
//!
//! Without WebGPU the panel says so and still offers accept/revert of the server's result.
//!
//! "Image for view": the user may give their own picture (PNG or JPEG, at most the upload limit;
//! checked here first) for any of the views (default view 0, the front); it is sent with the
//! prompt as multipart part `view-N` and the server uses it as that view's image (centre-cropped
//! to the view), generating the other views only where it does not reach. The prompt may then
//! be empty only if every view has a picture.
//!
//! Page state for tests, on `<body>`: `data-texture-state` =
//! `idle|posting|generating|backprojecting|preview|server-only|accepting|accepted|reverting|reverted|failed`,
//! `data-texture-edit`, `data-texture-views` (thumbnails shown), `data-texture-psnr` (dB),
//! `data-texture-seen` (fraction of texels the page saw), `data-texture-error`,
//! `data-texture-pictures` (views with a user picture, e.g. `0,3`), `data-texture-picture-error`.

use leptos::html;
use leptos::prelude::*;
use wasm_bindgen::prelude::*;
use wasm_bindgen::JsCast;
use zeroscene_api::edits::{EditResult, TextureParams, TextureResult, ViewInfo};
use zeroscene_api::{JobEvent, JobStatus};
use zeroscene_core::geom::mesh::Mesh;
use zeroscene_core::texturing::backproject::TextureBackprojectConfig;
use zeroscene_core::texturing::views::View;

use crate::api;
use crate::dom;
use crate::viewport::{self, SceneInfo};

/// One thumbnail: the view's file and its URL.
#[derive(Debug, Clone, PartialEq)]
struct Thumb {
    file: String,
    url: String,
}

/// The user's picture for one view, with its object URL for the thumbnail.
#[derive(Debug, Clone, PartialEq)]
struct Picture {
    view: usize,
    file: web_sys::File,
    url: String,
}

/// The views' names, in the order of the view set (`zeroscene_core::texturing::views`).
const VIEW_NAMES: [&str; 10] = [
    "front",
    "right",
    "back",
    "left",
    "top",
    "bottom",
    "oblique 45° above",
    "oblique 135° below",
    "oblique 225° above",
    "oblique 325° below",
];

/// Client-side checks of a picture (the server checks again, content-sniffed).
fn check_picture(file: &web_sys::File) -> Result<(), String> {
    let kind = file.type_();
    if !matches!(kind.as_str(), "image/png" | "image/jpeg") {
        return Err(format!(
            "the image for a view must be a PNG or JPEG, not {}",
            if kind.is_empty() { "a file of unknown type".to_owned() } else { kind }
        ));
    }
    if file.size() == 0.0 {
        return Err("the image is empty".to_owned());
    }
    if file.size() > api::MAX_UPLOAD_BYTES {
        return Err(format!(
            "the image is {:.1} MB; the limit is {:.0} MB",
            file.size() / 1e6,
            api::MAX_UPLOAD_BYTES / 1e6
        ));
    }
    Ok(())
}

fn publish_pictures(pictures: &[Picture]) {
    let views: Vec<String> = pictures.iter().map(|p| p.view.to_string()).collect();
    dom::set_body_attribute("data-texture-pictures", &views.join(","));
}

/// The panel's state.
#[derive(Debug, Clone, PartialEq, Default)]
struct EditState {
    /// See the module docs.
    state: String,
    object: Option<String>,
    edit: Option<String>,
    message: String,
    fraction: f32,
    thumbs: Vec<Thumb>,
    psnr: Option<f64>,
    seen: Option<f32>,
    error: Option<String>,
}

fn set_state(set: WriteSignal<EditState>, state: &str) {
    dom::set_body_attribute("data-texture-state", state);
    set.update(|s| s.state = state.to_owned());
}

fn fail(set: WriteSignal<EditState>, message: &str) {
    dom::set_body_attribute("data-texture-error", message);
    dom::log(&format!("texture edit: {message}"));
    set.update(|s| s.error = Some(message.to_owned()));
    set_state(set, "failed");
}

fn file_path(scene: &str, edit: &str, file: &str) -> String {
    format!("/scenes/{scene}/edits/{edit}/files/{file}")
}

fn add_thumb(set: WriteSignal<EditState>, scene: &str, edit: &str, file: &str) {
    let is_view = file.starts_with("view-") && file.ends_with(".png");
    if !is_view {
        return;
    }
    let url = api::url(&file_path(scene, edit, file));
    set.update(|s| {
        if !s.thumbs.iter().any(|t| t.file == file) {
            s.thumbs.push(Thumb { file: file.to_owned(), url });
            s.thumbs.sort_by(|a, b| a.file.cmp(&b.file));
        }
        dom::set_body_attribute("data-texture-views", &s.thumbs.len().to_string());
    });
}

thread_local! {
    /// `edit` events of the current edit received over SSE (`data-texture-events`).
    static EVENTS_SEEN: std::cell::Cell<u32> = const { std::cell::Cell::new(0) };
}

/// Listens to the scene's SSE stream for `edit` events of `edit`. The stream is reopened when
/// the server ends it before the edit does (an edit still queued when the stream opened); it is
/// closed when `done` is set (the edit row is terminal).
fn listen_edit_events(
    scene: &str,
    edit: &str,
    set: WriteSignal<EditState>,
    done: std::rc::Rc<std::cell::Cell<bool>>,
    after: std::rc::Rc<std::cell::Cell<i64>>,
) {
    // `?after=SEQ`: only events after the last one seen (first: the POST's `events_after`).
    let base = api::url(&format!("/scenes/{scene}/events"));
    let sep = if base.contains('?') { '&' } else { '?' };
    let Ok(source) = web_sys::EventSource::new(&format!("{base}{sep}after={}", after.get())) else { return };
    dom::set_body_attribute("data-texture-sse", "connecting");
    let (scene_s, edit_s, seen) = (scene.to_owned(), edit.to_owned(), after.clone());
    let on_edit = Closure::<dyn FnMut(web_sys::MessageEvent)>::new(move |e: web_sys::MessageEvent| {
        if let Ok(seq) = e.last_event_id().trim().parse::<i64>() {
            seen.set(seen.get().max(seq));
        }
        let Some(JobEvent::Edit(v)) = api::event_of(&e) else { return };
        if v.edit != edit_s {
            return;
        }
        EVENTS_SEEN.with(|n| {
            n.set(n.get() + 1);
            dom::set_body_attribute("data-texture-events", &n.get().to_string());
        });
        if let Some(file) = &v.file {
            add_thumb(set, &scene_s, &edit_s, file);
        }
        let (message, fraction) = (v.message, v.fraction);
        set.update(|s| {
            if !message.is_empty() {
                s.message = message;
            }
            s.fraction = s.fraction.max(fraction);
        });
    });
    let _ = source.add_event_listener_with_callback("edit", on_edit.as_ref().unchecked_ref());
    on_edit.forget();
    let (scene_s, edit_s, src, done_e, after_e) =
        (scene.to_owned(), edit.to_owned(), source.clone(), done.clone(), after.clone());
    let on_error = Closure::<dyn FnMut(web_sys::Event)>::new(move |_e: web_sys::Event| {
        // The server ended the stream: close it (no automatic retry) and reopen while the
        // edit runs.
        src.close();
        dom::set_body_attribute("data-texture-sse", "ended");
        if !done_e.get() {
            let (scene, edit, done, after) = (scene_s.clone(), edit_s.clone(), done_e.clone(), after_e.clone());
            wasm_bindgen_futures::spawn_local(async move {
                dom::sleep_ms(500).await;
                if !done.get() {
                    listen_edit_events(&scene, &edit, set, done, after);
                }
            });
        }
    });
    let _ = source.add_event_listener_with_callback("error", on_error.as_ref().unchecked_ref());
    on_error.forget();
    let on_open = Closure::<dyn FnMut(web_sys::Event)>::new(move |_e: web_sys::Event| {
        dom::set_body_attribute("data-texture-sse", "open")
    });
    let _ = source.add_event_listener_with_callback("open", on_open.as_ref().unchecked_ref());
    on_open.forget();
    // Closed once the edit is over (checked by the poller).
    let src = source.clone();
    wasm_bindgen_futures::spawn_local(async move {
        while !done.get() && src.ready_state() != web_sys::EventSource::CLOSED {
            dom::sleep_ms(250).await;
        }
        src.close();
    });
}

/// Polls the edit row until it is terminal; returns its proposal or the failure message.
async fn wait_for_edit(scene: &str, edit: &str, set: WriteSignal<EditState>) -> Result<TextureResult, String> {
    let mut failures = 0;
    loop {
        match api::get_edit(scene, edit).await {
            Ok(row) => {
                failures = 0;
                match row.status {
                    JobStatus::Done => {
                        return row
                            .result
                            .as_ref()
                            .and_then(EditResult::texture)
                            .cloned()
                            .ok_or_else(|| "the finished edit has no texture proposal".to_owned());
                    }
                    JobStatus::Failed => return Err(row.error.unwrap_or_else(|| "the edit failed".to_owned())),
                    JobStatus::Cancelled => return Err("the edit was cancelled".to_owned()),
                    JobStatus::Queued | JobStatus::Running => {}
                }
                if let Some(t) = row.result.as_ref().and_then(EditResult::texture) {
                    for v in &t.views {
                        add_thumb(set, scene, edit, &v.file);
                    }
                }
            }
            Err(e) => {
                failures += 1;
                if failures > 5 {
                    return Err(e.to_string());
                }
            }
        }
        dom::sleep_ms(1000).await;
    }
}

/// Everything the page needs from a proposed edit to back-project it.
struct Proposal {
    mesh: Mesh,
    views: Vec<View>,
    files: Vec<String>,
    texture_size: u32,
    config: TextureBackprojectConfig,
    server_base_color: String,
}

fn parse_proposal(result: &TextureResult, mesh: Mesh) -> Result<Proposal, String> {
    let views = result.views.iter().map(ViewInfo::to_view).collect::<Result<Vec<View>, String>>()?;
    let files = result.views.iter().map(|v| v.file.clone()).collect();
    let config = TextureBackprojectConfig {
        max_angle_deg: result.backproject.max_angle_deg,
        depth_tolerance_px: result.backproject.depth_tolerance_px,
    };
    Ok(Proposal {
        mesh,
        views,
        files,
        texture_size: result.texture_size,
        config,
        server_base_color: result.maps.base_color.clone(),
    })
}

/// Fetches the proposal, back-projects it in the page and shows it on the asset.
async fn preview(scene: String, edit: String, object: String, result: TextureResult, set: WriteSignal<EditState>) {
    let mesh_file = result.mesh.clone();
    let glb = match api::get_bytes(&file_path(&scene, &edit, &mesh_file)).await {
        Ok(b) => b,
        Err(e) => return fail(set, &format!("fetching {mesh_file}: {e}")),
    };
    let mesh = match zeroscene_core::formats::gltf::import_scene_glb(&glb)
        .map_err(|e| e.to_string())
        .and_then(|s| s.assets.into_iter().next().map(|a| a.mesh).ok_or_else(|| "no asset".to_owned()))
    {
        Ok(m) => m,
        Err(e) => return fail(set, &format!("reading {mesh_file}: {e}")),
    };
    if viewport::gpu().is_none() {
        // No WebGPU: the server's own texture is all there is; accept/revert still work.
        set.update(|s| s.message = "WebGPU is not available in this browser, so the views cannot be back-projected here; you can still accept or revert the server's texture.".to_owned());
        set_state(set, "server-only");
        return;
    }
    set_state(set, "backprojecting");
    let p = match parse_proposal(&result, mesh) {
        Ok(p) => p,
        Err(e) => return fail(set, &e),
    };
    let mut images = Vec::new();
    for f in &p.files {
        add_thumb(set, &scene, &edit, f);
        let bytes = match api::get_bytes(&file_path(&scene, &edit, f)).await {
            Ok(b) => b,
            Err(e) => return fail(set, &format!("fetching {f}: {e}")),
        };
        match zeroscene_core::texturing::decode_view_image(&bytes) {
            Ok(i) => images.push(i),
            Err(e) => return fail(set, &format!("{f}: {e}")),
        }
    }
    let started = js_sys::Date::now();
    let page =
        match crate::texture_preview::backproject_views(&p.mesh, &p.views, &images, p.texture_size, &p.config).await {
            Ok(r) => r,
            Err(e) => return fail(set, &e),
        };
    let gpu_ms = js_sys::Date::now() - started;
    let server = match api::get_bytes(&file_path(&scene, &edit, &p.server_base_color))
        .await
        .map_err(|e| e.to_string())
        .and_then(|b| zeroscene_core::texturing::decode_view_image(&b))
    {
        Ok(i) => i,
        Err(e) => return fail(set, &format!("fetching the server's base colour: {e}")),
    };
    let psnr = page.psnr_against(&server);
    let mut mesh = p.mesh;
    mesh.material.base_color_texture = Some(page.base_color);
    if let Err(e) = viewport::set_asset_mesh(&object, mesh) {
        return fail(set, &e);
    }
    dom::set_body_attribute("data-texture-psnr", &psnr.map(|v| format!("{v:.2}")).unwrap_or_default());
    dom::set_body_attribute("data-texture-seen", &format!("{:.4}", page.seen_fraction));
    dom::set_body_attribute("data-texture-gpu-ms", &format!("{gpu_ms:.0}"));
    set.update(|s| {
        s.psnr = psnr;
        s.seen = Some(page.seen_fraction);
        s.message = format!("back-projected {} views on this page's GPU in {:.0} ms", p.views.len(), gpu_ms);
    });
    set_state(set, "preview");
}

async fn generate(
    scene: String,
    object: String,
    body: TextureParams,
    pictures: Vec<(usize, web_sys::File)>,
    set: WriteSignal<EditState>,
) {
    dom::set_body_attribute("data-texture-error", "");
    dom::set_body_attribute("data-texture-views", "0");
    dom::set_body_attribute("data-texture-psnr", "");
    dom::set_body_attribute("data-texture-events", "0");
    EVENTS_SEEN.with(|n| n.set(0));
    set.set(EditState { state: "posting".to_owned(), object: Some(object.clone()), ..Default::default() });
    set_state(set, "posting");
    let posted = match api::post_texture(&scene, &object, &body, &pictures).await {
        Ok(q) => q,
        Err(e) => return fail(set, &e.to_string()),
    };
    let edit = posted.edit.clone();
    dom::set_body_attribute("data-texture-edit", &edit);
    set.update(|s| s.edit = Some(edit.clone()));
    set_state(set, "generating");
    let done = std::rc::Rc::new(std::cell::Cell::new(false));
    let after = std::rc::Rc::new(std::cell::Cell::new(posted.events_after));
    listen_edit_events(&scene, &edit, set, done.clone(), after);
    let result = wait_for_edit(&scene, &edit, set).await;
    done.set(true);
    match result {
        Ok(r) => preview(scene, edit, object, r, set).await,
        Err(e) => fail(set, &e),
    }
}

/// Reloads `object` from the server's current `scene.glb` into the viewport.
async fn reload_asset(scene: &str, object: &str) -> Result<(), String> {
    let bytes = api::scene_glb(scene).await.map_err(|e| e.to_string())?;
    let s = zeroscene_core::formats::gltf::import_scene_glb(&bytes).map_err(|e| e.to_string())?;
    let a =
        s.assets.into_iter().find(|a| a.id == object).ok_or_else(|| format!("{object} is not in the updated scene"))?;
    viewport::set_asset_mesh(object, a.mesh)
}

async fn decide(scene: String, state: EditState, accept: bool, original: Option<Mesh>, set: WriteSignal<EditState>) {
    let (Some(edit), Some(object)) = (state.edit, state.object) else { return };
    set_state(set, if accept { "accepting" } else { "reverting" });
    let action = if accept { "accept" } else { "revert" };
    if let Err(e) = api::texture_decision(&scene, &edit, action).await {
        return fail(set, &format!("{action}: {e}"));
    }
    let was_accepted = state.state == "accepted";
    let reloaded = if accept || was_accepted {
        reload_asset(&scene, &object).await
    } else {
        original.map_or(Ok(()), |m| viewport::set_asset_mesh(&object, m))
    };
    // Without WebGPU there is no viewer to update: the server's decision is all there is.
    if let (Err(e), true) = (reloaded, viewport::gpu().is_some()) {
        return fail(set, &format!("reloading {object}: {e}"));
    }
    set_state(set, if accept { "accepted" } else { "reverted" });
}

fn number(input: &NodeRef<html::Input>) -> Option<u64> {
    input.get().and_then(|i| i.value().trim().parse::<u64>().ok())
}

/// The texture panel of the selected asset.
#[component]
pub fn TexturePanel(
    /// The viewport's scene state.
    info: ReadSignal<Option<SceneInfo>>,
    /// The server scene the viewer shows (`None` for a GLB opened from disk).
    scene_id: Signal<Option<String>>,
) -> impl IntoView {
    let (edit, set_edit) = signal(EditState { state: "idle".to_owned(), ..Default::default() });
    // The asset's mesh before the preview replaced it (for revert).
    let original = StoredValue::new_local(None::<(String, Mesh)>);
    dom::set_body_attribute("data-texture-state", "idle");
    let prompt_ref = NodeRef::<html::Input>::new();
    let views_ref = NodeRef::<html::Input>::new();
    let size_ref = NodeRef::<html::Input>::new();
    let seed_ref = NodeRef::<html::Input>::new();
    let picture_ref = NodeRef::<html::Input>::new();
    let picture_view_ref = NodeRef::<html::Select>::new();
    let (pictures, set_pictures) = signal_local(Vec::<Picture>::new());
    let (picture_error, set_picture_error) = signal(None::<String>);
    let show_picture_error = move |m: Option<String>| {
        dom::set_body_attribute("data-texture-picture-error", m.as_deref().unwrap_or(""));
        set_picture_error.set(m);
    };
    let on_picture = move |_| {
        let Some(input) = picture_ref.get() else { return };
        let Some(file) = input.files().and_then(|f| f.get(0)) else { return };
        input.set_value("");
        let view = picture_view_ref.get().and_then(|s| s.value().parse::<usize>().ok()).unwrap_or(0);
        if let Err(m) = check_picture(&file) {
            return show_picture_error(Some(m));
        }
        show_picture_error(None);
        let url = web_sys::Url::create_object_url_with_blob(&file).unwrap_or_default();
        set_pictures.update(|ps| {
            if let Some(old) = ps.iter().position(|p| p.view == view) {
                let _ = web_sys::Url::revoke_object_url(&ps[old].url);
                ps.remove(old);
            }
            ps.push(Picture { view, file, url });
            ps.sort_by_key(|p| p.view);
            publish_pictures(ps);
        });
    };
    let remove_picture = move |view: usize| {
        set_pictures.update(|ps| {
            ps.retain(|p| {
                if p.view == view {
                    let _ = web_sys::Url::revoke_object_url(&p.url);
                }
                p.view != view
            });
            publish_pictures(ps);
        });
    };
    let selected = move || info.get().and_then(|i| i.selected);
    let busy = move || {
        matches!(edit.get().state.as_str(), "posting" | "generating" | "backprojecting" | "accepting" | "reverting")
    };
    let on_generate = move |e: web_sys::SubmitEvent| {
        e.prevent_default();
        let (Some(scene), Some(object)) = (scene_id.get_untracked(), info.get_untracked().and_then(|i| i.selected))
        else {
            return;
        };
        let prompt = prompt_ref.get().map(|i| i.value()).unwrap_or_default();
        let view_count = number(&views_ref).map_or(VIEW_NAMES.len(), |n| n as usize);
        let chosen: Vec<(usize, web_sys::File)> =
            pictures.get_untracked().into_iter().map(|p| (p.view, p.file)).collect();
        if let Some((v, _)) = chosen.iter().find(|(v, _)| *v >= view_count) {
            return fail(set_edit, &format!("the image is for view {v}, but only views 0..{view_count} are rendered: add views or remove the image"));
        }
        let all_views_given = (0..view_count).all(|k| chosen.iter().any(|(v, _)| *v == k));
        if prompt.trim().is_empty() && !all_views_given {
            return fail(
                set_edit,
                "type a prompt first, e.g. \"dark oak wood\" (it may be empty only when every view has an image)",
            );
        }
        let body = TextureParams {
            prompt: prompt.trim().to_owned(),
            seed: number(&seed_ref).unwrap_or(0),
            views: number(&views_ref).and_then(|n| usize::try_from(n).ok()),
            texture_size: number(&size_ref).and_then(|n| u32::try_from(n).ok()),
        };
        original.set_value(viewport::asset_mesh(&object).map(|m| (object.clone(), m)));
        wasm_bindgen_futures::spawn_local(generate(scene, object, body, chosen, set_edit));
    };
    let decide_click = move |accept: bool| {
        let Some(scene) = scene_id.get_untracked() else { return };
        let state = edit.get_untracked();
        let orig = original.get_value().filter(|(id, _)| Some(id) == state.object.as_ref()).map(|(_, m)| m);
        wasm_bindgen_futures::spawn_local(decide(scene, state, accept, orig, set_edit));
    };
    let decided = move || matches!(edit.get().state.as_str(), "preview" | "server-only" | "accepted");
    view! {
        <Show when=move || info.get().is_some()>
            <section class="section" id="texture-panel">
                <h2>"Texture"</h2>
                <Show
                    when=move || scene_id.get().is_some()
                    fallback=|| view! { <p class="hint">"Texture edits run on the server: generate a scene from a photo first."</p> }
                >
                    <Show
                        when=move || selected().is_some()
                        fallback=|| view! { <p class="hint">"Select an asset to restyle it from a prompt."</p> }
                    >
                        <form id="texture-form" on:submit=on_generate>
                            <input id="texture-prompt" type="text" placeholder="e.g. red marble, dark oak wood" node_ref=prompt_ref />
                            <details class="more">
                                <summary>"views, size…"</summary>
                                <label>"Views (1-10) " <input id="texture-views" type="number" min="1" max="10" placeholder="10" node_ref=views_ref /></label>
                                <label>"Texture size " <input id="texture-size" type="number" min="64" max="4096" placeholder="2048" node_ref=size_ref /></label>
                                <label>"Seed " <input id="texture-seed" type="number" min="0" placeholder="0" node_ref=seed_ref /></label>
                            </details>
                            <div class="row" id="texture-picture-row">
                                <label>
                                    "Image for view "
                                    <select id="texture-picture-view" node_ref=picture_view_ref>
                                        {VIEW_NAMES.iter().enumerate().map(|(k, name)| view! { <option value=k.to_string() selected=k == 0>{format!("{k}: {name}")}</option> }).collect_view()}
                                    </select>
                                </label>
                                <input id="texture-picture" type="file" accept="image/png,image/jpeg" node_ref=picture_ref on:change=on_picture />
                            </div>
                            <Show when=move || picture_error.get().is_some()>
                                <p class="error" id="texture-picture-error">{move || picture_error.get().unwrap_or_default()}</p>
                            </Show>
                            <div class="thumbs" id="texture-pictures">
                                <For each=move || pictures.get() key=|p| (p.view, p.url.clone()) let:p>
                                    <figure class="thumb" data-view=p.view.to_string()>
                                        <img src=p.url.clone() alt=format!("your image for view {}", p.view) width="48" height="48" />
                                        <figcaption>
                                            {format!("view {}", p.view)}
                                            " "
                                            <button type="button" class="texture-picture-remove" title="remove this image" on:click=move |_| remove_picture(p.view)>"×"</button>
                                        </figcaption>
                                    </figure>
                                </For>
                            </div>
                            <button id="texture-generate" type="submit" disabled=busy>"Generate texture"</button>
                        </form>
                    </Show>
                    <Show when=move || edit.get().state != "idle">
                        <p class="hint" id="texture-status">
                            <b>{move || edit.get().state}</b> " " {move || edit.get().message}
                        </p>
                        <div class="thumbs" id="texture-thumbs">
                            <For each=move || edit.get().thumbs key=|t| t.file.clone() let:t>
                                <img class="thumb" data-file=t.file.clone() src=t.url.clone() alt=t.file.clone() width="64" height="64" />
                            </For>
                        </div>
                        <Show when=move || edit.get().psnr.is_some()>
                            <p id="texture-psnr">
                                "Page vs. server texture: "
                                {move || edit.get().psnr.map(|p| format!("{p:.1} dB PSNR")).unwrap_or_default()}
                                {move || edit.get().seen.map(|s| format!(" over the {:.0} % of texels the views see", 100.0 * s)).unwrap_or_default()}
                            </p>
                        </Show>
                        <Show when=move || edit.get().error.is_some()>
                            <p class="error" id="texture-error">{move || edit.get().error.unwrap_or_default()}</p>
                        </Show>
                        <div class="row">
                            <button id="texture-accept" type="button" disabled=move || !matches!(edit.get().state.as_str(), "preview" | "server-only") on:click=move |_| decide_click(true)>"Accept"</button>
                            <button id="texture-revert" type="button" disabled=move || !decided() on:click=move |_| decide_click(false)>"Revert"</button>
                        </div>
                    </Show>
                </Show>
            </section>
        </Show>
    }
}
