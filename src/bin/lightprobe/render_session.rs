//! What `render` and `view` share: a capture loaded as a scene, the object
//! posed in it, the probes, the mono or stereo renderer, and one frame at a
//! time (probe choice, video upload, render). `render` reads frames back
//! to PNG, `view` presents them in a window: the same code.

use std::time::Instant;

use anyhow::{Context, Result};
use glam::DVec3;

use lightprobe::envmap::LatLongMap;
use lightprobe::render::capture_scene::{CaptureScene, ShadowMode};
use lightprobe::render::colour::ColourTransfer;
use lightprobe::render::gpu::Gpu;
use lightprobe::render::hmd::{Eye, HmdProfile};
use lightprobe::render::live::{newest, subscribe, watch, Illumination};
use lightprobe::render::mesh::{Image, Mesh};
use lightprobe::render::place::upright;
use lightprobe::render::probes::{Choice, Probe, ProbeMode, ProbeSet};
use lightprobe::render::shade::{Blend, Object, Renderer};
use lightprobe::render::warp::Stereo;

use crate::render_cmd::RenderCmd;

/// Mono or stereo output.
enum Output<'g> {
    Mono(Box<Renderer<'g>>),
    Stereo(Box<Stereo<'g>>),
}

impl<'g> Output<'g> {
    fn renderers(&mut self) -> Vec<&mut Renderer<'g>> {
        match self {
            Output::Mono(r) => vec![&mut **r],
            Output::Stereo(s) => {
                let s = &mut **s;
                let (l, r) = s.eyes();
                vec![l, r]
            }
        }
    }
}

/// The mesh, and its skin texture if it names one (a broken or missing one
/// renders untextured, with a warning).
pub fn load_mesh(cmd: &RenderCmd) -> Result<(Mesh, Option<Image>)> {
    let mesh = match &cmd.mesh {
        Some(p) => Mesh::load(p)?,
        None => Mesh::sphere(1.0, 48, 96),
    };
    let texture = mesh.albedo_texture.as_ref().and_then(|p| match Image::load_albedo(p) {
        Ok(t) => Some(t),
        Err(e) => {
            tracing::warn!("rendering without the skin texture: {e}");
            None
        }
    });
    Ok((mesh, texture))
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
    /// New captures from `--watch`.
    feed: Option<crossbeam_channel::Receiver<Illumination>>,
    transfer: Option<ColourTransfer>,
    /// Frames at which a new capture was swapped in.
    pub swaps: Vec<u32>,
}

fn triple(v: &Option<Vec<f64>>, flag: &str) -> Result<Option<DVec3>> {
    match v {
        Some(v) => {
            anyhow::ensure!(
                v.len() == 3 && v.iter().all(|x| x.is_finite()),
                "{flag} must be three finite numbers, X,Y,Z"
            );
            Ok(Some(DVec3::new(v[0], v[1], v[2])))
        }
        None => Ok(None),
    }
}

impl<'a> Session<'a> {
    /// Loads the scene `cmd` describes on `gpu`.
    pub fn new(cmd: &RenderCmd, gpu: &'a Gpu, mesh: &'a Mesh, texture: Option<&'a Image>) -> Result<Session<'a>> {
        anyhow::ensure!((1..=1024).contains(&cmd.samples), "--samples must be 1 to 1024");
        anyhow::ensure!(
            cmd.albedo.is_finite() && (0.0..=1.0).contains(&cmd.albedo),
            "--albedo must be in [0, 1]"
        );
        anyhow::ensure!(
            cmd.specular.is_finite() && (0.0..=1.0).contains(&cmd.specular),
            "--specular must be in [0, 1]"
        );
        let motion = triple(&cmd.motion, "--move")?.unwrap_or(DVec3::ZERO);
        let scene = CaptureScene::load(&cmd.capture)?;
        let glossy_exp = (cmd.specular > 0.0).then_some(cmd.glossy_exponent);
        let para = cmd.glossy_format == "paraboloid";
        anyhow::ensure!(
            !(para && (cmd.watch.is_some() || cmd.subscribe.is_some())),
            "--watch and --subscribe take the lat-long glossy maps: leave out --glossy-format paraboloid"
        );
        let mut loaded = vec![Probe::load(&cmd.capture, glossy_exp, para)?];
        for dir in &cmd.probes {
            loaded.push(Probe::load(dir, glossy_exp, para).with_context(|| format!("--probe {}", dir.display()))?);
        }
        let transfer = match &cmd.colour {
            Some(p) => Some(ColourTransfer::read(p)?),
            None => None,
        };
        if let Some(t) = &transfer {
            for p in &mut loaded {
                p.diffuse = t.apply_map(&p.diffuse);
                p.glossy = p.glossy.as_ref().map(|g| t.apply_map(g));
            }
        }
        let mode = if cmd.probe_mode == "nearest" {
            ProbeMode::Nearest
        } else {
            ProbeMode::Blend
        };
        let probes = ProbeSet::new(loaded, mode)?;
        let size = cmd.size.unwrap_or(2.0 * 3f64.sqrt() * scene.ball_radius_m);
        anyhow::ensure!(size.is_finite() && size > 0.0, "--size must be positive");
        let (mut obj, _) = scene.beside_ball(mesh, size, [cmd.albedo; 3]);
        let mut up = DVec3::Y;
        if let Some(at) = triple(&cmd.at, "--at")? {
            up = match (cmd.up.as_deref(), scene.frame.as_str()) {
                (Some("x"), _) => DVec3::X,
                (Some("z"), _) | (None, "marker") => DVec3::Z,
                _ => DVec3::Y,
            };
            let (cam_from_object, world_from_object) = upright(mesh, size, &scene.cam_from_world(), at, up)?;
            obj.cam_from_object = cam_from_object;
            obj.world_from_object = world_from_object;
        }
        obj.specular = cmd.specular;
        obj.texture = texture;
        let shadow_mode = match cmd.shadows.as_str() {
            "on" => ShadowMode::On,
            "off" => ShadowMode::Off,
            _ => ShadowMode::Auto,
        };
        let mut lights = scene.shadow_lights(shadow_mode)?;
        if let Some(t) = &transfer {
            lights.iter_mut().for_each(|l| l.irradiance = t.apply(l.irradiance));
        }
        let built = Instant::now();
        let mut out = match &cmd.hmd {
            None => Output::Mono(Box::new(Renderer::new(gpu, &scene.camera, &scene.diffuse)?)),
            Some(spec) => {
                let profile = match spec.as_str() {
                    "sim" => sim_profile(&scene),
                    path => HmdProfile::load(std::path::Path::new(path))?,
                };
                Output::Stereo(Box::new(Stereo::new(gpu, &profile, &scene.diffuse)?))
            }
        };
        let blend = if cmd.blend == "paper" {
            Blend::Paper
        } else {
            Blend::Physical
        };
        let catcher = scene.ground_under(&obj, up);
        let (w, h) = (scene.camera.width, scene.camera.height);
        let video = match &mut out {
            Output::Mono(r) => {
                r.set_blend(blend)?;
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
                    s.eye(eye).set_blend(blend)?;
                }
                crop_centred(&scene.background, w, h, ew, eh)
            }
        };
        let passes = match &out {
            Output::Mono(r) => r.describe_passes(std::slice::from_ref(&obj), cmd.samples),
            Output::Stereo(s) => format!("per eye: {}; lens pre-distortion", s.describe_passes(&obj, cmd.samples)),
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
            samples: cmd.samples,
            last: None,
            chosen: Vec::new(),
            passes,
            feed: match (&cmd.watch, &cmd.subscribe) {
                (Some(d), _) => Some(watch(
                    d.clone(),
                    glossy_exp,
                    std::time::Duration::from_millis(200),
                    false,
                )),
                (None, Some(socket)) => Some(subscribe(socket.clone(), glossy_exp)?),
                (None, None) => None,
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

    /// Renders frame `f`, the object moved by `t` ∈ [0, 1] of `--move`: the
    /// probe choice, the video upload (as a live frame's), the passes.
    pub fn frame(&mut self, f: u32, t: f64) -> Result<Vec<[f32; 4]>> {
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

    /// "; new captures swapped in at frames [12, 40] (those frames 31.0,
    /// 29.5 ms)", or nothing; `times` are the frames' times in order.
    pub fn swap_report(&self, times: &[f64]) -> String {
        if self.feed.is_none() {
            return String::new();
        }
        let at: Vec<String> = self
            .swaps
            .iter()
            .filter_map(|&f| times.get(f as usize).map(|t| format!("{t:.1}")))
            .collect();
        format!(
            "; new captures swapped in at frames {:?} (those frames {} ms)",
            self.swaps,
            at.join(", ")
        )
    }

    /// "from frame 0: A; from frame 5: B".
    pub fn probe_report(&self) -> String {
        let v: Vec<String> = self
            .chosen
            .iter()
            .map(|(f, d)| format!("from frame {f}: {d}"))
            .collect();
        v.join("; ")
    }
}

/// Sorts `v` and returns its median and 95th percentile.
pub fn stats(v: &mut [f64]) -> (f64, f64) {
    v.sort_by(f64::total_cmp);
    (v[v.len() / 2], v[((v.len() - 1) as f64 * 0.95) as usize])
}

/// The built-in HMD's lens and IPD, both eyes the capture camera's
/// intrinsics cropped to the profile's eye size.
fn sim_profile(scene: &CaptureScene) -> HmdProfile {
    let mut p = HmdProfile::builtin();
    let c = &scene.camera;
    let (dx, dy) = crop_offset(c.width, c.height, p.eye.width, p.eye.height);
    for i in [&mut p.left, &mut p.right] {
        i.fx = c.fx;
        i.fy = c.fy;
        i.cx = c.cx - dx as f64;
        i.cy = c.cy - dy as f64;
    }
    p.name = format!("{} with the capture camera's eyes", p.name);
    p
}

/// Where a w×h window centred on an sw×sh image starts (negative: padded).
fn crop_offset(sw: u32, sh: u32, w: u32, h: u32) -> (i64, i64) {
    ((sw as i64 - w as i64) / 2, (sh as i64 - h as i64) / 2)
}

/// The w×h window centred on `src` (black where it runs off).
fn crop_centred(src: &[[f32; 3]], sw: u32, sh: u32, w: u32, h: u32) -> Vec<[f32; 3]> {
    let (dx, dy) = crop_offset(sw, sh, w, h);
    (0..h as i64)
        .flat_map(|y| (0..w as i64).map(move |x| (x + dx, y + dy)))
        .map(|(x, y)| {
            if x >= 0 && y >= 0 && x < sw as i64 && y < sh as i64 {
                src[(y * sw as i64 + x) as usize]
            } else {
                [0.0; 3]
            }
        })
        .collect()
}
