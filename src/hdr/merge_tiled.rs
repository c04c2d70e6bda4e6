//! The in-cache merge: every frame decoded, each pixel folded over all
//! frames with its sums in registers, the result written once.
//!
//! Same estimator and bounds as the streaming [`super::merge::Merger`] (it
//! uses the same per-code tables and [`super::merge::finalize`]), but memory
//! traffic is one read of each frame plus one write of the map, instead of a
//! read-modify-write of 39 bytes a pixel per frame — the streaming merge is
//! bound by that traffic. Used when the decoded stack fits in memory.

use rayon::prelude::*;

use super::merge::{code_limits, finalize, frame_tables, MergeOptions, MergeWeighting, Tables};
use super::radiance::{RadianceMap, RadianceMeta};
use super::response::Response;
use super::stack::StackFrame;
use crate::error::Error;
use crate::io::png::RgbImage;

/// Merges decoded frames (all the same size and depth as the response).
pub fn merge_images(
    images: &[RgbImage],
    frames: &[StackFrame],
    response: &Response,
    opts: &MergeOptions,
    camera_id: &str,
) -> Result<RadianceMap, Error> {
    let first = images.first().ok_or_else(|| Error::bad_input("<stack>", "no frames"))?;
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
    let lo_clip: Vec<[f32; 3]> = tables
        .iter()
        .map(|t| std::array::from_fn(|c| t.value[c][clip as usize]))
        .collect();
    let hi_dark: Vec<[f32; 3]> = tables
        .iter()
        .map(|t| std::array::from_fn(|c| t.value[c][dark as usize]))
        .collect();
    let hat = matches!(opts.weighting, MergeWeighting::Hat);
    // One flat table: for frame j, channel c and code z, (w·L, w) — w·ln L
    // for the hat — with w = 0 where the code is clipped or dark.
    let stride = codes;
    let mut lut = vec![[0f32; 2]; images.len() * 3 * stride];
    for (j, t) in tables.iter().enumerate() {
        for c in 0..3 {
            let base = (j * 3 + c) * stride;
            for z in 0..codes {
                let (l, wt) = (t.value[c][z], t.weight[c][z]);
                lut[base + z] = [wt * if hat { l.ln() } else { l }, wt];
            }
        }
    }
    let pixels: Vec<&[u16]> = images.iter().map(|im| im.pixels.as_slice()).collect();
    let started = std::time::Instant::now();
    let mut map = RadianceMap::zeros(w, h);
    const CH: usize = 1 << 12;
    map.rgb
        .par_chunks_mut(CH)
        .zip(map.variance.par_chunks_mut(CH))
        .zip(map.valid.par_chunks_mut(CH))
        .zip(map.flags.par_chunks_mut(CH))
        .enumerate()
        .for_each(|(chunk, (((rgb, var), valid), flags))| {
            let base = chunk * CH;
            for k in 0..rgb.len() {
                let p = (base + k) * 3;
                let mut v = u8::MAX;
                for c in 0..3 {
                    let (mut swl, mut sw, mut count) = (0f32, 0f32, 0u8);
                    let mut missed = false;
                    for (j, px) in pixels.iter().enumerate() {
                        let z = px[p + c] as usize;
                        let [a, wt] = lut[(j * 3 + c) * stride + z];
                        swl += a;
                        sw += wt;
                        count = count.saturating_add((wt > 0.0) as u8);
                        missed |= wt == 0.0;
                    }
                    // Bounds only matter for pixels no frame measured.
                    let mut bound = 0f32;
                    if count == 0 && missed {
                        for (j, px) in pixels.iter().enumerate() {
                            let z = px[p + c] as u32;
                            if z >= clip {
                                bound = bound.max(lo_clip[j][c]);
                            } else if z <= dark && bound <= 0.0 {
                                bound = -(if bound < 0.0 {
                                    (-bound).min(hi_dark[j][c])
                                } else {
                                    hi_dark[j][c]
                                });
                            }
                        }
                    }
                    let (val, variance, flag) = finalize(swl, sw, bound, count, hat);
                    rgb[k][c] = val;
                    var[k][c] = variance;
                    flags[k] |= flag;
                    v = v.min(count);
                }
                valid[k] = v;
            }
        });
    tracing::debug!(fold = ?started.elapsed(), frames = images.len(), "in-cache merge");
    map.meta = RadianceMeta {
        units: "camera DN per second at gain 1 (linearised; g(z_mid) = ln z_mid)".into(),
        exposures_s: frames.iter().map(|f| f.effective_s()).collect(),
        camera_id: camera_id.into(),
    };
    Ok(map)
}
