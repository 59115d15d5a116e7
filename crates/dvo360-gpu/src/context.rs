//! Adapter selection and the device.

use crate::GpuError;

/// Which adapters [`GpuContext::new`] may use.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum AdapterChoice {
    /// A real GPU (discrete, integrated or virtual); CPU adapters are refused.
    Hardware,
    /// Any adapter: a real GPU first, else a CPU adapter such as lavapipe.
    Any,
}

/// The adapter, device and queue: created once and shared by every kernel.
#[derive(Debug)]
pub struct GpuContext {
    /// The device.
    pub device: wgpu::Device,
    /// Its queue.
    pub queue: wgpu::Queue,
    /// What the adapter reports about itself.
    pub adapter_info: wgpu::AdapterInfo,
}

fn rank(info: &wgpu::AdapterInfo) -> u8 {
    match info.device_type {
        wgpu::DeviceType::DiscreteGpu => 0,
        wgpu::DeviceType::IntegratedGpu => 1,
        wgpu::DeviceType::VirtualGpu => 2,
        wgpu::DeviceType::Other => 3,
        wgpu::DeviceType::Cpu => 4,
    }
}

impl GpuContext {
    /// Picks the best adapter allowed by `choice` (discrete, then integrated, virtual, other, CPU) and creates
    /// a device on it with the adapter's own limits.
    pub fn new(choice: AdapterChoice) -> Result<Self, GpuError> {
        let instance = wgpu::Instance::new(wgpu::InstanceDescriptor {
            backends: wgpu::Backends::VULKAN,
            ..wgpu::InstanceDescriptor::new_without_display_handle()
        });
        let adapters = pollster::block_on(instance.enumerate_adapters(wgpu::Backends::VULKAN));
        let present = adapters
            .iter()
            .map(|a| {
                let info = a.get_info();
                format!("{} ({:?})", info.name, info.device_type)
            })
            .collect::<Vec<_>>()
            .join(", ");
        let adapter = adapters
            .into_iter()
            .filter(|a| choice == AdapterChoice::Any || a.get_info().device_type != wgpu::DeviceType::Cpu)
            .min_by_key(|a| rank(&a.get_info()))
            .ok_or_else(|| GpuError::NoAdapter {
                wanted: match choice {
                    AdapterChoice::Hardware => "hardware",
                    AdapterChoice::Any => "Vulkan",
                },
                present: if present.is_empty() {
                    "none".to_string()
                } else {
                    present
                },
            })?;
        let adapter_info = adapter.get_info();
        let (device, queue) = pollster::block_on(adapter.request_device(&wgpu::DeviceDescriptor {
            label: Some("dvo360"),
            required_limits: adapter.limits(),
            ..wgpu::DeviceDescriptor::default()
        }))
        .map_err(|source| GpuError::RequestDevice {
            adapter: adapter_info.name.clone(),
            source,
        })?;
        Ok(Self {
            device,
            queue,
            adapter_info,
        })
    }

    /// True when the device runs on the CPU (lavapipe and the like).
    #[must_use]
    pub fn is_cpu(&self) -> bool {
        self.adapter_info.device_type == wgpu::DeviceType::Cpu
    }
}
