//! # zeroscene (backend)
//!
//! The axum server and the CLI of ZeroScene. Code map:
//! - [`api`][]: HTTP routes (thin), the OpenAPI document, static files.
//! - [`error`][]: the one error type of the API and its mapping to HTTP status codes.
//! - [`input`][]: upload validation and decoding (size, type sniffing, pixel limits, EXIF).
//! - [`jobs`][]: worker pool, SQLite persistence, restart recovery, cancellation.
//! - [`pipeline`][]: the stage orchestrator shared by the server and `zeroscene generate`.
//! - [`models`][]: model roles as traits with ONNX, HTTP and embedded implementations.
//! - [`export`][]: the scene GLB.
//! - [`cli`][]: subcommands.
//! - [`physics_sim`][]: the drop test of a scene in rapier3d (`zeroscene eval-physics`).
//! - [`compute`][]: `--device auto|cpu|gpu` and the GPU adapter policy.
//!
//! Invariant: CPU-heavy work (decoding, inference, pipeline stages) never runs on the async
//! runtime's threads: it runs on the job workers or in `spawn_blocking`.

pub mod api;
pub mod cli;
pub mod compute;
pub mod error;
pub mod export;
pub mod input;
pub mod jobs;
pub mod models;
pub mod physics_sim;
pub mod pipeline;
