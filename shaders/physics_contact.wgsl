// Contact metrics of the physics-aware correction (issue 16) on the GPU. The CPU reference is
// zeroscene_core::physics::settle::ContactProblem (`support_lows`, `pair_gaps`); every formula
// below follows it, in f32. Dispatches:
//   cs_pair_axes    (x: axis of a pair, y: pair) the gap of two convex hulls along one face
//                   normal of either: max(b0 - a1, a0 - b1) of their extents along it.
//   cs_pair_reduce  (x: pair) the pair's gap: the largest over its axes (`hull_gap`: positive
//                   when apart, minus the smallest separating push when they overlap).
//   cs_support_lows (x: body) the height above its support of its lowest mesh vertex and of
//                   its lowest collider vertex (a plane: signed distance over cos of the plane's
//                   tilt to gravity; an object: up . v minus the supporting collider's top).
// "No value" is written as NONE (the CPU reads values >= 1e38 as +infinity).

struct ContactParams {
    // Unit gravity, scene frame; w unused.
    down: vec4<f32>,
    // Bodies, pairs, unused x2.
    counts: vec4<u32>,
}

struct ContactBody {
    mesh_offset: u32,
    mesh_count: u32,
    hull_offset: u32,
    hull_count: u32,
    normal_offset: u32,
    normal_count: u32,
    // 0 none, 1 plane, 2 object.
    support_kind: u32,
    support_index: u32,
}

struct ContactPair {
    i: u32,
    j: u32,
    axis_offset: u32,
    axis_count: u32,
}

const NONE: f32 = 3.0e38;

@group(0) @binding(0) var<uniform> params: ContactParams;
// Mesh vertices and collider vertices of every body (xyz; w unused), at the bodies' offsets.
@group(0) @binding(1) var<storage, read> points: array<vec4<f32>>;
// Collider face normals (xyz) of every body.
@group(0) @binding(2) var<storage, read> normals: array<vec4<f32>>;
@group(0) @binding(3) var<storage, read> bodies: array<ContactBody>;
// Support planes: unit normal (xyz) and offset (w), n . p + w = signed distance.
@group(0) @binding(4) var<storage, read> planes: array<vec4<f32>>;
@group(0) @binding(5) var<storage, read> pairs: array<ContactPair>;
@group(0) @binding(6) var<storage, read_write> axis_gaps: array<f32>;
@group(0) @binding(7) var<storage, read_write> pair_gaps: array<f32>;
// Per body: lowest mesh vertex, lowest collider vertex above the support.
@group(0) @binding(8) var<storage, read_write> lows: array<vec2<f32>>;

fn extent(offset: u32, count: u32, n: vec3<f32>) -> vec2<f32> {
    var lo = NONE;
    var hi = -NONE;
    for (var k = 0u; k < count; k++) {
        let t = dot(n, points[offset + k].xyz);
        lo = min(lo, t);
        hi = max(hi, t);
    }
    return vec2<f32>(lo, hi);
}

@compute @workgroup_size(64)
fn cs_pair_axes(@builtin(global_invocation_id) gid: vec3<u32>) {
    let p = gid.y;
    if (p >= params.counts.y) {
        return;
    }
    let pair = pairs[p];
    if (gid.x >= pair.axis_count) {
        return;
    }
    let a = bodies[pair.i];
    let b = bodies[pair.j];
    var n: vec3<f32>;
    if (gid.x < a.normal_count) {
        n = normals[a.normal_offset + gid.x].xyz;
    } else {
        n = normals[b.normal_offset + gid.x - a.normal_count].xyz;
    }
    let ea = extent(a.hull_offset, a.hull_count, n);
    let eb = extent(b.hull_offset, b.hull_count, n);
    axis_gaps[pair.axis_offset + gid.x] = max(eb.x - ea.y, ea.x - eb.y);
}

@compute @workgroup_size(64)
fn cs_pair_reduce(@builtin(global_invocation_id) gid: vec3<u32>) {
    let p = gid.x;
    if (p >= params.counts.y) {
        return;
    }
    let pair = pairs[p];
    var best = -NONE;
    for (var k = 0u; k < pair.axis_count; k++) {
        best = max(best, axis_gaps[pair.axis_offset + k]);
    }
    pair_gaps[p] = best;
}

// Lowest height above the support of `count` points at `offset`.
fn lowest(offset: u32, count: u32, body: ContactBody, up: vec3<f32>) -> f32 {
    var low = NONE;
    if (body.support_kind == 1u) {
        let pl = planes[body.support_index];
        let den = dot(pl.xyz, up);
        if (abs(den) < 1e-6) {
            return NONE;
        }
        for (var k = 0u; k < count; k++) {
            let v = points[offset + k].xyz;
            // v + t up lies on the plane: t = -(n . v + w) / den; the height is -t.
            let t = -(dot(pl.xyz, v) + pl.w) / den;
            let h = dot(up, v) + t;
            low = min(low, dot(up, v) - h);
        }
    } else if (body.support_kind == 2u) {
        let s = bodies[body.support_index];
        if (s.hull_count == 0u) {
            return NONE;
        }
        let top = extent(s.hull_offset, s.hull_count, up).y;
        for (var k = 0u; k < count; k++) {
            low = min(low, dot(up, points[offset + k].xyz) - top);
        }
    }
    return low;
}

@compute @workgroup_size(64)
fn cs_support_lows(@builtin(global_invocation_id) gid: vec3<u32>) {
    let i = gid.x;
    if (i >= params.counts.x) {
        return;
    }
    let body = bodies[i];
    let up = -params.down.xyz;
    if (body.support_kind == 0u || body.hull_count == 0u) {
        lows[i] = vec2<f32>(NONE, NONE);
        return;
    }
    lows[i] = vec2<f32>(lowest(body.mesh_offset, body.mesh_count, body, up), lowest(body.hull_offset, body.hull_count, body, up));
}
