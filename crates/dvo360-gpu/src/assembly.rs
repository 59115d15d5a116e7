//! [`GpuAssembly`]: the ODBA Hessian assembly on the GPU, behind `dvo360_core::ba::HessianAssembly`.
//!
//! Per call the host uploads poses, patch columns and edges and runs the three kernels of
//! `shaders/ba_assembly.wgsl`, which leave one 12×12 block (plus right-hand side and cost) per frame pair and
//! one `[E; C; u]` column per patch on the device. The edge orderings by pair and by patch are rebuilt only
//! when the edge list changes.
//!
//! - `linearize` reads those back and scatters the pair blocks into `B` and `v` in pair order.
//! - `reduce` runs the Schur kernels ([`crate::reduce`]) in the same submission and reads back only the
//!   reduced pose system; `back_substitute` then runs the retraction kernels ([`crate::retract`]) on the
//!   host's pose step and reads back only the retracted free poses and inverse ranges.

use std::sync::Arc;

use dvo360_core::ba::{
    AssemblyInput, BaParams, CostSummary, HessianAssembly, NormalEquations, Patch, PatchColumns, PoseWindow,
    ReducedSystem, ResidualMode,
};
use dvo360_core::camera::{Intrinsics, RangeGuard};
use dvo360_core::lie::Se3;

use crate::gpu_data::{self, JAC_STRIDE, PAIR_STRIDE};
use crate::pipeline::{
    MAX_GROUPS, bind_buffers, build_kernels, groups_for, read_back, storage_entry, uniform_entry,
};
use crate::reduce::SchurKernels;
use crate::retract::{RetractInput, RetractKernels};
use crate::state::{AssemblyBuffers, Structure, Uploaded};
use crate::{BA_ASSEMBLY_WGSL, GpuContext, GpuError};

/// The ODBA assembly on the GPU. Pipelines and the bind-group layout are built once in [`GpuAssembly::new`];
/// buffers grow to the largest problem seen.
#[derive(Debug)]
pub struct GpuAssembly {
    context: Arc<GpuContext>,
    layout: wgpu::BindGroupLayout,
    linearize: wgpu::ComputePipeline,
    reduce_pairs: wgpu::ComputePipeline,
    reduce_columns: wgpu::ComputePipeline,
    buffers: AssemblyBuffers,
    bind_group: Option<wgpu::BindGroup>,
    /// Bumped whenever an assembly buffer is replaced, so that the Schur and retraction bind groups, which
    /// read those buffers, are rebuilt.
    generation: u64,
    structure: Structure,
    schur: SchurKernels,
    retract: RetractKernels,
    /// The window and column count of the last [`HessianAssembly::reduce`], checked by `back_substitute`.
    reduced_for: Option<(PoseWindow, usize)>,
    host_relatives: Vec<gpu_data::Pose>,
    host_columns: Vec<gpu_data::Column>,
    host_edges: Vec<gpu_data::Edge>,
    pair_sums: Vec<f32>,
    column_sums: Vec<f32>,
}

impl GpuAssembly {
    /// Builds the pipelines on `context`.
    pub fn new(context: Arc<GpuContext>) -> Self {
        let device = &context.device;
        let mut entries = vec![uniform_entry(0)];
        for binding in 1..=10 {
            entries.push(storage_entry(binding, !matches!(binding, 4 | 9 | 10)));
        }
        let (layout, [linearize, reduce_pairs, reduce_columns]) = build_kernels(
            device,
            "ba_assembly.wgsl",
            BA_ASSEMBLY_WGSL,
            "ba assembly",
            &entries,
            ["linearize_edges", "reduce_pairs", "reduce_columns"],
        );
        let buffers = AssemblyBuffers::new(device);
        let schur = SchurKernels::new(device);
        let retract = RetractKernels::new(device);
        Self {
            context,
            layout,
            linearize,
            reduce_pairs,
            reduce_columns,
            buffers,
            bind_group: None,
            generation: 0,
            structure: Structure::default(),
            schur,
            retract,
            reduced_for: None,
            host_relatives: Vec::new(),
            host_columns: Vec::new(),
            host_edges: Vec::new(),
            pair_sums: Vec::new(),
            column_sums: Vec::new(),
        }
    }

    /// The context the kernels run on.
    #[must_use]
    pub fn context(&self) -> &GpuContext {
        &self.context
    }

    /// Uploads the problem and (re)builds the bind group; the kernels are recorded by [`Self::encode_assembly`].
    fn upload(&mut self, input: &AssemblyInput<'_>) -> Result<Uploaded, GpuError> {
        let AssemblyInput {
            problem,
            window,
            residual,
            columns,
            ..
        } = *input;
        let problem = &problem;
        let device = &self.context.device;
        let queue = &self.context.queue;
        let free_dim = 6 * window.len();
        if problem.edges.len() > u32::MAX as usize / JAC_STRIDE {
            return Err(GpuError::TooLarge {
                what: "edges",
                requested: problem.edges.len(),
                max: u32::MAX as usize / JAC_STRIDE,
            });
        }
        self.structure.rebuild(problem.edges, columns);
        let pair_count = self.structure.pairs.len();
        if pair_count > MAX_GROUPS as usize {
            return Err(GpuError::TooLarge {
                what: "frame pairs",
                requested: pair_count,
                max: MAX_GROUPS as usize,
            });
        }

        let intrinsics = &problem.intrinsics;
        let (guard_threshold, min_range, fallback) = match residual.guard {
            RangeGuard::Clamp { min_range } => (0, min_range, 0.0),
            RangeGuard::Threshold {
                min_range,
                fallback_inverse_range,
            } => (1, min_range, fallback_inverse_range),
        };
        let params = gpu_data::Params {
            fx: intrinsics.fx as f32,
            fy: intrinsics.fy as f32,
            cx: intrinsics.cx as f32,
            cy: intrinsics.cy as f32,
            width: intrinsics.width() as f32,
            max_residual: residual.max_residual as f32,
            min_range: min_range as f32,
            fallback_inverse_range: fallback as f32,
            bounds_margin: residual.bounds_margin as f32,
            seam_aware: u32::from(residual.mode == ResidualMode::SeamAware),
            edge_count: problem.edges.len() as u32,
            free_dim: free_dim as u32,
            column_count: columns.len() as u32,
            guard_threshold,
            pad: [0; 2],
        };

        // Relative poses in f64, rounded once: composing them in f32 per edge would cost digits.
        self.host_relatives.clear();
        self.host_relatives
            .extend(self.structure.pairs.iter().map(|&(i, j)| {
                let g = problem.poses[j as usize] * problem.poses[i as usize].inverse();
                let r = g.rotation_matrix();
                let t = g.translation;
                let row = |i: usize| [r[(i, 0)] as f32, r[(i, 1)] as f32, r[(i, 2)] as f32, t[i] as f32];
                gpu_data::Pose {
                    rows: [row(0), row(1), row(2)],
                }
            }));
        self.host_columns.clear();
        self.host_columns.extend(columns.patches.iter().map(|&k| {
            let patch = &problem.patches[k as usize];
            let b = intrinsics.pixel_to_bearing(patch.x, patch.y);
            gpu_data::Column {
                bearing: [b.x as f32, b.y as f32, b.z as f32],
                inverse_range: patch.inverse_range as f32,
            }
        }));
        let slot = |pose: u32| window.free_index(pose as usize).map_or(-1, |s| s as i32);
        self.host_edges.clear();
        self.host_edges
            .extend(problem.edges.iter().enumerate().map(|(e, edge)| gpu_data::Edge {
                source: edge.source,
                target: edge.target,
                column: columns.of_edge[e],
                slot_source: slot(edge.source),
                slot_target: slot(edge.target),
                pair: self.structure.pair_of_edge[e],
                target_px: [problem.targets[e][0] as f32, problem.targets[e][1] as f32],
                target_dir: target_direction(intrinsics, problem.targets[e]),
                weight: [problem.weights[e][0] as f32, problem.weights[e][1] as f32],
                pad: [0; 2],
            }));

        let b = &mut self.buffers;
        let s = &self.structure;
        let f32_bytes = std::mem::size_of::<f32>() as u64;
        let pair_bytes = (pair_count * PAIR_STRIDE) as u64 * f32_bytes;
        let column_bytes = ((free_dim + 2) * columns.len()) as u64 * f32_bytes;
        let mut grown = false;
        grown |= b.params.write(device, queue, bytemuck::bytes_of(&params));
        grown |= b
            .poses
            .write(device, queue, bytemuck::cast_slice(&self.host_relatives));
        grown |= b
            .columns
            .write(device, queue, bytemuck::cast_slice(&self.host_columns));
        grown |= b
            .edges
            .write(device, queue, bytemuck::cast_slice(&self.host_edges));
        grown |= b
            .jac
            .ensure(device, (problem.edges.len() * JAC_STRIDE) as u64 * f32_bytes);
        grown |= b
            .pair_ranges
            .write(device, queue, bytemuck::cast_slice(&s.pair_ranges));
        grown |= b
            .pair_edges
            .write(device, queue, bytemuck::cast_slice(&s.pair_edges));
        grown |= b
            .column_ranges
            .write(device, queue, bytemuck::cast_slice(&s.column_ranges));
        grown |= b
            .column_edges
            .write(device, queue, bytemuck::cast_slice(&s.column_edges));
        grown |= b.pair_out.ensure(device, pair_bytes);
        grown |= b.column_out.ensure(device, column_bytes);
        b.pair_staging.ensure(device, pair_bytes);
        b.column_staging.ensure(device, column_bytes);
        if grown || self.bind_group.is_none() {
            self.generation += 1;
            self.bind_group = Some(bind_buffers(device, &self.layout, "ba assembly", &b.bindings()));
        }
        Ok(Uploaded {
            edges: problem.edges.len(),
            pair_count,
            free_dim,
            columns: columns.len(),
            pair_bytes,
            column_bytes,
        })
    }

    /// Records the three assembly kernels into `pass`.
    fn encode_assembly(&self, pass: &mut wgpu::ComputePass<'_>, up: &Uploaded) {
        let Some(bind_group) = &self.bind_group else {
            return;
        };
        pass.set_bind_group(0, bind_group, &[]);
        if up.edges > 0 {
            let (x, y) = groups_for(up.edges);
            pass.set_pipeline(&self.linearize);
            pass.dispatch_workgroups(x, y, 1);
        }
        if up.pair_count > 0 {
            pass.set_pipeline(&self.reduce_pairs);
            pass.dispatch_workgroups(up.pair_count as u32, 1, 1);
        }
        if up.column_bytes > 0 {
            let (x, y) = groups_for((up.free_dim + 2) * up.columns);
            pass.set_pipeline(&self.reduce_columns);
            pass.dispatch_workgroups(x, y, 1);
        }
    }

    /// Uploads the problem, runs the assembly kernels and reads the pair and column sums back.
    fn run_kernels(&mut self, input: &AssemblyInput<'_>) -> Result<(), GpuError> {
        // The column outputs are overwritten: a pending reduction no longer matches them.
        self.reduced_for = None;
        let up = self.upload(input)?;
        let device = &self.context.device;
        let queue = &self.context.queue;
        let b = &self.buffers;
        let (pair_bytes, column_bytes) = (up.pair_bytes, up.column_bytes);
        let mut encoder = device.create_command_encoder(&wgpu::CommandEncoderDescriptor {
            label: Some("ba assembly"),
        });
        {
            let mut pass = encoder.begin_compute_pass(&wgpu::ComputePassDescriptor {
                label: Some("ba assembly"),
                timestamp_writes: None,
            });
            self.encode_assembly(&mut pass, &up);
        }
        if pair_bytes > 0 {
            encoder.copy_buffer_to_buffer(b.pair_out.buffer(), 0, b.pair_staging.buffer(), 0, pair_bytes);
        }
        if column_bytes > 0 {
            encoder.copy_buffer_to_buffer(
                b.column_out.buffer(),
                0,
                b.column_staging.buffer(),
                0,
                column_bytes,
            );
        }
        queue.submit([encoder.finish()]);

        read_back(
            device,
            b.pair_staging.buffer(),
            pair_bytes,
            "pair sums",
            &mut self.pair_sums,
        )?;
        read_back(
            device,
            b.column_staging.buffer(),
            column_bytes,
            "column sums",
            &mut self.column_sums,
        )?;
        Ok(())
    }
}

impl GpuAssembly {
    /// Uploads the problem, runs the assembly and Schur kernels in one submission and reads back only the
    /// reduced system.
    fn run_reduction(
        &mut self,
        input: &AssemblyInput<'_>,
        depth_damping: f64,
        out: &mut ReducedSystem,
    ) -> Result<(), GpuError> {
        let (window, columns) = (input.window, input.columns);
        self.reduced_for = None;
        let up = self.upload(input)?;
        let device = &self.context.device;
        let queue = &self.context.queue;
        self.schur.prepare(
            device,
            queue,
            &self.structure,
            &self.host_edges,
            window,
            &up,
            depth_damping,
            &self.buffers,
            self.generation,
        )?;
        let mut encoder = device.create_command_encoder(&wgpu::CommandEncoderDescriptor {
            label: Some("ba reduction"),
        });
        {
            let mut pass = encoder.begin_compute_pass(&wgpu::ComputePassDescriptor {
                label: Some("ba reduction"),
                timestamp_writes: None,
            });
            self.encode_assembly(&mut pass, &up);
            self.schur.encode(&mut pass);
        }
        self.schur.copy_out(&mut encoder);
        queue.submit([encoder.finish()]);
        self.schur.read(device, window.len(), out)?;
        self.reduced_for = Some((window, columns.len()));
        Ok(())
    }

    /// Checks that a back-substitution matches the pending reduction and the state it is asked to update.
    fn check_back_substitution(
        &self,
        step_poses: &[f64],
        params: &BaParams,
        columns: &PatchColumns,
        poses: &[Se3],
        patches: &[Patch],
    ) -> Result<(), GpuError> {
        let window = params.window;
        if self.reduced_for != Some((window, columns.len())) {
            return Err(GpuError::NoReduction);
        }
        let patches_needed = columns.patches.last().map_or(0, |&k| k as usize + 1);
        let checks = [
            (
                "pose step",
                6 * window.len(),
                step_poses.len(),
                step_poses.len() != 6 * window.len(),
            ),
            ("poses", window.t1, poses.len(), poses.len() < window.t1),
            (
                "patches",
                patches_needed,
                patches.len(),
                patches.len() < patches_needed,
            ),
        ];
        for (what, needed, found, wrong) in checks {
            if wrong {
                return Err(GpuError::LengthMismatch { what, needed, found });
            }
        }
        Ok(())
    }
}

impl HessianAssembly for GpuAssembly {
    fn linearize(&mut self, input: &AssemblyInput<'_>, out: &mut NormalEquations) -> dvo360_core::Result<()> {
        let (window, columns) = (input.window, input.columns);
        self.run_kernels(input).map_err(backend_error)?;
        out.reset(window.len(), columns.len());
        let n = out.pose_dim();
        let mut valid = 0.0f64;
        for (pair, sums) in self
            .structure
            .pairs
            .iter()
            .zip(self.pair_sums.chunks_exact(PAIR_STRIDE))
        {
            out.cost += f64::from(sums[156]);
            valid += f64::from(sums[157]);
            let slots = [
                window.free_index(pair.0 as usize),
                window.free_index(pair.1 as usize),
            ];
            for a in 0..12 {
                let Some(sa) = slots[a / 6] else { continue };
                let row = 6 * sa + a % 6;
                out.v[row] += f64::from(sums[144 + a]);
                for bcol in 0..12 {
                    let Some(sb) = slots[bcol / 6] else { continue };
                    let col = 6 * sb + bcol % 6;
                    out.b[col * n + row] += f64::from(sums[12 * a + bcol]);
                }
            }
        }
        out.valid_edges = valid as usize;
        let rows = n + 2;
        for (column, sums) in self.column_sums.chunks_exact(rows).enumerate() {
            for (r, value) in sums[..n].iter().enumerate() {
                out.e[column * n + r] = f64::from(*value);
            }
            out.c[column] = f64::from(sums[n]);
            out.u[column] = f64::from(sums[n + 1]);
        }
        Ok(())
    }

    fn reduce(
        &mut self,
        input: &AssemblyInput<'_>,
        depth_damping: f64,
        out: &mut ReducedSystem,
    ) -> dvo360_core::Result<bool> {
        self.run_reduction(input, depth_damping, out)
            .map_err(backend_error)?;
        Ok(true)
    }

    fn back_substitute(
        &mut self,
        step_poses: &[f64],
        params: &BaParams,
        columns: &PatchColumns,
        poses: &mut [Se3],
        patches: &mut [Patch],
    ) -> dvo360_core::Result<bool> {
        self.check_back_substitution(step_poses, params, columns, poses, patches)
            .map_err(backend_error)?;
        let input = RetractInput {
            step_poses,
            params,
            columns,
        };
        self.retract
            .run(
                &self.context,
                &self.buffers,
                self.generation,
                &input,
                poses,
                patches,
            )
            .map_err(backend_error)
    }

    fn cost(&mut self, input: &AssemblyInput<'_>) -> dvo360_core::Result<CostSummary> {
        let input = AssemblyInput {
            window: PoseWindow { t0: 0, t1: 0 },
            ..*input
        };
        self.run_kernels(&input).map_err(backend_error)?;
        let mut summary = CostSummary::default();
        let mut valid = 0.0f64;
        for sums in self.pair_sums.chunks_exact(PAIR_STRIDE) {
            summary.cost += f64::from(sums[156]);
            valid += f64::from(sums[157]);
        }
        summary.valid_edges = valid as usize;
        Ok(summary)
    }
}

fn backend_error(err: GpuError) -> dvo360_core::Error {
    dvo360_core::Error::Backend {
        backend: "gpu",
        source: Box::new(err),
    }
}

/// `(cos λ, sin λ, cos φ, sin φ)` of a target pixel for `Edge::target_dir`, with the shader's latitude
/// `φ = asin(Y / ‖X‖)`, the negative of the camera model's (whose latitude grows towards −Y).
fn target_direction(intrinsics: &Intrinsics, target: [f64; 2]) -> [f32; 4] {
    let (longitude, latitude) = intrinsics.pixel_to_angles(target[0], target[1]);
    let (sin_lon, cos_lon) = longitude.sin_cos();
    let (sin_lat, cos_lat) = latitude.sin_cos();
    [cos_lon as f32, sin_lon as f32, cos_lat as f32, -sin_lat as f32]
}
