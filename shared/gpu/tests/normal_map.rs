//! Tangent-space normal maps in the lit pipeline (glTF 2.0 convention), on the native adapter
//! (lavapipe without a GPU): a flat, UV-mapped quad facing an orthographic camera is drawn with
//! a uniform normal map that encodes a tilted normal, and the centre pixel is compared with a
//! CPU evaluation of `shaders/mesh.wgsl`'s shading (Lambert diffuse + GGX specular + the
//! environment light) at the normal the map should produce: +X of the map along +u, +Y along
//! "up in the image" (decreasing glTF v), rotated with the instance. The flat map changes
//! nothing. A polished metal reflects the environment (sky above, ground below).
//!
//! Tolerance: 2 levels of the 8-bit target per channel. Rasterisation of the quad is exact, the
//! sampled texel is uniform, and the CPU reference decodes the same 8-bit texel, so the only
//! differences are f32 rounding in the shader and the target's quantisation (< 1 level). A
//! wrong frame (inverted bitangent, say) moves the pixel by tens of levels.

#![allow(clippy::expect_used, clippy::unwrap_used)] // test code: a failed expectation is the failure report

use std::f32::consts::{FRAC_PI_2, PI};

use glam::{Mat3, Mat4, Vec2, Vec3};
use zeroscene_core::geom::mesh::{Mesh, PbrMaterial, Rgba8Image};
use zeroscene_gpu::context::GpuContext;
use zeroscene_gpu::offscreen::{OffscreenTarget, OFFSCREEN_FORMAT};
use zeroscene_gpu::renderer::{FrameSettings, Lighting, MeshDraw, Renderer, ViewCamera, FLAT_NORMAL_RGBA8};

const SIZE: u32 = 64;
/// Half extent of the orthographic view (world units); the quad spans [-1, 1]^2.
const HALF_VIEW: f32 = 1.5;
const EYE: Vec3 = Vec3::new(0.0, 0.0, 2.0);
const BASE: f32 = 0.5;
const ROUGHNESS: f32 = 1.0;
const TOLERANCE: i32 = 2;

fn lighting() -> Lighting {
    Lighting { light_direction_in_world: Vec3::new(0.5, 0.45, 0.74), ..Lighting::default() }
}

/// A quad in the xy plane facing +z, image upright: u along +x, glTF v (down) along -y.
fn quad(normal_texture: Option<Rgba8Image>) -> Mesh {
    Mesh {
        positions: vec![
            Vec3::new(-1.0, -1.0, 0.0),
            Vec3::new(1.0, -1.0, 0.0),
            Vec3::new(1.0, 1.0, 0.0),
            Vec3::new(-1.0, 1.0, 0.0),
        ],
        normals: vec![Vec3::Z; 4],
        uvs: vec![Vec2::new(0.0, 1.0), Vec2::new(1.0, 1.0), Vec2::new(1.0, 0.0), Vec2::new(0.0, 0.0)],
        colors: Vec::new(),
        indices: vec![0, 1, 2, 0, 2, 3],
        material: PbrMaterial {
            base_color_factor: [BASE, BASE, BASE, 1.0],
            metallic_factor: 0.0,
            roughness_factor: ROUGHNESS,
            normal_texture,
            ..PbrMaterial::default()
        },
    }
}

/// A uniform 4x4 normal map holding the tangent-space normal `n` (8-bit, glTF encoding).
fn normal_map(n: Vec3) -> Rgba8Image {
    let n = n.normalize();
    let enc = |c: f32| ((c * 0.5 + 0.5) * 255.0).round() as u8;
    Rgba8Image::new(4, 4, [enc(n.x), enc(n.y), enc(n.z), 255])
}

/// The tangent-space normal a texel decodes to (what the shader sees), normalised.
fn decode(texel: [u8; 4]) -> Vec3 {
    (Vec3::new(f32::from(texel[0]), f32::from(texel[1]), f32::from(texel[2])) / 255.0 * 2.0 - Vec3::ONE).normalize()
}

fn srgb_from_linear(c: f32) -> f32 {
    if c <= 0.003_130_8 {
        c * 12.92
    } else {
        1.055 * c.powf(1.0 / 2.4) - 0.055
    }
}

/// `fs_main` of `shaders/mesh.wgsl` for a grey dielectric (metallic 0) at world normal `n`.
fn shade_like_mesh_wgsl(n: Vec3, p: Vec3, lighting: &Lighting) -> [u8; 4] {
    shade_material_like_mesh_wgsl(n, p, lighting, BASE, 0.0, ROUGHNESS)
}

/// `fs_main` of `shaders/mesh.wgsl` for a grey material (`base` in all channels) at world
/// normal `n`: direct light (Lambert + GGX) and the environment light (sky/ground irradiance,
/// roughness-blurred mirror reflection, split-sum environment BRDF).
fn shade_material_like_mesh_wgsl(
    n: Vec3,
    p: Vec3,
    lighting: &Lighting,
    base: f32,
    metallic: f32,
    roughness: f32,
) -> [u8; 4] {
    let roughness = roughness.clamp(0.04, 1.0);
    let v = (EYE - p).normalize();
    let l = lighting.light_direction_in_world.normalize();
    let h = (v + l).normalize();
    let n_dot_l = n.dot(l).max(0.0);
    let n_dot_v = n.dot(v).max(1e-4);
    let n_dot_h = n.dot(h).max(0.0);
    let v_dot_h = v.dot(h).max(0.0);
    let f0 = 0.04 + (base - 0.04) * metallic;
    let fresnel = f0 + (1.0 - f0) * (1.0 - v_dot_h).powi(5);
    let alpha2 = (roughness * roughness).powi(2);
    let d_denom = n_dot_h * n_dot_h * (alpha2 - 1.0) + 1.0;
    let distribution = alpha2 / (PI * d_denom * d_denom);
    let k = (roughness + 1.0).powi(2) / 8.0;
    let visibility = 1.0 / ((n_dot_l * (1.0 - k) + k) * (n_dot_v * (1.0 - k) + k) * 4.0);
    let specular = distribution * visibility * fresnel;
    let diffuse = (1.0 - fresnel) * (1.0 - metallic) * base / PI;
    let radiance = lighting.light_color * lighting.light_intensity;
    let direct = radiance * (diffuse + specular) * n_dot_l;
    // The environment light.
    let ground = lighting.ambient_ground * lighting.ambient_intensity;
    let sky = lighting.ambient_sky * lighting.ambient_intensity;
    let irradiance = ground.lerp(sky, 0.5 * (n.y + 1.0));
    let r = -v - 2.0 * n.dot(-v) * n;
    let smoothstep = |e0: f32, e1: f32, x: f32| {
        let t = ((x - e0) / (e1 - e0)).clamp(0.0, 1.0);
        t * t * (3.0 - 2.0 * t)
    };
    let sharp = ground.lerp(sky, smoothstep(-0.15, 0.15, r.y));
    let blurred = ground.lerp(sky, 0.5 * (r.y + 1.0));
    let env_specular = sharp.lerp(blurred, roughness);
    let env_brdf = {
        let (c0, c1) = ([-1.0f32, -0.0275, -0.572, 0.022], [1.0f32, 0.0425, 1.04, -0.04]);
        let rr: Vec<f32> = (0..4).map(|i| roughness * c0[i] + c1[i]).collect();
        let a004 = (rr[0] * rr[0]).min((-9.28 * n_dot_v).exp2()) * rr[0] + rr[1];
        f0 * (-1.04 * a004 + rr[2]) + (1.04 * a004 + rr[3])
    };
    let ambient = irradiance * base * (1.0 - env_brdf) * (1.0 - metallic) + env_specular * env_brdf;
    let c = (direct + ambient).clamp(Vec3::ZERO, Vec3::ONE);
    let q = |x: f32| (srgb_from_linear(x) * 255.0).round() as u8;
    [q(c.x), q(c.y), q(c.z), 255]
}

/// World position of the centre of pixel `(x, y)` on the quad's plane (z = 0).
fn pixel_on_plane(x: u32, y: u32) -> Vec3 {
    let s = |i: u32| ((i as f32 + 0.5) / SIZE as f32 * 2.0 - 1.0) * HALF_VIEW;
    Vec3::new(s(x), -s(y), 0.0)
}

struct Rig {
    gpu: GpuContext,
    renderer: Renderer,
    target: OffscreenTarget,
}

impl Rig {
    fn new() -> Self {
        let gpu =
            pollster::block_on(GpuContext::new_headless()).expect("a wgpu adapter (lavapipe: mesa-vulkan-drivers)");
        let renderer = Renderer::new(&gpu.device, &gpu.queue, OFFSCREEN_FORMAT);
        let target = OffscreenTarget::new(&gpu.device, SIZE, SIZE).expect("target");
        Self { gpu, renderer, target }
    }

    fn render(&mut self, mesh: &Mesh, world_from_object: Mat4) -> Rgba8Image {
        self.render_lit(mesh, world_from_object, lighting())
    }

    fn render_lit(&mut self, mesh: &Mesh, world_from_object: Mat4, lighting: Lighting) -> Rgba8Image {
        self.renderer.clear_meshes();
        let id = self.renderer.upload_mesh(mesh).expect("upload");
        let view = ViewCamera {
            clip_from_world: Mat4::orthographic_rh(-HALF_VIEW, HALF_VIEW, -HALF_VIEW, HALF_VIEW, 0.5, 4.0)
                * Mat4::look_at_rh(EYE, Vec3::ZERO, Vec3::Y),
            position_in_world: EYE,
        };
        let settings = FrameSettings { lighting, ..FrameSettings::default() };
        let draws = [MeshDraw { mesh: id, world_from_object: vec![world_from_object] }];
        self.renderer.render_view(&self.target.view, SIZE, SIZE, &view, &draws, &settings).expect("render");
        self.target.read_rgba8(&self.gpu.device, &self.gpu.queue).expect("read back")
    }
}

fn max_channel_difference(a: [u8; 4], b: [u8; 4]) -> i32 {
    (0..3).map(|k| (i32::from(a[k]) - i32::from(b[k])).abs()).max().unwrap_or(0)
}

#[test]
fn tilted_normal_map_shades_as_the_cpu_reference_of_its_tangent_frame() {
    let mut rig = Rig::new();
    let (cx, cy) = (SIZE / 2, SIZE / 2);
    let p = pixel_on_plane(cx, cy);
    let flat = rig.render(&quad(None), Mat4::IDENTITY).get(cx, cy);
    let flat_expected = shade_like_mesh_wgsl(Vec3::Z, p, &lighting());
    assert!(max_channel_difference(flat, flat_expected) <= TOLERANCE, "no map: {flat:?}, CPU {flat_expected:?}");

    // (tangent-space normal, instance rotation about the view axis)
    let cases = [
        // Tilted towards +u (world +x).
        (Vec3::new(0.7, 0.0, 0.714), 0.0),
        // Tilted towards image up (world +y): checks the handedness of the bitangent.
        (Vec3::new(0.0, 0.7, 0.714), 0.0),
        // Both, and away from the light.
        (Vec3::new(-0.5, -0.4, 0.77), 0.0),
        // The same +u tilt on a quad turned by 90 degrees: +u is world +y now, image up -x.
        (Vec3::new(0.7, 0.0, 0.714), FRAC_PI_2),
        (Vec3::new(0.0, 0.7, 0.714), FRAC_PI_2),
    ];
    for (n_tangent, angle) in cases {
        let map = normal_map(n_tangent);
        let texel = map.get(0, 0);
        let world_from_object = Mat4::from_rotation_z(angle);
        let frame = Mat3::from_rotation_z(angle);
        let (t, b) = (frame * Vec3::X, frame * Vec3::Y);
        let m = decode(texel);
        let n_world = (t * m.x + b * m.y + Vec3::Z * m.z).normalize();
        let got = rig.render(&quad(Some(map)), world_from_object).get(cx, cy);
        let expected = shade_like_mesh_wgsl(n_world, p, &lighting());
        eprintln!("normal {n_tangent}, rotation {angle}: GPU {got:?}, CPU {expected:?}, no map {flat:?}");
        assert!(
            max_channel_difference(got, expected) <= TOLERANCE,
            "normal {n_tangent} (texel {texel:?}), rotation {angle}: GPU {got:?}, CPU {expected:?} (world normal {n_world})"
        );
        // The map really changed the shading, by more than the tolerance.
        assert!(max_channel_difference(got, flat) > 5 * TOLERANCE, "normal {n_tangent}: {got:?} vs flat {flat:?}");
        // A normal tilted towards the light is lit more (the Lambert term), away from it less.
        let l = lighting().light_direction_in_world.normalize();
        let brighter = n_world.dot(l) > Vec3::Z.dot(l);
        assert_eq!(got[0] > flat[0], brighter, "normal {n_world}: {got:?} vs flat {flat:?}");
    }
}

#[test]
fn flat_normal_map_changes_nothing() {
    let mut rig = Rig::new();
    for angle in [0.0, 0.7] {
        let world_from_object = Mat4::from_rotation_z(angle) * Mat4::from_rotation_x(-0.5);
        let without = rig.render(&quad(None), world_from_object);
        let flat = rig.render(&quad(Some(Rgba8Image::new(8, 8, FLAT_NORMAL_RGBA8))), world_from_object);
        let worst =
            without.pixels.iter().zip(&flat.pixels).map(|(&a, &b)| max_channel_difference(a, b)).max().unwrap_or(0);
        assert!(worst <= TOLERANCE, "rotation {angle}: the flat map moved a pixel by {worst} levels");
        // The quad is in view (the comparison is not between two empty images).
        let clear = without.get(0, 0);
        assert!(without.pixels.iter().filter(|&&p| p != clear).count() > (SIZE * SIZE / 4) as usize);
    }
}

#[test]
fn normal_scale_scales_the_tilt_and_a_map_without_uvs_is_ignored() {
    let mut rig = Rig::new();
    let (cx, cy) = (SIZE / 2, SIZE / 2);
    let p = pixel_on_plane(cx, cy);
    let map = normal_map(Vec3::new(0.0, 0.5, 0.866));
    let m = decode(map.get(0, 0));
    let mut mesh = quad(Some(map));
    mesh.material.normal_scale = 0.4;
    let got = rig.render(&mesh, Mat4::IDENTITY).get(cx, cy);
    let n_world = Vec3::new(0.4 * m.x, 0.4 * m.y, m.z).normalize();
    let expected = shade_like_mesh_wgsl(n_world, p, &lighting());
    assert!(max_channel_difference(got, expected) <= TOLERANCE, "scale 0.4: GPU {got:?}, CPU {expected:?}");
    // Without UVs a normal map cannot be placed: the mesh shades as if it had none.
    mesh.uvs.clear();
    let got = rig.render(&mesh, Mat4::IDENTITY).get(cx, cy);
    let expected = shade_like_mesh_wgsl(Vec3::Z, p, &lighting());
    assert!(max_channel_difference(got, expected) <= TOLERANCE, "no UVs: GPU {got:?}, CPU {expected:?}");
}

/// The texture-edit pipeline's own normal map (`estimate_pbr_maps`: luminance as a height field,
/// strength 2 as in `TexturingConfig`) of a bright square on black shows its relief: under a
/// light from +x and +y (world = +u and image up on this quad) the square's left and bottom
/// rims (facing -x, -y) are darker than the flat middle and its right and top rims brighter, each
/// rim as the CPU reference of the map's texel there. Ties the bake's convention to the viewer's.
#[test]
fn a_texture_edits_bump_map_shows_its_relief() {
    use zeroscene_core::texturing::backproject::TexelAtlas;
    use zeroscene_core::texturing::estimate_pbr_maps;
    use zeroscene_core::texturing::materials::ProceduralMaterial;

    const N: u32 = 16;
    let mut albedo = Rgba8Image::new(N, N, [0, 0, 0, 255]);
    for y in 6..10 {
        for x in 6..10 {
            albedo.set(x, y, [255, 255, 255, 255]);
        }
    }
    let texels = (N * N) as usize;
    let atlas = TexelAtlas {
        width: N,
        height: N,
        position: vec![Vec3::ZERO; texels],
        normal: vec![Vec3::Z; texels],
        covered: vec![true; texels],
    };
    let (_, normal) = estimate_pbr_maps(&albedo, &atlas, &ProceduralMaterial::from_prompt("stone", 1.0), 2.0);
    let mut rig = Rig::new();
    let image = rig.render(&quad(Some(normal.clone())), Mat4::IDENTITY);
    // World point -> pixel (orthographic, y up) and the texel of the map there.
    let pixel = |p: Vec2| {
        let s = |c: f32| ((c / HALF_VIEW + 1.0) * 0.5 * SIZE as f32) as u32;
        (s(p.x), SIZE - 1 - s(p.y))
    };
    let texel = |p: Vec2| normal.get(((p.x + 1.0) * 0.5 * N as f32) as u32, ((1.0 - p.y) * 0.5 * N as f32) as u32);
    // The square spans [-0.25, 0.25]^2; its rims' texel pairs straddle x, y = +-0.25. A point
    // just inside the rim band reads one of the pair, which holds the same tilt.
    let centre = Vec2::ZERO;
    let (cx, cy) = pixel(centre);
    let middle = image.get(cx, cy);
    assert!(
        max_channel_difference(middle, shade_like_mesh_wgsl(Vec3::Z, pixel_on_plane(cx, cy), &lighting())) <= TOLERANCE
    );
    for (rim, lit_more) in [
        (Vec2::new(-0.27, 0.0), false),
        (Vec2::new(0.27, 0.0), true),
        (Vec2::new(0.0, -0.27), false),
        (Vec2::new(0.0, 0.27), true),
    ] {
        let (x, y) = pixel(rim);
        let got = image.get(x, y);
        let t = texel(rim);
        let expected = shade_like_mesh_wgsl(decode(t), pixel_on_plane(x, y), &lighting());
        eprintln!("rim {rim} (pixel {x},{y}, texel {t:?}): GPU {got:?}, CPU {expected:?}, middle {middle:?}");
        assert!(t[..2] != [128, 128], "rim {rim}: texel {t:?} is flat");
        assert!(max_channel_difference(got, expected) <= TOLERANCE, "rim {rim}: GPU {got:?}, CPU {expected:?}");
        assert_eq!(got[0] > middle[0] + 5, lit_more, "rim {rim}: {got:?} vs middle {middle:?}");
        assert_eq!(got[0] + 5 < middle[0], !lit_more, "rim {rim}: {got:?} vs middle {middle:?}");
    }
}

/// The environment light on a metal: with the directional light off, a white polished metal
/// shows the environment in its mirror direction (the sky where the reflection points up, the
/// ground where it points down), as the CPU evaluation of the shader says; a grey dielectric
/// under the same light keeps its diffuse look.
#[test]
fn a_metal_reflects_the_environment_in_its_mirror_direction() {
    let mut rig = Rig::new();
    let (cx, cy) = (SIZE / 2, SIZE / 2);
    let p = pixel_on_plane(cx, cy);
    let env_only = Lighting { light_intensity: 0.0, ..lighting() };
    let metal = |normal_texture| {
        let mut m = quad(Some(normal_texture));
        m.material.base_color_factor = [0.95, 0.95, 0.95, 1.0];
        m.material.metallic_factor = 1.0;
        m.material.roughness_factor = 0.2;
        m
    };
    let mut seen = Vec::new();
    // Normals tilted up, not at all, and down (towards image up = world +y).
    for tilt in [0.45f32, 0.0, -0.45] {
        let map = normal_map(Vec3::new(0.0, tilt, 1.0));
        let n_world = decode(map.get(0, 0));
        let got = rig.render_lit(&metal(map), Mat4::IDENTITY, env_only).get(cx, cy);
        let expected = shade_material_like_mesh_wgsl(n_world, p, &env_only, 0.95, 1.0, 0.2);
        eprintln!("metal, normal {n_world}: GPU {got:?}, CPU {expected:?}");
        assert!(
            max_channel_difference(got, expected) <= TOLERANCE,
            "metal, normal {n_world}: GPU {got:?}, CPU {expected:?}"
        );
        seen.push(got);
    }
    let blueness = |c: [u8; 4]| i32::from(c[2]) - i32::from(c[0]);
    // Reflection up: the (blue) sky; down: the (warm) ground.
    assert!(blueness(seen[0]) > 20, "tilted up: {:?}", seen[0]);
    assert!(blueness(seen[2]) < -5, "tilted down: {:?}", seen[2]);
    // A polished metal is not darkened by the missing diffuse term: it is about as bright as the
    // environment it reflects (well above the old hemisphere ambient, base x 0.5).
    let sky = lighting().ambient_sky * lighting().ambient_intensity;
    let dim = (srgb_from_linear(0.5 * 0.95 * sky.z) * 255.0) as u8;
    assert!(seen[0][2] > dim + 20, "tilted up: {:?} vs half the sky {dim}", seen[0]);
}
