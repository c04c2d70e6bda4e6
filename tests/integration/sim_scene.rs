//! The simulator's one scene: the ArUco marker standing in it and the board
//! a simulated operator holds up are traced into the camera's own frames
//! (sensor, response, noise), and a tracker and a corner detector find them
//! where the truth says they are.

use std::path::Path;
use std::sync::Arc;

use glam::{DMat3, DVec2, DVec3};
use lightprobe::calib::board::Board;
use lightprobe::camera::sim::card::{Card, Irradiance};
use lightprobe::camera::Camera;
use lightprobe::config::Config;
use lightprobe::geom::{rotation_angle_between, Rigid};
use lightprobe::image::{Frame, Gray8};

fn default_config() -> Config {
    Config::load(&Path::new(env!("CARGO_MANIFEST_DIR")).join("configs/sim.toml")).unwrap()
}

/// A frame's grey, as a rig would hand it to OpenCV.
fn grey(f: &Frame) -> Gray8 {
    lightprobe::image::grey_of(f.width, f.height, f.bit_depth, &f.pixels)
}

/// A frame at `exposure`, after the exposure latency.
fn frame_at(cam: &mut dyn Camera, exposure: std::time::Duration) -> Frame {
    cam.set_exposure(exposure).unwrap();
    cam.drain().unwrap();
    cam.skip_frames(3).unwrap();
    cam.next_frame().unwrap()
}

#[test]
fn the_default_scenes_marker_is_tracked_where_the_truth_puts_it() {
    let cfg = default_config();
    let mut opened = lightprobe::capture::open_camera(&cfg).unwrap();
    let truth = opened.truth.clone().unwrap();
    let marker = truth.marker.clone().expect("the default scene holds a marker");
    let f = frame_at(opened.camera.as_mut(), std::time::Duration::from_millis(20));
    // Tracked with the rig's calibration (configs/sim.toml), not the true lens.
    let lens = cfg.probe.intrinsics.clone().unwrap();
    let m = cfg.probe.marker.clone();
    let found = lightprobe::track::MarkerTracker::new(lens, &m.dictionary, m.side_m)
        .unwrap()
        .detect(&grey(&f))
        .unwrap();
    let pose = found.iter().find(|p| p.id == marker.marker.id).expect("marker 0 found");
    let want = truth.world_from_cam.inverse().compose(&marker.world_from_marker);
    let dp = (pose.cam_from_marker.translation - want.translation).length() * 1e3;
    let da = rotation_angle_between(&pose.cam_from_marker.rotation, &want.rotation).to_degrees();
    println!(
        "marker at {:?}: {dp:.2} mm, {da:.3}° from the truth, {:.3} px RMS",
        pose.cam_from_marker.translation, pose.rms_px
    );
    assert!(dp < 2.0 && da < 0.25, "{dp} mm, {da}°");
    // The same scene without the marker has none to find.
    let mut cfg = cfg;
    cfg.sim.marker = None;
    let mut opened = lightprobe::capture::open_camera(&cfg).unwrap();
    assert!(opened.truth.as_ref().unwrap().marker.is_none());
    let f = frame_at(opened.camera.as_mut(), std::time::Duration::from_millis(20));
    let lens = cfg.probe.intrinsics.clone().unwrap();
    let none = lightprobe::track::MarkerTracker::new(lens, &m.dictionary, m.side_m)
        .unwrap()
        .detect(&grey(&f))
        .unwrap();
    assert!(none.is_empty(), "{none:?}");
}

#[test]
fn the_marker_hides_what_is_behind_it_and_the_ball_reflects_it() {
    // Traced radiance with and without the marker: they differ where the
    // camera sees the card and where the ball reflects it, nowhere else.
    let mut cfg = crate::common::small_config("");
    let with = lightprobe::capture::open_camera(&cfg).unwrap().truth.unwrap();
    cfg.sim.marker = None;
    let without = lightprobe::capture::open_camera(&cfg).unwrap().truth.unwrap();
    let (w, h) = (with.radiance.width as usize, with.radiance.height as usize);
    let mk = with.marker.clone().unwrap();
    let cam_from_marker = with.world_from_cam.inverse().compose(&mk.world_from_marker);
    // The card's outline (quiet zone included) in the image.
    let half = mk.marker.side_m * 0.75;
    let corners: Vec<DVec2> = [(-1.0, -1.0), (1.0, -1.0), (1.0, 1.0), (-1.0, 1.0)]
        .iter()
        .map(|(x, y)| {
            with.camera
                .project(cam_from_marker.apply(DVec3::new(x * half, y * half, 0.0)))
                .unwrap()
        })
        .collect();
    let lo = corners.iter().fold(DVec2::splat(f64::MAX), |a, b| a.min(*b)) - 2.0;
    let hi = corners.iter().fold(DVec2::splat(f64::MIN), |a, b| a.max(*b)) + 2.0;
    let ball = &with.ball;
    let (mut on_card, mut in_ball, mut elsewhere) = (0, 0, 0);
    for k in 0..w * h {
        if with.radiance.pixels[k] == without.radiance.pixels[k] {
            continue;
        }
        let q = DVec2::new((k % w) as f64, (k / w) as f64);
        if q.cmpge(lo).all() && q.cmple(hi).all() {
            on_card += 1;
        } else if (q - DVec2::new(ball.cx, ball.cy)).length() < ball.radius + 1.5 {
            in_ball += 1;
        } else {
            elsewhere += 1;
        }
    }
    println!("changed: {on_card} on the card, {in_ball} in the ball, {elsewhere} elsewhere");
    assert!(on_card > 200, "{on_card}");
    assert!(in_ball > 5, "the ball reflects the card: {in_ball}");
    assert_eq!(elsewhere, 0);
}

#[test]
fn a_held_board_is_seen_through_the_cameras_own_sensor_where_it_projects() {
    let cfg = crate::common::small_config("");
    let (mut cam, env) = lightprobe::capture::sim_camera_and_environment(&cfg).unwrap();
    let truth = cam.truth();
    let board = Board::parse("chessboard:9x6:0.02").unwrap();
    // Held 0.35 m away, turned 20° about the camera's y axis.
    let cam_from_board = Rigid {
        rotation: DMat3::from_rotation_y(20f64.to_radians()),
        translation: DVec3::new(-0.07, -0.05, 0.35),
    };
    let irr = Irradiance::of(&env);
    cam.hold(Some(Card::facing(
        Arc::new(board.clone()),
        cam_from_board,
        &truth.world_from_cam,
        &irr,
    )));
    let f = frame_at(&mut cam, std::time::Duration::from_millis(30));
    let det = lightprobe::calib::detect::detect(&grey(&f), &board, lightprobe::calib::detect::Detector::Sb)
        .unwrap()
        .expect("the held board is found");
    // Each detected corner against the nearest true projection (a
    // chessboard's corner order may start from either end).
    let obj = board.object_points();
    let want: Vec<DVec2> = obj
        .iter()
        .map(|p| truth.camera.project(cam_from_board.apply(*p)).unwrap())
        .collect();
    let d: Vec<f64> = det
        .corners
        .iter()
        .map(|q| want.iter().map(|w| (*q - *w).length()).fold(f64::MAX, f64::min))
        .collect();
    let worst = d.iter().copied().fold(0.0, f64::max);
    let rms = (d.iter().map(|v| v * v).sum::<f64>() / d.len() as f64).sqrt();
    println!(
        "{} corners, RMS {rms:.3} px, worst {worst:.3} px from their true projection",
        det.corners.len()
    );
    assert_eq!(det.corners.len(), obj.len());
    assert!(rms < 0.2 && worst < 0.4, "RMS {rms}, worst {worst}");
    // Put down, the board is gone from the next frame.
    cam.hold(None);
    let f = frame_at(&mut cam, std::time::Duration::from_millis(30));
    let none = lightprobe::calib::detect::detect(&grey(&f), &board, lightprobe::calib::detect::Detector::Sb).unwrap();
    assert!(none.is_none());
}
