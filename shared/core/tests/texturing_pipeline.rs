//! Texture editing (paper Sec. 3.3): UV atlas quality, mask-guided progression, seams, and the
//! ablation with vs. without mask-guided progression measured as multi-view consistency.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::needless_range_loop)]

use std::path::PathBuf;
use std::sync::Mutex;

use glam::Vec3;
use zeroscene_core::formats::{load_asset, no_external_files};
use zeroscene_core::geom::mesh::{Mesh, Rgba8Image};
use zeroscene_core::texturing::backproject::{
    backproject, rasterize_uv_atlas, render_conditions, ConditionConfig, TextureBackprojectConfig, ViewImage,
};
use zeroscene_core::texturing::materials::ProceduralMaterial;
use zeroscene_core::texturing::uv_atlas::{chart_coverage, unwrap_uvs, UvAtlasConfig};
use zeroscene_core::texturing::views::ViewSetConfig;
use zeroscene_core::texturing::*;

fn eval_data() -> PathBuf {
    std::env::var_os("ZEROSCENE_EVAL_DATA")
        .map(PathBuf::from)
        .unwrap_or_else(|| PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../../shared/eval-data"))
}

fn lmo_mesh_in_metres() -> Mesh {
    let path = eval_data().join("lmo/models/obj_000001.ply");
    let bytes = std::fs::read(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    let asset = load_asset(&bytes, "obj_000001.ply", &no_external_files).unwrap();
    let mut mesh = asset.merged_mesh().unwrap();
    for p in &mut mesh.positions {
        *p *= 0.001;
    }
    mesh.uvs.clear();
    mesh
}

fn unwrapped_cube() -> Mesh {
    let mut cube = Mesh::cuboid(Vec3::splat(0.5));
    cube.uvs.clear();
    unwrap_uvs(&cube, &UvAtlasConfig { texture_size: 256, ..UvAtlasConfig::default() }).unwrap().mesh
}

fn small_config(progressive: bool) -> TexturingConfig {
    TexturingConfig {
        views: ViewSetConfig { resolution: 160, ..ViewSetConfig::default() },
        texture_size: 256,
        super_resolution_size: Some(240),
        progressive,
        ..TexturingConfig::default()
    }
}

#[test]
fn atlas_of_a_real_scan_has_no_overlapping_charts_and_bounded_distortion() {
    let mesh = lmo_mesh_in_metres();
    let config = UvAtlasConfig::default();
    let r = unwrap_uvs(&mesh, &config).unwrap();
    let coverage = chart_coverage(&r, 1024);
    let doubly = coverage.iter().filter(|&&c| c > 1).count();
    let d = r.distortion;
    println!(
        "uv atlas obj_000001: {} triangles, {} charts, {} vertices (from {}), utilisation {:.3}, texel-area ratio min {:.3} max {:.3} std {:.3}, doubly covered texels {doubly}",
        mesh.triangle_count(),
        r.chart_count,
        r.mesh.positions.len(),
        mesh.positions.len(),
        d.utilisation,
        d.min_ratio,
        d.max_ratio,
        d.std_ratio
    );
    assert_eq!(doubly, 0, "charts overlap");
    assert_eq!(r.mesh.indices.len(), mesh.indices.len());
    // Not confetti: far fewer charts than triangles.
    assert!(r.chart_count * 10 < mesh.triangle_count(), "{} charts", r.chart_count);
    // Planar projection within 40 deg: area ratio >= cos(40) x mean-ish, no chart blown up.
    assert!(d.min_ratio > 0.6 && d.max_ratio < 1.35, "{d:?}");
    assert!(d.utilisation > 0.25, "{d:?}");
    // Border vertices are duplicated, positions unchanged.
    assert!(r.mesh.positions.len() >= mesh.positions.len());
    for t in 0..mesh.triangle_count() {
        assert_eq!(r.mesh.triangle(t), mesh.triangle(t));
    }
    // Padding: no texel of one chart touches another chart's texel (4-neighbourhood at 1024).
    let n = 1024usize;
    let mut owner = vec![-1i64; n * n];
    for t in 0..r.mesh.triangle_count() {
        let c = i64::from(r.chart_of_triangle[t]);
        for k in 0..3 {
            let uv = r.mesh.uvs[r.mesh.indices[3 * t + k] as usize];
            let (x, y) = (((uv.x * n as f32) as usize).min(n - 1), ((uv.y * n as f32) as usize).min(n - 1));
            owner[y * n + x] = c;
        }
    }
    for y in 1..n - 1 {
        for x in 1..n - 1 {
            let o = owner[y * n + x];
            if o >= 0 {
                for j in [y * n + x + 1, y * n + x - 1, (y + 1) * n + x, (y - 1) * n + x] {
                    assert!(owner[j] < 0 || owner[j] == o, "charts {o} and {} touch at ({x}, {y})", owner[j]);
                }
            }
        }
    }
}

#[test]
fn atlas_of_the_cow_ignoring_its_uvs_has_no_overlaps() {
    let path = eval_data().join("assets/cow/cow.obj");
    let dir = path.parent().unwrap().to_path_buf();
    let resolver = move |uri: &str| std::fs::read(dir.join(uri)).map_err(|e| e.to_string());
    let asset = load_asset(&std::fs::read(&path).unwrap(), "cow.obj", &resolver).unwrap();
    let mut mesh = asset.merged_mesh().unwrap();
    mesh.uvs.clear();
    for angle in [30.0f32, 45.0] {
        let r = unwrap_uvs(&mesh, &UvAtlasConfig { max_chart_angle_deg: angle, ..UvAtlasConfig::default() }).unwrap();
        let doubly = chart_coverage(&r, 1024).iter().filter(|&&c| c > 1).count();
        let d = r.distortion;
        println!(
            "uv atlas cow (angle {angle}): {} triangles, {} charts, utilisation {:.3}, texel-area ratio min {:.3} max {:.3} std {:.3}, doubly covered texels {doubly}",
            mesh.triangle_count(),
            r.chart_count,
            d.utilisation,
            d.min_ratio,
            d.max_ratio,
            d.std_ratio
        );
        assert_eq!(doubly, 0);
        assert!(r.chart_count * 10 < mesh.triangle_count());
        assert!(d.min_ratio > 0.6 && d.max_ratio < 1.35, "{d:?}");
    }
}

/// A generator standing in for an independent diffusion sample per view: the procedural material
/// with a per-view colour offset (so it is NOT view-consistent on its own).
struct JitteredGenerator {
    inner: ProceduralGenerator,
    amplitude: f32,
}

impl ViewGenerator for JitteredGenerator {
    fn implementation(&self) -> String {
        "test:jittered-procedural".to_owned()
    }
    fn generate(&self, r: &ViewRequest<'_>) -> Result<Rgba8Image, GeneratorError> {
        let mut img = self.inner.generate(r)?;
        // A deterministic per-view offset in -amplitude..amplitude per channel.
        let s = r
            .seed
            .wrapping_mul(0x9e37_79b9_7f4a_7c15)
            .wrapping_add((r.view_index as u64).wrapping_mul(0x2545_f491_4f6c_dd1d));
        let off: [f32; 3] =
            [0, 1, 2].map(|k| ((((s >> (k * 16)) & 0xffff) as f32 / 65535.0) * 2.0 - 1.0) * self.amplitude);
        for p in &mut img.pixels {
            if p[3] > 0 {
                for k in 0..3 {
                    p[k] = (f32::from(p[k]) + 255.0 * off[k]).clamp(0.0, 255.0) as u8;
                }
            }
        }
        Ok(img)
    }
}

/// Records what it was given, answers the jittered generator's image.
struct Recording {
    inner: JitteredGenerator,
    log: Mutex<Vec<(Vec<bool>, Rgba8Image, Rgba8Image)>>,
}

impl ViewGenerator for Recording {
    fn implementation(&self) -> String {
        "test:recording".to_owned()
    }
    fn generate(&self, r: &ViewRequest<'_>) -> Result<Rgba8Image, GeneratorError> {
        let out = self.inner.generate(r)?;
        self.log.lock().unwrap().push((r.mask.to_vec(), r.known.clone(), out.clone()));
        Ok(out)
    }
}

fn jittered(prompt: &str) -> JitteredGenerator {
    JitteredGenerator {
        inner: ProceduralGenerator { material: ProceduralMaterial::from_prompt(prompt, 1.7) },
        amplitude: 0.25,
    }
}

#[test]
fn mask_guided_progression_paints_only_unknown_pixels() {
    let mesh = unwrapped_cube();
    let gen = Recording { inner: jittered("green marble"), log: Mutex::new(Vec::new()) };
    let stages =
        TexturingStages { generator: &gen, renderer: &CpuConditionRenderer, delight: None, super_resolve: None };
    let config = small_config(true);
    let result = texture_mesh(&mesh, "green marble", &stages, &config).unwrap();
    let log = gen.log.lock().unwrap();
    assert_eq!(log.len(), 10);
    let atlas = rasterize_uv_atlas(&mesh, config.texture_size, config.texture_size).unwrap();
    let maps: Vec<_> =
        result.views.iter().map(|v| render_conditions(&mesh, v, &ConditionConfig::default()).unwrap()).collect();
    let mut total_masked = 0usize;
    let mut total_covered = 0usize;
    for k in 0..10 {
        let (mask, known, generated) = &log[k];
        let m = &maps[k];
        let covered = m.depth.iter().filter(|&&d| d > 0.0).count();
        let masked = mask.iter().filter(|&&b| b).count();
        total_masked += masked;
        total_covered += covered;
        // Independently: the texels seen by the earlier views' composited images.
        let earlier: Vec<ViewImage<'_>> = (0..k)
            .map(|j| ViewImage { view: &result.views[j], maps: &maps[j], image: &result.view_images[j] })
            .collect();
        let seen = if k == 0 {
            vec![0.0; atlas.position.len()]
        } else {
            backproject(&atlas, &earlier, &TextureBackprojectConfig::default()).unwrap().confidence
        };
        let ts = config.texture_size as f32;
        let mut known_px = 0usize;
        for i in 0..mask.len() {
            if m.depth[i] <= 0.0 {
                assert!(!mask[i], "view {k}: mask outside the mesh");
                continue;
            }
            let uv = m.uv[i];
            let t = ((uv.y * ts) as usize).min(255) * 256 + ((uv.x * ts) as usize).min(255);
            assert_eq!(mask[i], seen[t] <= 0.0, "view {k} pixel {i}: mask must be exactly the unknown texels");
            if !mask[i] {
                known_px += 1;
                // Outside the mask the output is the known projection, not the generator's.
                assert_eq!(result.view_images[k].pixels[i], known.pixels[i]);
            } else {
                assert_eq!(result.view_images[k].pixels[i], generated.pixels[i]);
            }
        }
        if k == 0 {
            assert_eq!(masked, covered, "the first view is generated entirely");
        }
        println!("view {k}: covered {covered}, masked {masked}, known {known_px}");
        // The back view (2) and top/bottom views overlap earlier views only at grazing angles;
        // the oblique views (6..9) see only faces that the principal views saw.
        if k >= 6 {
            assert!(masked * 10 < covered, "oblique view {k} should be mostly known: {masked}/{covered}");
            assert!(known_px > 0);
        }
    }
    assert_eq!(result.masks.len(), 10);
    // The principal views of a cube do not overlap; the oblique ones are almost all known.
    assert!(
        total_masked * 10 < total_covered * 6,
        "progression generates {total_masked} of {total_covered} covered pixels"
    );
    // The known image really differs from what the generator said there (per-view jitter), so
    // the composite did its job.
    let (mask, _, generated) = &log[7];
    let differs = (0..mask.len())
        .filter(|&i| !mask[i] && maps[7].depth[i] > 0.0 && generated.pixels[i] != result.view_images[7].pixels[i])
        .count();
    assert!(differs > 100, "{differs}");
}

#[test]
fn seams_stay_continuous_in_renders() {
    let mesh = unwrapped_cube();
    let material = ProceduralMaterial::from_prompt("white marble", 1.7);
    let gen = ProceduralGenerator { material };
    let stages =
        TexturingStages { generator: &gen, renderer: &CpuConditionRenderer, delight: None, super_resolve: None };
    let config = TexturingConfig { texture_size: 512, ..small_config(true) };
    let result = texture_mesh(&mesh, "white marble", &stages, &config).unwrap();
    assert!(result.seen_fraction > 0.95, "{}", result.seen_fraction);
    // Oblique view 6 (azimuth 45, elevation +20) looks at the front/right/top edges: seams.
    let view = zeroscene_core::texturing::views::default_views(
        &ViewSetConfig { resolution: 256, ..ViewSetConfig::default() },
        Vec3::splat(-0.5),
        Vec3::splat(0.5),
    )
    .unwrap()[6];
    let maps = render_conditions(&mesh, &view, &ConditionConfig::default()).unwrap();
    let (mut seam_err, mut seam_n, mut inner_err, mut inner_n) = (0.0f32, 0usize, 0.0f32, 0usize);
    let mut seam_max = 0.0f32;
    for i in 0..maps.depth.len() {
        if maps.depth[i] <= 0.0 || maps.edge[i] > 0.5 {
            continue;
        }
        let p = maps.position[i];
        let rendered = result.base_color.sample_bilinear(maps.uv[i]);
        let truth = material.albedo(p);
        let err = (0..3).map(|k| (rendered[k] / 255.0 - truth[k]).abs()).sum::<f32>() / 3.0;
        let near_faces = p.to_array().iter().filter(|c| c.abs() > 0.5 - 0.02).count();
        if near_faces >= 2 {
            seam_err += err;
            seam_n += 1;
            seam_max = seam_max.max(err);
        } else {
            inner_err += err;
            inner_n += 1;
        }
    }
    let (seam, inner) = (seam_err / seam_n as f32, inner_err / inner_n as f32);
    println!("seam test: mean |error| near seams {seam:.4} ({seam_n} px, max {seam_max:.3}), elsewhere {inner:.4} ({inner_n} px)");
    assert!(seam_n > 200, "{seam_n}");
    assert!(seam < 0.045 && seam < 2.0 * inner + 0.01, "seam {seam} inner {inner}");
}

#[test]
fn ablation_mask_guided_progression_makes_views_consistent() {
    let mesh = unwrapped_cube();
    let gen = jittered("red brick");
    let stages =
        TexturingStages { generator: &gen, renderer: &CpuConditionRenderer, delight: None, super_resolve: None };
    let with = texture_mesh(&mesh, "red brick", &stages, &small_config(true)).unwrap();
    let without = texture_mesh(&mesh, "red brick", &stages, &small_config(false)).unwrap();
    // Reprojection error between overlapping views: view j's pixels re-rendered from view i's
    // image through the shared surface points (pairs of principal and oblique views).
    let reproj = |r: &TexturingResult| {
        let maps: Vec<_> =
            r.views.iter().map(|v| render_conditions(&mesh, v, &ConditionConfig::default()).unwrap()).collect();
        let (mut err, mut n) = (0.0f64, 0usize);
        for j in 6..10 {
            for i in 0..6 {
                let vi = &r.views[i];
                for p in 0..maps[j].depth.len() {
                    if maps[j].depth[p] <= 0.0 || maps[j].edge[p] > 0.5 {
                        continue;
                    }
                    let x = maps[j].position[p];
                    let nrm = maps[j].normal[p];
                    if zeroscene_core::texturing::backproject::view_cos(vi, x, nrm) < 0.5 {
                        continue;
                    }
                    let Some((px, pi, z)) = zeroscene_core::texturing::backproject::project_to_pixel(&vi.camera, vi, x)
                    else {
                        continue;
                    };
                    if maps[i].depth[pi] <= 0.0 || (z - maps[i].depth[pi]).abs() > 0.01 || maps[i].edge[pi] > 0.5 {
                        continue;
                    }
                    let a = zeroscene_core::texturing::backproject::sample_pixel_bilinear(&r.view_images[i], px);
                    let b = r.view_images[j].pixels[p];
                    err += (0..3).map(|k| f64::from((a[k] - f32::from(b[k]) / 255.0).abs())).sum::<f64>() / 3.0;
                    n += 1;
                }
            }
        }
        (err / n.max(1) as f64, n)
    };
    let (rw, nw) = reproj(&with);
    let (ro, no) = reproj(&without);
    println!(
        "ablation (cube, jittered generator +-0.25 per channel per view): per-texel std of the views' colours: progressive {:.4}, independent {:.4}; reprojection |error| oblique->principal: progressive {rw:.4} ({nw} px), independent {ro:.4} ({no} px)",
        with.view_disagreement, without.view_disagreement
    );
    assert!(nw > 1000 && no > 1000);
    assert!(
        with.view_disagreement < 0.5 * without.view_disagreement,
        "{} vs {}",
        with.view_disagreement,
        without.view_disagreement
    );
    assert!(rw < 0.5 * ro, "{rw} vs {ro}");
    // A view-consistent generator agrees with itself either way.
    let consistent = ProceduralGenerator { material: ProceduralMaterial::from_prompt("red brick", 1.7) };
    let stages = TexturingStages { generator: &consistent, ..stages };
    let c = texture_mesh(&mesh, "red brick", &stages, &small_config(false)).unwrap();
    println!("consistent generator, independent views: per-texel std {:.4}", c.view_disagreement);
    assert!(c.view_disagreement < 0.5 * without.view_disagreement);

    // The same on a real scan (LM-O obj_000001, unwrapped), where principal views overlap.
    let scan = unwrap_uvs(&lmo_mesh_in_metres(), &UvAtlasConfig { texture_size: 256, ..UvAtlasConfig::default() })
        .unwrap()
        .mesh;
    let gen = jittered("red brick");
    let stages = TexturingStages { generator: &gen, ..stages };
    let with = texture_mesh(&scan, "red brick", &stages, &small_config(true)).unwrap();
    let without = texture_mesh(&scan, "red brick", &stages, &small_config(false)).unwrap();
    let masked = |r: &TexturingResult| r.masks.iter().map(|m| m.iter().filter(|&&b| b).count()).sum::<usize>();
    println!(
        "ablation (LM-O obj_000001): per-texel std of the views' colours: progressive {:.4}, independent {:.4}; generated pixels {} vs {}",
        with.view_disagreement,
        without.view_disagreement,
        masked(&with),
        masked(&without)
    );
    assert!(with.view_disagreement < 0.5 * without.view_disagreement);
    assert!(masked(&with) * 10 < masked(&without) * 6, "progression paints about half the pixels");
}

#[test]
fn bad_inputs_are_errors() {
    let mut mesh = Mesh::cuboid(Vec3::splat(0.5));
    mesh.uvs.clear();
    let gen = ProceduralGenerator { material: ProceduralMaterial::from_prompt("", 1.0) };
    let stages =
        TexturingStages { generator: &gen, renderer: &CpuConditionRenderer, delight: None, super_resolve: None };
    assert!(texture_mesh(&mesh, "x", &stages, &small_config(true)).is_err());
    let mesh = unwrapped_cube();
    let bad = TexturingConfig { texture_size: 0, ..small_config(true) };
    assert!(matches!(texture_mesh(&mesh, "x", &stages, &bad), Err(TexturingError::BadConfig(_))));
    struct Wrong;
    impl ViewGenerator for Wrong {
        fn implementation(&self) -> String {
            "wrong".into()
        }
        fn generate(&self, _: &ViewRequest<'_>) -> Result<Rgba8Image, GeneratorError> {
            Ok(Rgba8Image::new(3, 3, [0; 4]))
        }
    }
    let stages = TexturingStages { generator: &Wrong, ..stages };
    assert!(matches!(
        texture_mesh(&mesh, "x", &stages, &small_config(true)),
        Err(TexturingError::GeneratorSize { .. })
    ));
}
