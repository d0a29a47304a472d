//! The backend's HTTP API as the app uses it (see `/api/openapi.json`): upload, progress over
//! SSE, cancel, fetching the finished scene GLB, and the scene-edit routes (save a pose, a
//! delete or its undo, instance add/split/merge, a user mesh, re-running a stage; each heavy one is an edit
//! job whose progress arrives as `edit` events). Errors carry the server's `{error, code}`.
//! Every body is a type of the `zeroscene-api` contract crate, the same the server serialises.

use serde::de::DeserializeOwned;
use serde::Serialize;
use wasm_bindgen::prelude::*;
use wasm_bindgen::JsCast;
use wasm_bindgen_futures::JsFuture;
use zeroscene_api::edits::{InstanceOp, ObjectPatch, TextureParams};
use zeroscene_api::events::{EditEvent, JobEvent};
use zeroscene_api::{Created, DocumentResponse, EditRecord, ErrorBody, Queued, SceneStatus};

/// A failed API call: the server's message and code, or a network failure.
#[derive(Debug, Clone, PartialEq)]
pub struct CallError {
    pub message: String,
    /// The server's error code (`too_large`, `unsupported_type`, ...), `network` or `client`.
    pub code: String,
}

impl CallError {
    fn client(message: impl Into<String>) -> Self {
        Self { message: message.into(), code: "client".to_owned() }
    }

    fn network(e: &JsValue) -> Self {
        Self { message: format!("the server could not be reached: {}", js_text(e)), code: "network".to_owned() }
    }
}

impl std::fmt::Display for CallError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{} ({})", self.message, self.code)
    }
}

fn js_text(e: &JsValue) -> String {
    e.as_string()
        .or_else(|| e.dyn_ref::<js_sys::Error>().map(|e| String::from(e.message())))
        .unwrap_or_else(|| format!("{e:?}"))
}

/// The API URL for `path` (which starts with `/`), keeping a `?token=` of the page URL.
pub fn url(path: &str) -> String {
    match crate::dom::query_param("token") {
        Some(t) => format!("/api{path}?token={}", String::from(js_sys::encode_uri_component(&t))),
        None => format!("/api{path}"),
    }
}

async fn fetch(method: &str, path: &str, body: Option<&JsValue>) -> Result<web_sys::Response, CallError> {
    fetch_with(method, path, body, None).await
}

async fn fetch_with(
    method: &str,
    path: &str,
    body: Option<&JsValue>,
    content_type: Option<&str>,
) -> Result<web_sys::Response, CallError> {
    let window = web_sys::window().ok_or_else(|| CallError::client("no window"))?;
    let init = web_sys::RequestInit::new();
    init.set_method(method);
    if let Some(b) = body {
        init.set_body(b);
    }
    if let Some(t) = content_type {
        let headers = web_sys::Headers::new().map_err(|e| CallError::network(&e))?;
        headers.set("content-type", t).map_err(|e| CallError::network(&e))?;
        init.set_headers(&headers);
    }
    let request = web_sys::Request::new_with_str_and_init(&url(path), &init).map_err(|e| CallError::network(&e))?;
    let response: web_sys::Response =
        JsFuture::from(window.fetch_with_request(&request)).await.map_err(|e| CallError::network(&e))?.unchecked_into();
    if response.ok() {
        return Ok(response);
    }
    let status = response.status();
    let text = match response.text() {
        Ok(p) => JsFuture::from(p).await.ok().and_then(|v| v.as_string()).unwrap_or_default(),
        Err(_) => String::new(),
    };
    Err(match serde_json::from_str::<ErrorBody>(&text) {
        Ok(b) => CallError { message: b.error, code: b.code },
        Err(_) => CallError {
            message: format!("HTTP {status}: {}", text.chars().take(200).collect::<String>()),
            code: format!("http_{status}"),
        },
    })
}

async fn json<T: DeserializeOwned>(response: web_sys::Response) -> Result<T, CallError> {
    let p = response.text().map_err(|e| CallError::network(&e))?;
    let text = JsFuture::from(p).await.map_err(|e| CallError::network(&e))?.as_string().unwrap_or_default();
    serde_json::from_str(&text).map_err(|e| CallError::client(format!("the server sent invalid JSON: {e}")))
}

/// What the user uploads.
#[derive(Debug, Clone)]
pub struct Upload {
    pub photo: web_sys::File,
    pub depth: Option<web_sys::File>,
    pub depth_scale: Option<String>,
    pub intrinsics: Option<String>,
    /// `x0,y0,x1,y1,metres`: a length the user marked on the photo (metric scale without depth).
    pub known_length: Option<String>,
    /// `slab` for the flat relief slab; `None`: the server's default (volume from each silhouette).
    pub object_shape: Option<String>,
}

/// Largest upload the server accepts by default (`backend/src/input.rs`).
pub const MAX_UPLOAD_BYTES: f64 = 40.0 * 1024.0 * 1024.0;

/// Client-side checks before the upload (the server checks everything again).
///
/// # Errors
/// A message for the user.
pub fn check_upload(u: &Upload) -> Result<(), String> {
    let ok_type = |f: &web_sys::File, kinds: &[&str]| kinds.contains(&f.type_().as_str());
    if !ok_type(&u.photo, &["image/png", "image/jpeg"]) {
        return Err(format!(
            "the photo must be a PNG or JPEG image, not {:?}",
            if u.photo.type_().is_empty() { "an unknown type".to_owned() } else { u.photo.type_() }
        ));
    }
    for (f, what) in std::iter::once((&u.photo, "photo")).chain(u.depth.iter().map(|d| (d, "depth map"))) {
        if f.size() > MAX_UPLOAD_BYTES {
            return Err(format!(
                "the {what} is {:.1} MB; the limit is {:.0} MB",
                f.size() / 1e6,
                MAX_UPLOAD_BYTES / 1e6
            ));
        }
        if f.size() == 0.0 {
            return Err(format!("the {what} is empty"));
        }
    }
    if let Some(d) = &u.depth {
        if !ok_type(d, &["image/png"]) {
            return Err("the depth map must be a 16-bit (or 8-bit) single-channel PNG".to_owned());
        }
        match u.depth_scale.as_deref().map(|s| s.trim().parse::<f64>()) {
            Some(Ok(v)) if v.is_finite() && v > 0.0 => {}
            _ => {
                return Err(
                    "a depth map needs its depth scale in metres per unit (e.g. 0.001 for millimetres)".to_owned()
                )
            }
        }
    }
    if let Some(k) = u.intrinsics.as_deref() {
        let v: Result<Vec<f64>, _> = k.split(',').map(|s| s.trim().parse::<f64>()).collect();
        match v {
            Ok(v) if v.len() == 4 && v.iter().all(|x| x.is_finite()) && v[0] > 0.0 && v[1] > 0.0 => {}
            _ => return Err("intrinsics must be four numbers fx,fy,cx,cy in pixels (fx, fy > 0)".to_owned()),
        }
    }
    if let Some(k) = u.known_length.as_deref() {
        let v: Result<Vec<f64>, _> = k.split(',').map(|s| s.trim().parse::<f64>()).collect();
        match v {
            Ok(v) if v.len() == 5 && v.iter().all(|x| x.is_finite()) && v[4] > 0.0 => {}
            _ => return Err("a known length needs two points on the photo and a length in metres > 0".to_owned()),
        }
    }
    Ok(())
}

/// `POST /api/scenes`; returns the new scene's id.
///
/// # Errors
/// The server's refusal or a network failure.
pub async fn create_scene(u: &Upload) -> Result<String, CallError> {
    check_upload(u).map_err(CallError::client)?;
    let form = web_sys::FormData::new().map_err(|e| CallError::network(&e))?;
    let add = |r: Result<(), JsValue>| r.map_err(|e| CallError::network(&e));
    add(form.append_with_blob_and_filename("photo", &u.photo, &u.photo.name()))?;
    if let Some(d) = &u.depth {
        add(form.append_with_blob_and_filename("depth", d, &d.name()))?;
    }
    if let Some(s) = &u.depth_scale {
        add(form.append_with_str("depth_scale", s.trim()))?;
    }
    if let Some(k) = &u.intrinsics {
        add(form.append_with_str("intrinsics", k.trim()))?;
    }
    if let Some(k) = &u.known_length {
        add(form.append_with_str("known_length", k.trim()))?;
    }
    if let Some(s) = &u.object_shape {
        add(form.append_with_str("object_shape", s))?;
    }
    let created: Created = json(fetch("POST", "/scenes", Some(&form.into())).await?).await?;
    Ok(created.id)
}

/// `POST /api/scenes/{id}/cancel`.
///
/// # Errors
/// The server's refusal or a network failure.
pub async fn cancel_scene(id: &str) -> Result<(), CallError> {
    fetch("POST", &format!("/scenes/{id}/cancel"), None).await.map(|_| ())
}

/// `GET /api/scenes/{id}` (status, error, document).
///
/// # Errors
/// The server's refusal or a network failure.
pub async fn get_scene(id: &str) -> Result<SceneStatus, CallError> {
    json(fetch("GET", &format!("/scenes/{id}"), None).await?).await
}

/// `GET /api/scenes/{id}/scene.glb`.
///
/// # Errors
/// The server's refusal or a network failure.
pub async fn scene_glb(id: &str) -> Result<Vec<u8>, CallError> {
    get_bytes(&format!("/scenes/{id}/scene.glb")).await
}

/// The body of `GET /api{path}`.
///
/// # Errors
/// The server's refusal or a network failure.
pub async fn get_bytes(path: &str) -> Result<Vec<u8>, CallError> {
    let response = fetch("GET", path, None).await?;
    let p = response.array_buffer().map_err(|e| CallError::network(&e))?;
    let buffer = JsFuture::from(p).await.map_err(|e| CallError::network(&e))?;
    Ok(js_sys::Uint8Array::new(&buffer).to_vec())
}

async fn send_json<B: Serialize, T: DeserializeOwned>(method: &str, path: &str, body: &B) -> Result<T, CallError> {
    let text = serde_json::to_string(body).map_err(|e| CallError::client(e.to_string()))?;
    json(fetch_with(method, path, Some(&JsValue::from_str(&text)), Some("application/json")).await?).await
}

/// `PATCH /api/scenes/{id}/objects/{object}` with the new pose; returns the updated document.
///
/// # Errors
/// The server's refusal or a network failure.
pub async fn patch_object_pose(
    id: &str,
    object: &str,
    pose: &zeroscene_core::geom::pose::Similarity,
) -> Result<DocumentResponse, CallError> {
    send_json(
        "PATCH",
        &format!("/scenes/{id}/objects/{object}"),
        &ObjectPatch { camera_from_object: Some(*pose), name: None },
    )
    .await
}

/// `DELETE /api/scenes/{id}/objects/{object}`; returns the updated `{id, document}`.
///
/// # Errors
/// The server's refusal or a network failure.
pub async fn delete_object(id: &str, object: &str) -> Result<DocumentResponse, CallError> {
    json(fetch("DELETE", &format!("/scenes/{id}/objects/{object}"), None).await?).await
}

/// `POST /api/scenes/{id}/objects/{object}/restore` (the undo of a delete: the server puts back
/// what `DELETE` removed); returns the updated `{id, document}`.
///
/// # Errors
/// The server's refusal (`not_deleted`, `conflict`, ...) or a network failure; a server older
/// than the route answers 404 `unknown_asset` ("no such API route").
pub async fn restore_object(id: &str, object: &str) -> Result<DocumentResponse, CallError> {
    json(fetch("POST", &format!("/scenes/{id}/objects/{object}/restore"), None).await?).await
}

/// `POST /api/scenes/{id}/instances` (add, split or merge); returns the edit job's id.
///
/// # Errors
/// The server's refusal or a network failure.
pub async fn edit_instances(id: &str, request: &InstanceOp) -> Result<String, CallError> {
    send_json::<_, Queued>("POST", &format!("/scenes/{id}/instances"), request).await.map(|q| q.edit)
}

/// `PUT /api/scenes/{id}/objects/{object}/mesh` (multipart field `mesh`); returns the edit id.
///
/// # Errors
/// The server's refusal or a network failure.
pub async fn put_object_mesh(id: &str, object: &str, mesh: &web_sys::File) -> Result<String, CallError> {
    let form = web_sys::FormData::new().map_err(|e| CallError::network(&e))?;
    form.append_with_blob_and_filename("mesh", mesh, &mesh.name()).map_err(|e| CallError::network(&e))?;
    json::<Queued>(fetch("PUT", &format!("/scenes/{id}/objects/{object}/mesh"), Some(&form.into())).await?)
        .await
        .map(|q| q.edit)
}

/// `POST /api/scenes/{id}/objects/{object}/texture`: the JSON body, or, with the user's
/// pictures of views, `multipart/form-data` with part `params` (that JSON) and parts `view-N`.
///
/// # Errors
/// The server's refusal or a network failure.
pub async fn post_texture(
    id: &str,
    object: &str,
    params: &TextureParams,
    images: &[(usize, web_sys::File)],
) -> Result<Queued, CallError> {
    let path = format!("/scenes/{id}/objects/{object}/texture");
    if images.is_empty() {
        return send_json("POST", &path, params).await;
    }
    let form = web_sys::FormData::new().map_err(|e| CallError::network(&e))?;
    let text = serde_json::to_string(params).map_err(|e| CallError::client(e.to_string()))?;
    form.append_with_str("params", &text).map_err(|e| CallError::network(&e))?;
    for (view, file) in images {
        form.append_with_blob_and_filename(&format!("view-{view}"), file, &file.name())
            .map_err(|e| CallError::network(&e))?;
    }
    json(fetch("POST", &path, Some(&form.into())).await?).await
}

/// `POST /api/scenes/{id}/edits/{edit}/accept` or `.../revert`; returns the updated document.
///
/// # Errors
/// The server's refusal or a network failure.
pub async fn texture_decision(id: &str, edit: &str, action: &str) -> Result<DocumentResponse, CallError> {
    json(fetch("POST", &format!("/scenes/{id}/edits/{edit}/{action}"), None).await?).await
}

/// `POST /api/scenes/{id}/objects/{object}/stages/{stage}`; returns the edit id.
///
/// # Errors
/// The server's refusal or a network failure.
pub async fn rerun_stage(id: &str, object: &str, stage: &str) -> Result<String, CallError> {
    json::<Queued>(fetch("POST", &format!("/scenes/{id}/objects/{object}/stages/{stage}"), None).await?)
        .await
        .map(|q| q.edit)
}

/// `POST /api/scenes/{id}/settle` (physics: objects rest on their supports); returns the edit id.
///
/// # Errors
/// The server's refusal or a network failure.
pub async fn post_settle(id: &str, request: &zeroscene_api::edits::SettleRequest) -> Result<String, CallError> {
    send_json::<_, Queued>("POST", &format!("/scenes/{id}/settle"), request).await.map(|q| q.edit)
}

/// `GET /api/scenes/{id}/edits/{edit}`: the edit's row.
///
/// # Errors
/// The server's refusal or a network failure.
pub async fn get_edit(id: &str, edit: &str) -> Result<EditRecord, CallError> {
    json(fetch("GET", &format!("/scenes/{id}/edits/{edit}"), None).await?).await
}

/// The contract event in an SSE message's data (`None` for data that is not one).
pub fn event_of(e: &web_sys::MessageEvent) -> Option<JobEvent> {
    serde_json::from_str(&e.data().as_string()?).ok()
}

/// Opens the scene's event stream again for an edit job and passes each `edit` event on; the
/// stream closes itself when the scene is terminal again (close it earlier when done).
///
/// # Errors
/// When the browser refuses to open the stream.
pub fn open_edit_events(id: &str, on_event: impl Fn(EditEvent) + 'static) -> Result<web_sys::EventSource, CallError> {
    let source =
        web_sys::EventSource::new(&url(&format!("/scenes/{id}/events"))).map_err(|e| CallError::network(&e))?;
    let closure = Closure::<dyn FnMut(web_sys::MessageEvent)>::new(move |e: web_sys::MessageEvent| {
        if let Some(JobEvent::Edit(edit)) = event_of(&e) {
            on_event(edit);
        }
    });
    // Adding a listener to a live EventSource does not fail.
    let _ = source.add_event_listener_with_callback("edit", closure.as_ref().unchecked_ref());
    closure.forget();
    let src = source.clone();
    let closer = Closure::<dyn FnMut(web_sys::MessageEvent)>::new(move |e: web_sys::MessageEvent| {
        if matches!(event_of(&e), Some(JobEvent::Status(s)) if s.is_terminal()) {
            src.close();
        }
    });
    let _ = source.add_event_listener_with_callback("status", closer.as_ref().unchecked_ref());
    closer.forget();
    Ok(source)
}

/// Opens `GET /api/scenes/{id}/events` (SSE); `on_event` gets each progress and status event.
/// The stream closes itself after a terminal status. Returns the `EventSource` (close it to stop
/// early).
///
/// # Errors
/// When the browser refuses to open the stream.
pub fn open_events(id: &str, on_event: impl Fn(JobEvent) + 'static) -> Result<web_sys::EventSource, CallError> {
    let source =
        web_sys::EventSource::new(&url(&format!("/scenes/{id}/events"))).map_err(|e| CallError::network(&e))?;
    let on_event = std::rc::Rc::new(on_event);
    for kind in ["progress", "status"] {
        let on_event = on_event.clone();
        let src = source.clone();
        let closure = Closure::<dyn FnMut(web_sys::MessageEvent)>::new(move |e: web_sys::MessageEvent| {
            let Some(event) = event_of(&e) else { return };
            if matches!(&event, JobEvent::Status(s) if s.is_terminal()) {
                src.close();
            }
            on_event(event);
        });
        // Adding a listener to a live EventSource does not fail.
        let _ = source.add_event_listener_with_callback(kind, closure.as_ref().unchecked_ref());
        closure.forget();
    }
    Ok(source)
}

/// Offers `bytes` as a file download named `file_name` (a blob URL on a temporary link).
///
/// # Errors
/// When the browser refuses to create the blob or the link.
pub fn download(bytes: &[u8], file_name: &str, mime: &str) -> Result<(), String> {
    let err = |e: JsValue| js_text(&e);
    let array = js_sys::Uint8Array::from(bytes);
    let parts = js_sys::Array::of1(&array);
    let props = web_sys::BlobPropertyBag::new();
    props.set_type(mime);
    let blob = web_sys::Blob::new_with_u8_array_sequence_and_options(&parts, &props).map_err(err)?;
    let href = web_sys::Url::create_object_url_with_blob(&blob).map_err(err)?;
    let document = web_sys::window().and_then(|w| w.document()).ok_or("no document")?;
    let a: web_sys::HtmlAnchorElement = document.create_element("a").map_err(err)?.unchecked_into();
    a.set_href(&href);
    a.set_download(file_name);
    let body = document.body().ok_or("no body")?;
    body.append_child(&a).map_err(err)?;
    a.click();
    let _ = body.remove_child(&a);
    // Revoke later: revoking at once can cancel the download in some browsers.
    let revoke = Closure::once_into_js(move || {
        let _ = web_sys::Url::revoke_object_url(&href);
    });
    if let Some(w) = web_sys::window() {
        let _ = w.set_timeout_with_callback_and_timeout_and_arguments_0(revoke.unchecked_ref(), 60_000);
    }
    Ok(())
}
