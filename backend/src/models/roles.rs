//! The model roles as traits, and their error: what every implementation
//! (ONNX, HTTP, embedded) implements and what the pipeline calls.

use image::{GrayImage, RgbImage, RgbaImage};
use zeroscene_core::geom::camera::PinholeCamera;

use crate::input::DepthMap;

/// Errors of model implementations.
#[derive(Debug, thiserror::Error)]
pub enum ModelError {
    /// The role has no usable implementation (not configured, weights missing, not built yet).
    #[error("{role}: {reason}")]
    Unavailable { role: &'static str, reason: String },
    /// A remote service failed or answered something outside its protocol.
    #[error("{service}: {reason}")]
    Remote { service: String, reason: String },
    #[error("onnx runtime: {0}")]
    Onnx(String),
    #[error("model output: {0}")]
    BadOutput(String),
    #[error("models config: {0}")]
    Config(String),
    #[error("cancelled")]
    Cancelled,
}

/// One object as an instance-segmentation model finds it.
#[derive(Debug, Clone, PartialEq)]
pub struct SegmentedInstance {
    /// At the image size, 255 inside.
    pub mask: GrayImage,
    /// The model's class name (empty when it has none).
    pub label: String,
    pub score: f32,
}

/// Foreground segmentation: a soft mask (0 = background, 255 = foreground) at the image size.
pub trait Segmenter: Send + Sync {
    fn implementation(&self) -> String;
    /// # Errors
    /// [`ModelError`] when inference fails.
    fn segment(&self, image: &RgbImage) -> Result<GrayImage, ModelError>;
    /// One mask per object, for models that give them (paper Sec. 3.1: Grounded-SAM; here
    /// YOLO-seg); `None` for salient-object models, whose one mask the instances stage splits.
    ///
    /// # Errors
    /// [`ModelError`] when inference fails.
    fn instances(&self, _image: &RgbImage) -> Result<Option<Vec<SegmentedInstance>>, ModelError> {
        Ok(None)
    }
}

/// Monocular depth (metres along the optical axis) for a photo seen by `camera`.
pub trait DepthEstimator: Send + Sync {
    fn implementation(&self) -> String;
    /// # Errors
    /// [`ModelError`] when inference fails.
    fn estimate(&self, image: &RgbImage, camera: &PinholeCamera) -> Result<DepthMap, ModelError>;
}

/// Fills the pixels where `mask` > 127 (object removal / amodal completion).
pub trait Inpainter: Send + Sync {
    fn implementation(&self) -> String;
    /// # Errors
    /// [`ModelError`] when inference or the remote service fails.
    fn inpaint(&self, image: &RgbImage, mask: &GrayImage, prompt: &str) -> Result<RgbImage, ModelError>;
}

/// Lifts one object crop (RGBA, transparent background) to a textured mesh, returned as GLB bytes.
pub trait ImageTo3d: Send + Sync {
    fn implementation(&self) -> String;
    /// # Errors
    /// [`ModelError`] when the service fails or the role is unavailable.
    fn generate(&self, crop: &RgbaImage, seed: u64) -> Result<Vec<u8>, ModelError>;
}

/// Generates an image from a prompt and a geometry condition (section 3.3), optionally only
/// inside `mask` (> 127) of `known`.
pub trait TextToImage: Send + Sync {
    fn implementation(&self) -> String;
    /// # Errors
    /// [`ModelError`] when generation fails or the role is unavailable.
    fn generate(
        &self,
        prompt: &str,
        condition: &RgbImage,
        known: Option<(&RgbImage, &GrayImage)>,
    ) -> Result<RgbImage, ModelError>;
}

/// Upscales an image by an integer factor.
pub trait SuperResolver: Send + Sync {
    fn implementation(&self) -> String;
    /// # Errors
    /// [`ModelError`] when inference fails.
    fn upscale(&self, image: &RgbImage, factor: u32) -> Result<RgbImage, ModelError>;
}

/// Removes baked-in shading from an albedo estimate.
pub trait Delighter: Send + Sync {
    fn implementation(&self) -> String;
    /// # Errors
    /// [`ModelError`] when inference fails.
    fn delight(&self, image: &RgbImage) -> Result<RgbImage, ModelError>;
}

/// glTF metallic-roughness texture (G = roughness, B = metallic) estimated from an albedo.
pub trait PbrEstimator: Send + Sync {
    fn implementation(&self) -> String;
    /// # Errors
    /// [`ModelError`] when inference fails.
    fn metallic_roughness(&self, albedo: &RgbImage) -> Result<RgbImage, ModelError>;
}
