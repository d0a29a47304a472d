//! Helpers shared by the backend's integration tests.
#![allow(dead_code, clippy::unwrap_used, clippy::expect_used)]

use std::io::Cursor;
use std::path::PathBuf;
use std::time::{Duration, Instant};

use serde_json::Value;

pub mod shared;

/// A fresh temporary folder (removed by the caller when wanted).
pub fn temp_dir(tag: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("zs-test-{tag}-{:016x}", rand::random::<u64>()));
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

/// `<workspace>/.data` (where scripts/install_models.sh puts ISNet and ONNX Runtime).
pub fn installed_data_dir() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../.data")
}

/// The eval data folder (env ZEROSCENE_EVAL_DATA, default `<workspace>/../shared/eval-data`).
pub fn eval_data() -> PathBuf {
    std::env::var_os("ZEROSCENE_EVAL_DATA")
        .map(PathBuf::from)
        .unwrap_or_else(|| PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../shared/eval-data"))
}

/// A PNG of a red square on a blue background.
pub fn scene_png(w: u32, h: u32) -> Vec<u8> {
    let img = image::RgbImage::from_fn(w, h, |x, y| {
        if x > w / 3 && x < 2 * w / 3 && y > h / 3 && y < 2 * h / 3 {
            image::Rgb([200, 40, 30])
        } else {
            image::Rgb([40, 90, 170])
        }
    });
    let mut out = Vec::new();
    image::DynamicImage::ImageRgb8(img).write_to(&mut Cursor::new(&mut out), image::ImageFormat::Png).unwrap();
    out
}

/// A 16-bit depth PNG (millimetres), constant `mm`.
pub fn depth_png(w: u32, h: u32, mm: u16) -> Vec<u8> {
    let img = image::ImageBuffer::<image::Luma<u16>, _>::from_pixel(w, h, image::Luma([mm]));
    let mut out = Vec::new();
    image::DynamicImage::ImageLuma16(img).write_to(&mut Cursor::new(&mut out), image::ImageFormat::Png).unwrap();
    out
}

pub fn crc32(data: &[u8]) -> u32 {
    let mut crc = 0xffff_ffffu32;
    for &b in data {
        crc ^= u32::from(b);
        for _ in 0..8 {
            crc = if crc & 1 != 0 { 0xedb8_8320 ^ (crc >> 1) } else { crc >> 1 };
        }
    }
    !crc
}

/// A valid PNG header declaring `w` x `h` RGB pixels, with a tiny IDAT (a decompression bomb shape).
pub fn bomb_png(w: u32, h: u32) -> Vec<u8> {
    fn chunk(out: &mut Vec<u8>, kind: &[u8; 4], data: &[u8]) {
        out.extend_from_slice(&(data.len() as u32).to_be_bytes());
        let mut c = kind.to_vec();
        c.extend_from_slice(data);
        out.extend_from_slice(&c);
        out.extend_from_slice(&crc32(&c).to_be_bytes());
    }
    let mut out = b"\x89PNG\r\n\x1a\n".to_vec();
    let mut ihdr = w.to_be_bytes().to_vec();
    ihdr.extend_from_slice(&h.to_be_bytes());
    ihdr.extend_from_slice(&[8, 2, 0, 0, 0]);
    chunk(&mut out, b"IHDR", &ihdr);
    chunk(&mut out, b"IDAT", &[0x78, 0x9c, 0x03, 0x00, 0x00, 0x00, 0x00, 0x01]);
    chunk(&mut out, b"IEND", &[]);
    out
}

/// One parsed Server-Sent Event.
#[derive(Debug, Clone)]
pub struct SseEvent {
    pub id: Option<i64>,
    pub event: String,
    pub data: serde_json::Value,
}

/// Parses a whole `text/event-stream` body (comments and keep-alives skipped).
pub fn parse_sse(body: &str) -> Vec<SseEvent> {
    let mut out = Vec::new();
    for block in body.split("\n\n") {
        let (mut id, mut event, mut data) = (None, String::from("message"), String::new());
        for line in block.lines() {
            if let Some(v) = line.strip_prefix("id:") {
                id = v.trim().parse().ok();
            } else if let Some(v) = line.strip_prefix("event:") {
                event = v.trim().to_owned();
            } else if let Some(v) = line.strip_prefix("data:") {
                data.push_str(v.trim_start());
            }
        }
        if !data.is_empty() {
            out.push(SseEvent { id, event, data: serde_json::from_str(&data).unwrap() });
        }
    }
    out
}

/// A reqwest client (installs the rustls provider first).
pub fn client() -> reqwest::Client {
    zeroscene::models::http::install_crypto_provider();
    reqwest::Client::new()
}

/// Starts the real `zeroscene serve` binary on a free port with `data_dir` and `models_toml`
/// (plus `extra_args`, e.g. a short layout schedule), no bearer token; returns the child and the
/// base URL. Wait for it with [`wait_up`].
pub fn spawn_binary(
    data_dir: &std::path::Path,
    models_toml: &std::path::Path,
    extra_args: &[&str],
) -> (std::process::Child, String) {
    let port = std::net::TcpListener::bind("127.0.0.1:0").unwrap().local_addr().unwrap().port();
    let child = std::process::Command::new(env!("CARGO_BIN_EXE_zeroscene"))
        .arg("serve")
        .args(extra_args)
        .args(["--port", &port.to_string(), "--data-dir"])
        .arg(data_dir)
        .arg("--models")
        .arg(models_toml)
        .env_remove("ZEROSCENE_TOKEN")
        .stdout(std::process::Stdio::null())
        .spawn()
        .unwrap();
    (child, format!("http://127.0.0.1:{port}"))
}

/// Waits (up to 30 s) until `GET {base}/api/health` answers.
pub async fn wait_up(client: &reqwest::Client, base: &str) {
    let start = std::time::Instant::now();
    while client.get(format!("{base}/api/health")).send().await.is_err() {
        assert!(start.elapsed() < std::time::Duration::from_secs(30), "server did not start");
        tokio::time::sleep(std::time::Duration::from_millis(100)).await;
    }
}

/// `zeroscene serve` settings for in-process API tests: a free port on 127.0.0.1, `data_dir`, the
/// embedded models, no web app, no token, one worker, uploads up to `max_upload_mib`, and a short
/// layout schedule (1 epoch x 50 iterations: the paper's takes long in the dev profile).
pub fn serve_args(data_dir: PathBuf, max_upload_mib: usize) -> zeroscene::cli::serve::ServeArgs {
    zeroscene::cli::serve::ServeArgs {
        port: 0,
        host: "127.0.0.1".to_owned(),
        data_dir: Some(data_dir),
        models: None,
        static_dir: Some(PathBuf::from("/nonexistent-static-dir")),
        token: None,
        workers: 1,
        max_queued: 64,
        max_upload_mib,
        layout_epochs: Some(1),
        layout_iterations: Some(50),
        device: "auto".to_owned(),
        shared: shared_test_args(),
    }
}

/// The shared-jobs settings of the in-process API tests: off, unless `ZEROSCENE_TEST_SHARED=1`:
/// then the test process starts a real PostgreSQL and an S3-compatible server ([`shared`]) and
/// every server gets a database and an object prefix of its own, so the same suite runs against
/// PostgreSQL + S3 (`cargo xtask test` runs the API suite both ways).
pub fn shared_test_args() -> zeroscene::cli::serve::SharedArgs {
    if std::env::var("ZEROSCENE_TEST_SHARED").map_or(true, |v| v != "1") {
        return Default::default();
    }
    let servers = shared::servers();
    let name = format!("zs_test_{:016x}", rand::random::<u64>());
    zeroscene::cli::serve::SharedArgs {
        database: Some(servers.postgres.create_database(&name)),
        store: Some(format!("s3://{}/{name}", shared::S3_BUCKET)),
        s3_endpoint: Some(servers.s3.endpoint.clone()),
        presign_seconds: 0,
        lease_seconds: 10,
    }
}

/// One part of a multipart body: a file when `file_name` is given, else a text field.
pub struct RawPart<'a> {
    pub name: &'a str,
    pub file_name: Option<&'a str>,
    pub bytes: &'a [u8],
}

/// `METHOD url` (`http://host:port/path`) with a multipart body, over a plain TCP socket, for
/// bodies the server refuses before reading them whole (413): the body is written until the
/// server stops reading (a write error ends the writing, not the request), then the answer it
/// sent is read, as browsers and curl do. reqwest instead fails such a request with the broken
/// pipe of its body write, depending on timing. Returns the status and the JSON body.
pub fn send_multipart_raw(method: &str, url: &str, parts: &[RawPart<'_>]) -> (u16, serde_json::Value) {
    use std::io::{Read, Write};
    let rest = url.strip_prefix("http://").expect("an http:// URL");
    let (host, path) = rest.split_at(rest.find('/').unwrap_or(rest.len()));
    let boundary = "zeroscene-test-boundary";
    let mut body = Vec::new();
    for p in parts {
        let file = p
            .file_name
            .map(|f| format!("; filename=\"{f}\"\r\ncontent-type: application/octet-stream"))
            .unwrap_or_default();
        body.extend_from_slice(
            format!("--{boundary}\r\ncontent-disposition: form-data; name=\"{}\"{file}\r\n\r\n", p.name).as_bytes(),
        );
        body.extend_from_slice(p.bytes);
        body.extend_from_slice(b"\r\n");
    }
    body.extend_from_slice(format!("--{boundary}--\r\n").as_bytes());
    let head = format!(
        "{method} {path} HTTP/1.1\r\nhost: {host}\r\ncontent-type: multipart/form-data; boundary={boundary}\r\ncontent-length: {}\r\nconnection: close\r\n\r\n",
        body.len()
    );
    let mut stream = std::net::TcpStream::connect(host).unwrap();
    stream.set_read_timeout(Some(std::time::Duration::from_secs(30))).unwrap();
    stream.write_all(head.as_bytes()).unwrap();
    for chunk in body.chunks(64 * 1024) {
        if stream.write_all(chunk).is_err() {
            break;
        }
    }
    let mut answer = Vec::new();
    let mut buf = [0u8; 8192];
    // Read what arrived; a reset after the answer ends the reading.
    while let Ok(n) = stream.read(&mut buf) {
        if n == 0 {
            break;
        }
        answer.extend_from_slice(&buf[..n]);
    }
    let text = String::from_utf8_lossy(&answer).into_owned();
    let status = text
        .split_whitespace()
        .nth(1)
        .and_then(|c| c.parse().ok())
        .unwrap_or_else(|| panic!("no HTTP answer: {text:?}"));
    let json = text.split_once("\r\n\r\n").map_or("", |(_, b)| b);
    (status, serde_json::from_str(json).unwrap_or_else(|e| panic!("answer body is not JSON ({e}): {text:?}")))
}

/// `img` as PNG bytes.
pub fn png_of(img: &image::DynamicImage) -> Vec<u8> {
    let mut out = Vec::new();
    img.write_to(&mut Cursor::new(&mut out), image::ImageFormat::Png).unwrap();
    out
}

/// Blue background with a red and a green rectangle side by side (touching).
pub fn two_objects_png(w: u32, h: u32) -> Vec<u8> {
    let img = image::RgbImage::from_fn(w, h, |x, y| {
        let inside_y = y >= h / 3 && y < 2 * h / 3;
        if inside_y && x >= w / 4 && x < w / 2 {
            image::Rgb([210, 40, 30])
        } else if inside_y && x >= w / 2 && x < 3 * w / 4 {
            image::Rgb([40, 200, 60])
        } else {
            image::Rgb([40, 90, 170])
        }
    });
    png_of(&image::DynamicImage::ImageRgb8(img))
}

/// The depth of [`two_objects_png`] (millimetres): objects 0.3 m in front of a background at 1.5 m.
pub fn two_objects_depth(w: u32, h: u32) -> Vec<u8> {
    let img = image::ImageBuffer::<image::Luma<u16>, _>::from_fn(w, h, |x, y| {
        let fg = y >= h / 3 && y < 2 * h / 3 && x >= w / 4 && x < 3 * w / 4;
        image::Luma([if fg { 1200 } else { 1500 }])
    });
    png_of(&image::DynamicImage::ImageLuma16(img))
}

/// `GET url` as JSON.
pub async fn get_json(client: &reqwest::Client, url: String) -> Value {
    client.get(url).send().await.unwrap().json().await.unwrap()
}

/// Polls `url` (a scene or an edit) until its `status` is one of `want`; fails after `timeout`.
pub async fn wait_for_status(client: &reqwest::Client, url: String, want: &[&str], timeout: Duration) -> Value {
    let start = Instant::now();
    loop {
        let v = get_json(client, url.clone()).await;
        if want.contains(&v["status"].as_str().unwrap_or("")) {
            return v;
        }
        assert!(start.elapsed() < timeout, "timed out waiting for {want:?}: {v}");
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
}

/// Uploads the 96 x 64 [`two_objects_png`] photo with its depth and intrinsics and waits (up to
/// `timeout`) until the scene is done; returns its id and its final status JSON.
pub async fn create_two_object_scene(client: &reqwest::Client, base: &str, timeout: Duration) -> (String, Value) {
    use reqwest::multipart::{Form, Part};
    let (w, h) = (96, 64);
    let form = Form::new()
        .part("photo", Part::bytes(two_objects_png(w, h)).file_name("p.png"))
        .part("depth", Part::bytes(two_objects_depth(w, h)).file_name("d.png"))
        .text("depth_scale", "0.001")
        .text("intrinsics", "90,90,48,32");
    let r = client.post(format!("{base}/api/scenes")).multipart(form).send().await.unwrap();
    assert_eq!(r.status(), 201);
    let id = r.json::<Value>().await.unwrap()["id"].as_str().unwrap().to_owned();
    let v = wait_for_status(client, format!("{base}/api/scenes/{id}"), &["done", "failed"], timeout).await;
    assert_eq!(v["status"], "done", "{}", v["error"]);
    (id, v)
}

/// Asserts an error answer: `status`, JSON `code`, a non-empty `error` message (returned).
pub async fn expect_error(resp: reqwest::Response, status: u16, code: &str) -> String {
    assert_eq!(resp.status().as_u16(), status, "expected {code}");
    let v: Value = resp.json().await.unwrap();
    assert_eq!(v["code"], code, "{v}");
    let message = v["error"].as_str().unwrap_or_default().to_owned();
    assert!(!message.is_empty(), "{v}");
    message
}
