//! Scene jobs: their status and the answers of the scene routes, health and models.

use std::collections::BTreeMap;

use schemars::JsonSchema;
use serde::{Deserialize, Serialize};

use crate::edits::EditRecord;
use crate::pipeline::{Progress, SceneDocument};

pub use crate::status::JobStatus;

/// `201` of `POST /api/scenes`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct Created {
    pub id: String,
    pub status: JobStatus,
}

/// `GET /api/scenes/{id}`: a job's status, with its scene document when done.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct SceneStatus {
    pub id: String,
    /// While an edit of a finished scene is queued or running, the scene reads `running`.
    pub status: JobStatus,
    /// Edit jobs of the scene, oldest first.
    pub edits: Vec<EditRecord>,
    pub created_ms: i64,
    pub updated_ms: i64,
    pub attempts: i64,
    pub error: Option<String>,
    pub code: Option<String>,
    /// The last progress event.
    pub progress: Option<Progress>,
    /// The scene document once the job is done.
    pub document: Option<SceneDocument>,
}

/// The answer of a cancel (`DELETE` or `POST .../cancel` of a scene or an edit).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct Cancelled {
    pub id: String,
    /// The edit cancelled, for an edit's cancel.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub edit: Option<String>,
    pub status: JobStatus,
    /// Whether anything was still queued or running (false: it had ended already).
    pub cancelled: bool,
}

/// The answer of the synchronous edits (pose, name, delete, restore, accept, revert).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct DocumentResponse {
    pub id: String,
    pub document: SceneDocument,
}

/// What runs for one model role.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize, JsonSchema)]
pub struct RoleReport {
    /// What actually runs, e.g. `onnx:isnet`, `core:relief`, `http:hunyuan3d:sync`.
    pub implementation: String,
    /// False for embedded defaults.
    pub configured: bool,
    /// The role's own implementation string, before the pipeline's substitutions.
    pub role_implementation: String,
}

/// Model roles by name: segment, depth, inpaint, image_to_3d, text_to_image, super_resolution,
/// delight, pbr.
pub type ModelRoles = BTreeMap<String, RoleReport>;

/// `GET /api/health`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct Health {
    /// Always `ok`.
    pub status: String,
    pub version: String,
    pub models: ModelRoles,
    pub workers: usize,
    pub queued: usize,
    /// Whether the server asks for a bearer token.
    pub auth: bool,
}

/// `GET /api/models`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct ModelsReport {
    pub version: String,
    pub models: ModelRoles,
}
