//! Helpers shared by the integration tests: locating eval data, starting the server, running node scripts.

use std::ffi::OsStr;
use std::path::{Path, PathBuf};
use std::process::Command;

/// The workspace root (the folder with the top-level `Cargo.toml`).
pub fn workspace_root() -> PathBuf {
    let manifest = Path::new(env!("CARGO_MANIFEST_DIR"));
    manifest.parent().map_or_else(|| manifest.to_owned(), Path::to_owned)
}

/// The eval data: `$ZEROSCENE_EVAL_DATA`, default `<workspace root>/../shared/eval-data`.
pub fn eval_data_dir() -> PathBuf {
    match std::env::var_os("ZEROSCENE_EVAL_DATA") {
        Some(dir) => PathBuf::from(dir),
        None => workspace_root().join("../shared/eval-data"),
    }
}

/// What a node script printed, and how it exited.
#[derive(Debug, Clone)]
pub struct NodeOutput {
    /// The exit code (`None` when killed by a signal).
    pub code: Option<i32>,
    pub stdout: String,
    pub stderr: String,
}

impl NodeOutput {
    /// Parses stdout as JSON (the scripts in `tests/js` print one JSON document).
    ///
    /// # Errors
    /// When stdout is not JSON; the error quotes stdout and stderr.
    pub fn json(&self) -> anyhow::Result<serde_json::Value> {
        serde_json::from_str(&self.stdout).map_err(|e| {
            anyhow::anyhow!("script output is not JSON ({e})\n--- stdout\n{}\n--- stderr\n{}", self.stdout, self.stderr)
        })
    }
}

/// Checks that `npm ci` has been run in `<workspace>/<npm_dir>` for the given packages.
///
/// # Errors
/// A message naming the missing package and the setup command (`cargo xtask setup`, which runs
/// `npm ci --prefix <npm_dir>`).
pub fn require_node_modules(npm_dir: &str, packages: &[&str]) -> anyhow::Result<PathBuf> {
    let dir = workspace_root().join(npm_dir);
    for package in packages {
        let path = dir.join("node_modules").join(package).join("package.json");
        if !path.is_file() {
            anyhow::bail!(
                "{} is missing: run the setup first (`cargo xtask setup`, or `npm ci --prefix {npm_dir}`)",
                path.display()
            );
        }
    }
    Ok(dir)
}

/// Runs `node <workspace>/<npm_dir>/<script> ARGS...` (after [`require_node_modules`] for
/// `packages`) and captures its output. The exit code is returned, not judged.
///
/// # Errors
/// Missing node modules (with the setup command), or `node` that cannot be started.
pub fn node_script<S: AsRef<OsStr>>(npm_dir: &str, packages: &[&str], script: &str, args: &[S]) -> anyhow::Result<NodeOutput> {
    let dir = require_node_modules(npm_dir, packages)?;
    let output = Command::new(std::env::var_os("NODE").unwrap_or_else(|| "node".into()))
        .arg(dir.join(script))
        .args(args)
        .current_dir(&dir)
        .output()
        .map_err(|e| anyhow::anyhow!("cannot run node (install Node.js 20+, or set NODE): {e}"))?;
    Ok(NodeOutput {
        code: output.status.code(),
        stdout: String::from_utf8_lossy(&output.stdout).into_owned(),
        stderr: String::from_utf8_lossy(&output.stderr).into_owned(),
    })
}

/// A fresh folder under the system temp dir, removed on drop.
#[derive(Debug)]
pub struct TempDir(PathBuf);

impl TempDir {
    /// Creates `<tmp>/zeroscene-<tag>-<pid>-<n>`.
    ///
    /// # Errors
    /// When the folder cannot be created.
    pub fn new(tag: &str) -> anyhow::Result<Self> {
        use std::sync::atomic::{AtomicUsize, Ordering};
        static COUNTER: AtomicUsize = AtomicUsize::new(0);
        let n = COUNTER.fetch_add(1, Ordering::Relaxed);
        let path = std::env::temp_dir().join(format!("zeroscene-{tag}-{}-{n}", std::process::id()));
        std::fs::create_dir_all(&path)?;
        Ok(Self(path))
    }

    pub fn path(&self) -> &Path {
        &self.0
    }
}

impl Drop for TempDir {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.0);
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used, clippy::expect_used)]
mod tests {
    use super::*;

    #[test]
    fn missing_node_modules_is_an_error_naming_the_setup() {
        let e = require_node_modules("tests/no-such-npm-dir", &["gltf-validator"]).unwrap_err().to_string();
        assert!(e.contains("cargo xtask setup") && e.contains("gltf-validator"), "{e}");
        let e = node_script("tests/no-such-npm-dir", &["three"], "x.mjs", &["a"]).unwrap_err().to_string();
        assert!(e.contains("npm ci --prefix tests/no-such-npm-dir"), "{e}");
    }

    #[test]
    fn eval_data_is_found() {
        assert!(eval_data_dir().join("README.md").is_file(), "set ZEROSCENE_EVAL_DATA ({})", eval_data_dir().display());
    }
}
