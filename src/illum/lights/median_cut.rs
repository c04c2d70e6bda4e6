//! Median-cut light sampling (P. Debevec, "A Median Cut Algorithm for Light
//! Probe Sampling", SIGGRAPH 2005 poster / USC ICT tech report): the whole
//! map as 2^k lights of about equal energy.
//!
//! In: a lat-long radiance map. Out: its median-cut [`Light`]s, whose
//! irradiance sums to the map's Σ L·dω. The cuts are found on a summed-area
//! table of the energy max(0, Y)·dω (Crow 1984); each region's light is
//! summed over its texels through the map's walk ([`Texels`]).

use std::f64::consts::{PI, TAU};

use glam::DVec3;
use rayon::prelude::*;

use super::{luminance, map_shape, texel, Light};
use crate::envmap::{latlong_uv_to_dir, LatLongMap, Texels};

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
fn region_light(texels: &Texels<'_>, r: &Region) -> Option<Light> {
    let map = texels.map();
    let (mut irr, mut cen, mut sa) = ([0.0; 3], DVec3::ZERO, 0.0);
    for j in r.j0..r.j1 {
        for t in texels.row(j as u32).span(r.i0 as u32..r.i1 as u32) {
            let (l, dw) = (texel(t.value), t.solid_angle);
            sa += dw;
            for c in 0..3 {
                irr[c] += l[c] * dw;
            }
            let e = luminance(l).max(0.0) * dw;
            if e > 0.0 {
                cen += t.dir * e;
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
    let Some((w, h, texels)) = map_shape(map, "median_cut") else {
        return Vec::new();
    };
    if n_lights == 0 {
        return Vec::new();
    }
    let energy: Vec<f64> = texels.par_map(|t| luminance(texel(t.value)).max(0.0) * t.solid_angle);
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
    regions.par_iter().filter_map(|r| region_light(&texels, r)).collect()
}
