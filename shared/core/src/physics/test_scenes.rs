//! Scenes the physics tests share (the glTF physics extensions, the simulator writers).

use super::{measure, Provenance, ScenePhysics, SettleConfig};
use crate::geom::mesh::Mesh;
use crate::geom::pose::Similarity;
use crate::scene::{Asset, AssetKind, Scene};
use glam::{Quat, Vec3};

/// A 0.8 x 0.6 m table top, the plane y = 0.2 of the OpenCV frame (up is -y).
pub(crate) fn table() -> Asset {
    Asset {
        id: "plane-0".into(),
        name: "background_table_0".into(),
        kind: AssetKind::Background,
        label: None,
        mesh: Mesh::cuboid(Vec3::new(0.4, 0.0, 0.3)),
        camera_from_object: Similarity::new(Quat::IDENTITY, Vec3::new(0.0, 0.2, 1.0), 1.0),
    }
}

/// The [`table`] with a box and a rotated, scaled box on it.
pub(crate) fn table_scene() -> Scene {
    let table = table();
    let cube = Asset {
        id: "object-1".into(),
        name: "cracker box".into(),
        kind: AssetKind::Foreground,
        label: Some(1),
        mesh: Mesh::cuboid(Vec3::new(0.05, 0.08, 0.03)),
        camera_from_object: Similarity::new(Quat::IDENTITY, Vec3::new(-0.1, 0.12, 1.0), 1.0),
    };
    let turned = Asset {
        id: "object-2".into(),
        name: "mug".into(),
        kind: AssetKind::Foreground,
        label: Some(2),
        mesh: Mesh::cuboid(Vec3::new(0.1, 0.1, 0.1)),
        camera_from_object: Similarity::new(Quat::from_rotation_y(0.6), Vec3::new(0.15, 0.15, 1.1), 0.5),
    };
    Scene { camera: None, assets: vec![table, cube, turned] }
}

pub(crate) fn table_physics(scene: &Scene) -> ScenePhysics {
    let report = measure(scene, &|_| Provenance::Model, &SettleConfig::default());
    let labels = |id: &str| Some(if id == "object-2" { "mug".to_owned() } else { "cracker_box".to_owned() });
    ScenePhysics::from_report(scene, &report, &labels)
}
