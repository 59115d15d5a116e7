//! Host mirrors of the WGSL structs of `shaders/ba_assembly.wgsl`, `shaders/ba_schur.wgsl` and
//! `shaders/ba_retract.wgsl`. Each is `#[repr(C)]`, padded explicitly to the WGSL layout, with its size checked
//! at compile time.

use bytemuck::{Pod, Zeroable};

/// `Params`: intrinsics, mask thresholds and counts of one pass.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, Pod, Zeroable)]
pub struct Params {
    /// Feature-grid intrinsics.
    pub fx: f32,
    /// See `fx`.
    pub fy: f32,
    /// See `fx`.
    pub cx: f32,
    /// See `fx`.
    pub cy: f32,
    /// `2π f_x`, the width of a full turn.
    pub width: f32,
    /// Residual-norm mask threshold.
    pub max_residual: f32,
    /// Range guard threshold.
    pub min_range: f32,
    /// Inverse range used below `min_range` by the threshold guard.
    pub fallback_inverse_range: f32,
    /// Image-bounds margin of the mask.
    pub bounds_margin: f32,
    /// 1: wrap the longitude residual.
    pub seam_aware: u32,
    /// Number of edges.
    pub edge_count: u32,
    /// `6 N_p`.
    pub free_dim: u32,
    /// Number of patch columns.
    pub column_count: u32,
    /// 1: threshold guard (bundle adjustment); 0: clamp guard.
    pub guard_threshold: u32,
    /// Padding.
    pub pad: [u32; 2],
}

/// `Pose`: the rows of `[R | t]` of a frame pair's relative pose `T_j T_i⁻¹`.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, Pod, Zeroable)]
pub struct Pose {
    /// Rows `(R_r0, R_r1, R_r2, t_r)`.
    pub rows: [[f32; 4]; 3],
}

/// `Edge`: indices, free-pose slots (−1 when fixed), target pixel and confidence.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, Pod, Zeroable)]
pub struct Edge {
    /// Source pose.
    pub source: u32,
    /// Target pose.
    pub target: u32,
    /// Patch column.
    pub column: u32,
    /// Free slot of the source pose, or −1.
    pub slot_source: i32,
    /// Free slot of the target pose, or −1.
    pub slot_target: i32,
    /// Frame pair, an index into the relative poses.
    pub pair: u32,
    /// Target pixel.
    pub target_px: [f32; 2],
    /// `(cos λ, sin λ, cos φ, sin φ)` of the target pixel's longitude λ and latitude φ, from which the shader
    /// forms the residual as a small angle.
    pub target_dir: [f32; 4],
    /// Confidence per axis.
    pub weight: [f32; 2],
    /// Padding up to the 16-byte alignment of `vec4<f32>`.
    pub pad: [u32; 2],
}

/// `Column`: a patch's unit bearing and inverse range.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, Pod, Zeroable)]
pub struct Column {
    /// Unit bearing in the source frame.
    pub bearing: [f32; 3],
    /// Inverse range.
    pub inverse_range: f32,
}

/// `SchurParams` of `ba_schur.wgsl`: the sizes of one reduction and the depth damping.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, Pod, Zeroable)]
pub struct SchurParams {
    /// `N_p`.
    pub free_poses: u32,
    /// `6 N_p`.
    pub free_dim: u32,
    /// Floats per patch column of the assembly's column output: `6 N_p + 2`.
    pub rows: u32,
    /// Number of patch columns.
    pub column_count: u32,
    /// Number of frame pairs.
    pub pair_count: u32,
    /// Number of 6×6 blocks `(a ≤ b)` of `S`.
    pub block_count: u32,
    /// `λ_d`, added to `C` before inversion.
    pub depth_damping: f32,
    /// Padding.
    pub pad: u32,
}

/// `SchurBlock` of `ba_schur.wgsl`: one 6×6 block of `S` and its ranges in the contribution lists.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Pod, Zeroable)]
pub struct SchurBlock {
    /// Free slot `a` of the block's rows.
    pub row_slot: u32,
    /// Free slot `b ≥ a` of the block's columns.
    pub col_slot: u32,
    /// Start of the pair sub-blocks adding to `B_ab` in the pair list.
    pub pair_start: u32,
    /// Their number.
    pub pair_count: u32,
    /// Start of the patch columns with rows in both poses in the column list.
    pub column_start: u32,
    /// Their number.
    pub column_count: u32,
    /// Start of the pair sub-vectors adding to `v_a` in the pair list (diagonal blocks).
    pub rhs_start: u32,
    /// Their number (0 off the diagonal).
    pub rhs_count: u32,
}

/// `RetractParams` of `ba_retract.wgsl`: sizes, the depth damping and the inverse-range clamps.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, Pod, Zeroable)]
pub struct RetractParams {
    /// `N_p`.
    pub free_poses: u32,
    /// `6 N_p`.
    pub free_dim: u32,
    /// Floats per patch column of the assembly's column output: `6 N_p + 2`.
    pub rows: u32,
    /// Number of patch columns.
    pub column_count: u32,
    /// `λ_d`, added to `C` before inversion.
    pub depth_damping: f32,
    /// An inverse range above this is reset.
    pub max_inverse_range: f32,
    /// The value it is reset to.
    pub reset_inverse_range: f32,
    /// The floor of every inverse range.
    pub min_inverse_range: f32,
}

/// `FreePose` of `ba_retract.wgsl`: a free pose `cam_from_world`, each value the unevaluated sum hi + lo of
/// two f32.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, Pod, Zeroable)]
pub struct FreePose {
    /// Quaternion `(x, y, z, w)`, hi parts.
    pub rotation_hi: [f32; 4],
    /// Quaternion, lo parts.
    pub rotation_lo: [f32; 4],
    /// Translation, hi parts; the fourth entry is unused.
    pub translation_hi: [f32; 4],
    /// Translation, lo parts; the fourth entry is unused.
    pub translation_lo: [f32; 4],
}

impl FreePose {
    /// Splits a quaternion `(x, y, z, w)` and a translation into hi and lo parts.
    #[must_use]
    pub fn split(rotation: [f64; 4], translation: [f64; 3]) -> Self {
        let (rotation_hi, rotation_lo) = split4(rotation);
        let (translation_hi, translation_lo) = split4([translation[0], translation[1], translation[2], 0.0]);
        Self {
            rotation_hi,
            rotation_lo,
            translation_hi,
            translation_lo,
        }
    }

    /// The quaternion `(x, y, z, w)` and the translation as f64 sums of their parts.
    #[must_use]
    pub fn join(&self) -> ([f64; 4], [f64; 3]) {
        let sum = |hi: &[f32; 4], lo: &[f32; 4], i: usize| f64::from(hi[i]) + f64::from(lo[i]);
        let (q, t) = (
            [0, 1, 2, 3].map(|i| sum(&self.rotation_hi, &self.rotation_lo, i)),
            [0, 1, 2].map(|i| sum(&self.translation_hi, &self.translation_lo, i)),
        );
        (q, t)
    }
}

/// `v` as `hi + lo` with `hi` the nearest f32 and `lo` the nearest f32 to the remainder.
#[must_use]
pub fn split(v: f64) -> (f32, f32) {
    let hi = v as f32;
    (hi, (v - f64::from(hi)) as f32)
}

fn split4(v: [f64; 4]) -> ([f32; 4], [f32; 4]) {
    let parts = v.map(split);
    (parts.map(|p| p.0), parts.map(|p| p.1))
}

/// Floats per edge in the Jacobian buffer (`JAC_STRIDE` in WGSL).
pub const JAC_STRIDE: usize = 32;
/// Floats per pair in the pair output (`PAIR_STRIDE` in WGSL).
pub const PAIR_STRIDE: usize = 160;
/// Workgroup size of every kernel but the Schur blocks (`WORKGROUP` in WGSL).
pub const WORKGROUP: u32 = 64;
/// Offset of the 12-vector `JᵀWr` in a pair's output.
pub const PAIR_RHS: usize = 144;

const _: () = assert!(std::mem::size_of::<Params>() == 64);
const _: () = assert!(std::mem::size_of::<Pose>() == 48);
const _: () = assert!(std::mem::size_of::<Edge>() == 64);
const _: () = assert!(std::mem::size_of::<Column>() == 16);
const _: () = assert!(std::mem::size_of::<SchurParams>() == 32);
const _: () = assert!(std::mem::size_of::<SchurBlock>() == 32);
const _: () = assert!(std::mem::size_of::<RetractParams>() == 32);
const _: () = assert!(std::mem::size_of::<FreePose>() == 64);
