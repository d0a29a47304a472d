// Geometry-condition maps (paper Sec. 3.3): a mesh seen from one camera of the texturing set
// gives, per pixel, the object-space position and depth, the normal and the UV (render pass
// vs_main/fs_main), then the depth-edge map (compute entry cs_edges). The CPU reference is
// zeroscene_core::backproject::render_conditions; the conventions are documented there.

// Twin: gpu_types::ConditionViewUniform (144 bytes).
struct ConditionView {
    clip_from_object: mat4x4<f32>,
    camera_from_object: mat4x4<f32>,
    // x: width, y: height (pixels), z: depth-edge threshold (fraction of depth), w: unused.
    params: vec4<f32>,
};

@group(0) @binding(0) var<uniform> view: ConditionView;

struct ConditionVertexInput {
    @location(0) position_in_object: vec3<f32>,
    @location(1) normal_in_object: vec3<f32>,
    @location(2) uv: vec2<f32>,
};

struct ConditionVertexOutput {
    @builtin(position) clip: vec4<f32>,
    @location(0) position_in_object: vec3<f32>,
    @location(1) normal_in_object: vec3<f32>,
    @location(2) uv: vec2<f32>,
    // Depth along the optical axis; perspective-correct interpolation makes it exact.
    @location(3) depth: f32,
};

@vertex
fn vs_main(in: ConditionVertexInput) -> ConditionVertexOutput {
    var out: ConditionVertexOutput;
    let p = vec4<f32>(in.position_in_object, 1.0);
    out.clip = view.clip_from_object * p;
    out.position_in_object = in.position_in_object;
    out.normal_in_object = in.normal_in_object;
    out.uv = in.uv;
    out.depth = (view.camera_from_object * p).z;
    return out;
}

struct ConditionTargets {
    // xyz: object-space position, w: depth (0 = empty after the clear).
    @location(0) position_depth: vec4<f32>,
    // xyz: unit normal, w: 1 where covered.
    @location(1) normal: vec4<f32>,
    @location(2) uv: vec2<f32>,
};

@fragment
fn fs_main(in: ConditionVertexOutput) -> ConditionTargets {
    var out: ConditionTargets;
    out.position_depth = vec4<f32>(in.position_in_object, in.depth);
    let l = length(in.normal_in_object);
    var n = vec3<f32>(0.0);
    if (l > 0.0) {
        n = in.normal_in_object / l;
    }
    out.normal = vec4<f32>(n, 1.0);
    out.uv = in.uv;
    return out;
}

@group(0) @binding(1) var position_depth_map: texture_2d<f32>;
@group(0) @binding(2) var edge_map: texture_storage_2d<r32float, write>;

// A covered pixel is an edge when one of its 8 neighbours is empty or differs in depth by more
// than params.z times its depth (same test as zeroscene_core::backproject::depth_edges).
@compute @workgroup_size(8, 8, 1)
fn cs_edges(@builtin(global_invocation_id) id: vec3<u32>) {
    let size = vec2<i32>(i32(view.params.x), i32(view.params.y));
    let xy = vec2<i32>(id.xy);
    if (xy.x >= size.x || xy.y >= size.y) {
        return;
    }
    let d = textureLoad(position_depth_map, xy, 0).w;
    var edge = 0.0;
    if (d > 0.0) {
        for (var dy = -1; dy <= 1; dy++) {
            for (var dx = -1; dx <= 1; dx++) {
                let q = xy + vec2<i32>(dx, dy);
                if ((dx == 0 && dy == 0) || q.x < 0 || q.y < 0 || q.x >= size.x || q.y >= size.y) {
                    continue;
                }
                let dn = textureLoad(position_depth_map, q, 0).w;
                if (dn <= 0.0 || abs(dn - d) > view.params.z * d) {
                    edge = 1.0;
                }
            }
        }
    }
    textureStore(edge_map, xy, vec4<f32>(edge, 0.0, 0.0, 0.0));
}
