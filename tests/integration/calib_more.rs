//! ChArUco, stereo, marker pose, the output files and the CLI.

use std::process::Command;

use glam::{DMat3, DVec3};
use lightprobe::bench::calibset::{hmd_camera, SimViews, SIM_BOARD};
use lightprobe::calib::detect::{charuco_texture, detect, Detector};
use lightprobe::calib::job::view_of;
use lightprobe::calib::stereo::stereo_calibrate;
use lightprobe::calib::uncertainty::ViewObs;
use lightprobe::calib::{calibrate, Board, CalibOptions, LensModel};
use lightprobe::camera::sim::views::{render_view, RayMap, RenderSettings};
use lightprobe::geom::{rotation_angle_between, Rigid};
use lightprobe::track::{jitter, marker_texture, MarkerTracker};

use crate::common::test_data;

fn rel(a: f64, b: f64) -> f64 {
    (a - b).abs() / b.abs()
}

#[test]
fn charuco_views_calibrate_to_the_truth() {
    let truth = hmd_camera();
    let board = Board::parse("charuco:12x9:0.02:0.015:DICT_5X5_100").unwrap();
    let tex = charuco_texture(&board, 40).unwrap();
    let set = SimViews::render(&truth, &board, Some(&tex), 16, &RenderSettings::default(), 21);
    let obj = board.object_points();
    let mut views = Vec::new();
    let mut worst = 0.0f64;
    for (i, img) in set.images.iter().enumerate() {
        let Some(d) = detect(img, &board, Detector::Auto).unwrap() else {
            continue;
        };
        // Each id's corner lands where the truth projects that id's object point.
        for (q, &id) in d.corners.iter().zip(&d.ids) {
            let t = truth.project(set.poses[i].apply(obj[id])).unwrap();
            worst = worst.max((t - *q).length());
        }
        views.push(view_of(&board, &format!("c{i}"), &d));
    }
    println!("charuco: {} of 16 views, worst corner error {worst:.3} px", views.len());
    assert!(views.len() >= 14);
    assert!(worst < 1.0, "a ChArUco corner id landed {worst} px from its truth");
    let c = calibrate(
        views,
        1280,
        960,
        &CalibOptions {
            lens: Some(LensModel::Pinhole5),
            ..CalibOptions::default()
        },
    )
    .unwrap();
    println!(
        "charuco: fx {:.2} fy {:.2} cx {:.2} cy {:.2} rms {:.3}",
        c.model.fx, c.model.fy, c.model.cx, c.model.cy, c.rms
    );
    for (a, b) in [
        (c.model.fx, truth.fx),
        (c.model.fy, truth.fy),
        (c.model.cx, truth.cx),
        (c.model.cy, truth.cy),
    ] {
        assert!(rel(a, b) < 0.003, "{a} vs {b}");
    }
}

#[test]
fn stereo_extrinsics_match_the_simulated_rig() {
    let left = hmd_camera();
    let right = lightprobe::geom::CameraModel {
        fx: 995.0,
        cx: 640.8,
        ..hmd_camera()
    };
    // Right eye 64 mm to the right, toed in by 1°: p_right = R p_left + T.
    let rl = Rigid {
        rotation: DMat3::from_rotation_y(-1f64.to_radians()),
        translation: DVec3::new(-0.064, 0.0005, 0.001),
    };
    let board = Board::parse(SIM_BOARD).unwrap();
    let set = SimViews::render(&left, &board, None, 14, &RenderSettings::default(), 31);
    let rays = RayMap::new(&right, 3);
    let obj = board.object_points();
    let (mut lv, mut pairs) = (Vec::new(), Vec::new());
    for (i, (img, pose)) in set.images.iter().zip(&set.poses).enumerate() {
        let pr = rl.compose(pose);
        // Keep the views whose board the right eye sees whole too.
        if !obj.iter().all(|p| {
            right
                .project(pr.apply(*p))
                .is_some_and(|q| q.x > 5.0 && q.y > 5.0 && q.x < 1275.0 && q.y < 955.0)
        }) {
            continue;
        }
        let rimg = render_view(&rays, &board, &pr, &RenderSettings::default(), 99, i as u64);
        if let (Some(a), Some(b)) = (
            detect(img, &board, Detector::Sb).unwrap(),
            detect(&rimg, &board, Detector::Sb).unwrap(),
        ) {
            let (va, vb) = (
                view_of(&board, &format!("l{i}"), &a),
                view_of(&board, &format!("r{i}"), &b),
            );
            if va.object == vb.object {
                lv.push(va.clone());
                pairs.push((va, vb));
            }
        }
    }
    assert!(pairs.len() >= 6, "only {} usable pairs", pairs.len());
    let opts = CalibOptions {
        lens: Some(LensModel::Pinhole5),
        ..CalibOptions::default()
    };
    let cl = calibrate(lv, 1280, 960, &opts).unwrap();
    let rv: Vec<ViewObs> = pairs.iter().map(|p| p.1.clone()).collect();
    let cr = calibrate(rv, 1280, 960, &opts).unwrap();
    let poses: Vec<Rigid> = pairs
        .iter()
        .map(|(a, _)| cl.poses[cl.views.iter().position(|v| v.name == a.name).unwrap()])
        .collect();
    let s = stereo_calibrate(&cl.model, &cr.model, &pairs, &poses).unwrap();
    let dt = (s.right_from_left.translation - rl.translation).length();
    let da = rotation_angle_between(&s.right_from_left.rotation, &rl.rotation).to_degrees();
    println!(
        "stereo: {} pairs, baseline {:.3} mm, |ΔT| {:.3} mm, ΔR {:.4}°, rms {:.3} (check {:.3})",
        pairs.len(),
        s.baseline_m * 1e3,
        dt * 1e3,
        da,
        s.rms,
        s.rms_check
    );
    assert!(dt < 1e-3, "translation off by {} mm", dt * 1e3);
    assert!(da < 0.05, "rotation off by {da}°");
    assert!(
        rel(s.rms, s.rms_check) < 0.2,
        "OpenCV's RMS {} vs ours {}",
        s.rms,
        s.rms_check
    );
}

#[test]
fn marker_pose_at_half_a_metre_is_within_1_mm_and_0_2_degrees() {
    let cam = hmd_camera();
    let side = 0.1;
    let tex = marker_texture("DICT_4X4_50", 7, side, 240).unwrap();
    let tracker = MarkerTracker::new(cam.clone(), "DICT_4X4_50", side).unwrap();
    let rays = RayMap::new(&cam, 3);
    let settings = RenderSettings::default();
    // Marker 0.5 m away, off-axis, tilted 30° — the renderer's working case.
    let truth = Rigid {
        rotation: DMat3::from_rotation_x(150f64.to_radians()) * DMat3::from_rotation_y(0.2),
        translation: DVec3::new(0.05, -0.03, 0.5),
    };
    let frames = 30;
    let mut poses = Vec::new();
    for f in 0..frames {
        let img = render_view(&rays, &tex, &truth, &settings, 5, f);
        if let Some(m) = tracker.detect(&img).unwrap().into_iter().find(|m| m.id == 7) {
            poses.push(m.cam_from_marker);
        }
    }
    let j = jitter(&truth, &poses, frames as usize);
    println!("marker: {j:?}");
    assert_eq!(j.found, j.frames, "the marker was lost in some frames");
    assert!(j.bias_mm < 1.0 && j.p95_position_mm < 1.0, "{j:?}");
    assert!(j.mean_angle_deg < 0.2 && j.p95_angle_deg < 0.2, "{j:?}");
}

fn lightprobe() -> Command {
    Command::new(env!("CARGO_BIN_EXE_lightprobe"))
}

#[test]
fn cli_calibrates_opencv_samples_and_writes_files_opencv_reads() {
    use opencv::core::{FileStorage, FileStorage_Mode};
    use opencv::prelude::*;
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("camera.yml");
    let glob = test_data("valid/calib/opencv-left").join("left*.jpg");
    let o = lightprobe()
        .args([
            "calibrate",
            "--images",
            glob.to_str().unwrap(),
            "--board",
            "chessboard:9x6:0.025",
            "--fix-aspect",
            "--out",
        ])
        .arg(&out)
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&o.stdout);
    assert!(o.status.success(), "{stdout}\n{}", String::from_utf8_lossy(&o.stderr));
    assert!(stdout.contains("13 of 13 images"), "{stdout}");
    // cv::FileStorage reads what we wrote.
    let fs = FileStorage::new(out.to_str().unwrap(), FileStorage_Mode::READ as i32, "").unwrap();
    let k = fs.get("camera_matrix").unwrap().mat().unwrap();
    let fx = *k.at_2d::<f64>(0, 0).unwrap();
    assert!(rel(fx, 535.9) < 0.01, "fx {fx}");
    let d = fs.get("distortion_coefficients").unwrap().mat().unwrap();
    assert_eq!(d.total(), 5);
    assert_eq!(fs.get("image_width").unwrap().to_i32().unwrap(), 640);
    let per_view = fs.get("per_view_reprojection_errors").unwrap().mat().unwrap();
    assert_eq!(per_view.total(), 13);
    // The profile parses and carries the uncertainty; the vnl has 54 rows an image.
    let profile: toml::Table = std::fs::read_to_string(dir.path().join("camera.toml"))
        .unwrap()
        .parse()
        .unwrap();
    let sd = profile["uncertainty"]["stdev"].as_array().unwrap();
    assert!(sd[0].as_float().unwrap() > 0.0);
    let vnl = std::fs::read_to_string(dir.path().join("corners.vnl")).unwrap();
    assert_eq!(vnl.lines().count(), 1 + 13 * 54);
    for f in ["coverage.png", "uncertainty.png", "residuals.png"] {
        let b = std::fs::read(dir.path().join(f)).unwrap();
        assert!(b.starts_with(b"\x89PNG"), "{f}");
    }
}

#[test]
fn cli_live_mode_calibrates_the_simulated_camera() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("camera.yml");
    // The default simulated camera at 640 × 480, to keep the test quick.
    let cfg = include_str!("../../configs/sim.toml")
        .replace("width = 1280", "width = 640")
        .replace("height = 960", "height = 480");
    let cfg_path = dir.path().join("sim640.toml");
    std::fs::write(&cfg_path, cfg).unwrap();
    let o = lightprobe()
        .args(["calibrate", "--live", "--views", "12", "--model", "pinhole5"])
        .args(["--board", "chessboard:9x6:0.025", "--config"])
        .arg(&cfg_path)
        .arg("--out")
        .arg(&out)
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&o.stdout);
    assert!(o.status.success(), "{stdout}\n{}", String::from_utf8_lossy(&o.stderr));
    let m = lightprobe::calib::output::read_camera_yml(&out).unwrap();
    let truth = lightprobe::camera::sim::SimParams {
        width: 640,
        height: 480,
        ..Default::default()
    }
    .camera_model();
    println!("live: {stdout}");
    assert!(
        rel(m.fx, truth.fx) < 0.01 && rel(m.cx, truth.cx) < 0.01,
        "{m:?} vs {truth:?}"
    );
}

#[test]
fn cli_bad_inputs_get_one_line_causes() {
    let dir = tempfile::tempdir().unwrap();
    let bad = dir.path().join("bad.png");
    std::fs::write(&bad, b"\x89PNG\r\n\x1a\nthis is not a png").unwrap();
    for (args, needle) in [
        (vec!["--board", "chessboard:9x6"], "unknown board"),
        (
            vec!["--board", "chessboard:9x6:0.025", "--model", "pinhole9"],
            "unknown lens model",
        ),
        (
            vec!["--board", "chessboard:9x6:0.025", "--images", "/nonexistent-dir/*.png"],
            "cannot list",
        ),
        (
            vec!["--board", "chessboard:9x6:0.025", "--images", bad.to_str().unwrap()],
            "not a decodable image",
        ),
    ] {
        let mut a = vec!["calibrate", "--out", "/tmp/never/camera.yml"];
        if !args.contains(&"--images") {
            a.extend(["--images", bad.to_str().unwrap()]);
        }
        a.extend(args.iter());
        let o = lightprobe().args(&a).output().unwrap();
        let err = String::from_utf8_lossy(&o.stderr);
        assert!(!o.status.success(), "{a:?}");
        assert!(err.contains(needle), "{a:?}: {err}");
        assert!(!err.contains("panicked"), "{err}");
    }
}
