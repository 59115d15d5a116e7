//! Back-substitution and retractions on the GPU (`shaders/ba_retract.wgsl`): the inverse-range step from the
//! assembly's columns `[E; C; u]` and the pose step solved on the host, then `T ← exp(Δξ) T` and the clamped
//! `d ← d + Δd`. Only the retracted free poses, the retracted inverse ranges of the patch columns and a
//! not-finite flag are read back.

use dvo360_core::ba::{BaParams, Patch, PatchColumns};
use dvo360_core::lie::Se3;
use nalgebra::{Quaternion, UnitQuaternion, Vector3};

use crate::buffers::GrowBuffer;
use crate::gpu_data::{self, FreePose, WORKGROUP};
use crate::pipeline::{bind_buffers, build_kernels, groups_for, read_back, storage_entry, uniform_entry};
use crate::state::AssemblyBuffers;
use crate::{BA_RETRACT_WGSL, GpuContext, GpuError};

const F32_BYTES: u64 = std::mem::size_of::<f32>() as u64;
const POSE_FLOATS: usize = std::mem::size_of::<FreePose>() / std::mem::size_of::<f32>();

/// The retraction kernels and their buffers.
#[derive(Debug)]
pub(crate) struct RetractKernels {
    layout: wgpu::BindGroupLayout,
    ranges_pipeline: wgpu::ComputePipeline,
    poses_pipeline: wgpu::ComputePipeline,
    params: GrowBuffer,
    steps: GrowBuffer,
    poses: GrowBuffer,
    ranges_lo: GrowBuffer,
    retracted_poses: GrowBuffer,
    retracted_ranges: GrowBuffer,
    status: GrowBuffer,
    staging: GrowBuffer,
    bind_group: Option<wgpu::BindGroup>,
    bound_generation: u64,
    host_steps: Vec<f32>,
    host_poses: Vec<FreePose>,
    host_ranges_lo: Vec<f32>,
    readback: Vec<f32>,
}

/// What the device is asked to retract: the pose step (solved on the host) and the problem it belongs to.
pub(crate) struct RetractInput<'a> {
    pub(crate) step_poses: &'a [f64],
    pub(crate) params: &'a BaParams,
    pub(crate) columns: &'a PatchColumns,
}

impl RetractKernels {
    pub(crate) fn new(device: &wgpu::Device) -> Self {
        let mut entries = vec![uniform_entry(0)];
        for binding in 1..=8 {
            entries.push(storage_entry(binding, binding < 6));
        }
        let (layout, [ranges_pipeline, poses_pipeline]) = build_kernels(
            device,
            "ba_retract.wgsl",
            BA_RETRACT_WGSL,
            "ba retract",
            &entries,
            ["retract_inverse_ranges", "retract_poses"],
        );
        let input = wgpu::BufferUsages::STORAGE | wgpu::BufferUsages::COPY_DST;
        let output = wgpu::BufferUsages::STORAGE | wgpu::BufferUsages::COPY_SRC;
        Self {
            ranges_pipeline,
            poses_pipeline,
            layout,
            params: GrowBuffer::new(
                device,
                "ba retract params",
                wgpu::BufferUsages::UNIFORM | wgpu::BufferUsages::COPY_DST,
            ),
            steps: GrowBuffer::new(device, "ba pose step", input),
            poses: GrowBuffer::new(device, "ba free poses", input),
            ranges_lo: GrowBuffer::new(device, "ba inverse ranges lo", input),
            retracted_poses: GrowBuffer::new(device, "ba retracted poses", output),
            retracted_ranges: GrowBuffer::new(device, "ba retracted inverse ranges", output),
            status: GrowBuffer::new(device, "ba retract status", output | wgpu::BufferUsages::COPY_DST),
            staging: GrowBuffer::new(
                device,
                "ba retract readback",
                wgpu::BufferUsages::MAP_READ | wgpu::BufferUsages::COPY_DST,
            ),
            bind_group: None,
            bound_generation: 0,
            host_steps: Vec::new(),
            host_poses: Vec::new(),
            host_ranges_lo: Vec::new(),
            readback: Vec::new(),
        }
    }

    /// Uploads the step and the free poses, runs both kernels and, unless an inverse-range step is not
    /// finite, writes the retracted free poses and inverse ranges into `poses` and `patches`. Returns whether
    /// it did. The assembly's buffers must hold the reduction of the same problem.
    pub(crate) fn run(
        &mut self,
        context: &GpuContext,
        assembly: &AssemblyBuffers,
        generation: u64,
        input: &RetractInput<'_>,
        poses: &mut [Se3],
        patches: &mut [Patch],
    ) -> Result<bool, GpuError> {
        let sizes = self.stage(input, poses, patches);
        self.upload(context, assembly, generation, input.params, &sizes);
        let Some(bind_group) = &self.bind_group else {
            return Ok(false);
        };
        self.submit(context, bind_group, &sizes);
        read_back(
            &context.device,
            self.staging.buffer(),
            sizes.readback_bytes(),
            "retracted state",
            &mut self.readback,
        )?;
        Ok(self.apply(input, &sizes, poses, patches))
    }

    /// Fills the host-side inputs: the pose step as hi then lo parts, the free poses and the lo parts of the
    /// inverse ranges.
    fn stage(&mut self, input: &RetractInput<'_>, poses: &[Se3], patches: &[Patch]) -> RetractSizes {
        let window = input.params.window;
        // The step as hi then lo parts: the back-substitution carries it to about twice f32's digits.
        self.host_steps.clear();
        self.host_steps.extend(input.step_poses.iter().map(|&v| v as f32));
        self.host_steps
            .extend(input.step_poses.iter().map(|&v| (v - f64::from(v as f32)) as f32));
        self.host_poses.clear();
        self.host_poses
            .extend(poses[window.t0..window.t1].iter().map(|pose| {
                let q = pose.rotation.quaternion();
                let t = &pose.translation;
                FreePose::split([q.i, q.j, q.k, q.w], [t.x, t.y, t.z])
            }));
        // The hi parts are the f32 inverse ranges the assembly uploaded.
        self.host_ranges_lo.clear();
        self.host_ranges_lo.extend(
            input
                .columns
                .patches
                .iter()
                .map(|&k| gpu_data::split(patches[k as usize].inverse_range).1),
        );
        RetractSizes::new(window.len(), input.columns.len())
    }

    /// Writes the parameters and the staged inputs to the device, grows the outputs and rebinds when a buffer
    /// (here or in the assembly) was replaced.
    fn upload(
        &mut self,
        context: &GpuContext,
        assembly: &AssemblyBuffers,
        generation: u64,
        params: &BaParams,
        sizes: &RetractSizes,
    ) {
        let device = &context.device;
        let queue = &context.queue;
        let uniform = gpu_data::RetractParams {
            free_poses: sizes.free_poses as u32,
            free_dim: (6 * sizes.free_poses) as u32,
            rows: (6 * sizes.free_poses + 2) as u32,
            column_count: sizes.column_count as u32,
            depth_damping: params.damping.depth as f32,
            max_inverse_range: params.max_inverse_range as f32,
            reset_inverse_range: params.reset_inverse_range as f32,
            min_inverse_range: params.min_inverse_range as f32,
        };
        let mut grown = false;
        grown |= self.params.write(device, queue, bytemuck::bytes_of(&uniform));
        grown |= self
            .steps
            .write(device, queue, bytemuck::cast_slice(&self.host_steps));
        grown |= self
            .poses
            .write(device, queue, bytemuck::cast_slice(&self.host_poses));
        grown |= self
            .ranges_lo
            .write(device, queue, bytemuck::cast_slice(&self.host_ranges_lo));
        grown |= self.retracted_poses.ensure(device, sizes.pose_bytes);
        grown |= self.retracted_ranges.ensure(device, sizes.range_bytes);
        self.staging.ensure(device, sizes.readback_bytes());
        if grown || self.bind_group.is_none() || self.bound_generation != generation {
            let buffers = [
                self.params.buffer(),
                assembly.column_out.buffer(),
                assembly.columns.buffer(),
                self.steps.buffer(),
                self.poses.buffer(),
                self.ranges_lo.buffer(),
                self.retracted_poses.buffer(),
                self.retracted_ranges.buffer(),
                self.status.buffer(),
            ];
            self.bind_group = Some(bind_buffers(device, &self.layout, "ba retract", &buffers));
            self.bound_generation = generation;
        }
    }

    /// Records both kernels and the copies of the retracted state and the status flag into the readback
    /// buffer, and submits them.
    fn submit(&self, context: &GpuContext, bind_group: &wgpu::BindGroup, sizes: &RetractSizes) {
        let mut encoder = context
            .device
            .create_command_encoder(&wgpu::CommandEncoderDescriptor {
                label: Some("ba retract"),
            });
        encoder.clear_buffer(self.status.buffer(), 0, Some(F32_BYTES));
        {
            let mut pass = encoder.begin_compute_pass(&wgpu::ComputePassDescriptor {
                label: Some("ba retract"),
                timestamp_writes: None,
            });
            pass.set_bind_group(0, bind_group, &[]);
            if sizes.column_count > 0 {
                let (x, y) = groups_for(sizes.column_count);
                pass.set_pipeline(&self.ranges_pipeline);
                pass.dispatch_workgroups(x, y, 1);
            }
            if sizes.free_poses > 0 {
                pass.set_pipeline(&self.poses_pipeline);
                pass.dispatch_workgroups(sizes.free_poses.div_ceil(WORKGROUP as usize) as u32, 1, 1);
            }
        }
        let (pose_bytes, range_bytes) = (sizes.pose_bytes, sizes.range_bytes);
        if pose_bytes > 0 {
            encoder.copy_buffer_to_buffer(
                self.retracted_poses.buffer(),
                0,
                self.staging.buffer(),
                0,
                pose_bytes,
            );
        }
        if range_bytes > 0 {
            encoder.copy_buffer_to_buffer(
                self.retracted_ranges.buffer(),
                0,
                self.staging.buffer(),
                pose_bytes,
                range_bytes,
            );
        }
        encoder.copy_buffer_to_buffer(
            self.status.buffer(),
            0,
            self.staging.buffer(),
            pose_bytes + range_bytes,
            F32_BYTES,
        );
        context.queue.submit([encoder.finish()]);
    }

    /// After the readback: unless the status flag is set, writes the retracted free poses and inverse ranges
    /// into `poses` and `patches`. Returns whether it did.
    fn apply(
        &self,
        input: &RetractInput<'_>,
        sizes: &RetractSizes,
        poses: &mut [Se3],
        patches: &mut [Patch],
    ) -> bool {
        let window = input.params.window;
        let (retracted_poses, rest) = self.readback.split_at(sizes.free_poses * POSE_FLOATS);
        let (ranges, status) = rest.split_at(2 * sizes.column_count);
        if status.first().is_none_or(|flag| flag.to_bits() != 0) {
            return false;
        }
        let retracted: &[FreePose] = bytemuck::cast_slice(retracted_poses);
        for (pose, parts) in poses[window.t0..window.t1].iter_mut().zip(retracted) {
            let (q, t) = parts.join();
            *pose = Se3::new(
                UnitQuaternion::new_normalize(Quaternion::new(q[3], q[0], q[1], q[2])),
                Vector3::new(t[0], t[1], t[2]),
            );
        }
        for (&k, d) in input.columns.patches.iter().zip(ranges.chunks_exact(2)) {
            // f32 cannot hold the floor exactly; the floor is applied once more in f64.
            let d = f64::from(d[0]) + f64::from(d[1]);
            patches[k as usize].inverse_range = d.max(input.params.min_inverse_range);
        }
        true
    }
}

/// The sizes of one retraction: free poses, patch columns and the bytes of the retracted poses and inverse
/// ranges (each followed in the readback buffer by the next, then by the status flag).
#[derive(Clone, Copy, Debug)]
struct RetractSizes {
    free_poses: usize,
    column_count: usize,
    pose_bytes: u64,
    range_bytes: u64,
}

impl RetractSizes {
    fn new(free_poses: usize, column_count: usize) -> Self {
        Self {
            free_poses,
            column_count,
            pose_bytes: (free_poses * POSE_FLOATS) as u64 * F32_BYTES,
            range_bytes: 2 * column_count as u64 * F32_BYTES,
        }
    }

    /// Bytes read back: the retracted poses, the retracted inverse ranges (hi and lo) and the status flag.
    fn readback_bytes(&self) -> u64 {
        self.pose_bytes + self.range_bytes + F32_BYTES
    }
}
