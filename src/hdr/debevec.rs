//! Response recovery after Debevec & Malik (SIGGRAPH 1997), solved as a
//! small reduced least-squares problem instead of their dense SVD.
//!
//! Objective, per channel, over samples i and frames j with codes z_ij and
//! effective exposures Δt_j:
//!
//!   Σ_ij w(z_ij) [g(z_ij) − ln E_i − ln Δt_j]²  +  λ' w̄ Σ_z g''(z)²,
//!   subject to g(z_mid) = 0.
//!
//! For fixed g the best ln E_i is the weighted mean of g(z_ij) − ln Δt_j, so
//! E can be eliminated exactly (a Schur complement): each sample adds
//! Aᵢᵀ (D − w wᵀ / Σw) Aᵢ to an n×n normal matrix (n = number of codes, or
//! bins for deep images), where Aᵢ picks the codes the sample hit and D =
//! diag(w). With the pentadiagonal smoothness term this is an n×n SPD system
//! (256×256 for 8-bit), solved by Cholesky in well under a millisecond — the
//! same minimiser as Debevec's (N·P + n)-unknown SVD.
//!
//! g''(z) is the second difference against u = ln(z + ½), not z (see
//! [`super::prior::curvature_stencil`]): a gamma curve is a straight line in u, so the prior
//! no longer flattens the curve near black, where ln X turns fastest in z.
//! Two more steps remove what is left (measured on the simulator's six
//! stops, worst code error over codes 10–245; plain stencil 13%, the ln z
//! stencil 2.4%):
//! - **A free polynomial** ([`super::prior`]): polynomials of degree ≤ 6 in u
//!   over the covered codes cost the prior nothing, so it no longer
//!   straightens sRGB's bend near black (a rank-5 correction to the prior
//!   matrix, solved in the same system);
//! - **The data's low-SNR bias** ([`super::debias`]): near black each code's
//!   observations average to E[ln X | z], several percent (up to ±20% code
//!   to code) from the curve; the bias is integrated from the noise model and
//!   the observations' own exposure density and taken off each observation,
//!   then the curve is solved again.
//!
//! Together, with noise weights: 1.4% at λ = 32 (blue, code 60; red 0.6%,
//! green 0.5%), and 1.03% at the default λ = 1000. An observation may sit
//! between codes (the average of repeated frames, see [`super::samples`]);
//! its row then interpolates g linearly between the two.
//!
//! λ' = λ · (N·P / n) so that λ means the same whatever the sample count,
//! and w̄ is the mean data weight (Debevec weights the smoothness by w(z)
//! too, which relaxes it exactly where the data are noisiest; measured on the
//! simulator, the uniform prior halves the worst-code error);
//! `--lambda auto` picks λ by 5-fold cross-validation over samples. The result
//! is made monotone (pool-adjacent-violators), and the residual and the
//! normal matrix's condition number are reported.

use rayon::prelude::*;

use super::response::{make_monotone_by_counts, Response};
use super::samples::Samples;
use crate::linalg::{cholesky, cholesky_solve, condition_estimate};

/// How data terms are weighted.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Weighting {
    /// Debevec's hat: w(z) = min(z − z_min, z_max − z).
    Hat,
    /// Inverse variance of g(z) from the sensor's noise (a second pass after
    /// a hat solve): var g = var x / x², var x = x/W + (σ_r/W)² + Δx²/12,
    /// x = exp(g(z) − g(z_max)) the exposure relative to full scale.
    Noise {
        /// Electrons at full scale.
        full_well_e: f64,
        /// Read noise, electrons.
        read_noise_e: f64,
    },
}

/// λ: fixed, or chosen by cross-validation.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Lambda {
    /// This value.
    Fixed(f64),
    /// 5-fold cross-validation over a log grid.
    Auto,
}

/// As the command line writes it: the number, or `auto`.
impl std::fmt::Display for Lambda {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Lambda::Fixed(l) => write!(f, "{l}"),
            Lambda::Auto => f.write_str("auto"),
        }
    }
}

/// What recovery reports besides the curve.
#[derive(Clone, Debug, PartialEq)]
pub struct RecoveryReport {
    /// Weighted RMS of the data residual, in ln units, per channel.
    pub residual_rms: [f64; 3],
    /// Condition-number estimate of the normal matrix, per channel.
    pub condition: [f64; 3],
    /// λ used per channel (`--lambda auto` chooses each channel's own).
    pub lambda: [f64; 3],
    /// Codes moved by the monotone projection, per channel.
    pub monotone_fixes: [usize; 3],
    /// The scale: a curve is fixed only up to a factor on exposure, pinned
    /// by g(z_mid) = 0 in each channel, so the map's unit is linearised DN
    /// per second with the middle code at z_mid DN ([`super::UNITS`]). This
    /// is the ln factor that pinning took off the solver's curve, per
    /// channel (0 where the solve already pinned it).
    pub scale_ln: [f64; 3],
    /// Exposure range the curve spans from code 1 to the code below full
    /// scale, in stops (log₂), per channel.
    pub span_stops: [f64; 3],
    /// Samples used.
    pub samples: usize,
    /// Time the solve took (samples already drawn).
    pub elapsed: std::time::Duration,
    /// The response model fitted: `free-form`, `spline/M`, `linear` or
    /// `robertson` ([`super::choose::Model`]).
    pub model: String,
    /// Why the model was chosen (`--method auto`), one line.
    pub choice: Option<String>,
    /// What the user should know about the curve (a deep stack that is not
    /// linear, say).
    pub warnings: Vec<String>,
}

impl RecoveryReport {
    /// An empty report for `samples` samples, to be filled per channel (a
    /// condition number of NaN: none computed).
    pub fn new(samples: usize) -> RecoveryReport {
        RecoveryReport {
            residual_rms: [0.0; 3],
            condition: [f64::NAN; 3],
            lambda: [0.0; 3],
            monotone_fixes: [0; 3],
            scale_ln: [0.0; 3],
            span_stops: [0.0; 3],
            samples,
            elapsed: std::time::Duration::ZERO,
            model: "free-form".into(),
            choice: None,
            warnings: Vec::new(),
        }
    }
}

/// Debevec's hat weight for `z` of `n` codes (0 at both ends).
pub fn hat(z: usize, n: usize) -> f64 {
    let zmax = (n - 1) as f64;
    let z = z as f64;
    if z <= zmax / 2.0 {
        z
    } else {
        zmax - z
    }
}

struct Fit {
    g: Vec<f64>,
    residual: f64,
    condition: f64,
}

fn weights_for(n: usize, weighting: Weighting, previous: Option<&[f64]>) -> Vec<f64> {
    let h: Vec<f64> = (0..n).map(|z| hat(z, n)).collect();
    let (
        Weighting::Noise {
            full_well_e,
            read_noise_e,
        },
        Some(g),
    ) = (weighting, previous)
    else {
        return h;
    };
    let top = g[n - 1];
    let mut w: Vec<f64> = (0..n)
        .map(|z| {
            if z == 0 || z == n - 1 {
                return 0.0;
            }
            let x = (g[z] - top).exp();
            let dx = ((g[z + 1] - top).exp() - (g[z - 1] - top).exp()).abs() / 2.0;
            let var_x = x / full_well_e + (read_noise_e / full_well_e).powi(2) + dx * dx / 12.0;
            x * x / var_x
        })
        .collect();
    // Same mean as the hat, so that λ keeps its meaning.
    let (mh, mw) = (h.iter().sum::<f64>(), w.iter().sum::<f64>());
    if mw > 0.0 {
        w.iter_mut().for_each(|v| *v *= mh / mw);
    }
    w
}

/// What a solve adds to Debevec–Malik's objective (empty: nothing).
#[derive(Clone, Copy)]
struct Extra<'a> {
    /// Columns the prior leaves unpenalised ([`super::prior`]).
    free: &'a [Vec<f64>],
    /// Each bin's expected bias, taken off the targets of the observations
    /// at it ([`super::debias`]).
    offset: &'a [f64],
}

/// Solves channel `c` with data weights `w` and smoothness `lambda` over
/// the samples `subset` admits, with `extra` ([`Extra`]).
fn solve(
    s: &Samples,
    c: usize,
    w: &[f64],
    lambda: f64,
    subset: &(dyn Fn(usize) -> bool + Sync),
    condition: bool,
    extra: Extra,
) -> Option<Fit> {
    let Extra { free, offset } = extra;
    let n = w.len();
    let mid = n / 2;
    let mut a = vec![0.0f64; n * n];
    let mut b = vec![0.0f64; n];
    let mut used = 0usize;
    let mut pix = Vec::with_capacity(s.frames());
    let mut sum_wa: Vec<(usize, f64)> = Vec::with_capacity(2 * s.frames());
    for i in (0..s.len()).filter(|&i| subset(i)) {
        pix.clear();
        pix.extend((0..s.frames()).filter_map(|j| observation(s, i, j, c, w)));
        if pix.len() < 2 {
            continue;
        }
        used += pix.len();
        // Each observation's row a picks g at its (fractional) code by linear
        // interpolation, so the sample adds Aᵀ(D − w wᵀ/W)A and
        // Aᵀ(D − w wᵀ/W)·ln Δt, with Aᵀw = Σ_o w_o a_o accumulated sparsely.
        let wsum: f64 = pix.iter().map(|o| o.w).sum();
        // An observation's bias (super::debias) is taken off its target.
        let y_of = |o: &Observation| {
            s.log_t[o.frame]
                - o.row()
                    .map(|(z, a)| a * offset.get(z).copied().unwrap_or(0.0))
                    .sum::<f64>()
        };
        let sum_wy: f64 = pix.iter().map(|o| o.w * y_of(o)).sum();
        sum_wa.clear();
        for o in &pix {
            let y = y_of(o);
            for (zi, ai) in o.row() {
                b[zi] += o.w * ai * y;
                for (zk, ak) in o.row() {
                    a[zi * n + zk] += o.w * ai * ak;
                }
                match sum_wa.iter_mut().find(|e| e.0 == zi) {
                    Some(e) => e.1 += o.w * ai,
                    None => sum_wa.push((zi, o.w * ai)),
                }
            }
        }
        for &(zi, si) in &sum_wa {
            b[zi] -= si * sum_wy / wsum;
            for &(zk, sk) in &sum_wa {
                a[zi * n + zk] -= si * sk / wsum;
            }
        }
    }
    if used == 0 {
        return None;
    }
    // λ = 0 leaves codes that no sample hit undetermined (a singular
    // system): keep a vanishing coupling so that they are interpolated.
    let lam = lambda.max(1e-6) * used as f64 / n as f64;
    // Uniform smoothness weight (the mean data weight), not Debevec's w(z):
    // w(z) is smallest exactly where the data are least reliable — near
    // black and full scale — which is where the curve most needs the prior.
    let wbar = w.iter().sum::<f64>() / n as f64;
    if !super::prior::add_prior(&mut a, n, lam * wbar, free) {
        return solve(s, c, w, lambda, subset, condition, Extra { free: &[], offset });
    }
    for k in 0..n {
        a[mid * n + k] = 0.0;
        a[k * n + mid] = 0.0;
    }
    a[mid * n + mid] = 1.0;
    b[mid] = 0.0;
    // Data-only codes with no data and no smoothness cannot happen: the
    // smoothness term couples every code to its neighbours.
    let l = match cholesky(&a, n) {
        Some(l) => l,
        None if !free.is_empty() => return solve(s, c, w, lambda, subset, condition, Extra { free: &[], offset }),
        None => return None,
    };
    let g = cholesky_solve(&l, n, &b);
    let condition = if condition {
        condition_estimate(&a, &l, n)
    } else {
        f64::NAN
    };
    let residual = residual(s, c, &g, w, subset, offset);
    Some(Fit { g, residual, condition })
}

/// One usable observation: frame, bins z0 and z1 = z0 + 1 with the
/// interpolation fraction t, and the weight (interpolated likewise).
struct Observation {
    frame: usize,
    z0: usize,
    z1: usize,
    t: f64,
    w: f64,
}

impl Observation {
    /// The nonzero entries of its row: g(position) = (1 − t)·g(z0) + t·g(z1).
    fn row(&self) -> impl Iterator<Item = (usize, f64)> {
        [(self.z0, 1.0 - self.t), (self.z1, self.t)]
            .into_iter()
            .filter(|e| e.1 != 0.0)
    }
}

/// Sample `i`'s observation in frame `j`, or `None` where its weight is 0.
fn observation(s: &Samples, i: usize, j: usize, c: usize, w: &[f64]) -> Option<Observation> {
    let p = s.position(i, j, c);
    let z0 = p.floor() as usize;
    let z1 = (z0 + 1).min(w.len() - 1);
    let t = if z1 > z0 { p - z0 as f64 } else { 0.0 };
    // An average of k frames has 1/k of one frame's variance.
    let k = s.repeats[j] as f64;
    let wt = ((1.0 - t) * w[z0] + t * w[z1]) * k;
    // Both ends must carry weight: an average touching a clipped or black
    // code is itself biased by the clip.
    (w[z0] > 0.0 && (t == 0.0 || w[z1] > 0.0) && wt > 0.0).then_some(Observation {
        frame: j,
        z0,
        z1,
        t,
        w: wt,
    })
}

/// Sample `i`'s data terms (weight, g(position) − ln Δt + offset), one per
/// usable observation, against the targets less `offset` (the bias the solve
/// took off; empty: none).
fn sample_terms(s: &Samples, i: usize, c: usize, g: &[f64], w: &[f64], offset: &[f64]) -> Vec<(f64, f64)> {
    (0..s.frames())
        .filter_map(|j| observation(s, i, j, c, w))
        .map(|o| {
            let off: f64 = o.row().map(|(z, a)| a * offset.get(z).copied().unwrap_or(0.0)).sum();
            (
                o.w,
                o.row().map(|(z, a)| a * g[z]).sum::<f64>() - s.log_t[o.frame] + off,
            )
        })
        .collect()
}

/// The weighted mean of a sample's terms: its ln E.
fn weighted_mean(terms: &[(f64, f64)]) -> f64 {
    terms.iter().map(|t| t.0 * t.1).sum::<f64>() / terms.iter().map(|t| t.0).sum::<f64>()
}

/// Weighted RMS of the data residual (ln units), against the targets less
/// `offset` (the bias the solve took off; empty: none).
fn residual(s: &Samples, c: usize, g: &[f64], w: &[f64], subset: &dyn Fn(usize) -> bool, offset: &[f64]) -> f64 {
    let (mut num, mut den) = (0.0, 0.0);
    for i in (0..s.len()).filter(|&i| subset(i)) {
        let terms = sample_terms(s, i, c, g, w, offset);
        if terms.len() < 2 {
            continue;
        }
        let ln_e = weighted_mean(&terms);
        for (wt, v) in terms {
            num += wt * (v - ln_e).powi(2);
            den += wt;
        }
    }
    if den > 0.0 {
        (num / den).sqrt()
    } else {
        f64::NAN
    }
}

/// One channel's result: curve, residual, condition, λ, monotone fixes.
type ChannelFit = (Vec<f64>, f64, f64, f64, usize);

/// Default λ.
pub const DEFAULT_LAMBDA: f64 = 1000.0;

/// Recovers the response from samples (Debevec–Malik only). Returns `None`
/// if the samples carry no usable pair (every pixel clipped or black in all
/// but one frame).
pub fn recover(s: &Samples, weighting: Weighting, lambda: Lambda) -> Option<(Response, RecoveryReport)> {
    recover_with(s, weighting, lambda, true, super::debias::ROUNDS)
}

/// [`recover`] for scoring a held-out fold: no condition number (30 power
/// and 30 inverse iterations per channel, reported for the final fit only)
/// and one debiasing round instead of [`super::debias::ROUNDS`] (the second
/// moves the curve by a fraction of the first's correction: a fold's score
/// compares model families, which that does not reorder).
pub fn recover_for_scoring(s: &Samples, weighting: Weighting, lambda: Lambda) -> Option<(Response, RecoveryReport)> {
    recover_with(s, weighting, lambda, false, 1)
}

fn recover_with(
    s: &Samples,
    weighting: Weighting,
    lambda: Lambda,
    condition: bool,
    rounds: usize,
) -> Option<(Response, RecoveryReport)> {
    let started = std::time::Instant::now();
    let n = s.bins;
    let mut curves: [Vec<f64>; 3] = Default::default();
    let mut report = RecoveryReport::new(s.len());
    // Channels are independent: solve them in parallel.
    let per_channel: Vec<Option<ChannelFit>> = (0..3usize)
        .into_par_iter()
        .map(|c| {
            let mut w = weights_for(n, Weighting::Hat, None);
            let noise = matches!(weighting, Weighting::Noise { .. });
            // Polynomials in ln z over the covered codes cost the prior
            // nothing (super::prior).
            // The noise weights are positive wherever the hat is, so one
            // basis serves every solve.
            let counts = s.code_counts(c);
            let free =
                super::prior::free_basis(n, &|z| f64::from(counts[z]) >= super::prior::MIN_SUPPORT && w[z] > 0.0);
            let lam = match lambda {
                Lambda::Fixed(l) => l,
                Lambda::Auto => cv::choose_lambda(s, c, &w, &free),
            };
            let mut fit = solve(
                s,
                c,
                &w,
                lam,
                &|_| true,
                condition && !noise,
                Extra {
                    free: &free,
                    offset: &[],
                },
            )?;
            if let Weighting::Noise {
                full_well_e,
                read_noise_e,
            } = weighting
            {
                w = weights_for(n, weighting, Some(&fit.g));
                // The data's low-SNR bias, from the noise model and the last
                // curve, taken off the observations (super::debias).
                for round in 0..rounds {
                    let bias = super::debias::bias(s, c, &fit.g, &w, full_well_e, read_noise_e);
                    let last = round + 1 == rounds;
                    fit = solve(
                        s,
                        c,
                        &w,
                        lam,
                        &|_| true,
                        condition && last,
                        Extra {
                            free: &free,
                            offset: &bias,
                        },
                    )?;
                }
            }
            let fixes = make_monotone_by_counts(&mut fit.g, &counts);
            Some((fit.g, fit.residual, fit.condition, lam, fixes))
        })
        .collect();
    for (c, res) in per_channel.into_iter().enumerate() {
        let (g, residual, condition, lam, fixes) = res?;
        report.monotone_fixes[c] = fixes;
        report.residual_rms[c] = residual;
        report.condition[c] = condition;
        report.lambda[c] = lam;
        curves[c] = g;
    }
    let mut r = Response {
        bits: s.bits,
        log_exposure: s.expand(curves),
    };
    report.scale_ln = r.normalise();
    report.span_stops = r.span_stops();
    report.elapsed = started.elapsed();
    Some((r, report))
}

/// The weighted RMS data residual (ln units) of the per-bin curve `g` in
/// channel `c` over every sample, with data weights `w`: what
/// [`RecoveryReport::residual_rms`] holds, for a curve from any method.
pub(super) fn data_residual(s: &Samples, c: usize, g: &[f64], w: &[f64]) -> f64 {
    residual(s, c, g, w, &|_| true, &[])
}

mod cv;

#[cfg(test)]
mod tests;
