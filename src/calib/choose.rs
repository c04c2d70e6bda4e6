//! `--detector auto`: the chessboard detector chosen by measured error.
//!
//! Both detectors run on every image (`findChessboardCornersSB` and the
//! classic `findChessboardCorners` + `cornerSubPix`). On the images where
//! both found the board, each detector's corners are scored by their
//! **held-out** reprojection error, by K-fold cross-validation of the
//! calibration:
//!
//! - the common views, in input order, are dealt into K = min(n,
//!   [`MAX_FOLDS`]) folds round-robin (view i goes to fold i mod K), the same
//!   folds for both detectors;
//! - for each fold, the intrinsics are fitted (`calibrateCamera`, the lens
//!   model asked for, `pinhole5` under `--model auto`) on the other folds'
//!   views, each held-out view is posed with those intrinsics
//!   ([`super::solve::solve_pose`]) and its residuals kept;
//! - the score is the RMS over every held-out corner.
//!
//! A held-out error cannot be lowered by fitting a detector's noise, and
//! both detectors are scored on the same images, poses and folds, so the
//! lower score is the detector whose corners a single camera model explains
//! better: corner noise plus any bias that differs between views. A bias
//! common to every view (which a model can absorb) is not seen by any
//! self-consistency score; the real-image test compares fx with OpenCV's own
//! calibration for that. The lower score wins (SB on a tie); every image then
//! takes the winner's corners, or the other detector's where the winner
//! missed the board. With fewer than [`MIN_COMMON_VIEWS`] common views there
//! is nothing to hold out, and the rule falls back to SB first, per image.

use super::model::LensModel;
#[cfg(feature = "opencv")]
use super::uncertainty::ViewObs;

/// The most folds of the cross-validation (leave-one-out below this many views).
pub const MAX_FOLDS: usize = 10;
/// Common views needed to score the detectors (a fold then trains on at least 3).
pub const MIN_COMMON_VIEWS: usize = 4;

/// One detector's score.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct DetectorScore {
    /// `sb` or `classic`.
    pub detector: String,
    /// Images where it found the board.
    pub found: usize,
    /// Held-out RMS on the common views (px); `None` when a fold failed to fit.
    pub held_out_rms_px: Option<f64>,
    /// RMS of one fit to all the common views (px).
    pub fit_rms_px: Option<f64>,
    /// fx of that fit (px).
    pub fx: Option<f64>,
}

/// What `--detector auto` chose, and why.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct DetectorChoice {
    /// `sb` or `classic`.
    pub chosen: String,
    /// `held-out error`, or why the rule fell back to SB first.
    pub rule: String,
    /// Images where both detectors found the board.
    pub common_views: usize,
    /// Folds of the cross-validation (0 when not run).
    pub folds: usize,
    /// The lens model the scores were fitted with.
    pub lens: LensModel,
    /// Both detectors, SB first.
    pub scores: Vec<DetectorScore>,
}

impl std::fmt::Display for DetectorChoice {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "detector {} ({}", self.chosen, self.rule)?;
        if self.folds > 0 {
            write!(
                f,
                ", {}-fold on {} common views, {}",
                self.folds,
                self.common_views,
                self.lens.name()
            )?;
        }
        write!(f, ")")?;
        for s in &self.scores {
            match s.held_out_rms_px {
                Some(h) => write!(f, "; {} held out {h:.3} px", s.detector)?,
                None => write!(f, "; {} not scored", s.detector)?,
            }
            if let Some(fx) = s.fx {
                write!(f, " (fx {fx:.2})")?;
            }
        }
        Ok(())
    }
}

/// The K-fold assignment of [`held_out`]: view i goes to fold i mod K.
pub fn folds_for(n: usize) -> usize {
    n.min(MAX_FOLDS)
}

/// Held-out RMS (px) of `views` by `folds`-fold cross-validation (see the
/// module docs), and the full fit's RMS and fx.
#[cfg(feature = "opencv")]
pub fn held_out(
    views: &[ViewObs],
    width: u32,
    height: u32,
    lens: LensModel,
    fix_aspect: bool,
    folds: usize,
) -> Result<(f64, f64, f64), crate::Error> {
    use super::solve::{fit, solve_pose};
    use super::uncertainty::view_residuals;
    let (mut ss, mut n) = (0.0, 0usize);
    for f in 0..folds {
        let train: Vec<ViewObs> = views
            .iter()
            .enumerate()
            .filter(|(i, _)| i % folds != f)
            .map(|(_, v)| v.clone())
            .collect();
        let fitted = fit(&train, width, height, lens, fix_aspect)?;
        for v in views.iter().skip(f).step_by(folds) {
            let pose = solve_pose(&fitted.model, &v.object, &v.image)?;
            for d in view_residuals(&fitted.model, &pose, v) {
                ss += d.length_squared();
                n += 1;
            }
        }
    }
    let all = fit(views, width, height, lens, fix_aspect)?;
    Ok(((ss / n.max(1) as f64).sqrt(), all.rms, all.model.fx))
}

/// Scores both detectors' views of the same images and chooses (module docs).
/// `sb[i]` and `classic[i]` are image i's views by each detector.
#[cfg(feature = "opencv")]
pub fn choose(
    sb: &[Option<ViewObs>],
    classic: &[Option<ViewObs>],
    width: u32,
    height: u32,
    lens: LensModel,
    fix_aspect: bool,
) -> DetectorChoice {
    let (common_sb, common_classic): (Vec<ViewObs>, Vec<ViewObs>) = sb
        .iter()
        .zip(classic)
        .filter_map(|(a, b)| Some((a.clone()?, b.clone()?)))
        .unzip();
    let n = common_sb.len();
    let folds = folds_for(n);
    let score = |name: &str, found: usize, views: &[ViewObs]| {
        let r = if n >= MIN_COMMON_VIEWS {
            held_out(views, width, height, lens, fix_aspect, folds)
                .map_err(|e| tracing::warn!("detector {name}: cross-validation failed: {e}"))
                .ok()
        } else {
            None
        };
        DetectorScore {
            detector: name.into(),
            found,
            held_out_rms_px: r.map(|r| r.0),
            fit_rms_px: r.map(|r| r.1),
            fx: r.map(|r| r.2),
        }
    };
    let scores = vec![
        score("sb", sb.iter().flatten().count(), &common_sb),
        score("classic", classic.iter().flatten().count(), &common_classic),
    ];
    let (chosen, rule) = match (scores[0].held_out_rms_px, scores[1].held_out_rms_px) {
        _ if n < MIN_COMMON_VIEWS => (
            "sb",
            format!(
                "fallback, SB first: only {n} images where both detectors found the board, {MIN_COMMON_VIEWS} needed"
            ),
        ),
        (Some(a), Some(b)) => (if b < a { "classic" } else { "sb" }, "held-out error".to_string()),
        (None, Some(_)) => ("classic", "held-out error; SB's views failed to fit".to_string()),
        (Some(_), None) => ("sb", "held-out error; classic's views failed to fit".to_string()),
        (None, None) => (
            "sb",
            "fallback, SB first: neither detector's views could be fitted".to_string(),
        ),
    };
    DetectorChoice {
        chosen: chosen.into(),
        rule,
        common_views: n,
        folds: if n >= MIN_COMMON_VIEWS { folds } else { 0 },
        lens,
        scores,
    }
}
