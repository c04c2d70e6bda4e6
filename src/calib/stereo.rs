//! Stereo extrinsics between an HMD's two cameras (`cv::stereoCalibrate`,
//! `cv::fisheye::stereoCalibrate`), with each eye's intrinsics held fixed
//! (`CALIB_FIX_INTRINSIC`): calibrate each eye alone first, where it sees
//! the board best, then only the rigid transform between them.

use opencv::calib3d;
use opencv::core::{Mat, Point2f, Point3f, Size, TermCriteria, TermCriteria_Type, Vector};

use super::cv::{camera_matrix, cv_err, dist_coeffs, mat3, vec3};
use super::uncertainty::{rms, view_residuals, ViewObs};
use crate::error::Error;
use crate::geom::{CameraModel, Distortion, Rigid};

/// The result of a stereo calibration.
#[derive(Clone, Debug)]
pub struct Stereo {
    /// `right_from_left`: p_right = R p_left + T (OpenCV's R, T).
    pub right_from_left: Rigid,
    /// OpenCV's RMS over both eyes (px).
    pub rms: f64,
    /// Our RMS, recomputed through both models and the composed poses (px).
    pub rms_check: f64,
    /// Baseline |T| (m).
    pub baseline_m: f64,
}

/// Calibrates the extrinsics from synchronised pairs of views of the same
/// board pose. Each pair's two views must list the same board points.
pub fn stereo_calibrate(
    left: &CameraModel,
    right: &CameraModel,
    pairs: &[(ViewObs, ViewObs)],
    left_poses: &[Rigid],
) -> Result<Stereo, Error> {
    if pairs.len() < 3 {
        return Err(Error::invalid(
            "the stereo calibration",
            format!("stereo needs at least 3 views seen by both eyes, got {}", pairs.len()),
        ));
    }
    for (a, b) in pairs {
        if a.object != b.object {
            return Err(Error::bad_input(
                &a.name,
                "the two eyes saw different board corners; keep only corners both detected",
            ));
        }
    }
    let obj: Vector<Vector<Point3f>> = pairs.iter().map(|(a, _)| super::cv::points3f(&a.object)).collect();
    let i1: Vector<Vector<Point2f>> = pairs.iter().map(|(a, _)| super::cv::points2f(&a.image)).collect();
    let i2: Vector<Vector<Point2f>> = pairs.iter().map(|(_, b)| super::cv::points2f(&b.image)).collect();
    let mut k1 = camera_matrix(left.fx, left.fy, left.cx, left.cy)?;
    let mut k2 = camera_matrix(right.fx, right.fy, right.cx, right.cy)?;
    let mut d1 = dist_coeffs(&left.distortion)?;
    let mut d2 = dist_coeffs(&right.distortion)?;
    let size = Size::new(left.width as i32, left.height as i32);
    let (mut r, mut t) = (Mat::default(), Mat::default());
    let crit = TermCriteria::new(
        (TermCriteria_Type::COUNT as i32) | (TermCriteria_Type::EPS as i32),
        200,
        1e-12,
    )
    .map_err(cv_err("TermCriteria"))?;
    let fisheye = matches!(left.distortion, Distortion::Fisheye4 { .. });
    if fisheye != matches!(right.distortion, Distortion::Fisheye4 { .. }) {
        return Err(Error::invalid(
            "the lens models",
            "both eyes must use fisheye4, or neither",
        ));
    }
    let cv_rms = if fisheye {
        calib3d::fisheye_stereo_calibrate(
            &obj,
            &i1,
            &i2,
            &mut k1,
            &mut d1,
            &mut k2,
            &mut d2,
            size,
            &mut r,
            &mut t,
            calib3d::Fisheye_CALIB_FIX_INTRINSIC,
            crit,
        )
        .map_err(cv_err("fisheye::stereoCalibrate"))?
    } else {
        let (mut e, mut f) = (Mat::default(), Mat::default());
        calib3d::stereo_calibrate(
            &obj,
            &i1,
            &i2,
            &mut k1,
            &mut d1,
            &mut k2,
            &mut d2,
            size,
            &mut r,
            &mut t,
            &mut e,
            &mut f,
            calib3d::CALIB_FIX_INTRINSIC,
            crit,
        )
        .map_err(cv_err("stereoCalibrate"))?
    };
    let rl = Rigid {
        rotation: mat3(&r)?,
        translation: vec3(&t)?,
    };
    // Check through our own projection: left poses, composed into the right eye.
    let res: Vec<glam::DVec2> = pairs
        .iter()
        .zip(left_poses)
        .flat_map(|((a, b), lp)| {
            let mut v = view_residuals(left, lp, a);
            v.extend(view_residuals(right, &rl.compose(lp), b));
            v
        })
        .collect();
    Ok(Stereo {
        baseline_m: rl.translation.length(),
        right_from_left: rl,
        rms: cv_rms,
        rms_check: rms(&res),
    })
}
