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

use std::f64::consts::PI;

use glam::DVec3;
use rayon::prelude::*;

use crate::envmap::{latlong_uv_to_dir, LatLongMap};
use crate::error::{ConfigError, Error, Result};
use crate::image::Image;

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
pub(crate) fn texel_center(size: u32, i: u32) -> f64 {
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
            Some(f) => Err(Error::invalid(
                "the cube map",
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
    pub fn cross(&self) -> Image<[f32; 3]> {
        let n = self.size;
        let mut img = image(4 * n, 3 * n, vec![[0.0; 3]; (12 * n * n) as usize]);
        for (face, &(cx, cy)) in CROSS_CELLS.iter().enumerate() {
            for j in 0..n {
                for i in 0..n {
                    let p = self.faces[face].get((j * n + i) as usize).copied().unwrap_or_default();
                    img.pixels[((cy * n + j) * 4 * n + cx * n + i) as usize] = p;
                }
            }
        }
        img
    }

    /// Reads a cube back from a horizontal-cross image ([`CubeMap::cross`]).
    pub fn from_cross(img: &Image<[f32; 3]>) -> Result<CubeMap> {
        let n = img.width / 4;
        if n == 0 || img.width != 4 * n || img.height != 3 * n || img.pixels.len() != (12 * n * n) as usize {
            return Err(Error::invalid(
                "the cube cross",
                format!("a cross is 4N × 3N texels, not {} × {}", img.width, img.height),
            ));
        }
        Ok(CubeMap::from_texels(n, |face, i, j| {
            let (cx, cy) = CROSS_CELLS[face];
            img.pixels[((cy * n + j) * 4 * n + cx * n + i) as usize]
        }))
    }
}

/// Supersamples per axis for a target texel spanning `texel_angle` radians
/// over a source whose texels span `src_angle`: samples at most a third of
/// a source texel apart, at least 2 and at most 48 per axis.
pub(crate) fn samples_per_axis(texel_angle: f64, src_angle: f64) -> u32 {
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
pub(crate) fn filter_texel(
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
pub(crate) fn to_latlong_with(
    width: u32,
    src_angle: f64,
    src: &(dyn Fn(DVec3) -> [f32; 3] + Sync),
) -> Result<LatLongMap> {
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
    Ok(LatLongMap(image(width, h as u32, data)))
}

/// Bilinear interpolation at (x, y) in texel units (centres at integers).
pub(crate) fn bilinear(x: f64, y: f64, fetch: impl Fn(i64, i64) -> [f32; 3]) -> [f32; 3] {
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

/// A plain 2D RGB image (a cross or a disc map laid out for writing).
pub(crate) fn image(width: u32, height: u32, pixels: Vec<[f32; 3]>) -> Image<[f32; 3]> {
    Image { width, height, pixels }
}

/// Checks a lat-long map's shape.
pub(crate) fn check_latlong(map: &LatLongMap) -> Result<()> {
    if map.width == 0 || map.height == 0 || map.pixels.len() != map.width as usize * map.height as usize {
        return Err(Error::invalid(
            "the lat-long map",
            format!("{} × {} map holds {} texels", map.width, map.height, map.pixels.len()),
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

pub use super::formats_disc::*;

#[cfg(test)]
pub(crate) mod tests;
