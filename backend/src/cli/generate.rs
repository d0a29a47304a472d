//! `zeroscene generate PHOTO -o scene.glb`: the server's pipeline, headless, with a progress bar.

use std::path::PathBuf;

use anyhow::Context;

use crate::input::{self, InputLimits};
use crate::pipeline::{self, CancelToken, PipelineInput, Progress};

#[derive(Debug, Clone, clap::Args)]
pub struct GenerateArgs {
    /// The photo (PNG or JPEG).
    pub photo: PathBuf,
    /// Depth map (single-channel PNG, same size as the photo).
    #[arg(long)]
    pub depth: Option<PathBuf>,
    /// Metres per depth unit (e.g. 0.001 for millimetres).
    #[arg(long)]
    pub depth_scale: Option<String>,
    /// Intrinsics `fx,fy,cx,cy` in pixels.
    #[arg(long)]
    pub intrinsics: Option<String>,
    /// Output GLB. The scene document and the asset files are written next to it
    /// (`<stem>.json`, `<stem>.<asset>`).
    #[arg(short, long)]
    pub output: PathBuf,
    #[arg(long)]
    pub data_dir: Option<PathBuf>,
    #[arg(long)]
    pub models: Option<PathBuf>,
}

/// # Errors
/// Bad input, model failures, or write failures, with a readable message.
pub fn run(args: GenerateArgs) -> anyhow::Result<()> {
    let data_dir = args.data_dir.clone().unwrap_or_else(super::default_data_dir);
    let models = super::load_models(args.models.as_deref(), &data_dir)?;
    let input = PipelineInput {
        photo: std::fs::read(&args.photo).with_context(|| format!("reading {}", args.photo.display()))?,
        depth: args.depth.as_ref().map(|p| std::fs::read(p).with_context(|| format!("reading {}", p.display()))).transpose()?,
        depth_scale: args.depth_scale.as_deref().map(input::parse_depth_scale).transpose()?,
        intrinsics: args.intrinsics.as_deref().map(input::parse_intrinsics).transpose()?,
    };
    let bar = indicatif::ProgressBar::new(1000);
    bar.set_style(
        indicatif::ProgressStyle::with_template("{elapsed_precise} [{bar:40}] {percent:>3}% {msg}")
            .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar())
            .progress_chars("=> "),
    );
    let sink = |p: Progress| {
        bar.set_position((p.fraction * 1000.0) as u64);
        let imp = p.implementation.map(|i| format!(" [{i}]")).unwrap_or_default();
        bar.set_message(format!("{}: {}{imp}", p.stage.name(), p.message));
    };
    let output = pipeline::run(&input, &models, &InputLimits::default(), &sink, &CancelToken::default())?;
    bar.finish();
    let stem = args.output.with_extension("");
    let doc_path = stem.with_extension("json");
    crate::jobs::store::write_atomic(&doc_path, serde_json::to_string_pretty(&output.document)?.as_bytes())?;
    for (file, bytes) in &output.files {
        let path = if *file == pipeline::AssetFile::SceneGlb { args.output.clone() } else { PathBuf::from(format!("{}.{}", stem.display(), file.file_name())) };
        crate::jobs::store::write_atomic(&path, bytes)?;
    }
    for s in &output.document.stages {
        println!("{:<12} {:?} {} {}", s.stage.name(), s.status, s.implementation.clone().unwrap_or_default(), s.message);
    }
    println!("scene document: {}", doc_path.display());
    println!("scene GLB: {}", args.output.display());
    Ok(())
}
