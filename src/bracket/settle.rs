//! Has the exposure settled? Frame statistics and the settle check.
//!
//! UVC frames carry no record of their exposure, and a change lands 2–5
//! frames late, so after draining and skipping the profile's settle frames
//! the executor checks a window of W frames:
//! 1. **Consistent:** every frame's mean code is within tolerance of the
//!    window's median. The tolerance is 3% (plus one code) normally; when the
//!    exposure is shorter than one flicker period of the configured mains
//!    (1/(2f)), frames legitimately differ, and the tolerance widens to 40%.
//! 2. **Moved:** compared with the previous stop (exposure ratio r), the
//!    window's mean moved in the expected direction by at least
//!    max(1, 2%·min(|r − 1|, 1)) of full scale — unless the move is
//!    unobservable (brighter from below 5% or above 85% of full scale, darker
//!    from below 10%).
//! 3. **Ratio** (when the profile has a response curve): the median per-pixel
//!    ratio of linearised values, over pixels well exposed (25–90% of full
//!    scale) in both, is within
//!    15% (40% under flicker) of the expected ratio of effective exposures.

use crate::image::Frame;
use crate::stats::high_median;

/// Subsampling stride for statistics (every `STRIDE`-th pixel in x and y).
pub const STRIDE: u32 = 4;

/// A circle in pixels (region of interest).
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize)]
pub struct Roi {
    /// Centre x.
    pub cx: f64,
    /// Centre y.
    pub cy: f64,
    /// Radius.
    pub r: f64,
}

/// Inverse camera response: code → relative linear exposure, per channel.
#[derive(Clone, Debug)]
pub struct Linearizer {
    /// `table[c][code]`.
    pub table: [Vec<f64>; 3],
}

impl Linearizer {
    /// From a response curve f: x = f⁻¹(code / max).
    pub fn from_fn(bits: u8, inverse: impl Fn(f64) -> f64) -> Self {
        let max = ((1u32 << bits) - 1) as f64;
        let t: Vec<f64> = (0..=max as u32).map(|c| inverse(c as f64 / max)).collect();
        Linearizer {
            table: [t.clone(), t.clone(), t],
        }
    }

    /// The sRGB curve ([`crate::units::srgb_decode`]), every channel.
    pub fn srgb(bits: u8) -> Self {
        Self::from_fn(bits, crate::units::srgb_decode)
    }

    /// A linear (RAW) response, every channel.
    pub fn linear(bits: u8) -> Self {
        Self::from_fn(bits, |y| y)
    }
}

/// Statistics of one frame over the ROI, on a subsampled grid.
#[derive(Clone, Debug)]
pub struct FrameStats {
    /// Mean code over all channels.
    pub mean: f64,
    /// Fraction of ROI pixel channels at or above the clip level.
    pub clipped: f64,
    /// Fraction of ROI pixel channels at or below the dark level.
    pub dark: f64,
    /// The subsampled codes (for pixelwise ratios and `--auto`).
    pub samples: Vec<u16>,
    /// Full-scale code.
    pub max_code: u16,
}

/// Computes [`FrameStats`]. `clip` and `dark` are fractions of full scale.
/// Clipped and dark fractions count every ROI pixel (a sun's reflection can
/// be a pixel wide); `samples` keep every `STRIDE`-th pixel.
pub fn frame_stats(frame: &Frame, roi: Option<Roi>, clip: f64, dark: f64) -> FrameStats {
    frame_stats_strided(frame, roi, clip, dark, STRIDE)
}

/// [`frame_stats`] keeping every `stride`-th pixel in `samples`.
pub fn frame_stats_strided(frame: &Frame, roi: Option<Roi>, clip: f64, dark: f64, stride: u32) -> FrameStats {
    let stride = stride.max(1);
    let max = frame.max_code();
    let (clip_code, dark_code) = ((clip * max as f64).round() as u16, (dark * max as f64).round() as u16);
    let (mut x0, mut x1, mut y0, mut y1) = (0u32, frame.width, 0u32, frame.height);
    if let Some(r) = roi {
        x0 = (r.cx - r.r).floor().max(0.0) as u32;
        y0 = (r.cy - r.r).floor().max(0.0) as u32;
        x1 = ((r.cx + r.r).ceil() as u32 + 1).min(frame.width);
        y1 = ((r.cy + r.r).ceil() as u32 + 1).min(frame.height);
    }
    let mut samples = Vec::new();
    let (mut n, mut clipped, mut darkn) = (0usize, 0usize, 0usize);
    for y in y0..y1 {
        for x in x0..x1 {
            if let Some(r) = roi {
                let (dx, dy) = (x as f64 - r.cx, y as f64 - r.cy);
                if dx * dx + dy * dy > r.r * r.r {
                    continue;
                }
            }
            let keep = x % stride == 0 && y % stride == 0;
            for c in 0..3 {
                let v = frame.at(x, y, c);
                n += 1;
                clipped += (v >= clip_code) as usize;
                darkn += (v <= dark_code) as usize;
                if keep {
                    samples.push(v);
                }
            }
        }
    }
    let mean = samples.iter().map(|&v| v as f64).sum::<f64>() / samples.len().max(1) as f64;
    let n = n.max(1) as f64;
    FrameStats {
        mean,
        clipped: clipped as f64 / n,
        dark: darkn as f64 / n,
        samples,
        max_code: max,
    }
}

/// The previous stop, for the direction and ratio checks.
#[derive(Clone, Debug)]
pub struct Previous {
    /// Its window's mean statistics (last frame's samples).
    pub stats: FrameStats,
    /// Its effective exposure (time × gain × T), seconds.
    pub effective_s: f64,
}

/// Settle-check settings.
#[derive(Clone, Debug)]
pub struct SettleCheck<'a> {
    /// Mains frequency (0 = no flicker expected).
    pub mains_hz: f64,
    /// Response, for the ratio check.
    pub linearizer: Option<&'a Linearizer>,
}

impl SettleCheck<'_> {
    /// Checks a window; `Err` says what failed, in words for the operator.
    pub fn check(
        &self,
        window: &[FrameStats],
        exposure_s: f64,
        effective_s: f64,
        prev: Option<&Previous>,
    ) -> Result<(), String> {
        let flicker = self.mains_hz > 0.0 && exposure_s < 1.0 / (2.0 * self.mains_hz);
        let means: Vec<f64> = window.iter().map(|s| s.mean).collect();
        let med = high_median(&mut means.clone()).unwrap_or(f64::NAN);
        let tol = if flicker { 0.40 } else { 0.03 } * med + 1.0;
        if let Some(bad) = means.iter().find(|m| (*m - med).abs() > tol) {
            return Err(format!(
                "frame means {:?} disagree (one is {bad:.1}, median {med:.1}, tolerance ±{tol:.1}): frames still changing",
                means.iter().map(|m| (m * 10.0).round() / 10.0).collect::<Vec<_>>()
            ));
        }
        let Some(prev) = prev else { return Ok(()) };
        let ratio = effective_s / prev.effective_s;
        let mean_now = means.iter().sum::<f64>() / means.len().max(1) as f64;
        let full = window[0].max_code as f64;
        if (ratio - 1.0).abs() > 0.05 {
            let moved = mean_now - prev.stats.mean;
            let up = ratio > 1.0;
            // Near full scale a brighter exposure cannot raise the mean much,
            // near black a darker one cannot lower it, and from black a
            // brighter one may still be black: unobservable.
            let observable = if up {
                (0.05 * full..0.85 * full).contains(&prev.stats.mean)
            } else {
                prev.stats.mean > 0.10 * full
            };
            // A change by a factor r moves a mid-grey mean by well over
            // 2%·|r − 1| of full scale under any usual tone curve; frame means
            // over thousands of samples are far more precise than that.
            let min_step = (0.02 * full * (ratio - 1.0).abs().min(1.0)).max(1.0);
            if observable && ((up && moved < min_step) || (!up && -moved < min_step)) {
                return Err(format!(
                    "brightness went from {:.1} to {mean_now:.1} but the exposure changed {ratio:.2}×: the new exposure has not arrived, or the control is stuck",
                    prev.stats.mean
                ));
            }
        }
        if let Some(lin) = self.linearizer {
            if let Some(measured) = pixel_ratio(lin, &prev.stats, window.last().unwrap_or(&window[0]), ratio) {
                let tol = if flicker { 0.40 } else { 0.15 };
                if (measured / ratio - 1.0).abs() > tol {
                    return Err(format!(
                        "linearised brightness ratio {measured:.3} differs from the expected {ratio:.3} by more than {:.0}%",
                        tol * 100.0
                    ));
                }
            }
        }
        Ok(())
    }
}

/// Median ratio lin(b)/lin(a) over the samples that the frame expected to
/// be brighter (b when `expected` ≥ 1) shows well exposed, 25–90% of full
/// scale, and the other shows above black and below full scale.
///
/// The window is on one frame only. On both noisy codes at once it keeps
/// the pixels whose noise pulls the ratio in: at the paper's 15× step (1/30
/// → 1/2 s) a tone curve leaves only a few codes that can sit in the window
/// in both frames, and with a sensor of 3000 e⁻ and 8 e⁻ read noise a true
/// 15.0 read 12.4. The dim frame's linearised code is its signal plus
/// zero-median noise (the curve's inverse undoes the tone curve's lift of
/// read noise), so each pixel's ratio has the true ratio as its median, and
/// so has their mixture. The window's floor is high because the tone curve
/// lifts read noise far above black in code (with γ = 2.2, 4 e⁻ of read
/// noise in a 12k e⁻ well reads as code ≈ 17 of 255). A stale frame, whose
/// ratio is 1, reads as 1 and fails.
///
/// A pixel counts only if its dim code is *resolved*: at or above the
/// first code whose step to the next is at most 10% of its value
/// ([`resolved_floor`]). At a 1000× step (an ND 3.0 stop) on 8-bit sRGB
/// codes a well-exposed pixel falls to code 1–3, whose quantised ratios are
/// off by up to 2×: such a step is unobservable, not a failure. A stale
/// frame keeps its codes, so it stays observable and still reads 1. `None`
/// if fewer than 50 such samples: then the ratio is unobservable and not
/// checked.
pub fn pixel_ratio(lin: &Linearizer, a: &FrameStats, b: &FrameStats, expected: f64) -> Option<f64> {
    if a.samples.len() != b.samples.len() || !(expected.is_finite() && expected > 0.0) {
        return None;
    }
    let max = a.max_code;
    let (lo, hi) = ((0.25 * max as f64) as u16, (0.90 * max as f64) as u16);
    let floor = lin.table.each_ref().map(|t| resolved_floor(t));
    let mut ratios: Vec<f64> = a
        .samples
        .iter()
        .zip(&b.samples)
        .enumerate()
        .filter(|(i, (&x, &y))| {
            let (bright, dim) = if expected >= 1.0 { (y, x) } else { (x, y) };
            let resolved = lin.table[i % 3].get(dim as usize).is_some_and(|v| *v >= floor[i % 3]);
            (lo..=hi).contains(&bright) && dim < max && resolved
        })
        .filter_map(|(i, (&x, &y))| {
            let t = &lin.table[i % 3];
            let (lx, ly) = (*t.get(x as usize)?, *t.get(y as usize)?);
            (lx > 0.0).then(|| ly / lx)
        })
        .collect();
    (ratios.len() >= 50).then(|| high_median(&mut ratios).unwrap_or(f64::NAN))
}

/// The smallest linear value whose code is resolved: the first code c with
/// 0 < table\[c\] and table\[c + 1\] − table\[c\] ≤ 0.1 · table\[c\] (a one-code
/// error is at most 10%); infinite when no code is.
pub fn resolved_floor(table: &[f64]) -> f64 {
    table
        .windows(2)
        .find(|w| w[0] > 0.0 && w[1] - w[0] <= 0.1 * w[0])
        .map_or(f64::INFINITY, |w| w[0])
}

#[cfg(test)]
mod tests {
    use super::*;

    fn stats(mean: f64) -> FrameStats {
        FrameStats {
            mean,
            clipped: 0.0,
            dark: 0.0,
            samples: vec![mean as u16; 300],
            max_code: 255,
        }
    }

    #[test]
    fn stale_frame_in_window_fails_consistency() {
        let c = SettleCheck {
            mains_hz: 0.0,
            linearizer: None,
        };
        assert!(c
            .check(&[stats(100.0), stats(100.5), stats(99.8)], 0.01, 0.01, None)
            .is_ok());
        let e = c
            .check(&[stats(50.0), stats(100.0), stats(100.0)], 0.01, 0.01, None)
            .unwrap_err();
        assert!(e.contains("still changing"), "{e}");
    }

    #[test]
    fn flicker_widens_tolerance_only_for_short_exposures() {
        let c = SettleCheck {
            mains_hz: 50.0,
            linearizer: None,
        };
        let w = [stats(100.0), stats(120.0), stats(85.0)];
        assert!(c.check(&w, 1.0 / 200.0, 1.0 / 200.0, None).is_ok());
        assert!(c.check(&w, 1.0 / 30.0, 1.0 / 30.0, None).is_err());
    }

    #[test]
    fn unmoved_brightness_is_caught() {
        let c = SettleCheck {
            mains_hz: 0.0,
            linearizer: None,
        };
        let prev = Previous {
            stats: stats(60.0),
            effective_s: 0.005,
        };
        let e = c
            .check(&[stats(60.0), stats(60.0), stats(60.0)], 0.01, 0.01, Some(&prev))
            .unwrap_err();
        assert!(e.contains("stuck"), "{e}");
        assert!(c
            .check(&[stats(90.0), stats(90.0), stats(90.0)], 0.01, 0.01, Some(&prev))
            .is_ok());
        // Both saturated: direction unobservable, accepted.
        let prev = Previous {
            stats: stats(254.0),
            effective_s: 0.5,
        };
        assert!(c.check(&vec![stats(254.0); 3], 1.0, 1.0, Some(&prev)).is_ok());
    }

    #[test]
    fn pixel_ratio_is_unbiased_for_a_noisy_sensor_at_a_15x_step() {
        // A γ = 2.2 camera with 3000 e⁻ at full scale and 8 e⁻ read noise,
        // 1/30 s → 1/2 s over a scene spanning three decades.
        let lin = Linearizer::from_fn(8, |y| y.powf(2.2));
        let mut rng = crate::rng::Rng::new(7);
        let mut draw = |x: f64| {
            let e = (x * 3000.0 + 8.0 * rng.normal() + (x * 3000.0).sqrt() * rng.normal()).max(0.0);
            ((e / 3000.0).min(1.0).powf(1.0 / 2.2) * 255.0).round() as u16
        };
        let (mut a, mut b) = (Vec::new(), Vec::new());
        for k in 0..30_000 {
            let x = 10f64.powf(-3.0 + 3.0 * (k / 3) as f64 / 10_000.0) / 15.0;
            a.push(draw(x));
            b.push(draw(15.0 * x));
        }
        let frame = |samples: Vec<u16>| FrameStats { samples, ..stats(0.0) };
        let (fa, fb) = (frame(a), frame(b));
        let r = pixel_ratio(&lin, &fa, &fb, 15.0).expect("enough samples");
        assert!((r / 15.0 - 1.0).abs() < 0.05, "measured {r:.2} for 15");
        // A stale frame (the exposure not yet changed) still reads as ≈ 1.
        let stale = pixel_ratio(&lin, &fa, &fa.clone(), 15.0).expect("enough samples");
        assert!((stale - 1.0).abs() < 0.05, "stale frame read {stale:.2}");
    }

    #[test]
    fn a_1000x_nd_step_on_8_bit_codes_is_unobservable_not_a_false_failure() {
        // 8-bit sRGB, a scene over three decades, then an ND 3.0 stop: the
        // well-exposed pixels fall to codes 0–3, whose ratios are off by up
        // to 2×. The ratio is not checked rather than read wrong.
        let lin = Linearizer::srgb(8);
        let code = |x: f64| (crate::units::srgb_encode(x) * 255.0).round() as u16;
        let (mut a, mut b) = (Vec::new(), Vec::new());
        for k in 0..30_000 {
            let x = 10f64.powf(-3.0 + 3.0 * (k / 3) as f64 / 10_000.0);
            a.push(code(x));
            b.push(code(x / 1000.0));
        }
        let frame = |samples: Vec<u16>| FrameStats { samples, ..stats(0.0) };
        assert_eq!(pixel_ratio(&lin, &frame(a.clone()), &frame(b), 1e-3), None);
        // The same scene at a 15× step is still measured, and right.
        let c: Vec<u16> = (0..30_000)
            .map(|k| code(10f64.powf(-3.0 + 3.0 * (k / 3) as f64 / 10_000.0) / 15.0))
            .collect();
        let r = pixel_ratio(&lin, &frame(a), &frame(c), 1.0 / 15.0).expect("observable");
        assert!((r * 15.0 - 1.0).abs() < 0.05, "measured 1/{:.2} for 1/15", 1.0 / r);
    }

    #[test]
    fn the_resolved_floor_is_where_a_code_step_is_a_tenth() {
        // Linear 8-bit: value c/255 has step 1/255, resolved from c = 10.
        let t: Vec<f64> = (0..=255).map(|c| c as f64 / 255.0).collect();
        assert_eq!(resolved_floor(&t), 10.0 / 255.0);
        assert_eq!(resolved_floor(&[0.0, 1.0]), f64::INFINITY);
    }

    #[test]
    fn ratio_check_uses_the_response() {
        let lin = Linearizer::from_fn(8, |y| y * y);
        let c = SettleCheck {
            mains_hz: 0.0,
            linearizer: Some(&lin),
        };
        // Code 100 → 200 under y = sqrt(x): linear ratio 4.
        let prev = Previous {
            stats: stats(100.0),
            effective_s: 0.01,
        };
        assert!(c.check(&vec![stats(200.0); 3], 0.04, 0.04, Some(&prev)).is_ok());
        let e = c.check(&vec![stats(200.0); 3], 0.02, 0.02, Some(&prev)).unwrap_err();
        assert!(e.contains("ratio"), "{e}");
    }
}
