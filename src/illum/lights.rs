//! Lights from a lat-long radiance map: Debevec's median cut (the whole map
//! as 2^k lights of equal energy) and the *dominant* lights (a sun, bright
//! windows), extracted and subtracted so the rest can go to SH.
//!
//! Quantities (DESIGN.md, "Lights file"): a [`Light`]'s `irradiance` is
//! Σ L·dω over its texels (map radiance × sr), `direction` points towards
//! it, `solid_angle` is Σ dω. Texel (i, j) has solid angle
//! dω_j = (2π/W)(cos θ_j − cos θ_{j+1}) ([`LatLongMap::texel_solid_angle`])
//! and direction ω_ij at its centre ([`texel_center_uv`], [`latlong_uv_to_dir`]).
//! Energy is luminance Y = 0.2126 R + 0.7152 G + 0.0722 B (ITU-R BT.709)
//! times dω. All sums are f64. Non-finite channels count as 0 everywhere and
//! are left untouched in the residual; a map whose `data` does not hold
//! W×H texels gives no lights (a warning is logged, nothing panics).

use std::f64::consts::{PI, TAU};
use std::path::PathBuf;

use glam::DVec3;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use crate::envmap::{latlong_uv_to_dir, texel_center_uv, LatLongMap};
use crate::error::{Error, Result};

/// BT.709 luminance weights.
use crate::envmap::LUMA_709 as LUMA;

/// One light of `lights.json`.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Light {
    /// Unit vector, world frame, pointing *towards* the light.
    pub direction: [f64; 3],
    /// RGB Σ L·dω over the light's texels (map radiance × sr). A white
    /// Lambertian surface facing the light reflects irradiance/π.
    pub irradiance: [f64; 3],
    /// Solid angle of the light's texels (sr).
    pub solid_angle: f64,
}

impl Light {
    /// Checks a light read from `path` (e.g. `lights.json`): finite values,
    /// a unit direction (to 1e-4), 0 ≤ solid angle ≤ 4π.
    pub fn validate(&self, path: impl Into<PathBuf>) -> Result<()> {
        let d = DVec3::from_array(self.direction);
        let finite = d.is_finite() && self.irradiance.iter().all(|x| x.is_finite());
        let detail = if !finite {
            "light has a non-finite direction or irradiance".to_string()
        } else if !((d.length() - 1.0).abs() <= 1e-4) {
            format!(
                "light direction {:?} is not a unit vector (length {})",
                self.direction,
                d.length()
            )
        } else if !(0.0..=4.0 * PI + 1e-9).contains(&self.solid_angle) {
            format!("light solid_angle {} sr is outside [0, 4π]", self.solid_angle)
        } else {
            return Ok(());
        };
        Err(Error::bad_input(path, detail))
    }
}

/// Reads `lights.json` (`{"lights": [...]}`), checking every light.
pub fn read_lights(path: &std::path::Path) -> Result<Vec<Light>> {
    #[derive(Deserialize)]
    struct File {
        lights: Vec<Light>,
    }
    let text = std::fs::read_to_string(path).map_err(|e| Error::io("reading the lights", path, e))?;
    let f: File = serde_json::from_str(&text)
        .map_err(|e| Error::bad_input(path, format!("not a lights file ({e}): expected {{\"lights\": [...]}}")))?;
    for l in &f.lights {
        l.validate(path)?;
    }
    Ok(f.lights)
}

/// `dir`'s `lights.json`, or no lights when it has none (the budget needed
/// none, or an older capture).
pub fn read_lights_in(dir: &std::path::Path) -> Result<Vec<Light>> {
    let path = dir.join("lights.json");
    if path.exists() {
        read_lights(&path)
    } else {
        Ok(Vec::new())
    }
}

/// What [`extract_dominant`] returns.
#[derive(Clone, Debug)]
pub struct Extraction {
    /// The dominant lights, in decreasing power (luminance of `irradiance`).
    pub lights: Vec<Light>,
    /// The map with the lights' excess over their background removed.
    pub residual: LatLongMap,
}

fn luminance(c: [f64; 3]) -> f64 {
    LUMA[0] * c[0] + LUMA[1] * c[1] + LUMA[2] * c[2]
}

/// A texel's radiance in f64, non-finite channels as 0.
fn texel(p: [f32; 3]) -> [f64; 3] {
    p.map(|x| if x.is_finite() { x as f64 } else { 0.0 })
}

fn texel_dir(i: usize, j: usize, map: &LatLongMap) -> DVec3 {
    let (u, v) = texel_center_uv(i as u32, j as u32, map.width, map.height);
    latlong_uv_to_dir(u, v)
}

/// W, H and dω per row, or None (logged) if `data` is not W×H texels.
fn map_shape(map: &LatLongMap, caller: &str) -> Option<(usize, usize, Vec<f64>)> {
    let (w, h) = (map.width as usize, map.height as usize);
    if w == 0 || h == 0 || w.checked_mul(h) != Some(map.data.len()) {
        tracing::warn!(
            "{caller}: lat-long map is {}x{} but holds {} texels; no lights",
            map.width,
            map.height,
            map.data.len()
        );
        return None;
    }
    Some((w, h, (0..map.height).map(|j| map.texel_solid_angle(j)).collect()))
}

/// A rectangle of texels, half-open: columns i0..i1, rows j0..j1.
#[derive(Clone, Copy, Debug)]
struct Region {
    i0: usize,
    i1: usize,
    j0: usize,
    j1: usize,
}

/// Summed-area table (Crow, "Summed-area tables for texture mapping",
/// SIGGRAPH 1984): s(i, j) = Σ_{i'<i, j'<j} e, so any rectangle's sum is
/// four lookups.
struct Sat {
    stride: usize,
    s: Vec<f64>,
}

impl Sat {
    fn new(e: &[f64], w: usize, h: usize) -> Self {
        let stride = w + 1;
        let mut s = vec![0.0; stride * (h + 1)];
        for j in 0..h {
            let mut row = 0.0;
            for i in 0..w {
                row += e[j * w + i];
                s[(j + 1) * stride + i + 1] = s[j * stride + i + 1] + row;
            }
        }
        Sat { stride, s }
    }

    fn sum(&self, r: &Region) -> f64 {
        let at = |i: usize, j: usize| self.s[j * self.stride + i];
        at(r.i1, r.j1) - at(r.i0, r.j1) - at(r.i1, r.j0) + at(r.i0, r.j0)
    }
}

/// Cuts `r` across its longer side in angle, at the texel boundary that
/// best halves its energy. Width is Δφ·cos(latitude of the region's centre)
/// = Δφ·sin θ_c, height Δθ (Debevec 2005 uses the same cos-latitude
/// correction). None for a single texel.
fn split(r: Region, sat: &Sat, w: usize, h: usize) -> Option<(Region, Region)> {
    let (nw, nh) = (r.i1 - r.i0, r.j1 - r.j0);
    if nw * nh <= 1 {
        return None;
    }
    let theta_c = (r.j0 + r.j1) as f64 * 0.5 * PI / h as f64;
    let ang_w = nw as f64 * TAU / w as f64 * theta_c.sin();
    let ang_h = nh as f64 * PI / h as f64;
    let cut_u = nh == 1 || (nw > 1 && ang_w > ang_h);
    let (lo, hi) = if cut_u { (r.i0, r.i1) } else { (r.j0, r.j1) };
    let part = |k: usize| {
        if cut_u {
            Region { i1: k, ..r }
        } else {
            Region { j1: k, ..r }
        }
    };
    let before = |k: usize| sat.sum(&part(k));
    let half = 0.5 * sat.sum(&r);
    let k = if !(half > 0.0) {
        (lo + hi) / 2
    } else {
        // Smallest k in lo+1..=hi-1 with energy(lo..k) ≥ half (the
        // cumulative energy is non-decreasing), then the nearer of k−1, k.
        let (mut a, mut b) = (lo + 1, hi - 1);
        while a < b {
            let m = (a + b) / 2;
            if before(m) >= half {
                b = m;
            } else {
                a = m + 1;
            }
        }
        if a > lo + 1 && half - before(a - 1) <= before(a) - half {
            a - 1
        } else {
            a
        }
    };
    Some(if cut_u {
        (Region { i1: k, ..r }, Region { i0: k, ..r })
    } else {
        (Region { j1: k, ..r }, Region { j0: k, ..r })
    })
}

/// The light of a median-cut region: irradiance Σ L dω, solid angle Σ dω,
/// direction the normalised energy-weighted mean Σ Y dω ω / |Σ Y dω ω| (the
/// region's centre if that vanishes). None if it carries nothing.
fn region_light(map: &LatLongMap, r: &Region, sa_row: &[f64]) -> Option<Light> {
    let w = map.width as usize;
    let (mut irr, mut cen, mut sa) = ([0.0; 3], DVec3::ZERO, 0.0);
    for j in r.j0..r.j1 {
        let dw = sa_row[j];
        for i in r.i0..r.i1 {
            let l = texel(map.data[j * w + i]);
            sa += dw;
            for c in 0..3 {
                irr[c] += l[c] * dw;
            }
            let e = luminance(l).max(0.0) * dw;
            if e > 0.0 {
                cen += texel_dir(i, j, map) * e;
            }
        }
    }
    if irr == [0.0; 3] {
        return None;
    }
    let direction = match cen.try_normalize() {
        Some(d) => d,
        None => latlong_uv_to_dir(
            (r.i0 + r.i1) as f64 * 0.5 / map.width as f64,
            (r.j0 + r.j1) as f64 * 0.5 / map.height as f64,
        ),
    };
    Some(Light {
        direction: direction.to_array(),
        irradiance: irr,
        solid_angle: sa,
    })
}

/// Median-cut light sampling (P. Debevec, "A Median Cut Algorithm for Light
/// Probe Sampling", SIGGRAPH 2005 poster / USC ICT tech report).
///
/// The energy e_ij = max(0, Y_ij)·dω_j goes into a summed-area table. Starting
/// from the whole map, every region is cut across its longer side (in angle,
/// see `split`) where the energy on either side is as equal as a texel
/// boundary allows; after k = ⌈log₂ n_lights⌉ rounds there are 2^k regions of
/// about equal energy, each a light at its energy centroid carrying its
/// Σ L·dω. The regions tile the map, so Σ lights' irradiance = Σ_map L·dω.
///
/// Fewer than 2^k lights come back when a region shrinks to one texel (it is
/// not cut further) and because regions that carry exactly nothing are left
/// out. `n_lights == 0` gives none. Lights are in region order, not sorted.
pub fn median_cut(map: &LatLongMap, n_lights: usize) -> Vec<Light> {
    let Some((w, h, sa_row)) = map_shape(map, "median_cut") else {
        return Vec::new();
    };
    if n_lights == 0 {
        return Vec::new();
    }
    let energy: Vec<f64> = map
        .data
        .par_iter()
        .enumerate()
        .map(|(k, &p)| luminance(texel(p)).max(0.0) * sa_row[k / w])
        .collect();
    let sat = Sat::new(&energy, w, h);
    let levels = n_lights
        .checked_next_power_of_two()
        .map_or(usize::BITS, |p| p.trailing_zeros());
    let mut regions = vec![Region {
        i0: 0,
        i1: w,
        j0: 0,
        j1: h,
    }];
    for _ in 0..levels {
        let mut next = Vec::with_capacity(2 * regions.len());
        for &r in &regions {
            match split(r, &sat, w, h) {
                Some((a, b)) => next.extend([a, b]),
                None => next.push(r),
            }
        }
        if next.len() == regions.len() {
            break;
        }
        regions = next;
    }
    regions
        .par_iter()
        .filter_map(|r| region_light(map, r, &sa_row))
        .collect()
}

/// Calls `f` on the 8 neighbours of texel k, wrapping in u (longitude is
/// periodic), not across the poles.
fn for_each_neighbour(k: usize, w: usize, h: usize, mut f: impl FnMut(usize)) {
    let (i, j) = (k % w, k / w);
    for jj in j.saturating_sub(1)..=(j + 1).min(h - 1) {
        for di in [w - 1, 0, 1] {
            let ii = (i + di) % w;
            if (ii, jj) != (i, j) {
                f(jj * w + ii);
            }
        }
    }
}

/// Median of the finite values (mean of the middle two for an even count);
/// 0 for none.
fn median(mut v: Vec<f64>) -> f64 {
    v.retain(|x| x.is_finite());
    if v.is_empty() {
        return 0.0;
    }
    v.sort_unstable_by(f64::total_cmp);
    let m = v.len() / 2;
    if v.len() % 2 == 1 {
        v[m]
    } else {
        0.5 * (v[m - 1] + v[m])
    }
}

/// Builds the light of one bright component; returns it with its power
/// (luminance of irradiance) and the residual texels to write.
fn component_light(
    map: &LatLongMap,
    members: &[usize],
    label: &[usize],
    sa_row: &[f64],
) -> (f64, Light, Vec<(usize, [f32; 3])>) {
    let (w, h) = (map.width as usize, map.height as usize);
    // The 1-texel ring: neighbours outside the component. A bright
    // neighbour would belong to this component, so the ring is label 0.
    let mut ring = Vec::new();
    for &k in members {
        for_each_neighbour(k, w, h, |n| {
            if label[n] == 0 {
                ring.push(n);
            }
        });
    }
    ring.sort_unstable();
    ring.dedup();
    let bg: [f64; 3] = std::array::from_fn(|c| median(ring.iter().map(|&n| map.data[n][c] as f64).collect()));
    let (mut irr, mut cen, mut sa) = ([0.0; 3], DVec3::ZERO, 0.0);
    let (mut best, mut best_dir) = (-1.0, DVec3::Y);
    let mut updates = Vec::with_capacity(members.len());
    for &k in members {
        let (i, j) = (k % w, k / w);
        let dw = sa_row[j];
        sa += dw;
        let l = map.data[k];
        let (mut r, mut sub) = (l, [0.0f64; 3]);
        for c in 0..3 {
            let lc = l[c] as f64;
            if lc.is_finite() {
                // s = clamp(L − bg, 0, max(L, 0)): never brighten the
                // residual, never push it below 0. The light gets what the
                // f32 residual actually lost, L − r, so energy balances exactly.
                let s = (lc - bg[c]).max(0.0).min(lc.max(0.0));
                r[c] = (lc - s) as f32;
                sub[c] = lc - r[c] as f64;
            }
        }
        let e = luminance(sub) * dw;
        let d = texel_dir(i, j, map);
        for c in 0..3 {
            irr[c] += sub[c] * dw;
        }
        cen += d * e;
        if e > best {
            (best, best_dir) = (e, d);
        }
        updates.push((k, r));
    }
    let direction = cen.try_normalize().unwrap_or(best_dir);
    (
        luminance(irr),
        Light {
            direction: direction.to_array(),
            irradiance: irr,
            solid_angle: sa,
        },
        updates,
    )
}

/// The dominant lights of `map` and the map without them.
///
/// 1. A texel is bright if Y > `threshold` × Ȳ, Ȳ = Σ Y dω / Σ dω the
///    solid-angle-weighted mean luminance.
/// 2. Bright texels are grouped into 8-connected components, wrapping in u
///    (not across the poles).
/// 3. Each component's background b is the per-channel median radiance of
///    the ring of texels just outside it (1 texel wide, wrapping in u); 0 if
///    the component has no ring (it covers the map).
/// 4. The subtracted amount is s = clamp(L − b, 0, max(L, 0)) per channel:
///    the excess over the background, clamped so the residual L − s stays in
///    [0, L] (a channel below its background keeps its value). For a sun on
///    a sky, L ≥ b everywhere and s = L − b exactly.
/// 5. Light: irradiance Σ s·dω, direction the normalised Σ Y(s)·dω·ω (the
///    energy centroid of the excess), solid angle the component's Σ dω.
///    Lights carrying nothing are dropped; the `max_lights` most powerful
///    (by luminance of irradiance) are kept, in decreasing power, and only
///    they are subtracted. Σ residual·dω + Σ irradiance = Σ map·dω.
///
/// Anti-aliased edges of a light that fall below the threshold stay in the
/// residual. No lights (residual = input) if `max_lights` is 0, `threshold`
/// is not finite and > 0, or the map's mean luminance is not > 0.
pub fn extract_dominant(map: &LatLongMap, max_lights: usize, threshold: f64) -> Extraction {
    let mut residual = map.clone();
    let Some((w, h, sa_row)) = map_shape(map, "extract_dominant") else {
        return Extraction {
            lights: Vec::new(),
            residual,
        };
    };
    if max_lights == 0 || !(threshold.is_finite() && threshold > 0.0) {
        return Extraction {
            lights: Vec::new(),
            residual,
        };
    }
    let lum: Vec<f64> = map.data.par_iter().map(|&p| luminance(texel(p))).collect();
    let total: f64 = lum.par_iter().enumerate().map(|(k, y)| y * sa_row[k / w]).sum();
    let mean = total / (sa_row.iter().sum::<f64>() * w as f64);
    if !(mean > 0.0) {
        return Extraction {
            lights: Vec::new(),
            residual,
        };
    }
    let cut = threshold * mean;
    // Label components by depth-first flood fill; label 0 = not bright.
    let mut label = vec![0usize; w * h];
    let mut comps: Vec<Vec<usize>> = Vec::new();
    let mut stack = Vec::new();
    for start in 0..w * h {
        if !(lum[start] > cut) || label[start] != 0 {
            continue;
        }
        let id = comps.len() + 1;
        let mut members = Vec::new();
        label[start] = id;
        stack.push(start);
        while let Some(k) = stack.pop() {
            members.push(k);
            for_each_neighbour(k, w, h, |n| {
                if label[n] == 0 && lum[n] > cut {
                    label[n] = id;
                    stack.push(n);
                }
            });
        }
        comps.push(members);
    }
    let mut found: Vec<_> = comps
        .par_iter()
        .map(|m| component_light(map, m, &label, &sa_row))
        .filter(|(_, l, _)| l.irradiance != [0.0; 3])
        .collect();
    found.sort_by(|a, b| b.0.total_cmp(&a.0));
    found.truncate(max_lights);
    let mut lights = Vec::with_capacity(found.len());
    for (_, light, updates) in found {
        for (k, r) in updates {
            residual.data[k] = r;
        }
        lights.push(light);
    }
    Extraction { lights, residual }
}

/// Irradiance at a surface with unit normal n from `lights`, each taken as a
/// point at its direction ω: E = Σ irradiance × max(0, n·ω).
///
/// Accuracy. Where all of a light's texels are above the horizon of n the
/// clamp is inactive and the exact E = Σ L max(0, n·ω') dω' = n·Σ L ω' dω'
/// is linear in n; the point model replaces the vector Σ L ω' dω' by
/// (Σ L dω') ω̂, so it is high by the factor 1/|mean direction|, the same at
/// every such normal. For a uniform disc (spherical cap) of angular radius
/// α and solid angle Ω = 2π(1 − cos α), that holds for n·ω ≥ sin α and
/// n·∫ω' dω' = (n·ω) π sin²α = Ω (n·ω)(1 − Ω/4π): the point model is exact
/// to a relative Ω/(4π) (2e-5 for a 0.5° sun, 7e-4 for a 3° disc), not
/// exactly exact. Near the horizon (|n·ω| < sin α) part of the disc is below
/// it and the clamp matters: the true E is larger than this, and still > 0
/// for n·ω ≤ 0 where this gives 0 (at n·ω = 0 the truth is about
/// 2α/(3π) × irradiance for a small disc). Large lights (median-cut regions)
/// have a wide such band and a shorter mean direction.
pub fn irradiance_from_lights(lights: &[Light], normal: DVec3) -> [f64; 3] {
    let mut e = [0.0; 3];
    for l in lights {
        let c = normal.dot(DVec3::from_array(l.direction)).max(0.0);
        for k in 0..3 {
            e[k] += l.irradiance[k] * c;
        }
    }
    e
}

#[cfg(test)]
#[path = "lights_tests.rs"]
mod tests;
