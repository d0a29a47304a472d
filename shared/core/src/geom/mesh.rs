//! Triangle meshes with optional UVs and a PBR metallic-roughness material.

use glam::{Vec2, Vec3};
use serde::{Deserialize, Serialize};

/// An RGBA8 image held in memory (row-major, top row first).
///
/// Serialised (scene documents, JSON) as `{"width", "height", "png": base64 PNG}`, lossless and
/// about 20x smaller than a pixel array; the older `{"width", "height", "pixels": [[r,g,b,a],..]}`
/// form is still read.
#[derive(Debug, Clone, PartialEq)]
pub struct Rgba8Image {
    pub width: u32,
    pub height: u32,
    pub pixels: Vec<[u8; 4]>,
}

#[derive(Serialize, Deserialize)]
struct Rgba8ImageRepr {
    width: u32,
    height: u32,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    png: Option<String>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pixels: Option<Vec<[u8; 4]>>,
}

impl Rgba8Image {
    /// Lossless PNG bytes of the image.
    ///
    /// # Errors
    /// The encoder's message (a size that does not match the pixel count).
    pub fn to_png(&self) -> Result<Vec<u8>, String> {
        use image::ImageEncoder;
        let raw: &[u8] = bytemuck::cast_slice(&self.pixels);
        if raw.len() != (self.width as usize) * (self.height as usize) * 4 {
            return Err(format!("{}x{} image with {} pixels", self.width, self.height, self.pixels.len()));
        }
        let mut out = Vec::new();
        image::codecs::png::PngEncoder::new_with_quality(
            &mut out,
            image::codecs::png::CompressionType::Fast,
            image::codecs::png::FilterType::Adaptive,
        )
        .write_image(raw, self.width, self.height, image::ExtendedColorType::Rgba8)
        .map_err(|e| e.to_string())?;
        Ok(out)
    }

    /// Decodes PNG (or any format the `image` crate was built with) into RGBA8.
    ///
    /// # Errors
    /// The decoder's message.
    pub fn from_encoded(bytes: &[u8]) -> Result<Self, String> {
        let img = image::load_from_memory(bytes).map_err(|e| e.to_string())?.into_rgba8();
        let (width, height) = img.dimensions();
        let pixels = img.into_raw().chunks_exact(4).map(|c| [c[0], c[1], c[2], c[3]]).collect();
        Ok(Self { width, height, pixels })
    }
}

impl Serialize for Rgba8Image {
    fn serialize<S: serde::Serializer>(&self, serializer: S) -> Result<S::Ok, S::Error> {
        use base64::Engine;
        let png = self.to_png().map_err(serde::ser::Error::custom)?;
        Rgba8ImageRepr {
            width: self.width,
            height: self.height,
            png: Some(base64::engine::general_purpose::STANDARD.encode(png)),
            pixels: None,
        }
        .serialize(serializer)
    }
}

impl<'de> Deserialize<'de> for Rgba8Image {
    fn deserialize<D: serde::Deserializer<'de>>(deserializer: D) -> Result<Self, D::Error> {
        use base64::Engine;
        use serde::de::Error;
        let r = Rgba8ImageRepr::deserialize(deserializer)?;
        let img = match (r.png, r.pixels) {
            (Some(b64), _) => {
                let bytes =
                    base64::engine::general_purpose::STANDARD.decode(b64.as_bytes()).map_err(D::Error::custom)?;
                Self::from_encoded(&bytes).map_err(D::Error::custom)?
            }
            (None, Some(pixels)) => Self { width: r.width, height: r.height, pixels },
            (None, None) => return Err(D::Error::custom("an image needs `png` or `pixels`")),
        };
        if img.width != r.width
            || img.height != r.height
            || img.pixels.len() != (r.width as usize) * (r.height as usize)
        {
            return Err(D::Error::custom(format!(
                "image is {}x{} with {} pixels, declared {}x{}",
                img.width,
                img.height,
                img.pixels.len(),
                r.width,
                r.height
            )));
        }
        Ok(img)
    }
}

impl Rgba8Image {
    pub fn new(width: u32, height: u32, fill: [u8; 4]) -> Self {
        Self { width, height, pixels: vec![fill; (width as usize) * (height as usize)] }
    }

    pub fn get(&self, x: u32, y: u32) -> [u8; 4] {
        self.pixels[(y as usize) * (self.width as usize) + x as usize]
    }

    pub fn set(&mut self, x: u32, y: u32, value: [u8; 4]) {
        let w = self.width as usize;
        self.pixels[(y as usize) * w + x as usize] = value;
    }

    /// Bilinear sample at UV (0..1, v down as in glTF: v = 0 is the top row).
    pub fn sample_bilinear(&self, uv: Vec2) -> [f32; 4] {
        let x = (uv.x * self.width as f32 - 0.5).clamp(0.0, self.width as f32 - 1.0);
        let y = (uv.y * self.height as f32 - 0.5).clamp(0.0, self.height as f32 - 1.0);
        let x0 = x.floor() as u32;
        let y0 = y.floor() as u32;
        let x1 = (x0 + 1).min(self.width - 1);
        let y1 = (y0 + 1).min(self.height - 1);
        let fx = x - x0 as f32;
        let fy = y - y0 as f32;
        let mut out = [0.0; 4];
        let (a, b, c, d) = (self.get(x0, y0), self.get(x1, y0), self.get(x0, y1), self.get(x1, y1));
        for k in 0..4 {
            let top = a[k] as f32 * (1.0 - fx) + b[k] as f32 * fx;
            let bottom = c[k] as f32 * (1.0 - fx) + d[k] as f32 * fx;
            out[k] = top * (1.0 - fy) + bottom * fy;
        }
        out
    }
}

/// glTF 2.0 metallic-roughness material.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PbrMaterial {
    pub name: String,
    /// Linear RGBA factor.
    pub base_color_factor: [f32; 4],
    pub metallic_factor: f32,
    pub roughness_factor: f32,
    /// sRGB base colour texture.
    pub base_color_texture: Option<Rgba8Image>,
    /// glTF packing: G = roughness, B = metallic (linear).
    pub metallic_roughness_texture: Option<Rgba8Image>,
    /// Tangent-space normal map (linear; glTF convention: +X = +u, +Y = up in the image, see
    /// [`compute_tangents`]).
    pub normal_texture: Option<Rgba8Image>,
    /// glTF `normalTexture.scale`: multiplies the X and Y of the decoded normal (1 = as stored).
    #[serde(default = "one")]
    pub normal_scale: f32,
    pub double_sided: bool,
}

fn one() -> f32 {
    1.0
}

impl Default for PbrMaterial {
    fn default() -> Self {
        Self {
            name: "default".to_owned(),
            base_color_factor: [0.8, 0.8, 0.8, 1.0],
            metallic_factor: 0.0,
            roughness_factor: 0.8,
            base_color_texture: None,
            metallic_roughness_texture: None,
            normal_texture: None,
            normal_scale: 1.0,
            double_sided: false,
        }
    }
}

/// An indexed triangle mesh. Counter-clockwise front faces (glTF convention).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default)]
pub struct Mesh {
    pub positions: Vec<Vec3>,
    /// Per-vertex unit normals; empty means "compute flat/smooth normals when needed".
    pub normals: Vec<Vec3>,
    /// Per-vertex UVs (glTF convention, v down); empty when the mesh has none.
    pub uvs: Vec<Vec2>,
    /// Optional per-vertex colours (linear RGB 0..1); empty when absent.
    pub colors: Vec<[f32; 3]>,
    pub indices: Vec<u32>,
    pub material: PbrMaterial,
}

impl Mesh {
    pub fn triangle_count(&self) -> usize {
        self.indices.len() / 3
    }

    pub fn triangle(&self, t: usize) -> [Vec3; 3] {
        let i = &self.indices[3 * t..3 * t + 3];
        [self.positions[i[0] as usize], self.positions[i[1] as usize], self.positions[i[2] as usize]]
    }

    /// Axis-aligned bounds `(min, max)`; `None` for an empty mesh.
    pub fn bounds(&self) -> Option<(Vec3, Vec3)> {
        bounds_of(&self.positions)
    }

    /// Total surface area.
    pub fn area(&self) -> f32 {
        (0..self.triangle_count()).map(|t| triangle_area(self.triangle(t))).sum()
    }

    /// Recomputes smooth per-vertex normals (area-weighted face normals).
    pub fn compute_normals(&mut self) {
        let mut normals = vec![Vec3::ZERO; self.positions.len()];
        for t in 0..self.triangle_count() {
            let [a, b, c] = self.triangle(t);
            let n = (b - a).cross(c - a);
            for k in 0..3 {
                normals[self.indices[3 * t + k] as usize] += n;
            }
        }
        self.normals = normals.into_iter().map(|n| n.normalize_or(Vec3::Z)).collect();
    }

    /// Checks the index buffer and attribute lengths.
    pub fn validate(&self) -> Result<(), MeshError> {
        if !self.indices.len().is_multiple_of(3) {
            return Err(MeshError::IndexCountNotMultipleOfThree(self.indices.len()));
        }
        let n = self.positions.len();
        if let Some(&bad) = self.indices.iter().find(|&&i| i as usize >= n) {
            return Err(MeshError::IndexOutOfRange { index: bad, vertex_count: n });
        }
        for (name, len) in [("normals", self.normals.len()), ("uvs", self.uvs.len()), ("colors", self.colors.len())] {
            if len != 0 && len != n {
                return Err(MeshError::AttributeLength { attribute: name, len, vertex_count: n });
            }
        }
        if self.positions.iter().any(|p| !p.is_finite()) {
            return Err(MeshError::NonFinitePosition);
        }
        Ok(())
    }

    /// Applies a similarity to positions and normals.
    pub fn transformed(&self, t: &crate::geom::pose::Similarity) -> Mesh {
        let mut out = self.clone();
        for p in &mut out.positions {
            *p = t.transform_point(*p);
        }
        for n in &mut out.normals {
            *n = t.transform_normal(*n);
        }
        out
    }

    /// An axis-aligned box centred at the origin with the given half extents, 24 vertices
    /// (flat normals, per-face UVs).
    pub fn cuboid(half: Vec3) -> Mesh {
        let mut m = Mesh::default();
        let faces: [(Vec3, Vec3, Vec3); 6] = [
            (Vec3::X, Vec3::Y, Vec3::Z),
            (-Vec3::X, Vec3::Y, -Vec3::Z),
            (Vec3::Y, Vec3::Z, Vec3::X),
            (-Vec3::Y, Vec3::Z, -Vec3::X),
            (Vec3::Z, Vec3::X, Vec3::Y),
            (-Vec3::Z, Vec3::X, -Vec3::Y),
        ];
        for (n, u, v) in faces {
            // u x v == n for a CCW face seen from outside.
            let (u, v) = if u.cross(v).dot(n) > 0.0 { (u, v) } else { (v, u) };
            let base = m.positions.len() as u32;
            for (su, sv) in [(-1.0, -1.0), (1.0, -1.0), (1.0, 1.0), (-1.0, 1.0)] {
                m.positions.push((n + su * u + sv * v) * half);
                m.normals.push(n);
                m.uvs.push(Vec2::new(0.5 * (su + 1.0), 0.5 * (1.0 - sv)));
            }
            m.indices.extend_from_slice(&[base, base + 1, base + 2, base, base + 2, base + 3]);
        }
        m
    }

    /// A UV sphere of the given radius (`segments` around, `rings` from pole to pole).
    pub fn uv_sphere(radius: f32, segments: u32, rings: u32) -> Mesh {
        let mut m = Mesh::default();
        for r in 0..=rings {
            let v = r as f32 / rings as f32;
            let theta = v * std::f32::consts::PI;
            for s in 0..=segments {
                let u = s as f32 / segments as f32;
                let phi = u * std::f32::consts::TAU;
                let n = Vec3::new(theta.sin() * phi.cos(), theta.cos(), -theta.sin() * phi.sin());
                m.positions.push(n * radius);
                m.normals.push(n);
                m.uvs.push(Vec2::new(u, v));
            }
        }
        let row = segments + 1;
        for r in 0..rings {
            for s in 0..segments {
                let a = r * row + s;
                let b = a + row;
                m.indices.extend_from_slice(&[a, b, a + 1, a + 1, b, b + 1]);
            }
        }
        m
    }
}

/// Per-vertex tangents for tangent-space normal maps, as glTF 2.0's `TANGENT` attribute: xyz is
/// the unit direction of increasing u, Gram-Schmidt orthogonalised against the vertex normal;
/// w = +-1 is the handedness such that the bitangent `cross(normal, xyz) * w` points *up in the
/// texture image*, i.e. towards decreasing glTF v (glTF UVs have v down). That is the +Y of a
/// glTF normal map ("+X is right and +Y is up"), and the convention of the maps that
/// `texturing::estimate_pbr_maps` bakes; a plain (unmirrored) UV layout seen from the
/// front gets w = +1, a mirrored one w = -1.
///
/// Per-triangle tangents from the UV derivatives (Lengyel's method, the per-triangle step of
/// MikkTSpace without its vertex splitting), summed per vertex: each triangle's weight is its
/// surface area over its UV area, so triangles of one chart agree. Triangles with degenerate UVs
/// or out-of-range indices contribute nothing; vertices left without a usable tangent (no UVs at
/// all, say) get an arbitrary unit vector perpendicular to the normal, w = +1. Missing normals or
/// UVs (shorter slices) read as +Z and (0, 0); nothing here panics.
pub fn compute_tangents(positions: &[Vec3], normals: &[Vec3], uvs: &[Vec2], indices: &[u32]) -> Vec<[f32; 4]> {
    let n = positions.len();
    let mut tan = vec![Vec3::ZERO; n];
    let mut bitan = vec![Vec3::ZERO; n];
    let uv = |i: usize| uvs.get(i).copied().unwrap_or(Vec2::ZERO);
    for tri in indices.chunks_exact(3) {
        let [a, b, c] = [tri[0] as usize, tri[1] as usize, tri[2] as usize];
        if a >= n || b >= n || c >= n {
            continue;
        }
        let (e1, e2) = (positions[b] - positions[a], positions[c] - positions[a]);
        let (d1, d2) = (uv(b) - uv(a), uv(c) - uv(a));
        let det = d1.x * d2.y - d2.x * d1.y;
        if det.abs() < 1e-12 || !det.is_finite() {
            continue;
        }
        let r = 1.0 / det;
        // dP/du and dP/dv of the triangle's affine parameterisation.
        let t = (e1 * d2.y - e2 * d1.y) * r;
        let bt = (e2 * d1.x - e1 * d2.x) * r;
        if !(t.is_finite() && bt.is_finite()) {
            continue;
        }
        for v in [a, b, c] {
            tan[v] += t;
            bitan[v] += bt;
        }
    }
    (0..n)
        .map(|v| {
            let nrm = normals.get(v).copied().unwrap_or(Vec3::Z).normalize_or(Vec3::Z);
            let mut t = tan[v] - nrm * nrm.dot(tan[v]);
            if t.length_squared() < 1e-20 || !t.is_finite() {
                t = nrm.any_orthonormal_vector();
            }
            let t = t.normalize_or(Vec3::X);
            // bitan is dP/dv with v down; "up in the image" is -dP/dv.
            let w = if nrm.cross(t).dot(-bitan[v]) < 0.0 { -1.0 } else { 1.0 };
            [t.x, t.y, t.z, w]
        })
        .collect()
}

pub fn triangle_area([a, b, c]: [Vec3; 3]) -> f32 {
    0.5 * (b - a).cross(c - a).length()
}

pub fn bounds_of(points: &[Vec3]) -> Option<(Vec3, Vec3)> {
    let first = *points.first()?;
    Some(points.iter().fold((first, first), |(lo, hi), &p| (lo.min(p), hi.max(p))))
}

#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum MeshError {
    #[error("index count {0} is not a multiple of 3")]
    IndexCountNotMultipleOfThree(usize),
    #[error("index {index} out of range for {vertex_count} vertices")]
    IndexOutOfRange { index: u32, vertex_count: usize },
    #[error("attribute {attribute} has {len} entries for {vertex_count} vertices")]
    AttributeLength { attribute: &'static str, len: usize, vertex_count: usize },
    #[error("mesh has a non-finite vertex position")]
    NonFinitePosition,
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn image_json_is_png_and_round_trips() {
        let mut img = Rgba8Image::new(64, 48, [10, 20, 30, 255]);
        for y in 0..48 {
            for x in 0..64 {
                img.set(x, y, [(x * 4) as u8, (y * 5) as u8, ((x ^ y) * 3) as u8, if x == y { 0 } else { 255 }]);
            }
        }
        let json = serde_json::to_value(&img).unwrap();
        assert!(json.get("png").is_some_and(serde_json::Value::is_string) && json.get("pixels").is_none(), "{json}");
        let back: Rgba8Image = serde_json::from_value(json.clone()).unwrap();
        assert_eq!(back, img);
        // 20x smaller than the pixel-array form on a smooth image.
        let legacy = serde_json::json!({"width": 64, "height": 48, "pixels": img.pixels});
        assert!(
            json.to_string().len() * 3 < legacy.to_string().len(),
            "{} vs {}",
            json.to_string().len(),
            legacy.to_string().len()
        );
        // The older pixel-array form still reads.
        assert_eq!(serde_json::from_value::<Rgba8Image>(legacy).unwrap(), img);
        // Bad input: size mismatch, bad base64, no data.
        assert!(serde_json::from_value::<Rgba8Image>(
            serde_json::json!({"width": 2, "height": 2, "pixels": [[0, 0, 0, 0]]})
        )
        .is_err());
        assert!(
            serde_json::from_value::<Rgba8Image>(serde_json::json!({"width": 64, "height": 48, "png": "%%%"})).is_err()
        );
        let mut wrong = json;
        wrong["width"] = 65.into();
        assert!(serde_json::from_value::<Rgba8Image>(wrong).is_err());
        assert!(serde_json::from_value::<Rgba8Image>(serde_json::json!({"width": 1, "height": 1})).is_err());
    }

    #[test]
    fn cuboid_is_valid_and_outward() {
        let m = Mesh::cuboid(Vec3::new(1.0, 2.0, 3.0));
        m.validate().unwrap();
        for t in 0..m.triangle_count() {
            let [a, b, c] = m.triangle(t);
            let n = (b - a).cross(c - a);
            let centre = (a + b + c) / 3.0;
            assert!(n.dot(centre) > 0.0, "face {t} points inwards");
        }
    }

    /// The bitangent `cross(n, t) * w` of a vertex.
    fn bitangent(n: Vec3, t: [f32; 4]) -> Vec3 {
        n.cross(Vec3::new(t[0], t[1], t[2])) * t[3]
    }

    #[test]
    fn tangents_of_a_uv_mapped_cube_follow_u_and_image_up() {
        let m = Mesh::cuboid(Vec3::new(1.0, 2.0, 3.0));
        let t = compute_tangents(&m.positions, &m.normals, &m.uvs, &m.indices);
        assert_eq!(t.len(), m.positions.len());
        for face in 0..6 {
            // Vertices 4f..4f+3 sit at (su, sv) = (-1,-1), (1,-1), (1,1), (-1,1) with
            // uv = ((su + 1) / 2, (1 - sv) / 2): +u runs from vertex 0 to 1, image up (-v) from
            // vertex 0 to 3.
            let p = &m.positions[4 * face..4 * face + 4];
            let (u_dir, up_dir) = ((p[1] - p[0]).normalize(), (p[3] - p[0]).normalize());
            for (v, tangent) in t.iter().enumerate().skip(4 * face).take(4) {
                let tv = Vec3::new(tangent[0], tangent[1], tangent[2]);
                assert!((tv.length() - 1.0).abs() < 1e-5 && tv.dot(m.normals[v]).abs() < 1e-5, "vertex {v}: {tv}");
                assert!((tv - u_dir).length() < 1e-5, "vertex {v}: tangent {tv}, +u is {u_dir}");
                // An unmirrored layout seen from outside: right-handed, bitangent = image up.
                assert_eq!(tangent[3], 1.0, "vertex {v}");
                assert!((bitangent(m.normals[v], *tangent) - up_dir).length() < 1e-5, "vertex {v}");
            }
        }
    }

    #[test]
    fn tangents_of_a_quad_mirrored_and_degenerate() {
        // A quad in the xy plane facing +z, image upright: u along +x, v (down) along -y.
        let pos =
            [Vec3::new(0.0, 0.0, 0.0), Vec3::new(1.0, 0.0, 0.0), Vec3::new(1.0, 1.0, 0.0), Vec3::new(0.0, 1.0, 0.0)];
        let idx = [0, 1, 2, 0, 2, 3];
        let uv = [Vec2::new(0.0, 1.0), Vec2::new(1.0, 1.0), Vec2::new(1.0, 0.0), Vec2::new(0.0, 0.0)];
        for t in compute_tangents(&pos, &[Vec3::Z; 4], &uv, &idx) {
            assert_eq!(t, [1.0, 0.0, 0.0, 1.0]);
            assert!((bitangent(Vec3::Z, t) - Vec3::Y).length() < 1e-6);
        }
        // Mirrored u: the tangent flips, and so does w, so the bitangent still points image-up.
        let uv_m: Vec<Vec2> = uv.iter().map(|p| Vec2::new(1.0 - p.x, p.y)).collect();
        for t in compute_tangents(&pos, &[Vec3::Z; 4], &uv_m, &idx) {
            assert_eq!(t, [-1.0, 0.0, 0.0, -1.0]);
            assert!((bitangent(Vec3::Z, t) - Vec3::Y).length() < 1e-6);
        }
        // Mirrored v: same tangent, left-handed, bitangent -y (which is image up now).
        let uv_v: Vec<Vec2> = uv.iter().map(|p| Vec2::new(p.x, 1.0 - p.y)).collect();
        for t in compute_tangents(&pos, &[Vec3::Z; 4], &uv_v, &idx) {
            assert_eq!(t, [1.0, 0.0, 0.0, -1.0]);
        }
        // No UVs, bad indices, missing normals: unit tangents perpendicular to the normal.
        for t in compute_tangents(&pos, &[], &[], &[0, 1, 9]) {
            let tv = Vec3::new(t[0], t[1], t[2]);
            assert!((tv.length() - 1.0).abs() < 1e-6 && tv.z.abs() < 1e-6 && t[3] == 1.0, "{t:?}");
        }
    }

    #[test]
    fn cuboid_area() {
        let m = Mesh::cuboid(Vec3::new(1.0, 2.0, 3.0));
        // Full extents 2 x 4 x 6: area = 2 (8 + 12 + 24) = 88.
        assert!((m.area() - 88.0).abs() < 1e-3);
    }

    #[test]
    fn sphere_is_valid_and_outward() {
        let m = Mesh::uv_sphere(1.0, 64, 32);
        m.validate().unwrap();
        for t in 0..m.triangle_count() {
            let [a, b, c] = m.triangle(t);
            let n = (b - a).cross(c - a);
            if n.length() > 1e-6 {
                assert!(n.dot(a + b + c) > 0.0, "face {t} points inwards");
            }
        }
        // A 64 x 32 polyhedral sphere has slightly less area than the smooth one (within 1 %).
        assert!((m.area() / (4.0 * std::f32::consts::PI) - 1.0).abs() < 0.01, "area {}", m.area());
    }
}
