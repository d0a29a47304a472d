//! Load test of a local server (loopback only, bounded in count and time).
//!
//! Starts the server in this process on 127.0.0.1 (temporary data dir, one worker, the default
//! models: ISNet when installed, so the first job keeps the worker busy), then
//! 1. submits `--jobs` uploads and reports the resident-memory and disk growth per queued job;
//! 2. runs `--clients` concurrent clients reading `GET /api/scenes/{id}` for `--seconds`
//!    (at most `--max-requests` in total) and reports throughput and latency percentiles.
//!
//! ```text
//! cargo run --release -p zeroscene --example loadtest -- --clients 64 --seconds 10 --jobs 200
//! ```

use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

use zeroscene::cli::serve::{self, ServeArgs};

fn arg(name: &str, default: u64) -> u64 {
    let args: Vec<String> = std::env::args().collect();
    args.iter().position(|a| a == name).and_then(|i| args.get(i + 1)).and_then(|v| v.parse().ok()).unwrap_or(default)
}

fn rss_kib() -> u64 {
    std::fs::read_to_string("/proc/self/status")
        .ok()
        .and_then(|s| {
            s.lines()
                .find(|l| l.starts_with("VmRSS:"))
                .and_then(|l| l.split_whitespace().nth(1))
                .and_then(|v| v.parse().ok())
        })
        .unwrap_or(0)
}

fn dir_bytes(dir: &std::path::Path) -> u64 {
    let mut total = 0;
    if let Ok(entries) = std::fs::read_dir(dir) {
        for e in entries.flatten() {
            let p = e.path();
            total += if p.is_dir() { dir_bytes(&p) } else { e.metadata().map(|m| m.len()).unwrap_or(0) };
        }
    }
    total
}

fn photo_png() -> Vec<u8> {
    let img = image::RgbImage::from_fn(640, 480, |x, y| image::Rgb([(x % 256) as u8, (y % 256) as u8, 128]));
    let mut out = Vec::new();
    image::DynamicImage::ImageRgb8(img)
        .write_to(&mut std::io::Cursor::new(&mut out), image::ImageFormat::Png)
        .unwrap_or_default();
    out
}

#[tokio::main(flavor = "multi_thread")]
async fn main() -> anyhow::Result<()> {
    let clients = arg("--clients", 64).clamp(1, 1024);
    let seconds = arg("--seconds", 10).clamp(1, 120);
    let jobs = arg("--jobs", 200).clamp(1, 5000);
    let max_requests = arg("--max-requests", 2_000_000);
    let data_dir = std::env::temp_dir().join(format!("zs-loadtest-{:016x}", rand::random::<u64>()));
    let args = ServeArgs {
        port: 0,
        host: "127.0.0.1".to_owned(),
        data_dir: Some(data_dir.clone()),
        models: None,
        static_dir: None,
        token: None,
        workers: 1,
        max_queued: jobs as usize + 10,
        max_upload_mib: 40,
        // The load test measures the server, not the layout: a short schedule.
        layout_epochs: Some(1),
        layout_iterations: Some(50),
        device: "auto".to_owned(),
        shared: Default::default(),
    };
    // The default models read ISNet from the workspace's data dir; `--embedded 1` uses the
    // embedded defaults only (no ONNX Runtime in the process).
    let models = if arg("--embedded", 0) == 1 {
        zeroscene::models::Models::embedded()
    } else {
        zeroscene::cli::load_models(None, &zeroscene::cli::workspace_root().join(".data"))?
    };
    let server = serve::start(&args, Some(models)).await?;
    let base = format!("http://{}", server.addr);
    zeroscene::models::http::install_crypto_provider();
    let client = reqwest::Client::builder().pool_max_idle_per_host(clients as usize).build()?;
    println!("server {base}, segment = {}", server.jobs.models().segment.implementation());

    // 1. Memory and disk per queued job. A first job occupies the worker; the baseline is taken
    // once it has run for a while (so that its inference memory is already counted).
    let photo = photo_png();
    let form = reqwest::multipart::Form::new()
        .part("photo", reqwest::multipart::Part::bytes(photo.clone()).file_name("p.png"));
    let first =
        client.post(format!("{base}/api/scenes")).multipart(form).send().await?.json::<serde_json::Value>().await?;
    let first_id = first["id"].as_str().unwrap_or_default().to_owned();
    tokio::time::sleep(Duration::from_secs(arg("--settle", 4))).await;
    let rss_before = rss_kib();
    let disk_before = dir_bytes(&data_dir);
    let t = Instant::now();
    let mut ids = Vec::new();
    for _ in 0..jobs {
        let form = reqwest::multipart::Form::new()
            .part("photo", reqwest::multipart::Part::bytes(photo.clone()).file_name("p.png"));
        let r = client.post(format!("{base}/api/scenes")).multipart(form).send().await?;
        anyhow::ensure!(r.status() == 201, "upload failed: {}", r.status());
        ids.push(r.json::<serde_json::Value>().await?["id"].as_str().unwrap_or_default().to_owned());
    }
    let submit_s = t.elapsed().as_secs_f64();
    let rss_after = rss_kib();
    let disk_after = dir_bytes(&data_dir);
    let queued = server.jobs.queued();
    println!(
        "submitted {jobs} jobs ({} B photo) in {submit_s:.2} s ({:.1} uploads/s); {queued} still queued",
        photo.len(),
        jobs as f64 / submit_s
    );
    println!(
        "memory: RSS {rss_before} KiB -> {rss_after} KiB: {:.1} KiB per submitted job; disk {:.1} KiB per job (input + events + row)",
        (rss_after as f64 - rss_before as f64) / jobs as f64,
        (disk_after as f64 - disk_before as f64) / jobs as f64 / 1024.0
    );

    // 2. Status-read throughput.
    let done = Arc::new(AtomicU64::new(0));
    let errors = Arc::new(AtomicU64::new(0));
    let deadline = Instant::now() + Duration::from_secs(seconds);
    let ids = Arc::new(ids);
    let mut tasks = Vec::new();
    for c in 0..clients {
        let (client, base, ids, done, errors) =
            (client.clone(), base.clone(), Arc::clone(&ids), Arc::clone(&done), Arc::clone(&errors));
        tasks.push(tokio::spawn(async move {
            let mut latencies = Vec::new();
            let mut i = c as usize;
            while Instant::now() < deadline && done.load(Ordering::Relaxed) < max_requests {
                let id = &ids[i % ids.len()];
                i += 7;
                let t = Instant::now();
                match client.get(format!("{base}/api/scenes/{id}")).send().await {
                    Ok(r) if r.status().is_success() => {
                        let _ = r.bytes().await;
                        latencies.push(t.elapsed().as_secs_f64() * 1000.0);
                        done.fetch_add(1, Ordering::Relaxed);
                    }
                    _ => {
                        errors.fetch_add(1, Ordering::Relaxed);
                    }
                }
            }
            latencies
        }));
    }
    let t = Instant::now();
    let mut latencies = Vec::new();
    for task in tasks {
        latencies.extend(task.await?);
    }
    let secs = t.elapsed().as_secs_f64();
    latencies.sort_by(f64::total_cmp);
    let pct = |p: f64| latencies.get(((latencies.len() as f64 - 1.0) * p) as usize).copied().unwrap_or(f64::NAN);
    println!(
        "status reads: {clients} clients, {} requests in {secs:.2} s = {:.0} req/s, {} errors; latency ms p50 {:.2} p90 {:.2} p99 {:.2} max {:.2}",
        latencies.len(),
        latencies.len() as f64 / secs,
        errors.load(Ordering::Relaxed),
        pct(0.5),
        pct(0.9),
        pct(0.99),
        pct(1.0)
    );
    println!("RSS at the end: {} KiB", rss_kib());
    let _ = server.jobs.cancel(&first_id);
    for id in ids.iter() {
        let _ = server.jobs.cancel(id);
    }
    server.stop().await;
    let _ = std::fs::remove_dir_all(&data_dir);
    Ok(())
}
