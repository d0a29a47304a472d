//! Edit jobs of finished scenes on the job system's workers (see the parent module): submitting,
//! cancelling, running and applying them, and the synchronous document changes (pose, name,
//! delete, restore, texture accept/revert) under the scene's lock.

use std::sync::{Arc, Mutex};

use super::*;

/// How an edit's work ended.
enum EditDone {
    /// Document changes (applied under the lock) and the result.
    Changes(Box<edits::EditChanges>, serde_json::Value),
    /// A proposal only (texture): the result and nothing applied.
    Proposal(serde_json::Value),
}

impl Jobs {
    /// Stores an edit of the finished scene `scene` (with the bytes of an uploaded mesh, if
    /// any) and queues it; returns the edit id.
    ///
    /// # Errors
    /// [`SubmitError::QueueFull`] when `max_queued` jobs wait.
    pub fn submit_edit(&self, scene: &str, request: &EditJob, upload: Option<&[u8]>) -> Result<String, SubmitError> {
        self.submit_edit_after(scene, request, upload).map(|(id, _)| id)
    }

    /// [`Jobs::submit_edit`], also returning the scene's last event sequence number before the
    /// edit's first event (open the stream with `?after=` it to see only what follows).
    ///
    /// # Errors
    /// As [`Jobs::submit_edit`].
    pub fn submit_edit_after(
        &self,
        scene: &str,
        request: &EditJob,
        upload: Option<&[u8]>,
    ) -> Result<(String, i64), SubmitError> {
        let files: Vec<(&str, &[u8])> = upload.map(|b| (edit_store::EDIT_INPUT_MESH, b)).into_iter().collect();
        self.submit_edit_files(scene, request, &files)
    }

    /// [`Jobs::submit_edit_after`] with input files `(name, bytes)` written into the edit's
    /// folder before it is queued (so a restarted server runs it again from them), e.g. the
    /// user's view pictures of a texture edit.
    ///
    /// # Errors
    /// As [`Jobs::submit_edit`]; a bad file name is a store error.
    pub fn submit_edit_files(
        &self,
        scene: &str,
        request: &EditJob,
        files: &[(&str, &[u8])],
    ) -> Result<(String, i64), SubmitError> {
        let waiting = self.queued();
        if waiting >= self.0.config.max_queued {
            return Err(SubmitError::QueueFull(waiting));
        }
        let id = store::new_job_id();
        let store = &self.0.store;
        for (name, bytes) in files {
            store.put_edit_file(scene, &id, name, bytes)?;
        }
        let params = serde_json::to_value(request).map_err(StoreError::Json)?;
        let after = store.last_event_seq(scene)?;
        let step = EditStep {
            stage: request.first_stage().to_owned(),
            fraction: 0.0,
            message: "queued".to_owned(),
            implementation: None,
            file: None,
        };
        store.insert_edit(&id, scene, request.kind(), &params, move |row| {
            Some(edit_event_json(row, JobStatus::Queued, &step))
        })?;
        self.wake_streams(scene);
        self.enqueue(Work::Edit(id.clone()));
        Ok((id, after))
    }

    /// Cancels a queued or running edit; false when it had already finished.
    ///
    /// # Errors
    /// [`StoreError`] on database failure.
    pub fn cancel_edit(&self, edit: &str) -> Result<bool, StoreError> {
        let Some(row) = self.0.store.get_edit(edit)? else { return Ok(false) };
        if let Ok(t) = self.0.tokens.lock() {
            if let Some(token) = t.get(edit) {
                token.cancel();
            }
        }
        // Under the apply lock: an edit being applied finishes first, or never applies.
        let _guard = self.0.apply.lock().map_err(|_| StoreError::Poisoned)?;
        let _held = self.0.store.db().hold_lock(&apply_key(&row.scene_id))?;
        let ev = edit_event_json(
            &row,
            JobStatus::Cancelled,
            &EditStep {
                stage: "cancelled".to_owned(),
                fraction: 0.0,
                message: "cancelled by the client".to_owned(),
                implementation: None,
                file: None,
            },
        );
        let changed = self.0.store.cancel_edit(edit, &row.scene_id, &ev)?;
        let _ = self.0.notify.send(row.scene_id.clone());
        Ok(changed)
    }

    pub(super) fn edit_event(&self, row: &EditRow, status: JobStatus, p: EditStep) {
        self.event(&row.scene_id, edit_event_json(row, status, &p));
    }

    /// A progress event of a running edit; dropped once the edit is cancelled (the check and
    /// the append are one transaction, so the stream never shows progress after `cancelled`).
    pub(super) fn edit_progress(&self, row: &EditRow, p: EditStep) {
        match self.0.store.append_edit_progress(&row.scene_id, &row.id, &edit_event_json(row, JobStatus::Running, &p)) {
            Ok(true) => {
                let _ = self.0.notify.send(row.scene_id.clone());
            }
            Ok(false) => {}
            Err(e) => eprintln!("zeroscene: storing an event of edit {}: {e}", row.id),
        }
    }

    fn scene_lock(&self, scene: &str) -> Arc<Mutex<()>> {
        match self.0.scene_locks.lock() {
            Ok(mut m) => Arc::clone(m.entry(scene.to_owned()).or_default()),
            Err(_) => Arc::new(Mutex::new(())),
        }
    }

    pub(super) fn run_edit(&self, id: &str) {
        self.0.queued.fetch_sub(1, Ordering::SeqCst);
        let token = self.0.tokens.lock().ok().and_then(|t| t.get(id).cloned()).unwrap_or_default();
        let finish = |jobs: &Jobs| {
            if let Ok(mut t) = jobs.0.tokens.lock() {
                t.remove(id);
            }
        };
        let row = match self.0.store.get_edit(id) {
            Ok(Some(r)) => r,
            _ => return finish(self),
        };
        if row.status != JobStatus::Queued || token.is_cancelled() {
            return finish(self);
        }
        let request: Result<EditJob, _> = serde_json::from_value(row.params.clone());
        let lock = request.as_ref().ok().filter(|r| r.changes_document()).map(|_| self.scene_lock(&row.scene_id));
        let _guard = lock.as_ref().and_then(|l| l.lock().ok());
        // Cancelled while waiting for the scene lock?
        if token.is_cancelled()
            || self.0.store.get_edit(id).ok().flatten().is_none_or(|r| r.status != JobStatus::Queued)
        {
            return finish(self);
        }
        if let Err(e) = self.0.store.set_edit_status(id, JobStatus::Running, None) {
            eprintln!("zeroscene: edit {id}: {e}");
        }
        self.run_edit_body(&row, &token, row.attempts + 1);
        finish(self);
    }

    /// Runs an edit whose row is already `running` (this node's worker, or a claim of shared
    /// jobs) and records how it ended; `attempt` counts this run.
    pub(super) fn run_edit_body(&self, row: &EditRow, token: &CancelToken, attempt: i64) {
        let request: Result<EditJob, _> = serde_json::from_value(row.params.clone());
        let id = row.id.as_str();
        let first = request.as_ref().map(|r| r.first_stage()).unwrap_or("edit");
        self.edit_progress(
            row,
            EditStep {
                stage: first.to_owned(),
                fraction: 0.0,
                message: format!("running (attempt {attempt})"),
                implementation: None,
                file: None,
            },
        );
        let outcome = match request {
            Ok(request) => {
                match std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| self.execute_edit(row, &request, token)))
                {
                    Ok(r) => r,
                    Err(_) => Err(EditJobError::Stored("the edit panicked; this is a bug".to_owned())),
                }
            }
            Err(e) => Err(EditJobError::Stored(format!("stored edit params: {e}"))),
        };
        let outcome = outcome.and_then(|done| match done {
            EditDone::Changes(changes, result) => self.apply_edit(row, *changes, &result, token),
            EditDone::Proposal(result) => self
                .finish_edit(row, JobStatus::Done, None, Some(&result), "proposal ready")
                .map_err(|e| EditJobError::Stored(e.to_string())),
        });
        match outcome {
            Ok(()) => {}
            Err(EditJobError::Cancelled) => {
                let _ = self.cancel_edit(id);
            }
            Err(e) => {
                if let Err(se) =
                    self.finish_edit(row, JobStatus::Failed, Some((&e.to_string(), e.code())), None, &e.to_string())
                {
                    eprintln!("zeroscene: edit {id}: {se}");
                }
            }
        }
    }

    /// Records the end of an edit and its event in one transaction (only if it still runs).
    fn finish_edit(
        &self,
        row: &EditRow,
        status: JobStatus,
        error: Option<(&str, &str)>,
        result: Option<&serde_json::Value>,
        message: &str,
    ) -> Result<(), StoreError> {
        let _guard = self.0.apply.lock().map_err(|_| StoreError::Poisoned)?;
        let _held = self.0.store.db().hold_lock(&apply_key(&row.scene_id))?;
        if self.0.store.get_edit(&row.id)?.is_none_or(|r| r.status != JobStatus::Running) {
            return Ok(());
        }
        let ev = edit_event_json(
            row,
            status,
            &EditStep {
                stage: "done".to_owned(),
                fraction: 1.0,
                message: message.to_owned(),
                implementation: None,
                file: None,
            },
        );
        self.0.store.commit(
            &row.scene_id,
            &Commit { edit: Some((&row.id, status, error, result)), event: Some(&ev), ..Default::default() },
        )?;
        let _ = self.0.notify.send(row.scene_id.clone());
        Ok(())
    }

    fn load_document(&self, scene: &str) -> Result<pipeline::SceneDocument, EditJobError> {
        let row = self
            .0
            .store
            .get(scene)
            .map_err(|e| EditJobError::Stored(e.to_string()))?
            .ok_or_else(|| EditJobError::Stored("the scene is gone".to_owned()))?;
        let doc = row
            .document
            .filter(|_| row.status == JobStatus::Done)
            .ok_or_else(|| EditJobError::Invalid("the scene is not done".to_owned()))?;
        serde_json::from_value(doc).map_err(|e| EditJobError::Stored(format!("stored document: {e}")))
    }

    fn read_scene_file(&self, scene: &str, name: &'static str) -> Result<Option<Vec<u8>>, EditJobError> {
        self.0.store.get_file(scene, name).map_err(|e| EditJobError::Stored(format!("reading {name}: {e}")))
    }

    /// The per-instance state of a finished scene.
    ///
    /// # Errors
    /// [`EditJobError::Stored`] when it is missing (scenes made before edits existed) or unreadable.
    pub fn scene_state(&self, scene: &str) -> Result<SceneState, EditJobError> {
        let row = self.0.store.scene_state(scene).map_err(|e| EditJobError::Stored(e.to_string()))?;
        let row = row.ok_or_else(|| {
            EditJobError::Stored(
                "this scene has no stored instances (it was made by an older server): create it again".to_owned(),
            )
        })?;
        SceneState::decode(&row)
    }

    fn execute_edit(&self, row: &EditRow, request: &EditJob, token: &CancelToken) -> Result<EditDone, EditJobError> {
        let scene = &row.scene_id;
        let doc = self.load_document(scene)?;
        let (w, h) = (doc.width, doc.height);
        // Fractions are reported non-decreasing (sub-steps may restart their own count).
        let high = Mutex::new(0.0f32);
        let progress = |mut p: EditStep| {
            if let Ok(mut h) = high.lock() {
                *h = h.max(p.fraction.clamp(0.0, 1.0));
                p.fraction = *h;
            }
            self.edit_progress(row, p)
        };
        if let EditJob::Texture { .. } = request {
            return self.execute_texture(row, request, &doc, token, &progress).map(EditDone::Proposal);
        }
        // A settle edit needs only the document (no photo, depth or instance state).
        if let EditJob::Settle { objects, supports } = request {
            let (mut changes, result) = settle::run_settle(
                &doc,
                objects.as_deref(),
                supports,
                self.0.config.pipeline.scene.physics.as_ref(),
                &progress,
            )?;
            changes.snapshot_objects = edits::objects_of(&doc, None);
            return Ok(EditDone::Changes(Box::new(changes), result));
        }
        let photo_png = self
            .read_scene_file(scene, AssetFile::Photo.file_name())?
            .ok_or_else(|| EditJobError::Stored("no stored photo".to_owned()))?;
        let photo = image::load_from_memory_with_format(&photo_png, image::ImageFormat::Png)
            .map_err(|e| EditJobError::Stored(e.to_string()))?
            .to_rgb8();
        let photo = pipeline::scene_stages::to_rgba(&photo);
        let depth = edits::load_depth(
            self.read_scene_file(scene, edits::DEPTH_F32_FILE)?.as_deref(),
            self.read_scene_file(scene, AssetFile::Depth.file_name())?.as_deref(),
            w,
            h,
        )?;
        let state = self.scene_state(scene)?;
        let uploaded_mesh = match request {
            EditJob::MeshUpload { .. } => Some(
                self.0
                    .store
                    .get_edit_file(scene, &row.id, edit_store::EDIT_INPUT_MESH)
                    .map_err(|e| EditJobError::Stored(format!("reading the uploaded mesh: {e}")))?
                    .ok_or_else(|| EditJobError::Stored("the uploaded mesh is missing".to_owned()))?,
            ),
            _ => None,
        };
        let input = edits::EditInput {
            doc: &doc,
            photo: &photo,
            depth: &depth,
            state: &state,
            models: &self.0.models,
            options: &self.0.config.pipeline.scene,
            cancel: token,
            uploaded_mesh,
        };
        let (changes, result) = edits::run_document_edit(request, &input, &progress)?;
        Ok(EditDone::Changes(Box::new(changes), result))
    }

    /// Applies an edit's changes to the current document, rewrites `scene.glb`, and records the
    /// document, the instance state, the edit's end and its event in one transaction.
    fn apply_edit(
        &self,
        row: &EditRow,
        mut changes: edits::EditChanges,
        result: &serde_json::Value,
        token: &CancelToken,
    ) -> Result<(), EditJobError> {
        let stored = |e: StoreError| EditJobError::Stored(e.to_string());
        let _guard = self.0.apply.lock().map_err(|_| EditJobError::Stored("lock poisoned".to_owned()))?;
        let _held = self.0.store.db().hold_lock(&apply_key(&row.scene_id)).map_err(stored)?;
        if token.is_cancelled()
            || self.0.store.get_edit(&row.id).map_err(stored)?.is_none_or(|r| r.status != JobStatus::Running)
        {
            return Err(EditJobError::Cancelled);
        }
        let mut doc = self.load_document(&row.scene_id)?;
        // Deletes and restores made while the edit ran win over the edit's snapshot.
        let current_state = self.scene_state(&row.scene_id).ok();
        edits::reconcile_with_current(&mut changes, &doc, current_state.as_ref());
        if let Some(name) = changes.keep_previous {
            let previous = serde_json::to_vec(&settle::previous_of(&doc, &changes))
                .map_err(|e| EditJobError::Stored(e.to_string()))?;
            self.write_edit_file(&row.scene_id, &row.id, name, &previous).map_err(stored)?;
        }
        edits::apply_changes(&mut doc, &changes);
        let glb = crate::export::export_document_glb(&doc).map_err(EditJobError::Stored)?;
        let state = changes.state.as_ref().map(SceneState::encode).transpose()?;
        let doc_json = serde_json::to_value(&doc).map_err(|e| EditJobError::Stored(e.to_string()))?;
        self.0.store.put_file(&row.scene_id, AssetFile::SceneGlb.file_name(), &glb).map_err(stored)?;
        // Instances changed (add, split, merge): points.ply's per-point instance ids follow, so
        // the browser's layout targets match the new objects.
        if let (Some(next), Some(camera)) = (changes.state.as_ref(), doc.scene.camera.as_ref()) {
            self.relabel_points(&row.scene_id, next, camera)?;
        }
        let ev = edit_event_json(
            row,
            JobStatus::Done,
            &EditStep {
                stage: "done".to_owned(),
                fraction: 1.0,
                message: "applied; scene.glb updated".to_owned(),
                implementation: None,
                file: None,
            },
        );
        self.0
            .store
            .commit(
                &row.scene_id,
                &Commit {
                    document: Some(&doc_json),
                    state: state.as_ref(),
                    edit: Some((&row.id, JobStatus::Done, None, Some(result))),
                    event: Some(&ev),
                    deleted: None,
                },
            )
            .map_err(stored)?;
        let _ = self.0.notify.send(row.scene_id.clone());
        Ok(())
    }

    /// Changes a finished scene's document synchronously (pose, name, texture accept or
    /// revert): `f` edits the document (and the instance state, when stored) and may return a
    /// new result for `edit`; then `scene.glb` is rewritten and everything committed at once.
    ///
    /// # Errors
    /// [`ModifyError::Rejected`] with `f`'s error; storage and export failures.
    pub fn modify_scene<E>(
        &self,
        scene: &str,
        edit: Option<&str>,
        f: impl FnOnce(&mut pipeline::SceneDocument, &mut Option<SceneState>) -> Result<Option<serde_json::Value>, E>,
    ) -> Result<pipeline::SceneDocument, ModifyError<E>> {
        self.change_scene(scene, edit, |doc, state| {
            f(doc, state).map(|result| SceneChange { result, ..Default::default() }).map_err(ModifyError::Rejected)
        })
    }

    /// `DELETE /api/scenes/{id}/objects/{object}`: the object's asset, instance entry and
    /// instance state leave the scene and are kept in `deleted_objects` (same transaction) for
    /// [`Jobs::restore_object`]; `scene.glb` is rewritten. A second delete of the same object
    /// replaces what was kept.
    ///
    /// # Errors
    /// [`deleted::ObjectError::Unknown`] when the scene has no such object; storage failures.
    pub fn delete_object(
        &self,
        scene: &str,
        object: &str,
    ) -> Result<pipeline::SceneDocument, ModifyError<deleted::ObjectError>> {
        self.change_scene(scene, None, |doc, state| {
            let taken = deleted::take_object(doc, state.as_mut(), object).ok_or_else(|| {
                ModifyError::Rejected(deleted::ObjectError::Unknown {
                    scene: scene.to_owned(),
                    object: object.to_owned(),
                })
            })?;
            let row = taken.encode().map_err(ModifyError::Edit)?;
            Ok(SceneChange {
                deleted: Some(edit_store::DeletedChange::Put { object: object.to_owned(), row }),
                ..Default::default()
            })
        })
    }

    /// `POST /api/scenes/{id}/objects/{object}/restore`: puts a deleted object back as it was
    /// (asset, instance entry, instance state), rewrites `scene.glb` and, when its instance came
    /// back, `points.ply`'s instance ids; the kept row goes in the same transaction.
    ///
    /// # Errors
    /// [`deleted::ObjectError::NotDeleted`] when nothing of that id is kept,
    /// [`deleted::ObjectError::Exists`] when the scene has that id; storage failures.
    pub fn restore_object(
        &self,
        scene: &str,
        object: &str,
    ) -> Result<pipeline::SceneDocument, ModifyError<deleted::ObjectError>> {
        self.change_scene(scene, None, |doc, state| {
            let exists = || {
                ModifyError::Rejected(deleted::ObjectError::Exists {
                    scene: scene.to_owned(),
                    object: object.to_owned(),
                })
            };
            let Some(row) = self.0.store.deleted_object(scene, object)? else {
                if doc.scene.assets.iter().any(|a| a.id == object) || doc.instances.iter().any(|i| i.object == object) {
                    return Err(exists());
                }
                return Err(ModifyError::Rejected(deleted::ObjectError::NotDeleted {
                    scene: scene.to_owned(),
                    object: object.to_owned(),
                }));
            };
            let kept = deleted::DeletedObject::decode(&row).map_err(ModifyError::Edit)?;
            let relabel_points = deleted::put_back(doc, state.as_mut(), &kept, scene).map_err(ModifyError::Rejected)?;
            Ok(SceneChange {
                deleted: Some(edit_store::DeletedChange::Remove(object.to_owned())),
                relabel_points,
                ..Default::default()
            })
        })
    }

    /// The one place where a finished scene's document changes synchronously: under the apply
    /// lock, `f` changes the document and instance state; then `scene.glb` (and `points.ply`
    /// when asked) is rewritten and document, state, edit result and deleted-object change are
    /// committed in one transaction.
    fn change_scene<E>(
        &self,
        scene: &str,
        edit: Option<&str>,
        f: impl FnOnce(&mut pipeline::SceneDocument, &mut Option<SceneState>) -> Result<SceneChange, ModifyError<E>>,
    ) -> Result<pipeline::SceneDocument, ModifyError<E>> {
        let _guard = self.0.apply.lock().map_err(|_| StoreError::Poisoned)?;
        let _held = self.0.store.db().hold_lock(&apply_key(scene))?;
        let mut doc = self.load_document(scene).map_err(ModifyError::Edit)?;
        let mut state =
            self.0.store.scene_state(scene)?.map(|r| SceneState::decode(&r)).transpose().map_err(ModifyError::Edit)?;
        let before_state = state.clone();
        let change = f(&mut doc, &mut state)?;
        let glb = crate::export::export_document_glb(&doc).map_err(|e| ModifyError::Edit(EditJobError::Stored(e)))?;
        let encoded = if state != before_state {
            state.as_ref().map(SceneState::encode).transpose().map_err(ModifyError::Edit)?
        } else {
            None
        };
        let doc_json = serde_json::to_value(&doc).map_err(StoreError::Json)?;
        self.0.store.put_file(scene, AssetFile::SceneGlb.file_name(), &glb)?;
        if let (true, Some(next), Some(camera)) = (change.relabel_points, state.as_ref(), doc.scene.camera.as_ref()) {
            self.relabel_points(scene, next, camera).map_err(ModifyError::Edit)?;
        }
        let edit_update = match (edit, change.result.as_ref()) {
            (Some(id), Some(r)) => {
                let row = self.0.store.get_edit(id)?;
                row.map(|row| (row.status, r)).map(|(status, r)| (id, status, r))
            }
            _ => None,
        };
        self.0.store.commit(
            scene,
            &Commit {
                document: Some(&doc_json),
                state: encoded.as_ref(),
                edit: edit_update.map(|(id, status, r)| (id, status, None, Some(r))),
                event: None,
                deleted: change.deleted.as_ref(),
            },
        )?;
        Ok(doc)
    }

    /// Rewrites `points.ply`'s per-point instance ids from `state`'s masks (the browser's layout
    /// targets follow the objects), when the scene has the file.
    fn relabel_points(
        &self,
        scene: &str,
        state: &SceneState,
        camera: &zeroscene_core::geom::camera::PinholeCamera,
    ) -> Result<(), EditJobError> {
        let stored = |e: StoreError| EditJobError::Stored(e.to_string());
        if let Some(ply) = self.read_scene_file(scene, AssetFile::PointCloud.file_name())? {
            let masks: Vec<(u32, &zeroscene_core::geom::image2d::Mask)> =
                state.instances.iter().map(|i| (i.id, &i.mask)).collect();
            let relabelled = pipeline::pointcloud::relabel_ply(&ply, camera, &masks)
                .map_err(|e| EditJobError::Stored(format!("points.ply: {e}")))?;
            self.0.store.put_file(scene, AssetFile::PointCloud.file_name(), &relabelled).map_err(stored)?;
        }
        Ok(())
    }
}

/// The database lock (shared jobs: across nodes) held while a scene's document is read, changed
/// and written back.
fn apply_key(scene: &str) -> String {
    format!("apply:{scene}")
}

/// What a synchronous change of a document commits besides the document and state.
#[derive(Default)]
struct SceneChange {
    /// New result of the edit named (texture accept or revert).
    result: Option<serde_json::Value>,
    /// A deleted object kept or forgotten.
    deleted: Option<edit_store::DeletedChange>,
    /// Rewrite `points.ply`'s instance ids from the new state.
    relabel_points: bool,
}

impl Jobs {
    /// Writes a file into an edit's folder (name validated).
    ///
    /// # Errors
    /// [`StoreError`] for a bad name or a failed write.
    pub fn write_edit_file(&self, scene: &str, edit: &str, name: &str, bytes: &[u8]) -> Result<(), StoreError> {
        self.0.store.put_edit_file(scene, edit, name, bytes)
    }

    /// Reads a file of an edit's folder (name validated).
    ///
    /// # Errors
    /// [`StoreError`] for a bad name or a failed read.
    pub fn read_edit_file(&self, scene: &str, edit: &str, name: &str) -> Result<Vec<u8>, StoreError> {
        self.0.store.get_edit_file(scene, edit, name)?.ok_or_else(|| StoreError::Io {
            path: format!("{scene}/edits/{edit}/{name}").into(),
            source: std::io::Error::from(std::io::ErrorKind::NotFound),
        })
    }

    fn execute_texture(
        &self,
        row: &EditRow,
        request: &EditJob,
        doc: &pipeline::SceneDocument,
        token: &CancelToken,
        progress: &(dyn Fn(EditStep) + Sync),
    ) -> Result<serde_json::Value, EditJobError> {
        use crate::pipeline::texture_edit::{run_texture_edit, TextureEditEvent, TextureEditParams};
        let EditJob::Texture { object, prompt, seed, views, texture_size, view_images } = request else {
            return Err(EditJobError::Invalid("not a texture edit".to_owned()));
        };
        let asset = doc
            .scene
            .assets
            .iter()
            .find(|a| &a.id == object)
            .ok_or_else(|| EditJobError::Invalid(format!("no object `{object}` in the scene")))?;
        let scene = row.scene_id.as_str();
        // The user's view pictures, stored by the route (fitted to the view).
        let mut given = Vec::with_capacity(view_images.len());
        for &k in view_images {
            let name = crate::pipeline::texture_edit::input_view_file_name(k);
            let bytes = self
                .read_edit_file(scene, &row.id, &name)
                .map_err(|e| EditJobError::Stored(format!("the picture for view {k}: {e}")))?;
            let image = zeroscene_core::texturing::decode_view_image(&bytes)
                .map_err(|e| EditJobError::Stored(format!("{name}: {e}")))?;
            given.push(zeroscene_core::texturing::GivenView { view_index: k, image });
        }
        let params = TextureEditParams {
            prompt: prompt.clone(),
            seed: *seed,
            views: *views,
            texture_size: *texture_size,
            view_images: given,
        };
        let mut write_error: Option<StoreError> = None;
        let mut on_event = |e: TextureEditEvent| {
            let file = match e.file {
                Some((name, bytes)) => match self.write_edit_file(scene, &row.id, &name, &bytes) {
                    Ok(()) => Some(name),
                    Err(err) => {
                        write_error.get_or_insert(err);
                        None
                    }
                },
                None => None,
            };
            progress(EditStep {
                stage: e.stage,
                fraction: e.fraction,
                message: e.message,
                implementation: e.implementation,
                file,
            });
        };
        let out = run_texture_edit(
            &self.0.models,
            asset,
            &params,
            token,
            self.0.config.pipeline.gpu.as_deref(),
            &mut on_event,
        )
        .map_err(|e| match e {
            PipelineError::Cancelled => EditJobError::Cancelled,
            other => EditJobError::Texture(other.to_string()),
        })?;
        if let Some(e) = write_error {
            return Err(EditJobError::Stored(e.to_string()));
        }
        for (name, bytes) in &out.files {
            self.write_edit_file(scene, &row.id, name, bytes).map_err(|e| EditJobError::Stored(e.to_string()))?;
        }
        let mesh = serde_json::to_vec(&out.mesh).map_err(|e| EditJobError::Stored(e.to_string()))?;
        self.write_edit_file(scene, &row.id, PROPOSED_MESH_FILE, &mesh)
            .map_err(|e| EditJobError::Stored(e.to_string()))?;
        Ok(out.result)
    }
}
