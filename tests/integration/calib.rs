//! Calibration against the simulator's truth, OpenCV's own projection and
//! OpenCV's shipped sample result.

use glam::{DMat3, DVec2, DVec3};
use lightprobe::bench::calibset::{hmd_camera, SimViews, SIM_BOARD};
use lightprobe::calib::checks::observed_region;
use lightprobe::calib::detect::{detect, detect_with_window, load_gray, Detector};
use lightprobe::calib::job::view_of;
use lightprobe::calib::solve::fit;
use lightprobe::calib::uncertainty::{
    intrinsics_covariance, projection_difference, projection_difference_aligned, uncertainty_map, ViewObs,
};
use lightprobe::calib::{calibrate, Board, CalibOptions, Layout, LensModel, Warning};
use lightprobe::camera::sim::views::RenderSettings;
use lightprobe::geom::{CameraModel, Distortion, Rigid};

use crate::common::test_data;

fn board() -> Board {
    Board::parse("chessboard:9x6:0.025").unwrap()
}

fn sim_board() -> Board {
    Board::parse(SIM_BOARD).unwrap()
}

fn pinhole5() -> CalibOptions {
    CalibOptions {
        lens: Some(LensModel::Pinhole5),
        ..CalibOptions::default()
    }
}

fn rel(a: f64, b: f64) -> f64 {
    (a - b).abs() / b.abs()
}

fn check_intrinsics(m: &CameraModel, t: &CameraModel, tol: f64) {
    for (name, a, b) in [
        ("fx", m.fx, t.fx),
        ("fy", m.fy, t.fy),
        ("cx", m.cx, t.cx),
        ("cy", m.cy, t.cy),
    ] {
        assert!(rel(a, b) < tol, "{name} = {a} vs truth {b} ({:.3}%)", rel(a, b) * 100.0);
    }
}

/// The projection error against the truth, after the implied rotation, over
/// the region the board covered; printed beside the whole image's and the
/// predicted 1σ (which is large exactly where no corner was seen).
fn check_projection(c: &lightprobe::calib::Calibration, truth: &CameraModel, observed_max_px: f64) {
    let raw = projection_difference(&c.model, truth, 33, 25);
    let diff = projection_difference_aligned(&c.model, truth, 33, 25);
    let seen = observed_region(&c.views);
    let sigma = uncertainty_map(&c.model, &c.covariance, 33, 25);
    // Where the error exceeds 3σ of the prediction (plus 0.01 px), the map lies.
    let worst_ratio = diff
        .values
        .iter()
        .zip(&sigma.values)
        .map(|(d, s)| d / (s + 0.01))
        .fold(0.0, f64::max);
    println!(
        "projection difference: raw max {:.3} px, rms {:.3}; aligned: rms {:.3}, observed region max {:.3}, \
         whole image max {:.3}; predicted 1σ: rms {:.3}, observed max {:.3}, whole image max {:.3}; \
         worst error / (1σ + 0.01) {:.2}",
        raw.max(),
        raw.rms(),
        diff.rms(),
        diff.max_where(&seen),
        diff.max(),
        sigma.rms(),
        sigma.max_where(&seen),
        sigma.max(),
        worst_ratio
    );
    assert!(
        diff.max_where(&seen) < observed_max_px,
        "projection differs by {:.3} px where the board was seen",
        diff.max_where(&seen)
    );
    assert!(
        worst_ratio < 3.0,
        "the uncertainty map under-states the error {worst_ratio:.1}×"
    );
}

fn detect_all(set: &SimViews, detector: Detector) -> Vec<ViewObs> {
    set.images
        .iter()
        .enumerate()
        .filter_map(|(i, img)| {
            let d = detect(img, &set.board, detector).unwrap();
            d.map(|d| view_of(&set.board, &format!("v{i}"), &d))
        })
        .collect()
}

#[test]
fn twenty_rendered_views_recover_the_simulated_intrinsics() {
    let truth = hmd_camera();
    let set = SimViews::render(&truth, &sim_board(), None, 20, &RenderSettings::default(), 11);
    let views = detect_all(&set, Detector::Sb);
    assert!(
        views.len() >= 19,
        "the board was found in only {} of 20 renders",
        views.len()
    );
    // Detection error against the exact corners (matched by nearest, as the
    // detector may order a view's corners either way round).
    let exact = set.truth_views();
    let mut err: Vec<f64> = Vec::new();
    for v in &views {
        let i: usize = v.name[1..].parse().unwrap();
        for q in &v.image {
            err.push(
                exact[i]
                    .image
                    .iter()
                    .map(|t| (*t - *q).length())
                    .fold(f64::INFINITY, f64::min),
            );
        }
    }
    err.sort_by(f64::total_cmp);
    let c = calibrate(views, 1280, 960, &pinhole5()).unwrap();
    println!(
        "rendered: corner error median {:.3} px p95 {:.3}; rms {:.3}; fx {:.2} fy {:.2} cx {:.2} cy {:.2}",
        err[err.len() / 2],
        err[err.len() * 95 / 100],
        c.rms,
        c.model.fx,
        c.model.fy,
        c.model.cx,
        c.model.cy,
    );
    check_intrinsics(&c.model, &truth, 0.002);
    check_projection(&c, &truth, 0.1);
}

#[test]
fn twenty_views_at_0_2_px_noise_meet_the_accuracy_targets() {
    let truth = hmd_camera();
    let set = SimViews::render(&truth, &sim_board(), None, 20, &RenderSettings::default(), 5);
    let c = calibrate(set.renoised(0.2, 1), 1280, 960, &pinhole5()).unwrap();
    println!(
        "0.2 px: fx {:.3} cx {:.3}; σ̂ {:.4}",
        c.model.fx, c.model.cx, c.covariance.sigma_px
    );
    check_intrinsics(&c.model, &truth, 0.002);
    // At 0.2 px per axis the predicted 1σ at the edge of the observed region
    // is ~0.3 px, so the 0.1 px target holds only for the detector's own
    // noise (the rendered test); here the error must stay within what the
    // uncertainty map predicts (checked inside) and under 0.4 px.
    check_projection(&c, &truth, 0.4);
    // The model's projection of the board points it was fitted to, against
    // their noise-free positions: how well the estimate predicts the image
    // where the data was.
    let exact = set.truth_views();
    let mut e: Vec<f64> = Vec::new();
    for (v, pose) in c.views.iter().zip(&c.poses) {
        let i: usize = v.name["sim-view-".len()..].parse().unwrap();
        for (x, t) in v.object.iter().zip(&exact[i].image) {
            e.push((c.model.project(pose.apply(*x)).unwrap() - *t).length());
        }
    }
    e.sort_by(f64::total_cmp);
    let rms = (e.iter().map(|x| x * x).sum::<f64>() / e.len() as f64).sqrt();
    let p95 = e[e.len() * 95 / 100];
    println!(
        "fitted projection of the board points against their truth: rms {rms:.4}, p95 {p95:.4}, max {:.4} px",
        e[e.len() - 1]
    );
    assert!(rms < 0.1 && p95 < 0.1, "projection error rms {rms} p95 {p95} px");
    // σ̂ with the right degrees of freedom recovers the injected noise: the
    // corner RMS length of 2D noise σ per axis is √2·σ.
    assert!(rel(c.covariance.sigma_px, 0.2) < 0.05, "σ̂ = {}", c.covariance.sigma_px);
}

#[test]
fn predicted_uncertainty_matches_the_spread_of_50_reruns() {
    let truth = hmd_camera();
    let set = SimViews::render(&truth, &sim_board(), None, 20, &RenderSettings::default(), 5);
    let layout = Layout {
        lens: LensModel::Pinhole5,
        fixed_aspect: None,
    };
    let names = ["fx", "fy", "cx", "cy", "k1"];
    let mut samples: Vec<Vec<f64>> = vec![Vec::new(); names.len()];
    let mut predicted: Vec<Vec<f64>> = vec![Vec::new(); names.len()];
    let mut opencv_sd: Vec<f64> = Vec::new();
    for seed in 0..50 {
        let views = set.renoised(0.2, 1000 + seed);
        let f = fit(&views, 1280, 960, LensModel::Pinhole5, false).unwrap();
        let cov = intrinsics_covariance(&layout, &f.model, &f.poses, &views).unwrap();
        let p = layout.pack(&f.model);
        for (k, n) in names.iter().enumerate() {
            let i = cov.names.iter().position(|x| x == n).unwrap();
            samples[k].push(p[i]);
            predicted[k].push(cov.stdev(i));
        }
        opencv_sd.push(f.opencv_stdev.unwrap()[0]);
    }
    for (k, n) in names.iter().enumerate() {
        let m = samples[k].iter().sum::<f64>() / 50.0;
        let sd = (samples[k].iter().map(|x| (x - m).powi(2)).sum::<f64>() / 49.0).sqrt();
        let pred = predicted[k].iter().sum::<f64>() / 50.0;
        println!(
            "{n}: predicted σ {pred:.4e}, spread of 50 re-runs {sd:.4e} (ratio {:.2})",
            pred / sd
        );
        if *n == "fx" {
            println!(
                "OpenCV's own σ_fx {:.4e} (ratio {:.2})",
                opencv_sd.iter().sum::<f64>() / 50.0,
                opencv_sd.iter().sum::<f64>() / 50.0 / sd
            );
        }
        assert!(rel(pred, sd) < 0.3, "{n}: predicted {pred} vs observed {sd}");
    }
}

fn to_mat_points(p: &[DVec3]) -> opencv::core::Vector<opencv::core::Point3d> {
    p.iter().map(|q| opencv::core::Point3d::new(q.x, q.y, q.z)).collect()
}

#[test]
fn our_projection_agrees_with_opencv_project_points_to_1e_6_px() {
    use lightprobe::calib::cv::{camera_matrix, dist_coeffs};
    use opencv::core::{Mat, Point2d, Vector};
    use opencv::prelude::*;
    let pts: Vec<DVec3> = (0..200)
        .map(|i| {
            let t = i as f64 * 0.37;
            DVec3::new(0.6 * t.sin(), 0.45 * (1.3 * t).cos(), 1.0 + 0.5 * (0.7 * t).sin())
        })
        .collect();
    let pose = Rigid::from_rvec_tvec(DVec3::new(0.1, -0.2, 0.05), DVec3::new(0.02, -0.01, 0.3));
    for d in [
        Distortion::Pinhole5 {
            k: [-0.28, 0.11, 4e-4, -3e-4, -0.02],
        },
        Distortion::Rational8 {
            k: [0.3, -0.1, 1e-3, 2e-3, 0.02, 0.5, -0.05, 0.01],
        },
        Distortion::Fisheye4 {
            k: [0.05, -0.01, 0.003, -0.0005],
        },
    ] {
        let m = CameraModel {
            distortion: d.clone(),
            ..hmd_camera()
        };
        let k = camera_matrix(m.fx, m.fy, m.cx, m.cy).unwrap();
        let dc = dist_coeffs(&d).unwrap();
        let r = pose.rvec();
        let rvec = Mat::from_slice(&[r.x, r.y, r.z]).unwrap().try_clone().unwrap();
        let t = pose.translation;
        let tvec = Mat::from_slice(&[t.x, t.y, t.z]).unwrap().try_clone().unwrap();
        let mut out = Vector::<Point2d>::new();
        if matches!(d, Distortion::Fisheye4 { .. }) {
            opencv::calib3d::fisheye_project_points_vec(
                &to_mat_points(&pts),
                &mut out,
                &rvec,
                &tvec,
                &k,
                &dc,
                0.0,
                &mut Mat::default(),
            )
            .unwrap();
        } else {
            opencv::calib3d::project_points_def(&to_mat_points(&pts), &rvec, &tvec, &k, &dc, &mut out).unwrap();
        }
        let mut worst = 0.0f64;
        for (p, q) in pts.iter().zip(out.iter()) {
            let ours = m.project(pose.apply(*p)).unwrap();
            worst = worst.max((ours - DVec2::new(q.x, q.y)).length());
        }
        println!("{:?}: worst |ours − projectPoints| = {worst:.2e} px", d);
        assert!(worst < 1e-6, "{d:?}: {worst} px");
    }
}

fn real_views(detector: Detector, half_window: Option<u32>) -> (Vec<ViewObs>, Vec<String>) {
    let dir = test_data("valid/calib/opencv-left");
    let mut names: Vec<String> = std::fs::read_dir(&dir)
        .unwrap()
        .filter_map(|e| e.ok().map(|e| e.file_name().to_string_lossy().into_owned()))
        .filter(|n| n.starts_with("left") && n.ends_with(".jpg"))
        .collect();
    names.sort();
    let b = board();
    let mut missed = Vec::new();
    let views = names
        .iter()
        .filter_map(|n| {
            let img = load_gray(&dir.join(n)).unwrap();
            let d = detect_with_window(&img, &b, detector, half_window).unwrap();
            if d.is_none() {
                missed.push(n.clone());
            }
            d.map(|d| view_of(&b, n.trim_end_matches(".jpg"), &d))
        })
        .collect();
    (views, missed)
}

#[test]
fn opencv_sample_images_match_the_shipped_reference() {
    // left_intrinsics.yml: CALIB_FIX_ASPECT_RATIO, fx = fy = 535.9, RMS 0.393, left02 at 1.18 px.
    // Our detectors, then OpenCV's sample settings (classic, cornerSubPix at
    // half-window 11), whose corners make left02 the outlier of the reference.
    for (detector, window) in [
        (Detector::Auto, None),
        (Detector::Classic, None),
        (Detector::Classic, Some(11)),
    ] {
        let (views, missed) = real_views(detector, window);
        let opts = CalibOptions {
            lens: Some(LensModel::Pinhole5),
            fix_aspect: true,
            reject_outliers: true,
        };
        let c = calibrate(views, 640, 480, &opts).unwrap();
        let screen: Vec<String> = c
            .screening
            .iter()
            .map(|(n, r, f)| format!("{n}:{r:.2}{}", if *f { "*" } else { "" }))
            .collect();
        println!(
            "{detector:?} window {window:?}: missed {missed:?}; fx {:.2} ({:+.2}% vs 535.9) cx {:.1} cy {:.1}; rms {:.3}; σ_f {:.2}; views {}",
            c.model.fx,
            (c.model.fx / 535.9 - 1.0) * 100.0,
            c.model.cx,
            c.model.cy,
            c.rms,
            c.covariance.stdev(0),
            screen.join(" ")
        );
        assert!(rel(c.model.fx, 535.9) < 0.01, "{detector:?}: fx {}", c.model.fx);
        let flagged: Vec<&str> = c.screening.iter().filter(|s| s.2).map(|s| s.0.as_str()).collect();
        println!("{detector:?} window {window:?}: flagged {flagged:?}");
        if detector == Detector::Auto {
            assert!(c.rms <= 0.42, "rms {}", c.rms);
        }
        if window == Some(11) {
            assert_eq!(flagged, ["left02"]);
            assert!(c.warnings.iter().any(|w| matches!(w, Warning::OutlierViews { .. })));
        } else {
            // Corners refined in a window that fits the squares leave no outlier.
            assert!(flagged.is_empty(), "{flagged:?}");
        }
    }
}

#[test]
fn fronto_parallel_and_thin_sets_warn_or_fail() {
    let truth = hmd_camera();
    // All views facing the camera: the focal length is unobservable.
    let b = board();
    let obj = b.object_points();
    let views: Vec<ViewObs> = (0..12)
        .map(|i| {
            let pose = Rigid {
                rotation: DMat3::from_rotation_z(i as f64 * 0.3),
                translation: DVec3::new(-0.1 + 0.02 * (i % 4) as f64, -0.06 + 0.02 * (i / 4) as f64, 0.45),
            };
            ViewObs {
                name: format!("flat{i}"),
                object: obj.clone(),
                image: obj.iter().map(|p| truth.project(pose.apply(*p)).unwrap()).collect(),
            }
        })
        .collect();
    match calibrate(views.clone(), 1280, 960, &pinhole5()) {
        Ok(c) => assert!(
            c.warnings.iter().any(|w| matches!(w, Warning::FrontoParallel { .. })),
            "{:?}",
            c.warnings
        ),
        Err(e) => assert!(e.to_string().contains("not observable"), "{e}"),
    }
    // Two views: refused with the reason.
    let e = calibrate(views[..2].to_vec(), 1280, 960, &pinhole5()).unwrap_err();
    assert!(e.to_string().contains("at least 3"), "{e}");
    // A small board in few views: warned.
    let set = SimViews::render(&truth, &b, None, 5, &RenderSettings::default(), 3);
    let c = calibrate(set.renoised(0.2, 2), 1280, 960, &pinhole5()).unwrap();
    assert!(
        c.warnings.iter().any(|w| matches!(w, Warning::FewViews { views: 5 })),
        "{:?}",
        c.warnings
    );
}
