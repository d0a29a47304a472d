//! OpenAI-compatible image edit endpoint as the texturing generator (paper Sec. 3.3):
//! `POST {base}/v1/images/edits` (multipart: image, mask, prompt, ...; the protocol is
//! [`super::http::OpenAiImageEdit`]'s). The image sent is the known projection of the view with
//! the geometry condition (object-space normals as RGB) where nothing is known yet; the mask is
//! transparent where the view is to be painted (visible but unknown). The answer is composited
//! into the known image outside the mask.

use image::{GrayImage, RgbImage};
use zeroscene_core::geom::mesh::Rgba8Image;
use zeroscene_core::texturing::{GeneratorError, ViewGenerator, ViewRequest};

use super::comfyui::{request_images, to_rgba8};
use super::config::OpenAiConfig;
use super::http::OpenAiImageEdit;
use super::roles::{Inpainter, ModelError, TextToImage};

/// The OpenAI-compatible texturing generator.
pub struct OpenAiTextureEdit {
    inner: OpenAiImageEdit,
    model: String,
}

impl OpenAiTextureEdit {
    /// # Errors
    /// As [`OpenAiImageEdit::new`].
    pub fn new(config: OpenAiConfig) -> Result<Self, ModelError> {
        let model = config.model.clone();
        Ok(Self { inner: OpenAiImageEdit::new(config)?, model })
    }

    fn edit(
        &self,
        condition: &RgbImage,
        known: &RgbImage,
        mask: &GrayImage,
        prompt: &str,
    ) -> Result<RgbImage, ModelError> {
        // Unknown pixels show the geometry condition, so the model sees the shape it paints.
        let image = RgbImage::from_fn(known.width(), known.height(), |x, y| {
            if mask.get_pixel(x, y).0[0] > 127 {
                *condition.get_pixel(x, y)
            } else {
                *known.get_pixel(x, y)
            }
        });
        self.inner.inpaint(&image, mask, prompt)
    }
}

impl ViewGenerator for OpenAiTextureEdit {
    fn implementation(&self) -> String {
        format!("http:openai-image-edit:{}", self.model)
    }
    fn generate(&self, r: &ViewRequest<'_>) -> Result<Rgba8Image, GeneratorError> {
        let (condition, known, mask) = request_images(r);
        self.edit(&condition, &known, &mask, r.prompt)
            .map(|img| to_rgba8(&img))
            .map_err(|e| GeneratorError { implementation: ViewGenerator::implementation(self), reason: e.to_string() })
    }
}

impl TextToImage for OpenAiTextureEdit {
    fn implementation(&self) -> String {
        format!("http:openai-image-edit:{}", self.model)
    }
    fn generate(
        &self,
        prompt: &str,
        condition: &RgbImage,
        known: Option<(&RgbImage, &GrayImage)>,
    ) -> Result<RgbImage, ModelError> {
        let (w, h) = condition.dimensions();
        match known {
            Some((k, m)) => self.edit(condition, k, m, prompt),
            None => {
                self.edit(condition, &RgbImage::new(w, h), &GrayImage::from_pixel(w, h, image::Luma([255])), prompt)
            }
        }
    }
}
