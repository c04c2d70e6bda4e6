use std::sync::Arc;

use glam::DVec3;

use super::*;
use crate::envmap::ProceduralSky;

use super::test_marker as texture;

fn hmd(motion: Motion) -> SimHmd {
    let mut scene = SimParams {
        marker: Some(Default::default()),
        ..Default::default()
    };
    scene.marker.as_mut().unwrap().turn_deg = [-60.0, 0.0];
    let mut p = SimHmdParams::default();
    p.head.motion = motion;
    let env = Arc::new(Environment::Procedural(ProceduralSky::default()));
    SimHmd::new(p, &scene, env, Some(texture(0.1))).unwrap()
}

#[test]
fn the_eyes_sit_a_baseline_apart_and_the_truth_composes() {
    let h = hmd(Motion::Still);
    let rl = h.params.right_from_left();
    assert!((rl.translation.length() - 0.064).abs() < 1e-12);
    let t = h.truth(3);
    assert!((t.t - (3.0 / 60.0 + 0.004)).abs() < 1e-12);
    let [l, r] = t.world_from_eye;
    let composed = r.inverse().compose(&l);
    assert!((composed.translation - rl.translation).length() < 1e-12);
    // Both eyes see the marker's printed face, in front of them.
    for m in t.eye_from_marker.unwrap() {
        assert!(m.translation.z > 0.25 && m.translation.z < 0.4, "{m:?}");
        assert!(m.rotate(DVec3::Z).dot(m.translation) < 0.0, "the face looks at the eye");
    }
}

#[test]
fn a_pan_turns_the_head_at_its_rate() {
    let h = hmd(Motion::Pan {
        deg_per_s: 30.0,
        start_deg: -5.0,
    });
    let a = h.params.world_from_head(0.1);
    let b = h.params.world_from_head(0.3);
    let angle = crate::geom::rotation_angle_between(&a.rotation, &b.rotation).to_degrees();
    assert!((angle - 6.0).abs() < 1e-9, "{angle}");
    assert_eq!(a.translation, b.translation);
}

#[test]
fn the_reference_frame_shows_the_marker_where_the_truth_projects_it() {
    let h = hmd(Motion::Still);
    let truth = h.truth(0);
    let codes = h.codes(0, 0, false);
    let w = h.params.width as usize;
    let cam = &h.cameras[0];
    let m = truth.eye_from_marker.unwrap()[0];
    let code_at = |p: DVec3| {
        let q = cam.project(m.apply(p)).unwrap();
        let (x, y) = (q.x.round() as usize, q.y.round() as usize);
        codes[3 * (y * w + x) + 1]
    };
    // The black centre and the white border, 0.75 and 0.3 of the way out.
    let dark = code_at(DVec3::ZERO);
    let light = code_at(DVec3::new(0.035, 0.035, 0.0));
    assert!(light > dark + 60, "white border {light} against black centre {dark}");
    // Noise-free codes are the mean of noisy ones, near enough.
    let noisy = h.codes(0, 0, true);
    let mean = |c: &[u16]| c.iter().map(|&v| v as f64).sum::<f64>() / c.len() as f64;
    assert!(
        (mean(&noisy) - mean(&codes)).abs() < 0.5,
        "{} vs {}",
        mean(&noisy),
        mean(&codes)
    );
    assert_ne!(noisy, codes);
}

#[test]
fn bad_values_name_their_key() {
    let mut p = SimHmdParams {
        exposure_ms: 30.0,
        ..Default::default()
    };
    assert!(p.validate().unwrap_err().to_string().contains("sim.exposure_ms"));
    p.exposure_ms = 8.0;
    p.head.look_at_m = p.head.position_m;
    assert!(p.validate().unwrap_err().to_string().contains("sim.head.look_at_m"));
    p = SimHmdParams::default();
    p.right.fx = -1.0;
    assert!(p.validate().unwrap_err().to_string().contains("sim.right.fx"));
    // A scene with a marker needs its texture.
    let scene = SimParams {
        marker: Some(Default::default()),
        ..Default::default()
    };
    let env = Arc::new(Environment::Procedural(ProceduralSky::default()));
    let e = SimHmd::new(SimHmdParams::default(), &scene, env, None).err().unwrap();
    assert!(e.to_string().contains("sim.marker"));
}
