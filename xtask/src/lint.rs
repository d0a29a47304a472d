//! `cargo xtask lint`: formatting and clippy for the whole workspace, warnings as errors.
//!
//! Three steps, each run even when an earlier one fails (the summary names every failed step):
//! 1. `cargo fmt --all --check` (rustfmt.toml at the root), listing the files that differ (`-l`)
//!    rather than printing every diff;
//! 2. `cargo clippy --all-targets -- -D warnings` from the root, i.e. the workspace's
//!    default members (core, gpu, backend, tests, xtask);
//! 3. clippy for the frontend on wasm32 (it does not build natively): rustup's clippy when the
//!    rustup `wasm32-unknown-unknown` target is installed, otherwise Debian's clippy for
//!    `rustc-web` (package `rust-web-clippy`: `/usr/bin/cargo-clippy` and `clippy-driver` of the
//!    same rustc 1.96 as the Debian wasm build) with `-Zbuild-std`, in the same target directory
//!    as `cargo xtask web`.
//!
//! Flags: `--skip-fmt` leaves out step 1, `--skip-wasm` step 3.

use crate::util::{cargo, run_checked, workspace_root};
use crate::web::{self, CRATE, WASM_TARGET};
use anyhow::{bail, Context, Result};
use std::path::Path;

const DEBIAN_CLIPPY: &str = "/usr/bin/cargo-clippy";

/// Runs the lint steps; fails naming each step that failed.
///
/// # Errors
/// When a step fails, a flag is unknown or a tool is missing.
pub fn lint(args: &[String]) -> Result<()> {
    let mut skip_fmt = false;
    let mut skip_wasm = false;
    for a in args {
        match a.as_str() {
            "--skip-fmt" => skip_fmt = true,
            "--skip-wasm" => skip_wasm = true,
            other => bail!("lint: unknown argument {other:?}; expected --skip-fmt or --skip-wasm"),
        }
    }
    let mut failed = Vec::new();
    if skip_fmt {
        eprintln!("[xtask] lint: --skip-fmt: formatting not checked");
    } else if let Err(e) = run_checked(cargo().args(["fmt", "--all", "--check", "--", "-l"])) {
        eprintln!("[xtask] lint: {e}");
        failed.push(
            "fmt: the files listed above are not formatted as rustfmt.toml says: `cargo fmt --all --check` shows \
             the diff, `cargo fmt --all` applies it (commit the result)",
        );
    }
    if let Err(e) = run_checked(cargo().args(["clippy", "--all-targets", "--", "-D", "warnings"])) {
        eprintln!("[xtask] lint: {e}");
        failed.push("clippy (native workspace members) found warnings or errors, see above");
    }
    if skip_wasm {
        eprintln!("[xtask] lint: --skip-wasm: the frontend (wasm32) not checked");
    } else if let Err(e) = wasm_clippy() {
        eprintln!("[xtask] lint: {e:#}");
        failed.push("clippy (frontend, wasm32) found warnings or errors, see above");
    }
    if failed.is_empty() {
        eprintln!("[xtask] lint passed");
        return Ok(());
    }
    bail!("lint failed:\n  - {}", failed.join("\n  - "))
}

/// Clippy for the frontend on wasm32, warnings as errors.
fn wasm_clippy() -> Result<()> {
    let args = ["clippy", "-p", CRATE, "--target", WASM_TARGET, "--all-targets"];
    if web::rustup_has_wasm_target() {
        return run_checked(cargo().args(args).args(["--", "-D", "warnings"]));
    }
    if !Path::new(DEBIAN_CLIPPY).exists() {
        bail!(
            "{DEBIAN_CLIPPY} is missing: the frontend's wasm32 clippy needs Debian's rust-web-clippy \
             (scripts/setup.sh installs it) or the rustup wasm32-unknown-unknown target"
        );
    }
    let mut c = web::debian_cargo()?;
    c.args(args)
        .args(["-Zbuild-std=std,panic_abort", "--", "-D", "warnings"])
        .env("CARGO_TARGET_DIR", workspace_root().join(web::DEBIAN_TARGET_DIR));
    run_checked(&mut c).context("Debian rust-web-clippy on wasm32")
}
