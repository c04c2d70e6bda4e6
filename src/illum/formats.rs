//! Environment-map formats and the conversions between them, all RGB `f32`
//! radiance in the world frame (right-handed, Y up; DESIGN.md).
//!
//! In: a lat-long map ([`LatLongMap`], DESIGN.md: u = atan2(x, −z)/(2π) + ½,
//! v = acos(y)/π). Out: a cube map ([`CubeMap`]), a dual paraboloid
//! ([`DualParaboloid`]), Debevec's angular map and the mirror-ball sphere map
//! ([`DiscMap`]). The cube and the paraboloid convert back to lat-long.
//! Every 2D parameterisation uses texture coordinates with texel centres at
//! ((i + ½)/N, (j + ½)/N) and rows from the top (DESIGN.md).
//!
//! **Filtering conserves energy.** A target texel is the mean radiance over
//! its footprint, (1/Ω)∫L dω: k×k midpoints of the texel's parameter square,
//! each weighted by the area element dω/dA, with bilinear source lookups and
//! k chosen so the samples are at most a third of a source texel apart
//! (`samples_per_axis`). So the map's Σ L Ω (Ω each texel's *exact* solid
//! angle) is kept whether the target is coarser or finer than the source;
//! the tests hold round trips to 0.5% and see about 0.1%.
//!
//! **Exact texel solid angles.**
//! - Cube: the face z = 1 has dω = ds dt/(1 + s² + t²)^{3/2}, whose
//!   antiderivative is A(s, t) = atan2(st, √(s² + t² + 1)); a texel is
//!   A(s₀,t₀) − A(s₀,t₁) − A(s₁,t₀) + A(s₁,t₁) (Driscoll, "Cubemap texel solid
//!   angle", 2012; as in Filament's `CubemapUtils::solidAngle`).
//! - Disc images (paraboloid halves, angular map, sphere map): each maps the
//!   disc ρ ≤ 1 of (a, b) = (2u − 1, 2v − 1) radially, θ = θ(ρ) from its
//!   centre direction. With G(ρ) = 1 − cos θ(ρ), Green's theorem in polar form
//!   turns ∬ dω into the boundary integral ∮ G(ρ) dφ. The texel square is
//!   clipped to the disc: along a clipped circle arc G = G(1), so the arc gives
//!   G(1)·Δφ; along a straight edge X = C + w e (|C| = h, h_s = C × e),
//!   dφ = h_s dw/ρ², so the edge gives h_s ∫ g(ρ) dw with the smooth
//!   g = G/ρ², integrated by 8-point Gauss–Legendre on pieces of length ≤ ¼
//!   (a map's texels sum to 2π or 4π within 1e-11 in the tests).

use std::f64::consts::{PI, TAU};

use glam::{DVec2, DVec3};
use rayon::prelude::*;

use crate::envmap::{latlong_uv_to_dir, LatLongMap};
use crate::error::{ConfigError, Error, Result};

/// The largest size (texels per side) any format accepts.
pub const MAX_SIZE: u32 = 16384;

/// Face names in storage order.
pub const FACE_NAMES: [&str; 6] = ["+X", "-X", "+Y", "-Y", "+Z", "-Z"];

/// (s_c, t_c, m_a) of `d` on `face`: Vulkan's table (specification, "Cube Map
/// Face Selection and Transformations"; the Khronos CTS's
/// `vktSampleVerifier` has the same compMap/signMap). m_a > 0 in front.
pub(crate) fn face_coords(face: usize, d: DVec3) -> (f64, f64, f64) {
    match face {
        0 => (-d.z, -d.y, d.x),
        1 => (d.z, -d.y, -d.x),
        2 => (d.x, d.z, d.y),
        3 => (d.x, -d.z, -d.y),
        4 => (d.x, -d.y, d.z),
        _ => (-d.x, -d.y, -d.z),
    }
}

/// Face and face coordinates (s, t) ∈ \[−1, 1\]² (s right, t down) of a
/// direction: the face of the largest |component| (ties go to x, then y),
/// s = s_c/|m_a|, t = t_c/|m_a| per Vulkan's table. A zero or non-finite
/// direction gives (0, 0, 0).
pub fn dir_to_cube(d: DVec3) -> (usize, f64, f64) {
    let a = d.abs();
    let face = if a.x >= a.y && a.x >= a.z {
        usize::from(d.x < 0.0)
    } else if a.y >= a.z {
        2 + usize::from(d.y < 0.0)
    } else {
        4 + usize::from(d.z < 0.0)
    };
    let (sc, tc, ma) = face_coords(face, d);
    if ma > 0.0 && ma.is_finite() {
        (face, sc / ma, tc / ma)
    } else {
        (0, 0.0, 0.0)
    }
}

/// The unit direction at (s, t) on `face` (0..6; panics beyond), the inverse
/// of [`dir_to_cube`]: +X (1, −t, −s), −X (−1, −t, s), +Y (s, 1, t),
/// −Y (s, −1, −t), +Z (s, −t, 1), −Z (−s, −t, −1), normalised.
pub fn cube_to_dir(face: usize, s: f64, t: f64) -> DVec3 {
    let d = [
        DVec3::new(1.0, -t, -s),
        DVec3::new(-1.0, -t, s),
        DVec3::new(s, 1.0, t),
        DVec3::new(s, -1.0, -t),
        DVec3::new(s, -t, 1.0),
        DVec3::new(-s, -t, -1.0),
    ][face];
    d.normalize()
}

/// Face coordinate of texel index `i`'s centre in an N-texel face.
fn texel_center(size: u32, i: u32) -> f64 {
    2.0 * (i as f64 + 0.5) / size as f64 - 1.0
}

/// Exact solid angle of texel (i, j) of a `size`² cube face (module docs).
pub fn cube_texel_solid_angle(size: u32, i: u32, j: u32) -> f64 {
    let a = |s: f64, t: f64| (s * t).atan2((s * s + t * t + 1.0).sqrt());
    let e = |k: u32| 2.0 * k as f64 / size as f64 - 1.0;
    let (s0, s1, t0, t1) = (e(i), e(i + 1), e(j), e(j + 1));
    a(s0, t0) - a(s0, t1) - a(s1, t0) + a(s1, t1)
}

/// A cube map in the Vulkan/wgpu (= OpenGL/D3D) convention: faces +X, −X,
/// +Y, −Y, +Z, −Z (layers 0..6), each `size`² texels row-major from the
/// top, texel (i, j) at (s, t) = (2(i + ½)/N − 1, 2(j + ½)/N − 1) and the
/// direction from [`cube_to_dir`], checked against the Vulkan
/// specification's table ("Cube Map Face Selection and Transformations").
/// A shader's `textureSample(cube, d)` with the world direction d reads
/// exactly the texel this crate wrote for d.
///
/// [`CubeMap::cross`] lays the faces out as a horizontal cross, each face
/// unrotated (s right, t down); every shared edge is then seamless:
///
/// ```text
///            +------+
///            |  +Y  |
///     +------+------+------+------+
///     |  −X  |  +Z  |  +X  |  −Z  |
///     +------+------+------+------+
///            |  −Y  |
///            +------+
/// ```
///
/// The convention is left-handed (RenderMan's): seen from *inside* a
/// right-handed world, each face is mirrored (on +Z, +X is to the right).
/// That is the unfolded box seen from outside, and what the GPU expects.
#[derive(Clone, Debug, PartialEq)]
pub struct CubeMap {
    /// Texels per face side.
    pub size: u32,
    /// RGB radiance of the faces, in the order +X, −X, +Y, −Y, +Z, −Z.
    pub faces: [Vec<[f32; 3]>; 6],
}

/// Where each face sits in the 4 × 3 cross (column, row).
const CROSS_CELLS: [(u32, u32); 6] = [(2, 1), (0, 1), (1, 0), (1, 2), (1, 1), (3, 1)];

impl CubeMap {
    /// Builds a cube from a texel function f(face, i, j), in parallel.
    pub fn from_texels(size: u32, f: impl Fn(usize, u32, u32) -> [f32; 3] + Sync) -> CubeMap {
        let n = size as usize;
        let faces = std::array::from_fn(|face| {
            (0..n * n)
                .into_par_iter()
                .map(|k| f(face, (k % n) as u32, (k / n) as u32))
                .collect()
        });
        CubeMap { size, faces }
    }

    /// Checks the size (1..=[`MAX_SIZE`]) and that every face has size² texels.
    pub fn validate(&self) -> Result<()> {
        check_size(self.size, "cube.size")?;
        let n = self.size as usize * self.size as usize;
        match self.faces.iter().position(|f| f.len() != n) {
            Some(f) => Err(Error::bad_input(
                "<cube map>",
                format!("face {} has {} texels, not {n}", FACE_NAMES[f], self.faces[f].len()),
            )),
            None => Ok(()),
        }
    }

    /// The cube filtered from a lat-long map (module docs: mean over each
    /// texel's footprint, dω/ds dt = (1 + s² + t²)^{−3/2}).
    pub fn from_latlong(map: &LatLongMap, size: u32) -> Result<CubeMap> {
        check_latlong(map)?;
        check_size(size, "size")?;
        let (src_angle, dx) = (PI / map.height as f64, 2.0 / size as f64);
        Ok(CubeMap::from_texels(size, |face, i, j| {
            let k = samples_per_axis(cube_texel_solid_angle(size, i, j).sqrt(), src_angle);
            let to_dir = |s: f64, t: f64| Some((cube_to_dir(face, s, t), (1.0 + s * s + t * t).powf(-1.5)));
            filter_texel(
                (-1.0 + i as f64 * dx, -1.0 + j as f64 * dx),
                (dx, dx),
                k,
                &to_dir,
                &|d| map.sample(d),
            )
        }))
    }

    /// A `width × width/2` lat-long map filtered from the cube.
    pub fn to_latlong(&self, width: u32) -> Result<LatLongMap> {
        self.validate()?;
        to_latlong_with(width, 2.0 / self.size as f64, &|d| self.sample(d))
    }

    /// Unit direction of texel (i, j)'s centre on `face`.
    pub fn texel_dir(&self, face: usize, i: u32, j: u32) -> DVec3 {
        cube_to_dir(face, texel_center(self.size, i), texel_center(self.size, j))
    }

    /// Exact solid angle of texel (i, j) (the same on every face).
    pub fn texel_solid_angle(&self, i: u32, j: u32) -> f64 {
        cube_texel_solid_angle(self.size, i, j)
    }

    /// Texel (i, j) of `face`, where indices past an edge continue onto the
    /// neighbouring face (the texel whose centre is nearest the extended
    /// point), so bilinear lookups are seamless. Missing texels read 0.
    fn fetch(&self, face: usize, i: i64, j: i64) -> [f32; 3] {
        let n = self.size as i64;
        let (face, i, j) = if (0..n).contains(&i) && (0..n).contains(&j) {
            (face, i, j)
        } else {
            let c = |k: i64| 2.0 * (k as f64 + 0.5) / n as f64 - 1.0;
            let (f, s, t) = dir_to_cube(cube_to_dir(face, c(i), c(j)));
            let k = |x: f64| (((x + 1.0) * 0.5 * n as f64) as i64).clamp(0, n - 1);
            (f, k(s), k(t))
        };
        self.faces[face].get((j * n + i) as usize).copied().unwrap_or_default()
    }

    /// Bilinear lookup in direction `d`, seamless across faces.
    pub fn sample(&self, d: DVec3) -> [f32; 3] {
        if self.size == 0 {
            return [0.0; 3];
        }
        let (face, s, t) = dir_to_cube(d);
        let n = self.size as f64;
        bilinear((s + 1.0) * 0.5 * n - 0.5, (t + 1.0) * 0.5 * n - 0.5, |i, j| {
            self.fetch(face, i, j)
        })
    }

    /// The faces as one 4N × 3N horizontal-cross image (see the type's
    /// docs), empty cells black, e.g. for writing as EXR.
    pub fn cross(&self) -> LatLongMap {
        let n = self.size;
        let mut img = image(4 * n, 3 * n, vec![[0.0; 3]; (12 * n * n) as usize]);
        for (face, &(cx, cy)) in CROSS_CELLS.iter().enumerate() {
            for j in 0..n {
                for i in 0..n {
                    let p = self.faces[face].get((j * n + i) as usize).copied().unwrap_or_default();
                    img.data[((cy * n + j) * 4 * n + cx * n + i) as usize] = p;
                }
            }
        }
        img
    }

    /// Reads a cube back from a horizontal-cross image ([`CubeMap::cross`]).
    pub fn from_cross(img: &LatLongMap) -> Result<CubeMap> {
        let n = img.width / 4;
        if n == 0 || img.width != 4 * n || img.height != 3 * n || img.data.len() != (12 * n * n) as usize {
            return Err(Error::bad_input(
                "<cube cross>",
                format!("a cross is 4N × 3N texels, not {} × {}", img.width, img.height),
            ));
        }
        Ok(CubeMap::from_texels(n, |face, i, j| {
            let (cx, cy) = CROSS_CELLS[face];
            img.data[((cy * n + j) * 4 * n + cx * n + i) as usize]
        }))
    }
}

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
            return Err(Error::bad_input(
                "<dual paraboloid>",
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
    pub fn to_image(&self) -> LatLongMap {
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

/// An angular map or a sphere map: one `size`² image, row-major from the top.
#[derive(Clone, Debug, PartialEq)]
pub struct DiscMap {
    /// Which disc format.
    pub projection: DiscProjection,
    /// Texels per side.
    pub size: u32,
    /// RGB radiance; black outside the disc.
    pub data: Vec<[f32; 3]>,
}

impl DiscMap {
    /// The map filtered from a lat-long map (texels cut by the rim average
    /// their part inside it). Near the sphere map's rim the footprints are
    /// stretched without bound, so there the filter is capped (48² samples).
    pub fn from_latlong(map: &LatLongMap, projection: DiscProjection, size: u32) -> Result<DiscMap> {
        let to_dir = |a: f64, b: f64| projection.uv_to_dir((a + 1.0) * 0.5, (b + 1.0) * 0.5);
        let data = filter_disc_image(map, size, false, &to_dir, &|r| projection.jacobian(r))?;
        Ok(DiscMap { projection, size, data })
    }

    /// Direction of texel (i, j)'s centre, `None` outside the disc.
    pub fn texel_dir(&self, i: u32, j: u32) -> Option<DVec3> {
        let c = |k: u32| (k as f64 + 0.5) / self.size as f64;
        self.projection.uv_to_dir(c(i), c(j))
    }

    /// Exact solid angle of texel (i, j)'s part inside the disc.
    pub fn texel_solid_angle(&self, i: u32, j: u32) -> f64 {
        disc_texel_solid_angle(self.size, i, j, &|r| self.projection.g(r))
    }

    /// The map as a plain 2D image, e.g. for writing as EXR.
    pub fn to_image(&self) -> LatLongMap {
        image(self.size, self.size, self.data.clone())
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

/// Supersamples per axis for a target texel spanning `texel_angle` radians
/// over a source whose texels span `src_angle`: samples at most a third of
/// a source texel apart, at least 2 and at most 48 per axis.
fn samples_per_axis(texel_angle: f64, src_angle: f64) -> u32 {
    let k = (3.0 * texel_angle / src_angle).ceil();
    if k.is_finite() {
        (k as u32).clamp(2, 48)
    } else {
        2
    }
}

/// Mean of `src` over one texel: k×k midpoints of the parameter rectangle
/// [x0, x0 + dx] × [y0, y0 + dy], each weighted by the area element that
/// `to_dir` returns with the direction (`None`: not in the footprint). So
/// Σ w L/Σ w → (1/Ω)∫ L dω. Accumulates in f64; no sample gives black.
fn filter_texel(
    (x0, y0): (f64, f64),
    (dx, dy): (f64, f64),
    k: u32,
    to_dir: &dyn Fn(f64, f64) -> Option<(DVec3, f64)>,
    src: &dyn Fn(DVec3) -> [f32; 3],
) -> [f32; 3] {
    let (mut acc, mut wsum) = ([0.0f64; 3], 0.0);
    let (hx, hy) = (dx / k as f64, dy / k as f64);
    for sy in 0..k {
        for sx in 0..k {
            let Some((d, w)) = to_dir(x0 + (sx as f64 + 0.5) * hx, y0 + (sy as f64 + 0.5) * hy) else {
                continue;
            };
            let l = src(d);
            for c in 0..3 {
                acc[c] += w * l[c] as f64;
            }
            wsum += w;
        }
    }
    if wsum > 0.0 {
        acc.map(|a| (a / wsum) as f32)
    } else {
        [0.0; 3]
    }
}

/// A `width × width/2` lat-long map filtered from `src` (texels of about
/// `src_angle` radians); dω/du dv = 2π² sin(πv).
fn to_latlong_with(width: u32, src_angle: f64, src: &(dyn Fn(DVec3) -> [f32; 3] + Sync)) -> Result<LatLongMap> {
    if !(2..=2 * MAX_SIZE).contains(&width) {
        return Err(ConfigError::invalid("width", format!("{width} must be in 2..={}", 2 * MAX_SIZE)).into());
    }
    let (w, h) = (width as usize, width as usize / 2);
    let (du, dv) = (1.0 / w as f64, 1.0 / h as f64);
    let k = samples_per_axis(PI * dv, src_angle);
    let to_dir = |u: f64, v: f64| Some((latlong_uv_to_dir(u, v), (PI * v).sin()));
    let data = (0..w * h)
        .into_par_iter()
        .map(|t| filter_texel(((t % w) as f64 * du, (t / w) as f64 * dv), (du, dv), k, &to_dir, src))
        .collect();
    Ok(image(width, h as u32, data))
}

/// Bilinear interpolation at (x, y) in texel units (centres at integers).
fn bilinear(x: f64, y: f64, fetch: impl Fn(i64, i64) -> [f32; 3]) -> [f32; 3] {
    let (x0, y0) = (x.floor(), y.floor());
    let (fx, fy) = (x - x0, y - y0);
    let (i, j) = (x0 as i64, y0 as i64);
    let (p00, p10, p01, p11) = (fetch(i, j), fetch(i + 1, j), fetch(i, j + 1), fetch(i + 1, j + 1));
    std::array::from_fn(|c| {
        let top = p00[c] as f64 * (1.0 - fx) + p10[c] as f64 * fx;
        let bot = p01[c] as f64 * (1.0 - fx) + p11[c] as f64 * fx;
        (top * (1.0 - fy) + bot * fy) as f32
    })
}

/// A plain 2D image (lat-long maps double as images, e.g. for EXR).
fn image(width: u32, height: u32, data: Vec<[f32; 3]>) -> LatLongMap {
    LatLongMap { width, height, data }
}

/// Checks a lat-long map's shape.
pub(crate) fn check_latlong(map: &LatLongMap) -> Result<()> {
    if map.width == 0 || map.height == 0 || map.data.len() != map.width as usize * map.height as usize {
        return Err(Error::bad_input(
            "<lat-long map>",
            format!("{} × {} map holds {} texels", map.width, map.height, map.data.len()),
        ));
    }
    Ok(())
}

/// Checks a texels-per-side parameter.
pub(crate) fn check_size(size: u32, key: &str) -> Result<()> {
    if !(1..=MAX_SIZE).contains(&size) {
        return Err(ConfigError::invalid(key, format!("{size} texels must be in 1..={MAX_SIZE}")).into());
    }
    Ok(())
}

#[cfg(test)]
#[path = "formats_tests.rs"]
pub(crate) mod tests;
