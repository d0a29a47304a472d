//! Texturing generators (paper Sec. 3.3) against local fake servers (axum on 127.0.0.1:0) that
//! speak the ComfyUI API and the OpenAI-compatible image edit protocol, including failures,
//! timeouts and malformed answers; and the whole progressive pipeline through ComfyUI.

#![allow(clippy::unwrap_used, clippy::expect_used)] // tests: a failed unwrap is a failed test

use std::collections::HashMap;
use std::sync::{Arc, Mutex};
use std::time::Duration;

use axum::extract::{Multipart, Path, Query, State};
use axum::http::StatusCode;
use axum::response::{IntoResponse, Response};
use axum::routing::{get, post};
use axum::{Json, Router};
use base64::Engine;
use glam::Vec3;
use serde_json::{json, Value};
use zeroscene::models::comfyui::{ComfyUi, ComfyUiConfig};
use zeroscene::models::config::{HttpPolicy, OpenAiConfig};
use zeroscene::models::openai_images::OpenAiTextureEdit;
use zeroscene::models::ModelError;
use zeroscene_core::geom::mesh::{Mesh, Rgba8Image};
use zeroscene_core::texturing::backproject::{render_conditions, ConditionConfig};
use zeroscene_core::texturing::uv_atlas::{unwrap_uvs, UvAtlasConfig};
use zeroscene_core::texturing::views::{default_views, ViewSetConfig};
use zeroscene_core::texturing::{
    texture_mesh, CpuConditionRenderer, TexturingConfig, TexturingStages, ViewGenerator, ViewRequest,
};

const B64: base64::engine::GeneralPurpose = base64::engine::general_purpose::STANDARD;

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

fn png(img: image::DynamicImage) -> Vec<u8> {
    let mut out = Vec::new();
    img.write_to(&mut std::io::Cursor::new(&mut out), image::ImageFormat::Png).unwrap();
    out
}

/// What the fake ComfyUI saw.
#[derive(Default)]
struct Comfy {
    uploads: HashMap<String, Vec<u8>>,
    prompts: Vec<Value>,
    history_calls: usize,
    /// Mode: "ok", "error-status", "never", "bad-view".
    mode: String,
}

type Shared = Arc<Mutex<Comfy>>;

async fn upload(State(s): State<Shared>, mut form: Multipart) -> Response {
    let mut fields: HashMap<String, (Option<String>, Vec<u8>)> = HashMap::new();
    while let Ok(Some(field)) = form.next_field().await {
        let name = field.name().unwrap_or_default().to_owned();
        let file = field.file_name().map(str::to_owned);
        fields.insert(name, (file, field.bytes().await.unwrap_or_default().to_vec()));
    }
    let Some((Some(file), bytes)) = fields.get("image").cloned() else {
        return (StatusCode::BAD_REQUEST, "no image file").into_response();
    };
    if fields.get("type").map(|t| t.1.as_slice()) != Some(b"input".as_slice())
        || image::load_from_memory(&bytes).is_err()
    {
        return (StatusCode::BAD_REQUEST, "bad upload").into_response();
    }
    s.lock().unwrap().uploads.insert(format!("zs/{file}"), bytes);
    Json(json!({"name": file, "subfolder": "zs", "type": "input"})).into_response()
}

async fn queue(State(s): State<Shared>, Json(body): Json<Value>) -> Response {
    let mut st = s.lock().unwrap();
    let w = &body["prompt"];
    // The placeholders are replaced by uploaded names, the prompt and a numeric seed.
    for (node, what) in [("4", "condition"), ("7", "known"), ("8", "mask")] {
        let name = w[node]["inputs"]["image"].as_str().unwrap_or_default();
        if !st.uploads.contains_key(name) || !name.contains(what) {
            return (
                StatusCode::BAD_REQUEST,
                Json(json!({"error": {"message": format!("node {node}: {name}")}, "node_errors": {}})),
            )
                .into_response();
        }
    }
    if !w["10"]["inputs"]["seed"].is_u64()
        || w["2"]["inputs"]["text"].as_str().is_none_or(|t| t.contains("{{"))
        || body["client_id"].as_str().is_none()
    {
        return (StatusCode::BAD_REQUEST, Json(json!({"error": "bad workflow", "node_errors": {"10": "seed"}})))
            .into_response();
    }
    st.prompts.push(w.clone());
    let id = format!("p-{}", st.prompts.len());
    Json(json!({"prompt_id": id, "number": st.prompts.len(), "node_errors": {}})).into_response()
}

async fn history(State(s): State<Shared>, Path(id): Path<String>) -> Response {
    let mut st = s.lock().unwrap();
    st.history_calls += 1;
    // Queued on the first poll of every job.
    if st.history_calls % 2 == 1 || st.mode == "never" {
        return Json(json!({})).into_response();
    }
    if st.mode == "error-status" {
        return Json(json!({ id: {"outputs": {}, "status": {"status_str": "error", "completed": false, "messages": [["execution_error", {"exception_message": "CUDA out of memory"}]]}}})).into_response();
    }
    let n: usize = id.trim_start_matches("p-").parse().unwrap_or(0);
    Json(json!({ id: {"outputs": {"12": {"images": [{"filename": format!("zeroscene_texture_{n:05}_.png"), "subfolder": "", "type": "output"}]}}, "status": {"status_str": "success", "completed": true}}})).into_response()
}

/// Answers red inside the job's uploaded mask and blue elsewhere, at the mask's size.
async fn view(State(s): State<Shared>, Query(q): Query<HashMap<String, String>>) -> Response {
    let st = s.lock().unwrap();
    if st.mode == "bad-view" {
        return "not a png".into_response();
    }
    let (Some(file), Some("output")) = (q.get("filename"), q.get("type").map(String::as_str)) else {
        return (StatusCode::BAD_REQUEST, "query").into_response();
    };
    let n: usize = file.trim_start_matches("zeroscene_texture_").trim_end_matches("_.png").parse().unwrap_or(0);
    let Some(w) = st.prompts.get(n.wrapping_sub(1)) else {
        return (StatusCode::NOT_FOUND, "no such output").into_response();
    };
    let mask_name = w["8"]["inputs"]["image"].as_str().unwrap_or_default();
    let mask = image::load_from_memory(&st.uploads[mask_name]).unwrap().to_luma8();
    let out = image::RgbImage::from_fn(mask.width(), mask.height(), |x, y| {
        image::Rgb(if mask.get_pixel(x, y).0[0] > 127 { [220, 20, 20] } else { [20, 20, 220] })
    });
    png(image::DynamicImage::ImageRgb8(out)).into_response()
}

fn comfy_server(mode: &str) -> (tokio::runtime::Runtime, String, Shared) {
    let state: Shared = Arc::new(Mutex::new(Comfy { mode: mode.to_owned(), ..Comfy::default() }));
    let router = Router::new()
        .route("/upload/image", post(upload))
        .route("/prompt", post(queue))
        .route("/history/{id}", get(history))
        .route("/view", get(view))
        .with_state(state.clone());
    let (rt, base) = serve(router);
    (rt, base, state)
}

fn comfy(base: &str, http: HttpPolicy, job_timeout_s: Option<f64>) -> ComfyUi {
    ComfyUi::new(ComfyUiConfig { base_url: base.to_owned(), workflow: None, poll_ms: 10, seed: 5, job_timeout_s, http })
        .unwrap()
}

fn unwrapped_cube() -> Mesh {
    let mut cube = Mesh::cuboid(Vec3::splat(0.5));
    cube.uvs.clear();
    unwrap_uvs(&cube, &UvAtlasConfig { texture_size: 128, ..UvAtlasConfig::default() }).unwrap().mesh
}

#[allow(clippy::needless_range_loop)]
/// Calls `f` with a request for view `k` of a cube at 32 px whose left half is known.
fn with_request<T>(k: usize, f: impl FnOnce(&ViewRequest<'_>) -> T) -> T {
    let mesh = unwrapped_cube();
    let views = default_views(
        &ViewSetConfig { resolution: 32, ..ViewSetConfig::default() },
        Vec3::splat(-0.5),
        Vec3::splat(0.5),
    )
    .unwrap();
    let maps = render_conditions(&mesh, &views[k], &ConditionConfig::default()).unwrap();
    let mut known = Rgba8Image::new(32, 32, [0; 4]);
    let mut mask = vec![false; 32 * 32];
    for i in 0..mask.len() {
        if maps.depth[i] > 0.0 {
            if i % 32 < 16 {
                known.pixels[i] = [0, 200, 0, 255];
            } else {
                mask[i] = true;
            }
        }
    }
    let r = ViewRequest {
        view_index: k,
        view: &views[k],
        condition: &maps,
        known: &known,
        mask: &mask,
        prompt: "a red \"teapot\"",
        seed: 42,
    };
    f(&r)
}

#[test]
fn comfyui_protocol_upload_queue_poll_view() {
    let (_rt, base, state) = comfy_server("ok");
    let g = comfy(&base, policy(5.0, 0), None);
    assert_eq!(ViewGenerator::implementation(&g), "http:comfyui");
    let (out, mask) = with_request(0, |r| (g.generate(r).unwrap(), r.mask.to_vec()));
    assert_eq!((out.width, out.height), (32, 32));
    for (i, &m) in mask.iter().enumerate() {
        let want = if m { [220, 20, 20, 255] } else { [20, 20, 220, 255] };
        assert_eq!(out.pixels[i], want, "pixel {i}");
    }
    let st = state.lock().unwrap();
    assert_eq!(st.uploads.len(), 3);
    assert_eq!(st.prompts.len(), 1);
    assert_eq!(st.prompts[0]["10"]["inputs"]["seed"], json!(42));
    assert_eq!(st.prompts[0]["2"]["inputs"]["text"], json!("a red \"teapot\""));
    assert!(st.history_calls >= 2, "polled until the outputs appeared");
}

#[test]
fn comfyui_drives_the_whole_progressive_pipeline() {
    let (_rt, base, state) = comfy_server("ok");
    let g = comfy(&base, policy(5.0, 0), None);
    let mesh = unwrapped_cube();
    let config = TexturingConfig {
        views: ViewSetConfig { resolution: 48, ..ViewSetConfig::default() },
        texture_size: 128,
        super_resolution_size: None,
        ..TexturingConfig::default()
    };
    let stages = TexturingStages { generator: &g, renderer: &CpuConditionRenderer, delight: None, super_resolve: None };
    let r = texture_mesh(&mesh, "red", &stages, &config).unwrap();
    assert_eq!(state.lock().unwrap().prompts.len(), 10);
    // Every mask pixel was painted red by the service; known pixels keep earlier views' red, so
    // the texture is red wherever seen.
    let red = r.base_color.pixels.iter().filter(|p| p[0] > 150 && p[2] < 80).count();
    assert!(red as f32 > 0.2 * r.base_color.pixels.len() as f32, "{red}");
    assert_eq!(r.implementations[0], "http:comfyui");
}

#[test]
fn comfyui_failures_are_clear_errors() {
    // Workflow failed on the server.
    let (_rt, base, _) = comfy_server("error-status");
    let msg = with_request(0, |r| comfy(&base, policy(5.0, 0), None).generate(r).unwrap_err().to_string());
    assert!(msg.contains("workflow failed") && msg.contains("CUDA out of memory"), "{msg}");
    // Never finishes: the job deadline.
    let (_rt2, base, _) = comfy_server("never");
    let t = std::time::Instant::now();
    let msg = with_request(0, |r| comfy(&base, policy(5.0, 0), Some(0.3)).generate(r).unwrap_err().to_string());
    assert!(msg.contains("no image within"), "{msg}");
    assert!(t.elapsed() < Duration::from_secs(4));
    // /view answers something that is not an image.
    let (_rt3, base, _) = comfy_server("bad-view");
    let msg = with_request(0, |r| comfy(&base, policy(5.0, 0), None).generate(r).unwrap_err().to_string());
    assert!(msg.contains("no image"), "{msg}");
    // Malformed /prompt answers and a 400 with node errors; a slow server times out.
    let router = Router::new()
        .route("/a/upload/image", post(|| async { Json(json!({"name": "x.png", "subfolder": "", "type": "input"})) }))
        .route("/a/prompt", post(|| async { Json(json!({"number": 1})) }))
        .route("/b/upload/image", post(|| async { Json(json!({"name": "x.png"})) }))
        .route("/b/prompt", post(|| async { (StatusCode::BAD_REQUEST, Json(json!({"error": {"type": "prompt_outputs_failed_validation"}, "node_errors": {"1": "ckpt missing"}}))) }))
        .route("/c/upload/image", post(|| async { "<html>" }))
        .route("/d/upload/image", post(|| async {
            tokio::time::sleep(Duration::from_secs(3)).await;
            Json(json!({"name": "x.png"}))
        }));
    let (_rt4, base) = serve(router);
    for (path, want) in [("a", "no `prompt_id`"), ("b", "400"), ("c", "invalid JSON"), ("d", "timed out")] {
        let msg = with_request(0, |r| {
            comfy(&format!("{base}/{path}"), policy(0.5, 0), None).generate(r).unwrap_err().to_string()
        });
        assert!(msg.contains(want), "{path}: {msg}");
    }
    // Down.
    let port = std::net::TcpListener::bind("127.0.0.1:0").unwrap().local_addr().unwrap().port();
    let msg = with_request(0, |r| {
        comfy(&format!("http://127.0.0.1:{port}"), policy(1.0, 1), None).generate(r).unwrap_err().to_string()
    });
    assert!(msg.contains("unreachable"), "{msg}");
    // A workflow without the placeholders is refused at configuration time.
    let dir = std::env::temp_dir().join(format!("zs-comfy-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let bad = dir.join("wf.json");
    std::fs::write(&bad, r#"{"1": {"class_type": "SaveImage", "inputs": {"images": "{{PROMPT}}"}}}"#).unwrap();
    let cfg = ComfyUiConfig {
        base_url: base.clone(),
        workflow: Some(bad),
        poll_ms: 10,
        seed: 0,
        job_timeout_s: None,
        http: policy(1.0, 0),
    };
    assert!(matches!(ComfyUi::new(cfg), Err(ModelError::Config(m)) if m.contains("{{CONDITION_IMAGE}}")));
}

/// OpenAI-compatible edits: checks the fields, answers green, or misbehaves by path.
async fn fake_edit(Path(mode): Path<String>, mut form: Multipart) -> Response {
    let mut fields = HashMap::new();
    while let Ok(Some(field)) = form.next_field().await {
        let name = field.name().unwrap_or_default().to_owned();
        fields.insert(name, field.bytes().await.unwrap_or_default().to_vec());
    }
    match mode.as_str() {
        "slow" => {
            tokio::time::sleep(Duration::from_secs(3)).await;
        }
        "garbage" => return "{not json".into_response(),
        _ => {}
    }
    let (Some(img), Some(mask)) = (fields.get("image"), fields.get("mask")) else {
        return (StatusCode::BAD_REQUEST, "image and mask").into_response();
    };
    if String::from_utf8_lossy(fields.get("prompt").map(Vec::as_slice).unwrap_or_default()) != "a red \"teapot\"" {
        return (StatusCode::BAD_REQUEST, "prompt").into_response();
    }
    let img = image::load_from_memory(img).unwrap().to_rgb8();
    let mask = image::load_from_memory(mask).unwrap().to_rgba8();
    // Transparent where to paint: paint only there; elsewhere answer something else, which the
    // adapter must not keep.
    let out = image::RgbImage::from_fn(img.width(), img.height(), |x, y| {
        image::Rgb(if mask.get_pixel(x, y).0[3] == 0 { [0, 255, 0] } else { [255, 255, 255] })
    });
    Json(json!({"data": [{"b64_json": B64.encode(png(image::DynamicImage::ImageRgb8(out)))}]})).into_response()
}

fn openai(base: &str, http: HttpPolicy) -> OpenAiTextureEdit {
    OpenAiTextureEdit::new(OpenAiConfig {
        base_url: base.to_owned(),
        model: "img-edit".to_owned(),
        api_key_env: None,
        prompt: "p".to_owned(),
        size: None,
        http,
    })
    .unwrap()
}

#[test]
fn openai_edit_paints_only_the_mask_and_fails_clearly() {
    let router = Router::new().route("/{mode}/v1/images/edits", post(fake_edit));
    let (_rt, base) = serve(router);
    let g = openai(&format!("{base}/ok"), policy(5.0, 0));
    assert_eq!(ViewGenerator::implementation(&g), "http:openai-image-edit:img-edit");
    with_request(0, |r| {
        let out = g.generate(r).unwrap();
        for i in 0..r.mask.len() {
            if r.mask[i] {
                assert_eq!(out.pixels[i], [0, 255, 0, 255]);
            } else if r.known.pixels[i][3] == 255 {
                assert_eq!(out.pixels[i], r.known.pixels[i], "known pixels are kept");
            }
        }
    });
    let msg =
        with_request(0, |r| openai(&format!("{base}/garbage"), policy(5.0, 0)).generate(r).unwrap_err().to_string());
    assert!(msg.contains("invalid JSON"), "{msg}");
    let msg = with_request(0, |r| openai(&format!("{base}/slow"), policy(0.5, 0)).generate(r).unwrap_err().to_string());
    assert!(msg.contains("timed out"), "{msg}");
}

#[test]
fn models_config_selects_the_texturing_generators() {
    let dir = std::env::temp_dir().join("zs-tex-models-empty");
    let cfg = zeroscene::models::ModelsConfig::parse(
        "[text_to_image]\nkind = \"comfyui\"\nbase_url = \"http://127.0.0.1:1\"\ntimeout_s = 5",
    )
    .unwrap();
    let m = zeroscene::models::Models::from_config(&cfg, &dir).unwrap();
    assert_eq!(m.report_json()["text_to_image"], json!({"implementation": "http:comfyui", "configured": true}));
    let cfg = zeroscene::models::ModelsConfig::parse(
        "[text_to_image]\nkind = \"openai\"\nbase_url = \"http://127.0.0.1:1\"\nmodel = \"gpt-image-1\"",
    )
    .unwrap();
    let m = zeroscene::models::Models::from_config(&cfg, &dir).unwrap();
    assert_eq!(m.report_json()["text_to_image"]["implementation"], json!("http:openai-image-edit:gpt-image-1"));
    let bad =
        zeroscene::models::ModelsConfig::parse("[segment]\nkind = \"comfyui\"\nbase_url = \"http://127.0.0.1:1\"")
            .unwrap();
    assert!(zeroscene::models::Models::from_config(&bad, &dir).is_err());
}
