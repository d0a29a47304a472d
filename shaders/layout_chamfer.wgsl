// Layout optimisation on the GPU (paper Sec. 3.1, schedule Sec. 4.1): many problems at once
// (one problem = one instance x one epoch/restart), the whole schedule without a CPU round trip
// per iteration. The CPU reference is zeroscene_core::layout (optimize_layout); every formula
// below follows its `evaluate` and `Adam::step`. One iteration is four dispatches:
//   cs_transform      p_i = T + S R x_i, u_i = proj(p_i)           (problem b, model point i)
//   cs_model_to_target nearest target (3D) and projected target (2D) of each p_i / u_i
//   cs_target_to_model nearest p_i (3D) and u_i (2D) of each target point
//   cs_reduce_step    sums the per-point gradient contributions of a problem (workgroup tree),
//                     forms the loss and the parameter gradient, takes the Adam step and
//                     advances the problem's iteration counter (the phase, 3D only before
//                     start_2d and 3D + 2D after, comes from that counter).
// Nearest neighbours are brute force over workgroup-shared tiles of 256 points. Instead of
// scattering per-point gradients (WGSL has no float atomics), each point's contribution to the
// 7 parameter-gradient sums (dL/dT, torque, dL/dS x S) is written and reduced per problem.

const TILE: u32 = 256u;
const REDUCE: u32 = 64u;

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
// Model points (object frame, minus their centroid), all instances concatenated.
@group(0) @binding(3) var<storage, read> model_points: array<vec4<f32>>;
// Target points (camera frame, xyz), then (from index schedule.w) their 2D projections (xy) in
// the problem's units. (Merged so that a stage uses at most 8 storage buffers, WebGPU's default.)
@group(0) @binding(4) var<storage, read> targets: array<vec4<f32>>;
// Posed model points [b * max_model + i]: xyz, w = 1 when in front of the camera; then (from
// index problems x max_model) their projections (xy).
@group(0) @binding(5) var<storage, read_write> posed: array<vec4<f32>>;
@group(0) @binding(6) var<storage, read_write> model_contrib: array<Contribution>;
@group(0) @binding(7) var<storage, read_write> target_contrib: array<Contribution>;
// Loss per problem and iteration.
@group(0) @binding(8) var<storage, read_write> history: array<f32>;

fn target_3d(j: u32) -> vec3<f32> {
    return targets[j].xyz;
}

fn target_uv(j: u32) -> vec2<f32> {
    return targets[globals.schedule.w + j].xy;
}

fn posed_uv(k: u32) -> vec2<f32> {
    return posed[globals.sizes.x * globals.sizes.y + k].xy;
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

fn rotation_of(b: u32) -> mat3x3<f32> {
    let q = quat_mul(quat_from_scaled_axis(states[b].w_step.xyz), problems[b].base_rotation);
    return mat_from_quat(normalize(q));
}

fn scale_of(b: u32) -> f32 {
    let rho = states[b].t_rho.w;
    let s0 = problems[b].scale.x;
    if (problems[b].scale.y > 0.5) {
        return s0 * rho;
    }
    return s0 * exp(rho);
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

@compute @workgroup_size(256, 1, 1)
fn cs_transform(@builtin(global_invocation_id) id: vec3<u32>) {
    let b = id.y;
    let i = id.x;
    if (b >= globals.sizes.x || i >= problems[b].counts.x) {
        return;
    }
    let r = rotation_of(b);
    let s = scale_of(b);
    let x = model_points[problems[b].counts.z + i].xyz;
    let p = states[b].t_rho.xyz + s * (r * x);
    let k = b * globals.sizes.y + i;
    if (p.z > globals.weights.z) {
        posed[k] = vec4<f32>(p, 1.0);
        posed[globals.sizes.x * globals.sizes.y + k] = vec4<f32>(project(b, p), 0.0, 0.0);
    } else {
        posed[k] = vec4<f32>(p, 0.0);
        posed[globals.sizes.x * globals.sizes.y + k] = vec4<f32>(0.0);
    }
}

var<workgroup> tile_a: array<vec4<f32>, TILE>;
var<workgroup> tile_b: array<vec2<f32>, TILE>;

@compute @workgroup_size(256, 1, 1)
fn cs_model_to_target(@builtin(workgroup_id) wg: vec3<u32>, @builtin(local_invocation_index) lid: u32) {
    let b = wg.y;
    let i = wg.x * TILE + lid;
    let n_model = problems[b].counts.x;
    let n_target = problems[b].counts.y;
    let t_off = problems[b].counts.w;
    let in_range = i < n_model;
    let k = b * globals.sizes.y + min(i, globals.sizes.y - 1u);
    let pv = posed[k];
    let p = pv.xyz;
    let u = posed_uv(k);
    let with_2d = use_2d(b);
    var best3 = 3.4e38;
    var idx3 = 0u;
    var best2 = 3.4e38;
    var idx2 = 0u;
    for (var start = 0u; start < globals.sizes.z; start += TILE) {
        let j = start + lid;
        if (j < n_target) {
            tile_a[lid] = targets[t_off + j];
            tile_b[lid] = target_uv(t_off + j);
        }
        workgroupBarrier();
        let count = min(TILE, max(n_target, start) - start);
        for (var q = 0u; q < count; q++) {
            let d = p - tile_a[q].xyz;
            let d2 = dot(d, d);
            if (d2 < best3) {
                best3 = d2;
                idx3 = start + q;
            }
            if (with_2d) {
                let e = u - tile_b[q];
                let e2 = dot(e, e);
                if (e2 < best2) {
                    best2 = e2;
                    idx2 = start + q;
                }
            }
        }
        workgroupBarrier();
    }
    if (!in_range) {
        return;
    }
    var c: Contribution;
    let t = states[b].t_rho.xyz;
    let a = p - t;
    let l1 = globals.weights.x;
    let l2 = globals.weights.y;
    let g = (l1 * grad_factor(best3) / f32(n_model)) * (p - target_3d(t_off + idx3));
    c.g3 = vec4<f32>(g, dot(g, a));
    c.t3 = vec4<f32>(cross(a, g), dist_value(best3));
    c.g2 = vec4<f32>(0.0);
    c.t2 = vec4<f32>(0.0);
    c.extra = vec4<f32>(0.0);
    if (with_2d && pv.w > 0.5) {
        // Scaled by the number of points in front of the camera in cs_reduce_step.
        let gu = (l2 * grad_factor(best2)) * (u - target_uv(t_off + idx2));
        let g2 = pull_back(b, p, gu);
        c.g2 = vec4<f32>(g2, dot(g2, a));
        c.t2 = vec4<f32>(cross(a, g2), dist_value(best2));
        c.extra = vec4<f32>(1.0, 0.0, 0.0, 0.0);
    }
    model_contrib[k] = c;
}

@compute @workgroup_size(256, 1, 1)
fn cs_target_to_model(@builtin(workgroup_id) wg: vec3<u32>, @builtin(local_invocation_index) lid: u32) {
    let b = wg.y;
    let j = wg.x * TILE + lid;
    let n_model = problems[b].counts.x;
    let n_target = problems[b].counts.y;
    let t_off = problems[b].counts.w;
    let in_range = j < n_target;
    let jj = min(j, max(n_target, 1u) - 1u);
    let q3 = target_3d(t_off + jj);
    let q2 = target_uv(t_off + jj);
    let with_2d = use_2d(b);
    var best3 = 3.4e38;
    var idx3 = 0u;
    var best2 = 3.4e38;
    var idx2 = 0xffffffffu;
    let base = b * globals.sizes.y;
    for (var start = 0u; start < globals.sizes.y; start += TILE) {
        let i = start + lid;
        if (i < n_model) {
            tile_a[lid] = posed[base + i];
            tile_b[lid] = posed_uv(base + i);
        }
        workgroupBarrier();
        let count = min(TILE, max(n_model, start) - start);
        for (var m = 0u; m < count; m++) {
            let pm = tile_a[m];
            let d = q3 - pm.xyz;
            let d2 = dot(d, d);
            if (d2 < best3) {
                best3 = d2;
                idx3 = start + m;
            }
            if (with_2d && pm.w > 0.5) {
                let e = q2 - tile_b[m];
                let e2 = dot(e, e);
                if (e2 < best2) {
                    best2 = e2;
                    idx2 = start + m;
                }
            }
        }
        workgroupBarrier();
    }
    if (!in_range) {
        return;
    }
    var c: Contribution;
    let t = states[b].t_rho.xyz;
    let l1 = globals.weights.x;
    let l2 = globals.weights.y;
    let p = posed[base + idx3].xyz;
    let a = p - t;
    let g = (l1 * grad_factor(best3) / f32(n_target)) * (p - q3);
    c.g3 = vec4<f32>(g, dot(g, a));
    c.t3 = vec4<f32>(cross(a, g), dist_value(best3));
    c.g2 = vec4<f32>(0.0);
    c.t2 = vec4<f32>(0.0);
    c.extra = vec4<f32>(0.0);
    if (with_2d && idx2 != 0xffffffffu) {
        let p2 = posed[base + idx2].xyz;
        let a2 = p2 - t;
        let gu = (l2 * grad_factor(best2) / f32(n_target)) * (posed_uv(base + idx2) - q2);
        let g2 = pull_back(b, p2, gu);
        c.g2 = vec4<f32>(g2, dot(g2, a2));
        c.t2 = vec4<f32>(cross(a2, g2), dist_value(best2));
        c.extra = vec4<f32>(1.0, 0.0, 0.0, 0.0);
    }
    target_contrib[b * globals.sizes.z + j] = c;
}

var<workgroup> red_g3: array<vec4<f32>, REDUCE>;
var<workgroup> red_t3: array<vec4<f32>, REDUCE>;
var<workgroup> red_g2: array<vec4<f32>, REDUCE>;
var<workgroup> red_t2: array<vec4<f32>, REDUCE>;
var<workgroup> red_ex: array<vec4<f32>, REDUCE>;

// Sums the contributions of model points (from_model) or target points of problem b into
// red_*[0] (tree reduction in workgroup memory).
fn reduce_contributions(b: u32, lid: u32, from_model: bool) {
    var g3 = vec4<f32>(0.0);
    var t3 = vec4<f32>(0.0);
    var g2 = vec4<f32>(0.0);
    var t2 = vec4<f32>(0.0);
    var ex = vec4<f32>(0.0);
    var n = problems[b].counts.y;
    var base = b * globals.sizes.z;
    if (from_model) {
        n = problems[b].counts.x;
        base = b * globals.sizes.y;
    }
    for (var i = lid; i < n; i += REDUCE) {
        var c: Contribution;
        if (from_model) {
            c = model_contrib[base + i];
        } else {
            c = target_contrib[base + i];
        }
        g3 += c.g3;
        t3 += c.t3;
        g2 += c.g2;
        t2 += c.t2;
        ex += c.extra;
    }
    red_g3[lid] = g3;
    red_t3[lid] = t3;
    red_g2[lid] = g2;
    red_t2[lid] = t2;
    red_ex[lid] = ex;
    workgroupBarrier();
    for (var stride = REDUCE / 2u; stride > 0u; stride /= 2u) {
        if (lid < stride) {
            red_g3[lid] += red_g3[lid + stride];
            red_t3[lid] += red_t3[lid + stride];
            red_g2[lid] += red_g2[lid + stride];
            red_t2[lid] += red_t2[lid + stride];
            red_ex[lid] += red_ex[lid + stride];
        }
        workgroupBarrier();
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

@compute @workgroup_size(64, 1, 1)
fn cs_reduce_step(@builtin(workgroup_id) wg: vec3<u32>, @builtin(local_invocation_index) lid: u32) {
    let b = wg.x;
    reduce_contributions(b, lid, true);
    var m_g3 = vec4<f32>(0.0);
    var m_t3 = vec4<f32>(0.0);
    var m_g2 = vec4<f32>(0.0);
    var m_t2 = vec4<f32>(0.0);
    var m_ex = vec4<f32>(0.0);
    if (lid == 0u) {
        m_g3 = red_g3[0];
        m_t3 = red_t3[0];
        m_g2 = red_g2[0];
        m_t2 = red_t2[0];
        m_ex = red_ex[0];
    }
    workgroupBarrier();
    reduce_contributions(b, lid, false);
    if (lid != 0u) {
        return;
    }
    let t_g3 = red_g3[0];
    let t_t3 = red_t3[0];
    let t_g2 = red_g2[0];
    let t_t2 = red_t2[0];
    let n_model = f32(problems[b].counts.x);
    let n_target = f32(problems[b].counts.y);
    let with_2d = use_2d(b);
    let n2 = max(m_ex.x, 1.0);
    var g_sum = m_g3 + t_g3;
    var torque = m_t3.xyz + t_t3.xyz;
    let cd3_mt = m_t3.w / n_model;
    let cd3_tm = t_t3.w / n_target;
    var cd2_mt = 0.0;
    var cd2_tm = 0.0;
    if (with_2d && m_ex.x > 0.0) {
        g_sum += m_g2 / n2 + t_g2;
        torque += m_t2.xyz / n2 + t_t2.xyz;
        cd2_mt = m_t2.w / n2;
        cd2_tm = t_t2.w / n_target;
    }
    var loss = globals.weights.x * (cd3_mt + cd3_tm);
    if (with_2d) {
        loss += globals.weights.y * (cd2_mt + cd2_tm);
    }
    var st = states[b];
    let it = st.counters.x;
    let scale = scale_of(b);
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
}
