//! The API over real HTTP (loopback): upload, progress events in order, assets, cancellation,
//! restart survival (a real process killed with SIGKILL), auth, static fallback, and a 4xx for
//! every kind of bad input.

#![allow(clippy::unwrap_used, clippy::expect_used)] // tests: a failed unwrap is a failed test

mod common;

use std::sync::Arc;
use std::time::Duration;

use common::*;
use reqwest::multipart::{Form, Part};
use serde_json::Value;
use zeroscene::cli::serve;
use zeroscene::models::{embedded, ModelError, Models, Segmenter};

/// The embedded segmenter, slowed down so that jobs are observably queued/running.
struct SlowSegmenter(Duration);

impl Segmenter for SlowSegmenter {
    fn implementation(&self) -> String {
        "embedded:border-contrast".to_owned()
    }
    fn segment(&self, image: &image::RgbImage) -> Result<image::GrayImage, ModelError> {
        std::thread::sleep(self.0);
        embedded::BorderContrastSegmenter::default().segment(image)
    }
}

fn slow_models(delay: Duration) -> Models {
    let mut m = Models::embedded();
    m.segment = Arc::new(SlowSegmenter(delay));
    m
}

fn photo_form(photo: Vec<u8>) -> Form {
    Form::new().part("photo", Part::bytes(photo).file_name("photo.png"))
}

async fn wait_status(client: &reqwest::Client, base: &str, id: &str, want: &[&str], timeout: Duration) -> Value {
    wait_for_status(client, format!("{base}/api/scenes/{id}"), want, timeout).await
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn upload_progress_document_and_assets() {
    let dir = temp_dir("api-upload");
    let server = serve::start(&serve_args(dir.clone(), 1), Some(Models::embedded())).await.unwrap();
    let base = format!("http://{}", server.addr);
    let client = client();

    let health: Value = client.get(format!("{base}/api/health")).send().await.unwrap().json().await.unwrap();
    assert_eq!(health["status"], "ok");
    assert_eq!(health["version"], env!("CARGO_PKG_VERSION"));
    assert_eq!(health["models"]["super_resolution"]["implementation"], "embedded:lanczos3");
    assert_eq!(health["models"]["segment"]["configured"], false);
    // What runs, not the missing role: the embedded defaults of the pipeline.
    assert_eq!(health["models"]["image_to_3d"]["implementation"], "core:relief");
    assert_eq!(health["models"]["image_to_3d"]["role_implementation"], "embedded:unavailable");
    assert_eq!(health["models"]["text_to_image"]["implementation"], "embedded:procedural-materials");
    assert_eq!(health["models"]["depth"]["implementation"], "core:depth_prior");
    assert!(
        health["models"]
            .as_object()
            .unwrap()
            .values()
            .all(|r| !r["implementation"].as_str().unwrap().contains("unavailable")),
        "{}",
        health["models"]
    );
    let models: Value = client.get(format!("{base}/api/models")).send().await.unwrap().json().await.unwrap();
    assert_eq!(models["models"].as_object().unwrap().len(), 8);
    let openapi: Value = client.get(format!("{base}/api/openapi.json")).send().await.unwrap().json().await.unwrap();
    for path in
        ["/api/scenes", "/api/scenes/{id}", "/api/scenes/{id}/events", "/api/scenes/{id}/scene.glb", "/api/health"]
    {
        assert!(openapi["paths"].get(path).is_some(), "{path} missing from the OpenAPI document");
    }

    let (w, h) = (64, 48);
    // The red square with depth and intrinsics.
    let with_depth = || {
        photo_form(scene_png(w, h))
            .part("depth", Part::bytes(depth_png(w, h, 1500)).file_name("d.png"))
            .text("depth_scale", "0.001")
            .text("intrinsics", "60,60,32,24")
    };
    let form = with_depth().text("known_length", "4,4,40,30,0.5");
    let resp = client.post(format!("{base}/api/scenes")).multipart(form).send().await.unwrap();
    assert_eq!(resp.status(), 201);
    let id = resp.json::<Value>().await.unwrap()["id"].as_str().unwrap().to_owned();
    assert!(id.len() == 32 && id.bytes().all(|b| b.is_ascii_hexdigit()));

    // The event stream replays from the start and ends with the job.
    let body = client.get(format!("{base}/api/scenes/{id}/events")).send().await.unwrap().text().await.unwrap();
    let events = parse_sse(&body);
    let ids: Vec<i64> = events.iter().map(|e| e.id.unwrap()).collect();
    assert!(ids.windows(2).all(|p| p[1] == p[0] + 1), "ids not consecutive: {ids:?}");
    let statuses: Vec<&str> =
        events.iter().filter(|e| e.event == "status").map(|e| e.data["status"].as_str().unwrap()).collect();
    assert_eq!(statuses, ["queued", "running", "done"]);
    let progress: Vec<&common::SseEvent> = events.iter().filter(|e| e.event == "progress").collect();
    let fractions: Vec<f64> = progress.iter().map(|e| e.data["fraction"].as_f64().unwrap()).collect();
    assert!(fractions.windows(2).all(|p| p[1] >= p[0]), "fractions decrease: {fractions:?}");
    assert!((fractions.last().unwrap() - 1.0).abs() < 1e-6);
    let stage_order = [
        "decode",
        "segment",
        "depth",
        "point_cloud",
        "instances",
        "meshes",
        "layout",
        "background",
        "physics",
        "export",
    ];
    let mut seen: Vec<&str> = progress.iter().map(|e| e.data["stage"].as_str().unwrap()).collect();
    seen.dedup();
    assert_eq!(seen, stage_order);
    assert!(progress
        .iter()
        .any(|e| e.data["stage"] == "segment" && e.data["implementation"] == "embedded:border-contrast"));

    let doc = wait_status(&client, &base, &id, &["done"], Duration::from_secs(5)).await;
    let d = &doc["document"];
    assert_eq!((d["width"].as_u64(), d["height"].as_u64()), (Some(64), Some(48)));
    assert_eq!(d["camera_source"], "user");
    assert_eq!(d["depth_source"], "user");
    // With measured depth a known length is not used (it scales prior depth only).
    assert_eq!(d["scale_source"], "depth");
    assert_eq!(d["camera"]["fx"], 60.0);
    assert_eq!(d["point_count"].as_u64(), Some(64 * 48));
    let stages = d["stages"].as_array().unwrap();
    assert_eq!(stages.len(), 10);
    // Every stage runs (instances, meshes, layout, background included).
    assert_eq!(stages[4]["stage"], "instances");
    assert!(stages.iter().all(|s| s["status"] == "done" || s["status"] == "skipped"), "{stages:?}");
    // The red square is one instance with its own foreground asset.
    assert_eq!(d["instances"].as_array().map(Vec::len), Some(1), "{}", d["instances"]);
    let object = d["instances"][0]["object"].as_str().unwrap().to_owned();
    // Its relief mesh's volume comes from its silhouette and the measured depth: a square is
    // centrally symmetric, so its back is its front reflected through its centre (issue 15).
    assert_eq!(d["instances"][0]["shape"], "point_reflection", "{}", d["instances"][0]);
    assert!(d["scene"]["assets"]
        .as_array()
        .unwrap()
        .iter()
        .any(|a| a["id"] == object.as_str() && a["kind"] == "foreground"));
    assert_eq!(stages[8]["status"], "done");
    // The red square is about 1/9 of the image.
    let fg = d["foreground_fraction"].as_f64().unwrap();
    assert!((0.08..0.14).contains(&fg), "foreground fraction {fg}");

    let ply = client.get(format!("{base}/api/scenes/{id}/assets/points.ply")).send().await.unwrap();
    assert_eq!(ply.status(), 200);
    let ply = ply.bytes().await.unwrap();
    assert!(ply.starts_with(b"ply\n"));
    let mask =
        client.get(format!("{base}/api/scenes/{id}/assets/mask.png")).send().await.unwrap().bytes().await.unwrap();
    assert_eq!(image::load_from_memory(&mask).unwrap().to_luma8().get_pixel(32, 24).0[0], 255);
    let depth =
        client.get(format!("{base}/api/scenes/{id}/assets/depth.png")).send().await.unwrap().bytes().await.unwrap();
    match image::load_from_memory(&depth).unwrap() {
        image::DynamicImage::ImageLuma16(g) => assert_eq!(g.get_pixel(3, 3).0[0], 1500),
        other => panic!("depth is {:?}", other.color()),
    }
    let glb = client.get(format!("{base}/api/scenes/{id}/scene.glb")).send().await.unwrap();
    assert_eq!(glb.status(), 200);
    assert_eq!(glb.headers()["content-type"], "model/gltf-binary");
    assert!(glb.bytes().await.unwrap().starts_with(b"glTF"));
    let r = client.get(format!("{base}/api/scenes/{id}/objects/{object}/object.glb")).send().await.unwrap();
    assert_eq!(r.status(), 200);
    assert!(r.bytes().await.unwrap().starts_with(b"glTF"));
    let r = client.get(format!("{base}/api/scenes/{id}/objects/object-999/object.glb")).send().await.unwrap();
    assert_eq!(r.status(), 404);
    // Not on the fixed list: 404, whatever the path looks like.
    for name in ["..%2F..%2Fzeroscene.sqlite3", "input-photo.bin", "scene.json"] {
        let r = client.get(format!("{base}/api/scenes/{id}/assets/{name}")).send().await.unwrap();
        assert_eq!(r.status(), 404, "{name}");
    }
    // Per-object re-runs are edit jobs (tests/api_edits.rs): a known object gets 202, an
    // unknown one or an unknown stage 404.
    let r = client.post(format!("{base}/api/scenes/{id}/objects/{object}/stages/layout")).send().await.unwrap();
    assert_eq!(r.status(), 202);
    let r = client.post(format!("{base}/api/scenes/{id}/objects/object-999/stages/layout")).send().await.unwrap();
    assert_eq!(r.status(), 404);
    let r = client.post(format!("{base}/api/scenes/{id}/objects/object-1/stages/nonsense")).send().await.unwrap();
    assert_eq!(r.status(), 404);
    // `object_shape=slab` keeps the flat relief slab for that job.
    let form = with_depth().text("object_shape", "slab");
    let resp = client.post(format!("{base}/api/scenes")).multipart(form).send().await.unwrap();
    assert_eq!(resp.status(), 201);
    let slab_id = resp.json::<Value>().await.unwrap()["id"].as_str().unwrap().to_owned();
    let slab = wait_status(&client, &base, &slab_id, &["done"], Duration::from_secs(60)).await;
    assert_eq!(slab["document"]["instances"][0]["shape"], "slab", "{}", slab["document"]["instances"]);
    server.stop().await;
    let _ = std::fs::remove_dir_all(dir);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn bad_inputs_get_4xx_with_json_errors() {
    let dir = temp_dir("api-bad");
    let server = serve::start(&serve_args(dir.clone(), 1), Some(Models::embedded())).await.unwrap();
    let base = format!("http://{}", server.addr);
    let client = client();
    let post = |form: Form| client.post(format!("{base}/api/scenes")).multipart(form).send();

    let check = |status: u16, code: &str, resp: reqwest::Response| {
        let code = code.to_owned();
        async move {
            assert_eq!(resp.status().as_u16(), status, "expected {code}");
            let v: Value = resp.json().await.unwrap();
            assert_eq!(v["code"], code.as_str(), "{v}");
            assert!(v["error"].as_str().is_some_and(|e| !e.is_empty()));
        }
    };
    // Too large (limit 1 MiB per file in this server): a field over the limit, and a body over the body limit.
    // The server answers before reading the whole body and closes the connection. reqwest
    // reports the broken pipe of its body write instead of the answer (timing-dependent), so
    // these are sent as a browser or curl does: write until the server stops reading, then read
    // the answer it sent.
    for size in [1_300_000, 3_000_000] {
        let url = format!("{base}/api/scenes");
        let (status, v) = tokio::task::spawn_blocking(move || {
            send_multipart_raw(
                "POST",
                &url,
                &[RawPart { name: "photo", file_name: Some("photo.png"), bytes: &vec![0u8; size] }],
            )
        })
        .await
        .unwrap();
        assert_eq!(status, 413, "{size} bytes: {v}");
        assert_eq!(v["code"], "too_large", "{v}");
        assert!(v["error"].as_str().is_some_and(|e| !e.is_empty()));
    }
    // Corrupt PNG.
    let mut corrupt = scene_png(32, 32);
    corrupt.truncate(corrupt.len() / 2);
    check(422, "corrupt_image", post(photo_form(corrupt)).await.unwrap()).await;
    // Wrong types, whatever the file name says.
    check(
        415,
        "unsupported_type",
        post(Form::new().part("photo", Part::bytes(b"%PDF-1.7\n%...".to_vec()).file_name("x.png"))).await.unwrap(),
    )
    .await;
    check(
        415,
        "unsupported_type",
        post(Form::new().part("photo", Part::bytes(b"hello world\n".to_vec()).file_name("x.jpg"))).await.unwrap(),
    )
    .await;
    // Pixel bomb.
    check(413, "too_many_pixels", post(photo_form(bomb_png(100_000, 100_000))).await.unwrap()).await;
    // Bad intrinsics, bad depth scale, missing fields, unknown field, mismatched depth.
    check(400, "bad_intrinsics", post(photo_form(scene_png(8, 8)).text("intrinsics", "1,2,3")).await.unwrap()).await;
    check(400, "bad_intrinsics", post(photo_form(scene_png(8, 8)).text("intrinsics", "a,b,c,d")).await.unwrap()).await;
    // A known length needs two distinct pixels and a positive length.
    for bad in ["1,2,3,4", "1,1,1,1,0.5", "0,0,5,5,-1", "a,b,c,d,e"] {
        check(400, "bad_known_length", post(photo_form(scene_png(8, 8)).text("known_length", bad)).await.unwrap())
            .await;
    }
    check(400, "bad_depth_scale", post(photo_form(scene_png(8, 8)).text("depth_scale", "-2")).await.unwrap()).await;
    check(400, "bad_object_shape", post(photo_form(scene_png(8, 8)).text("object_shape", "cube")).await.unwrap()).await;
    check(400, "missing_field", post(Form::new().text("intrinsics", "1,1,1,1")).await.unwrap()).await;
    check(
        400,
        "missing_field",
        post(photo_form(scene_png(8, 8)).part("depth", Part::bytes(depth_png(8, 8, 1)))).await.unwrap(),
    )
    .await;
    check(400, "unknown_field", post(photo_form(scene_png(8, 8)).text("path", "/etc/passwd")).await.unwrap()).await;
    let mismatched =
        photo_form(scene_png(8, 8)).part("depth", Part::bytes(depth_png(9, 8, 1))).text("depth_scale", "0.001");
    check(422, "depth_mismatch", post(mismatched).await.unwrap()).await;
    // Malformed multipart: no boundary, and a broken body.
    let r = client
        .post(format!("{base}/api/scenes"))
        .header("content-type", "multipart/form-data")
        .body("x")
        .send()
        .await
        .unwrap();
    check(400, "bad_multipart", r).await;
    let r = client
        .post(format!("{base}/api/scenes"))
        .header("content-type", "multipart/form-data; boundary=XYZ")
        .body("--XYZ\r\nContent-Disposition: form-data; name=\"photo\"\r\n\r\nabc")
        .send()
        .await
        .unwrap();
    assert!(r.status().is_client_error(), "{}", r.status());
    // Unknown ids, well-formed or not.
    for id in ["0123456789abcdef0123456789abcdef", "nope", "..%2F..%2Fetc"] {
        check(404, "unknown_scene", client.get(format!("{base}/api/scenes/{id}")).send().await.unwrap()).await;
        check(404, "unknown_scene", client.get(format!("{base}/api/scenes/{id}/events")).send().await.unwrap()).await;
        check(404, "unknown_scene", client.delete(format!("{base}/api/scenes/{id}")).send().await.unwrap()).await;
    }
    check(404, "unknown_asset", client.get(format!("{base}/api/nothing-here")).send().await.unwrap()).await;
    // The static dir is missing: a page says how to build the web app.
    let page = client.get(format!("{base}/")).send().await.unwrap().text().await.unwrap();
    assert!(page.contains("cargo xtask web"));
    server.stop().await;
    let _ = std::fs::remove_dir_all(dir);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn cancellation_of_running_and_queued_jobs_and_glb_not_ready() {
    let dir = temp_dir("api-cancel");
    let mut a = serve_args(dir.clone(), 1);
    a.max_queued = 1;
    let server = serve::start(&a, Some(slow_models(Duration::from_millis(1500)))).await.unwrap();
    let base = format!("http://{}", server.addr);
    let client = client();
    let submit = || async {
        let r =
            client.post(format!("{base}/api/scenes")).multipart(photo_form(scene_png(32, 32))).send().await.unwrap();
        assert_eq!(r.status(), 201);
        r.json::<Value>().await.unwrap()["id"].as_str().unwrap().to_owned()
    };
    let first = submit().await;
    wait_status(&client, &base, &first, &["running"], Duration::from_secs(5)).await;
    let second = submit().await;
    // max_queued is 1 in this server: a third upload is refused while the second waits.
    let r = client.post(format!("{base}/api/scenes")).multipart(photo_form(scene_png(32, 32))).send().await.unwrap();
    assert_eq!(r.status(), 503);
    assert_eq!(r.json::<Value>().await.unwrap()["code"], "queue_full");
    // Not done yet: the GLB and the assets are not ready.
    let r = client.get(format!("{base}/api/scenes/{first}/scene.glb")).send().await.unwrap();
    assert_eq!(r.status(), 409);
    assert_eq!(r.json::<Value>().await.unwrap()["code"], "not_ready");
    assert_eq!(client.get(format!("{base}/api/scenes/{second}/assets/mask.png")).send().await.unwrap().status(), 409);
    // Cancel the queued one with POST .../cancel and the running one with DELETE.
    let v: Value =
        client.post(format!("{base}/api/scenes/{second}/cancel")).send().await.unwrap().json().await.unwrap();
    assert_eq!((v["status"].as_str(), v["cancelled"].as_bool()), (Some("cancelled"), Some(true)));
    let v: Value = client.delete(format!("{base}/api/scenes/{first}")).send().await.unwrap().json().await.unwrap();
    assert_eq!(v["status"], "cancelled");
    // The running job stops at the next stage boundary and stays cancelled; the queued one never runs.
    tokio::time::sleep(Duration::from_millis(2500)).await;
    for id in [&first, &second] {
        let v: Value = client.get(format!("{base}/api/scenes/{id}")).send().await.unwrap().json().await.unwrap();
        assert_eq!(v["status"], "cancelled", "{v}");
        assert!(v["document"].is_null());
    }
    let events = parse_sse(
        &client.get(format!("{base}/api/scenes/{second}/events")).send().await.unwrap().text().await.unwrap(),
    );
    assert!(!events.iter().any(|e| e.data["status"] == "running"), "the cancelled queued job ran");
    // Cancelling a finished job changes nothing.
    let v: Value = client.delete(format!("{base}/api/scenes/{first}")).send().await.unwrap().json().await.unwrap();
    assert_eq!(v["cancelled"], false);
    server.stop().await;
    let _ = std::fs::remove_dir_all(dir);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn bearer_token_and_static_fallback() {
    let dir = temp_dir("api-token");
    let web = temp_dir("api-web");
    std::fs::write(web.join("index.html"), "<html>the app</html>").unwrap();
    std::fs::write(web.join("app.js"), "console.log(1)").unwrap();
    let mut a = serve_args(dir.clone(), 1);
    a.token = Some("s3cret".to_owned());
    a.static_dir = Some(web.clone());
    let server = serve::start(&a, Some(Models::embedded())).await.unwrap();
    let base = format!("http://{}", server.addr);
    let client = client();
    assert_eq!(client.get(format!("{base}/api/health")).send().await.unwrap().status(), 200);
    let r = client.get(format!("{base}/api/models")).send().await.unwrap();
    assert_eq!(r.status(), 401);
    assert_eq!(r.json::<Value>().await.unwrap()["code"], "unauthorized");
    assert_eq!(client.get(format!("{base}/api/models")).bearer_auth("wrong").send().await.unwrap().status(), 401);
    assert_eq!(client.get(format!("{base}/api/models")).bearer_auth("s3cret").send().await.unwrap().status(), 200);
    assert_eq!(client.get(format!("{base}/api/models?token=s3cret")).send().await.unwrap().status(), 200);
    let r = client.post(format!("{base}/api/scenes")).multipart(photo_form(scene_png(8, 8))).send().await.unwrap();
    assert_eq!(r.status(), 401);
    assert_eq!(client.get(format!("{base}/app.js")).send().await.unwrap().text().await.unwrap(), "console.log(1)");
    assert_eq!(
        client.get(format!("{base}/scenes/abc")).send().await.unwrap().text().await.unwrap(),
        "<html>the app</html>"
    );
    server.stop().await;
    let _ = std::fs::remove_dir_all(dir);
    let _ = std::fs::remove_dir_all(web);
}

/// Starts the real binary; returns the child and its base URL.
/// Kill -9 the server while one job runs and one waits; on restart both finish.
/// Uses ISNet (installed by scripts/install_models.sh) so that a job takes seconds.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn jobs_survive_a_killed_server() {
    let installed = installed_data_dir();
    let isnet = installed.join("models/isnet/model.onnx");
    let ort = installed.join("onnxruntime/libonnxruntime.so.1");
    assert!(isnet.is_file() && ort.is_file(), "ISNet/ONNX Runtime missing: run scripts/install_models.sh");
    let dir = temp_dir("api-restart");
    let toml = dir.join("models.toml");
    std::fs::write(
        &toml,
        format!(
            "ort_dylib = {:?}\n[segment]\nkind = \"onnx\"\nname = \"isnet\"\npath = {:?}\ninput_size = [1024, 1024]\nmean = [128.0, 128.0, 128.0]\nstd = [256.0, 256.0, 256.0]\n",
            ort.display().to_string(),
            isnet.display().to_string()
        ),
    )
    .unwrap();
    let data = dir.join("data");
    let client = client();
    let (mut child, base) = spawn_binary(&data, &toml, &[]);
    wait_up(&client, &base).await;
    let health: Value = client.get(format!("{base}/api/health")).send().await.unwrap().json().await.unwrap();
    assert_eq!(health["models"]["segment"]["implementation"], "onnx:isnet");
    let mut ids = Vec::new();
    for _ in 0..2 {
        let r =
            client.post(format!("{base}/api/scenes")).multipart(photo_form(scene_png(64, 48))).send().await.unwrap();
        assert_eq!(r.status(), 201);
        ids.push(r.json::<Value>().await.unwrap()["id"].as_str().unwrap().to_owned());
    }
    wait_status(&client, &base, &ids[0], &["running"], Duration::from_secs(10)).await;
    let v: Value = client.get(format!("{base}/api/scenes/{}", ids[1])).send().await.unwrap().json().await.unwrap();
    assert_eq!(v["status"], "queued");
    child.kill().unwrap();
    child.wait().unwrap();

    let (mut child, base) = spawn_binary(&data, &toml, &[]);
    wait_up(&client, &base).await;
    for id in &ids {
        let v = wait_status(&client, &base, id, &["done", "failed"], Duration::from_secs(90)).await;
        assert_eq!(v["status"], "done", "{v}");
    }
    let first: Value = client.get(format!("{base}/api/scenes/{}", ids[0])).send().await.unwrap().json().await.unwrap();
    assert_eq!(first["attempts"], 2, "the interrupted job ran again");
    let events = parse_sse(
        &client.get(format!("{base}/api/scenes/{}/events", ids[0])).send().await.unwrap().text().await.unwrap(),
    );
    assert!(events.iter().any(|e| e.event == "resumed"));
    let seg = first["document"]["stages"].as_array().unwrap().iter().find(|s| s["stage"] == "segment").unwrap().clone();
    assert_eq!(seg["implementation"], "onnx:isnet");
    child.kill().unwrap();
    child.wait().unwrap();
    let _ = std::fs::remove_dir_all(dir);
}
