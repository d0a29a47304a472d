// Structs shared by every pipeline. The registry in shared/gpu/src/shaders.rs prepends this file
// to each pipeline's source; each struct has a #[repr(C)] twin in shared/gpu/src/gpu_types.rs
// whose size is asserted there.

// Twin: gpu_types::CameraUniform (144 bytes).
struct Camera {
    clip_from_world: mat4x4<f32>,
    // xyz: camera position in world, w: unused.
    position_in_world: vec4<f32>,
    // xyz: unit direction from the surface towards the light, w: unused.
    light_direction_in_world: vec4<f32>,
    // rgb: light colour, a: intensity.
    light_color: vec4<f32>,
    // Hemisphere ambient: sky colour (normal up), rgb + intensity in a.
    ambient_sky: vec4<f32>,
    // Hemisphere ambient: ground colour (normal down), rgb + intensity in a.
    ambient_ground: vec4<f32>,
};

// Twin: gpu_types::MaterialUniform (48 bytes).
struct Material {
    // Linear RGBA (glTF baseColorFactor).
    base_color_factor: vec4<f32>,
    metallic_factor: f32,
    roughness_factor: f32,
    // 1 when the base colour texture is real, 0 when the bound texture is the 1x1 white default.
    has_base_color_texture: u32,
    // 1 to light back faces with the flipped normal (glTF doubleSided).
    double_sided: u32,
    // 1 when the normal texture is real, 0 when the bound texture is the flat 1x1 default.
    has_normal_texture: u32,
    // glTF normalTexture.scale (scales X and Y of the decoded tangent-space normal).
    normal_scale: f32,
    // Explicit padding to the struct's 16-byte alignment (the Rust twin spells it out too).
    padding_0: u32,
    padding_1: u32,
};
