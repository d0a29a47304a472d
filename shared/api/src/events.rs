//! The server-sent events of `GET /api/scenes/{id}/events`. Each SSE event's name is its
//! `type` field and its data the JSON of a [`JobEvent`]; its SSE id is the event's sequence
//! number (resume with `Last-Event-ID` or `?after=N`).

use schemars::JsonSchema;
use serde::{Deserialize, Serialize};

use crate::edits::EditKind;
use crate::pipeline::{Progress, Stage};
use crate::status::JobStatus;

/// One event of a scene's stream.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(tag = "type", rename_all = "snake_case")]
pub enum JobEvent {
    /// The job's status changed.
    Status(StatusEvent),
    /// Progress of the scene job.
    Progress(Progress),
    /// The server restarted during the job; it runs again from its last completed stage.
    Resumed(ResumedEvent),
    /// Progress or a change of status of an edit job.
    Edit(EditEvent),
}

impl JobEvent {
    /// The SSE event name (the `type` field).
    pub fn kind(&self) -> &'static str {
        match self {
            JobEvent::Status(_) => "status",
            JobEvent::Progress(_) => "progress",
            JobEvent::Resumed(_) => "resumed",
            JobEvent::Edit(_) => "edit",
        }
    }
}

/// Whether the scene has edits running, in a status event of a finished scene.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, JsonSchema)]
#[serde(rename_all = "snake_case")]
pub enum EditsActivity {
    Active,
    Idle,
}

/// Event `status`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema, Default)]
pub struct StatusEvent {
    pub status: Option<JobStatus>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub error: Option<String>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub code: Option<String>,
    /// The attempt that starts running (1 = first).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub attempt: Option<i64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub edits: Option<EditsActivity>,
}

impl StatusEvent {
    pub fn new(status: JobStatus) -> Self {
        Self { status: Some(status), ..Default::default() }
    }
    pub fn failed(error: impl Into<String>, code: impl Into<String>) -> Self {
        Self {
            status: Some(JobStatus::Failed),
            error: Some(error.into()),
            code: Some(code.into()),
            ..Default::default()
        }
    }
    /// Whether the job ended with this event.
    pub fn is_terminal(&self) -> bool {
        self.status.is_some_and(JobStatus::is_terminal)
    }
}

/// Event `resumed`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct ResumedEvent {
    pub message: String,
    /// The first stage that runs again (the ones before it were restored from the store).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub from_stage: Option<Stage>,
}

/// Event `edit` (all fields always present).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct EditEvent {
    pub edit: String,
    pub kind: EditKind,
    pub status: JobStatus,
    /// The edit's stage (`instances`, `meshes`, `layout`, `texture`, `views`, `export`, ...).
    pub stage: String,
    pub fraction: f32,
    pub message: String,
    pub implementation: Option<String>,
    /// A file of the edit just stored (fetch it at `.../edits/{edit}/files/{file}`).
    pub file: Option<String>,
}
