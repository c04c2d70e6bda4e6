//! Finding the mirror ball's circle in a radiance image, to sub-pixel accuracy.
//!
//! The method, stage by stage (pixel coordinates follow OpenCV: the centre of
//! pixel (0,0) is at (0,0)):
//!
//! 1. **Log-luminance gradient.** Y = 0.2126 R + 0.7152 G + 0.0722 B (Rec. 709
//!    weights), q = ln(Y + ε) with ε = 1 % of the median luminance, and a
//!    Sobel gradient of q (divided by 8, so it is in log units per pixel). The
//!    ball reflects an HDR scene: in linear units a sun or a window dwarfs the
//!    rim, but in log units the rim is a step of |ln ρ| everywhere (ρ the
//!    mirror's reflectance, chrome ≈ 0.65 → 0.43), because at grazing incidence
//!    the ball reflects what lies just behind it — the background beside it.
//! 2. **Centre estimate** (when no hint is given): a gradient Hough transform
//!    (Ballard 1981, "Generalizing the Hough transform to detect arbitrary
//!    shapes"; the 2-1 Hough of Yuen et al. 1990, as in OpenCV's
//!    `HOUGH_GRADIENT`). Each thinned edge pixel votes along ± its gradient
//!    for every radius; the smoothed accumulator's peak is the centre. The
//!    radius is the peak of the histogram of distances of radially oriented
//!    edge pixels from that centre.
//! 3. **Rim points.** From the centre estimate, 360 rays; along each, within a
//!    band around the radius estimate, the strongest radial derivative of q
//!    (sampled every ¼ px, bilinearly) locates the rim to ±¼ px; it is then
//!    refined by a parabola through the peak of the *linear* luminance
//!    derivative (within ±1 px). For a blurred step seen through any
//!    symmetric blur (pixel box, bilinear tent) the linear derivative is
//!    symmetric about the step; the log one is not, since ln of an
//!    area-weighted blend is not linear in the area (a 0.65 step puts its
//!    log-derivative peak ~0.05 px towards the dark side). The peak is also
//!    less pulled than a centroid by the steep gradient just inside the rim,
//!    where the ball compresses a wide swath of directions into a pixel
//!    (measured on the simulator: 0.03 px against 0.15 px for the centroid
//!    of the derivative's lobe).
//! 4. **Circle fit.** Kåsa's algebraic fit (Kåsa 1976, IEEE Trans. Instrum.
//!    Meas. 25(1)) to start, then the geometric fit min Σ(|pᵢ − c| − r)² by
//!    Gauss–Newton (Chernov, *Circular and Linear Regression*, 2010, §4),
//!    with iterative outlier rejection: points whose residual is more than
//!    3·1.4826·MAD from the median residual are dropped and the fit repeated.
//!    Rays crossing a reflected sun or the horizon pick the wrong edge; this
//!    removes them.
//! 5. Steps 3–4 are repeated from the fitted centre with narrower bands, so
//!    the final rays cross the rim at right angles.
//!
//! **Accuracy depends on what lies behind the ball.** The last pixel inside
//! the rim reflects a swath of ~10–15° of directions just past the
//! silhouette — the background up to a few hundred pixels outside the rim,
//! compressed into one pixel. Where that swath is much brighter or darker
//! than the background at the rim, the step at the rim is masked by a steep
//! ramp just inside it and the edge found lies inside the rim. Measured on
//! the simulator: 0.03 px (centre and radius) on the procedural sky; on the
//! textured `sunset.exr`, 0.3 px centre and 0.6 px radius for a centred
//! 512 px ball, and 1.5 px / 2 px for a ball 13° off axis. Give the
//! configured circle as the hint where the scene behind the ball is busy,
//! or shoot the ball against a plain background.
//!
//! Off the optical axis a sphere's outline is an ellipse (perspective); the
//! fitted circle is then the least-squares circle and
//! [`Circle::max_deviation`] reports how far the rim points lie from it.

use glam::DVec2;

use crate::error::Error;
use crate::geom::{fit_circle, Circle};
use crate::stats::high_median;

const WHAT: &str = "the ball image";
/// Rays cast from the centre estimate, per pass.
const RAYS: usize = 360;
/// Sampling step along a ray (pixels).
const STEP: f64 = 0.25;
/// Edge threshold for the Hough votes, log units per pixel (a rim of
/// reflectance 0.9 gives ≈ 0.05).
const EDGE_THRESHOLD: f32 = 0.04;
/// Smallest ball radius searched without a hint (pixels).
const MIN_RADIUS: f64 = 6.0;

fn luminance(p: [f32; 3]) -> f32 {
    crate::envmap::luminance(p) as f32
}

/// Checks that `img` is a `width × height` image of finite, non-negative values.
pub(crate) fn check_image(img: &[[f32; 3]], width: u32, height: u32) -> Result<(), Error> {
    if width == 0 || height == 0 {
        return Err(Error::invalid(WHAT, format!("empty image ({width}×{height})")));
    }
    if img.len() != width as usize * height as usize {
        return Err(Error::invalid(
            WHAT,
            format!("{} pixels given for a {width}×{height} image", img.len()),
        ));
    }
    if let Some(k) = img.iter().position(|p| p.iter().any(|v| !v.is_finite() || *v < 0.0)) {
        return Err(Error::invalid(
            WHAT,
            format!(
                "pixel ({}, {}) is {:?}: radiance must be finite and non-negative",
                k % width as usize,
                k / width as usize,
                img[k]
            ),
        ));
    }
    Ok(())
}

/// Luminance, log-luminance and its Sobel gradient.
struct Planes {
    w: usize,
    h: usize,
    lum: Vec<f32>,
    gx: Vec<f32>,
    gy: Vec<f32>,
}

impl Planes {
    fn new(img: &[[f32; 3]], w: usize, h: usize) -> Planes {
        let lum: Vec<f32> = img.iter().map(|p| luminance(*p)).collect();
        let mut sorted: Vec<f32> = lum.iter().copied().filter(|v| *v > 0.0).collect();
        let eps = if sorted.is_empty() {
            1e-12
        } else {
            let mid = sorted.len() / 2;
            let (_, m, _) = sorted.select_nth_unstable_by(mid, f32::total_cmp);
            (*m * 0.01).max(1e-30)
        };
        let q: Vec<f32> = lum.iter().map(|v| (v + eps).ln()).collect();
        let (mut gx, mut gy) = (vec![0f32; w * h], vec![0f32; w * h]);
        for y in 1..h.saturating_sub(1) {
            for x in 1..w - 1 {
                let at = |dx: isize, dy: isize| q[(y as isize + dy) as usize * w + (x as isize + dx) as usize];
                gx[y * w + x] =
                    (at(1, -1) + 2.0 * at(1, 0) + at(1, 1) - at(-1, -1) - 2.0 * at(-1, 0) - at(-1, 1)) / 8.0;
                gy[y * w + x] =
                    (at(-1, 1) + 2.0 * at(0, 1) + at(1, 1) - at(-1, -1) - 2.0 * at(0, -1) - at(1, -1)) / 8.0;
            }
        }
        Planes { w, h, lum, gx, gy }
    }

    /// Bilinear lookup in `plane`; `None` outside the pixel-centre hull.
    fn sample(&self, plane: &[f32], p: DVec2) -> Option<f64> {
        let (x, y) = (p.x, p.y);
        if !(x >= 0.0 && y >= 0.0 && x <= (self.w - 1) as f64 && y <= (self.h - 1) as f64) {
            return None;
        }
        let (x0, y0) = (
            (x.floor() as usize).min(self.w.saturating_sub(2)),
            (y.floor() as usize).min(self.h.saturating_sub(2)),
        );
        let (fx, fy) = (x - x0 as f64, y - y0 as f64);
        let at = |xx: usize, yy: usize| plane[yy.min(self.h - 1) * self.w + xx.min(self.w - 1)] as f64;
        let top = at(x0, y0) * (1.0 - fx) + at(x0 + 1, y0) * fx;
        let bot = at(x0, y0 + 1) * (1.0 - fx) + at(x0 + 1, y0 + 1) * fx;
        Some(top * (1.0 - fy) + bot * fy)
    }

    /// The gradient of q along `dir` at `p`.
    fn radial(&self, p: DVec2, dir: DVec2) -> Option<f64> {
        Some(self.sample(&self.gx, p)? * dir.x + self.sample(&self.gy, p)? * dir.y)
    }
}

/// Stage 2: a gradient Hough transform for the centre, then a radius histogram.
fn coarse_search(pl: &Planes) -> Option<(DVec2, f64)> {
    let (w, h) = (pl.w, pl.h);
    let r_max = (w.min(h) as f64 / 2.0).max(MIN_RADIUS + 1.0);
    // Thinned edge pixels: above threshold and a local maximum along the gradient.
    let mut edges = Vec::new();
    for y in 2..h.saturating_sub(2) {
        for x in 2..w - 2 {
            let k = y * w + x;
            let g = DVec2::new(pl.gx[k] as f64, pl.gy[k] as f64);
            let m = g.length();
            if m < EDGE_THRESHOLD as f64 {
                continue;
            }
            let d = g / m;
            let mag = |p: DVec2| {
                let gx = pl.sample(&pl.gx, p).unwrap_or(0.0);
                let gy = pl.sample(&pl.gy, p).unwrap_or(0.0);
                (gx * gx + gy * gy).sqrt()
            };
            let p = DVec2::new(x as f64, y as f64);
            if m >= mag(p + d) && m >= mag(p - d) {
                edges.push((p, d));
            }
        }
    }
    if edges.len() < 16 {
        return None;
    }
    let mut acc = vec![0f32; w * h];
    for (p, d) in &edges {
        for s in [-1.0, 1.0] {
            let mut t = MIN_RADIUS;
            while t <= r_max {
                let c = *p + *d * (s * t);
                let (cx, cy) = (c.x.round(), c.y.round());
                if cx < 0.0 || cy < 0.0 || cx >= w as f64 || cy >= h as f64 {
                    break;
                }
                acc[cy as usize * w + cx as usize] += 1.0;
                t += 1.0;
            }
        }
    }
    // 5×5 box smoothing (separable) and the peak.
    let smooth = |src: &[f32], horizontal: bool| -> Vec<f32> {
        let mut out = vec![0f32; w * h];
        for y in 0..h {
            for x in 0..w {
                let mut s = 0.0;
                for o in -2isize..=2 {
                    let (xx, yy) = if horizontal {
                        (x as isize + o, y as isize)
                    } else {
                        (x as isize, y as isize + o)
                    };
                    if xx >= 0 && yy >= 0 && (xx as usize) < w && (yy as usize) < h {
                        s += src[yy as usize * w + xx as usize];
                    }
                }
                out[y * w + x] = s;
            }
        }
        out
    };
    let acc = smooth(&smooth(&acc, true), false);
    let best = (0..w * h).max_by(|a, b| acc[*a].total_cmp(&acc[*b]))?;
    let centre = DVec2::new((best % w) as f64, (best / w) as f64);
    // Radius: histogram of radially oriented edge pixels' distances.
    let bins = r_max.ceil() as usize + 2;
    let mut hist = vec![0f64; bins];
    for (p, d) in &edges {
        let v = *p - centre;
        let r = v.length();
        if r >= MIN_RADIUS && r < r_max && (v.dot(*d) / r).abs() > 0.9 {
            hist[r.round() as usize] += 1.0;
        }
    }
    let score =
        |i: usize| hist[i] * 2.0 + hist.get(i.wrapping_sub(1)).unwrap_or(&0.0) + hist.get(i + 1).unwrap_or(&0.0);
    let r = (MIN_RADIUS as usize..bins - 1).max_by(|a, b| score(*a).total_cmp(&score(*b)))?;
    (score(r) > 0.0).then_some((centre, r as f64))
}

/// Stage 3: the rim crossing along one ray, and its log-gradient strength.
fn rim_point(pl: &Planes, c: DVec2, dir: DVec2, t0: f64, t1: f64) -> Option<(DVec2, f64)> {
    let n = ((t1 - t0) / STEP).floor() as usize + 1;
    let d: Vec<Option<f64>> = (0..n)
        .map(|k| pl.radial(c + dir * (t0 + k as f64 * STEP), dir))
        .collect();
    let (k, dk) = d
        .iter()
        .enumerate()
        .filter_map(|(k, v)| v.map(|v| (k, v)))
        .max_by(|a, b| a.1.abs().total_cmp(&b.1.abs()))?;
    if k == 0 || k == n - 1 {
        return None; // the strongest edge is at the band's end: not a peak
    }
    let (a, b, cc) = (d[k - 1]?.abs(), dk.abs(), d[k + 1]?.abs());
    let den = a - 2.0 * b + cc;
    let off = if den < 0.0 {
        (0.5 * (a - cc) / den).clamp(-0.5, 0.5)
    } else {
        0.0
    };
    let t_log = t0 + (k as f64 + off) * STEP;
    // Refinement in linear units: the parabolic peak of the linear
    // derivative (central differences over ¼ px) within ±1 px of the log peak.
    let s = dk.signum();
    let lum = |t: f64| pl.sample(&pl.lum, c + dir * t);
    let deriv = |j: i32| -> Option<f64> {
        let t = t_log + j as f64 * STEP;
        Some(s * (lum(t + 0.5 * STEP)? - lum(t - 0.5 * STEP)?))
    };
    let lin: Vec<Option<f64>> = (-5..=5).map(deriv).collect();
    let peak = (1..lin.len() - 1)
        .filter_map(|i| lin[i].map(|v| (i, v)))
        .max_by(|a, b| a.1.total_cmp(&b.1));
    let t = match peak {
        Some((i, d0)) if i > 1 && i < lin.len() - 2 && d0 > 0.0 => match (lin[i - 1], lin[i + 1]) {
            (Some(dm), Some(dp)) if dm - 2.0 * d0 + dp < 0.0 => {
                let off = (0.5 * (dm - dp) / (dm - 2.0 * d0 + dp)).clamp(-0.5, 0.5);
                t_log + (i as f64 - 5.0 + off) * STEP
            }
            _ => t_log,
        },
        _ => t_log,
    };
    Some((c + dir * t, b))
}

/// Geometric circle fit min Σ(|pᵢ − c| − r)² by Gauss–Newton from `init`.
fn geometric_fit(pts: &[DVec2], init: (DVec2, f64)) -> (DVec2, f64) {
    let (mut c, mut r) = init;
    for _ in 0..30 {
        // Normal equations JᵀJ δ = −Jᵀe with e = |p − c| − r,
        // ∂e/∂c = −(p − c)/|p − c|, ∂e/∂r = −1.
        let mut jtj = [[0.0f64; 3]; 3];
        let mut jte = [0.0f64; 3];
        for p in pts {
            let v = *p - c;
            let dist = v.length().max(1e-12);
            let e = dist - r;
            let j = [-v.x / dist, -v.y / dist, -1.0];
            for a in 0..3 {
                jte[a] += j[a] * e;
                for b in 0..3 {
                    jtj[a][b] += j[a] * j[b];
                }
            }
        }
        let m = glam::DMat3::from_cols_array_2d(&jtj);
        if m.determinant().abs() < 1e-12 {
            break;
        }
        let delta = -(m.inverse() * glam::DVec3::from_array(jte));
        c += DVec2::new(delta.x, delta.y);
        r += delta.z;
        if delta.length() < 1e-10 {
            break;
        }
    }
    (c, r)
}

/// Stage 4: Kåsa, then Gauss–Newton with 3·MAD outlier rejection. Returns the
/// circle and the inlier count.
fn robust_fit(pts: &[DVec2]) -> Option<(Circle, usize)> {
    if pts.len() < 8 {
        return None;
    }
    let k = fit_circle(pts);
    let mut fit = geometric_fit(pts, (DVec2::new(k.cx, k.cy), k.radius));
    let mut inliers = vec![true; pts.len()];
    for _ in 0..10 {
        let res: Vec<f64> = pts.iter().map(|p| (*p - fit.0).length() - fit.1).collect();
        let kept: Vec<f64> = res.iter().zip(&inliers).filter(|(_, i)| **i).map(|(r, _)| *r).collect();
        let med = high_median(&mut kept.clone()).unwrap_or(f64::NAN);
        let mad = high_median(&mut kept.iter().map(|r| (r - med).abs()).collect::<Vec<_>>()).unwrap_or(f64::NAN);
        let thr = (3.0 * 1.4826 * mad).max(0.05);
        let next: Vec<bool> = res.iter().map(|r| (r - med).abs() <= thr).collect();
        let sel: Vec<DVec2> = pts.iter().zip(&next).filter(|(_, i)| **i).map(|(p, _)| *p).collect();
        if sel.len() < 8 {
            return None;
        }
        fit = geometric_fit(&sel, fit);
        if next == inliers {
            break;
        }
        inliers = next;
    }
    let sel: Vec<&DVec2> = pts.iter().zip(&inliers).filter(|(_, i)| **i).map(|(p, _)| p).collect();
    let max_deviation = sel
        .iter()
        .map(|p| ((**p - fit.0).length() - fit.1).abs())
        .fold(0.0, f64::max);
    let circle = Circle {
        cx: fit.0.x,
        cy: fit.0.y,
        radius: fit.1,
        max_deviation,
    };
    Some((circle, sel.len()))
}

/// Finds the mirror ball's circle in a radiance image (`width × height`,
/// row-major linear RGB), with a sub-pixel fit on the rim. `hint` (e.g. the
/// circle from the configuration, or from the previous capture) sets where
/// the search starts; the rim is then looked for within max(6 px, 25 % of the
/// hinted radius) of the hinted circle. Without a hint the centre is found
/// by a gradient Hough transform over the whole image.
///
/// Errors ([`Error::Invalid`]) when the image is malformed, or when no
/// circular rim is found (too few rays agree on one circle).
pub fn detect_ball(img: &[[f32; 3]], width: u32, height: u32, hint: Option<Circle>) -> Result<Circle, Error> {
    check_image(img, width, height)?;
    if width < 16 || height < 16 {
        return Err(Error::invalid(
            WHAT,
            format!("{width}×{height} is too small to hold a ball"),
        ));
    }
    let pl = Planes::new(img, width as usize, height as usize);
    let (mut centre, mut radius, mut band) = match hint {
        Some(h) => {
            if !(h.radius > 2.0 && h.cx.is_finite() && h.cy.is_finite() && h.radius <= (width + height) as f64) {
                return Err(Error::invalid(
                    WHAT,
                    format!("hint circle {h:?} is not a usable circle"),
                ));
            }
            (DVec2::new(h.cx, h.cy), h.radius, (0.25 * h.radius).max(6.0))
        }
        None => {
            let (c, r) = coarse_search(&pl).ok_or_else(|| {
                Error::invalid(
                    WHAT,
                    "no ball found: the image has no circular edge (is the ball in view and in focus?)",
                )
            })?;
            (c, r, (0.05 * r).max(5.0))
        }
    };
    let mut best = None;
    for pass in 0..4 {
        let t0 = (radius - band).max(1.0);
        let t1 = radius + band;
        let pts: Vec<DVec2> = (0..RAYS)
            .filter_map(|i| {
                let a = (i as f64 + 0.5) * std::f64::consts::TAU / RAYS as f64;
                rim_point(&pl, centre, DVec2::new(a.cos(), a.sin()), t0, t1).map(|(p, _)| p)
            })
            .collect();
        let (circle, inliers) = robust_fit(&pts).ok_or_else(|| {
            Error::invalid(
                WHAT,
                format!(
                    "no ball rim found near centre ({:.1}, {:.1}), radius {radius:.1} px: only {} of {RAYS} rays found an edge",
                    centre.x,
                    centre.y,
                    pts.len()
                ),
            )
        })?;
        if inliers < RAYS / 4 || !(circle.radius >= 2.0 && circle.radius <= (width + height) as f64) {
            return Err(Error::invalid(
                WHAT,
                format!(
                    "no consistent ball rim: {inliers} of {RAYS} rays agree on a circle at ({:.1}, {:.1}) r = {:.1} px \
                     (give a hint circle, or check the ball is fully in view)",
                    circle.cx, circle.cy, circle.radius
                ),
            ));
        }
        let moved = (DVec2::new(circle.cx, circle.cy) - centre).length() + (circle.radius - radius).abs();
        centre = DVec2::new(circle.cx, circle.cy);
        radius = circle.radius;
        best = Some(circle);
        // Narrow the band once the fit is close; stop when it has settled.
        band = if pass == 0 { band.min(4.0 + moved) } else { 3.0 };
        if pass >= 2 && moved < 1e-3 {
            break;
        }
    }
    best.ok_or_else(|| Error::invalid(WHAT, "no ball found"))
}

mod crop;
pub use crop::{crop, Crop};

#[cfg(test)]
mod tests;
