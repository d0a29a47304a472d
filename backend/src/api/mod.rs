//! The HTTP API (routes are thin: they validate, then call [`crate::jobs`]) and the static web app.
//!
//! Documented by the OpenAPI document at `/api/openapi.json` ([`openapi`]).

mod common;
pub mod edits;
pub mod openapi;

use common::{done_document, job_or_404, multipart_error, read_field, stored_document};
pub use common::{AppState, VERSION};

use std::convert::Infallible;
use std::path::PathBuf;
use std::time::Duration;

use axum::body::Body;
use axum::extract::{DefaultBodyLimit, Multipart, Path, Request, State};
use axum::http::{header, StatusCode};
use axum::middleware::{self, Next};
use axum::response::sse::{Event, KeepAlive, Sse};
use axum::response::{Html, IntoResponse, Response};
use axum::routing::{get, post};
use axum::{Json, Router};
use zeroscene_api::events::JobEvent;
use zeroscene_api::{Cancelled, Created, Health, ModelsReport, SceneStatus};

use crate::error::ApiError;
use crate::input::{self, InputError};
use crate::jobs::store::JobStatus;
use crate::jobs::SubmitError;
use crate::pipeline::AssetFile;

/// Builds the whole router: `/api/*` plus the static web app from `static_dir`.
pub fn router(state: AppState, static_dir: Option<PathBuf>) -> Router {
    // Multipart bodies hold a photo and a depth map, each at most `max_upload_bytes`.
    let body_limit = 2 * state.jobs.limits().max_upload_bytes + 64 * 1024;
    let protected = Router::new()
        .route("/models", get(models))
        .route("/scenes", post(create_scene))
        .route("/scenes/{id}", get(get_scene).delete(cancel_scene))
        .route("/scenes/{id}/cancel", post(cancel_scene))
        .route("/scenes/{id}/events", get(scene_events))
        .route("/scenes/{id}/assets/{name}", get(scene_asset))
        .route("/scenes/{id}/scene.glb", get(scene_glb))
        .route("/scenes/{id}/export", get(scene_export))
        .route("/scenes/{id}/objects/{object}/object.glb", get(object_glb))
        .route("/scenes/{id}/objects/{object}/stages/{stage}", post(edits::rerun_stage))
        .route("/scenes/{id}/objects/{object}", axum::routing::patch(edits::patch_object).delete(edits::delete_object))
        .route("/scenes/{id}/objects/{object}/restore", post(edits::restore_object))
        .route("/scenes/{id}/objects/{object}/mesh", axum::routing::put(edits::upload_mesh))
        .route("/scenes/{id}/objects/{object}/texture", post(edits::texture))
        .route("/scenes/{id}/instances", post(edits::instances))
        .route("/scenes/{id}/settle", post(edits::settle))
        .route("/scenes/{id}/edits/{edit}", get(edits::get_edit).delete(edits::cancel_edit))
        .route("/scenes/{id}/edits/{edit}/cancel", post(edits::cancel_edit))
        .route("/scenes/{id}/edits/{edit}/files/{name}", get(edits::edit_file))
        .route("/scenes/{id}/edits/{edit}/accept", post(edits::accept))
        .route("/scenes/{id}/edits/{edit}/revert", post(edits::revert))
        .route_layer(middleware::from_fn_with_state(state.clone(), require_token));
    let api = Router::new()
        .route("/health", get(health))
        .route("/openapi.json", get(openapi_doc))
        .merge(protected)
        .fallback(|| async { ApiError::UnknownAsset("no such API route".to_owned()) })
        .layer(DefaultBodyLimit::max(body_limit))
        .with_state(state);
    let app = Router::new().nest("/api", api);
    match static_dir.filter(|d| d.join("index.html").is_file()) {
        Some(dir) => {
            let index = tower_http::services::ServeFile::new(dir.join("index.html"));
            app.fallback_service(tower_http::services::ServeDir::new(dir).fallback(index))
        }
        None => app.fallback(not_built),
    }
}

async fn not_built() -> Html<&'static str> {
    Html(
        "<!doctype html><html><head><meta charset=\"utf-8\"><title>ZeroScene</title></head><body>\
         <h1>ZeroScene</h1><p>The web app is not built. Run <code>cargo xtask web</code>, then reload.</p>\
         <p>The API is up: see <a href=\"/api/health\">/api/health</a> and <a href=\"/api/openapi.json\">/api/openapi.json</a>.</p>\
         </body></html>",
    )
}

/// Constant-time comparison, so the token cannot be guessed byte by byte from timings.
fn tokens_equal(a: &[u8], b: &[u8]) -> bool {
    a.len() == b.len() && a.iter().zip(b).fold(0u8, |acc, (x, y)| acc | (x ^ y)) == 0
}

async fn require_token(State(state): State<AppState>, request: Request, next: Next) -> Result<Response, ApiError> {
    if let Some(expected) = &state.token {
        let given = request
            .headers()
            .get(header::AUTHORIZATION)
            .and_then(|v| v.to_str().ok())
            .and_then(|v| v.strip_prefix("Bearer "));
        // EventSource cannot send headers: `?token=` is accepted too.
        let from_query = request.uri().query().and_then(|q| q.split('&').find_map(|kv| kv.strip_prefix("token=")));
        let ok = given.or(from_query).is_some_and(|g| tokens_equal(g.as_bytes(), expected.as_bytes()));
        if !ok {
            return Err(ApiError::Unauthorized);
        }
    }
    Ok(next.run(request).await)
}

async fn health(State(state): State<AppState>) -> Json<Health> {
    Json(Health {
        status: "ok".to_owned(),
        version: VERSION.to_owned(),
        models: crate::pipeline::effective_models(state.jobs.models()),
        workers: state.jobs.workers(),
        queued: state.jobs.queued(),
        auth: state.token.is_some(),
    })
}

async fn models(State(state): State<AppState>) -> Json<ModelsReport> {
    Json(ModelsReport { version: VERSION.to_owned(), models: crate::pipeline::effective_models(state.jobs.models()) })
}

async fn openapi_doc() -> Json<serde_json::Value> {
    Json(openapi::document())
}

async fn text_field(field: &mut axum::extract::multipart::Field<'_>) -> Result<String, ApiError> {
    let bytes = read_field(field, 1024).await?;
    String::from_utf8(bytes).map_err(|_| ApiError::Multipart("a text field is not UTF-8".to_owned()))
}

async fn create_scene(
    State(state): State<AppState>,
    multipart: Result<Multipart, axum::extract::multipart::MultipartRejection>,
) -> Result<(StatusCode, Json<Created>), ApiError> {
    let mut multipart = multipart.map_err(|e| ApiError::Multipart(e.body_text()))?;
    let limits = *state.jobs.limits();
    let (mut photo, mut depth, mut depth_scale, mut intrinsics, mut known_length) = (None, None, None, None, None);
    let mut object_shape = None;
    while let Some(mut field) = multipart.next_field().await.map_err(multipart_error)? {
        let name = field.name().unwrap_or_default().to_owned();
        match name.as_str() {
            "photo" => photo = Some(read_field(&mut field, limits.max_upload_bytes).await?),
            "depth" => depth = Some(read_field(&mut field, limits.max_upload_bytes).await?),
            "depth_scale" => depth_scale = Some(input::parse_depth_scale(&text_field(&mut field).await?)?),
            "intrinsics" => intrinsics = Some(input::parse_intrinsics(&text_field(&mut field).await?)?),
            "known_length" => known_length = Some(input::parse_known_length(&text_field(&mut field).await?)?),
            "object_shape" => object_shape = Some(input::parse_object_shape(&text_field(&mut field).await?)?),
            other => return Err(ApiError::UnknownField(other.chars().take(64).collect())),
        }
    }
    let photo = photo.ok_or(ApiError::MissingField("photo"))?;
    if depth.is_some() && depth_scale.is_none() {
        return Err(ApiError::MissingField("depth_scale"));
    }
    // Decode now (off the async runtime) so that bad images are refused with a 4xx at once.
    let checked = {
        let (photo, depth) = (photo.clone(), depth.clone());
        tokio::task::spawn_blocking(move || -> Result<(), InputError> {
            let img = input::decode_photo(&photo, &limits)?;
            if let (Some(d), Some(s)) = (depth, depth_scale) {
                input::decode_depth(&d, s, img.width(), img.height(), &limits)?;
            }
            Ok(())
        })
        .await
        .map_err(|e| ApiError::Internal(e.to_string()))?
    };
    checked?;
    let jobs = state.jobs.clone();
    let id = tokio::task::spawn_blocking(move || {
        jobs.submit(&photo, depth.as_deref(), depth_scale, intrinsics, known_length, object_shape)
    })
    .await
    .map_err(|e| ApiError::Internal(e.to_string()))?
    .map_err(|e| match e {
        SubmitError::QueueFull(n) => ApiError::QueueFull(n),
        SubmitError::Store(s) => ApiError::Store(s),
    })?;
    Ok((StatusCode::CREATED, Json(Created { id, status: JobStatus::Queued })))
}

async fn get_scene(State(state): State<AppState>, Path(id): Path<String>) -> Result<Json<SceneStatus>, ApiError> {
    let row = job_or_404(&state, &id)?;
    let last_progress = state.jobs.store().events_after(&id, 0)?.into_iter().rev().find_map(|e| match e.event() {
        Some(JobEvent::Progress(p)) => Some(p),
        _ => None,
    });
    let edits = state.jobs.store().edits_of(&id)?;
    // While an edit of a finished scene is queued or running, the scene reads `running`.
    let status = if row.status == JobStatus::Done && edits.iter().any(|e| !e.status.is_terminal()) {
        JobStatus::Running
    } else {
        row.status
    };
    let document = row.document.map(stored_document).transpose()?;
    Ok(Json(SceneStatus {
        id: row.id,
        status,
        edits: edits.iter().map(crate::jobs::edit_store::EditRow::to_api).collect::<Result<_, _>>()?,
        created_ms: row.created_ms,
        updated_ms: row.updated_ms,
        attempts: row.attempts,
        error: row.error,
        code: row.error_code,
        progress: last_progress,
        document,
    }))
}

async fn cancel_scene(State(state): State<AppState>, Path(id): Path<String>) -> Result<Json<Cancelled>, ApiError> {
    job_or_404(&state, &id)?;
    // Cancelling edits waits for an edit being applied: off the async runtime.
    let (jobs, scene) = (state.jobs.clone(), id.clone());
    let cancelled = tokio::task::spawn_blocking(move || jobs.cancel(&scene))
        .await
        .map_err(|e| ApiError::Internal(e.to_string()))??;
    let row = job_or_404(&state, &id)?;
    Ok(Json(Cancelled { id, edit: None, status: row.status, cancelled }))
}

/// `?after=SEQ` of the event stream.
#[derive(Debug, serde::Deserialize)]
struct EventsQuery {
    after: Option<i64>,
}

async fn scene_events(
    State(state): State<AppState>,
    Path(id): Path<String>,
    query: Result<axum::extract::Query<EventsQuery>, axum::extract::rejection::QueryRejection>,
    headers: axum::http::HeaderMap,
) -> Result<Sse<impl futures_util::Stream<Item = Result<Event, Infallible>>>, ApiError> {
    job_or_404(&state, &id)?;
    // Skip what the client has seen: `?after=SEQ` (e.g. an edit's `events_after`) or the
    // standard `Last-Event-ID` of a reconnecting EventSource.
    let after = query
        .ok()
        .and_then(|q| q.0.after)
        .or_else(|| headers.get("last-event-id").and_then(|v| v.to_str().ok()).and_then(|v| v.trim().parse().ok()))
        .unwrap_or(0)
        .max(0);
    struct Cursor {
        state: AppState,
        id: String,
        last: i64,
        pending: std::collections::VecDeque<crate::jobs::store::EventRow>,
        rx: tokio::sync::broadcast::Receiver<String>,
        finished: bool,
    }
    let cursor =
        Cursor { rx: state.jobs.subscribe(), state, id, last: after, pending: Default::default(), finished: false };
    let stream = futures_util::stream::unfold(cursor, |mut c| async move {
        loop {
            if let Some(ev) = c.pending.pop_front() {
                c.last = ev.seq;
                let kind = ev.event().map_or("progress", |e| e.kind());
                let event = Event::default().id(ev.seq.to_string()).event(kind).data(ev.data.to_string());
                return Some((Ok(event), c));
            }
            if c.finished {
                return None;
            }
            // Read the status before the events: a terminal status seen here means its final
            // event is already stored, so the stream can end after draining.
            let status = c.state.jobs.store().get(&c.id).ok().flatten().map(|r| r.status);
            // Edits of a finished scene keep the stream open until they end too (an edit's end
            // and its last event are committed together).
            let editing = c.state.jobs.store().has_active_edits(&c.id).unwrap_or(false);
            match c.state.jobs.store().events_after(&c.id, c.last) {
                Ok(events) => c.pending.extend(events),
                Err(_) => return None,
            }
            if status.is_none_or(JobStatus::is_terminal) && !editing {
                c.finished = true;
                continue;
            }
            if c.pending.is_empty() {
                // Wait for a new event of any job (or time out and re-check).
                let _ = tokio::time::timeout(Duration::from_millis(500), c.rx.recv()).await;
            }
        }
    });
    Ok(Sse::new(stream).keep_alive(KeepAlive::new().interval(Duration::from_secs(15))))
}

async fn scene_asset(
    State(state): State<AppState>,
    Path((id, name)): Path<(String, String)>,
) -> Result<Response, ApiError> {
    let file = AssetFile::parse(&name).ok_or_else(|| ApiError::UnknownAsset(name.chars().take(64).collect()))?;
    done_document(&state, &id)?;
    use crate::jobs::files::Download;
    let missing = || ApiError::Internal(format!("reading {}: missing", file.file_name()));
    let download = state.jobs.asset(&id, file).await?.ok_or_else(missing)?;
    let headers = [(header::CONTENT_TYPE, file.content_type())];
    Ok(match download {
        Download::Bytes(bytes) => (headers, Body::from(bytes)).into_response(),
        // Shared jobs: the object store's chunks, passed on as they come.
        Download::Stream(chunks) => (headers, Body::from_stream(chunks)).into_response(),
        // Shared jobs with presigned downloads: the client fetches from the store itself.
        Download::Redirect(url) => axum::response::Redirect::temporary(&url).into_response(),
    })
}

async fn scene_glb(state: State<AppState>, Path(id): Path<String>) -> Result<Response, ApiError> {
    scene_asset(state, Path((id, AssetFile::SceneGlb.file_name().to_owned()))).await
}

/// `?format=urdf|mjcf`: the simulator folder of the stored scene GLB (see
/// [`crate::export::simulator_files`]) as a zip, under a folder `scene_<format>/`.
async fn scene_export(
    State(state): State<AppState>,
    Path(id): Path<String>,
    axum::extract::RawQuery(query): axum::extract::RawQuery,
) -> Result<Response, ApiError> {
    let given = query.as_deref().unwrap_or("").split('&').find_map(|kv| kv.strip_prefix("format="));
    let format = given.and_then(zeroscene_core::physics::SimFormat::parse).ok_or_else(|| ApiError::BadRequest {
        code: "bad_format",
        message: format!(
            "format must be `urdf` or `mjcf`, got {}",
            given
                .map(|g| format!("`{}`", g.chars().take(32).collect::<String>()))
                .unwrap_or_else(|| "nothing".to_owned())
        ),
    })?;
    done_document(&state, &id)?;
    let jobs = state.jobs.clone();
    let glb = tokio::task::spawn_blocking(move || jobs.asset_bytes(&id, AssetFile::SceneGlb))
        .await
        .map_err(|e| ApiError::Internal(e.to_string()))?
        .map_err(|e| ApiError::Internal(format!("reading scene.glb: {e}")))?;
    let folder = match format {
        zeroscene_core::physics::SimFormat::Urdf => "scene_urdf",
        zeroscene_core::physics::SimFormat::Mjcf => "scene_mjcf",
    };
    let zip = tokio::task::spawn_blocking(move || {
        crate::export::simulator_files(&glb, format).and_then(|files| crate::export::zip_files(folder, &files))
    })
    .await
    .map_err(|e| ApiError::Internal(e.to_string()))?
    .map_err(ApiError::Internal)?;
    let disposition = format!("attachment; filename=\"{folder}.zip\"");
    Ok((
        [(header::CONTENT_TYPE, "application/zip".to_owned()), (header::CONTENT_DISPOSITION, disposition)],
        Body::from(zip),
    )
        .into_response())
}

async fn object_glb(
    State(state): State<AppState>,
    Path((id, object)): Path<(String, String)>,
) -> Result<Response, ApiError> {
    let mut scene = done_document(&state, &id)?.scene;
    scene.assets.retain(|a| a.id == object);
    if scene.assets.is_empty() {
        return Err(ApiError::UnknownObject { scene: id, object: object.chars().take(64).collect() });
    }
    let glb = tokio::task::spawn_blocking(move || crate::export::export_glb(&scene))
        .await
        .map_err(|e| ApiError::Internal(e.to_string()))?
        .map_err(ApiError::Internal)?;
    Ok(([(header::CONTENT_TYPE, "model/gltf-binary")], Body::from(glb)).into_response())
}
