//! The headless wgpu device: any adapter, Mesa's lavapipe (a CPU Vulkan) in
//! CI and on machines without a GPU.

use crate::error::Error;

/// A device and its queue.
pub struct Gpu {
    /// The device.
    pub device: wgpu::Device,
    /// Its queue.
    pub queue: wgpu::Queue,
    /// What it runs on, e.g. "llvmpipe (LLVM 15.0.6, 256 bits) (Vulkan)".
    pub name: String,
}

impl Gpu {
    /// The first adapter wgpu offers (a real GPU when there is one), without
    /// a window.
    pub fn headless() -> Result<Gpu, Error> {
        let instance = wgpu::Instance::new(wgpu::InstanceDescriptor {
            backends: wgpu::Backends::from_env().unwrap_or(wgpu::Backends::PRIMARY),
            ..wgpu::InstanceDescriptor::new_without_display_handle()
        });
        let adapter = pollster::block_on(instance.request_adapter(&wgpu::RequestAdapterOptions {
            power_preference: wgpu::PowerPreference::HighPerformance,
            force_fallback_adapter: false,
            compatible_surface: None,
            apply_limit_buckets: false,
        }))
        .map_err(|e| {
            Error::bad_input(
                "<gpu>",
                format!(
                    "no graphics adapter ({e}): install a Vulkan driver — on a machine without a GPU, \
                     Mesa's lavapipe (`apt install mesa-vulkan-drivers`, done by tools/setup)"
                ),
            )
        })?;
        let info = adapter.get_info();
        let (device, queue) = pollster::block_on(adapter.request_device(&wgpu::DeviceDescriptor {
            label: Some("lightprobe"),
            required_features: wgpu::Features::empty(),
            required_limits: wgpu::Limits::downlevel_defaults().using_resolution(adapter.limits()),
            ..Default::default()
        }))
        .map_err(|e| Error::bad_input("<gpu>", format!("the adapter {} refused a device: {e}", info.name)))?;
        Ok(Gpu {
            device,
            queue,
            name: format!("{} ({:?})", info.name, info.backend),
        })
    }
}
