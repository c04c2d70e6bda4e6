//! `--lambda auto`: Debevec–Malik's smoothness λ chosen by cross-validation
//! over radiance bands (a child of [`super`], sharing its solver).

use super::{residual, sample_terms, solve, weighted_mean, Extra, DEFAULT_LAMBDA};
use crate::hdr::samples::Samples;

/// λ values `--lambda auto` tries.
const LAMBDA_GRID: [f64; 11] = [0.01, 0.1, 1.0, 10.0, 100.0, 300.0, 1000.0, 3000.0, 1e4, 3e4, 1e5];

/// Where `--lambda auto` goes on to, in turn, while the last λ tried is
/// the best (at 1e7 the curve is all but the prior's free polynomial).
const LAMBDA_BEYOND: [f64; 4] = [3e5, 1e6, 3e6, 1e7];

/// Width of the radiance bands that make the cross-validation folds, in ln E.
const FOLD_BAND: f64 = 0.1;

/// `--lambda auto`: the λ of [`LAMBDA_GRID`] whose curve best predicts the
/// held-out samples' data (5-fold cross-validation of the data residual),
/// with the same free polynomial as the final solve.
///
/// The folds are bands of radiance, not samples dealt in turn. A scene's
/// flat patches put many samples at one radiance, so they hit the same codes
/// in every frame with the same noise; dealt in turn, a patch sits in every
/// fold, and a curve that bends code by code to fit that patch's noise also
/// "predicts" its held-out pixels — the residual then prefers λ → 0 (on the
/// simulator's six stops it chose 0.03, a curve 10% off). Banding the
/// samples by ln E (from a first solve at [`DEFAULT_LAMBDA`]) in [`FOLD_BAND`]
/// steps, fold = band mod 5, holds each patch out whole, so its codes must be
/// predicted from other radiances: what a curve is for.
pub(super) fn choose_lambda(s: &Samples, c: usize, w: &[f64], free: &[Vec<f64>]) -> f64 {
    let extra = Extra { free, offset: &[] };
    let Some(first) = solve(s, c, w, DEFAULT_LAMBDA, &|_| true, false, extra) else {
        return DEFAULT_LAMBDA;
    };
    let fold: Vec<Option<usize>> = (0..s.len())
        .map(|i| {
            let terms = sample_terms(s, i, c, &first.g, w, &[]);
            (terms.len() >= 2).then(|| ((weighted_mean(&terms) / FOLD_BAND).floor() as i64).rem_euclid(5) as usize)
        })
        .collect();
    let cv_error = |lam: f64| -> f64 {
        let mut err = 0.0;
        for k in 0..5 {
            let Some(fit) = solve(s, c, w, lam, &|i| fold[i].is_some_and(|f| f != k), false, extra) else {
                continue;
            };
            err += residual(s, c, &fit.g, w, &|i| fold[i] == Some(k), &[]);
        }
        err
    };
    let mut best = (f64::INFINITY, DEFAULT_LAMBDA);
    for &lam in &LAMBDA_GRID {
        let err = cv_error(lam);
        if err < best.0 {
            best = (err, lam);
        }
    }
    // The optimum may lie past the grid's top: go on while the held-out
    // error still falls.
    let mut top = LAMBDA_GRID[LAMBDA_GRID.len() - 1];
    for &lam in &LAMBDA_BEYOND {
        if best.1 != top {
            break;
        }
        let err = cv_error(lam);
        if err < best.0 {
            best = (err, lam);
        }
        top = lam;
    }
    best.1
}
