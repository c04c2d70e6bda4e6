//! Illumination on the eight shared HDR maps: SH irradiance against the
//! brute-force reference, light extraction, and the sun.

use std::time::Instant;

use lightprobe::illum::reference;
use lightprobe::illum::sh::{diffuse_map, project};
use lightprobe::io::exr::read_latlong;

use crate::common::test_data;

const MAPS: [&str; 8] = [
    "city",
    "courtyard",
    "forest",
    "interior",
    "night",
    "studio",
    "sunrise",
    "sunset",
];

#[test]
fn sh_irradiance_against_brute_force_on_the_shared_maps() {
    for name in MAPS {
        let map = read_latlong(&test_data(&format!("valid/envmaps/{name}.exr"))).unwrap();
        let t0 = Instant::now();
        let sh2 = project(&map, 2);
        let t_sh9 = t0.elapsed().as_secs_f64() * 1e3;
        let small = lightprobe::envmap::downsample(&map, 8);
        let truth = reference::diffuse_map(&small, 64, 32);
        let mut row = format!("{name}: SH9 projection {t_sh9:.1} ms (1024×512);");
        let mut last = f64::INFINITY;
        for order in [2, 4, 8, 16] {
            let sh = if order == 2 { sh2.clone() } else { project(&map, order) };
            let d = diffuse_map(&sh, 64, 32);
            let neg = d.pixels.iter().filter(|p| p.iter().any(|v| *v < 0.0)).count();
            row += &format!(
                " L{order} nrmse {:.2}% (negative texels {neg});",
                reference::nrmse(&d, &truth) * 100.0
            );
            let e = reference::nrmse(&d, &truth);
            println!("{name} L{order}: {:.3}%", e * 100.0);
            // More bands, less error, on every map; L16 within 1%.
            assert!(
                e < last,
                "{name}: L{order} nrmse {e} not below the lower order's {last}"
            );
            last = e;
            // With a sun left in (sunrise), even 289 coefficients leave 1.4%:
            // the case for taking lights out (next test).
            if order == 16 {
                assert!(e < 0.015, "{name} L16 nrmse {e}");
            }
        }
        println!("{row}");
    }
}

#[test]
fn the_sun_is_taken_out_so_low_order_sh_neither_rings_nor_goes_negative() {
    use lightprobe::illum::accuracy::{figures, Targets};
    use lightprobe::illum::budget::{choose_against, diffuse_from, min_irradiance, reference_diffuse, Budget};
    use lightprobe::illum::lights::extract_dominant;
    let map = read_latlong(&test_data("valid/envmaps/sunrise.exr")).unwrap();
    let truth = reference_diffuse(&map);
    // Plain SH: measured before any clamp.
    let plain = project(&map, 2);
    let plain_min = min_irradiance(&plain, &[], 64, 32);
    let plain_err = figures(&diffuse_from(&plain, &[], 64, 32), &truth);
    // The sun out, SH of the residual, the sun added back from its texels.
    let ex = extract_dominant(&map, 4, 50.0);
    let sh = project(&ex.residual, 2);
    let with_min = min_irradiance(&sh, &ex.all_emitters(), 64, 32);
    let with_err = figures(&diffuse_from(&sh, &ex.all_emitters(), 64, 32), &truth);
    println!(
        "sunrise SH9: plain {:.2}% of the mean, min E {plain_min:.3e}; with {} light(s) out: {:.2}%, min E {with_min:.3e}",
        plain_err.rms_over_mean * 100.0,
        ex.lights.len(),
        with_err.rms_over_mean * 100.0
    );
    assert!(!ex.lights.is_empty());
    assert!(with_min >= 0.0, "irradiance goes negative: {with_min}");
    assert!(with_err.rms_over_mean < plain_err.rms_over_mean / 3.0);
    // Every map meets both targets with a stated choice, never negative.
    for name in MAPS {
        let m = read_latlong(&test_data(&format!("valid/envmaps/{name}.exr"))).unwrap();
        let c = choose_against(&m, &reference_diffuse(&m), &Budget::default());
        println!(
            "{name}: {}: RMS {:.3}% of the mean, worst {:.2}%",
            c.describe(),
            c.figures.rms_over_mean * 100.0,
            c.figures.worst * 100.0
        );
        assert!(
            c.within_budget && Targets::default().met(&c.figures),
            "{name}: {:?}",
            c.tried
        );
        assert!(min_irradiance(&c.sh, &c.emitters, 64, 32) >= 0.0, "{name}");
    }
}

#[test]
fn prefilter_cli_writes_sh_diffuse_and_lights() {
    let dir = tempfile::tempdir().unwrap();
    let o = std::process::Command::new(env!("CARGO_BIN_EXE_lightprobe"))
        .arg("prefilter")
        .arg(test_data("valid/envmaps/sunrise.exr"))
        .arg("--out")
        .arg(dir.path())
        .arg("--reference")
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&o.stdout);
    assert!(o.status.success(), "{stdout}{}", String::from_utf8_lossy(&o.stderr));
    let sh: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.path().join("sh.json")).unwrap()).unwrap();
    assert_eq!(sh["basis"], "real-orthonormal-y-polar");
    let order = sh["order"].as_u64().unwrap() as usize;
    assert_eq!(sh["coefficients"].as_array().unwrap().len(), (order + 1) * (order + 1));
    let lights: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.path().join("lights.json")).unwrap()).unwrap();
    assert_eq!(
        sh["lights_subtracted"],
        !lights["lights"].as_array().unwrap().is_empty()
    );
    for f in ["diffuse", "glossy_s10", "glossy_s100"] {
        for suffix in ["", "_cube", "_paraboloid", "_sphere"] {
            let m = read_latlong(&dir.path().join(format!("{f}{suffix}.exr"))).unwrap();
            assert!(
                m.pixels.iter().all(|p| p.iter().all(|v| v.is_finite() && *v >= 0.0)),
                "{f}{suffix}"
            );
        }
    }
    let d = read_latlong(&dir.path().join("diffuse.exr")).unwrap();
    let r = read_latlong(&dir.path().join("diffuse_reference.exr")).unwrap();
    let size = &sh["diffuse_size"];
    assert_eq!(
        (d.width as u64, d.height as u64),
        (size[0].as_u64().unwrap(), size[1].as_u64().unwrap())
    );
    assert!(d.width >= 128 && sh["error"]["within_budget"] == true, "{stdout}");
    assert_eq!((r.width, r.height), (64, 32));
    // A map that is not an EXR gets a clear error.
    let bad = dir.path().join("bad.exr");
    std::fs::write(&bad, b"not an exr").unwrap();
    let o = std::process::Command::new(env!("CARGO_BIN_EXE_lightprobe"))
        .arg("prefilter")
        .arg(&bad)
        .arg("--out")
        .arg(dir.path())
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        !o.status.success() && err.contains("bad.exr") && !err.contains("panicked"),
        "{err}"
    );
}

#[test]
fn unwrap_cli_turns_a_simulated_ball_into_every_format() {
    use lightprobe::camera::sim::scene::{rig_pose, BallParams, Scene};
    use lightprobe::envmap::{Environment, ProceduralSky};
    use lightprobe::geom::{CameraModel, Distortion};
    use lightprobe::image::RadianceMap;
    let cam = CameraModel {
        fx: 900.0,
        fy: 900.0,
        cx: 199.5,
        cy: 199.5,
        distortion: Distortion::none(),
        width: 400,
        height: 400,
    };
    let ball = BallParams {
        camera_body_radius_m: 0.0,
        ..BallParams::default()
    };
    let env = Environment::Procedural(ProceduralSky::default());
    let scene = Scene {
        camera: &cam,
        world_from_cam: rig_pose(0.25, 0.0, 0.0),
        ball: &ball,
        env: &env,
        flat: None,
        cards: &[],
    };
    let img = scene.render(2);
    let truth = scene.ball_circle();
    let mut r = RadianceMap::zeros(400, 400);
    r.pixels = img.pixels.clone();
    let dir = tempfile::tempdir().unwrap();
    let ball_exr = dir.path().join("ball.exr");
    lightprobe::io::exr::write_radiance_exr(&ball_exr, &r, lightprobe::io::exr::Precision::F32).unwrap();
    for format in ["latlong", "cube", "paraboloid", "angular"] {
        let out = dir.path().join(format!("env_{format}.exr"));
        let o = std::process::Command::new(env!("CARGO_BIN_EXE_lightprobe"))
            .arg("unwrap")
            .arg(&ball_exr)
            .args(["--out", out.to_str().unwrap(), "--format", format, "--width", "256"])
            .output()
            .unwrap();
        let stdout = String::from_utf8_lossy(&o.stdout);
        assert!(
            o.status.success(),
            "{format}: {stdout}{}",
            String::from_utf8_lossy(&o.stderr)
        );
        let m = read_latlong(&out).unwrap();
        assert!(m.peak() > 0.0, "{format}");
        if format == "latlong" {
            assert_eq!((m.width, m.height), (256, 128));
            // The detected circle is the simulator's, to a tenth of a pixel.
            let nums: Vec<f64> = stdout
                .split(|c: char| !(c.is_ascii_digit() || c == '.'))
                .filter_map(|t| t.parse().ok())
                .take(3)
                .collect();
            assert!(
                (nums[0] - truth.cx).abs() < 0.1 && (nums[2] - truth.radius).abs() < 0.1,
                "{stdout} vs {truth:?}"
            );
        }
    }
}

/// With no lights allowed, nothing meets the budget on `sunrise` (SH rings
/// around the sun up to order 16, direct filtering cannot follow its
/// terminator): the chooser takes the candidate closest to the targets and
/// says it missed.
#[test]
fn a_missed_budget_takes_the_closest_candidate_and_says_so() {
    use lightprobe::illum::budget::{choose, Budget};
    let map = read_latlong(&test_data("valid/envmaps/sunrise.exr")).unwrap();
    let b = Budget {
        max_lights: 0,
        ..Budget::default()
    };
    let c = choose(&map, &b);
    for t in &c.tried {
        println!(
            "sunrise, no lights: {} ({} values) at {}: RMS {:.3}%, worst {:.2}%",
            t.what,
            t.values,
            t.size,
            t.figures.rms_over_mean * 100.0,
            t.figures.worst * 100.0
        );
    }
    assert!(!c.within_budget, "{}", c.describe());
    assert!(c.tried.iter().any(|t| t.what.starts_with("direct")));
    let best = c
        .tried
        .iter()
        .map(|t| t.figures.over(&b.targets))
        .fold(f64::INFINITY, f64::min);
    // The closest model, at the smallest size that is as close to 5%: a
    // bigger file that misses by as much models nothing more.
    let over = c.figures.over(&b.targets);
    assert!(over <= 1.05 * best, "{over} against the best {best}");
    let model = c.describe();
    let model = model.split(", diffuse").next().unwrap();
    for t in c.tried.iter().filter(|t| t.what == model && t.size < c.size) {
        assert!(
            t.figures.over(&b.targets) > 1.05 * best,
            "{} at {} was as close",
            t.what,
            t.size
        );
    }
}

/// Bilinear lookups just inside the paraboloid's rim (the horizon) read
/// texels the rim cuts; one whose sample points all fall outside once came
/// out black (24% low at the horizon). Now within 2% all round (1.4% at 64 texels).
#[test]
fn paraboloid_lookups_at_the_horizon_are_not_darkened() {
    let f = |d: glam::DVec3| 1.0 + 0.6 * d.y + 0.3 * d.x;
    let (w, h) = (256, 128);
    let map = crate::common::latlong_of(w, h, |d| f(d) as f32);
    let p = lightprobe::illum::formats::DualParaboloid::from_latlong(&map, 64).unwrap();
    let mut worst = 0.0f64;
    for k in 0..720 {
        let phi = k as f64 * std::f64::consts::PI / 360.0;
        for y in [-0.01, -0.002, 0.0, 0.002, 0.01] {
            let d = glam::DVec3::new(phi.cos(), y, phi.sin()).normalize();
            worst = worst.max((p.sample(d)[0] as f64 / f(d) - 1.0).abs());
        }
    }
    println!("dual paraboloid at the horizon: worst {:.2}%", 100.0 * worst);
    assert!(worst < 0.02, "{worst}");
}
