//! The server's GPU path (`--device gpu`: layout of all objects in GPU batches, background
//! planes placed on the GPU) against its CPU path, on an explicitly requested adapter (lavapipe
//! on a machine without a GPU): same poses within 1 mm and 0.5 degrees on a short schedule.
//! Also: a config the GPU kernel does not support falls back to the CPU without failing the job,
//! and `--device auto` never takes a software adapter.

#![allow(clippy::unwrap_used, clippy::expect_used)] // tests: a failed unwrap is a failed test

mod common;

use std::sync::Mutex;
use std::time::Duration;

use serde_json::Value;
use zeroscene::compute::ComputeDevice;
use zeroscene::input::{InputLimits, Intrinsics};
use zeroscene::models::Models;
use zeroscene::pipeline::{self, CancelToken, PipelineInput, PipelineOptions, Progress, Stage, StageStatus};
use zeroscene_core::geom::pose::Similarity;
use zeroscene_core::scene::AssetKind;

const MAX_TRANSLATION_M: f32 = 0.001;
const MAX_ROTATION_DEG: f32 = 0.5;

/// Translation, rotation and relative scale differences of two poses.
fn pose_difference(a: &Similarity, b: &Similarity) -> (f32, f32, f32) {
    let dt = (a.translation - b.translation).length();
    let dr = a.rotation.angle_between(b.rotation).to_degrees();
    (dt, dr, (a.scale / b.scale - 1.0).abs())
}

fn assert_same_pose(what: &str, gpu: &Similarity, cpu: &Similarity) {
    let (dt, dr, ds) = pose_difference(gpu, cpu);
    assert!(
        dt <= MAX_TRANSLATION_M && dr <= MAX_ROTATION_DEG && ds <= 1e-3,
        "{what}: GPU {gpu:?} vs CPU {cpu:?}: {:.3} mm, {dr:.3} deg, scale {ds:.2e}",
        dt * 1000.0
    );
}

fn stage<'a>(doc: &'a Value, name: &str) -> &'a Value {
    doc["stages"].as_array().unwrap().iter().find(|s| s["stage"] == name).unwrap()
}

/// Creates the two-object scene on a server started with `--device device`; returns its
/// document and the progress messages of its layout stage.
async fn scene_on_server(device: &str) -> (Value, Vec<String>) {
    let dir = common::temp_dir(&format!("gpu-pipeline-{device}"));
    let args = zeroscene::cli::serve::ServeArgs {
        layout_iterations: Some(100),
        device: device.to_owned(),
        ..common::serve_args(dir.clone(), 8)
    };
    let server = zeroscene::cli::serve::start(&args, Some(Models::embedded())).await.unwrap();
    let base = format!("http://{}", server.addr);
    let client = common::client();
    let (id, v) = common::create_two_object_scene(&client, &base, Duration::from_secs(600)).await;
    let events = server.jobs.store().events_after(&id, 0).unwrap();
    let layout_messages = events
        .iter()
        .filter(|e| e.data["stage"] == "layout")
        .filter_map(|e| e.data["message"].as_str().map(str::to_owned))
        .collect();
    server.stop().await;
    let _ = std::fs::remove_dir_all(&dir);
    (v["document"].clone(), layout_messages)
}

fn poses(doc: &Value, kind: &str) -> Vec<(String, Similarity)> {
    doc["scene"]["assets"]
        .as_array()
        .unwrap()
        .iter()
        .filter(|a| a["kind"] == kind)
        .map(|a| {
            (a["id"].as_str().unwrap().to_owned(), serde_json::from_value(a["camera_from_object"].clone()).unwrap())
        })
        .collect()
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_servers_gpu_path_gives_the_cpu_paths_poses() {
    let (gpu_doc, gpu_messages) = scene_on_server("gpu").await;
    let (cpu_doc, _) = scene_on_server("cpu").await;
    let layout = stage(&gpu_doc, "layout");
    assert!(layout["implementation"].as_str().unwrap().starts_with("gpu:layout on "), "{layout}");
    assert!(
        stage(&cpu_doc, "layout")["implementation"].as_str().unwrap().starts_with("core:layout"),
        "{}",
        stage(&cpu_doc, "layout")
    );
    // One progress event per GPU chunk (100 iterations a chunk: one chunk here).
    assert!(
        gpu_messages.iter().any(|m| m.starts_with("GPU batch 1/1 (2 objects x 1 epochs): iteration 100/100")),
        "{gpu_messages:?}"
    );
    let bg = stage(&gpu_doc, "background");
    assert!(bg["message"].as_str().unwrap().contains("(placement: gpu:"), "{bg}");
    let (g, c) = (poses(&gpu_doc, "foreground"), poses(&cpu_doc, "foreground"));
    assert_eq!(g.len(), 2, "{g:?}");
    assert_eq!(g.iter().map(|p| &p.0).collect::<Vec<_>>(), c.iter().map(|p| &p.0).collect::<Vec<_>>());
    for ((id, gp), (_, cp)) in g.iter().zip(&c) {
        assert_same_pose(id, gp, cp);
    }
    for (gi, ci) in gpu_doc["instances"].as_array().unwrap().iter().zip(cpu_doc["instances"].as_array().unwrap()) {
        assert_eq!(gi["layout_pose_kept"], ci["layout_pose_kept"], "{gi} vs {ci}");
        let (gl, cl) = (gi["layout_loss"].as_f64().unwrap(), ci["layout_loss"].as_f64().unwrap());
        assert!((gl - cl).abs() <= 0.05 * cl.abs() + 1e-7, "layout loss GPU {gl} vs CPU {cl}");
    }
}

fn two_object_input() -> PipelineInput {
    let (w, h) = (96, 64);
    PipelineInput {
        photo: common::two_objects_png(w, h),
        depth: Some(common::two_objects_depth(w, h)),
        depth_scale: Some(0.001),
        intrinsics: Some(Intrinsics { fx: 90.0, fy: 90.0, cx: 48.0, cy: 32.0 }),
        known_length: None,
    }
}

/// A box mesh uploaded for instance 1 (a "generated" mesh: full initialisation) and the
/// relief of instance 2 run as two GPU batches (two configs) and land where the CPU puts them;
/// the background planes are placed on the GPU as on the CPU.
#[test]
fn a_generated_and_a_relief_mesh_in_two_gpu_batches_match_the_cpu() {
    let gpu = ComputeDevice::Gpu.open("gpu_pipeline test").unwrap().expect("an adapter (lavapipe)");
    let cuboid = zeroscene_core::geom::mesh::Mesh::cuboid(glam::Vec3::new(0.1, 0.12, 0.02));
    let asset = zeroscene_core::scene::Asset {
        id: "box".to_owned(),
        name: "box".to_owned(),
        kind: AssetKind::Foreground,
        label: None,
        mesh: cuboid,
        camera_from_object: Similarity::IDENTITY,
    };
    let glb = zeroscene_core::formats::gltf::export_asset_glb(&asset).unwrap();
    let mut options = PipelineOptions::default().with_layout_schedule(Some(1), Some(100));
    options.scene.uploaded_meshes.push((1, glb, "box.glb".to_owned()));
    let run = |options: &PipelineOptions| {
        let events = Mutex::new(Vec::<Progress>::new());
        let sink = |p: Progress| events.lock().unwrap().push(p);
        let out = pipeline::run_with_options(
            &two_object_input(),
            options,
            &Models::embedded(),
            &InputLimits::default(),
            &sink,
            &CancelToken::default(),
        )
        .unwrap();
        (out, events.into_inner().unwrap())
    };
    let (cpu, _) = run(&options);
    options.gpu = Some(gpu);
    let (on_gpu, events) = run(&options);
    let meshes: Vec<&str> = on_gpu.document.instances.iter().map(|i| i.mesh.as_str()).collect();
    assert!(meshes.contains(&"user:upload") && meshes.contains(&"core:relief"), "{meshes:?}");
    let chunks: Vec<&str> = events
        .iter()
        .filter(|e| e.stage == Stage::Layout && e.message.starts_with("GPU batch"))
        .map(|e| e.message.as_str())
        .collect();
    assert!(
        chunks.iter().any(|m| m.starts_with("GPU batch 1/2")) && chunks.iter().any(|m| m.starts_with("GPU batch 2/2")),
        "{chunks:?}"
    );
    for (g, c) in on_gpu.document.scene.assets.iter().zip(&cpu.document.scene.assets) {
        assert_eq!(g.id, c.id);
        if g.kind == AssetKind::Foreground {
            assert_same_pose(&g.id, &g.camera_from_object, &c.camera_from_object);
        }
    }
    // Background meshes are cut along the camera's rays from the placed planes: the same
    // placement gives the same vertices (within the pose tolerance).
    let bg = |d: &pipeline::SceneDocument| {
        d.scene
            .assets
            .iter()
            .filter(|a| a.kind == AssetKind::Background)
            .map(|a| a.mesh.positions.clone())
            .collect::<Vec<_>>()
    };
    let (bg_gpu, bg_cpu) = (bg(&on_gpu.document), bg(&cpu.document));
    assert!(!bg_gpu.is_empty());
    assert_eq!(bg_gpu.len(), bg_cpu.len());
    for (g, c) in bg_gpu.iter().zip(&bg_cpu) {
        assert_eq!(g.len(), c.len());
        let worst = g.iter().zip(c).map(|(a, b)| (*a - *b).length()).fold(0.0f32, f32::max);
        assert!(worst <= 0.002, "background vertex {worst} m apart");
    }
    let bg_stage = on_gpu.document.stages.iter().find(|s| s.stage == Stage::Background).unwrap();
    assert!(bg_stage.message.contains("(placement: gpu:"), "{bg_stage:?}");
}

/// The visibility-aware loss runs on the CPU only: with a GPU the job still succeeds, says so
/// in a progress event and in the stage's implementation, and gives the CPU's poses.
#[test]
fn a_config_the_gpu_does_not_support_falls_back_to_the_cpu() {
    let gpu = ComputeDevice::Gpu.open("gpu_pipeline test").unwrap().expect("an adapter (lavapipe)");
    let mut options = PipelineOptions::default().with_layout_schedule(Some(1), Some(60));
    options.scene.layout.visibility.enabled = true;
    options.gpu = Some(gpu);
    let events = Mutex::new(Vec::<Progress>::new());
    let sink = |p: Progress| events.lock().unwrap().push(p);
    let out = pipeline::run_with_options(
        &two_object_input(),
        &options,
        &Models::embedded(),
        &InputLimits::default(),
        &sink,
        &CancelToken::default(),
    )
    .unwrap();
    let layout = out.document.stages.iter().find(|s| s.stage == Stage::Layout).unwrap();
    assert_eq!(layout.status, StageStatus::Done);
    let imp = layout.implementation.clone().unwrap_or_default();
    assert!(
        imp.starts_with("core:layout")
            && imp.contains("GPU fallback: the GPU layout does not support visibility-aware"),
        "{imp}"
    );
    let events = events.into_inner().unwrap();
    assert!(
        events.iter().any(|e| e.stage == Stage::Layout && e.message.contains("running the layout on the CPU")),
        "{:?}",
        events.iter().map(|e| &e.message).collect::<Vec<_>>()
    );
    assert!(out.document.instances.iter().all(|i| i.layout_loss.is_some()), "{:?}", out.document.instances);
}

/// `--device auto` takes a hardware adapter or none, never lavapipe/llvmpipe/SwiftShader.
#[test]
fn auto_never_takes_a_software_adapter() {
    if let Some(g) = ComputeDevice::Auto.open("gpu_pipeline test").unwrap() {
        assert!(!g.is_software(), "auto took {}", g.adapter_summary());
    }
    assert!(ComputeDevice::parse("cuda").is_err());
    assert_eq!(ComputeDevice::parse(" GPU ").unwrap(), ComputeDevice::Gpu);
}
