//! The one error type of the HTTP API and the ONE place where errors become HTTP status codes.
//!
//! Every route returns `Result<_, ApiError>`; the body of an error is always
//! `{"error": "<human-readable message>", "code": "<stable machine code>"}`.
//! Bad input is a 4xx; only faults of the server itself (database, disk) are 5xx.

use axum::http::StatusCode;
use axum::response::{IntoResponse, Response};
use axum::Json;

use crate::input::InputError;
use crate::jobs::store::StoreError;
use crate::models::ModelError;

/// Errors that a request can end in.
#[derive(Debug, thiserror::Error)]
pub enum ApiError {
    #[error("{0}")]
    BadInput(#[from] InputError),
    #[error("request body too large: {0}")]
    BodyTooLarge(String),
    #[error("malformed multipart body: {0}")]
    Multipart(String),
    #[error("missing field `{0}`")]
    MissingField(&'static str),
    #[error("unknown field `{0}`")]
    UnknownField(String),
    #[error("no scene with id `{0}`")]
    UnknownScene(String),
    #[error("no object `{object}` in scene `{scene}`")]
    UnknownObject { scene: String, object: String },
    #[error("no asset `{0}`")]
    UnknownAsset(String),
    #[error("unknown stage `{0}`")]
    UnknownStage(String),
    #[error("scene not ready: {0}")]
    NotReady(String),
    #[error("not implemented: {0}")]
    NotImplemented(String),
    #[error("missing or wrong bearer token")]
    Unauthorized,
    #[error("the job queue is full ({0} jobs waiting); try again later")]
    QueueFull(usize),
    #[error("model failed: {0}")]
    Model(#[from] ModelError),
    #[error("storage error: {0}")]
    Store(#[from] StoreError),
    #[error("internal error: {0}")]
    Internal(String),
    /// A well-formed request that asks for something invalid (bad box, too few points, ...).
    #[error("{message}")]
    BadRequest { code: &'static str, message: String },
    /// A request the server understood but cannot carry out on this object (422).
    #[error("{message}")]
    Unprocessable { code: &'static str, message: String },
    /// The request conflicts with the edit's or scene's state (e.g. accepting a discarded edit).
    #[error("{0}")]
    Conflict(String),
    #[error("no edit `{edit}` in scene `{scene}`")]
    UnknownEdit { scene: String, edit: String },
    /// Something a well-formed request names is not there, with its own code (e.g. `not_deleted`).
    #[error("{message}")]
    NotFound { code: &'static str, message: String },
    #[error("edit: {0}")]
    Edit(#[from] crate::jobs::edits::EditJobError),
}

impl<E: Into<ApiError>> From<crate::jobs::ModifyError<E>> for ApiError {
    fn from(e: crate::jobs::ModifyError<E>) -> Self {
        match e {
            crate::jobs::ModifyError::Store(s) => ApiError::Store(s),
            crate::jobs::ModifyError::Edit(x) => ApiError::Edit(x),
            crate::jobs::ModifyError::Rejected(r) => r.into(),
        }
    }
}

impl ApiError {
    /// Status code and stable code string of each variant: the only mapping in the crate.
    pub fn status_and_code(&self) -> (StatusCode, &'static str) {
        match self {
            ApiError::BadInput(e) => match e {
                InputError::TooLarge { .. } => (StatusCode::PAYLOAD_TOO_LARGE, "too_large"),
                InputError::TooManyPixels { .. } => (StatusCode::PAYLOAD_TOO_LARGE, "too_many_pixels"),
                InputError::UnsupportedType(_) => (StatusCode::UNSUPPORTED_MEDIA_TYPE, "unsupported_type"),
                InputError::Corrupt(_) => (StatusCode::UNPROCESSABLE_ENTITY, "corrupt_image"),
                InputError::BadIntrinsics(_) => (StatusCode::BAD_REQUEST, "bad_intrinsics"),
                InputError::BadDepthScale(_) => (StatusCode::BAD_REQUEST, "bad_depth_scale"),
                InputError::BadKnownLength(_) => (StatusCode::BAD_REQUEST, "bad_known_length"),
                InputError::BadObjectShape(_) => (StatusCode::BAD_REQUEST, "bad_object_shape"),
                InputError::DepthMismatch { .. } => (StatusCode::UNPROCESSABLE_ENTITY, "depth_mismatch"),
                InputError::BadDepth(_) => (StatusCode::UNPROCESSABLE_ENTITY, "bad_depth"),
            },
            ApiError::BodyTooLarge(_) => (StatusCode::PAYLOAD_TOO_LARGE, "too_large"),
            ApiError::Multipart(_) => (StatusCode::BAD_REQUEST, "bad_multipart"),
            ApiError::MissingField(_) => (StatusCode::BAD_REQUEST, "missing_field"),
            ApiError::UnknownField(_) => (StatusCode::BAD_REQUEST, "unknown_field"),
            ApiError::UnknownScene(_) => (StatusCode::NOT_FOUND, "unknown_scene"),
            ApiError::UnknownObject { .. } => (StatusCode::NOT_FOUND, "unknown_object"),
            ApiError::UnknownAsset(_) => (StatusCode::NOT_FOUND, "unknown_asset"),
            ApiError::UnknownStage(_) => (StatusCode::NOT_FOUND, "unknown_stage"),
            ApiError::NotReady(_) => (StatusCode::CONFLICT, "not_ready"),
            ApiError::NotImplemented(_) => (StatusCode::NOT_IMPLEMENTED, "not_implemented"),
            ApiError::Unauthorized => (StatusCode::UNAUTHORIZED, "unauthorized"),
            ApiError::QueueFull(_) => (StatusCode::SERVICE_UNAVAILABLE, "queue_full"),
            ApiError::Model(ModelError::Unavailable { .. }) => (StatusCode::SERVICE_UNAVAILABLE, "model_unavailable"),
            ApiError::Model(ModelError::Remote { .. }) => (StatusCode::BAD_GATEWAY, "remote_model_failed"),
            ApiError::Model(_) => (StatusCode::INTERNAL_SERVER_ERROR, "model_failed"),
            ApiError::Store(_) => (StatusCode::INTERNAL_SERVER_ERROR, "storage"),
            ApiError::Internal(_) => (StatusCode::INTERNAL_SERVER_ERROR, "internal"),
            ApiError::BadRequest { code, .. } => (StatusCode::BAD_REQUEST, code),
            ApiError::Unprocessable { code, .. } => (StatusCode::UNPROCESSABLE_ENTITY, code),
            ApiError::Conflict(_) => (StatusCode::CONFLICT, "conflict"),
            ApiError::UnknownEdit { .. } => (StatusCode::NOT_FOUND, "unknown_edit"),
            ApiError::NotFound { code, .. } => (StatusCode::NOT_FOUND, code),
            ApiError::Edit(crate::jobs::edits::EditJobError::Invalid(_)) => (StatusCode::CONFLICT, "conflict"),
            ApiError::Edit(crate::jobs::edits::EditJobError::Stored(_)) => {
                (StatusCode::INTERNAL_SERVER_ERROR, "storage")
            }
            ApiError::Edit(_) => (StatusCode::INTERNAL_SERVER_ERROR, "internal"),
        }
    }
}

impl IntoResponse for ApiError {
    fn into_response(self) -> Response {
        let (status, code) = self.status_and_code();
        let mut response =
            (status, Json(zeroscene_api::ErrorBody { error: self.to_string(), code: code.to_owned() })).into_response();
        if matches!(self, ApiError::Unauthorized) {
            if let Ok(v) = axum::http::HeaderValue::from_str("Bearer") {
                response.headers_mut().insert(axum::http::header::WWW_AUTHENTICATE, v);
            }
        }
        response
    }
}
