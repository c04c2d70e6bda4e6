//! Grey views of a printed target (calibration board or marker) through a
//! known camera model: the board and marker sets the calibration and
//! tracking tests are held to, and the simulated operator's board poses.
//!
//! Each pixel is the mean of `s × s` sub-samples. A sub-sample's ray is the
//! exact inverse of the lens model ([`CameraModel::unproject`]), cached once
//! per camera in a [`RayMap`]; the ray meets the target through
//! [`super::card::plane_hit`], the same intersection the simulated camera's
//! scene uses. The image is then blurred with a Gaussian of σ = `blur_px`
//! (the lens' point spread), scaled to digital numbers, given Gaussian noise
//! of `noise_dn` and quantised to 8 bits: a plain 8-bit sensor, where the
//! simulated camera ([`super::SimCamera`]) runs the full photon-to-code
//! chain. Pixel centres follow OpenCV: pixel (0,0) covers [−0.5, 0.5]².

use glam::{DVec2, DVec3};
use rayon::prelude::*;

use super::card::plane_hit;
use crate::geom::{CameraModel, Rigid};
use crate::image::{Gray8, Target};
use crate::rng::Rng;

/// How a view is rendered.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RenderSettings {
    /// Sub-samples per pixel along each axis.
    pub supersample: u32,
    /// Gaussian blur σ in pixels (0 = none).
    pub blur_px: f64,
    /// Gaussian noise σ in 8-bit digital numbers.
    pub noise_dn: f64,
    /// Digital number of reflectance 1.
    pub gain_dn: f32,
    /// Reflectance of the background behind the target.
    pub background: f32,
}

impl Default for RenderSettings {
    fn default() -> Self {
        RenderSettings {
            supersample: 3,
            blur_px: 0.7,
            noise_dn: 2.0,
            gain_dn: 250.0,
            background: 0.35,
        }
    }
}

/// Undistorted normalised ray directions (x/z, y/z) for every sub-sample of
/// every pixel of a camera: inverting the lens once serves every view.
pub struct RayMap {
    model: CameraModel,
    ss: u32,
    rays: Vec<[f32; 2]>,
}

impl RayMap {
    /// Builds the map for `model` at `ss × ss` sub-samples per pixel.
    pub fn new(model: &CameraModel, ss: u32) -> RayMap {
        let ss = ss.max(1);
        let (w, h) = (model.width as usize, model.height as usize);
        let n = (w * ss as usize) * (h * ss as usize);
        let mut rays = vec![[0f32; 2]; n];
        let row_len = w * ss as usize;
        rays.par_chunks_mut(row_len).enumerate().for_each(|(r, row)| {
            let y = (r as f64 + 0.5) / ss as f64 - 0.5;
            for (c, out) in row.iter_mut().enumerate() {
                let x = (c as f64 + 0.5) / ss as f64 - 0.5;
                let d = model.unproject(DVec2::new(x, y));
                *out = [(d.x / d.z) as f32, (d.y / d.z) as f32];
            }
        });
        RayMap {
            model: model.clone(),
            ss,
            rays,
        }
    }

    /// The camera this map was built for.
    pub fn model(&self) -> &CameraModel {
        &self.model
    }

    /// Sub-samples per pixel along each axis.
    pub fn supersample(&self) -> u32 {
        self.ss
    }

    /// The camera-frame rays (x/z, y/z, 1) of pixel (x, y)'s sub-samples.
    pub fn pixel(&self, x: usize, y: usize) -> impl Iterator<Item = DVec3> + '_ {
        let ss = self.ss as usize;
        let row = self.model.width as usize * ss;
        (0..ss).flat_map(move |sy| {
            let base = (y * ss + sy) * row + x * ss;
            self.rays[base..base + ss]
                .iter()
                .map(|&[rx, ry]| DVec3::new(rx as f64, ry as f64, 1.0))
        })
    }
}

/// Renders `target` at pose `cam_from_target`. `seed` and `view` pick the
/// noise stream, so a view renders identically every time.
pub fn render_view(
    rays: &RayMap,
    target: &dyn Target,
    cam_from_target: &Rigid,
    settings: &RenderSettings,
    seed: u64,
    view: u64,
) -> Gray8 {
    let m = rays.model();
    let (w, h) = (m.width as usize, m.height as usize);
    let t_from_cam = cam_from_target.inverse();
    let n = (rays.ss * rays.ss) as f32;
    let mut img = vec![0f32; w * h];
    img.par_chunks_mut(w).enumerate().for_each(|(y, row)| {
        for (x, out) in row.iter_mut().enumerate() {
            let acc: f32 = rays
                .pixel(x, y)
                .map(|d| plane_hit(&t_from_cam, target, DVec3::ZERO, d).map_or(settings.background, |(_, r)| r))
                .sum();
            *out = acc / n;
        }
    });
    if settings.blur_px > 0.0 {
        gaussian_blur(&mut img, w, h, settings.blur_px);
    }
    let pixels: Vec<u8> = img
        .par_chunks(w)
        .enumerate()
        .flat_map_iter(|(y, row)| {
            let mut rng = Rng::stream(seed, view, y as u64);
            row.iter()
                .map(|&v| {
                    let dn = v as f64 * settings.gain_dn as f64 + settings.noise_dn * rng.normal();
                    dn.round().clamp(0.0, 255.0) as u8
                })
                .collect::<Vec<_>>()
        })
        .collect();
    Gray8 {
        width: m.width,
        height: m.height,
        pixels,
    }
}

/// Separable Gaussian blur, kernel truncated at 3σ, edges clamped.
fn gaussian_blur(img: &mut [f32], w: usize, h: usize, sigma: f64) {
    let r = (3.0 * sigma).ceil() as isize;
    let k: Vec<f32> = (-r..=r)
        .map(|i| (-(i * i) as f64 / (2.0 * sigma * sigma)).exp() as f32)
        .collect();
    let sum: f32 = k.iter().sum();
    let k: Vec<f32> = k.iter().map(|v| v / sum).collect();
    let mut tmp = vec![0f32; w * h];
    tmp.par_chunks_mut(w).enumerate().for_each(|(y, row)| {
        for (x, out) in row.iter_mut().enumerate() {
            *out = k
                .iter()
                .enumerate()
                .map(|(i, kv)| kv * img[y * w + (x as isize + i as isize - r).clamp(0, w as isize - 1) as usize])
                .sum();
        }
    });
    img.par_chunks_mut(w).enumerate().for_each(|(y, row)| {
        for (x, out) in row.iter_mut().enumerate() {
            *out = k
                .iter()
                .enumerate()
                .map(|(i, kv)| kv * tmp[(y as isize + i as isize - r).clamp(0, h as isize - 1) as usize * w + x])
                .sum();
        }
    });
}

/// Where the target's points land in the image, exactly (no noise): the
/// truth that detected corners are compared with.
pub fn project_points(model: &CameraModel, cam_from_target: &Rigid, points: &[DVec3]) -> Vec<Option<DVec2>> {
    points
        .iter()
        .map(|p| model.project(cam_from_target.apply(*p)))
        .collect()
}

/// How [`sample_poses`] places the board.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PoseSampling {
    /// Range of the fraction of the image width the board spans.
    pub fill: (f64, f64),
    /// Largest tilt of the board normal from the optical axis, degrees.
    pub max_tilt_deg: f64,
    /// Largest roll about the board normal, degrees.
    pub max_roll_deg: f64,
}

impl Default for PoseSampling {
    fn default() -> Self {
        PoseSampling {
            fill: (0.6, 0.9),
            max_tilt_deg: 40.0,
            max_roll_deg: 20.0,
        }
    }
}

/// `n` seeded board poses that a careful operator would take (by default the
/// board fills 60–90% of the image width, tilted up to ±40° about each
/// in-plane axis and rolled up to ±20°), its centre spread over the image on
/// a jittered grid so that corners reach the edges. Every corner stays 2%
/// of the width inside the image.
pub fn sample_poses(model: &CameraModel, extent: ((f64, f64), (f64, f64)), n: usize, seed: u64) -> Vec<Rigid> {
    sample_poses_with(model, extent, n, seed, &PoseSampling::default())
}

/// [`sample_poses`] with explicit sampling ranges.
pub fn sample_poses_with(
    model: &CameraModel,
    extent: ((f64, f64), (f64, f64)),
    n: usize,
    seed: u64,
    how: &PoseSampling,
) -> Vec<Rigid> {
    let ((x0, x1), (y0, y1)) = extent;
    let centre = DVec3::new((x0 + x1) / 2.0, (y0 + y1) / 2.0, 0.0);
    let corners = [
        DVec3::new(x0, y0, 0.0),
        DVec3::new(x1, y0, 0.0),
        DVec3::new(x1, y1, 0.0),
        DVec3::new(x0, y1, 0.0),
    ];
    let (w, h) = (model.width as f64, model.height as f64);
    let margin_px = 0.02 * w;
    let cols = (n as f64).sqrt().ceil() as usize;
    let rows = n.div_ceil(cols.max(1));
    let mut rng = Rng::stream(seed, 0xB0A2D, 0);
    let mut poses = Vec::with_capacity(n);
    for k in 0..n {
        let (gi, gj) = (k % cols, k / cols);
        let mut best = None;
        for attempt in 0..200 {
            // Failing attempts shrink the board.
            let shrink = 1.0 - attempt as f64 / 250.0;
            let frac = (how.fill.0 + (how.fill.1 - how.fill.0) * rng.uniform()) * shrink;
            // Tilt by 25–100% of the maximum about a random in-plane axis.
            let tilt = (0.25 + 0.75 * rng.uniform()) * how.max_tilt_deg.to_radians();
            let azimuth = rng.uniform() * std::f64::consts::TAU;
            let roll = (rng.uniform() * 2.0 - 1.0) * how.max_roll_deg.to_radians();
            let axis = DVec3::new(azimuth.cos(), azimuth.sin(), 0.0);
            let rot = glam::DMat3::from_rotation_z(roll) * glam::DMat3::from_axis_angle(axis, tilt);
            let z = model.fx * (x1 - x0) / (frac * w);
            let u = (gi as f64 + 0.1 + 0.8 * rng.uniform()) / cols as f64;
            let v = (gj as f64 + 0.1 + 0.8 * rng.uniform()) / rows as f64;
            // Aim the centre at (u, v), then slide the board so that its
            // projected outline just fits: boards aimed at a corner hug it.
            let mut target = DVec2::new(u * w, v * h);
            let mut pose = Rigid::from_rvec_tvec(DVec3::ZERO, DVec3::ZERO);
            let mut inside = false;
            for _ in 0..4 {
                let ray = model.unproject(target);
                let c = ray * (z / ray.z);
                pose = Rigid {
                    rotation: rot,
                    translation: c - rot * centre,
                };
                let q: Option<Vec<DVec2>> = corners.iter().map(|p| model.project(pose.apply(*p))).collect();
                let Some(q) = q else { break };
                let lo = q.iter().fold(DVec2::splat(f64::INFINITY), |a, b| a.min(*b));
                let hi = q.iter().fold(DVec2::splat(f64::NEG_INFINITY), |a, b| a.max(*b));
                if hi.x - lo.x > w - 2.0 * margin_px || hi.y - lo.y > h - 2.0 * margin_px {
                    break;
                }
                let shift = DVec2::new(
                    (margin_px - lo.x).max(0.0) - (hi.x - (w - margin_px)).max(0.0),
                    (margin_px - lo.y).max(0.0) - (hi.y - (h - margin_px)).max(0.0),
                );
                if shift == DVec2::ZERO {
                    inside = true;
                    break;
                }
                target += shift * 1.05;
            }
            if inside {
                best = Some(pose);
                break;
            }
        }
        // Fall back to a small fronto-parallel board at the centre, which always fits.
        poses.push(best.unwrap_or_else(|| {
            let z = model.fx * (x1 - x0) / (0.3 * w);
            Rigid {
                rotation: glam::DMat3::IDENTITY,
                translation: DVec3::new(0.0, 0.0, z) - centre,
            }
        }));
    }
    poses
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geom::Distortion;

    const SQUARE: f64 = 0.025;
    const BLACK: f32 = 0.05;
    const WHITE: f32 = 0.8;

    /// A chessboard of 10 × 7 squares of 25 mm, its first inner corner at
    /// the origin and square (0, 0) (x, y ∈ [0, 25 mm)) black.
    struct Chess;
    impl Target for Chess {
        fn reflectance(&self, x: f64, y: f64) -> Option<f32> {
            let (i, j) = ((x / SQUARE).floor(), (y / SQUARE).floor());
            if !((-1.0..9.0).contains(&i) && (-1.0..6.0).contains(&j)) {
                return None;
            }
            Some(if ((i + j) as i64).rem_euclid(2) == 0 {
                BLACK
            } else {
                WHITE
            })
        }
    }

    fn inner_corners() -> Vec<DVec3> {
        (0..6)
            .flat_map(|j| (0..9).map(move |i| DVec3::new(i as f64 * SQUARE, j as f64 * SQUARE, 0.0)))
            .collect()
    }

    fn cam() -> CameraModel {
        CameraModel {
            fx: 500.0,
            fy: 500.0,
            cx: 159.5,
            cy: 119.5,
            distortion: Distortion::Pinhole5 {
                k: [-0.2, 0.05, 0.0, 0.0, 0.0],
            },
            width: 320,
            height: 240,
        }
    }

    #[test]
    fn poses_keep_the_board_inside_and_are_seeded() {
        let m = cam();
        let extent = ((0.0, 8.0 * SQUARE), (0.0, 5.0 * SQUARE));
        let a = sample_poses(&m, extent, 12, 7);
        assert_eq!(a, sample_poses(&m, extent, 12, 7));
        for p in &a {
            for q in project_points(&m, p, &inner_corners()) {
                let q = q.unwrap();
                assert!(q.x > 0.0 && q.y > 0.0 && q.x < 320.0 && q.y < 240.0);
            }
        }
    }

    #[test]
    fn noiseless_render_matches_the_analytic_coverage() {
        // A board pixel centred in a black square reads black, in a white
        // square white; the background reads the background.
        let m = cam();
        let pose = Rigid {
            rotation: glam::DMat3::IDENTITY,
            translation: DVec3::new(-0.1, -0.0625, 0.6),
        };
        let s = RenderSettings {
            noise_dn: 0.0,
            blur_px: 0.0,
            ..RenderSettings::default()
        };
        let img = render_view(&RayMap::new(&m, 3), &Chess, &pose, &s, 1, 0);
        let at = |p: DVec3| {
            let q = m.project(pose.apply(p)).unwrap();
            img.pixels[q.y.round() as usize * 320 + q.x.round() as usize]
        };
        assert_eq!(
            at(DVec3::new(0.0125, 0.0125, 0.0)),
            (BLACK as f64 * 250.0).round() as u8
        );
        assert_eq!(
            at(DVec3::new(0.0375, 0.0125, 0.0)),
            (WHITE as f64 * 250.0).round() as u8
        );
        assert_eq!(img.pixels[0], (0.35f32 as f64 * 250.0).round() as u8);
    }

    #[test]
    fn a_pixels_rays_are_its_sub_samples() {
        let m = cam();
        let rays = RayMap::new(&m, 2);
        let d: Vec<DVec3> = rays.pixel(10, 20).collect();
        assert_eq!(d.len(), 4);
        // The last sub-sample of pixel (10, 20) is at (10.25, 20.25).
        let q = m.project(d[3]).unwrap();
        assert!((q - DVec2::new(10.25, 20.25)).length() < 1e-3, "{q}");
    }
}
