//! Job persistence: job rows and progress events in SQLite (rusqlite, bundled; the embedded
//! default) or PostgreSQL ([`super::db`]), and each job's input and output files in a folder per
//! job, written atomically (temp file + fsync + rename), or in an S3-compatible object store
//! ([`super::files`]). One interface, two implementations: every query is written once.
//!
//! Invariant: a job id is 32 lowercase hex digits (random 128 bits, see [`new_job_id`]); paths are
//! built only from such ids and from fixed file names, never from client text.

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use super::db::{migrate, vals, Db, Dialect, Migration, Row, Tx};
use super::files::{Download, Files};
pub use super::store_error::{write_atomic, StoreError};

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

/// The schema, one migration per version (each dialect's statements; `;`-separated).
pub static MIGRATIONS: &[Migration] = &[
    Migration {
        version: 1,
        sqlite: "CREATE TABLE IF NOT EXISTS jobs (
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
             )",
        postgres: "CREATE TABLE IF NOT EXISTS jobs (
                id TEXT PRIMARY KEY,
                n BIGSERIAL,
                status TEXT NOT NULL,
                created_ms BIGINT NOT NULL,
                updated_ms BIGINT NOT NULL,
                error TEXT,
                error_code TEXT,
                params TEXT NOT NULL,
                document TEXT,
                attempts BIGINT NOT NULL DEFAULT 0
             );
             CREATE TABLE IF NOT EXISTS events (
                job_id TEXT NOT NULL,
                seq BIGINT NOT NULL,
                data TEXT NOT NULL,
                PRIMARY KEY (job_id, seq)
             );
             CREATE INDEX IF NOT EXISTS jobs_by_status ON jobs(status, created_ms);
             CREATE TABLE IF NOT EXISTS edits (
                id TEXT PRIMARY KEY,
                n BIGSERIAL,
                scene_id TEXT NOT NULL,
                kind TEXT NOT NULL,
                params TEXT NOT NULL,
                status TEXT NOT NULL,
                error TEXT,
                error_code TEXT,
                result TEXT,
                attempts BIGINT NOT NULL DEFAULT 0,
                created_ms BIGINT NOT NULL,
                updated_ms BIGINT NOT NULL
             );
             CREATE INDEX IF NOT EXISTS edits_by_scene ON edits(scene_id, created_ms);
             CREATE INDEX IF NOT EXISTS edits_by_status ON edits(status, created_ms);
             CREATE TABLE IF NOT EXISTS scene_state (
                scene_id TEXT PRIMARY KEY,
                labels BYTEA NOT NULL,
                meta TEXT NOT NULL
             );
             CREATE TABLE IF NOT EXISTS deleted_objects (
                scene_id TEXT NOT NULL,
                object TEXT NOT NULL,
                data TEXT NOT NULL,
                mask BYTEA,
                deleted_ms BIGINT NOT NULL,
                PRIMARY KEY (scene_id, object)
             )",
    },
    // Leases of claimed work (`zeroscene worker`): the node that holds a job or edit and until
    // when; a lease that runs out hands the work to another node.
    Migration {
        version: 2,
        sqlite: "ALTER TABLE jobs ADD COLUMN lease_owner TEXT;
                 ALTER TABLE jobs ADD COLUMN lease_expires_ms INTEGER;
                 ALTER TABLE edits ADD COLUMN lease_owner TEXT;
                 ALTER TABLE edits ADD COLUMN lease_expires_ms INTEGER",
        postgres: "ALTER TABLE jobs ADD COLUMN IF NOT EXISTS lease_owner TEXT;
                   ALTER TABLE jobs ADD COLUMN IF NOT EXISTS lease_expires_ms BIGINT;
                   ALTER TABLE edits ADD COLUMN IF NOT EXISTS lease_owner TEXT;
                   ALTER TABLE edits ADD COLUMN IF NOT EXISTS lease_expires_ms BIGINT;
                   CREATE INDEX IF NOT EXISTS jobs_by_lease ON jobs(status, lease_expires_ms)",
    },
];

/// The channel of event notifications (payload: the scene id).
pub const EVENTS_CHANNEL: &str = "zeroscene_events";
/// The channel that wakes workers when work is queued.
pub const WORK_CHANNEL: &str = "zeroscene_work";

/// The database (SQLite or PostgreSQL, [`Db`]) plus the jobs' files ([`Files`]: folders under
/// `<data-dir>/jobs`, or an S3-compatible store).
pub struct Store {
    db: Db,
    files: Files,
}

/// Appends an event in `tx` (and notifies listening nodes at commit); returns its sequence number.
pub(super) fn append_event_tx(tx: &mut dyn Tx, id: &str, data: &serde_json::Value) -> Result<i64, StoreError> {
    // Nodes appending to the same stream at once take turns (PostgreSQL).
    tx.lock(id)?;
    let seq = tx.query_i64("SELECT COALESCE(MAX(seq), 0) + 1 FROM events WHERE job_id = ?1", &vals![id])?;
    tx.exec(
        "INSERT INTO events (job_id, seq, data) VALUES (?1, ?2, ?3)",
        &vals![id, seq, serde_json::to_string(data)?],
    )?;
    tx.notify(EVENTS_CHANNEL, id)?;
    Ok(seq)
}

fn job_from_row(r: &Row) -> Result<JobRow, StoreError> {
    Ok(JobRow {
        id: r.text(0)?,
        status: parse_status(&r.text(1)?),
        created_ms: r.i64(2)?,
        updated_ms: r.i64(3)?,
        error: r.opt_text(4)?,
        error_code: r.opt_text(5)?,
        params: serde_json::from_str(&r.text(6)?)?,
        document: r.opt_text(7)?.map(|d| serde_json::from_str(&d)).transpose()?,
        attempts: r.i64(8)?,
    })
}

const JOB_COLUMNS: &str = "id, status, created_ms, updated_ms, error, error_code, params, document, attempts";

impl Store {
    /// Opens (or creates) `<data_dir>/zeroscene.sqlite3` and `<data_dir>/jobs/`: the embedded
    /// default.
    ///
    /// # Errors
    /// [`StoreError`] when the database or folder cannot be created.
    pub fn open(data_dir: &Path) -> Result<Self, StoreError> {
        let jobs_dir = data_dir.join("jobs");
        std::fs::create_dir_all(&jobs_dir).map_err(|source| StoreError::Io { path: jobs_dir.clone(), source })?;
        Self::with(Db::sqlite(&data_dir.join("zeroscene.sqlite3"))?, Files::Local(jobs_dir))
    }

    /// A store on `db` and `files`, migrated to the current schema.
    ///
    /// # Errors
    /// [`StoreError`] when a migration fails.
    pub fn with(db: Db, files: Files) -> Result<Self, StoreError> {
        migrate(&db, MIGRATIONS)?;
        Ok(Self { db, files })
    }

    pub fn db(&self) -> &Db {
        &self.db
    }

    /// True when jobs are shared with other nodes (PostgreSQL): work is claimed from the
    /// database, not handed to this process's workers.
    pub fn is_shared(&self) -> bool {
        self.db.dialect() == Dialect::Postgres
    }

    /// The key of a fixed file name inside a job folder (`names` are compile-time constants).
    ///
    /// # Errors
    /// [`StoreError::BadId`] for an invalid id.
    pub fn file_key(&self, id: &str, name: &'static str) -> Result<String, StoreError> {
        if !is_valid_id(id) {
            return Err(StoreError::BadId);
        }
        Ok(format!("{id}/{name}"))
    }

    /// Writes a job's file (atomically: a reader sees the old bytes or the new).
    ///
    /// # Errors
    /// [`StoreError`] for a bad id or a failed write.
    pub fn put_file(&self, id: &str, name: &'static str, bytes: &[u8]) -> Result<(), StoreError> {
        self.files.put(&self.file_key(id, name)?, bytes)
    }

    /// A job's file; `None` when it does not exist.
    ///
    /// # Errors
    /// [`StoreError`] for a bad id or a failed read.
    pub fn get_file(&self, id: &str, name: &'static str) -> Result<Option<Vec<u8>>, StoreError> {
        self.files.get(&self.file_key(id, name)?)
    }

    /// A job's file, which must exist.
    ///
    /// # Errors
    /// [`StoreError`] for a bad id, a missing file or a failed read.
    pub fn read_file(&self, id: &str, name: &'static str) -> Result<Vec<u8>, StoreError> {
        self.get_file(id, name)?.ok_or_else(|| StoreError::Io {
            path: PathBuf::from(format!("{id}/{name}")),
            source: std::io::Error::from(std::io::ErrorKind::NotFound),
        })
    }

    /// Removes a job's file (nothing when it is missing).
    ///
    /// # Errors
    /// [`StoreError`] for a bad id or a failed removal.
    pub fn remove_file(&self, id: &str, name: &'static str) -> Result<(), StoreError> {
        self.files.delete(&self.file_key(id, name)?)
    }

    /// A download of a job's file (bytes, a stream or a presigned URL); `None` when missing.
    ///
    /// # Errors
    /// [`StoreError`] for a bad id or a failed read.
    pub async fn download(&self, id: &str, name: &'static str) -> Result<Option<Download>, StoreError> {
        self.files.stream(&self.file_key(id, name)?).await
    }

    pub(super) fn files(&self) -> &Files {
        &self.files
    }

    /// Inserts a queued job (its input files must already be written) and, when given, its
    /// `queued` event.
    ///
    /// # Errors
    /// [`StoreError`] on database failure.
    pub fn insert(&self, id: &str, params: &JobParams, event: Option<&serde_json::Value>) -> Result<(), StoreError> {
        let (id, now, params, event) = (id.to_owned(), now_ms(), serde_json::to_string(params)?, event.cloned());
        self.db.run(move |tx| {
            tx.exec(
                "INSERT INTO jobs (id, status, created_ms, updated_ms, params) VALUES (?1, 'queued', ?2, ?2, ?3)",
                &vals![id, now, params],
            )?;
            // Its `queued` event in the same transaction: a worker woken by the notice below
            // cannot put `running` before it.
            if let Some(e) = &event {
                append_event_tx(tx, &id, e)?;
            }
            tx.notify(WORK_CHANNEL, "job")
        })
    }

    /// # Errors
    /// [`StoreError`] on database failure.
    pub fn get(&self, id: &str) -> Result<Option<JobRow>, StoreError> {
        if !is_valid_id(id) {
            return Ok(None);
        }
        let id = id.to_owned();
        let row = self
            .db
            .run(move |tx| tx.query_opt(&format!("SELECT {JOB_COLUMNS} FROM jobs WHERE id = ?1"), &vals![id]))?;
        row.as_ref().map(job_from_row).transpose()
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
        self.set_status_held(id, status, error, document, None, None).map(|_| ())
    }

    /// [`Store::set_status`] only while `owner` (when given) holds the job's lease; returns
    /// whether the row changed. `event`, when given, is appended in the same transaction and
    /// only when the row changed: a status and its event are stored together or not at all, so
    /// a transaction that PostgreSQL committed but whose answer was lost (it runs again on a new
    /// connection, [`Db::run`]) neither repeats the event nor loses it.
    ///
    /// # Errors
    /// [`StoreError`] on database failure.
    pub fn set_status_held(
        &self,
        id: &str,
        status: JobStatus,
        error: Option<(&str, &str)>,
        document: Option<&serde_json::Value>,
        owner: Option<&str>,
        event: Option<&serde_json::Value>,
    ) -> Result<bool, StoreError> {
        let document = document.map(serde_json::to_string).transpose()?;
        let p = vals![
            id,
            status.as_str(),
            now_ms(),
            error.map(|e| e.0.to_owned()),
            error.map(|e| e.1.to_owned()),
            document,
            owner.map(str::to_owned)
        ];
        let held = owner.is_some();
        let (id, event) = (id.to_owned(), event.cloned());
        let n = self.db.run(move |tx| {
            let base = "UPDATE jobs SET status = ?2, updated_ms = ?3, error = ?4, error_code = ?5, document = COALESCE(?6, document),
                attempts = attempts + (CASE WHEN ?2 = 'running' THEN 1 ELSE 0 END) WHERE id = ?1";
            let n = if held {
                tx.exec(&format!("{base} AND lease_owner = ?7 AND status = 'running'"), &p)?
            } else {
                tx.exec(base, &p[..6])?
            };
            if let (true, Some(e)) = (n > 0, &event) {
                append_event_tx(tx, &id, e)?;
            }
            Ok(n)
        })?;
        Ok(n > 0)
    }

    /// Marks a queued or running job cancelled; returns false when it was already finished.
    ///
    /// # Errors
    /// [`StoreError`] on database failure.
    pub fn cancel(&self, id: &str) -> Result<bool, StoreError> {
        let p = vals![id, now_ms()];
        let n = self.db.run(move |tx| {
            tx.exec(
                "UPDATE jobs SET status = 'cancelled', updated_ms = ?2, error = 'cancelled by the client', error_code = 'cancelled'
                 WHERE id = ?1 AND status IN ('queued', 'running')",
                &p,
            )
        })?;
        Ok(n > 0)
    }

    /// Appends an event and returns its sequence number.
    ///
    /// # Errors
    /// [`StoreError`] on database failure.
    pub fn append_event(&self, id: &str, data: &serde_json::Value) -> Result<i64, StoreError> {
        let (id, data) = (id.to_owned(), data.clone());
        self.db.run(move |tx| append_event_tx(tx, &id, &data))
    }

    /// The sequence number of the scene's last event (0 when none).
    ///
    /// # Errors
    /// [`StoreError`] on database failure.
    pub fn last_event_seq(&self, id: &str) -> Result<i64, StoreError> {
        let id = id.to_owned();
        self.db.run(move |tx| tx.query_i64("SELECT COALESCE(MAX(seq), 0) FROM events WHERE job_id = ?1", &vals![id]))
    }

    /// Events with `seq > after`, in order.
    ///
    /// # Errors
    /// [`StoreError`] on database failure.
    pub fn events_after(&self, id: &str, after: i64) -> Result<Vec<EventRow>, StoreError> {
        let id = id.to_owned();
        let rows = self.db.run(move |tx| {
            tx.query("SELECT seq, data FROM events WHERE job_id = ?1 AND seq > ?2 ORDER BY seq", &vals![id, after])
        })?;
        rows.iter().map(|r| Ok(EventRow { seq: r.i64(0)?, data: serde_json::from_str(&r.text(1)?)? })).collect()
    }

    /// Ids with the given status, oldest first.
    ///
    /// # Errors
    /// [`StoreError`] on database failure.
    pub fn ids_with_status(&self, status: JobStatus) -> Result<Vec<String>, StoreError> {
        let order = self.db.dialect().insertion_order();
        let rows = self.db.run(move |tx| {
            tx.query(
                &format!("SELECT id FROM jobs WHERE status = ?1 ORDER BY created_ms, {order}"),
                &vals![status.as_str()],
            )
        })?;
        rows.iter().map(|r| r.text(0)).collect()
    }

    /// Jobs waiting for a worker (every node's).
    ///
    /// # Errors
    /// [`StoreError`] on database failure.
    pub fn count_queued(&self) -> Result<usize, StoreError> {
        let n = self.db.run(|tx| {
            Ok(tx.query_i64("SELECT COUNT(*) FROM jobs WHERE status = 'queued'", &[])?
                + tx.query_i64("SELECT COUNT(*) FROM edits WHERE status = 'queued'", &[])?)
        })?;
        Ok(usize::try_from(n).unwrap_or(0))
    }

    /// Deletes a job that was never accepted (e.g. the queue was full) with its folder.
    ///
    /// # Errors
    /// [`StoreError`] on database failure.
    pub fn delete(&self, id: &str) -> Result<(), StoreError> {
        let key = id.to_owned();
        self.db.run(move |tx| tx.exec("DELETE FROM jobs WHERE id = ?1", &vals![key]))?;
        if is_valid_id(id) {
            self.files.delete_all(id);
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
            store.insert(&id, &JobParams::default(), None).unwrap();
            assert_eq!(store.append_event(&id, &serde_json::json!({"n": 1})).unwrap(), 1);
            assert_eq!(store.append_event(&id, &serde_json::json!({"n": 2})).unwrap(), 2);
            store.set_status(&id, JobStatus::Running, None, None).unwrap();
            store.put_file(&id, "photo.bin", b"bytes").unwrap();
        }
        let store = Store::open(&dir).unwrap();
        let row = store.get(&id).unwrap().unwrap();
        assert_eq!((row.status, row.attempts), (JobStatus::Running, 1));
        assert_eq!(store.events_after(&id, 1).unwrap().len(), 1);
        assert_eq!(store.ids_with_status(JobStatus::Running).unwrap(), vec![id.clone()]);
        assert_eq!(store.read_file(&id, "photo.bin").unwrap(), b"bytes");
        assert_eq!(store.get_file(&id, "other.bin").unwrap(), None);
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
            store.insert(&scene, &JobParams::default(), None).unwrap();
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
            store.insert(&scene, &JobParams::default(), None).unwrap();
            store.insert_edit(&edit, &scene, "layout", &serde_json::json!({"object": "object-1"}), |_| None).unwrap();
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
        assert!(store.put_edit_file(&scene, &edit, "../x.png", b"x").is_err());
        let _ = std::fs::remove_dir_all(dir);
    }
}
