// Coloured line list (viewer grid, axes and the gizmo's axis), depth-tested against the meshes.
// Colours are written as given (sRGB-encoded, like the mesh shader's output).
// `common.wgsl` is prepended by the shader registry.

@group(0) @binding(0) var<uniform> camera: Camera;

// Twin: gpu_types::LineVertex (28 bytes).
struct LineInput {
    @location(0) position_in_world: vec3<f32>,
    @location(1) color: vec4<f32>,
};

struct LineOutput {
    @builtin(position) clip_position: vec4<f32>,
    @location(0) color: vec4<f32>,
};

@vertex
fn vs_main(in: LineInput) -> LineOutput {
    var out: LineOutput;
    out.clip_position = camera.clip_from_world * vec4<f32>(in.position_in_world, 1.0);
    out.color = in.color;
    return out;
}

@fragment
fn fs_main(in: LineOutput) -> @location(0) vec4<f32> {
    return in.color;
}
