//! The simulated stereo HMD rendered on the GPU: the simulator's GPU half.
//! A moving head needs a new view every frame, which the CPU trace
//! ([`SimHmd::radiance`]) cannot give at video rate, so each eye's frame is
//! traced and exposed by one compute pass (`scene.wgsl`), and
//! [`SimHmdSource`] streams the frames behind
//! [`VideoSource`](crate::camera::video::VideoSource).
//!
//! This module imports the simulator (`camera::sim`) on purpose — it *is*
//! the simulator, on another processor — and is the one part of `render`
//! allowed to (`tests/integration/layering.rs`). The rest of the live loop
//! sees only a `VideoSource`.
//!
//! ## Uploaded once ([`GpuSimHmd::new`])
//! - **Ray maps**, one per eye: the camera-frame unit ray of every
//!   stratified subsample, `CameraModel::unproject` on the CPU (f64, then
//!   f32) at exactly `Scene::render`'s positions, q = (x − ½ + (s_x + ½)/n,
//!   y − ½ + (s_y + ½)/n) for an n × n grid per pixel; the ray's w holds the
//!   pixel's vignetting v = 1 − s·(1 − cos⁴θ), θ the angle of the pixel
//!   centre's ray off the axis, as `SimImager` computes it (1 without).
//! - **The environment** as an Rgba32Float lat-long texture: a
//!   `LatLong` map as it is; the procedural sky rasterised by
//!   `Environment::to_latlong` at [`PROCEDURAL_LATLONG`] (2048 × 1024, 2 × 2
//!   samples a texel: 0.18° texels, finer than the default eye's 0.22°
//!   pixels, 32 MiB). Read as `LatLongMap::sample` reads it: bilinear by
//!   hand with `textureLoad`, u wrapping, v clamped, so a `LatLong`
//!   environment is sampled as on the CPU up to f32 rounding. A procedural
//!   sky differs from the CPU's exact evaluation where the rasterised map
//!   blurs its edges (horizon, windows, sun) over a texel.
//! - **The marker**: its reflectance per texel, computed on the CPU by the
//!   same expression as `ImageTarget::reflectance`, looked up at the
//!   floored texel; outside the texture the ray misses it.
//! - **The code table** of `FastSensor` (output code per ADC code).
//!
//! ## Per frame ([`GpuSimHmd::render`])
//! A small uniform per eye: world ← eye (its rotation, for environment
//! lookups), the ball's centre in the eye frame, marker ← eye, the
//! marker's light, k_c, the ADC scale, W, σ_r, the seed and the frame.
//! The head is drawn at its pose at the frame's mid-exposure time
//! ([`SimHmdParams::frame_time`](crate::camera::sim::hmd::SimHmdParams::frame_time)).
//!
//! ## The pixel
//! The trace follows `Scene::trace` branch for branch: the nearer of the
//! card and the ball (roots ahead of the eye only); a ball hit reflects,
//! r = v − 2(v·n)n, and the reflected ray meets the camera body, the card or
//! the environment (the nearer of body and card); a ball hit carries the
//! ball's reflectance ρ. The aa² subsamples are averaged. Then the sensor
//! (`camera::sim::sensor`, its fast sampler `sensor::fast`):
//!
//! 1. λ_c = L_c · k_c · v, k_c = t · S_c · (2.4/N)² (exposure, sensitivity,
//!    aperture; mean electrons per unit radiance);
//! 2. e = min(λ + √(λ + σ_r²) · z, W), z a standard normal;
//! 3. a = ⌊clamp(e · s, 0, A) + ½⌋, s = g·A/(0.98 W), A = 2^b_adc − 1;
//! 4. code = table\[a\].
//!
//! With noise off z = 0, so the code is `FastSensor::mean_code(λ, g)`.
//!
//! **The noise.** z comes from a counter-based hash — PCG4D (Jarzynski &
//! Olano, *Hash Functions for GPU Rendering*, JCGT 9(3), 2020) of (pixel,
//! eye, frame seq), hashed again with the seed — through Box–Muller (Box &
//! Muller 1958) on 24-bit uniforms (so |z| ≤ 5.77: the normal's tails
//! beyond are cut, probability 8·10⁻⁹). Frames are reproducible from
//! (seed, seq) and independent of how many were rendered before.
//!
//! The GPU draws the shot and read noise together as one normal,
//! N(λ, λ + σ_r²), at every λ. The CPU fast sampler does so only for
//! 30 e⁻ ≤ λ below the well's 8σ band; below 30 e⁻ it draws Poisson(λ)
//! exactly (plus σ_r·Z), near the well it clips the shot noise before
//! adding the read noise. What changes:
//! - below 30 e⁻ the electrons have the right mean and variance but no
//!   skew (the Poisson's is 1/√λ; of the sum, λ/(λ + σ_r²)^{3/2}, 0.09 at
//!   λ = 22 e⁻ with the default σ_r = 4) and are continuous, not integer;
//!   only the higher moments of dark codes differ (at gain 8 with the
//!   default sensor 30 e⁻ is ADC code 84, 8-bit code ~39: the marker's
//!   black, shadowed ground);
//! - the clip at W: it acts only where e ≥ W, where the ADC is at full
//!   scale anyway for every gain ≥ 1 (s·W = g·A/0.98 > A), so where it is
//!   placed changes no code.

use glam::{DVec2, DVec3};
use rayon::prelude::*;

use super::gpu::{bind, buffer_entry, layouts, map_read_on, shader, tex_entry, texture_desc, upload, Gpu};
use crate::camera::sim::hmd::{SimHmd, EYES};
use crate::camera::video::EyeImage;
use crate::envmap::{Environment, LatLongMap};
use crate::error::Error;

mod source;
pub use source::SimHmdSource;

#[cfg(test)]
mod tests;

/// The lat-long resolution a procedural sky is rasterised at, and the
/// samples per texel per axis (see the module docs).
pub const PROCEDURAL_LATLONG: (u32, u32, u32) = (2048, 1024, 2);

/// Bytes of the per-eye uniform (`Frame` in `scene.wgsl`).
const UNIFORM_BYTES: usize = 272;

/// One eye's GPU state.
#[derive(Clone)]
struct Eye {
    uniform: wgpu::Buffer,
    bind: wgpu::BindGroup,
}

/// The simulated stereo HMD on the GPU: both eyes' frames, traced and
/// exposed in one submit. Holds clones of the device and queue, so it is
/// `Send` and may live on its own thread.
///
/// A clone shares the GPU state (ray maps, environment, the codes and their
/// read-back): cheap, for several runs over one upload, but render from one
/// clone at a time.
#[derive(Clone)]
pub struct GpuSimHmd {
    device: wgpu::Device,
    queue: wgpu::Queue,
    adapter: String,
    sim: SimHmd,
    pipe: wgpu::ComputePipeline,
    eyes: Vec<Eye>,
    codes: wgpu::Buffer,
    /// The codes' read-back (mapped and unmapped every frame).
    staging: wgpu::Buffer,
    env_size: (u32, u32),
    /// k_c: mean electrons per unit radiance.
    k: [f64; 3],
}

impl GpuSimHmd {
    /// Uploads `sim`'s ray maps, environment, marker and code table to
    /// `gpu`. Errors when the device cannot hold them (it names the limit)
    /// or the environment map is malformed.
    pub fn new(gpu: &Gpu, sim: SimHmd) -> Result<GpuSimHmd, Error> {
        let p = &sim.params;
        let (w, h, aa) = (p.width, p.height, p.antialias.max(1));
        let limits = gpu.device.limits();
        let ray_bytes = w as u64 * h as u64 * (aa * aa) as u64 * 16;
        let code_bytes = 2 * w as u64 * h as u64 * 3 * 4;
        let most = limits.max_storage_buffer_binding_size.min(limits.max_buffer_size);
        if ray_bytes.max(code_bytes) > most {
            return Err(Error::invalid(
                "the simulated HMD",
                format!(
                    "{w}×{h} pixels at {aa}×{aa} samples need a {} byte buffer, more than this device's {most}: \
                     lower sim.width/height or sim.antialias",
                    ray_bytes.max(code_bytes)
                ),
            ));
        }
        let rasterised;
        let map: &LatLongMap = match sim.environment.as_ref() {
            Environment::LatLong(m) => {
                if m.width == 0 || m.height == 0 || m.pixels.len() != (m.width * m.height) as usize {
                    return Err(Error::invalid(
                        "the simulated HMD's environment",
                        format!("a {}×{} map with {} texels", m.width, m.height, m.pixels.len()),
                    ));
                }
                m
            }
            env @ Environment::Procedural(_) => {
                let (ew, eh, ss) = PROCEDURAL_LATLONG;
                rasterised = env.to_latlong(ew, eh, ss);
                &rasterised
            }
        };
        let max_tex = limits.max_texture_dimension_2d;
        if map.width > max_tex || map.height > max_tex {
            return Err(Error::invalid(
                "the simulated HMD's environment",
                format!(
                    "{}×{} is over this device's {max_tex} texels a side: downsample it",
                    map.width, map.height
                ),
            ));
        }
        let env_size = (map.width, map.height);
        let env = gpu.device.create_texture(&texture_desc(
            "simhmd environment",
            map.width,
            map.height,
            wgpu::TextureFormat::Rgba32Float,
            wgpu::TextureUsages::TEXTURE_BINDING | wgpu::TextureUsages::COPY_DST,
        ));
        upload(gpu, &env, &map.pixels);
        let env_view = env.create_view(&Default::default());

        let storage = |label: &str, bytes: &[u8], usage: wgpu::BufferUsages| {
            use wgpu::util::DeviceExt;
            gpu.device.create_buffer_init(&wgpu::util::BufferInitDescriptor {
                label: Some(label),
                contents: bytes,
                usage,
            })
        };
        let read_only = wgpu::BufferUsages::STORAGE;
        let marker: Vec<f32> = match &sim.marker {
            Some((_, tex, _)) => {
                let (b, wh) = tex.black_white;
                tex.image
                    .pixels
                    .iter()
                    .map(|&v| b + (wh - b) * (v as f32 / 255.0))
                    .collect()
            }
            None => Vec::new(),
        };
        // wgpu binds no empty buffer: a texture of no texels gets one unread.
        let marker = storage("simhmd marker", &f32_bytes(&marker, 1), read_only);
        let table: Vec<u32> = sim.fast_sensor().table().iter().map(|&c| c as u32).collect();
        let table = storage("simhmd code table", &u32_bytes(&table), read_only);
        let codes = gpu.device.create_buffer(&wgpu::BufferDescriptor {
            label: Some("simhmd codes"),
            size: code_bytes,
            usage: wgpu::BufferUsages::STORAGE | wgpu::BufferUsages::COPY_SRC,
            mapped_at_creation: false,
        });
        let staging = gpu.device.create_buffer(&wgpu::BufferDescriptor {
            label: Some("simhmd read-back"),
            size: code_bytes,
            usage: wgpu::BufferUsages::COPY_DST | wgpu::BufferUsages::MAP_READ,
            mapped_at_creation: false,
        });

        let have = gpu.device.limits().max_storage_buffers_per_shader_stage;
        if have < 5 {
            return Err(Error::gpu(format!(
                "the simulated HMD's pass reads 5 storage buffers, this device allows {have} per stage: use a GPU (or lavapipe) that allows 5"
            )));
        }
        let module = shader(gpu, "simhmd", include_str!("scene.wgsl"));
        let compute = wgpu::ShaderStages::COMPUTE;
        let ro = wgpu::BufferBindingType::Storage { read_only: true };
        let (layout, pl) = layouts(
            gpu,
            "simhmd",
            &[
                // Storage, not uniform: see scene.wgsl.
                buffer_entry(0, compute, ro),
                buffer_entry(1, compute, ro),
                wgpu::BindGroupLayoutEntry {
                    visibility: compute,
                    ..tex_entry(2)
                },
                buffer_entry(3, compute, ro),
                buffer_entry(4, compute, ro),
                buffer_entry(5, compute, wgpu::BufferBindingType::Storage { read_only: false }),
            ],
        );
        let pipe = gpu.device.create_compute_pipeline(&wgpu::ComputePipelineDescriptor {
            label: Some("simhmd"),
            layout: Some(&pl),
            module: &module,
            entry_point: Some("cs_eye"),
            compilation_options: Default::default(),
            cache: None,
        });
        let mut eyes = Vec::with_capacity(2);
        for eye in EYES {
            let rays = storage("simhmd rays", &f32_bytes(&ray_map(&sim, eye), 4), read_only);
            let uniform = gpu.device.create_buffer(&wgpu::BufferDescriptor {
                label: Some("simhmd frame"),
                size: UNIFORM_BYTES as u64,
                usage: wgpu::BufferUsages::STORAGE | wgpu::BufferUsages::COPY_DST,
                mapped_at_creation: false,
            });
            let bind = bind(
                gpu,
                &layout,
                &[
                    (0, uniform.as_entire_binding()),
                    (1, rays.as_entire_binding()),
                    (2, wgpu::BindingResource::TextureView(&env_view)),
                    (3, marker.as_entire_binding()),
                    (4, table.as_entire_binding()),
                    (5, codes.as_entire_binding()),
                ],
            );
            eyes.push(Eye { uniform, bind });
        }
        let exposure = p.exposure_ms * 1e-3;
        let k = std::array::from_fn(|c| p.sensor.mean_electrons(1.0, c, exposure, 1.0));
        Ok(GpuSimHmd {
            device: gpu.device.clone(),
            queue: gpu.queue.clone(),
            adapter: gpu.name.clone(),
            sim,
            pipe,
            eyes,
            codes,
            staging,
            env_size,
            k,
        })
    }

    /// Both eyes' codes of frame `seq` (left, right), with the sensor's
    /// noise or without (each channel at its mean electrons): two compute
    /// passes and one read-back in one submit.
    pub fn render(&self, seq: u64, noise: bool) -> Result<[EyeImage; 2], Error> {
        let p = &self.sim.params;
        let (w, h) = (p.width, p.height);
        let per_eye = w as u64 * h as u64 * 3 * 4;
        let mut enc = self.device.create_command_encoder(&Default::default());
        for (eye, e) in self.eyes.iter().enumerate() {
            let offset = (eye as u64 * per_eye / 4) as u32;
            self.queue
                .write_buffer(&e.uniform, 0, &self.frame_uniform(eye, seq, noise, offset));
            let mut pass = enc.begin_compute_pass(&wgpu::ComputePassDescriptor {
                label: Some("simhmd eye"),
                timestamp_writes: None,
            });
            pass.set_pipeline(&self.pipe);
            pass.set_bind_group(0, &e.bind, &[]);
            pass.dispatch_workgroups(w.div_ceil(8), h.div_ceil(8), 1);
        }
        enc.copy_buffer_to_buffer(&self.codes, 0, &self.staging, 0, 2 * per_eye);
        let bytes = map_read_on(&self.device, &self.queue, enc, &self.staging)?;
        let bit_depth = p.sensor.output_bits;
        let image = |eye: usize| EyeImage {
            width: w,
            height: h,
            bit_depth,
            codes: bytes[eye * per_eye as usize..(eye + 1) * per_eye as usize]
                .chunks_exact(4)
                .map(|b| u32::from_le_bytes([b[0], b[1], b[2], b[3]]).min(u16::MAX as u32) as u16)
                .collect(),
        };
        Ok([image(0), image(1)])
    }

    /// The uniform of eye `eye` at frame `seq` (`Frame` in `scene.wgsl`).
    fn frame_uniform(&self, eye: usize, seq: u64, noise: bool, code_offset: u32) -> Vec<u8> {
        let sim = &self.sim;
        let p = &sim.params;
        let world_from_eye = p.world_from_eye(eye, p.frame_time(seq));
        let eye_from_world = world_from_eye.inverse();
        let ball = eye_from_world.apply(sim.ball_centre_world);
        let mut u = Uniform::default();
        u.mat3(&world_from_eye.rotation);
        match &sim.marker {
            Some((world_from_marker, tex, light)) => {
                // As `Card::new` forms it: (eye ← marker)⁻¹.
                let marker_from_eye = eye_from_world.compose(world_from_marker).inverse();
                u.mat3(&marker_from_eye.rotation);
                u.vec3(marker_from_eye.translation, 1.0);
                u.push_ball(ball, sim);
                u.f32s([light[0], light[1], light[2], 0.0]);
                let (a, c) = (tex.px_per_metre, tex.offset_px);
                u.f32s([a.x as f32, a.y as f32, c.x as f32, c.y as f32]);
            }
            None => {
                u.mat3(&glam::DMat3::IDENTITY);
                u.vec3(DVec3::ZERO, 0.0);
                u.push_ball(ball, sim);
                u.f32s([0.0; 4]);
                u.f32s([0.0; 4]);
            }
        }
        let fast = sim.fast_sensor();
        let s = &p.sensor;
        u.f32s([self.k[0] as f32, self.k[1] as f32, self.k[2] as f32, 0.0]);
        let adc_max = ((1u32 << s.adc_bits) - 1) as f32;
        u.f32s([
            fast.adc_scale(p.gain) as f32,
            s.full_well_e as f32,
            s.read_noise_e as f32,
            adc_max,
        ]);
        u.u32s([p.width, p.height, p.antialias.max(1), noise as u32]);
        let (tw, th) = sim
            .marker
            .as_ref()
            .map_or((0, 0), |(_, t, _)| (t.image.width, t.image.height));
        u.u32s([tw, th, eye as u32, code_offset]);
        u.u32s([p.seed as u32, (p.seed >> 32) as u32, seq as u32, (seq >> 32) as u32]);
        debug_assert_eq!(u.0.len(), UNIFORM_BYTES);
        u.0
    }

    /// Moves the head along `motion` from now on (nothing uploaded depends
    /// on the head's path: the next frame is drawn on the new one).
    pub fn set_motion(&mut self, motion: crate::camera::sim::hmd::Motion) {
        self.sim.params.head.motion = motion;
    }

    /// The simulator this renders (its truth is for scoring only).
    pub fn sim(&self) -> &SimHmd {
        &self.sim
    }

    /// The adapter it runs on, e.g. "llvmpipe (LLVM 15.0.6, 256 bits) (Vulkan)".
    pub fn adapter(&self) -> &str {
        &self.adapter
    }

    /// The lat-long environment texture's size, texels.
    pub fn environment_size(&self) -> (u32, u32) {
        self.env_size
    }
}

/// The uniform's bytes, written field by field (WGSL uniform layout:
/// mat3x3 columns padded to 16 bytes).
#[derive(Default)]
struct Uniform(Vec<u8>);

impl Uniform {
    fn f32s(&mut self, v: [f32; 4]) {
        self.0.extend(v.iter().flat_map(|x| x.to_le_bytes()));
    }
    fn u32s(&mut self, v: [u32; 4]) {
        self.0.extend(v.iter().flat_map(|x| x.to_le_bytes()));
    }
    fn vec3(&mut self, v: DVec3, w: f32) {
        self.f32s([v.x as f32, v.y as f32, v.z as f32, w]);
    }
    fn mat3(&mut self, m: &glam::DMat3) {
        for col in [m.x_axis, m.y_axis, m.z_axis] {
            self.vec3(col, 0.0);
        }
    }
    /// The ball (centre in the eye, radius), ρ and body radius, body radiance.
    fn push_ball(&mut self, centre: DVec3, sim: &SimHmd) {
        let b = &sim.ball;
        self.vec3(centre, b.radius_m as f32);
        let r = b.reflectance.map(|x| x as f32);
        self.f32s([r[0], r[1], r[2], b.camera_body_radius_m as f32]);
        let l = b.camera_body_radiance;
        self.f32s([l[0], l[1], l[2], 0.0]);
    }
}

/// Eye `eye`'s ray map: per pixel (row-major), its aa × aa subsample rays
/// (row-major) as (x, y, z, vignetting), at `Scene::render`'s positions.
fn ray_map(sim: &SimHmd, eye: usize) -> Vec<f32> {
    let p = &sim.params;
    let cam = &sim.cameras[eye];
    let (w, aa) = (p.width as usize, p.antialias.max(1) as usize);
    let strength = p.sensor.vignetting;
    let mut out = vec![0f32; w * p.height as usize * aa * aa * 4];
    out.par_chunks_mut(w * aa * aa * 4).enumerate().for_each(|(y, row)| {
        for (x, pixel) in row.chunks_exact_mut(aa * aa * 4).enumerate() {
            let v = if strength > 0.0 {
                let z = cam.unproject(DVec2::new(x as f64, y as f64)).z;
                (1.0 - strength * (1.0 - z.powi(4))) as f32
            } else {
                1.0
            };
            for sy in 0..aa {
                for sx in 0..aa {
                    let q = DVec2::new(
                        x as f64 - 0.5 + (sx as f64 + 0.5) / aa as f64,
                        y as f64 - 0.5 + (sy as f64 + 0.5) / aa as f64,
                    );
                    let d = cam.unproject(q);
                    let k = 4 * (sy * aa + sx);
                    pixel[k..k + 4].copy_from_slice(&[d.x as f32, d.y as f32, d.z as f32, v]);
                }
            }
        }
    });
    out
}

/// Little-endian bytes of `v`, padded with zeros to at least `min` values.
fn f32_bytes(v: &[f32], min: usize) -> Vec<u8> {
    let mut b: Vec<u8> = v.iter().flat_map(|x| x.to_le_bytes()).collect();
    b.resize(b.len().max(4 * min), 0);
    b
}

fn u32_bytes(v: &[u32]) -> Vec<u8> {
    v.iter().flat_map(|x| x.to_le_bytes()).collect()
}

// The GPU state moves to the capture thread with its source.
const _: fn() = || {
    fn send<T: Send>() {}
    send::<GpuSimHmd>();
};
