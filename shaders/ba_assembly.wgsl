// ODBA Hessian assembly (docs/pipeline.md §2.4, §8.2, §8.3) in three passes, all in f32:
//
// 1. `linearize_edges`: one invocation per edge computes the residual, the mask and the Jacobians of the
//    projection by the source pose, the target pose and the inverse range, and writes them to `jac`.
// 2. `reduce_pairs`: one workgroup per (source, target) frame pair sums, over the pair's edges in a fixed
//    order, the 12×12 block JᵀWJ of the two poses, the 12-vector JᵀWr, the cost and the valid-edge count.
// 3. `reduce_columns`: one invocation per entry of a patch column of [E; C; u] sums over the patch's edges in
//    a fixed order.
//
// WGSL has no floating-point atomics; the host sorts the edges by pair and by patch once, so every sum has one
// owner and a fixed order, and the result is deterministic.

struct Params {
    fx: f32,
    fy: f32,
    cx: f32,
    cy: f32,
    width: f32,
    max_residual: f32,
    min_range: f32,
    fallback_inverse_range: f32,
    bounds_margin: f32,
    seam_aware: u32,
    edge_count: u32,
    free_dim: u32,
    column_count: u32,
    guard_threshold: u32,
    pad0: u32,
    pad1: u32,
}

// Rows of [R | t] of the relative pose G_ij = T_j T_i⁻¹ of a frame pair, composed on the host in f64.
struct Pose {
    row0: vec4<f32>,
    row1: vec4<f32>,
    row2: vec4<f32>,
}

struct Edge {
    source_pose: u32,
    target_pose: u32,
    column: u32,
    slot_source: i32,
    slot_target: i32,
    pair: u32,
    target_px: vec2<f32>,
    // (cos, sin) of the target's longitude and of its latitude, from the host's f64 target pixel.
    target_dir: vec4<f32>,
    weight: vec2<f32>,
    pad1: u32,
    pad2: u32,
}

struct Column {
    bearing: vec3<f32>,
    inverse_range: f32,
}

// Floats per edge in `jac`: J_i (2×6, row-major), J_j (2×6), J_d (2), residual (2), effective weight (2), pad.
const JAC_STRIDE: u32 = 32u;
// Floats per pair in `pair_out`: 12×12 block, 12-vector, cost, valid count, pad.
const PAIR_STRIDE: u32 = 160u;
const WORKGROUP: u32 = 64u;

@group(0) @binding(0) var<uniform> params: Params;
@group(0) @binding(1) var<storage, read> relatives: array<Pose>;
@group(0) @binding(2) var<storage, read> columns: array<Column>;
@group(0) @binding(3) var<storage, read> edges: array<Edge>;
@group(0) @binding(4) var<storage, read_write> jac: array<f32>;
// (start, count) into `pair_edges` per pair, and into `column_edges` per column.
@group(0) @binding(5) var<storage, read> pair_ranges: array<vec2<u32>>;
@group(0) @binding(6) var<storage, read> pair_edges: array<u32>;
@group(0) @binding(7) var<storage, read> column_ranges: array<vec2<u32>>;
@group(0) @binding(8) var<storage, read> column_edges: array<u32>;
@group(0) @binding(9) var<storage, read_write> pair_out: array<f32>;
@group(0) @binding(10) var<storage, read_write> column_out: array<f32>;

const PI: f32 = 3.14159265358979;
const HALF_PI: f32 = 1.57079632679490;
const QUARTER_PI: f32 = 0.785398163397448;

// WGSL leaves the accuracy of atan2 and asin to the implementation (thousands of ULP are allowed, and CPU
// adapters use such approximations), which would show up as pixel-level residual errors. These evaluate a
// minimax polynomial on a reduced range instead: about 1e-7 relative, on every adapter.
fn atan_nonnegative(x: f32) -> f32 {
    var base = 0.0;
    var t = x;
    if (x > 2.41421356) {
        base = HALF_PI;
        t = -1.0 / x;
    } else if (x > 0.41421356) {
        base = QUARTER_PI;
        t = (x - 1.0) / (x + 1.0);
    }
    let z = t * t;
    return base + ((((8.05374449538e-2 * z - 1.38776856032e-1) * z + 1.99777106478e-1) * z - 3.33329491539e-1) * z * t + t);
}

fn atan2_accurate(y: f32, x: f32) -> f32 {
    let ax = abs(x);
    let ay = abs(y);
    if (ax == 0.0 && ay == 0.0) {
        return 0.0;
    }
    var a = select(HALF_PI - atan_nonnegative(ax / ay), atan_nonnegative(ay / ax), ay <= ax);
    if (x < 0.0) {
        a = PI - a;
    }
    return select(a, -a, y < 0.0);
}

fn asin_accurate(v: f32) -> f32 {
    return atan2_accurate(v, sqrt(max(1.0 - v * v, 0.0)));
}

fn skew(v: vec3<f32>) -> mat3x3<f32> {
    // Column-major: columns of [v]×.
    return mat3x3<f32>(vec3<f32>(0.0, v.z, -v.y), vec3<f32>(-v.z, 0.0, v.x), vec3<f32>(v.y, -v.x, 0.0));
}

fn rotation(p: Pose) -> mat3x3<f32> {
    // mat3x3 is column-major; the pose stores rows.
    return transpose(mat3x3<f32>(p.row0.xyz, p.row1.xyz, p.row2.xyz));
}

fn translation(p: Pose) -> vec3<f32> {
    return vec3<f32>(p.row0.w, p.row1.w, p.row2.w);
}

fn linear_index(gid: vec3<u32>, groups: vec3<u32>) -> u32 {
    return gid.x + gid.y * groups.x * WORKGROUP;
}

@compute @workgroup_size(64)
fn linearize_edges(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) groups: vec3<u32>) {
    let e = linear_index(gid, groups);
    if (e >= params.edge_count) {
        return;
    }
    let edge = edges[e];
    let relative = relatives[edge.pair];
    let rot = rotation(relative);
    let trans = translation(relative);

    let column = columns[edge.column];
    let d = column.inverse_range;
    let point_source = column.bearing / d;
    let p = rot * point_source + trans;

    let range = length(p);
    var guarded = 1.0 / max(range, params.min_range);
    var range_ok = true;
    if (params.guard_threshold != 0u) {
        guarded = select(params.fallback_inverse_range, 1.0 / range, range >= params.min_range);
        range_ok = range > params.min_range;
    }
    let x = params.fx * atan2_accurate(p.x, p.z) + params.cx;
    let y = -params.fy * asin_accurate(clamp(p.y * guarded, -1.0, 1.0)) + params.cy;
    var rx = edge.target_px.x - x;
    if (params.seam_aware != 0u) {
        rx = rx + params.width * floor((0.5 * params.width - rx) / params.width);
    }
    var ry = edge.target_px.y - y;
    // These differences of two pixel coordinates of a few hundred lose about 3e-5 px to f32 rounding (the
    // target pixel, the principal point and the angle each round at that size). Where the ray is defined they
    // are formed again from the angle between the projected ray and the target's ray, measured in the target's
    // own longitude and latitude: a small angle, accurate to about 1e-7 rad. The coarse value keeps choosing
    // the branch, so the seam wrap (or its absence, in the faithful mode) is unchanged.
    // s = X² + Z² and its root serve the residual here and J_p below.
    let s = p.x * p.x + p.z * p.z;
    let h = sqrt(s);
    let lon = edge.target_dir.xy;
    let lat = edge.target_dir.zw;
    if (h > 0.0) {
        let fine = -params.fx * atan2_accurate(lon.x * p.x - lon.y * p.z, lon.x * p.z + lon.y * p.x);
        rx = fine + params.width * round((rx - fine) / params.width);
    }
    // Below the range guard the latitude is that of the guarded inverse range, not of the ray.
    if (range >= params.min_range) {
        let fine = params.fy * atan2_accurate(lat.x * p.y - lat.y * h, lat.x * h + lat.y * p.y);
        let turn = 2.0 * PI * params.fy;
        ry = fine + turn * round((ry - fine) / turn);
    }
    let m = params.bounds_margin;
    let valid = sqrt(rx * rx + ry * ry) < params.max_residual && range_ok && x > -m && y > -m
        && x < 2.0 * params.cx + m && y < 2.0 * params.cy + m;

    // J_p rows.
    let rho2 = s + p.y * p.y;
    let k = params.fy / (rho2 * h);
    let jp_x = vec3<f32>(params.fx * p.z / s, 0.0, -params.fx * p.x / s);
    let jp_y = vec3<f32>(k * p.x * p.y, -params.fy * h / rho2, k * p.y * p.z);

    // Row vectors times matrices: (vᵀ M)ᵀ = Mᵀ v.
    let sp = skew(p);
    let sx = skew(point_source);
    let a_x = transpose(rot) * jp_x;
    let a_y = transpose(rot) * jp_y;
    let jj_rot_x = -(transpose(sp) * jp_x);
    let jj_rot_y = -(transpose(sp) * jp_y);
    let ji_rot_x = transpose(sx) * a_x;
    let ji_rot_y = transpose(sx) * a_y;

    let base = e * JAC_STRIDE;
    for (var c = 0u; c < 3u; c = c + 1u) {
        jac[base + c] = -a_x[c];
        jac[base + 3u + c] = ji_rot_x[c];
        jac[base + 6u + c] = -a_y[c];
        jac[base + 9u + c] = ji_rot_y[c];
        jac[base + 12u + c] = jp_x[c];
        jac[base + 15u + c] = jj_rot_x[c];
        jac[base + 18u + c] = jp_y[c];
        jac[base + 21u + c] = jj_rot_y[c];
    }
    // J_d = J_p R (−b/d²) equals J_p t / d, because J_p annihilates X_j = R b/d + t (the projection does not
    // change along the ray). The second form avoids the cancellation that costs f32 digits when t ≪ ‖X_j‖.
    jac[base + 24u] = dot(jp_x, trans) / d;
    jac[base + 25u] = dot(jp_y, trans) / d;
    jac[base + 26u] = rx;
    jac[base + 27u] = ry;
    jac[base + 28u] = select(0.0, edge.weight.x, valid);
    jac[base + 29u] = select(0.0, edge.weight.y, valid);
    jac[base + 30u] = select(0.0, 1.0, valid);
    jac[base + 31u] = 0.0;
}

// Entry `a` of the 12-vector [J_i | J_j] of axis `axis` (0: x, 1: y) of edge `e`.
fn pose_jac(e: u32, axis: u32, a: u32) -> f32 {
    let half = a / 6u;
    return jac[e * JAC_STRIDE + half * 12u + axis * 6u + (a % 6u)];
}

@compute @workgroup_size(64)
fn reduce_pairs(@builtin(workgroup_id) wid: vec3<u32>, @builtin(local_invocation_id) lid: vec3<u32>) {
    let pair = wid.x;
    let range = pair_ranges[pair];
    for (var entry = lid.x; entry < 158u; entry = entry + WORKGROUP) {
        var sum = 0.0;
        for (var n = 0u; n < range.y; n = n + 1u) {
            let e = pair_edges[range.x + n];
            let base = e * JAC_STRIDE;
            // Masked edges contribute nothing, and their Jacobians may not be finite (at the poles).
            if (jac[base + 30u] == 0.0) {
                continue;
            }
            let w = vec2<f32>(jac[base + 28u], jac[base + 29u]);
            let r = vec2<f32>(jac[base + 26u], jac[base + 27u]);
            if (entry < 144u) {
                let a = entry / 12u;
                let b = entry % 12u;
                sum = sum + w.x * pose_jac(e, 0u, a) * pose_jac(e, 0u, b)
                    + w.y * pose_jac(e, 1u, a) * pose_jac(e, 1u, b);
            } else if (entry < 156u) {
                let a = entry - 144u;
                sum = sum + w.x * r.x * pose_jac(e, 0u, a) + w.y * r.y * pose_jac(e, 1u, a);
            } else if (entry == 156u) {
                sum = sum + w.x * r.x * r.x + w.y * r.y * r.y;
            } else {
                sum = sum + jac[base + 30u];
            }
        }
        pair_out[pair * PAIR_STRIDE + entry] = sum;
    }
}

@compute @workgroup_size(64)
fn reduce_columns(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) groups: vec3<u32>) {
    let index = linear_index(gid, groups);
    let rows = params.free_dim + 2u;
    if (index >= rows * params.column_count) {
        return;
    }
    let column = index / rows;
    let row = index % rows;
    let range = column_ranges[column];
    var sum = 0.0;
    for (var n = 0u; n < range.y; n = n + 1u) {
        let e = column_edges[range.x + n];
        let base = e * JAC_STRIDE;
        if (jac[base + 30u] == 0.0) {
            continue;
        }
        let w = vec2<f32>(jac[base + 28u], jac[base + 29u]);
        let jd = vec2<f32>(jac[base + 24u], jac[base + 25u]);
        if (row == params.free_dim) {
            sum = sum + w.x * jd.x * jd.x + w.y * jd.y * jd.y;
        } else if (row == params.free_dim + 1u) {
            let r = vec2<f32>(jac[base + 26u], jac[base + 27u]);
            sum = sum + w.x * r.x * jd.x + w.y * r.y * jd.y;
        } else {
            let slot = i32(row / 6u);
            let c = row % 6u;
            let edge = edges[e];
            if (edge.slot_source == slot) {
                sum = sum + w.x * jd.x * jac[base + c] + w.y * jd.y * jac[base + 6u + c];
            }
            if (edge.slot_target == slot) {
                sum = sum + w.x * jd.x * jac[base + 12u + c] + w.y * jd.y * jac[base + 18u + c];
            }
        }
    }
    column_out[index] = sum;
}
