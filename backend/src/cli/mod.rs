//! CLI subcommands. Each lives in its own module; `main.rs` only parses and dispatches.

pub mod args;
pub mod bench;
pub mod bench_pipeline;
pub mod eval;
pub mod eval_geometry;
pub mod eval_instances;
pub mod eval_photo;
pub mod eval_physics;
pub mod eval_pipeline;
pub mod export;
pub mod generate;
pub mod layout;
pub mod serve;
pub mod texture;
pub mod worker;

use std::path::{Path, PathBuf};

use crate::models::{Models, ModelsConfig};

/// The workspace root when run from the source tree (for default data/static dirs), else ".".
pub fn workspace_root() -> PathBuf {
    let manifest = Path::new(env!("CARGO_MANIFEST_DIR"));
    manifest
        .parent()
        .filter(|p| p.join("Cargo.toml").is_file())
        .map(Path::to_path_buf)
        .unwrap_or_else(|| PathBuf::from("."))
}

/// Default data dir: env `ZEROSCENE_DATA_DIR`, else `<workspace>/.data`.
pub fn default_data_dir() -> PathBuf {
    std::env::var_os("ZEROSCENE_DATA_DIR").map(PathBuf::from).unwrap_or_else(|| workspace_root().join(".data"))
}

/// Loads the models config (if given) and builds every role.
///
/// # Errors
/// A readable message when the config is invalid or a configured model cannot be loaded.
pub fn load_models(models_toml: Option<&Path>, data_dir: &Path) -> anyhow::Result<Models> {
    let cfg = match models_toml {
        Some(p) => ModelsConfig::load(p)?,
        None => ModelsConfig::default(),
    };
    Ok(Models::from_config(&cfg, data_dir)?)
}
