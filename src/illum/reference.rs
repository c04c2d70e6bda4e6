//! The exact brute-force irradiance reference: E(n) = Σ_texels L(ω)
//! max(0, n·ω) Δω over every texel of a lat-long map (Δω the texel's exact
//! solid angle, ω its centre direction). O(texels) per normal, so large maps
//! are first box-filtered with solid-angle weights ([`downsample`]), which
//! keeps Σ L Δω exactly. Used by the tests and by `prefilter --reference`.

use glam::DVec3;
use rayon::prelude::*;

use crate::envmap::{latlong_uv_to_dir, texel_center_uv, LatLongMap};

/// Directions and solid angles of every texel (row-major).
fn texels(map: &LatLongMap) -> Vec<(DVec3, f64)> {
    (0..map.height)
        .flat_map(|j| {
            let dw = map.texel_solid_angle(j);
            (0..map.width).map(move |i| {
                let (u, v) = texel_center_uv(i, j, map.width, map.height);
                (latlong_uv_to_dir(u, v), dw)
            })
        })
        .collect()
}

/// Irradiance at normal `n`, exactly over the texels.
pub fn irradiance(map: &LatLongMap, n: DVec3) -> [f64; 3] {
    irradiance_with(&texels(map), map, n)
}

fn irradiance_with(t: &[(DVec3, f64)], map: &LatLongMap, n: DVec3) -> [f64; 3] {
    let mut e = [0.0f64; 3];
    for ((d, dw), px) in t.iter().zip(&map.data) {
        let c = n.dot(*d);
        if c > 0.0 {
            let k = c * dw;
            for ch in 0..3 {
                e[ch] += px[ch] as f64 * k;
            }
        }
    }
    e
}

/// Box-filters by an integer `factor` in both axes, weighting each texel by
/// its solid angle, so the map's Σ L Δω is unchanged.
pub fn downsample(map: &LatLongMap, factor: u32) -> LatLongMap {
    let f = factor.max(1);
    let (w, h) = (map.width / f, map.height / f);
    let mut data = vec![[0f32; 3]; (w * h) as usize];
    for jo in 0..h {
        let mut wsum = 0.0;
        let mut acc = vec![[0f64; 3]; w as usize];
        for dj in 0..f {
            let j = jo * f + dj;
            let dw = map.texel_solid_angle(j);
            wsum += dw * f as f64;
            for io in 0..w {
                for di in 0..f {
                    let p = map.data[(j * map.width + io * f + di) as usize];
                    for c in 0..3 {
                        acc[io as usize][c] += p[c] as f64 * dw;
                    }
                }
            }
        }
        for io in 0..w as usize {
            for c in 0..3 {
                data[jo as usize * w as usize + io][c] = (acc[io][c] / wsum) as f32;
            }
        }
    }
    LatLongMap {
        width: w,
        height: h,
        data,
    }
}

/// The brute-force diffuse map E(n)/π on a `width × height` lat-long grid of
/// normals, from `map` (downsample it first when it is large).
pub fn diffuse_map(map: &LatLongMap, width: u32, height: u32) -> LatLongMap {
    let t = texels(map);
    let data = (0..width * height)
        .into_par_iter()
        .map(|k| {
            let (u, v) = texel_center_uv(k % width, k / width, width, height);
            let e = irradiance_with(&t, map, latlong_uv_to_dir(u, v));
            let pi = std::f64::consts::PI;
            [(e[0] / pi) as f32, (e[1] / pi) as f32, (e[2] / pi) as f32]
        })
        .collect();
    LatLongMap { width, height, data }
}

/// Normalised RMS error of `approx` against `reference` (same size), over
/// all channels, weighted by solid angle: √(Σ Δω (a − r)²) / √(Σ Δω r²).
pub fn nrmse(approx: &LatLongMap, reference: &LatLongMap) -> f64 {
    let (mut num, mut den) = (0.0, 0.0);
    for j in 0..reference.height {
        let dw = reference.texel_solid_angle(j);
        for i in 0..reference.width {
            let k = (j * reference.width + i) as usize;
            for c in 0..3 {
                let (a, r) = (approx.data[k][c] as f64, reference.data[k][c] as f64);
                num += dw * (a - r).powi(2);
                den += dw * r * r;
            }
        }
    }
    (num / den.max(1e-300)).sqrt()
}
