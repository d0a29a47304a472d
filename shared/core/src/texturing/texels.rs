//! Texel-space steps after back-projection: gutter growth around the seen texels, the views'
//! disagreement, and the PBR maps estimated from the albedo (re-exported by [`crate::texturing`]).

use crate::geom::mesh::Rgba8Image;
use crate::texturing::backproject::{
    backproject, BackprojectError, BackprojectResult, TexelAtlas, TextureBackprojectConfig, ViewImage,
};
use crate::texturing::materials::ProceduralMaterial;
use glam::Vec3;

/// Texels of gutter grown around the seen texels before push-pull (bilinear sampling at chart
/// borders then reads the border colour, not a coarse pyramid average).
pub const GUTTER_TEXELS: u32 = 8;

/// Grows the seen region by `iterations` rings: an unseen texel with seen 8-neighbours takes
/// their mean colour (and a tiny confidence, so push-pull keeps it).
#[allow(clippy::needless_range_loop)] // RGBA channels
pub fn dilate_seen(result: &mut crate::texturing::backproject::BackprojectResult, iterations: u32) {
    let (w, h) = (result.width as i64, result.height as i64);
    for _ in 0..iterations {
        let mut updates = Vec::new();
        for y in 0..h {
            for x in 0..w {
                let i = (y * w + x) as usize;
                if result.confidence[i] > 0.0 {
                    continue;
                }
                let (mut sum, mut n) = ([0.0f32; 4], 0u32);
                for dy in -1..=1i64 {
                    for dx in -1..=1i64 {
                        let (nx, ny) = (x + dx, y + dy);
                        if nx < 0 || ny < 0 || nx >= w || ny >= h {
                            continue;
                        }
                        let j = (ny * w + nx) as usize;
                        if result.confidence[j] > 0.0 {
                            for k in 0..4 {
                                sum[k] += result.color[j][k];
                            }
                            n += 1;
                        }
                    }
                }
                if n > 0 {
                    updates.push((i, sum.map(|v| v / n as f32)));
                }
            }
        }
        if updates.is_empty() {
            break;
        }
        for (i, c) in updates {
            result.color[i] = c;
            result.confidence[i] = 1e-6;
        }
    }
}

/// Mean over texels seen by at least two views of the confidence-weighted standard deviation of
/// the views' colours (RGB 0..1, averaged over channels).
///
/// # Errors
/// As [`backproject`].
pub fn view_disagreement(
    atlas: &TexelAtlas,
    views: &[ViewImage<'_>],
    config: &TextureBackprojectConfig,
) -> Result<f32, BackprojectError> {
    let per_view: Vec<_> = views.iter().map(|v| backproject(atlas, &[*v], config)).collect::<Result<_, _>>()?;
    Ok(disagreement_of(&per_view, atlas.position.len()))
}

/// [`view_disagreement`] from the per-view back-projections.
pub(super) fn disagreement_of(per_view: &[BackprojectResult], n: usize) -> f32 {
    let (mut total, mut count) = (0.0f64, 0usize);
    for i in 0..n {
        let seen: Vec<(f32, [f32; 4])> =
            per_view.iter().filter(|r| r.confidence[i] > 0.0).map(|r| (r.confidence[i], r.color[i])).collect();
        if seen.len() < 2 {
            continue;
        }
        let w: f32 = seen.iter().map(|s| s.0).sum();
        let mut sd = 0.0f32;
        for k in 0..3 {
            let mean = seen.iter().map(|s| s.0 * s.1[k]).sum::<f32>() / w;
            let var = seen.iter().map(|s| s.0 * (s.1[k] - mean).powi(2)).sum::<f32>() / w;
            sd += var.sqrt() / 3.0;
        }
        total += f64::from(sd);
        count += 1;
    }
    if count == 0 {
        0.0
    } else {
        (total / count as f64) as f32
    }
}

/// The documented PBR heuristic (embedded default of the PBR role for texturing):
/// - metallic and roughness are the material words' values ([`ProceduralMaterial::from_prompt`]),
///   roughness modulated by +-10 % with the albedo's local luminance (darker = rougher);
/// - the normal map treats the albedo's luminance as a height field (bump map): tangent-space
///   normal = normalize(-s dh/du, s dh/dv_up, 1) with central differences between covered texels
///   (one-sided at chart borders, flat where a texel has no covered neighbour), +x = +u and
///   +y = up in the image (glTF).
pub fn estimate_pbr_maps(
    albedo: &Rgba8Image,
    atlas: &TexelAtlas,
    material: &ProceduralMaterial,
    strength: f32,
) -> (Rgba8Image, Rgba8Image) {
    let (w, h) = (albedo.width as usize, albedo.height as usize);
    let lum: Vec<f32> = albedo
        .pixels
        .iter()
        .map(|p| (0.2126 * f32::from(p[0]) + 0.7152 * f32::from(p[1]) + 0.0722 * f32::from(p[2])) / 255.0)
        .collect();
    let covered = |x: usize, y: usize| atlas.covered.get(y * w + x).copied().unwrap_or(true);
    let mean_lum = {
        let (s, c) = lum
            .iter()
            .enumerate()
            .filter(|(i, _)| atlas.covered.get(*i).copied().unwrap_or(true))
            .fold((0.0f32, 0usize), |(s, c), (_, l)| (s + l, c + 1));
        if c > 0 {
            s / c as f32
        } else {
            0.5
        }
    };
    let mut mr = Rgba8Image::new(albedo.width, albedo.height, [0, 0, 0, 255]);
    let mut normal = Rgba8Image::new(albedo.width, albedo.height, [128, 128, 255, 255]);
    for y in 0..h {
        for x in 0..w {
            let i = y * w + x;
            let rough = (material.roughness * (1.0 + 0.2 * (mean_lum - lum[i]))).clamp(0.02, 1.0);
            mr.pixels[i] = [0, to_u8(rough), to_u8(material.metallic), 255];
            if !covered(x, y) {
                continue;
            }
            let d = |a: Option<usize>, b: Option<usize>| -> f32 {
                match (a, b) {
                    (Some(a), Some(b)) => 0.5 * (lum[b] - lum[a]),
                    (None, Some(b)) => lum[b] - lum[i],
                    (Some(a), None) => lum[i] - lum[a],
                    (None, None) => 0.0,
                }
            };
            let left = (x > 0 && covered(x - 1, y)).then(|| i - 1);
            let right = (x + 1 < w && covered(x + 1, y)).then_some(i + 1);
            let up = (y > 0 && covered(x, y - 1)).then(|| i - w);
            let down = (y + 1 < h && covered(x, y + 1)).then_some(i + w);
            let dhdx = d(left, right);
            let dhdy_down = d(up, down);
            let n = Vec3::new(-strength * dhdx, strength * dhdy_down, 1.0).normalize();
            normal.pixels[i] = [to_u8(0.5 * n.x + 0.5), to_u8(0.5 * n.y + 0.5), to_u8(0.5 * n.z + 0.5), 255];
        }
    }
    (mr, normal)
}

pub(super) fn to_u8(v: f32) -> u8 {
    (v.clamp(0.0, 1.0) * 255.0).round() as u8
}
