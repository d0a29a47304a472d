//! Deleting an object so that it can be restored (`DELETE /api/scenes/{id}/objects/{object}`
//! and `POST .../restore`, the browser's undo of a delete).
//!
//! A delete takes three things out of a finished scene: the asset (mesh, material, pose, name)
//! from the document, its instance entry from the document's `instances`, and its per-instance
//! state (visible mask, label, score) from `scene_state`. [`take_object`] returns all three with
//! their places in their lists as a [`DeletedObject`]; it is kept in the `deleted_objects`
//! table (the JSON, plus the mask as a PNG), committed in the same transaction as the document
//! without it, so it survives restarts and is never part of the document clients fetch.
//! [`put_back`] undoes exactly that; the stored row is removed in the restore's transaction, so
//! a second restore finds nothing (no duplicate).
//!
//! Ids are never reused (`SceneState::next_id`), so no other instance can have taken the
//! object's id meanwhile; pixels of its mask that a later instance edit gave to another
//! instance stay with that instance (the masks of `scene_state` are disjoint).

use std::io::Cursor;

use serde::{Deserialize, Serialize};
use zeroscene_core::geom::image2d::Mask;
use zeroscene_core::scene::instances::Instance;
use zeroscene_core::scene::Asset;

use super::edit_store::DeletedRow;
use super::edits::{object_instance_id, EditJobError, SceneState};
use crate::pipeline::{InstanceDoc, SceneDocument};

/// Why a delete or restore was refused.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum ObjectError {
    /// DELETE of an object the scene does not have.
    #[error("no object `{object}` in scene `{scene}`")]
    Unknown { scene: String, object: String },
    /// Restore of an object that was never deleted (or was restored already).
    #[error("`{object}` is not a deleted object of scene `{scene}`: only an object removed by DELETE (and not restored since) can be restored")]
    NotDeleted { scene: String, object: String },
    /// Restore of an object whose id is in the scene (again).
    #[error("`{object}` is in scene `{scene}`: there is nothing to restore")]
    Exists { scene: String, object: String },
}

/// The per-instance state of a deleted object, without its mask (stored as a PNG beside it).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct DeletedInstance {
    /// Its place in `SceneState::instances`.
    pub index: usize,
    pub id: u32,
    pub label: String,
    pub score: f32,
}

/// Everything a delete removed from a scene, with each part's place in its list.
#[derive(Debug, Clone, PartialEq)]
pub struct DeletedObject {
    pub object: String,
    /// (index in `scene.assets`, the asset).
    pub asset: Option<(usize, Asset)>,
    /// (index in `instances`, the entry).
    pub instance_doc: Option<(usize, InstanceDoc)>,
    /// The per-instance state and its visible mask.
    pub instance: Option<(DeletedInstance, Mask)>,
}

/// The stored JSON of a [`DeletedObject`] (its mask is the row's PNG).
#[derive(Serialize, Deserialize)]
struct Stored {
    object: String,
    asset: Option<(usize, Asset)>,
    instance_doc: Option<(usize, InstanceDoc)>,
    instance: Option<DeletedInstance>,
}

fn stored(e: impl std::fmt::Display) -> EditJobError {
    EditJobError::Stored(format!("deleted object: {e}"))
}

impl DeletedObject {
    /// The stored form: JSON plus the mask as an 8-bit PNG (255 inside).
    ///
    /// # Errors
    /// [`EditJobError::Stored`] when encoding fails.
    pub fn encode(&self) -> Result<DeletedRow, EditJobError> {
        let data = Stored {
            object: self.object.clone(),
            asset: self.asset.clone(),
            instance_doc: self.instance_doc.clone(),
            instance: self.instance.as_ref().map(|(i, _)| i.clone()),
        };
        let mask_png = match &self.instance {
            Some((_, mask)) => {
                let pixels = mask.data.iter().map(|&m| if m { 255 } else { 0 }).collect();
                let img =
                    image::GrayImage::from_raw(mask.width, mask.height, pixels).ok_or_else(|| stored("mask size"))?;
                let mut png = Vec::new();
                image::DynamicImage::ImageLuma8(img)
                    .write_to(&mut Cursor::new(&mut png), image::ImageFormat::Png)
                    .map_err(stored)?;
                Some(png)
            }
            None => None,
        };
        Ok(DeletedRow { data: serde_json::to_value(data).map_err(stored)?, mask_png })
    }

    /// # Errors
    /// [`EditJobError::Stored`] when the row is unreadable.
    pub fn decode(row: &DeletedRow) -> Result<Self, EditJobError> {
        let data: Stored = serde_json::from_value(row.data.clone()).map_err(stored)?;
        let instance = match (data.instance, &row.mask_png) {
            (Some(i), Some(png)) => {
                let img = image::load_from_memory_with_format(png, image::ImageFormat::Png).map_err(stored)?.to_luma8();
                let (width, height) = img.dimensions();
                Some((i, Mask { width, height, data: img.as_raw().iter().map(|&v| v >= 128).collect() }))
            }
            (Some(_), None) => return Err(stored("the instance's mask is missing")),
            (None, _) => None,
        };
        Ok(Self { object: data.object, asset: data.asset, instance_doc: data.instance_doc, instance })
    }
}

/// Takes `object` out of `doc` (asset and instance entry) and `state` (its instance); `None`
/// (and nothing changed) when the document has neither.
pub fn take_object(doc: &mut SceneDocument, state: Option<&mut SceneState>, object: &str) -> Option<DeletedObject> {
    let asset = doc.scene.assets.iter().position(|a| a.id == object).map(|i| (i, doc.scene.assets.remove(i)));
    let instance_doc = doc.instances.iter().position(|i| i.object == object).map(|i| (i, doc.instances.remove(i)));
    if asset.is_none() && instance_doc.is_none() {
        return None;
    }
    let instance = match (state, object_instance_id(object)) {
        (Some(s), Some(id)) => s.instances.iter().position(|i| i.id == id).map(|index| {
            let inst = s.instances.remove(index);
            (DeletedInstance { index, id: inst.id, label: inst.label, score: inst.score }, inst.mask)
        }),
        _ => None,
    };
    Some(DeletedObject { object: object.to_owned(), asset, instance_doc, instance })
}

/// Puts a deleted object back where it was. Returns whether `state` got its instance back (its
/// masks changed, so `points.ply`'s instance ids follow).
///
/// # Errors
/// [`ObjectError::Exists`] (nothing changed) when the document has an asset or instance entry
/// with the object's id.
pub fn put_back(
    doc: &mut SceneDocument,
    state: Option<&mut SceneState>,
    deleted: &DeletedObject,
    scene: &str,
) -> Result<bool, ObjectError> {
    let object = &deleted.object;
    if doc.scene.assets.iter().any(|a| &a.id == object) || doc.instances.iter().any(|i| &i.object == object) {
        return Err(ObjectError::Exists { scene: scene.to_owned(), object: object.clone() });
    }
    if let Some((i, a)) = &deleted.asset {
        doc.scene.assets.insert((*i).min(doc.scene.assets.len()), a.clone());
    }
    if let Some((i, d)) = &deleted.instance_doc {
        doc.instances.insert((*i).min(doc.instances.len()), d.clone());
    }
    let (Some(state), Some((meta, mask))) = (state, &deleted.instance) else { return Ok(false) };
    if mask.size() != (state.width, state.height) {
        return Ok(false);
    }
    // A stale copy of the instance (an edit computed before the delete and applied after it)
    // gives way to the stored one; pixels other instances own now stay theirs.
    state.instances.retain(|i| i.id != meta.id);
    let mut visible = mask.clone();
    for other in &state.instances {
        for (v, &o) in visible.data.iter_mut().zip(&other.mask.data) {
            *v &= !o;
        }
    }
    let Some(bbox) = visible.bounding_box() else { return Ok(false) };
    let at = meta.index.min(state.instances.len());
    state
        .instances
        .insert(at, Instance { id: meta.id, mask: visible, bbox, label: meta.label.clone(), score: meta.score });
    state.next_id = state.next_id.max(meta.id + 1);
    Ok(true)
}

#[cfg(test)]
#[allow(clippy::unwrap_used)]
mod tests {
    use super::*;
    use zeroscene_core::geom::camera::PinholeCamera;
    use zeroscene_core::geom::mesh::Mesh;
    use zeroscene_core::geom::pose::Similarity;
    use zeroscene_core::scene::AssetKind;

    fn asset(id: &str, kind: AssetKind) -> Asset {
        Asset {
            id: id.to_owned(),
            name: format!("name of {id}"),
            kind,
            label: object_instance_id(id),
            mesh: Mesh::default(),
            camera_from_object: Similarity::IDENTITY,
        }
    }

    fn idoc(id: u32) -> InstanceDoc {
        InstanceDoc {
            id,
            object: format!("object-{id}"),
            label: format!("object-{id}"),
            area_px: 2,
            bbox: [0, 0, 1, 1],
            completed_px: 0,
            completion_error: None,
            mesh: "core:relief".to_owned(),
            layout_loss: Some(0.5),
            input_view_iou: None,
            layout_pose_kept: None,
            shape: None,
        }
    }

    fn mask(w: u32, h: u32, px: &[(u32, u32)]) -> Mask {
        let mut m = Mask::new(w, h);
        for &(x, y) in px {
            m.set(x, y, true);
        }
        m
    }

    fn fixture() -> (SceneDocument, SceneState) {
        let mut doc = SceneDocument {
            width: 6,
            height: 4,
            camera: PinholeCamera::new(5.0, 5.0, 3.0, 2.0, 6, 4),
            camera_source: "user".to_owned(),
            camera_estimate: None,
            scale_source: "depth".to_owned(),
            depth_source: "user".to_owned(),
            foreground_fraction: 0.2,
            point_count: 24,
            foreground_point_count: 4,
            stages: Vec::new(),
            instances: Vec::new(),
            background_scale: None,
            physics: None,
            assets: Vec::new(),
            scene: zeroscene_core::scene::Scene::default(),
        };
        doc.scene.assets = vec![
            asset("object-1", AssetKind::Foreground),
            asset("object-2", AssetKind::Foreground),
            asset("plane-0", AssetKind::Background),
        ];
        doc.instances = vec![idoc(1), idoc(2)];
        let inst = |id: u32, m: Mask| Instance {
            id,
            bbox: m.bounding_box().unwrap(),
            mask: m,
            label: format!("object-{id}"),
            score: 0.75,
        };
        let state =
            SceneState::new(vec![inst(1, mask(6, 4, &[(0, 0), (1, 0)])), inst(2, mask(6, 4, &[(4, 3), (5, 3)]))], 6, 4);
        (doc, state)
    }

    #[test]
    fn delete_then_restore_is_exact_and_survives_encoding() {
        let (doc0, state0) = fixture();
        let (mut doc, mut state) = (doc0.clone(), state0.clone());
        let deleted = take_object(&mut doc, Some(&mut state), "object-1").unwrap();
        assert_eq!(doc.scene.assets.len(), 2);
        assert_eq!(doc.instances.len(), 1);
        assert_eq!(state.instances.len(), 1);
        assert!(take_object(&mut doc, Some(&mut state), "object-1").is_none(), "deleting twice");
        let back = DeletedObject::decode(&deleted.encode().unwrap()).unwrap();
        assert_eq!(back, deleted);
        assert!(put_back(&mut doc, Some(&mut state), &back, "s").unwrap());
        assert_eq!(doc, doc0);
        assert_eq!(state, state0);
        assert_eq!(
            put_back(&mut doc, Some(&mut state), &back, "s"),
            Err(ObjectError::Exists { scene: "s".to_owned(), object: "object-1".to_owned() })
        );
        assert_eq!(doc, doc0, "a refused restore changes nothing");
        // A plane has no instance: only its asset comes back.
        let plane = take_object(&mut doc, Some(&mut state), "plane-0").unwrap();
        assert!(plane.instance.is_none() && plane.instance_doc.is_none());
        assert!(!put_back(&mut doc, Some(&mut state), &DeletedObject::decode(&plane.encode().unwrap()).unwrap(), "s")
            .unwrap());
        assert_eq!(doc, doc0);
    }

    #[test]
    fn pixels_taken_by_a_later_instance_stay_with_it() {
        let (mut doc, mut state) = fixture();
        let deleted = take_object(&mut doc, Some(&mut state), "object-1").unwrap();
        // An instance added meanwhile covers (1, 0).
        let m = mask(6, 4, &[(1, 0), (2, 0)]);
        state.instances.push(Instance {
            id: state.next_id,
            bbox: m.bounding_box().unwrap(),
            mask: m,
            label: "object-3".to_owned(),
            score: 1.0,
        });
        state.next_id += 1;
        assert!(put_back(&mut doc, Some(&mut state), &deleted, "s").unwrap());
        let restored = state.instance_of("object-1").unwrap();
        assert_eq!(restored.mask.area(), 1);
        assert!(restored.mask.get(0, 0) && !restored.mask.get(1, 0));
        assert_eq!(state.next_id, 4);
    }

    /// A stage edit of object-1 and an instance edit (adding object-3) computed from a snapshot,
    /// while the browser deletes object-1 (or restores a deleted object-2): the delete and the
    /// restore win over the snapshot when the edits are applied.
    #[test]
    fn deletes_and_restores_made_while_an_edit_runs_are_kept() {
        use super::super::edits::{apply_changes, objects_of, reconcile_with_current, EditChanges};
        let (doc0, state0) = fixture();
        let inst = |id: u32, m: Mask| Instance {
            id,
            bbox: m.bounding_box().unwrap(),
            mask: m,
            label: format!("object-{id}"),
            score: 0.75,
        };
        // The edits, from the snapshot (doc0, state0).
        let mut moved = asset("object-1", AssetKind::Foreground);
        moved.camera_from_object.translation.x = 1.0;
        let stage_edit = EditChanges {
            upsert_assets: vec![moved],
            upsert_instances: vec![idoc(1)],
            snapshot_objects: objects_of(&doc0, Some(&state0)),
            ..Default::default()
        };
        let mut next = state0.clone();
        next.instances.push(inst(3, mask(6, 4, &[(2, 2), (0, 0)])));
        next.next_id = 4;
        let add_edit = EditChanges {
            upsert_assets: vec![asset("object-3", AssetKind::Foreground)],
            upsert_instances: vec![idoc(3)],
            state: Some(next),
            snapshot_objects: objects_of(&doc0, Some(&state0)),
            ..Default::default()
        };

        // Meanwhile object-1 is deleted.
        let (mut doc, mut state) = (doc0.clone(), state0.clone());
        take_object(&mut doc, Some(&mut state), "object-1").unwrap();
        for edit in [&stage_edit, &add_edit] {
            let mut changes = edit.clone();
            reconcile_with_current(&mut changes, &doc, Some(&state));
            let mut applied = doc.clone();
            apply_changes(&mut applied, &changes);
            assert!(!applied.scene.assets.iter().any(|a| a.id == "object-1"), "the deleted object came back");
            assert!(!applied.instances.iter().any(|i| i.object == "object-1"));
            if let Some(st) = &changes.state {
                assert!(st.instances.iter().all(|i| i.id != 1), "its instance came back");
                assert!(st.instances.iter().any(|i| i.id == 3), "the edit's own instance is kept");
            }
        }
        // Without the reconciliation the stage edit would resurrect it (the test can fail).
        let mut naive = doc.clone();
        apply_changes(&mut naive, &stage_edit);
        assert!(naive.scene.assets.iter().any(|a| a.id == "object-1"));

        // Deleted before the add edit started, restored while it ran: the restored instance is
        // kept, minus the pixel the new instance took.
        let (mut doc1, mut state1) = (doc0.clone(), state0.clone());
        let gone = take_object(&mut doc1, Some(&mut state1), "object-1").unwrap();
        let mut next = state1.clone();
        next.instances.push(inst(3, mask(6, 4, &[(2, 2), (0, 0)])));
        next.next_id = 4;
        let mut changes = EditChanges {
            upsert_assets: vec![asset("object-3", AssetKind::Foreground)],
            upsert_instances: vec![idoc(3)],
            state: Some(next),
            snapshot_objects: objects_of(&doc1, Some(&state1)),
            ..Default::default()
        };
        put_back(&mut doc1, Some(&mut state1), &gone, "s").unwrap();
        reconcile_with_current(&mut changes, &doc1, Some(&state1));
        let st = changes.state.as_ref().unwrap();
        let restored = st.instances.iter().find(|i| i.id == 1).expect("the restored instance is kept");
        assert!(restored.mask.get(1, 0) && !restored.mask.get(0, 0), "masks stay disjoint");
        apply_changes(&mut doc1, &changes);
        assert!(
            doc1.scene.assets.iter().any(|a| a.id == "object-1")
                && doc1.scene.assets.iter().any(|a| a.id == "object-3")
        );
    }
}
