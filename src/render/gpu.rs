//! The headless wgpu device: any adapter, Mesa's lavapipe (a CPU Vulkan) in
//! CI and on machines without a GPU.

use glam::{DMat3, Mat4};

use crate::error::Error;
use crate::geom::Rigid;

/// A device and its queue.
pub struct Gpu {
    /// The device.
    pub device: wgpu::Device,
    /// Its queue.
    pub queue: wgpu::Queue,
    /// What it runs on, e.g. "llvmpipe (LLVM 15.0.6, 256 bits) (Vulkan)".
    pub name: String,
    /// The adapter (a window's surface asks it for its formats).
    pub adapter: wgpu::Adapter,
}

impl Gpu {
    /// The first adapter wgpu offers (a real GPU when there is one), without
    /// a window.
    pub fn headless() -> Result<Gpu, Error> {
        let instance = wgpu::Instance::new(wgpu::InstanceDescriptor {
            backends: wgpu::Backends::from_env().unwrap_or(wgpu::Backends::PRIMARY),
            ..wgpu::InstanceDescriptor::new_without_display_handle()
        });
        Self::with(&instance, None)
    }

    /// An adapter of `instance` that can present to `surface` (a window's),
    /// or any adapter.
    pub fn with(instance: &wgpu::Instance, surface: Option<&wgpu::Surface>) -> Result<Gpu, Error> {
        let adapter = pollster::block_on(instance.request_adapter(&wgpu::RequestAdapterOptions {
            power_preference: wgpu::PowerPreference::HighPerformance,
            force_fallback_adapter: false,
            compatible_surface: surface,
            apply_limit_buckets: false,
        }))
        .map_err(|e| {
            Error::gpu(format!(
                "no graphics adapter ({e}): install a Vulkan driver — on a machine without a GPU, \
                     Mesa's lavapipe (`apt install mesa-vulkan-drivers`, done by tools/setup)"
            ))
        })?;
        let info = adapter.get_info();
        let (device, queue) = pollster::block_on(adapter.request_device(&wgpu::DeviceDescriptor {
            label: Some("lightprobe"),
            // Blending f32 targets, for the paper's blended passes, where the
            // adapter has it (lavapipe does).
            required_features: adapter.features() & wgpu::Features::FLOAT32_BLENDABLE,
            // The accumulation buffer holds a whole frame of f32 RGBA.
            required_limits: wgpu::Limits {
                max_storage_buffer_binding_size: adapter.limits().max_storage_buffer_binding_size,
                max_buffer_size: adapter.limits().max_buffer_size,
                // WebGPU's default, 8 (downlevel's is 4): the simulated
                // HMD's pass reads its per-frame values from a storage
                // buffer too (scene.wgsl says why), five in all.
                max_storage_buffers_per_shader_stage: adapter.limits().max_storage_buffers_per_shader_stage.min(8),
                ..wgpu::Limits::downlevel_defaults().using_resolution(adapter.limits())
            },
            ..Default::default()
        }))
        .map_err(|e| Error::gpu(format!("the adapter {} refused a device: {e}", info.name)))?;
        Ok(Gpu {
            device,
            queue,
            name: format!("{} ({:?})", info.name, info.backend),
            adapter,
        })
    }
}

// Small wgpu helpers shared by the passes.

pub(crate) fn tex_entry(binding: u32) -> wgpu::BindGroupLayoutEntry {
    wgpu::BindGroupLayoutEntry {
        binding,
        visibility: wgpu::ShaderStages::VERTEX_FRAGMENT,
        ty: wgpu::BindingType::Texture {
            sample_type: wgpu::TextureSampleType::Float { filterable: false },
            view_dimension: wgpu::TextureViewDimension::D2,
            multisampled: false,
        },
        count: None,
    }
}

pub(crate) fn rigid_mat4(r: &Rigid) -> Mat4 {
    let m = r.rotation;
    let t = r.translation;
    Mat4::from_cols_array(&[
        m.x_axis.x as f32,
        m.x_axis.y as f32,
        m.x_axis.z as f32,
        0.0,
        m.y_axis.x as f32,
        m.y_axis.y as f32,
        m.y_axis.z as f32,
        0.0,
        m.z_axis.x as f32,
        m.z_axis.y as f32,
        m.z_axis.z as f32,
        0.0,
        t.x as f32,
        t.y as f32,
        t.z as f32,
        1.0,
    ])
}

pub(crate) fn rot_mat4(m: &DMat3) -> Mat4 {
    rigid_mat4(&Rigid {
        rotation: *m,
        translation: Default::default(),
    })
}

pub(crate) fn texture_desc(
    label: &str,
    w: u32,
    h: u32,
    format: wgpu::TextureFormat,
    usage: wgpu::TextureUsages,
) -> wgpu::TextureDescriptor<'_> {
    wgpu::TextureDescriptor {
        label: Some(label),
        size: wgpu::Extent3d {
            width: w,
            height: h,
            depth_or_array_layers: 1,
        },
        mip_level_count: 1,
        sample_count: 1,
        dimension: wgpu::TextureDimension::D2,
        format,
        usage,
        view_formats: &[],
    }
}

/// Writes RGB as RGBA f32 (alpha 1) into a texture of the same size.
pub(crate) fn upload(gpu: &Gpu, t: &wgpu::Texture, data: &[[f32; 3]]) {
    upload_alpha(gpu, t, data, 1.0)
}

/// Writes RGB and a constant alpha as RGBA f32 into a texture of the same size.
pub(crate) fn upload_alpha(gpu: &Gpu, t: &wgpu::Texture, data: &[[f32; 3]], alpha: f32) {
    let bytes: Vec<u8> = data
        .iter()
        .flat_map(|p| [p[0], p[1], p[2], alpha])
        .flat_map(f32::to_le_bytes)
        .collect();
    gpu.queue.write_texture(
        t.as_image_copy(),
        &bytes,
        wgpu::TexelCopyBufferLayout {
            offset: 0,
            bytes_per_row: Some(t.width() * 16),
            rows_per_image: Some(t.height()),
        },
        t.size(),
    );
}

/// A uniform buffer holding `values`.
pub(crate) fn uniform(gpu: &Gpu, values: &[f32]) -> wgpu::Buffer {
    use wgpu::util::DeviceExt;
    gpu.device.create_buffer_init(&wgpu::util::BufferInitDescriptor {
        label: Some("uniforms"),
        contents: &values.iter().flat_map(|v| v.to_le_bytes()).collect::<Vec<u8>>(),
        usage: wgpu::BufferUsages::UNIFORM,
    })
}

/// A read-only storage buffer holding `values`: for values that bound a
/// shader's loops (lavapipe recompiles a shader whose loop bounds come
/// from uniforms at every draw; see `shade.wgsl`).
pub(crate) fn storage(gpu: &Gpu, values: &[f32]) -> wgpu::Buffer {
    use wgpu::util::DeviceExt;
    gpu.device.create_buffer_init(&wgpu::util::BufferInitDescriptor {
        label: Some("storage values"),
        contents: &values.iter().flat_map(|v| v.to_le_bytes()).collect::<Vec<u8>>(),
        usage: wgpu::BufferUsages::STORAGE,
    })
}

/// Copies an Rgba32Float texture back to the CPU.
pub(crate) fn read_back(
    gpu: &Gpu,
    mut enc: wgpu::CommandEncoder,
    target: &wgpu::Texture,
) -> Result<Vec<[f32; 4]>, Error> {
    let (w, h) = (target.width(), target.height());
    let row = (w * 16).div_ceil(wgpu::COPY_BYTES_PER_ROW_ALIGNMENT) * wgpu::COPY_BYTES_PER_ROW_ALIGNMENT;
    let buf = gpu.device.create_buffer(&wgpu::BufferDescriptor {
        label: Some("readback"),
        size: (row * h) as u64,
        usage: wgpu::BufferUsages::COPY_DST | wgpu::BufferUsages::MAP_READ,
        mapped_at_creation: false,
    });
    enc.copy_texture_to_buffer(
        target.as_image_copy(),
        wgpu::TexelCopyBufferInfo {
            buffer: &buf,
            layout: wgpu::TexelCopyBufferLayout {
                offset: 0,
                bytes_per_row: Some(row),
                rows_per_image: Some(h),
            },
        },
        target.size(),
    );
    let bytes = map_read(gpu, enc, &buf)?;
    let mut out = Vec::with_capacity((w * h) as usize);
    for y in 0..h as usize {
        out.extend(rgba_f32(&bytes[y * row as usize..][..w as usize * 16]));
    }
    Ok(out)
}

/// Little-endian RGBA f32 texels.
pub(crate) fn rgba_f32(bytes: &[u8]) -> impl Iterator<Item = [f32; 4]> + '_ {
    bytes
        .chunks_exact(16)
        .map(|p| std::array::from_fn(|c| f32::from_le_bytes([p[4 * c], p[4 * c + 1], p[4 * c + 2], p[4 * c + 3]])))
}

/// Submits `enc` (which copies into the MAP_READ buffer `buf`), waits for
/// the GPU and returns the buffer's bytes.
pub(crate) fn map_read(gpu: &Gpu, enc: wgpu::CommandEncoder, buf: &wgpu::Buffer) -> Result<Vec<u8>, Error> {
    map_read_on(&gpu.device, &gpu.queue, enc, buf)
}

/// [`map_read`] on a device and queue held apart from their [`Gpu`] (a
/// source that lives on its own thread holds clones of them).
pub(crate) fn map_read_on(
    device: &wgpu::Device,
    queue: &wgpu::Queue,
    enc: wgpu::CommandEncoder,
    buf: &wgpu::Buffer,
) -> Result<Vec<u8>, Error> {
    queue.submit([enc.finish()]);
    let slice = buf.slice(..);
    let (tx, rx) = std::sync::mpsc::channel();
    slice.map_async(wgpu::MapMode::Read, move |r| {
        let _ = tx.send(r);
    });
    device
        .poll(wgpu::PollType::wait_indefinitely())
        .map_err(|e| Error::gpu(format!("the GPU did not finish: {e}")))?;
    rx.recv()
        .map_err(|_| Error::gpu("the read-back was dropped"))?
        .map_err(|e| Error::gpu(format!("cannot read the frame back: {e}")))?;
    let bytes = slice
        .get_mapped_range()
        .map_err(|e| Error::gpu(format!("cannot map the frame: {e}")))?
        .to_vec();
    buf.unmap();
    Ok(bytes)
}

/// A buffer binding (uniform or storage) visible to `visibility`.
pub(crate) fn buffer_entry(
    binding: u32,
    visibility: wgpu::ShaderStages,
    ty: wgpu::BufferBindingType,
) -> wgpu::BindGroupLayoutEntry {
    wgpu::BindGroupLayoutEntry {
        binding,
        visibility,
        ty: wgpu::BindingType::Buffer {
            ty,
            has_dynamic_offset: false,
            min_binding_size: None,
        },
        count: None,
    }
}

/// A WGSL module.
pub(crate) fn shader(gpu: &Gpu, label: &str, source: &'static str) -> wgpu::ShaderModule {
    gpu.device.create_shader_module(wgpu::ShaderModuleDescriptor {
        label: Some(label),
        source: wgpu::ShaderSource::Wgsl(source.into()),
    })
}

/// A bind-group layout of `entries`, and the pipeline layout of just it.
pub(crate) fn layouts(
    gpu: &Gpu,
    label: &str,
    entries: &[wgpu::BindGroupLayoutEntry],
) -> (wgpu::BindGroupLayout, wgpu::PipelineLayout) {
    let layout = gpu.device.create_bind_group_layout(&wgpu::BindGroupLayoutDescriptor {
        label: Some(label),
        entries,
    });
    let pl = gpu.device.create_pipeline_layout(&wgpu::PipelineLayoutDescriptor {
        label: Some(label),
        bind_group_layouts: &[Some(&layout)],
        immediate_size: 0,
    });
    (layout, pl)
}

/// A bind group of `layout`: binding k → its resource.
pub(crate) fn bind(
    gpu: &Gpu,
    layout: &wgpu::BindGroupLayout,
    resources: &[(u32, wgpu::BindingResource)],
) -> wgpu::BindGroup {
    let entries: Vec<wgpu::BindGroupEntry> = resources
        .iter()
        .map(|(binding, resource)| wgpu::BindGroupEntry {
            binding: *binding,
            resource: resource.clone(),
        })
        .collect();
    gpu.device.create_bind_group(&wgpu::BindGroupDescriptor {
        label: None,
        layout,
        entries: &entries,
    })
}

/// A render pass into one colour target, cleared to `clear` or loaded.
pub(crate) fn colour_pass<'e>(
    enc: &'e mut wgpu::CommandEncoder,
    label: &str,
    view: &wgpu::TextureView,
    clear: Option<wgpu::Color>,
) -> wgpu::RenderPass<'e> {
    enc.begin_render_pass(&wgpu::RenderPassDescriptor {
        label: Some(label),
        color_attachments: &[Some(wgpu::RenderPassColorAttachment {
            view,
            depth_slice: None,
            resolve_target: None,
            ops: wgpu::Operations {
                load: clear.map_or(wgpu::LoadOp::Load, wgpu::LoadOp::Clear),
                store: wgpu::StoreOp::Store,
            },
        })],
        ..Default::default()
    })
}
