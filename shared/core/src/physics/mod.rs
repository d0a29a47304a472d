//! Physically plausible scenes (beyond the paper, whose layout loss, Eq. 1, only fits points):
//! the relation graph (gravity, what rests on what, which pairs touch), the physics-aware
//! correction that makes objects rest on their supports without interpenetrating, and the
//! convex colliders and mass properties that the drop test and the simulator exports use.
//!
//! Files (the convex hulls and mass properties are `geom::hull`, shared with the layout and the
//! metrics): `clip.rs` cutting a closed mesh with a plane, `relations.rs` bodies, supports and the relation graph, `settle.rs` the correction
//! and the contact metrics, `export.rs` what the exports need of a settled scene, `sim.rs` the
//! MJCF and URDF writers, `visibility.rs` what the input camera sees of each object and the
//! input-view gate, `test_scenes.rs` scenes the tests share. Depends on `geom` and `scene` (the
//! document's assets).

pub mod clip;
pub mod export;
pub mod relations;
pub mod settle;
pub mod sim;
#[cfg(test)]
pub(crate) mod test_scenes;
pub mod visibility;

pub use crate::geom::hull::{mass_properties, ConvexHull, MassProperties};
pub use export::{
    density_for_label, principal_inertia, support_box, BodyPhysics, ScenePhysics, SupportBox, DEFAULT_DENSITY_KG_M3,
};
pub use relations::{
    relation_graph, support_planes, Body, Provenance, RelationConfig, RelationGraph, SupportPlane, SupportRef,
};
pub use settle::{
    combine_metrics, contact_problem, measure, settle, settle_with, BodyReport, ContactMetrics, ContactProblem,
    PairReport, SettleConfig, SettleReport,
};
pub use sim::{export_simulator, SimFile, SimFormat};
