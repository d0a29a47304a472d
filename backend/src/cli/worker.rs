//! `zeroscene worker`: runs shared jobs' stages (no HTTP), claiming them from PostgreSQL and
//! keeping their files in the object store (see `jobs::cluster` and DEPLOYMENT.md).

use std::path::PathBuf;

use crate::input::InputLimits;
use crate::jobs::{Jobs, JobsConfig};

/// Options of `worker`.
#[derive(Debug, Clone, clap::Args)]
pub struct WorkerArgs {
    /// Where jobs are shared (`--database` and `--store` are required here).
    #[command(flatten)]
    pub shared: super::serve::SharedArgs,
    /// Pipelines running at once on this machine.
    #[arg(long, default_value_t = 1)]
    pub workers: usize,
    /// Data dir (installed models). Default: env ZEROSCENE_DATA_DIR or <workspace>/.data.
    #[arg(long)]
    pub data_dir: Option<PathBuf>,
    /// Models config (TOML); see `models::config`.
    #[arg(long)]
    pub models: Option<PathBuf>,
    /// Largest input per file, in MiB (as the API nodes').
    #[arg(long, default_value_t = 40)]
    pub max_upload_mib: usize,
    /// Layout restarts per object (default: the paper's 20; relief meshes use one).
    #[arg(long)]
    pub layout_epochs: Option<usize>,
    /// Layout iterations per restart (default: the paper's 2,000).
    #[arg(long)]
    pub layout_iterations: Option<usize>,
    /// Where the GPU kernels run: `auto`, `cpu` or `gpu` (as `serve --device`).
    #[arg(long, default_value = "auto")]
    pub device: String,
}

/// Runs until Ctrl-C or SIGTERM (a stopped worker's jobs go to another when its leases end).
///
/// # Errors
/// Bad settings, an unreachable database or store, models that cannot be loaded.
pub async fn run(args: WorkerArgs) -> anyhow::Result<()> {
    let Some(cluster) = args.shared.cluster()? else {
        anyhow::bail!("zeroscene worker needs --database postgres://... and --store s3://...");
    };
    anyhow::ensure!(args.workers > 0, "--workers must be at least 1");
    let setup = super::serve::NodeSetup {
        data_dir: args.data_dir.clone(),
        models: args.models.clone(),
        device: args.device.clone(),
        layout_epochs: args.layout_epochs,
        layout_iterations: args.layout_iterations,
    };
    let (data_dir, models, pipeline) = setup.open("zeroscene worker", None).await?;
    let node = cluster.node.clone();
    let config = JobsConfig {
        data_dir,
        workers: args.workers,
        max_queued: usize::MAX,
        limits: InputLimits { max_upload_bytes: args.max_upload_mib * 1024 * 1024, ..InputLimits::default() },
        pipeline,
        cluster: Some(cluster),
    };
    let jobs = tokio::task::spawn_blocking(move || Jobs::start(config, models)).await??;
    println!("zeroscene {} worker {node}: {} pipeline(s)", crate::api::VERSION, jobs.workers());
    for (role, r) in jobs.models().report() {
        println!("  {role:<17} {}", r.implementation);
    }
    let mut term = tokio::signal::unix::signal(tokio::signal::unix::SignalKind::terminate())?;
    tokio::select! {
        r = tokio::signal::ctrl_c() => r?,
        _ = term.recv() => {}
    }
    println!("worker {node} stopping");
    Ok(())
}
