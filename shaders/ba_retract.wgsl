// Back-substitution and retractions of ODBA (docs/pipeline.md §8.4–§8.5), in f32, after the host has solved the damped
// reduced system S Δξ = y for the pose step Δξ:
//
// 1. `retract_inverse_ranges`: one invocation per patch column k computes Δd_k = Q_k (u_k − E_kᵀ Δξ) from the
//    column [E; C; u] of ba_assembly.wgsl (rows summed in order, compensated), flags a step that is not
//    finite, and retracts d ← d + Δd, reset to `reset_inverse_range` above `max_inverse_range`, floored at
//    `min_inverse_range`.
// 2. `retract_poses`: one invocation per free pose applies the left update T ← exp(Δξ_l) T: the quaternion
//    exp with its Taylor form below θ² = 1e-8 and the left Jacobian V(ω) for the translation, as the CPU path
//    (`Se3::retract`) does. V's coefficients use their series below θ = 0.5 rather than the CPU's 1e-3:
//    in f32 the closed forms lose digits to cancellation below that, and the series' truncation error there
//    is below 1e-9.
//
// The state is carried as unevaluated sums hi + lo of two f32 (the host splits its f64 values), and each
// kernel adds its increment, which is small, to the lo part: a retraction then costs no digits of the state
// itself, only of the increment. The host applies nothing when the not-finite flag is set. Both kernels write
// only their own outputs; there are no floating-point atomics.

struct RetractParams {
    free_poses: u32,
    free_dim: u32,
    // Floats per patch column in `column_out`: free_dim rows of E, then C, then u.
    rows: u32,
    column_count: u32,
    depth_damping: f32,
    max_inverse_range: f32,
    reset_inverse_range: f32,
    min_inverse_range: f32,
}

struct Column {
    bearing: vec3<f32>,
    inverse_range: f32,
}

// A free pose `cam_from_world` as hi + lo parts: quaternion (x, y, z, w) and translation (x, y, z, unused).
// The retracted quaternion is left unnormalised; the host normalises it in f64.
struct FreePose {
    rotation_hi: vec4<f32>,
    rotation_lo: vec4<f32>,
    translation_hi: vec4<f32>,
    translation_lo: vec4<f32>,
}

const WORKGROUP: u32 = 64u;
const EXP_TAYLOR_THETA2: f32 = 1e-8;
const SERIES_THETA: f32 = 0.5;
const HALF_PI: f32 = 1.57079632679490;
// π/2 split for an exact range reduction: the first part has few significant bits, so k·part is exact.
const HALF_PI_HI: f32 = 1.5703125;
const HALF_PI_LO: f32 = 4.83826794897e-4;
const NOT_FINITE: u32 = 1u;

@group(0) @binding(0) var<uniform> params: RetractParams;
@group(0) @binding(1) var<storage, read> column_out: array<f32>;
@group(0) @binding(2) var<storage, read> columns: array<Column>;
// The pose step Δξ split as hi (free_dim floats, f32(Δξ)) then lo (free_dim floats, f32(Δξ − hi)).
@group(0) @binding(3) var<storage, read> step_poses: array<f32>;
@group(0) @binding(4) var<storage, read> poses: array<FreePose>;
// The lo parts of the inverse ranges; the hi parts are in `columns`.
@group(0) @binding(5) var<storage, read> ranges_lo: array<f32>;
@group(0) @binding(6) var<storage, read_write> retracted_poses: array<FreePose>;
// Per column, the retracted inverse range as (hi, lo).
@group(0) @binding(7) var<storage, read_write> retracted_ranges: array<vec2<f32>>;
@group(0) @binding(8) var<storage, read_write> status: array<atomic<u32>>;

fn linear_index(gid: vec3<u32>, groups: vec3<u32>) -> u32 {
    return gid.x + gid.y * groups.x * WORKGROUP;
}

// Infinity or NaN, read from the exponent bits: comparisons may be folded away by compilers that assume
// finite arithmetic, bit patterns are not.
fn is_not_finite(x: f32) -> bool {
    return (bitcast<u32>(x) & 0x7f800000u) == 0x7f800000u;
}

// (sin x, cos x) to about 1e-7 absolute for moderate |x|. WGSL leaves the accuracy of sin and cos to the
// implementation (2⁻¹¹ absolute is allowed), so this reduces x by multiples of π/2 and evaluates Taylor
// polynomials on [−π/4, π/4], whose truncation error is below 2e-9 there.
fn sin_cos_accurate(x: f32) -> vec2<f32> {
    let k = round(x / HALF_PI);
    let t = (x - k * HALF_PI_HI) - k * HALF_PI_LO;
    let t2 = t * t;
    let s = t * (1.0 + t2 * (-1.0 / 6.0 + t2 * (1.0 / 120.0 + t2 * (-1.0 / 5040.0 + t2 * (1.0 / 362880.0)))));
    let c = 1.0 + t2 * (-0.5 + t2 * (1.0 / 24.0 + t2 * (-1.0 / 720.0 + t2 * (1.0 / 40320.0 + t2 * (-1.0 / 3628800.0)))));
    let quadrant = ((i32(k) % 4) + 4) % 4;
    switch quadrant {
        case 1: {
            return vec2<f32>(c, -s);
        }
        case 2: {
            return vec2<f32>(-s, -c);
        }
        case 3: {
            return vec2<f32>(-c, s);
        }
        default: {
            return vec2<f32>(s, c);
        }
    }
}

@compute @workgroup_size(64)
fn retract_inverse_ranges(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) groups: vec3<u32>) {
    let k = linear_index(gid, groups);
    if (k >= params.column_count) {
        return;
    }
    let n = params.free_dim;
    let base = k * params.rows;
    // E_kᵀ Δξ nearly cancels u_k where the pose step explains the patch's residuals, so it is formed to about
    // twice f32's digits: Δξ arrives as hi + lo, fma gives each product's rounding error, and the sum is
    // compensated (Neumaier). A compiler that folded the compensation away would leave plain f32 accuracy.
    var moved = 0.0;
    var compensation = 0.0;
    for (var r = 0u; r < n; r = r + 1u) {
        let e = column_out[base + r];
        let hi = step_poses[r];
        let product = e * hi;
        compensation = compensation + fma(e, hi, -product) + e * step_poses[n + r];
        let total = moved + product;
        if (abs(moved) >= abs(product)) {
            compensation = compensation + ((moved - total) + product);
        } else {
            compensation = compensation + ((product - total) + moved);
        }
        moved = total;
    }
    let q = 1.0 / (column_out[base + n] + params.depth_damping);
    let step = ((column_out[base + n + 1u] - moved) - compensation) * q;
    if (is_not_finite(step)) {
        atomicOr(&status[0], NOT_FINITE);
    }
    var d = vec2<f32>(columns[k].inverse_range, ranges_lo[k] + step);
    if (d.x + d.y > params.max_inverse_range) {
        d = vec2<f32>(params.reset_inverse_range, 0.0);
    }
    if (d.x + d.y < params.min_inverse_range) {
        d = vec2<f32>(params.min_inverse_range, 0.0);
    }
    retracted_ranges[k] = d;
}

// Coefficients (A, B) of V(ω) = I + A [ω]× + B [ω]×²: A = (1 − cos θ)/θ², B = (θ − sin θ)/θ³.
fn left_jacobian_coefficients(theta: f32) -> vec2<f32> {
    let t2 = theta * theta;
    if (theta < SERIES_THETA) {
        return vec2<f32>(
            0.5 + t2 * (-1.0 / 24.0 + t2 * (1.0 / 720.0 + t2 * (-1.0 / 40320.0))),
            1.0 / 6.0 + t2 * (-1.0 / 120.0 + t2 * (1.0 / 5040.0 + t2 * (-1.0 / 362880.0))),
        );
    }
    let sc = sin_cos_accurate(theta);
    return vec2<f32>((1.0 - sc.y) / t2, (theta - sc.x) / (t2 * theta));
}

// Hamilton product a ⊗ b of (x, y, z, w) quaternions.
fn quaternion_product(a: vec4<f32>, b: vec4<f32>) -> vec4<f32> {
    return vec4<f32>(a.w * b.xyz + b.w * a.xyz + cross(a.xyz, b.xyz), a.w * b.w - dot(a.xyz, b.xyz));
}

@compute @workgroup_size(64)
fn retract_poses(@builtin(global_invocation_id) gid: vec3<u32>) {
    let l = gid.x;
    if (l >= params.free_poses) {
        return;
    }
    let tau = vec3<f32>(step_poses[6u * l], step_poses[6u * l + 1u], step_poses[6u * l + 2u]);
    let omega = vec3<f32>(step_poses[6u * l + 3u], step_poses[6u * l + 4u], step_poses[6u * l + 5u]);
    let theta2 = dot(omega, omega);
    // exp(ω) = (imag ω, real); `real_minus_one` keeps the digits that `real` ≈ 1 would lose.
    var imag: f32;
    var real: f32;
    var real_minus_one: f32;
    if (theta2 < EXP_TAYLOR_THETA2) {
        let theta4 = theta2 * theta2;
        imag = 0.5 - theta2 / 48.0 + theta4 / 3840.0;
        real_minus_one = -theta2 / 8.0 + theta4 / 384.0;
        real = 1.0 + real_minus_one;
    } else {
        let theta = sqrt(theta2);
        let sc = sin_cos_accurate(0.5 * theta);
        imag = sc.x / theta;
        real = sc.y;
        let quarter = sin_cos_accurate(0.25 * theta).x;
        real_minus_one = -2.0 * quarter * quarter;
    }
    let delta_vector = omega * imag;
    let ab = left_jacobian_coefficients(sqrt(theta2));
    let w_tau = cross(omega, tau);
    let delta_translation = tau + ab.x * w_tau + ab.y * cross(omega, w_tau);

    let pose = poses[l];
    // q' = exp(ω) ⊗ q = q + (imag ω, real − 1) ⊗ q, unnormalised like exp(ω) here; the host normalises.
    let rotation_step = quaternion_product(vec4<f32>(delta_vector, real_minus_one), pose.rotation_hi);
    // t' = R t + t_δ = t + (R t − t) + t_δ with R the normalised exp(ω).
    let unit = vec4<f32>(delta_vector, real) / length(vec4<f32>(delta_vector, real));
    let t = pose.translation_hi.xyz;
    let twice = 2.0 * cross(unit.xyz, t);
    let translation_step = unit.w * twice + cross(unit.xyz, twice) + delta_translation;
    retracted_poses[l] = FreePose(
        pose.rotation_hi,
        pose.rotation_lo + rotation_step,
        pose.translation_hi,
        vec4<f32>(pose.translation_lo.xyz + translation_step, 0.0),
    );
}
