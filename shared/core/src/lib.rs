//! # zeroscene-core
//!
//! Pure geometry and scene types for ZeroScene (paper: ZeroScene, 2026).
//!
//! Invariants (see ARCHITECTURE.md): this crate does no IO (no `std::fs`, no network), spawns no
//! threads (except through the optional `parallel` feature, native only), reads no clocks, and
//! knows nothing of wgpu. It compiles for `wasm32-unknown-unknown` and native. Its CPU
//! implementations are the reference that the GPU crate is tested against.
//!
//! Modules, one folder per layer (ARCHITECTURE.md has the map; no folder or file imports one
//! that imports it back, checked by `tests/tests/module_graph.rs`): [`geom`] (cameras, poses,
//! meshes, point clouds, nearest neighbours, Chamfer, rasterisers; depends on no other folder),
//! [`layout`] and [`texturing`] (on `geom`), [`scene`] (the document and its stages; on `geom` and
//! `layout`), [`formats`] and [`eval`] (on `geom` and `scene`).
//!
//! Frames and units: cameras follow OpenCV (x right, y down, z forward), metres. Transforms are
//! named by their spaces: `camera_from_object * p_in_object = p_in_camera`.
//!
//! ```
//! use zeroscene_core::geom::camera::PinholeCamera;
//! use glam::Vec3;
//! let cam = PinholeCamera::new(500.0, 500.0, 320.0, 240.0, 640, 480);
//! let px = cam.project(Vec3::new(0.0, 0.0, 2.0)).unwrap();
//! assert!((px.x - 320.0).abs() < 1e-6 && (px.y - 240.0).abs() < 1e-6);
//! ```

pub mod eval;
pub mod formats;
pub mod geom;
pub mod layout;
pub mod physics;
pub mod scene;
pub mod single_view;
pub mod texturing;

pub use glam;
