//! Sample selection for response recovery: deterministic, stratified over
//! intensity and across the stack, avoiding high-gradient pixels.
//!
//! Strata are (exposure, channel, code bin): for each distinct effective
//! exposure and each channel, the code range is cut into 32 bins, and each
//! bin contributes an equal share of samples, taken evenly through its pixels
//! in raster order. So every code the scene produces in any frame and channel
//! is represented — dark pixels through the long frames, bright ones through
//! the short — however unevenly the scene's pixels are distributed.
//!
//! Frames with the same effective exposure (a bracket that repeats a stop)
//! give one observation per sample: their mean code, kept exactly.
//! Kept apart they would tie g across the codes their noise spreads over (a
//! pull towards a flat curve), and the conditional-mean bias near black,
//! ∝ σ², falls k-fold with an average of k frames. A pixel whose 4-neighbour code difference
//! in the middle frame exceeds 4% of full scale (an edge, where blur or a
//! sub-pixel shift would corrupt the fit) is skipped while others remain.

use rayon::prelude::*;

use crate::image::RgbImage;

/// Codes of the selected pixels, binned, per frame and channel.
#[derive(Clone, Debug)]
pub struct Samples {
    /// Bits of the input codes.
    pub bits: u8,
    /// Number of bins the solve uses (≤ 1024).
    pub bins: usize,
    /// ln Δt_j (effective exposure) per distinct exposure.
    pub log_t: Vec<f64>,
    /// Frames averaged into each distinct exposure's observations.
    pub repeats: Vec<usize>,
    /// `codes[(i * frames + j) * 3 + c]`: the code of sample i in exposure
    /// j, exact (the mean of repeated frames; f32 holds every mean of up to
    /// 256 16-bit codes exactly, and any mean to 2⁻⁸ of a code).
    codes: Vec<f32>,
    /// Codes per bin, as a power of two (0 for 8-bit: a bin is a code).
    shift: u32,
    /// The code step the data use: a 12-bit sensor's codes in a 16-bit
    /// PNG are left-aligned, multiples of 16 (the largest power of two
    /// dividing every candidate's code in every frame).
    pub step: u32,
    frames: usize,
    /// Image coordinates (x, y) of each sample.
    pixels: Vec<(u32, u32)>,
}

const BINS: usize = 32;

/// Codes this few steps above black are left out of the spline fit and
/// the model choice: rounding there is a bias, not noise. Pixels whose true
/// value is spread evenly in ln x over a code's interval average to
/// E[ln x | z] below ln z by several percent at one or two steps, and a
/// curve would bend to it (a linear 10-bit stack chose a bent spline). At
/// 8 steps the bias is under 0.1%. The merge's default dark level (1% of
/// full scale) starts at 2.5 codes at 8 bits and 10 steps at 10 bits.
pub const MIN_STEPS: u32 = 8;

/// Candidates on a grid of about this many pixels: plenty for a few thousand
/// samples, and it keeps selection fast on big frames.
const GRID_PIXELS: f64 = 300_000.0;

/// The grid step for a `w`×`h` frame.
fn grid_step(w: usize, h: usize) -> usize {
    ((w * h) as f64 / GRID_PIXELS).sqrt().floor().max(1.0) as usize
}

/// A frame's codes on the candidate grid (raster order, RGB).
fn grid_codes(im: &RgbImage, step: usize) -> Vec<u16> {
    let (w, h) = (im.width as usize, im.height as usize);
    let mut out = Vec::with_capacity((w.div_ceil(step)) * (h.div_ceil(step)) * 3);
    for y in (0..h).step_by(step) {
        for x in (0..w).step_by(step) {
            out.extend_from_slice(&im.pixels[(y * w + x) * 3..][..3]);
        }
    }
    out
}

/// What selection keeps of a stack decoded one frame at a time: each frame's
/// codes on the candidate grid, and the middle frame whole for the edge
/// test — O(pixels), not O(pixels × frames), so a stack too big to hold
/// decoded (nine 24-megapixel frames are 1.3 GB as u16) is sampled as it is
/// read. [`SampleSource::select`] gives exactly what [`Samples::select`]
/// gives on the same frames held at once.
pub struct SampleSource {
    effective_s: Vec<f64>,
    grids: Vec<Vec<u16>>,
    mid: Option<RgbImage>,
}

impl SampleSource {
    /// A source for frames with effective exposures `effective_s`, all of
    /// one size and depth (the caller checks), each [pushed](Self::push) in
    /// order.
    pub fn new(effective_s: &[f64]) -> SampleSource {
        SampleSource {
            effective_s: effective_s.to_vec(),
            grids: Vec::with_capacity(effective_s.len()),
            mid: None,
        }
    }

    /// Takes what selection needs of the next frame and drops the rest.
    pub fn push(&mut self, image: RgbImage) {
        self.grids.push(grid_codes(
            &image,
            grid_step(image.width as usize, image.height as usize),
        ));
        if self.grids.len() == self.effective_s.len() / 2 + 1 {
            self.mid = Some(image);
        }
    }

    /// Draws `count` samples; `None` until every frame has been pushed.
    pub fn select(&self, count: usize) -> Option<Samples> {
        let mid = self
            .mid
            .as_ref()
            .filter(|_| self.grids.len() == self.effective_s.len())?;
        let grids: Vec<&[u16]> = self.grids.iter().map(Vec::as_slice).collect();
        Some(select_from(&grids, mid, &self.effective_s, count))
    }
}

impl Samples {
    /// Samples from in-memory frames with effective exposures `effective_s`.
    pub fn select(images: &[RgbImage], effective_s: &[f64], count: usize) -> Samples {
        let first = &images[0];
        let step = grid_step(first.width as usize, first.height as usize);
        let grids: Vec<Vec<u16>> = images.par_iter().map(|im| grid_codes(im, step)).collect();
        let grids: Vec<&[u16]> = grids.iter().map(Vec::as_slice).collect();
        select_from(&grids, &images[images.len() / 2], effective_s, count)
    }
}

/// Selection over the frames' candidate grids; `mid`, the middle frame
/// whole, decides which grid points sit on an edge.
fn select_from(grids: &[&[u16]], mid: &RgbImage, effective_s: &[f64], count: usize) -> Samples {
    let (w, h) = (mid.width as usize, mid.height as usize);
    let step = grid_step(w, h);
    let gw = w.div_ceil(step);
    let points = grids[0].len() / 3;
    let bits = mid.bit_depth;
    let bins = (1usize << bits).min(1024);
    let shift = bits as u32 - bins.trailing_zeros();
    let full = ((1u32 << bits) - 1) as i64;
    let used_bits = grids.iter().flat_map(|g| g.iter()).fold(0u16, |a, &z| a | z);
    let code_step = 1u32 << used_bits.trailing_zeros().min(bits as u32 - 1);
    // Grid point g is pixel (x, y) = (g mod gw, g div gw) × step.
    let edge = |g: usize| -> bool {
        let (x, y) = ((g % gw) * step, (g / gw) * step);
        if x == 0 || y == 0 || x + 1 == w || y + 1 == h {
            return true;
        }
        let p = y * w + x;
        let at = |q: usize, c: usize| mid.pixels[q * 3 + c] as i64;
        [p - 1, p + 1, p - w, p + w]
            .iter()
            .any(|&q| (0..3).any(|c| (at(q, c) - at(p, c)).abs() * 25 > full))
    };
    // Frames grouped by distinct effective exposure; the first of each
    // group stands for it when strata are drawn.
    let mut groups: Vec<Vec<usize>> = Vec::new();
    for (j, t) in effective_s.iter().enumerate() {
        match groups.iter_mut().find(|g| (effective_s[g[0]] / t - 1.0).abs() < 1e-6) {
            Some(g) => g.push(j),
            None => groups.push(vec![j]),
        }
    }
    let reps: Vec<usize> = groups.iter().map(|g| g[0]).collect();
    // One frame's strata per task: this is most of the selection's time.
    // Strata per channel: a scene's blue (say) may reach codes its green
    // never does. Each frame's strata are one array of grid points by a
    // counting sort on the stratum (3 × BINS of them), so each stratum
    // lists its points in raster order.
    let bin = |c: usize, z: u16| c * BINS + ((z as usize * BINS) >> bits);
    let sorted: Vec<(Vec<u32>, Vec<usize>)> = reps
        .par_iter()
        .map(|&j| {
            let mut start = vec![0usize; 3 * BINS + 1];
            for px in grids[j].chunks_exact(3) {
                for (c, &z) in px.iter().enumerate() {
                    start[bin(c, z) + 1] += 1;
                }
            }
            for k in 1..start.len() {
                start[k] += start[k - 1];
            }
            let mut at = start.clone();
            let mut points = vec![0u32; grids[j].len()];
            for (g, px) in grids[j].chunks_exact(3).enumerate() {
                for (c, &z) in px.iter().enumerate() {
                    let b = bin(c, z);
                    points[at[b]] = g as u32;
                    at[b] += 1;
                }
            }
            (points, start)
        })
        .collect();
    let strata: Vec<&[u32]> = sorted
        .iter()
        .flat_map(|(points, start)| (0..3 * BINS).map(move |b| &points[start[b]..start[b + 1]]))
        .collect();
    let nonempty = strata.iter().filter(|s| !s.is_empty()).count().max(1);
    let per = count.div_ceil(nonempty).max(1);
    let mut taken = vec![false; points];
    let mut chosen = Vec::with_capacity(count);
    for s in &strata {
        // Evenly spaced picks; each slides forward within its slot to the
        // first point that is neither taken nor on an edge (edges are only
        // tested where a pick lands), or keeps an edge point if the slot
        // has nothing better.
        let take = per.min(s.len());
        for t in 0..take {
            let (a, b) = (
                t * s.len() / take,
                ((t + 1) * s.len() / take).max(t * s.len() / take + 1),
            );
            let slot = &s[a..b.min(s.len())];
            let pick = slot
                .iter()
                .map(|&g| g as usize)
                .find(|&g| !taken[g] && !edge(g))
                .or_else(|| slot.iter().map(|&g| g as usize).find(|&g| !taken[g]));
            if let Some(g) = pick {
                taken[g] = true;
                chosen.push(g);
            }
        }
    }
    // One observation per sample and distinct exposure: repeated frames
    // are averaged (the rounded mean code). Kept apart, k frames at one
    // exposure would tie g at the codes their noise spreads over — a pull
    // towards a flat curve — and the noise bias of the conditional mean
    // near black (∝ σ²) falls k-fold with the average.
    let frames = groups.len();
    let mut codes = Vec::with_capacity(chosen.len() * frames * 3);
    for &p in &chosen {
        for g in &groups {
            for c in 0..3 {
                let sum: u32 = g.iter().map(|&j| grids[j][p * 3 + c] as u32).sum();
                codes.push((f64::from(sum) / g.len() as f64) as f32);
            }
        }
    }
    Samples {
        bits,
        bins,
        log_t: groups.iter().map(|g| effective_s[g[0]].ln()).collect(),
        repeats: groups.iter().map(Vec::len).collect(),
        codes,
        shift,
        step: code_step,
        frames,
        pixels: chosen
            .iter()
            .map(|&g| (((g % gw) * step) as u32, ((g / gw) * step) as u32))
            .collect(),
    }
}

impl Samples {
    /// Number of samples.
    pub fn len(&self) -> usize {
        self.codes.len() / (self.frames * 3).max(1)
    }

    /// Image coordinates (x, y) of sample `i`.
    pub fn pixel(&self, i: usize) -> (u32, u32) {
        self.pixels[i]
    }

    /// Whether there are none.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// The samples `keep` admits (for cross-validation).
    pub fn subset(&self, keep: &dyn Fn(usize) -> bool) -> Samples {
        let per = self.frames * 3;
        let kept: Vec<usize> = (0..self.len()).filter(|&i| keep(i)).collect();
        Samples {
            codes: kept
                .iter()
                .flat_map(|&i| self.codes[i * per..][..per].iter().copied())
                .collect(),
            pixels: kept.iter().map(|&i| self.pixels[i]).collect(),
            log_t: self.log_t.clone(),
            repeats: self.repeats.clone(),
            ..*self
        }
    }

    /// The top code the data can reach: full scale less the unused low
    /// bits of a left-aligned code (65520 for 12 bits in 16).
    pub fn top(&self) -> f64 {
        ((1u32 << self.bits) - self.step) as f64
    }

    /// Whether code `z` carries a ratio for the spline and the model
    /// choice: at least [`MIN_STEPS`] steps above black, and below 99.5%
    /// of the top (clipped, or the shoulder where sensors leave linearity).
    pub fn usable(&self, z: f64) -> bool {
        z >= (MIN_STEPS * self.step) as f64 && z < 0.995 * self.top()
    }

    /// Number of frames.
    pub fn frames(&self) -> usize {
        self.frames
    }

    /// Bin of sample `i` in frame `j`, channel `c` (the nearest, for an
    /// average of repeated frames).
    pub fn bin(&self, i: usize, j: usize, c: usize) -> usize {
        (self.position(i, j, c).round() as usize).min(self.bins - 1)
    }

    /// Fractional bin of sample `i` in frame `j`, channel `c`: repeated
    /// frames average to a code between bins, and a deep code sits inside
    /// its bin (code / 2^shift).
    pub fn position(&self, i: usize, j: usize, c: usize) -> f64 {
        (self.code(i, j, c) / f64::from(1u32 << self.shift)).min((self.bins - 1) as f64)
    }

    /// The code of sample `i` in frame `j`, channel `c`, at full resolution
    /// (the mean of repeated frames).
    pub fn code(&self, i: usize, j: usize, c: usize) -> f64 {
        f64::from(self.codes[(i * self.frames + j) * 3 + c])
    }

    /// How often each bin occurs in channel `c`.
    pub fn code_counts(&self, c: usize) -> Vec<u32> {
        let mut k = vec![0u32; self.bins];
        for i in 0..self.len() {
            for j in 0..self.frames {
                k[self.bin(i, j, c)] += 1;
            }
        }
        k
    }

    /// Expands per-bin curves to one value per code (linear interpolation
    /// between bin centres).
    pub fn expand(&self, curves: [Vec<f64>; 3]) -> [Vec<f64>; 3] {
        let n = 1usize << self.bits;
        if n == self.bins {
            return curves;
        }
        let scale = (n / self.bins) as f64;
        curves.map(|g| {
            (0..n)
                .map(|z| {
                    let f = ((z as f64 + 0.5) / scale - 0.5).clamp(0.0, (self.bins - 1) as f64);
                    let (i0, t) = (f.floor() as usize, f - f.floor());
                    let i1 = (i0 + 1).min(self.bins - 1);
                    g[i0] * (1.0 - t) + g[i1] * t
                })
                .collect()
        })
    }
}

#[cfg(test)]
mod tests;
