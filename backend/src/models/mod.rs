//! Model roles (segment, depth, inpaint, image-to-3D, text-to-image, super-resolution, delight,
//! PBR) as traits, and the registry that the models config selects.
//!
//! Each role has an ONNX Runtime implementation ([`onnx`]), HTTP implementations where the real
//! models are services ([`http`]), and an embedded default that needs no weights ([`embedded`]).
//! `implementation()` names what runs (e.g. `onnx:isnet`, `http:hunyuan3d`, `embedded:lanczos3`);
//! the API and the progress events report it.

pub mod comfyui;
pub mod config;
pub mod embedded;
pub mod http;
pub mod onnx;
pub mod openai_images;
pub mod roles;
pub mod yolo_seg;

use std::path::Path;
use std::sync::Arc;

use serde::Serialize;

pub use config::{ModelsConfig, RoleConfig};
pub use roles::*;

/// The configured implementation of every role.
#[derive(Clone)]
pub struct Models {
    pub segment: Arc<dyn Segmenter>,
    pub depth: Arc<dyn DepthEstimator>,
    pub inpaint: Arc<dyn Inpainter>,
    pub image_to_3d: Arc<dyn ImageTo3d>,
    pub text_to_image: Arc<dyn TextToImage>,
    pub super_resolution: Arc<dyn SuperResolver>,
    pub delight: Arc<dyn Delighter>,
    pub pbr: Arc<dyn PbrEstimator>,
}

impl std::fmt::Debug for Models {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_map().entries(self.report().into_iter().map(|(k, v)| (k, v.implementation))).finish()
    }
}

/// What `/api/models` and `/api/health` say about one role.
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct RoleStatus {
    pub implementation: String,
    /// True when the implementation is a real model (ONNX or HTTP), not the embedded default.
    pub configured: bool,
}

impl Models {
    /// Embedded defaults for every role (no weights, no network).
    pub fn embedded() -> Self {
        Self {
            segment: Arc::new(embedded::BorderContrastSegmenter::default()),
            depth: Arc::new(embedded::GroundPlanePrior::default()),
            inpaint: Arc::new(embedded::CriminisiInpainter::default()),
            image_to_3d: Arc::new(embedded::Unavailable3d),
            text_to_image: Arc::new(embedded::UnavailableTextToImage),
            super_resolution: Arc::new(embedded::LanczosUpscaler),
            delight: Arc::new(embedded::RetinexDelighter::default()),
            pbr: Arc::new(embedded::HeuristicPbr::default()),
        }
    }

    /// Builds every role from the config; roles left out get the default: ISNet through ONNX
    /// Runtime for `segment` when `<data-dir>/models/isnet/model.onnx` and the runtime exist,
    /// the embedded implementation otherwise.
    ///
    /// # Errors
    /// [`ModelError::Config`] for a role kind that the role does not support, or an ONNX model
    /// that is configured but cannot be loaded.
    pub fn from_config(cfg: &ModelsConfig, data_dir: &Path) -> Result<Self, ModelError> {
        let mut models = Self::embedded();
        let ort = onnx::OrtRuntime::new(cfg.ort_dylib.clone(), data_dir, cfg.intra_threads)
            .with_execution_provider(cfg.execution_provider);
        let segment_cfg = match &cfg.segment {
            Some(c) => Some(c.clone()),
            None => {
                let isnet = data_dir.join(onnx::ISNET_RELATIVE_PATH);
                (isnet.is_file() && ort.dylib_path().is_some())
                    .then(|| RoleConfig::Onnx(config::OnnxConfig::isnet(isnet)))
            }
        };
        let bad = |role: &str, kind: &str| ModelError::Config(format!("role `{role}` has no `{kind}` implementation"));
        if let Some(c) = segment_cfg {
            models.segment = match c {
                RoleConfig::Embedded => models.segment,
                RoleConfig::Onnx(o) => {
                    Arc::new(onnx::OnnxSegmenter::new(onnx::OnnxImageModel::load(&ort, o, data_dir)?))
                }
                RoleConfig::OnnxYoloSeg(y) => Arc::new(yolo_seg::OnnxYoloSeg::load(&ort, y, data_dir)?),
                other => return Err(bad("segment", other.kind())),
            };
        }
        if let Some(c) = &cfg.depth {
            models.depth = match c.clone() {
                RoleConfig::Embedded => models.depth,
                RoleConfig::Onnx(o) => Arc::new(onnx::OnnxDepth::new(onnx::OnnxImageModel::load(&ort, o, data_dir)?)),
                other => return Err(bad("depth", other.kind())),
            };
        }
        if let Some(c) = &cfg.inpaint {
            models.inpaint = match c.clone() {
                RoleConfig::Embedded => models.inpaint,
                RoleConfig::Onnx(o) => {
                    Arc::new(onnx::OnnxInpainter::new(onnx::OnnxImageModel::load(&ort, o, data_dir)?))
                }
                RoleConfig::Openai(o) => Arc::new(http::OpenAiImageEdit::new(o)?),
                other => return Err(bad("inpaint", other.kind())),
            };
        }
        if let Some(c) = &cfg.image_to_3d {
            models.image_to_3d = match c.clone() {
                RoleConfig::Embedded => models.image_to_3d,
                RoleConfig::Hunyuan3d(h) => Arc::new(http::Hunyuan3d::new(h)?),
                other => return Err(bad("image_to_3d", other.kind())),
            };
        }
        if let Some(c) = &cfg.text_to_image {
            models.text_to_image = match c.clone() {
                RoleConfig::Embedded => models.text_to_image,
                RoleConfig::Onnx(o) => {
                    Arc::new(onnx::OnnxConditionToImage::new(onnx::OnnxImageModel::load(&ort, o, data_dir)?))
                }
                RoleConfig::Comfyui(c) => Arc::new(comfyui::ComfyUi::new(c)?),
                RoleConfig::Openai(o) => Arc::new(openai_images::OpenAiTextureEdit::new(o)?),
                other => return Err(bad("text_to_image", other.kind())),
            };
        }
        if let Some(c) = &cfg.super_resolution {
            models.super_resolution = match c.clone() {
                RoleConfig::Embedded => models.super_resolution,
                RoleConfig::Onnx(o) => {
                    Arc::new(onnx::OnnxImageToImage::new(onnx::OnnxImageModel::load(&ort, o, data_dir)?))
                }
                other => return Err(bad("super_resolution", other.kind())),
            };
        }
        if let Some(c) = &cfg.delight {
            models.delight = match c.clone() {
                RoleConfig::Embedded => models.delight,
                RoleConfig::Onnx(o) => {
                    Arc::new(onnx::OnnxImageToImage::new(onnx::OnnxImageModel::load(&ort, o, data_dir)?))
                }
                other => return Err(bad("delight", other.kind())),
            };
        }
        if let Some(c) = &cfg.pbr {
            models.pbr = match c.clone() {
                RoleConfig::Embedded => models.pbr,
                RoleConfig::Onnx(o) => {
                    Arc::new(onnx::OnnxImageToImage::new(onnx::OnnxImageModel::load(&ort, o, data_dir)?))
                }
                other => return Err(bad("pbr", other.kind())),
            };
        }
        Ok(models)
    }

    /// Role name -> implementation, in a fixed order.
    pub fn report(&self) -> Vec<(&'static str, RoleStatus)> {
        let r = |implementation: String| {
            let configured = !implementation.starts_with("embedded:");
            RoleStatus { implementation, configured }
        };
        vec![
            ("segment", r(self.segment.implementation())),
            ("depth", r(self.depth.implementation())),
            ("inpaint", r(self.inpaint.implementation())),
            ("image_to_3d", r(self.image_to_3d.implementation())),
            ("text_to_image", r(self.text_to_image.implementation())),
            ("super_resolution", r(self.super_resolution.implementation())),
            ("delight", r(self.delight.implementation())),
            ("pbr", r(self.pbr.implementation())),
        ]
    }

    /// [`Models::report`] as a JSON object.
    pub fn report_json(&self) -> serde_json::Value {
        serde_json::Value::Object(
            self.report().into_iter().map(|(k, v)| (k.to_owned(), serde_json::json!(v))).collect(),
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn roles_refuse_kinds_they_do_not_have_and_report_defaults() {
        let dir = std::env::temp_dir().join("zs-models-empty-data-dir");
        let m = Models::from_config(&ModelsConfig::default(), &dir).unwrap();
        let report = m.report();
        assert_eq!(report.len(), 8);
        assert!(report.iter().all(|(_, r)| !r.configured), "{report:?}");
        assert_eq!(report[0].1.implementation, "embedded:border-contrast");
        let bad = ModelsConfig::parse("[segment]\nkind = \"hunyuan3d\"\nbase_url = \"http://127.0.0.1:1\"").unwrap();
        assert!(matches!(Models::from_config(&bad, &dir), Err(ModelError::Config(m)) if m.contains("segment")));
        let missing =
            ModelsConfig::parse("[depth]\nkind = \"onnx\"\npath = \"nope.onnx\"\ninput_size = [8, 8]").unwrap();
        assert!(matches!(Models::from_config(&missing, &dir), Err(ModelError::Config(m)) if m.contains("not found")));
        let http = ModelsConfig::parse(
            "[image_to_3d]\nkind = \"hunyuan3d\"\nbase_url = \"http://127.0.0.1:1\"\nmode = \"async\"",
        )
        .unwrap();
        let m = Models::from_config(&http, &dir).unwrap();
        assert_eq!(
            m.report_json()["image_to_3d"],
            serde_json::json!({"implementation": "http:hunyuan3d:async", "configured": true})
        );
    }
}
