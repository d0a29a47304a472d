//! `zeroscene bench-segment`: times the configured segmenter at its input size.

use std::path::PathBuf;
use std::time::Instant;

#[derive(Debug, Clone, clap::Args)]
pub struct BenchSegmentArgs {
    /// Photo to segment (default: a 1024x1024 synthetic image).
    pub photo: Option<PathBuf>,
    #[arg(long, default_value_t = 5)]
    pub runs: usize,
    /// ONNX Runtime intra-op threads (default: the runtime's choice, i.e. all cores).
    #[arg(long)]
    pub threads: Option<usize>,
    #[arg(long)]
    pub data_dir: Option<PathBuf>,
    /// The models configuration (TOML) whose segment role to time (default: ISNet).
    #[arg(long)]
    pub models: Option<PathBuf>,
}

/// # Errors
/// When the segmenter (ISNet by default) or the runtime is missing, or inference fails.
pub fn run(args: BenchSegmentArgs) -> anyhow::Result<()> {
    let data_dir = args.data_dir.clone().unwrap_or_else(super::default_data_dir);
    let mut cfg = match &args.models {
        Some(p) => crate::models::ModelsConfig::load(p)?,
        None => crate::models::ModelsConfig::default(),
    };
    cfg.intra_threads = args.threads.or(cfg.intra_threads);
    let models = crate::models::Models::from_config(&cfg, &data_dir)?;
    let imp = models.segment.implementation();
    let image = match &args.photo {
        Some(p) => image::open(p)?.to_rgb8(),
        None => image::RgbImage::from_fn(1024, 1024, |x, y| {
            image::Rgb([(x % 256) as u8, (y % 256) as u8, ((x + y) % 256) as u8])
        }),
    };
    let t = Instant::now();
    models.segment.segment(&image)?;
    let first = t.elapsed().as_secs_f64();
    let mut times = Vec::new();
    for _ in 0..args.runs {
        let t = Instant::now();
        models.segment.segment(&image)?;
        times.push(t.elapsed().as_secs_f64());
    }
    times.sort_by(f64::total_cmp);
    let median = times.get(times.len() / 2).copied().unwrap_or(first);
    let mean = if times.is_empty() { first } else { times.iter().sum::<f64>() / times.len() as f64 };
    println!(
        "segment {imp} on {}x{} (threads {:?}): first {:.3} s, median {:.3} s, mean {:.3} s, min {:.3} s over {} runs",
        image.width(),
        image.height(),
        args.threads,
        first,
        median,
        mean,
        times.first().copied().unwrap_or(first),
        times.len()
    );
    Ok(())
}
