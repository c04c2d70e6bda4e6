//! `lightprobe render`: a mesh lit by a capture's probe, headless, to PNG,
//! mono or stereo through an HMD profile, with a timing report (frame time,
//! latency, the passes and the probe each frame used).

use std::path::PathBuf;
use std::time::Instant;

use anyhow::{Context, Result};
use clap::Args;
use glam::DVec3;

use lightprobe::render::capture_scene::{CaptureScene, ShadowMode};
use lightprobe::render::colour::ColourTransfer;
use lightprobe::render::gpu::Gpu;
use lightprobe::render::hmd::{Eye, HmdProfile};
use lightprobe::render::mesh::{Image, Mesh};
use lightprobe::render::place::upright;
use lightprobe::render::probes::{Probe, ProbeMode, ProbeSet};
use lightprobe::render::shade::{Blend, Renderer};
use lightprobe::render::warp::Stereo;

/// Arguments of `lightprobe render`.
#[derive(Args)]
pub struct RenderCmd {
    /// A capture folder (with camera.yml: a simulated or calibrated camera).
    #[arg(long)]
    capture: PathBuf,
    /// More probes: capture folders taken at other positions (probe frame).
    #[arg(long = "probe")]
    probes: Vec<PathBuf>,
    /// With several probes: `nearest`, or `blend` the two nearest.
    #[arg(long, default_value = "blend", value_parser = ["nearest", "blend"])]
    probe_mode: String,
    /// Move the object by DX,DY,DZ metres (probe frame) over the frames.
    #[arg(long = "move", value_delimiter = ',', allow_negative_numbers = true)]
    motion: Option<Vec<f64>>,
    /// Stand the object at X,Y,Z metres in the probe frame (the marker's,
    /// when the capture found one: `probe.frame = "marker"`), instead of
    /// beside the ball.
    #[arg(long, value_delimiter = ',', allow_negative_numbers = true)]
    at: Option<Vec<f64>>,
    /// The probe frame's up axis for `--at`: x, y or z (default: z in a
    /// marker's frame — the marker lies flat, z out of it — else y).
    #[arg(long, value_parser = ["x", "y", "z"])]
    up: Option<String>,
    /// Mesh (.obj, .gltf, .glb); default: a sphere.
    #[arg(long)]
    mesh: Option<PathBuf>,
    /// Bounding-box diagonal of the object, metres (default: the ball's).
    #[arg(long)]
    size: Option<f64>,
    /// Diffuse albedo.
    #[arg(long, default_value_t = 0.8)]
    albedo: f32,
    /// Glossy weight k_s: the object also reflects the capture's
    /// `glossy_s<EXP>.exr` by the reflection direction (0: diffuse only).
    #[arg(long, default_value_t = 0.0)]
    specular: f32,
    /// Phong exponent of the glossy map (one the capture wrote: 10 or 100).
    #[arg(long, default_value_t = 100.0)]
    glossy_exponent: f64,
    /// Soft shadows on the ground under the object: `auto` from the
    /// capture's dominant lights (none: no shadows), `on` also from
    /// median-cut lights of env.exr when it has none, `off`.
    #[arg(long, default_value = "auto", value_parser = ["auto", "on", "off"])]
    shadows: String,
    /// How the passes combine: `physical` (one fused pass in f32), or
    /// `paper` (skin, then diffuse blended with DST_COLOR,
    /// ONE_MINUS_SRC_ALPHA, then glossy with ONE, ONE).
    #[arg(long, default_value = "physical", value_parser = ["physical", "paper"])]
    blend: String,
    /// Accumulation antialiasing: jittered samples averaged per frame.
    #[arg(long, default_value_t = 1)]
    samples: u32,
    /// Frames to render (the PNG is the last; times are per frame).
    #[arg(long, default_value_t = 1)]
    frames: u32,
    /// Stereo for a head-mounted display, side by side and pre-distorted
    /// for its lens: an HMD profile (TOML), or `sim` — the built-in lens and
    /// IPD with both eyes the capture camera cropped to 1280×720.
    #[arg(long)]
    hmd: Option<String>,
    /// The probe → HMD camera radiance transfer (`lightprobe colour`):
    /// probe maps and lights are carried into the video's units.
    #[arg(long)]
    colour: Option<PathBuf>,
    /// Output PNG.
    #[arg(long, default_value = "render.png")]
    out: PathBuf,
}

/// Runs `lightprobe render`.
pub fn render(cmd: RenderCmd) -> Result<()> {
    anyhow::ensure!((1..=10_000).contains(&cmd.frames), "--frames must be 1 to 10000");
    anyhow::ensure!((1..=1024).contains(&cmd.samples), "--samples must be 1 to 1024");
    anyhow::ensure!(
        cmd.albedo.is_finite() && (0.0..=1.0).contains(&cmd.albedo),
        "--albedo must be in [0, 1]"
    );
    anyhow::ensure!(
        cmd.specular.is_finite() && (0.0..=1.0).contains(&cmd.specular),
        "--specular must be in [0, 1]"
    );
    let motion = match &cmd.motion {
        Some(v) => {
            anyhow::ensure!(
                v.len() == 3 && v.iter().all(|x| x.is_finite()),
                "--move must be three finite numbers, DX,DY,DZ"
            );
            DVec3::new(v[0], v[1], v[2])
        }
        None => DVec3::ZERO,
    };
    let scene = CaptureScene::load(&cmd.capture)?;
    let glossy_exp = (cmd.specular > 0.0).then_some(cmd.glossy_exponent);
    let mut loaded = vec![Probe::load(&cmd.capture, glossy_exp)?];
    for dir in &cmd.probes {
        loaded.push(Probe::load(dir, glossy_exp).with_context(|| format!("--probe {}", dir.display()))?);
    }
    let mode = if cmd.probe_mode == "nearest" {
        ProbeMode::Nearest
    } else {
        ProbeMode::Blend
    };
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
    let probes = ProbeSet::new(loaded, mode)?;
    let mesh = match &cmd.mesh {
        Some(p) => Mesh::load(p)?,
        None => Mesh::sphere(1.0, 48, 96),
    };
    let size = cmd.size.unwrap_or(2.0 * 3f64.sqrt() * scene.ball_radius_m);
    anyhow::ensure!(size.is_finite() && size > 0.0, "--size must be positive");
    // The material's skin texture, if it names one; a broken or missing one
    // renders untextured, with a warning.
    let texture = mesh.albedo_texture.as_ref().and_then(|p| match Image::load_albedo(p) {
        Ok(t) => Some(t),
        Err(e) => {
            tracing::warn!("rendering without the skin texture: {e}");
            None
        }
    });
    let (mut obj, _) = scene.beside_ball(&mesh, size, [cmd.albedo; 3]);
    let mut up = DVec3::Y;
    if let Some(at) = &cmd.at {
        anyhow::ensure!(at.len() == 3, "--at must be three numbers, X,Y,Z");
        up = match (cmd.up.as_deref(), scene.frame.as_str()) {
            (Some("x"), _) => DVec3::X,
            (Some("z"), _) | (None, "marker") => DVec3::Z,
            _ => DVec3::Y,
        };
        let (cam_from_object, world_from_object) = upright(
            &mesh,
            size,
            &scene.cam_from_world(),
            DVec3::new(at[0], at[1], at[2]),
            up,
        )?;
        obj.cam_from_object = cam_from_object;
        obj.world_from_object = world_from_object;
    }
    obj.specular = cmd.specular;
    obj.texture = texture.as_ref();
    let shadow_mode = match cmd.shadows.as_str() {
        "on" => ShadowMode::On,
        "off" => ShadowMode::Off,
        _ => ShadowMode::Auto,
    };
    let mut lights = scene.shadow_lights(shadow_mode)?;
    if let Some(t) = &transfer {
        lights.iter_mut().for_each(|l| l.irradiance = t.apply(l.irradiance));
    }
    let gpu = Gpu::headless()?;
    let built = Instant::now();
    let mut out = match &cmd.hmd {
        None => Output::Mono(Box::new(Renderer::new(&gpu, &scene.camera, &scene.diffuse)?)),
        Some(spec) => {
            let profile = match spec.as_str() {
                "sim" => sim_profile(&scene),
                path => HmdProfile::load(std::path::Path::new(path))?,
            };
            Output::Stereo(Box::new(Stereo::new(&gpu, &profile, &scene.diffuse)?))
        }
    };
    let blend = if cmd.blend == "paper" {
        Blend::Paper
    } else {
        Blend::Physical
    };
    match &mut out {
        Output::Mono(r) => r.set_blend(blend)?,
        Output::Stereo(s) => {
            for eye in [Eye::Left, Eye::Right] {
                s.eye(eye).set_blend(blend)?;
            }
        }
    }
    let catcher = scene.ground_under(&obj, up);
    match &mut out {
        Output::Mono(r) => r.set_shadows(&lights, scene.world_from_cam, Some(catcher))?,
        Output::Stereo(s) => {
            // The video is the capture's frame centred in each eye's image.
            let (w, h) = (s.profile.eye.width, s.profile.eye.height);
            let mut c = catcher;
            c.mask = c.mask.map(|[x, y, r]| {
                let (dx, dy) = crop_offset(scene.camera.width, scene.camera.height, w, h);
                [x - dx as f64, y - dy as f64, r]
            });
            s.set_shadows(&lights, scene.world_from_cam, Some(c))?;
        }
    }
    let passes = match &out {
        Output::Mono(r) => r.describe_passes(std::slice::from_ref(&obj), cmd.samples),
        Output::Stereo(s) => format!("per eye: {}; lens pre-distortion", s.describe_passes(&obj, cmd.samples)),
    };
    // Each eye's video: the capture's frame centred in the eye's image.
    let video = match &out {
        Output::Mono(_) => scene.background.clone(),
        Output::Stereo(s) => crop_centred(
            &scene.background,
            scene.camera.width,
            scene.camera.height,
            s.profile.eye.width,
            s.profile.eye.height,
        ),
    };
    let setup_ms = built.elapsed().as_secs_f64() * 1e3;
    let (mut times, mut latency) = (Vec::new(), Vec::new());
    let mut chosen: Vec<(u32, String)> = Vec::new();
    let mut last_choice = None;
    let mut img = Vec::new();
    let cam_from_world = scene.world_from_cam.transpose();
    let mid = mesh.corners().iter().sum::<glam::Vec3>().as_dvec3() / 8.0;
    for f in 0..cmd.frames {
        // The video frame's timestamp: when it reaches the renderer.
        let stamp = Instant::now();
        let t = if cmd.frames > 1 {
            f as f64 / (cmd.frames - 1) as f64
        } else {
            0.0
        };
        let mut o = obj.clone();
        o.cam_from_object.translation += cam_from_world * (motion * t);
        let choice = probes.choose(scene.to_probe_frame(o.cam_from_object.apply(mid)));
        if last_choice.as_ref() != Some(&choice) {
            let (d, g) = probes.maps(&choice);
            out.set_probe(&d, g.as_ref())?;
            chosen.push((f, probes.describe(&choice)));
            last_choice = Some(choice);
        }
        // The frame's video arrives (uploaded, as a live frame would be).
        match &mut out {
            Output::Mono(r) => r.set_background(&video)?,
            Output::Stereo(s) => {
                for eye in [Eye::Left, Eye::Right] {
                    s.eye(eye).set_background(&video)?;
                }
            }
        }
        let start = Instant::now();
        img = match &mut out {
            Output::Mono(r) => r.render_accumulated(std::slice::from_ref(&o), cmd.samples)?,
            Output::Stereo(s) => s.render(std::slice::from_ref(&o), cmd.samples)?,
        };
        times.push(start.elapsed().as_secs_f64() * 1e3);
        latency.push(stamp.elapsed().as_secs_f64() * 1e3);
    }
    let (w, h) = match &out {
        Output::Mono(_) => (scene.camera.width, scene.camera.height),
        Output::Stereo(s) => (2 * s.profile.eye.width, s.profile.eye.height),
    };
    let png = lightprobe::io::png::encode_8bit(w, h, 3, &scene.encode(&img))?;
    lightprobe::io::atomic::write_atomic(&cmd.out, &png)?;
    let (median, p95) = stats(&mut times);
    let (lat_median, lat_p95) = stats(&mut latency);
    let probe_report: Vec<String> = chosen.iter().map(|(f, d)| format!("from frame {f}: {d}")).collect();
    println!(
        "{} frames of {w}×{h} ({} samples each) on {}: median {median:.1} ms ({:.1} fps), p95 {p95:.1} ms; \
         latency (frame timestamp → frame read back) median {lat_median:.1} ms, p95 {lat_p95:.1} ms \
         (each frame: {passes}; set-up {setup_ms:.0} ms; the first frame uploads the mesh); \
         {} triangles, {} shadowing lights; probes: {}; wrote {}",
        cmd.frames,
        cmd.samples,
        gpu.name,
        1e3 / median,
        mesh.indices.len() / 3,
        lights.len(),
        probe_report.join("; "),
        cmd.out.display()
    );
    Ok(())
}

/// Mono or stereo output.
enum Output<'g> {
    Mono(Box<Renderer<'g>>),
    Stereo(Box<Stereo<'g>>),
}

impl Output<'_> {
    fn set_probe(
        &mut self,
        d: &lightprobe::envmap::LatLongMap,
        g: Option<&lightprobe::envmap::LatLongMap>,
    ) -> Result<()> {
        match self {
            Output::Mono(r) => r.set_probe(0, d, g)?,
            Output::Stereo(s) => {
                for eye in [Eye::Left, Eye::Right] {
                    s.eye(eye).set_probe(0, d, g)?;
                }
            }
        }
        Ok(())
    }
}

/// Sorts `v` and returns its median and 95th percentile.
fn stats(v: &mut [f64]) -> (f64, f64) {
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
