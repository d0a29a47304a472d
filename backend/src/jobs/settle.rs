//! The settle edit (`POST /api/scenes/{id}/settle`, issue 16): the physics stage's correction
//! (`zeroscene_core::physics::settle_with`) run again on the scene as it is now, after the
//! user's moves and edits, with the user's word on what rests on what. It changes the poses of
//! the objects settled and may cut generated meshes where they enter their support or a
//! neighbour; the document's `physics` section is rewritten from the report.
//!
//! What the edit replaced (those assets and the physics section from before) is kept in the
//! edit's folder ([`SETTLE_PREVIOUS_FILE`]), so `POST .../edits/{edit}/revert` can put it back.

use serde::{Deserialize, Serialize};
use zeroscene_api::edits::SettleResult;
use zeroscene_api::pipeline::PhysicsDoc;
use zeroscene_core::physics::{settle_with, ScenePhysics, SettleConfig};
use zeroscene_core::scene::{Asset, AssetKind, Scene};

use super::scene_state::{EditChanges, EditJobError, EditStep};
use crate::export::provenance_of;
use crate::pipeline::stages::physics_doc;
use crate::pipeline::SceneDocument;

/// Internal file of a settle edit: the assets it replaced and the physics section before it
/// (a valid edit file name, never listed in a result, so never served).
pub const SETTLE_PREVIOUS_FILE: &str = "settle-previous.json";

/// What [`SETTLE_PREVIOUS_FILE`] holds.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct SettlePrevious {
    pub assets: Vec<Asset>,
    pub physics: Option<PhysicsDoc>,
}

/// Settles `objects` (all foreground objects when `None`) of `doc`'s scene with the support
/// overrides `supports` and the server's settings (`config`; the defaults when the server runs
/// the paper configuration, since the user asked for it); returns the changed assets and the
/// new physics section, and the edit's result.
///
/// # Errors
/// [`EditJobError::Invalid`] for an object that is not a foreground asset of the scene.
pub fn run_settle(
    doc: &SceneDocument,
    objects: Option<&[String]>,
    supports: &[(String, Option<String>)],
    config: Option<&SettleConfig>,
    progress: &(dyn Fn(EditStep) + Sync),
) -> Result<(EditChanges, serde_json::Value), EditJobError> {
    let foreground = |id: &str| doc.scene.assets.iter().any(|a| a.id == id && a.kind == AssetKind::Foreground);
    for id in objects.unwrap_or(&[]).iter().chain(supports.iter().map(|(o, _)| o)) {
        if !foreground(id) {
            return Err(EditJobError::Invalid(format!("`{id}` is not a foreground object of this scene")));
        }
    }
    progress(EditStep {
        stage: "physics".to_owned(),
        fraction: 0.1,
        message: "resting the objects on their supports".to_owned(),
        implementation: Some("core:physics".to_owned()),
        file: None,
    });
    let docs = doc.instances.clone();
    let provenance = |a: &Asset| provenance_of(a, &docs);
    let mut scene: Scene = doc.scene.clone();
    // No input-view gate here: the user may have moved objects away from their photo pose, and
    // asked for them to be settled (the pipeline's physics stage keeps the photo).
    let config = SettleConfig { view_gate_iou: 0.0, ..config.cloned().unwrap_or_default() };
    let report = settle_with(&mut scene, &provenance, objects, supports, &config);
    let label_of = |id: &str| crate::export::label_of(id, &docs);
    let sp = ScenePhysics::from_report(&scene, &report, &label_of);
    let physics = physics_doc(&report, &sp, true);
    let mut changes = EditChanges::default();
    let mut changed = Vec::new();
    for (before, after) in doc.scene.assets.iter().zip(&scene.assets) {
        if before.camera_from_object != after.camera_from_object || before.mesh != after.mesh {
            changed.push(after.id.clone());
            changes.upsert_assets.push(after.clone());
        }
    }
    let cut: Vec<String> = report.bodies.iter().filter(|b| b.cut).map(|b| b.id.clone()).collect();
    let worst = |f: fn(&zeroscene_api::pipeline::ContactDoc) -> f32| {
        physics.objects.iter().map(|o| f(&o.after)).fold(0.0f32, f32::max) * 1000.0
    };
    progress(EditStep {
        stage: "export".to_owned(),
        fraction: 1.0,
        message: format!(
            "{} objects changed ({} cut); after: penetration {:.1} mm, gap {:.1} mm, overlap {:.1} mm",
            changed.len(),
            cut.len(),
            worst(|c| c.support_penetration_m),
            worst(|c| c.floating_gap_m),
            worst(|c| c.max_pair_penetration_m),
        ),
        implementation: Some("core:gltf_io".to_owned()),
        file: None,
    });
    let result = SettleResult { objects: changed, cut, physics: physics.clone(), reverted: false };
    changes.physics = Some(physics);
    changes.keep_previous = Some(SETTLE_PREVIOUS_FILE);
    let json = serde_json::to_value(result).map_err(|e| EditJobError::Stored(e.to_string()))?;
    Ok((changes, json))
}

/// What the edit is about to replace in the current document `doc`: the assets of `changes`
/// that it has and its physics section.
pub fn previous_of(doc: &SceneDocument, changes: &EditChanges) -> SettlePrevious {
    SettlePrevious {
        assets: doc
            .scene
            .assets
            .iter()
            .filter(|a| changes.upsert_assets.iter().any(|u| u.id == a.id))
            .cloned()
            .collect(),
        physics: doc.physics.clone(),
    }
}

/// Puts back what a settle edit replaced: the assets still in the scene get their pose and mesh
/// from before, and the physics section is the one from before.
pub fn revert_settle(doc: &mut SceneDocument, previous: &SettlePrevious) {
    for p in &previous.assets {
        if let Some(a) = doc.scene.assets.iter_mut().find(|a| a.id == p.id) {
            a.camera_from_object = p.camera_from_object;
            a.mesh = p.mesh.clone();
        }
    }
    doc.physics = previous.physics.clone();
}
