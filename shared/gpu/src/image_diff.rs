//! Image comparison with an explicit tolerance (golden-image tests).

use zeroscene_core::geom::mesh::Rgba8Image;

/// Tolerance of an image comparison.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ImageDiffConfig {
    /// A pixel "differs" when any RGBA channel differs by more than this.
    pub max_channel_diff: u8,
    /// The comparison passes when at most this fraction of pixels differs.
    pub max_differing_fraction: f64,
}

impl Default for ImageDiffConfig {
    /// Golden-image tolerance: channel difference above 8/255 counts, at most 0.5 % of pixels.
    fn default() -> Self {
        Self { max_channel_diff: 8, max_differing_fraction: 0.005 }
    }
}

/// Outcome of [`compare_images`].
#[derive(Debug, Clone, PartialEq)]
pub struct ImageDiffResult {
    pub differing_pixels: usize,
    pub differing_fraction: f64,
    /// Largest channel difference seen anywhere.
    pub max_channel_diff: u8,
    pub passed: bool,
}

/// Errors of [`compare_images`].
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ImageDiffError {
    #[error("image sizes differ: {0}x{1} vs {2}x{3}")]
    SizeMismatch(u32, u32, u32, u32),
    #[error("image is empty")]
    Empty,
}

/// Compares two images pixel by pixel.
///
/// # Errors
/// [`ImageDiffError::SizeMismatch`] when the sizes differ, [`ImageDiffError::Empty`] for 0x0.
///
/// ```
/// use zeroscene_core::geom::mesh::Rgba8Image;
/// use zeroscene_gpu::image_diff::{compare_images, ImageDiffConfig};
/// let a = Rgba8Image::new(4, 4, [10, 20, 30, 255]);
/// let mut b = a.clone();
/// b.set(0, 0, [200, 20, 30, 255]);
/// let r = compare_images(&a, &b, &ImageDiffConfig { max_channel_diff: 8, max_differing_fraction: 0.1 }).unwrap();
/// assert_eq!(r.differing_pixels, 1);
/// assert!(r.passed); // 1/16 = 6.25 % <= 10 %
/// ```
pub fn compare_images(
    a: &Rgba8Image,
    b: &Rgba8Image,
    config: &ImageDiffConfig,
) -> Result<ImageDiffResult, ImageDiffError> {
    if (a.width, a.height) != (b.width, b.height) {
        return Err(ImageDiffError::SizeMismatch(a.width, a.height, b.width, b.height));
    }
    if a.pixels.is_empty() {
        return Err(ImageDiffError::Empty);
    }
    let mut differing_pixels = 0;
    let mut max_channel_diff = 0u8;
    for (pa, pb) in a.pixels.iter().zip(&b.pixels) {
        let d = pa.iter().zip(pb).map(|(x, y)| x.abs_diff(*y)).max().unwrap_or(0);
        max_channel_diff = max_channel_diff.max(d);
        if d > config.max_channel_diff {
            differing_pixels += 1;
        }
    }
    let differing_fraction = differing_pixels as f64 / a.pixels.len() as f64;
    Ok(ImageDiffResult {
        differing_pixels,
        differing_fraction,
        max_channel_diff,
        passed: differing_fraction <= config.max_differing_fraction,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn identical_images_pass_and_shifted_content_fails() {
        let mut a = Rgba8Image::new(20, 20, [0, 0, 0, 255]);
        for y in 5..15 {
            for x in 5..15 {
                a.set(x, y, [255, 128, 0, 255]);
            }
        }
        let same = compare_images(&a, &a, &ImageDiffConfig::default()).unwrap();
        assert!(same.passed && same.differing_pixels == 0 && same.max_channel_diff == 0);
        let mut shifted = Rgba8Image::new(20, 20, [0, 0, 0, 255]);
        for y in 5..15 {
            for x in 7..17 {
                shifted.set(x, y, [255, 128, 0, 255]);
            }
        }
        let r = compare_images(&a, &shifted, &ImageDiffConfig::default()).unwrap();
        assert_eq!(r.differing_pixels, 40);
        assert!(!r.passed);
        assert!(compare_images(&a, &Rgba8Image::new(3, 3, [0; 4]), &ImageDiffConfig::default()).is_err());
    }
}
