//! `lightprobe render`: a mesh lit by a capture's probe, headless, to PNG,
//! with a frame-time report.

use std::path::PathBuf;

use anyhow::Result;
use clap::Args;

use lightprobe::render::capture_scene::{CaptureScene, ShadowMode};
use lightprobe::render::gpu::Gpu;
use lightprobe::render::mesh::{Image, Mesh};
use lightprobe::render::shade::Renderer;

/// Arguments of `lightprobe render`.
#[derive(Args)]
pub struct RenderCmd {
    /// A capture folder (with camera.yml: a simulated or calibrated camera).
    #[arg(long)]
    capture: PathBuf,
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
    /// Accumulation antialiasing: jittered samples averaged per frame.
    #[arg(long, default_value_t = 1)]
    samples: u32,
    /// Soft shadows on the ground under the object: `auto` from the
    /// capture's dominant lights (none: no shadows), `on` also from
    /// median-cut lights of env.exr when it has none, `off`.
    #[arg(long, default_value = "auto", value_parser = ["auto", "on", "off"])]
    shadows: String,
    /// Frames to render (the PNG is the last; times are per frame).
    #[arg(long, default_value_t = 1)]
    frames: u32,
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
    let scene = CaptureScene::load(&cmd.capture)?;
    let mesh = match &cmd.mesh {
        Some(p) => Mesh::load(p)?,
        None => Mesh::sphere(1.0, 48, 96),
    };
    let size = cmd.size.unwrap_or(2.0 * 3f64.sqrt() * scene.ball_radius_m);
    anyhow::ensure!(size.is_finite() && size > 0.0, "--size must be positive");
    let gpu = Gpu::headless()?;
    anyhow::ensure!(
        cmd.specular.is_finite() && (0.0..=1.0).contains(&cmd.specular),
        "--specular must be in [0, 1]"
    );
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
    obj.specular = cmd.specular;
    obj.texture = texture.as_ref();
    let built = std::time::Instant::now();
    let mut renderer = Renderer::new(&gpu, &scene.camera, &scene.diffuse)?;
    renderer.set_background(&scene.background)?;
    if cmd.specular > 0.0 {
        let path = cmd.capture.join(format!("glossy_s{}.exr", cmd.glossy_exponent));
        renderer.set_glossy(&lightprobe::io::exr::read_latlong(&path)?)?;
    }
    let mode = match cmd.shadows.as_str() {
        "on" => ShadowMode::On,
        "off" => ShadowMode::Off,
        _ => ShadowMode::Auto,
    };
    let lights = scene.shadow_lights(mode)?;
    renderer.set_shadows(&lights, scene.world_from_cam, Some(scene.ground_under(&obj)))?;
    let passes = renderer.describe_passes(std::slice::from_ref(&obj), cmd.samples);
    let setup_ms = built.elapsed().as_secs_f64() * 1e3;
    let mut times = Vec::with_capacity(cmd.frames as usize);
    let mut img = Vec::new();
    for _ in 0..cmd.frames {
        let t = std::time::Instant::now();
        img = renderer.render_accumulated(std::slice::from_ref(&obj), cmd.samples)?;
        times.push(t.elapsed().as_secs_f64() * 1e3);
    }
    let png = lightprobe::io::png::encode_8bit(scene.camera.width, scene.camera.height, 3, &scene.encode(&img))?;
    lightprobe::io::atomic::write_atomic(&cmd.out, &png)?;
    times.sort_by(f64::total_cmp);
    let median = times[times.len() / 2];
    let p95 = times[((times.len() - 1) as f64 * 0.95) as usize];
    println!(
        "{} frames of {}×{} ({} samples each) on {}: median {median:.1} ms ({:.1} fps), p95 {p95:.1} ms \
         (each frame: {passes}, and the read-back; set-up {setup_ms:.0} ms; the first frame uploads the mesh); \
         {} triangles, {} shadowing lights; wrote {}",
        cmd.frames,
        scene.camera.width,
        scene.camera.height,
        cmd.samples,
        gpu.name,
        1e3 / median,
        mesh.indices.len() / 3,
        lights.len(),
        cmd.out.display()
    );
    Ok(())
}
