//! HTTP adapters against local fake servers (axum on 127.0.0.1:0) that speak the documented
//! protocols, including slow, failing (503 then success) and malformed answers.

#![allow(clippy::unwrap_used, clippy::expect_used)] // tests: a failed unwrap is a failed test

use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::Arc;
use std::time::Duration;

use axum::extract::{Multipart, Path, State};
use axum::http::StatusCode;
use axum::response::{IntoResponse, Response};
use axum::routing::{get, post};
use axum::{Json, Router};
use base64::Engine;
use serde_json::{json, Value};
use zeroscene::models::config::{HttpPolicy, Hunyuan3dConfig, Hunyuan3dMode, OpenAiConfig};
use zeroscene::models::http::{Hunyuan3d, OpenAiImageEdit};
use zeroscene::models::{ImageTo3d, Inpainter, ModelError};

const B64: base64::engine::GeneralPurpose = base64::engine::general_purpose::STANDARD;

/// A fake GLB: the 12-byte header of an empty glTF binary plus padding.
fn fake_glb() -> Vec<u8> {
    let mut v = b"glTF".to_vec();
    v.extend_from_slice(&2u32.to_le_bytes());
    v.extend_from_slice(&16u32.to_le_bytes());
    v.extend_from_slice(&[0; 4]);
    v
}

/// Starts `router` on a private runtime; returns the runtime (keep it alive) and the base URL.
fn serve(router: Router) -> (tokio::runtime::Runtime, String) {
    let rt = tokio::runtime::Builder::new_multi_thread().worker_threads(1).enable_all().build().unwrap();
    let listener = rt.block_on(tokio::net::TcpListener::bind("127.0.0.1:0")).unwrap();
    let base = format!("http://{}", listener.local_addr().unwrap());
    rt.spawn(async move { axum::serve(listener, router).await });
    (rt, base)
}

fn policy(timeout_s: f64, retries: u32) -> HttpPolicy {
    HttpPolicy { timeout_s, retries, backoff_ms: 20 }
}

fn hunyuan(base: &str, mode: Hunyuan3dMode, http: HttpPolicy) -> Hunyuan3d {
    Hunyuan3d::new(Hunyuan3dConfig {
        base_url: base.to_owned(),
        mode,
        seed: 1234,
        octree_resolution: 256,
        num_inference_steps: 5,
        guidance_scale: 5.0,
        texture: false,
        face_count: 10_000,
        poll_ms: 10,
        http,
    })
    .unwrap()
}

fn crop() -> image::RgbaImage {
    image::RgbaImage::from_pixel(8, 8, image::Rgba([200, 10, 10, 255]))
}

#[derive(Clone, Default)]
struct Counter(Arc<AtomicUsize>);
impl Counter {
    fn bump(&self) -> usize {
        self.0.fetch_add(1, Ordering::SeqCst) + 1
    }
    fn get(&self) -> usize {
        self.0.load(Ordering::SeqCst)
    }
}

/// Checks the documented request body and answers the "GLB".
fn check_generate_body(body: &Value) -> Result<(), String> {
    let png = B64.decode(body["image"].as_str().ok_or("no image")?).map_err(|e| e.to_string())?;
    image::load_from_memory(&png).map_err(|e| e.to_string())?;
    for (k, v) in [
        ("type", json!("glb")),
        ("seed", json!(77)),
        ("octree_resolution", json!(256)),
        ("num_inference_steps", json!(5)),
        ("texture", json!(false)),
        ("face_count", json!(10000)),
    ] {
        if body[k] != v {
            return Err(format!("{k} = {}", body[k]));
        }
    }
    if body["guidance_scale"].as_f64() != Some(5.0) {
        return Err("guidance_scale".to_owned());
    }
    Ok(())
}

#[test]
fn hunyuan_sync_generate_and_retry_after_503() {
    let calls = Counter::default();
    let router = Router::new()
        .route(
            "/generate",
            post(|State(c): State<Counter>, Json(body): Json<Value>| async move {
                if c.bump() == 1 {
                    return (StatusCode::SERVICE_UNAVAILABLE, "busy").into_response();
                }
                match check_generate_body(&body) {
                    Ok(()) => fake_glb().into_response(),
                    Err(e) => (StatusCode::BAD_REQUEST, e).into_response(),
                }
            }),
        )
        .with_state(calls.clone());
    let (_rt, base) = serve(router);
    let h = hunyuan(&base, Hunyuan3dMode::Sync, policy(5.0, 2));
    assert_eq!(h.implementation(), "http:hunyuan3d:sync");
    let glb = h.generate(&crop(), 77).unwrap();
    assert_eq!(glb, fake_glb());
    assert_eq!(calls.get(), 2, "one 503, then success");
}

#[test]
fn hunyuan_async_send_then_poll_status() {
    let polls = Counter::default();
    let router = Router::new()
        .route(
            "/send",
            post(|Json(body): Json<Value>| async move {
                match check_generate_body(&body) {
                    Ok(()) => Json(json!({"uid": "job-1"})).into_response(),
                    Err(e) => (StatusCode::BAD_REQUEST, e).into_response(),
                }
            }),
        )
        .route(
            "/status/{uid}",
            get(|State(c): State<Counter>, Path(uid): Path<String>| async move {
                if uid != "job-1" {
                    return (StatusCode::NOT_FOUND, "no such uid").into_response();
                }
                if c.bump() < 3 {
                    Json(json!({"status": if c.get() == 1 { "processing" } else { "texturing" }})).into_response()
                } else {
                    Json(json!({"status": "completed", "model_base64": B64.encode(fake_glb())})).into_response()
                }
            }),
        )
        .with_state(polls.clone());
    let (_rt, base) = serve(router);
    let h = hunyuan(&base, Hunyuan3dMode::Async, policy(5.0, 0));
    assert_eq!(h.generate(&crop(), 77).unwrap(), fake_glb());
    assert_eq!(polls.get(), 3);
}

#[test]
fn hunyuan_failures_are_clear_errors() {
    let calls = Counter::default();
    let router = Router::new()
        .route(
            "/generate",
            post(|State(c): State<Counter>| async move {
                c.bump();
                (StatusCode::SERVICE_UNAVAILABLE, "overloaded")
            }),
        )
        .with_state(calls.clone());
    let (_rt, base) = serve(router);
    let err = hunyuan(&base, Hunyuan3dMode::Sync, policy(5.0, 1)).generate(&crop(), 77).unwrap_err();
    let msg = err.to_string();
    assert!(
        matches!(err, ModelError::Remote { .. }) && msg.contains("503") && msg.contains("after 2 attempts"),
        "{msg}"
    );
    assert_eq!(calls.get(), 2);

    // Malformed: the api_server's error JSON instead of a GLB; bad /send and /status answers.
    let router = Router::new()
        .route("/generate", post(|| async { Json(json!({"text": "NETWORK ERROR", "error_code": 1})) }))
        .route("/send", post(|| async { "not json" }))
        .route("/status/{uid}", get(|| async { Json(json!({"status": "completed"})) }));
    let (_rt2, base) = serve(router);
    let msg = hunyuan(&base, Hunyuan3dMode::Sync, policy(5.0, 0)).generate(&crop(), 77).unwrap_err().to_string();
    assert!(msg.contains("not a GLB"), "{msg}");
    let msg = hunyuan(&base, Hunyuan3dMode::Async, policy(5.0, 0)).generate(&crop(), 77).unwrap_err().to_string();
    assert!(msg.contains("invalid JSON"), "{msg}");

    // Slow: the answer comes after the timeout.
    let router = Router::new().route(
        "/generate",
        post(|| async {
            tokio::time::sleep(Duration::from_secs(3)).await;
            fake_glb()
        }),
    );
    let (_rt3, base) = serve(router);
    let t = std::time::Instant::now();
    let msg = hunyuan(&base, Hunyuan3dMode::Sync, policy(0.3, 0)).generate(&crop(), 77).unwrap_err().to_string();
    assert!(msg.contains("timed out"), "{msg}");
    assert!(t.elapsed() < Duration::from_secs(2));

    // Down: nothing listens on the port.
    let port = std::net::TcpListener::bind("127.0.0.1:0").unwrap().local_addr().unwrap().port();
    let msg = hunyuan(&format!("http://127.0.0.1:{port}"), Hunyuan3dMode::Sync, policy(2.0, 1))
        .generate(&crop(), 77)
        .unwrap_err()
        .to_string();
    assert!(msg.contains("unreachable"), "{msg}");
}

fn openai(base: &str, http: HttpPolicy) -> OpenAiImageEdit {
    OpenAiImageEdit::new(OpenAiConfig {
        base_url: base.to_owned(),
        model: "test-edit".to_owned(),
        api_key_env: None,
        prompt: "default prompt".to_owned(),
        size: None,
        http,
    })
    .unwrap()
}

/// Checks every documented multipart field and answers a solid green image of the same size.
async fn fake_edit(State(c): State<Counter>, mut form: Multipart) -> Response {
    if c.bump() == 1 {
        return (StatusCode::SERVICE_UNAVAILABLE, "warming up").into_response();
    }
    let mut fields = std::collections::HashMap::new();
    while let Ok(Some(field)) = form.next_field().await {
        let name = field.name().unwrap_or_default().to_owned();
        fields.insert(name, field.bytes().await.unwrap_or_default().to_vec());
    }
    let text = |k: &str| String::from_utf8(fields.get(k).cloned().unwrap_or_default()).unwrap_or_default();
    if text("model") != "test-edit"
        || text("n") != "1"
        || text("response_format") != "b64_json"
        || text("size") != "16x8"
        || text("prompt") != "remove the cup"
    {
        return (StatusCode::BAD_REQUEST, format!("bad fields {:?}", fields.keys().collect::<Vec<_>>()))
            .into_response();
    }
    let (Some(img), Some(mask)) = (fields.get("image"), fields.get("mask")) else {
        return (StatusCode::BAD_REQUEST, "image and mask").into_response();
    };
    let img = image::load_from_memory(img).unwrap().to_rgb8();
    let mask = image::load_from_memory(mask).unwrap().to_rgba8();
    // OpenAI convention: alpha 0 where to edit. The test masks the left half.
    if mask.get_pixel(2, 2).0[3] != 0 || mask.get_pixel(12, 2).0[3] != 255 {
        return (StatusCode::BAD_REQUEST, "mask alpha").into_response();
    }
    let out = image::RgbImage::from_pixel(img.width(), img.height(), image::Rgb([0, 255, 0]));
    let mut png = Vec::new();
    image::DynamicImage::ImageRgb8(out).write_to(&mut std::io::Cursor::new(&mut png), image::ImageFormat::Png).unwrap();
    Json(json!({"created": 0, "data": [{"b64_json": B64.encode(png)}]})).into_response()
}

#[test]
fn openai_image_edit_protocol_retry_and_errors() {
    let calls = Counter::default();
    let router = Router::new().route("/v1/images/edits", post(fake_edit)).with_state(calls.clone());
    let (_rt, base) = serve(router);
    let image = image::RgbImage::from_pixel(16, 8, image::Rgb([10, 20, 30]));
    let mask = image::GrayImage::from_fn(16, 8, |x, _| image::Luma([if x < 8 { 255 } else { 0 }]));
    let edit = openai(&base, policy(5.0, 2));
    assert_eq!(edit.implementation(), "http:openai-image-edit:test-edit");
    let out = edit.inpaint(&image, &mask, "remove the cup").unwrap();
    assert_eq!(calls.get(), 2, "one 503, then success");
    assert_eq!(out.get_pixel(3, 3).0, [0, 255, 0], "masked pixels come from the edit");
    assert_eq!(out.get_pixel(12, 3).0, [10, 20, 30], "unmasked pixels are kept");

    // A 400 is not retried and its body is reported.
    let msg = edit.inpaint(&image, &mask, "another prompt").unwrap_err().to_string();
    assert!(msg.contains("400") && msg.contains("bad fields"), "{msg}");
    assert_eq!(calls.get(), 3);

    // Malformed answers.
    let router = Router::new()
        .route("/a/v1/images/edits", post(|| async { Json(json!({"data": []})) }))
        .route("/b/v1/images/edits", post(|| async { Json(json!({"data": [{"b64_json": "!!!"}]})) }))
        .route(
            "/c/v1/images/edits",
            post(|| async { Json(json!({"data": [{"b64_json": B64.encode(b"not an image")}]})) }),
        );
    let (_rt2, base) = serve(router);
    for (path, want) in [("a", "no data[0].b64_json"), ("b", "not base64"), ("c", "not an image")] {
        let msg =
            openai(&format!("{base}/{path}"), policy(5.0, 0)).inpaint(&image, &mask, "x").unwrap_err().to_string();
        assert!(msg.contains(want), "{path}: {msg}");
    }
}
