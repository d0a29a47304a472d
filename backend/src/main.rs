//! `zeroscene`: server and CLI.

use clap::{Parser, Subcommand};
use zeroscene::cli;

#[derive(Debug, Parser)]
#[command(name = "zeroscene", version, about = "Single photo -> editable 3D scene (ZeroScene).")]
struct Cli {
    #[command(subcommand)]
    command: Verb,
}

#[derive(Debug, Subcommand)]
enum Verb {
    /// Start the HTTP server (API + web app).
    Serve(cli::serve::ServeArgs),
    /// Run shared jobs' stages, claimed from PostgreSQL (no HTTP; see DEPLOYMENT.md).
    Worker(cli::worker::WorkerArgs),
    /// Run the pipeline on one photo and write the scene.
    Generate(cli::generate::GenerateArgs),
    /// Time the segmenter (ISNet) at 1024x1024.
    BenchSegment(cli::bench::BenchSegmentArgs),
    /// Time the whole pipeline per stage on the shared photos and the YCB-Video frame.
    BenchPipeline(cli::bench_pipeline::BenchPipelineArgs),
    /// Fit the pose of each given asset to an RGB-D frame (bring your own assets).
    Layout(cli::layout::LayoutArgs),
    /// Run layout on an evaluation data set and print metrics.
    Eval(cli::eval::EvalArgs),
    /// Run the whole pipeline on an evaluation frame (no labels given) and print metrics.
    EvalPipeline(cli::eval_pipeline::EvalPipelineArgs),
    /// Photo fidelity of the generated (or a given) scene: input-view PSNR/SSIM, instance IoU,
    /// holes of orbited views, contact sheets.
    EvalPhoto(cli::eval_photo::EvalPhotoArgs),
    /// Instances of the pipeline against ground-truth masks (YCB-Video labels, BOP renders).
    EvalInstances(cli::eval_instances::EvalInstancesArgs),
    /// The camera (focal length, gravity) estimated from each photo's lines against ground truth.
    EvalGeometry(cli::eval_geometry::EvalGeometryArgs),
    /// Drop test of a scene GLB with rapier3d: per object penetration, floating gap and drift.
    EvalPhysics(cli::eval_physics::EvalPhysicsArgs),
    /// Texture a mesh from a text prompt (paper Sec. 3.3) and write a GLB.
    Texture(cli::texture::TextureArgs),
    /// Write the scene (a GLB) for a simulator: MJCF (MuJoCo) or URDF with its meshes.
    Export(cli::export::ExportArgs),
    // --- more subcommands: add a variant here (one line each), e.g.
    // Texture(cli::texture::TextureArgs),
}

fn main() -> anyhow::Result<()> {
    let cli = Cli::parse();
    match cli.command {
        Verb::Serve(args) => {
            let runtime = tokio::runtime::Builder::new_multi_thread().enable_all().build()?;
            runtime.block_on(cli::serve::run(args))
        }
        Verb::Worker(args) => {
            let runtime = tokio::runtime::Builder::new_multi_thread().enable_all().build()?;
            runtime.block_on(cli::worker::run(args))
        }
        Verb::Generate(args) => cli::generate::run(args),
        Verb::BenchSegment(args) => cli::bench::run(args),
        Verb::BenchPipeline(args) => cli::bench_pipeline::run(args),
        Verb::Layout(args) => cli::layout::run(args),
        Verb::Eval(args) => cli::eval::run(args),
        Verb::EvalPipeline(args) => cli::eval_pipeline::run(args),
        Verb::EvalPhoto(args) => cli::eval_photo::run(args),
        Verb::EvalInstances(args) => cli::eval_instances::run(args),
        Verb::EvalGeometry(args) => cli::eval_geometry::run(args),
        Verb::EvalPhysics(args) => cli::eval_physics::run(args),
        Verb::Texture(args) => cli::texture::run(args),
        Verb::Export(args) => cli::export::run(args),
        // --- and dispatch it here (one line each), e.g.
        // Verb::Texture(args) => cli::texture::run(args),
    }
}
