// Confidence-weighted back-projection into UV space (paper Sec. 3.3). Two stages:
// 1. vs_main/fs_main rasterise the mesh in UV space: each texel of the atlas gets the surface
//    point and normal it shows (texel (x, y) samples UV ((x + 0.5) / W, (y + 0.5) / H)).
// 2. cs_backproject, one invocation per texel, gathers every view that sees the texel's point
//    (depth test against the view's depth map, no depth edge): confidence = weight * cos(angle
//    between the normal and the direction to the camera), zero beyond the maximum angle; the
//    texel's colour is sum(colour x confidence) / sum(confidence).
// The CPU reference is zeroscene_core::backproject (rasterize_uv_atlas, backproject); every
// step below follows it, including the rounding (nearest pixel = floor(p + 0.5)).

struct AtlasVertexInput {
    @location(0) position_in_object: vec3<f32>,
    @location(1) normal_in_object: vec3<f32>,
    @location(2) uv: vec2<f32>,
};

struct AtlasVertexOutput {
    @builtin(position) clip: vec4<f32>,
    @location(0) position_in_object: vec3<f32>,
    @location(1) normal_in_object: vec3<f32>,
};

@vertex
fn vs_main(in: AtlasVertexInput) -> AtlasVertexOutput {
    var out: AtlasVertexOutput;
    // UV (v down) -> NDC (y up); w = 1 so interpolation is affine in UV space.
    out.clip = vec4<f32>(2.0 * in.uv.x - 1.0, 1.0 - 2.0 * in.uv.y, 0.5, 1.0);
    out.position_in_object = in.position_in_object;
    out.normal_in_object = in.normal_in_object;
    return out;
}

struct AtlasTargets {
    // xyz: object-space position, w: 1 where a triangle covers the texel.
    @location(0) position: vec4<f32>,
    @location(1) normal: vec4<f32>,
};

@fragment
fn fs_main(in: AtlasVertexOutput) -> AtlasTargets {
    var out: AtlasTargets;
    out.position = vec4<f32>(in.position_in_object, 1.0);
    let l = length(in.normal_in_object);
    var n = vec3<f32>(0.0);
    if (l > 0.0) {
        n = in.normal_in_object / l;
    }
    out.normal = vec4<f32>(n, 0.0);
    return out;
}

// Twin: gpu_types::BackprojectViewGpu (112 bytes).
struct BackprojectView {
    camera_from_object: mat4x4<f32>,
    // fx, fy, cx, cy (pixels, OpenCV: pixel centres at integers).
    intrinsics: vec4<f32>,
    // xyz: camera position in the object frame, w: the view's weight.
    camera_position_weight: vec4<f32>,
    // x: width, y: height, z: near distance, w: unused.
    size_near: vec4<f32>,
};

// Twin: gpu_types::BackprojectParamsGpu (32 bytes).
struct BackprojectParams {
    // x: texture width, y: texture height, z: number of views, w: unused.
    sizes: vec4<u32>,
    // x: cos(maximum angle), y: depth tolerance (pixel footprints), zw: unused.
    thresholds: vec4<f32>,
};

@group(0) @binding(0) var<uniform> params: BackprojectParams;
@group(0) @binding(1) var<storage, read> views: array<BackprojectView>;
@group(0) @binding(2) var atlas_position: texture_2d<f32>;
@group(0) @binding(3) var atlas_normal: texture_2d<f32>;
// Per view (array layer): condition position/depth (depth in w), depth edges, photographed colour.
@group(0) @binding(4) var view_position_depth: texture_2d_array<f32>;
@group(0) @binding(5) var view_edge: texture_2d_array<f32>;
@group(0) @binding(6) var view_color: texture_2d_array<f32>;
@group(0) @binding(7) var<storage, read_write> out_color: array<vec4<f32>>;
@group(0) @binding(8) var<storage, read_write> out_confidence: array<f32>;

fn load_color(x: i32, y: i32, layer: u32) -> vec4<f32> {
    return textureLoad(view_color, vec2<i32>(x, y), i32(layer), 0);
}

@compute @workgroup_size(8, 8, 1)
fn cs_backproject(@builtin(global_invocation_id) id: vec3<u32>) {
    let w = params.sizes.x;
    let h = params.sizes.y;
    if (id.x >= w || id.y >= h) {
        return;
    }
    let i = id.y * w + id.x;
    let texel = textureLoad(atlas_position, vec2<i32>(id.xy), 0);
    if (texel.w < 0.5) {
        out_color[i] = vec4<f32>(0.0);
        out_confidence[i] = 0.0;
        return;
    }
    let p = texel.xyz;
    let n = textureLoad(atlas_normal, vec2<i32>(id.xy), 0).xyz;
    var sum = vec4<f32>(0.0);
    var total = 0.0;
    for (var k = 0u; k < params.sizes.z; k++) {
        let v = views[k];
        let d_cam = v.camera_position_weight.xyz - p;
        let len = length(d_cam);
        var to_cam = vec3<f32>(0.0);
        if (len > 0.0) {
            to_cam = d_cam / len;
        }
        let c = dot(n, to_cam);
        if (!(c >= params.thresholds.x && c > 0.0)) {
            continue;
        }
        let conf = c * v.camera_position_weight.w;
        if (conf <= 0.0) {
            continue;
        }
        let q = (v.camera_from_object * vec4<f32>(p, 1.0)).xyz;
        if (q.z <= v.size_near.z) {
            continue;
        }
        let px = vec2<f32>(v.intrinsics.x * q.x / q.z + v.intrinsics.z, v.intrinsics.y * q.y / q.z + v.intrinsics.w);
        let r = floor(px + vec2<f32>(0.5));
        if (r.x < 0.0 || r.y < 0.0 || r.x >= v.size_near.x || r.y >= v.size_near.y) {
            continue;
        }
        let ri = vec2<i32>(r);
        let d = textureLoad(view_position_depth, ri, i32(k), 0).w;
        let e = textureLoad(view_edge, ri, i32(k), 0).x;
        // Depth tolerance: thresholds.y pixel footprints (q.z / fx), widened by (1 + tan(angle)).
        let tan_angle = sqrt(max(1.0 - c * c, 0.0)) / c;
        let tolerance = params.thresholds.y * (q.z / v.intrinsics.x) * (1.0 + tan_angle);
        if (d <= 0.0 || e > 0.5 || q.z - d > tolerance) {
            continue;
        }
        // Bilinear colour at px (pixel centres at integers), clamped to the image.
        let pc = clamp(px, vec2<f32>(0.0), vec2<f32>(v.size_near.x - 1.0, v.size_near.y - 1.0));
        let x0 = min(i32(floor(pc.x)), i32(v.size_near.x) - 1);
        let y0 = min(i32(floor(pc.y)), i32(v.size_near.y) - 1);
        let x1 = min(x0 + 1, i32(v.size_near.x) - 1);
        let y1 = min(y0 + 1, i32(v.size_near.y) - 1);
        let f = pc - vec2<f32>(f32(x0), f32(y0));
        let top = load_color(x0, y0, k) * (1.0 - f.x) + load_color(x1, y0, k) * f.x;
        let bottom = load_color(x0, y1, k) * (1.0 - f.x) + load_color(x1, y1, k) * f.x;
        sum += (top * (1.0 - f.y) + bottom * f.y) * conf;
        total += conf;
    }
    if (total > 0.0) {
        out_color[i] = sum / total;
        out_confidence[i] = total;
    } else {
        out_color[i] = vec4<f32>(0.0);
        out_confidence[i] = 0.0;
    }
}
