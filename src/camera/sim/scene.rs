//! The simulated scene: a chrome ball in front of a distant environment,
//! seen through a pinhole camera with lens distortion.
//!
//! Rays are traced once per camera (the scene is static) with n×n stratified
//! samples per pixel. A ray through pixel q leaves the camera centre along
//! `world_from_cam · unproject(q)`; if it hits the ball (radius R, centre C) at
//! p with normal n it reflects, r = v − 2(v·n)n (a perfect mirror), and carries
//! ρ · L_env(r), ρ the ball's reflectance (chrome ≈ 0.6–0.7). A reflected ray
//! that hits the camera body (a sphere of radius `camera_body_radius_m` at the
//! camera centre) sees the body's dark radiance — the camera's own reflection
//! in the ball. A ray that misses the ball sees the environment directly.
//! Printed cards ([`super::card`]: the ArUco marker) stand in the scene:
//! a ray, direct or reflected, that meets a card before anything else sees
//! the card's Lambertian radiance.

use glam::{DMat3, DVec2, DVec3};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use super::card::{self, Card};
use crate::envmap::Environment;
use crate::geom::{fit_circle, CameraModel, Circle, Rigid};

/// Ball and rig geometry.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct BallParams {
    /// Ball radius, metres.
    pub radius_m: f64,
    /// Distance from the camera centre to the ball centre, metres.
    pub distance_m: f64,
    /// Offset of the ball centre from the optical axis (camera x, y), metres.
    pub offset_m: [f64; 2],
    /// Mirror reflectance per channel.
    pub reflectance: [f64; 3],
    /// Radius of the camera body seen reflected in the ball, metres (0 = none).
    pub camera_body_radius_m: f64,
    /// Radiance of the camera body.
    pub camera_body_radiance: [f32; 3],
}

impl Default for BallParams {
    fn default() -> Self {
        BallParams {
            radius_m: 0.05,
            distance_m: 0.25,
            offset_m: [0.0, 0.0],
            reflectance: [0.65, 0.65, 0.65],
            camera_body_radius_m: 0.03,
            camera_body_radiance: [0.02, 0.02, 0.02],
        }
    }
}

/// Per-pixel scene radiance, the simulator's ground truth.
#[derive(Clone, Debug)]
pub struct RadianceImage {
    /// Width.
    pub width: u32,
    /// Height.
    pub height: u32,
    /// Linear RGB radiance (scene units), row-major (the pixels).
    pub pixels: Vec<[f32; 3]>,
    /// Fraction of each pixel's samples that hit the ball.
    pub ball_coverage: Vec<f32>,
}

/// The scene: environment, ball, camera pose and lens.
pub struct Scene<'a> {
    /// Lens.
    pub camera: &'a CameraModel,
    /// Camera pose.
    pub world_from_cam: Rigid,
    /// Ball.
    pub ball: &'a BallParams,
    /// What the ball reflects.
    pub env: &'a Environment,
    /// Uniform radiance instead of the ball (a grey card filling the frame).
    pub flat: Option<[f32; 3]>,
    /// Printed cards standing in the scene (poses in the camera frame).
    pub cards: &'a [Card],
}

/// `world_from_cam` for a camera at (0, 0, d) looking at the world origin
/// along −Z (camera x = world +X, y = world −Y, z = world −Z), then turned by
/// `yaw` about world Y and `pitch` about the camera's x axis (radians).
pub fn rig_pose(distance_m: f64, yaw: f64, pitch: f64) -> Rigid {
    let base = DMat3::from_cols(DVec3::X, -DVec3::Y, -DVec3::Z);
    let r = DMat3::from_rotation_y(yaw) * base * DMat3::from_rotation_x(-pitch);
    Rigid {
        rotation: r,
        translation: DMat3::from_rotation_y(yaw) * DVec3::new(0.0, 0.0, distance_m),
    }
}

impl<'a> Scene<'a> {
    /// The ball scene (no flat card) seen by `camera` at `world_from_cam`.
    pub fn of(camera: &'a CameraModel, world_from_cam: Rigid, ball: &'a BallParams, env: &'a Environment) -> Self {
        Scene {
            camera,
            world_from_cam,
            ball,
            env,
            flat: None,
            cards: &[],
        }
    }
}

impl Scene<'_> {
    /// Ball centre in the camera frame.
    pub fn ball_center_cam(&self) -> DVec3 {
        DVec3::new(self.ball.offset_m[0], self.ball.offset_m[1], self.ball.distance_m)
    }

    /// Radiance along a camera-frame ray `d` (unit), and whether it hit the ball.
    pub fn trace(&self, d: DVec3) -> ([f32; 3], bool) {
        let to_world = |v: DVec3| self.world_from_cam.rotate(v);
        if let Some(l) = self.flat {
            return (l, false);
        }
        let card = card::nearest(self.cards, DVec3::ZERO, d);
        let c = self.ball_center_cam();
        let r = self.ball.radius_m;
        // |t d − c|² = r²  →  t² − 2t(d·c) + |c|² − r² = 0.
        let b = d.dot(c);
        let disc = b * b - (c.length_squared() - r * r);
        // The nearer root, if it lies ahead of the camera (a head-mounted
        // camera may have the ball beside or behind it).
        let ball_t = (disc >= 0.0).then(|| b - disc.sqrt()).filter(|t| *t > 0.0);
        match (ball_t, card) {
            (Some(t), Some((tc, _))) if tc > t => {}
            (_, Some((_, l))) => return (l, false),
            (None, None) => return (self.env.radiance(to_world(d)), false),
            (Some(_), None) => {}
        }
        let t = ball_t.unwrap_or_default();
        let p = d * t;
        let n = (p - c) / r;
        let refl = d - 2.0 * d.dot(n) * n;
        let rho = self.ball.reflectance;
        let body = self.ball.camera_body_radius_m;
        // Reflected ray p + s·refl against the camera body at the origin
        // and the cards: the nearer wins.
        let bb = refl.dot(p);
        let body_disc = bb * bb - (p.length_squared() - body * body);
        let body_s = (body > 0.0 && body_disc >= 0.0)
            .then(|| -bb - body_disc.sqrt())
            .filter(|s| *s > 0.0);
        let l = match (body_s, card::nearest(self.cards, p, refl)) {
            (Some(sb), Some((sc, l))) if sc < sb => l,
            (Some(_), _) => self.ball.camera_body_radiance,
            (None, Some((_, l))) => l,
            (None, None) => self.env.radiance(to_world(refl)),
        };
        (
            [
                (l[0] as f64 * rho[0]) as f32,
                (l[1] as f64 * rho[1]) as f32,
                (l[2] as f64 * rho[2]) as f32,
            ],
            true,
        )
    }

    /// Traces every pixel with `aa`×`aa` stratified samples.
    pub fn render(&self, aa: u32) -> RadianceImage {
        let (w, h) = (self.camera.width, self.camera.height);
        let aa = aa.max(1);
        let n = (aa * aa) as f32;
        let rows: Vec<(Vec<[f32; 3]>, Vec<f32>)> = (0..h)
            .into_par_iter()
            .map(|y| {
                let mut rad = Vec::with_capacity(w as usize);
                let mut cov = Vec::with_capacity(w as usize);
                for x in 0..w {
                    let mut acc = [0f32; 3];
                    let mut hits = 0u32;
                    for sy in 0..aa {
                        for sx in 0..aa {
                            let q = DVec2::new(
                                x as f64 - 0.5 + (sx as f64 + 0.5) / aa as f64,
                                y as f64 - 0.5 + (sy as f64 + 0.5) / aa as f64,
                            );
                            let (l, hit) = self.trace(self.camera.unproject(q));
                            hits += hit as u32;
                            for c in 0..3 {
                                acc[c] += l[c] / n;
                            }
                        }
                    }
                    rad.push(acc);
                    cov.push(hits as f32 / n);
                }
                (rad, cov)
            })
            .collect();
        let mut radiance = Vec::with_capacity((w * h) as usize);
        let mut ball_coverage = Vec::with_capacity((w * h) as usize);
        for (r, c) in rows {
            radiance.extend(r);
            ball_coverage.extend(c);
        }
        RadianceImage {
            width: w,
            height: h,
            pixels: radiance,
            ball_coverage,
        }
    }

    /// The ball's outline: the circle of tangency of the viewing cone,
    /// projected through the lens, with a least-squares circle fitted to it.
    pub fn ball_circle(&self) -> Circle {
        let c = self.ball_center_cam();
        let r = self.ball.radius_m;
        let d2 = c.length_squared();
        let centre = c * (1.0 - r * r / d2);
        let rho = r * (1.0 - r * r / d2).sqrt();
        let axis = c.normalize();
        let e1 = axis.any_orthonormal_vector();
        let e2 = axis.cross(e1);
        let pts: Vec<DVec2> = (0..360)
            .filter_map(|i| {
                let a = i as f64 * std::f64::consts::TAU / 360.0;
                self.camera.project(centre + rho * (a.cos() * e1 + a.sin() * e2))
            })
            .collect();
        fit_circle(&pts)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::envmap::ProceduralSky;
    use crate::geom::Distortion;

    fn lens() -> CameraModel {
        CameraModel {
            fx: 800.0,
            fy: 800.0,
            cx: 159.5,
            cy: 119.5,
            distortion: Distortion::none(),
            width: 320,
            height: 240,
        }
    }

    fn scene<'a>(cam: &'a CameraModel, ball: &'a BallParams, env: &'a Environment) -> Scene<'a> {
        Scene {
            camera: cam,
            world_from_cam: rig_pose(0.25, 0.0, 0.0),
            ball,
            env,
            flat: None,
            cards: &[],
        }
    }

    #[test]
    fn on_axis_ball_circle_is_analytic() {
        let (cam, ball, env) = (
            lens(),
            BallParams::default(),
            Environment::Procedural(ProceduralSky::default()),
        );
        let s = scene(&cam, &ball, &env);
        let c = s.ball_circle();
        // Silhouette half-angle asin(R/d); image radius f·tan(asin(R/d)).
        let expect = 800.0 * (0.05f64 / 0.25).asin().tan();
        assert!((c.radius - expect).abs() < 1e-6, "{} vs {expect}", c.radius);
        assert!((c.cx - 159.5).abs() < 1e-9 && (c.cy - 119.5).abs() < 1e-9);
        assert!(c.max_deviation < 1e-6);
    }

    #[test]
    fn ball_centre_reflects_the_camera_and_rim_the_back() {
        let (cam, ball, env) = (
            lens(),
            BallParams::default(),
            Environment::Procedural(ProceduralSky::default()),
        );
        let s = scene(&cam, &ball, &env);
        // Straight at the ball centre: the ray reflects back into the camera body.
        let (l, hit) = s.trace(DVec3::Z);
        assert!(hit);
        let body = (0.02f64 * 0.65) as f32;
        assert!(l.iter().all(|&v| (v - body).abs() < 1e-7), "{l:?}");
        // Just inside the top of the ball the reflection points up (+Y world): the zenith.
        let cc = s.ball_circle();
        let q = DVec2::new(cc.cx, cc.cy - cc.radius * std::f64::consts::FRAC_1_SQRT_2);
        let (l, hit) = s.trace(cam.unproject(q));
        assert!(hit);
        let dir = {
            let d = cam.unproject(q);
            let c = s.ball_center_cam();
            let b = d.dot(c);
            let t = b - (b * b - (c.length_squared() - 0.0025)).sqrt();
            let n = (d * t - c) / 0.05;
            s.world_from_cam.rotate(d - 2.0 * d.dot(n) * n)
        };
        assert!(dir.y > 0.9, "reflection near the ball's top should point up, got {dir}");
        assert!((l[2] as f64 - env.radiance(dir)[2] as f64 * 0.65).abs() < 1e-6);
    }
}
