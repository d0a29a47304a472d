// Layout optimisation on the GPU (paper Sec. 3.1, schedule Sec. 4.1): many problems at once
// (one problem = one instance x one epoch/restart), the whole schedule without a CPU round trip
// per iteration. The CPU reference is zeroscene_core::layout (optimize_layout); every formula
// below follows its `evaluate` and `Adam::step`. Dispatches:
//   cs_transform    (once, before the first iteration) p_i = T + S R x_i, u_i = proj(p_i)
//   then per iteration two dispatches:
//   cs_nearest      one workgroup = 256 queries of one problem, either model points (nearest
//                   target, 3D and 2D) or target points (nearest model point, 3D in the object
//                   frame as the CPU reference, and 2D); each workgroup sums the gradient
//                   contributions of its queries and writes one partial sum.
//   cs_reduce_step  one workgroup per problem: sums the partials, forms the loss and the
//                   parameter gradient, takes the Adam step, advances the problem's iteration
//                   counter (the phase, 3D only before start_2d and 3D + 2D after, comes from
//                   that counter) and poses the model points for the next iteration.
//
// Nearest neighbours are exact brute force. Candidates go through workgroup-shared tiles; each
// thread holds 4 queries (one per vec4 lane) so one tile read serves 4 queries. In the hot loop
// a candidate c is ranked for a query q by |c|^2 - 2 q.c (= |q - c|^2 - |q|^2; 3 FMAs and a
// min per pair in 3D, 2 FMAs and a min in 2D), in a frame centred on the candidates (target
// centroid; the model is already centred), and only the best block of 32 candidates is kept;
// that block is then rescanned with the difference formula |q - c|^2, which gives the reported
// distance and picks the neighbour inside the block (the first of equal ones). Blocks are thus
// ranked up to f32 rounding of the expanded form (about 4e-7 of the squared extent of the
// candidate cloud), like any f32 brute force up to its own rounding.
// Instead of scattering per-point gradients (WGSL has no float atomics), each query's
// contribution to the 7 parameter-gradient sums (dL/dT, torque, dL/dS x S) is summed per
// workgroup and the partial sums per problem.

const WG: u32 = 64u;
// Queries per workgroup (WG threads x 4 lanes).
const QPW: u32 = 256u;
const TILE: u32 = 256u;
const BLK: u32 = 32u;
// The norm given to padding and to model points behind the camera in the 2D candidate tiles.
const FAR: f32 = 1e30;
const HUGE: f32 = 3.4e38;

// Twin: gpu_types::LayoutGlobalsGpu (80 bytes).
struct LayoutGlobals {
    // problems, max model points, max target points, iterations per epoch.
    sizes: vec4<u32>,
    // start of the 2D term, take an Adam step (1) or only evaluate (0), distance kind
    // (0 squared, 1 plain), total number of target points (offset of their 2D block).
    schedule: vec4<u32>,
    // lambda_3d, lambda_2d, minimum depth, unused.
    weights: vec4<f32>,
    // learning rates (translation, rotation, scale), eps.
    adam_lr: vec4<f32>,
    // beta1, beta2, unused x2.
    adam_beta: vec4<f32>,
};

// Twin: gpu_types::LayoutProblemGpu (64 bytes).
struct LayoutProblem {
    // The epoch's base rotation R0 (x, y, z, w).
    base_rotation: vec4<f32>,
    // 2D units: u = kx x / z + ox, v = ky y / z + oy.
    projection: vec4<f32>,
    // model points, target points, first model point, first target point.
    counts: vec4<u32>,
    // S0, scale parameterisation (0 log, 1 linear), unused x2.
    scale: vec4<f32>,
};

// Twin: gpu_types::LayoutStateGpu (144 bytes).
struct LayoutState {
    // translation T, rho.
    t_rho: vec4<f32>,
    // rotation increment w, Adam step count.
    w_step: vec4<f32>,
    m_a: vec4<f32>,
    m_b: vec4<f32>,
    v_a: vec4<f32>,
    v_b: vec4<f32>,
    // loss, CD3D model->target, CD3D target->model, CD2D model->target.
    loss_a: vec4<f32>,
    // CD2D target->model, unused x3.
    loss_b: vec4<f32>,
    // iteration, unused x3.
    counters: vec4<u32>,
};

// Per-point contribution: gradient sums of the 3D and 2D terms and the loss values.
struct Contribution {
    // dL/dp summed (xyz), dL/dp . (p - T) (w).
    g3: vec4<f32>,
    // torque (p - T) x dL/dp (xyz), the point's 3D distance value (w).
    t3: vec4<f32>,
    g2: vec4<f32>,
    // 2D torque, the point's 2D distance value (w).
    t2: vec4<f32>,
    // x: 1 when the point counts in the 2D term, yzw unused.
    extra: vec4<f32>,
};

@group(0) @binding(0) var<uniform> globals: LayoutGlobals;
@group(0) @binding(1) var<storage, read> problems: array<LayoutProblem>;
@group(0) @binding(2) var<storage, read_write> states: array<LayoutState>;
// Model points (object frame, minus their centroid; w = their squared norm), all instances
// concatenated.
@group(0) @binding(3) var<storage, read> model_points: array<vec4<f32>>;
// With T = schedule.w (total number of target points): [0, T) target points (camera frame, xyz);
// [T, 2T) their 2D projections (xy) in the problem's units; [2T, 3T) the target points minus
// their instance's centroid c3 (xyz) and that vector's squared norm (w); [3T, 4T) the 2D
// projections minus their centroid c2 (xy) and its squared norm (z); then per problem b, c3 at
// 4T + 2b and c2 at 4T + 2b + 1. (Merged so that a stage uses at most 8 storage buffers,
// WebGPU's default.)
@group(0) @binding(4) var<storage, read> targets: array<vec4<f32>>;
// Posed model points [b * max_model + i]: xyz, w = 1 when in front of the camera; then (from
// index problems x max_model) their projections (xy).
@group(0) @binding(5) var<storage, read_write> posed: array<vec4<f32>>;
// Partial gradient sums, one per cs_nearest workgroup: [b * groups + g], groups = model-point
// groups then target-point groups.
@group(0) @binding(6) var<storage, read_write> partials: array<Contribution>;
// Loss per problem and iteration.
@group(0) @binding(7) var<storage, read_write> history: array<f32>;

fn target_3d(j: u32) -> vec3<f32> {
    return targets[j].xyz;
}

fn target_uv(j: u32) -> vec2<f32> {
    return targets[globals.schedule.w + j].xy;
}

fn target_centred_3d(j: u32) -> vec4<f32> {
    return targets[2u * globals.schedule.w + j];
}

fn target_centred_uv(j: u32) -> vec4<f32> {
    return targets[3u * globals.schedule.w + j];
}

fn centroid_3d(b: u32) -> vec3<f32> {
    return targets[4u * globals.schedule.w + 2u * b].xyz;
}

fn centroid_uv(b: u32) -> vec2<f32> {
    return targets[4u * globals.schedule.w + 2u * b + 1u].xy;
}

fn posed_uv(k: u32) -> vec2<f32> {
    return posed[globals.sizes.x * globals.sizes.y + k].xy;
}

fn model_groups() -> u32 {
    return (globals.sizes.y + QPW - 1u) / QPW;
}

fn target_groups() -> u32 {
    return (globals.sizes.z + QPW - 1u) / QPW;
}

fn quat_mul(a: vec4<f32>, b: vec4<f32>) -> vec4<f32> {
    return vec4<f32>(
        a.w * b.x + a.x * b.w + a.y * b.z - a.z * b.y,
        a.w * b.y - a.x * b.z + a.y * b.w + a.z * b.x,
        a.w * b.z + a.x * b.y - a.y * b.x + a.z * b.w,
        a.w * b.w - a.x * b.x - a.y * b.y - a.z * b.z,
    );
}

fn quat_from_scaled_axis(w: vec3<f32>) -> vec4<f32> {
    let angle = length(w);
    if (angle == 0.0) {
        return vec4<f32>(0.0, 0.0, 0.0, 1.0);
    }
    let axis = w / angle;
    return vec4<f32>(axis * sin(0.5 * angle), cos(0.5 * angle));
}

fn mat_from_quat(q: vec4<f32>) -> mat3x3<f32> {
    let x2 = q.x + q.x;
    let y2 = q.y + q.y;
    let z2 = q.z + q.z;
    let xx = q.x * x2;
    let xy = q.x * y2;
    let xz = q.x * z2;
    let yy = q.y * y2;
    let yz = q.y * z2;
    let zz = q.z * z2;
    let wx = q.w * x2;
    let wy = q.w * y2;
    let wz = q.w * z2;
    return mat3x3<f32>(
        vec3<f32>(1.0 - (yy + zz), xy + wz, xz - wy),
        vec3<f32>(xy - wz, 1.0 - (xx + zz), yz + wx),
        vec3<f32>(xz + wy, yz - wx, 1.0 - (xx + yy)),
    );
}

// R = normalize(exp(w) R0) for the rotation increment w of a state.
fn rotation_from(b: u32, w: vec3<f32>) -> mat3x3<f32> {
    return mat_from_quat(normalize(quat_mul(quat_from_scaled_axis(w), problems[b].base_rotation)));
}

fn scale_from(b: u32, rho: f32) -> f32 {
    let s0 = problems[b].scale.x;
    if (problems[b].scale.y > 0.5) {
        return s0 * rho;
    }
    return s0 * exp(rho);
}

fn rotation_of(b: u32) -> mat3x3<f32> {
    return rotation_from(b, states[b].w_step.xyz);
}

fn scale_of(b: u32) -> f32 {
    return scale_from(b, states[b].t_rho.w);
}

// The phase comes from the problem's own iteration counter (3D only before start_2d).
fn use_2d(b: u32) -> bool {
    return globals.weights.y > 0.0 && globals.schedule.x < globals.sizes.w && states[b].counters.x >= globals.schedule.x;
}

fn dist_value(d2: f32) -> f32 {
    if (globals.schedule.z == 1u) {
        return sqrt(d2);
    }
    return d2;
}

fn grad_factor(d2: f32) -> f32 {
    if (globals.schedule.z == 1u) {
        if (d2 > 1e-20) {
            return 1.0 / sqrt(d2);
        }
        return 0.0;
    }
    return 2.0;
}

fn project(b: u32, p: vec3<f32>) -> vec2<f32> {
    let k = problems[b].projection;
    return vec2<f32>(k.x * p.x / p.z + k.z, k.y * p.y / p.z + k.w);
}

// J^T g for J = d project / d p.
fn pull_back(b: u32, p: vec3<f32>, g: vec2<f32>) -> vec3<f32> {
    let k = problems[b].projection;
    let iz = 1.0 / p.z;
    return vec3<f32>(k.x * iz * g.x, k.y * iz * g.y, -(k.x * p.x * g.x + k.y * p.y * g.y) * iz * iz);
}

// Writes the posed model point i of problem b (and its projection) for pose (r, s, t).
fn write_posed(b: u32, i: u32, r: mat3x3<f32>, s: f32, t: vec3<f32>) {
    let x = model_points[problems[b].counts.z + i].xyz;
    let p = t + s * (r * x);
    let k = b * globals.sizes.y + i;
    if (p.z > globals.weights.z) {
        posed[k] = vec4<f32>(p, 1.0);
        posed[globals.sizes.x * globals.sizes.y + k] = vec4<f32>(project(b, p), 0.0, 0.0);
    } else {
        posed[k] = vec4<f32>(p, 0.0);
        posed[globals.sizes.x * globals.sizes.y + k] = vec4<f32>(0.0);
    }
}

@compute @workgroup_size(256, 1, 1)
fn cs_transform(@builtin(global_invocation_id) id: vec3<u32>) {
    let b = id.y;
    let i = id.x;
    if (b >= globals.sizes.x || i >= problems[b].counts.x) {
        return;
    }
    write_posed(b, i, rotation_of(b), scale_of(b), states[b].t_rho.xyz);
}

var<workgroup> tile3: array<vec4<f32>, TILE>;
var<workgroup> tile2: array<vec4<f32>, TILE>;
var<workgroup> red: array<Contribution, WG>;
// Model points, target points, 1 when the 2D term is on (read by one thread, then made
// workgroup-uniform).
var<workgroup> wg_info: vec4<u32>;

fn zero_contribution() -> Contribution {
    return Contribution(vec4<f32>(0.0), vec4<f32>(0.0), vec4<f32>(0.0), vec4<f32>(0.0), vec4<f32>(0.0));
}

// Rank: for 4 queries (vec4 lanes; qx, qy, qz = -2 x the centred query) against the tile's
// candidates [0, count): per block of BLK the smallest |c|^2 - 2 q.c, and the first block that
// holds the smallest so far. The 2D variant does the same on tile2 at the same time.
struct Ranked {
    best3: vec4<f32>,
    blk3: vec4<u32>,
    best2: vec4<f32>,
    blk2: vec4<u32>,
};

fn rank_tile_3d(r: ptr<function, Ranked>, start: u32, count: u32, qx: vec4<f32>, qy: vec4<f32>, qz: vec4<f32>) {
    for (var s = 0u; s < count; s += BLK) {
        var m = vec4<f32>(HUGE);
        for (var c = 0u; c < BLK; c++) {
            let a = tile3[s + c];
            m = min(m, fma(qx, vec4<f32>(a.x), fma(qy, vec4<f32>(a.y), fma(qz, vec4<f32>(a.z), vec4<f32>(a.w)))));
        }
        let better = m < (*r).best3;
        (*r).best3 = select((*r).best3, m, better);
        (*r).blk3 = select((*r).blk3, vec4<u32>(start + s), better);
    }
}

fn rank_tile_3d_2d(r: ptr<function, Ranked>, start: u32, count: u32, qx: vec4<f32>, qy: vec4<f32>, qz: vec4<f32>, ux: vec4<f32>, uy: vec4<f32>) {
    for (var s = 0u; s < count; s += BLK) {
        var m = vec4<f32>(HUGE);
        var n = vec4<f32>(HUGE);
        for (var c = 0u; c < BLK; c++) {
            let a = tile3[s + c];
            m = min(m, fma(qx, vec4<f32>(a.x), fma(qy, vec4<f32>(a.y), fma(qz, vec4<f32>(a.z), vec4<f32>(a.w)))));
            let e = tile2[s + c];
            n = min(n, fma(ux, vec4<f32>(e.x), fma(uy, vec4<f32>(e.y), vec4<f32>(e.z))));
        }
        let better = m < (*r).best3;
        (*r).best3 = select((*r).best3, m, better);
        (*r).blk3 = select((*r).blk3, vec4<u32>(start + s), better);
        let better2 = n < (*r).best2;
        (*r).best2 = select((*r).best2, n, better2);
        (*r).blk2 = select((*r).blk2, vec4<u32>(start + s), better2);
    }
}

// Model point -> nearest target point (3D) and nearest projected target point (2D).
fn model_to_target(b: u32, g: u32, lid: u32, n_model: u32, n_target: u32, with_2d: bool) -> Contribution {
    let t_off = problems[b].counts.w;
    let c3 = centroid_3d(b);
    let c2 = centroid_uv(b);
    let ids = vec4<u32>(g * QPW + lid) + vec4<u32>(0u, WG, 2u * WG, 3u * WG);
    let kk = vec4<u32>(b * globals.sizes.y) + min(ids, vec4<u32>(max(n_model, 1u) - 1u));
    let p0 = posed[kk.x].xyz - c3;
    let p1 = posed[kk.y].xyz - c3;
    let p2 = posed[kk.z].xyz - c3;
    let p3 = posed[kk.w].xyz - c3;
    let qx = -2.0 * vec4<f32>(p0.x, p1.x, p2.x, p3.x);
    let qy = -2.0 * vec4<f32>(p0.y, p1.y, p2.y, p3.y);
    let qz = -2.0 * vec4<f32>(p0.z, p1.z, p2.z, p3.z);
    let u0 = posed_uv(kk.x) - c2;
    let u1 = posed_uv(kk.y) - c2;
    let u2 = posed_uv(kk.z) - c2;
    let u3 = posed_uv(kk.w) - c2;
    let ux = -2.0 * vec4<f32>(u0.x, u1.x, u2.x, u3.x);
    let uy = -2.0 * vec4<f32>(u0.y, u1.y, u2.y, u3.y);
    var r = Ranked(vec4<f32>(HUGE), vec4<u32>(0u), vec4<f32>(HUGE), vec4<u32>(0u));
    for (var start = 0u; start < n_target; start += TILE) {
        for (var l = lid; l < TILE; l += WG) {
            let j = start + l;
            var a = vec4<f32>(0.0, 0.0, 0.0, FAR);
            var e = vec4<f32>(0.0, 0.0, FAR, 0.0);
            if (j < n_target) {
                a = target_centred_3d(t_off + j);
                e = target_centred_uv(t_off + j);
            }
            tile3[l] = a;
            tile2[l] = e;
        }
        workgroupBarrier();
        let count = min(TILE, n_target - start);
        if (with_2d) {
            rank_tile_3d_2d(&r, start, count, qx, qy, qz, ux, uy);
        } else {
            rank_tile_3d(&r, start, count, qx, qy, qz);
        }
        workgroupBarrier();
    }
    var acc = zero_contribution();
    let t = states[b].t_rho.xyz;
    let l1 = globals.weights.x;
    let l2 = globals.weights.y;
    for (var lane = 0u; lane < 4u; lane++) {
        let i = ids[lane];
        if (i >= n_model) {
            continue;
        }
        let k = b * globals.sizes.y + i;
        let pv = posed[k];
        let p = pv.xyz;
        // The exact nearest target inside the best block.
        let s3 = r.blk3[lane];
        var bd = HUGE;
        var bj = s3;
        for (var j = s3; j < min(s3 + BLK, n_target); j++) {
            let d = p - target_3d(t_off + j);
            let d2 = dot(d, d);
            if (d2 < bd) {
                bd = d2;
                bj = j;
            }
        }
        let a = p - t;
        let gv = (l1 * grad_factor(bd) / f32(n_model)) * (p - target_3d(t_off + bj));
        acc.g3 += vec4<f32>(gv, dot(gv, a));
        acc.t3 += vec4<f32>(cross(a, gv), dist_value(bd));
        if (with_2d && pv.w > 0.5) {
            let u = posed_uv(k);
            let s2 = r.blk2[lane];
            var be = HUGE;
            var bi = s2;
            for (var j = s2; j < min(s2 + BLK, n_target); j++) {
                let e = u - target_uv(t_off + j);
                let e2 = dot(e, e);
                if (e2 < be) {
                    be = e2;
                    bi = j;
                }
            }
            // Scaled by the number of points in front of the camera in cs_reduce_step.
            let gu = (l2 * grad_factor(be)) * (u - target_uv(t_off + bi));
            let g2 = pull_back(b, p, gu);
            acc.g2 += vec4<f32>(g2, dot(g2, a));
            acc.t2 += vec4<f32>(cross(a, g2), dist_value(be));
            acc.extra.x += 1.0;
        }
    }
    return acc;
}

// Target point -> nearest model point: 3D in the object frame (y = R^T (q - T) / S against the
// centred model points, distance S^2 |y - x|^2, as the CPU reference), 2D against the
// projections of the posed model points in front of the camera.
fn target_to_model(b: u32, g: u32, lid: u32, n_model: u32, n_target: u32, with_2d: bool) -> Contribution {
    let t_off = problems[b].counts.w;
    let m_off = problems[b].counts.z;
    let base = b * globals.sizes.y;
    let c2 = centroid_uv(b);
    let rot = rotation_of(b);
    let s = scale_of(b);
    let inv_s = 1.0 / s;
    let t = states[b].t_rho.xyz;
    let ids = vec4<u32>(g * QPW + lid) + vec4<u32>(0u, WG, 2u * WG, 3u * WG);
    let jj = vec4<u32>(t_off) + min(ids, vec4<u32>(max(n_target, 1u) - 1u));
    let y0 = inv_s * ((target_3d(jj.x) - t) * rot);
    let y1 = inv_s * ((target_3d(jj.y) - t) * rot);
    let y2 = inv_s * ((target_3d(jj.z) - t) * rot);
    let y3 = inv_s * ((target_3d(jj.w) - t) * rot);
    let qx = -2.0 * vec4<f32>(y0.x, y1.x, y2.x, y3.x);
    let qy = -2.0 * vec4<f32>(y0.y, y1.y, y2.y, y3.y);
    let qz = -2.0 * vec4<f32>(y0.z, y1.z, y2.z, y3.z);
    let v0 = target_uv(jj.x) - c2;
    let v1 = target_uv(jj.y) - c2;
    let v2 = target_uv(jj.z) - c2;
    let v3 = target_uv(jj.w) - c2;
    let ux = -2.0 * vec4<f32>(v0.x, v1.x, v2.x, v3.x);
    let uy = -2.0 * vec4<f32>(v0.y, v1.y, v2.y, v3.y);
    var r = Ranked(vec4<f32>(HUGE), vec4<u32>(0u), vec4<f32>(HUGE), vec4<u32>(0u));
    for (var start = 0u; start < n_model; start += TILE) {
        for (var l = lid; l < TILE; l += WG) {
            let i = start + l;
            var a = vec4<f32>(0.0, 0.0, 0.0, FAR);
            var e = vec4<f32>(0.0, 0.0, FAR, 0.0);
            if (i < n_model) {
                a = model_points[m_off + i];
                if (with_2d && posed[base + i].w > 0.5) {
                    let u = posed_uv(base + i) - c2;
                    e = vec4<f32>(u, dot(u, u), 0.0);
                }
            }
            tile3[l] = a;
            tile2[l] = e;
        }
        workgroupBarrier();
        let count = min(TILE, n_model - start);
        if (with_2d) {
            rank_tile_3d_2d(&r, start, count, qx, qy, qz, ux, uy);
        } else {
            rank_tile_3d(&r, start, count, qx, qy, qz);
        }
        workgroupBarrier();
    }
    var acc = zero_contribution();
    let l1 = globals.weights.x;
    let l2 = globals.weights.y;
    for (var lane = 0u; lane < 4u; lane++) {
        let j = ids[lane];
        if (j >= n_target) {
            continue;
        }
        let q = target_3d(t_off + j);
        let y = inv_s * ((q - t) * rot);
        let s3 = r.blk3[lane];
        var bd = HUGE;
        var bi = s3;
        for (var i = s3; i < min(s3 + BLK, n_model); i++) {
            let d = y - model_points[m_off + i].xyz;
            let d2 = dot(d, d);
            if (d2 < bd) {
                bd = d2;
                bi = i;
            }
        }
        let d2 = s * s * bd;
        let p = posed[base + bi].xyz;
        let a = p - t;
        let gv = (l1 * grad_factor(d2) / f32(n_target)) * (p - q);
        acc.g3 += vec4<f32>(gv, dot(gv, a));
        acc.t3 += vec4<f32>(cross(a, gv), dist_value(d2));
        // A best rank of FAR or more: no model point in front of the camera.
        if (with_2d && r.best2[lane] < 0.5 * FAR) {
            let v = target_uv(t_off + j);
            let s2 = r.blk2[lane];
            var be = HUGE;
            var bm = s2;
            for (var i = s2; i < min(s2 + BLK, n_model); i++) {
                if (posed[base + i].w > 0.5) {
                    let e = v - posed_uv(base + i);
                    let e2 = dot(e, e);
                    if (e2 < be) {
                        be = e2;
                        bm = i;
                    }
                }
            }
            let p2 = posed[base + bm].xyz;
            let a2 = p2 - t;
            let gu = (l2 * grad_factor(be) / f32(n_target)) * (posed_uv(base + bm) - v);
            let g2 = pull_back(b, p2, gu);
            acc.g2 += vec4<f32>(g2, dot(g2, a2));
            acc.t2 += vec4<f32>(cross(a2, g2), dist_value(be));
            acc.extra.x += 1.0;
        }
    }
    return acc;
}

// One workgroup = QPW queries of one problem: workgroups [0, model_groups()) take model points,
// the rest target points; writes the workgroup's sum of contributions to partials.
@compute @workgroup_size(64, 1, 1)
fn cs_nearest(@builtin(workgroup_id) wg: vec3<u32>, @builtin(local_invocation_index) lid: u32) {
    let b = wg.y;
    let gm = model_groups();
    if (lid == 0u) {
        wg_info = vec4<u32>(problems[b].counts.x, problems[b].counts.y, select(0u, 1u, use_2d(b)), 0u);
    }
    let info = workgroupUniformLoad(&wg_info);
    var c: Contribution;
    if (wg.x < gm) {
        c = model_to_target(b, wg.x, lid, info.x, info.y, info.z == 1u);
    } else {
        c = target_to_model(b, wg.x - gm, lid, info.x, info.y, info.z == 1u);
    }
    red[lid] = c;
    workgroupBarrier();
    for (var stride = WG / 2u; stride > 0u; stride /= 2u) {
        if (lid < stride) {
            red[lid].g3 += red[lid + stride].g3;
            red[lid].t3 += red[lid + stride].t3;
            red[lid].g2 += red[lid + stride].g2;
            red[lid].t2 += red[lid + stride].t2;
            red[lid].extra += red[lid + stride].extra;
        }
        workgroupBarrier();
    }
    if (lid == 0u) {
        partials[b * (gm + target_groups()) + wg.x] = red[0];
    }
}

// Left Jacobian of SO(3) at w (as zeroscene_core::layout::so3_left_jacobian).
fn so3_left_jacobian(w: vec3<f32>) -> mat3x3<f32> {
    let theta = length(w);
    let k = mat3x3<f32>(vec3<f32>(0.0, w.z, -w.y), vec3<f32>(-w.z, 0.0, w.x), vec3<f32>(w.y, -w.x, 0.0));
    var a = 0.0;
    var c = 0.0;
    if (theta < 1e-4) {
        a = 0.5 - theta * theta / 24.0;
        c = 1.0 / 6.0 - theta * theta / 120.0;
    } else {
        a = (1.0 - cos(theta)) / (theta * theta);
        c = (theta - sin(theta)) / (theta * theta * theta);
    }
    let id = mat3x3<f32>(vec3<f32>(1.0, 0.0, 0.0), vec3<f32>(0.0, 1.0, 0.0), vec3<f32>(0.0, 0.0, 1.0));
    return id + k * a + (k * k) * c;
}

fn finite_or_zero(x: f32) -> f32 {
    // NaN fails every comparison; infinities exceed the largest f32.
    if (abs(x) <= 3.4028235e38) {
        return x;
    }
    return 0.0;
}

fn add_contribution(a: Contribution, b: Contribution) -> Contribution {
    return Contribution(a.g3 + b.g3, a.t3 + b.t3, a.g2 + b.g2, a.t2 + b.t2, a.extra + b.extra);
}

var<workgroup> pose_r: mat3x3<f32>;
// T (xyz), S (w) after the step.
var<workgroup> pose_ts: vec4<f32>;

@compute @workgroup_size(256, 1, 1)
fn cs_reduce_step(@builtin(workgroup_id) wg: vec3<u32>, @builtin(local_invocation_index) lid: u32) {
    let b = wg.x;
    if (lid == 0u) {
        let gm = model_groups();
        let groups = gm + target_groups();
        var mc = zero_contribution();
        for (var g = 0u; g < gm; g++) {
            mc = add_contribution(mc, partials[b * groups + g]);
        }
        var tc = zero_contribution();
        for (var g = gm; g < groups; g++) {
            tc = add_contribution(tc, partials[b * groups + g]);
        }
        let n_model = f32(problems[b].counts.x);
        let n_target = f32(problems[b].counts.y);
        let with_2d = use_2d(b);
        let n2 = max(mc.extra.x, 1.0);
        var g_sum = mc.g3 + tc.g3;
        var torque = mc.t3.xyz + tc.t3.xyz;
        let cd3_mt = mc.t3.w / n_model;
        let cd3_tm = tc.t3.w / n_target;
        var cd2_mt = 0.0;
        var cd2_tm = 0.0;
        if (with_2d && mc.extra.x > 0.0) {
            g_sum += mc.g2 / n2 + tc.g2;
            torque += mc.t2.xyz / n2 + tc.t2.xyz;
            cd2_mt = mc.t2.w / n2;
            cd2_tm = tc.t2.w / n_target;
        }
        var loss = globals.weights.x * (cd3_mt + cd3_tm);
        if (with_2d) {
            loss += globals.weights.y * (cd2_mt + cd2_tm);
        }
        var st = states[b];
        let it = st.counters.x;
        let scale = scale_from(b, st.t_rho.w);
        let g_s = g_sum.w * (1.0 / scale);
        var g_rho = scale * g_s;
        if (problems[b].scale.y > 0.5) {
            g_rho = problems[b].scale.x * g_s;
        }
        let g_w = transpose(so3_left_jacobian(st.w_step.xyz)) * torque;
        st.loss_a = vec4<f32>(loss, cd3_mt, cd3_tm, cd2_mt);
        st.loss_b = vec4<f32>(cd2_tm, 0.0, 0.0, 0.0);
        if (globals.schedule.y == 1u) {
            if (it < globals.sizes.w) {
                history[b * globals.sizes.w + it] = loss;
            }
            // Adam (as zeroscene_core::layout::Adam::step).
            let step = st.w_step.w + 1.0;
            let beta1 = globals.adam_beta.x;
            let beta2 = globals.adam_beta.y;
            let bc1 = 1.0 - pow(beta1, step);
            let bc2 = 1.0 - pow(beta2, step);
            let ga = vec4<f32>(finite_or_zero(g_sum.x), finite_or_zero(g_sum.y), finite_or_zero(g_sum.z), finite_or_zero(g_w.x));
            let gb = vec4<f32>(finite_or_zero(g_w.y), finite_or_zero(g_w.z), finite_or_zero(g_rho), 0.0);
            st.m_a = beta1 * st.m_a + (1.0 - beta1) * ga;
            st.m_b = beta1 * st.m_b + (1.0 - beta1) * gb;
            st.v_a = beta2 * st.v_a + (1.0 - beta2) * ga * ga;
            st.v_b = beta2 * st.v_b + (1.0 - beta2) * gb * gb;
            let lr_a = vec4<f32>(globals.adam_lr.x, globals.adam_lr.x, globals.adam_lr.x, globals.adam_lr.y);
            let lr_b = vec4<f32>(globals.adam_lr.y, globals.adam_lr.y, globals.adam_lr.z, 0.0);
            let da = lr_a * (st.m_a / bc1) / (sqrt(st.v_a / bc2) + globals.adam_lr.w);
            let db = lr_b * (st.m_b / bc1) / (sqrt(st.v_b / bc2) + globals.adam_lr.w);
            st.t_rho = vec4<f32>(st.t_rho.xyz - da.xyz, st.t_rho.w - db.z);
            st.w_step = vec4<f32>(st.w_step.xyz - vec3<f32>(da.w, db.x, db.y), step);
            st.counters.x = it + 1u;
        }
        states[b] = st;
        pose_r = rotation_from(b, st.w_step.xyz);
        pose_ts = vec4<f32>(st.t_rho.xyz, scale_from(b, st.t_rho.w));
    }
    workgroupBarrier();
    // Pose the model points for the next iteration.
    let r = pose_r;
    let ts = pose_ts;
    for (var i = lid; i < problems[b].counts.x; i += 256u) {
        write_posed(b, i, r, ts.w, ts.xyz);
    }
}
