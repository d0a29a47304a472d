//! Builds the browser app: frontend (wasm32) -> wasm-bindgen -> optional wasm-opt -> target/web.
//!
//! Uses the rustup `wasm32-unknown-unknown` target when its std is installed; otherwise the
//! Debian `rustc-web` recipe of TOOLCHAIN.md section 1 (`-Zbuild-std` with `RUSTC_BOOTSTRAP=1`,
//! wasm-ld from lld-19), in its own target subdirectory since it is a different rustc.

use crate::{run_checked, workspace_root};
use anyhow::{bail, Context, Result};
use std::path::{Path, PathBuf};
use std::process::Command;

const WASM_TARGET: &str = "wasm32-unknown-unknown";
const CRATE: &str = "zeroscene-frontend";
const ARTIFACT: &str = "zeroscene_frontend";
const DEBIAN_WASM_LD: &str = "/usr/lib/llvm-19/bin/wasm-ld";

fn rustup_has_wasm_target() -> bool {
    Command::new("rustup")
        .args(["target", "list", "--installed"])
        .output()
        .map(|o| String::from_utf8_lossy(&o.stdout).lines().any(|l| l.trim() == WASM_TARGET))
        .unwrap_or(false)
}

fn wasm_bindgen_bin() -> PathBuf {
    let home = std::env::var("HOME").unwrap_or_default();
    let local = Path::new(&home).join(".cargo/bin/wasm-bindgen");
    if local.exists() {
        local
    } else {
        PathBuf::from("wasm-bindgen")
    }
}

/// Builds the app and returns the directory to serve (target/web).
pub fn build_web(release: bool) -> Result<PathBuf> {
    let root = workspace_root();
    let profile = if release { "wasm-release" } else { "dev" };
    let profile_dir = if release { "wasm-release" } else { "debug" };
    let target_dir;
    let mut build;
    if rustup_has_wasm_target() {
        target_dir = root.join("target");
        build = Command::new("cargo");
        build.args(["build", "-p", CRATE, "--target", WASM_TARGET, "--profile", profile]);
    } else {
        if !Path::new("/usr/bin/cargo").exists() || !Path::new(DEBIAN_WASM_LD).exists() {
            bail!("no wasm32 toolchain: run scripts/setup.sh (installs Debian rustc-web, rust-web-src, lld-19)");
        }
        target_dir = root.join("target/wasm");
        build = Command::new("/usr/bin/cargo");
        let path = format!("/usr/bin:{}", std::env::var("PATH").unwrap_or_default());
        build
            .env("PATH", path)
            .env("RUSTC", "/usr/bin/rustc")
            .env("RUSTC_BOOTSTRAP", "1")
            .env("CARGO_TARGET_WASM32_UNKNOWN_UNKNOWN_LINKER", DEBIAN_WASM_LD)
            .env_remove("RUSTUP_TOOLCHAIN")
            .env_remove("CARGO")
            .args(["build", "-p", CRATE, "--target", WASM_TARGET, "--profile", profile])
            .args(["-Zbuild-std=std,panic_abort"]);
    }
    build.env("CARGO_TARGET_DIR", &target_dir);
    run_checked(&mut build)?;

    let wasm = target_dir.join(WASM_TARGET).join(profile_dir).join(format!("{ARTIFACT}.wasm"));
    let out = root.join("target/web");
    let pkg = out.join("pkg");
    std::fs::create_dir_all(&pkg).with_context(|| format!("creating {}", pkg.display()))?;
    run_checked(
        Command::new(wasm_bindgen_bin())
            .args(["--target", "web", "--no-typescript", "--out-dir"])
            .arg(&pkg)
            .arg(&wasm),
    )?;
    let bg = pkg.join(format!("{ARTIFACT}_bg.wasm"));
    if release {
        // Size optimisation; skipped (with a note) if Debian's binaryen is too old for the module.
        let opt = Command::new("wasm-opt")
            .args(["-Oz", "--enable-bulk-memory", "--enable-nontrapping-float-to-int", "--enable-sign-ext", "--enable-mutable-globals", "-o"])
            .arg(&bg)
            .arg(&bg)
            .status();
        match opt {
            Ok(s) if s.success() => {}
            Ok(s) => eprintln!("[xtask] wasm-opt failed ({s}); serving the unoptimised module"),
            Err(e) => eprintln!("[xtask] wasm-opt not available ({e}); serving the unoptimised module"),
        }
    }
    copy_static(&root.join("frontend"), &out)?;
    Ok(out)
}

/// Copies index.html and everything in frontend/static into the output directory.
fn copy_static(frontend: &Path, out: &Path) -> Result<()> {
    let index = frontend.join("index.html");
    if !index.exists() {
        bail!("{} is missing", index.display());
    }
    std::fs::copy(&index, out.join("index.html")).context("copying index.html")?;
    let static_dir = frontend.join("static");
    if static_dir.is_dir() {
        for entry in std::fs::read_dir(&static_dir)? {
            let entry = entry?;
            if entry.file_type()?.is_file() {
                std::fs::copy(entry.path(), out.join(entry.file_name()))?;
            }
        }
    }
    Ok(())
}
