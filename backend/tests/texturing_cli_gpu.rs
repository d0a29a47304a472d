//! `zeroscene texture --device gpu`: the whole CLI pipeline with zeroscene-gpu's back-projection
//! (lavapipe on a machine without a GPU) against `--device cpu`, the CPU reference, on the cow.

#![allow(clippy::unwrap_used, clippy::expect_used)] // tests: a failed unwrap is a failed test

mod common;

use std::path::Path;
use std::process::Command;

use zeroscene_core::formats::{load_asset, no_external_files};
use zeroscene_core::geom::mesh::Mesh;
use zeroscene_core::texturing::backproject::masked_psnr_rgb;

fn texture(mesh: &Path, out: &Path, device: &str) -> String {
    let data = common::temp_dir("tex-gpu-data");
    let o = Command::new(env!("CARGO_BIN_EXE_zeroscene"))
        .arg("texture")
        .arg(mesh)
        .args(["--prompt", "green marble", "-o"])
        .arg(out)
        .args([
            "--resolution",
            "160",
            "--texture-size",
            "256",
            "--super-resolution",
            "0",
            "--views",
            "6",
            "--device",
            device,
        ])
        .arg("--data-dir")
        .arg(&data)
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&o.stdout).into_owned();
    assert!(o.status.success(), "--device {device}: stdout {stdout}\nstderr {}", String::from_utf8_lossy(&o.stderr));
    println!("{stdout}");
    stdout
}

fn mesh_of(glb: &Path) -> Mesh {
    load_asset(&std::fs::read(glb).unwrap(), "t.glb", &no_external_files).unwrap().merged_mesh().unwrap()
}

#[test]
fn gpu_backprojection_in_the_cli_matches_the_cpu_reference() {
    let dir = common::temp_dir("texture-cli-gpu");
    let cow = common::eval_data().join("assets/cow/cow.obj");
    let (cpu, gpu) = (dir.join("cpu.glb"), dir.join("gpu.glb"));
    let cpu_out = texture(&cow, &cpu, "cpu");
    let gpu_out = texture(&cow, &gpu, "gpu");
    assert!(cpu_out.contains("back-projection core:cpu"), "{cpu_out}");
    assert!(gpu_out.contains("back-projection gpu:"), "{gpu_out}");
    let (a, b) = (mesh_of(&cpu), mesh_of(&gpu));
    let (ta, tb) = (a.material.base_color_texture.clone().unwrap(), b.material.base_color_texture.unwrap());
    let atlas = zeroscene_core::texturing::backproject::rasterize_uv_atlas(&a, ta.width, ta.height).unwrap();
    let psnr = masked_psnr_rgb(&ta, &tb, &atlas.covered).unwrap();
    println!("GPU vs CPU base colour over covered texels: {psnr:.1} dB");
    assert!(psnr > 30.0, "GPU vs CPU base colour: {psnr:.1} dB");
    let bad = Command::new(env!("CARGO_BIN_EXE_zeroscene"))
        .arg("texture")
        .arg(&cow)
        .args(["--prompt", "x", "-o"])
        .arg(dir.join("x.glb"))
        .args(["--device", "tpu"])
        .output()
        .unwrap();
    assert!(
        !bad.status.success()
            && String::from_utf8_lossy(&bad.stderr).contains(r#"--device "tpu": expected "auto", "cpu" or "gpu""#)
    );
}
