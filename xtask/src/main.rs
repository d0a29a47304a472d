//! Build, run and test orchestrator: `cargo xtask <command>`.
//!
//! - `setup`            install what is missing (scripts/setup.sh)
//! - `web [--dev]`      build the browser app into target/web (wasm32 + wasm-bindgen)
//! - `run [ARGS..]`     build the app and the server (release) and serve http://127.0.0.1:8080
//! - `lint [--skip-fmt] [--skip-wasm]` rustfmt check, clippy on the native crates and on the
//!   frontend (wasm32), warnings as errors (see `lint.rs`)
//! - `test [--no-lint | --skip-fmt | --skip-wasm] [ARGS..]` run the lint (fail fast; `--no-lint`
//!   skips it, the other two are passed to it), build the app and the server binary, then run
//!   every test (ARGS go to `cargo test`)
//!
//! The README's two commands (`./dev.sh run`, `./dev.sh test`) call `scripts/setup.sh` first and
//! then `run` / `test` here; CI (`.ci/run`) runs `./dev.sh test`, so it gets the lint too.

mod lint;
mod util;
mod web;

use anyhow::{bail, Context, Result};
use std::process::Command;
use util::{cargo, run_checked, workspace_root};

fn main() -> Result<()> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let Some((cmd, rest)) = args.split_first() else {
        bail!("usage: cargo xtask <setup|web|run|lint|test> [ARGS..]");
    };
    match cmd.as_str() {
        "setup" => setup(rest),
        "web" => {
            let release = !rest.iter().any(|a| a == "--dev");
            let out = web::build_web(release)?;
            eprintln!("[xtask] web app built in {}", out.display());
            Ok(())
        }
        "run" => run(rest),
        "lint" => lint::lint(rest),
        "test" => test(rest),
        other => bail!("unknown xtask command {other:?}; expected setup, web, run, lint or test"),
    }
}

fn setup(rest: &[String]) -> Result<()> {
    run_checked(Command::new("bash").arg(workspace_root().join("scripts/setup.sh")).args(rest))
}

fn run(rest: &[String]) -> Result<()> {
    let web_dir = web::build_web(true)?;
    run_checked(cargo().args(["build", "--release", "-p", "zeroscene"]))?;
    let bin = workspace_root().join("target/release/zeroscene");
    let mut serve = Command::new(bin);
    serve.arg("serve").arg("--static-dir").arg(&web_dir);
    if !rest.iter().any(|a| a == "--port") {
        serve.args(["--port", "8080"]);
    }
    serve.args(rest);
    run_checked(&mut serve)
}

fn test(rest: &[String]) -> Result<()> {
    // The lint flags are ours when they come before a `--` (what follows goes to the test binaries).
    const LINT_FLAGS: [&str; 3] = ["--no-lint", "--skip-fmt", "--skip-wasm"];
    let ours = rest.iter().position(|a| a == "--").unwrap_or(rest.len());
    let (flags, rest): (Vec<_>, Vec<_>) =
        rest.iter().enumerate().partition(|(i, a)| *i < ours && LINT_FLAGS.contains(&a.as_str()));
    let flags: Vec<String> = flags.into_iter().map(|(_, a)| a.clone()).collect();
    let rest: Vec<&String> = rest.into_iter().map(|(_, a)| a).collect();
    if !flags.iter().any(|a| a == "--no-lint") {
        lint::lint(&flags).context("the lint failed, so no test ran (`cargo xtask test --no-lint` skips the lint)")?;
    } else {
        eprintln!("[xtask] --no-lint: the lint is skipped");
    }
    let web_dir = web::build_web(true)?;
    // The end-to-end tests start the real server binary: build it first.
    run_checked(cargo().args(["build", "-p", "zeroscene"]))?;
    let root = workspace_root();
    let mut t = cargo();
    // Every test binary runs even after one fails, so one CI run reports every failure.
    t.args(["test", "--no-fail-fast"])
        .env("ZEROSCENE_BIN", root.join("target/debug/zeroscene"))
        .env("ZEROSCENE_WEB_DIR", &web_dir)
        .args(&rest);
    let all = run_checked(&mut t);
    if !rest.is_empty() {
        return all;
    }
    // The API suites again, on the other implementation of the store: PostgreSQL + S3
    // (servers started by the tests themselves, tests/common/shared.rs).
    let mut shared = cargo();
    shared
        .args([
            "test",
            "--no-fail-fast",
            "-p",
            "zeroscene",
            "--test",
            "api",
            "--test",
            "api_edits",
            "--test",
            "api_settle",
        ])
        // The restart tests start the binary on SQLite themselves (cluster.rs kills nodes of shared jobs).
        .args(["--", "--skip", "survive_a_killed_server", "--skip", "survives_a_killed_server"])
        .env("ZEROSCENE_TEST_SHARED", "1")
        .env("ZEROSCENE_BIN", root.join("target/debug/zeroscene"));
    let shared = run_checked(&mut shared).context("the API suites on PostgreSQL + S3");
    all.and(shared)
}
