//! The camera's noise model measured from the stack: gain (electrons at
//! full scale) and read noise by a photon-transfer fit on repeated frames.
//!
//! Frames that repeat an exposure at one gain (a stop stacked for noise,
//! `frames_per_stop` ≥ 2) see the same scene k times, so the spread of each
//! pixel's linearised value x = z_mid · exp(g(z)) across them is the
//! sensor's temporal noise at that x, with no scene in it. The merge's noise
//! model (Janesick, *Photon Transfer*, SPIE 2007, ch. 2; the merge's own
//! formula) is
//!
//!   var x = G·x/k + (G·σ_r/k)² + Δx²/12,
//!
//! k electrons per DN at gain 1, G the frame's gain, Δx the code's quantum
//! in x. Per channel, the pixels' unbiased variances, less the quantum, are
//! averaged in bins of mean x (24 bins over the log range) and the curve
//! var = a·x + b + c·x² is fitted to the bins by weighted least squares
//! (each bin's weight the inverse variance of its mean variance,
//! Σ(k − 1)/(2·v²)); c·x² is what scales with the signal from frame to
//! frame, a light's flicker (Janesick's photon-transfer curve has the same
//! term for pattern noise). Then k = G/a, electrons at full scale
//! W = k·x_full, and σ_r = √b·k/G (= √b/a); their standard errors follow
//! from the fit's covariance (scaled by the Birge ratio). The green channel's (Bayer's two greens: the most pixels)
//! is the estimate the merge uses; all three are reported.

use crate::hdr::response::Response;
use crate::hdr::stack::StackFrame;
use crate::image::RgbImage;

/// A measured noise model.
#[derive(Clone, Debug, PartialEq)]
pub struct NoiseEstimate {
    /// Electrons at full scale, per channel.
    pub full_well_e: [f64; 3],
    /// Its standard error, per channel.
    pub full_well_se: [f64; 3],
    /// Read noise in electrons, per channel (0 where the fit's intercept
    /// is negative: below what the data resolve).
    pub read_noise_e: [f64; 3],
    /// Its standard error, per channel.
    pub read_noise_se: [f64; 3],
    /// Pixel samples used (per channel, summed over groups).
    pub samples: usize,
    /// Groups of repeated frames used.
    pub groups: usize,
}

impl NoiseEstimate {
    /// The green channel's (full well, read noise): what the merge uses.
    pub fn model(&self) -> (f64, f64) {
        (self.full_well_e[1], self.read_noise_e[1])
    }

    /// One line for the report.
    pub fn describe(&self) -> String {
        format!(
            "noise model measured from {} repeated stop(s), {} pixel samples: full well {:.0} ± {:.0} e⁻, read noise {:.1} ± {:.1} e⁻ (green; R/G/B full well {:.0}/{:.0}/{:.0})",
            self.groups,
            self.samples,
            self.full_well_e[1],
            self.full_well_se[1],
            self.read_noise_e[1],
            self.read_noise_se[1],
            self.full_well_e[0],
            self.full_well_e[1],
            self.full_well_e[2],
        )
    }
}

/// Bins of mean x in the fit.
const BINS: usize = 24;

/// Pixels sampled per frame group (a grid).
const GRID: usize = 40_000;

/// A bin needs this many pixels to enter the fit.
const MIN_BIN: f64 = 20.0;

/// Measures the noise model from the frames that repeat an exposure and a
/// gain; `None` if no exposure is repeated or the fit is not determined
/// (fewer than four usable bins, or a slope ≤ 0). Codes at or above 98%
/// of full scale or at or below 1% are left out, as in the merge.
pub fn estimate(images: &[RgbImage], frames: &[StackFrame], response: &Response) -> Option<NoiseEstimate> {
    let mut groups: Vec<Vec<usize>> = Vec::new();
    for (j, f) in frames.iter().enumerate() {
        let same = |g: &Vec<usize>| {
            let h = &frames[g[0]];
            (h.effective_s() / f.effective_s() - 1.0).abs() < 1e-6 && (h.gain / f.gain - 1.0).abs() < 1e-6
        };
        match groups.iter_mut().find(|g| same(g)) {
            Some(g) => g.push(j),
            None => groups.push(vec![j]),
        }
    }
    groups.retain(|g| g.len() >= 2);
    if groups.is_empty() {
        return None;
    }
    let n = response.codes();
    let mid = (n / 2) as f64;
    let (lo, hi) = (
        (0.01 * (n - 1) as f64).round() as usize,
        (0.98 * (n - 1) as f64).round() as usize,
    );
    let mut out = NoiseEstimate {
        full_well_e: [0.0; 3],
        full_well_se: [0.0; 3],
        read_noise_e: [0.0; 3],
        read_noise_se: [0.0; 3],
        samples: 0,
        groups: groups.len(),
    };
    for c in 0..3 {
        let x: Vec<f64> = (0..n).map(|z| mid * response.log_exposure[c][z].exp()).collect();
        let full = x[n - 1];
        let quantum: Vec<f64> = (0..n)
            .map(|z| {
                let dx = (x[(z + 1).min(n - 1)] - x[z.saturating_sub(1)]) / 2.0;
                dx * dx / 12.0
            })
            .collect();
        // (mean x, variance less the quantum, frames) per pixel, as x / G.
        let mut points: Vec<(f64, f64, f64, f64)> = Vec::new();
        for g in &groups {
            let gain = frames[g[0]].gain;
            let px = images[g[0]].pixels.len() / 3;
            let step = (px / GRID).max(1);
            for p in (0..px).step_by(step) {
                let zs: Vec<usize> = g.iter().map(|&j| images[j].pixels[p * 3 + c] as usize).collect();
                if zs.iter().any(|&z| z <= lo || z >= hi) {
                    continue;
                }
                let k = zs.len() as f64;
                let m = zs.iter().map(|&z| x[z]).sum::<f64>() / k;
                let v = zs.iter().map(|&z| (x[z] - m).powi(2)).sum::<f64>() / (k - 1.0);
                let q = zs.iter().map(|&z| quantum[z]).sum::<f64>() / k;
                points.push((m, v - q, k, gain));
            }
        }
        out.samples += points.len();
        let (a, b, cov) = fit(&points, full)?;
        // var = G·x/k + (G σ_r / k)² with x in DN at gain 1 per frame: the
        // slope a is G/k at the groups' gain (their mean, weighted by
        // pixels; one gain is the usual case).
        let gain = points.iter().map(|p| p.3).sum::<f64>() / points.len() as f64;
        let k = gain / a;
        let w = k * full;
        let sigma = b.max(0.0).sqrt() * k / gain;
        out.full_well_e[c] = w;
        out.full_well_se[c] = w * cov[0].sqrt() / a;
        // σ_r = √b / a: d/da = −√b/a², d/db = 1/(2 a √b).
        out.read_noise_se[c] = if b > 0.0 {
            let (da, db) = (-b.sqrt() / (a * a), 1.0 / (2.0 * a * b.sqrt()));
            (da * da * cov[0] + 2.0 * da * db * cov[1] + db * db * cov[2])
                .max(0.0)
                .sqrt()
        } else {
            // The intercept's one-σ upper end, as an upper bound.
            cov[2].sqrt().sqrt() / a
        };
        out.read_noise_e[c] = sigma;
    }
    Some(out)
}

/// Weighted least squares of var = a·x + b + c·x² over bins of log x;
/// returns a, b and the covariance [var a, cov ab, var b], scaled by the
/// fit's reduced χ² where that exceeds 1 (the Birge ratio: a line that
/// does not fit the bins widens its own error bars). The x² term takes up
/// what scales with the signal from frame to frame (a light's flicker, an
/// exposure that jitters) so that it does not pass for shot noise. `full`
/// is x at full scale.
fn fit(points: &[(f64, f64, f64, f64)], full: f64) -> Option<(f64, f64, [f64; 3])> {
    let lo = points
        .iter()
        .map(|p| p.0)
        .fold(f64::INFINITY, f64::min)
        .max(full * 1e-6);
    let span = (full / lo).ln().max(1e-9);
    // Per bin: Σ x, Σ v, count, Σ (k − 1) for the variance of the mean.
    let mut bins = vec![(0.0, 0.0, 0.0, 0.0); BINS];
    for &(m, v, k, _) in points {
        let b = (((m / lo).ln() / span * BINS as f64) as usize).min(BINS - 1);
        let e = &mut bins[b];
        e.0 += m;
        e.1 += v;
        e.2 += 1.0;
        e.3 += k - 1.0;
    }
    // Columns (x, 1, x²), scaled by full scale for conditioning.
    let rows: Vec<([f64; 3], f64, f64)> = bins
        .iter()
        .filter(|b| b.2 >= MIN_BIN && b.1 > 0.0)
        .map(|&(smx, sv, n, dof)| {
            let (x, v) = (smx / n / full, sv / n);
            // var(v̄) = 2 v² / Σ(k − 1): the sample variance of k draws has
            // variance 2σ⁴/(k − 1), averaged over the bin's pixels.
            ([x, 1.0, x * x], v, dof / (2.0 * v * v))
        })
        .collect();
    if rows.len() < 4 {
        return None;
    }
    let mut ata = [0.0f64; 9];
    let mut atb = [0.0f64; 3];
    for (r, v, w) in &rows {
        for i in 0..3 {
            atb[i] += w * r[i] * v;
            for j in 0..3 {
                ata[i * 3 + j] += w * r[i] * r[j];
            }
        }
    }
    let inv = crate::linalg::spd_inverse(&ata, 3)?;
    let p: Vec<f64> = (0..3).map(|i| (0..3).map(|j| inv[i * 3 + j] * atb[j]).sum()).collect();
    let chi2: f64 = rows
        .iter()
        .map(|(r, v, w)| w * (v - (0..3).map(|i| r[i] * p[i]).sum::<f64>()).powi(2))
        .sum();
    let birge = (chi2 / (rows.len() - 3) as f64).max(1.0);
    // Back to x in DN: a' = a / full.
    let a = p[0] / full;
    let b = p[1];
    let cov = [inv[0] * birge / (full * full), inv[1] * birge / full, inv[4] * birge];
    (a > 0.0).then_some((a, b, cov))
}
