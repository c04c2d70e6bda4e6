//! `lightprobe render`: a mesh lit by a capture's probe, headless, to PNG,
//! mono or stereo through an HMD profile, with a timing report (frame time,
//! latency, the passes and the probe each frame used).

use std::path::PathBuf;
use std::str::FromStr;

use anyhow::Result;
use clap::{Args, ValueEnum};

use lightprobe::render::capture_scene::ShadowMode;
use lightprobe::render::gpu::Gpu;
use lightprobe::render::probes::ProbeMode;
use lightprobe::render::session::{GlossyFormat, HmdChoice, LiveFeed, Model, Session, SessionOptions, UpAxis};
use lightprobe::render::shade::Blend;

use crate::render_session::{probe_report, stats, swap_report};

// The choices' values. Plain comments, not doc comments: clap would list
// doc comments in `--help` (the flags' own help describes the values).

/// `--probe-mode`.
#[derive(Clone, Copy, ValueEnum)]
pub enum ProbeModeArg {
    // The nearest probe.
    Nearest,
    // The two nearest, weighted by distance.
    Blend,
}

impl From<ProbeModeArg> for ProbeMode {
    fn from(a: ProbeModeArg) -> ProbeMode {
        match a {
            ProbeModeArg::Nearest => ProbeMode::Nearest,
            ProbeModeArg::Blend => ProbeMode::Blend,
        }
    }
}

/// `--up`.
#[derive(Clone, Copy, ValueEnum)]
pub enum UpArg {
    X,
    Y,
    Z,
}

impl From<UpArg> for UpAxis {
    fn from(a: UpArg) -> UpAxis {
        match a {
            UpArg::X => UpAxis::X,
            UpArg::Y => UpAxis::Y,
            UpArg::Z => UpAxis::Z,
        }
    }
}

/// `--glossy-format`.
#[derive(Clone, Copy, ValueEnum)]
pub enum GlossyFormatArg {
    // glossy_s<EXP>.exr
    #[value(name = "latlong")]
    LatLong,
    // glossy_s<EXP>_paraboloid.exr
    Paraboloid,
}

impl From<GlossyFormatArg> for GlossyFormat {
    fn from(a: GlossyFormatArg) -> GlossyFormat {
        match a {
            GlossyFormatArg::LatLong => GlossyFormat::LatLong,
            GlossyFormatArg::Paraboloid => GlossyFormat::Paraboloid,
        }
    }
}

/// `--shadows`.
#[derive(Clone, Copy, ValueEnum)]
pub enum ShadowsArg {
    Auto,
    On,
    Off,
}

impl From<ShadowsArg> for ShadowMode {
    fn from(a: ShadowsArg) -> ShadowMode {
        match a {
            ShadowsArg::Auto => ShadowMode::Auto,
            ShadowsArg::On => ShadowMode::On,
            ShadowsArg::Off => ShadowMode::Off,
        }
    }
}

/// `--blend`.
#[derive(Clone, Copy, ValueEnum)]
pub enum BlendArg {
    Physical,
    Paper,
}

impl From<BlendArg> for Blend {
    fn from(a: BlendArg) -> Blend {
        match a {
            BlendArg::Physical => Blend::Physical,
            BlendArg::Paper => Blend::Paper,
        }
    }
}

/// Arguments of `lightprobe render`.
#[derive(Args)]
pub struct RenderCmd {
    /// A capture folder (with camera.yml: a simulated or calibrated camera).
    /// With --live: the probe to start with (default: the newest complete
    /// capture in --watch, or in `captures`).
    #[arg(long, required_unless_present = "live")]
    pub capture: Option<PathBuf>,
    /// More probes: capture folders taken at other positions (probe frame).
    #[arg(long = "probe")]
    pub probes: Vec<PathBuf>,
    /// With several probes: `nearest`, or `blend` the two nearest.
    #[arg(long, value_enum, default_value = "blend")]
    pub probe_mode: ProbeModeArg,
    /// Move the object by DX,DY,DZ metres (probe frame) over the frames.
    #[arg(long = "move", value_delimiter = ',', allow_negative_numbers = true)]
    pub motion: Option<Vec<f64>>,
    /// Stand the object at X,Y,Z metres in the probe frame (the marker's,
    /// when the capture found one: `probe.frame = "marker"`), instead of
    /// beside the ball.
    #[arg(long, value_delimiter = ',', allow_negative_numbers = true)]
    pub at: Option<Vec<f64>>,
    /// The probe frame's up axis for `--at`: x, y or z (default: z in a
    /// marker's frame — the marker lies flat, z out of it — else y).
    #[arg(long, value_enum)]
    pub up: Option<UpArg>,
    /// Mesh (.obj, .gltf, .glb); default: a sphere.
    #[arg(long)]
    pub mesh: Option<PathBuf>,
    /// Bounding-box diagonal of the object, metres (default: the ball's).
    #[arg(long)]
    pub size: Option<f64>,
    /// Diffuse albedo.
    #[arg(long, default_value_t = 0.8)]
    pub albedo: f32,
    /// Glossy weight k_s: the object also reflects the capture's
    /// `glossy_s<EXP>.exr` by the reflection direction (0: diffuse only).
    #[arg(long, default_value_t = 0.0)]
    pub specular: f32,
    /// Phong exponent of the glossy map (one the capture wrote: 10 or 100).
    #[arg(long, default_value_t = 100.0)]
    pub glossy_exponent: f64,
    /// The glossy map's layout: `latlong` (`glossy_s<EXP>.exr`) or
    /// `paraboloid` (the dual paraboloid, `glossy_s<EXP>_paraboloid.exr`).
    #[arg(long, value_enum, default_value = "latlong")]
    pub glossy_format: GlossyFormatArg,
    /// Soft shadows on the ground under the object: `auto` from the
    /// capture's dominant lights (none: no shadows), `on` also from
    /// median-cut lights of env.exr when it has none, `off`.
    #[arg(long, value_enum, default_value = "auto")]
    pub shadows: ShadowsArg,
    /// How the passes combine: `physical` (one fused pass in f32), or
    /// `paper` (skin, then diffuse blended with DST_COLOR,
    /// ONE_MINUS_SRC_ALPHA, then glossy with ONE, ONE).
    #[arg(long, value_enum, default_value = "physical")]
    pub blend: BlendArg,
    /// Accumulation antialiasing: jittered samples averaged per frame.
    #[arg(long, default_value_t = 1)]
    pub samples: u32,
    /// Frames to render (the PNG is the last; times are per frame).
    /// Default 1; `view`: until the window closes.
    #[arg(long)]
    pub frames: Option<u32>,
    /// Stereo for a head-mounted display, side by side and pre-distorted
    /// for its lens: an HMD profile (TOML), or `sim` — the built-in lens and
    /// IPD with both eyes the capture camera cropped to 1280×720.
    #[arg(long, value_parser = HmdChoice::from_str)]
    pub hmd: Option<HmdChoice>,
    /// The probe → HMD camera radiance transfer (`lightprobe colour`):
    /// probe maps and lights are carried into the video's units.
    #[arg(long)]
    pub colour: Option<PathBuf>,
    /// Watch a captures folder: each capture that completes there joins
    /// the probes (replacing one at the same spot) and its lights cast the
    /// shadows, swapped in between frames.
    #[arg(long, conflicts_with = "subscribe")]
    pub watch: Option<PathBuf>,
    /// The same, fed by a running daemon: subscribe to its socket and take
    /// each capture its `illumination` events announce.
    #[arg(long)]
    pub subscribe: Option<PathBuf>,
    /// Output PNG.
    #[arg(long, default_value = "render.png")]
    pub out: PathBuf,
    #[command(flatten)]
    pub live: crate::live_cmd::LiveArgs,
}

impl RenderCmd {
    /// The session these arguments describe (the library checks the values).
    pub fn options(&self) -> SessionOptions {
        SessionOptions {
            capture: self.capture.clone().unwrap_or_default(),
            probes: self.probes.clone(),
            probe_mode: self.probe_mode.into(),
            motion: self.motion.clone(),
            at: self.at.clone(),
            up: self.up.map(Into::into),
            mesh: self.mesh.clone(),
            size: self.size,
            albedo: self.albedo,
            specular: self.specular,
            glossy_exponent: self.glossy_exponent,
            glossy_format: self.glossy_format.into(),
            shadows: self.shadows.into(),
            blend: self.blend.into(),
            samples: self.samples,
            hmd: self.hmd.clone(),
            colour: self.colour.clone(),
            feed: match (&self.watch, &self.subscribe) {
                (Some(d), _) => Some(LiveFeed::Watch(d.clone())),
                (None, Some(socket)) => Some(LiveFeed::Subscribe(socket.clone())),
                (None, None) => None,
            },
        }
    }
}

/// Runs `lightprobe render`.
pub fn render(cmd: RenderCmd) -> Result<()> {
    if cmd.live.live {
        return crate::live_cmd::render_live(&cmd.live, &cmd);
    }
    let frames = cmd.frames.unwrap_or(1);
    anyhow::ensure!((1..=10_000).contains(&frames), "--frames must be 1 to 10000");
    let opts = cmd.options();
    let model = Model::load(opts.mesh.as_deref())?;
    let gpu = Gpu::headless()?;
    let mut s = Session::new(&opts, &gpu, &model)?;
    let run = s.run(frames)?;
    s.write_png(&run.image, &cmd.out)?;
    let (w, h) = s.size();
    let mut times = run.times_ms;
    let swaps = swap_report(&s, &times);
    let (median, p95) = stats(&mut times);
    println!(
        "{frames} frames of {w}×{h} ({} samples each) on {}: median {median:.1} ms ({:.1} fps), p95 {p95:.1} ms \
         (a still frame, re-uploaded each frame, so no capture-to-present latency: `render --live` measures it; \
         each frame: the video upload, {}; set-up {:.0} ms; the first frame uploads the mesh); \
         {} triangles, {} shadowing lights; probes: {}{}; wrote {}",
        cmd.samples,
        gpu.name,
        1e3 / median,
        s.passes,
        s.setup_ms,
        model.triangles(),
        s.lights,
        probe_report(&s),
        swaps,
        cmd.out.display()
    );
    Ok(())
}
