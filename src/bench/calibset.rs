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
