//! The simulator against its own physics: linearity, noise, saturation,
//! controls, flicker, determinism.

use std::time::Duration;

use lightprobe::camera::sim::sensor::ResponseCurve;
use lightprobe::camera::sim::SimCamera;
use lightprobe::camera::Camera;
use lightprobe::image::Frame;
use lightprobe::CameraError;

use crate::common::small_camera;

/// A flat grey card, linear response, 12-bit output.
fn flat_camera(radiance: f32, gain_max: f64) -> SimCamera {
    small_camera(|p| {
        p.flat_radiance = Some([radiance; 3]);
        p.sensor.response = ResponseCurve::Linear;
        p.sensor.output_bits = 12;
        p.sensor.adc_bits = 12;
        p.gain_max = gain_max;
    })
}

fn settled_frame(cam: &mut SimCamera, t: Duration, gain: f64) -> Frame {
    cam.set_exposure(t).unwrap();
    cam.set_gain(gain).unwrap();
    cam.drain().unwrap();
    cam.skip_frames(3).unwrap();
    let f = cam.next_frame().unwrap();
    let truth = cam.truth().frame(f.seq).unwrap();
    assert_eq!(truth.exposure, t, "frame {} still had the old exposure", f.seq);
    f
}

fn channel_stats(f: &Frame, c: usize) -> (f64, f64) {
    let v: Vec<f64> = f.pixels.iter().skip(c).step_by(3).map(|&x| x as f64).collect();
    let m = v.iter().sum::<f64>() / v.len() as f64;
    let var = v.iter().map(|x| (x - m).powi(2)).sum::<f64>() / (v.len() - 1) as f64;
    (m, var)
}

#[test]
fn mean_signal_is_linear_in_exposure_until_full_well() {
    let mut cam = flat_camera(1.0, 8.0);
    let s = cam.truth().sensor;
    let scale = 4095.0 / s.adc_full_scale_e();
    for ms in [2u64, 5, 10, 20, 50, 100, 150, 200] {
        let t = Duration::from_millis(ms);
        let f = settled_frame(&mut cam, t, 1.0);
        for c in 0..3 {
            let lambda = s.mean_electrons(1.0, c, t.as_secs_f64(), 1.0);
            let (m, _) = channel_stats(&f, c);
            if lambda < 0.9 * s.adc_full_scale_e() {
                let expect = lambda * scale;
                assert!(
                    (m - expect).abs() / expect < 0.01,
                    "t={ms} ms c={c}: mean {m:.2} expected {expect:.2}"
                );
            } else if lambda > 1.1 * s.full_well_e {
                assert!(m > 4094.0, "t={ms} ms c={c}: saturated mean {m}");
            }
        }
    }
}

#[test]
fn flat_patch_noise_variance_matches_the_model_within_10_percent() {
    let mut cam = flat_camera(1.0, 8.0);
    let s = cam.truth().sensor;
    for (ms, gain) in [(5u64, 1.0), (37, 1.0), (120, 1.0), (10, 4.0)] {
        let t = Duration::from_millis(ms);
        let f = settled_frame(&mut cam, t, gain);
        for c in 0..3 {
            let lambda = s.mean_electrons(1.0, c, t.as_secs_f64(), 1.0);
            // Shot + read noise, scaled to codes, plus uniform quantisation (1/12 code).
            let k = gain * 4095.0 / s.adc_full_scale_e();
            let model = (lambda + s.read_noise_e.powi(2)) * k * k + 1.0 / 12.0;
            let (_, var) = channel_stats(&f, c);
            assert!(
                (var / model - 1.0).abs() < 0.10,
                "t={ms} ms gain {gain} c={c}: variance {var:.2}, model {model:.2}"
            );
        }
    }
}

#[test]
fn signal_saturates_at_full_well_and_adc_clip() {
    let mut cam = flat_camera(1.0, 8.0);
    // 0.2 s × 54000 e/s = 10800 e < full scale at gain 1, but ×4 clips the ADC.
    let f = settled_frame(&mut cam, Duration::from_millis(200), 4.0);
    assert!(f.pixels.iter().skip(1).step_by(3).all(|&v| v == 4095));
    let mut bright = flat_camera(100.0, 8.0);
    let f = settled_frame(&mut bright, Duration::from_millis(10), 1.0);
    assert!(f.pixels.iter().all(|&v| v == 4095), "54000 e ≫ full well must saturate");
}

#[test]
fn exposure_is_quantised_and_bounded_like_uvc() {
    let mut cam = small_camera(|_| {});
    assert_eq!(
        cam.set_exposure(Duration::from_secs_f64(1.0 / 30.0)).unwrap(),
        Duration::from_micros(33_300)
    );
    assert_eq!(
        cam.set_exposure(Duration::from_micros(149)).unwrap(),
        Duration::from_micros(100)
    );
    let err = cam.set_exposure(Duration::from_millis(300)).unwrap_err();
    assert!(matches!(err, CameraError::ControlOutOfRange { .. }), "{err}");
    assert!(err.to_string().contains("exposure_time_absolute"));
    let fixed = small_camera(|p| p.dynamic_framerate = false);
    assert_eq!(fixed.info().limits.exposure_max, Duration::from_micros(33_300));
}

#[test]
fn latency_queue_and_drain_follow_the_model() {
    let mut cam = small_camera(|p| {
        p.latency_frames = 3;
        p.queued_buffers = 2;
    });
    let truth = cam.truth();
    // Before the stream starts: nothing queued, and the first frame has
    // the value written (as uvcvideo shows with sim-uvc, tests/uvc.rs).
    cam.set_exposure(Duration::from_millis(7)).unwrap();
    assert_eq!(cam.drain().unwrap(), 0);
    let first = cam.next_frame().unwrap();
    assert_eq!(truth.frame(first.seq).unwrap().exposure, Duration::from_millis(7));
    cam.set_exposure(Duration::from_millis(5)).unwrap();
    assert_eq!(cam.drain().unwrap(), 2);
    let seqs: Vec<u64> = (0..5).map(|_| cam.next_frame().unwrap().seq).collect();
    let exposures: Vec<Duration> = seqs.iter().map(|&s| truth.frame(s).unwrap().exposure).collect();
    // Three stale frames after the drain, then the new exposure.
    assert!(
        exposures[..3].iter().all(|&e| e != Duration::from_millis(5)),
        "{exposures:?}"
    );
    assert!(
        exposures[3..].iter().all(|&e| e == Duration::from_millis(5)),
        "{exposures:?}"
    );
}

#[test]
fn mains_flicker_varies_short_exposures_only() {
    let mut cam = small_camera(|p| {
        p.flicker.mains_hz = 50.0;
        p.flicker.depth = 0.5;
    });
    let truth = cam.truth();
    let factors = |cam: &mut SimCamera, t: Duration| -> Vec<f64> {
        cam.set_exposure(t).unwrap();
        cam.drain().unwrap();
        cam.skip_frames(3).unwrap();
        (0..6)
            .map(|_| truth.frame(cam.next_frame().unwrap().seq).unwrap().flicker)
            .collect()
    };
    let short = factors(&mut cam, Duration::from_millis(5));
    let spread = short.iter().cloned().fold(f64::MIN, f64::max) - short.iter().cloned().fold(f64::MAX, f64::min);
    assert!(spread > 0.2, "1/200 s under 50 Hz flicker should vary: {short:?}");
    // 1/100 s is exactly one flicker period (light at 100 Hz): no variation.
    for f in factors(&mut cam, Duration::from_millis(10)) {
        assert!((f - 1.0).abs() < 1e-9, "{f}");
    }
}

#[test]
fn seeded_and_deterministic() {
    let frame = |seed| {
        let mut c = small_camera(|p| p.seed = seed);
        c.skip_frames(2).unwrap();
        c.next_frame().unwrap().pixels
    };
    assert_eq!(frame(7), frame(7));
    assert_ne!(frame(7), frame(8));
}

#[test]
fn dropped_frames_leave_sequence_gaps() {
    let mut cam = small_camera(|p| p.faults.drop_every = 4);
    let seqs: Vec<u64> = (0..8).map(|_| cam.next_frame().unwrap().seq).collect();
    assert!(seqs.iter().all(|s| s % 4 != 0 || *s == 0), "{seqs:?}");
    assert!(seqs.windows(2).any(|w| w[1] - w[0] == 2), "{seqs:?}");
    assert!(cam.truth().frames.lock().unwrap().iter().any(|f| f.dropped));
}

#[test]
fn disconnect_is_a_clear_error_and_stays_disconnected() {
    let mut cam = small_camera(|p| p.faults.disconnect_after_frames = Some(2));
    cam.next_frame().unwrap();
    cam.next_frame().unwrap();
    let e = cam.next_frame().unwrap_err();
    assert!(matches!(e, CameraError::Disconnected { .. }), "{e}");
    assert!(e.to_string().contains("disconnected"));
    assert!(cam.set_exposure(Duration::from_millis(5)).is_err());
}

#[test]
fn ball_truth_matches_the_rendered_image() {
    let cam = small_camera(|_| {});
    let t = cam.truth();
    let (cx, cy, r) = (t.ball.cx, t.ball.cy, t.ball.radius);
    let w = t.radiance.width as usize;
    // Pixels well inside the circle are fully covered; well outside, not at all.
    for (x, y, inside) in [
        (cx, cy, true),
        (cx + 0.8 * r, cy, true),
        (cx + 1.2 * r, cy, false),
        (cx, cy - 1.3 * r, false),
    ] {
        let cov = t.radiance.ball_coverage[y.round() as usize * w + x.round() as usize];
        assert_eq!(cov == 1.0, inside, "({x:.0},{y:.0}) coverage {cov}");
    }
}

#[test]
fn reflects_a_real_latlong_map_from_test_data() {
    use lightprobe::camera::sim::scene::rig_pose;
    use lightprobe::envmap::Environment;
    let map = lightprobe::io::exr::read_latlong(&crate::common::test_data("valid/envmaps/sunset.exr")).unwrap();
    let env = Environment::LatLong(map);
    let cam = SimCamera::new(crate::common::small_params(), &env).unwrap();
    let t = cam.truth();
    let pose = rig_pose(0.25, 0.0, 0.0);
    // A background pixel (top-left corner region) sees the map directly: the
    // mean of its 2×2 samples is close to the map at the pixel's ray.
    let (x, y) = (10u32, 10u32);
    let ray = pose.rotate(t.camera.unproject(glam::DVec2::new(x as f64, y as f64)));
    let want = env.radiance(ray);
    let got = t.radiance.pixels[(y * t.radiance.width + x) as usize];
    for c in 0..3 {
        assert!(
            (got[c] - want[c]).abs() <= 0.05 * want[c] + 1e-3,
            "c={c}: {got:?} vs {want:?}"
        );
    }
    // The ball centre reflects the camera body; elsewhere the ball is 0.65 × the map.
    let centre = t.radiance.pixels[(t.ball.cy.round() as u32 * t.radiance.width + t.ball.cx.round() as u32) as usize];
    assert!(centre.iter().all(|&v| v < 0.05), "{centre:?}");
}
