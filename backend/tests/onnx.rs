//! The ONNX Runtime path: tiny graphs hand-encoded as ONNX protobuf here (no Python, no files),
//! and ISNet on a real YCB-Video frame against its ground-truth labels.
//!
//! Needs ONNX Runtime and ISNet installed by `scripts/install_models.sh` (or ORT_DYLIB_PATH).

#![allow(clippy::unwrap_used, clippy::expect_used)] // tests: a failed unwrap is a failed test

mod common;

use std::path::PathBuf;

use zeroscene::models::config::OnnxConfig;
use zeroscene::models::onnx::{OnnxImageModel, OnnxImageToImage, OnnxSegmenter, OrtRuntime, TensorF32};
use zeroscene::models::yolo_seg::OnnxYoloSeg;
use zeroscene::models::{Segmenter, SuperResolver};

// ---- a minimal protobuf writer for ONNX ModelProto ----------------------------------------

fn varint(out: &mut Vec<u8>, mut v: u64) {
    loop {
        let b = (v & 0x7f) as u8;
        v >>= 7;
        if v == 0 {
            out.push(b);
            return;
        }
        out.push(b | 0x80);
    }
}
fn key(out: &mut Vec<u8>, field: u32, wire: u8) {
    varint(out, (u64::from(field) << 3) | u64::from(wire));
}
fn int_field(out: &mut Vec<u8>, field: u32, v: i64) {
    key(out, field, 0);
    varint(out, v as u64);
}
fn bytes_field(out: &mut Vec<u8>, field: u32, b: &[u8]) {
    key(out, field, 2);
    varint(out, b.len() as u64);
    out.extend_from_slice(b);
}

/// TensorShapeProto dims: `Some(n)` is dim_value, `None` a symbolic dim_param.
fn value_info(name: &str, dims: &[Option<i64>]) -> Vec<u8> {
    let mut shape = Vec::new();
    for (i, d) in dims.iter().enumerate() {
        let mut dim = Vec::new();
        match d {
            Some(v) => int_field(&mut dim, 1, *v),
            None => bytes_field(&mut dim, 2, format!("d{i}").as_bytes()),
        }
        bytes_field(&mut shape, 1, &dim);
    }
    let mut tensor_type = Vec::new();
    int_field(&mut tensor_type, 1, 1); // elem_type FLOAT
    bytes_field(&mut tensor_type, 2, &shape);
    let mut type_proto = Vec::new();
    bytes_field(&mut type_proto, 1, &tensor_type);
    let mut vi = Vec::new();
    bytes_field(&mut vi, 1, name.as_bytes());
    bytes_field(&mut vi, 2, &type_proto);
    vi
}

/// A scalar float initializer.
fn scalar(name: &str, v: f32) -> Vec<u8> {
    let mut t = Vec::new();
    int_field(&mut t, 2, 1); // data_type FLOAT, no dims = scalar
    bytes_field(&mut t, 8, name.as_bytes());
    bytes_field(&mut t, 9, &v.to_le_bytes()); // raw_data
    t
}

/// A float tensor initializer of shape `dims`.
fn tensor(name: &str, dims: &[i64], data: &[f32]) -> Vec<u8> {
    let mut t = Vec::new();
    for d in dims {
        int_field(&mut t, 1, *d);
    }
    int_field(&mut t, 2, 1); // data_type FLOAT
    bytes_field(&mut t, 8, name.as_bytes());
    bytes_field(&mut t, 9, &data.iter().flat_map(|v| v.to_le_bytes()).collect::<Vec<u8>>());
    t
}

struct Node<'a> {
    op: &'a str,
    inputs: &'a [&'a str],
    outputs: &'a [&'a str],
    /// INTS attributes.
    ints: &'a [(&'a str, &'a [i64])],
}

fn model(nodes: &[Node], initializers: &[Vec<u8>], inputs: &[Vec<u8>], outputs: &[Vec<u8>]) -> Vec<u8> {
    let mut graph = Vec::new();
    for n in nodes {
        let mut node = Vec::new();
        for i in n.inputs {
            bytes_field(&mut node, 1, i.as_bytes());
        }
        for o in n.outputs {
            bytes_field(&mut node, 2, o.as_bytes());
        }
        bytes_field(&mut node, 4, n.op.as_bytes());
        for (name, values) in n.ints {
            let mut attr = Vec::new();
            bytes_field(&mut attr, 1, name.as_bytes());
            for v in *values {
                int_field(&mut attr, 8, *v);
            }
            int_field(&mut attr, 20, 7); // AttributeType INTS
            bytes_field(&mut node, 5, &attr);
        }
        bytes_field(&mut graph, 1, &node);
    }
    bytes_field(&mut graph, 2, b"test");
    for t in initializers {
        bytes_field(&mut graph, 5, t);
    }
    for i in inputs {
        bytes_field(&mut graph, 11, i);
    }
    for o in outputs {
        bytes_field(&mut graph, 12, o);
    }
    let mut opset = Vec::new();
    bytes_field(&mut opset, 1, b"");
    int_field(&mut opset, 2, 13);
    let mut m = Vec::new();
    int_field(&mut m, 1, 8); // ir_version
    bytes_field(&mut m, 2, b"zeroscene-test");
    bytes_field(&mut m, 7, &graph);
    bytes_field(&mut m, 8, &opset);
    m
}

fn runtime() -> OrtRuntime {
    let rt = OrtRuntime::new(None, &common::installed_data_dir(), Some(2));
    assert!(rt.dylib_path().is_some(), "ONNX Runtime missing: run scripts/install_models.sh or set ORT_DYLIB_PATH");
    rt
}

fn config(name: &str, size: [u32; 2]) -> OnnxConfig {
    OnnxConfig {
        name: Some(name.to_owned()),
        path: PathBuf::from(format!("{name}.onnx")),
        input_size: size,
        mean: [0.0; 3],
        std: [255.0; 3],
        layout: "NCHW".to_owned(),
        inputs: Vec::new(),
        output: None,
        output_mean: [0.0; 3],
        output_std: [255.0; 3],
    }
}

#[test]
fn hand_encoded_add_mul_graph_runs_through_ort() {
    // y = (x + 0.25) * 2 on a [1, 3, h, w] input.
    let bytes = model(
        &[
            Node { op: "Add", inputs: &["x", "quarter"], outputs: &["t"], ints: &[] },
            Node { op: "Mul", inputs: &["t", "two"], outputs: &["y"], ints: &[] },
        ],
        &[scalar("quarter", 0.25), scalar("two", 2.0)],
        &[value_info("x", &[Some(1), Some(3), None, None])],
        &[value_info("y", &[Some(1), Some(3), None, None])],
    );
    let rt = runtime();
    let session = rt.session_from_memory(&bytes).unwrap();
    let mut cfg = config("addmul", [4, 2]);
    // Normalise pixels to 0..1; the output maps back with value * 100.
    cfg.output_std = [100.0; 3];
    let model = OnnxImageModel::from_session(session, cfg).unwrap();
    let out =
        model.run(vec![TensorF32 { shape: vec![1, 3, 1, 2], data: vec![0.0, 1.0, 2.0, 3.0, -0.25, 0.5] }]).unwrap();
    assert_eq!(out.shape, vec![1, 3, 1, 2]);
    assert_eq!(out.data, vec![0.5, 2.5, 4.5, 6.5, 0.0, 1.5]);
    // Through the image path: pixel 51 -> 0.2 -> (0.45 * 2) = 0.9 -> 90.
    let sr = OnnxImageToImage::new(model);
    assert_eq!(SuperResolver::implementation(&sr), "onnx:addmul");
    let img = image::RgbImage::from_pixel(4, 2, image::Rgb([51, 0, 102]));
    let up = sr.upscale(&img, 1).unwrap();
    assert_eq!(up.dimensions(), (4, 2));
    assert_eq!(up.get_pixel(1, 1).0, [90, 50, 130]);
}

/// `execution_provider` of the models config: `cpu` and `auto` open a session on any runtime;
/// `cuda` and `tensorrt` either run (a runtime with them, on a machine with CUDA) or fail with a
/// message that names the provider, never silently on the CPU.
#[test]
fn execution_providers_open_a_session_or_say_why_not() {
    use zeroscene::models::config::ExecutionProvider;
    let bytes = model(
        &[Node { op: "Add", inputs: &["x", "quarter"], outputs: &["y"], ints: &[] }],
        &[scalar("quarter", 0.25)],
        &[value_info("x", &[Some(1), Some(3), None, None])],
        &[value_info("y", &[Some(1), Some(3), None, None])],
    );
    for ep in [ExecutionProvider::Cpu, ExecutionProvider::Auto] {
        runtime().with_execution_provider(ep).session_from_memory(&bytes).unwrap_or_else(|e| panic!("{ep:?}: {e}"));
    }
    for (ep, name) in
        [(ExecutionProvider::Cuda, "CUDAExecutionProvider"), (ExecutionProvider::Tensorrt, "TensorrtExecutionProvider")]
    {
        if let Err(e) = runtime().with_execution_provider(ep).session_from_memory(&bytes) {
            let message = e.to_string();
            assert!(message.contains(name) && message.contains("execution_provider"), "{ep:?}: {message}");
        }
    }
}

#[test]
fn hand_encoded_reduce_mean_graph_is_a_segmenter() {
    // mask = mean over channels of the normalised image: a [1,1,h,w] output in 0..1.
    let bytes = model(
        &[Node { op: "ReduceMean", inputs: &["input"], outputs: &["output"], ints: &[("axes", &[1])] }],
        &[],
        &[value_info("input", &[Some(1), Some(3), Some(8), Some(8)])],
        &[value_info("output", &[Some(1), Some(1), Some(8), Some(8)])],
    );
    let rt = runtime();
    let model = OnnxImageModel::from_session(rt.session_from_memory(&bytes).unwrap(), config("mean", [8, 8])).unwrap();
    let seg = OnnxSegmenter::new(model);
    let img = image::RgbImage::from_fn(
        16,
        16,
        |x, _| if x < 8 { image::Rgb([255, 255, 255]) } else { image::Rgb([0, 0, 0]) },
    );
    let mask = seg.segment(&img).unwrap();
    assert_eq!(mask.dimensions(), (16, 16));
    assert_eq!(mask.get_pixel(2, 5).0[0], 255);
    assert_eq!(mask.get_pixel(13, 5).0[0], 0);
    // A wrong input count is an error, not a panic.
    let model = OnnxImageModel::from_session(rt.session_from_memory(&bytes).unwrap(), config("mean", [8, 8])).unwrap();
    assert!(model.run(vec![]).is_err());
    // Garbage bytes are refused by the runtime.
    assert!(rt.session_from_memory(b"not an onnx model").is_err());
}

/// A YOLO-seg graph on a 64 x 64 input, one class, one mask coefficient: the prototype is the
/// image's brightness (channel mean, 0..1) minus 0.5, the detections are two boxes (the input's
/// left and right halves) with coefficient 20, so each instance is the bright part of its half.
/// Candidates are padded to 16 (more than the 6 channels, as in real exports).
fn yolo_seg_graph() -> Vec<u8> {
    let n = 16;
    let mut det = vec![0.0f32; 6 * n];
    for (j, (cx, score)) in [(16.0, 0.9), (48.0, 0.8)].into_iter().enumerate() {
        for (c, v) in [cx, 32.0, 32.0, 64.0, score, 20.0].into_iter().enumerate() {
            det[c * n + j] = v;
        }
    }
    model(
        &[
            Node { op: "ReduceMean", inputs: &["images"], outputs: &["bright"], ints: &[("axes", &[1])] },
            Node { op: "Sub", inputs: &["bright", "half"], outputs: &["output1"], ints: &[] },
            Node { op: "Identity", inputs: &["boxes"], outputs: &["output0"], ints: &[] },
        ],
        &[scalar("half", 0.5), tensor("boxes", &[1, 6, n as i64], &det)],
        &[value_info("images", &[Some(1), Some(3), Some(64), Some(64)])],
        &[
            value_info("output0", &[Some(1), Some(6), Some(n as i64)]),
            value_info("output1", &[Some(1), Some(1), Some(64), Some(64)]),
        ],
    )
}

/// The models config of the YOLO-seg graph at `path`.
fn yolo_toml(path: &std::path::Path) -> String {
    format!(
        "[segment]\nkind = \"onnx_yolo_seg\"\npath = {:?}\ninput_size = [64, 64]\nclasses = [\"thing\"]\n",
        path.display().to_string()
    )
}

fn yolo_config(path: &std::path::Path) -> zeroscene::models::config::YoloSegConfig {
    match zeroscene::models::ModelsConfig::parse(&yolo_toml(path)).unwrap().segment {
        Some(zeroscene::models::RoleConfig::OnnxYoloSeg(y)) => y,
        other => panic!("not a YOLO-seg role: {other:?}"),
    }
}

/// A 96 x 64 photo (letterboxed: scale 2/3, 10 rows of padding): black, a white disc in the left
/// half and a white square in the right half; their masks.
fn two_shapes() -> (image::RgbImage, [Vec<bool>; 2]) {
    let inside = |x: u32, y: u32| {
        let (fx, fy) = (x as f32 + 0.5, y as f32 + 0.5);
        let disc = (fx - 24.0).powi(2) + (fy - 32.0).powi(2) < 14.0f32.powi(2);
        let square = (60..84).contains(&x) && (20..44).contains(&y);
        (disc, square)
    };
    let img = image::RgbImage::from_fn(96, 64, |x, y| {
        let (d, q) = inside(x, y);
        if d || q {
            image::Rgb([255, 255, 255])
        } else {
            image::Rgb([0, 0, 0])
        }
    });
    let masks = [
        (0..96 * 64).map(|i| inside(i % 96, i / 96).0).collect(),
        (0..96 * 64).map(|i| inside(i % 96, i / 96).1).collect(),
    ];
    (img, masks)
}

fn mask_iou(a: &image::GrayImage, b: &[bool]) -> f32 {
    let (mut inter, mut union) = (0usize, 0usize);
    for (p, &t) in a.pixels().zip(b) {
        let m = p.0[0] > 127;
        inter += usize::from(m && t);
        union += usize::from(m || t);
    }
    inter as f32 / union.max(1) as f32
}

#[test]
fn hand_encoded_yolo_seg_graph_gives_one_mask_per_object() {
    let dir = common::temp_dir("yolo-seg");
    let path = dir.join("yolo-seg.onnx");
    std::fs::write(&path, yolo_seg_graph()).unwrap();
    let seg = OnnxYoloSeg::load(&runtime(), yolo_config(&path), &dir).unwrap();
    assert_eq!(seg.implementation(), "onnx:yolo-seg");
    let (img, truth) = two_shapes();
    let found = seg.instances(&img).unwrap().unwrap();
    assert_eq!(found.len(), 2, "{:?}", found.iter().map(|f| (&f.label, f.score)).collect::<Vec<_>>());
    assert_eq!((found[0].label.as_str(), found[0].score), ("thing", 0.9));
    for (f, t) in found.iter().zip(&truth) {
        assert_eq!(f.mask.dimensions(), (96, 64));
        let iou = mask_iou(&f.mask, t);
        assert!(iou > 0.85, "{}: IoU {iou}", f.label);
    }
    // The foreground mask is their union.
    let union: Vec<bool> = truth[0].iter().zip(&truth[1]).map(|(a, b)| *a || *b).collect();
    assert!(mask_iou(&seg.segment(&img).unwrap(), &union) > 0.85);

    // The whole pipeline with it as the segment role: its two objects are the scene's.
    let photo = dir.join("shapes.png");
    img.save(&photo).unwrap();
    let models = dir.join("models.toml");
    std::fs::write(&models, yolo_toml(&path)).unwrap();
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_zeroscene"))
        .args([
            "generate",
            photo.to_str().unwrap(),
            "--models",
            models.to_str().unwrap(),
            "--layout-epochs",
            "1",
            "--layout-iterations",
            "20",
            "-o",
        ])
        .arg(dir.join("shapes.glb"))
        .env("ORT_DYLIB_PATH", runtime().dylib_path().unwrap())
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let doc: serde_json::Value = serde_json::from_slice(&std::fs::read(dir.join("shapes.json")).unwrap()).unwrap();
    let instances = doc["instances"].as_array().unwrap();
    assert_eq!(instances.len(), 2, "{instances:?}");
    assert!(instances.iter().all(|i| i["label"] == "thing"), "{instances:?}");
    let lefts: Vec<i64> = instances.iter().map(|i| i["bbox"][0].as_i64().unwrap()).collect();
    for x0 in [10, 60] {
        assert!(lefts.iter().any(|l| (l - x0).abs() <= 2), "{lefts:?}");
    }
    let instances_stage = doc["stages"].as_array().unwrap().iter().find(|s| s["stage"] == "instances").unwrap();
    assert!(instances_stage["implementation"].as_str().unwrap().starts_with("onnx:yolo-seg"), "{instances_stage}");

    // `bench-segment --models` times it.
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_zeroscene"))
        .args(["bench-segment", photo.to_str().unwrap(), "--runs", "2", "--models", models.to_str().unwrap()])
        .env("ORT_DYLIB_PATH", runtime().dylib_path().unwrap())
        .output()
        .unwrap();
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(out.status.success() && text.contains("segment onnx:yolo-seg on 96x64"), "{text}");
}

/// Lowest IoU accepted for ISNet's salient mask (threshold 0.5) against the union of the YCB-V
/// object labels of frame 000001. Measured 0.9637 (ONNX Runtime 1.31.1, fp16 ISNet, 2 threads);
/// the bound leaves 0.06 for runtime/version differences.
const ISNET_MIN_IOU: f64 = 0.90;

#[test]
fn isnet_segments_the_ycbv_frame() {
    let data = common::installed_data_dir();
    let isnet = data.join("models/isnet/model.onnx");
    assert!(isnet.is_file(), "ISNet missing: run scripts/install_models.sh");
    let rt = runtime();
    let model = OnnxImageModel::load(&rt, OnnxConfig::isnet(isnet), &data).unwrap();
    let seg = OnnxSegmenter::new(model);
    assert_eq!(seg.implementation(), "onnx:isnet");
    let eval = common::eval_data().join("ycbv");
    let photo = image::open(eval.join("000001-color.png")).unwrap().to_rgb8();
    let labels = image::open(eval.join("000001-label.png")).unwrap().to_luma8();
    let t = std::time::Instant::now();
    let mask = seg.segment(&photo).unwrap();
    let secs = t.elapsed().as_secs_f64();
    assert_eq!(mask.dimensions(), photo.dimensions());
    let (mut inter, mut union) = (0u64, 0u64);
    for (m, l) in mask.pixels().zip(labels.pixels()) {
        let a = m.0[0] > 127;
        let b = l.0[0] > 0;
        inter += u64::from(a && b);
        union += u64::from(a || b);
    }
    let iou = inter as f64 / union.max(1) as f64;
    println!("ISNet on ycbv/000001: IoU {iou:.4} with the union of object labels, {secs:.2} s");
    assert!(iou >= ISNET_MIN_IOU, "IoU {iou:.4} < {ISNET_MIN_IOU}");
}
