//! Presenting a rendered frame in a window (`lightprobe view`): the frame,
//! encoded through the camera's response like `render`'s PNG, is uploaded as
//! an 8-bit texture and drawn over the window's surface (`present.wgsl`).
//! The same frames as `render`: only the last step differs.
//! [`mark_stale`] marks a frame shown again because no new video came.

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

/// The stale mark's red.
pub const STALE_RED: [u8; 3] = [230, 20, 20];

/// Marks the `width × height` 8-bit RGB frame `rgb` as stale (shown again
/// because no new video came): a red border and, across its top, a red
/// banner with `text` in black (without the font, `plot::FONT_PATH`, the
/// banner is plain). Errors when `rgb` is not that size.
pub fn mark_stale(rgb: &mut [u8], width: u32, height: u32, text: &str) -> Result<(), Error> {
    let (w, h) = (width as usize, height as usize);
    if rgb.len() != w * h * 3 {
        return Err(Error::invalid(
            "the frame to mark stale",
            format!("{} bytes, not {w}×{h} RGB", rgb.len()),
        ));
    }
    let border = (w.min(h) / 60).clamp(2, 16);
    let banner = (h / 12).clamp(12, 48).min(h);
    for y in 0..h {
        for x in 0..w {
            let edge = x < border || y < border || x + border >= w || y + border >= h;
            if edge || y < banner {
                rgb[3 * (y * w + x)..3 * (y * w + x) + 3].copy_from_slice(&STALE_RED);
            }
        }
    }
    if !text.is_empty() {
        if let Ok(mut pen) = crate::plot::Pen::new(rgb, width, height) {
            pen.text(
                0.8 * banner as f32,
                text,
                (2.0 * border as f32, banner as f32 / 2.0),
                (0.0, 0.5),
                false,
            );
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_stale_frame_gets_a_red_border_and_banner_and_keeps_its_middle() {
        let (w, h) = (640u32, 240u32);
        let mut rgb = vec![100u8; (w * h * 3) as usize];
        mark_stale(&mut rgb, w, h, "STALE: no video").unwrap();
        let at = |x: u32, y: u32| {
            let i = (3 * (y * w + x)) as usize;
            [rgb[i], rgb[i + 1], rgb[i + 2]]
        };
        // The border on every side; the middle untouched.
        for (x, y) in [(0, h / 2), (w - 1, h / 2), (w / 2, h - 1), (w - 1, 0), (w - 1, 19)] {
            assert_eq!(at(x, y), STALE_RED, "({x}, {y})");
        }
        assert_eq!(at(w / 2, h / 2), [100; 3]);
        // The banner's text, when the font is there, is dark on the red.
        let banner: Vec<[u8; 3]> = (0..20)
            .flat_map(|y| (0..w / 2).map(move |x| (x, y)))
            .map(|(x, y)| at(x, y))
            .collect();
        let dark = banner.iter().filter(|p| p[0] < 100).count();
        if std::path::Path::new(crate::plot::FONT_PATH).exists() {
            assert!(dark > 50, "{dark} dark pixels of text");
        }
        assert!(banner.iter().all(|p| p[1] <= STALE_RED[1] && p[2] <= STALE_RED[2]));
        assert!(mark_stale(&mut rgb[1..], w, h, "").is_err());
    }
}
