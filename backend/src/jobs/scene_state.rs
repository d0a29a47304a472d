//! The per-instance state of a finished scene (visible masks, labels, scores; stored as a label
//! image and metadata), the changes an edit computes on a snapshot and how they are reconciled
//! with and applied to the current document, and the errors of edit jobs.

use std::io::Cursor;

use image::{ImageBuffer, Luma};
use serde::{Deserialize, Serialize};
use zeroscene_core::geom::image2d::Mask;
use zeroscene_core::scene::instances::{Instance, InstanceError};
use zeroscene_core::scene::{Asset, AssetKind};

use super::edit_store::SceneStateRow;
use crate::models::ModelError;
use crate::pipeline::scene_stages::StageError;
use crate::pipeline::{InstanceDoc, SceneDocument};

/// Errors of an edit job (each becomes the edit's `error` with a stable `code`).
#[derive(Debug, thiserror::Error)]
pub enum EditJobError {
    #[error("cancelled")]
    Cancelled,
    #[error("{0}")]
    Invalid(String),
    #[error("stored scene data: {0}")]
    Stored(String),
    #[error(transparent)]
    Stage(#[from] StageError),
    #[error(transparent)]
    Model(#[from] ModelError),
    #[error("instances: {0}")]
    Instances(#[from] InstanceError),
    #[error("texture edit: {0}")]
    Texture(String),
}

impl EditJobError {
    pub fn code(&self) -> &'static str {
        match self {
            EditJobError::Cancelled => "cancelled",
            EditJobError::Invalid(_) | EditJobError::Instances(_) => "bad_input",
            EditJobError::Stored(_) => "storage",
            EditJobError::Stage(_) => "stage_failed",
            EditJobError::Model(_) => "model_failed",
            EditJobError::Texture(_) => "texture_failed",
        }
    }
}

/// The instances' metadata stored next to the label image.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
struct StateMeta {
    width: u32,
    height: u32,
    instances: Vec<InstanceMeta>,
    /// Next instance id: ids are never reused, even after a delete or merge.
    next_id: u32,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
struct InstanceMeta {
    id: u32,
    label: String,
    score: f32,
}

/// The per-instance state of a scene: visible masks (disjoint) with labels and scores.
#[derive(Debug, Clone, PartialEq)]
pub struct SceneState {
    pub width: u32,
    pub height: u32,
    pub instances: Vec<Instance>,
    pub next_id: u32,
}

impl SceneState {
    pub fn new(instances: Vec<Instance>, width: u32, height: u32) -> Self {
        let next_id = instances.iter().map(|i| i.id).max().unwrap_or(0) + 1;
        Self { width, height, instances, next_id }
    }

    /// The stored form: a 16-bit label PNG plus JSON metadata.
    ///
    /// # Errors
    /// [`EditJobError::Stored`] when an id does not fit 16 bits or PNG encoding fails.
    pub fn encode(&self) -> Result<SceneStateRow, EditJobError> {
        let mut labels: ImageBuffer<Luma<u16>, Vec<u16>> = ImageBuffer::new(self.width, self.height);
        for inst in &self.instances {
            let id = u16::try_from(inst.id)
                .map_err(|_| EditJobError::Stored(format!("instance id {} does not fit the label image", inst.id)))?;
            if inst.mask.size() != (self.width, self.height) {
                return Err(EditJobError::Stored("an instance mask has the wrong size".to_owned()));
            }
            for (i, &m) in inst.mask.data.iter().enumerate() {
                if m {
                    labels.as_mut()[i] = id;
                }
            }
        }
        let mut png = Vec::new();
        image::DynamicImage::ImageLuma16(labels)
            .write_to(&mut Cursor::new(&mut png), image::ImageFormat::Png)
            .map_err(|e| EditJobError::Stored(e.to_string()))?;
        let meta = StateMeta {
            width: self.width,
            height: self.height,
            instances: self
                .instances
                .iter()
                .map(|i| InstanceMeta { id: i.id, label: i.label.clone(), score: i.score })
                .collect(),
            next_id: self.next_id,
        };
        Ok(SceneStateRow {
            labels_png: png,
            meta: serde_json::to_value(meta).map_err(|e| EditJobError::Stored(e.to_string()))?,
        })
    }

    /// # Errors
    /// [`EditJobError::Stored`] when the stored state is unreadable.
    pub fn decode(row: &SceneStateRow) -> Result<Self, EditJobError> {
        let meta: StateMeta =
            serde_json::from_value(row.meta.clone()).map_err(|e| EditJobError::Stored(e.to_string()))?;
        let labels = image::load_from_memory_with_format(&row.labels_png, image::ImageFormat::Png)
            .map_err(|e| EditJobError::Stored(e.to_string()))?
            .to_luma16();
        if labels.dimensions() != (meta.width, meta.height) {
            return Err(EditJobError::Stored("label image size".to_owned()));
        }
        let mut instances = Vec::new();
        for m in meta.instances {
            let data: Vec<bool> = labels.as_raw().iter().map(|&l| u32::from(l) == m.id).collect();
            let mask = Mask { width: meta.width, height: meta.height, data };
            if let Some(bbox) = mask.bounding_box() {
                instances.push(Instance { id: m.id, mask, bbox, label: m.label, score: m.score });
            }
        }
        Ok(Self { width: meta.width, height: meta.height, instances, next_id: meta.next_id })
    }

    /// The instance of a scene object id (`object-<id>`).
    pub fn instance_of(&self, object: &str) -> Option<&Instance> {
        let id = object_instance_id(object)?;
        self.instances.iter().find(|i| i.id == id)
    }
}

/// `object-7` -> 7.
pub fn object_instance_id(object: &str) -> Option<u32> {
    object.strip_prefix("object-")?.parse().ok()
}

/// The scene object id of an instance.
pub fn object_id(instance: u32) -> String {
    format!("object-{instance}")
}

/// One progress report of an edit (becomes an SSE `edit` event).
#[derive(Debug, Clone, PartialEq)]
pub struct EditStep {
    pub stage: String,
    pub fraction: f32,
    pub message: String,
    pub implementation: Option<String>,
    /// A file just stored in the edit folder.
    pub file: Option<String>,
}

/// What an edit changes in the scene document (applied to the current document by id).
#[derive(Debug, Clone, Default)]
pub struct EditChanges {
    pub upsert_assets: Vec<Asset>,
    /// Objects removed (their asset and instance entry).
    pub remove_objects: Vec<String>,
    /// Objects whose asset is dropped (an instance left without a mesh) but whose instance stays.
    pub drop_assets: Vec<String>,
    pub upsert_instances: Vec<InstanceDoc>,
    pub state: Option<SceneState>,
    /// The objects (assets and instances) of the snapshot the edit started from, so that
    /// [`reconcile_with_current`] can tell what a delete or restore changed while it ran.
    pub snapshot_objects: Vec<String>,
    /// The document's new physics section (a settle edit).
    pub physics: Option<zeroscene_api::pipeline::PhysicsDoc>,
    /// Keep what the edit replaces (the current document's versions of `upsert_assets` and its
    /// physics section) in this file of the edit's folder, for a revert (a settle edit).
    pub keep_previous: Option<&'static str>,
}

/// The objects of a document and its instance state: asset ids, instance entries, and the
/// state's instances.
pub fn objects_of(doc: &SceneDocument, state: Option<&SceneState>) -> Vec<String> {
    let mut out: Vec<String> = doc.scene.assets.iter().map(|a| a.id.clone()).collect();
    out.extend(doc.instances.iter().map(|i| i.object.clone()));
    if let Some(st) = state {
        out.extend(st.instances.iter().map(|i| object_id(i.id)));
    }
    out.sort();
    out.dedup();
    out
}

/// Adapts an edit computed from a snapshot to what the scene is NOW, for the objects the
/// browser deleted or restored while the edit ran (`DELETE` / `POST .../restore` are
/// synchronous and do not wait for edit jobs):
/// - an object of the snapshot that is gone now (deleted meanwhile) stays gone: the edit's
///   upserts of it and its instance in the edit's new state are dropped (its pixels become
///   unlabelled, as the delete made them);
/// - an instance of the current state that the snapshot did not have (restored meanwhile) and
///   that the edit's new state does not have is kept, on the pixels no instance of the edit's
///   state claims (masks stay disjoint).
///
/// Without a recorded snapshot (`snapshot_objects` empty) nothing is changed.
pub fn reconcile_with_current(changes: &mut EditChanges, current: &SceneDocument, current_state: Option<&SceneState>) {
    if changes.snapshot_objects.is_empty() {
        return;
    }
    let now = objects_of(current, current_state);
    let gone: Vec<String> =
        changes.snapshot_objects.iter().filter(|o| now.binary_search(o).is_err()).cloned().collect();
    changes.upsert_assets.retain(|a| !gone.contains(&a.id));
    changes.upsert_instances.retain(|i| !gone.contains(&i.object));
    changes.drop_assets.retain(|o| !gone.contains(o));
    let snapshot = &changes.snapshot_objects;
    if let Some(next) = changes.state.as_mut() {
        next.instances.retain(|i| !gone.contains(&object_id(i.id)));
        if let Some(cur) = current_state {
            for inst in &cur.instances {
                let object = object_id(inst.id);
                let restored =
                    snapshot.binary_search(&object).is_err() && !next.instances.iter().any(|i| i.id == inst.id);
                if !restored || changes.remove_objects.contains(&object) {
                    continue;
                }
                let mut kept = inst.clone();
                for other in &next.instances {
                    for (k, o) in kept.mask.data.iter_mut().zip(&other.mask.data) {
                        *k &= !*o;
                    }
                }
                next.next_id = next.next_id.max(inst.id + 1);
                next.instances.push(kept);
            }
        }
    }
}

/// Applies `changes` to a document: assets and instance entries replaced in place by id, new
/// foreground assets placed before the background ones.
pub fn apply_changes(doc: &mut SceneDocument, changes: &EditChanges) {
    let assets = &mut doc.scene.assets;
    assets.retain(|a| !changes.remove_objects.contains(&a.id) && !changes.drop_assets.contains(&a.id));
    for a in &changes.upsert_assets {
        if let Some(slot) = assets.iter_mut().find(|x| x.id == a.id) {
            *slot = a.clone();
        } else {
            let at = assets.iter().position(|x| x.kind == AssetKind::Background).unwrap_or(assets.len());
            assets.insert(at, a.clone());
        }
    }
    if let Some(p) = &changes.physics {
        doc.physics = Some(p.clone());
    }
    doc.instances.retain(|i| !changes.remove_objects.contains(&i.object));
    for i in &changes.upsert_instances {
        if let Some(slot) = doc.instances.iter_mut().find(|x| x.id == i.id) {
            *slot = i.clone();
        } else {
            doc.instances.push(i.clone());
        }
    }
}
