//! The in-cache merge: every frame decoded, each pixel folded over all
//! frames with its sums in registers, the result written once.
//!
//! Same estimator and bounds as the streaming [`super::merge::Merger`] (it
//! uses the same per-code tables and [`super::merge::finalize`]), but memory
//! traffic is one read of each frame plus one write of the map, instead of a
//! read-modify-write of 39 bytes a pixel per frame — the streaming merge is
//! bound by that traffic. Used when the decoded stack fits in memory.

use std::sync::atomic::{AtomicU64, Ordering};

use rayon::prelude::*;

use super::merge::{code_limits, finalize, frame_tables, MergeOptions, MergeWeighting, Tables};
use super::response::Response;
use super::stack::StackFrame;
use crate::error::Error;
use crate::image::RgbImage;
use crate::image::{RadianceMap, RadianceMeta, FLAG_OUTLIER};

/// Merges decoded frames (all the same size and depth as the response).
pub fn merge_images(
    images: &[RgbImage],
    frames: &[StackFrame],
    response: &Response,
    opts: &MergeOptions,
    camera_id: &str,
) -> Result<RadianceMap, Error> {
    let first = images.first().ok_or_else(|| Error::invalid("the stack", "no frames"))?;
    let (w, h) = (first.width, first.height);
    let codes = response.codes();
    for (im, f) in images.iter().zip(frames) {
        if (im.width, im.height) != (w, h) {
            return Err(Error::bad_input(
                &f.path,
                format!("is {}×{}, the stack is {w}×{h}", im.width, im.height),
            ));
        }
        if im.bit_depth == 16 && codes != 65536 || im.bit_depth == 8 && codes != 256 {
            return Err(Error::bad_input(
                &f.path,
                format!("is {}-bit but the response has {codes} codes", im.bit_depth),
            ));
        }
    }
    let tables: Vec<Tables> = frames.iter().map(|f| frame_tables(response, opts, f)).collect();
    let (clip, dark) = code_limits(response, opts);
    let top_rel_var: [f32; 3] = std::array::from_fn(|c| tables.iter().map(|t| t.top_rel_var[c]).fold(0.0, f32::max));
    let hi_dark: Vec<[f32; 3]> = tables
        .iter()
        .map(|t| std::array::from_fn(|c| t.value[c][dark as usize]))
        .collect();
    let hat = matches!(opts.weighting, MergeWeighting::Hat);
    // One table per frame, code-major: for code z, per channel (w·L, w) —
    // w·ln L for the hat — with w = 0 where z is clipped or dark.
    let lut: Vec<Vec<Entry>> = tables
        .iter()
        .map(|t| {
            (0..codes)
                .map(|z| {
                    std::array::from_fn(|c| {
                        let (l, wt) = (t.value[c][z], t.weight[c][z]);
                        // The fourth lane, w·L², gives each pixel's χ² for free.
                        let l2 = if hat { 0.0 } else { wt * l * l };
                        [wt * if hat { l.ln() } else { l }, wt, (wt > 0.0) as u8 as f32, l2]
                    })
                })
                .collect()
        })
        .collect();
    let pixels: Vec<&[u16]> = images.iter().map(|im| im.pixels.as_slice()).collect();
    // Each block's tables, typed once for the whole merge (not per chunk).
    let blocks: Vec<BlockLut> = lut.chunks(BLOCK).map(BlockLut::new).collect();
    let started = std::time::Instant::now();
    let dropped: Vec<AtomicU64> = frames.iter().map(|_| AtomicU64::new(0)).collect();
    let mut map = RadianceMap::zeros(w, h);
    map.pixels
        .par_chunks_mut(CH)
        .zip(map.variance.par_chunks_mut(CH))
        .zip(map.valid.par_chunks_mut(CH))
        .zip(map.flags.par_chunks_mut(CH))
        .enumerate()
        // The sums buffer is made once per worker task, not per chunk: the
        // first block of frames overwrites it, so it is never cleared.
        .for_each_init(
            || vec![[0f32; 4]; CH * 3],
            |sums, (chunk, (((rgb, var), valid), flags))| {
                let (start, n) = (chunk * CH * 3, rgb.len() * 3);
                let sums = &mut sums[..n];
                for (b, (px, table)) in pixels.chunks(BLOCK).zip(&blocks).enumerate() {
                    let px: Vec<&[u16]> = px.iter().map(|p| &p[start..start + n]).collect();
                    fold_block(&px, table, sums, b == 0);
                }
                for k in 0..rgb.len() {
                    let mut outlier = false;
                    if !hat {
                        for c in 0..3 {
                            let at = |j: usize| lut[j][pixels[j][start + k * 3 + c] as usize][c];
                            outlier |= drop_outliers(&mut sums[k * 3 + c], images.len(), &at, &dropped);
                        }
                    }
                    let px3: [Sums; 3] = std::array::from_fn(|c| sums[k * 3 + c]);
                    // The common case: every channel measured, noise-optimal
                    // weights — `finalize`'s first branch for all three
                    // channels at once, branch-free so that they vectorise
                    // (measured: 16.0 → 14.5 ms). The streaming merge, which
                    // uses `finalize` alone, is tested to agree exactly.
                    if !hat && px3.iter().all(|s| s[2] > 0.0) {
                        let inv: [f32; 3] = std::array::from_fn(|c| 1.0 / px3[c][1]);
                        rgb[k] = std::array::from_fn(|c| px3[c][0] * inv[c]);
                        var[k] = inv;
                        valid[k] = px3.iter().map(|s| s[2]).fold(f32::MAX, f32::min) as u8;
                        flags[k] = if outlier { FLAG_OUTLIER } else { 0 };
                        continue;
                    }
                    let (mut v, mut f) = (u8::MAX, 0u8);
                    for c in 0..3 {
                        let i = k * 3 + c;
                        // Bounds only matter for pixels no frame measured.
                        let mut bound = 0f32;
                        let [swl, sw, used, _] = sums[i];
                        let count = used as u8; // an exact small integer; `as` saturates at 255
                        if count == 0 {
                            for (j, px) in pixels.iter().enumerate() {
                                let z = px[start + i] as u32;
                                if z >= clip {
                                    bound = bound.max(tables[j].edge[c][z as usize]);
                                } else if z <= dark && bound <= 0.0 {
                                    bound = -(if bound < 0.0 {
                                        (-bound).min(hi_dark[j][c])
                                    } else {
                                        hi_dark[j][c]
                                    });
                                }
                            }
                        }
                        let (val, variance, flag) = finalize(swl, sw, bound, count, hat, top_rel_var[c]);
                        rgb[k][c] = val;
                        var[k][c] = variance;
                        f |= flag;
                        v = v.min(count);
                    }
                    valid[k] = v;
                    flags[k] = f | if outlier { FLAG_OUTLIER } else { 0 };
                }
            },
        );
    tracing::debug!(fold = ?started.elapsed(), frames = images.len(), "in-cache merge");
    // Each frame's usable observations, counted only for a frame that lost
    // some (the share is what names a frame that disagrees as a whole).
    let any = dropped.iter().any(|d| d.load(Ordering::Relaxed) > 0);
    let outliers = dropped
        .iter()
        .filter(|_| any)
        .enumerate()
        .map(|(j, d)| {
            let d = d.load(Ordering::Relaxed);
            let used = if d == 0 {
                0
            } else {
                // Whole pixels per step: the channel is the place in the
                // triple, with no division per sample.
                let usable = |p: &[u16]| (0..3).filter(|&c| lut[j][p[c] as usize][c][1] > 0.0).count() as u64;
                images[j]
                    .pixels
                    .par_chunks(3 << 12)
                    .map(|run| run.chunks_exact(3).map(usable).sum::<u64>())
                    .sum()
            };
            (d, used)
        })
        .collect();
    map.meta = RadianceMeta {
        units: super::UNITS.into(),
        exposures_s: frames.iter().map(|f| f.effective_s()).collect(),
        camera_id: camera_id.into(),
        outliers,
    };
    Ok(map)
}

/// A frame's observation is an outlier when it differs from the others'
/// merged value by more than this many standard deviations of the
/// difference (a 5σ test: about one false alarm in 1.7 million
/// observations under the noise model).
pub const OUTLIER_SIGMA: f32 = 5.0;

/// Tests one pixel channel's observations against each other under the
/// noise model and takes the worst out of `s` while it fails, keeping at
/// least two (two that disagree cannot say which is wrong). `at(j)` is frame
/// j's table entry at this pixel. The test is leave-one-out: frame j's
/// L_j against the others' L₋ⱼ = (Σw·L − w_j L_j)/(Σw − w_j), with
/// var(L_j − L₋ⱼ) = 1/w_j + 1/(Σw − w_j). The pixel's χ² = Σw·L² −
/// (Σw·L)²/Σw, summed in the fold's fourth lane, skips the test where
/// every frame agrees. Returns whether it took any out (counted per frame
/// in `dropped`).
fn drop_outliers(s: &mut Sums, frames: usize, at: &dyn Fn(usize) -> [f32; 4], dropped: &[AtomicU64]) -> bool {
    let t2 = OUTLIER_SIGMA * OUTLIER_SIGMA;
    let mut any = false;
    let mut out = 0u64; // frames taken out (bit j), ≤ 64 frames tested
    while s[2] >= 3.0 && s[3] - s[0] * s[0] / s[1] > t2 {
        let mut worst = (t2, usize::MAX);
        for j in 0..frames.min(64) {
            let e = at(j);
            if e[1] <= 0.0 || out & (1 << j) != 0 {
                continue;
            }
            let rest = s[1] - e[1];
            if rest <= 0.0 {
                continue;
            }
            let d = e[0] / e[1] - (s[0] - e[0]) / rest;
            let stat = d * d / (1.0 / e[1] + 1.0 / rest);
            if stat > worst.0 {
                worst = (stat, j);
            }
        }
        let j = worst.1;
        if j == usize::MAX {
            break;
        }
        let e = at(j);
        for (a, b) in s.iter_mut().zip(e) {
            *a -= b;
        }
        out |= 1 << j;
        dropped[j].fetch_add(1, Ordering::Relaxed);
        any = true;
    }
    any
}

/// Pixels a task merges: its sums (27 KB) stay in L1.
const CH: usize = 1024;
/// Frames folded together with the sums in registers.
const BLOCK: usize = 8;

/// One code's (w·L, w, 1 if w > 0, 0) per channel: the four lanes add
/// as one SIMD vector, so a lookup is one load and one add.
type Entry = [[f32; 4]; 3];

/// One pixel channel's running sums: Σw·L, Σw, frames used, 0.
type Sums = [f32; 4];

/// A per-frame code table.
trait Lut: Sync {
    fn entry(&self, z: u16) -> &Entry;
}

/// 8-bit codes: indexing by `u8` needs no bounds check.
impl Lut for [Entry; 256] {
    #[inline(always)]
    fn entry(&self, z: u16) -> &Entry {
        &self[z as u8 as usize]
    }
}

/// Deeper codes: clamped to the table (the stack check keeps them inside).
impl Lut for [Entry] {
    #[inline(always)]
    fn entry(&self, z: u16) -> &Entry {
        &self[(z as usize).min(self.len() - 1)]
    }
}

/// One block's per-frame tables: fixed-size for 8-bit codes (no bounds
/// check in the kernel), slices for deeper ones.
enum BlockLut<'a> {
    Small(Vec<&'a [Entry; 256]>),
    Deep(Vec<&'a [Entry]>),
}

impl<'a> BlockLut<'a> {
    fn new(tables: &'a [Vec<Entry>]) -> Self {
        match tables.iter().map(|t| t.as_slice().try_into().ok()).collect() {
            Some(small) => BlockLut::Small(small),
            None => BlockLut::Deep(tables.iter().map(Vec::as_slice).collect()),
        }
    }
}

/// Adds up to [`BLOCK`] frames into `sums` (one per interleaved sample; the
/// `first` block overwrites them),
/// through a kernel specialised to the block's frame count so that the
/// frame loop unrolls and the sums stay in registers.
fn fold_block(px: &[&[u16]], lut: &BlockLut, sums: &mut [Sums], first: bool) {
    macro_rules! dispatch {
        ($($n:literal)*) => {
            match lut {
                $(BlockLut::Small(t) if px.len() == $n => kernel::<$n, _>(px.try_into().unwrap(), t[..].try_into().unwrap(), sums, first),)*
                $(BlockLut::Deep(t) if px.len() == $n => kernel::<$n, _>(px.try_into().unwrap(), t[..].try_into().unwrap(), sums, first),)*
                _ => unreachable!("blocks hold 1 to {BLOCK} frames"),
            }
        };
    }
    dispatch!(1 2 3 4 5 6 7 8)
}

fn kernel<const N: usize, L: Lut + ?Sized>(px: [&[u16]; N], lut: [&L; N], sums: &mut [Sums], first: bool) {
    // Whole pixels, and every frame sliced to the same count: the compiler
    // then drops the bounds checks from the loop.
    let sums = sums.as_chunks_mut::<3>().0;
    let n = sums.len();
    let px: [&[[u16; 3]]; N] = px.map(|p| &p.as_chunks::<3>().0[..n]);
    for (pixel, out) in sums.iter_mut().enumerate() {
        let mut acc = if first { [[0.0; 4]; 3] } else { *out };
        for j in 0..N {
            let z = px[j][pixel];
            for (c, a) in acc.iter_mut().enumerate() {
                let e = lut[j].entry(z[c])[c];
                for (a, e) in a.iter_mut().zip(e) {
                    *a += e;
                }
            }
        }
        *out = acc;
    }
}
