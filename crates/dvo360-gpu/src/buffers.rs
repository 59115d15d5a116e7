//! Grow-only GPU buffers: reallocated only when a problem outgrows them, so steady-state calls allocate
//! nothing on the device.

/// A storage (or uniform) buffer that keeps its largest size.
#[derive(Debug)]
pub(crate) struct GrowBuffer {
    label: &'static str,
    usage: wgpu::BufferUsages,
    buffer: wgpu::Buffer,
}

/// Smallest allocation: wgpu rejects empty bindings.
const MIN_BYTES: u64 = 256;

impl GrowBuffer {
    pub(crate) fn new(device: &wgpu::Device, label: &'static str, usage: wgpu::BufferUsages) -> Self {
        Self {
            label,
            usage,
            buffer: Self::allocate(device, label, usage, MIN_BYTES),
        }
    }

    fn allocate(
        device: &wgpu::Device,
        label: &'static str,
        usage: wgpu::BufferUsages,
        size: u64,
    ) -> wgpu::Buffer {
        device.create_buffer(&wgpu::BufferDescriptor {
            label: Some(label),
            size,
            usage,
            mapped_at_creation: false,
        })
    }

    /// Makes room for `bytes`; returns true when the buffer was replaced (bind groups must be rebuilt).
    pub(crate) fn ensure(&mut self, device: &wgpu::Device, bytes: u64) -> bool {
        if bytes <= self.buffer.size() {
            return false;
        }
        let size = bytes.next_power_of_two().max(MIN_BYTES);
        self.buffer = Self::allocate(device, self.label, self.usage, size);
        true
    }

    /// Grows as needed and writes `data` at offset 0; returns true when the buffer was replaced.
    pub(crate) fn write(&mut self, device: &wgpu::Device, queue: &wgpu::Queue, data: &[u8]) -> bool {
        let grown = self.ensure(device, data.len() as u64);
        if !data.is_empty() {
            queue.write_buffer(&self.buffer, 0, data);
        }
        grown
    }

    pub(crate) fn buffer(&self) -> &wgpu::Buffer {
        &self.buffer
    }
}
