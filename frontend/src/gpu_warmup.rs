//! Compiles the GPU layout kernels ahead of use without stalling the page (issue 7: "no frame
//! longer than 100 ms during optimisation").
//!
//! wgpu creates compute pipelines with WebGPU's synchronous `createComputePipeline`. Chromium's
//! GPU process then compiles the shader on its main thread when the pipeline is first used, and
//! while it does (3.9 s for `layout_chamfer.wgsl` on SwiftShader, measured with
//! `tests/browser/layout_bench.mjs`) the page gets no animation frames. WebGPU's
//! `createComputePipelineAsync` compiles off that thread. wgpu 30 has no asynchronous pipeline
//! creation and cannot wrap a JavaScript pipeline, so this module creates the same pipelines
//! (same WGSL text, same bind group layout, same entry points: [`zeroscene_gpu::layout`]'s
//! [`ENTRY_POINTS`] and [`bind_group_layout_entries`]) through the device's JavaScript object
//! with `createComputePipelineAsync`, waits for them, and keeps them alive for the page's
//! lifetime. Dawn (Chromium's WebGPU) deduplicates pipelines by content while one is alive, so
//! wgpu's later synchronous creation returns the compiled pipeline instead of compiling again.
//!
//! [`start`] begins the compilation once, when the viewport's device is up; [`layout_ready`]
//! waits for it (frame by frame) before a layout run. If anything here fails (an older browser,
//! a WebGPU implementation without deduplication), the run still works: wgpu compiles the
//! pipelines itself, with the stall this module exists to avoid, and the failure is logged.

use std::cell::RefCell;

use js_sys::{Array, Function, Object, Promise, Reflect};
use wasm_bindgen::prelude::*;
use wasm_bindgen::JsCast;
use wasm_bindgen_futures::JsFuture;
use zeroscene_gpu::layout::{bind_group_layout_entries, ENTRY_POINTS};
use zeroscene_gpu::shaders;

use crate::dom;
use crate::dom::next_frame;

/// Animation frames [`start`] waits before compiling (about a second at 60 Hz).
pub const START_DELAY_FRAMES: usize = 60;

enum Warm {
    Cold,
    Compiling,
    /// The JavaScript objects (module, layouts, pipelines) kept alive so Dawn's cache keeps them.
    Ready(#[allow(dead_code)] Vec<JsValue>),
    /// Logged and reported on `<body>`; wgpu then compiles the pipelines itself.
    Failed,
}

thread_local! {
    static STATE: RefCell<Warm> = const { RefCell::new(Warm::Cold) };
}

/// `data-layout-warmup` on `<body>`: `compiling`, `ready` (with the milliseconds it took in
/// `data-layout-warmup-ms`) or `failed` (the message in `data-layout-warmup-error`).
fn report(state: &str) {
    dom::set_body_attribute("data-layout-warmup", state);
}

/// Starts compiling the layout pipelines on `device` (once per page; later calls do nothing).
pub fn start(device: &wgpu::Device) {
    let cold = STATE.with(|s| {
        let mut s = s.borrow_mut();
        if matches!(*s, Warm::Cold) {
            *s = Warm::Compiling;
            true
        } else {
            false
        }
    });
    if !cold {
        return;
    }
    report("compiling");
    let device = device.clone();
    wasm_bindgen_futures::spawn_local(async move {
        // Let the viewport draw its first frames first. Measured on SwiftShader: started at once,
        // the compilation held the page's frames for 4.6 s and 7.7 s in 2 of 6 page loads;
        // after 60 frames, in none of 5. (SwiftShader compiles the viewport's draw routines at
        // first use, and its code generation is serialised, so those wait for the kernels.)
        for _ in 0..START_DELAY_FRAMES {
            next_frame().await;
        }
        let t0 = crate::dom::now_ms();
        let outcome = compile(&device).await;
        let next = match outcome {
            Ok(kept) => {
                dom::set_body_attribute("data-layout-warmup-ms", &format!("{:.0}", crate::dom::now_ms() - t0));
                report("ready");
                Warm::Ready(kept)
            }
            Err(e) => {
                dom::log(&format!(
                    "compiling the layout kernels ahead of time failed (the run compiles them itself): {e}"
                ));
                dom::set_body_attribute("data-layout-warmup-error", &e);
                report("failed");
                Warm::Failed
            }
        };
        STATE.with(|s| *s.borrow_mut() = next);
    });
}

/// Starts the compilation if needed and waits, an animation frame at a time, until it is done
/// (or failed: then wgpu compiles the pipelines itself).
pub async fn layout_ready(device: &wgpu::Device) {
    start(device);
    while STATE.with(|s| matches!(*s.borrow(), Warm::Compiling)) {
        next_frame().await;
    }
}

fn js_error(context: &str, e: &JsValue) -> String {
    let text = e
        .as_string()
        .or_else(|| Reflect::get(e, &JsValue::from_str("message")).ok().and_then(|m| m.as_string()))
        .unwrap_or_else(|| format!("{e:?}"));
    format!("{context}: {text}")
}

fn call(target: &JsValue, method: &str, args: &[JsValue]) -> Result<JsValue, String> {
    let f: Function = Reflect::get(target, &JsValue::from_str(method))
        .map_err(|e| js_error(method, &e))?
        .dyn_into()
        .map_err(|_| format!("GPUDevice.{method} is not a function"))?;
    f.apply(target, &args.iter().collect::<Array>()).map_err(|e| js_error(method, &e))
}

fn object(fields: &[(&str, JsValue)]) -> Result<JsValue, String> {
    let o = Object::new();
    for (k, v) in fields {
        Reflect::set(&o, &JsValue::from_str(k), v).map_err(|e| js_error("building a descriptor", &e))?;
    }
    Ok(o.into())
}

/// The WebGPU form of one of wgpu's bind group layout entries, as wgpu's WebGPU backend writes it.
fn layout_entry(e: &wgpu::BindGroupLayoutEntry) -> Result<JsValue, String> {
    let wgpu::BindingType::Buffer { ty, has_dynamic_offset, min_binding_size } = e.ty else {
        return Err(format!("binding {}: only buffer bindings are mirrored", e.binding));
    };
    let kind = match ty {
        wgpu::BufferBindingType::Uniform => "uniform",
        wgpu::BufferBindingType::Storage { read_only: true } => "read-only-storage",
        wgpu::BufferBindingType::Storage { read_only: false } => "storage",
    };
    let mut buffer =
        vec![("type", JsValue::from_str(kind)), ("hasDynamicOffset", JsValue::from_bool(has_dynamic_offset))];
    if let Some(size) = min_binding_size {
        buffer.push(("minBindingSize", JsValue::from_f64(size.get() as f64)));
    }
    object(&[
        ("binding", JsValue::from(e.binding)),
        ("visibility", JsValue::from(e.visibility.bits())),
        ("buffer", object(&buffer)?),
    ])
}

async fn compile(device: &wgpu::Device) -> Result<Vec<JsValue>, String> {
    let Some(gpu) = device.as_webgpu() else {
        return Err("the device is not a WebGPU device".to_owned());
    };
    let dev: &JsValue = gpu.as_ref();
    let module = call(
        dev,
        "createShaderModule",
        &[object(&[
            ("code", JsValue::from_str(&shaders::LAYOUT_CHAMFER.composed())),
            ("label", JsValue::from_str(shaders::LAYOUT_CHAMFER.file_name)),
        ])?],
    )?;
    let entries: Array = bind_group_layout_entries().iter().map(layout_entry).collect::<Result<_, _>>()?;
    let group_layout = call(
        dev,
        "createBindGroupLayout",
        &[object(&[("label", JsValue::from_str("layout")), ("entries", entries.into())])?],
    )?;
    let pipeline_layout = call(
        dev,
        "createPipelineLayout",
        &[object(&[("label", JsValue::from_str("layout")), ("bindGroupLayouts", Array::of1(&group_layout).into())])?],
    )?;
    // All three at once: the browser may compile them in parallel.
    let mut promises = Vec::new();
    for entry in ENTRY_POINTS {
        let stage = object(&[("module", module.clone()), ("entryPoint", JsValue::from_str(entry))])?;
        let desc =
            object(&[("label", JsValue::from_str(entry)), ("layout", pipeline_layout.clone()), ("compute", stage)])?;
        let promise: Promise = call(dev, "createComputePipelineAsync", &[desc])?
            .dyn_into()
            .map_err(|_| "createComputePipelineAsync did not return a promise".to_owned())?;
        promises.push((entry, promise));
    }
    let mut kept = vec![module, group_layout, pipeline_layout];
    for (entry, promise) in promises {
        kept.push(JsFuture::from(promise).await.map_err(|e| js_error(entry, &e))?);
    }
    Ok(kept)
}
