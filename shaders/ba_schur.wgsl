// Schur complement of the ODBA normal equations on the inverse ranges (docs/pipeline.md §8.4), in f32:
//
//   S = B − E diag(Q) Eᵀ,   y = v − E Q u,   Q_k = 1/(C_k + λ_d),
//
// read from the outputs of ba_assembly.wgsl: the 12×12 blocks and 12-vectors per frame pair (`pair_out`) and
// the columns [E; C; u] per patch (`column_out`). The pose damping is added on the host, which solves S.
//
// 1. `reduce_schur`: one workgroup per 6×6 block (a ≤ b) of S. The host lists, for every block, the pair
//    sub-blocks that add to B_ab (and, on the diagonal, the pair sub-vectors that add to v_a) and the patch
//    columns whose E has rows in both poses a and b, each list in a fixed order. Lane l of an entry sums the
//    columns l, l + LANES, … of the list; the lanes are then added in lane order, so every sum has one owner
//    and a fixed order, and the result is deterministic (WGSL has no floating-point atomics). Diagonal blocks
//    compute their upper triangle and y_a; every entry is written to both triangles, so S is exactly symmetric.
// 2. `reduce_cost`: one invocation sums the cost and the valid-edge count over the pairs, in pair order.

struct SchurParams {
    free_poses: u32,
    free_dim: u32,
    // Floats per patch column in `column_out`: free_dim rows of E, then C, then u.
    rows: u32,
    column_count: u32,
    pair_count: u32,
    block_count: u32,
    depth_damping: f32,
    pad0: u32,
}

// One 6×6 block (row_slot ≤ col_slot) of S and its ranges in `block_pairs` and `block_columns`.
struct SchurBlock {
    row_slot: u32,
    col_slot: u32,
    pair_start: u32,
    pair_count: u32,
    column_start: u32,
    column_count: u32,
    rhs_start: u32,
    rhs_count: u32,
}

// Floats per pair in `pair_out` (as in ba_assembly.wgsl): 12×12 block, 12-vector, cost, valid count, pad.
const PAIR_STRIDE: u32 = 160u;
const COST_ENTRY: u32 = 156u;
// Entries of a block: its 36 values, then the 6 rows of y (diagonal blocks only).
const ENTRIES: u32 = 42u;
const LANES: u32 = 6u;

@group(0) @binding(0) var<uniform> params: SchurParams;
@group(0) @binding(1) var<storage, read> pair_out: array<f32>;
@group(0) @binding(2) var<storage, read> column_out: array<f32>;
@group(0) @binding(3) var<storage, read> blocks: array<SchurBlock>;
// Offsets into `pair_out`: of the 6×6 sub-block (row r, column c at + 12 r + c) for the B lists, of the
// 6-vector (row r at + r) for the rhs lists.
@group(0) @binding(4) var<storage, read> block_pairs: array<u32>;
@group(0) @binding(5) var<storage, read> block_columns: array<u32>;
// S (free_dim × free_dim, column-major), then y (free_dim), then cost and valid-edge count.
@group(0) @binding(6) var<storage, read_write> reduced: array<f32>;

var<workgroup> partial: array<f32, 252>;

@compute @workgroup_size(252)
fn reduce_schur(@builtin(workgroup_id) wid: vec3<u32>, @builtin(local_invocation_index) lid: u32) {
    let block = blocks[wid.x];
    let entry = lid % ENTRIES;
    let lane = lid / ENTRIES;
    let diagonal = block.row_slot == block.col_slot;
    let is_rhs = entry >= 36u;
    let r = select(entry / 6u, entry - 36u, is_rhs);
    let c = entry % 6u;
    let owned = select(!is_rhs, is_rhs || r <= c, diagonal);
    let n = params.free_dim;
    let row = 6u * block.row_slot + r;
    let col = 6u * block.col_slot + c;

    var eliminated = 0.0;
    if (owned) {
        let end = block.column_start + block.column_count;
        for (var i = block.column_start + lane; i < end; i = i + LANES) {
            let base = block_columns[i] * params.rows;
            let q = 1.0 / (column_out[base + n] + params.depth_damping);
            let other = select(column_out[base + col], column_out[base + n + 1u], is_rhs);
            eliminated = eliminated + q * (column_out[base + row] * other);
        }
    }
    partial[lid] = eliminated;
    workgroupBarrier();
    if (lane != 0u || !owned) {
        return;
    }
    var total = 0.0;
    for (var l = 0u; l < LANES; l = l + 1u) {
        total = total + partial[l * ENTRIES + entry];
    }
    var assembled = 0.0;
    if (is_rhs) {
        for (var i = 0u; i < block.rhs_count; i = i + 1u) {
            assembled = assembled + pair_out[block_pairs[block.rhs_start + i] + r];
        }
        reduced[n * n + row] = assembled - total;
    } else {
        for (var i = 0u; i < block.pair_count; i = i + 1u) {
            assembled = assembled + pair_out[block_pairs[block.pair_start + i] + 12u * r + c];
        }
        let value = assembled - total;
        reduced[col * n + row] = value;
        reduced[row * n + col] = value;
    }
}

@compute @workgroup_size(1)
fn reduce_cost() {
    var cost = 0.0;
    var valid = 0.0;
    for (var p = 0u; p < params.pair_count; p = p + 1u) {
        cost = cost + pair_out[p * PAIR_STRIDE + COST_ENTRY];
        valid = valid + pair_out[p * PAIR_STRIDE + COST_ENTRY + 1u];
    }
    let n = params.free_dim;
    reduced[n * n + n] = cost;
    reduced[n * n + n + 1u] = valid;
}
