//! `zeroscene generate PHOTO -o scene.glb`: the server's pipeline, headless, with a progress bar.

use std::path::PathBuf;

use anyhow::Context;

use crate::input::InputLimits;
use crate::pipeline::{self, CancelToken, PipelineOptions, Progress};

/// The pipeline options given by the command line.
///
/// # Errors
/// A malformed `--mesh` or `--device`, an unreadable mesh file, `--device gpu` without an adapter.
pub fn options_from_args(args: &GenerateArgs) -> anyhow::Result<PipelineOptions> {
    let mut options =
        PipelineOptions::default().with_layout_schedule(args.schedule.layout_epochs, args.schedule.layout_iterations);
    options.gpu = crate::compute::ComputeDevice::parse(&args.device)?.open("zeroscene generate")?;
    args.input.apply(&mut options);
    if args.paper {
        // The paper's layout exactly (Sec. 3.1, 4.1): no unbiased refinement (issue 19).
        options.scene.layout.refine.enabled = false;
        // No physics-aware correction either (beyond the paper, issue 16): measured only.
        options.scene.physics = None;
    }
    for m in &args.meshes {
        let (id, path) = m.split_once('=').with_context(|| format!("--mesh `{m}`: expected ID=PATH"))?;
        let id: u32 = id.trim().parse().with_context(|| format!("--mesh `{m}`: ID must be an instance number"))?;
        let bytes = std::fs::read(path).with_context(|| format!("reading {path}"))?;
        let name = std::path::Path::new(path).file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
        options.scene.uploaded_meshes.push((id, bytes, name));
    }
    Ok(options)
}

#[derive(Debug, Clone, clap::Args)]
pub struct GenerateArgs {
    /// The photo (PNG or JPEG).
    pub photo: PathBuf,
    #[command(flatten)]
    pub input: super::args::PhotoInputArgs,
    /// Output GLB. The scene document and the asset files are written next to it
    /// (`<stem>.json`, `<stem>.<asset>`).
    #[arg(short, long)]
    pub output: PathBuf,
    #[command(flatten)]
    pub schedule: super::args::ScheduleArgs,
    /// Use this mesh (GLB, glTF, OBJ, PLY) for instance ID instead of image-to-3D: `ID=PATH`.
    /// Repeatable.
    #[arg(long = "mesh", value_name = "ID=PATH")]
    pub meshes: Vec<String>,
    /// Where the GPU kernels run (layout, background placement): `auto` (a hardware GPU if the
    /// machine has one, never a software adapter), `cpu`, or `gpu` (the adapter wgpu picks,
    /// lavapipe included).
    #[arg(long, default_value = "auto")]
    pub device: String,
    /// The paper's layout configuration exactly (no unbiased refinement of the poses, issue 19).
    #[arg(long)]
    pub paper: bool,
    #[command(flatten)]
    pub model_args: super::args::ModelArgs,
}

/// # Errors
/// Bad input, model failures, or write failures, with a readable message.
pub fn run(args: GenerateArgs) -> anyhow::Result<()> {
    let models = args.model_args.load()?;
    let input = args.input.read(&args.photo)?;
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
    let options = options_from_args(&args)?;
    let output =
        pipeline::run_with_options(&input, &options, &models, &InputLimits::default(), &sink, &CancelToken::default())?;
    bar.finish();
    let stem = args.output.with_extension("");
    let doc_path = stem.with_extension("json");
    crate::jobs::store::write_atomic(&doc_path, serde_json::to_string_pretty(&output.document)?.as_bytes())?;
    for (file, bytes) in &output.files {
        let path = if *file == pipeline::AssetFile::SceneGlb {
            args.output.clone()
        } else {
            PathBuf::from(format!("{}.{}", stem.display(), file.file_name()))
        };
        crate::jobs::store::write_atomic(&path, bytes)?;
    }
    for s in &output.document.stages {
        println!(
            "{:<12} {:?} {:>8} ms {} {}",
            s.stage.name(),
            s.status,
            s.duration_ms,
            s.implementation.clone().unwrap_or_default(),
            s.message
        );
    }
    println!("scene document: {}", doc_path.display());
    println!("scene GLB: {}", args.output.display());
    Ok(())
}
