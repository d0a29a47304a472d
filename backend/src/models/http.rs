//! HTTP adapters for model roles served by other processes.
//!
//! - [`Hunyuan3d`]: the Hunyuan3D-2 `api_server` protocol. Sync: `POST /generate` with JSON
//!   `{image: base64, seed, octree_resolution, num_inference_steps, guidance_scale, texture,
//!   face_count, type: "glb"}` answers the GLB file. Async: `POST /send` (same body) answers
//!   `{"uid": ...}`; `GET /status/{uid}` answers `{"status": "processing" | "texturing"}` until
//!   `{"status": "completed", "model_base64": ...}` (or `{"status": "error", ...}`).
//! - [`OpenAiImageEdit`]: an OpenAI-compatible `POST {base}/v1/images/edits` (multipart: image,
//!   mask, prompt, model, n, size, response_format=b64_json) answering `{"data":[{"b64_json":...}]}`.
//!   The mask is a PNG whose alpha is 0 where the image is to be edited (OpenAI's convention).
//!
//! Both run on a small private tokio runtime, so the blocking pipeline threads can call them.
//! Every request has a timeout; connection errors, timeouts, 429 and 5xx are retried with
//! exponential back-off ([`HttpPolicy`]); other answers fail at once with a clear message.

use std::io::Cursor;
use std::time::Duration;

use base64::Engine;
use image::{GrayImage, RgbImage, RgbaImage};

use super::config::{HttpPolicy, Hunyuan3dConfig, Hunyuan3dMode, OpenAiConfig};
use super::roles::{ImageTo3d, Inpainter, ModelError};

/// Largest response body accepted from a model service (GLBs with textures can be large).
pub const MAX_RESPONSE_BYTES: usize = 512 * 1024 * 1024;
/// glTF binary magic.
const GLB_MAGIC: &[u8; 4] = b"glTF";

// ring is deprecated in rustls 0.23.48 only for lacking post-quantum key exchange; it avoids the
// aws-lc C build (compile time) and is sound for TLS 1.2/1.3 to model services.
/// Installs rustls' `ring` provider for the process (reqwest is built with `rustls-no-provider`).
/// Call before building any `reqwest::Client`; idempotent.
#[allow(deprecated)]
pub fn install_crypto_provider() {
    // Idempotent: fails only when a provider is already installed, which is fine.
    let _ = rustls::crypto::ring::default_provider().install_default();
}

/// A reqwest client plus the runtime that drives it.
pub(crate) struct HttpClient {
    service: String,
    client: reqwest::Client,
    runtime: tokio::runtime::Runtime,
    policy: HttpPolicy,
}

impl HttpClient {
    pub(crate) fn new(service: &str, policy: HttpPolicy) -> Result<Self, ModelError> {
        install_crypto_provider();
        let cfg = |e: String| ModelError::Config(format!("{service}: {e}"));
        if !(policy.timeout_s.is_finite() && policy.timeout_s > 0.0) {
            return Err(cfg("timeout_s must be > 0".to_owned()));
        }
        let client = reqwest::Client::builder()
            .timeout(Duration::from_secs_f64(policy.timeout_s))
            .connect_timeout(Duration::from_secs_f64(policy.timeout_s.min(10.0)))
            .build()
            .map_err(|e| cfg(e.to_string()))?;
        let runtime = tokio::runtime::Builder::new_multi_thread()
            .worker_threads(1)
            .thread_name("zs-http")
            .enable_all()
            .build()
            .map_err(|e| cfg(e.to_string()))?;
        Ok(Self { service: service.to_owned(), client, runtime, policy })
    }

    pub(crate) fn remote(&self, reason: impl Into<String>) -> ModelError {
        ModelError::Remote { service: self.service.clone(), reason: reason.into() }
    }

    /// Sends the request that `build` makes, retrying transient failures; returns status and body.
    pub(crate) fn send(
        &self,
        build: &(dyn Fn(&reqwest::Client) -> Result<reqwest::RequestBuilder, ModelError> + Sync),
    ) -> Result<Vec<u8>, ModelError> {
        self.runtime.block_on(async {
            let mut backoff = Duration::from_millis(self.policy.backoff_ms);
            let mut attempt = 0u32;
            loop {
                let outcome: Result<Vec<u8>, (bool, String)> = async {
                    let response =
                        build(&self.client).map_err(|e| (false, e.to_string()))?.send().await.map_err(|e| {
                            let what = if e.is_timeout() {
                                "timed out"
                            } else if e.is_connect() {
                                "is unreachable (connection failed)"
                            } else {
                                "request failed"
                            };
                            (true, format!("{what}: {e}"))
                        })?;
                    let status = response.status();
                    let bytes =
                        response.bytes().await.map_err(|e| (true, format!("reading the response failed: {e}")))?;
                    if bytes.len() > MAX_RESPONSE_BYTES {
                        return Err((false, format!("response of {} bytes is too large", bytes.len())));
                    }
                    if status.is_success() {
                        return Ok(bytes.to_vec());
                    }
                    let retry = status.is_server_error() || status.as_u16() == 429;
                    let body: String = String::from_utf8_lossy(&bytes).chars().take(300).collect();
                    Err((retry, format!("answered HTTP {status}: {body}")))
                }
                .await;
                match outcome {
                    Ok(b) => return Ok(b),
                    Err((true, reason)) if attempt < self.policy.retries => {
                        attempt += 1;
                        tokio::time::sleep(backoff).await;
                        backoff *= 2;
                        let _ = reason;
                    }
                    Err((_, reason)) => {
                        let tries =
                            if attempt > 0 { format!(" (after {} attempts)", attempt + 1) } else { String::new() };
                        return Err(self.remote(format!("{reason}{tries}")));
                    }
                }
            }
        })
    }
}

pub(crate) fn png_bytes(img: image::DynamicImage) -> Result<Vec<u8>, ModelError> {
    let mut out = Vec::new();
    img.write_to(&mut Cursor::new(&mut out), image::ImageFormat::Png)
        .map_err(|e| ModelError::BadOutput(e.to_string()))?;
    Ok(out)
}

/// Hunyuan3D-2 `api_server` client.
pub struct Hunyuan3d {
    config: Hunyuan3dConfig,
    http: HttpClient,
}

impl Hunyuan3d {
    /// # Errors
    /// [`ModelError::Config`] for a bad policy.
    pub fn new(config: Hunyuan3dConfig) -> Result<Self, ModelError> {
        let http = HttpClient::new("hunyuan3d", config.http)?;
        Ok(Self { config, http })
    }

    fn url(&self, path: &str) -> String {
        format!("{}{path}", self.config.base_url.trim_end_matches('/'))
    }

    fn body(&self, crop: &RgbaImage, seed: u64) -> Result<serde_json::Value, ModelError> {
        let png = png_bytes(image::DynamicImage::ImageRgba8(crop.clone()))?;
        Ok(serde_json::json!({
            "image": base64::engine::general_purpose::STANDARD.encode(png),
            "seed": seed,
            "octree_resolution": self.config.octree_resolution,
            "num_inference_steps": self.config.num_inference_steps,
            "guidance_scale": self.config.guidance_scale,
            "texture": self.config.texture,
            "face_count": self.config.face_count,
            "type": "glb",
        }))
    }

    fn check_glb(&self, bytes: Vec<u8>) -> Result<Vec<u8>, ModelError> {
        if bytes.len() < 12 || &bytes[..4] != GLB_MAGIC {
            let start: String = String::from_utf8_lossy(&bytes[..bytes.len().min(120)]).into_owned();
            return Err(self.http.remote(format!("answer is not a GLB file (starts with {start:?})")));
        }
        Ok(bytes)
    }
}

impl ImageTo3d for Hunyuan3d {
    fn implementation(&self) -> String {
        format!(
            "http:hunyuan3d:{}",
            match self.config.mode {
                Hunyuan3dMode::Sync => "sync",
                Hunyuan3dMode::Async => "async",
            }
        )
    }

    fn generate(&self, crop: &RgbaImage, seed: u64) -> Result<Vec<u8>, ModelError> {
        let body = self.body(crop, seed)?;
        match self.config.mode {
            Hunyuan3dMode::Sync => {
                let url = self.url("/generate");
                let bytes = self.http.send(&|c| Ok(c.post(&url).json(&body)))?;
                self.check_glb(bytes)
            }
            Hunyuan3dMode::Async => {
                let url = self.url("/send");
                let answer = self.http.send(&|c| Ok(c.post(&url).json(&body)))?;
                let v: serde_json::Value = serde_json::from_slice(&answer)
                    .map_err(|e| self.http.remote(format!("/send answered invalid JSON: {e}")))?;
                let uid = v
                    .get("uid")
                    .and_then(|u| u.as_str())
                    .ok_or_else(|| self.http.remote("/send answer has no `uid`"))?
                    .to_owned();
                if uid.is_empty() || !uid.chars().all(|c| c.is_ascii_alphanumeric() || c == '-' || c == '_') {
                    return Err(self.http.remote(format!("/send answered an unusable uid {uid:?}")));
                }
                let status_url = self.url(&format!("/status/{uid}"));
                let deadline = std::time::Instant::now() + Duration::from_secs_f64(self.config.http.timeout_s);
                loop {
                    let answer = self.http.send(&|c| Ok(c.get(&status_url)))?;
                    let v: serde_json::Value = serde_json::from_slice(&answer)
                        .map_err(|e| self.http.remote(format!("/status answered invalid JSON: {e}")))?;
                    match v.get("status").and_then(|s| s.as_str()) {
                        Some("completed") => {
                            let b64 = v
                                .get("model_base64")
                                .and_then(|m| m.as_str())
                                .ok_or_else(|| self.http.remote("completed status has no `model_base64`"))?;
                            let bytes = base64::engine::general_purpose::STANDARD
                                .decode(b64)
                                .map_err(|e| self.http.remote(format!("model_base64 is not base64: {e}")))?;
                            return self.check_glb(bytes);
                        }
                        Some("processing" | "texturing") => {}
                        Some("error") => {
                            return Err(self.http.remote(format!(
                                "generation failed: {}",
                                v.get("message").map(|m| m.to_string()).unwrap_or_default()
                            )))
                        }
                        other => return Err(self.http.remote(format!("unknown status {other:?}"))),
                    }
                    if std::time::Instant::now() > deadline {
                        return Err(self
                            .http
                            .remote(format!("job {uid} not completed within {} s", self.config.http.timeout_s)));
                    }
                    std::thread::sleep(Duration::from_millis(self.config.poll_ms));
                }
            }
        }
    }
}

/// OpenAI-compatible image edit client (object removal / inpainting).
pub struct OpenAiImageEdit {
    config: OpenAiConfig,
    http: HttpClient,
    api_key: Option<String>,
}

impl OpenAiImageEdit {
    /// # Errors
    /// [`ModelError::Config`] for a bad policy or a named key variable that is not set.
    pub fn new(config: OpenAiConfig) -> Result<Self, ModelError> {
        let http = HttpClient::new("openai-image-edit", config.http)?;
        let api_key = match &config.api_key_env {
            Some(var) => Some(
                std::env::var(var).map_err(|_| ModelError::Config(format!("env {var} (api_key_env) is not set")))?,
            ),
            None => None,
        };
        Ok(Self { config, http, api_key })
    }
}

impl Inpainter for OpenAiImageEdit {
    fn implementation(&self) -> String {
        format!("http:openai-image-edit:{}", self.config.model)
    }

    fn inpaint(&self, image: &RgbImage, mask: &GrayImage, prompt: &str) -> Result<RgbImage, ModelError> {
        let (w, h) = image.dimensions();
        let image_png = png_bytes(image::DynamicImage::ImageRgb8(image.clone()))?;
        // OpenAI convention: transparent (alpha 0) where the image should be edited.
        let mask_rgba = RgbaImage::from_fn(w, h, |x, y| {
            image::Rgba([0, 0, 0, if mask.get_pixel(x, y).0[0] > 127 { 0 } else { 255 }])
        });
        let mask_png = png_bytes(image::DynamicImage::ImageRgba8(mask_rgba))?;
        let prompt = if prompt.trim().is_empty() { self.config.prompt.clone() } else { prompt.to_owned() };
        let size = self.config.size.clone().unwrap_or_else(|| format!("{w}x{h}"));
        let url = format!("{}/v1/images/edits", self.config.base_url.trim_end_matches('/'));
        let build = |c: &reqwest::Client| -> Result<reqwest::RequestBuilder, ModelError> {
            let part = |bytes: &Vec<u8>, name: &str| {
                reqwest::multipart::Part::bytes(bytes.clone())
                    .file_name(name.to_owned())
                    .mime_str("image/png")
                    .map_err(|e| ModelError::Config(e.to_string()))
            };
            let form = reqwest::multipart::Form::new()
                .part("image", part(&image_png, "image.png")?)
                .part("mask", part(&mask_png, "mask.png")?)
                .text("prompt", prompt.clone())
                .text("model", self.config.model.clone())
                .text("n", "1")
                .text("size", size.clone())
                .text("response_format", "b64_json");
            let mut req = c.post(&url).multipart(form);
            if let Some(key) = &self.api_key {
                req = req.bearer_auth(key);
            }
            Ok(req)
        };
        let answer = self.http.send(&build)?;
        let v: serde_json::Value =
            serde_json::from_slice(&answer).map_err(|e| self.http.remote(format!("answered invalid JSON: {e}")))?;
        let b64 = v
            .get("data")
            .and_then(|d| d.get(0))
            .and_then(|d| d.get("b64_json"))
            .and_then(|b| b.as_str())
            .ok_or_else(|| self.http.remote("answer has no data[0].b64_json"))?;
        let bytes = base64::engine::general_purpose::STANDARD
            .decode(b64)
            .map_err(|e| self.http.remote(format!("b64_json is not base64: {e}")))?;
        let edited = image::load_from_memory(&bytes)
            .map_err(|e| self.http.remote(format!("b64_json is not an image: {e}")))?
            .to_rgb8();
        let edited = if edited.dimensions() == (w, h) {
            edited
        } else {
            image::imageops::resize(&edited, w, h, image::imageops::FilterType::Lanczos3)
        };
        Ok(super::embedded::composite(image, &edited, mask))
    }
}
