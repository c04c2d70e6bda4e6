//! Model selection by cross-validation: model only what the lens requires.
//!
//! The views are split in two halves (even and odd positions). Each candidate
//! lens model is fitted on one half, and each view of the other half is then
//! posed with those intrinsics ([`solve_pose`]) and scored by its mean
//! squared reprojection error; then the halves swap. A held-out error cannot
//! be lowered by extra coefficients that only fit noise, so the richest model
//! no longer wins by default.
//!
//! The chosen model is the simplest whose held-out error is not significantly
//! worse than the best one's. The test is paired over held-out views: with
//! dᵥ = MSEᵥ(candidate) − MSEᵥ(best), the candidate passes if
//! mean(d) ≤ 2·se(d) (about a one-sided 2.5% level), or if its held-out RMS
//! is within [`PRACTICAL_MARGIN`] of the best's, a difference no user could
//! see.
//!
//! A candidate that cannot pose or project some held-out view (a polynomial
//! lens model folding back on itself beyond the field it was fitted to, so
//! that its inverse or its residuals are not finite) has an infinite held-out
//! error: it is never acceptable and never the best. When no candidate is
//! acceptable the best one is chosen.

use super::model::LensModel;
use super::solve::{fit, solve_pose};
use super::uncertainty::{view_residuals, ViewObs};
use crate::error::Error;

/// A held-out RMS within this fraction of the best is "not worse".
pub const PRACTICAL_MARGIN: f64 = 0.01;

/// One candidate's scores.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct Candidate {
    /// The model.
    pub lens: LensModel,
    /// RMS on the views it was fitted to, both folds (px).
    pub train_rms: f64,
    /// RMS on the held-out views (px).
    pub test_rms: f64,
    /// Whether it passed the "not significantly worse" test.
    pub acceptable: bool,
}

/// The outcome of model selection.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct Selection {
    /// Every candidate, simplest first.
    pub candidates: Vec<Candidate>,
    /// The chosen model.
    pub chosen: LensModel,
}

fn held_out_mse(
    train: &[ViewObs],
    test: &[ViewObs],
    w: u32,
    h: u32,
    lens: LensModel,
    fix_aspect: bool,
) -> Result<(f64, Vec<f64>), Error> {
    let f = fit(train, w, h, lens, fix_aspect)?;
    let mut mse = Vec::with_capacity(test.len());
    for v in test {
        let pose = solve_pose(&f.model, &v.object, &v.image)?;
        let r = view_residuals(&f.model, &pose, v);
        mse.push(r.iter().map(|d| d.length_squared()).sum::<f64>() / r.len() as f64);
    }
    Ok((f.rms, mse))
}

/// Chooses among `candidates` (simplest first) on `views`; needs at least 6 views.
pub fn select(
    views: &[ViewObs],
    w: u32,
    h: u32,
    candidates: &[LensModel],
    fix_aspect: bool,
) -> Result<Selection, Error> {
    if views.len() < 6 {
        return Err(Error::invalid(
            "the calibration",
            format!(
                "model selection needs at least 6 views, got {}; pass --model or add views",
                views.len()
            ),
        ));
    }
    let (a, b): (Vec<ViewObs>, Vec<ViewObs>) = {
        let (mut a, mut b) = (Vec::new(), Vec::new());
        for (i, v) in views.iter().enumerate() {
            if i % 2 == 0 {
                a.push(v.clone())
            } else {
                b.push(v.clone())
            }
        }
        (a, b)
    };
    let mut scores = Vec::new();
    for &lens in candidates {
        let r = held_out_mse(&a, &b, w, h, lens, fix_aspect).and_then(|(ra, ma)| {
            let (rb, mb) = held_out_mse(&b, &a, w, h, lens, fix_aspect)?;
            Ok(((ra * ra + rb * rb) / 2.0, [ma, mb].concat()))
        });
        match r {
            Ok((train_ms, mut mse)) => {
                if mse.iter().any(|m| !m.is_finite()) {
                    tracing::warn!(
                        "model {} cannot reproject some held-out views (non-finite error): not a candidate",
                        lens.name()
                    );
                    mse.iter_mut().for_each(|m| *m = f64::INFINITY);
                }
                scores.push((lens, train_ms.sqrt(), mse))
            }
            Err(e) => tracing::warn!("model {} failed to fit in cross-validation: {e}", lens.name()),
        }
    }
    let mean = |v: &[f64]| v.iter().sum::<f64>() / v.len() as f64;
    let best = scores
        .iter()
        .filter(|x| mean(&x.2).is_finite())
        .min_by(|x, y| mean(&x.2).total_cmp(&mean(&y.2)))
        .ok_or_else(|| {
            Error::invalid(
                "the views",
                "no lens model could be fitted to them: add views that cover the image",
            )
        })?
        .2
        .clone();
    let best_rms = mean(&best).sqrt();
    let candidates: Vec<Candidate> = scores
        .iter()
        .map(|(lens, train_rms, mse)| {
            let d: Vec<f64> = mse.iter().zip(&best).map(|(x, y)| x - y).collect();
            let md = mean(&d);
            let sd = (d.iter().map(|x| (x - md).powi(2)).sum::<f64>() / (d.len() - 1) as f64).sqrt();
            let se = sd / (d.len() as f64).sqrt();
            let test_rms = mean(mse).sqrt();
            Candidate {
                lens: *lens,
                train_rms: *train_rms,
                test_rms,
                acceptable: test_rms.is_finite() && (md <= 2.0 * se || test_rms <= best_rms * (1.0 + PRACTICAL_MARGIN)),
            }
        })
        .collect();
    let best_lens = candidates
        .iter()
        .filter(|c| c.test_rms.is_finite())
        .min_by(|x, y| x.test_rms.total_cmp(&y.test_rms))
        .map_or(LensModel::Pinhole5, |c| c.lens);
    let chosen = candidates.iter().find(|c| c.acceptable).map_or(best_lens, |c| c.lens);
    Ok(Selection { candidates, chosen })
}
