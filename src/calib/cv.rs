//! The boundary with OpenCV: conversions between our types and its own, and
//! its errors as ours. Nothing else in the crate touches `opencv::core`
//! types directly except through these.

use glam::{DMat3, DVec2, DVec3};
use opencv::core::{Mat, Point2f, Point3f, Vector};
use opencv::prelude::*;

use crate::error::Error;
use crate::geom::{CameraModel, Distortion, Rigid};
use crate::image::Gray8;

/// An OpenCV error, with what we were doing.
pub fn cv_err(context: &str) -> impl Fn(opencv::Error) -> Error + '_ {
    move |source| Error::OpenCv {
        context: context.to_string(),
        source,
    }
}

/// A `CV_8UC1` Mat holding a copy of `img`.
pub fn mat_from_gray(img: &Gray8) -> Result<Mat, Error> {
    let m = Mat::new_rows_cols_with_data(img.height as i32, img.width as i32, &img.pixels)
        .map_err(cv_err("Mat from image"))?;
    m.try_clone().map_err(cv_err("Mat clone"))
}

/// A `CV_8UC1` Mat back to our image.
pub fn gray_from_mat(m: &Mat) -> Result<Gray8, Error> {
    let m = if m.is_continuous() {
        m.clone()
    } else {
        m.try_clone().map_err(cv_err("Mat clone"))?
    };
    let bytes = m.data_bytes().map_err(cv_err("Mat bytes"))?.to_vec();
    Ok(Gray8 {
        width: m.cols() as u32,
        height: m.rows() as u32,
        pixels: bytes,
    })
}

/// Points to OpenCV's single-precision 2D points.
pub fn points2f(p: &[DVec2]) -> Vector<Point2f> {
    p.iter().map(|q| Point2f::new(q.x as f32, q.y as f32)).collect()
}

/// Points to OpenCV's single-precision 3D points.
pub fn points3f(p: &[DVec3]) -> Vector<Point3f> {
    p.iter()
        .map(|q| Point3f::new(q.x as f32, q.y as f32, q.z as f32))
        .collect()
}

/// OpenCV 2D points back.
pub fn from_points2f(v: &Vector<Point2f>) -> Vec<DVec2> {
    v.iter().map(|p| DVec2::new(p.x as f64, p.y as f64)).collect()
}

/// A 3×3 `CV_64F` camera matrix.
pub fn camera_matrix(fx: f64, fy: f64, cx: f64, cy: f64) -> Result<Mat, Error> {
    Mat::from_slice_2d(&[[fx, 0.0, cx], [0.0, fy, cy], [0.0, 0.0, 1.0]]).map_err(cv_err("camera matrix"))
}

/// The distortion coefficients of a model, in OpenCV's order, as a row.
pub fn dist_coeffs(d: &Distortion) -> Result<Mat, Error> {
    let v: Vec<f64> = match d {
        Distortion::Pinhole5 { k } => k.to_vec(),
        Distortion::Rational8 { k } => k.to_vec(),
        Distortion::Fisheye4 { k } => k.to_vec(),
    };
    Mat::from_slice_2d(&[v]).map_err(cv_err("distortion coefficients"))
}

/// Reads the `i`-th f64 of a continuous Mat of any shape.
pub fn mat_f64(m: &Mat, i: usize) -> Result<f64, Error> {
    let cols = m.cols().max(1) as usize;
    if m.rows() == 1 || m.cols() == 1 {
        let (r, c) = if m.rows() == 1 { (0, i) } else { (i, 0) };
        return m.at_2d::<f64>(r as i32, c as i32).copied().map_err(cv_err("Mat read"));
    }
    m.at_2d::<f64>((i / cols) as i32, (i % cols) as i32)
        .copied()
        .map_err(cv_err("Mat read"))
}

/// A 3-vector Mat (rvec or tvec; 3×1 or 1×3) as a DVec3.
pub fn vec3(m: &Mat) -> Result<DVec3, Error> {
    Ok(DVec3::new(mat_f64(m, 0)?, mat_f64(m, 1)?, mat_f64(m, 2)?))
}

/// A 3×3 Mat as a DMat3.
pub fn mat3(m: &Mat) -> Result<DMat3, Error> {
    let mut a = [0.0; 9];
    for (i, v) in a.iter_mut().enumerate() {
        *v = *m
            .at_2d::<f64>((i / 3) as i32, (i % 3) as i32)
            .map_err(cv_err("Mat read"))?;
    }
    Ok(DMat3::from_cols_array(&a).transpose())
}

/// A pose from OpenCV's rvec/tvec Mats.
pub fn rigid(rvec: &Mat, tvec: &Mat) -> Result<Rigid, Error> {
    Ok(Rigid::from_rvec_tvec(vec3(rvec)?, vec3(tvec)?))
}

/// OpenCV's intrinsics back into a [`CameraModel`] of the same family as `like`.
pub fn model_from_cv(k: &Mat, d: &Mat, like: &Distortion, width: u32, height: u32) -> Result<CameraModel, Error> {
    let n = (d.rows() * d.cols()) as usize;
    let coeff = |i: usize| if i < n { mat_f64(d, i) } else { Ok(0.0) };
    let distortion = match like {
        Distortion::Pinhole5 { .. } => Distortion::Pinhole5 {
            k: [coeff(0)?, coeff(1)?, coeff(2)?, coeff(3)?, coeff(4)?],
        },
        Distortion::Rational8 { .. } => {
            let mut k = [0.0; 8];
            for (i, v) in k.iter_mut().enumerate() {
                *v = coeff(i)?;
            }
            Distortion::Rational8 { k }
        }
        Distortion::Fisheye4 { .. } => Distortion::Fisheye4 {
            k: [coeff(0)?, coeff(1)?, coeff(2)?, coeff(3)?],
        },
    };
    Ok(CameraModel {
        fx: *k.at_2d::<f64>(0, 0).map_err(cv_err("K"))?,
        fy: *k.at_2d::<f64>(1, 1).map_err(cv_err("K"))?,
        cx: *k.at_2d::<f64>(0, 2).map_err(cv_err("K"))?,
        cy: *k.at_2d::<f64>(1, 2).map_err(cv_err("K"))?,
        distortion,
        width,
        height,
    })
}
