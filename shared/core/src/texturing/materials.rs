//! Procedural materials from the colour and material words of a prompt: the embedded default of
//! the text-to-image role of paper Sec. 3.3 (no diffusion model is shipped).
//!
//! Each material is a 3D *solid* texture: its colour is a function of the surface POSITION
//! (object frame), read from the condition map's position channels. Every view therefore agrees
//! on every surface point: the generator is view-consistent by construction, and it still goes
//! through the same progressive generation and back-projection as a real generator.
//!
//! Words understood (case-insensitive, anywhere in the prompt):
//! - materials: wood, marble, metal (steel, iron, aluminium, chrome, gold, silver, copper,
//!   bronze, brass), plastic, fabric (cloth, cotton, wool, velvet, denim), stone (granite,
//!   concrete, rock), brick, leather, ceramic (porcelain), rubber; the first one found wins,
//!   default plastic;
//! - colours: red, green, blue, yellow, orange, purple, pink, brown, black, white, grey/gray,
//!   cyan, teal, beige, gold, silver; default: the material's own colour;
//! - modifiers: dark (x0.55), light/pale (towards white by 40 %), shiny/glossy/polished
//!   (roughness x0.4), matte/rough (roughness towards 1).
//!
//! PBR values (glTF metallic-roughness) follow the material word: metals are metallic 1 with
//! roughness 0.3, plastic 0 / 0.45, wood 0 / 0.7, marble 0 / 0.25, fabric 0 / 0.95, stone 0 /
//! 0.85, brick 0 / 0.9, leather 0 / 0.6, ceramic 0 / 0.2, rubber 0 / 0.9.
//!
//! ```
//! use zeroscene_core::texturing::materials::{ProceduralMaterial, MaterialKind};
//! use glam::Vec3;
//! let m = ProceduralMaterial::from_prompt("a dark red wooden chair", 1.0);
//! assert_eq!(m.kind, MaterialKind::Wood);
//! let c = m.albedo(Vec3::new(0.1, 0.2, 0.3));
//! assert!(c[0] > c[2]);
//! assert_eq!(c, m.albedo(Vec3::new(0.1, 0.2, 0.3)));
//! ```

use glam::Vec3;
use serde::{Deserialize, Serialize};

/// The material families.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum MaterialKind {
    Wood,
    Marble,
    Metal,
    Plastic,
    Fabric,
    Stone,
    Brick,
    Leather,
    Ceramic,
    Rubber,
}

impl MaterialKind {
    /// (base colour sRGB 0..1, metallic, roughness) when the prompt names no colour.
    fn defaults(self) -> ([f32; 3], f32, f32) {
        match self {
            Self::Wood => ([0.55, 0.36, 0.2], 0.0, 0.7),
            Self::Marble => ([0.92, 0.91, 0.88], 0.0, 0.25),
            Self::Metal => ([0.75, 0.76, 0.78], 1.0, 0.3),
            Self::Plastic => ([0.8, 0.8, 0.8], 0.0, 0.45),
            Self::Fabric => ([0.5, 0.5, 0.6], 0.0, 0.95),
            Self::Stone => ([0.55, 0.54, 0.52], 0.0, 0.85),
            Self::Brick => ([0.62, 0.27, 0.2], 0.0, 0.9),
            Self::Leather => ([0.4, 0.25, 0.15], 0.0, 0.6),
            Self::Ceramic => ([0.95, 0.95, 0.93], 0.0, 0.2),
            Self::Rubber => ([0.15, 0.15, 0.15], 0.0, 0.9),
        }
    }
}

const MATERIAL_WORDS: &[(&str, MaterialKind)] = &[
    ("wood", MaterialKind::Wood),
    ("oak", MaterialKind::Wood),
    ("walnut", MaterialKind::Wood),
    ("pine", MaterialKind::Wood),
    ("marble", MaterialKind::Marble),
    ("metal", MaterialKind::Metal),
    ("steel", MaterialKind::Metal),
    ("iron", MaterialKind::Metal),
    ("alumin", MaterialKind::Metal),
    ("chrome", MaterialKind::Metal),
    ("gold", MaterialKind::Metal),
    ("silver", MaterialKind::Metal),
    ("copper", MaterialKind::Metal),
    ("bronze", MaterialKind::Metal),
    ("brass", MaterialKind::Metal),
    ("plastic", MaterialKind::Plastic),
    ("fabric", MaterialKind::Fabric),
    ("cloth", MaterialKind::Fabric),
    ("cotton", MaterialKind::Fabric),
    ("wool", MaterialKind::Fabric),
    ("velvet", MaterialKind::Fabric),
    ("denim", MaterialKind::Fabric),
    ("stone", MaterialKind::Stone),
    ("granite", MaterialKind::Stone),
    ("concrete", MaterialKind::Stone),
    ("rock", MaterialKind::Stone),
    ("brick", MaterialKind::Brick),
    ("leather", MaterialKind::Leather),
    ("ceramic", MaterialKind::Ceramic),
    ("porcelain", MaterialKind::Ceramic),
    ("rubber", MaterialKind::Rubber),
];

const COLOUR_WORDS: &[(&str, [f32; 3])] = &[
    ("red", [0.75, 0.12, 0.1]),
    ("green", [0.15, 0.6, 0.2]),
    ("blue", [0.12, 0.25, 0.75]),
    ("yellow", [0.9, 0.8, 0.15]),
    ("orange", [0.92, 0.5, 0.1]),
    ("purple", [0.5, 0.2, 0.6]),
    ("violet", [0.5, 0.2, 0.6]),
    ("pink", [0.95, 0.55, 0.7]),
    ("brown", [0.45, 0.28, 0.15]),
    ("black", [0.06, 0.06, 0.06]),
    ("white", [0.94, 0.94, 0.94]),
    ("grey", [0.5, 0.5, 0.5]),
    ("gray", [0.5, 0.5, 0.5]),
    ("cyan", [0.1, 0.75, 0.8]),
    ("teal", [0.1, 0.5, 0.5]),
    ("beige", [0.85, 0.78, 0.62]),
    ("gold", [0.9, 0.72, 0.3]),
    ("silver", [0.78, 0.78, 0.8]),
    ("copper", [0.8, 0.45, 0.3]),
];

/// A material parsed from a prompt.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct ProceduralMaterial {
    pub kind: MaterialKind,
    /// Base colour (sRGB 0..1) that the pattern modulates.
    pub color: [f32; 3],
    pub metallic: f32,
    pub roughness: f32,
    /// Pattern feature size (object units): the grain/vein/brick spacing scales with it.
    pub feature_size: f32,
    /// Seed of the noise (0 = the deterministic default).
    pub seed: u32,
}

fn words(prompt: &str) -> Vec<String> {
    prompt.to_lowercase().split(|c: char| !c.is_alphanumeric()).filter(|w| !w.is_empty()).map(str::to_owned).collect()
}

impl ProceduralMaterial {
    /// Parses the material, colour and modifier words of `prompt` (see the module docs).
    /// `object_size` (the object's bounding-box diagonal) sets the pattern scale.
    pub fn from_prompt(prompt: &str, object_size: f32) -> Self {
        let ws = words(prompt);
        let kind = ws
            .iter()
            .find_map(|w| MATERIAL_WORDS.iter().find(|(k, _)| w.starts_with(k)).map(|&(_, m)| m))
            .unwrap_or(MaterialKind::Plastic);
        let (mut color, metallic, mut roughness) = kind.defaults();
        if let Some(c) = ws.iter().find_map(|w| {
            COLOUR_WORDS.iter().find(|(k, _)| w == k || w.strip_suffix("ish") == Some(k)).map(|&(_, c)| c)
        }) {
            color = c;
        }
        let has = |k: &str| ws.iter().any(|w| w == k);
        if has("dark") {
            color = color.map(|v| v * 0.55);
        }
        if has("light") || has("pale") {
            color = color.map(|v| v + 0.4 * (1.0 - v));
        }
        if has("shiny") || has("glossy") || has("polished") {
            roughness *= 0.4;
        }
        if has("matte") || has("rough") {
            roughness = roughness + 0.5 * (1.0 - roughness);
        }
        let size = if object_size.is_finite() && object_size > 0.0 { object_size } else { 1.0 };
        Self { kind, color, metallic, roughness, feature_size: size * 0.08, seed: 0 }
    }

    /// The sRGB colour (0..1) of the solid texture at `p` (object frame).
    pub fn albedo(&self, p: Vec3) -> [f32; 3] {
        let s = self.feature_size.max(1e-9);
        let q = p / s;
        let seed = self.seed;
        let c = Vec3::from(self.color);
        let out = match self.kind {
            MaterialKind::Wood => {
                // Rings around the y axis, perturbed by noise; darker late wood.
                let r = (q.x * q.x + q.z * q.z).sqrt() * 1.5 + 1.2 * fbm(q * 0.5, seed, 3);
                let ring = 0.5 + 0.5 * (r * std::f32::consts::TAU).sin();
                c * (0.75 + 0.35 * ring.powf(3.0)) * (0.93 + 0.1 * fbm(q * Vec3::new(4.0, 0.3, 4.0), seed + 1, 2))
            }
            MaterialKind::Marble => {
                let t = q.x * 0.7 + q.y * 0.4 + 3.0 * fbm(q * 0.6, seed, 5);
                let vein = (1.0 - (t * std::f32::consts::PI).sin().abs()).powf(6.0);
                c * (1.0 - 0.55 * vein)
            }
            MaterialKind::Metal => {
                // Brushed: fine streaks along x.
                let streak = fbm(Vec3::new(q.x * 0.2, q.y * 12.0, q.z * 12.0), seed, 3);
                c * (0.9 + 0.15 * streak)
            }
            MaterialKind::Plastic => c * (0.97 + 0.05 * fbm(q * 2.0, seed, 2)),
            MaterialKind::Fabric => {
                let weave = 0.5 + 0.25 * ((q.x * 20.0).sin() + (q.y * 20.0 + q.z * 20.0).sin());
                c * (0.85 + 0.2 * weave) * (0.95 + 0.08 * fbm(q, seed, 2))
            }
            MaterialKind::Stone => c * (0.75 + 0.45 * fbm(q * 1.5, seed, 5)),
            MaterialKind::Brick => {
                // Running bond on y rows; mortar lines are light grey.
                let (bw, bh, m) = (2.0f32, 0.9f32, 0.08f32);
                let row = (q.y / bh).floor();
                let offset = if row.rem_euclid(2.0) == 0.0 { 0.0 } else { 0.5 * bw };
                let u = (q.x + q.z + offset).rem_euclid(bw) / bw;
                let v = q.y.rem_euclid(bh) / bh;
                if u < m / bw || v < m / bh {
                    Vec3::splat(0.7)
                } else {
                    c * (0.8 + 0.35 * hash_noise(Vec3::new(((q.x + q.z + offset) / bw).floor(), row, 0.0), seed))
                        * (0.92 + 0.12 * fbm(q * 2.0, seed + 2, 2))
                }
            }
            MaterialKind::Leather => c * (0.85 + 0.25 * cellular(q * 3.0, seed)),
            MaterialKind::Ceramic => c * (0.98 + 0.03 * fbm(q, seed, 2)),
            MaterialKind::Rubber => c * (0.95 + 0.08 * fbm(q * 4.0, seed, 2)),
        };
        [out.x.clamp(0.0, 1.0), out.y.clamp(0.0, 1.0), out.z.clamp(0.0, 1.0)]
    }
}

fn hash(ix: i32, iy: i32, iz: i32, seed: u32) -> u32 {
    let mut h = (ix as u32).wrapping_mul(0x8da6_b343)
        ^ (iy as u32).wrapping_mul(0xd816_3841)
        ^ (iz as u32).wrapping_mul(0xcb1a_b31f)
        ^ seed.wrapping_mul(0x9e37_79b9);
    h ^= h >> 13;
    h = h.wrapping_mul(0x5bd1_e995);
    h ^ (h >> 15)
}

/// Hash of the integer cell of `p`, in 0..1.
fn hash_noise(p: Vec3, seed: u32) -> f32 {
    (hash(p.x as i32, p.y as i32, p.z as i32, seed) & 0xffff) as f32 / 65535.0
}

/// Trilinear value noise in 0..1 (smoothstep-interpolated lattice hashes).
pub fn value_noise(p: Vec3, seed: u32) -> f32 {
    let f = p.floor();
    let t = p - f;
    let s = t * t * (Vec3::splat(3.0) - 2.0 * t);
    let (x, y, z) = (f.x as i32, f.y as i32, f.z as i32);
    let v = |dx: i32, dy: i32, dz: i32| (hash(x + dx, y + dy, z + dz, seed) & 0xffff) as f32 / 65535.0;
    let lerp = |a: f32, b: f32, t: f32| a + (b - a) * t;
    let x00 = lerp(v(0, 0, 0), v(1, 0, 0), s.x);
    let x10 = lerp(v(0, 1, 0), v(1, 1, 0), s.x);
    let x01 = lerp(v(0, 0, 1), v(1, 0, 1), s.x);
    let x11 = lerp(v(0, 1, 1), v(1, 1, 1), s.x);
    lerp(lerp(x00, x10, s.y), lerp(x01, x11, s.y), s.z)
}

/// Fractal sum of `octaves` value-noise octaves, in 0..1.
pub fn fbm(p: Vec3, seed: u32, octaves: u32) -> f32 {
    let (mut sum, mut amp, mut norm, mut q) = (0.0, 0.5, 0.0, p);
    for o in 0..octaves {
        sum += amp * value_noise(q, seed.wrapping_add(o * 7919));
        norm += amp;
        amp *= 0.5;
        q *= 2.03;
    }
    sum / norm
}

/// Distance to the nearest jittered lattice point (Worley noise), clamped to 0..1.
fn cellular(p: Vec3, seed: u32) -> f32 {
    let f = p.floor();
    let mut best = f32::INFINITY;
    for dz in -1..=1 {
        for dy in -1..=1 {
            for dx in -1..=1 {
                let cell = f + Vec3::new(dx as f32, dy as f32, dz as f32);
                let (x, y, z) = (cell.x as i32, cell.y as i32, cell.z as i32);
                let j = Vec3::new(
                    (hash(x, y, z, seed) & 0xffff) as f32 / 65535.0,
                    (hash(x, y, z, seed + 1) & 0xffff) as f32 / 65535.0,
                    (hash(x, y, z, seed + 2) & 0xffff) as f32 / 65535.0,
                );
                best = best.min((cell + j - p).length());
            }
        }
    }
    best.min(1.0)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn prompt_words_pick_material_colour_and_pbr() {
        let m = ProceduralMaterial::from_prompt("Shiny blue METAL teapot", 1.0);
        assert_eq!(m.kind, MaterialKind::Metal);
        assert_eq!(m.metallic, 1.0);
        assert!((m.roughness - 0.12).abs() < 1e-6);
        assert!(m.color[2] > m.color[0]);
        let w = ProceduralMaterial::from_prompt("light wooden table", 1.0);
        assert_eq!(w.kind, MaterialKind::Wood);
        assert!(w.color[0] > 0.55 && w.metallic == 0.0);
        let d = ProceduralMaterial::from_prompt("dark green fabric", 1.0);
        assert_eq!(d.kind, MaterialKind::Fabric);
        assert!(d.roughness > 0.9 && d.color[1] < 0.6 * 0.56);
        assert_eq!(ProceduralMaterial::from_prompt("something", 1.0).kind, MaterialKind::Plastic);
    }

    #[test]
    fn noise_is_continuous_and_in_range() {
        for i in 0..200 {
            let p = Vec3::new(i as f32 * 0.137, i as f32 * 0.071 - 3.0, 1.5 - i as f32 * 0.05);
            let a = value_noise(p, 3);
            let b = value_noise(p + Vec3::splat(1e-3), 3);
            assert!((0.0..=1.0).contains(&a));
            assert!((a - b).abs() < 0.02);
        }
    }
}
