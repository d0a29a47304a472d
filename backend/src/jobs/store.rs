//! Job persistence: SQLite (rusqlite, bundled) for job rows and progress events, plus one folder
//! per job for its input and output files, written atomically (temp file + fsync + rename).
//!
//! Invariant: a job id is 32 lowercase hex digits (random 128 bits, see [`new_job_id`]); paths are
//! built only from such ids and from fixed file names, never from client text.

use std::io::Write;
use std::path::{Path, PathBuf};
use std::sync::Mutex;

use rusqlite::{params, Connection, OptionalExtension};
use serde::{Deserialize, Serialize};

#[derive(Debug, thiserror::Error)]
pub enum StoreError {
    #[error("database: {0}")]
    Db(#[from] rusqlite::Error),
    #[error("file {path}: {source}")]
    Io { path: PathBuf, source: std::io::Error },
    #[error("stored JSON: {0}")]
    Json(#[from] serde_json::Error),
    #[error("invalid job id")]
    BadId,
    #[error("database lock poisoned")]
    Poisoned,
}

pub use zeroscene_api::JobStatus;

use zeroscene_api::events::{EditsActivity, JobEvent, StatusEvent};

/// The status event of a finished scene whose edits start or stop.
pub(super) fn edits_activity_event(status: JobStatus, edits: EditsActivity) -> serde_json::Value {
    serde_json::to_value(JobEvent::Status(StatusEvent { edits: Some(edits), ..StatusEvent::new(status) }))
        .unwrap_or_default()
}

/// A stored status name (an unknown one reads as failed).
pub(super) fn parse_status(s: &str) -> JobStatus {
    JobStatus::parse(s).unwrap_or(JobStatus::Failed)
}

/// Parameters of a job besides its files (default: a photo alone, the server's defaults).
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct JobParams {
    pub has_depth: bool,
    pub depth_scale: Option<f32>,
    pub intrinsics: Option<crate::input::Intrinsics>,
    #[serde(default)]
    pub known_length: Option<crate::input::KnownLength>,
    /// `None`: the server's default (`auto`).
    #[serde(default)]
    pub object_shape: Option<crate::input::ObjectShape>,
}

/// One row of the `jobs` table.
#[derive(Debug, Clone, PartialEq)]
pub struct JobRow {
    pub id: String,
    pub status: JobStatus,
    pub created_ms: i64,
    pub updated_ms: i64,
    pub error: Option<String>,
    pub error_code: Option<String>,
    pub params: JobParams,
    pub document: Option<serde_json::Value>,
    pub attempts: i64,
}

/// A stored event (progress or status change), in order.
#[derive(Debug, Clone, PartialEq)]
pub struct EventRow {
    pub seq: i64,
    pub data: serde_json::Value,
}

impl EventRow {
    /// The event, typed (`None` for data that is not one of the contract's events).
    pub fn event(&self) -> Option<zeroscene_api::JobEvent> {
        serde_json::from_value(self.data.clone()).ok()
    }
}

/// A random 128-bit id as 32 lowercase hex digits.
pub fn new_job_id() -> String {
    format!("{:032x}", rand::random::<u128>())
}

/// True for ids of the form [`new_job_id`] makes.
pub fn is_valid_id(id: &str) -> bool {
    id.len() == 32 && id.bytes().all(|b| b.is_ascii_digit() || (b'a'..=b'f').contains(&b))
}

pub(super) fn now_ms() -> i64 {
    std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).map(|d| d.as_millis() as i64).unwrap_or(0)
}

/// Writes `bytes` to `path` atomically: temp file in the same folder, fsync, rename, fsync the folder.
///
/// # Errors
/// [`StoreError::Io`] on any file-system failure.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<(), StoreError> {
    let io = |source| StoreError::Io { path: path.to_owned(), source };
    let dir = path.parent().ok_or_else(|| io(std::io::Error::other("no parent folder")))?;
    std::fs::create_dir_all(dir).map_err(io)?;
    let tmp = dir.join(format!(
        ".{}.tmp-{:016x}",
        path.file_name().map(|n| n.to_string_lossy()).unwrap_or_default(),
        rand::random::<u64>()
    ));
    let result = (|| {
        let mut f = std::fs::File::create(&tmp)?;
        f.write_all(bytes)?;
        f.sync_all()?;
        drop(f);
        std::fs::rename(&tmp, path)?;
        std::fs::File::open(dir)?.sync_all()
    })();
    if result.is_err() {
        let _ = std::fs::remove_file(&tmp);
    }
    result.map_err(io)
}

/// The database plus the job folders under `<data-dir>/jobs`.
pub struct Store {
    conn: Mutex<Connection>,
    jobs_dir: PathBuf,
}

impl Store {
    /// Opens (or creates) `<data_dir>/zeroscene.sqlite3` and `<data_dir>/jobs/`.
    ///
    /// # Errors
    /// [`StoreError`] when the database or folder cannot be created.
    pub fn open(data_dir: &Path) -> Result<Self, StoreError> {
        let jobs_dir = data_dir.join("jobs");
        std::fs::create_dir_all(&jobs_dir).map_err(|source| StoreError::Io { path: jobs_dir.clone(), source })?;
        let conn = Connection::open(data_dir.join("zeroscene.sqlite3"))?;
        conn.pragma_update(None, "journal_mode", "WAL")?;
        conn.pragma_update(None, "synchronous", "FULL")?;
        conn.busy_timeout(std::time::Duration::from_secs(5))?;
        conn.execute_batch(
            "CREATE TABLE IF NOT EXISTS jobs (
                id TEXT PRIMARY KEY,
                status TEXT NOT NULL,
                created_ms INTEGER NOT NULL,
                updated_ms INTEGER NOT NULL,
                error TEXT,
                error_code TEXT,
                params TEXT NOT NULL,
                document TEXT,
                attempts INTEGER NOT NULL DEFAULT 0
             );
             CREATE TABLE IF NOT EXISTS events (
                job_id TEXT NOT NULL,
                seq INTEGER NOT NULL,
                data TEXT NOT NULL,
                PRIMARY KEY (job_id, seq)
             );
             CREATE INDEX IF NOT EXISTS jobs_by_status ON jobs(status, created_ms);
             CREATE TABLE IF NOT EXISTS edits (
                id TEXT PRIMARY KEY,
                scene_id TEXT NOT NULL,
                kind TEXT NOT NULL,
                params TEXT NOT NULL,
                status TEXT NOT NULL,
                error TEXT,
                error_code TEXT,
                result TEXT,
                attempts INTEGER NOT NULL DEFAULT 0,
                created_ms INTEGER NOT NULL,
                updated_ms INTEGER NOT NULL
             );
             CREATE INDEX IF NOT EXISTS edits_by_scene ON edits(scene_id, created_ms);
             CREATE INDEX IF NOT EXISTS edits_by_status ON edits(status, created_ms);
             CREATE TABLE IF NOT EXISTS scene_state (
                scene_id TEXT PRIMARY KEY,
                labels BLOB NOT NULL,
                meta TEXT NOT NULL
             );
             CREATE TABLE IF NOT EXISTS deleted_objects (
                scene_id TEXT NOT NULL,
                object TEXT NOT NULL,
                data TEXT NOT NULL,
                mask BLOB,
                deleted_ms INTEGER NOT NULL,
                PRIMARY KEY (scene_id, object)
             );",
        )?;
        Ok(Self { conn: Mutex::new(conn), jobs_dir })
    }

    pub(super) fn conn(&self) -> Result<std::sync::MutexGuard<'_, Connection>, StoreError> {
        self.conn.lock().map_err(|_| StoreError::Poisoned)
    }

    /// The folder of a job.
    ///
    /// # Errors
    /// [`StoreError::BadId`] for anything but a valid id.
    pub fn job_dir(&self, id: &str) -> Result<PathBuf, StoreError> {
        if !is_valid_id(id) {
            return Err(StoreError::BadId);
        }
        Ok(self.jobs_dir.join(id))
    }

    /// Path of a fixed file name inside a job folder (`names` are compile-time constants).
    ///
    /// # Errors
    /// [`StoreError::BadId`] for an invalid id.
    pub fn file_path(&self, id: &str, name: &'static str) -> Result<PathBuf, StoreError> {
        Ok(self.job_dir(id)?.join(name))
    }

    /// Inserts a queued job (its input files must already be written).
    ///
    /// # Errors
    /// [`StoreError`] on database failure.
    pub fn insert(&self, id: &str, params: &JobParams) -> Result<(), StoreError> {
        let now = now_ms();
        self.conn()?.execute(
            "INSERT INTO jobs (id, status, created_ms, updated_ms, params) VALUES (?1, 'queued', ?2, ?2, ?3)",
            params![id, now, serde_json::to_string(params)?],
        )?;
        Ok(())
    }

    /// # Errors
    /// [`StoreError`] on database failure.
    pub fn get(&self, id: &str) -> Result<Option<JobRow>, StoreError> {
        if !is_valid_id(id) {
            return Ok(None);
        }
        let conn = self.conn()?;
        let row = conn
            .query_row(
                "SELECT id, status, created_ms, updated_ms, error, error_code, params, document, attempts FROM jobs WHERE id = ?1",
                params![id],
                |r| {
                    Ok((
                        r.get::<_, String>(0)?,
                        r.get::<_, String>(1)?,
                        r.get::<_, i64>(2)?,
                        r.get::<_, i64>(3)?,
                        r.get::<_, Option<String>>(4)?,
                        r.get::<_, Option<String>>(5)?,
                        r.get::<_, String>(6)?,
                        r.get::<_, Option<String>>(7)?,
                        r.get::<_, i64>(8)?,
                    ))
                },
            )
            .optional()?;
        drop(conn);
        let Some((id, status, created_ms, updated_ms, error, error_code, params, document, attempts)) = row else {
            return Ok(None);
        };
        Ok(Some(JobRow {
            id,
            status: parse_status(&status),
            created_ms,
            updated_ms,
            error,
            error_code,
            params: serde_json::from_str(&params)?,
            document: document.map(|d| serde_json::from_str(&d)).transpose()?,
            attempts,
        }))
    }

    /// Sets the status (and error, document) of a job.
    ///
    /// # Errors
    /// [`StoreError`] on database failure.
    pub fn set_status(
        &self,
        id: &str,
        status: JobStatus,
        error: Option<(&str, &str)>,
        document: Option<&serde_json::Value>,
    ) -> Result<(), StoreError> {
        let document = document.map(serde_json::to_string).transpose()?;
        self.conn()?.execute(
            "UPDATE jobs SET status = ?2, updated_ms = ?3, error = ?4, error_code = ?5, document = COALESCE(?6, document),
                attempts = attempts + (CASE WHEN ?2 = 'running' THEN 1 ELSE 0 END) WHERE id = ?1",
            params![id, status.as_str(), now_ms(), error.map(|e| e.0), error.map(|e| e.1), document],
        )?;
        Ok(())
    }

    /// Marks a queued or running job cancelled; returns false when it was already finished.
    ///
    /// # Errors
    /// [`StoreError`] on database failure.
    pub fn cancel(&self, id: &str) -> Result<bool, StoreError> {
        let n = self.conn()?.execute(
            "UPDATE jobs SET status = 'cancelled', updated_ms = ?2, error = 'cancelled by the client', error_code = 'cancelled'
             WHERE id = ?1 AND status IN ('queued', 'running')",
            params![id, now_ms()],
        )?;
        Ok(n > 0)
    }

    /// Appends an event and returns its sequence number.
    ///
    /// # Errors
    /// [`StoreError`] on database failure.
    pub fn append_event(&self, id: &str, data: &serde_json::Value) -> Result<i64, StoreError> {
        let mut conn = self.conn()?;
        let tx = conn.transaction()?;
        let seq: i64 =
            tx.query_row("SELECT COALESCE(MAX(seq), 0) + 1 FROM events WHERE job_id = ?1", params![id], |r| r.get(0))?;
        tx.execute(
            "INSERT INTO events (job_id, seq, data) VALUES (?1, ?2, ?3)",
            params![id, seq, serde_json::to_string(data)?],
        )?;
        tx.commit()?;
        Ok(seq)
    }

    /// The sequence number of the scene's last event (0 when none).
    ///
    /// # Errors
    /// [`StoreError`] on database failure.
    pub fn last_event_seq(&self, id: &str) -> Result<i64, StoreError> {
        Ok(self
            .conn()?
            .query_row("SELECT COALESCE(MAX(seq), 0) FROM events WHERE job_id = ?1", params![id], |r| r.get(0))?)
    }

    /// Events with `seq > after`, in order.
    ///
    /// # Errors
    /// [`StoreError`] on database failure.
    pub fn events_after(&self, id: &str, after: i64) -> Result<Vec<EventRow>, StoreError> {
        let conn = self.conn()?;
        let mut stmt =
            conn.prepare_cached("SELECT seq, data FROM events WHERE job_id = ?1 AND seq > ?2 ORDER BY seq")?;
        let rows = stmt.query_map(params![id, after], |r| Ok((r.get::<_, i64>(0)?, r.get::<_, String>(1)?)))?;
        let mut out = Vec::new();
        for row in rows {
            let (seq, data) = row?;
            out.push(EventRow { seq, data: serde_json::from_str(&data)? });
        }
        Ok(out)
    }

    /// Ids with the given status, oldest first.
    ///
    /// # Errors
    /// [`StoreError`] on database failure.
    pub fn ids_with_status(&self, status: JobStatus) -> Result<Vec<String>, StoreError> {
        let conn = self.conn()?;
        let mut stmt = conn.prepare("SELECT id FROM jobs WHERE status = ?1 ORDER BY created_ms, rowid")?;
        let ids =
            stmt.query_map(params![status.as_str()], |r| r.get::<_, String>(0))?.collect::<Result<Vec<_>, _>>()?;
        Ok(ids)
    }

    /// Deletes a job that was never accepted (e.g. the queue was full) with its folder.
    ///
    /// # Errors
    /// [`StoreError`] on database failure.
    pub fn delete(&self, id: &str) -> Result<(), StoreError> {
        self.conn()?.execute("DELETE FROM jobs WHERE id = ?1", params![id])?;
        if let Ok(dir) = self.job_dir(id) {
            let _ = std::fs::remove_dir_all(dir);
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::jobs::edit_store::*;

    #[test]
    fn ids_are_random_hex_and_validated() {
        let a = new_job_id();
        assert!(is_valid_id(&a));
        assert_ne!(a, new_job_id());
        for bad in [
            "",
            "../etc/passwd",
            "ABCDEF0123456789abcdef0123456789",
            &"a".repeat(33),
            "0123456789abcdef0123456789abcde/",
        ] {
            assert!(!is_valid_id(bad), "{bad}");
        }
    }

    #[test]
    fn jobs_and_events_survive_reopen() {
        let dir = std::env::temp_dir().join(format!("zs-store-{}", new_job_id()));
        let id = new_job_id();
        {
            let store = Store::open(&dir).unwrap();
            store.insert(&id, &JobParams::default()).unwrap();
            assert_eq!(store.append_event(&id, &serde_json::json!({"n": 1})).unwrap(), 1);
            assert_eq!(store.append_event(&id, &serde_json::json!({"n": 2})).unwrap(), 2);
            store.set_status(&id, JobStatus::Running, None, None).unwrap();
            write_atomic(&store.file_path(&id, "photo.bin").unwrap(), b"bytes").unwrap();
        }
        let store = Store::open(&dir).unwrap();
        let row = store.get(&id).unwrap().unwrap();
        assert_eq!((row.status, row.attempts), (JobStatus::Running, 1));
        assert_eq!(store.events_after(&id, 1).unwrap().len(), 1);
        assert_eq!(store.ids_with_status(JobStatus::Running).unwrap(), vec![id.clone()]);
        assert_eq!(std::fs::read(store.file_path(&id, "photo.bin").unwrap()).unwrap(), b"bytes");
        assert!(store.cancel(&id).unwrap());
        assert!(!store.cancel(&id).unwrap());
        assert!(store.get("../../x").unwrap().is_none());
        let _ = std::fs::remove_dir_all(dir);
    }

    #[test]
    fn deleted_objects_are_kept_across_reopen_until_removed() {
        let dir = std::env::temp_dir().join(format!("zs-store-{}", new_job_id()));
        let scene = new_job_id();
        let row = DeletedRow { data: serde_json::json!({"object": "object-2"}), mask_png: Some(vec![9, 8, 7]) };
        {
            let store = Store::open(&dir).unwrap();
            store.insert(&scene, &JobParams::default()).unwrap();
            let put = DeletedChange::Put { object: "object-2".to_owned(), row: row.clone() };
            store.commit(&scene, &Commit { deleted: Some(&put), ..Default::default() }).unwrap();
            // A second delete of the same id replaces the row.
            store.commit(&scene, &Commit { deleted: Some(&put), ..Default::default() }).unwrap();
        }
        let store = Store::open(&dir).unwrap();
        assert_eq!(store.deleted_object(&scene, "object-2").unwrap(), Some(row));
        assert_eq!(store.deleted_object(&scene, "object-3").unwrap(), None);
        assert_eq!(store.deleted_object(&new_job_id(), "object-2").unwrap(), None);
        store
            .commit(
                &scene,
                &Commit { deleted: Some(&DeletedChange::Remove("object-2".to_owned())), ..Default::default() },
            )
            .unwrap();
        assert_eq!(store.deleted_object(&scene, "object-2").unwrap(), None);
        let _ = std::fs::remove_dir_all(dir);
    }

    #[test]
    fn edit_file_names_are_validated() {
        for ok in ["view-03.png", "mesh.glb", "base_color.png", "a.json", "0.png"] {
            assert!(is_valid_edit_file_name(ok), "{ok}");
        }
        for bad in [
            "",
            ".png",
            "-a.png",
            "A.png",
            "../x.png",
            "a/b.png",
            "a.bin",
            "a.png.exe",
            &format!("{}.png", "a".repeat(65)),
            "a b.png",
        ] {
            assert!(!is_valid_edit_file_name(bad), "{bad}");
        }
    }

    #[test]
    fn edits_commit_atomically_and_survive_reopen() {
        let dir = std::env::temp_dir().join(format!("zs-store-{}", new_job_id()));
        let (scene, edit) = (new_job_id(), new_job_id());
        {
            let store = Store::open(&dir).unwrap();
            store.insert(&scene, &JobParams::default()).unwrap();
            store.insert_edit(&edit, &scene, "layout", &serde_json::json!({"object": "object-1"})).unwrap();
            assert!(store.has_active_edits(&scene).unwrap());
            store.set_edit_status(&edit, JobStatus::Running, None).unwrap();
            let doc = serde_json::json!({"n": 2});
            let state = SceneStateRow { labels_png: vec![1, 2, 3], meta: serde_json::json!({"next_id": 4}) };
            let result = serde_json::json!({"object": "object-1"});
            store
                .commit(
                    &scene,
                    &Commit {
                        document: Some(&doc),
                        state: Some(&state),
                        edit: Some((&edit, JobStatus::Done, None, Some(&result))),
                        event: Some(&serde_json::json!({"type": "edit"})),
                        deleted: None,
                    },
                )
                .unwrap();
        }
        let store = Store::open(&dir).unwrap();
        let row = store.get_edit(&edit).unwrap().unwrap();
        assert_eq!((row.status, row.attempts, row.kind.as_str()), (JobStatus::Done, 1, "layout"));
        assert_eq!(row.result.unwrap()["object"], "object-1");
        assert_eq!(store.get(&scene).unwrap().unwrap().document.unwrap()["n"], 2);
        assert_eq!(store.scene_state(&scene).unwrap().unwrap().labels_png, vec![1, 2, 3]);
        // running (the scene got an edit), the edit's event, done (no edit left).
        let events = store.events_after(&scene, 0).unwrap();
        assert_eq!(
            events.iter().map(|e| e.data["status"].as_str().unwrap_or("edit").to_owned()).collect::<Vec<_>>(),
            ["running", "edit", "queued"]
        );
        assert!(!store.has_active_edits(&scene).unwrap());
        assert!(!store.cancel_edit(&edit, &scene, &serde_json::json!({})).unwrap());
        assert_eq!(store.edits_of(&scene).unwrap().len(), 1);
        assert!(store.edit_file_path(&scene, &edit, "../x.png").is_err());
        let _ = std::fs::remove_dir_all(dir);
    }
}
