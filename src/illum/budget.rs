//! Model only what the scene needs: choose the number of extracted lights
//! and the SH order of the residual from an irradiance error budget.
//!
//! The reference is the brute-force diffuse map of the whole map (lights
//! included) on a 64 × 32 grid of normals, from the map box-filtered to at
//! most 256 × 128 (energy-preserving). Candidates are, cheapest first: SH
//! orders 1, 2, 3, 4, 6, 8, 12, 16 of the map as it is, then the same with the
//! dominant lights taken out and added back analytically. The first
//! candidate whose nrmse against the reference is within the budget wins;
//! if none is, the most accurate one is taken and the miss is reported.

use glam::DVec3;

use super::lights::{extract_dominant, irradiance_from_lights, Light};
use super::reference;
use super::sh::{project, ShCoeffs};
use crate::envmap::{latlong_uv_to_dir, texel_center_uv, LatLongMap};

/// The SH orders tried, cheapest first.
pub const ORDERS: [usize; 8] = [1, 2, 3, 4, 6, 8, 12, 16];
/// Default budget: 1% nrmse of irradiance.
pub const DEFAULT_BUDGET: f64 = 0.01;

/// The chosen illumination model.
#[derive(Clone, Debug)]
pub struct Choice {
    /// SH of the (residual) radiance.
    pub sh: ShCoeffs,
    /// Lights taken out of the map before projecting (empty: none).
    pub lights: Vec<Light>,
    /// Estimated nrmse of the irradiance against brute force.
    pub nrmse: f64,
    /// Whether the budget was met.
    pub within_budget: bool,
    /// Every candidate tried: (lights, order, nrmse).
    pub tried: Vec<(usize, usize, f64)>,
}

/// E/π on a `w × h` lat-long grid of normals from SH plus lights.
pub fn diffuse_from(sh: &ShCoeffs, lights: &[Light], w: u32, h: u32) -> LatLongMap {
    let mut d = super::sh::diffuse_map(sh, w, h);
    if !lights.is_empty() {
        for j in 0..h {
            for i in 0..w {
                let (u, v) = texel_center_uv(i, j, w, h);
                let e = irradiance_from_lights(lights, latlong_uv_to_dir(u, v));
                let p = &mut d.data[(j * w + i) as usize];
                for c in 0..3 {
                    p[c] += (e[c] / std::f64::consts::PI) as f32;
                }
            }
        }
    }
    d
}

/// The brute-force reference diffuse map used for the choice.
pub fn reference_diffuse(map: &LatLongMap) -> LatLongMap {
    let mut f = 1;
    while map.width / f > 256 && map.width.is_multiple_of(2 * f) && map.height.is_multiple_of(2 * f) {
        f *= 2;
    }
    reference::diffuse_map(&reference::downsample(map, f), 64, 32)
}

/// Chooses lights and SH order for `map` within `budget` (see module docs).
/// `max_lights` = 0 never extracts lights.
pub fn choose(map: &LatLongMap, budget: f64, max_lights: usize, threshold: f64) -> Choice {
    choose_against(map, &reference_diffuse(map), budget, max_lights, threshold)
}

/// [`choose`] against an already computed [`reference_diffuse`] of `map`.
pub fn choose_against(map: &LatLongMap, truth: &LatLongMap, budget: f64, max_lights: usize, threshold: f64) -> Choice {
    let extraction = (max_lights > 0).then(|| extract_dominant(map, max_lights, threshold));
    let mut tried = Vec::new();
    let mut best: Option<Choice> = None;
    let variants: Vec<(&LatLongMap, Vec<Light>)> = std::iter::once((map, Vec::new()))
        .chain(
            extraction
                .iter()
                .filter(|e| !e.lights.is_empty())
                .map(|e| (&e.residual, e.lights.clone())),
        )
        .collect();
    for order in ORDERS {
        for (m, lights) in &variants {
            let sh = project(m, order);
            let e = reference::nrmse(&diffuse_from(&sh, lights, 64, 32), truth);
            tried.push((lights.len(), order, e));
            let better = best.as_ref().is_none_or(|b| e < b.nrmse);
            if e <= budget || better {
                let c = Choice {
                    sh,
                    lights: lights.clone(),
                    nrmse: e,
                    within_budget: e <= budget,
                    tried: Vec::new(),
                };
                if e <= budget {
                    return Choice { tried, ..c };
                }
                best = Some(c);
            }
        }
    }
    let b = best.expect("ORDERS is not empty");
    Choice { tried, ..b }
}

/// The lowest irradiance over a `w × h` grid of normals, before any clamp.
pub fn min_irradiance(sh: &ShCoeffs, lights: &[Light], w: u32, h: u32) -> f64 {
    let d = diffuse_from(sh, lights, w, h);
    d.data
        .iter()
        .flat_map(|p| p.iter().map(|v| *v as f64))
        .fold(f64::INFINITY, f64::min)
        * std::f64::consts::PI
}

/// Direction of the brightest texel (for reports).
pub fn brightest(map: &LatLongMap) -> DVec3 {
    let (k, _) = map
        .data
        .iter()
        .enumerate()
        .fold((0, f32::MIN), |a, (i, p)| if p[1] > a.1 { (i, p[1]) } else { a });
    let (u, v) = texel_center_uv(k as u32 % map.width, k as u32 / map.width, map.width, map.height);
    latlong_uv_to_dir(u, v)
}
