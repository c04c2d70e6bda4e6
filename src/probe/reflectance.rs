//! Measuring the ball's reflectance from what the camera sees both directly
//! and in the ball. Two ways:
//!
//! 1. [`from_source`]: a compact bright source (a lamp, the sun through
//!    ND) photographed directly and in the ball. Its power is conserved by
//!    the mirror up to ρ, so ρ = ∫_cap L_ball dω / ∫_cap L_direct dω, the
//!    ball's side integrated over the unwrapped map (ρ = 1) and the direct
//!    side over the camera's pixels (dω from the camera model), each over a
//!    cap around its peak with the surrounding level (the median of the
//!    annulus out to 1.5 caps) subtracted. This is the robust one.
//! 2. [`measure`]: from one image, pairing background pixels with the ball
//!    rim pixels that reflect the same directions (below).
//!
//! A mirror ball reflects, near its rim, the directions just past it: the
//! background around the ball, which the camera also sees directly. For a
//! background pixel q looking along d (camera frame), the ball pixel p(d)
//! that reflects d (the unwrap's inverse mapping, [`super::mapper`]) sees
//! ρ·L(d), and q sees L(d); so ρ = L_ball(p(d)) / L_direct(q) for every pair,
//! per channel. The estimate is the ratio of sums over the pairs,
//! Σ L_ball / Σ L_direct, dominated by the brightest sources in the overlap
//! (a lamp or window seen both ways, as an operator would arrange), with the
//! median of per-pair ratios reported as a check on it.
//!
//! Assumptions (stated in the README): the environment is distant compared
//! with the camera–ball distance (a source at distance s is seen from the
//! ball and the camera along directions that differ by up to D/s radians),
//! and the reflectance does not change between normal and grazing
//! incidence — pairs are found at the rim, where a metal's Fresnel
//! reflectance starts to rise, so the rim band used is limited to
//! normalised radius ≤ [`MAX_RIM`] (incidence ≤ 78°).

use std::f64::consts::{PI, TAU};

use glam::{DVec2, DVec3};

use super::mapper::Mapper;
use super::unwrap::Projection;
use crate::envmap::{latlong_uv_to_dir, texel_center_uv, LatLongMap};
use crate::error::Error;
use crate::geom::CameraModel;
use crate::geom::Circle;

/// Ball pixels beyond this fraction of the radius are not paired.
pub const MAX_RIM: f64 = 0.98;
/// Background pixels closer to the ball than this factor of its radius are
/// not paired (they mix ball and background, and are blurred by the lens).
const MIN_GAP: f64 = 1.06;

/// The measured reflectance.
#[derive(Clone, Debug, PartialEq)]
pub struct Reflectance {
    /// The estimate per channel.
    pub rho: [f64; 3],
    /// A second estimate as a check: the median of per-pair ratios
    /// ([`measure`]), or the ratio over caps of 0.7× the size
    /// ([`from_source`]). Far from `rho` means the assumptions fail.
    pub median: [f64; 3],
    /// Pixel pairs ([`measure`]) or direct pixels in the cap ([`from_source`]).
    pub pairs: usize,
}

/// Reflectance from one source seen directly and in the ball: `direct`
/// (`camera`'s full frame, linear RGB, merge `flags` optional) and
/// `ball_env`, the ball unwrapped with reflectance 1 (lat-long, any frame).
/// `cap_deg` is the cap's angular radius around each peak; it must hold
/// the source and its blur (a few degrees for a lamp).
pub fn from_source(
    direct: &[[f32; 3]],
    camera: &CameraModel,
    flags: Option<&[u8]>,
    ball_env: &LatLongMap,
    cap_deg: f64,
) -> Result<Reflectance, Error> {
    let (w, h) = (camera.width as usize, camera.height as usize);
    super::ball::check_image(direct, camera.width, camera.height)?;
    if !(cap_deg > 0.0 && cap_deg < 45.0) {
        return Err(Error::invalid(
            "the reflectance measurement",
            format!("cap {cap_deg}° must be in (0, 45)"),
        ));
    }
    if flags.is_some_and(|f| f.iter().any(|v| *v != 0)) {
        // A clipped source has only a lower bound: its power is unknown.
        let n = flags.map_or(0, |f| f.iter().filter(|v| **v != 0).count());
        return Err(Error::invalid(
            "the reflectance measurement",
            format!("{n} pixels of the direct view are clipped or dark in every frame: add a shorter stop or ND"),
        ));
    }
    // The direct side: rays and solid angles of the pixels.
    let ray = |x: f64, y: f64| camera.unproject(DVec2::new(x, y));
    let samples: Vec<(DVec3, f64, [f32; 3])> = (0..w * h)
        .map(|i| {
            let (x, y) = ((i % w) as f64, (i / w) as f64);
            let dx = ray(x + 0.5, y) - ray(x - 0.5, y);
            let dy = ray(x, y + 0.5) - ray(x, y - 0.5);
            (ray(x, y), dx.cross(dy).length(), direct[i])
        })
        .collect();
    let env: Vec<(DVec3, f64, [f32; 3])> = (0..ball_env.pixels.len())
        .map(|k| {
            let (i, j) = (
                (k % ball_env.width as usize) as u32,
                (k / ball_env.width as usize) as u32,
            );
            let (u, v) = texel_center_uv(i, j, ball_env.width, ball_env.height);
            let dw = (TAU / ball_env.width as f64) * (PI / ball_env.height as f64) * (v * PI).sin();
            (latlong_uv_to_dir(u, v), dw, ball_env.pixels[k])
        })
        .collect();
    let cap = cap_deg.to_radians();
    let (d_full, n_direct) = cap_power(&samples, cap)?;
    let (b_full, _) = cap_power(&env, cap)?;
    let (d_small, _) = cap_power(&samples, 0.7 * cap)?;
    let (b_small, _) = cap_power(&env, 0.7 * cap)?;
    Ok(Reflectance {
        rho: std::array::from_fn(|c| b_full[c] / d_full[c]),
        median: std::array::from_fn(|c| b_small[c] / d_small[c]),
        pairs: n_direct,
    })
}

/// ∫ (L − L_around) dω over the cap of angular radius `cap` around the
/// brightest sample, L_around the median over the annulus out to 1.5 caps;
/// and the number of samples in the cap.
fn cap_power(s: &[(DVec3, f64, [f32; 3])], cap: f64) -> Result<([f64; 3], usize), Error> {
    let lum = |v: &[f32; 3]| crate::envmap::luminance(*v);
    let peak = s
        .iter()
        .filter(|p| p.2.iter().all(|v| v.is_finite()))
        .max_by(|a, b| lum(&a.2).total_cmp(&lum(&b.2)))
        .ok_or_else(|| Error::invalid("the reflectance measurement", "no finite pixel"))?
        .0;
    let (c_in, c_out) = (cap.cos(), (1.5 * cap).cos());
    let mut ring: [Vec<f32>; 3] = Default::default();
    for p in s.iter().filter(|p| {
        let c = p.0.dot(peak);
        c < c_in && c >= c_out
    }) {
        (0..3).for_each(|c| ring[c].push(p.2[c]));
    }
    if ring[0].len() < 8 {
        return Err(Error::invalid(
            "the reflectance measurement",
            "the source is too close to the edge of the view: there is no surround to measure",
        ));
    }
    let around: [f64; 3] = std::array::from_fn(|c| {
        ring[c].sort_by(f32::total_cmp);
        ring[c][ring[c].len() / 2] as f64
    });
    let inside: Vec<&(DVec3, f64, [f32; 3])> = s.iter().filter(|p| p.0.dot(peak) >= c_in).collect();
    let power = std::array::from_fn(|c| inside.iter().map(|p| (p.2[c] as f64 - around[c]) * p.1).sum::<f64>());
    Ok((power, inside.len()))
}

/// Measures the reflectance in the radiance image `img` (`width × height`,
/// linear RGB, full frame) of the ball `circle`, seen through the
/// perspective `projection` (the orthographic model has no direct view to
/// pair with). Pixels with a non-positive or non-finite value, or a nonzero
/// merge flag in `flags` (clipped or dark in every frame), are skipped.
pub fn measure(
    img: &[[f32; 3]],
    width: u32,
    height: u32,
    circle: &Circle,
    projection: &Projection,
    flags: Option<&[u8]>,
) -> Result<Reflectance, Error> {
    super::ball::check_image(img, width, height)?;
    let Projection::Perspective { camera, .. } = projection else {
        return Err(Error::invalid(
            "the reflectance measurement",
            "measuring the reflectance needs the perspective projection (a calibrated camera): \
             the orthographic model has no direct view of what the ball reflects",
        ));
    };
    let mapper = Mapper::new(width, height, circle, projection)?;
    let centre = DVec2::new(circle.cx, circle.cy);
    let (w, h) = (width as usize, height as usize);
    let flagged = |i: usize| flags.is_some_and(|f| f.get(i).is_some_and(|v| *v != 0));
    let usable = |i: usize| !flagged(i) && img[i].iter().all(|x| x.is_finite() && *x > 0.0);
    let mut pairs: Vec<([f64; 3], [f64; 3])> = Vec::new();
    // Background pixels, those reflected inside the rim band, and those
    // whose ball pixel is usable: reported when too few pairs remain.
    let (mut seen, mut reflected, mut clean) = (0usize, 0usize, 0usize);
    for y in 0..h {
        for x in 0..w {
            let q = DVec2::new(x as f64, y as f64);
            if (q - centre).length() < MIN_GAP * circle.radius || !usable(y * w + x) {
                continue;
            }
            seen += 1;
            let Some(p) = mapper.image_pos(camera.unproject(q)) else {
                continue;
            };
            if (p - centre).length() > MAX_RIM * circle.radius {
                continue;
            }
            reflected += 1;
            let i = nearest(w, h, p);
            if !usable(i) {
                continue;
            }
            clean += 1;
            let ball = img[i];
            let direct = img[y * w + x];
            pairs.push((ball.map(|v| v as f64), std::array::from_fn(|c| direct[c] as f64)));
        }
    }
    if pairs.len() < 16 {
        return Err(Error::invalid(
            "the reflectance measurement",
            format!(
                "only {} background pixels are both seen directly and reflected near the ball's rim \
                 ({seen} usable background pixels, {reflected} reflected within {MAX_RIM} of the radius, \
                 {clean} of those on usable ball pixels): frame the ball with background around it \
                 (at least a ball radius on some side)",
                pairs.len()
            ),
        ));
    }
    let rho = std::array::from_fn(|c| {
        let (b, d) = pairs.iter().fold((0.0, 0.0), |a, p| (a.0 + p.0[c], a.1 + p.1[c]));
        b / d
    });
    let median = std::array::from_fn(|c| {
        let mut r: Vec<f64> = pairs.iter().map(|p| p.0[c] / p.1[c]).collect();
        r.sort_by(f64::total_cmp);
        r[r.len() / 2]
    });
    Ok(Reflectance {
        rho,
        median,
        pairs: pairs.len(),
    })
}

/// The pixel nearest `p` (pairs are dense: no interpolation needed, and
/// nearest keeps ball pixels from mixing with the background at the rim).
fn nearest(w: usize, h: usize, p: DVec2) -> usize {
    let x = (p.x.round().max(0.0) as usize).min(w - 1);
    let y = (p.y.round().max(0.0) as usize).min(h - 1);
    y * w + x
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::camera::sim::scene::{rig_pose, BallParams, Scene};
    use crate::envmap::{Environment, ProceduralSky};
    use crate::geom::CameraModel;

    fn shot(env: &Environment, rho: [f64; 3]) -> (Vec<[f32; 3]>, Circle, Projection) {
        // A 100 px ball in a 512 px frame: background on every side.
        let cam = CameraModel::ideal(512, 512, 500.0);
        let ball = BallParams {
            reflectance: rho,
            camera_body_radius_m: 0.0,
            ..BallParams::default()
        };
        let scene = Scene {
            camera: &cam,
            world_from_cam: rig_pose(0.0, 0.4, 0.1),
            ball: &ball,
            env,
            flat: None,
            cards: &[],
        };
        let projection = Projection::Perspective {
            camera: cam.clone(),
            ball_radius_m: ball.radius_m,
        };
        (scene.render(2).pixels, scene.ball_circle(), projection)
    }

    #[test]
    fn recovers_the_simulators_reflectance_per_channel() {
        let env = Environment::Procedural(ProceduralSky::default());
        let truth = [0.6, 0.65, 0.72];
        let (img, circle, projection) = shot(&env, truth);
        let r = measure(&img, 512, 512, &circle, &projection, None).unwrap();
        assert!(r.pairs > 1000, "{r:?}");
        for c in 0..3 {
            let (e, m) = (r.rho[c] / truth[c] - 1.0, r.median[c] / truth[c] - 1.0);
            assert!(e.abs() < 0.02 && m.abs() < 0.02, "channel {c}: {r:?}");
        }
    }

    #[test]
    fn a_source_seen_directly_and_in_the_ball_gives_the_reflectance() {
        use crate::geom::Rigid;
        use crate::probe::unwrap::{unwrap, UnwrapOptions};
        let sun = glam::DVec3::new(0.3, 0.5, 0.8).normalize();
        let env = Environment::Procedural(ProceduralSky {
            sun_direction: sun.to_array(),
            ..ProceduralSky::default()
        });
        let truth = [0.6, 0.65, 0.72];
        // The ball, from the world +z side looking at -z: the sun is
        // reflected well inside the ball.
        let cam = CameraModel::ideal(600, 600, 1254.0);
        let ball = BallParams {
            reflectance: truth,
            camera_body_radius_m: 0.0,
            ..BallParams::default()
        };
        let pose = rig_pose(0.0, 0.0, 0.0);
        let scene = Scene {
            camera: &cam,
            world_from_cam: pose,
            ball: &ball,
            env: &env,
            flat: None,
            cards: &[],
        };
        let projection = Projection::Perspective {
            camera: cam.clone(),
            ball_radius_m: ball.radius_m,
        };
        let opts = UnwrapOptions {
            reflectance: [1.0; 3],
            ..UnwrapOptions::new(512, projection, pose)
        };
        let env_map = unwrap(&scene.render(3).pixels, 600, 600, &scene.ball_circle(), &opts)
            .unwrap()
            .map;
        // The same sun photographed directly: the camera looks at it (its +z
        // along the sun), and the ball is moved out of view.
        let direct_cam = CameraModel::ideal(320, 240, 300.0);
        let look = Rigid::looking_along(sun);
        let away = BallParams {
            offset_m: [10.0, 0.0],
            ..ball.clone()
        };
        let direct = Scene {
            camera: &direct_cam,
            world_from_cam: look,
            ball: &away,
            env: &env,
            flat: None,
            cards: &[],
        }
        .render(3)
        .pixels;
        let r = from_source(&direct, &direct_cam, None, &env_map, 8.0).unwrap();
        for c in 0..3 {
            let (e, m) = (r.rho[c] / truth[c] - 1.0, r.median[c] / truth[c] - 1.0);
            assert!(e.abs() < 0.015 && m.abs() < 0.015, "channel {c}: {r:?}");
        }
    }

    #[test]
    fn needs_background_and_a_perspective_model() {
        let env = Environment::Procedural(ProceduralSky::default());
        let (img, circle, projection) = shot(&env, [0.65; 3]);
        let e = measure(&img, 512, 512, &circle, &Projection::Orthographic, None).unwrap_err();
        assert!(e.to_string().contains("perspective"), "{e}");
        // Everything flagged: no pairs, and the error says what to do.
        let flags = vec![1u8; img.len()];
        let e = measure(&img, 512, 512, &circle, &projection, Some(&flags)).unwrap_err();
        assert!(e.to_string().contains("background"), "{e}");
    }
}
