//! `lightprobe unwrap` with two views and a measured reflectance, on
//! simulated shots written as radiance EXRs.

use std::path::{Path, PathBuf};
use std::process::Command;

use lightprobe::camera::sim::scene::{rig_pose, BallParams, Scene};
use lightprobe::envmap::{Environment, ProceduralSky};
use lightprobe::geom::{CameraModel, Rigid};
use lightprobe::image::RadianceMap;
use lightprobe::io::exr::{write_radiance_exr, Precision};

fn write(dir: &Path, name: &str, cam: &CameraModel, ball: &BallParams, env: &Environment, pose: Rigid) -> PathBuf {
    let scene = Scene::of(cam, pose, ball, env);
    let mut r = RadianceMap::zeros(cam.width, cam.height);
    r.pixels = scene.render(2).pixels;
    let p = dir.join(name);
    write_radiance_exr(&p, &r, Precision::F32).unwrap();
    p
}

fn run(args: &[&str]) -> String {
    let o = Command::new(env!("CARGO_BIN_EXE_lightprobe"))
        .args(args)
        .output()
        .unwrap();
    let text = format!(
        "{}{}",
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr)
    );
    assert!(o.status.success(), "{args:?}: {text}");
    text
}

#[test]
fn unwrap_merges_a_second_view_and_measures_the_reflectance_from_a_source() {
    let d = tempfile::tempdir().unwrap();
    let cam = CameraModel::ideal(400, 400, 836.0);
    let yml = d.path().join("camera.yml");
    std::fs::write(&yml, lightprobe::calib::output::camera_yml(&cam, 0.0, &[])).unwrap();
    let sun = glam::DVec3::new(0.3, 0.5, 0.8).normalize();
    let env = Environment::Procedural(ProceduralSky {
        sun_direction: sun.to_array(),
        ..ProceduralSky::default()
    });
    let ball = BallParams {
        reflectance: [0.62; 3],
        ..BallParams::default() // with the camera body reflected
    };
    let a = write(d.path(), "a.exr", &cam, &ball, &env, rig_pose(0.25, 0.0, 0.0));
    let b = write(
        d.path(),
        "b.exr",
        &cam,
        &ball,
        &env,
        rig_pose(0.25, 90f64.to_radians(), 0.0),
    );
    let out = d.path().join("env.exr");
    let (a, b, out, yml) = (
        a.to_str().unwrap(),
        b.to_str().unwrap(),
        out.to_str().unwrap(),
        yml.to_str().unwrap(),
    );
    let masked = |text: &str| -> usize {
        let t = text.split("texels masked").next().unwrap();
        let nums: Vec<usize> = t
            .split(|c: char| !c.is_ascii_digit())
            .filter_map(|s| s.parse().ok())
            .collect();
        nums[nums.len() - 2]
    };
    let one = run(&["unwrap", a, "--out", out, "--camera", yml, "--width", "256"]);
    let two = run(&[
        "unwrap", a, "--out", out, "--camera", yml, "--width", "256", "--second", b,
    ]);
    assert!(
        masked(&one) > 200 && masked(&two) == 0,
        "one view: {one}\ntwo views: {two}"
    );
    // The sun photographed directly (the camera turned to it, the ball out of view).
    let look = Rigid::looking_along(sun);
    let away = BallParams {
        offset_m: [10.0, 0.0],
        ..ball.clone()
    };
    let direct = write(d.path(), "direct.exr", &cam, &away, &env, look);
    let text = run(&[
        "unwrap",
        a,
        "--out",
        out,
        "--camera",
        yml,
        "--reflectance-source",
        direct.to_str().unwrap(),
    ]);
    let rho: f64 = text
        .split("reflectance ")
        .nth(1)
        .and_then(|t| t.split_whitespace().next())
        .and_then(|t| t.parse().ok())
        .unwrap_or_else(|| panic!("{text}"));
    assert!((rho / 0.62 - 1.0).abs() < 0.02, "{text}");
}

#[test]
fn capture_records_the_probe_position_and_refuses_a_marker_frame_without_a_marker() {
    use lightprobe::manifest::Manifest;
    // World frame on the simulator: the pose from the config, and the
    // ball's centre in the camera frame from its detected circle and the
    // calibrated intrinsics.
    let d = tempfile::tempdir().unwrap();
    let cfg = crate::common::small_config("[probe]\nframe = \"world\"\nposition_m = [0.1, 0.2, 0.3]\n");
    let (s, truth) = crate::common::capture(&cfg, d.path()).unwrap();
    let m = Manifest::read(&s.dir.join("manifest.json")).unwrap();
    assert_eq!(m.probe.pose_source.as_deref(), Some("config"));
    assert_eq!(m.probe.source, "detected");
    assert_eq!(m.probe.position_m, [0.1, 0.2, 0.3]);
    let p = glam::DVec3::from_array(m.probe.ball_cam_m.expect("a calibrated camera gives the ball's centre"));
    // The simulator's ball sits at the world origin: in the camera frame,
    // straight ahead at the ball distance.
    let want = truth.world_from_cam.inverse().apply(glam::DVec3::ZERO);
    assert!(
        (p - want).length() < 0.002,
        "ball centre {p} m in the camera frame, truth {want}"
    );
    // A marker frame whose marker is not in view (the scene's is marker 0):
    // a clear error, no complete capture.
    let d = tempfile::tempdir().unwrap();
    let cfg = crate::common::small_config("[probe]\nframe = \"marker\"\n[probe.marker]\nid = 3\n");
    let e = match crate::common::capture(&cfg, d.path()) {
        Ok(_) => panic!("a marker frame with no marker in view must fail"),
        Err(e) => e.to_string(),
    };
    assert!(e.contains("marker 3") && e.contains("not in view"), "{e}");
    for entry in std::fs::read_dir(d.path()).unwrap() {
        let name = entry.unwrap().file_name().to_string_lossy().into_owned();
        assert!(!name.starts_with("capture-") || name.ends_with(".failed"), "{name}");
    }
}

#[test]
fn a_detected_marker_places_the_probe_within_2_mm_and_a_third_of_a_degree() {
    use lightprobe::camera::sim::views::{render_view, RayMap, RenderSettings};
    use lightprobe::geom::rotation_angle_between;
    use lightprobe::probe::placement::in_marker_frame;
    use lightprobe::track::{marker_texture, MarkerTracker};
    // The probe camera sees the marker 0.6 m away, tilted, beside the ball
    // (whose centre is 25 cm in front of the camera).
    let cam = CameraModel::ideal(1280, 960, 1000.0);
    let side = 0.12;
    let tex = marker_texture("DICT_4X4_50", 5, side, 240).unwrap();
    let truth = Rigid {
        rotation: glam::DMat3::from_rotation_x(140f64.to_radians()) * glam::DMat3::from_rotation_y(0.3),
        translation: glam::DVec3::new(-0.1, 0.08, 0.6),
    };
    let img = render_view(&RayMap::new(&cam, 3), &tex, &truth, &RenderSettings::default(), 3, 0);
    let found = MarkerTracker::new(cam.clone(), "DICT_4X4_50", side)
        .unwrap()
        .detect(&img)
        .unwrap();
    let pose = found
        .iter()
        .find(|m| m.id == 5)
        .expect("marker 5 detected")
        .cam_from_marker;
    let centre = glam::DVec3::new(0.0, 0.0, 0.25);
    let (got, want) = (in_marker_frame(&pose, centre), in_marker_frame(&truth, centre));
    let dp = (got.position_m - want.position_m).length();
    let da = rotation_angle_between(&got.world_from_cam.rotation, &want.world_from_cam.rotation).to_degrees();
    println!(
        "probe placed by a detected marker: position error {:.2} mm, rotation {da:.3}°",
        dp * 1e3
    );
    assert!(dp < 0.002 && da < 0.33, "{dp} m, {da}°");
}
