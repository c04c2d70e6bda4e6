//! The aim's measures against analytic answers: a drawn disc's circle and
//! clip, a blurred pattern's focus, a histogram's counts, the plan's ends.

use std::path::Path;
use std::time::Duration;

use super::aim::*;
use crate::api::{Aim, AimSource, ClipAt};
use crate::config::Config;
use crate::image::Frame;

/// A `w × h` 8-bit frame from a function of (x, y) → grey code.
fn frame(w: u32, h: u32, f: impl Fn(u32, u32) -> u16) -> Frame {
    let mut pixels = Vec::with_capacity((w * h * 3) as usize);
    for y in 0..h {
        for x in 0..w {
            let v = f(x, y);
            pixels.extend([v, v, v]);
        }
    }
    Frame {
        seq: 0,
        timestamp: Duration::ZERO,
        width: w,
        height: h,
        bit_depth: 8,
        pixels,
        reported: None,
    }
}

/// A ball: a disc of radius 50 at (160, 120) with a fine stripe pattern
/// (its reflections), on a dark ground; `bright` pixels of it clip.
fn ball(bright: u32) -> Frame {
    frame(320, 240, |x, y| {
        let (dx, dy) = (x as f64 - 160.0, y as f64 - 120.0);
        if dx * dx + dy * dy <= 50.0 * 50.0 {
            if x >= 150 && x < 150 + bright && y == 120 {
                255
            } else if (x / 2) % 2 == 0 {
                200
            } else {
                120
            }
        } else {
            20
        }
    })
}

#[test]
fn a_drawn_ball_is_found_to_a_pixel() {
    // A chrome ball's disc: bright, shaded towards its rim, on a dark ground.
    let f = frame(320, 240, |x, y| {
        let d = (x as f64 - 160.0).hypot(y as f64 - 120.0);
        if d <= 50.0 {
            (230.0 - 80.0 * (d / 50.0).powi(2)) as u16
        } else {
            20
        }
    });
    let [cx, cy, r] = find_ball(&f, None).unwrap();
    assert!(
        (cx - 160.0).abs() < 1.0 && (cy - 120.0).abs() < 1.0,
        "centre ({cx}, {cy})"
    );
    assert!((r - 50.0).abs() < 1.5, "radius {r}");
    // A stale hint (the ball moved) still finds it.
    let [cx, _, _] = find_ball(&f, Some([60.0, 60.0, 20.0])).unwrap();
    assert!((cx - 160.0).abs() < 1.0, "centre x {cx} from a stale hint");
    let e = find_ball(&frame(320, 240, |_, _| 90), None).unwrap_err();
    assert!(e.contains("no ball"), "{e}");
}

#[test]
fn focus_falls_as_the_picture_blurs_and_is_zero_on_a_flat_one() {
    let sharp = ball(0);
    // A 5-pixel horizontal box blur of the same picture.
    let blurred = frame(320, 240, |x, y| {
        let xs = x.saturating_sub(2)..=(x + 2).min(319);
        let n = xs.clone().count() as u32;
        (xs.map(|i| sharp.at(i, y, 0) as u32).sum::<u32>() / n) as u16
    });
    let c = Some([160.0, 120.0, 50.0]);
    let (fs, fb) = (focus(&sharp, c).unwrap(), focus(&blurred, c).unwrap());
    assert!(fs > 4.0 * fb, "sharp {fs} vs blurred {fb}");
    // Stripes two pixels wide of codes 200 and 120: every pixel has one
    // horizontal neighbour across an edge, so the Laplacian is ±80/255
    // everywhere on the ball (mean 0) and its variance is (80/255)².
    let want = (80.0f64 / 255.0).powi(2);
    assert!((fs - want).abs() < 0.02 * want, "focus {fs}, want {want}");
    assert_eq!(focus(&frame(64, 48, |_, _| 77), None), Some(0.0));
    assert_eq!(focus(&frame(2, 2, |_, _| 77), None), None, "too small a region");
}

#[test]
fn clip_counts_the_ball_samples_over_the_level() {
    let f = ball(20);
    let c = [160.0, 120.0, 50.0];
    let inside = (0..320u32)
        .flat_map(|x| (0..240u32).map(move |y| (x, y)))
        .filter(|&(x, y)| (x as f64 - 160.0).powi(2) + (y as f64 - 120.0).powi(2) <= 2500.0)
        .count();
    let got = clipped(&f, Some(c), 0.98);
    let want = 20.0 / inside as f64;
    assert!((got - want).abs() < 1e-12, "clipped {got}, want {want}");
    assert_eq!(clipped(&ball(0), Some(c), 0.98), 0.0);
}

#[test]
fn the_histogram_counts_every_sample_in_its_bin() {
    let f = frame(16, 4, |x, _| (x * 17) as u16); // codes 0, 17, … 255
    let h = histogram(&f, 64);
    assert_eq!(h.iter().sum::<u32>(), 16 * 4 * 3);
    assert_eq!(h[0], 12, "code 0");
    assert_eq!(h[63], 12, "code 255");
    assert_eq!(h[17 * 64 / 256], 12, "code 17");
}

#[test]
fn the_jpeg_is_scaled_to_the_width_asked() {
    let f = ball(0);
    let bytes = jpeg(&f, 160, 80).unwrap();
    let img = image::load_from_memory_with_format(&bytes, image::ImageFormat::Jpeg).unwrap();
    assert_eq!((img.width(), img.height()), (160, 120));
    let full = image::load_from_memory(&jpeg(&f, 640, 80).unwrap()).unwrap();
    assert_eq!((full.width(), full.height()), (320, 240));
}

#[test]
fn the_plan_ends_are_the_papers_extremes_and_the_view_is_between() {
    let cfg = Config::parse(crate::capture::BUILTIN_SCENE, Path::new("configs/sim.toml")).unwrap();
    let cam = crate::capture::sim_camera(&cfg).unwrap();
    let info = crate::camera::Camera::info(&cam).clone();
    let (s, l) = plan_ends(&cfg, &info).unwrap();
    assert_eq!(s.exposure, Duration::from_millis(5));
    assert!(l.stacked && l.frames == 10, "2 s, stacked: {l:?}");
    assert!((l.exposure.as_secs_f64() * 10.0 - 2.0).abs() < 1e-9);
    let v = view_exposure(&s, &l).as_secs_f64();
    assert!(v > s.exposure.as_secs_f64() && v < l.exposure.as_secs_f64(), "{v}");
}

#[test]
fn warnings_name_the_fix() {
    let mut aim = Aim {
        seq: 1,
        source: AimSource::Live,
        width: 320,
        height: 240,
        circle: Some([20.0, 120.0, 30.0]),
        shortest: Some(ClipAt {
            label: "1/200 s".into(),
            exposure_s: 0.005,
            clipped: 2e-4,
        }),
        ..Aim::starting()
    };
    let w = warnings(&aim, 3.0).join("\n");
    assert!(w.contains("edge"), "{w}");
    assert!(
        w.contains("ND 3.0") && w.contains("1/200 s") && w.contains("0.020 %"),
        "{w}"
    );
    aim.circle = Some([160.0, 120.0, 60.0]);
    aim.shortest.as_mut().unwrap().clipped = 0.0;
    assert!(warnings(&aim, 3.0).is_empty());
    aim.circle = None;
    aim.circle_error = Some("no circular edge".into());
    assert!(warnings(&aim, 3.0)[0].contains("no circular edge"));
}
