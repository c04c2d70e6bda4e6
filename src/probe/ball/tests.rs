use super::*;
use crate::camera::sim::scene::{rig_pose, BallParams, Scene};
use crate::envmap::{Environment, ProceduralSky};
use crate::geom::CameraModel;

fn lens(w: u32, h: u32, f: f64) -> CameraModel {
    CameraModel::ideal(w, h, f)
}

/// Renders the ball with `aa`×`aa` samples; returns the image and the truth.
fn render(cam: &CameraModel, ball: &BallParams, aa: u32) -> (Vec<[f32; 3]>, Circle) {
    let env = Environment::Procedural(ProceduralSky::default());
    let scene = Scene {
        camera: cam,
        world_from_cam: rig_pose(ball.distance_m, 0.0, 0.0),
        ball,
        env: &env,
        flat: None,
        cards: &[],
    };
    (scene.render(aa).pixels, scene.ball_circle())
}

fn errors(found: &Circle, truth: &Circle) -> (f64, f64) {
    (
        DVec2::new(found.cx - truth.cx, found.cy - truth.cy).length(),
        (found.radius - truth.radius).abs(),
    )
}

#[test]
fn finds_a_centred_ball_to_a_tenth_of_a_pixel() {
    let cam = lens(640, 480, 800.0);
    let ball = BallParams::default();
    let (img, truth) = render(&cam, &ball, 4);
    for hint in [
        None,
        Some(Circle {
            cx: 330.0,
            cy: 230.0,
            radius: 150.0,
            max_deviation: 0.0,
        }),
    ] {
        let found = detect_ball(&img, 640, 480, hint).unwrap();
        let (dc, dr) = errors(&found, &truth);
        println!(
            "centred ball (hint {}): truth ({:.3}, {:.3}) r {:.3}; found ({:.3}, {:.3}) r {:.3}; \
             |Δc| = {dc:.4} px, |Δr| = {dr:.4} px, max dev {:.3} px",
            hint.is_some(),
            truth.cx,
            truth.cy,
            truth.radius,
            found.cx,
            found.cy,
            found.radius,
            found.max_deviation
        );
        assert!(dc < 0.1 && dr < 0.1, "centre error {dc} px, radius error {dr} px");
    }
}

#[test]
fn finds_an_off_centre_ball() {
    let cam = lens(640, 480, 800.0);
    let ball = BallParams {
        offset_m: [0.03, -0.015],
        ..BallParams::default()
    };
    let (img, truth) = render(&cam, &ball, 4);
    let found = detect_ball(&img, 640, 480, None).unwrap();
    let (dc, dr) = errors(&found, &truth);
    println!(
        "off-centre ball: truth ({:.3}, {:.3}) r {:.3} (ellipse, max dev {:.3} px); found ({:.3}, {:.3}) r {:.3}; \
         |Δc| = {dc:.4} px, |Δr| = {dr:.4} px",
        truth.cx, truth.cy, truth.radius, truth.max_deviation, found.cx, found.cy, found.radius
    );
    assert!(dc < 0.1 && dr < 0.1, "centre error {dc} px, radius error {dr} px");
}

#[test]
fn crop_keeps_the_circle_and_the_camera_consistent() {
    let cam = lens(320, 240, 400.0);
    let ball = BallParams::default();
    let (img, truth) = render(&cam, &ball, 2);
    let c = crop(&img, 320, 240, &truth, 8.0).unwrap();
    assert_eq!(c.pixels.len(), (c.width * c.height) as usize);
    let inner = c.circle_to_crop(&truth);
    assert_eq!(c.circle_to_image(&inner), truth);
    // The crop's pixel (x, y) is the image's (x0 + x, y0 + y), and the crop's
    // camera projects a point where the full camera does, shifted.
    assert_eq!(
        c.pixels[(3 * c.width + 5) as usize],
        img[((c.y0 + 3) * 320 + c.x0 + 5) as usize]
    );
    let p = glam::DVec3::new(0.01, -0.02, 0.3);
    let (qa, qb) = (cam.project(p).unwrap(), c.camera(&cam).project(p).unwrap());
    assert!((qa - qb - DVec2::new(c.x0 as f64, c.y0 as f64)).length() < 1e-9);
    // Detection on the crop agrees with the full frame.
    let found = c.circle_to_image(&detect_ball(&c.pixels, c.width, c.height, None).unwrap());
    let (dc, dr) = errors(&found, &truth);
    assert!(dc < 0.15 && dr < 0.15, "crop: centre error {dc}, radius error {dr}");
    let off = Circle {
        cx: -500.0,
        cy: -500.0,
        radius: 10.0,
        max_deviation: 0.0,
    };
    assert!(crop(&img, 320, 240, &off, 0.0).is_err());
}

#[test]
fn bad_images_are_errors_not_panics() {
    // A flat image has no rim.
    let flat = vec![[1.0f32; 3]; 64 * 48];
    let e = detect_ball(&flat, 64, 48, None).unwrap_err().to_string();
    assert!(e.contains("no ball"), "{e}");
    let hint = Circle {
        cx: 32.0,
        cy: 24.0,
        radius: 10.0,
        max_deviation: 0.0,
    };
    assert!(detect_ball(&flat, 64, 48, Some(hint)).is_err());
    // Wrong length, zero size, NaN, a degenerate hint.
    assert!(detect_ball(&flat, 64, 47, None).is_err());
    assert!(detect_ball(&[], 0, 0, None).is_err());
    let mut nan = flat.clone();
    nan[100] = [f32::NAN, 0.0, 0.0];
    assert!(detect_ball(&nan, 64, 48, None)
        .unwrap_err()
        .to_string()
        .contains("finite"));
    let bad = Circle {
        radius: f64::NAN,
        ..hint
    };
    assert!(detect_ball(&flat, 64, 48, Some(bad)).is_err());
    let huge = Circle { radius: 1e12, ..hint };
    assert!(detect_ball(&flat, 64, 48, Some(huge)).is_err());
    assert!(detect_ball(&flat[..8 * 8], 8, 8, None).is_err());
}
