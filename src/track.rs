//! Marker pose: where the virtual objects go (the paper used ARToolKit).
//!
//! ArUco markers through OpenCV contrib 4.6 (`aruco::detectMarkers` with
//! sub-pixel corner refinement), and the pose from the marker's physical
//! side L by `solvePnP` with IPPE_SQUARE (Collins & Bartoli 2014), refined
//! by Gauss–Newton on the pixel error ([`crate::calib::solve::solve_pose`]).
//!
//! The marker frame is OpenCV's: origin at the marker's centre, x right, y up
//! as printed, z out of the marker towards the viewer; corners in the order
//! detectMarkers returns them, (−L/2, L/2), (L/2, L/2), (L/2, −L/2), (−L/2, −L/2).

use glam::{DVec2, DVec3};
use opencv::aruco;
use opencv::core::{Mat, Point2f, Ptr, Vector};
use opencv::prelude::*;

use crate::calib::cv::{cv_err, from_points2f, mat_from_gray};
use crate::calib::detect::dictionary;
use crate::calib::solve::solve_pose;
use crate::calib::uncertainty::{rms, view_residuals, ViewObs};
use crate::error::Error;
use crate::geom::{CameraModel, Rigid};
use crate::image::{Gray8, ImageTarget};

/// A marker found in a frame.
#[derive(Clone, Debug)]
pub struct MarkerPose {
    /// Its id in the dictionary.
    pub id: i32,
    /// `cam_from_marker`.
    pub cam_from_marker: Rigid,
    /// The detected corners (px).
    pub corners: [DVec2; 4],
    /// Reprojection RMS of the four corners (px).
    pub rms_px: f64,
}

/// The marker's corners in its own frame, in detection order.
pub fn marker_corners(side_m: f64) -> [DVec3; 4] {
    let h = side_m / 2.0;
    [
        DVec3::new(-h, h, 0.0),
        DVec3::new(h, h, 0.0),
        DVec3::new(h, -h, 0.0),
        DVec3::new(-h, -h, 0.0),
    ]
}

/// Finds markers and their poses in frames from one calibrated camera.
pub struct MarkerTracker {
    model: CameraModel,
    side_m: f64,
    dict: Ptr<aruco::Dictionary>,
    params: Ptr<aruco::DetectorParameters>,
}

impl MarkerTracker {
    /// A tracker for markers of side `side_m` metres from dictionary `dict`.
    pub fn new(model: CameraModel, dict: &str, side_m: f64) -> Result<MarkerTracker, Error> {
        if !(side_m > 0.0 && side_m < 10.0) {
            return Err(Error::invalid(
                "--marker-size",
                format!("marker side {side_m} m must be in (0, 10)"),
            ));
        }
        let mut params = aruco::DetectorParameters::create().map_err(cv_err("DetectorParameters"))?;
        // CORNER_REFINE_SUBPIX: cornerSubPix on each marker corner.
        params.set_corner_refinement_method(1);
        params.set_corner_refinement_win_size(5);
        params.set_corner_refinement_min_accuracy(0.01);
        params.set_corner_refinement_max_iterations(100);
        Ok(MarkerTracker {
            model,
            side_m,
            dict: dictionary(dict)?,
            params,
        })
    }

    /// Every marker in `frame`, with its pose.
    pub fn detect(&self, frame: &Gray8) -> Result<Vec<MarkerPose>, Error> {
        let m = mat_from_gray(frame)?;
        let mut corners = Vector::<Vector<Point2f>>::new();
        let mut ids = Vector::<i32>::new();
        let mut rejected = Vector::<Vector<Point2f>>::new();
        aruco::detect_markers(&m, &self.dict, &mut corners, &mut ids, &self.params, &mut rejected)
            .map_err(cv_err("detectMarkers"))?;
        let obj = marker_corners(self.side_m);
        let mut out = Vec::new();
        for (c, id) in corners.iter().zip(ids.iter()) {
            let q = from_points2f(&c);
            if q.len() != 4 {
                continue;
            }
            let pose = solve_pose(&self.model, &obj, &q)?;
            let v = ViewObs {
                name: format!("marker {id}"),
                object: obj.to_vec(),
                image: q.clone(),
            };
            out.push(MarkerPose {
                id,
                rms_px: rms(&view_residuals(&self.model, &pose, &v)),
                cam_from_marker: pose,
                corners: [q[0], q[1], q[2], q[3]],
            });
        }
        Ok(out)
    }
}

/// The printed marker `id` as a simulator texture of `px` pixels per side,
/// with a white quiet zone of a quarter side around it, laid in the marker
/// frame of [`marker_corners`].
pub fn marker_texture(dict: &str, id: i32, side_m: f64, px: u32) -> Result<ImageTarget, Error> {
    let d = dictionary(dict)?;
    let mut img = Mat::default();
    aruco::draw_marker(&d, id, px as i32, &mut img, 1).map_err(cv_err("drawMarker"))?;
    let marker = crate::calib::cv::gray_from_mat(&img)?;
    let margin = px / 4;
    let full = px + 2 * margin;
    let mut pixels = vec![255u8; (full * full) as usize];
    for y in 0..px {
        for x in 0..px {
            pixels[((y + margin) * full + x + margin) as usize] = marker.pixels[(y * px + x) as usize];
        }
    }
    let s = px as f64 / side_m;
    let off = side_m / 2.0 * s + margin as f64;
    Ok(ImageTarget {
        image: Gray8 {
            width: full,
            height: full,
            pixels,
        },
        px_per_metre: DVec2::new(s, -s),
        offset_px: DVec2::new(off, off),
        black_white: (crate::calib::board::BLACK, crate::calib::board::WHITE),
    })
}

/// Pose error and jitter over a sequence of frames of a marker at one known pose.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct Jitter {
    /// Frames in which the marker was found.
    pub found: usize,
    /// Frames rendered.
    pub frames: usize,
    /// |mean position − truth| (mm).
    pub bias_mm: f64,
    /// Angle between the mean rotation's… (here: mean per-frame angle to truth, degrees).
    pub mean_angle_deg: f64,
    /// Standard deviation of the position about its mean (mm, 3D RMS).
    pub jitter_mm: f64,
    /// 95th percentile of per-frame position error (mm).
    pub p95_position_mm: f64,
    /// 95th percentile of per-frame rotation error (degrees).
    pub p95_angle_deg: f64,
}

/// Summarises per-frame poses against the truth.
pub fn jitter(truth: &Rigid, poses: &[Rigid], frames: usize) -> Jitter {
    let n = poses.len().max(1) as f64;
    let pos: Vec<DVec3> = poses.iter().map(|p| p.translation).collect();
    let mean = pos.iter().copied().sum::<DVec3>() / n;
    let mut perr: Vec<f64> = pos.iter().map(|p| (*p - truth.translation).length() * 1e3).collect();
    let mut aerr: Vec<f64> = poses
        .iter()
        .map(|p| crate::geom::rotation_angle_between(&p.rotation, &truth.rotation).to_degrees())
        .collect();
    let p95 = |v: &mut Vec<f64>| {
        v.sort_by(f64::total_cmp);
        v.get(((v.len() as f64 * 0.95).ceil() as usize).saturating_sub(1))
            .copied()
            .unwrap_or(f64::NAN)
    };
    Jitter {
        found: poses.len(),
        frames,
        bias_mm: (mean - truth.translation).length() * 1e3,
        mean_angle_deg: aerr.iter().sum::<f64>() / n,
        jitter_mm: (pos.iter().map(|p| (*p - mean).length_squared()).sum::<f64>() / n).sqrt() * 1e3,
        p95_position_mm: p95(&mut perr),
        p95_angle_deg: p95(&mut aerr),
    }
}
