//! Helpers shared by the integration tests: locating eval data, starting the server ([`AppServer`]) and
//! reading from it ([`http_get`]), running node scripts.

pub mod module_graph;

use std::ffi::{OsStr, OsString};
use std::io::{Read, Write};
use std::net::{TcpListener, TcpStream};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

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
pub fn node_script<S: AsRef<OsStr>>(
    npm_dir: &str,
    packages: &[&str],
    script: &str,
    args: &[S],
) -> anyhow::Result<NodeOutput> {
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

/// The upload of the YCB-V frame `000001` as the browser flows make it: `--photo`, `--depth`,
/// `--depth-scale` (from `000001-gt.json`) and `--intrinsics` (its K as `fx,fy,cx,cy`).
///
/// # Errors
/// A missing or malformed `000001-gt.json`.
pub fn ycbv_upload_args() -> anyhow::Result<Vec<String>> {
    let eval = eval_data_dir().join("ycbv");
    let gt: serde_json::Value = serde_json::from_slice(&std::fs::read(eval.join("000001-gt.json"))?)?;
    let k = &gt["camera"]["K"];
    let depth_scale = gt["depth"]["meters_per_unit"]
        .as_f64()
        .ok_or_else(|| anyhow::anyhow!("000001-gt.json has no depth.meters_per_unit"))?;
    Ok(vec![
        format!("--photo={}", eval.join("000001-color.png").display()),
        format!("--depth={}", eval.join("000001-depth.png").display()),
        format!("--depth-scale={depth_scale}"),
        format!("--intrinsics={},{},{},{}", k[0][0], k[1][1], k[0][2], k[1][2]),
    ])
}

/// Runs the browser flow `tests/browser/<script> URL OUT_DIR ARGS...` ([`node_script`]; it needs
/// `playwright-core`) and returns whether it exited 0 and the JSON report of its last stdout line.
///
/// # Errors
/// Missing node modules, node that cannot start, or no JSON report (quoting stdout and stderr).
pub fn run_browser_flow(
    script: &str,
    url: &str,
    out_dir: &Path,
    args: &[String],
) -> anyhow::Result<(bool, serde_json::Value)> {
    let mut all: Vec<OsString> = vec![url.into(), out_dir.as_os_str().to_owned()];
    all.extend(args.iter().map(OsString::from));
    let out = node_script("tests/browser", &["playwright-core"], script, &all)?;
    let report = serde_json::from_str(out.stdout.lines().last().unwrap_or("")).map_err(|e| {
        anyhow::anyhow!("{script} printed no JSON report ({e})\n--- stdout\n{}\n--- stderr\n{}", out.stdout, out.stderr)
    })?;
    Ok((out.code == Some(0), report))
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

/// One HTTP/1.1 response: status line + headers, and the body (de-chunked).
#[derive(Debug, Clone)]
pub struct HttpResponse {
    pub head: String,
    pub body: Vec<u8>,
}

impl HttpResponse {
    /// Status 200.
    pub fn is_ok(&self) -> bool {
        self.head.starts_with("HTTP/1.1 200")
    }

    /// The body as JSON (`Null` when it is not JSON).
    pub fn json(&self) -> serde_json::Value {
        serde_json::from_slice(&self.body).unwrap_or(serde_json::Value::Null)
    }
}

/// `GET path` on `127.0.0.1:port` over plain HTTP/1.1 (30 s read timeout); `None` when the
/// server cannot be reached or the answer is not HTTP.
pub fn http_get(port: u16, path: &str) -> Option<HttpResponse> {
    let mut stream = TcpStream::connect(("127.0.0.1", port)).ok()?;
    stream.set_read_timeout(Some(Duration::from_secs(30))).ok()?;
    write!(stream, "GET {path} HTTP/1.1\r\nHost: 127.0.0.1\r\nConnection: close\r\n\r\n").ok()?;
    let mut response = Vec::new();
    stream.read_to_end(&mut response).ok()?;
    let split = response.windows(4).position(|w| w == b"\r\n\r\n")?;
    let head = String::from_utf8_lossy(&response[..split]).into_owned();
    let mut body = response[split + 4..].to_vec();
    if head.to_ascii_lowercase().contains("transfer-encoding: chunked") {
        body = dechunk(&body);
    }
    Some(HttpResponse { head, body })
}

fn dechunk(mut data: &[u8]) -> Vec<u8> {
    let mut out = Vec::new();
    while let Some(line_end) = data.windows(2).position(|w| w == b"\r\n") {
        let size = usize::from_str_radix(String::from_utf8_lossy(&data[..line_end]).trim(), 16).unwrap_or(0);
        if size == 0 {
            break;
        }
        let start = line_end + 2;
        out.extend_from_slice(&data[start..(start + size).min(data.len())]);
        data = &data[(start + size + 2).min(data.len())..];
    }
    out
}

/// A running `zeroscene serve` with the web app on a free port and a fresh data dir; the
/// process is killed on drop. The binary is `$ZEROSCENE_BIN` (default target/debug/zeroscene),
/// the app `$ZEROSCENE_WEB_DIR` (default target/web), as `cargo xtask test` sets them.
#[derive(Debug)]
pub struct AppServer {
    child: Child,
    /// `http://127.0.0.1:PORT/`.
    pub url: String,
    pub port: u16,
    _data_dir: TempDir,
}

impl AppServer {
    /// Starts the server and waits (up to 60 s) until `GET /` answers 200.
    ///
    /// # Errors
    /// A missing web build or binary (with the command that makes it), a failed start, or no
    /// answer in time.
    pub fn start(tag: &str) -> anyhow::Result<Self> {
        let root = workspace_root();
        let web_dir = std::env::var("ZEROSCENE_WEB_DIR").map_or_else(|_| root.join("target/web"), PathBuf::from);
        anyhow::ensure!(
            web_dir.join("pkg/zeroscene_frontend_bg.wasm").exists(),
            "the web build is missing: run `cargo xtask web`"
        );
        let bin = std::env::var("ZEROSCENE_BIN").map_or_else(|_| root.join("target/debug/zeroscene"), PathBuf::from);
        anyhow::ensure!(bin.exists(), "the server binary is missing at {}: `cargo build -p zeroscene`", bin.display());
        let port = TcpListener::bind("127.0.0.1:0").and_then(|l| l.local_addr())?.port();
        let data_dir = TempDir::new(tag)?;
        let child = Command::new(&bin)
            .args(["serve", "--port", &port.to_string(), "--static-dir"])
            .arg(&web_dir)
            .arg("--data-dir")
            .arg(data_dir.path())
            .stdout(Stdio::null())
            .stderr(Stdio::inherit())
            .spawn()
            .map_err(|e| anyhow::anyhow!("starting {}: {e}", bin.display()))?;
        let server = Self { child, url: format!("http://127.0.0.1:{port}/"), port, _data_dir: data_dir };
        let deadline = Instant::now() + Duration::from_secs(60);
        while !http_get(port, "/").is_some_and(|r| r.is_ok()) {
            anyhow::ensure!(Instant::now() < deadline, "the server did not answer within 60 s");
            std::thread::sleep(Duration::from_millis(200));
        }
        Ok(server)
    }
}

impl Drop for AppServer {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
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
    fn chunked_bodies_are_joined() {
        assert_eq!(dechunk(b"4\r\nWiki\r\n5\r\npedia\r\n0\r\n\r\n"), b"Wikipedia");
        assert!(http_get(1, "/").is_none());
    }

    #[test]
    fn eval_data_is_found() {
        assert!(eval_data_dir().join("README.md").is_file(), "set ZEROSCENE_EVAL_DATA ({})", eval_data_dir().display());
    }
}
