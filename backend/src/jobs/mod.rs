//! Scene jobs: accepted uploads run on a bounded pool of worker threads (CPU-heavy work never
//! runs on the async runtime), persist in [`store::Store`], survive restarts and can be cancelled.
//!
//! On start, jobs found `running` (the server stopped mid-run) are resumed: they get a
//! `resumed` event and run again after their last checkpointed stage (the pipeline's runner
//! keeps a checkpoint after each stage); `queued` jobs are re-queued in order.
//!
//! Edit jobs ([`edits`]) of finished scenes run on the same workers, persist in the same store
//! (`edits` table, files in `<job>/edits/<edit>/`), are resumed or failed after a restart the
//! same way, can be cancelled, and report `edit` events on the scene's event stream. Their
//! changes are applied to the current document, and `scene.glb` rewritten, under one lock.

pub mod cluster;
pub mod db;
pub mod deleted;
mod edit_jobs;
pub mod edit_store;
pub mod edits;
pub mod files;
mod node;
pub mod scene_state;
pub mod settle;
pub mod store;
mod store_error;

/// Internal files of a texture edit (valid names, never listed in a result, so never served).
pub const PROPOSED_MESH_FILE: &str = "proposed-mesh.json";
pub const PREVIOUS_MESH_FILE: &str = "previous-mesh.json";

use std::collections::HashMap;
use std::path::PathBuf;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::{mpsc, Arc, Mutex};

use tokio::sync::broadcast;
use zeroscene_api::events::{EditEvent, JobEvent, ResumedEvent, StatusEvent};
use zeroscene_api::EditKind;

use crate::input::{InputLimits, Intrinsics};
use crate::models::Models;
use crate::pipeline::state::{Checkpoints, PipelineState};
use crate::pipeline::{self, AssetFile, CancelToken, PipelineError, PipelineInput, Progress, Stage};
use edit_store::{Commit, EditRow};
use edits::{EditJob, EditJobError, EditStep, SceneState};
use store::{JobParams, JobStatus, Store, StoreError};

/// What a worker runs next.
#[derive(Debug, Clone)]
enum Work {
    Scene(String),
    Edit(String),
}

/// Input file names inside a job folder.
pub const PHOTO_FILE: &str = "input-photo.bin";
pub const DEPTH_FILE: &str = "input-depth.bin";
/// Runs after which a job interrupted by restarts is marked failed instead of resumed.
pub const MAX_ATTEMPTS: i64 = 3;

/// Settings of the job system.
#[derive(Debug, Clone)]
pub struct JobsConfig {
    pub data_dir: PathBuf,
    /// Worker threads running pipelines concurrently.
    pub workers: usize,
    /// Most jobs waiting in the queue; further uploads get 503 `queue_full`.
    pub max_queued: usize,
    pub limits: InputLimits,
    /// Pipeline options of every job (e.g. a shorter layout schedule than the paper's).
    pub pipeline: pipeline::PipelineOptions,
    /// Jobs shared with other nodes through PostgreSQL and an object store (`None`: the
    /// embedded default, SQLite and files under `data_dir`).
    pub cluster: Option<ClusterConfig>,
}

/// Settings of a node that shares its jobs with others (`serve --database ... --store ...`,
/// `zeroscene worker`).
#[derive(Debug, Clone)]
pub struct ClusterConfig {
    /// `postgres://USER@HOST[:PORT]/DB` (password: in the URL or `PGPASSWORD`).
    pub database: String,
    pub store: files::S3Settings,
    /// How long a claimed job stays this node's without a heartbeat (renewed every quarter).
    pub lease: std::time::Duration,
    /// This node's name in leases (host, process and a random part).
    pub node: String,
}

/// Why a job could not be accepted.
#[derive(Debug, thiserror::Error)]
pub enum SubmitError {
    #[error("queue full ({0} waiting)")]
    QueueFull(usize),
    #[error(transparent)]
    Store(#[from] StoreError),
}

struct Inner {
    store: Store,
    models: Models,
    config: JobsConfig,
    queue: Mutex<mpsc::Sender<Work>>,
    queued: AtomicUsize,
    /// Held while a document is read, changed and written back (edits, PATCH, DELETE, accept).
    apply: Mutex<()>,
    /// One lock per scene, held while a document-changing edit of it runs (they run in order).
    scene_locks: Mutex<HashMap<String, Arc<Mutex<()>>>>,
    tokens: Mutex<HashMap<String, CancelToken>>,
    /// Wakes event streams: carries the id of the job that got a new event.
    notify: broadcast::Sender<String>,
    /// Shared jobs: what this node holds and what wakes its workers.
    cluster: Option<node::Node>,
}

/// Handle to the job system (cheap to clone).
#[derive(Clone)]
pub struct Jobs(Arc<Inner>);

impl Jobs {
    /// Opens the store, starts the workers and re-queues what a previous run left.
    ///
    /// # Errors
    /// [`StoreError`] when the data dir or database cannot be opened.
    pub fn start(config: JobsConfig, models: Models) -> Result<Self, StoreError> {
        let store = match &config.cluster {
            None => Store::open(&config.data_dir)?,
            Some(c) => Store::with(db::Db::postgres(&c.database, 4 + config.workers)?, files::Files::s3(&c.store)?)?,
        };
        let (tx, rx) = mpsc::channel::<Work>();
        let (notify, _) = broadcast::channel(1024);
        let node = config.cluster.as_ref().map(|c| node::Node::new(c.node.clone(), c.lease));
        let jobs = Jobs(Arc::new(Inner {
            store,
            models,
            config,
            queue: Mutex::new(tx),
            queued: AtomicUsize::new(0),
            apply: Mutex::new(()),
            scene_locks: Mutex::new(HashMap::new()),
            tokens: Mutex::new(HashMap::new()),
            notify,
            cluster: node,
        }));
        if jobs.0.cluster.is_some() {
            // Work is claimed from the database; a node that stopped is replaced when its
            // leases run out, so there is nothing to recover here.
            jobs.start_cluster_threads()?;
            return Ok(jobs);
        }
        let rx = Arc::new(Mutex::new(rx));
        for i in 0..jobs.0.config.workers.max(1) {
            let rx = Arc::clone(&rx);
            let weak = Arc::downgrade(&jobs.0);
            std::thread::Builder::new()
                .name(format!("zs-worker-{i}"))
                .spawn(move || loop {
                    let next = match rx.lock() {
                        Ok(guard) => guard.recv(),
                        Err(_) => return,
                    };
                    let Ok(work) = next else { return };
                    let Some(inner) = weak.upgrade() else { return };
                    match work {
                        Work::Scene(id) => Jobs(inner).run_job(&id),
                        Work::Edit(id) => Jobs(inner).run_edit(&id),
                    }
                })
                .map_err(|source| StoreError::Io { path: PathBuf::from("<worker thread>"), source })?;
        }
        for id in jobs.0.store.ids_with_status(JobStatus::Running)? {
            let attempts = jobs.0.store.get(&id)?.map(|r| r.attempts).unwrap_or(0);
            if attempts >= MAX_ATTEMPTS {
                // A job that keeps taking the server down is not retried for ever.
                let reason = format!("interrupted by a server restart {attempts} times; not retried again");
                jobs.0.store.set_status(&id, JobStatus::Failed, Some((&reason, "interrupted")), None)?;
                jobs.emit(&id, JobEvent::Status(StatusEvent::failed(reason, "interrupted")));
                continue;
            }
            jobs.0.store.set_status(&id, JobStatus::Queued, None, None)?;
            jobs.emit(&id, JobEvent::Resumed(jobs.resumed_event(&id, "the server restarted during this job", "")));
            jobs.enqueue(Work::Scene(id));
        }
        for id in jobs.0.store.ids_with_status(JobStatus::Queued)? {
            if !jobs.0.tokens.lock().map(|t| t.contains_key(&id)).unwrap_or(false) {
                jobs.enqueue(Work::Scene(id));
            }
        }
        // Edits the same way, after the scenes.
        for id in jobs.0.store.edit_ids_with_status(JobStatus::Running)? {
            let Some(row) = jobs.0.store.get_edit(&id)? else { continue };
            if row.attempts >= MAX_ATTEMPTS {
                let reason = format!("interrupted by a server restart {} times; not retried again", row.attempts);
                let ev = edit_event_json(
                    &row,
                    JobStatus::Failed,
                    &EditStep {
                        stage: "restart".to_owned(),
                        fraction: 0.0,
                        message: reason.clone(),
                        implementation: None,
                        file: None,
                    },
                );
                jobs.0.store.commit(
                    &row.scene_id,
                    &Commit {
                        edit: Some((&id, JobStatus::Failed, Some((&reason, "interrupted")), None)),
                        event: Some(&ev),
                        ..Default::default()
                    },
                )?;
                let _ = jobs.0.notify.send(row.scene_id.clone());
                continue;
            }
            jobs.0.store.set_edit_status(&id, JobStatus::Queued, None)?;
            let msg = "the server restarted during this edit; it runs again from its stored input".to_owned();
            jobs.edit_event(
                &row,
                JobStatus::Queued,
                EditStep { stage: "restart".to_owned(), fraction: 0.0, message: msg, implementation: None, file: None },
            );
            jobs.enqueue(Work::Edit(id));
        }
        for id in jobs.0.store.edit_ids_with_status(JobStatus::Queued)? {
            if !jobs.0.tokens.lock().map(|t| t.contains_key(&id)).unwrap_or(false) {
                jobs.enqueue(Work::Edit(id));
            }
        }
        Ok(jobs)
    }

    pub fn store(&self) -> &Store {
        &self.0.store
    }

    pub fn models(&self) -> &Models {
        &self.0.models
    }

    pub fn limits(&self) -> &InputLimits {
        &self.0.config.limits
    }

    /// Jobs waiting for a worker (with shared jobs: every node's).
    pub fn queued(&self) -> usize {
        if self.0.cluster.is_some() {
            return self.0.store.count_queued().unwrap_or(0);
        }
        self.0.queued.load(Ordering::SeqCst)
    }

    /// Pipelines this node runs at once (a pure API node of shared jobs: 0).
    pub fn workers(&self) -> usize {
        if self.0.cluster.is_some() {
            return self.0.config.workers;
        }
        self.0.config.workers.max(1)
    }

    pub fn subscribe(&self) -> broadcast::Receiver<String> {
        self.0.notify.subscribe()
    }

    fn enqueue(&self, work: Work) {
        if self.0.cluster.is_some() {
            // Queued in the database (the insert notified the workers of every node).
            return;
        }
        let id = match &work {
            Work::Scene(id) | Work::Edit(id) => id.clone(),
        };
        if let Ok(mut t) = self.0.tokens.lock() {
            t.insert(id, CancelToken::default());
        }
        self.0.queued.fetch_add(1, Ordering::SeqCst);
        if let Ok(q) = self.0.queue.lock() {
            // Sending fails only when every worker is gone (shutdown).
            let _ = q.send(work);
        }
    }

    /// Stores the inputs (atomically) and queues a new job; returns its id.
    ///
    /// # Errors
    /// [`SubmitError::QueueFull`] when `max_queued` jobs are waiting.
    pub fn submit(
        &self,
        photo: &[u8],
        depth: Option<&[u8]>,
        depth_scale: Option<f32>,
        intrinsics: Option<Intrinsics>,
        known_length: Option<crate::input::KnownLength>,
        object_shape: Option<crate::input::ObjectShape>,
    ) -> Result<String, SubmitError> {
        let waiting = self.queued();
        if waiting >= self.0.config.max_queued {
            return Err(SubmitError::QueueFull(waiting));
        }
        let id = store::new_job_id();
        let store = &self.0.store;
        store.put_file(&id, PHOTO_FILE, photo)?;
        if let Some(d) = depth {
            store.put_file(&id, DEPTH_FILE, d)?;
        }
        store.insert(
            &id,
            &JobParams { has_depth: depth.is_some(), depth_scale, intrinsics, known_length, object_shape },
            Some(&event_json(&JobEvent::Status(StatusEvent::new(JobStatus::Queued)))),
        )?;
        self.wake_streams(&id);
        self.enqueue(Work::Scene(id.clone()));
        Ok(id)
    }

    /// Cancels a queued or running job. Returns false when it had already finished.
    ///
    /// # Errors
    /// [`StoreError`] on database failure.
    pub fn cancel(&self, id: &str) -> Result<bool, StoreError> {
        if let Ok(t) = self.0.tokens.lock() {
            if let Some(token) = t.get(id) {
                token.cancel();
            }
        }
        let changed = self.0.store.cancel(id)?;
        if changed {
            self.emit(
                id,
                JobEvent::Status(StatusEvent {
                    error: Some("cancelled by the client".to_owned()),
                    ..StatusEvent::new(JobStatus::Cancelled)
                }),
            );
        }
        // A finished scene's running edits are cancelled with it.
        let mut edits_cancelled = false;
        for e in self.0.store.edits_of(id)?.into_iter().filter(|e| !e.status.is_terminal()) {
            edits_cancelled |= self.cancel_edit(&e.id)?;
        }
        Ok(changed || edits_cancelled)
    }

    /// Appends a contract event and wakes streams.
    fn emit(&self, id: &str, event: JobEvent) {
        self.event(id, event_json(&event));
    }

    /// Appends an event and wakes streams. Storage failures are logged, not fatal to the job.
    fn event(&self, id: &str, data: serde_json::Value) {
        if let Err(e) = self.0.store.append_event(id, &data) {
            eprintln!("zeroscene: storing an event of job {id} failed: {e}");
        }
        self.wake_streams(id);
    }

    /// Wakes this node's streams of `id` (other nodes hear the event's NOTIFY).
    fn wake_streams(&self, id: &str) {
        let _ = self.0.notify.send(id.to_owned());
    }

    fn run_job(&self, id: &str) {
        self.0.queued.fetch_sub(1, Ordering::SeqCst);
        let token = self.0.tokens.lock().ok().and_then(|t| t.get(id).cloned()).unwrap_or_default();
        let row = match self.0.store.get(id) {
            Ok(Some(r)) => r,
            _ => return self.finish_job(id),
        };
        if row.status != JobStatus::Queued || token.is_cancelled() {
            return self.finish_job(id);
        }
        if let Err(e) = self.0.store.set_status(id, JobStatus::Running, None, None) {
            eprintln!("zeroscene: job {id}: {e}");
        }
        self.emit(
            id,
            JobEvent::Status(StatusEvent { attempt: Some(row.attempts + 1), ..StatusEvent::new(JobStatus::Running) }),
        );
        self.run_job_body(id, &row, &token, None);
    }

    /// The `resumed` event of a job run again after `cause`, on `node` (e.g. ` on NODE`, or
    /// empty): the stages its checkpoint kept are not run again.
    fn resumed_event(&self, id: &str, cause: &str, node: &str) -> ResumedEvent {
        let done = self.checkpoints(id).ok().and_then(|c| c.load()).and_then(|s| s.last_stage());
        let from_stage = done.and_then(|d| Stage::ALL.get(d.index() + 1).copied());
        let message = match (done, from_stage) {
            (Some(d), Some(next)) => format!(
                "{cause}; it resumes{node} at stage {} ({} and the stages before it were kept)",
                next.name(),
                d.name()
            ),
            _ => format!("{cause}; it runs again{node} from its stored input"),
        };
        ResumedEvent { message, from_stage }
    }

    /// After a run: forgets the job's token and, unless it is queued again, its checkpoint
    /// (only needed while the job can still resume).
    fn finish_job(&self, id: &str) {
        if let Ok(mut t) = self.0.tokens.lock() {
            t.remove(id);
        }
        let still_queued = self.0.store.get(id).ok().flatten().is_some_and(|r| r.status == JobStatus::Queued);
        if !still_queued {
            let _ = self.0.store.remove_file(id, CHECKPOINT_FILE);
        }
    }

    /// Runs a job whose status is already `running` (this node's worker, or a claim of shared
    /// jobs with `owner` its lease holder) and records how it ended.
    fn run_job_body(&self, id: &str, row: &store::JobRow, token: &CancelToken, owner: Option<&str>) {
        let finish = |jobs: &Jobs| jobs.finish_job(id);
        let outcome = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| self.execute(id, &row.params, token)));
        let result = match outcome {
            Ok(r) => r,
            Err(_) => Err(JobFailure { code: "internal", message: "the pipeline panicked; this is a bug".to_owned() }),
        };
        let store = &self.0.store;
        // The final status and its event, in one transaction; with shared jobs only the lease
        // holder finishes it (never twice).
        let end =
            |status: JobStatus, error: Option<(&str, &str)>, document: Option<&serde_json::Value>, event| match store
                .set_status_held(id, status, error, document, owner, Some(&event_json(&JobEvent::Status(event))))
            {
                Ok(true) => self.wake_streams(id),
                Ok(false) => {}
                Err(e) => eprintln!("zeroscene: job {id}: {e}"),
            };
        match result {
            Ok(document) => {
                // A cancel that raced with the end of the run wins.
                if token.is_cancelled() {
                    return finish(self);
                }
                end(JobStatus::Done, None, Some(&document), StatusEvent::new(JobStatus::Done));
            }
            Err(f) if f.code == "cancelled" => {
                let _ = store.cancel(id);
            }
            Err(f) => {
                end(JobStatus::Failed, Some((&f.message, f.code)), None, StatusEvent::failed(f.message.clone(), f.code))
            }
        }
        finish(self);
    }

    /// Where job `id` keeps its pipeline state between stages (in the store, so that another
    /// node can resume it).
    fn checkpoints(&self, id: &str) -> Result<StoreCheckpoints<'_>, StoreError> {
        self.0.store.file_key(id, CHECKPOINT_FILE)?;
        Ok(StoreCheckpoints { store: &self.0.store, id: id.to_owned() })
    }

    fn execute(&self, id: &str, params: &JobParams, token: &CancelToken) -> Result<serde_json::Value, JobFailure> {
        let store = &self.0.store;
        let read = |name: &'static str| -> Result<Vec<u8>, JobFailure> {
            store
                .read_file(id, name)
                .map_err(|e| JobFailure { code: "storage", message: format!("reading the stored input failed: {e}") })
        };
        let input = PipelineInput {
            photo: read(PHOTO_FILE)?,
            depth: if params.has_depth { Some(read(DEPTH_FILE)?) } else { None },
            depth_scale: params.depth_scale,
            intrinsics: params.intrinsics,
            known_length: params.known_length,
        };
        let sink = |p: Progress| self.emit(id, JobEvent::Progress(p));
        let checkpoints = self.checkpoints(id).map_err(JobFailure::store)?;
        // A job that asked for the slab runs with volume from the silhouette off.
        let options = match params.object_shape {
            Some(shape @ crate::input::ObjectShape::Slab) => {
                let mut o = self.0.config.pipeline.clone();
                o.set_object_shape(shape);
                std::borrow::Cow::Owned(o)
            }
            _ => std::borrow::Cow::Borrowed(&self.0.config.pipeline),
        };
        let output = pipeline::run_stages(
            &input,
            &options,
            &self.0.models,
            &self.0.config.limits,
            &sink,
            token,
            Some(&checkpoints),
        )
        .map_err(JobFailure::pipeline)?;
        for (file, bytes) in &output.files {
            store.put_file(id, file.file_name(), bytes).map_err(JobFailure::store)?;
        }
        // What per-object edits start from: full-precision depth and the instances.
        store.put_file(id, edits::DEPTH_F32_FILE, &edits::depth_bytes(&output.depth_m)).map_err(JobFailure::store)?;
        let state = SceneState::new(output.instances.clone(), output.document.width, output.document.height)
            .encode()
            .map_err(JobFailure::edit)?;
        store.commit(id, &Commit { state: Some(&state), ..Default::default() }).map_err(JobFailure::store)?;
        serde_json::to_value(&output.document).map_err(|e| JobFailure { code: "internal", message: e.to_string() })
    }

    /// A download of a finished job's asset (`None` when it is missing).
    ///
    /// # Errors
    /// [`StoreError::BadId`] for an invalid id; a failed read.
    pub async fn asset(&self, id: &str, file: AssetFile) -> Result<Option<files::Download>, StoreError> {
        self.0.store.download(id, file.file_name()).await
    }

    /// A finished job's asset, whole.
    ///
    /// # Errors
    /// [`StoreError::BadId`] for an invalid id; a missing file or a failed read.
    pub fn asset_bytes(&self, id: &str, file: AssetFile) -> Result<Vec<u8>, StoreError> {
        self.0.store.read_file(id, file.file_name())
    }
}

/// A job's pipeline checkpoint, kept in the store.
struct StoreCheckpoints<'a> {
    store: &'a Store,
    id: String,
}

impl Checkpoints for StoreCheckpoints<'_> {
    fn load(&self) -> Option<PipelineState> {
        PipelineState::decode(&self.store.get_file(&self.id, CHECKPOINT_FILE).ok()??)
    }

    fn save(&self, state: &PipelineState) -> Result<(), PipelineError> {
        self.store
            .put_file(&self.id, CHECKPOINT_FILE, &state.encode()?)
            .map_err(|e| PipelineError::Encode(format!("writing the checkpoint: {e}")))
    }
}

/// The pipeline state of a running job (internal; removed when the job ends).
pub const CHECKPOINT_FILE: &str = "checkpoint.cbor";

/// How a job ended when it did not succeed.
#[derive(Debug)]
struct JobFailure {
    code: &'static str,
    message: String,
}

impl JobFailure {
    fn store(e: StoreError) -> Self {
        Self { code: "storage", message: e.to_string() }
    }
    fn edit(e: EditJobError) -> Self {
        Self { code: e.code(), message: e.to_string() }
    }
    fn pipeline(e: PipelineError) -> Self {
        let code = match &e {
            PipelineError::Input(_) | PipelineError::MissingDepthScale | PipelineError::EmbeddedDepth(_) => "bad_input",
            PipelineError::Model(_) => "model_failed",
            PipelineError::Encode(_) => "internal",
            PipelineError::Cancelled => "cancelled",
            PipelineError::Stage(_) => "stage_failed",
        };
        Self { code, message: e.to_string() }
    }
}

/// The data of an SSE `edit` event (the contract's fields, all always present).
pub fn edit_event_json(row: &EditRow, status: JobStatus, p: &EditStep) -> serde_json::Value {
    event_json(&JobEvent::Edit(EditEvent {
        edit: row.id.clone(),
        // Rows are only written from `EditJob::kind`.
        kind: row.edit_kind().unwrap_or(EditKind::Layout),
        status,
        stage: p.stage.clone(),
        fraction: p.fraction,
        message: p.message.clone(),
        implementation: p.implementation.clone(),
        file: p.file.clone(),
    }))
}

/// The stored (and streamed) JSON of an event.
pub fn event_json(event: &JobEvent) -> serde_json::Value {
    // A JobEvent is plain data: serialising it cannot fail.
    serde_json::to_value(event).unwrap_or_default()
}

/// Why a synchronous document change failed.
#[derive(Debug, thiserror::Error)]
pub enum ModifyError<E> {
    #[error(transparent)]
    Store(#[from] StoreError),
    #[error(transparent)]
    Edit(EditJobError),
    /// The caller's own refusal.
    #[error("{0}")]
    Rejected(E),
}
