//! Unwrapping a mirror-ball image into a world-frame lat-long environment map.
//!
//! **Frames.** The camera follows OpenCV (x right, y down, z forward), so it
//! looks along +z and the direction *towards* the camera, seen from the ball,
//! is −z. Reflected directions are rotated into the world by
//! `world_from_cam`'s rotation; the output is the DESIGN.md lat-long map
//! (u = atan2(x, −z)/(2π) + 0.5, v = acos(y)/π, texel centres at
//! ((i + 0.5)/W, (j + 0.5)/H)).
//!
//! **Inverse mapping.** Every output texel's direction r (camera frame) is
//! mapped to the ball-image position that reflects it:
//! - *Orthographic* (Agusanto et al. 2003 §3, after Debevec 1998, and
//!   Miller & Hoffman 1984): every viewing ray is parallel to +z, so the
//!   normal is the half-vector n = normalize(r + c), c = −z, and the image
//!   position is centre + radius·(n_x, n_y) (camera x right ↦ image x, y down
//!   ↦ image y).
//! - *Perspective*: the camera sits at a finite distance D from the ball
//!   centre. The silhouette is a cone of half-angle α about the axis a through
//!   the ball centre, sin α = R/D; a and α come from the circle's rim points
//!   unprojected through the camera model (the axis is the normal of the plane
//!   best fitting the unit rim rays, cos α their mean projection on it), and
//!   the ball centre is C = D·a. In the plane of a and r, with e₁ = −a (towards
//!   the camera), r at angle β from e₁ and the normal at angle θ, the point
//!   p = C + R n sees the camera along the angle
//!   ω(θ) = atan2(−k sin θ, 1 − k cos θ), k = R/D, and the law of reflection
//!   (r = v − 2(v·n)n, angle in = angle out) reads f(θ) = 2θ − ω(θ) − β = 0.
//!   f′ = 2 − ω′ > 2 on the visible cap θ ∈ [0, acos k], so f has one root,
//!   found by safeguarded Newton. Directions with β > acos k + π/2 = π − α
//!   are not visible at all (the blind cone behind the ball has half-angle α).
//!   p is projected through the camera model, distortion included. Only k
//!   matters: the geometry scales with D, so `ball_radius_m` sets units only.
//!
//! **Filtering.** Near the rim the mapping compresses a wide swath of
//! directions into a pixel; near the centre one texel can span several
//! pixels. Each texel's image footprint is the parallelogram of the inverse
//! mapping's Jacobian J = ∂q/∂(u, v) times the texel size (1/W, 1/H)
//! (central differences over half a texel); the texel is an area-weighted
//! box over that footprint, sampled by k_u × k_v sub-texel directions each
//! mapped exactly and read bilinearly (k = ⌈footprint edge / 0.75 px⌉,
//! 1..=12). Heckbert, "Fundamentals of Texture Mapping and Image Warping"
//! (1989), §3–4, for footprint-sized filtering.
//!
//! **Reliability** is the angular sampling rate in the texel's worst
//! direction relative to that at the ball's centre: the smaller singular
//! value of ∂q/∂ω (pixels per radian, from J and |∂ω/∂u| = 2π sin θ,
//! |∂ω/∂v| = π) over its value for the direction reflected straight back to
//! the camera, clamped to [0, 1] and times the fraction of the texel's
//! sub-samples that landed on usable ball pixels. For the orthographic ball
//! it equals cos(β/2): radially the image compresses as cos(β/2), while
//! tangentially the rate stays R/2 — the ball samples solid angle uniformly
//! (R²/4 px per sr) but ever more anisotropically towards the rim.
//!
//! **Mask.** Texels within `blind_spot_deg` of straight behind the ball,
//! texels within `camera_mask_deg` of straight back towards the camera (the
//! camera and photographer reflected), and
//! texels whose footprint lies wholly on unusable pixels (invisible
//! directions, or within 1.5 px of the rim, where pixels mix ball and
//! background), are masked, given reliability 0, and filled by push–pull
//! (Gortler et al., "The Lumigraph", SIGGRAPH 1996, §3.3: average the known
//! texels down a pyramid, then interpolate back up into the holes) followed
//! by a Laplace smoothing of the filled texels. The fill estimates the
//! background, so it takes nothing from lights: known texels brighter than
//! [`FILL_LIGHT_FACTOR`] × the known texels' median luminance are left out
//! of the pyramid and, where they border a hole, the smoothing reads the
//! pyramid's value there instead of theirs. (A sun beside the blind spot
//! would otherwise bleed 10⁴× the sky into it; the lights are extracted from
//! the map as they are.)

use std::f64::consts::{PI, TAU};

use glam::DVec2;
use rayon::prelude::*;

use super::ball::check_image;
pub use super::mapper::RIM_MARGIN_PX;
use super::mapper::{min_singular, Mapper};
use crate::envmap::{latlong_uv_to_dir, luminance, texel_center_uv, LatLongMap};
use crate::error::Error;
use crate::geom::{CameraModel, Circle, Rigid};

const WHAT: &str = "the unwrap";
/// Target spacing of a texel's sub-samples in the image (pixels).
const SPACING_PX: f64 = 0.75;
/// Most sub-samples per texel axis.
const MAX_SUB: usize = 12;

/// How viewing rays reach the ball.
#[derive(Clone, Debug, PartialEq)]
pub enum Projection {
    /// The paper's assumption: parallel viewing rays along the camera's +z.
    /// Uses the image circle only.
    Orthographic,
    /// Perspective-correct: rays from the camera centre through each pixel,
    /// through this camera model (the image's own, full-frame).
    Perspective {
        /// The camera's intrinsics and distortion.
        camera: CameraModel,
        /// The ball's physical radius (metres). Only R/D enters the geometry,
        /// and D is derived from R and the apparent size, so this sets units.
        ball_radius_m: f64,
    },
}

/// Settings of [`unwrap`].
#[derive(Clone, Debug, PartialEq)]
pub struct UnwrapOptions {
    /// Lat-long width; the height is width/2 (width must be even).
    pub width: u32,
    /// Orthographic or perspective-correct mapping.
    pub projection: Projection,
    /// Camera pose; its rotation turns reflected directions into the world.
    pub world_from_cam: Rigid,
    /// Mirror reflectance per channel; the map is divided by it (chrome ≈ 0.65).
    pub reflectance: [f64; 3],
    /// Directions within this angle (degrees) of straight behind the ball, as
    /// seen from the camera, are masked.
    pub blind_spot_deg: f64,
    /// Directions within this angle (degrees) of straight back towards the
    /// camera see the camera and the photographer reflected in the ball; they
    /// are masked and filled like the blind spot (0 = keep them).
    pub camera_mask_deg: f64,
}

impl UnwrapOptions {
    /// Options with chrome's reflectance (0.65) and a 10° blind spot.
    pub fn new(width: u32, projection: Projection, world_from_cam: Rigid) -> Self {
        UnwrapOptions {
            width,
            projection,
            world_from_cam,
            reflectance: [0.65; 3],
            blind_spot_deg: 10.0,
            camera_mask_deg: 0.0,
        }
    }
}

/// An unwrapped probe.
#[derive(Clone, Debug)]
pub struct Unwrapped {
    /// World-frame radiance, masked texels filled.
    pub map: LatLongMap,
    /// Per texel in [0, 1]: sampling rate relative to the ball's centre; 0 where masked.
    pub reliability: Vec<f32>,
    /// Texels with no usable ball pixel (filled by interpolation).
    pub masked: Vec<bool>,
}

fn bilinear(img: &[[f32; 3]], w: usize, h: usize, q: DVec2) -> [f64; 3] {
    let x = q.x.clamp(0.0, (w - 1) as f64);
    let y = q.y.clamp(0.0, (h - 1) as f64);
    let (x0, y0) = (x.floor() as usize, y.floor() as usize);
    let (x1, y1) = ((x0 + 1).min(w - 1), (y0 + 1).min(h - 1));
    let (fx, fy) = (x - x0 as f64, y - y0 as f64);
    std::array::from_fn(|c| {
        let at = |xx: usize, yy: usize| img[yy * w + xx][c] as f64;
        (at(x0, y0) * (1.0 - fx) + at(x1, y0) * fx) * (1.0 - fy) + (at(x0, y1) * (1.0 - fx) + at(x1, y1) * fx) * fy
    })
}

fn check_options(opts: &UnwrapOptions, circle: &Circle) -> Result<(), Error> {
    let bad = |d: String| Err(Error::invalid(WHAT, d));
    if opts.width < 4 || !opts.width.is_multiple_of(2) || opts.width > 32768 {
        return bad(format!("lat-long width {} must be even and in 4..=32768", opts.width));
    }
    if opts.reflectance.iter().any(|r| !(r.is_finite() && *r > 0.0)) {
        return bad(format!("reflectance {:?} must be positive", opts.reflectance));
    }
    if !(opts.camera_mask_deg >= 0.0 && opts.camera_mask_deg < 90.0) {
        return bad(format!("camera_mask_deg {} must be in [0, 90)", opts.camera_mask_deg));
    }
    if !(opts.blind_spot_deg >= 0.0 && opts.blind_spot_deg < 180.0) {
        return bad(format!("blind_spot_deg {} must be in [0, 180)", opts.blind_spot_deg));
    }
    let r = opts.world_from_cam.rotation;
    let err = (r.transpose() * r - glam::DMat3::IDENTITY)
        .to_cols_array()
        .iter()
        .fold(0.0f64, |a, v| a.max(v.abs()));
    if !(err < 1e-6 && r.determinant() > 0.0) {
        return bad("world_from_cam's rotation is not a rotation matrix".into());
    }
    if !(circle.cx.is_finite() && circle.cy.is_finite() && circle.radius > 2.0 * RIM_MARGIN_PX + 1.0) {
        return bad(format!(
            "ball circle {circle:?} is unusable (radius must exceed {} px)",
            2.0 * RIM_MARGIN_PX + 1.0
        ));
    }
    Ok(())
}

/// Unwraps the mirror ball in `img` (`width × height`, linear RGB, the full
/// frame in camera pixel coordinates), whose outline is `circle`, into a
/// world-frame lat-long map (see the module docs for the maths).
///
/// Errors ([`Error::Invalid`]) on a malformed image or options, a
/// perspective camera model of another size than the image, or a circle
/// that does not make a ball.
pub fn unwrap(
    img: &[[f32; 3]],
    width: u32,
    height: u32,
    circle: &Circle,
    opts: &UnwrapOptions,
) -> Result<Unwrapped, Error> {
    check_image(img, width, height)?;
    check_options(opts, circle)?;
    let geom = Mapper::new(width, height, circle, &opts.projection)?;
    let (mw, mh) = (opts.width as usize, opts.width as usize / 2);
    let cam_from_world = opts.world_from_cam.rotation.transpose();
    let back = geom.back();
    let cos_blind = opts.blind_spot_deg.to_radians().cos();
    let cos_camera = if opts.camera_mask_deg > 0.0 {
        opts.camera_mask_deg.to_radians().cos()
    } else {
        f64::INFINITY
    };
    let s_ref = geom.rate(-back).filter(|s| *s > 0.0).ok_or_else(|| {
        Error::invalid(
            WHAT,
            "the ball's centre pixel is unusable (is the circle inside the image?)",
        )
    })?;
    let (iw, ih) = (width as usize, height as usize);
    let pos = |u: f64, v: f64| geom.image_pos(cam_from_world * latlong_uv_to_dir(u, v.clamp(0.0, 1.0)));
    let rho = opts.reflectance;

    let texels: Vec<([f32; 3], f32, bool)> = (0..mw * mh)
        .into_par_iter()
        .map(|t| {
            let (i, j) = ((t % mw) as u32, (t / mw) as u32);
            let (u, v) = texel_center_uv(i, j, mw as u32, mh as u32);
            let dir = cam_from_world * latlong_uv_to_dir(u, v);
            if dir.dot(back) >= cos_blind || -dir.dot(back) >= cos_camera {
                return ([0.0; 3], 0.0, true);
            }
            // Jacobian ∂q/∂(u, v) by central (or one-sided) differences.
            let q0 = pos(u, v);
            let (hu, hv) = (0.25 / mw as f64, 0.25 / mh as f64);
            let diff = |a: Option<DVec2>, b: Option<DVec2>, h: f64| match (a, b, q0) {
                (Some(a), Some(b), _) => Some((a - b) / (2.0 * h)),
                (Some(a), None, Some(q)) => Some((a - q) / h),
                (None, Some(b), Some(q)) => Some((q - b) / h),
                _ => None,
            };
            let ju = diff(pos(u + hu, v), pos(u - hu, v), hu);
            let jv = diff(pos(u, v + hv), pos(u, v - hv), hv);
            let sub = |jac: Option<DVec2>, n: usize| {
                jac.map_or(4, |jd| {
                    ((jd.length() / n as f64 / SPACING_PX).ceil() as usize).clamp(1, MAX_SUB)
                })
            };
            let (ku, kv) = (sub(ju, mw), sub(jv, mh));
            let (mut acc, mut hits) = ([0.0f64; 3], 0usize);
            for b in 0..kv {
                for a in 0..ku {
                    let us = u + ((a as f64 + 0.5) / ku as f64 - 0.5) / mw as f64;
                    let vs = v + ((b as f64 + 0.5) / kv as f64 - 0.5) / mh as f64;
                    if let Some(q) = pos(us, vs) {
                        let l = bilinear(img, iw, ih, q);
                        for c in 0..3 {
                            acc[c] += l[c];
                        }
                        hits += 1;
                    }
                }
            }
            if hits == 0 {
                return ([0.0; 3], 0.0, true);
            }
            let colour = std::array::from_fn(|c| (acc[c] / hits as f64 / rho[c]) as f32);
            let theta = v * PI;
            let rel = match (ju, jv) {
                (Some(ju), Some(jv)) => {
                    let s = min_singular(ju / (TAU * theta.sin()), jv / PI);
                    (s / s_ref).min(1.0) * hits as f64 / (ku * kv) as f64
                }
                _ => 0.0,
            };
            (colour, rel as f32, false)
        })
        .collect();

    let mut data: Vec<[f32; 3]> = texels.iter().map(|t| t.0).collect();
    let reliability: Vec<f32> = texels.iter().map(|t| t.1).collect();
    let masked: Vec<bool> = texels.iter().map(|t| t.2).collect();
    if masked.iter().all(|m| *m) {
        return Err(Error::invalid(
            WHAT,
            "no texel maps onto the ball (check the circle and the blind spot)",
        ));
    }
    fill_masked(&mut data, &masked, mw, mh);
    Ok(Unwrapped {
        map: LatLongMap::new(mw as u32, mh as u32, data),
        reliability,
        masked,
    })
}

/// Known texels brighter than this many times the median luminance of the
/// known texels are lights, not background: the fill does not draw on them.
pub const FILL_LIGHT_FACTOR: f64 = 50.0;

/// A pyramid level: width, height, and the mean of the known texels below each.
type Level = (usize, usize, Vec<Option<[f32; 3]>>);

/// Fills the masked texels of a `w × h` lat-long map: push–pull, then 64
/// Jacobi sweeps of Laplace smoothing over the filled texels only (u wraps,
/// v clamps). At least one texel must be unmasked.
fn fill_masked(data: &mut [[f32; 3]], masked: &[bool], w: usize, h: usize) {
    // The texels the fill draws on: known, and not a light.
    let mut lum: Vec<f64> = (0..w * h).filter(|k| !masked[*k]).map(|k| luminance(data[k])).collect();
    let mid = lum.len() / 2;
    let cap = FILL_LIGHT_FACTOR * lum.select_nth_unstable_by(mid, f64::total_cmp).1.max(0.0);
    let source: Vec<bool> = (0..w * h).map(|k| !masked[k] && luminance(data[k]) <= cap).collect();
    // Pull: a pyramid of the sources' means (None where there is none).
    let mut levels: Vec<Level> = vec![(w, h, data.iter().zip(&source).map(|(p, s)| s.then_some(*p)).collect())];
    loop {
        let coarse = match levels.last() {
            Some((lw, lh, fine)) if *lw > 1 || *lh > 1 => {
                let (lw, lh) = (*lw, *lh);
                let (cw, ch) = (lw.div_ceil(2), lh.div_ceil(2));
                let px = (0..cw * ch)
                    .map(|k| {
                        let (ci, cj) = (k % cw, k / cw);
                        let (mut acc, mut n) = ([0f32; 3], 0);
                        for (di, dj) in [(0, 0), (1, 0), (0, 1), (1, 1)] {
                            let (fi, fj) = (2 * ci + di, 2 * cj + dj);
                            if let Some(Some(p)) = (fi < lw && fj < lh).then(|| fine[fj * lw + fi]) {
                                for c in 0..3 {
                                    acc[c] += p[c];
                                }
                                n += 1;
                            }
                        }
                        (n > 0).then(|| acc.map(|a| a / n as f32))
                    })
                    .collect();
                (cw, ch, px)
            }
            _ => break,
        };
        levels.push(coarse);
    }
    // Push: fill each level's holes bilinearly (by direction: u wraps, v
    // clamps) from the level above, which is complete by then.
    for l in (0..levels.len() - 1).rev() {
        let (cw, ch, c) = &levels[l + 1];
        let coarse = LatLongMap::new(
            *cw as u32,
            *ch as u32,
            c.iter().map(|p| p.unwrap_or([0.0; 3])).collect(),
        );
        let (lw, lh, fine) = &mut levels[l];
        for (k, p) in fine.iter_mut().enumerate().filter(|(_, p)| p.is_none()) {
            let (u, v) = texel_center_uv((k % *lw) as u32, (k / *lw) as u32, *lw as u32, *lh as u32);
            *p = Some(coarse.sample(latlong_uv_to_dir(u, v)));
        }
    }
    // What the smoothing reads: the sources and the holes as they are, a
    // light as the pyramid's background there.
    let pushed: Vec<[f32; 3]> = levels[0].2.iter().map(|p| p.unwrap_or([0.0; 3])).collect();
    let mut field: Vec<[f32; 3]> = (0..w * h)
        .map(|k| if source[k] { data[k] } else { pushed[k] })
        .collect();
    // Laplace smoothing of the filled texels (the others stay fixed).
    let holes: Vec<usize> = (0..w * h).filter(|k| masked[*k]).collect();
    for _ in 0..64 {
        let next: Vec<[f32; 3]> = holes
            .iter()
            .map(|&k| {
                let (i, j) = (k % w, k / w);
                let nb = [
                    j * w + (i + 1) % w,
                    j * w + (i + w - 1) % w,
                    j.saturating_sub(1) * w + i,
                    (j + 1).min(h - 1) * w + i,
                ];
                std::array::from_fn(|c| nb.iter().map(|n| field[*n][c]).sum::<f32>() / 4.0)
            })
            .collect();
        for (k, p) in holes.iter().zip(next) {
            field[*k] = p;
        }
    }
    for &k in &holes {
        data[k] = field[k];
    }
}

#[cfg(test)]
mod tests;
