//! Page modes of the in-page GPU layout (no scene needed; started by [`start_page_modes`] once
//! WebGPU is up). Not a component: it drives the shared wgpu code directly.
//!
//! - `?selftest=layout`: a fixed synthetic problem (the cases and config of
//!   `shared/gpu/tests/compute_layout.rs`) on the page's GPU and with the CPU reference
//!   (`zeroscene_core::layout`, compiled to wasm) in the same page; the same tolerances are
//!   checked. `data-selftest-layout` = `running|pass|fail`, `data-selftest-detail` (JSON).
//! - `?bench=layout[&epochs=E&iterations=N&instances=K&model-points=M&target-points=T]`: the
//!   GPU benchmark problem of `shared/gpu/examples/bench_gpu.rs` (defaults: the paper's whole
//!   schedule for 5 instances of 2,048 / 4,096 points) run paced by frames as the panel runs it.
//!   `data-bench-layout` = `building` (the problem, on the CPU) → `warming` (waiting for the
//!   kernels compiled ahead of time, [`crate::gpu_warmup`]) → `running` (the optimisation) →
//!   `done|failed`; `data-bench-detail` (JSON: seconds of the optimisation, chunks, longest chunk,
//!   losses, phase times on the page clock).

use std::cell::Cell;
use std::sync::atomic::AtomicBool;
use std::sync::Arc;

use glam::{Quat, Vec3};
use zeroscene_core::geom::camera::PinholeCamera;
use zeroscene_core::geom::mesh::Mesh;
use zeroscene_core::geom::pointcloud::PointSet;
use zeroscene_core::geom::pose::{rotation_error_deg, Similarity};
use zeroscene_core::geom::sampling::sample_surface;
use zeroscene_core::layout::{optimize_layout, LayoutConfig, LayoutControl, LayoutProblem, LayoutResult};

use crate::dom;
use crate::gpu_layout;

/// Starts `?selftest=layout` / `?bench=layout` once the viewport's WebGPU device is up.
pub fn start_page_modes() {
    let selftest = dom::query_param("selftest").as_deref() == Some("layout");
    let bench = dom::query_param("bench").as_deref() == Some("layout");
    if !selftest && !bench {
        return;
    }
    wasm_bindgen_futures::spawn_local(async move {
        let attr = if selftest { "data-selftest-layout" } else { "data-bench-layout" };
        dom::set_body_attribute(attr, "waiting");
        let gpu = gpu_layout::wait_for_gpu().await;
        let Some((device, queue)) = gpu else {
            dom::set_body_attribute(attr, "no-webgpu");
            return;
        };
        if selftest {
            selftest_layout(&device, &queue).await;
        } else {
            bench_layout(&device, &queue).await;
        }
    });
}

fn selftest_camera() -> PinholeCamera {
    PinholeCamera::new(600.0, 600.0, 320.0, 240.0, 640, 480)
}

/// One self-test case: its name, the model points and the target points.
type SelftestCase = (&'static str, PointSet, Vec<Vec3>);

/// The cases of `shared/gpu/tests/compute_layout.rs`: a box at a known pose and two random clouds.
fn selftest_cases() -> Result<Vec<SelftestCase>, String> {
    let mut cases = Vec::new();
    let mesh = Mesh::cuboid(Vec3::new(0.12, 0.06, 0.04));
    let model = sample_surface(&mesh, 256, 1).map_err(|e| e.to_string())?;
    let gt = Similarity::new(Quat::from_euler(glam::EulerRot::YXZ, 0.4, -0.2, 0.1), Vec3::new(0.05, -0.02, 0.9), 1.3);
    let other = sample_surface(&mesh, 300, 2).map_err(|e| e.to_string())?;
    cases.push(("synthetic box", model, other.points.iter().map(|&p| gt.transform_point(p)).collect()));
    let mut state = 0x2545_f491_4f6c_dd1d_u64;
    let mut next = move || {
        state ^= state << 13;
        state ^= state >> 7;
        state ^= state << 17;
        (state >> 40) as f32 / (1u64 << 24) as f32
    };
    let mut vec = move || Vec3::new(next() - 0.5, next() - 0.5, next() - 0.5);
    let model = PointSet::new((0..200).map(|_| vec() * Vec3::new(0.3, 0.2, 0.1)).collect());
    let target: Vec<Vec3> = (0..260).map(|_| Vec3::new(0.1, 0.0, 1.2) + vec() * Vec3::new(0.25, 0.3, 0.15)).collect();
    cases.push(("random clouds", model, target));
    Ok(cases)
}

fn rel(a: f32, b: f32) -> f32 {
    (a - b).abs() / b.abs().max(1e-12)
}

/// The checks of `compute_layout.rs` for one case; `Err` names the first failed one.
fn compare(name: &str, extent: f32, cpu: &LayoutResult, g: &LayoutResult) -> Result<serde_json::Value, String> {
    if cpu.epochs.len() != g.epochs.len() {
        return Err(format!("{name}: {} CPU epochs vs {} GPU epochs", cpu.epochs.len(), g.epochs.len()));
    }
    let mut worst_first = 0f32;
    let mut worst_10 = 0f32;
    let mut worst_final = 0f32;
    for (e, (ce, ge)) in cpu.epochs.iter().zip(&g.epochs).enumerate() {
        let first = rel(ge.loss_history[0], ce.loss_history[0]);
        worst_first = worst_first.max(first);
        if first >= 1e-4 {
            return Err(format!("{name} epoch {e}: first loss {} vs {}", ge.loss_history[0], ce.loss_history[0]));
        }
        for i in 0..10.min(ce.loss_history.len()) {
            let r = rel(ge.loss_history[i], ce.loss_history[i]);
            worst_10 = worst_10.max(r);
            if r >= 1e-3 {
                return Err(format!(
                    "{name} epoch {e} iteration {i}: {} vs {}",
                    ge.loss_history[i], ce.loss_history[i]
                ));
            }
        }
        let f = rel(ge.final_loss, ce.final_loss);
        worst_final = worst_final.max(f);
        if f >= 0.05 {
            return Err(format!("{name} epoch {e}: final loss {} vs {}", ge.final_loss, ce.final_loss));
        }
        if ge.iterations_run != ce.iterations_run || ge.iterations_2d != ce.iterations_2d {
            return Err(format!("{name} epoch {e}: iteration counts differ"));
        }
    }
    let best = rel(g.loss, cpu.loss);
    let (a, b) = (g.camera_from_object, cpu.camera_from_object);
    let rot = rotation_error_deg(a.rotation, b.rotation);
    let dt = (a.translation - b.translation).length();
    let ds = rel(a.scale, b.scale);
    let detail = serde_json::json!({
        "case": name, "cpu_loss": cpu.loss, "gpu_loss": g.loss, "best_loss_rel": best, "rotation_deg": rot,
        "translation_m": dt, "translation_limit_m": 0.01 * extent, "scale_rel": ds,
        "worst_first_loss_rel": worst_first, "worst_first10_rel": worst_10, "worst_final_rel": worst_final,
        "cpu_best_epoch": cpu.best_epoch, "gpu_best_epoch": g.best_epoch,
    });
    if best >= 0.02 {
        return Err(format!("{name}: best loss {} vs {}", g.loss, cpu.loss));
    }
    if rot >= 1.0 {
        return Err(format!("{name}: rotation differs by {rot} deg"));
    }
    if dt >= 0.01 * extent {
        return Err(format!("{name}: translation differs by {dt} m"));
    }
    if ds >= 0.01 {
        return Err(format!("{name}: scale {} vs {}", a.scale, b.scale));
    }
    Ok(detail)
}

async fn selftest_layout(device: &wgpu::Device, queue: &wgpu::Queue) {
    dom::set_body_attribute("data-selftest-layout", "running");
    let outcome: Result<Vec<serde_json::Value>, String> = async {
        let cases = selftest_cases()?;
        let mut config = LayoutConfig::paper().with_schedule(3, 150);
        config.model_points = 192;
        config.target_points = 256;
        let camera = selftest_camera();
        let problems: Vec<LayoutProblem<'_>> =
            cases.iter().map(|(_, m, t)| LayoutProblem { model: m, target: t, camera, occlusion: None }).collect();
        let mut pacer = gpu_layout::FramePacer::new(
            |_: &zeroscene_gpu::layout::LayoutSnapshot| {},
            Arc::new(AtomicBool::new(false)),
        );
        crate::gpu_warmup::layout_ready(device).await;
        let scope = device.push_error_scope(wgpu::ErrorFilter::Validation);
        let gpu = zeroscene_gpu::layout::optimize_layouts_gpu_driven(
            device,
            queue,
            &problems,
            &config,
            &Default::default(),
            &mut pacer,
        )
        .await;
        if let Some(e) = scope.pop().await {
            return Err(format!("WebGPU refused the layout kernels: {e}"));
        }
        let gpu = gpu.map_err(|e| e.to_string())?;
        let mut details = Vec::new();
        for ((name, _, target), (problem, g)) in cases.iter().zip(problems.iter().zip(&gpu)) {
            let cpu = optimize_layout(problem, &config, LayoutControl::default()).map_err(|e| e.to_string())?;
            let (lo, hi) = zeroscene_core::geom::mesh::bounds_of(target).ok_or("empty target")?;
            details.push(compare(name, (hi - lo).length(), &cpu, g)?);
            gpu_layout::next_frame().await;
        }
        Ok(details)
    }
    .await;
    match outcome {
        Ok(d) => {
            dom::set_body_attribute("data-selftest-detail", &serde_json::Value::Array(d).to_string());
            dom::set_body_attribute("data-selftest-layout", "pass");
        }
        Err(e) => {
            dom::set_body_attribute("data-selftest-detail", &serde_json::json!({ "error": e }).to_string());
            dom::set_body_attribute("data-selftest-layout", "fail");
        }
    }
}

fn param(name: &str, default: usize) -> usize {
    dom::query_param(name).and_then(|v| v.parse().ok()).unwrap_or(default)
}

async fn bench_layout(device: &wgpu::Device, queue: &wgpu::Queue) {
    dom::set_body_attribute("data-bench-layout", "building");
    let (epochs, iterations) = (param("epochs", 20), param("iterations", 2000));
    let (instances, model_points, target_points) =
        (param("instances", 5), param("model-points", 2048), param("target-points", 4096));
    let started_ms = gpu_layout::now_ms();
    let outcome: Result<serde_json::Value, String> = async {
        // The problem of `shared/gpu/examples/bench_gpu.rs`.
        let scene = zeroscene_gpu::layout_bench::bench_scene(instances, model_points, target_points).map_err(|e| e.to_string())?;
        let problems: Vec<LayoutProblem<'_>> =
            scene.models.iter().zip(&scene.targets).map(|(m, t)| LayoutProblem { model: m, target: t, camera: scene.camera, occlusion: None }).collect();
        let problem_built = gpu_layout::now_ms();
        let config = zeroscene_gpu::layout_bench::bench_config(epochs, iterations, model_points, target_points);
        let snapshots = Cell::new(0usize);
        let mut pacer = gpu_layout::FramePacer::new(
            |s: &zeroscene_gpu::layout::LayoutSnapshot| {
                snapshots.set(snapshots.get() + 1);
                dom::set_body_attribute("data-bench-iterations", &format!("{}/{}", s.iterations_done, s.iterations_per_epoch));
            },
            Arc::new(AtomicBool::new(false)),
        );
        // As the layout panel does: wait for the kernels compiled ahead of time (`gpu_warmup`),
        // started when the device came up with the page. Here that overlaps the page's start-up,
        // so the wait is its own state (`warming`); the optimisation proper is `running`.
        dom::set_body_attribute("data-bench-layout", "warming");
        crate::gpu_warmup::layout_ready(device).await;
        dom::set_body_attribute("data-bench-layout", "running");
        // The optimisation's clock starts when the kernels are ready.
        let t0 = gpu_layout::now_ms();
        let scope = device.push_error_scope(wgpu::ErrorFilter::Validation);
        let results = zeroscene_gpu::layout::optimize_layouts_gpu_driven(device, queue, &problems, &config, &Default::default(), &mut pacer).await;
        if let Some(e) = scope.pop().await {
            return Err(format!("WebGPU refused the layout kernels: {e}"));
        }
        let results = results.map_err(|e| e.to_string())?;
        let seconds = (gpu_layout::now_ms() - t0) / 1000.0;
        Ok(serde_json::json!({
            "seconds": seconds, "epochs": config.epochs, "iterations": config.iterations_per_epoch, "instances": instances,
            "model_points": model_points, "target_points": target_points, "chunks": pacer.chunks,
            "longest_chunk_ms": pacer.longest_chunk_ms, "snapshots": snapshots.get(),
            "losses": results.iter().map(|r| r.loss).collect::<Vec<_>>(),
            // Phases on the page's clock (performance.now(), ms), to place long frames.
            "phases_ms": {
                "started": started_ms, "kernels_ready": t0, "problem_built": problem_built, "first_submit": pacer.first_submit_ms,
                "first_snapshot": pacer.first_snapshot_ms, "finished": gpu_layout::now_ms(),
            },
            "adapter": web_sys::window().and_then(|w| w.document()).and_then(|d| d.body()).and_then(|b| b.get_attribute("data-adapter")),
        }))
    }
    .await;
    match outcome {
        Ok(d) => {
            dom::set_body_attribute("data-bench-detail", &d.to_string());
            dom::set_body_attribute("data-bench-layout", "done");
        }
        Err(e) => {
            dom::set_body_attribute("data-bench-detail", &serde_json::json!({ "error": e }).to_string());
            dom::set_body_attribute("data-bench-layout", "failed");
        }
    }
}
