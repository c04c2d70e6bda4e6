//! Camera intrinsics calibration with honest uncertainty (and, in
//! [`crate::track`], the marker pose built on it).
//!
//! In: views of a planar board (images, or the simulator's views). Out: a
//! [`Calibration`]: intrinsics, the lens model chosen by cross-validation,
//! the intrinsics' covariance and a projection-uncertainty map, per-view
//! errors, flagged outlier views and warnings about weak data, written as an
//! OpenCV `camera.yml`, a TOML profile, mrcal's `corners.vnl` and plots.
//!
//! OpenCV (feature `opencv`) detects the board and solves; lightprobe adds
//! the rest. The pieces that need no OpenCV (board geometry, covariance,
//! checks, file formats) build without it. The simulated calibration sets
//! it is tested against are [`crate::bench::calibset`].
//!
//! Pipeline ([`calibrate`]):
//! 1. fit the default model (`pinhole5`) to every view;
//! 2. flag views whose RMS exceeds [`OUTLIER_FACTOR`] × the median view RMS,
//!    and refit without them;
//! 3. with `--model auto`, choose the lens model by cross-validation
//!    ([`select`]), and when it is not `pinhole5`, screen again (step 2)
//!    with it;
//! 4. fit the chosen model, then compute the covariance with
//!    degrees-of-freedom scaling ([`uncertainty`]) and the warnings
//!    ([`checks`]).

pub mod board;
pub mod checks;
pub mod choose;
pub mod model;
pub mod output;
pub mod plots;
pub mod uncertainty;

#[cfg(feature = "opencv")]
pub mod cv;
#[cfg(feature = "opencv")]
pub mod detect;
#[cfg(feature = "opencv")]
pub mod job;
#[cfg(feature = "opencv")]
pub mod select;
#[cfg(feature = "opencv")]
pub mod solve;
#[cfg(feature = "opencv")]
pub mod stereo;

pub use board::Board;
pub use checks::Warning;
pub use model::{Layout, LensModel};
pub use uncertainty::{Covariance, ViewObs};

use crate::geom::{CameraModel, Rigid};

/// A view whose RMS exceeds this multiple of the median view RMS is an outlier.
pub const OUTLIER_FACTOR: f64 = 2.5;
/// The median view RMS used for the outlier test is at least this (px), so
/// that noise-free synthetic data flags nothing.
pub const OUTLIER_FLOOR_PX: f64 = 0.05;

/// What to estimate.
#[derive(Clone, Debug, PartialEq)]
pub struct CalibOptions {
    /// The lens model; `None` chooses by cross-validation.
    pub lens: Option<LensModel>,
    /// Hold fx = fy (`CALIB_FIX_ASPECT_RATIO`).
    pub fix_aspect: bool,
    /// Drop outlier views before the final fit (they are flagged either way).
    pub reject_outliers: bool,
}

impl Default for CalibOptions {
    fn default() -> Self {
        CalibOptions {
            lens: None,
            fix_aspect: false,
            reject_outliers: true,
        }
    }
}

/// A finished calibration.
#[derive(Clone, Debug)]
pub struct Calibration {
    /// The intrinsics.
    pub model: CameraModel,
    /// The lens model fitted.
    pub lens: LensModel,
    /// Whether fx = fy was imposed.
    pub fix_aspect: bool,
    /// The views used in the final fit.
    pub views: Vec<ViewObs>,
    /// `cam_from_board` for each used view.
    pub poses: Vec<Rigid>,
    /// Overall RMS reprojection error (px) of the final fit.
    pub rms: f64,
    /// Per-view RMS of the final fit (px), used views only.
    pub per_view_rms: Vec<f64>,
    /// Every input view's name and RMS in the first fit, and whether it was flagged.
    pub screening: Vec<(String, f64, bool)>,
    /// The intrinsics' covariance.
    pub covariance: Covariance,
    /// OpenCV's own 1σ of fx, fy, cx, cy for the same fit, for comparison.
    pub opencv_stdev: Option<[f64; 4]>,
    /// Cross-validation, when the model was chosen automatically.
    #[cfg(feature = "opencv")]
    pub selection: Option<select::Selection>,
    /// What `--detector auto` chose (set by `job::run`; `None` for a fixed detector).
    pub detector: Option<choose::DetectorChoice>,
    /// Reasons to distrust the result.
    pub warnings: Vec<Warning>,
}

/// Flags outliers among per-view RMS values (see [`OUTLIER_FACTOR`]).
pub fn flag_outliers(per_view_rms: &[f64]) -> Vec<bool> {
    let mut s = per_view_rms.to_vec();
    s.sort_by(f64::total_cmp);
    let median = s.get(s.len() / 2).copied().unwrap_or(0.0).max(OUTLIER_FLOOR_PX);
    per_view_rms.iter().map(|r| *r > OUTLIER_FACTOR * median).collect()
}

/// Views needed before a calibration is attempted at all.
pub const MIN_VIEWS_TO_SOLVE: usize = 3;

/// Calibrates (see the module docs for the steps).
#[cfg(feature = "opencv")]
pub fn calibrate(
    views: Vec<ViewObs>,
    width: u32,
    height: u32,
    opts: &CalibOptions,
) -> Result<Calibration, crate::Error> {
    use crate::error::Error;
    let views: Vec<ViewObs> = views.into_iter().filter(|v| v.object.len() >= 6).collect();
    if views.len() < MIN_VIEWS_TO_SOLVE {
        return Err(Error::invalid(
            "the calibration",
            format!(
                "only {} views with a detected board; at least {MIN_VIEWS_TO_SOLVE} are needed (10+ recommended): \
                 check the --board size (inner corners) and that the whole board is visible",
                views.len()
            ),
        ));
    }
    let first_lens = opts.lens.unwrap_or(LensModel::Pinhole5);
    // (the screening fit's model, each view's name, RMS and flag, the views kept)
    type Screened = (CameraModel, Vec<(String, f64, bool)>, Vec<ViewObs>);
    let screen = |lens: LensModel| -> Result<Screened, Error> {
        let first = solve::fit(&views, width, height, lens, opts.fix_aspect)?;
        let flags = flag_outliers(&first.per_view_rms);
        let screening: Vec<(String, f64, bool)> = views
            .iter()
            .zip(&first.per_view_rms)
            .zip(&flags)
            .map(|((v, r), f)| (v.name.clone(), *r, *f))
            .collect();
        let n_flagged = flags.iter().filter(|f| **f).count();
        let kept: Vec<ViewObs> = if opts.reject_outliers && views.len() - n_flagged >= MIN_VIEWS_TO_SOLVE {
            views
                .iter()
                .zip(&flags)
                .filter(|(_, f)| !**f)
                .map(|(v, _)| v.clone())
                .collect()
        } else {
            views.clone()
        };
        Ok((first.model, screening, kept))
    };
    let (first_model, mut screening, mut kept) = screen(first_lens)?;
    let mut warnings = checks::data_warnings(&views, width, height);
    let selection = match opts.lens {
        Some(_) => None,
        None if kept.len() >= 6 => {
            // Simplest first, by the number of coefficients: a wide lens that
            // fisheye4 (4) explains as well as rational8 (8) is a fisheye.
            let mut cands = vec![LensModel::Pinhole2, LensModel::Pinhole5, LensModel::Rational8];
            if max_field_angle_deg(&first_model, &kept) > WIDE_ANGLE_DEG {
                cands.insert(1, LensModel::Fisheye4);
            }
            Some(select::select(&kept, width, height, &cands, opts.fix_aspect)?)
        }
        None => None,
    };
    let lens = selection
        .as_ref()
        .map(|s| s.chosen)
        .or(opts.lens)
        .unwrap_or(LensModel::Pinhole5);
    // pinhole5 misjudges a wide lens' views (its edge views fit the model
    // badly, not the data): screen again with the chosen model.
    if lens != first_lens {
        (_, screening, kept) = screen(lens)?;
    }
    let flagged: Vec<String> = screening.iter().filter(|s| s.2).map(|s| s.0.clone()).collect();
    if !flagged.is_empty() {
        warnings.push(Warning::OutlierViews { views: flagged });
    }
    let fit = solve::fit(&kept, width, height, lens, opts.fix_aspect)?;
    let layout = Layout {
        lens,
        fixed_aspect: opts.fix_aspect.then_some(fit.model.fx / fit.model.fy),
    };
    let covariance = uncertainty::intrinsics_covariance(&layout, &fit.model, &fit.poses, &kept)?;
    let f_sigma = covariance.stdev(0);
    warnings.extend(checks::solution_warnings(
        &kept,
        &fit.poses,
        fit.model.fy,
        Some(f_sigma),
    ));
    for w in &warnings {
        tracing::warn!("{w}");
    }
    Ok(Calibration {
        model: fit.model,
        lens,
        fix_aspect: opts.fix_aspect,
        views: kept,
        poses: fit.poses,
        rms: fit.rms,
        per_view_rms: fit.per_view_rms,
        screening,
        covariance,
        opencv_stdev: fit.opencv_stdev,
        selection,
        detector: None,
        warnings,
    })
}

/// Beyond this half-angle (degrees) seen by some corner, fisheye4 joins the candidates.
pub const WIDE_ANGLE_DEG: f64 = 50.0;

/// The largest angle from the optical axis at which a corner was seen.
pub fn max_field_angle_deg(model: &CameraModel, views: &[ViewObs]) -> f64 {
    views
        .iter()
        .flat_map(|v| &v.image)
        .map(|q| model.unproject(*q).z.clamp(-1.0, 1.0).acos().to_degrees())
        .fold(0.0, f64::max)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn outliers_are_far_above_the_median() {
        let r = [0.3, 0.32, 0.29, 1.18, 0.35, 0.31];
        assert_eq!(flag_outliers(&r), [false, false, false, true, false, false]);
        // Perfect synthetic data flags nothing.
        assert!(flag_outliers(&[1e-4, 2e-4, 1.2e-4]).iter().all(|f| !f));
    }
}
