//! The scene-edit API over real HTTP (loopback): pose/name PATCH and DELETE (scene.glb follows),
//! per-object stage re-runs as edit jobs with their SSE `edit` events in order, instance add /
//! split / merge (ids never reused), user mesh upload, texture propose -> accept -> revert,
//! cancellation, restart survival of an edit (a real process killed with SIGKILL), restore of a
//! deleted object (also after a restart), and a 4xx for every bad request.
//!
//! Over 700 lines: one server session per test drives many edits in order (each step depends on
//! the scene the previous ones left); splitting it would repeat the scene set-up per file.

#![allow(clippy::unwrap_used, clippy::expect_used)] // tests: a failed unwrap is a failed test

mod common;

use std::sync::Arc;
use std::time::Duration;

use common::*;
use reqwest::multipart::{Form, Part};
use serde_json::{json, Value};
use zeroscene::cli::serve;
use zeroscene::models::{embedded, ModelError, Models, Segmenter};

struct Slow(Duration);

impl Segmenter for Slow {
    fn implementation(&self) -> String {
        "embedded:border-contrast".to_owned()
    }
    fn segment(&self, image: &image::RgbImage) -> Result<image::GrayImage, ModelError> {
        // Only box crops (smaller than the photo) are slow: the scene job itself is quick.
        if image.width() < 96 {
            std::thread::sleep(self.0);
        }
        embedded::BorderContrastSegmenter::default().segment(image)
    }
}

async fn wait_scene(client: &reqwest::Client, base: &str, id: &str, want: &[&str]) -> Value {
    wait_for_status(client, format!("{base}/api/scenes/{id}"), want, Duration::from_secs(120)).await
}

async fn wait_edit(client: &reqwest::Client, base: &str, id: &str, edit: &str, want: &[&str]) -> Value {
    wait_for_status(client, format!("{base}/api/scenes/{id}/edits/{edit}"), want, Duration::from_secs(180)).await
}

async fn create_scene(client: &reqwest::Client, base: &str) -> (String, Value) {
    let (id, v) = create_two_object_scene(client, base, Duration::from_secs(120)).await;
    (id, v["document"].clone())
}

async fn post_edit(client: &reqwest::Client, url: String, body: Option<Value>) -> String {
    let req = client.post(url);
    let req = match body {
        Some(b) => req.json(&b),
        None => req,
    };
    let r = req.send().await.unwrap();
    assert_eq!(r.status(), 202);
    let v: Value = r.json().await.unwrap();
    assert_eq!(v["status"], "queued");
    v["edit"].as_str().unwrap().to_owned()
}

fn object_ids(doc: &Value) -> Vec<String> {
    doc["instances"].as_array().unwrap().iter().map(|i| i["object"].as_str().unwrap().to_owned()).collect()
}

fn asset<'a>(doc: &'a Value, object: &str) -> Option<&'a Value> {
    doc["scene"]["assets"].as_array().unwrap().iter().find(|a| a["id"] == object)
}

/// The JSON chunk of a GLB.
fn glb_json(glb: &[u8]) -> Value {
    assert!(glb.starts_with(b"glTF"));
    let len = u32::from_le_bytes(glb[12..16].try_into().unwrap()) as usize;
    serde_json::from_slice(&glb[20..20 + len]).unwrap()
}

/// The GLB node and material of a scene object (by its extras id).
fn glb_object(gltf: &Value, object: &str) -> Option<(Value, Value)> {
    let node = gltf["nodes"].as_array()?.iter().find(|n| n["extras"]["zeroscene"]["id"] == object)?.clone();
    let mesh = &gltf["meshes"][node["mesh"].as_u64()? as usize];
    let material = gltf["materials"][mesh["primitives"][0]["material"].as_u64()? as usize].clone();
    Some((node, material))
}

async fn scene_glb(client: &reqwest::Client, base: &str, id: &str) -> Value {
    let r = client.get(format!("{base}/api/scenes/{id}/scene.glb")).send().await.unwrap();
    assert_eq!(r.status(), 200);
    glb_json(&r.bytes().await.unwrap())
}

/// The `edit` events of one edit, from a full replay of the scene's stream (which ends once no
/// edit is active).
async fn edit_events(client: &reqwest::Client, base: &str, id: &str, edit: &str) -> Vec<Value> {
    let body = client.get(format!("{base}/api/scenes/{id}/events")).send().await.unwrap().text().await.unwrap();
    parse_sse(&body).into_iter().filter(|e| e.event == "edit" && e.data["edit"] == edit).map(|e| e.data).collect()
}

fn check_event_shape(events: &[Value], kind: &str) {
    assert!(events.len() >= 3, "{events:?}");
    for e in events {
        for key in ["type", "edit", "kind", "status", "stage", "fraction", "message", "implementation", "file"] {
            assert!(e.get(key).is_some(), "event without `{key}`: {e}");
        }
        assert_eq!(e["type"], "edit");
        assert_eq!(e["kind"], kind);
    }
    let statuses: Vec<&str> = events.iter().map(|e| e["status"].as_str().unwrap()).collect();
    assert_eq!(statuses.first(), Some(&"queued"), "{statuses:?}");
    assert_eq!(statuses.get(1), Some(&"running"), "{statuses:?}");
    assert_eq!(statuses.last(), Some(&"done"), "{statuses:?}");
    assert!(statuses[1..statuses.len() - 1].iter().all(|s| *s == "running"), "{statuses:?}");
    let fractions: Vec<f64> = events[1..].iter().map(|e| e["fraction"].as_f64().unwrap()).collect();
    assert!(fractions.windows(2).all(|p| p[1] >= p[0] - 1e-6), "fractions decrease: {fractions:?}");
}

const CUBE_OBJ: &str = "v -1 -1 -1\nv 1 -1 -1\nv 1 1 -1\nv -1 1 -1\nv -1 -1 1\nv 1 -1 1\nv 1 1 1\nv -1 1 1\n\
f 1 3 2\nf 1 4 3\nf 5 6 7\nf 5 7 8\nf 1 2 6\nf 1 6 5\nf 2 3 7\nf 2 7 6\nf 3 4 8\nf 3 8 7\nf 4 1 5\nf 4 5 8\n";

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn pose_stage_instance_mesh_and_texture_edits() {
    let dir = temp_dir("api-edits");
    let server = serve::start(&serve_args(dir.clone(), 1), Some(Models::embedded())).await.unwrap();
    let base = format!("http://{}", server.addr);
    let client = client();
    let (id, doc) = create_scene(&client, &base).await;
    let objects = object_ids(&doc);
    assert!(!objects.is_empty(), "{}", doc["instances"]);
    let first = objects[0].clone();
    let scenes = format!("{base}/api/scenes/{id}");

    // PATCH: the pose and name are saved and scene.glb follows.
    let mut pose = asset(&doc, &first).unwrap()["camera_from_object"].clone();
    pose["translation"] = json!([0.05, -0.02, 1.3]);
    let r = client
        .patch(format!("{scenes}/objects/{first}"))
        .json(&json!({"camera_from_object": pose, "name": "my red box"}))
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), 200);
    let v: Value = r.json().await.unwrap();
    assert_eq!(v["id"], id.as_str());
    let a = asset(&v["document"], &first).unwrap();
    let close = |t: &Value, want: [f64; 3]| (0..3).all(|k| (t[k].as_f64().unwrap() - want[k]).abs() < 1e-5);
    assert!(close(&a["camera_from_object"]["translation"], [0.05, -0.02, 1.3]), "{a}");
    assert_eq!(a["name"], "my red box");
    let gltf = scene_glb(&client, &base, &id).await;
    let (node, _) = glb_object(&gltf, &first).unwrap();
    assert_eq!(node["name"], "my red box");
    let rows = &node["extras"]["zeroscene"]["camera_from_object"];
    for (k, want) in [0.05, -0.02, 1.3].into_iter().enumerate() {
        assert!((rows[k][3].as_f64().unwrap() - want).abs() < 1e-5, "{rows}");
    }
    let stored = get_json(&client, scenes.clone()).await;
    assert_eq!(asset(&stored["document"], &first).unwrap()["name"], "my red box");
    // PATCH refusals.
    expect_error(
        client.patch(format!("{scenes}/objects/object-999")).json(&json!({"name": "x"})).send().await.unwrap(),
        404,
        "unknown_object",
    )
    .await;
    expect_error(
        client.patch(format!("{scenes}/objects/{first}")).body("{not json").send().await.unwrap(),
        400,
        "bad_json",
    )
    .await;
    expect_error(
        client.patch(format!("{scenes}/objects/{first}")).json(&json!({})).send().await.unwrap(),
        400,
        "bad_json",
    )
    .await;
    expect_error(
        client.patch(format!("{scenes}/objects/{first}")).json(&json!({"colour": 1})).send().await.unwrap(),
        400,
        "bad_json",
    )
    .await;
    let mut bad = pose.clone();
    bad["scale"] = json!(-1.0);
    expect_error(
        client
            .patch(format!("{scenes}/objects/{first}"))
            .json(&json!({"camera_from_object": bad}))
            .send()
            .await
            .unwrap(),
        400,
        "bad_pose",
    )
    .await;
    expect_error(
        client
            .patch(format!("{base}/api/scenes/0123456789abcdef0123456789abcdef/objects/{first}"))
            .json(&json!({"name": "x"}))
            .send()
            .await
            .unwrap(),
        404,
        "unknown_scene",
    )
    .await;

    // Stage re-runs: layout for one object, as an edit job with its events in order.
    let edit = post_edit(&client, format!("{scenes}/objects/{first}/stages/layout"), None).await;
    let row = wait_edit(&client, &base, &id, &edit, &["done", "failed"]).await;
    assert_eq!(row["status"], "done", "{row}");
    assert_eq!((row["kind"].as_str(), row["edit"].as_str()), (Some("layout"), Some(edit.as_str())));
    let events = edit_events(&client, &base, &id, &edit).await;
    check_event_shape(&events, "layout");
    // The scene's own status events: its job, then running again for the edit and done at the
    // end (the last event of the stream).
    let all = parse_sse(&client.get(format!("{scenes}/events")).send().await.unwrap().text().await.unwrap());
    let statuses: Vec<&str> =
        all.iter().filter(|e| e.event == "status").map(|e| e.data["status"].as_str().unwrap()).collect();
    assert_eq!(statuses, ["queued", "running", "done", "running", "done"]);
    assert_eq!(
        (all.last().unwrap().event.as_str(), all.last().unwrap().data["status"].as_str()),
        ("status", Some("done"))
    );
    assert!(
        events
            .iter()
            .any(|e| e["stage"] == "layout"
                && e["implementation"].as_str().is_some_and(|i| i.starts_with("core:layout"))),
        "{events:?}"
    );
    let after = wait_scene(&client, &base, &id, &["done"]).await;
    assert!(after["edits"].as_array().unwrap().iter().any(|e| e["edit"] == edit.as_str() && e["status"] == "done"));
    // Layout moved the object back onto its points (away from the hand-set pose).
    assert!(!close(
        &asset(&after["document"], &first).unwrap()["camera_from_object"]["translation"],
        [0.05, -0.02, 1.3]
    ));
    // `events_after` skips the history: the stream then starts with this edit.
    let r: Value =
        client.post(format!("{scenes}/objects/{first}/stages/meshes")).send().await.unwrap().json().await.unwrap();
    let (edit, seen) = (r["edit"].as_str().unwrap().to_owned(), r["events_after"].as_i64().unwrap());
    assert_eq!(wait_edit(&client, &base, &id, &edit, &["done", "failed"]).await["status"], "done");
    let tail =
        parse_sse(&client.get(format!("{scenes}/events?after={seen}")).send().await.unwrap().text().await.unwrap());
    assert_eq!(
        tail.first().map(|e| (e.event.as_str(), e.data["status"].as_str())),
        Some(("status", Some("running"))),
        "{tail:?}"
    );
    assert!(tail.iter().all(|e| e.id.unwrap() > seen));
    assert_eq!(tail[1].data["edit"], edit.as_str());
    assert_eq!(tail.last().unwrap().data["status"], "done");
    let edit = post_edit(&client, format!("{scenes}/objects/{first}/stages/instances"), None).await;
    assert_eq!(wait_edit(&client, &base, &id, &edit, &["done", "failed"]).await["status"], "done");
    // Stage refusals.
    expect_error(
        client.post(format!("{scenes}/objects/{first}/stages/decode")).send().await.unwrap(),
        422,
        "stage_per_scene",
    )
    .await;
    expect_error(
        client.post(format!("{scenes}/objects/{first}/stages/background")).send().await.unwrap(),
        422,
        "stage_per_scene",
    )
    .await;
    expect_error(
        client.post(format!("{scenes}/objects/{first}/stages/nonsense")).send().await.unwrap(),
        404,
        "unknown_stage",
    )
    .await;
    expect_error(
        client.post(format!("{scenes}/objects/object-999/stages/layout")).send().await.unwrap(),
        404,
        "unknown_object",
    )
    .await;
    if let Some(plane) = doc["scene"]["assets"].as_array().unwrap().iter().find(|a| a["kind"] == "background") {
        let plane = plane["id"].as_str().unwrap();
        expect_error(
            client.post(format!("{scenes}/objects/{plane}/stages/meshes")).send().await.unwrap(),
            422,
            "not_foreground",
        )
        .await;
    }

    // Instances: merge everything into one, split it in two, delete one piece, add it back by box.
    let doc = get_json(&client, scenes.clone()).await["document"].clone();
    let mut ids = object_ids(&doc);
    let max_id =
        |ids: &[String]| ids.iter().map(|o| o.trim_start_matches("object-").parse::<u32>().unwrap()).max().unwrap();
    let mut highest = max_id(&ids);
    expect_error(
        client
            .post(format!("{scenes}/instances"))
            .json(&json!({"op": "merge", "objects": [first]}))
            .send()
            .await
            .unwrap(),
        400,
        "too_few_objects",
    )
    .await;
    expect_error(
        client
            .post(format!("{scenes}/instances"))
            .json(&json!({"op": "merge", "objects": [first, "object-999"]}))
            .send()
            .await
            .unwrap(),
        404,
        "unknown_object",
    )
    .await;
    expect_error(
        client.post(format!("{scenes}/instances")).json(&json!({"op": "explode"})).send().await.unwrap(),
        400,
        "bad_json",
    )
    .await;
    expect_error(client.post(format!("{scenes}/instances")).body("[1,2").send().await.unwrap(), 400, "bad_json").await;
    if ids.len() >= 2 {
        let edit =
            post_edit(&client, format!("{scenes}/instances"), Some(json!({"op": "merge", "objects": ids}))).await;
        let row = wait_edit(&client, &base, &id, &edit, &["done", "failed"]).await;
        assert_eq!(row["status"], "done", "{row}");
        assert_eq!(row["kind"], "merge_instances");
        let doc = get_json(&client, scenes.clone()).await["document"].clone();
        assert_eq!(object_ids(&doc), vec![ids[0].clone()]);
        for gone in &ids[1..] {
            assert!(asset(&doc, gone).is_none(), "{gone} still has an asset");
        }
        ids = object_ids(&doc);
    }
    let whole = ids[0].clone();
    // The two rectangles' centres (photo 96x64: red x 24..48, green x 48..72, y 21..42).
    let (red, green) = ([34.0, 31.0], [60.0, 31.0]);
    expect_error(
        client
            .post(format!("{scenes}/instances"))
            .json(&json!({"op": "split", "object": whole, "points": [red]}))
            .send()
            .await
            .unwrap(),
        400,
        "bad_points",
    )
    .await;
    expect_error(
        client
            .post(format!("{scenes}/instances"))
            .json(&json!({"op": "split", "object": whole, "points": [red, [2.0, 2.0]]}))
            .send()
            .await
            .unwrap(),
        400,
        "bad_points",
    )
    .await;
    let edit = post_edit(
        &client,
        format!("{scenes}/instances"),
        Some(json!({"op": "split", "object": whole, "points": [red, green]})),
    )
    .await;
    let row = wait_edit(&client, &base, &id, &edit, &["done", "failed"]).await;
    assert_eq!(row["status"], "done", "{row}");
    let doc = get_json(&client, scenes.clone()).await["document"].clone();
    let after_split = object_ids(&doc);
    assert_eq!(after_split.len(), 2, "{after_split:?}");
    let piece = after_split.iter().find(|o| **o != whole).unwrap().clone();
    assert_eq!(max_id(&after_split), highest + 1, "a split piece reused an old id: {after_split:?}");
    highest += 1;
    assert_eq!(row["result"]["new_objects"], json!([piece]));
    let green_box =
        doc["instances"].as_array().unwrap().iter().find(|i| i["object"] == piece.as_str()).unwrap()["bbox"].clone();
    assert!(green_box[0].as_u64().unwrap() >= 44, "the green piece is {green_box}");
    // DELETE the piece; the id stays used.
    let r = client.delete(format!("{scenes}/objects/{piece}")).send().await.unwrap();
    assert_eq!(r.status(), 200);
    let v: Value = r.json().await.unwrap();
    assert!(asset(&v["document"], &piece).is_none());
    assert!(!object_ids(&v["document"]).contains(&piece));
    assert!(glb_object(&scene_glb(&client, &base, &id).await, &piece).is_none(), "scene.glb still has {piece}");
    expect_error(client.delete(format!("{scenes}/objects/{piece}")).send().await.unwrap(), 404, "unknown_object").await;
    // Add it back with a box around the green rectangle.
    for bad in [json!([50, 10, 40, 30]), json!([0, 0, 97, 10]), json!([-1, 0, 10, 10]), json!([1, 2, 3])] {
        let r =
            client.post(format!("{scenes}/instances")).json(&json!({"op": "add", "box": bad})).send().await.unwrap();
        assert_eq!(r.status(), 400, "{bad}");
    }
    let edit =
        post_edit(&client, format!("{scenes}/instances"), Some(json!({"op": "add", "box": [44, 14, 80, 50]}))).await;
    let row = wait_edit(&client, &base, &id, &edit, &["done", "failed"]).await;
    assert_eq!(row["status"], "done", "{row}");
    let added = format!("object-{}", highest + 1);
    assert_eq!(row["result"]["new_objects"], json!([added]));
    let doc = get_json(&client, scenes.clone()).await["document"].clone();
    assert!(asset(&doc, &added).is_some_and(|a| a["kind"] == "foreground"), "{added} has no asset");
    // points.ply's instance ids follow the edit: the new object's label has target points.
    let label = asset(&doc, &added).and_then(|a| a["label"].as_u64()).expect("added object has a label");
    let ply = client.get(format!("{scenes}/assets/points.ply")).send().await.unwrap().bytes().await.unwrap();
    let body = ply.windows(11).position(|w| w == b"end_header\n").unwrap() + 11;
    assert!(std::str::from_utf8(&ply[..body]).unwrap().contains("property ushort instance"));
    let with_label =
        ply[body..].chunks_exact(18).filter(|r| u64::from(u16::from_le_bytes([r[16], r[17]])) == label).count();
    assert!(with_label > 50, "{with_label} points.ply points carry the new label {label}");
    let events = edit_events(&client, &base, &id, &edit).await;
    check_event_shape(&events, "add_instance");
    assert!(events.iter().any(|e| e["stage"] == "instances" && e["implementation"] == "embedded:border-contrast"));

    // User mesh upload.
    let mesh_url = format!("{scenes}/objects/{added}/mesh");
    let put = |part: Part| client.put(mesh_url.clone()).multipart(Form::new().part("mesh", part)).send();
    let edit = {
        let r = put(Part::bytes(CUBE_OBJ.as_bytes().to_vec()).file_name("cube.png")).await.unwrap();
        assert_eq!(r.status(), 202);
        r.json::<Value>().await.unwrap()["edit"].as_str().unwrap().to_owned()
    };
    let row = wait_edit(&client, &base, &id, &edit, &["done", "failed"]).await;
    assert_eq!(row["status"], "done", "{row}");
    let doc = get_json(&client, scenes.clone()).await["document"].clone();
    let inst = doc["instances"].as_array().unwrap().iter().find(|i| i["object"] == added.as_str()).unwrap();
    assert_eq!(inst["mesh"], "user:upload");
    assert_eq!(asset(&doc, &added).unwrap()["mesh"]["positions"].as_array().unwrap().len(), 8);
    expect_error(put(Part::bytes(two_objects_png(8, 8)).file_name("m.obj")).await.unwrap(), 415, "unsupported_type")
        .await;
    expect_error(put(Part::bytes(b"1 2 3\n4 5 6\n".to_vec())).await.unwrap(), 415, "unsupported_type").await;
    expect_error(put(Part::bytes(b"v 0 0 0\nv 1 0 0\nf 1 2 7\n".to_vec())).await.unwrap(), 422, "bad_mesh").await;
    // Over the upload limit: the server answers 413 before reading it all (see send_multipart_raw).
    let big = format!("{CUBE_OBJ}{}", "# padding\n".repeat(120_000));
    let url = mesh_url.clone();
    let (status, v) = tokio::task::spawn_blocking(move || {
        send_multipart_raw("PUT", &url, &[RawPart { name: "mesh", file_name: Some("mesh.obj"), bytes: big.as_bytes() }])
    })
    .await
    .unwrap();
    assert_eq!((status, v["code"].as_str()), (413, Some("too_large")), "{v}");
    let r = client.put(mesh_url.clone()).multipart(Form::new().text("photo", "x")).send().await.unwrap();
    expect_error(r, 400, "unknown_field").await;
    expect_error(
        client
            .put(format!("{scenes}/objects/object-999/mesh"))
            .multipart(Form::new().part("mesh", Part::bytes(CUBE_OBJ.as_bytes().to_vec())))
            .send()
            .await
            .unwrap(),
        404,
        "unknown_object",
    )
    .await;

    // Texture: propose -> files -> accept (scene.glb gets the three maps) -> revert.
    let tex_url = format!("{scenes}/objects/{whole}/texture");
    expect_error(
        client.post(tex_url.clone()).json(&json!({"prompt": "  "})).send().await.unwrap(),
        422,
        "bad_texture_params",
    )
    .await;
    expect_error(
        client.post(tex_url.clone()).json(&json!({"prompt": "x", "views": 0})).send().await.unwrap(),
        422,
        "bad_texture_params",
    )
    .await;
    expect_error(client.post(tex_url.clone()).body("prompt=x").send().await.unwrap(), 400, "bad_json").await;
    expect_error(
        client.post(format!("{scenes}/objects/object-999/texture")).json(&json!({"prompt": "x"})).send().await.unwrap(),
        404,
        "unknown_object",
    )
    .await;
    let before_mesh = asset(&get_json(&client, scenes.clone()).await["document"], &whole).unwrap()["mesh"].clone();
    let edit = post_edit(
        &client,
        tex_url.clone(),
        Some(json!({"prompt": "red brick wall", "seed": 3, "views": 2, "texture_size": 64})),
    )
    .await;
    let row = wait_edit(&client, &base, &id, &edit, &["done", "failed"]).await;
    assert_eq!(row["status"], "done", "{row}");
    let result = &row["result"];
    assert_eq!((result["object"].as_str(), result["status"].as_str()), (Some(whole.as_str()), Some("proposed")));
    assert_eq!(result["views"].as_array().unwrap().len(), 2);
    let events = edit_events(&client, &base, &id, &edit).await;
    check_event_shape(&events, "texture");
    let files: Vec<&str> = events.iter().filter_map(|e| e["file"].as_str()).collect();
    assert!(files.contains(&"view-00.png") && files.contains(&"view-01.png"), "{files:?}");
    let files_url = format!("{scenes}/edits/{edit}/files");
    let r = client.get(format!("{files_url}/view-00.png")).send().await.unwrap();
    assert_eq!(
        (r.status().as_u16(), r.headers()["content-type"].to_str().unwrap().to_owned()),
        (200, "image/png".to_owned())
    );
    assert!(image::load_from_memory(&r.bytes().await.unwrap()).is_ok());
    for name in [
        result["maps"]["base_color"].as_str().unwrap(),
        result["maps"]["normal"].as_str().unwrap(),
        result["mesh"].as_str().unwrap(),
    ] {
        assert_eq!(client.get(format!("{files_url}/{name}")).send().await.unwrap().status(), 200, "{name}");
    }
    for name in ["proposed-mesh.json", "input-mesh.bin", "..%2F..%2Fscene.glb", "view-99.png", "VIEW-00.png"] {
        assert_eq!(client.get(format!("{files_url}/{name}")).send().await.unwrap().status(), 404, "{name}");
    }
    expect_error(
        client.get(format!("{scenes}/edits/0123456789abcdef0123456789abcdef")).send().await.unwrap(),
        404,
        "unknown_edit",
    )
    .await;
    // Still a proposal: the scene is unchanged.
    assert_eq!(asset(&get_json(&client, scenes.clone()).await["document"], &whole).unwrap()["mesh"], before_mesh);
    let r = client.post(format!("{scenes}/edits/{edit}/accept")).send().await.unwrap();
    assert_eq!(r.status(), 200);
    let gltf = scene_glb(&client, &base, &id).await;
    let (_, material) = glb_object(&gltf, &whole).unwrap();
    let pbr = &material["pbrMetallicRoughness"];
    assert!(
        pbr["baseColorTexture"].is_object()
            && pbr["metallicRoughnessTexture"].is_object()
            && material["normalTexture"].is_object(),
        "{material}"
    );
    assert_eq!(get_json(&client, format!("{scenes}/edits/{edit}")).await["result"]["status"], "accepted");
    expect_error(client.post(format!("{scenes}/edits/{edit}/accept")).send().await.unwrap(), 409, "conflict").await;
    let r = client.post(format!("{scenes}/edits/{edit}/revert")).send().await.unwrap();
    assert_eq!(r.status(), 200);
    let v: Value = r.json().await.unwrap();
    assert_eq!(asset(&v["document"], &whole).unwrap()["mesh"], before_mesh);
    let (_, material) = glb_object(&scene_glb(&client, &base, &id).await, &whole).unwrap();
    assert!(material.get("normalTexture").is_none(), "{material}");
    assert_eq!(get_json(&client, format!("{scenes}/edits/{edit}")).await["result"]["status"], "reverted");
    expect_error(client.post(format!("{scenes}/edits/{edit}/revert")).send().await.unwrap(), 409, "conflict").await;
    // Accept/revert of a non-texture edit.
    let layout_edit = after["edits"][0]["edit"].as_str().unwrap();
    expect_error(client.post(format!("{scenes}/edits/{layout_edit}/accept")).send().await.unwrap(), 409, "conflict")
        .await;

    // The OpenAPI document lists every edit route.
    let openapi = get_json(&client, format!("{base}/api/openapi.json")).await;
    for path in [
        "/api/scenes/{id}/objects/{object}",
        "/api/scenes/{id}/objects/{object}/stages/{stage}",
        "/api/scenes/{id}/objects/{object}/mesh",
        "/api/scenes/{id}/objects/{object}/texture",
        "/api/scenes/{id}/instances",
        "/api/scenes/{id}/edits/{edit}",
        "/api/scenes/{id}/edits/{edit}/files/{name}",
        "/api/scenes/{id}/edits/{edit}/accept",
        "/api/scenes/{id}/edits/{edit}/revert",
    ] {
        assert!(openapi["paths"].get(path).is_some(), "{path} missing from the OpenAPI document");
    }
    server.stop().await;
    let _ = std::fs::remove_dir_all(dir);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn edits_can_be_cancelled() {
    let dir = temp_dir("api-edit-cancel");
    let mut models = Models::embedded();
    models.segment = Arc::new(Slow(Duration::from_millis(2500)));
    let server = serve::start(&serve_args(dir.clone(), 1), Some(models)).await.unwrap();
    let base = format!("http://{}", server.addr);
    let client = client();
    let (id, doc) = create_scene(&client, &base).await;
    let scenes = format!("{base}/api/scenes/{id}");
    let before = object_ids(&doc);
    // An add by box runs the (slow) segmenter on the crop: cancel it while it runs.
    let edit =
        post_edit(&client, format!("{scenes}/instances"), Some(json!({"op": "add", "box": [0, 0, 30, 30]}))).await;
    wait_edit(&client, &base, &id, &edit, &["running"]).await;
    assert_eq!(
        get_json(&client, scenes.clone()).await["status"],
        "running",
        "a scene reads running while an edit runs"
    );
    let v: Value = client.post(format!("{scenes}/edits/{edit}/cancel")).send().await.unwrap().json().await.unwrap();
    assert_eq!((v["status"].as_str(), v["cancelled"].as_bool()), (Some("cancelled"), Some(true)));
    // A queued one is cancelled with the scene (DELETE /api/scenes/{id}).
    let second =
        post_edit(&client, format!("{scenes}/instances"), Some(json!({"op": "add", "box": [0, 0, 30, 30]}))).await;
    let v: Value = client.delete(scenes.clone()).send().await.unwrap().json().await.unwrap();
    assert_eq!(v["cancelled"], true);
    for e in [&edit, &second] {
        let row = wait_edit(&client, &base, &id, e, &["cancelled", "done", "failed"]).await;
        assert_eq!(row["status"], "cancelled", "{row}");
    }
    // The stream ends (no edit is active), the running one stopped without applying anything.
    let events = edit_events(&client, &base, &id, &edit).await;
    assert_eq!(events.last().unwrap()["status"], "cancelled", "{events:?}");
    assert!(
        !edit_events(&client, &base, &id, &second).await.iter().any(|e| e["status"] == "running"),
        "the cancelled queued edit ran"
    );
    tokio::time::sleep(Duration::from_millis(3000)).await;
    let v = get_json(&client, scenes.clone()).await;
    assert_eq!(v["status"], "done");
    assert_eq!(object_ids(&v["document"]), before);
    assert_eq!(get_json(&client, format!("{scenes}/edits/{edit}")).await["status"], "cancelled");
    server.stop().await;
    let _ = std::fs::remove_dir_all(dir);
}

/// Kill -9 the server while an edit runs (ISNet on the box crop takes seconds); on restart the
/// edit runs again from its stored input and finishes.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn an_edit_survives_a_killed_server() {
    let installed = installed_data_dir();
    let isnet = installed.join("models/isnet/model.onnx");
    let ort = installed.join("onnxruntime/libonnxruntime.so.1");
    assert!(isnet.is_file() && ort.is_file(), "ISNet/ONNX Runtime missing: run scripts/install_models.sh");
    let dir = temp_dir("api-edit-restart");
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
    let (mut child, base) = spawn_binary(&data, &toml, &["--layout-epochs", "1", "--layout-iterations", "50"]);
    wait_up(&client, &base).await;
    let (id, _) = create_scene(&client, &base).await;
    let scenes = format!("{base}/api/scenes/{id}");
    let edit =
        post_edit(&client, format!("{scenes}/instances"), Some(json!({"op": "add", "box": [44, 14, 80, 50]}))).await;
    wait_edit(&client, &base, &id, &edit, &["running"]).await;
    child.kill().unwrap();
    child.wait().unwrap();

    let (mut child, base) = spawn_binary(&data, &toml, &["--layout-epochs", "1", "--layout-iterations", "50"]);
    let scenes = format!("{base}/api/scenes/{id}");
    wait_up(&client, &base).await;
    let row = wait_edit(&client, &base, &id, &edit, &["done", "failed", "cancelled"]).await;
    assert!(row["status"] == "done" || row["status"] == "failed", "{row}");
    assert_eq!(row["attempts"], 2, "the interrupted edit ran again: {row}");
    let events = edit_events(&client, &base, &id, &edit).await;
    let restart =
        events.iter().position(|e| e["stage"] == "restart" && e["status"] == "queued").expect("no restart event");
    assert!(events[restart + 1..].iter().any(|e| e["status"] == "running"), "{events:?}");
    if row["status"] == "done" {
        let doc = get_json(&client, scenes.clone()).await["document"].clone();
        let new = row["result"]["new_objects"][0].as_str().unwrap();
        assert!(object_ids(&doc).contains(&new.to_owned()));
    } else {
        // ISNet may find nothing salient in the crop: the edit then fails with its reason.
        assert!(row["error"].as_str().is_some_and(|e| !e.is_empty()), "{row}");
    }
    child.kill().unwrap();
    child.wait().unwrap();
    let _ = std::fs::remove_dir_all(dir);
}

/// The number of vertices of a scene object's first primitive in a GLB (its POSITION accessor).
fn glb_vertex_count(gltf: &Value, object: &str) -> Option<u64> {
    let node = gltf["nodes"].as_array()?.iter().find(|n| n["extras"]["zeroscene"]["id"] == object)?;
    let mesh = &gltf["meshes"][node["mesh"].as_u64()? as usize];
    gltf["accessors"][mesh["primitives"][0]["attributes"]["POSITION"].as_u64()? as usize]["count"].as_u64()
}

async fn points_ply(client: &reqwest::Client, base: &str, id: &str) -> Vec<u8> {
    let r = client.get(format!("{base}/api/scenes/{id}/assets/points.ply")).send().await.unwrap();
    assert_eq!(r.status(), 200);
    r.bytes().await.unwrap().to_vec()
}

/// DELETE keeps what it removed on the server; POST `.../restore` (the browser's undo) puts the
/// object back exactly (document, scene.glb, object.glb, points.ply, its instance state, so its
/// stages run again), refuses a second restore and objects that were never deleted, and works
/// after the server was killed and started again (the real binary).
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_deleted_object_is_restored_exactly_even_after_a_restart() {
    let dir = temp_dir("api-restore");
    let toml = dir.join("models.toml");
    std::fs::write(&toml, "[segment]\nkind = \"embedded\"\n").unwrap();
    let data = dir.join("data");
    let args = ["--layout-epochs", "1", "--layout-iterations", "50"];
    let client = client();
    let (mut child, base) = spawn_binary(&data, &toml, &args);
    wait_up(&client, &base).await;
    let (id, doc) = create_scene(&client, &base).await;
    let scenes = format!("{base}/api/scenes/{id}");
    let first = object_ids(&doc).first().cloned().expect("a foreground object");
    let original = asset(&doc, &first).unwrap().clone();
    let vertices = original["mesh"]["positions"].as_array().unwrap().len() as u64;
    assert!(vertices > 0);
    let points_before = points_ply(&client, &base, &id).await;
    assert_eq!(glb_vertex_count(&scene_glb(&client, &base, &id).await, &first), Some(vertices));

    // Nothing to restore yet: an object of the scene, an unknown one, an unknown scene.
    let restore = |base: &str, scene: &str, object: &str| {
        client.post(format!("{base}/api/scenes/{scene}/objects/{object}/restore")).send()
    };
    expect_error(restore(&base, &id, &first).await.unwrap(), 409, "conflict").await;
    let r = restore(&base, &id, "object-999").await.unwrap();
    assert_eq!(r.status(), 404);
    let v: Value = r.json().await.unwrap();
    assert_eq!(v["code"], "not_deleted", "{v}");
    assert!(
        v["error"].as_str().unwrap().contains("object-999")
            && v["error"].as_str().unwrap().contains("not a deleted object"),
        "{v}"
    );
    expect_error(restore(&base, "0123456789abcdef0123456789abcdef", &first).await.unwrap(), 404, "unknown_scene").await;

    // DELETE, then restore: the document is the one before the delete, the files follow.
    let r = client.delete(format!("{scenes}/objects/{first}")).send().await.unwrap();
    assert_eq!(r.status(), 200);
    assert!(asset(&r.json::<Value>().await.unwrap()["document"], &first).is_none());
    assert!(glb_object(&scene_glb(&client, &base, &id).await, &first).is_none(), "scene.glb still has {first}");
    expect_error(
        client.get(format!("{scenes}/objects/{first}/object.glb")).send().await.unwrap(),
        404,
        "unknown_object",
    )
    .await;
    assert!(get_json(&client, format!("{base}/api/openapi.json")).await["paths"]
        .get("/api/scenes/{id}/objects/{object}/restore")
        .is_some());
    let r = restore(&base, &id, &first).await.unwrap();
    assert_eq!(r.status(), 200);
    let v: Value = r.json().await.unwrap();
    assert_eq!(v["id"], id.as_str());
    assert_eq!(asset(&v["document"], &first), Some(&original), "the restored asset differs");
    assert_eq!(v["document"], doc, "delete + restore must give back the document as it was");
    assert_eq!(get_json(&client, scenes.clone()).await["document"], doc);
    assert_eq!(
        glb_vertex_count(&scene_glb(&client, &base, &id).await, &first),
        Some(vertices),
        "scene.glb lacks the restored {first}"
    );
    assert_eq!(client.get(format!("{scenes}/objects/{first}/object.glb")).send().await.unwrap().status(), 200);
    assert_eq!(
        points_ply(&client, &base, &id).await,
        points_before,
        "points.ply's instance ids are not those of the run"
    );
    // Restoring twice does not duplicate it.
    expect_error(restore(&base, &id, &first).await.unwrap(), 409, "conflict").await;
    let now = get_json(&client, scenes.clone()).await["document"].clone();
    assert_eq!(now["scene"]["assets"].as_array().unwrap().iter().filter(|a| a["id"] == first.as_str()).count(), 1);
    assert_eq!(object_ids(&now).iter().filter(|o| **o == first).count(), 1);
    // Its instance state is back: its layout stage runs again.
    let edit = post_edit(&client, format!("{scenes}/objects/{first}/stages/layout"), None).await;
    let row = wait_edit(&client, &base, &id, &edit, &["done", "failed"]).await;
    assert_eq!(row["status"], "done", "{row}");

    // Rename and move it, delete it, kill the server, start it again, restore.
    let mut pose =
        asset(&get_json(&client, scenes.clone()).await["document"], &first).unwrap()["camera_from_object"].clone();
    pose["translation"] = json!([0.04, 0.01, 1.25]);
    let r = client
        .patch(format!("{scenes}/objects/{first}"))
        .json(&json!({"camera_from_object": pose, "name": "kept box"}))
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), 200);
    let before_delete = r.json::<Value>().await.unwrap()["document"].clone();
    let kept = asset(&before_delete, &first).unwrap().clone();
    assert_eq!(client.delete(format!("{scenes}/objects/{first}")).send().await.unwrap().status(), 200);
    child.kill().unwrap();
    child.wait().unwrap();
    let (mut child, base) = spawn_binary(&data, &toml, &args);
    wait_up(&client, &base).await;
    let scenes = format!("{base}/api/scenes/{id}");
    assert!(asset(&get_json(&client, scenes.clone()).await["document"], &first).is_none());
    let r = restore(&base, &id, &first).await.unwrap();
    assert_eq!(r.status(), 200, "restore after a restart");
    let v: Value = r.json().await.unwrap();
    let back = asset(&v["document"], &first).unwrap();
    assert_eq!(back["name"], "kept box");
    assert_eq!(back["camera_from_object"], kept["camera_from_object"]);
    assert_eq!(back["mesh"]["positions"].as_array().unwrap().len() as u64, vertices);
    assert_eq!(back, &kept);
    assert_eq!(v["document"], before_delete);
    let gltf = scene_glb(&client, &base, &id).await;
    assert_eq!(glb_vertex_count(&gltf, &first), Some(vertices));
    assert_eq!(glb_object(&gltf, &first).unwrap().0["name"], "kept box");
    expect_error(restore(&base, &id, &first).await.unwrap(), 409, "conflict").await;

    // An instance edit between the delete and the restore: the pixels the new instance took stay
    // its own, the rest come back to the restored object, and points.ply's instance ids follow.
    let label = original["label"].as_u64().expect("a foreground label");
    let with_label = |ply: &[u8], label: u64| {
        let body = ply.windows(11).position(|w| w == b"end_header\n").unwrap() + 11;
        ply[body..].chunks_exact(18).filter(|r| u64::from(u16::from_le_bytes([r[16], r[17]])) == label).count()
    };
    let at_run = with_label(&points_before, label);
    assert!(at_run > 50, "{at_run} points of {first}");
    assert_eq!(client.delete(format!("{scenes}/objects/{first}")).send().await.unwrap().status(), 200);
    let edit =
        post_edit(&client, format!("{scenes}/instances"), Some(json!({"op": "add", "box": [44, 14, 80, 50]}))).await;
    let row = wait_edit(&client, &base, &id, &edit, &["done", "failed"]).await;
    assert_eq!(row["status"], "done", "{row}");
    let added = row["result"]["new_objects"][0].as_str().unwrap().to_owned();
    assert_eq!(with_label(&points_ply(&client, &base, &id).await, label), 0, "the deleted {first} still has points");
    let r = restore(&base, &id, &first).await.unwrap();
    assert_eq!(r.status(), 200);
    let v: Value = r.json().await.unwrap();
    assert!(
        object_ids(&v["document"]).contains(&added) && object_ids(&v["document"]).contains(&first),
        "{}",
        v["document"]["instances"]
    );
    let ply = points_ply(&client, &base, &id).await;
    let (mine, theirs) =
        (with_label(&ply, label), with_label(&ply, asset(&v["document"], &added).unwrap()["label"].as_u64().unwrap()));
    assert!(
        mine > 0 && mine < at_run && theirs > 0,
        "points of {first}: {at_run} at the run, {mine} after the restore; {theirs} of {added}"
    );
    child.kill().unwrap();
    child.wait().unwrap();
    let _ = std::fs::remove_dir_all(dir);
}
