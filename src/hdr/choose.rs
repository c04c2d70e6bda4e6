//! The response model chosen by the data: linear, a smooth spline
//! ([`super::spline`]) or Debevec–Malik's free-form curve
//! ([`super::debevec`]), by how well each predicts held-out samples.
//!
//! Cross-validation, 5 folds. The folds are bands of radiance (ln E under
//! the linear model, 0.1 wide, band mod 5), as `--lambda auto` does
//! ([`super::debevec`]'s `cv`): a flat patch puts many samples on the same
//! codes, and dealt in turn it would sit in every fold and reward a curve
//! that fits its noise. Each model is fitted on four folds and scored on the
//! fifth by the held-out residual: per sample, g(z_ij) − ln Δt_j less its own
//! weighted mean (its ln E), weighted by the noise model's inverse variance
//! of g (shot, read and code quantisation noise, on one reference curve), so
//! every model is scored with the same weights on the same observations.
//!
//! The candidates, simplest first: linear (no parameter), then at 8 bits
//! the free-form curve (256 codes, 256 unknowns: the data support one per
//! code, and its low-SNR debias follows sRGB's toe, which a spline fitted
//! from 8 steps up only extrapolates), at 10 bits and more splines of 1, 2,
//! 4, …, 64 intervals (a free-form curve there is a 1024-bin solve per fold
//! that ripples between its bins, and the 64-interval spline already follows
//! any curve the data support). The choice is the
//! simplest candidate whose held-out error is not worse than the best's by
//! more than two standard errors of the paired per-sample difference (the
//! "one standard error" rule of Hastie, Tibshirani & Friedman, *The
//! Elements of Statistical Learning*, §7.10, made a paired test): a model
//! is taken only when the data show that the simpler one misses.

use rayon::prelude::*;

use super::debevec::{self, Lambda, RecoveryReport, Weighting};
use super::response::{make_monotone_counted, Response};
use super::samples::Samples;
use super::spline::{self, Observations, INTERVALS};

/// A response model.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Model {
    /// g(z) = ln z + const.
    Linear,
    /// A cubic spline in ln z with this many intervals.
    Spline(usize),
    /// Debevec–Malik, a value per code.
    FreeForm,
}

impl std::fmt::Display for Model {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Model::Linear => f.write_str("linear"),
            Model::Spline(m) => write!(f, "spline/{m}"),
            Model::FreeForm => f.write_str("free-form"),
        }
    }
}

/// What the choice found.
#[derive(Clone, Debug, PartialEq)]
pub struct Choice {
    /// The model chosen.
    pub model: Model,
    /// Each candidate's held-out residual (hat-weighted RMS, ln).
    pub tried: Vec<(Model, f64)>,
    /// The chosen curve's largest departure from a linear one over the
    /// codes the data cover, as a ratio of exposures (0.05: 5%), and the
    /// code where it is largest.
    pub from_linear: (f64, usize),
    /// One line: the choice and why.
    pub why: String,
}

/// One (sample, channel)'s held-out squared residual and weight, if scored.
type Unit = Option<(f64, f64)>;

/// Width of the radiance bands that make the folds, in ln E.
const FOLD_BAND: f64 = 0.1;

/// Standard errors of the paired difference a simpler model may trail by.
const TOLERANCE_SE: f64 = 2.0;

/// A held-out error this much above the best's is within the noise
/// whatever the standard error says: on noise-free frames the residuals are
/// the codes' rounding, deterministic, and the paired test calls any
/// difference significant. 1% more RMS is a model error of at most
/// √(1.01² − 1) = 14% of the residual.
const NEGLIGIBLE: f64 = 0.01;

/// g at a fractional code of a per-code curve (linear interpolation).
fn g_at(g: &[f64], z: f64) -> f64 {
    let z0 = (z.floor() as usize).min(g.len() - 1);
    let z1 = (z0 + 1).min(g.len() - 1);
    let t = z - z0 as f64;
    g[z0] * (1.0 - t) + g[z1] * t
}

/// A fitted curve per channel, as cross-validation evaluates it: at the
/// samples' codes only, not at all 65536.
enum Curves {
    Linear,
    Splines(Vec<spline::Spline>),
    Table(Response),
}

impl Curves {
    /// g at u = ln(z / z_max) in channel `c` (up to a constant).
    fn g(&self, c: usize, u: f64, zmax: f64) -> f64 {
        match self {
            Curves::Linear => u,
            Curves::Splines(sp) => sp[c].at(u),
            Curves::Table(r) => g_at(&r.log_exposure[c], (u.exp() * zmax).clamp(0.0, zmax)),
        }
    }
}

/// Fits `model`'s curves on the samples `train` admits, for scoring: a
/// spline in one solve with the scoring weights `w` (a noise pass on the
/// reference curve), the free-form curve by its own method.
fn fit_curves(
    s: &Samples,
    obs: &[Observations],
    w: &[Vec<Vec<f64>>],
    train: &dyn Fn(usize) -> bool,
    model: Model,
    weighting: Weighting,
    lambda: Lambda,
) -> Option<Curves> {
    match model {
        Model::Linear => Some(Curves::Linear),
        Model::FreeForm => {
            debevec::recover_for_scoring(&s.subset(train), weighting, lambda).map(|(r, _)| Curves::Table(r))
        }
        Model::Spline(m) => (0..3)
            .map(|c| spline::solve(&obs[c], &w[c], m, train, false).map(|f| f.spline))
            .collect::<Option<Vec<_>>>()
            .map(Curves::Splines),
    }
}

/// Fits `model` on `s`: per-code curves pinned at g(z_mid) = 0.
fn fit(s: &Samples, model: Model, weighting: Weighting, lambda: Lambda) -> Option<(Response, RecoveryReport)> {
    let bits = s.bits;
    match model {
        Model::Linear => {
            let r = Response::linear(bits);
            let mut rep = RecoveryReport::new(s.len());
            rep.span_stops = r.span_stops();
            Some((r, rep))
        }
        Model::FreeForm => debevec::recover(s, weighting, lambda),
        Model::Spline(m) => {
            let fits: Vec<Option<spline::SplineFit>> = (0..3usize)
                .into_par_iter()
                .map(|c| spline::fit(s, c, m, weighting))
                .collect();
            let mut rep = RecoveryReport::new(s.len());
            let mut curves: [Vec<f64>; 3] = Default::default();
            for (c, f) in fits.into_iter().enumerate() {
                let f = f?;
                let mut g = f.spline.curve(bits);
                let ones = vec![1.0; g.len()];
                rep.monotone_fixes[c] = make_monotone_counted(&mut g, &ones);
                rep.residual_rms[c] = f.residual;
                rep.condition[c] = f.condition;
                curves[c] = g;
            }
            let mut r = Response {
                bits,
                log_exposure: curves,
            };
            rep.scale_ln = r.normalise();
            rep.span_stops = r.span_stops();
            Some((r, rep))
        }
    }
}

/// Chooses the model and fits it on every sample. A stack too thin to
/// cross-validate (a candidate cannot be fitted on some fold) gets the
/// default model for its depth: the free-form curve at 8 bits, a
/// 4-interval spline deeper. `None` if that cannot be fitted either (no
/// pixel well exposed in two frames).
pub fn recover(s: &Samples, weighting: Weighting, lambda: Lambda) -> Option<(Response, RecoveryReport, Choice)> {
    if let Some(chosen) = cross_validated(s, weighting, lambda) {
        return Some(chosen);
    }
    let started = std::time::Instant::now();
    let model = if s.bits == 8 { Model::FreeForm } else { Model::Spline(4) };
    let (r, mut rep) = fit(s, model, weighting, lambda)?;
    let from_linear = departure(s, &r, &Response::linear(s.bits));
    rep.elapsed = started.elapsed();
    rep.model = model.to_string();
    let why = format!(
        "response model {model}: too few samples well exposed in two frames to compare models by held-out error ({} samples), so the default for {}-bit codes; it departs from linear by {:.2}% at code {}",
        s.len(),
        s.bits,
        from_linear.0 * 100.0,
        from_linear.1
    );
    Some((
        r,
        rep,
        Choice {
            model,
            tried: Vec::new(),
            from_linear,
            why,
        },
    ))
}

/// [`recover`] by cross-validation; `None` if the stack is too thin.
fn cross_validated(s: &Samples, weighting: Weighting, lambda: Lambda) -> Option<(Response, RecoveryReport, Choice)> {
    let started = std::time::Instant::now();
    let linear = Response::linear(s.bits);
    // Folds: bands of ln E under the linear curve, from the first channel a
    // sample is usable in.
    let fold: Vec<Option<usize>> = (0..s.len())
        .map(|i| {
            (0..3).find_map(|c| {
                let t: Vec<f64> = (0..s.frames())
                    .filter_map(|j| {
                        let z = s.code(i, j, c);
                        s.usable(z).then(|| g_at(&linear.log_exposure[c], z) - s.log_t[j])
                    })
                    .collect();
                (t.len() >= 2).then(|| {
                    let ln_e = t.iter().sum::<f64>() / t.len() as f64;
                    ((ln_e / FOLD_BAND).floor() as i64).rem_euclid(5) as usize
                })
            })
        })
        .collect();
    let mut candidates = vec![Model::Linear];
    let period = common_ratio(&s.log_t);
    let obs: Vec<Observations> = (0..3).map(|c| Observations::of(s, c)).collect::<Option<_>>()?;
    let span = obs.iter().map(|o| o.u1 - o.u0).fold(0.0, f64::max);
    let finest = period.map_or(usize::MAX, |p| ((span / p).floor() as usize).max(1));
    if s.bits == 8 {
        candidates.push(Model::FreeForm);
    } else {
        candidates.extend(INTERVALS.iter().filter(|&&m| m <= finest).map(|&m| Model::Spline(m)));
    }
    // Every candidate is scored with the same weights: the noise model's
    // inverse variance of g at each code, on a reference curve (a
    // two-interval spline): hat weights would let the coarse codes near
    // black, whose rounding is a bias, decide. Splines are fitted with the
    // same weights in one solve per fold.
    let (full_well_e, read_noise_e) = match weighting {
        Weighting::Noise {
            full_well_e,
            read_noise_e,
        } => (full_well_e, read_noise_e),
        Weighting::Hat => (11_760.0, 4.0),
    };
    let w: Vec<Vec<Vec<f64>>> = obs
        .iter()
        .map(|o| {
            let reference = spline::solve(o, &o.hat(), 2, &|_| true, false)?;
            Some(o.noise(&reference.spline, full_well_e, read_noise_e))
        })
        .collect::<Option<_>>()?;
    let zmax = ((1u32 << s.bits) - 1) as f64;
    // Every (candidate, fold) fit is one job, and so is each candidate's fit
    // on every sample (the one kept if it is chosen), so that the costly
    // free-form solves run side by side rather than one after another.
    let folds: Vec<usize> = (0..5).filter(|k| fold.contains(&Some(*k))).collect();
    let jobs: Vec<(usize, Option<usize>)> = (0..candidates.len())
        .flat_map(|m| {
            folds
                .iter()
                .map(move |&k| (m, Some(k)))
                .chain(std::iter::once((m, None)))
        })
        .collect();
    enum Done {
        Fold(Vec<(usize, Unit)>),
        Full(Box<Option<(Response, RecoveryReport)>>),
    }
    let done: Vec<Option<Done>> = jobs
        .par_iter()
        .map(|&(m, k)| {
            let Some(k) = k else {
                return Some(Done::Full(Box::new(fit(s, candidates[m], weighting, lambda))));
            };
            let train = |i: usize| fold[i].is_some_and(|f| f != k);
            let curves = fit_curves(s, &obs, &w, &train, candidates[m], weighting, lambda)?;
            let mut e = Vec::new();
            for i in (0..s.len()).filter(|&i| fold[i] == Some(k)) {
                for c in 0..3 {
                    e.push((
                        i * 3 + c,
                        spline::sample_error(&obs[c].samples[i], &w[c][i], &|u| curves.g(c, u, zmax)),
                    ));
                }
            }
            Some(Done::Fold(e))
        })
        .collect();
    // errors[m][i * 3 + c]: held-out squared residual and weight.
    let mut errors: Vec<Option<Vec<Unit>>> = vec![Some(vec![None; s.len() * 3]); candidates.len()];
    let mut full: Vec<Option<(Response, RecoveryReport)>> = vec![None; candidates.len()];
    for (&(m, _), d) in jobs.iter().zip(done) {
        match d {
            None => errors[m] = None,
            Some(Done::Full(f)) => full[m] = *f,
            Some(Done::Fold(e)) => {
                if let Some(em) = errors[m].as_mut() {
                    for (u, v) in e {
                        em[u] = v;
                    }
                }
            }
        }
    }
    // A candidate that cannot be fitted on some fold (too few samples) ends
    // the comparison: the caller falls back to the default model.
    let errors: Vec<Vec<Unit>> = errors.into_iter().collect::<Option<_>>()?;
    // Score on the units every candidate scored.
    let units: Vec<usize> = (0..s.len() * 3)
        .filter(|&u| errors.iter().all(|e| e[u].is_some()))
        .collect();
    if units.is_empty() {
        return None;
    }
    let sse = |m: usize, u: usize| errors[m][u].map_or(0.0, |e| e.0);
    let den: f64 = units.iter().map(|&u| errors[0][u].map_or(0.0, |e| e.1)).sum();
    let score: Vec<f64> = (0..candidates.len())
        .map(|m| (units.iter().map(|&u| sse(m, u)).sum::<f64>() / den).sqrt())
        .collect();
    let best = (0..candidates.len())
        .min_by(|&a, &b| score[a].total_cmp(&score[b]))
        .unwrap_or(0);
    // The simplest whose paired excess over the best is within the noise.
    let within = |m: usize| -> bool {
        if score[m] <= (1.0 + NEGLIGIBLE) * score[best] {
            return true;
        }
        let d: Vec<f64> = units.iter().map(|&u| sse(m, u) - sse(best, u)).collect();
        let n = d.len() as f64;
        let mean = d.iter().sum::<f64>() / n;
        let sd = (d.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / (n - 1.0).max(1.0)).sqrt();
        mean <= TOLERANCE_SE * sd / n.sqrt() + 1e-15 * den / n
    };
    let chosen = (0..candidates.len()).find(|&m| m == best || within(m)).unwrap_or(best);
    let model = candidates[chosen];
    let (r, mut rep) = full.swap_remove(chosen)?;
    let from_linear = departure(s, &r, &linear);
    let tried: Vec<(Model, f64)> = candidates.iter().copied().zip(score.iter().copied()).collect();
    let list = tried
        .iter()
        .map(|(m, e)| format!("{m} {e:.5}"))
        .collect::<Vec<_>>()
        .join(", ");
    let mut why = format!(
        "response model {model}: held-out error (ln) {list}; {model} is the simplest within 1% or {TOLERANCE_SE} standard errors of the best ({}); it departs from linear by {:.2}% at code {}",
        candidates[best],
        from_linear.0 * 100.0,
        from_linear.1
    );
    if let (Some(p), true) = (period, s.bits > 8) {
        why += &format!(
            "; every exposure ratio is a power of {:.3}, which leaves the curve free by any component periodic in ln z with period {p:.3}, so splines finer than {finest} intervals were not tried (an exposure off that ratio removes the ambiguity)",
            p.exp()
        );
    }
    rep.elapsed = started.elapsed();
    rep.model = model.to_string();
    Some((
        r,
        rep,
        Choice {
            model,
            tried,
            from_linear,
            why,
        },
    ))
}

/// The ratio every pair of exposures is a power of, as its ln (the period in
/// ln z of the curve's ambiguity: Grossberg & Nayar, "What can be known
/// about the radiometric response from images?", ECCV 2002), if there is one
/// no finer than a quarter of the smallest step; `None` if the ratios are
/// incommensurate (the paper's stops: 2×, 3.3×, 15×, …).
fn common_ratio(log_t: &[f64]) -> Option<f64> {
    let mut d: Vec<f64> = log_t
        .iter()
        .map(|t| (t - log_t[0]).abs())
        .filter(|d| *d > 1e-6)
        .collect();
    d.sort_by(f64::total_cmp);
    let smallest = *d.first()?;
    (1..=4).map(|k| smallest / k as f64).find(|p| {
        d.iter().all(|x| {
            let q = x / p;
            (q - q.round()).abs() < 0.02
        })
    })
}

/// The largest |g − g_linear| over the codes the samples cover (both pinned
/// at z_mid), as exp(·) − 1, and the code where it is, over channels.
fn departure(s: &Samples, r: &Response, linear: &Response) -> (f64, usize) {
    let n = r.codes();
    let mut worst = (0.0, n / 2);
    for c in 0..3 {
        let counts = s.code_counts(c);
        let per_bin = n / s.bins;
        for (b, &k) in counts.iter().enumerate() {
            if k == 0 {
                continue;
            }
            let z = (b * per_bin + per_bin / 2).clamp(1, n - 2);
            let d = (r.log_exposure[c][z] - linear.log_exposure[c][z]).abs().exp_m1();
            if d > worst.0 {
                worst = (d, z);
            }
        }
    }
    worst
}
