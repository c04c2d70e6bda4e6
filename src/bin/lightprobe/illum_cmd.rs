//! `lightprobe unwrap`, `lightprobe prefilter` and `lightprobe lights`.

use std::path::PathBuf;

use anyhow::Result;
use clap::Args;
use clap::ValueEnum;
use lightprobe::illum::budget::{DEFAULT_BUDGET, DEFAULT_BUDGET_WORST};
use lightprobe::illum::formats::CubeMap;
use lightprobe::illum::lights::extract_dominant;
use lightprobe::illum::outputs::{write_illumination, IllumOptions};
use lightprobe::io::atomic::write_atomic;
use lightprobe::io::exr::read_latlong;
use lightprobe::io::exr_map::write_map_exr;

/// Comma-separated Phong exponents; the empty string is none.
/// The environment map's layout for `unwrap --format`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum EnvFormat {
    /// Equirectangular (the canonical form).
    Latlong,
    /// A horizontal cube cross.
    Cube,
    /// Dual paraboloid (front | back).
    Paraboloid,
    /// Angular (light-probe) map.
    Angular,
}

#[derive(Clone, Debug)]
pub struct Exponents(pub Vec<f64>);

fn parse_exponents(s: &str) -> Result<Exponents, String> {
    s.split(',')
        .map(str::trim)
        .filter(|t| !t.is_empty())
        .map(|t| t.parse::<f64>().map_err(|e| format!("{t:?}: {e}")))
        .collect::<Result<Vec<_>, _>>()
        .map(Exponents)
}

/// Arguments of `lightprobe prefilter`.
#[derive(Args)]
pub struct PrefilterCmd {
    /// Lat-long environment map (OpenEXR).
    env: PathBuf,
    /// Output folder: sh.json, lights.json, diffuse*.exr, glossy_s<EXP>*.exr
    /// (lat-long, cube cross, dual paraboloid, sphere map).
    #[arg(long)]
    out: PathBuf,
    /// Target of the RMS irradiance error over the sphere of normals,
    /// relative to the mean irradiance, against brute force (0.01 = 1%).
    #[arg(long, default_value_t = DEFAULT_BUDGET)]
    budget: f64,
    /// Target of the worst direction's irradiance error, relative to its own
    /// irradiance floored at 10% of the mean (0.05 = 5%).
    #[arg(long, default_value_t = DEFAULT_BUDGET_WORST)]
    budget_worst: f64,
    /// Force this SH order instead of choosing by the budget.
    #[arg(long)]
    order: Option<usize>,
    /// At most this many dominant lights (0: none).
    #[arg(long, default_value_t = 4)]
    max_lights: usize,
    /// A light is brighter than this multiple of the map's mean luminance.
    #[arg(long, default_value_t = 50.0)]
    threshold: f64,
    /// Smallest diffuse map width (height is half); the budget may choose
    /// 256, 512 or 1024 where a sun's terminator needs it.
    #[arg(long, default_value_t = 128)]
    size: u32,
    /// Also write the brute-force diffuse map, diffuse_reference.exr (64 × 32).
    #[arg(long)]
    reference: bool,
    /// Phong exponents of the glossy maps (comma-separated; empty for none).
    #[arg(long, default_value = "10,100", value_parser = parse_exponents)]
    glossy: Exponents,
    /// Texels per cube face / paraboloid half for the renderer's maps.
    #[arg(long, default_value_t = 64)]
    face: u32,
}

/// Runs `lightprobe prefilter`.
pub fn prefilter(cmd: PrefilterCmd) -> Result<()> {
    let map = read_latlong(&cmd.env)?;
    let o = IllumOptions {
        budget: cmd.budget,
        budget_worst: cmd.budget_worst,
        order: cmd.order,
        max_lights: cmd.max_lights,
        threshold: cmd.threshold,
        glossy: cmd.glossy.0.clone(),
        face: cmd.face,
        size: cmd.size,
        reference: cmd.reference,
    };
    let r = write_illumination(&cmd.out, &map, &o)?;
    let choice = &r.choice;
    let pct = |x: f64| format!("{:.2}%", x * 100.0);
    let met = o.to_budget().targets.met(&r.written);
    println!(
        "{}: diffuse.exr as written, against brute force: RMS {} of the mean irradiance (target {}), worst direction {} (target {}){}; lowest irradiance {:.4e}{}",
        choice.describe(),
        pct(r.written.rms_over_mean),
        pct(cmd.budget),
        pct(r.written.worst),
        pct(cmd.budget_worst),
        if met { "" } else { ", NOT met: the closest candidate is used" },
        r.min_irradiance,
        if r.clamped > 0 {
            format!(" ({} negative texels clamped)", r.clamped)
        } else {
            String::new()
        }
    );
    for t in &choice.tried {
        println!(
            "  tried: {} ({} values), diffuse {}×{}: RMS {}, worst {}",
            t.what,
            t.values,
            t.size,
            t.size / 2,
            pct(t.figures.rms_over_mean),
            pct(t.figures.worst)
        );
    }
    println!("wrote {}", cmd.out.display());
    Ok(())
}

/// Arguments of `lightprobe lights`.
#[derive(Args)]
pub struct LightsCmd {
    /// Lat-long environment map (OpenEXR).
    env: PathBuf,
    /// Output lights.json.
    #[arg(long)]
    out: PathBuf,
    /// At most this many lights.
    #[arg(long, default_value_t = 4)]
    max_lights: usize,
    /// A light is brighter than this multiple of the map's mean luminance.
    #[arg(long, default_value_t = 50.0)]
    threshold: f64,
}

/// Runs `lightprobe lights`.
pub fn lights(cmd: LightsCmd) -> Result<()> {
    let map = read_latlong(&cmd.env)?;
    let ex = extract_dominant(&map, cmd.max_lights, cmd.threshold);
    write_atomic(
        &cmd.out,
        serde_json::to_string_pretty(&serde_json::json!({ "lights": ex.lights }))?.as_bytes(),
    )?;
    for l in &ex.lights {
        println!(
            "light at {:?}: irradiance {:?}, {:.3e} sr",
            l.direction, l.irradiance, l.solid_angle
        );
    }
    println!("wrote {} light(s) to {}", ex.lights.len(), cmd.out.display());
    Ok(())
}

/// Arguments of `lightprobe unwrap`.
#[derive(Args)]
pub struct UnwrapCmd {
    /// The merged radiance map of the mirror ball (OpenEXR).
    ball: PathBuf,
    /// Output environment map (.exr).
    #[arg(long)]
    out: PathBuf,
    /// Output format.
    #[arg(long, value_enum, default_value_t = EnvFormat::Latlong)]
    format: EnvFormat,
    /// Ball circle in pixels, `CX,CY,R` (default: detected).
    #[arg(long, value_delimiter = ',')]
    circle: Vec<f64>,
    /// Camera model (camera.yml) for the perspective-correct projection
    /// (default: the paper's orthographic assumption).
    #[arg(long)]
    camera: Option<PathBuf>,
    /// Ball reflectance (chrome ≈ 0.65).
    #[arg(long, default_value_t = 0.65)]
    reflectance: f64,
    /// Lat-long width (height is half); cube/paraboloid/angular size is a quarter of it.
    #[arg(long, default_value_t = 512)]
    width: u32,
    /// Measure the reflectance instead: a radiance map (same camera, needs
    /// --camera) of a compact source that the ball also reflects.
    #[arg(long)]
    reflectance_source: Option<PathBuf>,
    /// Angular radius (degrees) of the cap integrated around the source.
    #[arg(long, default_value_t = 8.0)]
    source_cap_deg: f64,
    /// Measure the reflectance from the background around the ball, seen
    /// directly and reflected at the rim (needs --camera and a wide lens).
    #[arg(long)]
    measure_reflectance: bool,
    /// A second view of the ball (radiance EXR, same camera), taken after
    /// walking around it: fills the blind spot and removes the camera.
    #[arg(long)]
    second: Option<PathBuf>,
    /// The second view's turn about the vertical, degrees, counter-clockwise
    /// seen from above (the simulator's rig yaw).
    #[arg(long, default_value_t = 90.0, allow_negative_numbers = true)]
    second_yaw_deg: f64,
    /// Ball circle in the second view, `CX,CY,R` (default: detected).
    #[arg(long, value_delimiter = ',')]
    second_circle: Vec<f64>,
}

/// The `--circle`-style argument, or the detected ball.
fn ball_circle(arg: &[f64], r: &lightprobe::image::RadianceMap) -> Result<lightprobe::geom::Circle> {
    Ok(match arg {
        [] => lightprobe::probe::ball::detect_ball(&r.pixels, r.width, r.height, None)?,
        [cx, cy, radius] => lightprobe::geom::Circle {
            cx: *cx,
            cy: *cy,
            radius: *radius,
            max_deviation: 0.0,
        },
        _ => anyhow::bail!("a circle is CX,CY,R in pixels"),
    })
}

/// Runs `lightprobe unwrap`.
pub fn unwrap(cmd: UnwrapCmd) -> Result<()> {
    use lightprobe::geom::Rigid;
    use lightprobe::illum::formats::{DiscMap, DiscProjection, DualParaboloid};
    use lightprobe::probe::reflectance;
    use lightprobe::probe::unwrap::{unwrap, Projection, UnwrapOptions};
    let r = lightprobe::io::exr::read_radiance_exr(&cmd.ball)?;
    let circle = ball_circle(&cmd.circle, &r)?;
    let projection = match &cmd.camera {
        None => Projection::Orthographic,
        Some(p) => Projection::Perspective {
            camera: read_camera(p)?,
            ball_radius_m: 0.05,
        },
    };
    // The camera frame is the world frame unless a pose is given: x right, y down, z forward.
    let mut opts = UnwrapOptions::new(
        cmd.width,
        projection,
        Rigid::from_rvec_tvec(Default::default(), Default::default()),
    );
    opts.reflectance = [cmd.reflectance; 3];
    if cmd.measure_reflectance || cmd.reflectance_source.is_some() {
        let measured = match &cmd.reflectance_source {
            Some(src) => {
                let Projection::Perspective { camera, .. } = &opts.projection else {
                    anyhow::bail!("--reflectance-source needs --camera (the direct view's solid angles)");
                };
                let direct = lightprobe::io::exr::read_radiance_exr(src)?;
                let at_one = UnwrapOptions {
                    reflectance: [1.0; 3],
                    ..opts.clone()
                };
                let ball = unwrap(&r.pixels, r.width, r.height, &circle, &at_one)?.map;
                reflectance::from_source(&direct.pixels, camera, Some(&direct.flags), &ball, cmd.source_cap_deg)?
            }
            None => reflectance::measure(&r.pixels, r.width, r.height, &circle, &opts.projection, Some(&r.flags))?,
        };
        println!(
            "reflectance {:.4} {:.4} {:.4} (check {:.4} {:.4} {:.4}; {} samples)",
            measured.rho[0],
            measured.rho[1],
            measured.rho[2],
            measured.median[0],
            measured.median[1],
            measured.median[2],
            measured.pairs
        );
        opts.reflectance = measured.rho;
    }
    let mut u = unwrap(&r.pixels, r.width, r.height, &circle, &opts)?;
    if let Some(second) = &cmd.second {
        let r2 = lightprobe::io::exr::read_radiance_exr(second)?;
        let circle2 = ball_circle(&cmd.second_circle, &r2)?;
        // World = the first camera's frame (y down): the second camera is
        // turned about the up axis, −y, by the yaw.
        let turn = glam::DMat3::from_rotation_y(-cmd.second_yaw_deg.to_radians());
        let opts2 = UnwrapOptions {
            world_from_cam: Rigid {
                rotation: turn,
                translation: Default::default(),
            },
            ..opts.clone()
        };
        let u2 = unwrap(&r2.pixels, r2.width, r2.height, &circle2, &opts2)?;
        u = lightprobe::probe::views::merge_views(&[&u, &u2])?;
    }
    let size = cmd.width / 4;
    let img = match cmd.format {
        EnvFormat::Latlong => u.map.0.clone(),
        EnvFormat::Cube => CubeMap::from_latlong(&u.map, size)?.cross(),
        EnvFormat::Paraboloid => DualParaboloid::from_latlong(&u.map, size)?.to_image(),
        EnvFormat::Angular => DiscMap::from_latlong(&u.map, DiscProjection::Angular, size)?.to_image(),
    };
    write_map_exr(
        &cmd.out,
        &img,
        &format!(
            "environment radiance unwrapped from {}, {}",
            cmd.ball.display(),
            cmd.format
                .to_possible_value()
                .map_or_else(String::new, |v| v.get_name().to_string())
        ),
    )?;
    let masked = u.masked.iter().filter(|m| **m).count();
    println!(
        "ball at ({:.2}, {:.2}) r {:.2} px; {masked} of {} texels masked and filled; wrote {}",
        circle.cx,
        circle.cy,
        circle.radius,
        u.masked.len(),
        cmd.out.display()
    );
    Ok(())
}

fn read_camera(p: &std::path::Path) -> Result<lightprobe::geom::CameraModel> {
    Ok(lightprobe::calib::output::read_camera_yml(p)?)
}
