//! The error body of every failed API call.

use schemars::JsonSchema;
use serde::{Deserialize, Serialize};

/// Stable machine codes the server uses in [`ErrorBody::code`] (the client adds its own
/// `network`, `client` and `http_<status>` for failures that have no server body).
pub const SERVER_ERROR_CODES: &[&str] = &[
    "too_large",
    "too_many_pixels",
    "unsupported_type",
    "corrupt_image",
    "bad_intrinsics",
    "bad_depth_scale",
    "depth_mismatch",
    "bad_depth",
    "bad_multipart",
    "missing_field",
    "unknown_field",
    "unknown_scene",
    "unknown_object",
    "unknown_asset",
    "unknown_stage",
    "unknown_edit",
    "not_ready",
    "not_implemented",
    "unauthorized",
    "queue_full",
    "model_unavailable",
    "remote_model_failed",
    "model_failed",
    "storage",
    "internal",
    "bad_json",
    "bad_pose",
    "bad_name",
    "bad_box",
    "bad_points",
    "too_few_objects",
    "bad_mesh",
    "bad_texture_params",
    "bad_view_index",
    "bad_body",
    "stage_per_scene",
    "not_foreground",
    "no_mesh",
    "conflict",
    "not_deleted",
    "bad_support",
    "bad_format",
];

/// `{"error": message, "code": stable_code}`: the body of every 4xx and 5xx answer.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize, JsonSchema)]
#[schemars(rename = "Error")]
pub struct ErrorBody {
    /// A human-readable message.
    pub error: String,
    /// A stable machine code (see [`SERVER_ERROR_CODES`]).
    #[schemars(schema_with = "crate::schema::error_code")]
    pub code: String,
}
