//! Prefiltered glossy maps: the environment convolved with the normalised
//! Phong lobe (Kautz, Vázquez, Heidrich & Seidel, "A unified approach to
//! prefiltered environment maps", EGWR 2000), indexed by the reflection
//! direction r (DESIGN.md, "Glossy map"):
//!
//! G(r) = ∫ L(ω) (s+1)/(2π) max(0, r·ω)^s dω.
//!
//! The lobe integrates to 1 over the sphere, since ∫ cos^s θ dω over the
//! hemisphere is 2π/(s+1), so a uniform environment L gives G = L.
//!
//! In: a lat-long map ([`glossy_latlong_brute`], the exact reference) or a
//! [`CubeMap`] ([`glossy_cube`], the fast path). Out: a lat-long map or a
//! cube map of G.
//!
//! **Reference.** G(r) = Σ_texels L(ω) (s+1)/(2π) max(0, r·ω)^s Δω over every
//! texel of the lat-long map (ω the centre, Δω the exact solid angle, both
//! from the map's walk, [`crate::envmap::Texels`]). Terms under 10⁻¹² of the
//! lobe's peak are skipped (a whole row at once when even its closest texel,
//! at the same azimuth as r, is that far). A large map is first box-filtered
//! with solid-angle weights (energy-preserving) to the coarsest power-of-two
//! reduction whose rows are still at most θ_h/8 apart (and at least 128
//! rows), θ_h = acos(0.5^{1/s}) being the lobe's half-width at half maximum.
//!
//! **Fast path.** A mip pyramid of the cube (2×2 boxes weighted by the exact
//! texel solid angles, so every level keeps Σ L Ω). For each output texel,
//! the lobe is summed over the texels of the coarsest level whose texels
//! (2/M rad at a face centre, the largest) still fit
//! [`TEXELS_PER_HALF_WIDTH`] times into θ_h, and only over texels within the
//! lobe's support, where cos^s > [`SUPPORT_CUTOFF`] (cos θ > 10^{−3/s}),
//! found per face from a bounding box of the support cone projected onto
//! the face. The sum is normalised by the discrete Σ cos^s Ω, so a uniform
//! environment gives L exactly and the cut-off tail (≈ 0.1% of the lobe)
//! costs no energy.
//!
//! Each texel's lobe weight is taken at its energy centroid, which keeps the
//! texel's first moment: a light smaller than a coarse texel stays where it
//! is instead of moving to the texel's centre (a 1.5° light at s = 1, on
//! the 8² level: 5.1% nrmse with texel centres, 0.22% with centroids). What
//! remains is the box blur of a level's texels, width α: the lobe's
//! variance, ≈ 1/s, grows by about α²/12, 1.3% at α = θ_h/3. Measured
//! against the reference (32² output, 128² input): at most 0.6% nrmse with 2
//! texels per half-width, 0.24% with 3 or 4, and 3 is up to 3× faster than
//! 4. A lobe narrower than the finest level's texels is limited by the
//! input cube's resolution; where no texel centre falls in the support, the
//! output is the input's bilinear lookup.

use std::borrow::Cow;
use std::f64::consts::{PI, TAU};

use glam::DVec3;
use rayon::prelude::*;

use super::formats::{check_latlong, check_size, cube_texel_solid_angle, cube_to_dir, face_coords, CubeMap, MAX_SIZE};
use crate::envmap::{downsample, LatLongMap, Texels};
use crate::error::{ConfigError, Result};

/// The filtering level's texels fit this many times into the lobe's
/// half-width at half maximum (accuracy against speed: see the module docs).
pub const TEXELS_PER_HALF_WIDTH: f64 = 3.0;

/// The lobe's support: where cos^s exceeds this fraction of its peak.
pub const SUPPORT_CUTOFF: f64 = 1e-3;

/// Half-width at half maximum of cos^s: θ_h = acos(0.5^{1/s}) (π/2 for s = 0).
pub fn lobe_half_width(exponent: f64) -> f64 {
    0.5f64.powf(1.0 / exponent).acos()
}

/// The normalised Phong lobe (s+1)/(2π)·max(0, cos)^s.
pub fn phong_lobe(exponent: f64, cos: f64) -> f64 {
    (exponent + 1.0) / TAU * cos.max(0.0).powf(exponent)
}

fn check_exponent(exponent: f64) -> Result<()> {
    if !(exponent >= 0.0 && exponent.is_finite()) {
        return Err(
            ConfigError::invalid("exponent", format!("Phong exponent {exponent} must be finite and ≥ 0")).into(),
        );
    }
    Ok(())
}

/// The reference keeps at least this many rows: the lobe's kink at the
/// horizon (s ≤ 1) needs them more than its width does.
const MIN_REFERENCE_ROWS: f64 = 128.0;

/// The map the reference sums over: `map` box-filtered by the largest power
/// of two that keeps its rows at most θ_h/8 apart and at least
/// [`MIN_REFERENCE_ROWS`] of them (module docs).
fn reference_source(map: &LatLongMap, exponent: f64) -> Cow<'_, LatLongMap> {
    let rows_needed = (8.0 * PI / lobe_half_width(exponent)).max(MIN_REFERENCE_ROWS);
    let mut f = 1;
    while map.width.is_multiple_of(2 * f)
        && map.height.is_multiple_of(2 * f)
        && (map.height / (2 * f)) as f64 >= rows_needed
    {
        f *= 2;
    }
    if f == 1 {
        Cow::Borrowed(map)
    } else {
        Cow::Owned(downsample(map, f))
    }
}

/// The exact glossy value at each reflection direction in `dirs`, summed
/// over every texel of `map` as it is (no downsampling; module docs).
pub fn glossy_brute(map: &LatLongMap, exponent: f64, dirs: &[DVec3]) -> Result<Vec<[f32; 3]>> {
    check_latlong(map)?;
    check_exponent(exponent)?;
    let texels = map.texels();
    Ok(dirs.par_iter().map(|&r| glossy_at(&texels, exponent, r)).collect())
}

/// G(r) = Σ_texels L (s+1)/(2π) max(0, r·ω)^s Δω over the walk's texels,
/// skipping terms (and whole rows) under 10⁻¹² of the lobe's peak.
fn glossy_at(texels: &Texels<'_>, exponent: f64, r: DVec3) -> [f32; 3] {
    let cut = if exponent > 0.0 {
        1e-12f64.powf(1.0 / exponent)
    } else {
        0.0
    };
    let norm = (exponent + 1.0) / TAU;
    let r = r.normalize_or(DVec3::Y);
    let theta_r = r.y.clamp(-1.0, 1.0).acos();
    let mut acc = [0.0f64; 3];
    for row in texels.rows() {
        if (theta_r - row.theta).cos() <= cut {
            continue;
        }
        let dw = row.solid_angle;
        for t in row.iter() {
            let c = r.dot(t.dir);
            if c > cut {
                let wt = c.powf(exponent) * dw;
                for ch in 0..3 {
                    acc[ch] += wt * t.value[ch] as f64;
                }
            }
        }
    }
    acc.map(|a| (a * norm) as f32)
}

/// The exact reference glossy map: a `width × width/2` lat-long map indexed
/// by the reflection direction (module docs).
pub fn glossy_latlong_brute(map: &LatLongMap, exponent: f64, width: u32) -> Result<LatLongMap> {
    check_latlong(map)?;
    check_exponent(exponent)?;
    if !(2..=2 * MAX_SIZE).contains(&width) {
        return Err(ConfigError::invalid("width", format!("{width} must be in 2..={}", 2 * MAX_SIZE)).into());
    }
    let source = reference_source(map, exponent);
    let texels = source.texels();
    Ok(LatLongMap::from_texels(width, width / 2, |t| {
        glossy_at(&texels, exponent, t.dir)
    }))
}

/// The cube's mip pyramid, finest first: each level halves the size by
/// 2×2 boxes weighted by the exact texel solid angles (so Σ L Ω is kept),
/// down to 1² or the first odd size.
pub fn mip_pyramid(env: &CubeMap) -> Vec<CubeMap> {
    let mut levels = vec![env.clone()];
    while let Some(c) = levels.last().filter(|c| c.size >= 2 && c.size.is_multiple_of(2)) {
        let (m, n) = (c.size, c.size / 2);
        let next = CubeMap::from_texels(n, |f, i, j| {
            let (mut acc, mut wsum) = ([0.0f64; 3], 0.0);
            for (ci, cj) in [
                (2 * i, 2 * j),
                (2 * i + 1, 2 * j),
                (2 * i, 2 * j + 1),
                (2 * i + 1, 2 * j + 1),
            ] {
                let o = cube_texel_solid_angle(m, ci, cj);
                let p = c.faces[f][(cj * m + ci) as usize];
                for ch in 0..3 {
                    acc[ch] += o * p[ch] as f64;
                }
                wsum += o;
            }
            acc.map(|a| (a / wsum) as f32)
        });
        levels.push(next);
    }
    levels
}

/// BT.709 luminance weights, for the texels' energy centroids.
use crate::envmap::LUMA_709 as LUMA;

/// One pyramid level: its texels' solid angles and representative
/// directions, the luminance-energy centroid of the finest texels under
/// each, normalize(Σ Y Ω ω) (the geometric centre where Y Ω sums to 0).
/// Evaluating the lobe there keeps each texel's first moment, so a light
/// much smaller than a coarse texel is not moved to the texel's centre.
struct Level<'a> {
    cube: &'a CubeMap,
    dirs: [Vec<DVec3>; 6],
    omega: Vec<f64>,
}

impl<'a> Level<'a> {
    fn new(cube: &'a CubeMap, finest: &CubeMap) -> Self {
        let (m, n) = (cube.size, finest.size);
        let p = n / m;
        let dirs = std::array::from_fn(|f| {
            let mut moment = vec![DVec3::ZERO; (m * m) as usize];
            for k in 0..n * n {
                let (i, j) = (k % n, k / n);
                let l = finest.faces[f][k as usize];
                let y = (0..3).map(|c| LUMA[c] * l[c] as f64).sum::<f64>().max(0.0);
                moment[((j / p) * m + i / p) as usize] +=
                    y * cube_texel_solid_angle(n, i, j) * finest.texel_dir(f, i, j);
            }
            let centre = |k: u32| cube.texel_dir(f, k % m, k / m);
            (0..m * m)
                .map(|k| moment[k as usize].try_normalize().unwrap_or_else(|| centre(k)))
                .collect()
        });
        let omega = (0..m * m).map(|k| cube_texel_solid_angle(m, k % m, k / m)).collect();
        Level { cube, dirs, omega }
    }
}

/// Texel index ranges (i0, i1, j0, j1), inclusive, of `face` in an M² level
/// that can hold directions within `theta` of `r`; `None` if none can.
fn face_window(face: usize, r: DVec3, theta: f64, m: u32) -> Option<(u32, u32, u32, u32)> {
    // A face's directions lie within acos(1/√3) of its axis.
    let corner = (1.0 / 3f64.sqrt()).acos();
    let beta = r.dot(cube_to_dir(face, 0.0, 0.0)).clamp(-1.0, 1.0).acos();
    if beta > corner + theta {
        return None;
    }
    if beta + theta >= 80f64.to_radians() {
        return Some((0, m - 1, 0, m - 1));
    }
    // The cone lies in front of the face plane: its projection is an
    // ellipse; bound it by 32 boundary points, padded for the chords.
    let (e1, e2) = r.any_orthonormal_pair();
    let (st, ct) = theta.sin_cos();
    let (mut lo, mut hi) = ([f64::MAX; 2], [f64::MIN; 2]);
    for k in 0..32 {
        let (sp, cp) = (k as f64 * TAU / 32.0).sin_cos();
        let (sc, tc, ma) = face_coords(face, ct * r + st * (cp * e1 + sp * e2));
        for (a, x) in [sc / ma, tc / ma].into_iter().enumerate() {
            lo[a] = lo[a].min(x);
            hi[a] = hi[a].max(x);
        }
    }
    let pad = 0.01 * (hi[0] - lo[0]).max(hi[1] - lo[1]) + 2.0 / m as f64;
    let idx = |x: f64| (((x + 1.0) * 0.5 * m as f64).floor().max(0.0) as u32).min(m - 1);
    let (i0, i1) = (idx(lo[0] - pad), idx(hi[0] + pad));
    let (j0, j1) = (idx(lo[1] - pad), idx(hi[1] + pad));
    (lo[0] - pad <= 1.0 && hi[0] + pad >= -1.0 && lo[1] - pad <= 1.0 && hi[1] + pad >= -1.0).then_some((i0, i1, j0, j1))
}

/// The glossy map of `env` for exponent s as a `size`² cube, by filtering
/// a level of the cube's mip pyramid (module docs), in parallel.
pub fn glossy_cube(env: &CubeMap, exponent: f64, size: u32) -> Result<CubeMap> {
    env.validate()?;
    check_exponent(exponent)?;
    check_size(size, "size")?;
    let pyramid = mip_pyramid(env);
    let want = 2.0 * TEXELS_PER_HALF_WIDTH / lobe_half_width(exponent);
    let pick = pyramid.iter().rposition(|c| c.size as f64 >= want).unwrap_or(0);
    let level = Level::new(&pyramid[pick], env);
    let c_min = if exponent > 0.0 {
        SUPPORT_CUTOFF.powf(1.0 / exponent)
    } else {
        0.0
    };
    let theta = c_min.acos();
    let m = level.cube.size;
    let out = CubeMap::from_texels(size, |f, i, j| {
        let s = |k: u32| 2.0 * (k as f64 + 0.5) / size as f64 - 1.0;
        let r = cube_to_dir(f, s(i), s(j));
        let (mut acc, mut wsum) = ([0.0f64; 3], 0.0);
        for face in 0..6 {
            let Some((i0, i1, j0, j1)) = face_window(face, r, theta, m) else {
                continue;
            };
            for tj in j0..=j1 {
                for ti in i0..=i1 {
                    let k = (tj * m + ti) as usize;
                    let c = r.dot(level.dirs[face][k]);
                    if c > c_min {
                        let w = c.powf(exponent) * level.omega[k];
                        let p = level.cube.faces[face][k];
                        for ch in 0..3 {
                            acc[ch] += w * p[ch] as f64;
                        }
                        wsum += w;
                    }
                }
            }
        }
        if wsum > 0.0 {
            acc.map(|a| (a / wsum) as f32)
        } else {
            env.sample(r)
        }
    });
    Ok(out)
}

#[cfg(test)]
mod tests;
