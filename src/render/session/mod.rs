//! A render session: a capture loaded as a scene, the object posed in it,
//! the probes, the mono or stereo renderer, and one frame at a time (probe
//! choice, live captures swapped in, video upload, render). `lightprobe
//! render` reads its frames back to PNG, `lightprobe view` presents them in
//! a window: the same session.
//!
//! In: [`SessionOptions`] (plain values; [`options`] holds them and their
//! enums), a [`Gpu`], the [`Model`] to draw. Out: [`Session`], whose
//! [`Session::frame`] gives each frame as linear RGBA radiance, with what
//! the timing report names (the passes, the probe chosen from each frame
//! on, the frames where a live capture arrived). Errors are typed; a bad
//! option value is [`Error::Invalid`] naming its flag.

pub mod options;
mod output;

use std::path::Path;
use std::time::Instant;

use glam::DVec3;

pub use options::{GlossyFormat, HmdChoice, LiveFeed, SessionOptions, UpAxis};

use crate::envmap::LatLongMap;
use crate::error::Error;
use crate::render::capture_scene::CaptureScene;
use crate::render::colour::ColourTransfer;
use crate::render::gpu::Gpu;
use crate::render::hmd::Eye;
use crate::render::live::{newest, subscribe, watch, Illumination};
use crate::render::mesh::{load_albedo, Mesh, Texture};
use crate::render::place::upright;
use crate::render::probes::{Choice, Probe, ProbeSet};
use crate::render::shade::Object;
use output::{crop_centred, crop_offset, Output};

/// The object to draw: its mesh and its skin texture, if it has one.
pub struct Model {
    /// The mesh.
    pub mesh: Mesh,
    /// Its skin texture (none: untextured).
    pub texture: Option<Texture>,
}

impl Model {
    /// The mesh at `path` (default: a sphere) and the skin texture it names;
    /// a broken or missing texture renders untextured, with a warning.
    pub fn load(path: Option<&Path>) -> Result<Model, Error> {
        let mesh = match path {
            Some(p) => Mesh::load(p)?,
            None => Mesh::sphere(1.0, 48, 96),
        };
        let texture = mesh.albedo_texture.as_ref().and_then(|p| match load_albedo(p) {
            Ok(t) => Some(t),
            Err(e) => {
                tracing::warn!("rendering without the skin texture: {e}");
                None
            }
        });
        Ok(Model { mesh, texture })
    }

    /// Triangles in the mesh.
    pub fn triangles(&self) -> usize {
        self.mesh.indices.len() / 3
    }
}

/// Frames rendered one after another ([`Session::run`]).
pub struct Run {
    /// The last frame, linear RGBA radiance, [`Session::size`].
    pub image: Vec<[f32; 4]>,
    /// Each frame's time, ms: from the start of its video upload to its
    /// read-back. (A still frame has no capture time, so no latency: the
    /// live loop, `render::seethrough`, measures capture to present.)
    pub times_ms: Vec<f64>,
}

/// A scene ready to render frame after frame.
pub struct Session<'a> {
    /// The capture.
    pub scene: CaptureScene,
    obj: Object<'a>,
    out: Output<'a>,
    probes: ProbeSet,
    video: Vec<[f32; 3]>,
    motion: DVec3,
    mid: DVec3,
    samples: u32,
    last: Option<Choice>,
    /// (first frame, probe) each time the choice changed.
    pub chosen: Vec<(u32, String)>,
    /// The passes, as the report names them.
    pub passes: String,
    /// Lights that cast shadows.
    pub lights: usize,
    /// Set-up time, ms.
    pub setup_ms: f64,
    /// New captures from the live feed.
    feed: Option<crossbeam_channel::Receiver<Illumination>>,
    transfer: Option<ColourTransfer>,
    /// Frames at which a new capture was swapped in.
    pub swaps: Vec<u32>,
}

impl<'a> Session<'a> {
    /// Loads the scene `opts` describes on `gpu`, drawing `model`.
    pub fn new(opts: &SessionOptions, gpu: &'a Gpu, model: &'a Model) -> Result<Session<'a>, Error> {
        opts.validate()?;
        let mesh = &model.mesh;
        let motion = opts.motion()?;
        let scene = CaptureScene::load(&opts.capture)?;
        let glossy_exp = opts.glossy_exponent();
        let para = opts.glossy_format == GlossyFormat::Paraboloid;
        if para && opts.feed.is_some() {
            return Err(Error::invalid(
                "--glossy-format",
                "--watch and --subscribe take the lat-long glossy maps: leave out --glossy-format paraboloid",
            ));
        }
        let mut loaded = vec![Probe::load(&opts.capture, glossy_exp, para)?];
        for dir in &opts.probes {
            loaded.push(
                Probe::load(dir, glossy_exp, para)
                    .map_err(|e| Error::invalid(format!("--probe {}", dir.display()), e.to_string()))?,
            );
        }
        let transfer = match &opts.colour {
            Some(p) => Some(ColourTransfer::read(p)?),
            None => None,
        };
        if let Some(t) = &transfer {
            for p in &mut loaded {
                p.diffuse = t.apply_map(&p.diffuse);
                p.glossy = p.glossy.as_ref().map(|g| t.apply_map(g));
            }
        }
        let probes = ProbeSet::new(loaded, opts.probe_mode)?;
        let size = opts.size.unwrap_or(2.0 * 3f64.sqrt() * scene.ball_radius_m);
        if !(size.is_finite() && size > 0.0) {
            return Err(Error::invalid("--size", "must be positive"));
        }
        let (mut obj, _) = scene.beside_ball(mesh, size, [opts.albedo; 3]);
        let mut up = DVec3::Y;
        if let Some(at) = options::triple(opts.at.as_deref(), "--at")? {
            up = UpAxis::or_default_for(opts.up, scene.frame);
            let (cam_from_object, world_from_object) = upright(mesh, size, &scene.cam_from_world(), at, up)?;
            obj.cam_from_object = cam_from_object;
            obj.world_from_object = world_from_object;
        }
        obj.specular = opts.specular;
        obj.texture = model.texture.as_ref();
        let mut lights = scene.shadow_lights(opts.shadows)?;
        if let Some(t) = &transfer {
            lights.iter_mut().for_each(|l| l.irradiance = t.apply(l.irradiance));
        }
        let built = Instant::now();
        let mut out = Output::new(gpu, &scene, opts.hmd.as_ref())?;
        let catcher = scene.ground_under(&obj, up);
        let (w, h) = (scene.camera.width, scene.camera.height);
        let video = match &mut out {
            Output::Mono(r) => {
                r.set_blend(opts.blend)?;
                r.set_shadows(&lights, scene.world_from_cam, Some(catcher))?;
                scene.background.clone()
            }
            Output::Stereo(s) => {
                // Each eye's video: the capture's frame centred in its image.
                let (ew, eh) = (s.profile.eye.width, s.profile.eye.height);
                let (dx, dy) = crop_offset(w, h, ew, eh);
                let mut c = catcher;
                c.mask = c.mask.map(|[x, y, r]| [x - dx as f64, y - dy as f64, r]);
                s.set_shadows(&lights, scene.world_from_cam, Some(c))?;
                for eye in [Eye::Left, Eye::Right] {
                    s.eye(eye).set_blend(opts.blend)?;
                }
                crop_centred(&scene.background, w, h, ew, eh)
            }
        };
        let passes = match &out {
            Output::Mono(r) => r.describe_passes(std::slice::from_ref(&obj), opts.samples),
            Output::Stereo(s) => format!(
                "per eye: {}; lens pre-distortion",
                s.describe_passes(&obj, opts.samples)
            ),
        };
        let mid = mesh.corners().iter().sum::<glam::Vec3>().as_dvec3() / 8.0;
        Ok(Session {
            setup_ms: built.elapsed().as_secs_f64() * 1e3,
            lights: lights.len(),
            scene,
            obj,
            out,
            probes,
            video,
            motion,
            mid,
            samples: opts.samples,
            last: None,
            chosen: Vec::new(),
            passes,
            feed: match &opts.feed {
                Some(LiveFeed::Watch(d)) => Some(watch(
                    d.clone(),
                    glossy_exp,
                    std::time::Duration::from_millis(200),
                    false,
                )),
                Some(LiveFeed::Subscribe(socket)) => Some(subscribe(socket.clone(), glossy_exp)?),
                None => None,
            },
            transfer,
            swaps: Vec::new(),
        })
    }

    /// The output size: the camera's, or both eyes side by side.
    pub fn size(&self) -> (u32, u32) {
        match &self.out {
            Output::Mono(_) => (self.scene.camera.width, self.scene.camera.height),
            Output::Stereo(s) => (2 * s.profile.eye.width, s.profile.eye.height),
        }
    }

    /// Whether new captures arrive while it runs (a live feed).
    pub fn is_live(&self) -> bool {
        self.feed.is_some()
    }

    /// Renders frame `f`, the object moved by `t` ∈ [0, 1] of the motion:
    /// a new capture from the feed first (it joins the probes, its lights
    /// cast the shadows), the probe choice, the video upload (as a live
    /// frame's), the passes. Linear RGBA radiance, [`Session::size`].
    pub fn frame(&mut self, f: u32, t: f64) -> Result<Vec<[f32; 4]>, Error> {
        if let Some(ill) = self.feed.as_ref().map(newest).transpose()?.flatten() {
            let map = |m: &LatLongMap| self.transfer.as_ref().map_or_else(|| m.clone(), |t| t.apply_map(m));
            let mut lights = ill.lights.clone();
            if let Some(t) = &self.transfer {
                lights.iter_mut().for_each(|l| l.irradiance = t.apply(l.irradiance));
            }
            self.probes.add(Probe {
                diffuse: map(&ill.diffuse),
                glossy: ill.glossy.as_ref().map(map),
                glossy_paraboloid: false,
                name: ill.name,
                position: ill.position,
            })?;
            for r in self.out.renderers() {
                r.set_lights(&lights)?;
            }
            // Choose again, now with the new probe.
            self.last = None;
            self.swaps.push(f);
        }
        let mut o = self.obj.clone();
        let cam_from_world = self.scene.world_from_cam.transpose();
        o.cam_from_object.translation += cam_from_world * (self.motion * t);
        let choice = self
            .probes
            .choose(self.scene.to_probe_frame(o.cam_from_object.apply(self.mid)));
        if self.last.as_ref() != Some(&choice) {
            let (d, g): (LatLongMap, Option<LatLongMap>) = self.probes.maps(&choice);
            let para = self.probes.probes[0].glossy_paraboloid;
            for r in self.out.renderers() {
                match &g {
                    Some(g) if para => {
                        r.set_probe(0, &d, None)?;
                        r.set_glossy_paraboloid(0, g)?;
                    }
                    _ => r.set_probe(0, &d, g.as_ref())?,
                }
            }
            self.chosen.push((f, self.probes.describe(&choice)));
            self.last = Some(choice);
        }
        for r in self.out.renderers() {
            r.set_background(&self.video)?;
        }
        Ok(match &mut self.out {
            Output::Mono(r) => r.render_accumulated(std::slice::from_ref(&o), self.samples)?,
            Output::Stereo(s) => s.render(std::slice::from_ref(&o), self.samples)?,
        })
    }

    /// Renders `frames` frames (at least 1), the object moved evenly from
    /// the start to the end of the motion over them, timing each.
    pub fn run(&mut self, frames: u32) -> Result<Run, Error> {
        if frames == 0 {
            return Err(Error::invalid("--frames", "must be at least 1"));
        }
        let mut times_ms = Vec::new();
        let mut image = Vec::new();
        for f in 0..frames {
            // The video frame's timestamp: when it reaches the renderer.
            let stamp = Instant::now();
            let t = if frames > 1 {
                f as f64 / (frames - 1) as f64
            } else {
                0.0
            };
            image = self.frame(f, t)?;
            times_ms.push(stamp.elapsed().as_secs_f64() * 1e3);
        }
        Ok(Run { image, times_ms })
    }

    /// `img` (a frame the session rendered) through the camera's response as an
    /// 8-bit RGB PNG, written atomically to `path`.
    pub fn write_png(&self, img: &[[f32; 4]], path: &Path) -> Result<(), Error> {
        let (w, h) = self.size();
        let png = crate::io::png::encode_8bit(w, h, 3, &self.scene.encode(img))?;
        crate::io::atomic::write_atomic(path, &png)
    }
}
