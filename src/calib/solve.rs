//! Solving: OpenCV's `calibrateCamera` / `cv::fisheye::calibrate` for the
//! intrinsics, and a board pose for given intrinsics.
//!
//! The pose for fixed intrinsics (held-out views, markers) is found for every
//! lens model the same way: the corners are undistorted exactly through
//! [`CameraModel::unproject`], OpenCV's `solvePnP` (IPPE for planar targets;
//! Collins et al. 2014) solves the normalised problem, and Gauss–Newton then
//! minimises the pixel reprojection error, with the Jacobian of
//! `uncertainty::jac_pose`.

use glam::{DVec2, DVec3};
use opencv::calib3d;
use opencv::core::{Mat, Point2f, Point3f, Size, TermCriteria, TermCriteria_Type, Vector};

use super::cv::{camera_matrix, cv_err, mat_f64, model_from_cv, points2f, points3f, rigid};
use super::model::LensModel;
use super::uncertainty::{jac_pose, rms, view_residuals, ViewObs};
use crate::error::Error;
use crate::geom::{CameraModel, Distortion, Rigid};
use crate::linalg::gauss_newton_step;

/// One solve's result.
#[derive(Clone, Debug)]
pub struct Fit {
    /// The intrinsics.
    pub model: CameraModel,
    /// `cam_from_board` per view.
    pub poses: Vec<Rigid>,
    /// RMS reprojection error over all corners (px), as OpenCV defines it.
    pub rms: f64,
    /// Per-view RMS (px).
    pub per_view_rms: Vec<f64>,
    /// OpenCV's own 1σ for fx, fy, cx, cy (`stdDeviationsIntrinsics`); `None` for fisheye.
    pub opencv_stdev: Option<[f64; 4]>,
}

fn criteria() -> Result<TermCriteria, Error> {
    TermCriteria::new(
        (TermCriteria_Type::COUNT as i32) | (TermCriteria_Type::EPS as i32),
        200,
        1e-12,
    )
    .map_err(cv_err("TermCriteria"))
}

/// Calibrates intrinsics of `lens` from `views` of an image `width × height`.
/// `fix_aspect` holds fx = fy (`CALIB_FIX_ASPECT_RATIO` with ratio 1).
pub fn fit(views: &[ViewObs], width: u32, height: u32, lens: LensModel, fix_aspect: bool) -> Result<Fit, Error> {
    let obj: Vector<Vector<Point3f>> = views.iter().map(|v| points3f(&v.object)).collect();
    let img: Vector<Vector<Point2f>> = views.iter().map(|v| points2f(&v.image)).collect();
    let size = Size::new(width as i32, height as i32);
    let mut rvecs = Vector::<Mat>::new();
    let mut tvecs = Vector::<Mat>::new();
    let (model, opencv_stdev) = if lens == LensModel::Fisheye4 {
        let mut k = Mat::default();
        let mut d = Mat::default();
        let flags = calib3d::Fisheye_CALIB_RECOMPUTE_EXTRINSIC | calib3d::Fisheye_CALIB_FIX_SKEW;
        calib3d::calibrate(
            &obj,
            &img,
            size,
            &mut k,
            &mut d,
            &mut rvecs,
            &mut tvecs,
            flags,
            criteria()?,
        )
        .map_err(cv_err("fisheye::calibrate"))?;
        let like = Distortion::Fisheye4 { k: [0.0; 4] };
        (model_from_cv(&k, &d, &like, width, height)?, None)
    } else {
        let mut k = camera_matrix(1.0, 1.0, width as f64 / 2.0, height as f64 / 2.0)?;
        let mut d = Mat::default();
        let (mut sd_i, mut sd_e, mut pve) = (Mat::default(), Mat::default(), Mat::default());
        let mut flags = lens.opencv_flags();
        if fix_aspect {
            flags |= calib3d::CALIB_FIX_ASPECT_RATIO;
        }
        calib3d::calibrate_camera_extended(
            &obj,
            &img,
            size,
            &mut k,
            &mut d,
            &mut rvecs,
            &mut tvecs,
            &mut sd_i,
            &mut sd_e,
            &mut pve,
            flags,
            criteria()?,
        )
        .map_err(cv_err("calibrateCamera"))?;
        let like = if lens == LensModel::Rational8 {
            Distortion::Rational8 { k: [0.0; 8] }
        } else {
            Distortion::Pinhole5 { k: [0.0; 5] }
        };
        let sd = [
            mat_f64(&sd_i, 0)?,
            mat_f64(&sd_i, 1)?,
            mat_f64(&sd_i, 2)?,
            mat_f64(&sd_i, 3)?,
        ];
        (model_from_cv(&k, &d, &like, width, height)?, Some(sd))
    };
    let mut poses = Vec::with_capacity(views.len());
    for (r, t) in rvecs.iter().zip(tvecs.iter()) {
        poses.push(rigid(&r, &t)?);
    }
    let res: Vec<Vec<DVec2>> = views
        .iter()
        .zip(&poses)
        .map(|(v, p)| view_residuals(&model, p, v))
        .collect();
    let per_view_rms = res.iter().map(|r| rms(r)).collect();
    let all: Vec<DVec2> = res.into_iter().flatten().collect();
    Ok(Fit {
        rms: rms(&all),
        model,
        poses,
        per_view_rms,
        opencv_stdev,
    })
}

/// `cam_from_target` for known intrinsics (see module docs). `object` must
/// be planar (z = 0) with at least 4 points.
pub fn solve_pose(model: &CameraModel, object: &[DVec3], image: &[DVec2]) -> Result<Rigid, Error> {
    if object.len() < 4 || object.len() != image.len() {
        return Err(Error::invalid(
            "the pose",
            "a pose needs at least 4 point correspondences",
        ));
    }
    let norm: Vec<DVec2> = image
        .iter()
        .map(|q| {
            let r = model.unproject(*q);
            DVec2::new(r.x / r.z, r.y / r.z)
        })
        .collect();
    let k = camera_matrix(1.0, 1.0, 0.0, 0.0)?;
    let (mut rvec, mut tvec) = (Mat::default(), Mat::default());
    let method = if object.len() == 4 {
        calib3d::SOLVEPNP_IPPE_SQUARE
    } else {
        calib3d::SOLVEPNP_IPPE
    };
    let ok = calib3d::solve_pnp(
        &points3f(object),
        &points2f(&norm),
        &k,
        &Mat::default(),
        &mut rvec,
        &mut tvec,
        false,
        method,
    )
    .map_err(cv_err("solvePnP"))?;
    if !ok {
        return Err(Error::invalid("the corners", "solvePnP found no pose for them"));
    }
    let init = rigid(&rvec, &tvec)?;
    Ok(refine_pose(model, object, image, init))
}

/// Gauss–Newton on the pixel reprojection error of one pose.
pub fn refine_pose(model: &CameraModel, object: &[DVec3], image: &[DVec2], init: Rigid) -> Rigid {
    let v = ViewObs {
        name: String::new(),
        object: object.to_vec(),
        image: image.to_vec(),
    };
    let mut pose = init;
    let mut cost = rms(&view_residuals(model, &pose, &v));
    for _ in 0..10 {
        let j = jac_pose(model, &pose, object);
        let r: Vec<f64> = view_residuals(model, &pose, &v)
            .iter()
            .flat_map(|d| [d.x, d.y])
            .collect();
        let Some(step) = gauss_newton_step(&j, &r) else { break };
        let rv = pose.rvec() + DVec3::new(step[0], step[1], step[2]);
        let tv = pose.translation + DVec3::new(step[3], step[4], step[5]);
        let next = Rigid::from_rvec_tvec(rv, tv);
        let c = rms(&view_residuals(model, &next, &v));
        if !(c < cost) {
            break;
        }
        let converged = cost - c < 1e-12;
        pose = next;
        cost = c;
        if converged {
            break;
        }
    }
    pose
}
