//! Evaluating a model as the file it writes: E/π at a lat-long grid's
//! texel centres from SH plus the lights' own texels (or a direct grid),
//! and the figures of that grid as the renderer reads it back.

use glam::DVec3;
use rayon::prelude::*;

use crate::envmap::LatLongMap;
use crate::illum::accuracy::{at_normals, figures, Figures};
use crate::illum::lights::{irradiance_from_emitters, Emitter};
use crate::illum::sh::ShCoeffs;

/// E/π at unit normal `n`: the direct grid read bilinearly if there is one,
/// else SH irradiance plus the emitters', unclamped.
pub fn model_value(sh: &ShCoeffs, emitters: &[Emitter], direct: Option<&LatLongMap>, n: DVec3) -> [f32; 3] {
    if let Some(d) = direct {
        return d.sample(n);
    }
    let mut e = sh.irradiance(n);
    let l = irradiance_from_emitters(emitters, n);
    for c in 0..3 {
        e[c] += l[c];
    }
    e.map(|v| (v / std::f64::consts::PI) as f32)
}

/// E/π on a `w × h` lat-long grid of normals from SH plus the lights given
/// by their texels (unclamped, so tests can see ringing).
pub fn diffuse_from(sh: &ShCoeffs, emitters: &[Emitter], w: u32, h: u32) -> LatLongMap {
    // The SH part on the whole grid at once (separable), the lights per texel.
    let e = sh.irradiance_grid(w, h);
    LatLongMap::from_texels(w, h, |t| {
        let l = irradiance_from_emitters(emitters, t.dir);
        std::array::from_fn(|c| ((e[t.k][c] + l[c]) / std::f64::consts::PI) as f32)
    })
}

/// The lowest irradiance E (not E/π) over a `w × h` grid of normals from SH
/// plus emitters, before any clamp.
pub fn min_irradiance(sh: &ShCoeffs, emitters: &[Emitter], w: u32, h: u32) -> f64 {
    let d = diffuse_from(sh, emitters, w, h);
    d.pixels
        .iter()
        .flat_map(|p| p.iter().map(|v| *v as f64))
        .fold(f64::INFINITY, f64::min)
        * std::f64::consts::PI
}

/// The texels (row-major indices) of a `w × h` lat-long map that
/// [`LatLongMap::sample`] reads for direction `d`: the same arithmetic.
fn taps(w: u32, h: u32, d: DVec3) -> [usize; 4] {
    let (u, v) = crate::envmap::dir_to_latlong_uv(d);
    let (wf, hf) = (w as f64, h as f64);
    let x = u * wf - 0.5;
    let y = (v * hf - 0.5).clamp(0.0, hf - 1.0);
    let (x0, y0) = (x.floor(), y.floor());
    let wrap = |i: f64| i.rem_euclid(wf) as usize;
    let (xa, xb) = (wrap(x0), wrap(x0 + 1.0));
    let (ya, yb) = (y0 as usize, (y0 as usize + 1).min(h as usize - 1));
    let w = w as usize;
    [ya * w + xa, ya * w + xb, yb * w + xa, yb * w + xb]
}

/// The figures ([`crate::illum::accuracy`]) of the `size × size/2` diffuse
/// map of `model` (E/π at each texel's centre, negative values clamped to 0
/// as written), read back bilinearly at the texel centres of `truth`'s grid
/// of normals, against `truth`. Only the texels those reads touch are
/// evaluated, so a 1024-wide map costs no more than a 128-wide one.
pub fn file_figures(model: &(dyn Fn(DVec3) -> [f32; 3] + Sync), size: u32, truth: &LatLongMap) -> Figures {
    let (w, h) = (size, size / 2);
    if w < 2 || h < 1 {
        return Figures::FAILED;
    }
    let mut file = LatLongMap::new(w, h, vec![[0.0; 3]; (w * h) as usize]);
    let mut need: Vec<usize> = truth
        .texels()
        .par_map(|t| taps(w, h, t.dir))
        .into_iter()
        .flatten()
        .collect();
    need.sort_unstable();
    need.dedup();
    let values: Vec<[f32; 3]> = {
        let texels = file.texels();
        need.par_iter()
            .map(|&k| model(texels.at(k).dir).map(|v| v.max(0.0)))
            .collect()
    };
    for (&k, v) in need.iter().zip(values) {
        file.pixels[k] = v;
    }
    figures(&at_normals(&file, truth.width, truth.height), truth)
}
