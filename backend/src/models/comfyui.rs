//! ComfyUI HTTP API adapter for the text-to-image role of texturing (paper Sec. 3.3: a
//! geometry-conditioned, mask-guided generator).
//!
//! Protocol (ComfyUI's server):
//! 1. `POST /upload/image` (multipart: `image` = PNG file, `type` = `input`, `overwrite` =
//!    `true`) for the condition image (object-space normals as RGB), the known image and the mask
//!    (white = paint); answers `{"name": ..., "subfolder": ..., "type": "input"}`.
//! 2. `POST /prompt` with `{"prompt": WORKFLOW, "client_id": ...}`; answers `{"prompt_id": ...}`
//!    (or `{"error": ..., "node_errors": ...}` with HTTP 400).
//! 3. `GET /history/{prompt_id}` until it answers `{prompt_id: {"outputs": {node: {"images":
//!    [{"filename", "subfolder", "type"}]}}, "status": {...}}}` (`{}` while queued or running;
//!    `status.status_str == "error"` fails).
//! 4. `GET /view?filename=..&subfolder=..&type=..` answers the image.
//!
//! The workflow is a ComfyUI API-format JSON template (default:
//! `backend/assets/comfyui_texture_workflow.json`, ControlNet (normal) + inpainting). Every string
//! value equal to `{{CONDITION_IMAGE}}`, `{{KNOWN_IMAGE}}`, `{{MASK_IMAGE}}` or `{{PROMPT}}` is
//! replaced by the uploaded name / the prompt, and `{{SEED}}` by the seed as a number. Values are
//! substituted in the parsed JSON, so prompts need no escaping.

use std::sync::atomic::{AtomicU64, Ordering};
use std::time::Duration;

use image::{GrayImage, RgbImage};

use zeroscene_core::geom::mesh::Rgba8Image;
use zeroscene_core::texturing::{GeneratorError, ViewGenerator, ViewRequest};

pub use super::config::ComfyUiConfig;
use super::http::{png_bytes, HttpClient};
use super::roles::{ModelError, TextToImage};

/// The default workflow template.
pub const DEFAULT_WORKFLOW: &str = include_str!("../../assets/comfyui_texture_workflow.json");
/// Placeholders of the workflow template.
pub const PLACEHOLDERS: [&str; 5] =
    ["{{CONDITION_IMAGE}}", "{{KNOWN_IMAGE}}", "{{MASK_IMAGE}}", "{{PROMPT}}", "{{SEED}}"];

/// The ComfyUI client.
pub struct ComfyUi {
    config: ComfyUiConfig,
    workflow: serde_json::Value,
    http: HttpClient,
    next_seed: AtomicU64,
    client_id: String,
}

/// Replaces the placeholders in a workflow (see the module docs).
pub fn fill_workflow(
    template: &serde_json::Value,
    condition: &str,
    known: &str,
    mask: &str,
    prompt: &str,
    seed: u64,
) -> serde_json::Value {
    use serde_json::Value;
    match template {
        Value::String(s) => match s.as_str() {
            "{{CONDITION_IMAGE}}" => Value::String(condition.to_owned()),
            "{{KNOWN_IMAGE}}" => Value::String(known.to_owned()),
            "{{MASK_IMAGE}}" => Value::String(mask.to_owned()),
            "{{PROMPT}}" => Value::String(prompt.to_owned()),
            "{{SEED}}" => Value::from(seed),
            _ => template.clone(),
        },
        Value::Array(a) => {
            Value::Array(a.iter().map(|v| fill_workflow(v, condition, known, mask, prompt, seed)).collect())
        }
        Value::Object(o) => Value::Object(
            o.iter().map(|(k, v)| (k.clone(), fill_workflow(v, condition, known, mask, prompt, seed))).collect(),
        ),
        _ => template.clone(),
    }
}

fn contains_placeholder(v: &serde_json::Value, p: &str) -> bool {
    match v {
        serde_json::Value::String(s) => s == p,
        serde_json::Value::Array(a) => a.iter().any(|x| contains_placeholder(x, p)),
        serde_json::Value::Object(o) => o.values().any(|x| contains_placeholder(x, p)),
        _ => false,
    }
}

fn gen_err(reason: impl std::fmt::Display) -> GeneratorError {
    GeneratorError { implementation: "http:comfyui".to_owned(), reason: reason.to_string() }
}

impl ComfyUi {
    /// # Errors
    /// [`ModelError::Config`] for an unreadable or invalid workflow (it must be a JSON object
    /// holding every placeholder) or a bad policy.
    pub fn new(config: ComfyUiConfig) -> Result<Self, ModelError> {
        let text = match &config.workflow {
            Some(p) => std::fs::read_to_string(p)
                .map_err(|e| ModelError::Config(format!("comfyui workflow {}: {e}", p.display())))?,
            None => DEFAULT_WORKFLOW.to_owned(),
        };
        let workflow: serde_json::Value = serde_json::from_str(&text)
            .map_err(|e| ModelError::Config(format!("comfyui workflow is not JSON: {e}")))?;
        if !workflow.is_object() {
            return Err(ModelError::Config("comfyui workflow must be a JSON object (API format)".to_owned()));
        }
        for p in PLACEHOLDERS {
            if !contains_placeholder(&workflow, p) {
                return Err(ModelError::Config(format!("comfyui workflow lacks the placeholder {p}")));
            }
        }
        let http = HttpClient::new("comfyui", config.http)?;
        let next_seed = AtomicU64::new(config.seed);
        let client_id = format!("zeroscene-{}", std::process::id());
        Ok(Self { config, workflow, http, next_seed, client_id })
    }

    fn url(&self, path: &str) -> String {
        format!("{}{path}", self.config.base_url.trim_end_matches('/'))
    }

    fn upload(&self, png: &[u8], name: &str) -> Result<String, ModelError> {
        let url = self.url("/upload/image");
        let build = |c: &reqwest::Client| -> Result<reqwest::RequestBuilder, ModelError> {
            let part = reqwest::multipart::Part::bytes(png.to_vec())
                .file_name(name.to_owned())
                .mime_str("image/png")
                .map_err(|e| ModelError::Config(e.to_string()))?;
            let form =
                reqwest::multipart::Form::new().part("image", part).text("type", "input").text("overwrite", "true");
            Ok(c.post(&url).multipart(form))
        };
        let answer = self.http.send(&build)?;
        let v: serde_json::Value = serde_json::from_slice(&answer)
            .map_err(|e| self.http.remote(format!("/upload/image answered invalid JSON: {e}")))?;
        let stored = v
            .get("name")
            .and_then(|n| n.as_str())
            .filter(|n| !n.is_empty())
            .ok_or_else(|| self.http.remote("/upload/image answer has no `name`"))?;
        // LoadImage takes `subfolder/name` when the server put it in a subfolder.
        Ok(match v.get("subfolder").and_then(|s| s.as_str()).filter(|s| !s.is_empty()) {
            Some(sub) => format!("{sub}/{stored}"),
            None => stored.to_owned(),
        })
    }

    /// The whole protocol for one image: uploads, queue, poll, fetch. Returns the decoded image.
    ///
    /// # Errors
    /// [`ModelError::Remote`] for any failure of the service or an answer outside the protocol.
    pub fn run(
        &self,
        condition: &RgbImage,
        known: &RgbImage,
        mask: &GrayImage,
        prompt: &str,
        seed: u64,
    ) -> Result<RgbImage, ModelError> {
        let tag = format!("{}-{seed}", self.client_id);
        let condition_name = self
            .upload(&png_bytes(image::DynamicImage::ImageRgb8(condition.clone()))?, &format!("{tag}-condition.png"))?;
        let known_name =
            self.upload(&png_bytes(image::DynamicImage::ImageRgb8(known.clone()))?, &format!("{tag}-known.png"))?;
        let mask_name =
            self.upload(&png_bytes(image::DynamicImage::ImageLuma8(mask.clone()))?, &format!("{tag}-mask.png"))?;
        let workflow = fill_workflow(&self.workflow, &condition_name, &known_name, &mask_name, prompt, seed);
        let body = serde_json::json!({ "prompt": workflow, "client_id": self.client_id });
        let url = self.url("/prompt");
        let answer = self.http.send(&|c| Ok(c.post(&url).json(&body)))?;
        let v: serde_json::Value = serde_json::from_slice(&answer)
            .map_err(|e| self.http.remote(format!("/prompt answered invalid JSON: {e}")))?;
        let id = v
            .get("prompt_id")
            .and_then(|p| p.as_str())
            .ok_or_else(|| self.http.remote(format!("/prompt answer has no `prompt_id`: {v}")))?
            .to_owned();
        if id.is_empty() || !id.chars().all(|c| c.is_ascii_alphanumeric() || c == '-' || c == '_') {
            return Err(self.http.remote(format!("/prompt answered an unusable prompt_id {id:?}")));
        }
        let history_url = self.url(&format!("/history/{id}"));
        let limit_s = self.config.job_timeout_s.unwrap_or(self.config.http.timeout_s);
        let deadline = std::time::Instant::now() + Duration::from_secs_f64(limit_s);
        let image_ref = loop {
            let answer = self.http.send(&|c| Ok(c.get(&history_url)))?;
            let v: serde_json::Value = serde_json::from_slice(&answer)
                .map_err(|e| self.http.remote(format!("/history answered invalid JSON: {e}")))?;
            if let Some(entry) = v.get(&id) {
                if entry.pointer("/status/status_str").and_then(|s| s.as_str()) == Some("error") {
                    return Err(self.http.remote(format!(
                        "workflow failed: {}",
                        entry.pointer("/status/messages").map(|m| m.to_string()).unwrap_or_default()
                    )));
                }
                let outputs = entry.get("outputs").and_then(|o| o.as_object());
                let first = outputs
                    .and_then(|o| o.values().find_map(|node| node.get("images").and_then(|i| i.get(0)).cloned()));
                if let Some(img) = first {
                    break img;
                }
                if entry.pointer("/status/completed").and_then(|c| c.as_bool()) == Some(true) {
                    return Err(self.http.remote("workflow completed without an output image"));
                }
            }
            if std::time::Instant::now() > deadline {
                return Err(self.http.remote(format!("prompt {id} produced no image within {limit_s} s")));
            }
            std::thread::sleep(Duration::from_millis(self.config.poll_ms));
        };
        let field = |k: &str| image_ref.get(k).and_then(|f| f.as_str()).unwrap_or("").to_owned();
        let filename = field("filename");
        if filename.is_empty() {
            return Err(self.http.remote("history output image has no filename"));
        }
        let (subfolder, kind) =
            (field("subfolder"), if field("type").is_empty() { "output".to_owned() } else { field("type") });
        let view_url = reqwest::Url::parse_with_params(
            &self.url("/view"),
            &[("filename", filename.as_str()), ("subfolder", subfolder.as_str()), ("type", kind.as_str())],
        )
        .map_err(|e| self.http.remote(format!("bad /view URL: {e}")))?;
        let bytes = self.http.send(&|c| Ok(c.get(view_url.clone())))?;
        let out = image::load_from_memory(&bytes)
            .map_err(|e| self.http.remote(format!("/view answered no image: {e}")))?
            .to_rgb8();
        let (w, h) = condition.dimensions();
        Ok(if out.dimensions() == (w, h) {
            out
        } else {
            image::imageops::resize(&out, w, h, image::imageops::FilterType::Lanczos3)
        })
    }
}

/// The images a remote generator is sent for one view: the condition (object-space normals as
/// RGB, black background), the known image (black where unknown) and the mask (255 = paint).
pub fn request_images(r: &ViewRequest<'_>) -> (RgbImage, RgbImage, GrayImage) {
    let c = r.condition;
    let (w, h) = (c.width, c.height);
    let idx = |x: u32, y: u32| (y as usize) * (w as usize) + x as usize;
    let condition = RgbImage::from_fn(w, h, |x, y| {
        let i = idx(x, y);
        if c.depth[i] > 0.0 {
            image::Rgb(c.normal[i].to_array().map(|v| ((0.5 * v + 0.5).clamp(0.0, 1.0) * 255.0).round() as u8))
        } else {
            image::Rgb([0, 0, 0])
        }
    });
    let known = RgbImage::from_fn(w, h, |x, y| {
        let p = r.known.pixels[idx(x, y)];
        image::Rgb(if p[3] == 255 { [p[0], p[1], p[2]] } else { [0, 0, 0] })
    });
    let mask = GrayImage::from_fn(w, h, |x, y| image::Luma([if r.mask[idx(x, y)] { 255 } else { 0 }]));
    (condition, known, mask)
}

/// RGB -> RGBA8 (opaque).
pub fn to_rgba8(image: &RgbImage) -> Rgba8Image {
    Rgba8Image {
        width: image.width(),
        height: image.height(),
        pixels: image.pixels().map(|p| [p.0[0], p.0[1], p.0[2], 255]).collect(),
    }
}

impl ViewGenerator for ComfyUi {
    fn implementation(&self) -> String {
        "http:comfyui".to_owned()
    }
    fn generate(&self, r: &ViewRequest<'_>) -> Result<Rgba8Image, GeneratorError> {
        let (condition, known, mask) = request_images(r);
        self.run(&condition, &known, &mask, r.prompt, r.seed).map(|img| to_rgba8(&img)).map_err(gen_err)
    }
}

impl TextToImage for ComfyUi {
    fn implementation(&self) -> String {
        "http:comfyui".to_owned()
    }
    fn generate(
        &self,
        prompt: &str,
        condition: &RgbImage,
        known: Option<(&RgbImage, &GrayImage)>,
    ) -> Result<RgbImage, ModelError> {
        let seed = self.next_seed.fetch_add(1, Ordering::Relaxed);
        let (w, h) = condition.dimensions();
        let (k, m) = match known {
            Some((k, m)) => (k.clone(), m.clone()),
            None => (RgbImage::new(w, h), GrayImage::from_pixel(w, h, image::Luma([255]))),
        };
        self.run(condition, &k, &m, prompt, seed)
    }
}
