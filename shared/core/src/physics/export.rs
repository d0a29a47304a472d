//! What a simulator needs of a settled scene: per object its collider, mass properties and
//! provenance, the static supports and gravity; the GLB physics extensions and the URDF / MJCF
//! writers read this.

use super::hull::{ConvexHull, MassProperties};
use super::relations::{Provenance, SupportPlane};
use super::settle::SettleReport;
use crate::scene::Scene;
use glam::Vec3;
use serde::{Deserialize, Serialize};

/// Density used when a label has no entry in [`density_for_label`] (kg/m^3): a filled
/// household object (between wood, ~600, and plastics, ~1,000).
pub const DEFAULT_DENSITY_KG_M3: f32 = 700.0;

/// Density for an object label (kg/m^3): a few common tabletop classes by name, else
/// [`DEFAULT_DENSITY_KG_M3`]. Colliders of generated objects are filled (solid), so these are
/// densities of the filled shape, lower than the material's for hollow things (cups, cans).
pub fn density_for_label(label: &str) -> f32 {
    let l = label.to_ascii_lowercase();
    let table: [(&str, f32); 12] = [
        ("can", 350.0),
        ("bottle", 400.0),
        ("cup", 300.0),
        ("mug", 350.0),
        ("bowl", 300.0),
        ("box", 250.0),
        ("book", 700.0),
        ("brick", 150.0),
        ("banana", 950.0),
        ("apple", 800.0),
        ("vase", 500.0),
        ("drill", 900.0),
    ];
    table.iter().find(|(k, _)| l.contains(k)).map(|(_, d)| *d).unwrap_or(DEFAULT_DENSITY_KG_M3)
}

/// One dynamic body.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct BodyPhysics {
    /// Scene asset id.
    pub id: String,
    pub name: String,
    pub provenance: Provenance,
    /// Collider in the asset's own frame (apply the asset's pose, scale included).
    pub collider: ConvexHull,
    pub density_kg_m3: f32,
    /// Of the collider posed in the scene (metres, kg), centre and inertia in the scene frame.
    pub mass: MassProperties,
    pub rests_on: Option<String>,
}

/// The physics of a scene.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ScenePhysics {
    /// Unit gravity in the scene frame (OpenCV input camera frame).
    pub down: Vec3,
    pub gravity_source: String,
    pub bodies: Vec<BodyPhysics>,
    /// Static planes (floor, table, walls), scene frame.
    pub supports: Vec<SupportPlane>,
}

impl ScenePhysics {
    /// From a settle (or measure) report on `scene`; `label_of(asset id)` names an object's
    /// class for its density (e.g. the instance's label), `None` for the default.
    pub fn from_report(scene: &Scene, report: &SettleReport, label_of: &dyn Fn(&str) -> Option<String>) -> Self {
        let mut bodies = Vec::new();
        for (b, collider) in report.bodies.iter().zip(&report.colliders) {
            let (Some(collider), Some(asset)) = (collider, scene.assets.iter().find(|a| a.id == b.id)) else {
                continue;
            };
            let density = label_of(&b.id).map(|l| density_for_label(&l)).unwrap_or(DEFAULT_DENSITY_KG_M3);
            let posed = collider.transformed(|p| asset.camera_from_object.transform_point(p));
            let mass = super::hull::mass_properties(&posed.vertices, &posed.mesh_indices(), density);
            bodies.push(BodyPhysics {
                id: b.id.clone(),
                name: b.name.clone(),
                provenance: b.provenance,
                collider: collider.clone(),
                density_kg_m3: density,
                mass,
                rests_on: b.rests_on.clone(),
            });
        }
        Self {
            down: report.graph.down,
            gravity_source: report.graph.gravity_source.clone(),
            bodies,
            supports: report.supports.clone(),
        }
    }
}
