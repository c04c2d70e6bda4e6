//! Warnings about weak calibration data: the things that make a low RMS
//! meaningless. Each names the fix.

use std::fmt;

use glam::DVec3;

use super::uncertainty::ViewObs;
use crate::geom::Rigid;

/// Fewer views than this draws a warning.
pub const MIN_VIEWS: usize = 10;
/// A board whose convex area covers less than this fraction of the image (median over views) is "small".
pub const MIN_BOARD_AREA: f64 = 0.05;
/// Every view tilted less than this (degrees) leaves the focal length unobservable.
pub const MIN_TILT_DEG: f64 = 10.0;
/// Corners in fewer than this fraction of a 10 × 10 grid of image cells is poor coverage.
pub const MIN_COVERAGE: f64 = 0.5;
/// A focal length 1σ above this fraction is too uncertain to trust.
pub const MAX_FOCAL_REL_SIGMA: f64 = 0.005;

/// A reason to distrust a calibration.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum Warning {
    /// Too few views.
    FewViews {
        /// How many were used.
        views: usize,
    },
    /// The board is small in the image.
    SmallBoard {
        /// Median fraction of the image its corners span.
        median_area: f64,
    },
    /// All views nearly face the camera.
    FrontoParallel {
        /// The largest tilt among the views, degrees.
        max_tilt_deg: f64,
    },
    /// The corners leave much of the image empty.
    PoorCoverage {
        /// Fraction of grid cells with a corner.
        covered: f64,
    },
    /// The focal length's uncertainty is large.
    FocalUncertain {
        /// σ_f / f.
        relative_sigma: f64,
    },
    /// Views rejected as outliers by their RMS.
    OutlierViews {
        /// Their names.
        views: Vec<String>,
    },
}

impl fmt::Display for Warning {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Warning::FewViews { views } => write!(
                f,
                "only {views} usable views; take at least {MIN_VIEWS}, tilted and spread over the image"
            ),
            Warning::SmallBoard { median_area } => write!(
                f,
                "the board covers only {:.1}% of the image in a typical view; bring it closer so that \
                 distortion is observed (>= {:.0}%)",
                median_area * 100.0,
                MIN_BOARD_AREA * 100.0
            ),
            Warning::FrontoParallel { max_tilt_deg } => write!(
                f,
                "every view faces the camera (max tilt {max_tilt_deg:.1}°): the focal length is not observable \
                 apart from the distance; tilt the board 20–45° in some views"
            ),
            Warning::PoorCoverage { covered } => write!(
                f,
                "corners were seen in only {:.0}% of the image; the model is extrapolated elsewhere \
                 (see coverage.png); move the board into the corners",
                covered * 100.0
            ),
            Warning::FocalUncertain { relative_sigma } => write!(
                f,
                "the focal length is uncertain to {:.2}% (1σ); add tilted views",
                relative_sigma * 100.0
            ),
            Warning::OutlierViews { views } => write!(
                f,
                "views {} were rejected as outliers (per-view RMS far above the median); check them for \
                 blur, a bent board or misdetection",
                views.join(", ")
            ),
        }
    }
}

/// The convex hull of `pts`, counter-clockwise (Andrew's monotone chain).
pub fn convex_hull(pts: &[glam::DVec2]) -> Vec<glam::DVec2> {
    let mut p: Vec<glam::DVec2> = pts.iter().copied().filter(|q| q.is_finite()).collect();
    p.sort_by(|a, b| a.x.total_cmp(&b.x).then(a.y.total_cmp(&b.y)));
    if p.len() < 3 {
        return p;
    }
    let cross = |o: glam::DVec2, a: glam::DVec2, b: glam::DVec2| (a - o).perp_dot(b - o);
    let mut hull: Vec<glam::DVec2> = Vec::new();
    for pass in 0..2 {
        let start = hull.len();
        let iter: Box<dyn Iterator<Item = &glam::DVec2>> = if pass == 0 {
            Box::new(p.iter())
        } else {
            Box::new(p.iter().rev())
        };
        for &q in iter {
            while hull.len() >= start + 2 && cross(hull[hull.len() - 2], hull[hull.len() - 1], q) <= 0.0 {
                hull.pop();
            }
            hull.push(q);
        }
        hull.pop();
    }
    hull
}

fn hull_area(pts: &[glam::DVec2]) -> f64 {
    let hull = convex_hull(pts);
    let n = hull.len();
    if n < 3 {
        return 0.0;
    }
    (0..n).map(|i| hull[i].perp_dot(hull[(i + 1) % n])).sum::<f64>().abs() / 2.0
}

/// Whether `q` lies inside the convex hull `hull` (counter-clockwise).
pub fn inside_hull(hull: &[glam::DVec2], q: glam::DVec2) -> bool {
    let n = hull.len();
    n >= 3 && (0..n).all(|i| (hull[(i + 1) % n] - hull[i]).perp_dot(q - hull[i]) >= 0.0)
}

/// The observed region: inside the board's hull in at least one view.
pub fn observed_region(views: &[ViewObs]) -> impl Fn(glam::DVec2) -> bool {
    let hulls: Vec<Vec<glam::DVec2>> = views.iter().map(|v| convex_hull(&v.image)).collect();
    move |q| hulls.iter().any(|h| inside_hull(h, q))
}

/// Fraction of a 10 × 10 grid of image cells holding at least one corner.
pub fn coverage(views: &[ViewObs], width: u32, height: u32) -> f64 {
    let mut cells = [false; 100];
    for q in views.iter().flat_map(|v| &v.image) {
        let i = ((q.x + 0.5) / width as f64 * 10.0).floor().clamp(0.0, 9.0) as usize;
        let j = ((q.y + 0.5) / height as f64 * 10.0).floor().clamp(0.0, 9.0) as usize;
        cells[j * 10 + i] = true;
    }
    cells.iter().filter(|c| **c).count() as f64 / 100.0
}

/// The angle between the board's normal and the optical axis, degrees. A
/// board parallel to the image plane images as a similarity, whatever its
/// position, so focal length and distance trade off exactly: only tilt
/// separates them (Zhang 2000, §3 and the degenerate configurations of its
/// appendix).
pub fn tilt_deg(pose: &Rigid) -> f64 {
    let normal = pose.rotate(DVec3::Z);
    normal.z.abs().clamp(0.0, 1.0).acos().to_degrees()
}

/// The data checks that need no solution.
pub fn data_warnings(views: &[ViewObs], width: u32, height: u32) -> Vec<Warning> {
    let mut w = Vec::new();
    if views.len() < MIN_VIEWS {
        w.push(Warning::FewViews { views: views.len() });
    }
    let mut areas: Vec<f64> = views
        .iter()
        .map(|v| hull_area(&v.image) / (width as f64 * height as f64))
        .collect();
    areas.sort_by(f64::total_cmp);
    if let Some(&m) = areas.get(areas.len() / 2) {
        if m < MIN_BOARD_AREA {
            w.push(Warning::SmallBoard { median_area: m });
        }
    }
    let c = coverage(views, width, height);
    if c < MIN_COVERAGE {
        w.push(Warning::PoorCoverage { covered: c });
    }
    w
}

/// The checks on a solution: tilt and focal uncertainty.
pub fn solution_warnings(views: &[ViewObs], poses: &[Rigid], focal: f64, focal_sigma: Option<f64>) -> Vec<Warning> {
    let mut w = Vec::new();
    let max_tilt = views.iter().zip(poses).map(|(_, p)| tilt_deg(p)).fold(0.0, f64::max);
    if max_tilt < MIN_TILT_DEG {
        w.push(Warning::FrontoParallel { max_tilt_deg: max_tilt });
    }
    if let Some(s) = focal_sigma {
        if !(s / focal <= MAX_FOCAL_REL_SIGMA) {
            w.push(Warning::FocalUncertain {
                relative_sigma: s / focal,
            });
        }
    }
    w
}

#[cfg(test)]
mod tests {
    use super::*;
    use glam::DVec2;

    #[test]
    fn hull_area_of_a_square_with_interior_points() {
        let mut pts = vec![
            DVec2::new(0.0, 0.0),
            DVec2::new(2.0, 0.0),
            DVec2::new(2.0, 2.0),
            DVec2::new(0.0, 2.0),
        ];
        pts.push(DVec2::new(1.0, 1.0));
        pts.push(DVec2::new(0.5, 1.5));
        assert!((hull_area(&pts) - 4.0).abs() < 1e-12);
    }

    #[test]
    fn tilt_of_a_facing_board_is_zero() {
        let p = Rigid {
            rotation: glam::DMat3::IDENTITY,
            translation: DVec3::new(0.0, 0.0, 1.0),
        };
        assert!(tilt_deg(&p) < 1e-9);
        let p2 = Rigid {
            rotation: glam::DMat3::from_rotation_y(0.5),
            ..p
        };
        assert!((tilt_deg(&p2) - 0.5f64.to_degrees()).abs() < 1e-6);
    }
}
