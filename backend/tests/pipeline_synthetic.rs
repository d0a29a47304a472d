//! The whole pipeline on a synthetic table-top scene rendered by the test with the core depth
//! rasteriser (exact depth, known masks): instances must match the rendered objects, the
//! background must come out as separate planes at the right scale, progress must be ordered
//! and cancellation must stop the run.

#![allow(clippy::unwrap_used, clippy::expect_used)] // tests: a failed unwrap is a failed test

use std::sync::Mutex;

use glam::{Quat, Vec3};
use zeroscene::input::{InputLimits, Intrinsics};
use zeroscene::models::Models;
use zeroscene::pipeline::{
    self, CancelToken, PipelineError, PipelineInput, PipelineOptions, Progress, Stage, StageStatus,
};
use zeroscene_core::geom::camera::PinholeCamera;
use zeroscene_core::geom::mesh::Mesh;
use zeroscene_core::geom::pose::Similarity;
use zeroscene_core::geom::raster::{render_depth, RasterObject};
use zeroscene_core::scene::AssetKind;

const W: u32 = 320;
const H: u32 = 240;
const F: f32 = 300.0;
/// Camera height above the table (m) and downward pitch (rad).
const HEIGHT_M: f32 = 0.5;
const PITCH: f32 = 0.6;

fn quad(a: Vec3, b: Vec3, c: Vec3, d: Vec3) -> Mesh {
    Mesh { positions: vec![a, b, c, d], indices: vec![0, 1, 2, 0, 2, 3], ..Mesh::default() }
}

struct Synthetic {
    photo_png: Vec<u8>,
    depth_png: Vec<u8>,
    labels: Vec<u32>,
    /// Box centres in the camera frame.
    centres: Vec<Vec3>,
}

/// Table (label 10) and back wall (label 11) in a table frame (y down, table at y = 0), two
/// boxes (labels 1, 2) standing on it, seen by a camera `HEIGHT_M` above, pitched by `PITCH`.
fn render() -> Synthetic {
    let camera = PinholeCamera::new(F, F, W as f32 / 2.0, H as f32 / 2.0, W, H);
    let rot = Quat::from_rotation_x(PITCH);
    let cam_from_table = Similarity::new(rot, rot * Vec3::new(0.0, HEIGHT_M, 0.0), 1.0);
    let table =
        quad(Vec3::new(-1.5, 0.0, 0.0), Vec3::new(1.5, 0.0, 0.0), Vec3::new(1.5, 0.0, 1.6), Vec3::new(-1.5, 0.0, 1.6));
    let wall = quad(
        Vec3::new(-1.5, 0.0, 1.6),
        Vec3::new(1.5, 0.0, 1.6),
        Vec3::new(1.5, -1.5, 1.6),
        Vec3::new(-1.5, -1.5, 1.6),
    );
    let half = Vec3::new(0.05, 0.05, 0.05);
    let cube = Mesh::cuboid(half);
    let boxes = [Vec3::new(-0.12, -0.05, 0.75), Vec3::new(0.14, -0.05, 0.9)];
    let box_poses: Vec<Similarity> =
        boxes.iter().map(|c| cam_from_table.compose(&Similarity::new(Quat::from_rotation_y(0.4), *c, 1.0))).collect();
    let mut objects = vec![
        RasterObject { mesh: &table, camera_from_object: cam_from_table, label: 10 },
        RasterObject { mesh: &wall, camera_from_object: cam_from_table, label: 11 },
    ];
    for (i, p) in box_poses.iter().enumerate() {
        objects.push(RasterObject { mesh: &cube, camera_from_object: *p, label: i as u32 + 1 });
    }
    let out = render_depth(&camera, &objects);
    let photo = image::RgbImage::from_fn(W, H, |x, y| {
        let l = out.labels.labels[(y * W + x) as usize];
        let checker = ((x / 8 + y / 8) % 2) as u8 * 16;
        image::Rgb(match l {
            1 => [210, 30, 30],
            2 => [30, 60, 210],
            10 => [90 + checker, 95 + checker, 90 + checker],
            11 => [180, 170, 150 + checker / 2],
            _ => [0, 0, 0],
        })
    });
    let depth = image::ImageBuffer::<image::Luma<u16>, Vec<u16>>::from_fn(W, H, |x, y| {
        image::Luma([(out.depth.depth_m[(y * W + x) as usize] * 10_000.0).round() as u16])
    });
    let png = |img: image::DynamicImage| {
        let mut v = Vec::new();
        img.write_to(&mut std::io::Cursor::new(&mut v), image::ImageFormat::Png).unwrap();
        v
    };
    Synthetic {
        photo_png: png(image::DynamicImage::ImageRgb8(photo)),
        depth_png: png(image::DynamicImage::ImageLuma16(depth)),
        labels: out.labels.labels,
        centres: box_poses.iter().map(|p| p.translation).collect(),
    }
}

fn input(s: &Synthetic) -> PipelineInput {
    PipelineInput {
        photo: s.photo_png.clone(),
        depth: Some(s.depth_png.clone()),
        depth_scale: Some(1e-4),
        intrinsics: Some(Intrinsics { fx: F, fy: F, cx: W as f32 / 2.0, cy: H as f32 / 2.0 }),
        known_length: None,
    }
}

fn short() -> PipelineOptions {
    let mut o = PipelineOptions::default();
    o.scene.layout = o.scene.layout.clone().with_schedule(1, 150);
    o
}

#[test]
fn synthetic_scene_instances_planes_scale_and_progress() {
    let s = render();
    let events = Mutex::new(Vec::<Progress>::new());
    let sink = |p: Progress| events.lock().unwrap().push(p);
    let out = pipeline::run_with_options(
        &input(&s),
        &short(),
        &Models::embedded(),
        &InputLimits::default(),
        &sink,
        &CancelToken::default(),
    )
    .unwrap();
    let doc = &out.document;
    for st in &doc.stages {
        assert_eq!(st.status, StageStatus::Done, "{st:?}");
    }

    // Each rendered box is one instance (IoU >= 0.85 with its rendered mask).
    for label in [1u32, 2] {
        let gt: Vec<bool> = s.labels.iter().map(|&l| l == label).collect();
        let best = out
            .instance_masks
            .iter()
            .map(|(_, m)| {
                let inter = m.data.iter().zip(&gt).filter(|(a, b)| **a && **b).count() as f32;
                let uni = m.data.iter().zip(&gt).filter(|(a, b)| **a || **b).count() as f32;
                inter / uni.max(1.0)
            })
            .fold(0.0f32, f32::max);
        assert!(best >= 0.85, "box {label}: best IoU {best}");
    }
    assert_eq!(doc.instances.len(), 2, "{:?}", doc.instances);

    // Foreground assets: each placed near its box (relief of the visible faces: within 4 cm).
    let fg: Vec<_> = doc.scene.assets.iter().filter(|a| a.kind == AssetKind::Foreground).collect();
    assert_eq!(fg.len(), 2);
    for c in &s.centres {
        let nearest = fg
            .iter()
            .map(|a| {
                let n = a.mesh.positions.len() as f32;
                let m = a.mesh.positions.iter().map(|&p| a.camera_from_object.transform_point(p)).sum::<Vec3>() / n;
                (m - *c).length()
            })
            .fold(f32::INFINITY, f32::min);
        assert!(nearest < 0.04, "box at {c}: nearest asset centroid {nearest} m away");
    }

    // Background: table and wall as separate assets, scale ~1 (the depth is exact).
    let bg: Vec<_> = doc.scene.assets.iter().filter(|a| a.kind == AssetKind::Background).collect();
    assert!(bg.len() >= 2, "{:?}", bg.iter().map(|a| &a.name).collect::<Vec<_>>());
    let scale = doc.background_scale.unwrap();
    assert!((scale - 1.0).abs() < 0.03, "background scale {scale}");
    // The support plane's vertices lie on the rendered table (table frame y = 0) within 1 cm.
    let rot = Quat::from_rotation_x(PITCH);
    let up = rot * Vec3::new(0.0, -1.0, 0.0);
    let table_on = |p: Vec3| (p.dot(up) + HEIGHT_M).abs();
    let best_table = bg
        .iter()
        .map(|a| {
            let errs: Vec<f32> =
                a.mesh.positions.iter().map(|&p| table_on(a.camera_from_object.transform_point(p))).collect();
            errs.iter().sum::<f32>() / errs.len().max(1) as f32
        })
        .fold(f32::INFINITY, f32::min);
    assert!(best_table < 0.01, "no background plane on the table (best mean distance {best_table} m)");
    assert!(out.files.iter().any(|(f, _)| f.file_name() == "background.png"));

    // Progress: every stage reported, fractions non-decreasing, ends at 1.
    let ev = events.lock().unwrap();
    for stage in Stage::ALL {
        assert!(ev.iter().any(|p| p.stage == stage), "no event for {stage:?}");
    }
    assert!(ev.windows(2).all(|w| w[1].fraction >= w[0].fraction - 1e-6), "fractions go back");
    assert!((ev.last().unwrap().fraction - 1.0).abs() < 1e-6);
    assert!(ev
        .iter()
        .filter(|p| p.stage == Stage::Layout)
        .all(|p| p.implementation.as_deref().is_some_and(|i| i.starts_with("core:layout"))));
}

#[test]
fn cancellation_stops_the_run() {
    let s = render();
    let token = CancelToken::default();
    // Cancel as soon as the instances stage starts: the run must not reach export.
    let t2 = token.clone();
    let reached_export = Mutex::new(false);
    let sink = |p: Progress| {
        if p.stage == Stage::Instances {
            t2.cancel();
        }
        if p.stage == Stage::Export {
            *reached_export.lock().unwrap() = true;
        }
    };
    let r =
        pipeline::run_with_options(&input(&s), &short(), &Models::embedded(), &InputLimits::default(), &sink, &token);
    assert!(matches!(r, Err(PipelineError::Cancelled)), "{:?}", r.err());
    assert!(!*reached_export.lock().unwrap());
}
