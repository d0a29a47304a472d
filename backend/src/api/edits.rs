//! Scene-edit routes: per-object stage re-runs, instance add/split/merge, user meshes, pose and
//! name changes, deletes and their restores, texture proposals with accept/revert, settling the
//! scene (physics, with revert), and the edits' rows and files.
//! Routes validate synchronously (a 4xx for every bad request) and queue edit jobs
//! ([`crate::jobs::edits`]); pose, name, delete, restore, accept and revert are synchronous.

use axum::body::{Body, Bytes};
use axum::extract::{Multipart, Path, State};
use axum::http::{header, StatusCode};
use axum::response::{IntoResponse, Response};
use axum::Json;
use serde_json::Value;
use zeroscene_api::edits::{InstanceOp, ObjectPatch, ProposalStatus, SettleRequest, TextureResult};
use zeroscene_api::{Cancelled, DocumentResponse, EditKind, JobEvent, Queued};
use zeroscene_core::formats::FormatKind;
use zeroscene_core::geom::mesh::Mesh;
use zeroscene_core::geom::pose::Similarity;

use super::common::{done_document, job_or_404, multipart_error, read_field, AppState};
use crate::error::ApiError;
use crate::input::InputError;
use crate::jobs::deleted::ObjectError;
use crate::jobs::edit_store::{is_valid_edit_file_name, EditRow};
use crate::jobs::edits::{EditJob, SceneState, MAX_SPLIT_POINTS};
use crate::jobs::store::JobStatus;
use crate::jobs::{SubmitError, PREVIOUS_MESH_FILE, PROPOSED_MESH_FILE};
use crate::pipeline::texture_edit::TextureEditParams;
use crate::pipeline::{SceneDocument, Stage};

fn short(s: &str) -> String {
    s.chars().take(64).collect()
}

/// The done scene's document.
fn document(state: &AppState, id: &str) -> Result<SceneDocument, ApiError> {
    done_document(state, id)
}

fn unknown_object(id: &str, object: &str) -> ApiError {
    ApiError::UnknownObject { scene: id.to_owned(), object: short(object) }
}

/// The object must be a foreground instance of the scene (404 when unknown, 422 for a plane).
fn foreground_instance(doc: &SceneDocument, id: &str, object: &str) -> Result<u32, ApiError> {
    if let Some(i) = doc.instances.iter().find(|i| i.object == object) {
        return Ok(i.id);
    }
    if doc.scene.assets.iter().any(|a| a.id == object) {
        return Err(ApiError::Unprocessable {
            code: "not_foreground",
            message: format!(
                "`{}` is a background plane: only foreground instances have per-object stages",
                short(object)
            ),
        });
    }
    Err(unknown_object(id, object))
}

fn parse_json<T: serde::de::DeserializeOwned>(body: &Bytes) -> Result<T, ApiError> {
    serde_json::from_slice(body)
        .map_err(|e| ApiError::BadRequest { code: "bad_json", message: format!("request body: {e}") })
}

fn submit(
    state: &AppState,
    id: &str,
    request: &EditJob,
    upload: Option<&[u8]>,
) -> Result<(StatusCode, Json<Queued>), ApiError> {
    let files: Vec<(&str, &[u8])> = upload.map(|b| (crate::jobs::edit_store::EDIT_INPUT_MESH, b)).into_iter().collect();
    submit_files(state, id, request, &files)
}

/// [`submit`] with the edit's input files `(name, bytes)`.
fn submit_files(
    state: &AppState,
    id: &str,
    request: &EditJob,
    files: &[(&str, &[u8])],
) -> Result<(StatusCode, Json<Queued>), ApiError> {
    let (edit, after) = state.jobs.submit_edit_files(id, request, files).map_err(|e| match e {
        SubmitError::QueueFull(n) => ApiError::QueueFull(n),
        SubmitError::Store(s) => ApiError::Store(s),
    })?;
    // `events_after`: open `/events?after=N` to get only this edit's events onwards.
    Ok((StatusCode::ACCEPTED, Json(Queued { id: id.to_owned(), edit, status: JobStatus::Queued, events_after: after })))
}

async fn blocking<T: Send + 'static>(f: impl FnOnce() -> Result<T, ApiError> + Send + 'static) -> Result<T, ApiError> {
    tokio::task::spawn_blocking(f).await.map_err(|e| ApiError::Internal(e.to_string()))?
}

/// `POST /api/scenes/{id}/objects/{object}/stages/{stage}`.
pub async fn rerun_stage(
    State(state): State<AppState>,
    Path((id, object, stage)): Path<(String, String, String)>,
) -> Result<(StatusCode, Json<Queued>), ApiError> {
    let stage = Stage::parse(&stage).ok_or_else(|| ApiError::UnknownStage(short(&stage)))?;
    let doc = document(&state, &id)?;
    let request = match stage {
        Stage::Layout => EditJob::Layout { object: object.clone() },
        Stage::Meshes => EditJob::Meshes { object: object.clone() },
        Stage::Instances => EditJob::Instances { object: object.clone() },
        other => {
            return Err(ApiError::Unprocessable {
                code: "stage_per_scene",
                message: format!("stage `{}` runs once per scene, not per object", other.name()),
            });
        }
    };
    foreground_instance(&doc, &id, &object)?;
    if stage == Stage::Layout && !doc.scene.assets.iter().any(|a| a.id == object) {
        return Err(ApiError::Unprocessable {
            code: "no_mesh",
            message: format!("`{}` has no mesh to place: re-run its `meshes` stage first", short(&object)),
        });
    }
    submit(&state, &id, &request, None)
}

fn check_similarity(s: &Similarity) -> Result<Similarity, ApiError> {
    let bad = |m: &str| ApiError::BadRequest { code: "bad_pose", message: format!("camera_from_object: {m}") };
    let q = s.rotation;
    let finite =
        [q.x, q.y, q.z, q.w, s.translation.x, s.translation.y, s.translation.z, s.scale].iter().all(|v| v.is_finite());
    if !finite {
        return Err(bad("every number must be finite"));
    }
    if !(s.scale > 1e-6 && s.scale < 1e6) {
        return Err(bad("scale must be in (1e-6, 1e6)"));
    }
    let norm = q.length();
    if !(0.5..=2.0).contains(&norm) {
        return Err(bad("rotation must be a unit quaternion [x, y, z, w]"));
    }
    if s.translation.length() > 1e5 {
        return Err(bad("translation is further than 100 km"));
    }
    Ok(Similarity { rotation: q.normalize(), ..*s })
}

/// `PATCH /api/scenes/{id}/objects/{object}`: pose and/or name.
pub async fn patch_object(
    State(state): State<AppState>,
    Path((id, object)): Path<(String, String)>,
    body: Bytes,
) -> Result<Json<DocumentResponse>, ApiError> {
    let patch: ObjectPatch = parse_json(&body)?;
    if patch.camera_from_object.is_none() && patch.name.is_none() {
        return Err(ApiError::BadRequest {
            code: "bad_json",
            message: "give `camera_from_object` and/or `name`".to_owned(),
        });
    }
    let pose = patch.camera_from_object.as_ref().map(check_similarity).transpose()?;
    if let Some(n) = &patch.name {
        if n.trim().is_empty() || n.chars().count() > 128 || n.chars().any(char::is_control) {
            return Err(ApiError::BadRequest {
                code: "bad_name",
                message: "name must be 1..=128 printable characters".to_owned(),
            });
        }
    }
    document(&state, &id)?;
    let jobs = state.jobs.clone();
    let scene = id.clone();
    let doc = blocking(move || {
        Ok(jobs.modify_scene(&id, None, |doc, _| {
            let asset =
                doc.scene.assets.iter_mut().find(|a| a.id == object).ok_or_else(|| unknown_object(&id, &object))?;
            if let Some(p) = pose {
                asset.camera_from_object = p;
            }
            if let Some(n) = patch.name {
                asset.name = n;
            }
            Ok::<_, ApiError>(None)
        })?)
    })
    .await?;
    Ok(Json(DocumentResponse { id: scene, document: doc }))
}

impl From<ObjectError> for ApiError {
    fn from(e: ObjectError) -> Self {
        match e {
            ObjectError::Unknown { scene, object } => ApiError::UnknownObject { scene, object: short(&object) },
            e @ ObjectError::NotDeleted { .. } => ApiError::NotFound { code: "not_deleted", message: e.to_string() },
            e @ ObjectError::Exists { .. } => ApiError::Conflict(e.to_string()),
        }
    }
}

/// `DELETE /api/scenes/{id}/objects/{object}`: the object leaves the scene; what was removed is
/// kept for [`restore_object`].
pub async fn delete_object(
    State(state): State<AppState>,
    Path((id, object)): Path<(String, String)>,
) -> Result<Json<DocumentResponse>, ApiError> {
    document(&state, &id)?;
    let jobs = state.jobs.clone();
    let scene = id.clone();
    let doc = blocking(move || Ok(jobs.delete_object(&scene, &object)?)).await?;
    Ok(Json(DocumentResponse { id, document: doc }))
}

/// `POST /api/scenes/{id}/objects/{object}/restore`: a deleted object comes back as it was
/// (the browser's undo of a delete).
pub async fn restore_object(
    State(state): State<AppState>,
    Path((id, object)): Path<(String, String)>,
) -> Result<Json<DocumentResponse>, ApiError> {
    document(&state, &id)?;
    if object.is_empty() || object.len() > 128 {
        return Err(ApiError::NotFound {
            code: "not_deleted",
            message: format!("`{}` is not a deleted object of scene `{}`", short(&object), short(&id)),
        });
    }
    let jobs = state.jobs.clone();
    let scene = id.clone();
    let doc = blocking(move || Ok(jobs.restore_object(&scene, &object)?)).await?;
    Ok(Json(DocumentResponse { id, document: doc }))
}

/// `POST /api/scenes/{id}/instances`: add (box), split (clicks), merge.
pub async fn instances(
    State(state): State<AppState>,
    Path(id): Path<String>,
    body: Bytes,
) -> Result<(StatusCode, Json<Queued>), ApiError> {
    let op: InstanceOp = parse_json(&body)?;
    let doc = document(&state, &id)?;
    let (w, h) = (doc.width, doc.height);
    let request = match op {
        InstanceOp::Add { bbox } => {
            let [x0, y0, x1, y1] = bbox;
            let ok = bbox.iter().all(|v| v.is_finite())
                && x0 >= 0.0
                && y0 >= 0.0
                && x1 <= f64::from(w)
                && y1 <= f64::from(h)
                && x1 - x0 >= 2.0
                && y1 - y0 >= 2.0;
            if !ok {
                return Err(ApiError::BadRequest { code: "bad_box", message: format!("box {bbox:?} must be [x0, y0, x1, y1] with 0 <= x0 < x1 <= {w}, 0 <= y0 < y1 <= {h}, at least 2 pixels each way") });
            }
            EditJob::AddInstance {
                bbox: [x0.floor() as u32, y0.floor() as u32, (x1.ceil() as u32).min(w), (y1.ceil() as u32).min(h)],
            }
        }
        InstanceOp::Split { object, points } => {
            if points.len() < 2 || points.len() > MAX_SPLIT_POINTS {
                return Err(ApiError::BadRequest {
                    code: "bad_points",
                    message: format!(
                        "a split needs 2..={MAX_SPLIT_POINTS} points (one per piece), got {}",
                        points.len()
                    ),
                });
            }
            foreground_instance(&doc, &id, &object)?;
            if points.iter().any(|p| !p.iter().all(|v| v.is_finite())) {
                return Err(ApiError::BadRequest {
                    code: "bad_points",
                    message: "points must be finite [x, y] pixels".to_owned(),
                });
            }
            // Every click must fall inside the instance's mask.
            let (jobs, scene, obj, pts) = (state.jobs.clone(), id.clone(), object.clone(), points.clone());
            blocking(move || {
                let st: SceneState = jobs.scene_state(&scene)?;
                let inst = st.instance_of(&obj).ok_or_else(|| unknown_object(&scene, &obj))?;
                for p in &pts {
                    let (x, y) = (p[0].round() as i64, p[1].round() as i64);
                    if !inst.mask.get_or_false(x, y) {
                        return Err(ApiError::BadRequest {
                            code: "bad_points",
                            message: format!("point ({}, {}) is not inside `{}`", p[0], p[1], short(&obj)),
                        });
                    }
                }
                Ok(())
            })
            .await?;
            EditJob::SplitInstance { object, points: points.iter().map(|p| [p[0] as f32, p[1] as f32]).collect() }
        }
        InstanceOp::Merge { objects } => {
            if objects.len() < 2 {
                return Err(ApiError::BadRequest {
                    code: "too_few_objects",
                    message: format!("a merge needs at least 2 objects, got {}", objects.len()),
                });
            }
            for (k, o) in objects.iter().enumerate() {
                if objects[..k].contains(o) {
                    return Err(ApiError::BadRequest {
                        code: "bad_json",
                        message: format!("`{}` is listed twice", short(o)),
                    });
                }
                foreground_instance(&doc, &id, o)?;
            }
            EditJob::MergeInstances { objects }
        }
    };
    submit(&state, &id, &request, None)
}

/// A foreground asset of the scene (404 when unknown, 422 for a plane): settling moves objects.
fn foreground_asset(doc: &SceneDocument, id: &str, object: &str) -> Result<(), ApiError> {
    match doc.scene.assets.iter().find(|a| a.id == object) {
        Some(a) if a.kind == zeroscene_core::scene::AssetKind::Foreground => Ok(()),
        Some(_) => Err(ApiError::Unprocessable {
            code: "not_foreground",
            message: format!("`{}` is a background plane: it does not move", short(object)),
        }),
        None => Err(unknown_object(id, object)),
    }
}

/// `POST /api/scenes/{id}/settle`: the physics-aware correction of the scene as it is now
/// (edit job of kind `settle`, [`crate::jobs::settle`]).
pub async fn settle(
    State(state): State<AppState>,
    Path(id): Path<String>,
    body: Bytes,
) -> Result<(StatusCode, Json<Queued>), ApiError> {
    let request: SettleRequest = parse_json(&body)?;
    let doc = document(&state, &id)?;
    if let Some(objects) = &request.objects {
        if objects.is_empty() {
            return Err(ApiError::BadRequest {
                code: "bad_json",
                message: "`objects`: give at least one object, or null for all".to_owned(),
            });
        }
        for (k, o) in objects.iter().enumerate() {
            if objects[..k].contains(o) {
                return Err(ApiError::BadRequest {
                    code: "bad_json",
                    message: format!("`{}` is listed twice", short(o)),
                });
            }
            foreground_asset(&doc, &id, o)?;
        }
    }
    for (object, support) in &request.supports {
        foreground_asset(&doc, &id, object)?;
        if let Some(s) = support {
            if s == object || !doc.scene.assets.iter().any(|a| &a.id == s) {
                return Err(ApiError::Unprocessable {
                    code: "bad_support",
                    message: format!(
                        "`{}` cannot rest on `{}`: give another asset of the scene (a plane or an object), or null",
                        short(object),
                        short(s)
                    ),
                });
            }
        }
    }
    let job = EditJob::Settle { objects: request.objects, supports: request.supports.into_iter().collect() };
    submit(&state, &id, &job, None)
}

/// `PUT /api/scenes/{id}/objects/{object}/mesh`: multipart field `mesh` (GLB, glTF with
/// embedded buffers, OBJ, PLY; sniffed; at most the upload limit).
pub async fn upload_mesh(
    State(state): State<AppState>,
    Path((id, object)): Path<(String, String)>,
    multipart: Result<Multipart, axum::extract::multipart::MultipartRejection>,
) -> Result<(StatusCode, Json<Queued>), ApiError> {
    let mut multipart = multipart.map_err(|e| ApiError::Multipart(e.body_text()))?;
    let limit = state.jobs.limits().max_upload_bytes;
    let mut mesh = None;
    while let Some(mut field) = multipart.next_field().await.map_err(multipart_error)? {
        let name = field.name().unwrap_or_default().to_owned();
        match name.as_str() {
            "mesh" => mesh = Some(read_field(&mut field, limit).await?),
            other => return Err(ApiError::UnknownField(short(other))),
        }
    }
    let bytes = mesh.ok_or(ApiError::MissingField("mesh"))?;
    let doc = document(&state, &id)?;
    foreground_instance(&doc, &id, &object)?;
    match zeroscene_core::formats::sniff(&bytes, "mesh") {
        Ok(FormatKind::Glb | FormatKind::Gltf | FormatKind::Obj | FormatKind::Ply) => {}
        Ok(FormatKind::Xyz) => {
            return Err(InputError::UnsupportedType("an XYZ point cloud is not a mesh".to_owned()).into())
        }
        Err(_) => return Err(InputError::UnsupportedType("not a GLB, glTF, OBJ or PLY mesh".to_owned()).into()),
    }
    // Parse now so that a broken file is refused at once.
    let bytes = blocking(move || {
        let asset = zeroscene_core::formats::load_asset(&bytes, "upload", &zeroscene_core::formats::no_external_files)
            .map_err(|e| ApiError::Unprocessable {
                code: "bad_mesh",
                message: format!("the mesh cannot be read: {e}"),
            })?;
        if asset.merged_mesh().is_none_or(|m| m.indices.is_empty()) {
            return Err(ApiError::Unprocessable {
                code: "bad_mesh",
                message: "the file has no triangle mesh".to_owned(),
            });
        }
        Ok(bytes)
    })
    .await?;
    submit(&state, &id, &EditJob::MeshUpload { object, file_name: "upload".to_owned() }, Some(&bytes))
}

/// The view index of a texture route's multipart part `view-N` / `view-NN` (`None`: not a view part).
fn texture_view_part(name: &str) -> Option<Result<usize, ApiError>> {
    let digits = name.strip_prefix("view-")?;
    let bad = || ApiError::Unprocessable {
        code: "bad_view_index",
        message: format!("part `{}`: expected `view-N` with N a view index (0 = front)", short(name)),
    };
    Some(if digits.is_empty() || digits.len() > 3 || !digits.bytes().all(|b| b.is_ascii_digit()) {
        Err(bad())
    } else {
        digits.parse().map_err(|_| bad())
    })
}

/// The multipart form of the texture route: `params` (the JSON body's object) and `view-NN`
/// image parts, each at most the upload limit.
async fn texture_multipart(
    state: &AppState,
    request: axum::extract::Request,
) -> Result<(TextureEditParams, Vec<(usize, Vec<u8>)>), ApiError> {
    let mut multipart = <Multipart as axum::extract::FromRequest<AppState>>::from_request(request, state)
        .await
        .map_err(|e| ApiError::Multipart(e.body_text()))?;
    let limit = state.jobs.limits().max_upload_bytes;
    let mut params = None;
    let mut images: Vec<(usize, Vec<u8>)> = Vec::new();
    while let Some(mut field) = multipart.next_field().await.map_err(multipart_error)? {
        let name = field.name().unwrap_or_default().to_owned();
        if name == "params" {
            params = Some(TextureEditParams::from(parse_json::<zeroscene_api::TextureParams>(&Bytes::from(
                read_field(&mut field, 64 * 1024).await?,
            ))?));
        } else if let Some(index) = texture_view_part(&name) {
            let index = index?;
            if images.iter().any(|(k, _)| *k == index) {
                return Err(ApiError::Unprocessable {
                    code: "bad_view_index",
                    message: format!("two images for view {index}"),
                });
            }
            images.push((index, read_field(&mut field, limit).await?));
        } else {
            return Err(ApiError::UnknownField(short(&name)));
        }
    }
    Ok((params.ok_or(ApiError::MissingField("params"))?, images))
}

/// Decodes a user's view picture like a photo upload (PNG or JPEG, sniffed; the upload's size
/// and pixel limits: 415 / 413 / 422) and fits it to the `resolution`² view (centre-crop, resize);
/// returns its PNG for the edit's folder.
fn texture_view_image(
    index: usize,
    bytes: &[u8],
    limits: &crate::input::InputLimits,
    resolution: u32,
) -> Result<Vec<u8>, ApiError> {
    let rgb = crate::input::decode_photo(bytes, limits).map_err(|e| match e {
        InputError::UnsupportedType(what) => InputError::UnsupportedType(format!("view {index}: {what}")),
        InputError::Corrupt(what) => InputError::Corrupt(format!("view {index}: {what}")),
        other => other,
    })?;
    let image = zeroscene_core::geom::mesh::Rgba8Image {
        width: rgb.width(),
        height: rgb.height(),
        pixels: rgb.pixels().map(|p| [p[0], p[1], p[2], 255]).collect(),
    };
    let fitted = zeroscene_core::texturing::fit_view_image(&image, resolution, resolution);
    let raw: Vec<u8> = fitted.pixels.iter().flatten().copied().collect();
    let img = image::RgbaImage::from_raw(fitted.width, fitted.height, raw)
        .ok_or_else(|| ApiError::Internal("fitted view image size".to_owned()))?;
    crate::input::to_png(&image::DynamicImage::ImageRgba8(img))
        .map_err(|e| ApiError::Internal(format!("encoding the view image: {e}")))
}

/// `POST /api/scenes/{id}/objects/{object}/texture`: a JSON body ([`zeroscene_api::TextureParams`]), or
/// `multipart/form-data` with that JSON as part `params` and the user's pictures of views as
/// parts `view-N` (see backend/README.md).
pub async fn texture(
    State(state): State<AppState>,
    Path((id, object)): Path<(String, String)>,
    request: axum::extract::Request,
) -> Result<(StatusCode, Json<Queued>), ApiError> {
    let multipart = request
        .headers()
        .get(header::CONTENT_TYPE)
        .and_then(|v| v.to_str().ok())
        .is_some_and(|c| c.trim_start().to_ascii_lowercase().starts_with("multipart/form-data"));
    let (params, images) = if multipart {
        texture_multipart(&state, request).await?
    } else {
        let body =
            <Bytes as axum::extract::FromRequest<AppState>>::from_request(request, &state).await.map_err(|e| {
                if e.status() == StatusCode::PAYLOAD_TOO_LARGE {
                    ApiError::BodyTooLarge(e.body_text())
                } else {
                    ApiError::BadRequest { code: "bad_body", message: e.body_text() }
                }
            })?;
        (TextureEditParams::from(parse_json::<zeroscene_api::TextureParams>(&body)?), Vec::new())
    };
    let bad_params = |e: crate::pipeline::texture_edit::TextureEditParamsError| ApiError::Unprocessable {
        code: "bad_texture_params",
        message: e.to_string(),
    };
    let indices: Vec<usize> = images.iter().map(|(k, _)| *k).collect();
    if let Err(e) = params.validate_with_views(&indices) {
        use crate::pipeline::texture_edit::TextureEditParamsError as E;
        return Err(match e {
            E::ViewIndex { .. } | E::DuplicateView { .. } => {
                ApiError::Unprocessable { code: "bad_view_index", message: e.to_string() }
            }
            e => bad_params(e),
        });
    }
    let doc = document(&state, &id)?;
    if !doc.scene.assets.iter().any(|a| a.id == object) {
        return Err(unknown_object(&id, &object));
    }
    let resolution = params.config().views.resolution;
    let limits = *state.jobs.limits();
    let files = blocking(move || {
        images
            .iter()
            .map(|(k, bytes)| {
                texture_view_image(*k, bytes, &limits, resolution)
                    .map(|png| (crate::pipeline::texture_edit::input_view_file_name(*k), png))
            })
            .collect::<Result<Vec<_>, _>>()
    })
    .await?;
    let request = EditJob::Texture {
        object,
        prompt: params.prompt,
        seed: params.seed,
        views: params.views,
        texture_size: params.texture_size,
        view_images: indices,
    };
    let files: Vec<(&str, &[u8])> = files.iter().map(|(n, b)| (n.as_str(), b.as_slice())).collect();
    submit_files(&state, &id, &request, &files)
}

fn edit_of(state: &AppState, id: &str, edit: &str) -> Result<EditRow, ApiError> {
    job_or_404(state, id)?;
    state
        .jobs
        .store()
        .get_edit(edit)?
        .filter(|r| r.scene_id == id)
        .ok_or_else(|| ApiError::UnknownEdit { scene: id.to_owned(), edit: short(edit) })
}

/// `GET /api/scenes/{id}/edits/{edit}`.
pub async fn get_edit(
    State(state): State<AppState>,
    Path((id, edit)): Path<(String, String)>,
) -> Result<Json<zeroscene_api::EditRecord>, ApiError> {
    Ok(Json(edit_of(&state, &id, &edit)?.to_api()?))
}

/// `POST /api/scenes/{id}/edits/{edit}/cancel` and `DELETE /api/scenes/{id}/edits/{edit}`.
pub async fn cancel_edit(
    State(state): State<AppState>,
    Path((id, edit)): Path<(String, String)>,
) -> Result<Json<Cancelled>, ApiError> {
    edit_of(&state, &id, &edit)?;
    let jobs = state.jobs.clone();
    let e = edit.clone();
    let cancelled = blocking(move || Ok(jobs.cancel_edit(&e)?)).await?;
    let row = edit_of(&state, &id, &edit)?;
    Ok(Json(Cancelled { id, edit: Some(edit), status: row.status, cancelled }))
}

/// `GET /api/scenes/{id}/edits/{edit}/files/{name}`: only names that pass the pattern AND are
/// listed in the edit's result or events.
pub async fn edit_file(
    State(state): State<AppState>,
    Path((id, edit, name)): Path<(String, String, String)>,
) -> Result<Response, ApiError> {
    let row = edit_of(&state, &id, &edit)?;
    let not_found = || ApiError::UnknownAsset(short(&name));
    if !is_valid_edit_file_name(&name) {
        return Err(not_found());
    }
    let result = row.to_api()?.result;
    let listed = result.as_ref().is_some_and(|r| r.files().contains(&name.as_str()))
        || state.jobs.store().events_after(&id, 0)?.iter().any(|e| matches!(e.event(), Some(JobEvent::Edit(ev)) if ev.edit == edit && ev.file.as_deref() == Some(name.as_str())));
    if !listed {
        return Err(not_found());
    }
    let jobs = state.jobs.clone();
    let (scene, e, n) = (id.clone(), edit.clone(), name.clone());
    let bytes =
        blocking(move || jobs.read_edit_file(&scene, &e, &n).map_err(|_| ApiError::UnknownAsset(short(&n)))).await?;
    let content_type = match name.rsplit_once('.').map(|x| x.1) {
        Some("png") => "image/png",
        Some("glb") => "model/gltf-binary",
        _ => "application/json",
    };
    Ok(([(header::CONTENT_TYPE, content_type)], Body::from(bytes)).into_response())
}

fn texture_edit_state(row: &EditRow) -> Result<TextureResult, ApiError> {
    if row.edit_kind() != Some(EditKind::Texture) {
        return Err(ApiError::Conflict(format!("edit `{}` is a `{}` edit, not a texture proposal", row.id, row.kind)));
    }
    match (row.status, row.to_api()?.result) {
        (JobStatus::Done, Some(zeroscene_api::EditResult::Texture(t))) => Ok(*t),
        (JobStatus::Done, _) => Err(ApiError::Internal("the proposal's result is not a texture proposal".to_owned())),
        (s, _) => Err(ApiError::Conflict(format!("edit `{}` is {}, not a finished proposal", row.id, s.as_str()))),
    }
}

fn with_status(mut result: TextureResult, status: ProposalStatus) -> Result<Option<Value>, ApiError> {
    result.status = status;
    serde_json::to_value(result).map(Some).map_err(|e| ApiError::Internal(e.to_string()))
}

/// The asset of `object` in `doc`, for a proposal's decision.
fn proposal_asset<'a>(
    doc: &'a mut SceneDocument,
    object: &str,
) -> Result<&'a mut zeroscene_core::scene::Asset, ApiError> {
    doc.scene
        .assets
        .iter_mut()
        .find(|a| a.id == object)
        .ok_or_else(|| ApiError::Conflict(format!("`{object}` is no longer in the scene")))
}

/// A stored mesh of an edit (the proposal or the mesh it replaced).
fn stored_mesh(jobs: &crate::jobs::Jobs, scene: &str, edit: &str, name: &str) -> Result<Mesh, ApiError> {
    serde_json::from_slice(&jobs.read_edit_file(scene, edit, name)?)
        .map_err(|e| ApiError::Internal(format!("stored mesh {name}: {e}")))
}

/// A decision on texture proposal `edit`, under the scene's lock: `decide` changes the document
/// and returns the proposal's new status, which is stored with the document.
async fn decide_proposal(
    state: AppState,
    id: String,
    edit: String,
    decide: impl FnOnce(&crate::jobs::Jobs, &str, &str, &mut SceneDocument, &TextureResult) -> Result<ProposalStatus, ApiError>
        + Send
        + 'static,
) -> Result<Json<DocumentResponse>, ApiError> {
    edit_of(&state, &id, &edit)?;
    let jobs = state.jobs.clone();
    let scene = id.clone();
    let doc = blocking(move || {
        Ok(jobs.modify_scene(&scene, Some(&edit), |doc, _| {
            let row = jobs
                .store()
                .get_edit(&edit)?
                .ok_or_else(|| ApiError::UnknownEdit { scene: scene.clone(), edit: edit.clone() })?;
            let result = texture_edit_state(&row)?;
            let status = decide(&jobs, &scene, &edit, doc, &result)?;
            with_status(result, status)
        })?)
    })
    .await?;
    Ok(Json(DocumentResponse { id, document: doc }))
}

/// `POST /api/scenes/{id}/edits/{edit}/accept`: the object's mesh becomes the proposed one.
pub async fn accept(
    State(state): State<AppState>,
    Path((id, edit)): Path<(String, String)>,
) -> Result<Json<DocumentResponse>, ApiError> {
    decide_proposal(state, id, edit, |jobs, scene, edit, doc, result| {
        if result.status != ProposalStatus::Proposed {
            return Err(ApiError::Conflict(format!("the proposal is {}, not proposed", result.status.as_str())));
        }
        let asset = proposal_asset(doc, &result.object)?;
        let proposed = stored_mesh(jobs, scene, edit, PROPOSED_MESH_FILE)?;
        let previous = serde_json::to_vec(&asset.mesh).map_err(|e| ApiError::Internal(e.to_string()))?;
        jobs.write_edit_file(scene, edit, PREVIOUS_MESH_FILE, &previous)?;
        asset.mesh = proposed;
        Ok(ProposalStatus::Accepted)
    })
    .await
}

/// `POST /api/scenes/{id}/edits/{edit}/revert`: an accepted proposal's previous mesh comes
/// back; a proposal not yet accepted is discarded; a finished settle edit's objects get their
/// poses and meshes from before it, and the physics section too.
pub async fn revert(
    State(state): State<AppState>,
    Path((id, edit)): Path<(String, String)>,
) -> Result<Json<DocumentResponse>, ApiError> {
    if edit_of(&state, &id, &edit)?.edit_kind() == Some(EditKind::Settle) {
        return revert_settle(state, id, edit).await;
    }
    decide_proposal(state, id, edit, |jobs, scene, edit, doc, result| match result.status {
        ProposalStatus::Accepted => {
            let previous = stored_mesh(jobs, scene, edit, PREVIOUS_MESH_FILE)?;
            proposal_asset(doc, &result.object)?.mesh = previous;
            Ok(ProposalStatus::Reverted)
        }
        ProposalStatus::Proposed => Ok(ProposalStatus::Discarded),
        other => Err(ApiError::Conflict(format!("the proposal is {}: nothing to revert", other.as_str()))),
    })
    .await
}

/// The revert of a settle edit, under the scene's lock (once: a second revert is a 409).
async fn revert_settle(state: AppState, id: String, edit: String) -> Result<Json<DocumentResponse>, ApiError> {
    use crate::jobs::settle::{revert_settle, SettlePrevious, SETTLE_PREVIOUS_FILE};
    let jobs = state.jobs.clone();
    let scene = id.clone();
    let doc = blocking(move || {
        Ok(jobs.modify_scene(&scene, Some(&edit), |doc, _| {
            let row = jobs
                .store()
                .get_edit(&edit)?
                .ok_or_else(|| ApiError::UnknownEdit { scene: scene.clone(), edit: edit.clone() })?;
            let mut result = match (row.status, row.to_api()?.result) {
                (JobStatus::Done, Some(zeroscene_api::EditResult::Settle(r))) => *r,
                (s, _) => {
                    return Err(ApiError::Conflict(format!(
                        "edit `{}` is {}, not a finished settle edit",
                        row.id,
                        s.as_str()
                    )))
                }
            };
            if result.reverted {
                return Err(ApiError::Conflict(format!("settle edit `{}` was reverted already", row.id)));
            }
            let previous: SettlePrevious =
                serde_json::from_slice(&jobs.read_edit_file(&scene, &edit, SETTLE_PREVIOUS_FILE)?)
                    .map_err(|e| ApiError::Internal(format!("stored {SETTLE_PREVIOUS_FILE}: {e}")))?;
            revert_settle(doc, &previous);
            result.reverted = true;
            serde_json::to_value(zeroscene_api::EditResult::Settle(Box::new(result)))
                .map(Some)
                .map_err(|e| ApiError::Internal(e.to_string()))
        })?)
    })
    .await?;
    Ok(Json(DocumentResponse { id, document: doc }))
}
