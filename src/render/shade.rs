//! The first of the paper's passes on wgpu: environment illumination,
//! diffuse, through the irradiance map (`diffuse.exr`, E(n)/π by normal —
//! whichever model the budget chose: SH, lights, or direct filtering),
//! composited over the camera frame in linear radiance, f32 throughout so a
//! sun cannot overflow. The shader is `shade.wgsl`.
//!
//! Projection: the calibrated pinhole (fx, fy, cx, cy; OpenCV's pixel
//! centres) in the vertex shader, so the silhouette lands where
//! `CameraModel::project` puts it; lens distortion is not applied to the
//! render yet (undistort the frame, or use a distortion-free model).

use glam::{DMat3, Mat4};

use super::accum::{halton, Accumulator};
use super::cache::Cache;
use super::gpu::{read_back, rigid_mat4, rot_mat4, texture_desc, uniform, upload, upload_alpha, Gpu};
use super::mesh::{Mesh, Texture};
use super::pipes::{Pipes, TARGET};
use super::shadow::{Catcher, Shadows};
use crate::envmap::LatLongMap;
use crate::error::Error;
use crate::geom::{CameraModel, Rigid};
use crate::illum::lights::Light;

/// How an object's passes combine.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Blend {
    /// One fused pass, albedo·skin·E/π + k_s·G in f32: physically
    /// consistent (the default).
    Physical,
    /// The paper's separate passes blended in the framebuffer: skin, then
    /// diffuse with (DST_COLOR, ONE_MINUS_SRC_ALPHA), then glossy with
    /// (ONE, ONE). In an f32 target it equals `Physical` to rounding (the
    /// paper's 8-bit framebuffer clamped each pass).
    Paper,
}

/// One object to draw.
#[derive(Clone)]
pub struct Object<'a> {
    /// Its mesh (object frame).
    pub mesh: &'a Mesh,
    /// Object → camera.
    pub cam_from_object: Rigid,
    /// Object → probe (world) frame, rotation only: the diffuse map is
    /// indexed by world-frame normals.
    pub world_from_object: DMat3,
    /// Diffuse albedo.
    pub albedo: [f32; 3],
    /// Weight of the glossy map ([`Renderer::set_glossy`]); 0 = diffuse only.
    pub specular: f32,
    /// The skin (albedo) texture, multiplied into `albedo` by the mesh's
    /// texture coordinates (the paper's skin-texture pass).
    pub texture: Option<&'a Texture>,
    /// Which probe lights it ([`Renderer::set_probe`]); 0 by default.
    pub probe: usize,
}

impl<'a> Object<'a> {
    /// A white diffuse object at `cam_from_object`, its axes the world's
    /// turned by `world_from_object`, lit by probe 0.
    pub fn new(mesh: &'a Mesh, cam_from_object: Rigid, world_from_object: DMat3) -> Object<'a> {
        Object {
            mesh,
            cam_from_object,
            world_from_object,
            albedo: [1.0; 3],
            specular: 0.0,
            texture: None,
            probe: 0,
        }
    }

    /// The passes its material needs: "skin", "diffuse", "glossy".
    pub fn passes(&self) -> Vec<&'static str> {
        let mut p = Vec::new();
        if self.texture.is_some() {
            p.push("skin");
        }
        p.push("diffuse");
        if self.specular > 0.0 {
            p.push("glossy");
        }
        p
    }
}

/// Depth range, metres.
const NEAR: f32 = 0.01;
const FAR: f32 = 100.0;

/// Renders `objects` over `background` (linear radiance, `camera`'s size) lit
/// by `diffuse`; returns RGBA per pixel, row-major: radiance, and alpha 1
/// where an object covers the pixel centre. One-shot: see [`Renderer`] for
/// a frame loop.
pub fn render_diffuse(
    gpu: &Gpu,
    camera: &CameraModel,
    background: &[[f32; 3]],
    objects: &[Object],
    diffuse: &LatLongMap,
) -> Result<Vec<[f32; 4]>, Error> {
    let mut r = Renderer::new(gpu, camera, diffuse)?;
    r.set_background(background)?;
    r.render(objects)
}

/// The passes, built once: pipelines, targets and textures persist across
/// frames; the background, the probes' maps and the lights can be replaced
/// between frames (the hot swap of a new capture), and meshes are uploaded
/// once per distinct mesh.
pub struct Renderer<'g> {
    gpu: &'g Gpu,
    camera: CameraModel,
    pipes: Pipes,
    target: wgpu::Texture,
    depth: wgpu::TextureView,
    /// Per probe: its diffuse and glossy maps.
    probes: Vec<(wgpu::Texture, wgpu::Texture)>,
    /// Per probe: whether its glossy map is a dual paraboloid.
    paraboloid: Vec<bool>,
    background: wgpu::Texture,
    cache: Cache,
    /// The 1×1 white that stands in for no skin texture.
    white: wgpu::Texture,
    shadows: Shadows,
    /// The video darkened by the shadows (differential rendering), made
    /// once per frame.
    shadowed: wgpu::Texture,
    /// The GPU video ([`Renderer::set_background_video`]), made in the
    /// frame's own passes; none when the background came from the CPU.
    video: Option<video::LiveVideo>,
    /// How the last frame made its GPU video (tests read it).
    pub(crate) last_video_pass: Option<video::VideoPass>,
    accum: Option<Accumulator>,
    jitter: [f32; 2],
    blend: Blend,
}

const SAMPLED: wgpu::TextureUsages = wgpu::TextureUsages::TEXTURE_BINDING.union(wgpu::TextureUsages::COPY_DST);

fn map_texture(gpu: &Gpu, label: &str, w: u32, h: u32) -> wgpu::Texture {
    gpu.device
        .create_texture(&texture_desc(label, w, h, wgpu::TextureFormat::Rgba32Float, SAMPLED))
}

impl<'g> Renderer<'g> {
    /// The passes for `camera`'s image size, lit by `diffuse` (probe 0).
    pub fn new(gpu: &'g Gpu, camera: &CameraModel, diffuse: &LatLongMap) -> Result<Self, Error> {
        let (w, h) = (camera.width, camera.height);
        if w == 0 || h == 0 || w > 8192 || h > 8192 {
            return Err(Error::invalid(
                "the render",
                format!("{w}×{h} is not a renderable size"),
            ));
        }
        let d = &gpu.device;
        let target = d.create_texture(&texture_desc(
            "radiance",
            w,
            h,
            TARGET,
            wgpu::TextureUsages::RENDER_ATTACHMENT
                | wgpu::TextureUsages::COPY_SRC
                | wgpu::TextureUsages::COPY_DST
                | wgpu::TextureUsages::TEXTURE_BINDING,
        ));
        let depth = d
            .create_texture(&texture_desc(
                "depth",
                w,
                h,
                wgpu::TextureFormat::Depth32Float,
                wgpu::TextureUsages::RENDER_ATTACHMENT,
            ))
            .create_view(&Default::default());
        let mut r = Renderer {
            gpu,
            camera: camera.clone(),
            pipes: Pipes::new(gpu),
            target,
            depth,
            probes: Vec::new(),
            paraboloid: Vec::new(),
            background: d.create_texture(&texture_desc(
                "background",
                w,
                h,
                TARGET,
                // RENDER_ATTACHMENT: the GPU video path writes it.
                SAMPLED | wgpu::TextureUsages::COPY_SRC | wgpu::TextureUsages::RENDER_ATTACHMENT,
            )),
            cache: Cache::default(),
            white: map_texture(gpu, "white", 1, 1),
            shadows: Shadows::new(gpu),
            shadowed: d.create_texture(&texture_desc(
                "shadowed video",
                w,
                h,
                TARGET,
                wgpu::TextureUsages::RENDER_ATTACHMENT | wgpu::TextureUsages::COPY_SRC,
            )),
            video: None,
            last_video_pass: None,
            accum: None,
            jitter: [0.0; 2],
            blend: Blend::Physical,
        };
        upload(gpu, &r.white, &[[1.0; 3]]);
        r.set_probe(0, diffuse, None)?;
        Ok(r)
    }

    /// Sets probe 0's glossy map (`glossy_s<EXP>.exr`: radiance prefiltered
    /// with a normalised Phong lobe, by reflection direction) that objects
    /// with a `specular` weight reflect.
    pub fn set_glossy(&mut self, glossy: &LatLongMap) -> Result<(), Error> {
        self.paraboloid[0] = false;
        refill(self.gpu, &mut self.probes[0].1, "glossy", glossy)
    }

    /// Sets probe `slot`'s glossy map as a dual paraboloid
    /// (`glossy_s<EXP>_paraboloid.exr`: front | back, 2N × N), read by the
    /// reflection direction in that layout (view-independent, as the paper's
    /// glossy maps).
    pub fn set_glossy_paraboloid(&mut self, slot: usize, image: &crate::image::Image<[f32; 3]>) -> Result<(), Error> {
        if slot >= self.probes.len() {
            return Err(Error::invalid(
                "the render",
                format!("no probe {slot}: set its maps first"),
            ));
        }
        if image.width != 2 * image.height || image.height == 0 {
            return Err(Error::invalid(
                "the render",
                format!(
                    "a dual paraboloid is 2N × N (front | back); this image is {}×{}",
                    image.width, image.height
                ),
            ));
        }
        refill(self.gpu, &mut self.probes[slot].1, "glossy", image)?;
        self.paraboloid[slot] = true;
        Ok(())
    }

    /// Sets probe `slot`'s maps (slots are added in order: `slot` may be at
    /// most the number of probes); objects choose theirs by
    /// [`Object::probe`]. No glossy map leaves the slot's one (black at
    /// first).
    pub fn set_probe(&mut self, slot: usize, diffuse: &LatLongMap, glossy: Option<&LatLongMap>) -> Result<(), Error> {
        if slot > self.probes.len() {
            return Err(Error::invalid(
                "the render",
                format!("probe {slot} set before probe {}", self.probes.len()),
            ));
        }
        if slot == self.probes.len() {
            let black = map_texture(self.gpu, "glossy", 1, 1);
            upload(self.gpu, &black, &[[0.0; 3]]);
            self.probes.push((map_texture(self.gpu, "diffuse", 1, 1), black));
            self.paraboloid.push(false);
        }
        refill(self.gpu, &mut self.probes[slot].0, "diffuse", diffuse)?;
        if let Some(g) = glossy {
            self.paraboloid[slot] = false;
            refill(self.gpu, &mut self.probes[slot].1, "glossy", g)?;
        }
        Ok(())
    }

    /// Swaps in a new capture's illumination (probe 0's maps) and, when
    /// shadows are on, its lights ([`super::live`]).
    pub fn swap_in(&mut self, ill: &super::live::Illumination) -> Result<(), Error> {
        self.set_probe(0, &ill.diffuse, ill.glossy.as_ref())?;
        self.set_lights(&ill.lights)
    }

    /// New shadowing lights (a new capture's) for the same catcher.
    pub fn set_lights(&mut self, lights: &[Light]) -> Result<(), Error> {
        self.shadows.replace_lights(lights)
    }

    /// Chooses how an object's passes combine ([`Blend`]); the paper's
    /// blend needs a device that blends f32 targets.
    pub fn set_blend(&mut self, blend: Blend) -> Result<(), Error> {
        if blend == Blend::Paper && self.pipes.paper.is_none() {
            return Err(Error::invalid(
                "the render",
                "the paper's blend needs a device that blends f32 targets (FLOAT32_BLENDABLE); use the default",
            ));
        }
        self.blend = blend;
        Ok(())
    }

    /// Turns on soft shadows: `lights` (world frame, as `lights.json`) cast
    /// the objects' shadows onto `catcher` (camera frame), and the video is
    /// darkened there by differential rendering ([`super::shadow`]). No
    /// lights or no catcher turns the pass off.
    pub fn set_shadows(
        &mut self,
        lights: &[Light],
        world_from_cam: DMat3,
        catcher: Option<Catcher>,
    ) -> Result<(), Error> {
        self.shadows.set(lights, world_from_cam, catcher)
    }

    /// The scene's passes for `objects` and `samples`, as the timing report
    /// names them.
    pub fn describe_passes(&self, objects: &[Object], samples: u32) -> String {
        let mut scene = vec!["video".to_string()];
        if self.shadows.active() {
            scene.push("shadow maps + differential shadows".into());
        }
        let objs: Vec<String> = objects
            .iter()
            .map(|o| match self.blend {
                Blend::Physical => o.passes().join("+"),
                Blend::Paper if o.specular > 0.0 => {
                    "skin, diffuse (DST_COLOR, ONE_MINUS_SRC_ALPHA), glossy (ONE, ONE)".into()
                }
                Blend::Paper => "skin, diffuse (DST_COLOR, ONE_MINUS_SRC_ALPHA)".into(),
            })
            .collect();
        scene.push(format!("objects [{}]", objs.join(", ")));
        if samples > 1 {
            scene.push(format!("accumulation ×{samples}"));
        }
        scene.join(" → ")
    }

    /// Replaces the video frame (linear radiance, the camera's size).
    pub fn set_background(&mut self, background: &[[f32; 3]]) -> Result<(), Error> {
        let (w, h) = (self.camera.width, self.camera.height);
        if background.len() != (w * h) as usize {
            return Err(Error::invalid(
                "the render",
                format!("the background has {} pixels, the camera {w}×{h}", background.len()),
            ));
        }
        // Alpha 0: the video is what no object covers.
        upload_alpha(self.gpu, &self.background, background, 0.0);
        self.video = None;
        Ok(())
    }

    /// Draws one frame and reads it back (see [`render_diffuse`]).
    pub fn render(&mut self, objects: &[Object]) -> Result<Vec<[f32; 4]>, Error> {
        let mut enc = self.gpu.device.create_command_encoder(&Default::default());
        let frame = self.prepare(&mut enc, objects)?;
        self.draw(&mut enc, objects, &frame, [0.0; 2]);
        read_back(self.gpu, enc, &self.target)
    }

    /// The paper's accumulation-buffer antialiasing: the mean of `samples`
    /// frames whose geometry is shifted by sub-pixel offsets from the
    /// (2, 3) Halton sequence, centred on the pixel (the video is not
    /// resampled). Alpha becomes the covered fraction. The error against
    /// the area-averaged image falls roughly as 1/N along edges. The sum is
    /// kept on the GPU ([`super::accum`]); one read-back per frame.
    pub fn render_accumulated(&mut self, objects: &[Object], samples: u32) -> Result<Vec<[f32; 4]>, Error> {
        if samples <= 1 {
            return self.render(objects);
        }
        let mut enc = self.gpu.device.create_command_encoder(&Default::default());
        self.encode_frame(&mut enc, objects, samples)?;
        self.accum.as_ref().expect("made by encode_frame").read(self.gpu, enc)
    }

    /// Records a whole frame of `samples` (1: unjittered) into the
    /// accumulation buffer ([`Renderer::frame_buffer`]), submitting `enc` as
    /// it goes.
    pub(crate) fn encode_frame(
        &mut self,
        enc: &mut wgpu::CommandEncoder,
        objects: &[Object],
        samples: u32,
    ) -> Result<(), Error> {
        if self.accum.is_none() {
            self.accum = Some(Accumulator::new(self.gpu, self.camera.width, self.camera.height)?);
        }
        let view = self.target.create_view(&Default::default());
        let frame = self.prepare(enc, objects)?;
        let n = samples.max(1);
        for k in 0..n {
            let j = if n == 1 {
                [0.0; 2]
            } else {
                [halton(k + 1, 2) as f32 - 0.5, halton(k + 1, 3) as f32 - 0.5]
            };
            self.draw(enc, objects, &frame, j);
            let acc = self.accum.as_ref().expect("made above");
            acc.add(self.gpu, enc, &view, 1.0 / n as f32, k == 0);
            // Submit as we go, so a long accumulation does not hold every
            // sample's bind groups at once.
            if k + 1 < n && k % 4 == 3 {
                let done = std::mem::replace(enc, self.gpu.device.create_command_encoder(&Default::default()));
                self.gpu.queue.submit([done.finish()]);
            }
        }
        Ok(())
    }

    /// The accumulation buffer [`Renderer::encode_frame`] fills: RGBA f32,
    /// row-major, the camera's size.
    pub(crate) fn frame_buffer(&self) -> Option<&wgpu::Buffer> {
        self.accum.as_ref().map(|a| a.buffer())
    }

    fn uniforms(&self, o: Option<&Object>) -> wgpu::Buffer {
        let c = &self.camera;
        let mut u: Vec<f32> = Vec::with_capacity(48);
        let (cam, world) = match o {
            Some(o) => (rigid_mat4(&o.cam_from_object), rot_mat4(&o.world_from_object)),
            None => (Mat4::IDENTITY, Mat4::IDENTITY),
        };
        u.extend(cam.to_cols_array());
        u.extend(world.to_cols_array());
        u.extend([c.fx as f32, c.fy as f32, c.cx as f32, c.cy as f32]);
        u.extend([c.width as f32, c.height as f32, NEAR, FAR]);
        let a = o.map_or([1.0; 3], |o| o.albedo);
        u.extend([a[0], a[1], a[2], 1.0]);
        u.extend([self.jitter[0], self.jitter[1], 0.0, 0.0]);
        // world_from_cam = world_from_obj · (cam_from_obj)⁻¹, rotation only.
        let wfc = match o {
            Some(o) => rot_mat4(&(o.world_from_object * o.cam_from_object.rotation.inverse())),
            None => Mat4::IDENTITY,
        };
        u.extend(wfc.to_cols_array());
        let paraboloid = o.is_some_and(|o| self.paraboloid.get(o.probe) == Some(&true));
        u.extend([
            o.map_or(0.0, |o| o.specular),
            if paraboloid { 1.0 } else { 0.0 },
            0.0,
            0.0,
        ]);
        uniform(self.gpu, &u)
    }
}

/// Uploads a map (lat-long, or a paraboloid pair) into `tex`, replacing the texture when the size
/// changes (a new capture may have another resolution).
fn refill(gpu: &Gpu, tex: &mut wgpu::Texture, label: &str, map: &crate::image::Image<[f32; 3]>) -> Result<(), Error> {
    if map.pixels.len() != (map.width * map.height) as usize || map.width == 0 {
        return Err(Error::invalid(
            "the render",
            format!("the {label} map's size and data disagree"),
        ));
    }
    if (tex.width(), tex.height()) != (map.width, map.height) {
        *tex = map_texture(gpu, label, map.width, map.height);
    }
    upload(gpu, tex, &map.pixels);
    Ok(())
}

mod frame;
pub(crate) mod video;
