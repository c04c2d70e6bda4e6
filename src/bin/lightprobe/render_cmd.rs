//! `lightprobe render`: a mesh lit by a capture's probe, headless, to PNG,
//! mono or stereo through an HMD profile, with a timing report (frame time,
//! latency, the passes and the probe each frame used).

use std::path::PathBuf;
use std::time::Instant;

use anyhow::Result;
use clap::Args;

use lightprobe::render::gpu::Gpu;

use crate::render_session::{load_mesh, stats, Session};

/// Arguments of `lightprobe render`.
#[derive(Args)]
pub struct RenderCmd {
    /// A capture folder (with camera.yml: a simulated or calibrated camera).
    #[arg(long)]
    pub capture: PathBuf,
    /// More probes: capture folders taken at other positions (probe frame).
    #[arg(long = "probe")]
    pub probes: Vec<PathBuf>,
    /// With several probes: `nearest`, or `blend` the two nearest.
    #[arg(long, default_value = "blend", value_parser = ["nearest", "blend"])]
    pub probe_mode: String,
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
    #[arg(long, value_parser = ["x", "y", "z"])]
    pub up: Option<String>,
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
    #[arg(long, default_value = "latlong", value_parser = ["latlong", "paraboloid"])]
    pub glossy_format: String,
    /// Soft shadows on the ground under the object: `auto` from the
    /// capture's dominant lights (none: no shadows), `on` also from
    /// median-cut lights of env.exr when it has none, `off`.
    #[arg(long, default_value = "auto", value_parser = ["auto", "on", "off"])]
    pub shadows: String,
    /// How the passes combine: `physical` (one fused pass in f32), or
    /// `paper` (skin, then diffuse blended with DST_COLOR,
    /// ONE_MINUS_SRC_ALPHA, then glossy with ONE, ONE).
    #[arg(long, default_value = "physical", value_parser = ["physical", "paper"])]
    pub blend: String,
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
    #[arg(long)]
    pub hmd: Option<String>,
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
}

/// Runs `lightprobe render`.
pub fn render(cmd: RenderCmd) -> Result<()> {
    let frames = cmd.frames.unwrap_or(1);
    anyhow::ensure!((1..=10_000).contains(&frames), "--frames must be 1 to 10000");
    let (mesh, texture) = load_mesh(&cmd)?;
    let gpu = Gpu::headless()?;
    let mut s = Session::new(&cmd, &gpu, &mesh, texture.as_ref())?;
    let (mut times, mut latency) = (Vec::new(), Vec::new());
    let mut img = Vec::new();
    for f in 0..frames {
        // The video frame's timestamp: when it reaches the renderer.
        let stamp = Instant::now();
        let t = if frames > 1 {
            f as f64 / (frames - 1) as f64
        } else {
            0.0
        };
        img = s.frame(f, t)?;
        times.push(stamp.elapsed().as_secs_f64() * 1e3);
        latency.push(stamp.elapsed().as_secs_f64() * 1e3);
    }
    let (w, h) = s.size();
    let png = lightprobe::io::png::encode_8bit(w, h, 3, &s.scene.encode(&img))?;
    lightprobe::io::atomic::write_atomic(&cmd.out, &png)?;
    let swaps = s.swap_report(&times);
    let (median, p95) = stats(&mut times);
    let (lat_median, lat_p95) = stats(&mut latency);
    println!(
        "{frames} frames of {w}×{h} ({} samples each) on {}: median {median:.1} ms ({:.1} fps), p95 {p95:.1} ms; \
         latency (frame timestamp → frame read back) median {lat_median:.1} ms, p95 {lat_p95:.1} ms \
         (each frame: the video upload, {}; set-up {:.0} ms; the first frame uploads the mesh); \
         {} triangles, {} shadowing lights; probes: {}{}; wrote {}",
        cmd.samples,
        gpu.name,
        1e3 / median,
        s.passes,
        s.setup_ms,
        mesh.indices.len() / 3,
        s.lights,
        s.probe_report(),
        swaps,
        cmd.out.display()
    );
    Ok(())
}
