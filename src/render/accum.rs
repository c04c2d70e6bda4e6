//! Accumulation on the GPU: each jittered frame is added into a storage
//! buffer with weight 1/N by a compute pass (`accum.wgsl`), and only the
//! mean is read back — one read-back per output frame, not per sample.

use super::gpu::{bind, buffer_entry, layouts, map_read, rgba_f32, shader, tex_entry, uniform, Gpu};
use crate::error::Error;

/// The radical inverse of `i` in `base` (the Halton sequence), in [0, 1).
pub(crate) fn halton(mut i: u32, base: u32) -> f64 {
    let (mut f, mut r) = (1.0, 0.0);
    while i > 0 {
        f /= base as f64;
        r += f * (i % base) as f64;
        i /= base;
    }
    r
}

/// The accumulation buffer for one target size.
pub(crate) struct Accumulator {
    pipe: wgpu::ComputePipeline,
    layout: wgpu::BindGroupLayout,
    buf: wgpu::Buffer,
    size: (u32, u32),
}

impl Accumulator {
    /// A buffer for `w × h` RGBA f32 pixels; an error names the limit when
    /// the device cannot hold it.
    pub fn new(gpu: &Gpu, w: u32, h: u32) -> Result<Accumulator, Error> {
        let d = &gpu.device;
        let bytes = w as u64 * h as u64 * 16;
        let limit = d.limits().max_storage_buffer_binding_size;
        if bytes > limit || bytes > d.limits().max_buffer_size {
            return Err(Error::invalid(
                "the render",
                format!("accumulating {w}×{h} needs {bytes} bytes, more than this device's {limit}: render fewer pixels or one sample"),
            ));
        }
        let module = shader(gpu, "accum", include_str!("accum.wgsl"));
        let compute = wgpu::ShaderStages::COMPUTE;
        let (layout, pl) = layouts(
            gpu,
            "accum",
            &[
                wgpu::BindGroupLayoutEntry {
                    visibility: compute,
                    ..tex_entry(0)
                },
                buffer_entry(1, compute, wgpu::BufferBindingType::Storage { read_only: false }),
                buffer_entry(2, compute, wgpu::BufferBindingType::Uniform),
            ],
        );
        let pipe = d.create_compute_pipeline(&wgpu::ComputePipelineDescriptor {
            label: Some("accum"),
            layout: Some(&pl),
            module: &module,
            entry_point: Some("cs_accum"),
            compilation_options: Default::default(),
            cache: None,
        });
        let buf = d.create_buffer(&wgpu::BufferDescriptor {
            label: Some("accumulation"),
            size: bytes,
            usage: wgpu::BufferUsages::STORAGE | wgpu::BufferUsages::COPY_SRC,
            mapped_at_creation: false,
        });
        Ok(Accumulator {
            pipe,
            layout,
            buf,
            size: (w, h),
        })
    }

    /// Records `acc (+)= weight · frame` into `enc`.
    pub fn add(&self, gpu: &Gpu, enc: &mut wgpu::CommandEncoder, frame: &wgpu::TextureView, weight: f32, first: bool) {
        let (w, h) = self.size;
        let params = uniform(gpu, &[weight, if first { 1.0 } else { 0.0 }, w as f32, h as f32]);
        let bind = bind(
            gpu,
            &self.layout,
            &[
                (0, wgpu::BindingResource::TextureView(frame)),
                (1, self.buf.as_entire_binding()),
                (2, params.as_entire_binding()),
            ],
        );
        let mut pass = enc.begin_compute_pass(&Default::default());
        pass.set_pipeline(&self.pipe);
        pass.set_bind_group(0, &bind, &[]);
        pass.dispatch_workgroups(w.div_ceil(8), h.div_ceil(8), 1);
    }

    /// The buffer.
    pub fn buffer(&self) -> &wgpu::Buffer {
        &self.buf
    }

    /// Submits `enc` and reads the accumulated frame back.
    pub fn read(&self, gpu: &Gpu, mut enc: wgpu::CommandEncoder) -> Result<Vec<[f32; 4]>, Error> {
        let staging = gpu.device.create_buffer(&wgpu::BufferDescriptor {
            label: Some("accumulation read-back"),
            size: self.buf.size(),
            usage: wgpu::BufferUsages::COPY_DST | wgpu::BufferUsages::MAP_READ,
            mapped_at_creation: false,
        });
        enc.copy_buffer_to_buffer(&self.buf, 0, &staging, 0, self.buf.size());
        Ok(rgba_f32(&map_read(gpu, enc, &staging)?).collect())
    }
}
