//! What the route modules share: the server state, the build version, multipart reading and
//! the lookups of a scene's row and document (the router in `mod.rs` and the edit routes both
//! use these; this module uses neither).

use axum::http::StatusCode;
use zeroscene_api::SceneDocument;

use crate::error::ApiError;
use crate::input::InputError;
use crate::jobs::store::JobStatus;
use crate::jobs::Jobs;

/// The build version reported by `/api/health`.
pub const VERSION: &str = env!("CARGO_PKG_VERSION");

/// Server settings that routes need.
#[derive(Clone)]
pub struct AppState {
    pub jobs: Jobs,
    /// Bearer token required on `/api/*` (except health and the OpenAPI document), if set.
    pub token: Option<String>,
}

/// Reads one multipart field, refusing it once it exceeds `limit` bytes.
pub(crate) async fn read_field(
    field: &mut axum::extract::multipart::Field<'_>,
    limit: usize,
) -> Result<Vec<u8>, ApiError> {
    let mut out = Vec::new();
    while let Some(chunk) = field.chunk().await.map_err(multipart_error)? {
        if out.len() + chunk.len() > limit {
            return Err(InputError::TooLarge { got: out.len() + chunk.len(), limit }.into());
        }
        out.extend_from_slice(&chunk);
    }
    Ok(out)
}

pub(crate) fn multipart_error(e: axum::extract::multipart::MultipartError) -> ApiError {
    if e.status() == StatusCode::PAYLOAD_TOO_LARGE {
        ApiError::BodyTooLarge(e.body_text())
    } else {
        ApiError::Multipart(e.body_text())
    }
}

pub(crate) fn job_or_404(state: &AppState, id: &str) -> Result<crate::jobs::store::JobRow, ApiError> {
    state.jobs.store().get(id)?.ok_or_else(|| ApiError::UnknownScene(id.chars().take(64).collect()))
}

/// A stored scene document, typed.
pub(crate) fn stored_document(doc: serde_json::Value) -> Result<SceneDocument, ApiError> {
    serde_json::from_value(doc).map_err(|e| ApiError::Internal(format!("stored document: {e}")))
}

pub(crate) fn done_document(state: &AppState, id: &str) -> Result<SceneDocument, ApiError> {
    let row = job_or_404(state, id)?;
    match (row.status, row.document) {
        (JobStatus::Done, Some(doc)) => stored_document(doc),
        (status, _) => Err(ApiError::NotReady(format!("scene `{id}` is {}", status.as_str()))),
    }
}
