//! Edit jobs of a finished scene: re-running one stage for one object, instance edits (add by
//! box, split by clicks, merge), a user mesh for an instance, and texture proposals.
//!
//! An edit starts from what the scene job stored: the decoded photo (`photo.png`), the depth it
//! used at full precision ([`DEPTH_F32_FILE`]) and the per-instance state (the label image and
//! the instances' metadata, in the `scene_state` table). It computes [`EditChanges`] from a
//! snapshot; the job system applies them to the CURRENT document (assets replaced or removed by
//! id), so edits of different objects and browser pose edits made meanwhile are kept, and
//! objects deleted or restored meanwhile stay so ([`reconcile_with_current`]).

use glam::Vec2;
use image::{GrayImage, RgbImage};
use serde::{Deserialize, Serialize};
use zeroscene_api::edits::ObjectsResult;
use zeroscene_core::geom::camera::PinholeCamera;
use zeroscene_core::geom::depth::DepthImage;
use zeroscene_core::geom::image2d::{GrayF32Image, PixelBox};
use zeroscene_core::geom::mesh::Rgba8Image;
use zeroscene_core::scene::instances::{add_instance_from_box, merge_instances, split_instance, Instance};
use zeroscene_core::scene::{Asset, AssetKind};

pub use super::scene_state::{
    apply_changes, object_id, object_instance_id, objects_of, reconcile_with_current, EditChanges, EditJobError,
    EditStep, SceneState,
};
use crate::models::Models;
use crate::pipeline::scene_stages::{self, MeshSource, ObjectMesh, SceneOptions, StageError};
use crate::pipeline::{CancelToken, InstanceDoc, SceneDocument};

/// The stored JSON of a stage or instance edit's result.
fn objects_result(r: ObjectsResult) -> serde_json::Value {
    // Plain strings: serialising cannot fail.
    serde_json::to_value(r).unwrap_or_default()
}

/// The depth a scene job used, little-endian `f32` metres, row-major (internal; never served).
pub const DEPTH_F32_FILE: &str = "depth-m.f32";

/// Largest number of clicks of a split.
pub const MAX_SPLIT_POINTS: usize = 64;

/// What an edit job does (stored as its params JSON; `kind` is the API's edit kind).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum EditJob {
    /// Re-run layout for one object (its current mesh).
    Layout { object: String },
    /// Re-lift one object's mesh (occlusion completion, image-to-3D role or relief), then layout.
    Meshes { object: String },
    /// Redo one object's occlusion completion, then meshes and layout.
    Instances { object: String },
    /// Box-prompted segmentation of a missed instance: `[x0, y0, x1, y1]`, max exclusive.
    AddInstance { bbox: [u32; 4] },
    /// Split one instance, one seed click per piece.
    SplitInstance { object: String, points: Vec<[f32; 2]> },
    /// Merge instances into the first.
    MergeInstances { objects: Vec<String> },
    /// The user's own mesh for an instance (bytes in the edit folder), then layout.
    MeshUpload { object: String, file_name: String },
    /// A texture proposal (paper Sec. 3.3); applied only when accepted. `view_images`: the views
    /// the user gave a picture for, each stored (fitted to the view) as the edit's
    /// [`crate::pipeline::texture_edit::input_view_file_name`] file.
    Texture {
        object: String,
        prompt: String,
        seed: u64,
        views: Option<usize>,
        texture_size: Option<u32>,
        #[serde(default, skip_serializing_if = "Vec::is_empty")]
        view_images: Vec<usize>,
    },
    /// The physics-aware correction of the current scene ([`super::settle`]): `objects` (all
    /// foreground objects when `None`), with the user's supports `(object, support or none)`.
    Settle {
        objects: Option<Vec<String>>,
        #[serde(default, skip_serializing_if = "Vec::is_empty")]
        supports: Vec<(String, Option<String>)>,
    },
}

impl EditJob {
    pub fn kind(&self) -> &'static str {
        match self {
            EditJob::Layout { .. } => "layout",
            EditJob::Meshes { .. } => "meshes",
            EditJob::Instances { .. } => "instances",
            EditJob::AddInstance { .. } => "add_instance",
            EditJob::SplitInstance { .. } => "split_instance",
            EditJob::MergeInstances { .. } => "merge_instances",
            EditJob::MeshUpload { .. } => "mesh_upload",
            EditJob::Texture { .. } => "texture",
            EditJob::Settle { .. } => "settle",
        }
    }

    /// The stage named in the `queued` event.
    pub fn first_stage(&self) -> &'static str {
        match self {
            EditJob::Layout { .. } | EditJob::MeshUpload { .. } => "layout",
            EditJob::Meshes { .. } => "meshes",
            EditJob::Texture { .. } => "texture",
            EditJob::Settle { .. } => "physics",
            _ => "instances",
        }
    }

    /// Edits that change the document hold the scene's edit lock while they run (they are
    /// serialised per scene); texture proposals do not.
    pub fn changes_document(&self) -> bool {
        !matches!(self, EditJob::Texture { .. })
    }
}

/// Everything an edit reads.
pub struct EditInput<'a> {
    pub doc: &'a SceneDocument,
    pub photo: &'a Rgba8Image,
    pub depth: &'a GrayF32Image,
    pub state: &'a SceneState,
    pub models: &'a Models,
    pub options: &'a SceneOptions,
    pub cancel: &'a CancelToken,
    /// Bytes of an uploaded mesh (mesh-upload edits).
    pub uploaded_mesh: Option<Vec<u8>>,
}

/// What re-doing one object does.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Redo {
    /// Layout only, from the object's current mesh.
    Layout,
    /// Occlusion completion, mesh, layout.
    Full,
}

fn check(cancel: &CancelToken) -> Result<(), EditJobError> {
    if cancel.is_cancelled() {
        Err(EditJobError::Cancelled)
    } else {
        Ok(())
    }
}

fn camera(doc: &SceneDocument) -> PinholeCamera {
    doc.camera
}

/// Runs a document-changing edit and returns its changes and result JSON.
///
/// # Errors
/// [`EditJobError`] when the request does not fit the scene or a stage fails.
pub fn run_document_edit(
    request: &EditJob,
    input: &EditInput<'_>,
    progress: &(dyn Fn(EditStep) + Sync),
) -> Result<(EditChanges, serde_json::Value), EditJobError> {
    let (mut changes, result) = run_document_edit_on_snapshot(request, input, progress)?;
    changes.snapshot_objects = objects_of(input.doc, Some(input.state));
    Ok((changes, result))
}

fn run_document_edit_on_snapshot(
    request: &EditJob,
    input: &EditInput<'_>,
    progress: &(dyn Fn(EditStep) + Sync),
) -> Result<(EditChanges, serde_json::Value), EditJobError> {
    let state = input.state;
    let known = |object: &str| {
        state
            .instance_of(object)
            .map(|i| i.id)
            .ok_or_else(|| EditJobError::Invalid(format!("`{object}` is not a foreground instance of this scene")))
    };
    match request {
        EditJob::Layout { object } => {
            let id = known(object)?;
            let changes = redo(input, state, &[id], Redo::Layout, true, progress)?;
            Ok((
                changes,
                objects_result(ObjectsResult {
                    objects: vec![object.clone()],
                    new_objects: None,
                    removed_objects: None,
                }),
            ))
        }
        EditJob::Meshes { object } | EditJob::Instances { object } => {
            let id = known(object)?;
            let changes = redo(input, state, &[id], Redo::Full, true, progress)?;
            Ok((
                changes,
                objects_result(ObjectsResult {
                    objects: vec![object.clone()],
                    new_objects: None,
                    removed_objects: None,
                }),
            ))
        }
        EditJob::MeshUpload { object, .. } => {
            let id = known(object)?;
            let changes = redo(input, state, &[id], Redo::Full, true, progress)?;
            Ok((
                changes,
                objects_result(ObjectsResult {
                    objects: vec![object.clone()],
                    new_objects: None,
                    removed_objects: None,
                }),
            ))
        }
        EditJob::AddInstance { bbox } => {
            let b = PixelBox { x0: bbox[0], y0: bbox[1], x1: bbox[2], y1: bbox[3] };
            if b.is_empty() || b.x1 > state.width || b.y1 > state.height {
                return Err(EditJobError::Invalid(format!(
                    "box {bbox:?} is empty or outside the {}x{} photo",
                    state.width, state.height
                )));
            }
            let seg_impl = input.models.segment.implementation();
            progress(EditStep {
                stage: "instances".to_owned(),
                fraction: 0.05,
                message: "box-prompted segmentation".to_owned(),
                implementation: Some(seg_impl),
                file: None,
            });
            let crop = RgbImage::from_fn(b.width(), b.height(), |x, y| {
                let p = input.photo.get(b.x0 + x, b.y0 + y);
                image::Rgb([p[0], p[1], p[2]])
            });
            let soft: GrayImage =
                crate::models::onnx::with_cancel(input.cancel.shared(), || input.models.segment.segment(&crop))
                    .map_err(|e| if input.cancel.is_cancelled() { EditJobError::Cancelled } else { e.into() })?;
            let saliency = GrayF32Image {
                width: soft.width(),
                height: soft.height(),
                data: soft.pixels().map(|p| f32::from(p.0[0]) / 255.0).collect(),
            };
            let config = scene_stages::scaled_instance_config(&input.options.instances, state.width, state.height);
            let mut next = state.clone();
            let before: Vec<Instance> = next.instances.clone();
            let core_id =
                add_instance_from_box(&mut next.instances, (state.width, state.height), b, &saliency, &config)?;
            let new_ids = renumber(&mut next, &[core_id]);
            finish_instance_edit(input, &before, next, &new_ids, progress)
        }
        EditJob::SplitInstance { object, points } => {
            let id = known(object)?;
            let clicks: Vec<Vec2> = points.iter().map(|p| Vec2::new(p[0], p[1])).collect();
            let config = scene_stages::scaled_instance_config(&input.options.instances, state.width, state.height);
            let mut next = state.clone();
            let before = next.instances.clone();
            let ids = split_instance(&mut next.instances, id, &clicks, input.photo, Some(input.depth), &config)?;
            let renumbered = renumber(&mut next, ids.get(1..).unwrap_or(&[]));
            let mut new_ids = vec![id];
            new_ids.extend(renumbered);
            finish_instance_edit(input, &before, next, &new_ids, progress)
        }
        EditJob::MergeInstances { objects } => {
            let ids = objects.iter().map(|o| known(o)).collect::<Result<Vec<u32>, _>>()?;
            let mut next = state.clone();
            let before = next.instances.clone();
            let keep = merge_instances(&mut next.instances, &ids)?;
            finish_instance_edit(input, &before, next, &[keep], progress)
        }
        EditJob::Texture { .. } => Err(EditJobError::Invalid("a texture edit does not change the document".to_owned())),
        EditJob::Settle { objects, supports } => {
            super::settle::run_settle(input.doc, objects.as_deref(), supports, input.options.physics.as_ref(), progress)
        }
    }
}

/// Gives the instances with the core's new ids `core_ids` fresh scene ids (`next_id` onwards).
fn renumber(state: &mut SceneState, core_ids: &[u32]) -> Vec<u32> {
    let positions: Vec<usize> =
        core_ids.iter().filter_map(|c| state.instances.iter().position(|i| i.id == *c)).collect();
    let mut out = Vec::new();
    for p in positions {
        let id = state.next_id;
        state.next_id += 1;
        state.instances[p].id = id;
        state.instances[p].label = object_id(id);
        out.push(id);
    }
    out
}

/// After an instance edit: every instance whose mask changed (plus `new_ids`) is completed,
/// meshed and placed again; instances that disappeared are removed.
fn finish_instance_edit(
    input: &EditInput<'_>,
    before: &[Instance],
    next: SceneState,
    new_ids: &[u32],
    progress: &(dyn Fn(EditStep) + Sync),
) -> Result<(EditChanges, serde_json::Value), EditJobError> {
    let mut affected: Vec<u32> = new_ids.to_vec();
    for inst in &next.instances {
        if let Some(old) = before.iter().find(|b| b.id == inst.id) {
            if old.mask != inst.mask && !affected.contains(&inst.id) {
                affected.push(inst.id);
            }
        }
    }
    let removed: Vec<String> =
        before.iter().filter(|b| !next.instances.iter().any(|i| i.id == b.id)).map(|b| object_id(b.id)).collect();
    let mut changes = redo(input, &next, &affected, Redo::Full, false, progress)?;
    changes.remove_objects.extend(removed.iter().cloned());
    let result = objects_result(ObjectsResult {
        objects: affected.iter().map(|id| object_id(*id)).collect(),
        new_objects: Some(
            new_ids.iter().filter(|id| !before.iter().any(|b| b.id == **id)).map(|id| object_id(*id)).collect(),
        ),
        removed_objects: Some(removed),
    });
    changes.state = Some(next);
    Ok((changes, result))
}

/// Completion + mesh + layout (or layout only) for the instances `ids` of `state`. With
/// `strict`, an instance that cannot be meshed fails the edit; otherwise it keeps no asset (as
/// in the scene job).
fn redo(
    input: &EditInput<'_>,
    state: &SceneState,
    ids: &[u32],
    mode: Redo,
    strict: bool,
    progress: &(dyn Fn(EditStep) + Sync),
) -> Result<EditChanges, EditJobError> {
    let doc = input.doc;
    let cam = camera(doc);
    let (w, h) = (state.width, state.height);
    if (input.photo.width, input.photo.height) != (w, h) || input.depth.size() != (w, h) {
        return Err(EditJobError::Stored("the stored photo, depth and labels differ in size".to_owned()));
    }
    let scene_depth = DepthImage { width: w, height: h, depth_m: input.depth.data.clone() };
    let lc = &input.options.layout;
    let layout_impl =
        format!("core:layout({} it/epoch; relief 1 epoch, generated {} epochs)", lc.iterations_per_epoch, lc.epochs);
    let mut options = input.options.clone();
    // Re-meshing in a scene without measured depth: the stored depth is the prior's, whose
    // front already has the silhouette's shape (no point reflection of it); solids of
    // revolution turn about the scene's gravity.
    if doc.depth_source == "core:depth_prior" {
        options.relief.front_is_measured = false;
    }
    if let (None, Some(p)) = (options.relief.up, doc.physics.as_ref()) {
        options.relief.up = Some(-glam::Vec3::from(p.gravity_down));
    }
    let mut changes = EditChanges::default();
    let n = ids.len().max(1) as f32;
    for (k, &id) in ids.iter().enumerate() {
        check(input.cancel)?;
        let index = state
            .instances
            .iter()
            .position(|i| i.id == id)
            .ok_or_else(|| EditJobError::Invalid(format!("no instance {id}")))?;
        let inst = &state.instances[index];
        let object = object_id(id);
        let base = k as f32 / n;
        let old_doc = doc.instances.iter().find(|d| d.id == id).cloned();
        let mut idoc = old_doc.clone().unwrap_or(InstanceDoc {
            id,
            object: object.clone(),
            label: inst.label.clone(),
            area_px: 0,
            bbox: [0; 4],
            completed_px: 0,
            completion_error: None,
            mesh: String::new(),
            layout_loss: None,
            input_view_iou: None,
            layout_pose_kept: None,
            shape: None,
        });
        idoc.area_px = inst.area();
        idoc.bbox = [inst.bbox.x0, inst.bbox.y0, inst.bbox.x1, inst.bbox.y1];
        let existing = doc.scene.assets.iter().find(|a| a.id == object);
        let need_completion = mode == Redo::Full || lc.visibility.enabled;
        let completed = if need_completion {
            progress(EditStep {
                stage: "instances".to_owned(),
                fraction: base,
                message: format!("completing occlusions of {object}"),
                implementation: Some(input.models.inpaint.implementation()),
                file: None,
            });
            let c = scene_stages::complete_instance(index, &state.instances, input.photo, input.depth, input.models)?;
            if mode == Redo::Full {
                idoc.completed_px = c.completed_px;
                idoc.completion_error = c.error.clone();
            }
            Some(c)
        } else {
            None
        };
        check(input.cancel)?;
        let mesh: ObjectMesh = match (mode, &completed) {
            (Redo::Full, Some(c)) => {
                if let Some(bytes) = &input.uploaded_mesh {
                    options.uploaded_meshes = vec![(id, bytes.clone(), "upload".to_owned())];
                }
                let imp = if input.uploaded_mesh.is_some() {
                    "user:upload".to_owned()
                } else {
                    input.models.image_to_3d.implementation()
                };
                progress(EditStep {
                    stage: "meshes".to_owned(),
                    fraction: base + 0.2 / n,
                    message: format!("meshing {object}"),
                    implementation: Some(imp),
                    file: None,
                });
                match scene_stages::object_mesh(inst, c, &cam, input.models, &options) {
                    Ok(m) => m,
                    Err(e @ StageError::Relief { .. }) if !strict => {
                        idoc.mesh = format!("skipped: {e}");
                        idoc.layout_loss = None;
                        changes.drop_assets.push(object.clone());
                        changes.upsert_instances.push(idoc);
                        continue;
                    }
                    Err(e) => return Err(e.into()),
                }
            }
            _ => {
                let a = existing.ok_or_else(|| {
                    EditJobError::Invalid(format!("`{object}` has no mesh to place: re-run its `meshes` stage first"))
                })?;
                let relief = old_doc.as_ref().is_some_and(|d| d.mesh == "core:relief");
                ObjectMesh {
                    mesh: a.mesh.clone(),
                    source: if relief { MeshSource::Relief } else { MeshSource::Generated },
                    implementation: old_doc.as_ref().map(|d| d.mesh.clone()).unwrap_or_default(),
                    camera_from_object: a.camera_from_object,
                    shape: old_doc.as_ref().and_then(|d| d.shape.clone()),
                }
            }
        };
        idoc.mesh = mesh.implementation.clone();
        idoc.shape = mesh.shape.clone();
        check(input.cancel)?;
        let target = scene_stages::instance_points(&inst.mask, input.depth, &cam);
        let amodal = completed.as_ref().map(|c| c.amodal_mask.data.clone()).unwrap_or_else(|| inst.mask.data.clone());
        let pose = if target.len() < 8 {
            progress(EditStep {
                stage: "layout".to_owned(),
                fraction: base + 0.4 / n,
                message: format!("{object}: too few depth points, keeping the mesh's own pose"),
                implementation: Some(layout_impl.clone()),
                file: None,
            });
            mesh.camera_from_object
        } else {
            progress(EditStep {
                stage: "layout".to_owned(),
                fraction: base + 0.4 / n,
                message: format!("placing {object}"),
                implementation: Some(layout_impl.clone()),
                file: None,
            });
            let mut last = std::time::Instant::now();
            let mut cb = |p: zeroscene_core::layout::LayoutProgress| {
                if last.elapsed().as_millis() < 200 {
                    return;
                }
                last = std::time::Instant::now();
                let local = (p.epochs_done as f32 + p.iteration as f32 / p.iterations_per_epoch.max(1) as f32)
                    / p.epochs.max(1) as f32;
                progress(EditStep {
                    stage: "layout".to_owned(),
                    fraction: base + (0.4 + 0.6 * local.min(1.0)) / n,
                    message: format!("{object}: epoch {}/{}, loss {:.3e}", p.epoch + 1, p.epochs, p.loss),
                    implementation: Some(layout_impl.clone()),
                    file: None,
                });
            };
            let (pose, loss, cancelled) = scene_stages::layout_object(
                &object,
                &mesh,
                &target,
                &cam,
                &scene_depth,
                scene_stages::LayoutMasks { amodal: &amodal, visible: &inst.mask.data, background: None },
                lc,
                &mut cb,
                input.cancel.flag(),
            )?;
            if cancelled {
                return Err(EditJobError::Cancelled);
            }
            let amodal_mask = zeroscene_core::geom::image2d::Mask { width: w, height: h, data: amodal };
            let (pose, iou, kept) =
                scene_stages::gate_layout(&mesh, pose, &cam, &amodal_mask, scene_stages::GateMode::UserRerun);
            idoc.layout_loss = Some(loss);
            idoc.input_view_iou = Some(iou);
            idoc.layout_pose_kept = Some(kept);
            pose
        };
        changes.upsert_assets.push(Asset {
            id: object.clone(),
            name: existing.map(|a| a.name.clone()).unwrap_or_else(|| format!("foreground_{}_{}", inst.label, id)),
            kind: AssetKind::Foreground,
            label: Some(id),
            mesh: mesh.mesh,
            camera_from_object: pose,
        });
        changes.upsert_instances.push(idoc);
    }
    progress(EditStep {
        stage: "export".to_owned(),
        fraction: 1.0,
        message: format!("{} objects updated", changes.upsert_assets.len()),
        implementation: Some("core:gltf_io".to_owned()),
        file: None,
    });
    Ok(changes)
}

/// Reads the stored depth of a scene: the `f32` file when present, else the 16-bit PNG.
///
/// # Errors
/// [`EditJobError::Stored`] when neither can be read.
pub fn load_depth(
    f32_bytes: Option<&[u8]>,
    png: Option<&[u8]>,
    width: u32,
    height: u32,
) -> Result<GrayF32Image, EditJobError> {
    let n = width as usize * height as usize;
    if let Some(b) = f32_bytes.filter(|b| b.len() == 4 * n) {
        let data = b.chunks_exact(4).map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]])).collect();
        return Ok(GrayF32Image { width, height, data });
    }
    let png = png.ok_or_else(|| EditJobError::Stored("no stored depth".to_owned()))?;
    let img = image::load_from_memory_with_format(png, image::ImageFormat::Png)
        .map_err(|e| EditJobError::Stored(e.to_string()))?
        .to_luma16();
    if img.dimensions() != (width, height) {
        return Err(EditJobError::Stored("stored depth size".to_owned()));
    }
    Ok(GrayF32Image {
        width,
        height,
        data: img.as_raw().iter().map(|&v| f32::from(v) * crate::pipeline::STORED_DEPTH_SCALE_M).collect(),
    })
}

/// `depth` as little-endian `f32` bytes.
pub fn depth_bytes(depth: &[f32]) -> Vec<u8> {
    depth.iter().flat_map(|d| d.to_le_bytes()).collect()
}

#[cfg(test)]
#[allow(clippy::unwrap_used)]
mod tests {
    use super::*;
    use zeroscene_core::geom::image2d::Mask;

    #[test]
    fn state_round_trips_and_ids_are_not_reused() {
        let (w, h) = (8, 6);
        let mut a = Mask::new(w, h);
        a.set(1, 1, true);
        a.set(2, 1, true);
        let mut b = Mask::new(w, h);
        b.set(5, 4, true);
        let inst = |id: u32, mask: Mask| Instance {
            id,
            bbox: mask.bounding_box().unwrap(),
            mask,
            label: format!("object-{id}"),
            score: 0.5,
        };
        let mut state = SceneState::new(vec![inst(1, a), inst(3, b)], w, h);
        assert_eq!(state.next_id, 4);
        state.instances.retain(|i| i.id != 3);
        let back = SceneState::decode(&state.encode().unwrap()).unwrap();
        assert_eq!(back, state);
        assert_eq!(back.next_id, 4, "a removed id stays used");
        assert_eq!(object_instance_id("object-12"), Some(12));
        assert_eq!(object_instance_id("plane-0"), None);
    }
}
