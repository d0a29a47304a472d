// Lit mesh pipeline: Lambert diffuse + GGX specular (Smith-Schlick visibility, Schlick Fresnel)
// from one directional light, plus an environment light (a sky/ground environment: diffuse
// irradiance and a roughness-blurred specular reflection with the split-sum environment BRDF).
// glTF metallic-roughness inputs and a tangent-space normal map (glTF 2.0: +X = tangent = +u, +Y = bitangent = up in the image,
// bitangent = cross(normal, tangent.xyz) * tangent.w; per-vertex tangents from
// zeroscene_core::mesh::compute_tangents, the same ones the GLB export writes).
// `common.wgsl` is prepended by the shader registry.

@group(0) @binding(0) var<uniform> camera: Camera;

@group(1) @binding(0) var<uniform> material: Material;
@group(1) @binding(1) var base_color_texture: texture_2d<f32>;
// glTF packing: G = roughness, B = metallic.
@group(1) @binding(2) var metallic_roughness_texture: texture_2d<f32>;
@group(1) @binding(3) var material_sampler: sampler;
// Linear (Rgba8Unorm), RGB = (normal_in_tangent + 1) / 2; a flat 1x1 (128, 128, 255) when the
// material has none (then material.has_normal_texture is 0 and the sample is not used).
@group(1) @binding(4) var normal_texture: texture_2d<f32>;

// Twin: gpu_types::Vertex (32 bytes).
struct VertexInput {
    @location(0) position_in_object: vec3<f32>,
    @location(1) normal_in_object: vec3<f32>,
    @location(2) uv: vec2<f32>,
    // Twin: gpu_types::TANGENT_LAYOUT (its own vertex buffer). xyz: unit tangent (+u), w: +-1.
    @location(11) tangent_in_object: vec4<f32>,
};

// Twin: gpu_types::InstanceRaw (112 bytes).
struct InstanceInput {
    @location(3) world_from_object_0: vec4<f32>,
    @location(4) world_from_object_1: vec4<f32>,
    @location(5) world_from_object_2: vec4<f32>,
    @location(6) world_from_object_3: vec4<f32>,
    @location(7) normal_from_object_0: vec4<f32>,
    @location(8) normal_from_object_1: vec4<f32>,
    @location(9) normal_from_object_2: vec4<f32>,
};

struct VertexOutput {
    @builtin(position) clip_position: vec4<f32>,
    @location(0) position_in_world: vec3<f32>,
    @location(1) normal_in_world: vec3<f32>,
    @location(2) uv: vec2<f32>,
    // xyz: tangent in world (not unit), w: handedness, negated under mirroring instances.
    @location(3) tangent_in_world: vec4<f32>,
};

@vertex
fn vs_main(vertex: VertexInput, instance: InstanceInput) -> VertexOutput {
    let world_from_object = mat4x4<f32>(
        instance.world_from_object_0,
        instance.world_from_object_1,
        instance.world_from_object_2,
        instance.world_from_object_3,
    );
    let normal_from_object = mat3x3<f32>(
        instance.normal_from_object_0.xyz,
        instance.normal_from_object_1.xyz,
        instance.normal_from_object_2.xyz,
    );
    let p_in_world = world_from_object * vec4<f32>(vertex.position_in_object, 1.0);
    var out: VertexOutput;
    out.clip_position = camera.clip_from_world * p_in_world;
    out.position_in_world = p_in_world.xyz;
    out.normal_in_world = normal_from_object * vertex.normal_in_object;
    out.uv = vertex.uv;
    // Tangents are surface directions: they transform with the model matrix itself. A mirroring
    // matrix flips cross(normal, tangent), so the handedness flips with it.
    let linear = mat3x3<f32>(world_from_object[0].xyz, world_from_object[1].xyz, world_from_object[2].xyz);
    let mirrored = select(1.0, -1.0, determinant(linear) < 0.0);
    out.tangent_in_world = vec4<f32>(linear * vertex.tangent_in_object.xyz, vertex.tangent_in_object.w * mirrored);
    return out;
}

const PI: f32 = 3.14159265358979;

fn srgb_from_linear(c: vec3<f32>) -> vec3<f32> {
    let lo = c * 12.92;
    let hi = 1.055 * pow(c, vec3<f32>(1.0 / 2.4)) - 0.055;
    return select(hi, lo, c <= vec3<f32>(0.0031308));
}

// Split-sum environment BRDF, analytic fit (Karis 2014, "Physically Based Shading on Mobile").
fn env_brdf_approx(f0: vec3<f32>, roughness: f32, n_dot_v: f32) -> vec3<f32> {
    let c0 = vec4<f32>(-1.0, -0.0275, -0.572, 0.022);
    let c1 = vec4<f32>(1.0, 0.0425, 1.04, -0.04);
    let r = roughness * c0 + c1;
    let a004 = min(r.x * r.x, exp2(-9.28 * n_dot_v)) * r.x + r.y;
    let ab = vec2<f32>(-1.04, 1.04) * a004 + r.zw;
    return f0 * ab.x + vec3<f32>(ab.y);
}

@fragment
fn fs_main(in: VertexOutput, @builtin(front_facing) front_facing: bool) -> @location(0) vec4<f32> {
    // Textures are bound as *Srgb formats where sRGB, so samples are linear.
    let base_sample = textureSample(base_color_texture, material_sampler, in.uv);
    let mr_sample = textureSample(metallic_roughness_texture, material_sampler, in.uv);
    // Sampled unconditionally (uniform control flow for the implicit derivatives), used only
    // where the material has a map.
    let normal_sample = textureSample(normal_texture, material_sampler, in.uv).xyz;
    let base = material.base_color_factor * base_sample;
    let metallic = clamp(material.metallic_factor * mr_sample.b, 0.0, 1.0);
    let roughness = clamp(material.roughness_factor * mr_sample.g, 0.04, 1.0);

    var n = normalize(in.normal_in_world);
    if (material.has_normal_texture == 1u) {
        // Gram-Schmidt the interpolated tangent against the interpolated normal; a degenerate
        // tangent (parallel to the normal) leaves the geometric normal.
        let t_raw = in.tangent_in_world.xyz - n * dot(n, in.tangent_in_world.xyz);
        if (dot(t_raw, t_raw) > 1e-12) {
            let t = normalize(t_raw);
            let b = cross(n, t) * select(1.0, -1.0, in.tangent_in_world.w < 0.0);
            let m = (normal_sample * 2.0 - vec3<f32>(1.0)) * vec3<f32>(material.normal_scale, material.normal_scale, 1.0);
            let perturbed = t * m.x + b * m.y + n * m.z;
            if (dot(perturbed, perturbed) > 1e-12) {
                n = normalize(perturbed);
            }
        }
    }
    // Back faces of double-sided materials: the whole tangent frame flips (glTF sample viewer).
    if (!front_facing && material.double_sided == 1u) {
        n = -n;
    }
    let v = normalize(camera.position_in_world.xyz - in.position_in_world);
    let l = normalize(camera.light_direction_in_world.xyz);
    let h = normalize(v + l);
    let n_dot_l = max(dot(n, l), 0.0);
    let n_dot_v = max(dot(n, v), 1e-4);
    let n_dot_h = max(dot(n, h), 0.0);
    let v_dot_h = max(dot(v, h), 0.0);

    let f0 = mix(vec3<f32>(0.04), base.rgb, metallic);
    let fresnel = f0 + (vec3<f32>(1.0) - f0) * pow(1.0 - v_dot_h, 5.0);
    let alpha = roughness * roughness;
    let alpha2 = alpha * alpha;
    let d_denom = n_dot_h * n_dot_h * (alpha2 - 1.0) + 1.0;
    let distribution = alpha2 / (PI * d_denom * d_denom);
    let k = (roughness + 1.0) * (roughness + 1.0) / 8.0;
    let visibility = 1.0 / ((n_dot_l * (1.0 - k) + k) * (n_dot_v * (1.0 - k) + k) * 4.0);
    let specular = distribution * visibility * fresnel;
    let diffuse = (vec3<f32>(1.0) - fresnel) * (1.0 - metallic) * base.rgb / PI;

    let radiance = camera.light_color.rgb * camera.light_color.a;
    let direct = (diffuse + specular) * radiance * n_dot_l;
    // Environment light: a sky/ground environment (the hemisphere colours). Diffuse: its
    // irradiance at n. Specular: its radiance in the mirror direction, blurred towards the
    // hemisphere average as roughness grows, weighted by the split-sum environment BRDF
    // (Karis' analytic fit), so metals reflect the environment instead of going dark.
    let sky = camera.ambient_sky.rgb * camera.ambient_sky.a;
    let ground = camera.ambient_ground.rgb * camera.ambient_ground.a;
    let irradiance = mix(ground, sky, 0.5 * (n.y + 1.0));
    let r = reflect(-v, n);
    let sharp = mix(ground, sky, smoothstep(-0.15, 0.15, r.y));
    let blurred = mix(ground, sky, 0.5 * (r.y + 1.0));
    let env_specular = mix(sharp, blurred, roughness);
    let env_brdf = env_brdf_approx(f0, roughness, n_dot_v);
    let ambient = irradiance * base.rgb * (vec3<f32>(1.0) - env_brdf) * (1.0 - metallic) + env_specular * env_brdf;
    let color = direct + ambient;
    // The render target is a non-sRGB format on every platform (browser canvases prefer
    // bgra8unorm), so the shader encodes sRGB itself and output stays identical everywhere.
    return vec4<f32>(srgb_from_linear(clamp(color, vec3<f32>(0.0), vec3<f32>(1.0))), base.a);
}
