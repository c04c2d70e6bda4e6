//! The video background: linearised through the response, undistorted into
//! the renderer's pinhole geometry.

use glam::{DVec2, DVec3};
use lightprobe::geom::{CameraModel, Distortion};
use lightprobe::hdr::Response;
use lightprobe::render::video::{linearise, undistort};

#[test]
fn video_codes_linearise_through_the_response() {
    // An sRGB-like response: x = y^2.2 on [0, 1].
    let r = Response::from_inverse(8, |y| y.powf(2.2));
    let dt = 0.01;
    let lin = linearise(&[[0, 128, 255], [64, 64, 64]], &r, dt).unwrap();
    // Relative to the middle code, radiance follows the inverse response.
    for (z, v) in [(255u16, lin[0][2]), (64, lin[1][0])] {
        let want = (z as f64 / 255.0).powf(2.2) / (128.0f64 / 255.0).powf(2.2);
        let got = v as f64 / lin[0][1] as f64;
        assert!((got / want - 1.0).abs() < 1e-6, "code {z}: {got} vs {want}");
    }
    // Twice the exposure, half the radiance.
    let twice = linearise(&[[0, 128, 255]], &r, 2.0 * dt).unwrap();
    assert!((twice[0][1] * 2.0 / lin[0][1] - 1.0).abs() < 1e-6);
    assert!(lin.iter().flatten().all(|v| v.is_finite() && *v > 0.0));
    assert!(linearise(&[[256, 0, 0]], &r, dt).is_err());
    assert!(linearise(&[[1, 0, 0]], &r, 0.0).is_err());
    assert!(linearise(&[[1, 0, 0]], &r, f64::NAN).is_err());
}

#[test]
fn a_distorted_frame_undistorts_onto_the_pinhole_projection() {
    let mut cam = CameraModel::ideal(320, 240, 250.0);
    cam.distortion = Distortion::Pinhole5 {
        k: [-0.25, 0.08, 0.001, -0.0005, 0.0],
    };
    // A frame with bright dots where 3D points project through the
    // distorted camera.
    let points: Vec<DVec3> = [(-0.4, -0.3), (0.35, 0.25), (0.0, 0.0), (0.45, -0.3)]
        .iter()
        .map(|&(x, y)| DVec3::new(x, y, 1.0))
        .collect();
    let (w, h) = (320usize, 240usize);
    let mut frame = vec![[0.0f32; 3]; w * h];
    for p in &points {
        let q = cam.project(*p).unwrap();
        let (x, y) = (q.x.round() as usize, q.y.round() as usize);
        frame[y * w + x] = [1.0; 3];
    }
    let out = undistort(&cam, &frame).unwrap();
    for p in &points {
        // Where the renderer's pinhole puts the point.
        let pin = DVec2::new(cam.fx * p.x / p.z + cam.cx, cam.fy * p.y / p.z + cam.cy);
        let (mut s, mut n) = (DVec2::ZERO, 0.0);
        for y in (pin.y as usize).saturating_sub(4)..(pin.y as usize + 5).min(h) {
            for x in (pin.x as usize).saturating_sub(4)..(pin.x as usize + 5).min(w) {
                let v = out[y * w + x][0] as f64;
                s += DVec2::new(x as f64, y as f64) * v;
                n += v;
            }
        }
        assert!(n > 0.0, "the dot for {p} is lost");
        let got = s / n;
        // The dot was rounded to a pixel in the distorted frame.
        assert!((got - pin).length() < 1.0, "{got} vs {pin}");
    }
    // No distortion: a copy. A frame of the wrong size: an error.
    assert_eq!(undistort(&CameraModel::ideal(320, 240, 250.0), &frame).unwrap(), frame);
    assert!(undistort(&cam, &frame[1..]).is_err());
}
