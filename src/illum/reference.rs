//! The exact brute-force irradiance reference: E(n) = Σ_texels L(ω)
//! max(0, n·ω) Δω over every texel of a lat-long map (Δω the texel's exact
//! solid angle, ω its centre direction, both from the map's walk,
//! [`Texels`]). O(texels) per normal, so large maps are first box-filtered
//! with solid-angle weights ([`crate::envmap::downsample`]), which keeps
//! Σ L Δω exactly. Used by the tests and by `prefilter --reference`.
//!
//! The budget's reference, [`diffuse_map_split`], box-filters only what is
//! smooth: texels brighter than [`BRIGHT`] × the mean luminance (a sun, a
//! lamp, a firefly) are summed at their own position and full resolution,
//! and only the rest is box-filtered to at most [`SMOOTH_WIDTH`] texels
//! wide. Box-filtering a sun moves its energy by up to half a coarse texel
//! (0.7° at 256 wide) and so moves its terminator: on `sunrise` the fully
//! box-filtered reference put the worst direction at 38.9% where the
//! full-resolution brute force puts it at 42.8%. Split, it agrees with the
//! full-resolution brute force (tested in `tests/integration/illum_budget.rs`).

use glam::DVec3;

use crate::envmap::{LatLongMap, Texels};

/// Every texel as structure-of-arrays: centre direction (x, y, z) and
/// L_c·Δω per channel (row-major), so that the sum over texels vectorises.
struct Soa {
    x: Vec<f64>,
    y: Vec<f64>,
    z: Vec<f64>,
    l: [Vec<f64>; 3],
}

impl Soa {
    fn new(texels: &Texels<'_>) -> Self {
        let n = texels.len();
        let mut t = Soa {
            x: Vec::with_capacity(n),
            y: Vec::with_capacity(n),
            z: Vec::with_capacity(n),
            l: Default::default(),
        };
        texels.for_each(|texel| {
            t.x.push(texel.dir.x);
            t.y.push(texel.dir.y);
            t.z.push(texel.dir.z);
            for c in 0..3 {
                t.l[c].push(texel.value[c] as f64 * texel.solid_angle);
            }
        });
        t
    }
}

/// Irradiance at normal `n`, exactly over the texels.
pub fn irradiance(map: &LatLongMap, n: DVec3) -> [f64; 3] {
    irradiance_with(&Soa::new(&map.texels()), n)
}

/// Σ max(0, n·ω) L Δω, in four interleaved partial sums (a fixed order, so
/// results are deterministic, and one the compiler can vectorise).
fn irradiance_with(t: &Soa, n: DVec3) -> [f64; 3] {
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

/// The brute-force diffuse map E(n)/π on a `width × height` lat-long grid of
/// normals, from `map` (downsample it first when it is large).
pub fn diffuse_map(map: &LatLongMap, width: u32, height: u32) -> LatLongMap {
    let t = Soa::new(&map.texels());
    LatLongMap::from_texels(width, height, |normal| {
        let e = irradiance_with(&t, normal.dir);
        let pi = std::f64::consts::PI;
        [(e[0] / pi) as f32, (e[1] / pi) as f32, (e[2] / pi) as f32]
    })
}

/// Texels brighter than this multiple of the mean luminance are summed at
/// full resolution by [`diffuse_map_split`].
pub const BRIGHT: f64 = 50.0;
/// At most this many bright texels are kept at full resolution (the
/// brightest; the rest are box-filtered with the smooth part).
pub const MAX_BRIGHT_TEXELS: usize = 1 << 16;
/// The smooth part of [`diffuse_map_split`] is box-filtered to at most this
/// width.
pub const SMOOTH_WIDTH: u32 = 256;

/// The power-of-two factor that box-filters `map` to at most `max_width`
/// wide (while both sides stay divisible).
pub fn box_factor(map: &LatLongMap, max_width: u32) -> u32 {
    let mut f = 1;
    while map.width / f > max_width && map.width.is_multiple_of(2 * f) && map.height.is_multiple_of(2 * f) {
        f *= 2;
    }
    f
}

/// The brute-force diffuse map E(n)/π on a `width × height` grid of normals
/// from the whole of `map`: the bright texels (> [`BRIGHT`] × the mean
/// luminance, at most [`MAX_BRIGHT_TEXELS`]) at full resolution, the rest
/// box-filtered to at most [`SMOOTH_WIDTH`] wide (module docs). Σ L Δω is
/// kept exactly. Non-finite channels count as 0.
pub fn diffuse_map_split(map: &LatLongMap, width: u32, height: u32) -> LatLongMap {
    let finite = |v: f32| if v.is_finite() { v } else { 0.0 };
    let mut rest = map.clone();
    for p in &mut rest.pixels {
        *p = p.map(finite);
    }
    let kept = bright_texels(&rest);
    for t in &kept {
        rest.pixels[t.k] = [0.0; 3];
    }
    let small = crate::envmap::downsample(&rest, box_factor(&rest, SMOOTH_WIDTH));
    let mut soa = Soa::new(&small.texels());
    for t in kept {
        soa.x.push(t.dir.x);
        soa.y.push(t.dir.y);
        soa.z.push(t.dir.z);
        for c in 0..3 {
            soa.l[c].push(t.value[c] as f64 * t.solid_angle);
        }
    }
    LatLongMap::from_texels(width, height, |normal| {
        let e = irradiance_with(&soa, normal.dir);
        let pi = std::f64::consts::PI;
        [(e[0] / pi) as f32, (e[1] / pi) as f32, (e[2] / pi) as f32]
    })
}

/// The texels of `map` brighter than [`BRIGHT`] × its mean luminance, at
/// most [`MAX_BRIGHT_TEXELS`] of the brightest, in walk order.
fn bright_texels(map: &LatLongMap) -> Vec<crate::envmap::Texel> {
    let texels = map.texels();
    let lum = |p: [f32; 3]| crate::envmap::luminance(p);
    let (mut total, mut area) = (0.0, 0.0);
    texels.for_each(|t| {
        total += lum(t.value) * t.solid_angle;
        area += t.solid_angle;
    });
    let cut = BRIGHT * total / area.max(1e-300);
    let mut bright: Vec<(f64, usize)> = Vec::new();
    if cut > 0.0 && cut.is_finite() {
        texels.for_each(|t| {
            let y = lum(t.value);
            if y > cut {
                bright.push((y, t.k));
            }
        });
    }
    bright.sort_by(|a, b| b.0.total_cmp(&a.0).then(a.1.cmp(&b.1)));
    bright.truncate(MAX_BRIGHT_TEXELS);
    bright.sort_by_key(|b| b.1);
    bright.iter().map(|&(_, k)| texels.at(k)).collect()
}

/// Normalised RMS error of `approx` against `reference` (same size), over
/// all channels, weighted by solid angle: √(Σ Δω (a − r)²) / √(Σ Δω r²).
pub fn nrmse(approx: &LatLongMap, reference: &LatLongMap) -> f64 {
    let (mut num, mut den) = (0.0, 0.0);
    reference.texels().for_each(|t| {
        let dw = t.solid_angle;
        for c in 0..3 {
            let (a, r) = (approx.pixels[t.k][c] as f64, t.value[c] as f64);
            num += dw * (a - r).powi(2);
            den += dw * r * r;
        }
    });
    (num / den.max(1e-300)).sqrt()
}
