//! The Schur complement on the GPU (`shaders/ba_schur.wgsl`): `S = B − E diag(Q) Eᵀ` and `y = v − E Q u` from
//! the assembly's pair and column outputs, without reading `B` or `E` back.
//!
//! The host lists, per 6×6 block `(a ≤ b)` of `S`, the pair sub-blocks that add to `B_ab` (in pair order), the
//! pair sub-vectors that add to `v_a` (diagonal blocks), and the patch columns whose `E` has rows in both `a`
//! and `b` (in column order). The lists depend only on the graph and the window and are rebuilt when either
//! changes.

use dvo360_core::ba::{PoseWindow, ReducedSystem};

use crate::buffers::GrowBuffer;
use crate::gpu_data::{self, PAIR_RHS, PAIR_STRIDE, SchurBlock};
use crate::pipeline::{MAX_GROUPS, bind_buffers, build_kernels, read_back, storage_entry, uniform_entry};
use crate::state::{AssemblyBuffers, Structure, Uploaded};
use crate::{BA_SCHUR_WGSL, GpuError};

/// Offset of the sub-block of half `(row_half, col_half)` in a pair's 12×12 block (row-major).
fn sub_block(pair: usize, row_half: usize, col_half: usize) -> u32 {
    (pair * PAIR_STRIDE + 72 * row_half + 6 * col_half) as u32
}

/// Index of block `(a, b)`, `a ≤ b < free_poses`, in row-major upper-triangle order.
fn block_index(a: usize, b: usize, free_poses: usize) -> usize {
    a * free_poses - a * (a + 1) / 2 + b
}

/// The per-block contribution lists of one graph and window.
#[derive(Debug, Default)]
pub(crate) struct BlockLists {
    key: Option<(u64, PoseWindow)>,
    pub(crate) blocks: Vec<SchurBlock>,
    pub(crate) pairs: Vec<u32>,
    pub(crate) columns: Vec<u32>,
    by_block_pairs: Vec<Vec<u32>>,
    by_block_rhs: Vec<Vec<u32>>,
    by_block_columns: Vec<Vec<u32>>,
    touched: Vec<u32>,
}

impl BlockLists {
    /// Rebuilds the lists for `structure` (whose edges are `edges`, with their free slots) and `window`,
    /// unless they were built for the same ones.
    pub(crate) fn rebuild(&mut self, structure: &Structure, edges: &[gpu_data::Edge], window: PoseWindow) {
        let key = (structure.version, window);
        if self.key == Some(key) {
            return;
        }
        self.key = Some(key);
        let free_poses = window.len();
        let count = free_poses * (free_poses + 1) / 2;
        for lists in [
            &mut self.by_block_pairs,
            &mut self.by_block_rhs,
            &mut self.by_block_columns,
        ] {
            lists.iter_mut().for_each(Vec::clear);
            lists.resize_with(count, Vec::new);
        }

        for (p, &(i, j)) in structure.pairs.iter().enumerate() {
            let slots = [window.free_index(i as usize), window.free_index(j as usize)];
            for (row_half, row_slot) in slots.iter().enumerate() {
                let Some(a) = *row_slot else { continue };
                for (col_half, col_slot) in slots.iter().enumerate() {
                    let Some(b) = *col_slot else { continue };
                    if a <= b {
                        self.by_block_pairs[block_index(a, b, free_poses)]
                            .push(sub_block(p, row_half, col_half));
                    }
                }
                self.by_block_rhs[block_index(a, a, free_poses)]
                    .push((p * PAIR_STRIDE + PAIR_RHS + 6 * row_half) as u32);
            }
        }

        for (column, range) in structure.column_ranges.iter().enumerate() {
            self.touched.clear();
            let first = range[0] as usize;
            for &e in &structure.column_edges[first..first + range[1] as usize] {
                let edge = &edges[e as usize];
                for slot in [edge.slot_source, edge.slot_target] {
                    if let Ok(slot) = u32::try_from(slot) {
                        self.touched.push(slot);
                    }
                }
            }
            self.touched.sort_unstable();
            self.touched.dedup();
            for (n, &a) in self.touched.iter().enumerate() {
                for &b in &self.touched[n..] {
                    self.by_block_columns[block_index(a as usize, b as usize, free_poses)]
                        .push(column as u32);
                }
            }
        }

        self.blocks.clear();
        self.pairs.clear();
        self.columns.clear();
        for a in 0..free_poses {
            for b in a..free_poses {
                let index = block_index(a, b, free_poses);
                let pair_start = self.pairs.len() as u32;
                self.pairs.extend_from_slice(&self.by_block_pairs[index]);
                let rhs_start = self.pairs.len() as u32;
                self.pairs.extend_from_slice(&self.by_block_rhs[index]);
                let column_start = self.columns.len() as u32;
                self.columns.extend_from_slice(&self.by_block_columns[index]);
                self.blocks.push(SchurBlock {
                    row_slot: a as u32,
                    col_slot: b as u32,
                    pair_start,
                    pair_count: rhs_start - pair_start,
                    column_start,
                    column_count: self.columns.len() as u32 - column_start,
                    rhs_start,
                    rhs_count: self.pairs.len() as u32 - rhs_start,
                });
            }
        }
    }
}

/// The Schur kernels, their buffers and the block lists.
#[derive(Debug)]
pub(crate) struct SchurKernels {
    layout: wgpu::BindGroupLayout,
    blocks_pipeline: wgpu::ComputePipeline,
    cost_pipeline: wgpu::ComputePipeline,
    params: GrowBuffer,
    blocks: GrowBuffer,
    block_pairs: GrowBuffer,
    block_columns: GrowBuffer,
    reduced: GrowBuffer,
    staging: GrowBuffer,
    bind_group: Option<wgpu::BindGroup>,
    bound_generation: u64,
    lists: BlockLists,
    free_dim: usize,
    readback: Vec<f32>,
}

impl SchurKernels {
    pub(crate) fn new(device: &wgpu::Device) -> Self {
        let mut entries = vec![uniform_entry(0)];
        for binding in 1..=6 {
            entries.push(storage_entry(binding, binding != 6));
        }
        let (layout, [blocks_pipeline, cost_pipeline]) = build_kernels(
            device,
            "ba_schur.wgsl",
            BA_SCHUR_WGSL,
            "ba schur",
            &entries,
            ["reduce_schur", "reduce_cost"],
        );
        let storage = wgpu::BufferUsages::STORAGE | wgpu::BufferUsages::COPY_DST;
        Self {
            blocks_pipeline,
            cost_pipeline,
            layout,
            params: GrowBuffer::new(
                device,
                "ba schur params",
                wgpu::BufferUsages::UNIFORM | wgpu::BufferUsages::COPY_DST,
            ),
            blocks: GrowBuffer::new(device, "ba schur blocks", storage),
            block_pairs: GrowBuffer::new(device, "ba schur block pairs", storage),
            block_columns: GrowBuffer::new(device, "ba schur block columns", storage),
            reduced: GrowBuffer::new(
                device,
                "ba reduced system",
                wgpu::BufferUsages::STORAGE | wgpu::BufferUsages::COPY_SRC,
            ),
            staging: GrowBuffer::new(
                device,
                "ba reduced readback",
                wgpu::BufferUsages::MAP_READ | wgpu::BufferUsages::COPY_DST,
            ),
            bind_group: None,
            bound_generation: 0,
            lists: BlockLists::default(),
            free_dim: 0,
            readback: Vec::new(),
        }
    }

    fn reduced_bytes(&self) -> u64 {
        let n = self.free_dim;
        ((n * n + n + 2) * std::mem::size_of::<f32>()) as u64
    }

    /// Builds the block lists and uploads them with the parameters; rebinds when a buffer changed.
    #[allow(clippy::too_many_arguments)]
    pub(crate) fn prepare(
        &mut self,
        device: &wgpu::Device,
        queue: &wgpu::Queue,
        structure: &Structure,
        edges: &[gpu_data::Edge],
        window: PoseWindow,
        up: &Uploaded,
        depth_damping: f64,
        assembly: &AssemblyBuffers,
        generation: u64,
    ) -> Result<(), GpuError> {
        let free_poses = window.len();
        let blocks = free_poses * (free_poses + 1) / 2;
        if blocks > MAX_GROUPS as usize {
            return Err(GpuError::TooLarge {
                what: "6×6 blocks of the reduced system",
                requested: blocks,
                max: MAX_GROUPS as usize,
            });
        }
        self.lists.rebuild(structure, edges, window);
        self.free_dim = up.free_dim;
        let params = gpu_data::SchurParams {
            free_poses: free_poses as u32,
            free_dim: up.free_dim as u32,
            rows: (up.free_dim + 2) as u32,
            column_count: up.columns as u32,
            pair_count: up.pair_count as u32,
            block_count: blocks as u32,
            depth_damping: depth_damping as f32,
            pad: 0,
        };
        let mut grown = false;
        grown |= self.params.write(device, queue, bytemuck::bytes_of(&params));
        grown |= self
            .blocks
            .write(device, queue, bytemuck::cast_slice(&self.lists.blocks));
        grown |= self
            .block_pairs
            .write(device, queue, bytemuck::cast_slice(&self.lists.pairs));
        grown |= self
            .block_columns
            .write(device, queue, bytemuck::cast_slice(&self.lists.columns));
        let bytes = self.reduced_bytes();
        grown |= self.reduced.ensure(device, bytes);
        self.staging.ensure(device, bytes);
        if grown || self.bind_group.is_none() || self.bound_generation != generation {
            let buffers = [
                self.params.buffer(),
                assembly.pair_out.buffer(),
                assembly.column_out.buffer(),
                self.blocks.buffer(),
                self.block_pairs.buffer(),
                self.block_columns.buffer(),
                self.reduced.buffer(),
            ];
            self.bind_group = Some(bind_buffers(device, &self.layout, "ba schur", &buffers));
            self.bound_generation = generation;
        }
        Ok(())
    }

    /// Records the block and cost kernels into `pass`, after the assembly kernels.
    pub(crate) fn encode(&self, pass: &mut wgpu::ComputePass<'_>) {
        let Some(bind_group) = &self.bind_group else {
            return;
        };
        pass.set_bind_group(0, bind_group, &[]);
        if !self.lists.blocks.is_empty() {
            pass.set_pipeline(&self.blocks_pipeline);
            pass.dispatch_workgroups(self.lists.blocks.len() as u32, 1, 1);
        }
        pass.set_pipeline(&self.cost_pipeline);
        pass.dispatch_workgroups(1, 1, 1);
    }

    /// Records the copy of the reduced system into the readback buffer.
    pub(crate) fn copy_out(&self, encoder: &mut wgpu::CommandEncoder) {
        encoder.copy_buffer_to_buffer(
            self.reduced.buffer(),
            0,
            self.staging.buffer(),
            0,
            self.reduced_bytes(),
        );
    }

    /// After the submission: reads `S`, `y`, the cost and the valid-edge count into `out`.
    pub(crate) fn read(
        &mut self,
        device: &wgpu::Device,
        free_poses: usize,
        out: &mut ReducedSystem,
    ) -> Result<(), GpuError> {
        read_back(
            device,
            self.staging.buffer(),
            self.reduced_bytes(),
            "reduced system",
            &mut self.readback,
        )?;
        out.reset(free_poses);
        let n = out.pose_dim();
        let (s, rest) = self.readback.split_at(n * n);
        for (to, from) in out.s.iter_mut().zip(s) {
            *to = f64::from(*from);
        }
        for (to, from) in out.y.iter_mut().zip(rest) {
            *to = f64::from(*from);
        }
        out.cost = rest.get(n).map_or(0.0, |&c| f64::from(c));
        out.valid_edges = rest.get(n + 1).map_or(0, |&v| v as usize);
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn blocks_are_numbered_row_by_row_over_the_upper_triangle() {
        let mut expected = 0;
        for n in [1, 2, 5, 10] {
            expected = 0;
            for a in 0..n {
                for b in a..n {
                    assert_eq!(block_index(a, b, n), expected, "({a}, {b}) of {n}");
                    expected += 1;
                }
            }
        }
        assert_eq!(expected, 55);
    }
}
