//! Kernel set-up and dispatch helpers shared by the assembly, Schur and retraction kernels: bind-group layout
//! entries, bind groups over whole buffers, pipelines from a WGSL source, workgroup counts and reading a
//! staging buffer back. Knows nothing of the kernels themselves.

use std::sync::mpsc;

use crate::GpuError;
use crate::gpu_data::WORKGROUP;

/// Largest workgroup count per dispatch dimension guaranteed by WebGPU.
pub(crate) const MAX_GROUPS: u32 = 65_535;

/// The layout entry of a storage buffer at `binding`, read-only or read-write.
pub(crate) fn storage_entry(binding: u32, read_only: bool) -> wgpu::BindGroupLayoutEntry {
    buffer_entry(binding, wgpu::BufferBindingType::Storage { read_only })
}

/// The layout entry of a uniform buffer at `binding`.
pub(crate) fn uniform_entry(binding: u32) -> wgpu::BindGroupLayoutEntry {
    buffer_entry(binding, wgpu::BufferBindingType::Uniform)
}

/// The layout entry of a whole buffer of type `ty` at `binding`, seen by the compute stage.
fn buffer_entry(binding: u32, ty: wgpu::BufferBindingType) -> wgpu::BindGroupLayoutEntry {
    wgpu::BindGroupLayoutEntry {
        binding,
        visibility: wgpu::ShaderStages::COMPUTE,
        ty: wgpu::BindingType::Buffer {
            ty,
            has_dynamic_offset: false,
            min_binding_size: None,
        },
        count: None,
    }
}

/// A bind group of `layout` binding `buffers` whole, in order, to bindings `0, 1, …`.
pub(crate) fn bind_buffers(
    device: &wgpu::Device,
    layout: &wgpu::BindGroupLayout,
    label: &'static str,
    buffers: &[&wgpu::Buffer],
) -> wgpu::BindGroup {
    let entries: Vec<wgpu::BindGroupEntry<'_>> = buffers
        .iter()
        .enumerate()
        .map(|(i, buffer)| wgpu::BindGroupEntry {
            binding: i as u32,
            resource: buffer.as_entire_binding(),
        })
        .collect();
    device.create_bind_group(&wgpu::BindGroupDescriptor {
        label: Some(label),
        layout,
        entries: &entries,
    })
}

/// The bind-group layout of `entries` and one compute pipeline per entry point of the WGSL `source` (named
/// `file`), all labelled `label`: the set-up every kernel struct does once.
pub(crate) fn build_kernels<const N: usize>(
    device: &wgpu::Device,
    file: &'static str,
    source: &'static str,
    label: &'static str,
    entries: &[wgpu::BindGroupLayoutEntry],
    entry_points: [&str; N],
) -> (wgpu::BindGroupLayout, [wgpu::ComputePipeline; N]) {
    let module = device.create_shader_module(wgpu::ShaderModuleDescriptor {
        label: Some(file),
        source: wgpu::ShaderSource::Wgsl(source.into()),
    });
    let layout = device.create_bind_group_layout(&wgpu::BindGroupLayoutDescriptor {
        label: Some(label),
        entries,
    });
    let pipeline_layout = device.create_pipeline_layout(&wgpu::PipelineLayoutDescriptor {
        label: Some(label),
        bind_group_layouts: &[Some(&layout)],
        immediate_size: 0,
    });
    let pipelines = entry_points.map(|entry| {
        device.create_compute_pipeline(&wgpu::ComputePipelineDescriptor {
            label: Some(entry),
            layout: Some(&pipeline_layout),
            module: &module,
            entry_point: Some(entry),
            compilation_options: wgpu::PipelineCompilationOptions::default(),
            cache: None,
        })
    });
    (layout, pipelines)
}

/// Workgroup counts covering `invocations` in rows of at most [`MAX_GROUPS`] groups.
pub(crate) fn groups_for(invocations: usize) -> (u32, u32) {
    let groups = invocations.div_ceil(WORKGROUP as usize).max(1) as u32;
    if groups <= MAX_GROUPS {
        (groups, 1)
    } else {
        (MAX_GROUPS, groups.div_ceil(MAX_GROUPS))
    }
}

/// Maps `bytes` of `staging`, copies them into `out` as f32 and unmaps.
pub(crate) fn read_back(
    device: &wgpu::Device,
    staging: &wgpu::Buffer,
    bytes: u64,
    what: &'static str,
    out: &mut Vec<f32>,
) -> Result<(), GpuError> {
    out.clear();
    if bytes == 0 {
        return Ok(());
    }
    let slice = staging.slice(..bytes);
    let (sender, receiver) = mpsc::channel();
    slice.map_async(wgpu::MapMode::Read, move |result| {
        // The receiver outlives the poll below; a failed send only means nobody waits any more.
        let _ = sender.send(result);
    });
    device.poll(wgpu::PollType::wait_indefinitely())?;
    let mapped = receiver.recv().unwrap_or(Err(wgpu::BufferAsyncError));
    mapped.map_err(|source| GpuError::Readback { what, source })?;
    {
        let view = slice
            .get_mapped_range()
            .map_err(|source| GpuError::MapRange { what, source })?;
        out.extend_from_slice(bytemuck::cast_slice(&view));
    }
    staging.unmap();
    Ok(())
}
