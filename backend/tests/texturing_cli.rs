//! `zeroscene texture` end to end: a textured OBJ (the cow, own UVs) and a PLY scan without UVs
//! (LM-O obj_000001 in millimetres, scaled to metres and unwrapped), each validated with the
//! Khronos glTF validator and read back.

#![allow(clippy::unwrap_used, clippy::expect_used)] // tests: a failed unwrap is a failed test

mod common;

use std::path::{Path, PathBuf};
use std::process::Command;

use zeroscene_core::formats::{load_asset, no_external_files, AssetGeometry};
use zeroscene_core::geom::mesh::Rgba8Image;

fn workspace() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("..")
}

fn texture(mesh: &Path, prompt: &str, out: &Path, extra: &[&str]) -> String {
    let data = common::temp_dir("tex-data");
    let o = Command::new(env!("CARGO_BIN_EXE_zeroscene"))
        .arg("texture")
        .arg(mesh)
        .args(["--prompt", prompt, "-o"])
        .arg(out)
        .args(["--resolution", "192", "--texture-size", "512", "--super-resolution", "288"])
        .args(extra)
        .arg("--data-dir")
        .arg(&data)
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&o.stdout).into_owned();
    assert!(o.status.success(), "stdout {stdout}\nstderr {}", String::from_utf8_lossy(&o.stderr));
    println!("{stdout}");
    stdout
}

fn validate(glb: &Path) {
    let o = Command::new("node")
        .arg(workspace().join("tests/js/validate.mjs"))
        .arg(glb)
        .output()
        .expect("node (tests/js) is needed");
    let report = String::from_utf8_lossy(&o.stdout);
    assert!(o.status.success(), "validator: {report} {}", String::from_utf8_lossy(&o.stderr));
    let v: serde_json::Value = serde_json::from_str(report.trim()).unwrap();
    assert_eq!(v["numErrors"], serde_json::json!(0), "{report}");
}

fn mean_rgb(img: &Rgba8Image) -> [f32; 3] {
    let n = img.pixels.len() as f32;
    [0, 1, 2].map(|k| img.pixels.iter().map(|p| f32::from(p[k])).sum::<f32>() / n)
}

#[test]
fn texture_cli_writes_valid_pbr_glbs_for_obj_and_uvless_ply() {
    let dir = common::temp_dir("texture-cli");
    // The cow has its own UVs.
    let cow = common::eval_data().join("assets/cow/cow.obj");
    let out = dir.join("cow.glb");
    let stdout = texture(&cow, "red plastic", &out, &[]);
    assert!(stdout.contains("own UVs") && stdout.contains("embedded:procedural-plastic"), "{stdout}");
    validate(&out);
    let asset = load_asset(&std::fs::read(&out).unwrap(), "cow.glb", &no_external_files).unwrap();
    let AssetGeometry::Meshes(meshes) = &asset.geometry else { panic!("no mesh") };
    let m = &meshes[0].material;
    let base = m.base_color_texture.as_ref().unwrap();
    assert_eq!((base.width, base.height), (512, 512));
    let c = mean_rgb(base);
    assert!(c[0] > 1.5 * c[1] && c[0] > 1.5 * c[2], "red plastic: {c:?}");
    let mr = m.metallic_roughness_texture.as_ref().unwrap();
    assert!(mr.pixels.iter().all(|p| p[2] == 0), "plastic is not metallic");
    assert!(m.normal_texture.is_some());

    // A scan without UVs, in millimetres; fewer views and no progression also work.
    let ply = common::eval_data().join("lmo/models/obj_000001.ply");
    let out = dir.join("ape.glb");
    let stdout = texture(&ply, "dark blue metal", &out, &["--scale", "0.001", "--views", "8"]);
    assert!(stdout.contains("unwrapped UVs") && stdout.contains("8 views"), "{stdout}");
    validate(&out);
    let asset = load_asset(&std::fs::read(&out).unwrap(), "ape.glb", &no_external_files).unwrap();
    let AssetGeometry::Meshes(meshes) = &asset.geometry else { panic!("no mesh") };
    let mesh = &meshes[0];
    let (lo, hi) = mesh.bounds().unwrap();
    assert!((hi - lo).max_element() < 0.2, "scaled to metres: {lo} {hi}");
    assert_eq!(mesh.uvs.len(), mesh.positions.len());
    let c = mean_rgb(mesh.material.base_color_texture.as_ref().unwrap());
    assert!(c[2] > c[0] && c[2] < 160.0, "dark blue: {c:?}");
    assert!(
        mesh.material.metallic_roughness_texture.as_ref().unwrap().pixels.iter().all(|p| p[2] == 255),
        "metal is metallic"
    );

    let out = dir.join("ape-indep.glb");
    texture(&ply, "white marble", &out, &["--scale", "0.001", "--no-progressive", "--views", "6"]);
    validate(&out);

    // Bad arguments are clear errors.
    let o = Command::new(env!("CARGO_BIN_EXE_zeroscene"))
        .arg("texture")
        .arg(&cow)
        .args(["--prompt", "x", "--views", "11", "-o"])
        .arg(dir.join("x.glb"))
        .output()
        .unwrap();
    assert!(!o.status.success());
    assert!(String::from_utf8_lossy(&o.stderr).contains("--views"), "{}", String::from_utf8_lossy(&o.stderr));
    std::fs::remove_dir_all(&dir).ok();
}
