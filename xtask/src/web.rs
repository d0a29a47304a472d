//! Builds the browser app: frontend (wasm32) -> wasm-bindgen -> optional wasm-opt -> target/web.
//!
//! Uses the rustup `wasm32-unknown-unknown` target when its std is installed; otherwise the
//! Debian `rustc-web` recipe (`-Zbuild-std` with `RUSTC_BOOTSTRAP=1`,
//! wasm-ld from lld-19), in its own target subdirectory since it is a different rustc.

use crate::util::{run_checked, workspace_root};
use anyhow::{bail, Context, Result};
use std::path::{Path, PathBuf};
use std::process::Command;

pub const WASM_TARGET: &str = "wasm32-unknown-unknown";
pub const CRATE: &str = "zeroscene-frontend";
const ARTIFACT: &str = "zeroscene_frontend";
const DEBIAN_WASM_LD: &str = "/usr/lib/llvm-19/bin/wasm-ld";

pub fn rustup_has_wasm_target() -> bool {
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

/// Target directory of the Debian `rustc-web` builds (a different rustc than rustup's).
pub const DEBIAN_TARGET_DIR: &str = "target/wasm";

/// Debian's `/usr/bin/cargo` (rustc-web) set up for the `-Zbuild-std` recipe: its own rustc
/// first on PATH (so its `cargo-clippy` and `clippy-driver` too), `RUSTC_BOOTSTRAP=1`, wasm-ld
/// from lld-19. The caller adds the subcommand and `-Zbuild-std=std,panic_abort`.
///
/// # Errors
/// When Debian's cargo or wasm-ld is not installed.
pub fn debian_cargo() -> Result<Command> {
    if !Path::new("/usr/bin/cargo").exists() || !Path::new(DEBIAN_WASM_LD).exists() {
        bail!("no wasm32 toolchain: run scripts/setup.sh (installs Debian rustc-web, rust-web-src, lld-19)");
    }
    let mut cargo = Command::new("/usr/bin/cargo");
    let path = format!("/usr/bin:{}", std::env::var("PATH").unwrap_or_default());
    cargo
        .env("PATH", path)
        .env("RUSTC", "/usr/bin/rustc")
        .env("RUSTC_BOOTSTRAP", "1")
        .env("CARGO_TARGET_WASM32_UNKNOWN_UNKNOWN_LINKER", DEBIAN_WASM_LD)
        .env_remove("RUSTUP_TOOLCHAIN")
        .env_remove("CARGO");
    Ok(cargo)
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
        target_dir = root.join(DEBIAN_TARGET_DIR);
        build = debian_cargo()?;
        build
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
        Command::new(wasm_bindgen_bin()).args(["--target", "web", "--no-typescript", "--out-dir"]).arg(&pkg).arg(&wasm),
    )?;
    let bg = pkg.join(format!("{ARTIFACT}_bg.wasm"));
    if release {
        // The `name` section (function names for stack traces) is about two thirds of the module.
        let bytes = std::fs::read(&bg).with_context(|| format!("reading {}", bg.display()))?;
        let stripped = strip_name_section(&bytes)?;
        std::fs::write(&bg, &stripped).with_context(|| format!("writing {}", bg.display()))?;
        eprintln!("[xtask] stripped the name section: {} -> {} bytes", bytes.len(), stripped.len());
        optimise_with_wasm_opt(&bg);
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

/// Oldest binaryen whose `wasm-opt` output of a wasm-bindgen 0.2.130 module is trusted here.
/// Verified: binaryen 108 (Debian 12) writes modules that no longer instantiate
/// ("WebAssembly.Table.set(): Argument 1 is invalid for table", or with `--all-features`
/// "unknown type form"), so older versions are skipped.
const MIN_WASM_OPT_VERSION: u32 = 118;

/// Runs `wasm-opt -Oz` in place when a new enough binaryen is installed and
/// `ZEROSCENE_WASM_OPT` is not `0`; otherwise says why it is skipped.
fn optimise_with_wasm_opt(wasm: &Path) {
    if std::env::var("ZEROSCENE_WASM_OPT").is_ok_and(|v| v == "0") {
        eprintln!("[xtask] ZEROSCENE_WASM_OPT=0: wasm-opt skipped");
        return;
    }
    let version = Command::new("wasm-opt")
        .arg("--version")
        .output()
        .ok()
        .and_then(|o| parse_wasm_opt_version(&String::from_utf8_lossy(&o.stdout)));
    let Some(version) = version else {
        eprintln!("[xtask] wasm-opt not found: serving the module without binaryen optimisation");
        return;
    };
    if version < MIN_WASM_OPT_VERSION {
        eprintln!(
            "[xtask] wasm-opt {version} is older than {MIN_WASM_OPT_VERSION} and breaks wasm-bindgen output: skipped"
        );
        return;
    }
    let tmp = wasm.with_extension("opt.wasm");
    let status = Command::new("wasm-opt")
        .args(["-Oz", "--enable-reference-types", "--enable-bulk-memory", "--enable-nontrapping-float-to-int"])
        .args(["--enable-sign-ext", "--enable-mutable-globals", "--enable-multivalue", "-o"])
        .arg(&tmp)
        .arg(wasm)
        .status();
    match status {
        Ok(s) if s.success() => {
            if let Err(e) = std::fs::rename(&tmp, wasm) {
                eprintln!("[xtask] keeping the unoptimised module ({e})");
            }
        }
        Ok(s) => eprintln!("[xtask] wasm-opt failed ({s}); serving the unoptimised module"),
        Err(e) => eprintln!("[xtask] wasm-opt did not run ({e}); serving the unoptimised module"),
    }
}

/// `wasm-opt version 108` / `wasm-opt version 118 (version_118)` -> 108 / 118.
fn parse_wasm_opt_version(text: &str) -> Option<u32> {
    text.split_whitespace().skip_while(|w| *w != "version").nth(1)?.parse().ok()
}

fn read_leb_u32(bytes: &[u8], pos: &mut usize) -> Result<u32> {
    let mut value: u32 = 0;
    for shift in (0..35).step_by(7) {
        let Some(&b) = bytes.get(*pos) else { bail!("truncated wasm module") };
        *pos += 1;
        value |= u32::from(b & 0x7f) << shift;
        if b & 0x80 == 0 {
            return Ok(value);
        }
    }
    bail!("bad LEB128 in wasm module")
}

/// Drops the custom section called `name` from a wasm module; every other section (including
/// wasm-bindgen's and `target_features`) is copied byte for byte.
///
/// # Errors
/// When the bytes are not a well-formed sequence of wasm sections.
pub fn strip_name_section(bytes: &[u8]) -> Result<Vec<u8>> {
    if bytes.len() < 8 || &bytes[..4] != b"\0asm" {
        bail!("not a wasm module");
    }
    let mut out = bytes[..8].to_vec();
    let mut pos = 8;
    while pos < bytes.len() {
        let start = pos;
        let id = bytes[pos];
        pos += 1;
        let size = read_leb_u32(bytes, &mut pos)? as usize;
        let end = pos.checked_add(size).filter(|&e| e <= bytes.len()).context("wasm section runs past the end")?;
        let is_name = id == 0 && {
            let mut p = pos;
            let len = read_leb_u32(bytes, &mut p)? as usize;
            bytes.get(p..p + len) == Some(b"name".as_slice())
        };
        if !is_name {
            out.extend_from_slice(&bytes[start..end]);
        }
        pos = end;
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn custom(name: &str, payload: &[u8]) -> Vec<u8> {
        let mut body = vec![name.len() as u8];
        body.extend_from_slice(name.as_bytes());
        body.extend_from_slice(payload);
        let mut s = vec![0, body.len() as u8];
        s.extend(body);
        s
    }

    #[test]
    fn strips_only_the_name_section() {
        let mut module = b"\0asm\x01\0\0\0".to_vec();
        let ty = [1u8, 4, 1, 0x60, 0, 0]; // type section: one () -> () function type
        module.extend_from_slice(&ty);
        module.extend(custom("name", &[1, 2, 3, 4, 5]));
        module.extend(custom("target_features", &[0]));
        let out = strip_name_section(&module).unwrap();
        let mut expected = b"\0asm\x01\0\0\0".to_vec();
        expected.extend_from_slice(&ty);
        expected.extend(custom("target_features", &[0]));
        assert_eq!(out, expected);
        assert!(strip_name_section(b"nope").is_err());
        let mut truncated = module.clone();
        truncated.truncate(12);
        assert!(strip_name_section(&truncated).is_err());
    }

    #[test]
    fn parses_binaryen_versions() {
        assert_eq!(parse_wasm_opt_version("wasm-opt version 108\n"), Some(108));
        assert_eq!(parse_wasm_opt_version("wasm-opt version 118 (version_118)"), Some(118));
        assert_eq!(parse_wasm_opt_version("garbage"), None);
    }
}
