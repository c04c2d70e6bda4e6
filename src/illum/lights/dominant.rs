//! The dominant lights of a lat-long map (a sun, bright windows): connected
//! regions above a multiple of the mean luminance, each taken out as what
//! it carries above the median of the ring around it, so the residual can
//! go to SH.
//!
//! In: a lat-long radiance map, at most how many lights, the threshold. Out:
//! an [`Extraction`], the lights in decreasing power and the residual map,
//! with Σ residual·dω + Σ irradiance = Σ map·dω. Components are 8-connected
//! (wrapping in u); the energy centroid and the sums over texels come from
//! the map's walk ([`Texels`]). The steps are on [`extract_dominant`].

use glam::DVec3;
use rayon::prelude::*;

use super::{luminance, map_shape, texel, Emitter, Light};
use crate::envmap::{LatLongMap, Texels};

/// What [`extract_dominant`] returns.
#[derive(Clone, Debug)]
pub struct Extraction {
    /// The dominant lights, in decreasing power (luminance of `irradiance`).
    pub lights: Vec<Light>,
    /// The map with the lights' excess over their background removed.
    pub residual: LatLongMap,
    /// Per light (same order), the texels taken out: what the residual lost
    /// there times the solid angle; they sum to the light's `irradiance`.
    pub emitters: Vec<Vec<Emitter>>,
}

impl Extraction {
    /// Every light's emitters, in one list.
    pub fn all_emitters(&self) -> Vec<Emitter> {
        self.emitters.iter().flatten().copied().collect()
    }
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
fn median(v: Vec<f64>) -> f64 {
    crate::stats::median(v).unwrap_or(0.0)
}

/// A component's power, light, residual texels to write and emitters.
type ComponentLight = (f64, Light, Vec<(usize, [f32; 3])>, Vec<Emitter>);

/// Builds the light of one bright component; returns it with its power
/// (luminance of irradiance) and the residual texels to write.
fn component_light(texels: &Texels<'_>, members: &[usize], label: &[usize]) -> ComponentLight {
    let map = texels.map();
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
    let bg: [f64; 3] = std::array::from_fn(|c| median(ring.iter().map(|&n| map.pixels[n][c] as f64).collect()));
    let (mut irr, mut cen, mut sa) = ([0.0; 3], DVec3::ZERO, 0.0);
    let (mut best, mut best_dir) = (-1.0, DVec3::Y);
    let mut updates = Vec::with_capacity(members.len());
    let mut emitters = Vec::with_capacity(members.len());
    for &k in members {
        let t = texels.at(k);
        let dw = t.solid_angle;
        sa += dw;
        let l = t.value;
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
        let d = t.dir;
        for c in 0..3 {
            irr[c] += sub[c] * dw;
        }
        if sub != [0.0; 3] {
            emitters.push(Emitter {
                dir: d,
                power: sub.map(|s| s * dw),
            });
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
        emitters,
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
    let Some((w, h, texels)) = map_shape(map, "extract_dominant") else {
        return Extraction {
            lights: Vec::new(),
            residual,
            emitters: Vec::new(),
        };
    };
    if max_lights == 0 || !(threshold.is_finite() && threshold > 0.0) {
        return Extraction {
            lights: Vec::new(),
            residual,
            emitters: Vec::new(),
        };
    }
    let lum: Vec<f64> = texels.par_map(|t| luminance(texel(t.value)));
    let total: f64 = texels.par_iter().map(|t| lum[t.k] * t.solid_angle).sum();
    let mean = total / (texels.rows().map(|r| r.solid_angle).sum::<f64>() * w as f64);
    if !(mean > 0.0) {
        return Extraction {
            lights: Vec::new(),
            residual,
            emitters: Vec::new(),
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
        .map(|m| component_light(&texels, m, &label))
        .filter(|(_, l, _, _)| l.irradiance != [0.0; 3])
        .collect();
    found.sort_by(|a, b| b.0.total_cmp(&a.0));
    found.truncate(max_lights);
    let mut lights = Vec::with_capacity(found.len());
    let mut emitters = Vec::with_capacity(found.len());
    for (_, light, updates, e) in found {
        for (k, r) in updates {
            residual.pixels[k] = r;
        }
        lights.push(light);
        emitters.push(e);
    }
    Extraction {
        lights,
        residual,
        emitters,
    }
}
