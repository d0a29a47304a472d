//! Scene jobs: accepted uploads run on a bounded pool of worker threads (CPU-heavy work never
//! runs on the async runtime), persist in [`store::Store`], survive restarts and can be cancelled.
//!
//! On start, jobs found `running` (the server stopped mid-run) are resumed: they get a
//! `resumed` event and run again from their stored input; `queued` jobs are re-queued in order.

pub mod store;

use std::collections::HashMap;
use std::path::PathBuf;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::{mpsc, Arc, Mutex};

use serde_json::json;
use tokio::sync::broadcast;

use crate::input::{InputLimits, Intrinsics};
use crate::models::Models;
use crate::pipeline::{self, AssetFile, CancelToken, PipelineError, PipelineInput, Progress};
use store::{JobParams, JobStatus, Store, StoreError};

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
    queue: Mutex<mpsc::Sender<String>>,
    queued: AtomicUsize,
    tokens: Mutex<HashMap<String, CancelToken>>,
    /// Wakes event streams: carries the id of the job that got a new event.
    notify: broadcast::Sender<String>,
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
        let store = Store::open(&config.data_dir)?;
        let (tx, rx) = mpsc::channel::<String>();
        let (notify, _) = broadcast::channel(1024);
        let jobs = Jobs(Arc::new(Inner {
            store,
            models,
            config,
            queue: Mutex::new(tx),
            queued: AtomicUsize::new(0),
            tokens: Mutex::new(HashMap::new()),
            notify,
        }));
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
                    let Ok(id) = next else { return };
                    let Some(inner) = weak.upgrade() else { return };
                    Jobs(inner).run_job(&id);
                })
                .map_err(|source| StoreError::Io { path: PathBuf::from("<worker thread>"), source })?;
        }
        for id in jobs.0.store.ids_with_status(JobStatus::Running)? {
            let attempts = jobs.0.store.get(&id)?.map(|r| r.attempts).unwrap_or(0);
            if attempts >= MAX_ATTEMPTS {
                // A job that keeps taking the server down is not retried for ever.
                let reason = format!("interrupted by a server restart {attempts} times; not retried again");
                jobs.0.store.set_status(&id, JobStatus::Failed, Some((&reason, "interrupted")), None)?;
                jobs.event(&id, json!({"type": "status", "status": "failed", "error": reason, "code": "interrupted"}));
                continue;
            }
            jobs.0.store.set_status(&id, JobStatus::Queued, None, None)?;
            jobs.event(&id, json!({"type": "resumed", "message": "the server restarted during this job; it runs again from its stored input"}));
            jobs.enqueue(id);
        }
        for id in jobs.0.store.ids_with_status(JobStatus::Queued)? {
            if !jobs.0.tokens.lock().map(|t| t.contains_key(&id)).unwrap_or(false) {
                jobs.enqueue(id);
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

    /// Jobs waiting for a worker.
    pub fn queued(&self) -> usize {
        self.0.queued.load(Ordering::SeqCst)
    }

    pub fn workers(&self) -> usize {
        self.0.config.workers.max(1)
    }

    pub fn subscribe(&self) -> broadcast::Receiver<String> {
        self.0.notify.subscribe()
    }

    fn enqueue(&self, id: String) {
        if let Ok(mut t) = self.0.tokens.lock() {
            t.insert(id.clone(), CancelToken::default());
        }
        self.0.queued.fetch_add(1, Ordering::SeqCst);
        if let Ok(q) = self.0.queue.lock() {
            // Sending fails only when every worker is gone (shutdown).
            let _ = q.send(id);
        }
    }

    /// Stores the inputs (atomically) and queues a new job; returns its id.
    ///
    /// # Errors
    /// [`SubmitError::QueueFull`] when `max_queued` jobs are waiting.
    pub fn submit(&self, photo: &[u8], depth: Option<&[u8]>, depth_scale: Option<f32>, intrinsics: Option<Intrinsics>) -> Result<String, SubmitError> {
        let waiting = self.queued();
        if waiting >= self.0.config.max_queued {
            return Err(SubmitError::QueueFull(waiting));
        }
        let id = store::new_job_id();
        let store = &self.0.store;
        store::write_atomic(&store.file_path(&id, PHOTO_FILE)?, photo)?;
        if let Some(d) = depth {
            store::write_atomic(&store.file_path(&id, DEPTH_FILE)?, d)?;
        }
        store.insert(&id, &JobParams { has_depth: depth.is_some(), depth_scale, intrinsics })?;
        self.event(&id, json!({"type": "status", "status": "queued"}));
        self.enqueue(id.clone());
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
            self.event(id, json!({"type": "status", "status": "cancelled", "error": "cancelled by the client"}));
        }
        Ok(changed)
    }

    /// Appends an event and wakes streams. Storage failures are logged, not fatal to the job.
    fn event(&self, id: &str, data: serde_json::Value) {
        if let Err(e) = self.0.store.append_event(id, &data) {
            eprintln!("zeroscene: storing an event of job {id} failed: {e}");
        }
        let _ = self.0.notify.send(id.to_owned());
    }

    fn run_job(&self, id: &str) {
        self.0.queued.fetch_sub(1, Ordering::SeqCst);
        let token = self.0.tokens.lock().ok().and_then(|t| t.get(id).cloned()).unwrap_or_default();
        let finish = |jobs: &Jobs| {
            if let Ok(mut t) = jobs.0.tokens.lock() {
                t.remove(id);
            }
        };
        let row = match self.0.store.get(id) {
            Ok(Some(r)) => r,
            _ => return finish(self),
        };
        if row.status != JobStatus::Queued || token.is_cancelled() {
            return finish(self);
        }
        if let Err(e) = self.0.store.set_status(id, JobStatus::Running, None, None) {
            eprintln!("zeroscene: job {id}: {e}");
        }
        self.event(id, json!({"type": "status", "status": "running", "attempt": row.attempts + 1}));
        let outcome = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| self.execute(id, &row.params, &token)));
        let result = match outcome {
            Ok(r) => r,
            Err(_) => Err(JobFailure { code: "internal", message: "the pipeline panicked; this is a bug".to_owned() }),
        };
        let store = &self.0.store;
        match result {
            Ok(document) => {
                // A cancel that raced with the end of the run wins.
                if token.is_cancelled() {
                    return finish(self);
                }
                if let Err(e) = store.set_status(id, JobStatus::Done, None, Some(&document)) {
                    eprintln!("zeroscene: job {id}: {e}");
                }
                self.event(id, json!({"type": "status", "status": "done"}));
            }
            Err(f) if f.code == "cancelled" => {
                let _ = store.cancel(id);
            }
            Err(f) => {
                if let Err(e) = store.set_status(id, JobStatus::Failed, Some((&f.message, f.code)), None) {
                    eprintln!("zeroscene: job {id}: {e}");
                }
                self.event(id, json!({"type": "status", "status": "failed", "error": f.message, "code": f.code}));
            }
        }
        finish(self);
    }

    fn execute(&self, id: &str, params: &JobParams, token: &CancelToken) -> Result<serde_json::Value, JobFailure> {
        let store = &self.0.store;
        let read = |name: &'static str| -> Result<Vec<u8>, JobFailure> {
            let path = store.file_path(id, name).map_err(JobFailure::store)?;
            std::fs::read(&path).map_err(|e| JobFailure { code: "storage", message: format!("reading the stored input failed: {e}") })
        };
        let input = PipelineInput {
            photo: read(PHOTO_FILE)?,
            depth: if params.has_depth { Some(read(DEPTH_FILE)?) } else { None },
            depth_scale: params.depth_scale,
            intrinsics: params.intrinsics,
        };
        let sink = |p: Progress| {
            let mut v = serde_json::to_value(&p).unwrap_or_default();
            if let Some(o) = v.as_object_mut() {
                o.insert("type".to_owned(), json!("progress"));
            }
            self.event(id, v);
        };
        let output = pipeline::run_with_options(&input, &self.0.config.pipeline, &self.0.models, &self.0.config.limits, &sink, token).map_err(JobFailure::pipeline)?;
        for (file, bytes) in &output.files {
            store::write_atomic(&store.file_path(id, file.file_name()).map_err(JobFailure::store)?, bytes).map_err(JobFailure::store)?;
        }
        serde_json::to_value(&output.document).map_err(|e| JobFailure { code: "internal", message: e.to_string() })
    }

    /// Path of a finished job's asset.
    ///
    /// # Errors
    /// [`StoreError::BadId`] for an invalid id.
    pub fn asset_path(&self, id: &str, file: AssetFile) -> Result<PathBuf, StoreError> {
        self.0.store.file_path(id, file.file_name())
    }
}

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
