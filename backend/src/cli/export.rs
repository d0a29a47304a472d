//! `zeroscene export SCENE.glb --format urdf|mjcf -o DIR`: the scene for a simulator, with
//! its meshes (see `zeroscene_core::physics::sim` for the layout and the frame).

use std::path::PathBuf;

use anyhow::Context;
use zeroscene_core::physics::SimFormat;

#[derive(Debug, Clone, clap::Args)]
pub struct ExportArgs {
    /// A scene GLB written by ZeroScene (its physics extensions are used when present, else the
    /// physics is measured from its scene).
    pub scene: PathBuf,
    /// `mjcf` (MuJoCo, writes DIR/scene.xml) or `urdf` (DIR/scene.urdf).
    #[arg(long)]
    pub format: String,
    /// Output folder (created; meshes go to DIR/meshes).
    #[arg(short, long)]
    pub output: PathBuf,
}

/// Runs the export.
///
/// # Errors
/// An unknown format, an unreadable or foreign GLB, a folder that cannot be written.
pub fn run(args: ExportArgs) -> anyhow::Result<()> {
    let format = SimFormat::parse(&args.format)
        .with_context(|| format!("--format `{}`: expected `urdf` or `mjcf`", args.format))?;
    let glb = std::fs::read(&args.scene).with_context(|| format!("reading {}", args.scene.display()))?;
    let files = crate::export::simulator_files(&glb, format).map_err(anyhow::Error::msg)?;
    for f in &files {
        let path = args.output.join(&f.path);
        if let Some(dir) = path.parent() {
            std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
        }
        std::fs::write(&path, &f.bytes).with_context(|| format!("writing {}", path.display()))?;
    }
    println!("{}: {} files", args.output.join(format.scene_file()).display(), files.len());
    Ok(())
}
