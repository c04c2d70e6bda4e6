//! A capture folder as a scene to render into: its merged frame as the
//! video, its camera (`camera.yml`) and pose, its diffuse map, and its
//! response and best exposure to show the result as the camera would.
//!
//! Radiance units: `radiance.exr` is in camera DN per second at gain 1, and
//! the environment (and so `diffuse.exr`) in the same units divided by the
//! ball's reflectance, so a white object reflects E/π in exactly the units of
//! the video. A code z holds x(z) = z_mid·exp(g(z)) DN, so a frame of
//! effective exposure Δt shows radiance L as the code whose x is nearest
//! L·Δt: applying the response forward to video and objects alike means
//! nothing is gamma-encoded twice.

use std::path::{Path, PathBuf};

use glam::{DMat3, DVec3};

use super::mesh::Mesh;
use super::shade::Object;
use super::shadow::Catcher;
use crate::envmap::LatLongMap;
use crate::error::Error;
use crate::geom::{rotation_from_rvec, CameraModel, Circle, Rigid};
use crate::hdr::Response;
use crate::illum::lights::{median_cut, read_lights_in, Light};
use crate::manifest::Manifest;

/// What a capture folder holds for rendering.
pub struct CaptureScene {
    /// The probe camera.
    pub camera: CameraModel,
    /// Camera → probe frame rotation.
    pub world_from_cam: DMat3,
    /// The merged frame, linear radiance.
    pub background: Vec<[f32; 3]>,
    /// E(n)/π by world normal.
    pub diffuse: LatLongMap,
    /// The recovered response.
    pub response: Response,
    /// Effective exposure of the best-exposed frame, seconds.
    pub exposure_s: f64,
    /// The ball's centre in the camera frame, metres.
    pub ball_cam: DVec3,
    /// The ball's radius, metres.
    pub ball_radius_m: f64,
    /// The probe frame: `world` (the simulator's or the rig's) or `marker`.
    pub frame: crate::manifest::ProbeFrame,
    /// The ball's centre in the probe frame (`probe.position_m`), metres.
    pub ball_world: DVec3,
    /// The ball's circle in the image (cx, cy, r), pixels.
    pub ball_px: Option<[f64; 3]>,
    /// The dominant lights (`lights.json`; none when the budget needed none).
    pub lights: Vec<Light>,
    /// The capture folder.
    pub dir: PathBuf,
}

/// Which lights cast shadows (`render --shadows`).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ShadowMode {
    /// The capture's dominant lights; none, no shadows (the scene needs none).
    Auto,
    /// The dominant lights, or, when the capture has none, four median-cut
    /// lights of `env.exr` (Debevec 2005): soft shadows from the whole sky.
    On,
    /// No shadows.
    Off,
}

impl CaptureScene {
    /// Loads the capture folder `dir` (its files, or a staging folder's).
    pub fn load(dir: &Path) -> Result<CaptureScene, Error> {
        let m = Manifest::read(&dir.join("manifest.json"))?;
        let yml = dir.join("camera.yml");
        if !yml.exists() {
            return Err(Error::bad_input(
                &yml,
                "missing: the capture's camera was not calibrated (set probe.camera in the config)",
            ));
        }
        let camera = crate::calib::output::read_camera_yml(&yml)?;
        let [cx, cy, r] = m
            .probe
            .ball_circle
            .ok_or_else(|| Error::bad_input(dir, "the manifest has no ball circle"))?;
        let circle = Circle {
            cx,
            cy,
            radius: r,
            max_deviation: 0.0,
        };
        let ball_radius_m = m.probe.ball_diameter_m / 2.0;
        let ball_cam = crate::probe::placement::ball_centre_cam(&circle, &camera, ball_radius_m)?;
        let world_from_cam = rotation_from_rvec(DVec3::from_array(m.probe.world_from_cam_rvec.unwrap_or([0.0; 3])));
        let radiance = crate::io::exr::read_radiance_exr(&dir.join("radiance.exr"))?;
        if (radiance.width, radiance.height) != (camera.width, camera.height) {
            return Err(Error::bad_input(
                &yml,
                format!(
                    "the camera is {}×{} but radiance.exr is {}×{}",
                    camera.width, camera.height, radiance.width, radiance.height
                ),
            ));
        }
        let best = m
            .best_exposed_frame()
            .ok_or_else(|| Error::bad_input(dir, "the manifest lists no frames"))?;
        let lights = read_lights_in(dir)?;
        Ok(CaptureScene {
            ball_px: Some([cx, cy, r]),
            ball_world: DVec3::from_array(m.probe.position_m),
            frame: m.probe.frame,
            lights,
            dir: dir.to_path_buf(),
            exposure_s: best.effective_exposure_s(),
            diffuse: crate::io::exr::read_latlong(&dir.join("diffuse.exr"))?,
            response: Response::read_csv(&dir.join("response.csv"))?,
            // In the renderer's pinhole geometry.
            background: super::video::undistort(&camera, &radiance.pixels)?,
            camera,
            world_from_cam,
            ball_cam,
            ball_radius_m,
        })
    }

    /// `mesh` scaled so that its bounding box's diagonal is `size` metres,
    /// upright in the probe frame (+Y up), centred beside the ball (on the
    /// side of the frame with more room).
    pub fn beside_ball<'a>(&self, mesh: &'a Mesh, size: f64, albedo: [f32; 3]) -> (Object<'a>, f64) {
        let (lo, hi) = mesh.bounds();
        let diag = (hi - lo).length().max(1e-12) as f64;
        let scale = size / diag;
        let centre_px = self.camera.project(self.ball_cam).map_or(self.camera.cx, |q| q.x);
        let side = if centre_px > self.camera.width as f64 / 2.0 {
            -1.0
        } else {
            1.0
        };
        let at = self.ball_cam + DVec3::X * side * (self.ball_radius_m + 0.35 * size);
        let mid = ((lo + hi) * 0.5).as_dvec3();
        // Upright in the probe frame: meshes are +Y up (OBJ and glTF
        // convention), and the object's axes are the probe frame's.
        let cam_from_world = self.world_from_cam.transpose();
        (
            Object {
                mesh,
                cam_from_object: Rigid {
                    rotation: cam_from_world * scale,
                    translation: at - cam_from_world * mid * scale,
                },
                world_from_object: DMat3::IDENTITY,
                albedo,
                specular: 0.0,
                texture: None,
                probe: 0,
            },
            scale,
        )
    }

    /// camera ← probe frame (through the ball, seen in both).
    pub fn cam_from_world(&self) -> Rigid {
        let rotation = self.world_from_cam.transpose();
        let cam_in_world = self.ball_world - self.world_from_cam * self.ball_cam;
        Rigid {
            rotation,
            translation: -(rotation * cam_in_world),
        }
    }

    /// A camera-frame point's position in the probe frame (through the
    /// ball, seen in both).
    pub fn to_probe_frame(&self, cam: DVec3) -> DVec3 {
        self.ball_world + self.world_from_cam * (cam - self.ball_cam)
    }

    /// The lights that cast shadows under `mode`.
    pub fn shadow_lights(&self, mode: ShadowMode) -> Result<Vec<Light>, Error> {
        Ok(match mode {
            ShadowMode::Off => Vec::new(),
            ShadowMode::Auto => self.lights.clone(),
            ShadowMode::On if !self.lights.is_empty() => self.lights.clone(),
            ShadowMode::On => median_cut(&crate::io::exr::read_latlong(&self.dir.join("env.exr"))?, 4),
        })
    }

    /// The ground the object stands on: the plane through its lowest
    /// bounding-box corner, normal to the probe frame's `up` (+Y beside the
    /// ball).
    pub fn ground_under(&self, obj: &Object, up: DVec3) -> Catcher {
        let (lo, hi) = obj.mesh.bounds();
        let up = (self.world_from_cam.transpose() * up).normalize();
        let lowest = obj
            .mesh
            .corners()
            .into_iter()
            .map(|p| obj.cam_from_object.apply(p.as_dvec3()))
            .min_by(|a, b| a.dot(up).total_cmp(&b.dot(up)))
            .unwrap_or(obj.cam_from_object.translation);
        // A disc three object sizes across; the ball is not ground.
        let diag = (hi - lo).length() as f64 * obj.cam_from_object.rotation.x_axis.length();
        Catcher {
            point: lowest,
            normal: up,
            radius: 1.5 * diag,
            mask: self.ball_px.map(|[x, y, r]| [x, y, r * 1.05]),
        }
    }

    /// The rendered radiance as 8-bit RGB through the response at the
    /// best frame's exposure.
    pub fn encode(&self, img: &[[f32; 4]]) -> Vec<u8> {
        let encode = encoder(&self.response);
        img.iter()
            .flat_map(|p| std::array::from_fn::<u8, 3, _>(|c| encode[c](p[c] as f64 * self.exposure_s)))
            .collect()
    }
}

type Encode = Box<dyn Fn(f64) -> u8>;

/// Per channel: DN value → 8-bit code through the response (nearest code by
/// the midpoints between codes' values; deeper responses scaled to 8 bits).
fn encoder(r: &Response) -> [Encode; 3] {
    let n = r.codes();
    let mid = (n / 2) as f64;
    std::array::from_fn(|c| {
        let x: Vec<f64> = (0..n).map(|z| mid * r.exposure(c, z as u16)).collect();
        let bounds: Vec<f64> = x.windows(2).map(|w| 0.5 * (w[0] + w[1])).collect();
        let scale = 255.0 / (n - 1) as f64;
        Box::new(move |v: f64| {
            let z = bounds.partition_point(|b| *b < v);
            (z as f64 * scale).round().clamp(0.0, 255.0) as u8
        }) as Encode
    })
}
