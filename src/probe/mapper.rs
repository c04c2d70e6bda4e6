//! The ball's inverse mapping: a camera-frame direction → the ball-image
//! position that reflects it, for the orthographic and perspective-correct
//! projections (the maths is in [`super::unwrap`]'s module docs). Shared by
//! the unwrap and the reflectance measurement.

use std::f64::consts::{PI, TAU};

use glam::{DVec2, DVec3};

use super::unwrap::Projection;
use crate::error::Error;
use crate::geom::CameraModel;
use crate::geom::Circle;

const WHAT: &str = "the unwrap";
/// Pixels within this distance of the rim are not used (they mix ball and
/// background, and the bilinear read reaches one pixel further).
pub const RIM_MARGIN_PX: f64 = 1.5;

/// The inverse mapping: camera-frame direction → ball-image position, kept
/// to positions inside the image (0 ≤ x ≤ w − 1, 0 ≤ y ≤ h − 1).
pub(crate) struct Mapper<'a> {
    geom: Geometry<'a>,
    max: DVec2,
}

/// The two projections' geometry.
enum Geometry<'a> {
    Ortho {
        centre: DVec2,
        radius: f64,
    },
    Persp {
        camera: &'a CameraModel,
        axis: DVec3,
        k: f64,
        ball_centre: DVec3,
        ball_radius: f64,
        cos_limit: f64,
    },
}

/// The root θ ∈ [0, acos k] of 2θ − ω(θ) − β = 0 (see the module docs), or
/// `None` when β is beyond the visible cap.
fn normal_angle(beta: f64, k: f64) -> Option<f64> {
    let hi0 = k.clamp(-1.0, 1.0).acos();
    let f = |t: f64| 2.0 * t - (-k * t.sin()).atan2(1.0 - k * t.cos()) - beta;
    if f(hi0) < 0.0 {
        return None;
    }
    let (mut lo, mut hi) = (0.0, hi0);
    let mut t = (0.5 * beta).clamp(lo, hi);
    for _ in 0..60 {
        let ft = f(t);
        if ft.abs() < 1e-14 {
            break;
        }
        if ft < 0.0 {
            lo = t;
        } else {
            hi = t;
        }
        let dw = (k * k - k * t.cos()) / (1.0 - 2.0 * k * t.cos() + k * k);
        let next = t - ft / (2.0 - dw);
        t = if next > lo && next < hi { next } else { 0.5 * (lo + hi) };
        if hi - lo < 1e-15 {
            break;
        }
    }
    Some(t)
}

impl Mapper<'_> {
    /// Straight behind the ball, seen from the camera (camera frame).
    pub(crate) fn back(&self) -> DVec3 {
        match &self.geom {
            Geometry::Ortho { .. } => DVec3::Z,
            Geometry::Persp { axis, .. } => *axis,
        }
    }

    /// The ball's centre in the camera frame (perspective only).
    pub(crate) fn ball_centre(&self) -> Option<DVec3> {
        match &self.geom {
            Geometry::Ortho { .. } => None,
            Geometry::Persp { ball_centre, .. } => Some(*ball_centre),
        }
    }

    /// The image position whose ball pixel reflects camera-frame direction
    /// `r` (unit), or `None` if no usable pixel does.
    pub(crate) fn image_pos(&self, r: DVec3) -> Option<DVec2> {
        let q = self.ball_pos(r)?;
        (q.x >= 0.0 && q.y >= 0.0 && q.x <= self.max.x && q.y <= self.max.y).then_some(q)
    }

    fn ball_pos(&self, r: DVec3) -> Option<DVec2> {
        match &self.geom {
            Geometry::Ortho { centre, radius } => {
                let h = r - DVec3::Z; // r + c with c = −z
                if h.length_squared() < 1e-24 {
                    return None;
                }
                let n = h.normalize();
                let q = DVec2::new(n.x, n.y) * *radius;
                (q.length() <= *radius - RIM_MARGIN_PX).then_some(*centre + q)
            }
            Geometry::Persp {
                camera,
                axis,
                k,
                ball_centre,
                ball_radius,
                cos_limit,
            } => {
                let e1 = -*axis;
                let cb = r.dot(e1);
                let w = r - cb * e1;
                let sb = w.length();
                let (beta, e2) = if sb < 1e-15 {
                    (if cb > 0.0 { 0.0 } else { PI }, e1.any_orthonormal_vector())
                } else {
                    (sb.atan2(cb), w / sb)
                };
                let theta = normal_angle(beta, *k)?;
                let p = *ball_centre + *ball_radius * (theta.cos() * e1 + theta.sin() * e2);
                if p.normalize().dot(*axis) < *cos_limit {
                    return None; // within the rim margin, or beyond the silhouette
                }
                camera.project(p)
            }
        }
    }

    /// The smaller singular value of ∂q/∂ω at `r` (pixels per radian).
    pub(crate) fn rate(&self, r: DVec3) -> Option<f64> {
        let t1 = r.any_orthonormal_vector();
        let t2 = r.cross(t1);
        let e = 1e-5;
        let d = |t: DVec3| -> Option<DVec2> {
            Some((self.image_pos((r + e * t).normalize())? - self.image_pos((r - e * t).normalize())?) / (2.0 * e))
        };
        Some(min_singular(d(t1)?, d(t2)?))
    }
}

/// The smaller singular value of the 2×2 matrix with columns `a`, `b`.
pub(crate) fn min_singular(a: DVec2, b: DVec2) -> f64 {
    let e = a.length_squared() + b.length_squared();
    let det = a.x * b.y - a.y * b.x;
    (0.5 * (e - (e * e - 4.0 * det * det).max(0.0).sqrt())).max(0.0).sqrt()
}

/// The silhouette cone of `circle` through `camera`: (axis, sin α).
fn silhouette_cone(camera: &CameraModel, circle: &Circle) -> Option<(DVec3, f64)> {
    let rays: Vec<DVec3> = (0..90)
        .map(|i| {
            let a = i as f64 * TAU / 90.0;
            camera.unproject(DVec2::new(
                circle.cx + circle.radius * a.cos(),
                circle.cy + circle.radius * a.sin(),
            ))
        })
        .collect();
    let mean = rays.iter().fold(DVec3::ZERO, |s, d| s + *d) / rays.len() as f64;
    // The plane best fitting the ray tips: its normal is the covariance's
    // smallest eigenvector, found by power iteration on tr(M)·I − M.
    let mut m = glam::DMat3::ZERO;
    for d in &rays {
        let v = *d - mean;
        m += glam::DMat3::from_cols(v * v.x, v * v.y, v * v.z);
    }
    let shifted = glam::DMat3::from_diagonal(DVec3::splat(m.x_axis.x + m.y_axis.y + m.z_axis.z)) - m;
    let mut axis = mean.try_normalize()?;
    for _ in 0..200 {
        axis = (shifted * axis).try_normalize()?;
    }
    if axis.dot(mean) < 0.0 {
        axis = -axis;
    }
    let cos_a = rays.iter().map(|d| d.dot(axis)).sum::<f64>() / rays.len() as f64;
    let sin_a = (1.0 - cos_a * cos_a).max(0.0).sqrt();
    (sin_a > 1e-6 && sin_a < 0.98).then_some((axis, sin_a))
}

impl<'a> Mapper<'a> {
    /// The mapping for a `width × height` image of the ball `circle` under
    /// `projection`. Errors on a camera model of another size, non-positive
    /// sizes, or a ball too small to unwrap.
    pub(crate) fn new(width: u32, height: u32, circle: &Circle, projection: &'a Projection) -> Result<Self, Error> {
        let max = DVec2::new(width as f64 - 1.0, height as f64 - 1.0);
        let geom = match projection {
            Projection::Orthographic => Geometry::Ortho {
                centre: DVec2::new(circle.cx, circle.cy),
                radius: circle.radius,
            },
            Projection::Perspective { camera, ball_radius_m } => {
                if camera.width != width || camera.height != height {
                    return Err(Error::invalid(
                        WHAT,
                        format!(
                            "the camera model is {}×{} but the image is {width}×{height}; \
                             unwrap the full frame, or use the crop's camera (probe::ball::Crop::camera)",
                            camera.width, camera.height
                        ),
                    ));
                }
                if !(ball_radius_m.is_finite() && *ball_radius_m > 0.0 && camera.fx > 0.0 && camera.fy > 0.0) {
                    return Err(Error::invalid(
                        WHAT,
                        format!("ball radius {ball_radius_m} m and focal lengths must be positive"),
                    ));
                }
                let (axis, k) = silhouette_cone(camera, circle)
                    .ok_or_else(|| Error::invalid(WHAT, format!("circle {circle:?} gives no silhouette cone")))?;
                let alpha = k.asin();
                let limit = alpha - RIM_MARGIN_PX / (0.5 * (camera.fx + camera.fy));
                if limit <= 0.0 {
                    return Err(Error::invalid(WHAT, "the ball is too small in the image to unwrap"));
                }
                Geometry::Persp {
                    camera,
                    axis,
                    k,
                    ball_centre: axis * (ball_radius_m / k),
                    ball_radius: *ball_radius_m,
                    cos_limit: limit.cos(),
                }
            }
        };

        Ok(Mapper { geom, max })
    }
}
