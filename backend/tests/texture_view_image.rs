//! "Upload an image for a view" of a texture edit (issue 8 item 4, paper Sec. 3.3): the user's
//! picture is that view's image instead of a generated one, the generator paints the later views
//! only where the picture did not reach (mask-guided progression), and the back-projected base
//! colour carries the picture's colour. Over real HTTP: the multipart form of
//! `POST /objects/{object}/texture`, its 4xx answers, and an edit with a picture that survives a
//! killed server; `zeroscene texture --view-image`.

#![allow(clippy::unwrap_used, clippy::expect_used, clippy::needless_range_loop)] // tests

mod common;

use std::sync::Mutex;
use std::time::Duration;

use common::*;
use glam::Vec3;
use reqwest::multipart::{Form, Part};
use serde_json::{json, Value};
use zeroscene::cli::serve;
use zeroscene::models::Models;
use zeroscene_core::geom::mesh::{Mesh, Rgba8Image};
use zeroscene_core::texturing::backproject::{
    backproject, rasterize_uv_atlas, render_conditions, ConditionConfig, TextureBackprojectConfig, ViewImage,
};
use zeroscene_core::texturing::materials::ProceduralMaterial;
use zeroscene_core::texturing::uv_atlas::{unwrap_uvs, UvAtlasConfig};
use zeroscene_core::texturing::views::ViewSetConfig;
use zeroscene_core::texturing::*;

// ---------------------------------------------------------------------------------------------
// Pipeline level.

/// Records the view index and mask of every call, answers the procedural material.
struct Recording {
    inner: ProceduralGenerator,
    log: Mutex<Vec<(usize, Vec<bool>)>>,
}

impl ViewGenerator for Recording {
    fn implementation(&self) -> String {
        "test:recording".to_owned()
    }
    fn generate(&self, r: &ViewRequest<'_>) -> Result<Rgba8Image, GeneratorError> {
        self.log.lock().unwrap().push((r.view_index, r.mask.to_vec()));
        self.inner.generate(r)
    }
}

fn recording() -> Recording {
    // Green marble: far from the user's orange.
    Recording {
        inner: ProceduralGenerator { material: ProceduralMaterial::from_prompt("green marble", 1.7) },
        log: Mutex::new(Vec::new()),
    }
}

fn unwrapped_cube() -> Mesh {
    let mut cube = Mesh::cuboid(Vec3::splat(0.5));
    cube.uvs.clear();
    unwrap_uvs(&cube, &UvAtlasConfig { texture_size: 256, ..UvAtlasConfig::default() }).unwrap().mesh
}

fn small_config() -> TexturingConfig {
    TexturingConfig {
        views: ViewSetConfig { resolution: 160, ..ViewSetConfig::default() },
        texture_size: 256,
        super_resolution_size: Some(240),
        ..TexturingConfig::default()
    }
}

const ORANGE: [u8; 4] = [230, 120, 20, 255];

/// Texel index of a condition pixel's UV.
fn texel(uv: glam::Vec2, ts: u32) -> usize {
    let s = ts as f32;
    ((uv.y * s) as usize).min(ts as usize - 1) * ts as usize + ((uv.x * s) as usize).min(ts as usize - 1)
}

#[test]
fn a_user_image_replaces_the_first_view_and_later_views_fill_only_the_rest() {
    let mesh = unwrapped_cube();
    let gen = recording();
    let stages =
        TexturingStages { generator: &gen, renderer: &CpuConditionRenderer, delight: None, super_resolve: None };
    let config = small_config();
    // A 4:3 picture, solid orange: any crop of it is orange.
    let picture = GivenView { view_index: 0, image: Rgba8Image::new(400, 300, ORANGE) };
    let mut given_events = Vec::new();
    let result = texture_mesh_given(
        &mesh,
        "green marble",
        &stages,
        &CpuBackprojector,
        &config,
        std::slice::from_ref(&picture),
        &mut |e| {
            if let TexturingEvent::View { index, given, .. } = e {
                given_events.push((index, given));
            }
            true
        },
    )
    .unwrap();
    let log = gen.log.lock().unwrap();
    let called: Vec<usize> = log.iter().map(|l| l.0).collect();
    assert_eq!(called, (1..10).collect::<Vec<_>>(), "the generator is not called for the user's view 0");
    assert_eq!(given_events, (0..10).map(|k| (k, k == 0)).collect::<Vec<_>>());
    let maps: Vec<_> =
        result.views.iter().map(|v| render_conditions(&mesh, v, &ConditionConfig::default()).unwrap()).collect();
    // View 0 is the picture wherever the cube is visible, transparent elsewhere; its mask is empty.
    assert!(result.masks[0].iter().all(|&m| !m));
    for (i, p) in result.view_images[0].pixels.iter().enumerate() {
        assert_eq!(*p, if maps[0].depth[i] > 0.0 { ORANGE } else { [0, 0, 0, 0] }, "view 0 pixel {i}");
    }
    // Every later view: the mask is exactly the covered pixels whose texel no earlier view (the
    // user's included) saw; pixels seen by the user's view are never in it.
    let atlas = rasterize_uv_atlas(&mesh, config.texture_size, config.texture_size).unwrap();
    let bp = TextureBackprojectConfig::default();
    let by_user = backproject(
        &atlas,
        &[ViewImage { view: &result.views[0], maps: &maps[0], image: &result.view_images[0] }],
        &bp,
    )
    .unwrap();
    let mut known_from_user = 0usize;
    for (call, (k, mask)) in log.iter().enumerate() {
        let k = *k;
        assert_eq!(result.masks[k], *mask, "call {call}");
        let earlier: Vec<ViewImage<'_>> = (0..k)
            .map(|j| ViewImage { view: &result.views[j], maps: &maps[j], image: &result.view_images[j] })
            .collect();
        let seen = backproject(&atlas, &earlier, &bp).unwrap().confidence;
        let others = if k > 1 {
            backproject(&atlas, &earlier[1..], &bp).unwrap().confidence
        } else {
            vec![0.0; atlas.position.len()]
        };
        let m = &maps[k];
        for i in 0..mask.len() {
            if m.depth[i] <= 0.0 {
                assert!(!mask[i], "view {k}: mask outside the mesh");
                continue;
            }
            let t = texel(m.uv[i], config.texture_size);
            assert_eq!(mask[i], seen[t] <= 0.0, "view {k} pixel {i}: the mask must be exactly the unknown texels");
            if by_user.confidence[t] > 0.0 {
                assert!(!mask[i]);
                if others[t] <= 0.0 {
                    // Seen by the user's view alone: the later view shows the user's colour
                    // there, not the generator's (bilinear sampling at the rim: within 8/255).
                    known_from_user += 1;
                    let p = result.view_images[k].pixels[i];
                    assert!((0..3).all(|c| p[c].abs_diff(ORANGE[c]) <= 8) && p[3] == 255, "view {k} pixel {i}: {p:?}");
                }
            }
        }
    }
    assert!(
        known_from_user > 500,
        "the oblique views see the front face: {known_from_user} pixels known from the picture"
    );
    // Texels seen mostly by view 0 (> 80 % of their confidence at the final size) are orange.
    let per_view: Vec<_> = (0..10)
        .map(|k| {
            backproject(
                &atlas,
                &[ViewImage { view: &result.views[k], maps: &maps[k], image: &result.view_images[k] }],
                &bp,
            )
            .unwrap()
        })
        .collect();
    let mut errors = Vec::new();
    for t in 0..atlas.position.len() {
        let total: f32 = per_view.iter().map(|r| r.confidence[t]).sum();
        if total > 0.0 && per_view[0].confidence[t] > 0.8 * total && atlas.covered[t] {
            let p = result.base_color.pixels[t];
            errors.push((0..3).map(|c| p[c].abs_diff(ORANGE[c])).max().unwrap());
        }
    }
    errors.sort_unstable();
    let n = errors.len();
    let mean = errors.iter().map(|&e| f64::from(e)).sum::<f64>() / n.max(1) as f64;
    let (p99, worst) = (errors[n * 99 / 100], errors[n - 1]);
    println!("{n} texels seen mostly by the user's view: channel error mean {mean:.2}, 99th percentile {p99}, max {worst} (/255)");
    assert!(n > 2000, "{n}");
    // Tolerance: the bilinear super-resolution and back-projection mix in the transparent
    // background only at the face's rim: mean <= 1, 99 % within 8, all within 16 of 255 (a
    // generated green marble texel is > 100 off).
    assert!(
        mean <= 1.0 && p99 <= 8 && worst <= 16,
        "base colour off the picture: mean {mean:.2}, p99 {p99}, max {worst}"
    );
}

#[test]
fn transparent_pixels_of_a_user_image_are_the_only_ones_generated() {
    let mesh = unwrapped_cube();
    let gen = recording();
    let stages =
        TexturingStages { generator: &gen, renderer: &CpuConditionRenderer, delight: None, super_resolve: None };
    let config = TexturingConfig {
        views: ViewSetConfig {
            resolution: 160,
            directions: ViewSetConfig::default().directions[..2].to_vec(),
            ..ViewSetConfig::default()
        },
        ..small_config()
    };
    // The right half of the (square) picture is transparent.
    let mut image = Rgba8Image::new(160, 160, ORANGE);
    for y in 0..160 {
        for x in 80..160 {
            image.set(x, y, [0, 0, 0, 0]);
        }
    }
    let result = texture_mesh_given(
        &mesh,
        "green marble",
        &stages,
        &CpuBackprojector,
        &config,
        &[GivenView { view_index: 0, image }],
        &mut |_| true,
    )
    .unwrap();
    let log = gen.log.lock().unwrap();
    assert_eq!(log.iter().map(|l| l.0).collect::<Vec<_>>(), [0, 1]);
    let m = render_conditions(&mesh, &result.views[0], &ConditionConfig::default()).unwrap();
    let mut painted = 0;
    for i in 0..m.depth.len() {
        let want = m.depth[i] > 0.0 && i % 160 >= 80;
        assert_eq!(log[0].1[i], want, "pixel {i}");
        painted += usize::from(want);
        if m.depth[i] > 0.0 && i % 160 < 80 {
            assert_eq!(result.view_images[0].pixels[i], ORANGE);
        }
    }
    assert!(painted > 1000);
}

#[test]
fn a_user_image_for_a_missing_view_is_refused() {
    let mesh = unwrapped_cube();
    let gen = recording();
    let stages =
        TexturingStages { generator: &gen, renderer: &CpuConditionRenderer, delight: None, super_resolve: None };
    let config = small_config();
    let g = |k| GivenView { view_index: k, image: Rgba8Image::new(8, 8, ORANGE) };
    let r = texture_mesh_given(&mesh, "wood", &stages, &CpuBackprojector, &config, &[g(10)], &mut |_| true);
    assert_eq!(r.err(), Some(TexturingError::GivenView { index: 10, count: 10 }));
    let r = texture_mesh_given(&mesh, "wood", &stages, &CpuBackprojector, &config, &[g(2), g(2)], &mut |_| true);
    assert_eq!(r.err(), Some(TexturingError::GivenView { index: 2, count: 10 }));
    assert!(gen.log.lock().unwrap().is_empty());
}

#[test]
fn fitting_a_picture_centre_crops_it_to_the_view() {
    // 300 x 100: red | striped 100 x 100 | blue. The crop keeps the middle only.
    let mut image = Rgba8Image::new(300, 100, [200, 0, 0, 255]);
    for y in 0..100 {
        for x in 100..200 {
            image.set(x, y, if (y / 25) % 2 == 0 { [0, 200, 0, 255] } else { [0, 0, 200, 255] });
        }
        for x in 200..300 {
            image.set(x, y, [0, 0, 200, 255]);
        }
    }
    let same = fit_view_image(&image, 100, 100);
    for y in 0..100 {
        for x in 0..100 {
            assert_eq!(same.get(x, y), image.get(x + 100, y), "({x}, {y})");
        }
    }
    // Shrunk by 2: stripe centres keep their colour, no red from the cut borders.
    let half = fit_view_image(&image, 50, 50);
    assert!(half.pixels.iter().all(|p| p[0] == 0));
    assert_eq!(half.get(25, 6), [0, 200, 0, 255]);
    assert_eq!(half.get(25, 18), [0, 0, 200, 255]);
    // Tall pictures lose their top and bottom.
    let tall = Rgba8Image {
        width: 10,
        height: 30,
        pixels: (0..300).map(|i| if (100..200).contains(&i) { [9, 9, 9, 255] } else { [1, 1, 1, 255] }).collect(),
    };
    assert!(fit_view_image(&tall, 10, 10).pixels.iter().all(|p| *p == [9, 9, 9, 255]));
}

// ---------------------------------------------------------------------------------------------
// Over HTTP.

/// How long the HTTP tests wait for a scene or an edit.
const WAIT: Duration = Duration::from_secs(300);

async fn wait_status(client: &reqwest::Client, url: String, want: &[&str]) -> Value {
    wait_for_status(client, url, want, WAIT).await
}

/// A done scene of the two-rectangle photo; returns its id and first object.
async fn create_scene(client: &reqwest::Client, base: &str) -> (String, String) {
    let (id, v) = create_two_object_scene(client, base, WAIT).await;
    let object = v["document"]["scene"]["assets"]
        .as_array()
        .unwrap()
        .iter()
        .find(|a| a["kind"] == "foreground")
        .expect("a foreground asset")["id"]
        .as_str()
        .unwrap()
        .to_owned();
    (id, object)
}

/// The user's picture: 2:1, red left and right quarters, horizontal green/blue stripes 16 rows
/// high in the middle half. Centre-cropped to a square view only the stripes remain.
fn striped_picture(h: u32) -> image::RgbImage {
    image::RgbImage::from_fn(2 * h, h, |x, y| {
        if x < h / 2 || x >= 3 * h / 2 {
            image::Rgb([220, 20, 20])
        } else if (y / 16) % 2 == 0 {
            image::Rgb([20, 200, 40])
        } else {
            image::Rgb([30, 40, 210])
        }
    })
}

fn texture_form(params: Value, parts: Vec<(&str, Vec<u8>)>) -> Form {
    let mut form = Form::new().text("params", params.to_string());
    for (name, bytes) in parts {
        form = form.part(name.to_owned(), Part::bytes(bytes).file_name("view.png"));
    }
    form
}

async fn edit_file(client: &reqwest::Client, scenes: &str, edit: &str, name: &str) -> image::RgbaImage {
    let r = client.get(format!("{scenes}/edits/{edit}/files/{name}")).send().await.unwrap();
    assert_eq!(r.status(), 200, "{name}");
    image::load_from_memory(&r.bytes().await.unwrap()).unwrap().to_rgba8()
}

/// The user's picture as the view must show it: centre-cropped and resized to the view, RGB
/// equal wherever the view shows the mesh (alpha 255), transparent elsewhere, with the mesh
/// visible on a fair share of the view.
fn check_view_is_the_picture(view: &image::RgbaImage, picture: &image::RgbImage, resolution: u32) {
    assert_eq!(view.dimensions(), (resolution, resolution));
    let src = Rgba8Image {
        width: picture.width(),
        height: picture.height(),
        pixels: picture.pixels().map(|p| [p[0], p[1], p[2], 255]).collect(),
    };
    let fitted = fit_view_image(&src, resolution, resolution);
    let mut visible = 0;
    for (i, p) in view.pixels().enumerate() {
        match p[3] {
            255 => {
                visible += 1;
                assert_eq!(p.0, fitted.pixels[i], "pixel {i}");
                assert!(p[0] < 100, "pixel {i}: the red borders were cropped away: {p:?}");
            }
            0 => {}
            a => panic!("pixel {i}: alpha {a}"),
        }
    }
    assert!(visible * 20 > (resolution * resolution) as usize, "{visible} visible pixels");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_texture_edit_with_a_user_image_over_http() {
    let dir = temp_dir("texture-view-image");
    let server = serve::start(&serve_args(dir.clone(), 1), Some(Models::embedded())).await.unwrap();
    let base = format!("http://{}", server.addr);
    let client = client();
    let (id, object) = create_scene(&client, &base).await;
    let scenes = format!("{base}/api/scenes/{id}");
    let url = format!("{scenes}/objects/{object}/texture");
    let picture = striped_picture(128);
    let params = json!({"prompt": "red marble", "seed": 1, "views": 3, "texture_size": 128});

    // Bad requests first: nothing is queued for them.
    let text = b"this is not an image, just some words".to_vec();
    let m = expect_error(
        client.post(&url).multipart(texture_form(params.clone(), vec![("view-0", text)])).send().await.unwrap(),
        415,
        "unsupported_type",
    )
    .await;
    assert!(m.contains("view 0"), "{m}");
    // WebP is refused like in the photo upload (the server decodes PNG and JPEG only).
    let mut webp = b"RIFF\x24\x00\x00\x00WEBPVP8 \x18\x00\x00\x00".to_vec();
    webp.resize(64, 0);
    expect_error(
        client.post(&url).multipart(texture_form(params.clone(), vec![("view-0", webp)])).send().await.unwrap(),
        415,
        "unsupported_type",
    )
    .await;
    // Over the upload limit: the server answers 413 before reading it all (see send_multipart_raw).
    let (big_url, big_params) = (url.clone(), params.to_string());
    let (status, v) = tokio::task::spawn_blocking(move || {
        let big = vec![0x89u8; 1024 * 1024 + 10];
        send_multipart_raw(
            "POST",
            &big_url,
            &[
                RawPart { name: "params", file_name: None, bytes: big_params.as_bytes() },
                RawPart { name: "view-0", file_name: Some("view.png"), bytes: &big },
            ],
        )
    })
    .await
    .unwrap();
    assert_eq!((status, v["code"].as_str()), (413, Some("too_large")), "{v}");
    expect_error(
        client
            .post(&url)
            .multipart(texture_form(params.clone(), vec![("view-0", bomb_png(20_000, 20_000))]))
            .send()
            .await
            .unwrap(),
        413,
        "too_many_pixels",
    )
    .await;
    let ok_png = png_of(&image::DynamicImage::ImageRgb8(picture.clone()));
    let m = expect_error(
        client
            .post(&url)
            .multipart(texture_form(params.clone(), vec![("view-3", ok_png.clone())]))
            .send()
            .await
            .unwrap(),
        422,
        "bad_view_index",
    )
    .await;
    assert!(m.contains("view 3") && m.contains("0..3"), "{m}");
    expect_error(
        client
            .post(&url)
            .multipart(texture_form(params.clone(), vec![("view-x", ok_png.clone())]))
            .send()
            .await
            .unwrap(),
        422,
        "bad_view_index",
    )
    .await;
    expect_error(
        client
            .post(&url)
            .multipart(texture_form(params.clone(), vec![("view-1", ok_png.clone()), ("view-01", ok_png.clone())]))
            .send()
            .await
            .unwrap(),
        422,
        "bad_view_index",
    )
    .await;
    expect_error(
        client.post(&url).multipart(Form::new().part("view-0", Part::bytes(ok_png.clone()))).send().await.unwrap(),
        400,
        "missing_field",
    )
    .await;
    expect_error(
        client
            .post(&url)
            .multipart(texture_form(params.clone(), vec![("photo", ok_png.clone())]))
            .send()
            .await
            .unwrap(),
        400,
        "unknown_field",
    )
    .await;
    // An empty prompt needs a picture for every view.
    let empty = json!({"prompt": "", "views": 3, "texture_size": 128});
    expect_error(
        client.post(&url).multipart(texture_form(empty, vec![("view-0", ok_png.clone())])).send().await.unwrap(),
        422,
        "bad_texture_params",
    )
    .await;
    expect_error(
        client
            .post(format!("{scenes}/objects/object-999/texture"))
            .multipart(texture_form(params.clone(), vec![("view-0", ok_png.clone())]))
            .send()
            .await
            .unwrap(),
        404,
        "unknown_object",
    )
    .await;
    // The JSON body still works as before.
    let r = client.post(&url).json(&json!({"prompt": "oak", "views": 1, "texture_size": 64})).send().await.unwrap();
    assert_eq!(r.status(), 202);
    let json_edit = r.json::<Value>().await.unwrap()["edit"].as_str().unwrap().to_owned();

    // The propose with a picture for view 0.
    let r = client
        .post(&url)
        .multipart(texture_form(params.clone(), vec![("view-00", ok_png.clone())]))
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), 202);
    let edit = r.json::<Value>().await.unwrap()["edit"].as_str().unwrap().to_owned();
    let row = wait_status(&client, format!("{scenes}/edits/{edit}"), &["done", "failed", "cancelled"]).await;
    assert_eq!(row["status"], "done", "{row}");
    let result = &row["result"];
    assert_eq!(result["status"], "proposed");
    let views = result["views"].as_array().unwrap();
    assert_eq!(views.len(), 3);
    assert_eq!(views[0]["source"], "user-image");
    assert_eq!(views[0]["generated_pixels"], 0);
    assert_eq!(views[0]["user_image"], "input-view-00.png");
    assert_eq!(views[1]["source"], "generator");
    assert_eq!(result["metrics"]["user_views"], json!([0]));
    check_view_is_the_picture(&edit_file(&client, &scenes, &edit, "view-00.png").await, &picture, 128);
    // The stored picture is the fitted one (what the pipeline used).
    let stored = edit_file(&client, &scenes, &edit, "input-view-00.png").await;
    assert_eq!(stored.dimensions(), (128, 128));
    assert!(stored.pixels().all(|p| p[0] < 100 && p[3] == 255));
    // The events say where view 0 came from.
    let body = client.get(format!("{scenes}/events")).send().await.unwrap().text().await.unwrap();
    let events: Vec<Value> = parse_sse(&body)
        .into_iter()
        .filter(|e| e.event == "edit" && e.data["edit"] == edit.as_str())
        .map(|e| e.data)
        .collect();
    let v0 = events.iter().find(|e| e["file"] == "view-00.png").expect("view-00 event");
    assert_eq!(v0["implementation"], "user-image", "{v0}");
    let v1 = events.iter().find(|e| e["file"] == "view-01.png").expect("view-01 event");
    assert!(v1["implementation"].as_str().unwrap().starts_with("embedded:procedural"), "{v1}");
    // An empty prompt is fine when every view has a picture.
    let all = json!({"prompt": "", "views": 1, "texture_size": 64});
    let r = client.post(&url).multipart(texture_form(all, vec![("view-0", ok_png.clone())])).send().await.unwrap();
    assert_eq!(r.status(), 202);
    let all_edit = r.json::<Value>().await.unwrap()["edit"].as_str().unwrap().to_owned();
    let row = wait_status(&client, format!("{scenes}/edits/{all_edit}"), &["done", "failed"]).await;
    assert_eq!(row["status"], "done", "{row}");
    assert_eq!(row["result"]["metrics"]["generated_pixels"], 0);
    let row = wait_status(&client, format!("{scenes}/edits/{json_edit}"), &["done", "failed"]).await;
    assert_eq!(row["status"], "done", "{row}");
    assert_eq!(row["result"]["views"][0]["source"], "generator");
    server.stop().await;
    let _ = std::fs::remove_dir_all(dir);
}

/// Kill -9 the server right after a texture edit with a picture was accepted: the restarted
/// server runs it from the stored picture and view 0 is still the user's.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_texture_edit_with_a_user_image_survives_a_killed_server() {
    let dir = temp_dir("texture-view-image-restart");
    let toml = dir.join("models.toml");
    std::fs::write(&toml, "").unwrap();
    let data = dir.join("data");
    let client = client();
    let args = ["--layout-epochs", "1", "--layout-iterations", "50"];
    let (mut child, base) = spawn_binary(&data, &toml, &args);
    wait_up(&client, &base).await;
    let (id, object) = create_scene(&client, &base).await;
    let picture = striped_picture(256);
    let ok_png = png_of(&image::DynamicImage::ImageRgb8(picture.clone()));
    // Big enough that it is still running when the server dies.
    let params = json!({"prompt": "oak wood", "views": 10, "texture_size": 512});
    let r = client
        .post(format!("{base}/api/scenes/{id}/objects/{object}/texture"))
        .multipart(texture_form(params, vec![("view-0", ok_png)]))
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), 202);
    let edit = r.json::<Value>().await.unwrap()["edit"].as_str().unwrap().to_owned();
    let before = get_json(&client, format!("{base}/api/scenes/{id}/edits/{edit}")).await;
    child.kill().unwrap();
    child.wait().unwrap();
    assert!(before["status"] == "queued" || before["status"] == "running", "finished before the kill: {before}");

    let (mut child, base) = spawn_binary(&data, &toml, &args);
    wait_up(&client, &base).await;
    let scenes = format!("{base}/api/scenes/{id}");
    let row = wait_status(&client, format!("{scenes}/edits/{edit}"), &["done", "failed", "cancelled"]).await;
    assert_eq!(row["status"], "done", "{row}");
    assert_eq!(row["result"]["views"][0]["source"], "user-image");
    println!(
        "before the kill: {}; after the restart: attempts {}, {} ms",
        before["status"], row["attempts"], row["result"]["metrics"]["duration_ms"]
    );
    check_view_is_the_picture(&edit_file(&client, &scenes, &edit, "view-00.png").await, &picture, 512);
    child.kill().unwrap();
    child.wait().unwrap();
    let _ = std::fs::remove_dir_all(dir);
}

// ---------------------------------------------------------------------------------------------
// The CLI.

const CUBE_OBJ: &str = "v -0.1 -0.1 -0.1\nv 0.1 -0.1 -0.1\nv 0.1 0.1 -0.1\nv -0.1 0.1 -0.1\nv -0.1 -0.1 0.1\nv 0.1 -0.1 0.1\nv 0.1 0.1 0.1\nv -0.1 0.1 0.1\n\
f 1 3 2\nf 1 4 3\nf 5 6 7\nf 5 7 8\nf 1 2 6\nf 1 6 5\nf 2 3 7\nf 2 7 6\nf 3 4 8\nf 3 8 7\nf 4 1 5\nf 4 5 8\n";

/// `zeroscene texture --view-image 0=PATH` with one view: the front is the picture, and every
/// other texel is filled from it (push-pull), so the whole base colour is the picture's colour,
/// not the prompt's green. A view index outside the views is refused with a clear message.
#[test]
fn the_cli_takes_a_picture_for_a_view() {
    let dir = temp_dir("texture-view-image-cli");
    let mesh = dir.join("cube.obj");
    std::fs::write(&mesh, CUBE_OBJ).unwrap();
    let picture = dir.join("front.png");
    image::RgbImage::from_pixel(80, 60, image::Rgb([ORANGE[0], ORANGE[1], ORANGE[2]])).save(&picture).unwrap();
    let out = dir.join("out.glb");
    let run = |extra: &[&str]| {
        std::process::Command::new(env!("CARGO_BIN_EXE_zeroscene"))
            .arg("texture")
            .arg(&mesh)
            .args([
                "--prompt",
                "green marble",
                "--views",
                "1",
                "--resolution",
                "96",
                "--texture-size",
                "128",
                "--super-resolution",
                "0",
                "--data-dir",
            ])
            .arg(dir.join("data"))
            .args(extra)
            .arg("-o")
            .arg(&out)
            .output()
            .unwrap()
    };
    let spec = format!("0={}", picture.display());
    let o = run(&["--view-image", &spec]);
    let stdout = String::from_utf8_lossy(&o.stdout);
    assert!(o.status.success(), "{stdout}\n{}", String::from_utf8_lossy(&o.stderr));
    assert!(stdout.contains("1 views (1 from the user's images), 0 generated pixels"), "{stdout}");
    let scene = zeroscene_core::formats::gltf::import_scene_glb(&std::fs::read(&out).unwrap()).unwrap();
    let base = scene.assets[0].mesh.material.base_color_texture.clone().expect("a base colour texture");
    let mut errors: Vec<u8> =
        base.pixels.iter().map(|p| (0..3).map(|c| p[c].abs_diff(ORANGE[c])).max().unwrap()).collect();
    errors.sort_unstable();
    assert!(errors[errors.len() / 2] <= 4, "the median texel is {} off the picture", errors[errors.len() / 2]);
    let bad = format!("1={}", picture.display());
    let o = run(&["--view-image", &bad]);
    assert!(!o.status.success());
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert!(stderr.contains("view 1 is not among the 1 views"), "{stderr}");
    let o = run(&["--view-image", "front.png"]);
    assert!(!o.status.success() && String::from_utf8_lossy(&o.stderr).contains("expected INDEX=PATH"));
    let _ = std::fs::remove_dir_all(dir);
}
