//! Photo fidelity: how much the scene, seen from the photo's own camera and from nearby views,
//! looks like the photo.
//!
//! - renders by [`crate::geom::unlit::render_unlit`] (unlit base colour, id and depth buffers).
//! - [`evaluate`]: PSNR and SSIM of the input-view render against the photo over the whole
//!   image, coverage, per-instance silhouette IoU and centroid offset, and for orbited views the
//!   share of empty pixels inside the region the input view covers, plus a contact sheet.
//!
//! Empty pixels count as errors: before PSNR and SSIM they are given the worst colour for that
//! photo pixel (per channel 0 where the photo is >= 128, else 255), so a hole can never look
//! like a match whatever the photo's colour there.
//!
//! Orbits turn the camera about the vertical axis (the input camera's image-up axis, `-y` in
//! OpenCV) through the foreground's centre (the centroid of the foreground pixels seen in the
//! input view), or raise it about the horizontal axis (`+pitch` = the camera moves up and looks
//! down), always looking at that centre with the same intrinsics. The "input-view region" of an
//! orbited view is the input view's depth buffer meshed as one connected sheet (a grid over the
//! covered pixels, joined across depth jumps) and drawn in the orbited view: the pixels that the
//! photo's content reaches there. Empty pixels inside it are holes the user sees: missing backs,
//! missing background behind objects.

use crate::geom::camera::PinholeCamera;
use crate::geom::image2d::Mask;
use crate::geom::mesh::{Mesh, Rgba8Image};
use crate::geom::pose::Similarity;
use crate::geom::unlit::{raster_coverage, render_unlit, rgb_opaque, DrawItem, UnlitRender, EMPTY_COLOR};
use crate::scene::{AssetKind, Scene};
use glam::{Quat, Vec2, Vec3};
use serde::{Deserialize, Serialize};

/// Colour of empty pixels of an orbited view outside the input-view region (the frame's edges
/// that the photo never saw).
pub const OUTSIDE_COLOR: [u8; 4] = [64, 64, 72, 255];

/// Every asset of `scene` as a draw item, ids 1.. in asset order.
pub fn scene_items(scene: &Scene) -> Vec<DrawItem<'_>> {
    scene
        .assets
        .iter()
        .enumerate()
        .map(|(i, a)| DrawItem { mesh: &a.mesh, camera_from_object: a.camera_from_object, id: i as u32 + 1 })
        .collect()
}

/// The photo with its empty pixels replaced by the worst colour per channel (see module docs).
fn with_worst_fill(render: &UnlitRender, photo: &Rgba8Image) -> Rgba8Image {
    let pixels = render
        .color
        .pixels
        .iter()
        .zip(&render.ids)
        .zip(&photo.pixels)
        .map(
            |((&c, &id), p)| if id != 0 { c } else { rgb_opaque([0, 1, 2].map(|k| if p[k] >= 128 { 0 } else { 255 })) },
        )
        .collect();
    Rgba8Image { width: photo.width, height: photo.height, pixels }
}

/// PSNR (dB) over the RGB channels of two same-sized images (peak 255).
pub fn psnr(a: &Rgba8Image, b: &Rgba8Image) -> f32 {
    let mut se = 0.0f64;
    for (p, q) in a.pixels.iter().zip(&b.pixels) {
        for k in 0..3 {
            let d = f64::from(p[k]) - f64::from(q[k]);
            se += d * d;
        }
    }
    let mse = se / (3.0 * a.pixels.len().max(1) as f64);
    if mse <= 0.0 {
        99.0
    } else {
        (10.0 * (255.0f64 * 255.0 / mse).log10()) as f32
    }
}

fn gaussian_blur(data: &[f32], w: usize, h: usize, sigma: f32) -> Vec<f32> {
    let r = (3.0 * sigma).ceil() as i64;
    let k: Vec<f32> = (-r..=r).map(|i| (-(i * i) as f32 / (2.0 * sigma * sigma)).exp()).collect();
    let ks: f32 = k.iter().sum();
    let k: Vec<f32> = k.iter().map(|v| v / ks).collect();
    let pass = |src: &[f32], horizontal: bool| -> Vec<f32> {
        let mut out = vec![0.0; src.len()];
        for y in 0..h {
            for x in 0..w {
                let (mut s, mut ws) = (0.0, 0.0);
                for (j, kv) in k.iter().enumerate() {
                    let o = j as i64 - r;
                    let (xx, yy) = if horizontal { (x as i64 + o, y as i64) } else { (x as i64, y as i64 + o) };
                    if xx >= 0 && yy >= 0 && (xx as usize) < w && (yy as usize) < h {
                        s += kv * src[yy as usize * w + xx as usize];
                        ws += kv;
                    }
                }
                out[y * w + x] = s / ws;
            }
        }
        out
    };
    pass(&pass(data, true), false)
}

/// SSIM (Wang et al. 2004: Gaussian window sigma 1.5, K1 0.01, K2 0.03) of the luma of two
/// same-sized images, averaged over the image.
pub fn ssim(a: &Rgba8Image, b: &Rgba8Image) -> f32 {
    let (w, h) = (a.width as usize, a.height as usize);
    let luma = |img: &Rgba8Image| -> Vec<f32> {
        img.pixels.iter().map(|p| 0.299 * f32::from(p[0]) + 0.587 * f32::from(p[1]) + 0.114 * f32::from(p[2])).collect()
    };
    let (x, y) = (luma(a), luma(b));
    let xx: Vec<f32> = x.iter().map(|v| v * v).collect();
    let yy: Vec<f32> = y.iter().map(|v| v * v).collect();
    let xy: Vec<f32> = x.iter().zip(&y).map(|(p, q)| p * q).collect();
    let [mx, my, sxx, syy, sxy] = [&x, &y, &xx, &yy, &xy].map(|d| gaussian_blur(d, w, h, 1.5));
    let (c1, c2) = ((0.01f32 * 255.0).powi(2), (0.03f32 * 255.0).powi(2));
    let mut total = 0.0f64;
    for i in 0..w * h {
        let (vx, vy, cxy) = (sxx[i] - mx[i] * mx[i], syy[i] - my[i] * my[i], sxy[i] - mx[i] * my[i]);
        let s =
            ((2.0 * mx[i] * my[i] + c1) * (2.0 * cxy + c2)) / ((mx[i] * mx[i] + my[i] * my[i] + c1) * (vx + vy + c2));
        total += f64::from(s);
    }
    (total / (w * h).max(1) as f64) as f32
}

/// One orbited view to measure.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct OrbitSpec {
    pub yaw_deg: f32,
    pub pitch_deg: f32,
}

/// What [`evaluate`] measures (defaults: the photo-fidelity issue's views).
#[derive(Debug, Clone, PartialEq)]
pub struct FidelityConfig {
    pub orbits: Vec<OrbitSpec>,
    /// Grid step (pixels) of the input view's depth sheet that defines the input-view region.
    pub sheet_step_px: u32,
    /// Width of one contact-sheet tile (pixels).
    pub tile_width: u32,
}

impl Default for FidelityConfig {
    fn default() -> Self {
        let o = |yaw_deg, pitch_deg| OrbitSpec { yaw_deg, pitch_deg };
        Self {
            orbits: vec![o(-30.0, 0.0), o(-15.0, 0.0), o(15.0, 0.0), o(30.0, 0.0), o(0.0, 15.0)],
            sheet_step_px: 2,
            tile_width: 480,
        }
    }
}

/// Fidelity of one foreground instance in the input view.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct InstanceFidelity {
    /// Instance id (the asset's `label`).
    pub instance: u32,
    pub asset: Option<String>,
    pub mask_px: usize,
    pub rendered_px: usize,
    /// IoU of the asset's visible silhouette (id buffer) with the instance mask.
    pub iou: f32,
    /// Distance between the silhouette's and the mask's centroids (pixels; the image diagonal
    /// when nothing is drawn).
    pub centroid_offset_px: f32,
    /// The same over the image diagonal.
    pub centroid_offset_diag: f32,
}

/// Holes of one orbited view.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct OrbitFidelity {
    pub yaw_deg: f32,
    pub pitch_deg: f32,
    /// Pixels of the input-view region in this view.
    pub region_px: usize,
    /// Empty pixels inside the input-view region, over its size.
    pub empty_in_region: f32,
    /// Empty pixels over the whole frame.
    pub empty_frame: f32,
}

/// The numbers of [`evaluate`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FidelityReport {
    pub width: u32,
    pub height: u32,
    pub psnr_db: f32,
    pub ssim: f32,
    pub coverage: f32,
    pub instances: Vec<InstanceFidelity>,
    /// Mean IoU over the instances (1 when there are none).
    pub mean_instance_iou: f32,
    pub min_instance_iou: f32,
    pub max_centroid_offset_diag: f32,
    /// The orbits' centre (input-camera frame, metres).
    pub orbit_centre: [f32; 3],
    pub orbits: Vec<OrbitFidelity>,
}

/// The pictures of [`evaluate`].
#[derive(Debug, Clone, PartialEq)]
pub struct FidelityImages {
    pub input_view: Rgba8Image,
    pub orbits: Vec<Rgba8Image>,
    /// Photo, input view, |difference|, asset ids, then the orbits, 4 tiles of `tile_width` a row.
    pub contact_sheet: Rgba8Image,
    /// One row: photo, input view and the two orbits at the largest yaws (-30 and +30 degrees by
    /// default), tiles of 2/3 `tile_width`: what the scene looks like, for a page or a README.
    pub summary: Rgba8Image,
}

/// Centre of the foreground seen in `render` (input view), else the point at the median
/// depth on the principal ray, else 1 m ahead.
fn foreground_centre(camera: &PinholeCamera, render: &UnlitRender, foreground_ids: &[u32]) -> Vec3 {
    let (w, h) = (camera.width, camera.height);
    let (mut sum, mut n) = (Vec3::ZERO, 0u32);
    let mut depths = Vec::new();
    for y in (0..h).step_by(2) {
        for x in (0..w).step_by(2) {
            let i = (y * w + x) as usize;
            let z = render.depth[i];
            if z > 0.0 {
                depths.push(z);
                if foreground_ids.contains(&render.ids[i]) {
                    sum += camera.unproject(Vec2::new(x as f32, y as f32), z);
                    n += 1;
                }
            }
        }
    }
    if n > 0 {
        return sum / n as f32;
    }
    depths.sort_by(f32::total_cmp);
    let z = depths.get(depths.len() / 2).copied().unwrap_or(1.0);
    camera.unproject(Vec2::new(camera.cx, camera.cy), z)
}

/// `view_from_camera` of a camera orbited about `centre`: yaw about the input camera's vertical
/// (image-up) axis, pitch about its horizontal axis (positive raises the camera), looking at
/// `centre` with the input camera's up direction.
pub fn orbit_view(centre: Vec3, spec: OrbitSpec) -> Similarity {
    // Positive yaw moves the camera to its right (towards +x), seen from above.
    let q = Quat::from_rotation_y(-spec.yaw_deg.to_radians()) * Quat::from_rotation_x(-spec.pitch_deg.to_radians());
    let eye = centre + q * (-centre);
    let forward = (centre - eye).normalize_or(Vec3::Z);
    let up = Vec3::NEG_Y;
    let right = (-up).cross(forward).normalize_or(Vec3::X);
    // OpenCV view axes: x right, y down, z forward.
    let down = forward.cross(right);
    let camera_from_view_rot = glam::Mat3::from_cols(right, down, forward);
    let rotation = Quat::from_mat3(&camera_from_view_rot).inverse().normalize();
    Similarity::new(rotation, -(rotation * eye), 1.0)
}

/// The input view's depth as one connected sheet of triangles, in the input camera's frame.
fn depth_sheet(camera: &PinholeCamera, depth: &[f32], step: u32) -> Vec<[Vec3; 3]> {
    let (w, h) = (camera.width, camera.height);
    let step = step.max(1);
    let at = |x: u32, y: u32| -> Option<Vec3> {
        let (x, y) = (x.min(w - 1), y.min(h - 1));
        let z = depth[(y * w + x) as usize];
        (z > 0.0).then(|| camera.unproject(Vec2::new(x as f32, y as f32), z))
    };
    let mut tris = Vec::new();
    let mut y = 0;
    while y < h - 1 {
        let mut x = 0;
        while x < w - 1 {
            let (x1, y1) = ((x + step).min(w - 1), (y + step).min(h - 1));
            if let (Some(a), Some(b), Some(c), Some(d)) = (at(x, y), at(x1, y), at(x1, y1), at(x, y1)) {
                tris.push([a, b, c]);
                tris.push([a, c, d]);
            }
            x += step;
        }
        y += step;
    }
    tris
}

/// Nearest-neighbour resize to `tw` x `th`.
fn resize_nearest(img: &Rgba8Image, tw: u32, th: u32) -> Rgba8Image {
    let mut out = Rgba8Image::new(tw, th, [0, 0, 0, 255]);
    for y in 0..th {
        for x in 0..tw {
            let sx = ((x as f32 + 0.5) * img.width as f32 / tw as f32) as u32;
            let sy = ((y as f32 + 0.5) * img.height as f32 / th as f32) as u32;
            out.set(x, y, img.get(sx.min(img.width - 1), sy.min(img.height - 1)));
        }
    }
    out
}

/// Tiles images (all the same size) into rows of `per_row`, with a 4 px dark gutter.
pub fn contact_sheet(tiles: &[Rgba8Image], per_row: usize, tile_width: u32) -> Rgba8Image {
    let Some(first) = tiles.first() else { return Rgba8Image::new(1, 1, [0, 0, 0, 255]) };
    let tw = tile_width.min(first.width).max(1);
    let th = ((first.height as f32 * tw as f32 / first.width as f32).round() as u32).max(1);
    let per_row = per_row.max(1);
    let rows = tiles.len().div_ceil(per_row);
    let gutter = 4;
    let (sw, sh) = (per_row as u32 * (tw + gutter) + gutter, rows as u32 * (th + gutter) + gutter);
    let mut sheet = Rgba8Image::new(sw, sh, [24, 24, 28, 255]);
    for (k, tile) in tiles.iter().enumerate() {
        let small = resize_nearest(tile, tw, th);
        let (ox, oy) = (gutter + (k % per_row) as u32 * (tw + gutter), gutter + (k / per_row) as u32 * (th + gutter));
        for y in 0..th {
            for x in 0..tw {
                sheet.set(ox + x, oy + y, small.get(x, y));
            }
        }
    }
    sheet
}

/// Measures the fidelity of `scene` to `photo` (see the module docs). `instances` are the
/// foreground instances' visible masks by instance id (the asset's `label`); the scene's
/// camera must have the photo's size.
///
/// # Errors
/// A message when the scene has no camera or sizes differ.
pub fn evaluate(
    photo: &Rgba8Image,
    scene: &Scene,
    instances: &[(u32, &Mask)],
    config: &FidelityConfig,
) -> Result<(FidelityReport, FidelityImages), String> {
    let camera = scene.camera.ok_or("the scene has no input camera")?;
    if (camera.width, camera.height) != (photo.width, photo.height) {
        return Err(format!(
            "the scene's camera is {}x{}, the photo {}x{}",
            camera.width, camera.height, photo.width, photo.height
        ));
    }
    let items = scene_items(scene);
    let identity = Similarity::default();
    let input = render_unlit(&camera, &identity, &items, EMPTY_COLOR);
    let filled = with_worst_fill(&input, photo);
    let psnr_db = psnr(&filled, photo);
    let ssim_v = ssim(&filled, photo);
    let coverage = input.coverage();
    let diag = ((camera.width as f32).powi(2) + (camera.height as f32).powi(2)).sqrt();

    let centroid = |m: &Mask| -> Option<Vec2> {
        let (mut s, mut n) = (Vec2::ZERO, 0usize);
        for y in 0..m.height {
            for x in 0..m.width {
                if m.get(x, y) {
                    s += Vec2::new(x as f32, y as f32);
                    n += 1;
                }
            }
        }
        (n > 0).then(|| s / n as f32)
    };
    let mut inst = Vec::new();
    for (label, mask) in instances {
        let asset_index = scene.assets.iter().position(|a| a.kind == AssetKind::Foreground && a.label == Some(*label));
        let rendered = match asset_index {
            Some(i) => input.mask_of(i as u32 + 1),
            None => Mask::new(camera.width, camera.height),
        };
        let offset = match (centroid(&rendered), centroid(mask)) {
            (Some(a), Some(b)) => (a - b).length(),
            _ => diag,
        };
        inst.push(InstanceFidelity {
            instance: *label,
            asset: asset_index.map(|i| scene.assets[i].id.clone()),
            mask_px: mask.area(),
            rendered_px: rendered.area(),
            iou: rendered.iou(mask),
            centroid_offset_px: offset,
            centroid_offset_diag: offset / diag,
        });
    }
    let mean_instance_iou =
        if inst.is_empty() { 1.0 } else { inst.iter().map(|i| i.iou).sum::<f32>() / inst.len() as f32 };
    let min_instance_iou = inst.iter().map(|i| i.iou).fold(1.0f32, f32::min);
    let max_centroid_offset_diag = inst.iter().map(|i| i.centroid_offset_diag).fold(0.0f32, f32::max);

    let fg_ids: Vec<u32> = scene
        .assets
        .iter()
        .enumerate()
        .filter(|(_, a)| a.kind == AssetKind::Foreground)
        .map(|(i, _)| i as u32 + 1)
        .collect();
    let centre = foreground_centre(&camera, &input, &fg_ids);
    let sheet = depth_sheet(&camera, &input.depth, config.sheet_step_px);
    let mut orbits = Vec::new();
    let mut orbit_images = Vec::new();
    for spec in &config.orbits {
        let view = orbit_view(centre, *spec);
        let r = render_unlit(&camera, &view, &items, EMPTY_COLOR);
        let moved: Vec<[Vec3; 3]> = sheet.iter().map(|t| t.map(|p| view.transform_point(p))).collect();
        let region = raster_coverage(&camera, &moved);
        let region_px = region.area();
        let empty_in = region.data.iter().zip(&r.ids).filter(|(m, id)| **m && **id == 0).count();
        let empty_all = r.ids.iter().filter(|&&id| id == 0).count();
        // In the picture: holes inside the input-view region magenta, outside it dark grey.
        let mut picture = r.color.clone();
        for (i, (&inside, &id)) in region.data.iter().zip(&r.ids).enumerate() {
            if id == 0 && !inside {
                picture.pixels[i] = OUTSIDE_COLOR;
            }
        }
        orbits.push(OrbitFidelity {
            yaw_deg: spec.yaw_deg,
            pitch_deg: spec.pitch_deg,
            region_px,
            empty_in_region: empty_in as f32 / region_px.max(1) as f32,
            empty_frame: empty_all as f32 / r.ids.len().max(1) as f32,
        });
        orbit_images.push(picture);
    }

    let diff = Rgba8Image {
        width: photo.width,
        height: photo.height,
        pixels: filled
            .pixels
            .iter()
            .zip(&photo.pixels)
            .map(|(a, b)| {
                let d = (0..3).map(|k| (i32::from(a[k]) - i32::from(b[k])).unsigned_abs()).max().unwrap_or(0).min(255)
                    as u8;
                [d, d, d, 255]
            })
            .collect(),
    };
    // Asset ids in false colour (foreground warm, background cool), empty magenta.
    let id_colour = |id: u32| -> [u8; 4] {
        if id == 0 {
            return EMPTY_COLOR;
        }
        let h = id.wrapping_mul(2_654_435_761);
        let v = [(h >> 24) as u8, (h >> 16) as u8, (h >> 8) as u8];
        if fg_ids.contains(&id) {
            [200 + v[0] % 56, 60 + v[1] % 140, v[2] % 80, 255]
        } else {
            [v[0] % 80, 60 + v[1] % 120, 160 + v[2] % 96, 255]
        }
    };
    let ids_view = Rgba8Image {
        width: photo.width,
        height: photo.height,
        pixels: input.ids.iter().map(|&i| id_colour(i)).collect(),
    };
    // Row 1: photo, input view, |difference|, asset ids, then the orbits.
    let mut tiles = vec![photo.clone(), input.color.clone(), diff, ids_view];
    tiles.extend(orbit_images.iter().cloned());
    let contact = contact_sheet(&tiles, 4, config.tile_width);
    let extreme = |sign: f32| {
        config
            .orbits
            .iter()
            .enumerate()
            .filter(|(_, o)| o.pitch_deg == 0.0 && o.yaw_deg * sign > 0.0)
            .max_by(|a, b| (a.1.yaw_deg * sign).total_cmp(&(b.1.yaw_deg * sign)))
            .map(|(i, _)| i)
    };
    let mut row = vec![photo.clone(), input.color.clone()];
    row.extend([extreme(-1.0), extreme(1.0)].into_iter().flatten().map(|i| orbit_images[i].clone()));
    let summary = contact_sheet(&row, row.len(), config.tile_width * 2 / 3);
    let report = FidelityReport {
        width: camera.width,
        height: camera.height,
        psnr_db,
        ssim: ssim_v,
        coverage,
        instances: inst,
        mean_instance_iou,
        min_instance_iou,
        max_centroid_offset_diag,
        orbit_centre: centre.to_array(),
        orbits,
    };
    Ok((report, FidelityImages { input_view: input.color, orbits: orbit_images, contact_sheet: contact, summary }))
}

/// IoU of `mesh` at `camera_from_object`, seen alone from `camera`, with `mask`.
pub fn silhouette_iou(mesh: &Mesh, camera_from_object: Similarity, camera: &PinholeCamera, mask: &Mask) -> f32 {
    let r = render_unlit(camera, &Similarity::default(), &[DrawItem { mesh, camera_from_object, id: 1 }], EMPTY_COLOR);
    r.mask_of(1).iou(mask)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geom::mesh::PbrMaterial;
    use crate::scene::Asset;

    /// A camera-facing textured quad covering the whole image at depth `z`.
    fn backdrop(camera: &PinholeCamera, z: f32, texture: Rgba8Image) -> Mesh {
        let (w, h) = (camera.width as f32, camera.height as f32);
        let corners =
            [Vec2::new(-0.5, -0.5), Vec2::new(w - 0.5, -0.5), Vec2::new(w - 0.5, h - 0.5), Vec2::new(-0.5, h - 0.5)];
        let positions = corners.iter().map(|&p| camera.unproject(p, z)).collect();
        let uvs = corners.iter().map(|p| Vec2::new((p.x + 0.5) / w, (p.y + 0.5) / h)).collect();
        // Facing the camera (normal towards -z): a, c, b order in pixel axes.
        Mesh {
            positions,
            normals: vec![],
            uvs,
            colors: vec![],
            indices: vec![0, 2, 1, 0, 3, 2],
            material: PbrMaterial {
                base_color_factor: [1.0; 4],
                base_color_texture: Some(texture),
                ..PbrMaterial::default()
            },
        }
    }

    fn photo(w: u32, h: u32) -> Rgba8Image {
        let mut img = Rgba8Image::new(w, h, [0, 0, 0, 255]);
        for y in 0..h {
            for x in 0..w {
                img.set(x, y, [(x * 255 / w) as u8, (y * 255 / h) as u8, ((x + y) % 7 * 30) as u8, 255]);
            }
        }
        img
    }

    #[test]
    fn a_backdrop_textured_with_the_photo_reproduces_it_exactly() {
        let cam = PinholeCamera::new(80.0, 80.0, 37.0, 22.0, 64, 48);
        let img = photo(64, 48);
        let scene = Scene {
            camera: Some(cam),
            assets: vec![Asset {
                id: "p".into(),
                name: "p".into(),
                kind: AssetKind::Background,
                label: None,
                mesh: backdrop(&cam, 2.0, img.clone()),
                camera_from_object: Similarity::default(),
            }],
        };
        let (report, images) = evaluate(&img, &scene, &[], &FidelityConfig::default()).unwrap();
        assert_eq!(report.coverage, 1.0);
        assert!(report.psnr_db > 45.0, "{report:?}");
        assert!(report.ssim > 0.99);
        assert_eq!(images.input_view.width, 64);
        // A flat backdrop orbited: no hole inside the region it covers.
        for o in &report.orbits {
            assert!(o.empty_in_region < 0.02, "{o:?}");
        }
    }

    #[test]
    fn an_empty_scene_scores_as_all_error_and_no_coverage() {
        let cam = PinholeCamera::from_fov_y(1.0, 32, 24);
        let img = photo(32, 24);
        let scene = Scene { camera: Some(cam), assets: vec![] };
        let (report, _) = evaluate(&img, &scene, &[], &FidelityConfig::default()).unwrap();
        assert_eq!(report.coverage, 0.0);
        assert!(report.psnr_db < 8.0, "{}", report.psnr_db);
    }

    #[test]
    fn a_card_in_front_of_a_wall_leaves_a_hole_when_orbited_and_its_silhouette_matches() {
        let cam = PinholeCamera::from_fov_y(1.0, 96, 72);
        let img = photo(96, 72);
        // A small camera-facing card at 1 m over a wall at 2 m with a hole behind the card.
        let card = Mesh::cuboid(Vec3::new(0.1, 0.1, 0.001));
        let card_pose = Similarity::new(Quat::IDENTITY, Vec3::new(0.0, 0.0, 1.0), 1.0);
        let r = render_unlit(
            &cam,
            &Similarity::default(),
            &[DrawItem { mesh: &card, camera_from_object: card_pose, id: 1 }],
            EMPTY_COLOR,
        );
        let card_mask = r.mask_of(1);
        assert!(card_mask.area() > 100);
        assert!((silhouette_iou(&card, card_pose, &cam, &card_mask) - 1.0).abs() < 1e-6);
        // The wall: the full backdrop minus the card's footprint.
        let wall = backdrop(&cam, 2.0, img.clone());
        let mut scene = Scene { camera: Some(cam), assets: vec![] };
        scene.assets.push(Asset {
            id: "o".into(),
            name: "o".into(),
            kind: AssetKind::Foreground,
            label: Some(7),
            mesh: card.clone(),
            camera_from_object: card_pose,
        });
        scene.assets.push(Asset {
            id: "w".into(),
            name: "w".into(),
            kind: AssetKind::Background,
            label: None,
            mesh: wall,
            camera_from_object: Similarity::default(),
        });
        let (whole, _) = evaluate(&img, &scene, &[(7, &card_mask)], &FidelityConfig::default()).unwrap();
        assert!((whole.instances[0].iou - 1.0).abs() < 1e-6);
        assert!(whole.instances[0].centroid_offset_px < 1e-3);
        assert!(whole.orbits.iter().all(|o| o.empty_in_region < 1e-3), "{:?}", whole.orbits);
        // Cut the wall behind the card: orbiting reveals the hole.
        let wall_mesh = &mut scene.assets[1].mesh;
        let (w, h) = (96.0f32, 72.0f32);
        let (lo, hi) = (Vec2::new(w * 0.46, h * 0.45), Vec2::new(w * 0.54, h * 0.55));
        let ring = [
            Vec2::new(-0.5, -0.5),
            Vec2::new(w - 0.5, -0.5),
            Vec2::new(w - 0.5, h - 0.5),
            Vec2::new(-0.5, h - 0.5),
            lo,
            Vec2::new(hi.x, lo.y),
            hi,
            Vec2::new(lo.x, hi.y),
        ];
        wall_mesh.positions = ring.iter().map(|&p| cam.unproject(p, 2.0)).collect();
        wall_mesh.uvs = ring.iter().map(|p| Vec2::new((p.x + 0.5) / w, (p.y + 0.5) / h)).collect();
        // Frame between outer (0..4) and inner (4..8) rectangles, facing the camera.
        wall_mesh.indices = vec![0, 5, 1, 0, 4, 5, 1, 6, 2, 1, 5, 6, 2, 7, 3, 2, 6, 7, 3, 4, 0, 3, 7, 4];
        let (holed, _) = evaluate(&img, &scene, &[(7, &card_mask)], &FidelityConfig::default()).unwrap();
        let worst = holed.orbits.iter().map(|o| o.empty_in_region).fold(0.0, f32::max);
        assert!(worst > 0.005, "{:?}", holed.orbits);
    }

    #[test]
    fn back_faces_of_single_sided_meshes_are_culled_and_near_clipping_keeps_the_rest() {
        let cam = PinholeCamera::from_fov_y(1.2, 40, 30);
        let img = photo(40, 30);
        let mut m = backdrop(&cam, 1.0, img.clone());
        // Reverse the winding: seen from behind, nothing is drawn unless double-sided.
        m.indices = vec![0, 1, 2, 0, 2, 3];
        let r = render_unlit(
            &cam,
            &Similarity::default(),
            &[DrawItem { mesh: &m, camera_from_object: Similarity::default(), id: 1 }],
            EMPTY_COLOR,
        );
        assert_eq!(r.coverage(), 0.0);
        m.material.double_sided = true;
        let r = render_unlit(
            &cam,
            &Similarity::default(),
            &[DrawItem { mesh: &m, camera_from_object: Similarity::default(), id: 1 }],
            EMPTY_COLOR,
        );
        assert_eq!(r.coverage(), 1.0);
        // A floor through the camera's feet that starts behind it is clipped, not dropped.
        let floor = Mesh {
            positions: vec![
                Vec3::new(-5.0, 0.5, -2.0),
                Vec3::new(5.0, 0.5, -2.0),
                Vec3::new(5.0, 0.5, 20.0),
                Vec3::new(-5.0, 0.5, 20.0),
            ],
            normals: vec![],
            uvs: vec![],
            colors: vec![],
            indices: vec![0, 1, 2, 0, 2, 3],
            material: PbrMaterial { double_sided: true, ..PbrMaterial::default() },
        };
        let r = render_unlit(
            &cam,
            &Similarity::default(),
            &[DrawItem { mesh: &floor, camera_from_object: Similarity::default(), id: 1 }],
            EMPTY_COLOR,
        );
        // Everything below the horizon (the principal row) is floor.
        assert!(r.ids[(29 * 40 + 20) as usize] == 1 && r.ids[(5 * 40 + 20) as usize] == 0);
    }

    #[test]
    fn orbit_view_looks_at_the_centre_and_raises_the_camera_for_positive_pitch() {
        let centre = Vec3::new(0.1, 0.05, 1.0);
        for spec in [
            OrbitSpec { yaw_deg: 30.0, pitch_deg: 0.0 },
            OrbitSpec { yaw_deg: -15.0, pitch_deg: 0.0 },
            OrbitSpec { yaw_deg: 0.0, pitch_deg: 15.0 },
        ] {
            let v = orbit_view(centre, spec);
            let c = v.transform_point(centre);
            assert!(c.x.abs() < 1e-5 && c.y.abs() < 1e-5 && c.z > 0.9, "{spec:?} {c}");
            // Image axes keep their sense: a point above the centre is above it in the view, a
            // point to its right is to the right.
            let above = v.transform_point(centre - 0.1 * Vec3::Y);
            let right = v.transform_point(centre + 0.1 * Vec3::X);
            assert!(above.y < -0.05 && right.x > 0.05, "{spec:?} {above} {right}");
            let eye = v.inverse().transform_point(Vec3::ZERO);
            assert!(((eye - centre).length() - centre.length()).abs() < 1e-4);
            if spec.pitch_deg > 0.0 {
                assert!(eye.y < -0.1, "raised camera has y up (negative): {eye}");
            }
            if spec.yaw_deg > 0.0 {
                assert!(eye.x > 0.2, "positive yaw moves right: {eye}");
            }
        }
    }
}
