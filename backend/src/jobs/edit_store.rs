//! The edit side of the store: the `edits` table's rows, the per-instance scene state and the
//! deleted objects kept for restore, and the one transaction ([`Store::commit`]) that writes a
//! document change with its edit row and event.

use std::path::PathBuf;

use rusqlite::{params, OptionalExtension};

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

const EDIT_COLUMNS: &str =
    "id, scene_id, kind, params, status, error, error_code, result, attempts, created_ms, updated_ms";

fn edit_from_row(r: &rusqlite::Row<'_>) -> rusqlite::Result<(EditRow, String, String, Option<String>)> {
    let status: String = r.get(4)?;
    let params: String = r.get(3)?;
    let result: Option<String> = r.get(7)?;
    Ok((
        EditRow {
            id: r.get(0)?,
            scene_id: r.get(1)?,
            kind: r.get(2)?,
            params: serde_json::Value::Null,
            status: parse_status(&status),
            error: r.get(5)?,
            error_code: r.get(6)?,
            result: None,
            attempts: r.get(8)?,
            created_ms: r.get(9)?,
            updated_ms: r.get(10)?,
        },
        status,
        params,
        result,
    ))
}

fn finish_edit_row(t: (EditRow, String, String, Option<String>)) -> Result<EditRow, StoreError> {
    let (mut row, _, params, result) = t;
    row.params = serde_json::from_str(&params)?;
    row.result = result.map(|r| serde_json::from_str(&r)).transpose()?;
    Ok(row)
}

fn append_event_tx(tx: &rusqlite::Transaction<'_>, id: &str, data: &serde_json::Value) -> Result<i64, StoreError> {
    let seq: i64 =
        tx.query_row("SELECT COALESCE(MAX(seq), 0) + 1 FROM events WHERE job_id = ?1", params![id], |r| r.get(0))?;
    tx.execute(
        "INSERT INTO events (job_id, seq, data) VALUES (?1, ?2, ?3)",
        params![id, seq, serde_json::to_string(data)?],
    )?;
    Ok(seq)
}

/// When the last active edit of a scene has ended: the scene's status event again (`done`), in
/// the same transaction as the edit's last event, so a stream that ends there has seen it.
fn status_if_idle_tx(tx: &rusqlite::Transaction<'_>, scene: &str) -> Result<(), StoreError> {
    let active: i64 = tx.query_row(
        "SELECT COUNT(*) FROM edits WHERE scene_id = ?1 AND status IN ('queued', 'running')",
        params![scene],
        |r| r.get(0),
    )?;
    let status: Option<String> =
        tx.query_row("SELECT status FROM jobs WHERE id = ?1", params![scene], |r| r.get(0)).optional()?;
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
        let mut conn = self.conn()?;
        let tx = conn.transaction()?;
        let active: i64 = tx.query_row(
            "SELECT COUNT(*) FROM edits WHERE id = ?1 AND status IN ('queued', 'running')",
            params![edit],
            |r| r.get(0),
        )?;
        if active == 0 {
            return Ok(false);
        }
        append_event_tx(&tx, scene, data)?;
        tx.commit()?;
        Ok(true)
    }

    /// Folder of an edit: `<job folder>/edits/<edit>`.
    ///
    /// # Errors
    /// [`StoreError::BadId`] for an invalid scene or edit id.
    pub fn edit_dir(&self, scene: &str, edit: &str) -> Result<PathBuf, StoreError> {
        if !is_valid_id(edit) {
            return Err(StoreError::BadId);
        }
        Ok(self.job_dir(scene)?.join("edits").join(edit))
    }

    /// Path of a file of an edit; `name` must pass [`is_valid_edit_file_name`] (or be `input-mesh.bin`).
    ///
    /// # Errors
    /// [`StoreError::BadId`] for invalid ids or names.
    pub fn edit_file_path(&self, scene: &str, edit: &str, name: &str) -> Result<PathBuf, StoreError> {
        if !(is_valid_edit_file_name(name) || name == EDIT_INPUT_MESH) {
            return Err(StoreError::BadId);
        }
        Ok(self.edit_dir(scene, edit)?.join(name))
    }

    /// Inserts a queued edit of `scene`.
    ///
    /// # Errors
    /// [`StoreError`] on database failure.
    pub fn insert_edit(&self, id: &str, scene: &str, kind: &str, params: &serde_json::Value) -> Result<(), StoreError> {
        let now = now_ms();
        let mut conn = self.conn()?;
        let tx = conn.transaction()?;
        let active: i64 = tx.query_row(
            "SELECT COUNT(*) FROM edits WHERE scene_id = ?1 AND status IN ('queued', 'running')",
            params![scene],
            |r| r.get(0),
        )?;
        tx.execute(
            "INSERT INTO edits (id, scene_id, kind, params, status, created_ms, updated_ms) VALUES (?1, ?2, ?3, ?4, 'queued', ?5, ?5)",
            params![id, scene, kind, serde_json::to_string(params)?, now],
        )?;
        // The scene reads `running` while it has edits: say so on its stream when it starts.
        if active == 0 {
            append_event_tx(&tx, scene, &edits_activity_event(JobStatus::Running, EditsActivity::Active))?;
        }
        tx.commit()?;
        Ok(())
    }

    /// # Errors
    /// [`StoreError`] on database failure.
    pub fn get_edit(&self, id: &str) -> Result<Option<EditRow>, StoreError> {
        if !is_valid_id(id) {
            return Ok(None);
        }
        let conn = self.conn()?;
        let row = conn
            .query_row(&format!("SELECT {EDIT_COLUMNS} FROM edits WHERE id = ?1"), params![id], edit_from_row)
            .optional()?;
        drop(conn);
        row.map(finish_edit_row).transpose()
    }

    /// Every edit of a scene, oldest first.
    ///
    /// # Errors
    /// [`StoreError`] on database failure.
    pub fn edits_of(&self, scene: &str) -> Result<Vec<EditRow>, StoreError> {
        let conn = self.conn()?;
        let mut stmt = conn.prepare_cached(&format!(
            "SELECT {EDIT_COLUMNS} FROM edits WHERE scene_id = ?1 ORDER BY created_ms, rowid"
        ))?;
        let rows = stmt.query_map(params![scene], edit_from_row)?.collect::<Result<Vec<_>, _>>()?;
        drop(stmt);
        drop(conn);
        rows.into_iter().map(finish_edit_row).collect()
    }

    /// True while the scene has a queued or running edit.
    ///
    /// # Errors
    /// [`StoreError`] on database failure.
    pub fn has_active_edits(&self, scene: &str) -> Result<bool, StoreError> {
        let n: i64 = self.conn()?.query_row(
            "SELECT COUNT(*) FROM edits WHERE scene_id = ?1 AND status IN ('queued', 'running')",
            params![scene],
            |r| r.get(0),
        )?;
        Ok(n > 0)
    }

    /// Edit ids with the given status, oldest first.
    ///
    /// # Errors
    /// [`StoreError`] on database failure.
    pub fn edit_ids_with_status(&self, status: JobStatus) -> Result<Vec<String>, StoreError> {
        let conn = self.conn()?;
        let mut stmt = conn.prepare("SELECT id FROM edits WHERE status = ?1 ORDER BY created_ms, rowid")?;
        let ids =
            stmt.query_map(params![status.as_str()], |r| r.get::<_, String>(0))?.collect::<Result<Vec<_>, _>>()?;
        Ok(ids)
    }

    /// Sets an edit's status (a move to `running` counts an attempt).
    ///
    /// # Errors
    /// [`StoreError`] on database failure.
    pub fn set_edit_status(&self, id: &str, status: JobStatus, error: Option<(&str, &str)>) -> Result<(), StoreError> {
        self.conn()?.execute(
            "UPDATE edits SET status = ?2, updated_ms = ?3, error = ?4, error_code = ?5,
                attempts = attempts + (CASE WHEN ?2 = 'running' THEN 1 ELSE 0 END) WHERE id = ?1",
            params![id, status.as_str(), now_ms(), error.map(|e| e.0), error.map(|e| e.1)],
        )?;
        Ok(())
    }

    /// Marks a queued or running edit cancelled (appending `event` in the same transaction);
    /// returns false when it had already finished.
    ///
    /// # Errors
    /// [`StoreError`] on database failure.
    pub fn cancel_edit(&self, id: &str, scene: &str, event: &serde_json::Value) -> Result<bool, StoreError> {
        let mut conn = self.conn()?;
        let tx = conn.transaction()?;
        let n = tx.execute(
            "UPDATE edits SET status = 'cancelled', updated_ms = ?2, error = 'cancelled by the client', error_code = 'cancelled'
             WHERE id = ?1 AND status IN ('queued', 'running')",
            params![id, now_ms()],
        )?;
        if n > 0 {
            append_event_tx(&tx, scene, event)?;
            status_if_idle_tx(&tx, scene)?;
        }
        tx.commit()?;
        Ok(n > 0)
    }

    /// Writes a scene's document, per-instance state, an edit's outcome and an event in ONE
    /// transaction (all or nothing).
    ///
    /// # Errors
    /// [`StoreError`] on database failure.
    pub fn commit(&self, scene: &str, c: &Commit<'_>) -> Result<(), StoreError> {
        let mut conn = self.conn()?;
        let tx = conn.transaction()?;
        let now = now_ms();
        if let Some(doc) = c.document {
            tx.execute(
                "UPDATE jobs SET document = ?2, updated_ms = ?3 WHERE id = ?1",
                params![scene, serde_json::to_string(doc)?, now],
            )?;
        }
        if let Some(s) = c.state {
            tx.execute(
                "INSERT INTO scene_state (scene_id, labels, meta) VALUES (?1, ?2, ?3)
                 ON CONFLICT(scene_id) DO UPDATE SET labels = excluded.labels, meta = excluded.meta",
                params![scene, s.labels_png, serde_json::to_string(&s.meta)?],
            )?;
        }
        if let Some((id, status, error, result)) = c.edit {
            let result = result.map(serde_json::to_string).transpose()?;
            tx.execute(
                "UPDATE edits SET status = ?2, updated_ms = ?3, error = ?4, error_code = ?5, result = COALESCE(?6, result) WHERE id = ?1",
                params![id, status.as_str(), now, error.map(|e| e.0), error.map(|e| e.1), result],
            )?;
        }
        match c.deleted {
            Some(DeletedChange::Put { object, row }) => {
                tx.execute(
                    "INSERT INTO deleted_objects (scene_id, object, data, mask, deleted_ms) VALUES (?1, ?2, ?3, ?4, ?5)
                     ON CONFLICT(scene_id, object) DO UPDATE SET data = excluded.data, mask = excluded.mask, deleted_ms = excluded.deleted_ms",
                    params![scene, object, serde_json::to_string(&row.data)?, row.mask_png, now],
                )?;
            }
            Some(DeletedChange::Remove(object)) => {
                tx.execute("DELETE FROM deleted_objects WHERE scene_id = ?1 AND object = ?2", params![scene, object])?;
            }
            None => {}
        }
        if let Some(ev) = c.event {
            append_event_tx(&tx, scene, ev)?;
        }
        if c.edit.is_some_and(|e| e.1.is_terminal()) {
            status_if_idle_tx(&tx, scene)?;
        }
        tx.commit()?;
        Ok(())
    }

    /// The per-instance state of a scene, if stored.
    ///
    /// # Errors
    /// [`StoreError`] on database failure.
    pub fn scene_state(&self, scene: &str) -> Result<Option<SceneStateRow>, StoreError> {
        let conn = self.conn()?;
        let row = conn
            .query_row("SELECT labels, meta FROM scene_state WHERE scene_id = ?1", params![scene], |r| {
                Ok((r.get::<_, Vec<u8>>(0)?, r.get::<_, String>(1)?))
            })
            .optional()?;
        drop(conn);
        row.map(|(labels_png, meta)| Ok(SceneStateRow { labels_png, meta: serde_json::from_str(&meta)? })).transpose()
    }

    /// What the `DELETE` of `object` removed from `scene`, while it is not restored.
    ///
    /// # Errors
    /// [`StoreError`] on database failure.
    pub fn deleted_object(&self, scene: &str, object: &str) -> Result<Option<DeletedRow>, StoreError> {
        let conn = self.conn()?;
        let row = conn
            .query_row(
                "SELECT data, mask FROM deleted_objects WHERE scene_id = ?1 AND object = ?2",
                params![scene, object],
                |r| Ok((r.get::<_, String>(0)?, r.get::<_, Option<Vec<u8>>>(1)?)),
            )
            .optional()?;
        drop(conn);
        row.map(|(data, mask_png)| Ok(DeletedRow { data: serde_json::from_str(&data)?, mask_png })).transpose()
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
