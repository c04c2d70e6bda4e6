use super::*;
use crate::camera::sim::scene::{rig_pose, BallParams, Scene};
use crate::envmap::downsample;
use crate::envmap::{dir_to_latlong_uv, Environment, ProceduralSky};
use crate::probe::ball::detect_ball;
use glam::DVec3;

fn lens(size: u32, f: f64) -> CameraModel {
    CameraModel::ideal(size, size, f)
}

fn ball() -> BallParams {
    BallParams {
        camera_body_radius_m: 0.0,
        ..BallParams::default()
    }
}

struct Shot {
    img: Vec<[f32; 3]>,
    circle: Circle,
}

fn shoot(cam: &CameraModel, ball: &BallParams, env: &Environment, pose: Rigid, aa: u32) -> Shot {
    let scene = Scene::of(cam, pose, ball, env);
    Shot {
        img: scene.render(aa).pixels,
        circle: scene.ball_circle(),
    }
}

fn opts(width: u32, projection: Projection, pose: Rigid) -> UnwrapOptions {
    UnwrapOptions {
        reflectance: [0.65; 3],
        blind_spot_deg: 10.0,
        ..UnwrapOptions::new(width, projection, pose)
    }
}

fn perspective(cam: &CameraModel) -> Projection {
    Projection::Perspective {
        camera: cam.clone(),
        ball_radius_m: 0.05,
    }
}

/// Per-texel relative errors (mean over channels) of the 64×32 box-filtered
/// maps, over the texels whose 8×8 source block is wholly unmasked; sorted.
fn rel_errors(out: &Unwrapped, truth: &LatLongMap) -> Vec<f64> {
    let a = downsample(&out.map, 8);
    let t = downsample(truth, 8);
    let mut errs = Vec::new();
    for jo in 0..t.height as usize {
        for io in 0..t.width as usize {
            let clear = (0..8).all(|dj| (0..8).all(|di| !out.masked[(jo * 8 + dj) * 512 + io * 8 + di]));
            if clear {
                let k = jo * t.width as usize + io;
                let e = (0..3)
                    .map(|c| ((a.pixels[k][c] - t.pixels[k][c]) / t.pixels[k][c]).abs() as f64)
                    .sum::<f64>()
                    / 3.0;
                errs.push(e);
            }
        }
    }
    errs.sort_by(f64::total_cmp);
    errs
}

/// (median, mean, 90th percentile) of sorted errors, in percent.
fn stats(e: &[f64]) -> (f64, f64, f64) {
    let n = e.len();
    (
        e[n / 2] * 100.0,
        e.iter().sum::<f64>() / n as f64 * 100.0,
        e[n * 9 / 10] * 100.0,
    )
}

/// Renders the ball (offset `offset` m off the optical axis) of `env`,
/// unwraps it perspective-correct (on the simulator's circle and on the
/// detected one) and orthographically, and returns the three error statistics.
fn round_trip(name: &str, env: &Environment, cam: &CameraModel, offset: [f64; 2]) -> [(f64, f64, f64); 3] {
    let pose = rig_pose(0.25, 0.6, 0.25);
    let ball = BallParams {
        offset_m: offset,
        ..ball()
    };
    let shot = shoot(cam, &ball, env, pose, 3);
    let truth = env.to_latlong(512, 256, 2);
    let (w, h) = (cam.width, cam.height);
    let found = detect_ball(&shot.img, w, h, None).unwrap();
    println!(
        "{name}: ball circle ({:.2}, {:.2}) r {:.2}, detected ({:.2}, {:.2}) r {:.2}",
        shot.circle.cx, shot.circle.cy, shot.circle.radius, found.cx, found.cy, found.radius
    );
    let runs = [
        ("perspective", &shot.circle, perspective(cam)),
        ("perspective, detected circle", &found, perspective(cam)),
        ("orthographic", &shot.circle, Projection::Orthographic),
    ];
    let mut out = [(0.0, 0.0, 0.0); 3];
    for (o, (label, circle, proj)) in out.iter_mut().zip(runs) {
        let u = unwrap(&shot.img, w, h, circle, &opts(512, proj, pose)).unwrap();
        let e = rel_errors(&u, &truth);
        let masked = u.masked.iter().filter(|m| **m).count() as f64 / u.masked.len() as f64 * 100.0;
        *o = stats(&e);
        println!(
            "{name}, {label}: 64x32 relative error over {} unmasked texels ({masked:.1} % of texels masked): \
             median {:.2} %, mean {:.2} %, p90 {:.2} %",
            e.len(),
            o.0,
            o.1,
            o.2
        );
    }
    out
}

/// f·tan(asin(R/D)) = 1254 × 0.2041 ≈ 256 px: a 512 px ball, centred.
fn big_ball_lens() -> CameraModel {
    lens(600, 1254.0)
}

#[test]
fn simulator_round_trip_procedural_sky() {
    let env = Environment::Procedural(ProceduralSky::default());
    let [p, d, o] = round_trip("procedural sky", &env, &big_ball_lens(), [0.0, 0.0]);
    assert!(p.0 <= 3.0 && d.0 <= 3.0, "perspective median {} % / {} %", p.0, d.0);
    // The sky is mostly smooth or constant (the median is ~0 either way), so
    // compare the mean and the tail.
    assert!(
        o.1 > 1.5 * p.1 && o.2 > 1.5 * p.2,
        "orthographic {o:?} vs perspective {p:?}"
    );
}

#[test]
fn simulator_round_trip_real_sunset_map() {
    let path = std::path::Path::new(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/tests/data/valid/envmaps/sunset.exr"
    ));
    let env = Environment::LatLong(crate::io::exr::read_latlong(path).unwrap());
    let off_axis = CameraModel {
        cx: 399.5,
        cy: 299.5,
        width: 800,
        height: 600,
        ..lens(400, 800.0)
    };
    for (name, cam, offset) in [
        ("sunset.exr, 512 px ball", big_ball_lens(), [0.0, 0.0]),
        ("sunset.exr, ball 13° off axis", off_axis, [0.05, -0.025]),
    ] {
        let [p, d, o] = round_trip(name, &env, &cam, offset);
        assert!(
            p.0 <= 3.0 && d.0 <= 3.0,
            "{name}: perspective median {} % / {} %",
            p.0,
            d.0
        );
        assert!(
            o.0 > 1.5 * p.0,
            "{name}: orthographic {} % should be measurably worse than perspective {} %",
            o.0,
            p.0
        );
    }
}

/// The radiance-weighted mean direction of the texels within 6° of the peak.
fn light_direction(map: &LatLongMap) -> DVec3 {
    let lum = |p: [f32; 3]| (p[0] + p[1] + p[2]) as f64;
    let peak = (0..map.pixels.len())
        .max_by(|a, b| lum(map.pixels[*a]).total_cmp(&lum(map.pixels[*b])))
        .unwrap();
    let w = map.width;
    let dir_of = |k: usize| {
        let (u, v) = texel_center_uv(k as u32 % w, k as u32 / w, w, map.height);
        latlong_uv_to_dir(u, v)
    };
    let d0 = dir_of(peak);
    let mut sum = DVec3::ZERO;
    for (k, p) in map.pixels.iter().enumerate() {
        let d = dir_of(k);
        if d.dot(d0) > 6f64.to_radians().cos() {
            let wgt = (lum(*p) - 0.3).max(0.0) * map.texel_solid_angle(k as u32 / w);
            sum += d * wgt;
        }
    }
    sum.normalize()
}

#[test]
fn a_small_light_comes_out_at_its_direction() {
    let pose = rig_pose(0.25, -0.4, 0.1);
    // Directions at increasing angle β from the camera (camera-frame −z is β = 0).
    let targets = [
        pose.rotate(DVec3::new(0.3, -0.2, -1.0).normalize()),
        pose.rotate(DVec3::new(0.0, -1.0, -0.2).normalize()),
        pose.rotate(DVec3::new(-1.0, 0.1, 0.1).normalize()),
        pose.rotate(DVec3::new(0.5, 0.3, 0.8).normalize()),
    ];
    // A centred ball, and one 15° off the optical axis (its outline an ellipse).
    let setups = [
        ("centred", lens(400, 800.0), [0.0, 0.0]),
        (
            "off-axis",
            CameraModel {
                cx: 399.5,
                cy: 299.5,
                width: 800,
                height: 600,
                ..lens(400, 800.0)
            },
            [0.06, -0.03],
        ),
    ];
    for (name, cam, offset) in setups {
        let ball = BallParams {
            offset_m: offset,
            ..ball()
        };
        for target in targets {
            let sky = ProceduralSky {
                sun_direction: target.to_array(),
                sun_radius: 1f64.to_radians(),
                sun_radiance: [500.0; 3],
                zenith: [0.1; 3],
                horizon: [0.1; 3],
                ground: [0.1; 3],
                windows: vec![],
            };
            let env = Environment::Procedural(sky);
            let shot = shoot(&cam, &ball, &env, pose, 3);
            let mut errs = [0.0; 2];
            for (e, proj) in errs.iter_mut().zip([perspective(&cam), Projection::Orthographic]) {
                let out = unwrap(&shot.img, cam.width, cam.height, &shot.circle, &opts(512, proj, pose)).unwrap();
                *e = light_direction(&out.map).angle_between(target).to_degrees();
            }
            let beta = pose
                .rotation
                .transpose()
                .mul_vec3(target)
                .angle_between(-DVec3::Z)
                .to_degrees();
            println!(
                "{name} ball (circle max dev {:.2} px), light at {beta:.0}° from the camera: direction error \
                 perspective {:.3}°, orthographic {:.3}°",
                shot.circle.max_deviation, errs[0], errs[1]
            );
            assert!(errs[0] < 1.0, "{name}: light at {target}: off by {}°", errs[0]);
        }
    }
}

#[test]
fn blind_spot_is_masked_filled_and_reliability_falls_towards_the_rim() {
    let cam = lens(300, 600.0);
    let env = Environment::Procedural(ProceduralSky::default());
    let pose = rig_pose(0.25, 0.0, 0.0);
    let shot = shoot(&cam, &ball(), &env, pose, 2);
    let o = opts(256, perspective(&cam), pose);
    let out = unwrap(&shot.img, 300, 300, &shot.circle, &o).unwrap();
    let (w, h) = (256u32, 128u32);
    let texel = |d: DVec3| {
        let (u, v) = dir_to_latlong_uv(d);
        ((v * h as f64) as usize).min(h as usize - 1) * w as usize + ((u * w as f64) as usize).min(w as usize - 1)
    };
    // Straight behind the ball (world −Z for this pose) is masked; towards the camera is not.
    assert!(out.masked[texel(-DVec3::Z)] && out.reliability[texel(-DVec3::Z)] == 0.0);
    assert!(!out.masked[texel(DVec3::Z)]);
    assert!(out.reliability.iter().all(|r| (0.0..=1.0).contains(r)));
    assert!(out.masked.iter().zip(&out.reliability).all(|(m, r)| !*m || *r == 0.0));
    // Reliability falls with the angle β from the camera: ≈ cos(β/2).
    let at = |beta: f64| out.reliability[texel(DVec3::new(beta.to_radians().sin(), 0.0, beta.to_radians().cos()))];
    let rel: Vec<f32> = [10.0, 60.0, 120.0, 150.0].iter().map(|b| at(*b)).collect();
    println!("reliability at β = 10°, 60°, 120°, 150°: {rel:?}");
    assert!(rel.windows(2).all(|p| p[1] < p[0]), "{rel:?}");
    assert!(rel[0] > 0.9 && rel[3] < 0.4);
    // Orthographically it is cos(β/2) exactly (module docs).
    let ortho = unwrap(
        &shot.img,
        300,
        300,
        &shot.circle,
        &opts(256, Projection::Orthographic, pose),
    )
    .unwrap();
    for beta in [30.0f64, 90.0, 140.0] {
        let r = ortho.reliability[texel(DVec3::new(beta.to_radians().sin(), 0.0, beta.to_radians().cos()))] as f64;
        let expect = (beta.to_radians() / 2.0).cos();
        assert!(
            (r - expect).abs() < 0.03,
            "β = {beta}°: reliability {r}, cos(β/2) = {expect}"
        );
    }
    // The fill is plausible: finite and within the range of the known texels.
    for c in 0..3 {
        let known = (0..out.map.pixels.len())
            .filter(|k| !out.masked[*k])
            .map(|k| out.map.pixels[k][c]);
        let (lo, hi) = known.fold((f32::MAX, 0f32), |(a, b), v| (a.min(v), b.max(v)));
        for k in (0..out.map.pixels.len()).filter(|k| out.masked[*k]) {
            let v = out.map.pixels[k][c];
            assert!(
                v.is_finite() && v >= lo * 0.99 && v <= hi * 1.01,
                "{v} outside {lo}..{hi}"
            );
        }
    }
    // A wider blind spot masks more.
    let wide = unwrap(
        &shot.img,
        300,
        300,
        &shot.circle,
        &UnwrapOptions {
            blind_spot_deg: 40.0,
            ..o
        },
    )
    .unwrap();
    let count = |u: &Unwrapped| u.masked.iter().filter(|m| **m).count();
    assert!(count(&wide) > count(&out));
}

#[test]
fn bad_inputs_are_errors() {
    let cam = lens(64, 200.0);
    let img = vec![[1.0f32; 3]; 64 * 64];
    let circle = Circle {
        cx: 31.5,
        cy: 31.5,
        radius: 20.0,
        max_deviation: 0.0,
    };
    let pose = rig_pose(0.25, 0.0, 0.0);
    let ok = opts(64, perspective(&cam), pose);
    assert!(unwrap(&img, 64, 64, &circle, &ok).is_ok());
    let e = |o: UnwrapOptions| unwrap(&img, 64, 64, &circle, &o).unwrap_err().to_string();
    assert!(e(UnwrapOptions {
        width: 63,
        ..ok.clone()
    })
    .contains("even"));
    assert!(e(UnwrapOptions {
        reflectance: [0.0, 0.6, 0.6],
        ..ok.clone()
    })
    .contains("reflectance"));
    assert!(e(UnwrapOptions {
        blind_spot_deg: f64::NAN,
        ..ok.clone()
    })
    .contains("blind"));
    let mut skew = pose;
    skew.rotation.x_axis *= 2.0;
    assert!(e(UnwrapOptions {
        world_from_cam: skew,
        ..ok.clone()
    })
    .contains("rotation"));
    let other = lens(80, 200.0);
    assert!(e(UnwrapOptions {
        projection: perspective(&other),
        ..ok.clone()
    })
    .contains("80×80"));
    assert!(unwrap(&img, 64, 63, &circle, &ok).is_err());
    let tiny = Circle { radius: 1.0, ..circle };
    assert!(unwrap(&img, 64, 64, &tiny, &ok).is_err());
    let off = Circle { cx: -1000.0, ..circle };
    assert!(unwrap(&img, 64, 64, &off, &opts(64, Projection::Orthographic, pose)).is_err());
}

#[test]
fn the_cameras_own_reflection_is_masked_and_filled() {
    let cam = lens(400, 900.0);
    let with_body = BallParams::default(); // a 3 cm camera body at 25 cm
    let env = Environment::Procedural(ProceduralSky::default());
    let pose = rig_pose(0.25, 0.0, 0.0);
    let shot = shoot(&cam, &with_body, &env, pose, 2);
    let toward_camera = pose.rotate(-glam::DVec3::Z);
    let (u, v) = dir_to_latlong_uv(toward_camera);
    let mut o = opts(128, perspective(&cam), pose);
    let k = |w: u32| ((v * w as f64 / 2.0) as usize) * w as usize + (u * w as f64) as usize;
    let plain = unwrap(&shot.img, 400, 400, &shot.circle, &o).unwrap();
    o.camera_mask_deg = (0.03f64 / 0.25).atan().to_degrees() + 1.0;
    let masked = unwrap(&shot.img, 400, 400, &shot.circle, &o).unwrap();
    assert!(
        !plain.masked[k(128)],
        "without the mask the camera's reflection is kept"
    );
    assert!(masked.masked[k(128)], "the camera's reflection must be masked");
    // Filled from the sky around it, not left as the dark body (0.02).
    let filled = masked.map.pixels[k(128)][1];
    let body = plain.map.pixels[k(128)][1];
    println!("towards the camera: unmasked {body:.4}, filled {filled:.4}");
    assert!(filled > 3.0 * body, "filled {filled} vs body {body}");
}

#[test]
fn a_fill_beside_a_sun_takes_the_sky_not_the_sun() {
    // A 32 × 16 sky of 1.0 with a 4 × 4 hole whose right edge touches a
    // 2 × 2 sun of 2·10⁴ (a light beside the blind spot).
    let (w, h) = (32usize, 16usize);
    let mut data = vec![[1.0f32; 3]; w * h];
    let mut masked = vec![false; w * h];
    for j in 6..10 {
        for i in 10..14 {
            masked[j * w + i] = true;
            data[j * w + i] = [0.0; 3];
        }
    }
    for j in 7..9 {
        for i in 14..16 {
            data[j * w + i] = [2.0e4; 3];
        }
    }
    let mut filled = data.clone();
    fill_masked(&mut filled, &masked, w, h);
    for (k, p) in filled.iter().enumerate().filter(|(k, _)| masked[*k]) {
        assert!((p[0] - 1.0).abs() < 1e-3, "hole texel {k}: {p:?}");
    }
    // The lights themselves are kept.
    assert_eq!(filled[7 * w + 14], [2.0e4; 3]);
    // Without a light the fill is the plain harmonic one: a gradient stays
    // between its boundary values.
    let grad: Vec<[f32; 3]> = (0..w * h).map(|k| [(k % w) as f32; 3]).collect();
    let mut g = grad.clone();
    fill_masked(&mut g, &masked, w, h);
    for (k, p) in g.iter().enumerate().filter(|(k, _)| masked[*k]) {
        assert!(p[0] >= 9.0 && p[0] <= 14.0, "texel {k}: {p:?}");
    }
}
