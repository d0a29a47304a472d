//! `zeroscene serve`: the HTTP server.

use std::net::SocketAddr;
use std::path::PathBuf;

use crate::api::{self, AppState};
use crate::input::InputLimits;
use crate::jobs::{Jobs, JobsConfig};
use crate::models::Models;

/// Options of `serve` (clap parses them in `main.rs`).
#[derive(Debug, Clone, clap::Args)]
pub struct ServeArgs {
    #[arg(long, default_value_t = 8080)]
    pub port: u16,
    #[arg(long, default_value = "127.0.0.1")]
    pub host: String,
    /// Data dir (database, job files, installed models). Default: env ZEROSCENE_DATA_DIR or <workspace>/.data.
    #[arg(long)]
    pub data_dir: Option<PathBuf>,
    /// Models config (TOML); see `models::config`.
    #[arg(long)]
    pub models: Option<PathBuf>,
    /// Built web app to serve at `/`. Default: <workspace>/target/web.
    #[arg(long)]
    pub static_dir: Option<PathBuf>,
    /// Bearer token required on the API (for self-hosted deployments).
    #[arg(long, env = "ZEROSCENE_TOKEN", hide_env_values = true)]
    pub token: Option<String>,
    /// Pipelines running at once.
    #[arg(long, default_value_t = 1)]
    pub workers: usize,
    /// Jobs allowed to wait in the queue.
    #[arg(long, default_value_t = 256)]
    pub max_queued: usize,
    /// Largest upload per file, in MiB.
    #[arg(long, default_value_t = 40)]
    pub max_upload_mib: usize,
    /// Layout restarts per object (default: the paper's 20; relief meshes use one).
    #[arg(long)]
    pub layout_epochs: Option<usize>,
    /// Layout iterations per restart (default: the paper's 2,000).
    #[arg(long)]
    pub layout_iterations: Option<usize>,
    /// Where the GPU kernels run (layout, background placement, texture edits): `auto` (a
    /// hardware GPU if the machine has one, never a software adapter), `cpu`, or `gpu` (the
    /// adapter wgpu picks, lavapipe included).
    #[arg(long, default_value = "auto")]
    pub device: String,
    /// Jobs shared with other nodes (PostgreSQL + an S3-compatible store); off by default.
    #[command(flatten)]
    pub shared: SharedArgs,
}

/// Sharing jobs with other nodes: `--database postgres://... --store s3://...` (see
/// DEPLOYMENT.md). Without them the node keeps everything in `<data-dir>` (SQLite + files).
#[derive(Debug, Clone, Default, clap::Args)]
pub struct SharedArgs {
    /// PostgreSQL for jobs, events and the queue: `postgres://USER@HOST[:PORT]/DB` (the password
    /// from `PGPASSWORD`, or in the URL). Needs `--store`.
    #[arg(long, env = "ZEROSCENE_DATABASE", hide_env_values = true)]
    pub database: Option<String>,
    /// Object store for the jobs' files: `s3://BUCKET/PREFIX` (credentials from
    /// `AWS_ACCESS_KEY_ID`, `AWS_SECRET_ACCESS_KEY`, `AWS_SESSION_TOKEN`, `AWS_REGION`).
    #[arg(long, env = "ZEROSCENE_STORE")]
    pub store: Option<String>,
    /// A custom S3 endpoint (MinIO, Ceph, s3s-fs...): path-style requests, plain HTTP allowed.
    #[arg(long, env = "ZEROSCENE_S3_ENDPOINT")]
    pub s3_endpoint: Option<String>,
    /// Downloads answer with a redirect to a presigned URL valid this many seconds (0: the
    /// bytes pass through the API node).
    #[arg(long, default_value_t = 0)]
    pub presign_seconds: u64,
    /// Seconds a claimed job stays this node's without a heartbeat; a node that dies hands its
    /// jobs on after this long.
    #[arg(long, default_value_t = 30)]
    pub lease_seconds: u64,
}

impl SharedArgs {
    /// The cluster settings, when both `--database` and `--store` are given.
    ///
    /// # Errors
    /// When only one of them is given.
    pub fn cluster(&self) -> anyhow::Result<Option<crate::jobs::ClusterConfig>> {
        match (&self.database, &self.store) {
            (None, None) => Ok(None),
            (Some(database), Some(store)) => Ok(Some(crate::jobs::ClusterConfig {
                database: database.clone(),
                store: crate::jobs::files::S3Settings {
                    url: store.clone(),
                    endpoint: self.s3_endpoint.clone(),
                    presign: (self.presign_seconds > 0).then(|| std::time::Duration::from_secs(self.presign_seconds)),
                },
                lease: std::time::Duration::from_secs(self.lease_seconds.max(1)),
                node: crate::jobs::cluster::node_name(),
            })),
            _ => anyhow::bail!("--database and --store go together (jobs shared with other nodes need both)"),
        }
    }
}

/// A started server.
pub struct Server {
    pub addr: SocketAddr,
    pub jobs: Jobs,
    shutdown: Option<tokio::sync::oneshot::Sender<()>>,
    handle: tokio::task::JoinHandle<std::io::Result<()>>,
}

impl Server {
    /// Stops accepting, finishes open responses and returns.
    pub async fn stop(mut self) {
        if let Some(tx) = self.shutdown.take() {
            let _ = tx.send(());
        }
        let _ = self.handle.await;
    }
}

/// What every node that runs pipelines (serve, worker) sets up the same way.
pub(super) struct NodeSetup {
    pub data_dir: Option<PathBuf>,
    pub models: Option<PathBuf>,
    pub device: String,
    pub layout_epochs: Option<usize>,
    pub layout_iterations: Option<usize>,
}

impl NodeSetup {
    /// The data dir (created), the models (`given`, or loaded from the config) and the pipeline
    /// options on the chosen device; `who` names the node in the device's messages.
    pub async fn open(
        &self,
        who: &'static str,
        given: Option<Models>,
    ) -> anyhow::Result<(PathBuf, Models, crate::pipeline::PipelineOptions)> {
        let data_dir = self.data_dir.clone().unwrap_or_else(super::default_data_dir);
        std::fs::create_dir_all(&data_dir)?;
        let models = match given {
            Some(m) => m,
            None => {
                let (m, d) = (self.models.clone(), data_dir.clone());
                tokio::task::spawn_blocking(move || super::load_models(m.as_deref(), &d)).await??
            }
        };
        let device = crate::compute::ComputeDevice::parse(&self.device)?;
        let gpu = tokio::task::spawn_blocking(move || device.open(who)).await??;
        let pipeline = crate::pipeline::PipelineOptions {
            gpu,
            ..crate::pipeline::PipelineOptions::default()
                .with_layout_schedule(self.layout_epochs, self.layout_iterations)
        };
        Ok((data_dir, models, pipeline))
    }
}

/// Binds and starts the server on the current tokio runtime.
///
/// # Errors
/// When the data dir, the models or the socket cannot be set up.
pub async fn start(args: &ServeArgs, models: Option<Models>) -> anyhow::Result<Server> {
    let node = NodeSetup {
        data_dir: args.data_dir.clone(),
        models: args.models.clone(),
        device: args.device.clone(),
        layout_epochs: args.layout_epochs,
        layout_iterations: args.layout_iterations,
    };
    let (data_dir, models, pipeline) = node.open("zeroscene serve", models).await?;
    let limits = InputLimits { max_upload_bytes: args.max_upload_mib * 1024 * 1024, ..InputLimits::default() };
    let cluster = args.shared.cluster()?;
    let config = JobsConfig {
        data_dir: data_dir.clone(),
        workers: args.workers,
        max_queued: args.max_queued,
        limits,
        pipeline,
        cluster,
    };
    let jobs = tokio::task::spawn_blocking(move || Jobs::start(config, models)).await??;
    let static_dir = args.static_dir.clone().unwrap_or_else(|| super::workspace_root().join("target/web"));
    let token = args.token.clone().filter(|t| !t.is_empty());
    let app = api::router(AppState { jobs: jobs.clone(), token }, Some(static_dir));
    let listener = tokio::net::TcpListener::bind((args.host.as_str(), args.port)).await?;
    let addr = listener.local_addr()?;
    let (tx, rx) = tokio::sync::oneshot::channel::<()>();
    let handle = tokio::spawn(async move {
        axum::serve(listener, app)
            .with_graceful_shutdown(async move {
                let _ = rx.await;
            })
            .await
    });
    Ok(Server { addr, jobs, shutdown: Some(tx), handle })
}

/// Runs until Ctrl-C.
///
/// # Errors
/// See [`start`].
pub async fn run(args: ServeArgs) -> anyhow::Result<()> {
    let server = start(&args, None).await?;
    println!("zeroscene {} listening on http://{}", api::VERSION, server.addr);
    for (role, r) in server.jobs.models().report() {
        println!("  {role:<17} {}", r.implementation);
    }
    tokio::signal::ctrl_c().await?;
    println!("shutting down");
    server.stop().await;
    Ok(())
}
