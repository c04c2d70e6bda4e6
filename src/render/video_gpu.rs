//! The camera video on the GPU, for the live see-through loop: each eye's
//! frame arrives as RGB codes ([`EyeImage`]) and is linearised and
//! undistorted by one full-screen pass (`video_gpu.wgsl`) straight into the
//! renderer's background ([`super::shade::Renderer::set_background_video`]).
//! It computes exactly what the CPU reference does,
//! `video::undistort(video::linearise(..))` ([`super::video`]), to f32
//! rounding.
//!
//! A [`VideoPath`] is built once per eye, and keeps on the GPU:
//! - the **response lookup table**: per channel c and code z,
//!   z_mid·exp(g_c(z)) (`hdr::Response`, z_mid = 2^bits / 2). The shader
//!   divides by the frame's exposure Δt, a uniform, so x = z_mid·exp(g_c(z))/Δt
//!   and a new exposure needs no new table. It is a storage buffer rather
//!   than a texture: a 16-bit response has 65 536 codes, wider than a
//!   texture may be.
//! - the **remap**: per output pixel q, the point of the frame it shows,
//!   s = `camera.project`((q − c)/f, 1) (the calibrated distortion applied),
//!   stored as (⌊s_x⌋, ⌊s_y⌋, s_x − ⌊s_x⌋, s_y − ⌊s_y⌋) — the integer pixel
//!   and the bilinear fractions, made in f64 on the CPU once, as the CPU
//!   reference makes them — and (−2, −2, 0, 0) where no neighbour of s is
//!   in the frame or the ray is behind the camera: black. Without
//!   distortion s = q (the CPU reference copies the frame).
//! - the **codes**: a storage buffer, two 16-bit codes to a 32-bit word.
//!
//! Per frame: the codes are checked (size, bit depth, no code beyond the
//! table: one OR over the codes, no per-pixel arithmetic), copied in with
//! one `write_buffer`, the exposure with another, and the pass is recorded.
//! Nothing per pixel is computed on the CPU.

use std::time::Duration;

use glam::{DVec2, DVec3};

use super::gpu::{bind, buffer_entry, read_back, shader, texture_desc, Gpu};
use super::pipes::TARGET;
use super::video::is_distorted;
use crate::camera::video::EyeImage;
use crate::error::Error;
use crate::geom::CameraModel;
use crate::hdr::Response;

/// The remap's marker for an output pixel that shows nothing of the frame.
const OUTSIDE: [f32; 4] = [-2.0, -2.0, 0.0, 0.0];

/// One eye's GPU video path: its response table, undistortion remap and
/// code buffer, and the pass that turns codes into the renderer's
/// background. Its resources belong to the [`Gpu`] it was built on; use it
/// with that device only.
pub struct VideoPath {
    camera: CameraModel,
    bits: u8,
    codes: wgpu::Buffer,
    params: wgpu::Buffer,
    pipe: wgpu::RenderPipeline,
    bind: wgpu::BindGroup,
    layout: wgpu::BindGroupLayout,
    // Kept alive for the bind group.
    _lut: wgpu::Buffer,
    _remap: wgpu::Texture,
}

impl VideoPath {
    /// The path for one eye: `camera` is its calibrated model (size,
    /// intrinsics, distortion), `response` its recovered response, at the
    /// bit depth the camera streams.
    pub fn new(gpu: &Gpu, camera: &CameraModel, response: &Response) -> Result<VideoPath, Error> {
        Self::with_shift(gpu, camera, response, DVec2::ZERO)
    }

    /// As [`VideoPath::new`], every remap point moved by `shift` pixels (the
    /// tests prove that they see a half-pixel error).
    pub(crate) fn with_shift(
        gpu: &Gpu,
        camera: &CameraModel,
        response: &Response,
        shift: DVec2,
    ) -> Result<VideoPath, Error> {
        let (w, h) = (camera.width, camera.height);
        if w == 0 || h == 0 || w > 8192 || h > 8192 {
            return Err(Error::invalid(
                "the video path",
                format!("{w}×{h} is not a renderable size: use the eye camera's calibrated model"),
            ));
        }
        let lut = lookup_table(response)?;
        let d = &gpu.device;
        let code_bytes = code_bytes_len(w, h);
        let limit = d.limits().max_storage_buffer_binding_size;
        if code_bytes > limit || (lut.len() * 4) as u64 > limit {
            return Err(Error::invalid(
                "the video path",
                format!("a {w}×{h} frame needs {code_bytes} bytes of codes, more than this device's {limit}: stream a smaller frame"),
            ));
        }
        let storage = |label: &str, size: u64| {
            d.create_buffer(&wgpu::BufferDescriptor {
                label: Some(label),
                size,
                usage: wgpu::BufferUsages::STORAGE | wgpu::BufferUsages::COPY_DST,
                mapped_at_creation: false,
            })
        };
        let codes = storage("video codes", code_bytes);
        let lut_buf = storage("video response table", (lut.len() * 4) as u64);
        gpu.queue.write_buffer(&lut_buf, 0, &f32_bytes(&lut));
        let params = d.create_buffer(&wgpu::BufferDescriptor {
            label: Some("video params"),
            size: 16,
            usage: wgpu::BufferUsages::UNIFORM | wgpu::BufferUsages::COPY_DST,
            mapped_at_creation: false,
        });
        let remap = d.create_texture(&texture_desc(
            "video remap",
            w,
            h,
            wgpu::TextureFormat::Rgba32Float,
            wgpu::TextureUsages::TEXTURE_BINDING | wgpu::TextureUsages::COPY_DST,
        ));
        let table: Vec<f32> = remap_table(camera, shift).into_iter().flatten().collect();
        gpu.queue.write_texture(
            remap.as_image_copy(),
            &f32_bytes(&table),
            wgpu::TexelCopyBufferLayout {
                offset: 0,
                bytes_per_row: Some(w * 16),
                rows_per_image: Some(h),
            },
            remap.size(),
        );
        let (pipe, layout) = pipeline(gpu);
        let remap_view = remap.create_view(&Default::default());
        let bind = bind(
            gpu,
            &layout,
            &[
                (0, params.as_entire_binding()),
                (1, codes.as_entire_binding()),
                (2, lut_buf.as_entire_binding()),
                (3, wgpu::BindingResource::TextureView(&remap_view)),
            ],
        );
        Ok(VideoPath {
            camera: camera.clone(),
            bits: response.bits,
            codes,
            params,
            pipe,
            bind,
            layout,
            _lut: lut_buf,
            _remap: remap,
        })
    }

    /// The eye camera it was built for.
    pub fn camera(&self) -> &CameraModel {
        &self.camera
    }

    /// The bit depth of the codes it takes (the response's).
    pub fn bit_depth(&self) -> u8 {
        self.bits
    }

    /// Uploads `img` and records the pass that writes its linear radiance
    /// (alpha 0), undistorted, into `target` (Rgba32Float, the camera's
    /// size). The uploads go through the queue, so they land before `enc`'s
    /// commands run: submit `enc` before encoding the next frame.
    pub(crate) fn encode(
        &self,
        gpu: &Gpu,
        enc: &mut wgpu::CommandEncoder,
        img: &EyeImage,
        exposure: Duration,
        target: &wgpu::TextureView,
    ) -> Result<(), Error> {
        self.upload(gpu, img, exposure)?;
        self.binding().record(enc, target);
        Ok(())
    }

    /// Checks `img` and `exposure` and writes them into the path's code
    /// and parameter buffers (through the queue: they land before any
    /// command submitted after this call).
    pub(crate) fn upload(&self, gpu: &Gpu, img: &EyeImage, exposure: Duration) -> Result<(), Error> {
        let exposure_s = self.check(img, exposure)?;
        let (w, h) = (self.camera.width, self.camera.height);
        gpu.queue.write_buffer(&self.codes, 0, &code_bytes(&img.codes));
        let mut params = Vec::with_capacity(16);
        params.extend(exposure_s.to_le_bytes());
        for v in [w, h, 1u32 << self.bits] {
            params.extend(v.to_le_bytes());
        }
        gpu.queue.write_buffer(&self.params, 0, &params);
        Ok(())
    }

    /// What a pass needs to make the last uploaded frame: the standalone
    /// pipeline, and the bind group (group 1) and its layout for a pass
    /// that makes the video within its own shader (`video_at`).
    pub(crate) fn binding(&self) -> VideoBinding {
        VideoBinding {
            pipe: self.pipe.clone(),
            bind: self.bind.clone(),
            layout: self.layout.clone(),
        }
    }

    /// The frame linearised and undistorted on the GPU, read back: the
    /// GPU's `video::undistort(video::linearise(..))`, for tests and
    /// reports (a read-back stalls the GPU; the live loop never calls it).
    pub fn read_back(&self, gpu: &Gpu, img: &EyeImage, exposure: Duration) -> Result<Vec<[f32; 3]>, Error> {
        let target = gpu.device.create_texture(&texture_desc(
            "video read-back",
            self.camera.width,
            self.camera.height,
            TARGET,
            wgpu::TextureUsages::RENDER_ATTACHMENT | wgpu::TextureUsages::COPY_SRC,
        ));
        let mut enc = gpu.device.create_command_encoder(&Default::default());
        self.encode(gpu, &mut enc, img, exposure, &target.create_view(&Default::default()))?;
        Ok(read_back(gpu, enc, &target)?
            .into_iter()
            .map(|p| [p[0], p[1], p[2]])
            .collect())
    }

    /// Checks `img` and `exposure` against the path; the exposure in
    /// seconds.
    fn check(&self, img: &EyeImage, exposure: Duration) -> Result<f32, Error> {
        let (w, h) = (self.camera.width, self.camera.height);
        if (img.width, img.height) != (w, h) {
            return Err(Error::invalid(
                "the video frame",
                format!(
                    "the eye image is {}×{}, its video path's camera {w}×{h}: build the VideoPath from this eye's calibrated camera, at the size it streams",
                    img.width, img.height
                ),
            ));
        }
        let want = 3 * w as usize * h as usize;
        if img.codes.len() != want {
            return Err(Error::invalid(
                "the video frame",
                format!(
                    "the eye image has {} codes, 3 × {w} × {h} = {want} expected: the frame is truncated or not RGB",
                    img.codes.len()
                ),
            ));
        }
        if img.bit_depth != self.bits {
            return Err(Error::invalid(
                "the video frame",
                format!(
                    "the eye image's codes are {}-bit, the response's {}-bit: recover the response at the bit depth the camera streams (or stream at {} bits)",
                    img.bit_depth, self.bits, self.bits
                ),
            ));
        }
        // Any bit above the table's top code, in any code: one OR over the
        // codes (memory-bound, vectorised), no per-pixel arithmetic.
        let all = img.codes.iter().fold(0u16, |m, &z| m | z);
        if (all as u32) >> self.bits != 0 {
            let top = (1u32 << self.bits) - 1;
            let z = img.codes.iter().copied().max().unwrap_or(0);
            return Err(Error::invalid(
                "the video frame",
                format!(
                    "code {z} is beyond the response's {} codes (0–{top}): the image's bit_depth ({}) does not match its codes",
                    top + 1,
                    img.bit_depth
                ),
            ));
        }
        let s = exposure.as_secs_f64() as f32;
        if !(s.is_normal() && s > 0.0) {
            return Err(Error::invalid(
                "the video frame",
                format!("exposure {exposure:?} must be positive: pass the frame's exposure time"),
            ));
        }
        Ok(s)
    }
}

/// z_mid·exp(g_c(z)) per channel c and code z, channel-major (index
/// c·n + z, n = 2^bits), in f32: the CPU reference's table before its
/// division by the exposure.
fn lookup_table(response: &Response) -> Result<Vec<f32>, Error> {
    if response.bits == 0 || response.bits > 16 {
        return Err(Error::invalid(
            "the video path",
            format!("a {}-bit response: camera codes are 1 to 16 bits", response.bits),
        ));
    }
    let n = response.codes();
    if response.log_exposure.iter().any(|g| g.len() < n) {
        return Err(Error::invalid(
            "the video path",
            format!("the response has fewer than its {n} codes: re-run the response recovery"),
        ));
    }
    let mid = (n / 2) as f64;
    let mut lut = Vec::with_capacity(3 * n);
    for c in 0..3 {
        for z in 0..n {
            let x = mid * response.exposure(c, z as u16);
            if !x.is_finite() {
                return Err(Error::invalid(
                    "the video path",
                    format!("the response's g at code {z} (channel {c}) is not finite: re-run the response recovery"),
                ));
            }
            lut.push(x as f32);
        }
    }
    Ok(lut)
}

/// Per output pixel q (row-major), the remap entry (see the module):
/// s = `camera.project`((q − c)/f, 1) + `shift`, or s = q + `shift`
/// without distortion — the same f64 arithmetic as `video::undistort`.
pub(crate) fn remap_table(camera: &CameraModel, shift: DVec2) -> Vec<[f32; 4]> {
    let (w, h) = (camera.width as usize, camera.height as usize);
    let distorted = is_distorted(camera);
    (0..w * h)
        .map(|k| {
            let q = DVec2::new((k % w) as f64, (k / w) as f64);
            let s = if distorted {
                let ray = DVec3::new((q.x - camera.cx) / camera.fx, (q.y - camera.cy) / camera.fy, 1.0);
                camera.project(ray)
            } else {
                Some(q)
            };
            let Some(s) = s.map(|s| s + shift).filter(|s| s.is_finite()) else {
                return OUTSIDE;
            };
            let (x0, y0) = (s.x.floor(), s.y.floor());
            // Some neighbour, (x0 or x0 + 1, y0 or y0 + 1), in the frame?
            if x0 < -1.0 || y0 < -1.0 || x0 >= w as f64 || y0 >= h as f64 {
                return OUTSIDE;
            }
            [x0 as f32, y0 as f32, (s.x - x0) as f32, (s.y - y0) as f32]
        })
        .collect()
}

/// Bytes of the code buffer for a `w × h` frame: 2 per code, 3 codes per
/// pixel, rounded up to whole words.
fn code_bytes_len(w: u32, h: u32) -> u64 {
    (6 * w as u64 * h as u64).div_ceil(4) * 4
}

/// The codes as little-endian bytes, padded to whole 32-bit words.
fn code_bytes(codes: &[u16]) -> Vec<u8> {
    let len = (2 * codes.len()).div_ceil(4) * 4;
    let mut b = Vec::with_capacity(len);
    b.extend(codes.iter().flat_map(|z| z.to_le_bytes()));
    b.resize(len, 0);
    b
}

fn f32_bytes(v: &[f32]) -> Vec<u8> {
    v.iter().flat_map(|x| x.to_le_bytes()).collect()
}

/// A video path's GPU handles (shared, cheap to clone): what
/// [`super::shade::Renderer`] keeps to remake the last uploaded frame,
/// alone or inside its differential-shadow pass.
#[derive(Clone)]
pub(crate) struct VideoBinding {
    /// The standalone pass (`fs_video`; group 0 unused).
    pub pipe: wgpu::RenderPipeline,
    /// Group 1 of `video_gpu.wgsl`: parameters, codes, table, remap.
    pub bind: wgpu::BindGroup,
    /// Its layout.
    pub layout: wgpu::BindGroupLayout,
}

impl VideoBinding {
    /// Records the standalone pass of the last uploaded frame into `target`.
    pub(crate) fn record(&self, enc: &mut wgpu::CommandEncoder, target: &wgpu::TextureView) {
        let mut pass = super::gpu::colour_pass(enc, "video: linearise + undistort", target, None);
        pass.set_pipeline(&self.pipe);
        pass.set_bind_group(1, &self.bind, &[]);
        pass.draw(0..3, 0..1);
    }
}

/// The pass's pipeline and bind-group layout (group 1; no group 0).
fn pipeline(gpu: &Gpu) -> (wgpu::RenderPipeline, wgpu::BindGroupLayout) {
    let frag = wgpu::ShaderStages::FRAGMENT;
    let read = wgpu::BufferBindingType::Storage { read_only: true };
    let layout = gpu.device.create_bind_group_layout(&wgpu::BindGroupLayoutDescriptor {
        label: Some("video"),
        entries: &[
            buffer_entry(0, frag, wgpu::BufferBindingType::Uniform),
            buffer_entry(1, frag, read),
            buffer_entry(2, frag, read),
            wgpu::BindGroupLayoutEntry {
                visibility: frag,
                ..super::gpu::tex_entry(3)
            },
        ],
    });
    let pl = gpu.device.create_pipeline_layout(&wgpu::PipelineLayoutDescriptor {
        label: Some("video"),
        bind_group_layouts: &[None, Some(&layout)],
        immediate_size: 0,
    });
    let module = shader(gpu, "video", include_str!("video_gpu.wgsl"));
    let pipe = gpu.device.create_render_pipeline(&wgpu::RenderPipelineDescriptor {
        label: Some("video"),
        layout: Some(&pl),
        vertex: wgpu::VertexState {
            module: &module,
            entry_point: Some("vs_video"),
            compilation_options: Default::default(),
            buffers: &[],
        },
        primitive: Default::default(),
        depth_stencil: None,
        multisample: Default::default(),
        fragment: Some(wgpu::FragmentState {
            module: &module,
            entry_point: Some("fs_video"),
            compilation_options: Default::default(),
            targets: &[Some(wgpu::ColorTargetState {
                format: TARGET,
                blend: None,
                write_mask: wgpu::ColorWrites::ALL,
            })],
        }),
        multiview_mask: None,
        cache: None,
    });
    (pipe, layout)
}

#[cfg(test)]
mod tests;
