//! The device-side state of the assembly that the Schur and retraction kernels read as well: the edge
//! orderings of the graph ([`Structure`]), the assembly's buffers ([`AssemblyBuffers`]) and the sizes of the
//! last upload ([`Uploaded`]).

use dvo360_core::ba::{Edge as CoreEdge, PatchColumns};

use crate::buffers::GrowBuffer;

/// Edge orderings that depend only on the graph: rebuilt when the edges or the columns change.
#[derive(Debug, Default)]
pub(crate) struct Structure {
    edges: Vec<CoreEdge>,
    column_count: usize,
    /// Bumped on every rebuild, so that structures derived from this one know when to follow.
    pub(crate) version: u64,
    /// Distinct `(source, target)` frame pairs, sorted.
    pub(crate) pairs: Vec<(u32, u32)>,
    /// Pair of each edge.
    pub(crate) pair_of_edge: Vec<u32>,
    /// `(start, count)` in `pair_edges` per pair.
    pub(crate) pair_ranges: Vec<[u32; 2]>,
    /// Edges grouped by pair, in edge order within a pair.
    pub(crate) pair_edges: Vec<u32>,
    /// `(start, count)` in `column_edges` per patch column.
    pub(crate) column_ranges: Vec<[u32; 2]>,
    /// Edges grouped by patch column, in edge order within a column.
    pub(crate) column_edges: Vec<u32>,
}

impl Structure {
    /// Rebuilds the orderings for `edges` and `columns`, unless they are those of the last rebuild.
    pub(crate) fn rebuild(&mut self, edges: &[CoreEdge], columns: &PatchColumns) {
        if self.edges == edges && self.column_count == columns.len() {
            return;
        }
        self.version += 1;
        self.edges.clear();
        self.edges.extend_from_slice(edges);
        self.column_count = columns.len();

        // Pairs: edges sorted by (source, target), then by position, so each pair's sum has a fixed order.
        self.pair_edges.clear();
        self.pair_edges.extend(0..edges.len() as u32);
        self.pair_edges.sort_unstable_by_key(|&e| {
            let edge = &edges[e as usize];
            (edge.source, edge.target, e)
        });
        self.pairs.clear();
        self.pair_ranges.clear();
        self.pair_of_edge.clear();
        self.pair_of_edge.resize(edges.len(), 0);
        for (position, &e) in self.pair_edges.iter().enumerate() {
            let edge = &edges[e as usize];
            let key = (edge.source, edge.target);
            if self.pairs.last() != Some(&key) {
                self.pairs.push(key);
                self.pair_ranges.push([position as u32, 0]);
            }
            self.pair_of_edge[e as usize] = (self.pairs.len() - 1) as u32;
            if let Some(range) = self.pair_ranges.last_mut() {
                range[1] += 1;
            }
        }

        // Columns: a counting sort by patch column keeps edge order within a column.
        self.column_ranges.clear();
        self.column_ranges.resize(columns.len(), [0, 0]);
        for &column in &columns.of_edge {
            self.column_ranges[column as usize][1] += 1;
        }
        let mut start = 0;
        for range in &mut self.column_ranges {
            range[0] = start;
            start += range[1];
        }
        self.column_edges.clear();
        self.column_edges.resize(edges.len(), 0);
        let mut fill: Vec<u32> = self.column_ranges.iter().map(|r| r[0]).collect();
        for (e, &column) in columns.of_edge.iter().enumerate() {
            let slot = &mut fill[column as usize];
            self.column_edges[*slot as usize] = e as u32;
            *slot += 1;
        }
    }
}

/// The assembly's buffers: its inputs, the per-edge Jacobians, the pair and column sums the Schur and
/// retraction kernels read, and the readback copies of those sums.
#[derive(Debug)]
pub(crate) struct AssemblyBuffers {
    pub(crate) params: GrowBuffer,
    pub(crate) poses: GrowBuffer,
    pub(crate) columns: GrowBuffer,
    pub(crate) edges: GrowBuffer,
    pub(crate) jac: GrowBuffer,
    pub(crate) pair_ranges: GrowBuffer,
    pub(crate) pair_edges: GrowBuffer,
    pub(crate) column_ranges: GrowBuffer,
    pub(crate) column_edges: GrowBuffer,
    pub(crate) pair_out: GrowBuffer,
    pub(crate) column_out: GrowBuffer,
    pub(crate) pair_staging: GrowBuffer,
    pub(crate) column_staging: GrowBuffer,
}

impl AssemblyBuffers {
    /// Minimal buffers on `device`; they grow with the problems.
    pub(crate) fn new(device: &wgpu::Device) -> Self {
        let storage = wgpu::BufferUsages::STORAGE | wgpu::BufferUsages::COPY_DST;
        let output = wgpu::BufferUsages::STORAGE | wgpu::BufferUsages::COPY_SRC;
        let staging = wgpu::BufferUsages::MAP_READ | wgpu::BufferUsages::COPY_DST;
        Self {
            params: GrowBuffer::new(
                device,
                "ba params",
                wgpu::BufferUsages::UNIFORM | wgpu::BufferUsages::COPY_DST,
            ),
            poses: GrowBuffer::new(device, "ba poses", storage),
            columns: GrowBuffer::new(device, "ba columns", storage),
            edges: GrowBuffer::new(device, "ba edges", storage),
            jac: GrowBuffer::new(device, "ba jacobians", wgpu::BufferUsages::STORAGE),
            pair_ranges: GrowBuffer::new(device, "ba pair ranges", storage),
            pair_edges: GrowBuffer::new(device, "ba pair edges", storage),
            column_ranges: GrowBuffer::new(device, "ba column ranges", storage),
            column_edges: GrowBuffer::new(device, "ba column edges", storage),
            pair_out: GrowBuffer::new(device, "ba pair sums", output),
            column_out: GrowBuffer::new(device, "ba column sums", output),
            pair_staging: GrowBuffer::new(device, "ba pair readback", staging),
            column_staging: GrowBuffer::new(device, "ba column readback", staging),
        }
    }

    /// The buffers of the assembly bind group, in binding order.
    pub(crate) fn bindings(&self) -> [&wgpu::Buffer; 11] {
        [
            self.params.buffer(),
            self.poses.buffer(),
            self.columns.buffer(),
            self.edges.buffer(),
            self.jac.buffer(),
            self.pair_ranges.buffer(),
            self.pair_edges.buffer(),
            self.column_ranges.buffer(),
            self.column_edges.buffer(),
            self.pair_out.buffer(),
            self.column_out.buffer(),
        ]
    }
}

/// What `GpuAssembly::upload` prepared: the sizes of the dispatches and of the outputs.
#[derive(Clone, Copy, Debug)]
pub(crate) struct Uploaded {
    /// Edges.
    pub(crate) edges: usize,
    /// Distinct frame pairs.
    pub(crate) pair_count: usize,
    /// `6 N_p`.
    pub(crate) free_dim: usize,
    /// Patch columns.
    pub(crate) columns: usize,
    /// Bytes of the pair sums.
    pub(crate) pair_bytes: u64,
    /// Bytes of the column sums.
    pub(crate) column_bytes: u64,
}
