//! `POST /api/scenes/{id}/settle` over real HTTP (loopback) on the real YCB-Video frame (photo,
//! depth, intrinsics; embedded models, short layout): after the user moved two objects off
//! their supports (one lifted, one sunk into it), the settle edit job brings every object to
//! rest (support penetration and pair overlap <= 2 mm, floating gap <= 5 mm), the document's
//! physics section and scene.glb follow, the edit's events run queued -> running -> done, and
//! `POST .../edits/{edit}/revert` puts the poses, meshes and physics section back (once). Bad
//! requests get the error body.

#![allow(clippy::unwrap_used, clippy::expect_used)] // tests: a failed unwrap is a failed test

mod common;

use std::time::Duration;

use common::*;
use reqwest::multipart::{Form, Part};
use serde_json::{json, Value};
use zeroscene::cli::serve;
use zeroscene::models::Models;

fn asset<'a>(doc: &'a Value, object: &str) -> &'a Value {
    doc["scene"]["assets"].as_array().unwrap().iter().find(|a| a["id"] == object).unwrap()
}

fn vec3(v: &Value) -> [f64; 3] {
    let a = v.as_array().unwrap();
    [a[0].as_f64().unwrap(), a[1].as_f64().unwrap(), a[2].as_f64().unwrap()]
}

async fn glb(client: &reqwest::Client, base: &str, id: &str) -> Vec<u8> {
    let r = client.get(format!("{base}/api/scenes/{id}/scene.glb")).send().await.unwrap();
    assert_eq!(r.status(), 200);
    r.bytes().await.unwrap().to_vec()
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn settle_rests_every_object_updates_the_glb_and_reverts() {
    let dir = temp_dir("api-settle");
    let server = serve::start(&serve_args(dir.clone(), 16), Some(Models::embedded())).await.unwrap();
    let base = format!("http://{}", server.addr);
    let client = client();

    let eval = eval_data().join("ycbv");
    let gt: Value = serde_json::from_slice(&std::fs::read(eval.join("000001-gt.json")).unwrap()).unwrap();
    let k = &gt["camera"]["K"];
    let form = Form::new()
        .part("photo", Part::bytes(std::fs::read(eval.join("000001-color.png")).unwrap()).file_name("c.png"))
        .part("depth", Part::bytes(std::fs::read(eval.join("000001-depth.png")).unwrap()).file_name("d.png"))
        .text("depth_scale", gt["depth"]["meters_per_unit"].to_string())
        .text("intrinsics", format!("{},{},{},{}", k[0][0], k[1][1], k[0][2], k[1][2]));
    let r = client.post(format!("{base}/api/scenes")).multipart(form).send().await.unwrap();
    assert_eq!(r.status(), 201);
    let id = r.json::<Value>().await.unwrap()["id"].as_str().unwrap().to_owned();
    let scenes = format!("{base}/api/scenes/{id}");
    let v = wait_for_status(&client, scenes.clone(), &["done", "failed"], Duration::from_secs(600)).await;
    assert_eq!(v["status"], "done", "{}", v["error"]);
    let physics = &v["document"]["physics"];
    let down = vec3(&physics["gravity_down"]);
    let supported: Vec<String> = physics["objects"]
        .as_array()
        .unwrap()
        .iter()
        .filter(|o| o["rests_on"].is_string())
        .map(|o| o["id"].as_str().unwrap().to_owned())
        .collect();
    assert!(!supported.is_empty(), "no object rests on anything: {physics:#}");

    // The user lifts one object 3 cm and sinks another 1.5 cm into its support.
    let moves: Vec<(String, f64)> =
        supported.iter().take(2).zip([-0.03, 0.015]).map(|(o, along_down)| (o.clone(), along_down)).collect();
    for (object, along_down) in &moves {
        let mut pose = asset(&v["document"], object)["camera_from_object"].clone();
        let t = vec3(&pose["translation"]);
        pose["translation"] =
            json!([t[0] + down[0] * along_down, t[1] + down[1] * along_down, t[2] + down[2] * along_down]);
        let r = client
            .patch(format!("{scenes}/objects/{object}"))
            .json(&json!({ "camera_from_object": pose }))
            .send()
            .await
            .unwrap();
        assert_eq!(r.status(), 200);
    }
    let moved_doc = get_json(&client, scenes.clone()).await["document"].clone();
    let glb_moved = glb(&client, &base, &id).await;

    // Bad requests: the project's error body, nothing queued.
    let post = |body: String| {
        client.post(format!("{scenes}/settle")).header("content-type", "application/json").body(body).send()
    };
    expect_error(post("{\"objects\": [".to_owned()).await.unwrap(), 400, "bad_json").await;
    expect_error(post(json!({"objects": "all"}).to_string()).await.unwrap(), 400, "bad_json").await;
    expect_error(post(json!({"objects": [], "supports": {}}).to_string()).await.unwrap(), 400, "bad_json").await;
    expect_error(post(json!({"object": null}).to_string()).await.unwrap(), 400, "bad_json").await;
    expect_error(post(json!({"objects": ["object-999"]}).to_string()).await.unwrap(), 404, "unknown_object").await;
    expect_error(post(json!({"supports": {"object-999": null}}).to_string()).await.unwrap(), 404, "unknown_object")
        .await;
    let first = &supported[0];
    expect_error(
        post(json!({"supports": {first.clone(): "plane-999"}}).to_string()).await.unwrap(),
        422,
        "bad_support",
    )
    .await;
    expect_error(post(json!({"supports": {first.clone(): first}}).to_string()).await.unwrap(), 422, "bad_support")
        .await;
    let plane = moved_doc["scene"]["assets"].as_array().unwrap().iter().find(|a| a["kind"] == "background");
    if let Some(p) = plane {
        expect_error(post(json!({"objects": [p["id"]]}).to_string()).await.unwrap(), 422, "not_foreground").await;
    }
    expect_error(
        client
            .post(format!("{base}/api/scenes/0123456789abcdef0123456789abcdef/settle"))
            .json(&json!({}))
            .send()
            .await
            .unwrap(),
        404,
        "unknown_scene",
    )
    .await;

    // Settle everything.
    let r = post(json!({"objects": null}).to_string()).await.unwrap();
    assert_eq!(r.status(), 202);
    let q: Value = r.json().await.unwrap();
    let edit = q["edit"].as_str().unwrap().to_owned();
    let row =
        wait_for_status(&client, format!("{scenes}/edits/{edit}"), &["done", "failed"], Duration::from_secs(120)).await;
    assert_eq!(row["status"], "done", "{row:#}");
    assert_eq!(row["kind"], "settle");
    let result = &row["result"];
    assert_eq!(result["reverted"], false);
    for (object, _) in &moves {
        assert!(
            result["objects"].as_array().unwrap().iter().any(|o| o == object.as_str()),
            "{object} was moved off its support but the settle did not change it: {result:#}"
        );
    }
    for o in result["physics"]["objects"].as_array().unwrap() {
        let a = &o["after"];
        let (pen, gap, pair) = (
            a["support_penetration_m"].as_f64().unwrap(),
            a["floating_gap_m"].as_f64().unwrap(),
            a["max_pair_penetration_m"].as_f64().unwrap(),
        );
        eprintln!(
            "{} on {}: penetration {:.2} mm, gap {:.2} mm, overlap {:.2} mm (before {:.2} / {:.2} / {:.2}), cut {}",
            o["id"],
            o["rests_on"],
            pen * 1e3,
            gap * 1e3,
            pair * 1e3,
            o["before"]["support_penetration_m"].as_f64().unwrap() * 1e3,
            o["before"]["floating_gap_m"].as_f64().unwrap() * 1e3,
            o["before"]["max_pair_penetration_m"].as_f64().unwrap() * 1e3,
            o["cut"]
        );
        assert!(pen <= 0.002, "{} still sinks {pen} m into its support", o["id"]);
        assert!(pair <= 0.002, "{} still overlaps a neighbour by {pair} m", o["id"]);
        assert!(gap <= 0.005, "{} still floats {gap} m above its support", o["id"]);
    }
    // The lifted object was out of contact by more than 2 cm before: floating above its support,
    // or (when the lift put its bottom beside a taller neighbour's top, which the relation graph
    // then takes for its support) reaching into that neighbour.
    let lifted = result["physics"]["objects"].as_array().unwrap().iter().find(|o| o["id"] == moves[0].0).unwrap();
    let before = &lifted["before"];
    assert!(
        before["floating_gap_m"].as_f64().unwrap() > 0.02 || before["support_penetration_m"].as_f64().unwrap() > 0.02,
        "{lifted:#}"
    );

    // The document and scene.glb follow.
    let settled_doc = get_json(&client, scenes.clone()).await["document"].clone();
    assert_eq!(settled_doc["physics"], result["physics"]);
    assert_eq!(settled_doc["physics"]["settled"], true);
    for (object, _) in &moves {
        // Moved, or (a generated mesh reaching into its support) cut where it entered it.
        let (after, before) = (asset(&settled_doc, object), asset(&moved_doc, object));
        assert!(
            after["camera_from_object"] != before["camera_from_object"] || after["mesh"] != before["mesh"],
            "{object} neither moved nor was cut"
        );
    }
    let glb_settled = glb(&client, &base, &id).await;
    assert_ne!(glb_settled, glb_moved, "scene.glb did not change");
    let imported = zeroscene_core::formats::gltf::import_scene_glb(&glb_settled).unwrap();
    for a in &imported.assets {
        let d = asset(&settled_doc, &a.id);
        let pose: zeroscene_core::geom::pose::Similarity =
            serde_json::from_value(d["camera_from_object"].clone()).unwrap();
        assert!(
            (pose.translation - a.camera_from_object.translation).length() < 1e-5,
            "scene.glb has {} at {:?}, the document at {:?}",
            a.id,
            a.camera_from_object.translation,
            pose.translation
        );
        assert_eq!(a.mesh.positions.len(), d["mesh"]["positions"].as_array().unwrap().len(), "{}: mesh", a.id);
    }
    // Its events: queued, running..., done, of kind settle.
    let body = client.get(format!("{scenes}/events")).send().await.unwrap().text().await.unwrap();
    let statuses: Vec<String> = parse_sse(&body)
        .into_iter()
        .filter(|e| e.event == "edit" && e.data["edit"] == edit.as_str())
        .inspect(|e| assert_eq!(e.data["kind"], "settle"))
        .map(|e| e.data["status"].as_str().unwrap().to_owned())
        .collect();
    assert_eq!(statuses.first().map(String::as_str), Some("queued"), "{statuses:?}");
    assert_eq!(statuses.last().map(String::as_str), Some("done"), "{statuses:?}");
    assert!(statuses.iter().any(|s| s == "running"), "{statuses:?}");

    // Revert: the poses, meshes and physics section from before; scene.glb as it was.
    let r = client.post(format!("{scenes}/edits/{edit}/revert")).send().await.unwrap();
    assert_eq!(r.status(), 200);
    let reverted: Value = r.json().await.unwrap();
    assert_eq!(reverted["document"]["scene"], moved_doc["scene"], "the revert did not restore the scene");
    assert_eq!(reverted["document"]["physics"], moved_doc["physics"]);
    assert_eq!(get_json(&client, scenes.clone()).await["document"], moved_doc);
    assert_eq!(glb(&client, &base, &id).await, glb_moved, "scene.glb after the revert differs from before the settle");
    let row = get_json(&client, format!("{scenes}/edits/{edit}")).await;
    assert_eq!(row["result"]["reverted"], true, "{row:#}");
    expect_error(client.post(format!("{scenes}/edits/{edit}/revert")).send().await.unwrap(), 409, "conflict").await;

    // Settle one object only, with the user's word that it rests on nothing: nothing changes.
    let r = post(json!({"objects": [first], "supports": {first.clone(): null}}).to_string()).await.unwrap();
    assert_eq!(r.status(), 202);
    let edit = r.json::<Value>().await.unwrap()["edit"].as_str().unwrap().to_owned();
    let row =
        wait_for_status(&client, format!("{scenes}/edits/{edit}"), &["done", "failed"], Duration::from_secs(120)).await;
    assert_eq!(row["status"], "done", "{row:#}");
    assert!(!row["result"]["objects"].as_array().unwrap().iter().any(|o| o == first.as_str()), "{row:#}");
    let o = row["result"]["physics"]["objects"].as_array().unwrap().iter().find(|o| o["id"] == first.as_str()).unwrap();
    assert!(o["rests_on"].is_null(), "{o:#}");
    server.stop().await;
    let _ = std::fs::remove_dir_all(dir);
}
