//! Camera geometry: intrinsics, lens distortion, rigid transforms.
//!
//! Pixel convention: OpenCV's, the centre of pixel (0,0) is at (0,0). A camera
//! point `p_cam` (x right, y down, z forward) projects to
//! `q = (fx·x_d + cx, fy·y_d + cy)` where `(x_d, y_d)` is the distorted
//! normalised point. The distortion models are OpenCV's
//! (`cv::projectPoints`, `cv::fisheye::projectPoints`; OpenCV 4.6 docs,
//! "Camera Calibration and 3D Reconstruction"):
//! - `pinhole5`: k1, k2, p1, p2, k3 — radial 1 + k1 r² + k2 r⁴ + k3 r⁶ and
//!   tangential (2p1xy + p2(r² + 2x²), p1(r² + 2y²) + 2p2xy);
//! - `rational8`: k1..k6 with radial (1 + k1r² + k2r⁴ + k3r⁶)/(1 + k4r² + k5r⁴ + k6r⁶);
//! - `fisheye4`: θ_d = θ(1 + k1θ² + k2θ⁴ + k3θ⁶ + k4θ⁸), θ = atan(r).

use glam::{DMat3, DVec2, DVec3};

/// Distortion model and coefficients, in OpenCV's order.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(tag = "model", rename_all = "lowercase")]
pub enum Distortion {
    /// k1, k2, p1, p2, k3.
    Pinhole5 {
        /// Coefficients.
        k: [f64; 5],
    },
    /// k1, k2, p1, p2, k3, k4, k5, k6.
    Rational8 {
        /// Coefficients.
        k: [f64; 8],
    },
    /// k1..k4 of `cv::fisheye`.
    Fisheye4 {
        /// Coefficients.
        k: [f64; 4],
    },
}

impl Distortion {
    /// No distortion.
    pub fn none() -> Self {
        Distortion::Pinhole5 { k: [0.0; 5] }
    }

    /// Maps an undistorted normalised point to its distorted position.
    pub fn distort(&self, p: DVec2) -> DVec2 {
        let (x, y) = (p.x, p.y);
        let r2 = x * x + y * y;
        match self {
            Distortion::Pinhole5 { k } => {
                let [k1, k2, p1, p2, k3] = *k;
                let radial = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3));
                tangential(x, y, r2, radial, p1, p2)
            }
            Distortion::Rational8 { k } => {
                let [k1, k2, p1, p2, k3, k4, k5, k6] = *k;
                let radial = (1.0 + r2 * (k1 + r2 * (k2 + r2 * k3))) / (1.0 + r2 * (k4 + r2 * (k5 + r2 * k6)));
                tangential(x, y, r2, radial, p1, p2)
            }
            Distortion::Fisheye4 { k } => {
                let r = r2.sqrt();
                if r < 1e-12 {
                    return p;
                }
                let th = r.atan();
                let t2 = th * th;
                let thd = th * (1.0 + t2 * (k[0] + t2 * (k[1] + t2 * (k[2] + t2 * k[3]))));
                p * (thd / r)
            }
        }
    }

    /// Inverts [`Distortion::distort`] by fixed-point iteration, as
    /// `cv::undistortPoints` does, refined with Newton steps on a numerical
    /// Jacobian so that the result is exact to ~1e-12.
    pub fn undistort(&self, pd: DVec2) -> DVec2 {
        let mut p = pd;
        for _ in 0..20 {
            let d = self.distort(p);
            p += pd - d;
        }
        for _ in 0..4 {
            let e = self.distort(p) - pd;
            if e.length() < 1e-14 {
                break;
            }
            let h = 1e-7;
            let jx = (self.distort(p + DVec2::new(h, 0.0)) - self.distort(p)) / h;
            let jy = (self.distort(p + DVec2::new(0.0, h)) - self.distort(p)) / h;
            let det = jx.x * jy.y - jy.x * jx.y;
            if det.abs() < 1e-15 {
                break;
            }
            p -= DVec2::new(jy.y * e.x - jy.x * e.y, -jx.y * e.x + jx.x * e.y) / det;
        }
        p
    }
}

fn tangential(x: f64, y: f64, r2: f64, radial: f64, p1: f64, p2: f64) -> DVec2 {
    DVec2::new(
        x * radial + 2.0 * p1 * x * y + p2 * (r2 + 2.0 * x * x),
        y * radial + p1 * (r2 + 2.0 * y * y) + 2.0 * p2 * x * y,
    )
}

/// Pinhole intrinsics with distortion: OpenCV's camera model.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct CameraModel {
    /// Focal length in pixels, x.
    pub fx: f64,
    /// Focal length in pixels, y.
    pub fy: f64,
    /// Principal point x (pixel-centre convention).
    pub cx: f64,
    /// Principal point y.
    pub cy: f64,
    /// Lens distortion.
    pub distortion: Distortion,
    /// Image width in pixels.
    pub width: u32,
    /// Image height in pixels.
    pub height: u32,
}

impl CameraModel {
    /// An ideal pinhole: focal length `f` px, principal point at the image
    /// centre, no distortion.
    pub fn ideal(width: u32, height: u32, f: f64) -> CameraModel {
        CameraModel {
            fx: f,
            fy: f,
            cx: (width as f64 - 1.0) / 2.0,
            cy: (height as f64 - 1.0) / 2.0,
            distortion: Distortion::none(),
            width,
            height,
        }
    }

    /// Projects a point in the camera frame to a pixel. `None` behind the camera.
    pub fn project(&self, p_cam: DVec3) -> Option<DVec2> {
        if p_cam.z <= 1e-12 {
            return None;
        }
        let d = self
            .distortion
            .distort(DVec2::new(p_cam.x / p_cam.z, p_cam.y / p_cam.z));
        Some(DVec2::new(self.fx * d.x + self.cx, self.fy * d.y + self.cy))
    }

    /// The unit ray (camera frame) through pixel `q`.
    pub fn unproject(&self, q: DVec2) -> DVec3 {
        let pd = DVec2::new((q.x - self.cx) / self.fx, (q.y - self.cy) / self.fy);
        let p = self.distortion.undistort(pd);
        DVec3::new(p.x, p.y, 1.0).normalize()
    }
}

/// A rigid transform `b_from_a`: `p_b = rotation · p_a + translation`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Rigid {
    /// Rotation.
    pub rotation: DMat3,
    /// Translation (metres).
    pub translation: DVec3,
}

impl Rigid {
    /// The identity.
    pub const IDENTITY: Rigid = Rigid {
        rotation: DMat3::IDENTITY,
        translation: DVec3::ZERO,
    };

    /// A camera at the origin whose optical axis (+z) is `z` (unit), with x
    /// level (perpendicular to world +Y) and y completing the right-handed
    /// frame, so y points down the world when z is not vertical.
    pub fn looking_along(z: DVec3) -> Rigid {
        let x = DVec3::Y.cross(z).try_normalize().unwrap_or(DVec3::X);
        Rigid {
            rotation: DMat3::from_cols(x, z.cross(x), z),
            translation: DVec3::ZERO,
        }
    }

    /// Applies the transform to a point.
    pub fn apply(&self, p: DVec3) -> DVec3 {
        self.rotation * p + self.translation
    }
    /// Applies the rotation only (directions).
    pub fn rotate(&self, v: DVec3) -> DVec3 {
        self.rotation * v
    }
    /// From an OpenCV rotation vector (Rodrigues: axis × angle) and a
    /// translation, as `solvePnP` and `calibrateCamera` return them.
    pub fn from_rvec_tvec(rvec: DVec3, tvec: DVec3) -> Rigid {
        Rigid {
            rotation: rotation_from_rvec(rvec),
            translation: tvec,
        }
    }
    /// The rotation as an OpenCV rotation vector.
    pub fn rvec(&self) -> DVec3 {
        rvec_from_rotation(&self.rotation)
    }
    /// Composition: `self ∘ other` maps through `other` first.
    pub fn compose(&self, other: &Rigid) -> Rigid {
        Rigid {
            rotation: self.rotation * other.rotation,
            translation: self.rotation * other.translation + self.translation,
        }
    }
    /// The inverse transform.
    pub fn inverse(&self) -> Rigid {
        let rt = self.rotation.transpose();
        Rigid {
            rotation: rt,
            translation: -(rt * self.translation),
        }
    }
}

/// Rodrigues' formula: the rotation of |r| radians about r/|r|
/// (`cv::Rodrigues`).
pub fn rotation_from_rvec(r: DVec3) -> DMat3 {
    let angle = r.length();
    if angle < 1e-300 {
        return DMat3::IDENTITY;
    }
    DMat3::from_axis_angle(r / angle, angle)
}

/// The rotation vector of a rotation matrix, angle in [0, π], through a
/// quaternion (stable near 0 and π, unlike the trace formula alone).
pub fn rvec_from_rotation(m: &DMat3) -> DVec3 {
    // Near 0 the quaternion's angle loses digits; R ≈ I + [r]ₓ gives r from
    // the skew part directly (error O(|r|³)).
    let skew = 0.5
        * DVec3::new(
            m.y_axis.z - m.z_axis.y,
            m.z_axis.x - m.x_axis.z,
            m.x_axis.y - m.y_axis.x,
        );
    if skew.length() < 1e-5 && m.x_axis.x + m.y_axis.y + m.z_axis.z > 0.0 {
        return skew;
    }
    let (axis, angle) = glam::DQuat::from_mat3(m).normalize().to_axis_angle();
    let (axis, angle) = if angle > std::f64::consts::PI {
        (-axis, 2.0 * std::f64::consts::PI - angle)
    } else {
        (axis, angle)
    };
    axis * angle
}

/// The angle of the rotation between two rotation matrices, in radians.
pub fn rotation_angle_between(a: &DMat3, b: &DMat3) -> f64 {
    rvec_from_rotation(&(a.transpose() * *b)).length()
}

/// A circle in camera pixels (OpenCV convention): the image of the mirror
/// ball's outline, detected or given, and the one form every stage passes.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize)]
pub struct Circle {
    /// Centre x, pixels (OpenCV convention).
    pub cx: f64,
    /// Centre y.
    pub cy: f64,
    /// Radius, pixels.
    pub radius: f64,
    /// How well the circle fits the outline it came from: the largest
    /// distance of an outline point from it (pixels). Non-zero off axis,
    /// where perspective makes the outline an ellipse; 0 for a circle given
    /// by hand.
    pub max_deviation: f64,
}

/// Algebraic (Kåsa) circle fit: minimises Σ(x² + y² + Dx + Ey + F)².
pub fn fit_circle(pts: &[DVec2]) -> Circle {
    let n = pts.len().max(1) as f64;
    let mean = pts.iter().fold(DVec2::ZERO, |a, p| a + *p) / n;
    let (mut suu, mut svv, mut suv, mut suuu, mut svvv, mut suvv, mut svuu) = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0);
    for p in pts {
        let (u, v) = (p.x - mean.x, p.y - mean.y);
        suu += u * u;
        svv += v * v;
        suv += u * v;
        suuu += u * u * u;
        svvv += v * v * v;
        suvv += u * v * v;
        svuu += v * u * u;
    }
    let (b1, b2) = (0.5 * (suuu + suvv), 0.5 * (svvv + svuu));
    let det = suu * svv - suv * suv;
    let (uc, vc) = if det.abs() > 1e-12 {
        ((b1 * svv - b2 * suv) / det, (suu * b2 - suv * b1) / det)
    } else {
        (0.0, 0.0)
    };
    let radius = (uc * uc + vc * vc + (suu + svv) / n).sqrt();
    let centre = mean + DVec2::new(uc, vc);
    let max_deviation = pts
        .iter()
        .map(|p| ((*p - centre).length() - radius).abs())
        .fold(0.0, f64::max);
    Circle {
        cx: centre.x,
        cy: centre.y,
        radius,
        max_deviation,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn model(d: Distortion) -> CameraModel {
        CameraModel {
            fx: 1000.0,
            fy: 990.0,
            cx: 639.5,
            cy: 479.5,
            distortion: d,
            width: 1280,
            height: 960,
        }
    }

    #[test]
    fn unproject_inverts_project_for_every_model() {
        for d in [
            Distortion::Pinhole5 {
                k: [-0.2, 0.05, 0.001, -0.0005, 0.0],
            },
            Distortion::Rational8 {
                k: [-0.1, 0.02, 0.0, 0.0, 0.0, 0.05, 0.0, 0.0],
            },
            Distortion::Fisheye4 {
                k: [0.05, -0.01, 0.002, 0.0],
            },
        ] {
            let m = model(d);
            for &(u, v) in &[(0.0, 0.0), (100.0, 800.0), (1279.0, 959.0), (640.0, 10.0)] {
                let q = DVec2::new(u, v);
                let ray = m.unproject(q);
                let back = m.project(ray).unwrap();
                assert!((back - q).length() < 1e-6, "{:?}: {q} -> {back}", m.distortion);
            }
        }
    }

    #[test]
    fn principal_point_is_on_axis() {
        let m = model(Distortion::Pinhole5 {
            k: [-0.3, 0.1, 0.0, 0.0, 0.0],
        });
        let q = m.project(DVec3::new(0.0, 0.0, 2.0)).unwrap();
        assert_eq!(q, DVec2::new(639.5, 479.5));
        assert!(m.project(DVec3::new(0.0, 0.0, -1.0)).is_none());
    }

    #[test]
    fn rodrigues_round_trips_at_small_and_large_angles() {
        for r in [
            DVec3::new(1e-9, 0.0, 0.0),
            DVec3::new(0.3, -0.2, 0.1),
            DVec3::new(0.0, 3.1, 0.0),
            DVec3::new(-1.0, 1.0, 2.0).normalize() * (std::f64::consts::PI - 1e-5),
        ] {
            let back = rvec_from_rotation(&rotation_from_rvec(r));
            assert!((back - r).length() < 1e-9, "{r} -> {back}");
        }
        // A quarter turn about z maps x to y.
        let m = rotation_from_rvec(DVec3::new(0.0, 0.0, std::f64::consts::FRAC_PI_2));
        assert!((m * DVec3::X - DVec3::Y).length() < 1e-12);
    }

    #[test]
    fn rigid_inverse_round_trips() {
        let r = Rigid {
            rotation: DMat3::from_rotation_y(0.3) * DMat3::from_rotation_x(-0.2),
            translation: DVec3::new(0.1, -0.2, 0.5),
        };
        let p = DVec3::new(0.3, 0.4, 1.0);
        assert!((r.inverse().apply(r.apply(p)) - p).length() < 1e-12);
    }
}
