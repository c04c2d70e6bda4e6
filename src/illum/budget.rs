//! Model only what the scene needs: choose the number of extracted lights,
//! the SH order of the residual — or direct filtering — and the size of
//! `diffuse.exr`, from an error budget of two figures measured the way a
//! viewer sees the map ([`super::accuracy`]): the RMS error relative to the
//! mean irradiance (default target 1%) and the worst direction relative to
//! its own irradiance, floored at 10% of the mean (default target 5%).
//!
//! **Reference.** The brute-force diffuse map of the whole map (lights
//! included) on the 64 × 32 grid of normals, with the bright texels at full
//! resolution and the rest box-filtered ([`reference::diffuse_map_split`]).
//!
//! **What is measured is what is written.** Each candidate is evaluated as
//! the file it would write: E/π at the texel centres of a `size × size/2`
//! lat-long map, negative texels clamped to 0, read back bilinearly (as the
//! renderer reads `diffuse.exr`) at the 64 × 32 normals — the file's
//! texels that those reads touch are computed, no others
//! ([`eval::file_figures`]). `write_illumination` then measures the file it
//! actually wrote, read back from disk, and records that in `sh.json`.
//!
//! **Candidates**, costed by the values the renderer must store — 3·(L+1)²
//! for SH of order L, plus 6 per light (direction, RGB power, solid angle),
//! or 3·w·h for a directly filtered irradiance map on a w × h grid of
//! normals — are tried cheapest first: SH orders 1, 2, 3, 4, 6, 8, 12, 16 of
//! the map as it is and with the dominant lights taken out and added back,
//! and direct filtering on 16 × 8 (384 values, between orders 8 and 12) and
//! 32 × 16 (1536, after order 16) normals, each at the diffuse map sizes
//! [`SIZES`] from the requested one up (the largest first: a model that
//! misses there is not tried smaller, and one that meets it is tried from
//! the smallest size up). Lights are added back from their
//! own texels ([`super::lights::irradiance_from_emitters`]), exactly, not as
//! points: the point model is wrong across a sun's terminator.
//! The first candidate that meets both targets wins; if none does, the one
//! closest to them (the least max(rms/target, worst/target)) is taken, at
//! the smallest size within 5% of its miss (a bigger file that misses by as
//! much models nothing more), and the miss is reported.
//!
//! **Why the size.** A sun puts a kink in E(n) at its terminator (the
//! clamped cosine; smoothed only over the sun's own width, about 1°). A
//! lat-long map read bilinearly misses a kink by about slope × spacing / 4,
//! and where the terminator crosses a dark ground that is large relative to
//! the ground's irradiance. Measured on `sunrise`, SH order 8 with the sun:
//! worst direction 23.0% at 128 wide (2.8° spacing), 10.6% at 256, 4.7% at
//! 512. So the size is part of the choice.
//!
//! The 64 × 32 direct grid of the older chooser is gone: its nodes are the
//! measurement's normals, so the file would have looked exact there and
//! been wrong between them.

use glam::DVec3;

use super::accuracy::{Figures, Targets, GRID};
use super::lights::{extract_dominant, Emitter, Light};
use super::reference;
use super::sh::{project, ShCoeffs};
use crate::envmap::LatLongMap;

pub mod eval;

pub use eval::{diffuse_from, file_figures, min_irradiance};

/// The SH orders tried, cheapest first.
pub const ORDERS: [usize; 8] = [1, 2, 3, 4, 6, 8, 12, 16];
/// The grids of normals tried for direct filtering.
pub const DIRECT_GRIDS: [(u32, u32); 2] = [(16, 8), (32, 16)];
/// The widths of `diffuse.exr` tried (height half), from the requested one.
pub const SIZES: [u32; 4] = [128, 256, 512, 1024];
/// Default target of the mean-relative RMS (1%).
pub const DEFAULT_BUDGET: f64 = super::accuracy::DEFAULT_RMS;
/// Default target of the worst direction (5%).
pub const DEFAULT_BUDGET_WORST: f64 = super::accuracy::DEFAULT_WORST;

/// What the chooser is asked for.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Budget {
    /// The two error targets.
    pub targets: Targets,
    /// At most this many dominant lights (0: none).
    pub max_lights: usize,
    /// Light threshold, a multiple of the mean luminance.
    pub threshold: f64,
    /// The smallest `diffuse.exr` width (height half) to try.
    pub min_size: u32,
    /// Force this SH order (with the lights, if any) instead of choosing.
    pub order: Option<usize>,
}

impl Default for Budget {
    fn default() -> Self {
        Budget {
            targets: Targets::default(),
            max_lights: 4,
            threshold: 50.0,
            min_size: SIZES[0],
            order: None,
        }
    }
}

impl Budget {
    /// The sizes tried: `min_size`, then every larger one of [`SIZES`].
    pub fn sizes(&self) -> Vec<u32> {
        std::iter::once(self.min_size)
            .chain(SIZES.iter().copied().filter(|&s| s > self.min_size))
            .collect()
    }
}

/// The chosen illumination model.
#[derive(Clone, Debug)]
pub struct Choice {
    /// SH of the (residual) radiance: the model when `direct` is `None`,
    /// else the most accurate SH model tried (kept for renderers that take SH).
    pub sh: ShCoeffs,
    /// Lights taken out of the map before projecting (empty: none).
    pub lights: Vec<Light>,
    /// The lights' own texels, which the diffuse map adds back.
    pub emitters: Vec<Emitter>,
    /// Direct filtering: E/π on a coarse grid of normals, read bilinearly.
    pub direct: Option<LatLongMap>,
    /// Width of `diffuse.exr` (height half).
    pub size: u32,
    /// The error of that file as estimated by the chooser.
    pub figures: Figures,
    /// `figures.rms_over_mean` (for older callers).
    pub nrmse: f64,
    /// Whether both targets were met.
    pub within_budget: bool,
    /// Every candidate tried, cheapest first.
    pub tried: Vec<Tried>,
}

/// One candidate of the choice.
#[derive(Clone, Debug, PartialEq)]
pub struct Tried {
    /// What it is, e.g. "SH order 2 + 1 light" or "direct 16×8".
    pub what: String,
    /// Values the renderer stores for the model.
    pub values: usize,
    /// `diffuse.exr` width.
    pub size: u32,
    /// Its figures, as the file would be read back.
    pub figures: Figures,
}

impl Choice {
    /// A one-line description of the model.
    pub fn describe(&self) -> String {
        let size = format!("{}×{}", self.size, self.size / 2);
        match &self.direct {
            Some(d) => format!("direct filtering on {}×{} normals, diffuse {size}", d.width, d.height),
            None => format!("{}, diffuse {size}", sh_name(self.sh.order, self.lights.len())),
        }
    }

    /// Values the renderer stores for the model (as [`Tried::values`]).
    fn values(&self) -> usize {
        match &self.direct {
            Some(d) => 3 * (d.width * d.height) as usize,
            None => 3 * (self.sh.order + 1) * (self.sh.order + 1) + 6 * self.lights.len(),
        }
    }

    /// The model without its size, e.g. "SH order 8 + 1 light".
    fn describe_model(&self) -> String {
        match &self.direct {
            Some(d) => format!("direct {}×{}", d.width, d.height),
            None => sh_name(self.sh.order, self.lights.len()),
        }
    }

    /// E/π at unit normal `n` from the chosen model (before any clamp).
    pub fn value(&self, n: DVec3) -> [f32; 3] {
        eval::model_value(&self.sh, &self.emitters, self.direct.as_ref(), n)
    }

    /// E/π on a `w × h` lat-long grid of normals from the chosen model.
    pub fn diffuse(&self, w: u32, h: u32) -> LatLongMap {
        match &self.direct {
            Some(d) => LatLongMap::from_texels(w, h, |t| d.sample(t.dir)),
            None => diffuse_from(&self.sh, &self.emitters, w, h),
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

/// The brute-force reference diffuse map used for the choice, on the
/// 64 × 32 grid of normals ([`reference::diffuse_map_split`]).
pub fn reference_diffuse(map: &LatLongMap) -> LatLongMap {
    reference::diffuse_map_split(map, GRID.0, GRID.1)
}

/// Chooses lights and SH order, or direct filtering, and the diffuse map's
/// size for `map` within `budget` (see module docs).
pub fn choose(map: &LatLongMap, budget: &Budget) -> Choice {
    choose_against(map, &reference_diffuse(map), budget)
}

/// A model before evaluation.
enum Candidate<'a> {
    Sh {
        order: usize,
        map: &'a LatLongMap,
        lights: &'a [Light],
        emitters: &'a [Emitter],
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

/// `map`'s SH projection at `order`, truncated from one at 8 or 16 kept in
/// `cache`: the cost of a projection is its Fourier sums, W·H·(L + 1) per
/// map, so orders 1…8 cost 9 instead of 30 and the whole search 26
/// instead of 60.
fn projected<'m>(cache: &mut Vec<(&'m LatLongMap, ShCoeffs)>, map: &'m LatLongMap, order: usize) -> ShCoeffs {
    if let Some((_, sh)) = cache.iter().find(|(k, sh)| std::ptr::eq(*k, map) && sh.order >= order) {
        return sh.truncated(order);
    }
    let sh = project(map, if order <= 8 { 8 } else { order.max(16) });
    let out = sh.truncated(order);
    cache.push((map, sh));
    out
}

/// [`choose`] against an already computed [`reference_diffuse`] of `map`.
pub fn choose_against(map: &LatLongMap, truth: &LatLongMap, budget: &Budget) -> Choice {
    let extraction = (budget.max_lights > 0).then(|| extract_dominant(map, budget.max_lights, budget.threshold));
    let emitters = extraction.as_ref().map(|e| e.all_emitters()).unwrap_or_default();
    let (none, no_emitters): (Vec<Light>, Vec<Emitter>) = (Vec::new(), Vec::new());
    let mut variants: Vec<(&LatLongMap, &[Light], &[Emitter])> = vec![(map, &none, &no_emitters)];
    if let Some(e) = extraction.as_ref().filter(|e| !e.lights.is_empty()) {
        variants.push((&e.residual, &e.lights, &emitters));
    }
    let mut candidates: Vec<Candidate> = match budget.order {
        // A forced order: with the lights taken out when there are any.
        Some(order) => {
            let &(map, lights, emitters) = variants.last().expect("the plain map is a variant");
            vec![Candidate::Sh {
                order,
                map,
                lights,
                emitters,
            }]
        }
        None => ORDERS
            .iter()
            .flat_map(|&order| {
                variants.iter().map(move |&(map, lights, emitters)| Candidate::Sh {
                    order,
                    map,
                    lights,
                    emitters,
                })
            })
            .chain(DIRECT_GRIDS.iter().map(|&(w, h)| Candidate::Direct { w, h }))
            .collect(),
    };
    // Stable: SH before direct at equal cost, the plain map before lights.
    candidates.sort_by_key(Candidate::values);
    let sizes = budget.sizes();
    let mut projections: Vec<(&LatLongMap, ShCoeffs)> = Vec::new();
    let mut source: Option<LatLongMap> = None;
    let mut tried = Vec::new();
    let mut best: Option<(f64, Choice)> = None;
    let mut best_sh: Option<(ShCoeffs, Vec<Light>, Vec<Emitter>, f64)> = None;
    for cand in &candidates {
        let (sh, lights, emitters, direct, what) = match cand {
            Candidate::Sh {
                order,
                map,
                lights,
                emitters,
            } => (
                if budget.order.is_some() {
                    project(map, *order)
                } else {
                    projected(&mut projections, map, *order)
                },
                lights.to_vec(),
                emitters.to_vec(),
                None,
                sh_name(*order, lights.len()),
            ),
            Candidate::Direct { w, h } => {
                let src = source.get_or_insert_with(|| {
                    crate::envmap::downsample(map, reference::box_factor(map, reference::SMOOTH_WIDTH))
                });
                let (sh, lights, emitters, _) = best_sh
                    .clone()
                    .unwrap_or_else(|| (project(map, 2), vec![], vec![], f64::NAN));
                let d = reference::diffuse_map(src, *w, *h);
                (sh, lights, emitters, Some(d), format!("direct {w}×{h}"))
            }
        };
        // The largest size first: it is the model's own error, near enough
        // (the interpolation error falls with the spacing). Only a model
        // that meets the budget there is tried at the smaller sizes,
        // smallest first; the others are skipped.
        let eval = |size: u32| file_figures(&|n| eval::model_value(&sh, &emitters, direct.as_ref(), n), size, truth);
        let largest = *sizes.last().expect("at least the requested size");
        let top = eval(largest);
        let order: Vec<(u32, Figures)> = if budget.targets.met(&top) {
            sizes
                .iter()
                .map(|&s| (s, if s == largest { top } else { eval(s) }))
                .collect()
        } else {
            vec![(largest, top)]
        };
        for (size, f) in order {
            tried.push(Tried {
                what: what.clone(),
                values: cand.values(),
                size,
                figures: f,
            });
            let over = f.over(&budget.targets);
            if direct.is_none() && best_sh.as_ref().is_none_or(|b| over < b.3) {
                best_sh = Some((sh.clone(), lights.clone(), emitters.clone(), over));
            }
            let choice = || Choice {
                sh: sh.clone(),
                lights: lights.clone(),
                emitters: emitters.clone(),
                direct: direct.clone(),
                size,
                figures: f,
                nrmse: f.rms_over_mean,
                within_budget: budget.targets.met(&f),
                tried: vec![],
            };
            if budget.targets.met(&f) {
                return Choice { tried, ..choice() };
            }
            if best.as_ref().is_none_or(|b| over < b.0) {
                best = Some((over, choice()));
            }
        }
    }
    let (over, b) = best.expect("there are candidates and sizes");
    // Nothing met the budget: a larger file that is no nearer to it than a
    // smaller one models nothing more, so the smallest size within 5% of
    // the best's miss is written (a forced `--order 2` misses at every
    // size, and writes 128 wide rather than 1024).
    let model = |n: DVec3| eval::model_value(&b.sh, &b.emitters, b.direct.as_ref(), n);
    for &size in sizes.iter().filter(|&&s| s < b.size) {
        let f = file_figures(&model, size, truth);
        tried.push(Tried {
            what: b.describe_model(),
            values: b.values(),
            size,
            figures: f,
        });
        if f.over(&budget.targets) <= 1.05 * over {
            return Choice {
                tried,
                size,
                figures: f,
                nrmse: f.rms_over_mean,
                ..b
            };
        }
    }
    Choice { tried, ..b }
}
