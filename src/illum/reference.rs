//! The exact brute-force irradiance reference: E(n) = Σ_texels L(ω)
//! max(0, n·ω) Δω over every texel of a lat-long map (Δω the texel's exact
//! solid angle, ω its centre direction). O(texels) per normal, so large maps
//! are first box-filtered with solid-angle weights ([`downsample`]), which
//! keeps Σ L Δω exactly. Used by the tests and by `prefilter --reference`.

use glam::DVec3;
use rayon::prelude::*;

use crate::envmap::{latlong_uv_to_dir, texel_center_uv, LatLongMap};

/// Every texel as structure-of-arrays: centre direction (x, y, z) and
/// L_c·Δω per channel (row-major), so that the sum over texels vectorises.
struct Texels {
    x: Vec<f64>,
    y: Vec<f64>,
    z: Vec<f64>,
    l: [Vec<f64>; 3],
}

fn texels(map: &LatLongMap) -> Texels {
    let n = map.data.len();
    let mut t = Texels {
        x: Vec::with_capacity(n),
        y: Vec::with_capacity(n),
        z: Vec::with_capacity(n),
        l: Default::default(),
    };
    for j in 0..map.height {
        let dw = map.texel_solid_angle(j);
        for i in 0..map.width {
            let (u, v) = texel_center_uv(i, j, map.width, map.height);
            let d = latlong_uv_to_dir(u, v);
            t.x.push(d.x);
            t.y.push(d.y);
            t.z.push(d.z);
            let px = map.data[(j * map.width + i) as usize];
            for c in 0..3 {
                t.l[c].push(px[c] as f64 * dw);
            }
        }
    }
    t
}

/// Irradiance at normal `n`, exactly over the texels.
pub fn irradiance(map: &LatLongMap, n: DVec3) -> [f64; 3] {
    irradiance_with(&texels(map), n)
}

/// Σ max(0, n·ω) L Δω, in four interleaved partial sums (a fixed order, so
/// results are deterministic, and one the compiler can vectorise).
fn irradiance_with(t: &Texels, n: DVec3) -> [f64; 3] {
    const W: usize = 4;
    let mut acc = [[0.0f64; W]; 3];
    let lanes = |v: &[f64]| -> [f64; W] { v.try_into().expect("chunks_exact(W)") };
    let rows =
        t.x.chunks_exact(W)
            .zip(t.y.chunks_exact(W))
            .zip(t.z.chunks_exact(W))
            .zip(t.l[0].chunks_exact(W))
            .zip(t.l[1].chunks_exact(W))
            .zip(t.l[2].chunks_exact(W));
    for (((((x, y), z), l0), l1), l2) in rows {
        let (x, y, z, l) = (lanes(x), lanes(y), lanes(z), [lanes(l0), lanes(l1), lanes(l2)]);
        for q in 0..W {
            let c = (n.x * x[q] + n.y * y[q] + n.z * z[q]).max(0.0);
            for ch in 0..3 {
                acc[ch][q] += c * l[ch][q];
            }
        }
    }
    let mut e = acc.map(|a| a.iter().sum::<f64>());
    for k in t.x.len() / W * W..t.x.len() {
        let c = (n.x * t.x[k] + n.y * t.y[k] + n.z * t.z[k]).max(0.0);
        for (ch, v) in e.iter_mut().enumerate() {
            *v += c * t.l[ch][k];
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
            let e = irradiance_with(&t, latlong_uv_to_dir(u, v));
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
