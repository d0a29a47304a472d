//! `zeroscene bench-pipeline`: the whole photo -> scene pipeline on a set of inputs, timed per
//! stage (the scene document's stage durations), printed as one table.
//!
//! ```text
//! zeroscene bench-pipeline [--photo PATH ...] [--ycbv DIR] [--device auto|cpu|gpu] \
//!   [--layout-epochs N] [--layout-iterations N] [--runs N] [--models MODELS.toml] [--json OUT]
//! ```
//! Without `--photo` / `--ycbv`: every `*.jpg` of `<workspace>/../shared/eval-data/photos` and
//! the YCB-Video frame `<workspace>/../shared/eval-data/ycbv` (000001-color.png + depth, its
//! intrinsics `1066.778,1067.487,312.9869,241.3109`, depth scale 0.0001). Each input runs
//! `--runs` times (default 2: the first loads the models and compiles the GPU kernels); the
//! table gives the last run, and the first run's total.

use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::Context;

use crate::input::{InputLimits, Intrinsics};
use crate::pipeline::{self, CancelToken, PipelineInput, Progress, Stage};

/// The YCB-Video frame's intrinsics and depth scale (its `000001-gt.json`).
pub const YCBV_INTRINSICS: Intrinsics = Intrinsics { fx: 1066.778, fy: 1067.487, cx: 312.9869, cy: 241.3109 };
pub const YCBV_DEPTH_SCALE: f32 = 0.0001;

#[derive(Debug, Clone, clap::Args)]
pub struct BenchPipelineArgs {
    /// A photo without depth (PNG/JPEG). Repeatable.
    #[arg(long = "photo")]
    pub photos: Vec<PathBuf>,
    /// A YCB-Video frame folder (000001-color.png, 000001-depth.png).
    #[arg(long)]
    pub ycbv: Option<PathBuf>,
    /// `auto`, `cpu` or `gpu` (see `zeroscene serve --help`).
    #[arg(long, default_value = "auto")]
    pub device: String,
    #[command(flatten)]
    pub schedule: super::args::ScheduleArgs,
    /// Runs per input; the table shows the last.
    #[arg(long, default_value_t = 2)]
    pub runs: usize,
    #[arg(long)]
    pub data_dir: Option<PathBuf>,
    #[arg(long)]
    pub models: Option<PathBuf>,
    /// Also write the timings as JSON.
    #[arg(long)]
    pub json: Option<PathBuf>,
}

/// One input of the benchmark.
struct BenchInput {
    name: String,
    input: PipelineInput,
}

fn read(path: &Path) -> anyhow::Result<Vec<u8>> {
    std::fs::read(path).with_context(|| format!("reading {}", path.display()))
}

fn inputs(args: &BenchPipelineArgs) -> anyhow::Result<Vec<BenchInput>> {
    let eval = super::workspace_root().join("../shared/eval-data");
    let mut photos = args.photos.clone();
    let mut ycbv = args.ycbv.clone();
    if photos.is_empty() && ycbv.is_none() {
        let dir = eval.join("photos");
        let mut found: Vec<PathBuf> = std::fs::read_dir(&dir)
            .with_context(|| format!("no --photo / --ycbv given and {} cannot be read", dir.display()))?
            .filter_map(|e| e.ok().map(|e| e.path()))
            .filter(|p| p.extension().is_some_and(|x| x.eq_ignore_ascii_case("jpg")))
            .collect();
        found.sort();
        photos = found;
        ycbv = Some(eval.join("ycbv"));
    }
    let mut out = Vec::new();
    if let Some(dir) = ycbv {
        out.push(BenchInput {
            name: "ycbv/000001".to_owned(),
            input: PipelineInput {
                photo: read(&dir.join("000001-color.png"))?,
                depth: Some(read(&dir.join("000001-depth.png"))?),
                depth_scale: Some(YCBV_DEPTH_SCALE),
                intrinsics: Some(YCBV_INTRINSICS),
                known_length: None,
            },
        });
    }
    for p in photos {
        let name = p.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
        out.push(BenchInput {
            name,
            input: PipelineInput {
                photo: read(&p)?,
                depth: None,
                depth_scale: None,
                intrinsics: None,
                known_length: None,
            },
        });
    }
    Ok(out)
}

/// One input's timings (milliseconds per stage, in [`Stage::ALL`] order).
#[derive(Debug, Clone, serde::Serialize)]
struct Timing {
    input: String,
    pixels: String,
    stages_ms: Vec<(String, u64)>,
    total_ms: u64,
    first_run_total_ms: u64,
    objects: usize,
    layout: String,
    segment: String,
}

/// # Errors
/// Unreadable inputs, bad `--device`, model or pipeline failures.
pub fn run(args: BenchPipelineArgs) -> anyhow::Result<()> {
    let data_dir = args.data_dir.clone().unwrap_or_else(super::default_data_dir);
    let models = super::load_models(args.models.as_deref(), &data_dir)?;
    let mut options = pipeline::PipelineOptions::default()
        .with_layout_schedule(args.schedule.layout_epochs, args.schedule.layout_iterations);
    let device = crate::compute::ComputeDevice::parse(&args.device)?;
    options.gpu = device.open("zeroscene bench-pipeline")?;
    let adapter = options.gpu.as_ref().map(|g| g.adapter_summary()).unwrap_or_else(|| "none (CPU)".to_owned());
    let lc = &options.scene.layout;
    println!(
        "device: --device {} -> {adapter}; layout {} epochs x {} iterations; {} run(s) per input, the last shown",
        device.name(),
        lc.epochs,
        lc.iterations_per_epoch,
        args.runs.max(1)
    );
    let quiet = |_p: Progress| {};
    let mut timings = Vec::new();
    for b in inputs(&args)? {
        let mut first_total = 0;
        let mut last = None;
        for run in 0..args.runs.max(1) {
            let t = Instant::now();
            let out = pipeline::run_with_options(
                &b.input,
                &options,
                &models,
                &InputLimits::default(),
                &quiet,
                &CancelToken::default(),
            )
            .with_context(|| format!("{}: the pipeline failed", b.name))?;
            let total = t.elapsed().as_millis() as u64;
            if run == 0 {
                first_total = total;
            }
            last = Some((out, total));
        }
        let Some((out, total)) = last else { continue };
        let doc = &out.document;
        let imp = |s: Stage| {
            doc.stages.iter().find(|r| r.stage == s).and_then(|r| r.implementation.clone()).unwrap_or_default()
        };
        timings.push(Timing {
            input: b.name.clone(),
            pixels: format!("{}x{}", doc.width, doc.height),
            stages_ms: Stage::ALL
                .iter()
                .map(|s| (s.name().to_owned(), doc.stages.iter().find(|r| r.stage == *s).map_or(0, |r| r.duration_ms)))
                .collect(),
            total_ms: total,
            first_run_total_ms: first_total,
            objects: doc.instances.len(),
            layout: imp(Stage::Layout),
            segment: imp(Stage::Segment),
        });
        eprintln!("[bench-pipeline] {}: {total} ms", b.name);
    }
    print!("{}", table(&timings));
    for t in &timings {
        println!("{}: segment {}; layout {}", t.input, t.segment, t.layout);
    }
    if let Some(p) = &args.json {
        crate::jobs::store::write_atomic(
            p,
            serde_json::to_string_pretty(
                &serde_json::json!({ "device": device.name(), "adapter": adapter, "timings": timings }),
            )?
            .as_bytes(),
        )?;
    }
    Ok(())
}

/// The per-stage table, a Markdown table (seconds).
fn table(timings: &[Timing]) -> String {
    let mut s = String::from("| stage |");
    for t in timings {
        s.push_str(&format!(" {} ({}) |", t.input, t.pixels));
    }
    s.push_str("\n| --- |");
    s.push_str(&" ---: |".repeat(timings.len()));
    s.push('\n');
    let row = |s: &mut String, name: &str, f: &dyn Fn(&Timing) -> String| {
        s.push_str(&format!("| {name} |"));
        for t in timings {
            s.push_str(&format!(" {} |", f(t)));
        }
        s.push('\n');
    };
    for (k, stage) in Stage::ALL.iter().enumerate() {
        row(&mut s, stage.name(), &|t| format!("{:.2} s", t.stages_ms.get(k).map_or(0, |x| x.1) as f64 / 1000.0));
    }
    row(&mut s, "**total**", &|t| format!("**{:.2} s**", t.total_ms as f64 / 1000.0));
    row(&mut s, "first run (models, kernels)", &|t| format!("{:.2} s", t.first_run_total_ms as f64 / 1000.0));
    row(&mut s, "instances", &|t| t.objects.to_string());
    s
}
