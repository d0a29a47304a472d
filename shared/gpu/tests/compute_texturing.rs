//! GPU condition maps and back-projection against the CPU reference in `zeroscene_core`, and a
//! round trip on real textured assets (render with the asset's own texture from the 10 views,
//! back-project, compare with the original texture on the covered texels).
//!
//! Runs on whatever adapter wgpu finds (lavapipe on a machine without a GPU).
//!
//! Tolerances (f32 on both sides; the GPU interpolates attributes in its own order, normals pass
//! through f16, and the GPU's top-left fill rule differs from the CPU's inclusive edges, so a
//! few pixels on triangle edges/silhouettes change owner):
//! - coverage differs on < 0.5 % of pixels / texels; depth-edge flags on < 0.5 % of pixels;
//! - on pixels covered by both: depth relative error < 1e-4 for 99.5 % of them (the rest are
//!   pixels whose owning triangle differs), normals < 2e-3 (f16), UVs < 1e-4;
//! - back-projection: seen/unseen differs on < 1 % of texels; on texels seen by both, the mean
//!   absolute colour difference is < 1/255 and 99 % differ by < 2/255.

#![allow(clippy::unwrap_used, clippy::expect_used)] // test code: a failed expectation is the failure report

use std::path::PathBuf;

use glam::{Quat, Vec2, Vec3};
use zeroscene_core::formats::load_asset;
use zeroscene_core::geom::mesh::{Mesh, Rgba8Image};
use zeroscene_core::geom::pose::Similarity;
use zeroscene_core::texturing::backproject::{
    backproject, fill_unseen_push_pull, masked_psnr_rgb, rasterize_uv_atlas, render_conditions, ConditionConfig,
    ConditionMaps, TextureBackprojectConfig, ViewImage,
};
use zeroscene_core::texturing::views::{default_views, View, ViewSetConfig};
use zeroscene_gpu::backproject::GpuBackprojector;
use zeroscene_gpu::condition::{GpuConditionRenderer, GpuMesh};
use zeroscene_gpu::context::GpuContext;

fn gpu() -> GpuContext {
    pollster::block_on(GpuContext::new_headless())
        .expect("a wgpu adapter (lavapipe: apt-get install mesa-vulkan-drivers libvulkan1)")
}

fn eval_data() -> PathBuf {
    std::env::var_os("ZEROSCENE_EVAL_DATA")
        .map(PathBuf::from)
        .unwrap_or_else(|| PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../../shared/eval-data"))
}

/// A test object with occlusions and depth discontinuities: a sphere in front of a rotated box,
/// UVs from both meshes packed side by side.
fn composite_mesh() -> Mesh {
    let mut sphere = Mesh::uv_sphere(0.4, 48, 24);
    let mut cube = Mesh::cuboid(Vec3::new(0.5, 0.35, 0.3)).transformed(&Similarity::new(
        Quat::from_euler(glam::EulerRot::YXZ, 0.5, 0.3, 0.0),
        Vec3::new(0.0, 0.0, -0.4),
        1.0,
    ));
    for uv in &mut sphere.uvs {
        *uv = Vec2::new(0.5 * uv.x, uv.y * 0.98 + 0.01);
    }
    // Six cube faces in a 2x3 grid of the right half.
    for (k, uv) in cube.uvs.iter_mut().enumerate() {
        let face = k / 4;
        let (cx, cy) = ((face % 2) as f32, (face / 2) as f32);
        *uv = Vec2::new(0.5 + 0.25 * (cx + 0.05 + 0.9 * uv.x), (cy + 0.05 + 0.9 * uv.y) / 3.0);
    }
    let base = sphere.positions.len() as u32;
    sphere.positions.extend(&cube.positions);
    sphere.normals.extend(&cube.normals);
    sphere.uvs.extend(&cube.uvs);
    sphere.indices.extend(cube.indices.iter().map(|i| i + base));
    sphere
}

fn views_for(mesh: &Mesh, resolution: u32) -> Vec<View> {
    let (lo, hi) = mesh.bounds().expect("non-empty mesh");
    default_views(&ViewSetConfig { resolution, ..ViewSetConfig::default() }, lo, hi).expect("views")
}

fn fraction(count: usize, total: usize) -> f64 {
    count as f64 / total.max(1) as f64
}

fn compare_maps(cpu: &ConditionMaps, gpu: &ConditionMaps, view: usize) {
    let n = cpu.depth.len();
    let coverage_diff = (0..n).filter(|&i| (cpu.depth[i] > 0.0) != (gpu.depth[i] > 0.0)).count();
    assert!(fraction(coverage_diff, n) < 0.005, "view {view}: coverage differs on {coverage_diff} of {n} pixels");
    let both: Vec<usize> = (0..n).filter(|&i| cpu.depth[i] > 0.0 && gpu.depth[i] > 0.0).collect();
    assert!(!both.is_empty());
    let depth_ok = both.iter().filter(|&&i| ((cpu.depth[i] - gpu.depth[i]) / cpu.depth[i]).abs() < 1e-4).count();
    assert!(fraction(depth_ok, both.len()) > 0.995, "view {view}: depth agrees on {depth_ok} of {}", both.len());
    let agree: Vec<usize> =
        both.iter().copied().filter(|&i| ((cpu.depth[i] - gpu.depth[i]) / cpu.depth[i]).abs() < 1e-4).collect();
    let normal_ok = agree.iter().filter(|&&i| (cpu.normal[i] - gpu.normal[i]).length() < 2e-3).count();
    let uv_ok = agree.iter().filter(|&&i| (cpu.uv[i] - gpu.uv[i]).length() < 1e-4).count();
    let pos_ok = agree.iter().filter(|&&i| (cpu.position[i] - gpu.position[i]).length() < 1e-4).count();
    for (name, ok) in [("normal", normal_ok), ("uv", uv_ok), ("position", pos_ok)] {
        assert!(fraction(ok, agree.len()) > 0.995, "view {view}: {name} agrees on {ok} of {}", agree.len());
    }
    let edge_diff = (0..n).filter(|&i| cpu.edge[i] != gpu.edge[i]).count();
    assert!(fraction(edge_diff, n) < 0.005, "view {view}: edges differ on {edge_diff} of {n}");
    assert!(cpu.edge.iter().any(|&e| e > 0.0), "view {view} has depth edges");
}

#[test]
fn condition_maps_match_the_cpu_reference() {
    let gpu = gpu();
    eprintln!("adapter: {}", gpu.adapter_summary());
    let mesh = composite_mesh();
    let views = views_for(&mesh, 160);
    let gpu_mesh = GpuMesh::new(&gpu.device, &mesh).expect("upload");
    let renderer = GpuConditionRenderer::new(&gpu.device);
    let config = ConditionConfig::default();
    let targets = renderer.render(&gpu.device, &gpu.queue, &gpu_mesh, &views, &config).expect("render");
    let gpu_maps = pollster::block_on(targets.read_maps(&gpu.device, &gpu.queue)).expect("read back");
    assert_eq!(gpu_maps.len(), 10);
    for (k, view) in views.iter().enumerate() {
        let cpu_maps = render_conditions(&mesh, view, &config).expect("cpu maps");
        compare_maps(&cpu_maps, &gpu_maps[k], k);
    }
}

/// A view image that depends on the surface: a colour pattern of the object-space position
/// (smooth, so that bilinear sampling is meaningful), background grey.
fn pattern_image(maps: &ConditionMaps) -> Rgba8Image {
    let mut img = Rgba8Image::new(maps.width, maps.height, [128, 128, 128, 255]);
    for (i, px) in img.pixels.iter_mut().enumerate() {
        if maps.depth[i] > 0.0 {
            let p = maps.position[i];
            let c = |v: f32| ((0.5 + 0.5 * (4.0 * v).sin()) * 255.0).round() as u8;
            *px = [c(p.x), c(p.y + 0.3), c(p.z - 0.2), 255];
        }
    }
    img
}

#[test]
fn backprojection_matches_the_cpu_reference() {
    let gpu = gpu();
    let mesh = composite_mesh();
    let views = views_for(&mesh, 192);
    let config = ConditionConfig::default();
    let bp_config = TextureBackprojectConfig::default();
    let cpu_maps: Vec<ConditionMaps> =
        views.iter().map(|v| render_conditions(&mesh, v, &config).expect("maps")).collect();
    // Both sides get the same images (made from the CPU maps): what is compared is the gather.
    let images: Vec<Rgba8Image> = cpu_maps.iter().map(pattern_image).collect();
    let (tw, th) = (256, 192);
    let atlas = rasterize_uv_atlas(&mesh, tw, th).expect("atlas");
    let inputs: Vec<ViewImage<'_>> =
        views.iter().zip(&cpu_maps).zip(&images).map(|((view, maps), image)| ViewImage { view, maps, image }).collect();
    let cpu = backproject(&atlas, &inputs, &bp_config).expect("cpu back-projection");

    let gpu_mesh = GpuMesh::new(&gpu.device, &mesh).expect("upload");
    let targets = GpuConditionRenderer::new(&gpu.device)
        .render(&gpu.device, &gpu.queue, &gpu_mesh, &views, &config)
        .expect("render");
    let out = GpuBackprojector::new(&gpu.device)
        .run(&gpu.device, &gpu.queue, &gpu_mesh, &targets, &views, &images, tw, th, &bp_config)
        .expect("gpu back-projection");
    let g = pollster::block_on(out.read(&gpu.device, &gpu.queue)).expect("read back");

    let n = cpu.confidence.len();
    let seen_diff = (0..n).filter(|&i| cpu.seen(i) != g.seen(i)).count();
    let cpu_seen = (0..n).filter(|&i| cpu.seen(i)).count();
    eprintln!("seen: cpu {cpu_seen}, differs on {seen_diff} of {n} texels");
    assert!(cpu_seen > n / 4, "the views see a good part of the atlas ({cpu_seen} of {n})");
    assert!(fraction(seen_diff, n) < 0.01, "seen/unseen differs on {seen_diff} of {n}");
    let both: Vec<usize> = (0..n).filter(|&i| cpu.seen(i) && g.seen(i)).collect();
    let diffs: Vec<f32> =
        both.iter().map(|&i| (0..3).map(|k| (cpu.color[i][k] - g.color[i][k]).abs()).fold(0.0, f32::max)).collect();
    let mean = diffs.iter().sum::<f32>() / diffs.len() as f32;
    let within = diffs.iter().filter(|&&d| d < 2.0 / 255.0).count();
    eprintln!("colour: mean abs diff {mean:.2e}, {within} of {} within 2/255", diffs.len());
    assert!(mean < 1.0 / 255.0, "mean colour difference {mean}");
    assert!(fraction(within, diffs.len()) > 0.99);
    let conf_ok = both
        .iter()
        .filter(|&&i| (cpu.confidence[i] - g.confidence[i]).abs() < 1e-3 * cpu.confidence[i].max(0.1))
        .count();
    assert!(fraction(conf_ok, both.len()) > 0.99, "confidence agrees on {conf_ok} of {}", both.len());
}

struct RoundTrip {
    psnr_db: f64,
    coverage: f32,
    filled_psnr_db: f64,
}

/// Renders the asset's own texture from the 10 views, back-projects on the GPU, compares.
fn round_trip(gpu: &GpuContext, mesh: &Mesh, texture: &Rgba8Image, resolution: u32) -> RoundTrip {
    let views = views_for(mesh, resolution);
    let gpu_mesh = GpuMesh::new(&gpu.device, mesh).expect("upload");
    let config = ConditionConfig::default();
    let targets = GpuConditionRenderer::new(&gpu.device)
        .render(&gpu.device, &gpu.queue, &gpu_mesh, &views, &config)
        .expect("render");
    let maps = pollster::block_on(targets.read_maps(&gpu.device, &gpu.queue)).expect("read back");
    // "Photographs": the texture sampled at each pixel's UV (unlit), background black.
    let images: Vec<Rgba8Image> = maps
        .iter()
        .map(|m| {
            let mut img = Rgba8Image::new(m.width, m.height, [0, 0, 0, 255]);
            for (i, px) in img.pixels.iter_mut().enumerate() {
                if m.depth[i] > 0.0 {
                    *px = texture.sample_bilinear(m.uv[i]).map(|v| v.round().clamp(0.0, 255.0) as u8);
                }
            }
            img
        })
        .collect();
    let out = GpuBackprojector::new(&gpu.device)
        .run(
            &gpu.device,
            &gpu.queue,
            &gpu_mesh,
            &targets,
            &views,
            &images,
            texture.width,
            texture.height,
            &TextureBackprojectConfig::default(),
        )
        .expect("back-project");
    let result = pollster::block_on(out.read(&gpu.device, &gpu.queue)).expect("read back");
    let seen: Vec<bool> = (0..result.confidence.len()).map(|i| result.seen(i)).collect();
    let atlas = rasterize_uv_atlas(mesh, texture.width, texture.height).expect("atlas");
    let covered = atlas.covered.iter().filter(|&&c| c).count();
    let seen_count = seen.iter().filter(|&&s| s).count();
    let back = result.to_rgba8();
    let psnr_db = masked_psnr_rgb(&back, texture, &seen).expect("some texel seen");
    let filled = fill_unseen_push_pull(&result);
    if let Some(dir) = std::env::var_os("ZEROSCENE_DUMP_DIR") {
        let dir = PathBuf::from(dir);
        let save = |name: &str, img: &Rgba8Image| {
            let raw: Vec<u8> = img.pixels.iter().flatten().copied().collect();
            image::RgbaImage::from_raw(img.width, img.height, raw)
                .expect("size")
                .save(dir.join(name))
                .expect("write png");
        };
        let tag = texture.width.to_string() + "_" + &mesh.positions.len().to_string();
        save(&format!("{tag}_back.png"), &back);
        save(&format!("{tag}_filled.png"), &filled);
        save(&format!("{tag}_view0.png"), &images[0]);
        let mut diff = back.clone();
        for (i, (d, (a, b))) in diff.pixels.iter_mut().zip(back.pixels.iter().zip(&texture.pixels)).enumerate() {
            let e = (0..3).map(|k| (i32::from(a[k]) - i32::from(b[k])).unsigned_abs()).max().unwrap_or(0);
            *d = if seen[i] {
                [(4 * e).min(255) as u8, 0, 0, 255]
            } else if atlas.covered[i] {
                [0, 0, 255, 255]
            } else {
                [0, 64, 0, 255]
            };
        }
        save(&format!("{tag}_diff.png"), &diff);
    }
    let filled_psnr_db = masked_psnr_rgb(&filled, texture, &atlas.covered).expect("covered texels");
    RoundTrip { psnr_db, coverage: seen_count as f32 / covered.max(1) as f32, filled_psnr_db }
}

fn load(path: &str) -> (Mesh, Rgba8Image) {
    let full = eval_data().join("assets").join(path);
    let dir = full.parent().expect("asset folder").to_path_buf();
    let bytes = std::fs::read(&full).unwrap_or_else(|e| panic!("{}: {e} (set ZEROSCENE_EVAL_DATA)", full.display()));
    let resolver = move |uri: &str| std::fs::read(dir.join(uri)).map_err(|e| e.to_string());
    let asset = load_asset(&bytes, path, &resolver).expect("asset loads");
    let mesh = asset.merged_mesh().expect("a mesh");
    let texture = mesh.material.base_color_texture.clone().expect("a base colour texture");
    (mesh, texture)
}

#[test]
fn round_trip_on_real_textured_assets() {
    let gpu = gpu();
    // (asset, view resolution, minimum PSNR on seen texels, minimum coverage of atlas texels).
    // Views are 2048^2 (the paper super-resolves its views to 2K) for the Duck, whose eyes take a
    // large part of its texture but few view pixels; 1024^2 is enough for the others. Measured on
    // lavapipe: Duck 31.7 dB / 97.3 %, Avocado 31.4 dB / 93.1 %, cow 43.2 dB / 99.0 %.
    // ZEROSCENE_DUMP_DIR=<dir> writes the back-projected, filled and error images there.
    let cases = [
        ("Duck/Duck.glb", 2048, 30.0, 0.85),
        ("Avocado/Avocado.gltf", 1024, 30.0, 0.85),
        ("cow/cow.obj", 1024, 30.0, 0.85),
    ];
    let mut failures = Vec::new();
    for (path, resolution, min_psnr, min_coverage) in cases {
        let (mesh, texture) = load(path);
        let r = round_trip(&gpu, &mesh, &texture, resolution);
        eprintln!(
            "{path}: texture {}x{}, views {resolution}^2: PSNR on seen texels {:.2} dB, coverage {:.1} % of atlas texels, PSNR after push-pull fill on all atlas texels {:.2} dB",
            texture.width,
            texture.height,
            r.psnr_db,
            100.0 * r.coverage,
            r.filled_psnr_db
        );
        if r.psnr_db < min_psnr || r.coverage < min_coverage {
            failures.push(format!("{path}: {:.2} dB, {:.1} %", r.psnr_db, 100.0 * r.coverage));
        }
    }
    assert!(failures.is_empty(), "below the stated minimum: {failures:?}");
}
