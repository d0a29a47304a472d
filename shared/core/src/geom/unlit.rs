//! An unlit CPU rasteriser with id and depth buffers: the reference render of photo fidelity
//! (`eval::fidelity`) and of the pipeline's checks from the input camera.
//!
//! [`render_unlit`]: a CPU rasteriser of the scene's meshes with their unlit base colour
//! (glTF `baseColorFactor` x `baseColorTexture` x `COLOR_0`, in linear light, written as sRGB),
//! a per-pixel asset id buffer and a depth buffer. Triangles are clipped at the near plane;
//! single-sided materials are back-face culled as glTF viewers do (the 3D winding is tested, so
//! the convention does not depend on the image axes). Attributes are interpolated
//! perspective-correctly; pixel (i, j) samples the ray through pixel centre (i, j).

use crate::geom::camera::PinholeCamera;
use crate::geom::image2d::Mask;
use crate::geom::mesh::{Mesh, Rgba8Image};
use crate::geom::pose::Similarity;
use glam::{Vec2, Vec3, Vec4};

/// Near plane of the renders (metres).
pub const NEAR_M: f32 = 1e-3;
/// Colour of empty pixels in the pictures (not in the fidelity metrics: see `eval::fidelity`).
pub const EMPTY_COLOR: [u8; 4] = [255, 0, 255, 255];

/// One mesh to draw and its id in the id buffer (0 = nothing).
#[derive(Debug, Clone, Copy)]
pub struct DrawItem<'a> {
    pub mesh: &'a Mesh,
    /// Object to input-camera frame.
    pub camera_from_object: Similarity,
    pub id: u32,
}

/// An unlit render.
#[derive(Debug, Clone, PartialEq)]
pub struct UnlitRender {
    pub color: Rgba8Image,
    /// Id of the nearest surface per pixel (0 = empty).
    pub ids: Vec<u32>,
    /// View-frame z of the nearest surface (0 = empty).
    pub depth: Vec<f32>,
}

impl UnlitRender {
    /// Fraction of pixels drawn.
    pub fn coverage(&self) -> f32 {
        self.ids.iter().filter(|&&i| i != 0).count() as f32 / self.ids.len().max(1) as f32
    }

    /// Mask of the pixels whose id is `id`.
    pub fn mask_of(&self, id: u32) -> Mask {
        Mask { width: self.color.width, height: self.color.height, data: self.ids.iter().map(|&i| i == id).collect() }
    }
}

fn srgb_to_linear(c: f32) -> f32 {
    if c <= 0.04045 {
        c / 12.92
    } else {
        ((c + 0.055) / 1.055).powf(2.4)
    }
}

fn linear_to_srgb(c: f32) -> f32 {
    let c = c.clamp(0.0, 1.0);
    if c <= 0.003_130_8 {
        c * 12.92
    } else {
        1.055 * c.powf(1.0 / 2.4) - 0.055
    }
}

pub(crate) fn rgb_opaque([r, g, b]: [u8; 3]) -> [u8; 4] {
    [r, g, b, 255]
}

/// Vertex attributes carried through clipping: uv, linear colour.
#[derive(Debug, Clone, Copy)]
struct ClipVertex {
    p: Vec3,
    uv: Vec2,
    color: Vec4,
}

fn lerp_vertex(a: &ClipVertex, b: &ClipVertex, t: f32) -> ClipVertex {
    ClipVertex { p: a.p.lerp(b.p, t), uv: a.uv.lerp(b.uv, t), color: a.color.lerp(b.color, t) }
}

/// Sutherland-Hodgman against `z >= near`.
fn clip_near(tri: [ClipVertex; 3], near: f32) -> Vec<ClipVertex> {
    let mut out = Vec::with_capacity(4);
    for i in 0..3 {
        let (a, b) = (&tri[i], &tri[(i + 1) % 3]);
        let (ina, inb) = (a.p.z >= near, b.p.z >= near);
        if ina {
            out.push(*a);
        }
        if ina != inb {
            let t = (near - a.p.z) / (b.p.z - a.p.z);
            out.push(lerp_vertex(a, b, t));
        }
    }
    out
}

#[inline]
fn edge(a: Vec2, b: Vec2, p: Vec2) -> f32 {
    (b.x - a.x) * (p.y - a.y) - (b.y - a.y) * (p.x - a.x)
}

/// The per-material texel source of a draw.
struct Material<'a> {
    factor: Vec4,
    texture: Option<&'a Rgba8Image>,
    double_sided: bool,
    /// False for coverage-only draws (no depth test).
    depth_test: bool,
}

/// A linear-light lookup table of the 256 sRGB codes.
fn srgb_lut() -> [f32; 256] {
    let mut lut = [0.0; 256];
    for (i, v) in lut.iter_mut().enumerate() {
        *v = srgb_to_linear(i as f32 / 255.0);
    }
    lut
}

fn sample(texture: &Rgba8Image, uv: Vec2, lut: &[f32; 256]) -> Vec4 {
    // glTF's default wrap is REPEAT; UVs inside [0, 1] (ours) are sampled as they are.
    let wrap = |u: f32| if (0.0..=1.0).contains(&u) { u } else { u - u.floor() };
    let uv = Vec2::new(wrap(uv.x), wrap(uv.y));
    let (w, h) = (texture.width, texture.height);
    let x = (uv.x * w as f32 - 0.5).clamp(0.0, w as f32 - 1.0);
    let y = (uv.y * h as f32 - 0.5).clamp(0.0, h as f32 - 1.0);
    let (x0, y0) = (x.floor() as u32, y.floor() as u32);
    let (x1, y1) = ((x0 + 1).min(w - 1), (y0 + 1).min(h - 1));
    let (fx, fy) = (x - x0 as f32, y - y0 as f32);
    let lin =
        |p: [u8; 4]| Vec4::new(lut[p[0] as usize], lut[p[1] as usize], lut[p[2] as usize], f32::from(p[3]) / 255.0);
    let top = lin(texture.get(x0, y0)).lerp(lin(texture.get(x1, y0)), fx);
    let bottom = lin(texture.get(x0, y1)).lerp(lin(texture.get(x1, y1)), fx);
    top.lerp(bottom, fy)
}

/// Renders `items` seen from the view `view_from_camera` (input-camera frame to view frame,
/// OpenCV axes) through `camera`'s intrinsics, unlit. Empty pixels get `empty`.
pub fn render_unlit(
    camera: &PinholeCamera,
    view_from_camera: &Similarity,
    items: &[DrawItem<'_>],
    empty: [u8; 4],
) -> UnlitRender {
    let (w, h) = (camera.width as usize, camera.height as usize);
    let lut = srgb_lut();
    let mut color = vec![Vec4::ZERO; w * h];
    let mut ids = vec![0u32; w * h];
    let mut zbuf = vec![f32::INFINITY; w * h];
    for item in items {
        let mesh = item.mesh;
        let m = &mesh.material;
        let material = Material {
            factor: Vec4::from(m.base_color_factor),
            texture: m.base_color_texture.as_ref().filter(|t| t.width > 0 && t.height > 0 && !mesh.uvs.is_empty()),
            double_sided: m.double_sided,
            depth_test: true,
        };
        let pose = view_from_camera.compose(&item.camera_from_object);
        let verts: Vec<Vec3> = mesh.positions.iter().map(|&p| pose.transform_point(p)).collect();
        let vertex = |i: u32| -> ClipVertex {
            let i = i as usize;
            ClipVertex {
                p: verts[i],
                uv: mesh.uvs.get(i).copied().unwrap_or(Vec2::ZERO),
                color: mesh.colors.get(i).map_or(Vec4::ONE, |c| Vec3::from(*c).extend(1.0)),
            }
        };
        for t in mesh.indices.chunks_exact(3) {
            let tri = [vertex(t[0]), vertex(t[1]), vertex(t[2])];
            if tri.iter().all(|v| v.p.z < NEAR_M) {
                continue;
            }
            // Back-face test in 3D (eye at the origin), before clipping.
            let n = (tri[1].p - tri[0].p).cross(tri[2].p - tri[0].p);
            if !material.double_sided && n.dot(-tri[0].p) <= 0.0 {
                continue;
            }
            let poly = if tri.iter().all(|v| v.p.z >= NEAR_M) { tri.to_vec() } else { clip_near(tri, NEAR_M) };
            for k in 1..poly.len().saturating_sub(1) {
                raster_triangle(
                    camera,
                    [&poly[0], &poly[k], &poly[k + 1]],
                    item.id,
                    &material,
                    &lut,
                    &mut color,
                    &mut ids,
                    &mut zbuf,
                );
            }
        }
    }
    let pixels =
        color
            .iter()
            .zip(&ids)
            .map(|(c, &id)| {
                if id == 0 {
                    empty
                } else {
                    rgb_opaque([0, 1, 2].map(|k| (linear_to_srgb(c[k]) * 255.0).round() as u8))
                }
            })
            .collect();
    let depth = zbuf.into_iter().map(|z| if z.is_finite() { z } else { 0.0 }).collect();
    UnlitRender { color: Rgba8Image { width: camera.width, height: camera.height, pixels }, ids, depth }
}

#[allow(clippy::too_many_arguments)]
fn raster_triangle(
    camera: &PinholeCamera,
    v: [&ClipVertex; 3],
    id: u32,
    material: &Material<'_>,
    lut: &[f32; 256],
    color: &mut [Vec4],
    ids: &mut [u32],
    zbuf: &mut [f32],
) {
    let (w, h) = (camera.width as i64, camera.height as i64);
    let s: [Vec2; 3] =
        v.map(|q| Vec2::new(camera.fx * q.p.x / q.p.z + camera.cx, camera.fy * q.p.y / q.p.z + camera.cy));
    let area = edge(s[0], s[1], s[2]);
    if !area.is_finite() || area.abs() < 1e-12 {
        return;
    }
    let lo = s[0].min(s[1]).min(s[2]);
    let hi = s[0].max(s[1]).max(s[2]);
    let x0 = (lo.x.ceil() as i64).max(0);
    let y0 = (lo.y.ceil() as i64).max(0);
    let x1 = (hi.x.floor() as i64).min(w - 1);
    let y1 = (hi.y.floor() as i64).min(h - 1);
    if x0 > x1 || y0 > y1 {
        return;
    }
    let inv_z = v.map(|q| 1.0 / q.p.z);
    for y in y0..=y1 {
        for x in x0..=x1 {
            let p = Vec2::new(x as f32, y as f32);
            let b0 = edge(s[1], s[2], p) / area;
            let b1 = edge(s[2], s[0], p) / area;
            let b2 = 1.0 - b0 - b1;
            if b0 < 0.0 || b1 < 0.0 || b2 < 0.0 {
                continue;
            }
            let iz = b0 * inv_z[0] + b1 * inv_z[1] + b2 * inv_z[2];
            let z = 1.0 / iz;
            let i = (y as usize) * (w as usize) + x as usize;
            if material.depth_test && z >= zbuf[i] {
                continue;
            }
            let (c0, c1, c2) = (b0 * inv_z[0] / iz, b1 * inv_z[1] / iz, b2 * inv_z[2] / iz);
            let mut c = material.factor * (v[0].color * c0 + v[1].color * c1 + v[2].color * c2);
            if let Some(tex) = material.texture {
                let uv = v[0].uv * c0 + v[1].uv * c1 + v[2].uv * c2;
                c *= sample(tex, uv, lut);
            }
            zbuf[i] = z;
            ids[i] = id;
            color[i] = c;
        }
    }
}

/// Draws the triangles `tris` (view-frame points) into a coverage mask.
pub(crate) fn raster_coverage(camera: &PinholeCamera, tris: &[[Vec3; 3]]) -> Mask {
    let mut color = vec![Vec4::ZERO; (camera.width as usize) * (camera.height as usize)];
    let mut ids = vec![0u32; color.len()];
    let mut zbuf = vec![f32::INFINITY; color.len()];
    let lut = srgb_lut();
    let material = Material { factor: Vec4::ONE, texture: None, double_sided: true, depth_test: false };
    for t in tris {
        let tri = t.map(|p| ClipVertex { p, uv: Vec2::ZERO, color: Vec4::ONE });
        if tri.iter().all(|v| v.p.z < NEAR_M) {
            continue;
        }
        let poly = clip_near(tri, NEAR_M);
        for k in 1..poly.len().saturating_sub(1) {
            raster_triangle(
                camera,
                [&poly[0], &poly[k], &poly[k + 1]],
                1,
                &material,
                &lut,
                &mut color,
                &mut ids,
                &mut zbuf,
            );
        }
    }
    Mask { width: camera.width, height: camera.height, data: ids.iter().map(|&i| i != 0).collect() }
}
