//! Import of the real eval assets and export -> import round trips.
//!
//! Reads `$ZEROSCENE_EVAL_DATA` (default `<workspace>/../shared/eval-data`). Expected counts and
//! bounds come from the files themselves (glTF accessor JSON, PLY header, `models_info.json`),
//! read here independently of the importer, and are cross-checked against the known values.

#![allow(clippy::unwrap_used, clippy::expect_used)]

use glam::{Quat, Vec2, Vec3};
use serde_json::Value;
use std::path::{Path, PathBuf};
use zeroscene_core::formats::gltf::{export_asset_glb, export_glb, import_scene_glb};
use zeroscene_core::formats::{
    load_asset, no_external_files, srgb_u8_to_linear, AssetGeometry, FormatKind, LoadedAsset,
};
use zeroscene_core::geom::mesh::Mesh;
use zeroscene_core::geom::pose::Similarity;
use zeroscene_core::scene::{Asset, AssetKind, Scene};

fn eval_dir() -> PathBuf {
    match std::env::var_os("ZEROSCENE_EVAL_DATA") {
        Some(d) => PathBuf::from(d),
        None => Path::new(env!("CARGO_MANIFEST_DIR")).join("../../../shared/eval-data"),
    }
}

fn read(rel: &str) -> Vec<u8> {
    let path = eval_dir().join(rel);
    std::fs::read(&path).unwrap_or_else(|e| panic!("cannot read {} (set ZEROSCENE_EVAL_DATA): {e}", path.display()))
}

/// Loads a file, resolving relative URIs in its folder.
fn load(rel: &str) -> LoadedAsset {
    let path = eval_dir().join(rel);
    let dir = path.parent().unwrap().to_owned();
    let resolver = move |uri: &str| std::fs::read(dir.join(uri)).map_err(|e| e.to_string());
    load_asset(&read(rel), rel, &resolver).unwrap_or_else(|e| panic!("{rel}: {e}"))
}

fn meshes(a: &LoadedAsset) -> &[Mesh] {
    match &a.geometry {
        AssetGeometry::Meshes(m) => m,
        AssetGeometry::Points(_) => panic!("{}: expected meshes", a.name),
    }
}

/// The JSON chunk of a GLB, parsed without the importer.
fn glb_json(bytes: &[u8]) -> Value {
    assert_eq!(&bytes[..4], b"glTF");
    let len = u32::from_le_bytes(bytes[12..16].try_into().unwrap()) as usize;
    serde_json::from_slice(&bytes[20..20 + len]).unwrap()
}

fn vec3(v: &Value) -> Vec3 {
    Vec3::new(v[0].as_f64().unwrap() as f32, v[1].as_f64().unwrap() as f32, v[2].as_f64().unwrap() as f32)
}

/// (vertex count, triangle count, position min, position max) of mesh 0 primitive 0, from JSON.
fn gltf_stats(root: &Value) -> (usize, usize, Vec3, Vec3) {
    let prim = &root["meshes"][0]["primitives"][0];
    let pos = &root["accessors"][prim["attributes"]["POSITION"].as_u64().unwrap() as usize];
    let idx = &root["accessors"][prim["indices"].as_u64().unwrap() as usize];
    (
        pos["count"].as_u64().unwrap() as usize,
        idx["count"].as_u64().unwrap() as usize / 3,
        vec3(&pos["min"]),
        vec3(&pos["max"]),
    )
}

fn assert_close(a: Vec3, b: Vec3, tol: f32, what: &str) {
    assert!((a - b).abs().max_element() <= tol, "{what}: {a} vs {b} (tolerance {tol})");
}

fn assert_unit_normals(m: &Mesh) {
    assert_eq!(m.normals.len(), m.positions.len());
    for n in &m.normals {
        assert!((n.length() - 1.0).abs() < 1e-4, "normal {n} is not unit");
    }
}

fn texture_size(t: &Option<zeroscene_core::geom::mesh::Rgba8Image>) -> Option<(u32, u32)> {
    t.as_ref().map(|t| (t.width, t.height))
}

#[test]
fn damaged_helmet_glb() {
    let bytes = read("assets/DamagedHelmet/DamagedHelmet.glb");
    let root = glb_json(&bytes);
    let (nv, nt, lo, hi) = gltf_stats(&root);
    assert_eq!((nv, nt), (14_556, 15_452));
    let a = load("assets/DamagedHelmet/DamagedHelmet.glb");
    assert_eq!(a.format, FormatKind::Glb);
    let m = meshes(&a);
    assert_eq!(m.len(), 1);
    let m = &m[0];
    assert_eq!((m.positions.len(), m.triangle_count(), m.uvs.len()), (nv, nt, nv));
    assert_unit_normals(m);
    // The node rotates +90 degrees about x, (x, y, z) -> (x, -z, y): the rotated accessor box.
    let r = &root["nodes"][0]["rotation"];
    let q = Quat::from_xyzw(
        r[0].as_f64().unwrap() as f32,
        r[1].as_f64().unwrap() as f32,
        r[2].as_f64().unwrap() as f32,
        r[3].as_f64().unwrap() as f32,
    );
    assert_close(q * Vec3::Y, Vec3::Z, 1e-6, "rotation");
    let (blo, bhi) = m.bounds().unwrap();
    assert_close(blo, Vec3::new(lo.x, -hi.z, lo.y), 1e-5, "min");
    assert_close(bhi, Vec3::new(hi.x, -lo.z, hi.y), 1e-5, "max");
    let mat = &m.material;
    assert_eq!(mat.name, "Material_MR");
    for t in [&mat.base_color_texture, &mat.metallic_roughness_texture, &mat.normal_texture] {
        assert_eq!(texture_size(t), Some((2048, 2048)));
    }
    assert_eq!((mat.metallic_factor, mat.roughness_factor), (1.0, 1.0), "glTF defaults");
}

#[test]
fn duck_glb_bakes_the_node_scale() {
    let root = glb_json(&read("assets/Duck/Duck.glb"));
    let (nv, nt, lo, hi) = gltf_stats(&root);
    assert_eq!((nv, nt), (2_399, 4_212));
    let a = load("assets/Duck/Duck.glb");
    let m = &meshes(&a)[0];
    assert_eq!((m.positions.len(), m.triangle_count()), (nv, nt));
    assert_unit_normals(m);
    // Root node: uniform scale 0.01; the mesh node has no transform of its own.
    let (blo, bhi) = m.bounds().unwrap();
    assert_close(blo, lo * 0.01, 1e-5, "min");
    assert_close(bhi, hi * 0.01, 1e-5, "max");
    assert_eq!(texture_size(&m.material.base_color_texture), Some((512, 512)));
    assert_eq!(m.material.metallic_factor, 0.0);
}

#[test]
fn avocado_gltf_with_external_files() {
    let root: Value = serde_json::from_slice(&read("assets/Avocado/Avocado.gltf")).unwrap();
    let (nv, nt, lo, hi) = gltf_stats(&root);
    assert_eq!((nv, nt), (406, 682));
    let a = load("assets/Avocado/Avocado.gltf");
    assert_eq!(a.format, FormatKind::Gltf);
    let m = &meshes(&a)[0];
    assert_eq!((m.positions.len(), m.triangle_count()), (nv, nt));
    // Node rotation: 180 degrees about y: (x, y, z) -> (-x, y, -z).
    let (blo, bhi) = m.bounds().unwrap();
    assert_close(blo, Vec3::new(-hi.x, lo.y, -hi.z), 1e-6, "min");
    assert_close(bhi, Vec3::new(-lo.x, hi.y, -lo.z), 1e-6, "max");
    let mat = &m.material;
    for t in [&mat.base_color_texture, &mat.metallic_roughness_texture, &mat.normal_texture] {
        assert_eq!(texture_size(t), Some((2048, 2048)));
    }
    // Without a resolver the external buffer is a clear error.
    let e = load_asset(&read("assets/Avocado/Avocado.gltf"), "Avocado.gltf", &no_external_files).unwrap_err();
    assert!(e.to_string().contains("Avocado.bin"), "{e}");
}

/// Triangles as sorted position triples (rotated to start at the smallest corner), for comparing
/// meshes whose vertex order differs.
fn canonical_triangles(m: &Mesh) -> Vec<[[i64; 3]; 3]> {
    let key = |p: Vec3| [(p.x * 1e5).round() as i64, (p.y * 1e5).round() as i64, (p.z * 1e5).round() as i64];
    let mut out: Vec<[[i64; 3]; 3]> = (0..m.triangle_count())
        .map(|t| {
            let [a, b, c] = m.triangle(t).map(key);
            let r = [[a, b, c], [b, c, a], [c, a, b]];
            *r.iter().min().unwrap()
        })
        .collect();
    out.sort();
    out
}

#[test]
fn cow_obj_matches_cow_glb() {
    let obj = load("assets/cow/cow.obj");
    assert_eq!(obj.format, FormatKind::Obj);
    let glb = load("assets/cow/cow.glb");
    let root = glb_json(&read("assets/cow/cow.glb"));
    let (nv, nt, lo, hi) = gltf_stats(&root);
    assert_eq!((nv, nt), (3_225, 5_856));
    let (mo, mg) = (&meshes(&obj)[0], &meshes(&glb)[0]);
    assert_eq!(meshes(&obj).len(), 1);
    // 2,930 `v`, 3,225 `vt`, 5,856 triangular `f`: one vertex per distinct (v, vt).
    assert_eq!((mo.positions.len(), mo.triangle_count()), (nv, nt));
    assert_eq!((mg.positions.len(), mg.triangle_count()), (nv, nt));
    let (blo, bhi) = mo.bounds().unwrap();
    assert_close(blo, lo, 1e-6, "obj min");
    assert_close(bhi, hi, 1e-6, "obj max");
    assert_eq!(canonical_triangles(mo), canonical_triangles(mg), "same triangles with the same winding");
    // obj2gltf flipped v as we do: the UV sets agree.
    // (obj2gltf computed 1 - v in f64, we in f32: compare within 1e-6 after sorting.)
    let sorted = |uvs: &[Vec2]| {
        let mut v = uvs.to_vec();
        v.sort_by(|a, b| a.x.total_cmp(&b.x).then(a.y.total_cmp(&b.y)));
        v
    };
    for (a, b) in sorted(&mo.uvs).iter().zip(&sorted(&mg.uvs)) {
        assert!((*a - *b).abs().max_element() < 1e-6, "uv {a} vs {b}");
    }
    assert!(mo.normals.is_empty(), "cow.obj has no vn");
    assert_eq!(mo.material.name, "material_1");
    assert_eq!(texture_size(&mo.material.base_color_texture), Some((1024, 1024)));
    assert_eq!(mo.material.base_color_texture, mg.material.base_color_texture, "same PNG decoded");
}

#[test]
fn lmo_ply_ascii_with_normals_and_colours() {
    let bytes = read("lmo/models/obj_000001.ply");
    let header = String::from_utf8_lossy(&bytes[..1024]).into_owned();
    let count = |element: &str| -> usize {
        let line = header.lines().find(|l| l.starts_with(&format!("element {element} "))).unwrap();
        line.rsplit(' ').next().unwrap().parse().unwrap()
    };
    assert_eq!((count("vertex"), count("face")), (5_841, 11_678));
    let a = load("lmo/models/obj_000001.ply");
    assert_eq!(a.format, FormatKind::Ply);
    let m = &meshes(&a)[0];
    assert_eq!((m.positions.len(), m.triangle_count()), (5_841, 11_678));
    assert_unit_normals(m);
    assert_eq!(m.colors.len(), m.positions.len());
    let c0 = [srgb_u8_to_linear(148), srgb_u8_to_linear(57), srgb_u8_to_linear(57)];
    assert_eq!(m.colors[0], c0);
    assert_close(m.positions[0], Vec3::new(-23.0565, 17.4191, -6.756), 1e-4, "first vertex (mm)");
    let info: Value = serde_json::from_slice(&read("lmo/models_info.json")).unwrap();
    let i = &info["1"];
    let f = |k: &str| i[k].as_f64().unwrap() as f32;
    let lo = Vec3::new(f("min_x"), f("min_y"), f("min_z"));
    let size = Vec3::new(f("size_x"), f("size_y"), f("size_z"));
    let (blo, bhi) = m.bounds().unwrap();
    assert_close(blo, lo, 1e-3, "min (mm)");
    assert_close(bhi - blo, size, 2e-3, "size (mm)");
}

#[test]
fn ycbv_xyz_points() {
    let a = load("ycbv/models/025_mug/points.xyz");
    assert_eq!(a.format, FormatKind::Xyz);
    let AssetGeometry::Points(p) = &a.geometry else { panic!("expected points") };
    assert_eq!(p.positions.len(), 2_621);
    assert_close(p.positions[0], Vec3::new(0.032991, 0.018703, -0.007708), 1e-7, "first point");
    // A mug in metres: every point within 15 cm of the model origin.
    assert!(p.positions.iter().all(|q| q.length() < 0.15));
    assert!(a.merged_mesh().is_none());
}

fn as_asset(a: &LoadedAsset, id: &str, kind: AssetKind) -> Asset {
    Asset {
        id: id.to_owned(),
        name: a.name.clone(),
        kind,
        label: Some(7),
        mesh: meshes(a)[0].clone(),
        camera_from_object: Similarity::new(
            Quat::from_rotation_z(0.3) * Quat::from_rotation_x(-0.2),
            Vec3::new(0.05, -0.1, 1.2),
            0.25,
        ),
    }
}

fn assert_same_mesh(a: &Mesh, b: &Mesh, what: &str) {
    assert_eq!(a.positions, b.positions, "{what}: positions");
    assert_eq!(a.indices, b.indices, "{what}: indices");
    assert_eq!(a.uvs, b.uvs, "{what}: uvs");
    if a.normals.is_empty() {
        assert_eq!(b.normals.len(), b.positions.len(), "{what}: exported normals are computed");
    } else {
        for (n, m) in a.normals.iter().zip(&b.normals) {
            assert!((*n - *m).length() < 1e-6, "{what}: normal {n} vs {m}");
        }
    }
    for (c, d) in a.colors.iter().zip(&b.colors) {
        assert!((Vec3::from(*c) - Vec3::from(*d)).length() < 1e-6, "{what}: colour");
    }
    assert_eq!(a.colors.len(), b.colors.len(), "{what}: colours");
    let (ma, mb) = (&a.material, &b.material);
    assert_eq!(ma.base_color_texture, mb.base_color_texture, "{what}: base colour texture");
    assert_eq!(ma.metallic_roughness_texture, mb.metallic_roughness_texture, "{what}: metallic-roughness texture");
    assert_eq!(ma.normal_texture, mb.normal_texture, "{what}: normal texture");
    assert_eq!(ma.base_color_factor, mb.base_color_factor, "{what}: base colour factor");
    assert_eq!((ma.metallic_factor, ma.roughness_factor), (mb.metallic_factor, mb.roughness_factor), "{what}: factors");
}

#[test]
fn export_import_round_trips() {
    let files = [
        "assets/DamagedHelmet/DamagedHelmet.glb",
        "assets/Duck/Duck.glb",
        "assets/Avocado/Avocado.gltf",
        "assets/cow/cow.obj",
        "lmo/models/obj_000001.ply",
    ];
    let mut assets = Vec::new();
    for (k, rel) in files.iter().enumerate() {
        let loaded = load(rel);
        let asset = as_asset(
            &loaded,
            &format!("object-{k}"),
            if k == 4 { AssetKind::Background } else { AssetKind::Foreground },
        );
        // One asset in its own frame: the mesh comes back bit for bit, textures pixel for pixel.
        let glb = export_asset_glb(&asset).unwrap();
        let back = load_asset(&glb, "x.glb", &no_external_files).unwrap();
        assert_same_mesh(&asset.mesh, &meshes(&back)[0], rel);
        assets.push(asset);
    }
    // The whole scene: nodes, ids, kinds, labels and poses come back; importing it as a plain glTF
    // bakes the poses and the OpenCV -> glTF flip (x, -y, -z).
    let scene = Scene {
        camera: Some(zeroscene_core::geom::camera::PinholeCamera::new(600.0, 600.0, 320.0, 240.0, 640, 480)),
        assets,
    };
    let glb = export_glb(&scene).unwrap();
    let back = import_scene_glb(&glb).unwrap();
    assert_eq!(back.camera, scene.camera);
    assert_eq!(back.assets.len(), scene.assets.len());
    for (a, b) in scene.assets.iter().zip(&back.assets) {
        assert_eq!((&a.id, &a.name, a.kind, a.label), (&b.id, &b.name, b.kind, b.label));
        assert_same_mesh(&a.mesh, &b.mesh, &a.name);
        let p = Vec3::new(0.01, 0.02, -0.03);
        assert_close(a.camera_from_object.transform_point(p), b.camera_from_object.transform_point(p), 1e-6, "pose");
    }
    let flat = load_asset(&glb, "scene.glb", &no_external_files).unwrap();
    let flat = meshes(&flat);
    assert_eq!(flat.len(), scene.assets.len(), "one material per asset");
    for (a, m) in scene.assets.iter().zip(flat) {
        for (p, q) in a.mesh.positions.iter().zip(&m.positions).step_by(97) {
            let c = a.camera_from_object.transform_point(*p);
            assert_close(Vec3::new(c.x, -c.y, -c.z), *q, 1e-5, "camera-frame position in glTF axes");
        }
    }
}

#[test]
fn clear_errors_on_bad_files() {
    let e = load_asset(b"\x89PNG\r\n\x1a\n....", "photo.glb", &no_external_files).unwrap_err();
    assert!(e.to_string().contains("not a recognised asset format"), "{e}");
    let mut truncated = read("assets/Duck/Duck.glb");
    truncated.truncate(5000);
    assert!(load_asset(&truncated, "Duck.glb", &no_external_files).is_err());
    let mut ply = read("lmo/models/obj_000001.ply");
    ply.truncate(ply.len() / 2);
    assert!(load_asset(&ply, "obj.ply", &no_external_files).is_err());
}

/// Deterministic xorshift for the mutation test.
struct XorShift(u64);

impl XorShift {
    fn next(&mut self) -> u64 {
        self.0 ^= self.0 << 13;
        self.0 ^= self.0 >> 7;
        self.0 ^= self.0 << 17;
        self.0
    }
    fn below(&mut self, n: usize) -> usize {
        (self.next() % n.max(1) as u64) as usize
    }
}

#[test]
fn mutated_files_are_errors_or_assets_never_panics() {
    const MUTATIONS_PER_FILE: usize = 200;
    // Small inputs only (textures of 2048^2 would make each iteration slow): the bin of Avocado
    // resolves, its images do not.
    let avocado_bin = read("assets/Avocado/Avocado.bin");
    let resolver = move |uri: &str| {
        if uri == "Avocado.bin" {
            Ok(avocado_bin.clone())
        } else {
            Err("not in this test".to_owned())
        }
    };
    let mut binary_ply = b"ply\nformat binary_little_endian 1.0\nelement vertex 3\nproperty float x\nproperty float y\nproperty float z\n\
element face 1\nproperty list uchar uint vertex_indices\nend_header\n".to_vec();
    for v in [0.0f32, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0, 0.0] {
        binary_ply.extend_from_slice(&v.to_le_bytes());
    }
    binary_ply.push(3);
    for i in 0..3u32 {
        binary_ply.extend_from_slice(&i.to_le_bytes());
    }
    // cow.obj without its `mtllib` line (the texture would make each iteration slow).
    let cow = String::from_utf8(read("assets/cow/cow.obj")).unwrap().replace("mtllib cow.mtl", "").into_bytes();
    let inputs: Vec<(&str, Vec<u8>)> = vec![
        ("Duck.glb", read("assets/Duck/Duck.glb")),
        ("Avocado.gltf", read("assets/Avocado/Avocado.gltf")),
        ("cow.obj", cow),
        ("bin.ply", binary_ply),
        ("points.xyz", {
            let xyz = read("ycbv/models/025_mug/points.xyz");
            let cut = xyz[..4000].iter().rposition(|&b| b == b'\n').unwrap() + 1;
            xyz[..cut].to_vec()
        }),
    ];
    let mut rng = XorShift(0x9E37_79B9_7F4A_7C15);
    let (mut ok, mut err) = (0, 0);
    for (name, bytes) in &inputs {
        // The unmutated input loads (Avocado fails only on its images).
        assert_eq!(load_asset(bytes, name, &resolver).is_ok(), *name != "Avocado.gltf", "{name}");
        for _ in 0..MUTATIONS_PER_FILE {
            let mut m = bytes.clone();
            match rng.below(3) {
                0 => m.truncate(rng.below(m.len())),
                1 => {
                    // Flip a few bytes, mostly near the start (headers, JSON).
                    for _ in 0..1 + rng.below(8) {
                        let at = if rng.below(2) == 0 { rng.below(m.len().min(2048)) } else { rng.below(m.len()) };
                        m[at] ^= 1 << rng.below(8);
                    }
                }
                _ => {
                    let at = rng.below(m.len());
                    let len = rng.below(64).min(m.len() - at);
                    m.drain(at..at + len);
                }
            }
            match load_asset(&m, name, &resolver) {
                Ok(asset) => {
                    ok += 1;
                    if let AssetGeometry::Meshes(ms) = &asset.geometry {
                        for mesh in ms {
                            mesh.validate().unwrap();
                        }
                    }
                }
                Err(e) => {
                    err += 1;
                    assert!(!e.to_string().is_empty());
                }
            }
        }
    }
    assert!(err > 0 && ok + err == inputs.len() * MUTATIONS_PER_FILE, "ok {ok}, err {err}");
}
