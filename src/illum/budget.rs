//! Model only what the scene needs: choose the number of extracted lights
//! and the SH order of the residual — or direct filtering — from an
//! irradiance error budget.
//!
//! The reference is the brute-force diffuse map of the whole map (lights
//! included) on a 64 × 32 grid of normals, from the map box-filtered to at
//! most 256 × 128 (energy-preserving). Candidates, each costed by the values
//! the renderer must store — 3·(L+1)² for SH of order L, plus 6 per light
//! (direction, RGB power, solid angle), or 3·w·h for a directly filtered
//! irradiance map on a w × h grid of normals — are tried cheapest first: SH
//! orders 1, 2, 3, 4, 6, 8, 12, 16 of the map as it is and with the
//! dominant lights taken out and added back analytically, and direct
//! filtering on 16 × 8 (384 values, between orders 8 and 12), 32 × 16
//! (1536, after order 16) and 64 × 32 normals (6144). Direct filtering is
//! the reference's brute force on its own grid, read back bilinearly: its
//! error is the interpolation error, estimated against the brute force on a
//! grid twice as fine. It is small except across a sun's terminator, where
//! the clamped cosine has a kink (measured on `sunrise`: 3.1%, 1.1%, 0.3%).
//! The first candidate within the budget wins; if none is, the most accurate
//! one is taken and the miss is reported.
//!
//! Every grid of normals here (the diffuse maps, their resampling, the
//! lights added back) is computed through the map's walk,
//! [`crate::envmap::Texels`].

use glam::DVec3;

use super::lights::{extract_dominant, irradiance_from_lights, Light};
use super::reference;
use super::sh::{project, ShCoeffs};
use crate::envmap::LatLongMap;

/// The SH orders tried, cheapest first.
pub const ORDERS: [usize; 8] = [1, 2, 3, 4, 6, 8, 12, 16];
/// The grids of normals tried for direct filtering.
pub const DIRECT_GRIDS: [(u32, u32); 3] = [(16, 8), (32, 16), (64, 32)];
/// Default budget: 1% nrmse of irradiance.
pub const DEFAULT_BUDGET: f64 = 0.01;

/// The chosen illumination model.
#[derive(Clone, Debug)]
pub struct Choice {
    /// SH of the (residual) radiance: the model when `direct` is `None`,
    /// else the most accurate SH model tried (kept for renderers that take SH).
    pub sh: ShCoeffs,
    /// Lights taken out of the map before projecting (empty: none).
    pub lights: Vec<Light>,
    /// Direct filtering: E/π on a coarse grid of normals, read bilinearly.
    pub direct: Option<LatLongMap>,
    /// Estimated nrmse of the irradiance against brute force.
    pub nrmse: f64,
    /// Whether the budget was met.
    pub within_budget: bool,
    /// Every candidate tried, cheapest first.
    pub tried: Vec<Tried>,
}

/// One candidate of the choice.
#[derive(Clone, Debug, PartialEq)]
pub struct Tried {
    /// What it is, e.g. "SH order 2 + 1 light" or "direct 16×8".
    pub what: String,
    /// Values the renderer stores.
    pub values: usize,
    /// nrmse against the reference.
    pub nrmse: f64,
}

impl Choice {
    /// A one-line description of the model.
    pub fn describe(&self) -> String {
        match &self.direct {
            Some(d) => format!("direct filtering on {}×{} normals", d.width, d.height),
            None => sh_name(self.sh.order, self.lights.len()),
        }
    }

    /// E/π on a `w × h` lat-long grid of normals from the chosen model.
    pub fn diffuse(&self, w: u32, h: u32) -> LatLongMap {
        match &self.direct {
            Some(d) => resample(d, w, h),
            None => diffuse_from(&self.sh, &self.lights, w, h),
        }
    }
}

fn sh_name(order: usize, lights: usize) -> String {
    match lights {
        0 => format!("SH order {order}"),
        1 => format!("SH order {order} + 1 light"),
        n => format!("SH order {order} + {n} lights"),
    }
}

/// E/π on a `w × h` lat-long grid of normals from SH plus lights.
pub fn diffuse_from(sh: &ShCoeffs, lights: &[Light], w: u32, h: u32) -> LatLongMap {
    let d = super::sh::diffuse_map(sh, w, h);
    if lights.is_empty() {
        return d;
    }
    let data = d.texels().par_map(|t| {
        let e = irradiance_from_lights(lights, t.dir);
        std::array::from_fn(|c| t.value[c] + (e[c] / std::f64::consts::PI) as f32)
    });
    LatLongMap::new(w, h, data)
}

/// `map` read bilinearly at the texel centres of a `w × h` lat-long grid.
pub fn resample(map: &LatLongMap, w: u32, h: u32) -> LatLongMap {
    LatLongMap::from_texels(w, h, |t| map.sample(t.dir))
}

/// The map box-filtered to at most 256 × 128, as the reference uses it.
fn reference_source(map: &LatLongMap) -> LatLongMap {
    let mut f = 1;
    while map.width / f > 256 && map.width.is_multiple_of(2 * f) && map.height.is_multiple_of(2 * f) {
        f *= 2;
    }
    crate::envmap::downsample(map, f)
}

/// The brute-force reference diffuse map used for the choice.
pub fn reference_diffuse(map: &LatLongMap) -> LatLongMap {
    reference::diffuse_map(&reference_source(map), 64, 32)
}

/// Chooses lights and SH order, or direct filtering, for `map` within
/// `budget` (see module docs). `max_lights` = 0 never extracts lights.
pub fn choose(map: &LatLongMap, budget: f64, max_lights: usize, threshold: f64) -> Choice {
    choose_against(map, &reference_diffuse(map), budget, max_lights, threshold)
}

/// A candidate before evaluation.
enum Candidate<'a> {
    Sh {
        order: usize,
        map: &'a LatLongMap,
        lights: &'a [Light],
    },
    Direct {
        w: u32,
        h: u32,
    },
}

impl Candidate<'_> {
    fn values(&self) -> usize {
        match self {
            Candidate::Sh { order, lights, .. } => 3 * (order + 1) * (order + 1) + 6 * lights.len(),
            Candidate::Direct { w, h } => 3 * (*w * *h) as usize,
        }
    }
}

/// [`choose`] against an already computed [`reference_diffuse`] of `map`.
pub fn choose_against(map: &LatLongMap, truth: &LatLongMap, budget: f64, max_lights: usize, threshold: f64) -> Choice {
    let extraction = (max_lights > 0).then(|| extract_dominant(map, max_lights, threshold));
    let none: Vec<Light> = Vec::new();
    let mut variants: Vec<(&LatLongMap, &[Light])> = vec![(map, &none)];
    if let Some(e) = extraction.as_ref().filter(|e| !e.lights.is_empty()) {
        variants.push((&e.residual, &e.lights));
    }
    let mut candidates: Vec<Candidate> = ORDERS
        .iter()
        .flat_map(|&order| {
            variants
                .iter()
                .map(move |&(map, lights)| Candidate::Sh { order, map, lights })
        })
        .chain(DIRECT_GRIDS.iter().map(|&(w, h)| Candidate::Direct { w, h }))
        .collect();
    // Stable: SH before direct at equal cost, the plain map before lights.
    candidates.sort_by_key(Candidate::values);
    let mut source: Option<LatLongMap> = None;
    let mut tried = Vec::new();
    let mut best: Option<Choice> = None;
    let mut best_sh: Option<(ShCoeffs, Vec<Light>, f64)> = None;
    for cand in &candidates {
        let (choice, what) = match cand {
            Candidate::Sh { order, map, lights } => {
                let sh = project(map, *order);
                let e = reference::nrmse(&diffuse_from(&sh, lights, truth.width, truth.height), truth);
                if best_sh.as_ref().is_none_or(|b| e < b.2) {
                    best_sh = Some((sh.clone(), lights.to_vec(), e));
                }
                (
                    Choice {
                        sh,
                        lights: lights.to_vec(),
                        direct: None,
                        nrmse: e,
                        within_budget: e <= budget,
                        tried: vec![],
                    },
                    sh_name(*order, lights.len()),
                )
            }
            Candidate::Direct { w, h } => {
                let src = source.get_or_insert_with(|| reference_source(map));
                let d = reference::diffuse_map(src, *w, *h);
                // Against brute force twice as fine (the 64 × 32 reference
                // for the smaller grids).
                let e = if 2 * *w <= truth.width {
                    reference::nrmse(&resample(&d, truth.width, truth.height), truth)
                } else {
                    let fine = reference::diffuse_map(src, 2 * w, 2 * h);
                    reference::nrmse(&resample(&d, 2 * w, 2 * h), &fine)
                };
                let (sh, lights, _) = best_sh.clone().unwrap_or_else(|| (project(map, 2), vec![], f64::NAN));
                (
                    Choice {
                        sh,
                        lights,
                        direct: Some(d),
                        nrmse: e,
                        within_budget: e <= budget,
                        tried: vec![],
                    },
                    format!("direct {w}×{h}"),
                )
            }
        };
        tried.push(Tried {
            what,
            values: cand.values(),
            nrmse: choice.nrmse,
        });
        if choice.within_budget {
            return Choice { tried, ..choice };
        }
        if best.as_ref().is_none_or(|b| choice.nrmse < b.nrmse) {
            best = Some(choice);
        }
    }
    let b = best.expect("there are candidates");
    Choice { tried, ..b }
}

/// The lowest irradiance over a `w × h` grid of normals, before any clamp.
pub fn min_irradiance(sh: &ShCoeffs, lights: &[Light], w: u32, h: u32) -> f64 {
    let d = diffuse_from(sh, lights, w, h);
    d.pixels
        .iter()
        .flat_map(|p| p.iter().map(|v| *v as f64))
        .fold(f64::INFINITY, f64::min)
        * std::f64::consts::PI
}

/// Direction of the brightest texel (for reports).
pub fn brightest(map: &LatLongMap) -> DVec3 {
    let texels = map.texels();
    let mut best = (0, f32::MIN);
    texels.for_each(|t| {
        if t.value[1] > best.1 {
            best = (t.k, t.value[1]);
        }
    });
    texels.at(best.0).dir
}
