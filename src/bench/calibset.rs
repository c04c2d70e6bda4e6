//! Simulated calibration sets: a known camera, a board at seeded poses, the
//! rendered views and their exact corners — the truth the calibration is
//! tested against.

use glam::DVec2;

use crate::calib::board::Board;
use crate::calib::uncertainty::ViewObs;
use crate::camera::sim::views::{project_points, render_view, sample_poses, RayMap, RenderSettings};
use crate::geom::{CameraModel, Distortion, Rigid};
use crate::image::{Gray8, Target};
use crate::rng::Rng;

/// An HMD pass-through camera: 1280 × 960, about 65° horizontal field of view,
/// barrel distortion of a typical wide M12 lens, principal point off centre.
pub fn hmd_camera() -> CameraModel {
    CameraModel {
        fx: 1000.0,
        fy: 1002.0,
        cx: 652.3,
        cy: 471.8,
        distortion: Distortion::Pinhole5 {
            k: [-0.28, 0.11, 4e-4, -3e-4, -0.02],
        },
        width: 1280,
        height: 960,
    }
}

/// A wide-angle HMD pass-through camera whose lens follows OpenCV's rational
/// model: 1280 × 960, fx ≈ 560, about 130° horizontal field of view. The
/// radial factor (1 + k1 r² + k2 r⁴ + k3 r⁶)/(1 + k4 r² + k5 r⁴ + k6 r⁶)
/// (OpenCV 4.6 docs, "Camera Calibration and 3D Reconstruction", the
/// `CALIB_RATIONAL_MODEL` formula; [`crate::geom`]) falls from 1 at the axis
/// to 0.76 at r = 1 (45°) and 0.45 at r = 3 (72°), with r·factor rising
/// monotonically (to k2/k5 · r as r → ∞): a barrel no polynomial of
/// `pinhole5` follows out to the image's edge.
pub fn hmd_wide_rational() -> CameraModel {
    CameraModel {
        fx: 560.0,
        fy: 561.5,
        cx: 644.1,
        cy: 476.3,
        distortion: Distortion::Rational8 {
            k: [0.8, 0.1, 2e-4, -1.5e-4, 0.0, 1.2, 0.3, 0.0],
        },
        width: 1280,
        height: 960,
    }
}

/// A fisheye HMD tracking camera: `cv::fisheye`'s model (OpenCV 4.6 docs,
/// "Fisheye camera model": θ_d = θ(1 + k1θ² + k2θ⁴ + k3θ⁶ + k4θ⁸), with the
/// distorted point at θ_d/r times the normalised one, θ = atan r;
/// [`crate::geom`]), nearly equidistant: 1280 × 960, fx ≈ 420, so the
/// image's left and right edges lie about 85° off the axis; its image circle
/// ends at [`HMD_FISHEYE_FIELD_DEG`] (the image's corners are dark). Boards
/// reach angles where r = tan θ is over 5, beyond what any rational function
/// of r² fitted by `calibrateCamera` follows.
pub fn hmd_fisheye() -> CameraModel {
    CameraModel {
        fx: 420.0,
        fy: 420.8,
        cx: 638.4,
        cy: 482.7,
        distortion: Distortion::Fisheye4 {
            k: [0.03, -0.01, 2e-3, -2e-4],
        },
        width: 1280,
        height: 960,
    }
}

/// The half-angle (degrees) of [`hmd_fisheye`]'s image circle: nothing
/// farther off the axis is imaged ([`SimViews::visible`]).
pub const HMD_FISHEYE_FIELD_DEG: f64 = 80.0;

/// The simulated calibration board: 16 × 12 inner corners of 15 mm (an A3
/// target, 192 corners). With 20 views at 0.2 px corner noise it pins fx to
/// ~0.03% and the principal point to ~0.06% (1σ); the 9 × 6 board of
/// OpenCV's samples gives 2–3× that, enough to miss a 0.2% target by chance.
pub const SIM_BOARD: &str = "chessboard:16x12:0.015";

/// A rendered set of board views with their truth.
pub struct SimViews {
    /// The camera that took them.
    pub truth: CameraModel,
    /// The board.
    pub board: Board,
    /// `cam_from_board` of each view.
    pub poses: Vec<Rigid>,
    /// The rendered images.
    pub images: Vec<Gray8>,
}

impl SimViews {
    /// Renders `n` views of `target` (the board's own chessboard texture when
    /// `None`) at [`sample_poses`] from `seed`.
    pub fn render(
        truth: &CameraModel,
        board: &Board,
        target: Option<&dyn Target>,
        n: usize,
        settings: &RenderSettings,
        seed: u64,
    ) -> SimViews {
        let poses = sample_poses(truth, board.printed_extent(), n, seed);
        let rays = RayMap::new(truth, settings.supersample);
        let target = target.unwrap_or(board);
        let images = poses
            .iter()
            .enumerate()
            .map(|(i, p)| render_view(&rays, target, p, settings, seed, i as u64))
            .collect();
        SimViews {
            truth: truth.clone(),
            board: board.clone(),
            poses,
            images,
        }
    }

    /// The exact corners of every view (no detection, no noise).
    pub fn truth_views(&self) -> Vec<ViewObs> {
        let obj = self.board.object_points();
        self.poses
            .iter()
            .enumerate()
            .map(|(i, p)| ViewObs {
                name: format!("sim-view-{i:02}"),
                object: obj.clone(),
                image: project_points(&self.truth, p, &obj)
                    .into_iter()
                    .map(|q| q.unwrap_or(DVec2::NAN))
                    .collect(),
            })
            .collect()
    }

    /// Poses for `n` views of `board` through `truth` ([`sample_poses`] from
    /// `seed`) without rendering them (`images` is empty): for tests that need
    /// only corners ([`SimViews::renoised`], [`SimViews::visible`]).
    pub fn poses_only(truth: &CameraModel, board: &Board, n: usize, seed: u64) -> SimViews {
        SimViews {
            truth: truth.clone(),
            board: board.clone(),
            poses: sample_poses(truth, board.printed_extent(), n, seed),
            images: Vec::new(),
        }
    }

    /// [`SimViews::renoised`], keeping only the corners whose exact
    /// projection lies inside the image and at most `max_field_deg` off the
    /// optical axis (a fisheye's image circle): a wide lens bows the board's
    /// edges out past the frame that [`sample_poses`] fits its outline to.
    pub fn visible(&self, sigma_px: f64, seed: u64, max_field_deg: f64) -> Vec<ViewObs> {
        let (w, h) = (self.truth.width as f64, self.truth.height as f64);
        let inside = |q: DVec2| q.x >= 0.0 && q.y >= 0.0 && q.x <= w - 1.0 && q.y <= h - 1.0;
        let cos_max = max_field_deg.to_radians().cos();
        let obj = self.board.object_points();
        self.truth_views()
            .iter()
            .zip(self.renoised(sigma_px, seed))
            .zip(&self.poses)
            .map(|((exact, noisy), pose)| {
                let keep: Vec<bool> = exact
                    .image
                    .iter()
                    .zip(&obj)
                    .map(|(q, p)| inside(*q) && pose.apply(*p).normalize().z >= cos_max)
                    .collect();
                let pick = |v: &[glam::DVec3]| v.iter().zip(&keep).filter(|k| *k.1).map(|k| *k.0).collect();
                ViewObs {
                    name: noisy.name.clone(),
                    object: pick(&noisy.object),
                    image: noisy.image.iter().zip(&keep).filter(|k| *k.1).map(|k| *k.0).collect(),
                }
            })
            .collect()
    }

    /// The exact corners plus isotropic Gaussian noise of `sigma_px` per
    /// coordinate, seeded: cheap re-runs of the same views.
    pub fn renoised(&self, sigma_px: f64, seed: u64) -> Vec<ViewObs> {
        let mut views = self.truth_views();
        for (i, v) in views.iter_mut().enumerate() {
            let mut rng = Rng::stream(seed, 0xC0FFEE, i as u64);
            for q in &mut v.image {
                *q += DVec2::new(rng.normal(), rng.normal()) * sigma_px;
            }
        }
        views
    }
}
