// GPU picking: every drawn instance writes its pick id (instance index in the frame + 1; 0 is
// "nothing") into an R32Uint target with the same depth test and culling as the lit pass, so
// the pixel under a click names the asset that is visible there.
// `common.wgsl` is prepended by the shader registry.

@group(0) @binding(0) var<uniform> camera: Camera;

// Twin: the position of gpu_types::Vertex, the world_from_object columns of
// gpu_types::InstanceRaw, and one u32 per instance (the pick id) in vertex buffer 2.
struct PickInput {
    @location(0) position_in_object: vec3<f32>,
    @location(3) world_from_object_0: vec4<f32>,
    @location(4) world_from_object_1: vec4<f32>,
    @location(5) world_from_object_2: vec4<f32>,
    @location(6) world_from_object_3: vec4<f32>,
    @location(10) pick_id: u32,
};

struct PickOutput {
    @builtin(position) clip_position: vec4<f32>,
    @location(0) @interpolate(flat) pick_id: u32,
};

@vertex
fn vs_main(in: PickInput) -> PickOutput {
    let world_from_object = mat4x4<f32>(
        in.world_from_object_0,
        in.world_from_object_1,
        in.world_from_object_2,
        in.world_from_object_3,
    );
    var out: PickOutput;
    out.clip_position = camera.clip_from_world * world_from_object * vec4<f32>(in.position_in_object, 1.0);
    out.pick_id = in.pick_id;
    return out;
}

@fragment
fn fs_main(in: PickOutput) -> @location(0) u32 {
    return in.pick_id;
}
