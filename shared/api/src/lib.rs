//! The HTTP contract of ZeroScene: every JSON body the backend sends or accepts, and that the
//! browser app reads, as typed Rust. The backend (`axum`) serialises these types and the app
//! (`leptos`, wasm32) deserialises the same types, so no field name is spelled twice; the
//! component schemas of `/api/openapi.json` are generated from them ([`schema::components`]).
//!
//! Frames and units follow `zeroscene-core`: OpenCV camera frame (x right, y down, z forward),
//! metres. Module map:
//! - [`pipeline`]: the stages, progress, stage reports and the scene document (paper Sec. 3);
//! - [`jobs`]: job status, the answers of the scene routes, health and models;
//! - [`events`]: the server-sent events of `/api/scenes/{id}/events`;
//! - [`edits`]: edit requests, rows, results and the texture proposal (paper Sec. 3.3);
//! - [`error`]: the one error body `{error, code}`;
//! - [`schema`]: JSON Schemas of the core value types and the component list.

pub mod edits;
pub mod error;
pub mod events;
pub mod jobs;
pub mod pipeline;
pub mod schema;
pub mod status;

pub use edits::{
    EditKind, EditRecord, EditResult, InstanceOp, ObjectPatch, ObjectsResult, Queued, SettleRequest, SettleResult,
    TextureParams, TextureResult,
};
pub use error::ErrorBody;
pub use events::{EditEvent, JobEvent, StatusEvent};
pub use jobs::{Cancelled, Created, DocumentResponse, Health, JobStatus, ModelsReport, RoleReport, SceneStatus};
pub use pipeline::{AssetFile, InstanceDoc, Progress, SceneDocument, Stage, StageReport, StageStatus};
