//! The radiance merge: frames folded in one at a time (memory O(pixels)),
//! each pixel's estimate weighted by the inverse of its noise variance.
//!
//! For frame j (effective exposure Δt_j) and code z, the linear value is
//! x = z_mid · exp(g(z)) (DN, so a linear camera's x is its code) and the
//! radiance estimate is L_j = x / Δt_j, in DN per second at gain 1.
//! Variance-optimal weighting (Granados et al. 2010; Hasinoff et al. 2010):
//! with k = electrons per DN at gain 1 (full-well electrons / full-scale DN)
//! and G the frame's gain,
//!   var x = G·x/k + (G·σ_r/k)² + Δx²/12   (shot, read, quantisation),
//!   var L_j = var x / Δt_j²,   w_j = 1 / var L_j,
//!   L = Σ w_j L_j / Σ w_j,     var L = 1 / Σ w_j.
//! The hat option is Debevec's log-domain merge, ln L = Σ w(z)(g − ln Δt)/Σ w.
//!
//! Codes at or above the clip level (default 98% of full scale: the
//! shoulder where a sensor leaves linearity and the curve is least sure),
//! or at or below the dark level, carry no estimate. A pixel clipped in
//! every frame gets the *lower bound* of its own code: the exposure at the
//! lower edge of code z, x_edge(z) = z_mid · exp((g(z − 1) + g(z)) / 2),
//! over Δt, the largest over its frames (the shortest frame's, for a sun):
//! a code z can only come from an exposure at or above that edge, so at
//! full scale the bound is the radiance at which the shortest frame clips,
//! as tight as the codes allow. It is flagged [`FLAG_CLIPPED`], and its
//! variance is the bound's own uncertainty: a measurement's relative
//! variance at full scale under the noise model (the largest over the
//! frames' gains), times the bound². One dark in every frame gets the
//! *upper bound* x_dark / Δt_max, [`FLAG_DARK`] and variance L². Bounded
//! values are never 0, NaN or infinite.
//!
//! Memory: 39 bytes a pixel of accumulators (reused for the map) plus the
//! frame being folded in.

use rayon::prelude::*;

use super::response::Response;
use super::stack::{ExposureStack, StackFrame};
use crate::error::Error;
use crate::image::RgbImage;
use crate::image::{RadianceMap, RadianceMeta, FLAG_CLIPPED, FLAG_DARK};

/// Per-frame weights.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum MergeWeighting {
    /// Inverse noise variance (default).
    NoiseOptimal {
        /// Electrons at full scale, gain 1.
        full_well_e: f64,
        /// Read noise, electrons RMS.
        read_noise_e: f64,
    },
    /// Debevec's hat, averaged in the log domain.
    Hat,
}

impl Default for MergeWeighting {
    fn default() -> Self {
        // The simulator's default sensor profile: 12 000 e⁻ well, ADC full
        // scale at 98% of it, 4 e⁻ read noise.
        MergeWeighting::NoiseOptimal {
            full_well_e: 11_760.0,
            read_noise_e: 4.0,
        }
    }
}

/// Merge settings.
#[derive(Clone, Debug, PartialEq)]
pub struct MergeOptions {
    /// Weights.
    pub weighting: MergeWeighting,
    /// Codes ≥ clip · max are clipped.
    pub clip: f64,
    /// Codes ≤ dark · max are dark.
    pub dark: f64,
    /// Measure the noise model from the stack's repeated exposures
    /// ([`super::noise`]) and use it in place of `weighting`'s, where the
    /// stack has them ([`super::pipeline::stack_to_radiance`] only).
    pub measure_noise: bool,
}

impl Default for MergeOptions {
    fn default() -> Self {
        MergeOptions {
            weighting: MergeWeighting::default(),
            clip: 0.98,
            dark: 0.01,
            measure_noise: true,
        }
    }
}

/// Per-code tables for one frame: (L, w) per channel and code, the lower
/// edge of each code as a radiance (the bound a clipped code gives), and
/// the relative variance of a measurement at full scale.
pub(super) struct Tables {
    pub(super) value: [Vec<f32>; 3],
    pub(super) weight: [Vec<f32>; 3],
    pub(super) edge: [Vec<f32>; 3],
    pub(super) top_rel_var: [f32; 3],
}

/// Per-code (L, w) tables of one frame: the estimate L = x/Δt and its
/// weight, zero where the code is clipped or dark.
pub(super) fn frame_tables(r: &Response, opts: &MergeOptions, frame: &StackFrame) -> Tables {
    let n = r.codes();
    let mid = (n / 2) as f64;
    let t = frame.effective_s();
    let (clip, dark) = code_limits(r, opts);
    let mut value: [Vec<f32>; 3] = Default::default();
    let mut weight: [Vec<f32>; 3] = Default::default();
    let mut edge: [Vec<f32>; 3] = Default::default();
    let mut top_rel_var = [1e-4f32; 3];
    for c in 0..3 {
        let g = &r.log_exposure[c];
        let x: Vec<f64> = (0..n).map(|z| mid * g[z].exp()).collect();
        let full = x[n - 1];
        value[c] = (0..n).map(|z| (x[z] / t) as f32).collect();
        edge[c] = (0..n)
            .map(|z| (mid * ((g[z.saturating_sub(1)] + g[z]) / 2.0).exp() / t) as f32)
            .collect();
        if let MergeWeighting::NoiseOptimal {
            full_well_e,
            read_noise_e,
        } = opts.weighting
        {
            let (k, gain) = (full_well_e / full, frame.gain);
            let dx = x[n - 1] - x[n - 2];
            let var_x = gain * full / k + (gain * read_noise_e / k).powi(2) + dx * dx / 12.0;
            top_rel_var[c] = (var_x / (full * full)) as f32;
        }
        weight[c] = (0..n)
            .map(|z| {
                if z as u32 >= clip || z as u32 <= dark {
                    return 0.0;
                }
                match opts.weighting {
                    MergeWeighting::NoiseOptimal {
                        full_well_e,
                        read_noise_e,
                    } => {
                        let k = full_well_e / full;
                        let g = frame.gain;
                        let dx = (x[(z + 1).min(n - 1)] - x[z.saturating_sub(1)]) / 2.0;
                        let var_x = g * x[z] / k + (g * read_noise_e / k).powi(2) + dx * dx / 12.0;
                        (t * t / var_x) as f32
                    }
                    MergeWeighting::Hat => super::debevec::hat(z, n) as f32,
                }
            })
            .collect();
    }
    Tables {
        value,
        weight,
        edge,
        top_rel_var,
    }
}

/// The clip and dark codes for `opts` on `r`'s code range.
pub(super) fn code_limits(r: &Response, opts: &MergeOptions) -> (u32, u32) {
    let max = (r.codes() - 1) as f64;
    ((opts.clip * max).round() as u32, (opts.dark * max).round() as u32)
}

/// A merge in progress.
pub struct Merger {
    width: u32,
    height: u32,
    response: Response,
    opts: MergeOptions,
    // Structure of arrays, 39 bytes a pixel; `finish` turns the first two
    // into the map's radiance and variance in place.
    sum_wl: Vec<[f32; 3]>,
    sum_w: Vec<[f32; 3]>,
    /// Positive: a lower bound (clipped in some frame); negative: minus an
    /// upper bound (dark in some frame, never clipped); zero: neither.
    bound: Vec<[f32; 3]>,
    count: Vec<[u8; 3]>,
    exposures: Vec<f64>,
    /// The largest relative variance at full scale over the frames so far.
    top_rel_var: [f32; 3],
}

impl Merger {
    /// Starts a merge of `width`×`height` frames with `response`.
    pub fn new(width: u32, height: u32, response: Response, opts: MergeOptions) -> Self {
        let n = (width * height) as usize;
        Merger {
            width,
            height,
            response,
            opts,
            sum_wl: vec![[0.0; 3]; n],
            sum_w: vec![[0.0; 3]; n],
            bound: vec![[0.0; 3]; n],
            count: vec![[0; 3]; n],
            exposures: Vec::new(),
            top_rel_var: [0.0; 3],
        }
    }

    /// Folds in one frame.
    pub fn add(&mut self, img: &RgbImage, frame: &StackFrame) -> Result<(), Error> {
        if (img.width, img.height) != (self.width, self.height) {
            return Err(Error::bad_input(
                &frame.path,
                format!(
                    "is {}×{}, the stack is {}×{}",
                    img.width, img.height, self.width, self.height
                ),
            ));
        }
        let codes = self.response.codes();
        if img.bit_depth == 16 && codes != 65536 || img.bit_depth == 8 && codes != 256 {
            return Err(Error::bad_input(
                &frame.path,
                format!("is {}-bit but the response has {codes} codes", img.bit_depth),
            ));
        }
        let t = frame_tables(&self.response, &self.opts, frame);
        let (clip, dark) = code_limits(&self.response, &self.opts);
        let hat = matches!(self.opts.weighting, MergeWeighting::Hat);
        let hi_dark: [f32; 3] = std::array::from_fn(|c| t.value[c][dark as usize]);
        // Chunks of 16 Ki pixels: enough work per task for rayon, and a
        // plain inner loop the compiler can keep in registers.
        const CH: usize = 1 << 14;
        self.sum_wl
            .par_chunks_mut(CH)
            .zip(self.sum_w.par_chunks_mut(CH))
            .zip(self.bound.par_chunks_mut(CH))
            .zip(self.count.par_chunks_mut(CH))
            .zip(img.pixels.par_chunks(CH * 3))
            .for_each(|((((swl, sw), bound), count), px)| {
                for (k, p) in px.chunks_exact(3).enumerate() {
                    for c in 0..3 {
                        let z = p[c] as usize;
                        let w = t.weight[c][z];
                        if w > 0.0 {
                            let l = t.value[c][z];
                            // Hat: accumulate ln L (Debevec); noise-optimal: L.
                            swl[k][c] += w * if hat { l.ln() } else { l };
                            sw[k][c] += w;
                            count[k][c] = count[k][c].saturating_add(1);
                        } else if z as u32 >= clip {
                            bound[k][c] = bound[k][c].max(t.edge[c][z]);
                        } else if z as u32 <= dark && bound[k][c] <= 0.0 {
                            let b = bound[k][c];
                            bound[k][c] = -(if b < 0.0 { (-b).min(hi_dark[c]) } else { hi_dark[c] });
                        }
                    }
                }
            });
        self.exposures.push(frame.effective_s());
        for c in 0..3 {
            self.top_rel_var[c] = self.top_rel_var[c].max(t.top_rel_var[c]);
        }
        Ok(())
    }

    /// Finishes the merge, reusing the accumulators' memory for the map.
    pub fn finish(self, camera_id: &str) -> RadianceMap {
        let hat = matches!(self.opts.weighting, MergeWeighting::Hat);
        let Merger {
            width,
            height,
            mut sum_wl,
            mut sum_w,
            bound,
            count,
            exposures,
            top_rel_var,
            ..
        } = self;
        let n = sum_wl.len();
        let mut valid = vec![0u8; n];
        let mut flags = vec![0u8; n];
        sum_wl
            .par_iter_mut()
            .zip(sum_w.par_iter_mut())
            .zip(bound.par_iter().zip(count.par_iter()))
            .zip(valid.par_iter_mut().zip(flags.par_iter_mut()))
            .for_each(|(((l, w), (b, k)), (v, f))| {
                *v = u8::MAX;
                for c in 0..3 {
                    let (val, var, flag) = finalize(l[c], w[c], b[c], k[c], hat, top_rel_var[c]);
                    l[c] = val;
                    w[c] = var;
                    *f |= flag;
                    *v = (*v).min(k[c]);
                }
            });
        drop(bound);
        drop(count);
        RadianceMap {
            width,
            height,
            pixels: sum_wl,
            variance: sum_w,
            valid,
            flags,
            meta: RadianceMeta {
                units: super::UNITS.into(),
                exposures_s: exposures,
                camera_id: camera_id.into(),
                outliers: Vec::new(),
            },
        }
    }
}

/// Turns one pixel channel's sums into (radiance, variance, flag); a
/// clipped bound's variance is `top_rel_var` × bound².
#[inline]
pub(super) fn finalize(sum_wl: f32, sum_w: f32, bound: f32, count: u8, hat: bool, top_rel_var: f32) -> (f32, f32, u8) {
    if count > 0 && sum_w > 0.0 {
        let r = 1.0 / sum_w;
        let m = sum_wl * r;
        if hat {
            let e = m.exp();
            // A hat-weighted mean has no noise model: ≈ 1% per frame, averaged.
            (e, (e * 0.01).powi(2) / count as f32, 0)
        } else {
            (m, r, 0)
        }
    } else if bound > 0.0 {
        (bound, bound * bound * top_rel_var, FLAG_CLIPPED)
    } else if bound < 0.0 {
        (-bound, bound * bound, FLAG_DARK)
    } else {
        // No frame at all (cannot happen after one add): the smallest positive bound.
        (f32::MIN_POSITIVE, 0.0, FLAG_DARK)
    }
}

/// Frames (as decoded u16 samples) that may be held at once for the
/// in-cache merge; larger stacks stream one frame at a time.
const IN_MEMORY_BUDGET: usize = 768 << 20;

/// Merges a stack from disk. Stacks whose decoded frames fit in 768 MB are
/// decoded in parallel and merged pixel by pixel with the accumulators in
/// registers ([`super::merge_tiled`]); larger ones stream, one frame in
/// memory at a time. Both paths compute the same sums.
pub fn merge_stack(stack: &ExposureStack, response: &Response, opts: &MergeOptions) -> Result<RadianceMap, Error> {
    match load_stack(stack)? {
        Ok(images) => super::merge_tiled::merge_images(&images, &stack.frames, response, opts, &stack.camera_id),
        Err(first) => stream(stack, Some(first), response, opts),
    }
}

/// The stack decoded whole where it fits the in-cache merge's budget,
/// else its frame 0 to start streaming ([`ExposureStack::load_within`]).
pub fn load_stack(stack: &ExposureStack) -> Result<Result<Vec<RgbImage>, RgbImage>, Error> {
    stack.load_within(IN_MEMORY_BUDGET)
}

/// The streaming merge: one frame in memory at a time.
pub fn merge_streaming(stack: &ExposureStack, response: &Response, opts: &MergeOptions) -> Result<RadianceMap, Error> {
    stream(stack, None, response, opts)
}

/// Streams the stack, starting from an already decoded frame 0 if given.
fn stream(
    stack: &ExposureStack,
    first: Option<RgbImage>,
    response: &Response,
    opts: &MergeOptions,
) -> Result<RadianceMap, Error> {
    let mut merger: Option<Merger> = None;
    let mut first = first;
    let (mut load, mut fold) = (std::time::Duration::ZERO, std::time::Duration::ZERO);
    for (i, f) in stack.frames.iter().enumerate() {
        let size = merger.as_ref().map(|m| (m.width, m.height));
        let t = std::time::Instant::now();
        let img = match first.take() {
            Some(img) if i == 0 => img,
            _ => stack.load(i, size)?,
        };
        load += t.elapsed();
        let m = merger.get_or_insert_with(|| Merger::new(img.width, img.height, response.clone(), opts.clone()));
        let t = std::time::Instant::now();
        m.add(&img, f)?;
        fold += t.elapsed();
    }
    tracing::debug!(?load, ?fold, frames = stack.frames.len(), "merge timing");
    let m = merger.ok_or_else(|| Error::invalid("the stack", "no frames"))?;
    Ok(m.finish(&stack.camera_id))
}
