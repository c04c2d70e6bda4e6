//! Where the probe is: the ball's centre and the map's orientation, in the
//! world frame of the config or in the frame of a marker seen by the camera.
//!
//! With a calibrated camera the ball's centre follows from its image circle
//! alone: the silhouette is a cone of half-angle α about the axis a (fitted
//! to the circle's rays, [`super::mapper`]), and a sphere of radius R
//! tangent to that cone has its centre at a·R/sin α. A marker's pose
//! cam_from_marker (from [`crate::track`]) then puts everything in the
//! marker frame: world_from_cam = cam_from_marker⁻¹, so the unwrapped map is
//! expressed in the marker's axes, and the probe's position is
//! world_from_cam · centre. The renderer poses virtual objects in that same
//! marker frame, and can pick the nearest of several probes by it.

use glam::DVec3;

use super::mapper::Mapper;
use super::unwrap::Projection;
use crate::error::Error;
use crate::geom::{CameraModel, Circle, Rigid};

/// A probe's placement.
#[derive(Clone, Debug, PartialEq)]
pub struct Placement {
    /// Turns camera-frame directions (and points) into the probe's frame.
    pub world_from_cam: Rigid,
    /// The ball's centre in that frame, metres.
    pub position_m: DVec3,
}

/// The ball's centre in the camera frame (metres), from its image circle
/// through `camera`, for a ball of radius `radius_m`.
pub fn ball_centre_cam(circle: &Circle, camera: &CameraModel, radius_m: f64) -> Result<DVec3, Error> {
    let projection = Projection::Perspective {
        camera: camera.clone(),
        ball_radius_m: radius_m,
    };
    Mapper::new(camera.width, camera.height, circle, &projection)?
        .ball_centre()
        .ok_or_else(|| {
            Error::invalid(
                "the projection",
                "the ball's centre needs the perspective projection (give the camera model)",
            )
        })
}

/// The placement in the frame of a marker whose pose is `cam_from_marker`.
pub fn in_marker_frame(cam_from_marker: &Rigid, ball_centre_cam: DVec3) -> Placement {
    let world_from_cam = cam_from_marker.inverse();
    Placement {
        position_m: world_from_cam.apply(ball_centre_cam),
        world_from_cam,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::camera::sim::scene::{rig_pose, BallParams, Scene};
    use crate::envmap::{latlong_uv_to_dir, texel_center_uv, Environment, ProceduralSky};
    use crate::probe::unwrap::{unwrap, UnwrapOptions};

    /// A marker on the floor 30 cm in front of and below the ball, turned
    /// 40° about the vertical: the map comes out in its axes and the ball's
    /// centre at its true position in its frame.
    #[test]
    fn a_marker_pose_puts_the_map_and_the_probe_in_the_marker_frame() {
        let env = Environment::Procedural(ProceduralSky::default());
        let cam = CameraModel::ideal(400, 400, 836.0);
        let ball = BallParams {
            camera_body_radius_m: 0.0,
            ..BallParams::default()
        };
        let world_from_cam = rig_pose(ball.distance_m, 0.3, 0.1);
        let scene = Scene {
            camera: &cam,
            world_from_cam,
            ball: &ball,
            env: &env,
            flat: None,
            cards: &[],
        };
        let img = scene.render(2).pixels;
        let circle = scene.ball_circle();
        // The marker lies flat (its z up, world +Y), turned about the vertical.
        let world_from_marker = Rigid {
            rotation: glam::DMat3::from_rotation_y(40f64.to_radians())
                * glam::DMat3::from_rotation_x(-90f64.to_radians()),
            translation: DVec3::new(0.05, -0.12, 0.3),
        };
        let cam_from_marker = world_from_cam.inverse().compose(&world_from_marker);
        let centre = ball_centre_cam(&circle, &cam, ball.radius_m).unwrap();
        let truth_centre_cam = DVec3::new(ball.offset_m[0], ball.offset_m[1], ball.distance_m);
        assert!(
            (centre - truth_centre_cam).length() < 1e-4,
            "{centre} vs {truth_centre_cam}"
        );
        let p = in_marker_frame(&cam_from_marker, centre);
        let truth_position = world_from_marker
            .inverse()
            .apply(world_from_cam.apply(truth_centre_cam));
        assert!(
            (p.position_m - truth_position).length() < 1e-4,
            "{} vs {truth_position}",
            p.position_m
        );
        // The unwrapped map, in the marker frame, against the sky seen along
        // the same directions.
        let opts = UnwrapOptions {
            reflectance: ball.reflectance,
            ..UnwrapOptions::new(
                128,
                Projection::Perspective {
                    camera: cam.clone(),
                    ball_radius_m: ball.radius_m,
                },
                p.world_from_cam,
            )
        };
        let u = unwrap(&img, 400, 400, &circle, &opts).unwrap();
        let lum = crate::envmap::luminance;
        let mut errs: Vec<f64> = (0..u.map.pixels.len())
            .filter(|&k| !u.masked[k] && u.reliability[k] > 0.5)
            .map(|k| {
                let (i, j) = ((k % 128) as u32, (k / 128) as u32);
                let (uu, vv) = texel_center_uv(i, j, 128, 64);
                let d_world = world_from_marker.rotate(latlong_uv_to_dir(uu, vv));
                (lum(u.map.pixels[k]) / lum(env.radiance(d_world)) - 1.0).abs()
            })
            .collect();
        errs.sort_by(f64::total_cmp);
        assert!(
            errs.len() > 1000 && errs[errs.len() / 2] < 0.02,
            "median {}",
            errs[errs.len() / 2]
        );
    }
}
