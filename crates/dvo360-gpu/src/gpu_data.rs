//! Host mirrors of the WGSL structs of `shaders/ba_assembly.wgsl`. Each is `#[repr(C)]`, padded explicitly to
//! the WGSL layout, with its size checked at compile time.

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
    /// Padding up to the 8-byte alignment of `vec2<f32>`.
    pub pad: [u32; 2],
    /// Target pixel.
    pub target_px: [f32; 2],
    /// Confidence per axis.
    pub weight: [f32; 2],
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

/// Floats per edge in the Jacobian buffer (`JAC_STRIDE` in WGSL).
pub const JAC_STRIDE: usize = 32;
/// Floats per pair in the pair output (`PAIR_STRIDE` in WGSL).
pub const PAIR_STRIDE: usize = 160;
/// Workgroup size of every kernel (`WORKGROUP` in WGSL).
pub const WORKGROUP: u32 = 64;

const _: () = assert!(std::mem::size_of::<Params>() == 64);
const _: () = assert!(std::mem::size_of::<Pose>() == 48);
const _: () = assert!(std::mem::size_of::<Edge>() == 48);
const _: () = assert!(std::mem::size_of::<Column>() == 16);
