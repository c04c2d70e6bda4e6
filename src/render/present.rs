//! Presenting a rendered frame in a window (`lightprobe view`): the frame,
//! encoded through the camera's response like `render`'s PNG, is uploaded as
//! an 8-bit texture and drawn over the window's surface (`present.wgsl`).
//! The same frames as `render`: only the last step differs.

use super::gpu::{bind, buffer_entry, colour_pass, layouts, shader, tex_entry, texture_desc, uniform, Gpu};
use crate::error::Error;

/// A window's surface and the pass that fills it.
pub struct Presenter {
    surface: wgpu::Surface<'static>,
    config: wgpu::SurfaceConfiguration,
    pipe: wgpu::RenderPipeline,
    layout: wgpu::BindGroupLayout,
    frame: wgpu::Texture,
}

impl Presenter {
    /// Configures `surface` for `gpu` at `size` (the window's), for frames
    /// of `frame_size`.
    pub fn new(
        gpu: &Gpu,
        surface: wgpu::Surface<'static>,
        size: (u32, u32),
        frame_size: (u32, u32),
    ) -> Result<Presenter, Error> {
        let caps = surface.get_capabilities(&gpu.adapter);
        // A plain (non-sRGB) 8-bit format when there is one: the codes are
        // written as they are.
        let format = caps
            .formats
            .iter()
            .copied()
            .find(|f| !f.is_srgb())
            .or_else(|| caps.formats.first().copied())
            .ok_or_else(|| Error::gpu("the window's surface offers no format on this adapter"))?;
        let config = wgpu::SurfaceConfiguration {
            usage: wgpu::TextureUsages::RENDER_ATTACHMENT,
            format,
            width: size.0.max(1),
            height: size.1.max(1),
            present_mode: wgpu::PresentMode::AutoVsync,
            desired_maximum_frame_latency: 2,
            alpha_mode: caps
                .alpha_modes
                .first()
                .copied()
                .unwrap_or(wgpu::CompositeAlphaMode::Auto),
            view_formats: Vec::new(),
            color_space: wgpu::SurfaceColorSpace::Auto,
        };
        surface.configure(&gpu.device, &config);
        let d = &gpu.device;
        let module = shader(gpu, "present", include_str!("present.wgsl"));
        let (layout, pl) = layouts(
            gpu,
            "present",
            &[
                tex_entry(0),
                buffer_entry(1, wgpu::ShaderStages::FRAGMENT, wgpu::BufferBindingType::Uniform),
            ],
        );
        let pipe = d.create_render_pipeline(&wgpu::RenderPipelineDescriptor {
            label: Some("present"),
            layout: Some(&pl),
            vertex: wgpu::VertexState {
                module: &module,
                entry_point: Some("vs_full"),
                compilation_options: Default::default(),
                buffers: &[],
            },
            primitive: Default::default(),
            depth_stencil: None,
            multisample: Default::default(),
            fragment: Some(wgpu::FragmentState {
                module: &module,
                entry_point: Some("fs_present"),
                compilation_options: Default::default(),
                targets: &[Some(format.into())],
            }),
            multiview_mask: None,
            cache: None,
        });
        let frame = d.create_texture(&texture_desc(
            "presented frame",
            frame_size.0,
            frame_size.1,
            wgpu::TextureFormat::Rgba8Unorm,
            wgpu::TextureUsages::TEXTURE_BINDING | wgpu::TextureUsages::COPY_DST,
        ));
        Ok(Presenter {
            surface,
            config,
            pipe,
            layout,
            frame,
        })
    }

    /// Follows the window's new size.
    pub fn resize(&mut self, gpu: &Gpu, size: (u32, u32)) {
        self.config.width = size.0.max(1);
        self.config.height = size.1.max(1);
        self.surface.configure(&gpu.device, &self.config);
    }

    /// Shows `rgb` (8-bit, the frame size) and presents it.
    pub fn present(&mut self, gpu: &Gpu, rgb: &[u8]) -> Result<(), Error> {
        let (w, h) = (self.frame.width(), self.frame.height());
        if rgb.len() != (w * h * 3) as usize {
            return Err(Error::invalid(
                "the frame",
                "its size changed while presenting; keep one size per window",
            ));
        }
        let rgba: Vec<u8> = rgb.chunks_exact(3).flat_map(|p| [p[0], p[1], p[2], 255]).collect();
        gpu.queue.write_texture(
            self.frame.as_image_copy(),
            &rgba,
            wgpu::TexelCopyBufferLayout {
                offset: 0,
                bytes_per_row: Some(w * 4),
                rows_per_image: Some(h),
            },
            self.frame.size(),
        );
        let out = match self.surface.get_current_texture() {
            wgpu::CurrentSurfaceTexture::Success(t) | wgpu::CurrentSurfaceTexture::Suboptimal(t) => t,
            other => {
                // Lost or outdated (a resize): configure again, skip this one.
                self.surface.configure(&gpu.device, &self.config);
                tracing::debug!("surface texture unavailable: {other:?}");
                return Ok(());
            }
        };
        let srgb = if self.config.format.is_srgb() { 1.0 } else { 0.0 };
        let params = uniform(gpu, &[self.config.width as f32, self.config.height as f32, srgb, 0.0]);
        let view = self.frame.create_view(&Default::default());
        let bind = bind(
            gpu,
            &self.layout,
            &[
                (0, wgpu::BindingResource::TextureView(&view)),
                (1, params.as_entire_binding()),
            ],
        );
        let target = out.texture.create_view(&Default::default());
        let mut enc = gpu.device.create_command_encoder(&Default::default());
        {
            let mut pass = colour_pass(&mut enc, "present", &target, Some(wgpu::Color::BLACK));
            pass.set_pipeline(&self.pipe);
            pass.set_bind_group(0, &bind, &[]);
            pass.draw(0..3, 0..1);
        }
        gpu.queue.submit([enc.finish()]);
        gpu.queue.present(out);
        Ok(())
    }
}
