//! Every route's answers against the served OpenAPI document, over real HTTP (loopback): a
//! client that records each call (route template, method, status, body) drives a whole session
//! (upload, progress, the finished scene, pose and name edits, a stage re-run, an instance add,
//! a user mesh, a texture proposal with accept and revert, a settle with its revert, delete and
//! restore, cancels and the errors of bad requests); each JSON answer is validated with a JSON
//! Schema validator against the schema the document gives for that route, method and status,
//! and each SSE event's data against `JobEvent`. Every documented route and method must have been called.

#![allow(clippy::unwrap_used, clippy::expect_used)] // tests: a failed unwrap is a failed test

mod common;

use std::collections::BTreeSet;
use std::time::Duration;

use common::*;
use reqwest::multipart::{Form, Part};
use reqwest::Method;
use serde_json::{json, Value};
use zeroscene::cli::serve;
use zeroscene::models::Models;

/// One answer: route template, method, status, content type and body.
struct Answer {
    template: String,
    method: Method,
    status: u16,
    content_type: String,
    body: Vec<u8>,
}

struct Recorder {
    client: reqwest::Client,
    base: String,
    answers: Vec<Answer>,
}

impl Recorder {
    /// Calls `template` with `args` put in for its `{params}` in order (a `?query` after the
    /// path is sent as is and recorded under the path alone).
    async fn call(&mut self, method: Method, template: &str, args: &[&str], body: Option<Body>) -> (u16, Value) {
        let mut path = template.to_owned();
        for a in args {
            let start = path.find('{').unwrap();
            let end = path[start..].find('}').unwrap() + start;
            path.replace_range(start..=end, a);
        }
        let mut req = self.client.request(method.clone(), format!("{}{path}", self.base));
        req = match body {
            Some(Body::Json(v)) => req.json(&v),
            Some(Body::Form(f)) => req.multipart(f),
            None => req,
        };
        let r = req.send().await.unwrap();
        let status = r.status().as_u16();
        let content_type = r.headers().get("content-type").and_then(|v| v.to_str().ok()).unwrap_or_default().to_owned();
        let body = r.bytes().await.unwrap().to_vec();
        let json = serde_json::from_slice(&body).unwrap_or(Value::Null);
        let template = template.split('?').next().unwrap_or(template).to_owned();
        self.answers.push(Answer { template, method, status, content_type, body });
        (status, json)
    }

    async fn wait(&mut self, template: &str, args: &[&str], want: &[&str]) -> Value {
        let start = std::time::Instant::now();
        loop {
            let (_, v) = self.call(Method::GET, template, args, None).await;
            if want.contains(&v["status"].as_str().unwrap_or("")) {
                return v;
            }
            assert!(start.elapsed() < Duration::from_secs(180), "timed out waiting for {want:?}: {v}");
            tokio::time::sleep(Duration::from_millis(100)).await;
        }
    }
}

enum Body {
    Json(Value),
    Form(Form),
}

/// A validator for the schema at `schema` (with `$ref`s into the document's components).
fn validator(doc: &Value, schema: &Value) -> jsonschema::Validator {
    let root = json!({ "$schema": "https://json-schema.org/draft/2020-12/schema", "components": doc["components"], "allOf": [schema] });
    jsonschema::draft202012::new(&root).unwrap_or_else(|e| panic!("schema {schema} does not compile: {e}"))
}

fn check(doc: &Value, schema: &Value, value: &Value, what: &str) {
    let v = validator(doc, schema);
    let errors: Vec<String> = v.iter_errors(value).map(|e| format!("{} at {}", e, e.instance_path())).take(5).collect();
    assert!(
        errors.is_empty(),
        "{what}: the answer does not match its documented schema: {errors:?}\n{}",
        serde_json::to_string(value).unwrap().chars().take(600).collect::<String>()
    );
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn every_answer_matches_the_openapi_document() {
    let dir = temp_dir("openapi-contract");
    let server = serve::start(&serve_args(dir.clone(), 1), Some(Models::embedded())).await.unwrap();
    let mut r = Recorder { client: client(), base: format!("http://{}", server.addr), answers: Vec::new() };

    let (_, doc) = r.call(Method::GET, "/api/openapi.json", &[], None).await;
    r.call(Method::GET, "/api/health", &[], None).await;
    r.call(Method::GET, "/api/models", &[], None).await;

    // A scene: upload, poll, stream.
    let (w, h) = (96, 64);
    let form = Form::new()
        .part("photo", Part::bytes(two_objects_png(w, h)).file_name("p.png"))
        .part("depth", Part::bytes(two_objects_depth(w, h)).file_name("d.png"))
        .text("depth_scale", "0.001")
        .text("intrinsics", "90,90,48,32");
    let (status, created) = r.call(Method::POST, "/api/scenes", &[], Some(Body::Form(form))).await;
    assert_eq!(status, 201, "{created}");
    let id = created["id"].as_str().unwrap().to_owned();
    let done = r.wait("/api/scenes/{id}", &[&id], &["done", "failed"]).await;
    assert_eq!(done["status"], "done", "{}", done["error"]);
    let objects: Vec<String> = done["document"]["instances"]
        .as_array()
        .unwrap()
        .iter()
        .map(|i| i["object"].as_str().unwrap().to_owned())
        .collect();
    assert!(objects.len() >= 2, "the two-object photo gives two objects: {objects:?}");
    let (a, b) = (objects[0].clone(), objects[1].clone());
    for name in ["photo.png", "mask.png", "depth.png", "points.ply", "scene.glb"] {
        let (s, _) = r.call(Method::GET, "/api/scenes/{id}/assets/{name}", &[&id, name], None).await;
        assert_eq!(s, 200, "{name}");
    }
    r.call(Method::GET, "/api/scenes/{id}/scene.glb", &[&id], None).await;
    for (format, want) in [("mjcf", 200), ("urdf", 200), ("obj", 400)] {
        let (s, _) = r.call(Method::GET, &format!("/api/scenes/{{id}}/export?format={format}"), &[&id], None).await;
        assert_eq!(s, want, "export {format}");
    }
    r.call(Method::GET, "/api/scenes/{id}/objects/{object}/object.glb", &[&id, &a], None).await;

    // Synchronous edits.
    let pose = done["document"]["scene"]["assets"].as_array().unwrap().iter().find(|x| x["id"] == a.as_str()).unwrap()
        ["camera_from_object"]
        .clone();
    r.call(
        Method::PATCH,
        "/api/scenes/{id}/objects/{object}",
        &[&id, &a],
        Some(Body::Json(json!({"camera_from_object": pose, "name": "box a"}))),
    )
    .await;
    r.call(Method::PATCH, "/api/scenes/{id}/objects/{object}", &[&id, &a], Some(Body::Json(json!({"nam": "typo"}))))
        .await;

    // Edit jobs: a stage re-run, an instance add, a user mesh, a texture proposal.
    let (s, q) =
        r.call(Method::POST, "/api/scenes/{id}/objects/{object}/stages/{stage}", &[&id, &a, "layout"], None).await;
    assert_eq!(s, 202, "{q}");
    let layout_edit = q["edit"].as_str().unwrap().to_owned();
    r.wait("/api/scenes/{id}/edits/{edit}", &[&id, &layout_edit], &["done", "failed"]).await;
    r.call(Method::POST, "/api/scenes/{id}/objects/{object}/stages/{stage}", &[&id, &a, "decode"], None).await;
    r.call(
        Method::POST,
        "/api/scenes/{id}/instances",
        &[&id],
        Some(Body::Json(json!({"op": "add", "box": [2, 2, 20, 20]}))),
    )
    .await;
    r.call(
        Method::POST,
        "/api/scenes/{id}/instances",
        &[&id],
        Some(Body::Json(json!({"op": "merge", "objects": [a.clone()]}))),
    )
    .await;
    let (s, q) = r
        .call(
            Method::POST,
            "/api/scenes/{id}/instances",
            &[&id],
            Some(Body::Json(json!({"op": "merge", "objects": [a.clone(), b.clone()]}))),
        )
        .await;
    assert_eq!(s, 202, "{q}");
    let merge_edit = q["edit"].as_str().unwrap().to_owned();
    r.wait("/api/scenes/{id}/edits/{edit}", &[&id, &merge_edit], &["done", "failed"]).await;
    let (_, scene) = r.call(Method::GET, "/api/scenes/{id}", &[&id], None).await;
    let object = scene["document"]["instances"][0]["object"].as_str().unwrap().to_owned();
    let cube = "v 0 0 0\nv 1 0 0\nv 0 1 0\nv 0 0 1\nf 1 3 2\nf 1 2 4\nf 1 4 3\nf 2 3 4\n";
    let form = Form::new().part("mesh", Part::bytes(cube.as_bytes().to_vec()).file_name("m.obj"));
    let (s, q) =
        r.call(Method::PUT, "/api/scenes/{id}/objects/{object}/mesh", &[&id, &object], Some(Body::Form(form))).await;
    assert_eq!(s, 202, "{q}");
    let mesh_edit = q["edit"].as_str().unwrap().to_owned();
    r.wait("/api/scenes/{id}/edits/{edit}", &[&id, &mesh_edit], &["done", "failed"]).await;
    let (s, q) = r
        .call(
            Method::POST,
            "/api/scenes/{id}/objects/{object}/texture",
            &[&id, &object],
            Some(Body::Json(json!({"prompt": "red brick", "views": 2, "texture_size": 64}))),
        )
        .await;
    assert_eq!(s, 202, "{q}");
    let tex = q["edit"].as_str().unwrap().to_owned();
    let row = r.wait("/api/scenes/{id}/edits/{edit}", &[&id, &tex], &["done", "failed"]).await;
    assert_eq!(row["status"], "done", "{row}");
    r.call(Method::GET, "/api/scenes/{id}/edits/{edit}/files/{name}", &[&id, &tex, "base_color.png"], None).await;
    r.call(Method::GET, "/api/scenes/{id}/edits/{edit}/files/{name}", &[&id, &tex, "nothing.png"], None).await;
    r.call(Method::POST, "/api/scenes/{id}/edits/{edit}/accept", &[&id, &tex], None).await;
    r.call(Method::POST, "/api/scenes/{id}/edits/{edit}/accept", &[&id, &tex], None).await;
    r.call(Method::POST, "/api/scenes/{id}/edits/{edit}/revert", &[&id, &tex], None).await;
    r.call(Method::POST, "/api/scenes/{id}/edits/{edit}/cancel", &[&id, &tex], None).await;
    r.call(Method::DELETE, "/api/scenes/{id}/edits/{edit}", &[&id, &tex], None).await;

    // Settle (physics) as an edit job, its row with the settle result, its revert (twice: 409);
    // bad JSON, an unknown object, a plane to settle.
    let (s, q) = r
        .call(
            Method::POST,
            "/api/scenes/{id}/settle",
            &[&id],
            Some(Body::Json(json!({"objects": null, "supports": {object.clone(): null}}))),
        )
        .await;
    assert_eq!(s, 202, "{q}");
    let settle_edit = q["edit"].as_str().unwrap().to_owned();
    let row = r.wait("/api/scenes/{id}/edits/{edit}", &[&id, &settle_edit], &["done", "failed"]).await;
    assert_eq!(row["status"], "done", "{row}");
    assert!(row["result"]["physics"]["objects"].is_array(), "{row}");
    r.call(Method::POST, "/api/scenes/{id}/edits/{edit}/revert", &[&id, &settle_edit], None).await;
    r.call(Method::POST, "/api/scenes/{id}/edits/{edit}/revert", &[&id, &settle_edit], None).await;
    r.call(Method::POST, "/api/scenes/{id}/settle", &[&id], Some(Body::Json(json!({"objects": "all"})))).await;
    r.call(Method::POST, "/api/scenes/{id}/settle", &[&id], Some(Body::Json(json!({"objects": ["object-999"]})))).await;
    let plane = scene["document"]["scene"]["assets"]
        .as_array()
        .unwrap()
        .iter()
        .find(|a| a["kind"] == "background")
        .map(|a| a["id"].as_str().unwrap().to_owned());
    if let Some(plane) = plane {
        r.call(Method::POST, "/api/scenes/{id}/settle", &[&id], Some(Body::Json(json!({"objects": [plane]})))).await;
    }

    // Delete and restore; cancels of a finished scene; unknown things.
    r.call(Method::DELETE, "/api/scenes/{id}/objects/{object}", &[&id, &object], None).await;
    r.call(Method::POST, "/api/scenes/{id}/objects/{object}/restore", &[&id, &object], None).await;
    r.call(Method::POST, "/api/scenes/{id}/objects/{object}/restore", &[&id, &object], None).await;
    r.call(Method::POST, "/api/scenes/{id}/cancel", &[&id], None).await;
    r.call(Method::DELETE, "/api/scenes/{id}", &[&id], None).await;
    let nobody = "0123456789abcdef0123456789abcdef";
    r.call(Method::GET, "/api/scenes/{id}", &[nobody], None).await;
    r.call(Method::GET, "/api/scenes/{id}/edits/{edit}", &[&id, nobody], None).await;
    r.call(Method::GET, "/api/scenes/{id}/events", &[nobody], None).await;
    let form = Form::new().part("photo", Part::bytes(b"not an image".to_vec()).file_name("x.png"));
    r.call(Method::POST, "/api/scenes", &[], Some(Body::Form(form))).await;

    // The event stream: every event's data is a JobEvent.
    let (s, _) = r.call(Method::GET, "/api/scenes/{id}/events", &[&id], None).await;
    assert_eq!(s, 200);
    let stream = String::from_utf8(r.answers.last().unwrap().body.clone()).unwrap();
    let events = parse_sse(&stream);
    assert!(
        events.iter().any(|e| e.event == "progress")
            && events.iter().any(|e| e.event == "edit")
            && events.iter().any(|e| e.event == "status"),
        "{stream}"
    );
    for e in &events {
        check(&doc, &json!({ "$ref": "#/components/schemas/JobEvent" }), &e.data, &format!("SSE event {}", e.event));
        assert_eq!(e.data["type"], e.event.as_str(), "the SSE event name is the data's type");
    }

    // Each answer against its documented schema.
    let mut called = BTreeSet::new();
    for ans in &r.answers {
        let m = ans.method.as_str().to_ascii_lowercase();
        let op = &doc["paths"][&ans.template][&m];
        assert!(op.is_object(), "{m} {} is not documented", ans.template);
        called.insert((ans.template.clone(), m.clone()));
        let response = &op["responses"][ans.status.to_string()];
        assert!(
            response.is_object(),
            "{m} {} answered {}, which is not documented: {}",
            ans.template,
            ans.status,
            String::from_utf8_lossy(&ans.body).chars().take(300).collect::<String>()
        );
        if ans.content_type.starts_with("application/json") {
            let schema = &response["content"]["application/json"]["schema"];
            assert!(schema.is_object(), "{m} {} {}: a JSON answer with no documented schema", ans.template, ans.status);
            let body: Value = serde_json::from_slice(&ans.body).unwrap();
            check(&doc, schema, &body, &format!("{m} {} {}", ans.template, ans.status));
        }
    }
    let mut missing = Vec::new();
    for (path, item) in doc["paths"].as_object().unwrap() {
        for (method, _) in item.as_object().unwrap().iter().filter(|(k, _)| *k != "parameters") {
            if !called.contains(&(path.clone(), method.clone())) {
                missing.push(format!("{method} {path}"));
            }
        }
    }
    assert!(missing.is_empty(), "documented but never called: {missing:?}");
    server.stop().await;
}
