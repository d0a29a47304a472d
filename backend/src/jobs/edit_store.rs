//! The edit side of the store: the `edits` table's rows, the per-instance scene state and the
//! deleted objects kept for restore, and the one transaction ([`Store::commit`]) that writes a
//! document change with its edit row and event.

use super::db::{vals, Row, Tx};
use super::store::*;
use zeroscene_api::events::EditsActivity;

/// One row of the `edits` table: an edit job of a finished scene.
#[derive(Debug, Clone, PartialEq)]
pub struct EditRow {
    pub id: String,
    pub scene_id: String,
    pub kind: String,
    pub params: serde_json::Value,
    pub status: JobStatus,
    pub error: Option<String>,
    pub error_code: Option<String>,
    pub result: Option<serde_json::Value>,
    pub attempts: i64,
    pub created_ms: i64,
    pub updated_ms: i64,
}

impl EditRow {
    /// The row's kind (`None` for a name outside the contract).
    pub fn edit_kind(&self) -> Option<zeroscene_api::EditKind> {
        zeroscene_api::EditKind::parse(&self.kind)
    }

    /// The row as the API shows it.
    ///
    /// # Errors
    /// [`StoreError::Json`] when the stored kind or result is not the contract's.
    pub fn to_api(&self) -> Result<zeroscene_api::EditRecord, StoreError> {
        let kind = zeroscene_api::EditKind::parse(&self.kind).ok_or_else(|| {
            <serde_json::Error as serde::de::Error>::custom(format!("unknown edit kind `{}`", self.kind))
        })?;
        Ok(zeroscene_api::EditRecord {
            edit: self.id.clone(),
            kind,
            status: self.status,
            error: self.error.clone(),
            code: self.error_code.clone(),
            result: self.result.clone().map(serde_json::from_value).transpose()?,
            attempts: self.attempts,
            created_ms: self.created_ms,
            updated_ms: self.updated_ms,
        })
    }
}

/// The per-instance state of a scene that edits start from: the label image (16-bit PNG, pixel
/// = instance id, 0 = none) and the instances' metadata.
#[derive(Debug, Clone, PartialEq)]
pub struct SceneStateRow {
    pub labels_png: Vec<u8>,
    pub meta: serde_json::Value,
}

/// What a `DELETE` of an object removed, kept so that it can be restored (`deleted_objects`
/// table): `data` is [`super::deleted::DeletedObject`]'s JSON, `mask_png` its instance mask.
#[derive(Debug, Clone, PartialEq)]
pub struct DeletedRow {
    pub data: serde_json::Value,
    pub mask_png: Option<Vec<u8>>,
}

/// A change of a scene's deleted objects, committed with the document.
#[derive(Debug, Clone, PartialEq)]
pub enum DeletedChange {
    /// `object` was deleted: keep (or replace) its row.
    Put { object: String, row: DeletedRow },
    /// `object` was restored: forget its row.
    Remove(String),
}

/// An edit row update: (edit id, status, error (message, code), result).
pub type EditUpdate<'a> = (&'a str, JobStatus, Option<(&'a str, &'a str)>, Option<&'a serde_json::Value>);

/// What [`Store::commit`] writes in one transaction.
#[derive(Debug, Default)]
pub struct Commit<'a> {
    /// New scene document.
    pub document: Option<&'a serde_json::Value>,
    /// New per-instance state.
    pub state: Option<&'a SceneStateRow>,
    /// Edit row update: (edit id, status, error (message, code), result).
    pub edit: Option<EditUpdate<'a>>,
    /// Event appended to the scene's stream.
    pub event: Option<&'a serde_json::Value>,
    /// A deleted object kept or forgotten.
    pub deleted: Option<&'a DeletedChange>,
}

pub(super) const EDIT_COLUMNS: &str =
    "id, scene_id, kind, params, status, error, error_code, result, attempts, created_ms, updated_ms";

pub(super) fn edit_from_row(r: &Row) -> Result<EditRow, StoreError> {
    Ok(EditRow {
        id: r.text(0)?,
        scene_id: r.text(1)?,
        kind: r.text(2)?,
        params: serde_json::from_str(&r.text(3)?)?,
        status: parse_status(&r.text(4)?),
        error: r.opt_text(5)?,
        error_code: r.opt_text(6)?,
        result: r.opt_text(7)?.map(|t| serde_json::from_str(&t)).transpose()?,
        attempts: r.i64(8)?,
        created_ms: r.i64(9)?,
        updated_ms: r.i64(10)?,
    })
}

const ACTIVE_EDITS_OF_SCENE: &str =
    "SELECT COUNT(*) FROM edits WHERE scene_id = ?1 AND status IN ('queued', 'running')";

/// When the last active edit of a scene has ended: the scene's status event again (`done`), in
/// the same transaction as the edit's last event, so a stream that ends there has seen it.
pub(super) fn status_if_idle_tx(tx: &mut dyn Tx, scene: &str) -> Result<(), StoreError> {
    let active = tx.query_i64(ACTIVE_EDITS_OF_SCENE, &vals![scene])?;
    let status =
        tx.query_opt("SELECT status FROM jobs WHERE id = ?1", &vals![scene])?.map(|r| r.text(0)).transpose()?;
    if active == 0 {
        if let Some(status) = status {
            append_event_tx(tx, scene, &edits_activity_event(parse_status(&status), EditsActivity::Idle))?;
        }
    }
    Ok(())
}

impl Store {
    /// Appends a progress event of edit `edit` to its scene's stream only while the edit is
    /// queued or running (in one transaction with that check, so no progress follows its
    /// cancellation); returns whether it was appended.
    ///
    /// # Errors
    /// [`StoreError`] on database failure.
    pub fn append_edit_progress(&self, scene: &str, edit: &str, data: &serde_json::Value) -> Result<bool, StoreError> {
        let (scene, edit, data) = (scene.to_owned(), edit.to_owned(), data.clone());
        self.db().run(move |tx| {
            // The edit's row first: a cancel on another node waits for this append, or wins.
            tx.lock(&scene)?;
            let active = tx.query_i64(
                "SELECT COUNT(*) FROM edits WHERE id = ?1 AND status IN ('queued', 'running')",
                &vals![edit],
            )?;
            if active == 0 {
                return Ok(false);
            }
            append_event_tx(tx, &scene, &data)?;
            Ok(true)
        })
    }

    /// The key of a file of an edit: `<job>/edits/<edit>/<name>`; `name` must pass
    /// [`is_valid_edit_file_name`] (or be `input-mesh.bin`).
    ///
    /// # Errors
    /// [`StoreError::BadId`] for invalid ids or names.
    pub fn edit_file_key(&self, scene: &str, edit: &str, name: &str) -> Result<String, StoreError> {
        if !(is_valid_edit_file_name(name) || name == EDIT_INPUT_MESH) || !is_valid_id(edit) || !is_valid_id(scene) {
            return Err(StoreError::BadId);
        }
        Ok(format!("{scene}/edits/{edit}/{name}"))
    }

    /// Writes a file of an edit.
    ///
    /// # Errors
    /// [`StoreError`] for invalid ids or names, or a failed write.
    pub fn put_edit_file(&self, scene: &str, edit: &str, name: &str, bytes: &[u8]) -> Result<(), StoreError> {
        self.files().put(&self.edit_file_key(scene, edit, name)?, bytes)
    }

    /// A file of an edit; `None` when it does not exist.
    ///
    /// # Errors
    /// [`StoreError`] for invalid ids or names, or a failed read.
    pub fn get_edit_file(&self, scene: &str, edit: &str, name: &str) -> Result<Option<Vec<u8>>, StoreError> {
        self.files().get(&self.edit_file_key(scene, edit, name)?)
    }

    /// Inserts a queued edit of `scene` and the event `queued(row)` makes of its row (if any), in
    /// one transaction (a worker woken by its notice cannot put `running` before `queued`).
    ///
    /// # Errors
    /// [`StoreError`] on database failure.
    pub fn insert_edit(
        &self,
        id: &str,
        scene: &str,
        kind: &str,
        params: &serde_json::Value,
        queued: impl Fn(&EditRow) -> Option<serde_json::Value> + Send + 'static,
    ) -> Result<(), StoreError> {
        let p = vals![id, scene, kind, serde_json::to_string(params)?, now_ms()];
        let (id, scene) = (id.to_owned(), scene.to_owned());
        self.db().run(move |tx| {
            tx.lock(&scene)?;
            let active = tx.query_i64(ACTIVE_EDITS_OF_SCENE, &vals![&scene])?;
            tx.exec(
                "INSERT INTO edits (id, scene_id, kind, params, status, created_ms, updated_ms) VALUES (?1, ?2, ?3, ?4, 'queued', ?5, ?5)",
                &p,
            )?;
            // The scene reads `running` while it has edits: say so on its stream when it starts.
            if active == 0 {
                append_event_tx(tx, &scene, &edits_activity_event(JobStatus::Running, EditsActivity::Active))?;
            }
            let row = tx.query_opt(&format!("SELECT {EDIT_COLUMNS} FROM edits WHERE id = ?1"), &vals![&id])?;
            if let Some(event) = row.as_ref().map(edit_from_row).transpose()?.as_ref().and_then(&queued) {
                append_event_tx(tx, &scene, &event)?;
            }
            tx.notify(WORK_CHANNEL, "edit")
        })
    }

    /// # Errors
    /// [`StoreError`] on database failure.
    pub fn get_edit(&self, id: &str) -> Result<Option<EditRow>, StoreError> {
        if !is_valid_id(id) {
            return Ok(None);
        }
        let id = id.to_owned();
        let row = self
            .db()
            .run(move |tx| tx.query_opt(&format!("SELECT {EDIT_COLUMNS} FROM edits WHERE id = ?1"), &vals![id]))?;
        row.as_ref().map(edit_from_row).transpose()
    }

    /// Every edit of a scene, oldest first.
    ///
    /// # Errors
    /// [`StoreError`] on database failure.
    pub fn edits_of(&self, scene: &str) -> Result<Vec<EditRow>, StoreError> {
        let (scene, order) = (scene.to_owned(), self.db().dialect().insertion_order());
        let rows = self.db().run(move |tx| {
            tx.query(
                &format!("SELECT {EDIT_COLUMNS} FROM edits WHERE scene_id = ?1 ORDER BY created_ms, {order}"),
                &vals![scene],
            )
        })?;
        rows.iter().map(edit_from_row).collect()
    }

    /// True while the scene has a queued or running edit.
    ///
    /// # Errors
    /// [`StoreError`] on database failure.
    pub fn has_active_edits(&self, scene: &str) -> Result<bool, StoreError> {
        let scene = scene.to_owned();
        Ok(self.db().run(move |tx| tx.query_i64(ACTIVE_EDITS_OF_SCENE, &vals![scene]))? > 0)
    }

    /// Edit ids with the given status, oldest first.
    ///
    /// # Errors
    /// [`StoreError`] on database failure.
    pub fn edit_ids_with_status(&self, status: JobStatus) -> Result<Vec<String>, StoreError> {
        let order = self.db().dialect().insertion_order();
        let rows = self.db().run(move |tx| {
            tx.query(
                &format!("SELECT id FROM edits WHERE status = ?1 ORDER BY created_ms, {order}"),
                &vals![status.as_str()],
            )
        })?;
        rows.iter().map(|r| r.text(0)).collect()
    }

    /// Sets an edit's status (a move to `running` counts an attempt).
    ///
    /// # Errors
    /// [`StoreError`] on database failure.
    pub fn set_edit_status(&self, id: &str, status: JobStatus, error: Option<(&str, &str)>) -> Result<(), StoreError> {
        let p = vals![id, status.as_str(), now_ms(), error.map(|e| e.0.to_owned()), error.map(|e| e.1.to_owned())];
        self.db().run(move |tx| {
            tx.exec(
                "UPDATE edits SET status = ?2, updated_ms = ?3, error = ?4, error_code = ?5,
                    attempts = attempts + (CASE WHEN ?2 = 'running' THEN 1 ELSE 0 END) WHERE id = ?1",
                &p,
            )
        })?;
        Ok(())
    }

    /// Marks a queued or running edit cancelled (appending `event` in the same transaction);
    /// returns false when it had already finished.
    ///
    /// # Errors
    /// [`StoreError`] on database failure.
    pub fn cancel_edit(&self, id: &str, scene: &str, event: &serde_json::Value) -> Result<bool, StoreError> {
        let (id, scene, event) = (id.to_owned(), scene.to_owned(), event.clone());
        self.db().run(move |tx| {
            tx.lock(&scene)?;
            let n = tx.exec(
                "UPDATE edits SET status = 'cancelled', updated_ms = ?2, error = 'cancelled by the client', error_code = 'cancelled'
                 WHERE id = ?1 AND status IN ('queued', 'running')",
                &vals![id, now_ms()],
            )?;
            if n > 0 {
                append_event_tx(tx, &scene, &event)?;
                status_if_idle_tx(tx, &scene)?;
            }
            Ok(n > 0)
        })
    }

    /// Writes a scene's document, per-instance state, an edit's outcome and an event in ONE
    /// transaction (all or nothing).
    ///
    /// # Errors
    /// [`StoreError`] on database failure.
    pub fn commit(&self, scene: &str, c: &Commit<'_>) -> Result<(), StoreError> {
        let scene = scene.to_owned();
        let now = now_ms();
        let document = c.document.map(serde_json::to_string).transpose()?;
        let state = c
            .state
            .map(|s| Ok::<_, StoreError>((s.labels_png.clone(), serde_json::to_string(&s.meta)?)))
            .transpose()?;
        let edit = c
            .edit
            .map(|(id, status, error, result)| {
                Ok::<_, StoreError>((
                    id.to_owned(),
                    status,
                    error.map(|e| (e.0.to_owned(), e.1.to_owned())),
                    result.map(serde_json::to_string).transpose()?,
                ))
            })
            .transpose()?;
        let deleted = match c.deleted {
            Some(DeletedChange::Put { object, row }) => {
                Some((object.clone(), Some((serde_json::to_string(&row.data)?, row.mask_png.clone()))))
            }
            Some(DeletedChange::Remove(object)) => Some((object.clone(), None)),
            None => None,
        };
        let event = c.event.cloned();
        self.db().run(move |tx| {
            tx.lock(&scene)?;
            if let Some(doc) = document.clone() {
                tx.exec("UPDATE jobs SET document = ?2, updated_ms = ?3 WHERE id = ?1", &vals![&scene, doc, now])?;
            }
            if let Some((labels, meta)) = state.clone() {
                tx.exec(
                    "INSERT INTO scene_state (scene_id, labels, meta) VALUES (?1, ?2, ?3)
                     ON CONFLICT(scene_id) DO UPDATE SET labels = excluded.labels, meta = excluded.meta",
                    &vals![&scene, labels, meta],
                )?;
            }
            let terminal = edit.as_ref().is_some_and(|e| e.1.is_terminal());
            if let Some((id, status, error, result)) = edit.clone() {
                let (message, code) = error.map_or((None, None), |(m, c)| (Some(m), Some(c)));
                tx.exec(
                    "UPDATE edits SET status = ?2, updated_ms = ?3, error = ?4, error_code = ?5, result = COALESCE(?6, result) WHERE id = ?1",
                    &vals![id, status.as_str(), now, message, code, result],
                )?;
            }
            match deleted.clone() {
                Some((object, Some((data, mask)))) => {
                    tx.exec(
                        "INSERT INTO deleted_objects (scene_id, object, data, mask, deleted_ms) VALUES (?1, ?2, ?3, ?4, ?5)
                         ON CONFLICT(scene_id, object) DO UPDATE SET data = excluded.data, mask = excluded.mask, deleted_ms = excluded.deleted_ms",
                        &vals![&scene, object, data, mask, now],
                    )?;
                }
                Some((object, None)) => {
                    tx.exec("DELETE FROM deleted_objects WHERE scene_id = ?1 AND object = ?2", &vals![&scene, object])?;
                }
                None => {}
            }
            if let Some(ev) = &event {
                append_event_tx(tx, &scene, ev)?;
            }
            if terminal {
                status_if_idle_tx(tx, &scene)?;
            }
            Ok(())
        })
    }

    /// The per-instance state of a scene, if stored.
    ///
    /// # Errors
    /// [`StoreError`] on database failure.
    pub fn scene_state(&self, scene: &str) -> Result<Option<SceneStateRow>, StoreError> {
        let scene = scene.to_owned();
        let row = self
            .db()
            .run(move |tx| tx.query_opt("SELECT labels, meta FROM scene_state WHERE scene_id = ?1", &vals![scene]))?;
        row.map(|r| {
            Ok(SceneStateRow {
                labels_png: r.opt_blob(0)?.unwrap_or_default(),
                meta: serde_json::from_str(&r.text(1)?)?,
            })
        })
        .transpose()
    }

    /// What the `DELETE` of `object` removed from `scene`, while it is not restored.
    ///
    /// # Errors
    /// [`StoreError`] on database failure.
    pub fn deleted_object(&self, scene: &str, object: &str) -> Result<Option<DeletedRow>, StoreError> {
        let p = vals![scene, object];
        let row = self.db().run(move |tx| {
            tx.query_opt("SELECT data, mask FROM deleted_objects WHERE scene_id = ?1 AND object = ?2", &p)
        })?;
        row.map(|r| Ok(DeletedRow { data: serde_json::from_str(&r.text(0)?)?, mask_png: r.opt_blob(1)? })).transpose()
    }
}

/// Internal file of a mesh-upload edit (never served).
pub const EDIT_INPUT_MESH: &str = "input-mesh.bin";

/// File names an edit may serve: `^[a-z0-9][a-z0-9_-]{0,63}\.(png|json|glb)$`.
pub fn is_valid_edit_file_name(name: &str) -> bool {
    let Some((stem, ext)) = name.rsplit_once('.') else { return false };
    let mut bytes = stem.bytes();
    let first_ok = bytes.next().is_some_and(|b| b.is_ascii_lowercase() || b.is_ascii_digit());
    first_ok
        && stem.len() <= 64
        && bytes.all(|b| b.is_ascii_lowercase() || b.is_ascii_digit() || b == b'_' || b == b'-')
        && matches!(ext, "png" | "json" | "glb")
}
