//! Dual-paraboloid, angular and sphere maps: the disc-shaped formats of
//! [`super::formats`] (see its docs for the filtering and the exact texel
//! solid angles, which these share).

use std::f64::consts::{PI, TAU};

use glam::{DVec2, DVec3};
use rayon::prelude::*;

use super::formats::{bilinear, check_latlong, check_size, filter_texel, image, samples_per_axis, to_latlong_with};
use crate::envmap::LatLongMap;
use crate::error::{Error, Result};
use crate::image::Image;

/// Paraboloid coordinates (front, u, v) of a direction (Heidrich & Seidel,
/// "View-independent environment maps", 1998, with their z axis as our +Y).
/// Front (y ≥ 0): (a, b) = (x, z)/(1 + y); back (y < 0):
/// (a, b) = (x, −z)/(1 − y); u = (a + 1)/2, v = (b + 1)/2. Each half is
/// oriented like the cube's ±Y face, and is the stereographic projection of
/// its hemisphere, |(a, b)| ≤ 1.
pub fn dir_to_paraboloid(d: DVec3) -> (bool, f64, f64) {
    let d = d.normalize_or(DVec3::Y);
    let front = d.y >= 0.0;
    let (a, b) = if front {
        (d.x / (1.0 + d.y), d.z / (1.0 + d.y))
    } else {
        (d.x / (1.0 - d.y), -d.z / (1.0 - d.y))
    };
    (front, (a + 1.0) * 0.5, (b + 1.0) * 0.5)
}

/// The unit direction at (u, v) of the front (+Y) or back half: with
/// ρ² = a² + b², (2a, ±(1 − ρ²), ±2b)/(1 + ρ²). Defined on the whole plane:
/// past the rim it continues onto the other hemisphere.
pub fn paraboloid_to_dir(front: bool, u: f64, v: f64) -> DVec3 {
    let (a, b) = (2.0 * u - 1.0, 2.0 * v - 1.0);
    let q = 1.0 + a * a + b * b;
    let sgn = if front { 1.0 } else { -1.0 };
    DVec3::new(2.0 * a / q, sgn * (2.0 - q) / q, sgn * 2.0 * b / q)
}

/// A dual-paraboloid map: two `size`² images, front = upper hemisphere
/// (y ≥ 0, sky) and back = lower (y < 0), see [`dir_to_paraboloid`]. Texels
/// past the rim hold the radiance of the extended projection, so bilinear
/// lookups near the rim are seamless; they have zero solid angle.
#[derive(Clone, Debug, PartialEq)]
pub struct DualParaboloid {
    /// Texels per side of each half.
    pub size: u32,
    /// Upper hemisphere (+Y at the centre), row-major from the top.
    pub front: Vec<[f32; 3]>,
    /// Lower hemisphere (−Y at the centre), row-major from the top.
    pub back: Vec<[f32; 3]>,
}

impl DualParaboloid {
    /// Checks the size and the two halves' lengths.
    pub fn validate(&self) -> Result<()> {
        check_size(self.size, "paraboloid.size")?;
        let n = self.size as usize * self.size as usize;
        if self.front.len() != n || self.back.len() != n {
            return Err(Error::invalid(
                "the dual paraboloid",
                format!("each half must hold {n} texels"),
            ));
        }
        Ok(())
    }

    /// The paraboloid filtered from a lat-long map; dω/da db = 4/(1 + ρ²)²,
    /// largest stretch 2/(1 + ρ²). A texel cut by the rim averages only its
    /// part inside the rim.
    pub fn from_latlong(map: &LatLongMap, size: u32) -> Result<DualParaboloid> {
        let half = |front: bool| {
            let to_dir = |a: f64, b: f64| Some(paraboloid_to_dir(front, (a + 1.0) * 0.5, (b + 1.0) * 0.5));
            let jac = |r: f64| (4.0 / (1.0 + r * r).powi(2), 2.0 / (1.0 + r * r));
            filter_disc_image(map, size, true, &to_dir, &jac)
        };
        Ok(DualParaboloid {
            size,
            front: half(true)?,
            back: half(false)?,
        })
    }

    /// A `width × width/2` lat-long map filtered from the paraboloid.
    pub fn to_latlong(&self, width: u32) -> Result<LatLongMap> {
        self.validate()?;
        to_latlong_with(width, 4.0 / self.size as f64, &|d| self.sample(d))
    }

    /// Bilinear lookup in direction `d`.
    pub fn sample(&self, d: DVec3) -> [f32; 3] {
        let (front, u, v) = dir_to_paraboloid(d);
        let n = self.size.max(1) as i64;
        let img = if front { &self.front } else { &self.back };
        bilinear(u * n as f64 - 0.5, v * n as f64 - 0.5, |i, j| {
            let (i, j) = (i.clamp(0, n - 1), j.clamp(0, n - 1));
            img.get((j * n + i) as usize).copied().unwrap_or_default()
        })
    }

    /// Exact solid angle of texel (i, j)'s part inside the rim (either half):
    /// G(ρ) = 1 − cos θ = 2ρ²/(1 + ρ²).
    pub fn texel_solid_angle(&self, i: u32, j: u32) -> f64 {
        disc_texel_solid_angle(self.size, i, j, &|r: f64| 2.0 / (1.0 + r * r))
    }

    /// Both halves side by side (front | back) as one 2N × N image.
    pub fn to_image(&self) -> Image<[f32; 3]> {
        let n = self.size as usize;
        let data = (0..n * n * 2)
            .map(|k| {
                let (i, j) = (k % (2 * n), k / (2 * n));
                let img = if i < n { &self.front } else { &self.back };
                img.get(j * n + i % n).copied().unwrap_or_default()
            })
            .collect();
        image(2 * self.size, self.size, data)
    }
}

/// The two single-image disc formats. Both put +X to the right and +Y up;
/// texels outside the disc ρ = |(2u − 1, 2v − 1)| ≤ 1 are black.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum DiscProjection {
    /// Debevec's light-probe angular map: centre −Z ("straight forward",
    /// the lat-long centre), rim +Z, ρ = θ/π with θ = acos(−z) the angle from
    /// −Z (Debevec, "Light Probe Image Gallery": (u, v) = (x, y)·r,
    /// r = acos(−z)/(π√(x² + y²))). Seen from inside: not mirrored.
    Angular,
    /// The mirror-ball image, OpenGL's sphere map: the reflection direction
    /// r seen orthographically by a camera on the +Z axis looking down −Z.
    /// m = 2√(x² + y² + (z + 1)²), u = x/m + ½, v = ½ − y/m (OpenGL's t is
    /// up, ours goes down). Centre +Z (back at the camera), rim −Z (the
    /// blind spot behind the ball), ρ = sin(θ/2) with θ the angle from +Z.
    Sphere,
}

impl DiscProjection {
    /// (u, v) of a direction. Where the rim is a single direction (+Z for
    /// the angular map, −Z for the sphere map) the rim point (1, ½) is given.
    pub fn dir_to_uv(self, d: DVec3) -> (f64, f64) {
        let d = d.normalize_or(DVec3::NEG_Z);
        let q = d.x.hypot(d.y);
        let (a, b) = match self {
            DiscProjection::Angular if q > 0.0 => {
                let r = q.atan2(-d.z) / PI / q;
                (d.x * r, -d.y * r)
            }
            DiscProjection::Angular => (if d.z < 0.0 { 0.0 } else { 1.0 }, 0.0),
            DiscProjection::Sphere => {
                let m = (2.0 * (1.0 + d.z)).max(0.0).sqrt();
                if m > 1e-150 {
                    (d.x / m, -d.y / m)
                } else {
                    (1.0, 0.0)
                }
            }
        };
        ((a + 1.0) * 0.5, (b + 1.0) * 0.5)
    }

    /// The direction at (u, v), `None` outside the disc. Angular:
    /// θ = πρ, d = (sin θ·a/ρ, −sin θ·b/ρ, −cos θ); sphere:
    /// d = (2a√(1 − ρ²), −2b√(1 − ρ²), 1 − 2ρ²) (b = 2v − 1, down).
    pub fn uv_to_dir(self, u: f64, v: f64) -> Option<DVec3> {
        let (a, b) = (2.0 * u - 1.0, 2.0 * v - 1.0);
        let r2 = a * a + b * b;
        if !(r2 <= 1.0) {
            return None;
        }
        Some(match self {
            DiscProjection::Angular => {
                let rho = r2.sqrt();
                let k = if rho > 0.0 { (PI * rho).sin() / rho } else { PI };
                DVec3::new(k * a, -k * b, -(PI * rho).cos())
            }
            DiscProjection::Sphere => {
                let c = 2.0 * (1.0 - r2).sqrt();
                DVec3::new(c * a, -c * b, 1.0 - 2.0 * r2)
            }
        })
    }

    /// g(ρ) = (1 − cos θ(ρ))/ρ²; the area element is dω/da db = G′(ρ)/ρ.
    fn g(self, rho: f64) -> f64 {
        match self {
            DiscProjection::Angular if rho > 0.0 => 2.0 * (0.5 * PI * rho).sin().powi(2) / (rho * rho),
            DiscProjection::Angular => 0.5 * PI * PI,
            DiscProjection::Sphere => 2.0,
        }
    }

    /// dω/da db and the largest stretch dθ/dρ-or-sin θ/ρ (rad per unit ρ).
    fn jacobian(self, rho: f64) -> (f64, f64) {
        match self {
            DiscProjection::Angular if rho > 0.0 => (PI * (PI * rho).sin() / rho, PI),
            DiscProjection::Angular => (PI * PI, PI),
            DiscProjection::Sphere => (4.0, 2.0 / (1.0 - rho * rho).max(1e-6).sqrt()),
        }
    }
}

/// An angular map or a sphere map: one square image, row-major from the top.
#[derive(Clone, Debug, PartialEq)]
pub struct DiscMap {
    /// Which disc format.
    pub projection: DiscProjection,
    /// RGB radiance, `size × size` texels; black outside the disc.
    pub image: Image<[f32; 3]>,
}

impl std::ops::Deref for DiscMap {
    type Target = Image<[f32; 3]>;
    fn deref(&self) -> &Image<[f32; 3]> {
        &self.image
    }
}

impl DiscMap {
    /// The map filtered from a lat-long map (texels cut by the rim average
    /// their part inside it). Near the sphere map's rim the footprints are
    /// stretched without bound, so there the filter is capped (48² samples).
    pub fn from_latlong(map: &LatLongMap, projection: DiscProjection, size: u32) -> Result<DiscMap> {
        let to_dir = |a: f64, b: f64| projection.uv_to_dir((a + 1.0) * 0.5, (b + 1.0) * 0.5);
        let data = filter_disc_image(map, size, false, &to_dir, &|r| projection.jacobian(r))?;
        Ok(DiscMap {
            projection,
            image: Image {
                width: size,
                height: size,
                pixels: data,
            },
        })
    }

    /// Direction of texel (i, j)'s centre, `None` outside the disc.
    pub fn texel_dir(&self, i: u32, j: u32) -> Option<DVec3> {
        let c = |k: u32| (k as f64 + 0.5) / self.size() as f64;
        self.projection.uv_to_dir(c(i), c(j))
    }

    /// Exact solid angle of texel (i, j)'s part inside the disc.
    pub fn texel_solid_angle(&self, i: u32, j: u32) -> f64 {
        disc_texel_solid_angle(self.size(), i, j, &|r| self.projection.g(r))
    }

    /// Texels per side.
    pub fn size(&self) -> u32 {
        self.image.width
    }

    /// The map as a plain 2D image, e.g. for writing as EXR.
    pub fn to_image(&self) -> Image<[f32; 3]> {
        self.image.clone()
    }
}

/// 8-point Gauss–Legendre nodes and weights on \[−1, 1\] (Abramowitz &
/// Stegun, table 25.4), symmetric pairs.
const GL8: [(f64, f64); 4] = [
    (0.183_434_642_495_649_8, 0.362_683_783_378_362),
    (0.525_532_409_916_329, 0.313_706_645_877_887_3),
    (0.796_666_477_413_626_7, 0.222_381_034_453_374_5),
    (0.960_289_856_497_536_3, 0.101_228_536_290_376_3),
];

/// ∫ G(ρ) dφ along the straight segment p → q (module docs), in pieces of
/// at most 0.25 so the 8-point rule is exact to rounding.
fn edge_integral(p: DVec2, q: DVec2, g: &dyn Fn(f64) -> f64) -> f64 {
    let len = (q - p).length();
    if len <= 0.0 {
        return 0.0;
    }
    let e = (q - p) / len;
    let (hs, w0) = (p.perp_dot(e), p.dot(e));
    let pieces = (len / 0.25).ceil().max(1.0) as usize;
    let step = len / pieces as f64;
    let mut sum = 0.0;
    for k in 0..pieces {
        let mid = w0 + (k as f64 + 0.5) * step;
        for &(x, wt) in &GL8 {
            for w in [mid - 0.5 * step * x, mid + 0.5 * step * x] {
                sum += wt * 0.5 * step * g((hs * hs + w * w).sqrt());
            }
        }
    }
    hs * sum
}

/// Solid angle of texel (i, j) of a `size`² disc image clipped to ρ ≤ 1,
/// ∮ G dφ over the clipped boundary, counter-clockwise in (a, b).
fn disc_texel_solid_angle(size: u32, i: u32, j: u32, g: &dyn Fn(f64) -> f64) -> f64 {
    let dx = 2.0 / size as f64;
    let (x0, y0) = (-1.0 + i as f64 * dx, -1.0 + j as f64 * dx);
    let c = [
        DVec2::new(x0, y0),
        DVec2::new(x0 + dx, y0),
        DVec2::new(x0 + dx, y0 + dx),
        DVec2::new(x0, y0 + dx),
    ];
    // The part of each edge inside the unit circle: |p + t(q − p)|² ≤ 1.
    let mut pieces: Vec<(DVec2, DVec2)> = Vec::with_capacity(4);
    for k in 0..4 {
        let (p, d) = (c[k], c[(k + 1) % 4] - c[k]);
        let (qa, qb, qc) = (d.dot(d), 2.0 * p.dot(d), p.dot(p) - 1.0);
        let disc = qb * qb - 4.0 * qa * qc;
        if disc <= 0.0 {
            continue;
        }
        let t0 = ((-qb - disc.sqrt()) / (2.0 * qa)).max(0.0);
        let t1 = ((-qb + disc.sqrt()) / (2.0 * qa)).min(1.0);
        if t1 > t0 {
            pieces.push((p + t0 * d, p + t1 * d));
        }
    }
    if pieces.is_empty() {
        // Outside the disc, or (a 1-texel image) containing all of it.
        return if x0 <= -1.0 && x0 + dx >= 1.0 {
            TAU * g(1.0)
        } else {
            0.0
        };
    }
    let mut total = 0.0;
    for (k, &(p, q)) in pieces.iter().enumerate() {
        total += edge_integral(p, q, g);
        let next = pieces[(k + 1) % pieces.len()].0;
        if (next - q).length() > 1e-14 {
            // Along the rim, counter-clockwise from where the edge left it.
            total += g(1.0) * q.perp_dot(next).atan2(q.dot(next)).rem_euclid(TAU);
        }
    }
    total
}

/// Filters a `size`² disc image from a lat-long map. `to_dir(a, b)` is the
/// direction at (a, b) = (2u − 1, 2v − 1), `jac(ρ)` the area element dω/da db
/// and the largest stretch (rad per unit of a). A texel cut by the rim
/// averages its part inside; one wholly outside is filtered over its whole
/// square if `extend` (the projection goes on past the rim), else black.
fn filter_disc_image(
    map: &LatLongMap,
    size: u32,
    extend: bool,
    to_dir: &(dyn Fn(f64, f64) -> Option<DVec3> + Sync),
    jac: &(dyn Fn(f64) -> (f64, f64) + Sync),
) -> Result<Vec<[f32; 3]>> {
    check_latlong(map)?;
    check_size(size, "size")?;
    let (src_angle, dx, n) = (PI / map.height as f64, 2.0 / size as f64, size as usize);
    Ok((0..n * n)
        .into_par_iter()
        .map(|k| {
            let (a0, b0) = (-1.0 + (k % n) as f64 * dx, -1.0 + (k / n) as f64 * dx);
            let clip = square_meets_disc(a0, b0, dx);
            if !clip && !extend {
                return [0.0; 3];
            }
            let rho_c = (a0 + 0.5 * dx).hypot(b0 + 0.5 * dx);
            let k = samples_per_axis(
                jac(if clip { rho_c.min(1.0 - 0.5 * dx) } else { rho_c }).1 * dx,
                src_angle,
            );
            // A texel the rim cuts averages its part inside, unless none of
            // its sample points is inside: then (extended maps) the extended
            // projection over the whole texel, never black — bilinear
            // lookups just inside the rim read these texels too.
            let h = dx / k as f64;
            let any_inside = (0..k * k).any(|s| {
                let (a, b) = (a0 + ((s % k) as f64 + 0.5) * h, b0 + ((s / k) as f64 + 0.5) * h);
                a.hypot(b) <= 1.0
            });
            let clip = clip && (any_inside || !extend);
            let sample = |a: f64, b: f64| {
                let r = a.hypot(b);
                (!clip || r <= 1.0)
                    .then(|| to_dir(a, b).map(|d| (d, jac(r).0)))
                    .flatten()
            };
            filter_texel((a0, b0), (dx, dx), k, &sample, &|d| map.sample(d))
        })
        .collect())
}

/// Whether the square [a0, a0 + dx] × [b0, b0 + dx] reaches inside ρ < 1.
fn square_meets_disc(a0: f64, b0: f64, dx: f64) -> bool {
    let (ca, cb) = ((0.0f64).clamp(a0, a0 + dx), (0.0f64).clamp(b0, b0 + dx));
    ca * ca + cb * cb < 1.0
}

#[cfg(test)]
mod tests;
