// Over 700 lines: one compute program (all its passes share the bindings and the state layout,
// and WGSL has no imports beyond the registry's common.wgsl prefix).
// Layout optimisation on the GPU (paper Sec. 3.1, schedule Sec. 4.1): many problems at once
// (one problem = one instance x one epoch/restart), the whole schedule without a CPU round trip
// per iteration. The CPU reference is zeroscene_core::layout (optimize_layout); every formula
// below follows its `evaluate` and `Adam::step`. Dispatches:
//   cs_transform    (once, before the first iteration) p_i = T + S R x_i, u_i = proj(p_i)
//   then per iteration two dispatches:
//   cs_nearest      one workgroup = QPW queries of one problem, either model points (nearest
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
// centroid; the model is already centred), and only the best block of BLK candidates is kept;
// that block is then rescanned with the difference formula |q - c|^2, which gives the reported
// distance and picks the neighbour inside the block (the first of equal ones). Blocks are thus
// ranked up to f32 rounding of the expanded form (about 4e-7 of the squared extent of the
// candidate cloud), like any f32 brute force up to its own rounding.
// Instead of scattering per-point gradients (WGSL has no float atomics), each query's
// contribution to the 7 parameter-gradient sums (dL/dT, torque, dL/dS x S) is summed per
// workgroup and the partial sums per problem.

const WG: u32 = 128u;
// Queries per workgroup (WG threads x 4 lanes).
const QPW: u32 = 512u;
const TILE: u32 = 256u;
// Candidates per ranked block (written out as two runs of 8 in min8_3d / min8_2d).
const BLK: u32 = 16u;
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
// index problems x max_model) their projections (xy; z = 1 when in front of the camera, the
// whole record 0 otherwise).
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

// The projection (xy) and 1 in z when the posed point is in front of the camera.
fn posed_uv_record(k: u32) -> vec4<f32> {
    return posed[globals.sizes.x * globals.sizes.y + k];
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
        posed[globals.sizes.x * globals.sizes.y + k] = vec4<f32>(project(b, p), 1.0, 0.0);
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

// Candidate tiles as blocks of BLK: the index inside a block is a constant in the hot loop
// (no run-time clamp of every read).
const NBLK: u32 = TILE / BLK;
var<workgroup> tile3: array<array<vec4<f32>, BLK>, NBLK>;
var<workgroup> tile2: array<array<vec4<f32>, BLK>, NBLK>;
// Model points, target points, 1 when the 2D term is on (read by one thread, then made
// workgroup-uniform).
var<workgroup> wg_info: vec4<u32>;

fn zero_contribution() -> Contribution {
    return Contribution(vec4<f32>(0.0), vec4<f32>(0.0), vec4<f32>(0.0), vec4<f32>(0.0), vec4<f32>(0.0));
}

fn add_contribution(a: Contribution, b: Contribution) -> Contribution {
    return Contribution(a.g3 + b.g3, a.t3 + b.t3, a.g2 + b.g2, a.t2 + b.t2, a.extra + b.extra);
}

// The hot loop. Four queries per thread, one per vec4 lane; qx, qy, qz (ux, uy in 2D) are -2 x
// the centred queries, a candidate record is (c, |c|^2), so the rank is |c|^2 - 2 q.c.
// Written out by hand: loops are not unrolled by every driver (and wgpu bounds each loop).
fn rank3(qx: vec4<f32>, qy: vec4<f32>, qz: vec4<f32>, a: vec4<f32>) -> vec4<f32> {
    return fma(qx, vec4<f32>(a.x), fma(qy, vec4<f32>(a.y), fma(qz, vec4<f32>(a.z), vec4<f32>(a.w))));
}

fn rank2(ux: vec4<f32>, uy: vec4<f32>, e: vec4<f32>) -> vec4<f32> {
    return fma(ux, vec4<f32>(e.x), fma(uy, vec4<f32>(e.y), vec4<f32>(e.z)));
}

// The smallest rank over the 8 candidates from tile3[bi][off] (off a constant).
fn min8_3d(bi: u32, off: u32, qx: vec4<f32>, qy: vec4<f32>, qz: vec4<f32>) -> vec4<f32> {
    let r0 = rank3(qx, qy, qz, tile3[bi][off]);
    let r1 = rank3(qx, qy, qz, tile3[bi][off + 1u]);
    let r2 = rank3(qx, qy, qz, tile3[bi][off + 2u]);
    let r3 = rank3(qx, qy, qz, tile3[bi][off + 3u]);
    let r4 = rank3(qx, qy, qz, tile3[bi][off + 4u]);
    let r5 = rank3(qx, qy, qz, tile3[bi][off + 5u]);
    let r6 = rank3(qx, qy, qz, tile3[bi][off + 6u]);
    let r7 = rank3(qx, qy, qz, tile3[bi][off + 7u]);
    return min(min(min(r0, r1), min(r2, r3)), min(min(r4, r5), min(r6, r7)));
}

// The smallest rank over the 8 candidates from tile2[bi][off] (off a constant).
fn min8_2d(bi: u32, off: u32, ux: vec4<f32>, uy: vec4<f32>) -> vec4<f32> {
    let r0 = rank2(ux, uy, tile2[bi][off]);
    let r1 = rank2(ux, uy, tile2[bi][off + 1u]);
    let r2 = rank2(ux, uy, tile2[bi][off + 2u]);
    let r3 = rank2(ux, uy, tile2[bi][off + 3u]);
    let r4 = rank2(ux, uy, tile2[bi][off + 4u]);
    let r5 = rank2(ux, uy, tile2[bi][off + 5u]);
    let r6 = rank2(ux, uy, tile2[bi][off + 6u]);
    let r7 = rank2(ux, uy, tile2[bi][off + 7u]);
    return min(min(min(r0, r1), min(r2, r3)), min(min(r4, r5), min(r6, r7)));
}

// BLOCK_MIN_BEGIN (BLK = 16)
fn block_min_3d(bi: u32, qx: vec4<f32>, qy: vec4<f32>, qz: vec4<f32>) -> vec4<f32> {
    return min(min8_3d(bi, 0u, qx, qy, qz), min8_3d(bi, 8u, qx, qy, qz));
}

fn block_min_2d(bi: u32, ux: vec4<f32>, uy: vec4<f32>) -> vec4<f32> {
    return min(min8_2d(bi, 0u, ux, uy), min8_2d(bi, 8u, ux, uy));
}
// BLOCK_MIN_END

// Per query lane: the smallest rank so far and the first block (of BLK = 16 candidates) that
// holds it, for the 3D and the 2D search.
struct Ranked {
    best3: vec4<f32>,
    blk3: vec4<u32>,
    best2: vec4<f32>,
    blk2: vec4<u32>,
};

// Ranks the tile's candidates [0, count) (rounded up to whole blocks: the tile is padded).
fn rank_tile_3d(r0: Ranked, start: u32, count: u32, qx: vec4<f32>, qy: vec4<f32>, qz: vec4<f32>) -> Ranked {
    var r = r0;
    for (var bi = 0u; bi * BLK < count; bi++) {
        let m = block_min_3d(bi, qx, qy, qz);
        let better = m < r.best3;
        r.best3 = select(r.best3, m, better);
        r.blk3 = select(r.blk3, vec4<u32>(start + bi * BLK), better);
    }
    return r;
}

fn rank_tile_3d_2d(r0: Ranked, start: u32, count: u32, qx: vec4<f32>, qy: vec4<f32>, qz: vec4<f32>, ux: vec4<f32>, uy: vec4<f32>) -> Ranked {
    var r = r0;
    for (var bi = 0u; bi * BLK < count; bi++) {
        let m = block_min_3d(bi, qx, qy, qz);
        let better = m < r.best3;
        r.best3 = select(r.best3, m, better);
        r.blk3 = select(r.blk3, vec4<u32>(start + bi * BLK), better);
        let n = block_min_2d(bi, ux, uy);
        let better2 = n < r.best2;
        r.best2 = select(r.best2, n, better2);
        r.blk2 = select(r.blk2, vec4<u32>(start + bi * BLK), better2);
    }
    return r;
}

// The exact nearest inside a block: squared distance and index (the first of equal ones).
struct Nearest {
    d2: f32,
    index: u32,
};

fn closer_3d(best: Nearest, q: vec3<f32>, c: vec4<f32>, j: u32) -> Nearest {
    let d = q - c.xyz;
    let d2 = dot(d, d);
    if (d2 < best.d2) {
        return Nearest(d2, j);
    }
    return best;
}

fn closer_2d(best: Nearest, q: vec2<f32>, c: vec4<f32>, j: u32) -> Nearest {
    let d = q - c.xy;
    let d2 = dot(d, d);
    if (d2 < best.d2) {
        return Nearest(d2, j);
    }
    return best;
}

// Only candidates with c.z = 1 (posed model points in front of the camera).
fn closer_2d_valid(best: Nearest, q: vec2<f32>, c: vec4<f32>, j: u32) -> Nearest {
    let d = q - c.xy;
    let d2 = dot(d, d);
    if (c.z > 0.5 && d2 < best.d2) {
        return Nearest(d2, j);
    }
    return best;
}

// Candidate records: 0 target points (camera frame), 1 target projections, 2 model points
// (object frame), 3 posed model point projections of problem b.
fn candidate(kind: u32, b: u32, j: u32) -> vec4<f32> {
    switch kind {
        case 0u: {
            return targets[problems[b].counts.w + j];
        }
        case 1u: {
            return targets[globals.schedule.w + problems[b].counts.w + j];
        }
        case 2u: {
            return model_points[problems[b].counts.z + j];
        }
        default: {
            return posed_uv_record(b * globals.sizes.y + j);
        }
    }
}

// Rescans the block [s, s + BLK) of candidates (clamped to n; a repeated last candidate changes
// nothing) for query q (3D kinds 0, 2; 2D kinds 1, 3).
fn nearest_in_block(kind: u32, b: u32, q: vec3<f32>, s: u32, n: u32) -> Nearest {
    var best = Nearest(HUGE, s);
    let last = n - 1u;
    for (var h = 0u; h < BLK; h += 4u) {
        let j0 = min(s + h, last);
        let j1 = min(s + h + 1u, last);
        let j2 = min(s + h + 2u, last);
        let j3 = min(s + h + 3u, last);
        let c0 = candidate(kind, b, j0);
        let c1 = candidate(kind, b, j1);
        let c2 = candidate(kind, b, j2);
        let c3 = candidate(kind, b, j3);
        if (kind == 0u || kind == 2u) {
            best = closer_3d(best, q, c0, j0);
            best = closer_3d(best, q, c1, j1);
            best = closer_3d(best, q, c2, j2);
            best = closer_3d(best, q, c3, j3);
        } else if (kind == 1u) {
            best = closer_2d(best, q.xy, c0, j0);
            best = closer_2d(best, q.xy, c1, j1);
            best = closer_2d(best, q.xy, c2, j2);
            best = closer_2d(best, q.xy, c3, j3);
        } else {
            best = closer_2d_valid(best, q.xy, c0, j0);
            best = closer_2d_valid(best, q.xy, c1, j1);
            best = closer_2d_valid(best, q.xy, c2, j2);
            best = closer_2d_valid(best, q.xy, c3, j3);
        }
    }
    return best;
}

// The contribution of model point i (query lane with best blocks blk3, blk2).
fn finish_model_query(b: u32, i: u32, n_model: u32, n_target: u32, with_2d: bool, blk3: u32, blk2: u32) -> Contribution {
    var c = zero_contribution();
    if (i >= n_model) {
        return c;
    }
    let t_off = problems[b].counts.w;
    let t = states[b].t_rho.xyz;
    let k = b * globals.sizes.y + i;
    let pv = posed[k];
    let p = pv.xyz;
    let nn = nearest_in_block(0u, b, p, blk3, n_target);
    let a = p - t;
    let gv = (globals.weights.x * grad_factor(nn.d2) / f32(n_model)) * (p - target_3d(t_off + nn.index));
    c.g3 = vec4<f32>(gv, dot(gv, a));
    c.t3 = vec4<f32>(cross(a, gv), dist_value(nn.d2));
    if (with_2d && pv.w > 0.5) {
        let u = posed_uv(k);
        let nn2 = nearest_in_block(1u, b, vec3<f32>(u, 0.0), blk2, n_target);
        // Scaled by the number of points in front of the camera in cs_reduce_step.
        let gu = (globals.weights.y * grad_factor(nn2.d2)) * (u - target_uv(t_off + nn2.index));
        let g2 = pull_back(b, p, gu);
        c.g2 = vec4<f32>(g2, dot(g2, a));
        c.t2 = vec4<f32>(cross(a, g2), dist_value(nn2.d2));
        c.extra = vec4<f32>(1.0, 0.0, 0.0, 0.0);
    }
    return c;
}

// Model point -> nearest target point (3D) and nearest projected target point (2D).
fn model_to_target(b: u32, g: u32, lid: u32, n_model: u32, n_target: u32, with_2d: bool) -> Contribution {
    let t_off = problems[b].counts.w;
    let c3 = centroid_3d(b);
    let c2 = centroid_uv(b);
    let ids = vec4<u32>(g * QPW + 4u * lid) + vec4<u32>(0u, 1u, 2u, 3u);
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
            tile3[l / BLK][l % BLK] = a;
            tile2[l / BLK][l % BLK] = e;
        }
        workgroupBarrier();
        let count = min(TILE, n_target - start);
        if (ids.x >= n_model) {
            // No query of this thread is in range: only help load the tiles.
        } else if (with_2d) {
            r = rank_tile_3d_2d(r, start, count, qx, qy, qz, ux, uy);
        } else {
            r = rank_tile_3d(r, start, count, qx, qy, qz);
        }
        workgroupBarrier();
    }
    var acc = finish_model_query(b, ids.x, n_model, n_target, with_2d, r.blk3.x, r.blk2.x);
    acc = add_contribution(acc, finish_model_query(b, ids.y, n_model, n_target, with_2d, r.blk3.y, r.blk2.y));
    acc = add_contribution(acc, finish_model_query(b, ids.z, n_model, n_target, with_2d, r.blk3.z, r.blk2.z));
    acc = add_contribution(acc, finish_model_query(b, ids.w, n_model, n_target, with_2d, r.blk3.w, r.blk2.w));
    return acc;
}

// The contribution of target point j (query lane with best blocks blk3, blk2 and best 2D rank
// best2).
fn finish_target_query(b: u32, j: u32, n_model: u32, n_target: u32, with_2d: bool, blk3: u32, blk2: u32, best2: f32, rot: mat3x3<f32>, s: f32) -> Contribution {
    var c = zero_contribution();
    if (j >= n_target) {
        return c;
    }
    let t_off = problems[b].counts.w;
    let base = b * globals.sizes.y;
    let t = states[b].t_rho.xyz;
    let q = target_3d(t_off + j);
    let y = (1.0 / s) * ((q - t) * rot);
    let nn = nearest_in_block(2u, b, y, blk3, n_model);
    let d2 = s * s * nn.d2;
    let p = posed[base + nn.index].xyz;
    let a = p - t;
    let gv = (globals.weights.x * grad_factor(d2) / f32(n_target)) * (p - q);
    c.g3 = vec4<f32>(gv, dot(gv, a));
    c.t3 = vec4<f32>(cross(a, gv), dist_value(d2));
    // A best rank of FAR or more: no model point in front of the camera.
    if (with_2d && best2 < 0.5 * FAR) {
        let v = target_uv(t_off + j);
        let nn2 = nearest_in_block(3u, b, vec3<f32>(v, 0.0), blk2, n_model);
        let p2 = posed[base + nn2.index].xyz;
        let a2 = p2 - t;
        let gu = (globals.weights.y * grad_factor(nn2.d2) / f32(n_target)) * (posed_uv(base + nn2.index) - v);
        let g2 = pull_back(b, p2, gu);
        c.g2 = vec4<f32>(g2, dot(g2, a2));
        c.t2 = vec4<f32>(cross(a2, g2), dist_value(nn2.d2));
        c.extra = vec4<f32>(1.0, 0.0, 0.0, 0.0);
    }
    return c;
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
    let ids = vec4<u32>(g * QPW + 4u * lid) + vec4<u32>(0u, 1u, 2u, 3u);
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
                if (with_2d) {
                    let ur = posed_uv_record(base + i);
                    if (ur.z > 0.5) {
                        let u = ur.xy - c2;
                        e = vec4<f32>(u, dot(u, u), 0.0);
                    }
                }
            }
            tile3[l / BLK][l % BLK] = a;
            tile2[l / BLK][l % BLK] = e;
        }
        workgroupBarrier();
        let count = min(TILE, n_model - start);
        if (ids.x >= n_target) {
            // No query of this thread is in range: only help load the tiles.
        } else if (with_2d) {
            r = rank_tile_3d_2d(r, start, count, qx, qy, qz, ux, uy);
        } else {
            r = rank_tile_3d(r, start, count, qx, qy, qz);
        }
        workgroupBarrier();
    }
    var acc = finish_target_query(b, ids.x, n_model, n_target, with_2d, r.blk3.x, r.blk2.x, r.best2.x, rot, s);
    acc = add_contribution(acc, finish_target_query(b, ids.y, n_model, n_target, with_2d, r.blk3.y, r.blk2.y, r.best2.y, rot, s));
    acc = add_contribution(acc, finish_target_query(b, ids.z, n_model, n_target, with_2d, r.blk3.z, r.blk2.z, r.best2.z, rot, s));
    acc = add_contribution(acc, finish_target_query(b, ids.w, n_model, n_target, with_2d, r.blk3.w, r.blk2.w, r.best2.w, rot, s));
    return acc;
}

struct Pair {
    x: vec4<f32>,
    y: vec4<f32>,
};

// The sums of x and of y over the workgroup (tree reduction in tile3 and tile2).
fn sum_over_workgroup(lid: u32, x: vec4<f32>, y: vec4<f32>) -> Pair {
    tile3[lid / BLK][lid % BLK] = x;
    tile2[lid / BLK][lid % BLK] = y;
    workgroupBarrier();
    for (var stride = WG / 2u; stride > 0u; stride /= 2u) {
        if (lid < stride) {
            let o = lid + stride;
            tile3[lid / BLK][lid % BLK] += tile3[o / BLK][o % BLK];
            tile2[lid / BLK][lid % BLK] += tile2[o / BLK][o % BLK];
        }
        workgroupBarrier();
    }
    let r = Pair(tile3[0][0], tile2[0][0]);
    workgroupBarrier();
    return r;
}

// One workgroup = QPW queries of one problem: workgroups [0, model_groups()) take model points,
// the rest target points; writes the workgroup's sum of contributions to partials.
@compute @workgroup_size(128, 1, 1)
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
    // Sum over the workgroup, two vec4 at a time, in the tile memory (free after the last
    // tile's barrier; WG <= TILE), so that the workgroup stays within WebGPU's default 16 KiB.
    let s3 = sum_over_workgroup(lid, c.g3, c.t3);
    let s2 = sum_over_workgroup(lid, c.g2, c.t2);
    let se = sum_over_workgroup(lid, c.extra, vec4<f32>(0.0));
    if (lid == 0u) {
        partials[b * (gm + target_groups()) + wg.x] = Contribution(s3.x, s3.y, s2.x, s2.y, se.x);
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
    if (abs(x) <= 0x1.fffffep+127f) { // f32::MAX exactly (Tint rejects 3.4028235e38 as beyond f32)
        return x;
    }
    return 0.0;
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
