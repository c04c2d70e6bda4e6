use std::f64::consts::PI;

use glam::{DQuat, DVec3};

use super::*;
use crate::envmap::{latlong_uv_to_dir, texel_center_uv, Environment, ProceduralSky};

/// Unit direction at elevation `el` and azimuth `az` (degrees, atan2(x, −z)).
fn dir(el: f64, az: f64) -> DVec3 {
    let (el, az) = (el.to_radians(), az.to_radians());
    DVec3::new(el.cos() * az.sin(), el.sin(), -el.cos() * az.cos())
}

fn angle_deg(a: [f64; 3], b: DVec3) -> f64 {
    DVec3::from_array(a).dot(b).clamp(-1.0, 1.0).acos().to_degrees()
}

fn cap_solid_angle(radius: f64) -> f64 {
    2.0 * PI * (1.0 - radius.cos())
}

/// A sky of radiance `sky` with discs (centre, angular radius, radiance).
/// Texels near a disc are supersampled `ss`×`ss`, uniformly in solid angle
/// (u and cos θ stratified), so coverage is the exact solid-angle fraction.
fn disc_map(w: u32, h: u32, sky: f32, discs: &[(DVec3, f64, [f32; 3])], ss: u32) -> LatLongMap {
    let diag = ((2.0 * PI / w as f64).powi(2) + (PI / h as f64).powi(2)).sqrt();
    let mut data = vec![[sky; 3]; (w * h) as usize];
    for j in 0..h {
        let (c0, c1) = ((j as f64 / h as f64 * PI).cos(), ((j + 1) as f64 / h as f64 * PI).cos());
        for i in 0..w {
            let (u, v) = texel_center_uv(i, j, w, h);
            let d = latlong_uv_to_dir(u, v);
            if !discs
                .iter()
                .any(|(c, r, _)| d.dot(*c).clamp(-1.0, 1.0).acos() < r + diag)
            {
                continue;
            }
            let mut acc = [0.0f64; 3];
            for sy in 0..ss {
                let ct = c0 - (sy as f64 + 0.5) / ss as f64 * (c0 - c1);
                for sx in 0..ss {
                    let su = (i as f64 + (sx as f64 + 0.5) / ss as f64) / w as f64;
                    let sd = latlong_uv_to_dir(su, ct.acos() / PI);
                    let l = discs
                        .iter()
                        .find(|(c, r, _)| sd.dot(*c) >= r.cos())
                        .map_or([sky; 3], |x| x.2);
                    for c in 0..3 {
                        acc[c] += l[c] as f64;
                    }
                }
            }
            data[(j * w + i) as usize] = acc.map(|a| (a / (ss * ss) as f64) as f32);
        }
    }
    LatLongMap::new(w, h, data)
}

/// Σ L·dω over the map, per channel.
fn map_total(map: &LatLongMap) -> [f64; 3] {
    let mut t = [0.0; 3];
    for (k, p) in map.pixels.iter().enumerate() {
        let dw = map.texel_solid_angle(k as u32 / map.width);
        for c in 0..3 {
            t[c] += p[c] as f64 * dw;
        }
    }
    t
}

fn sum_irradiance(lights: &[Light]) -> [f64; 3] {
    let mut t = [0.0; 3];
    for l in lights {
        for c in 0..3 {
            t[c] += l.irradiance[c];
        }
    }
    t
}

fn sky_map(w: u32, h: u32) -> LatLongMap {
    Environment::Procedural(ProceduralSky::default()).to_latlong(w, h, 2)
}

#[test]
fn median_cut_conserves_energy() {
    let map = sky_map(256, 128);
    let total = map_total(&map);
    for n in [1, 5, 16, 64] {
        let lights = median_cut(&map, n);
        let sum = sum_irradiance(&lights);
        let rel = (0..3)
            .map(|c| ((sum[c] - total[c]) / total[c]).abs())
            .fold(0.0, f64::max);
        let sa: f64 = lights.iter().map(|l| l.solid_angle).sum();
        println!(
            "median_cut n={n}: {} lights, max rel energy error {rel:.2e}, Σ solid angle {sa:.12}",
            lights.len()
        );
        // The sun's texels end up as one-texel regions, which are not cut further.
        assert!(lights.len() <= n.next_power_of_two());
        if n <= 16 {
            assert_eq!(lights.len(), n.next_power_of_two());
        }
        assert!(rel < 1e-9, "{rel}");
        assert!((sa - 4.0 * PI).abs() < 1e-9);
        for l in &lights {
            assert!((DVec3::from_array(l.direction).length() - 1.0).abs() < 1e-12);
        }
    }
}

#[test]
fn median_cut_single_texel() {
    let (w, h, ti, tj) = (64u32, 32u32, 17u32, 9u32);
    let mut map = LatLongMap::new(w, h, vec![[0.0; 3]; (w * h) as usize]);
    map.pixels[(tj * w + ti) as usize] = [3.0, 2.0, 1.0];
    let (u, v) = texel_center_uv(ti, tj, w, h);
    let truth = latlong_uv_to_dir(u, v);
    let dw = map.texel_solid_angle(tj);
    for n in [1, 8, 4096] {
        let lights = median_cut(&map, n);
        assert_eq!(lights.len(), 1, "n = {n}");
        let l = lights[0];
        let err = angle_deg(l.direction, truth);
        println!(
            "median_cut single texel n={n}: irradiance {:?} (truth {:?}), {err:.1e}°",
            l.irradiance,
            [3.0 * dw, 2.0 * dw, dw]
        );
        assert!(err < 1e-6);
        for c in 0..3 {
            assert!((l.irradiance[c] - (3 - c) as f64 * dw).abs() <= 1e-12 * dw);
        }
    }
}

#[test]
fn median_cut_uniform_map_splits_evenly() {
    let map = LatLongMap::new(128, 64, vec![[1.0; 3]; 128 * 64]);
    let two = median_cut(&map, 2);
    assert_eq!(two.len(), 2);
    let mut xs: Vec<f64> = two.iter().map(|l| l.direction[0]).collect();
    xs.sort_by(f64::total_cmp);
    println!(
        "median_cut uniform n=2: directions {:?} {:?}",
        two[0].direction, two[1].direction
    );
    assert!(
        (xs[0] + 1.0).abs() < 1e-9 && (xs[1] - 1.0).abs() < 1e-9,
        "first cut is in longitude"
    );
    let lights = median_cut(&map, 16);
    let e: Vec<f64> = lights.iter().map(|l| luminance(l.irradiance)).collect();
    let (lo, hi) = (
        e.iter().copied().fold(f64::MAX, f64::min),
        e.iter().copied().fold(0.0, f64::max),
    );
    let ideal = 4.0 * PI / 16.0;
    println!("median_cut uniform n=16: energy per light {lo:.4}..{hi:.4} (ideal {ideal:.4})");
    assert_eq!(lights.len(), 16);
    assert!(lo > 0.9 * ideal && hi < 1.1 * ideal);
}

#[test]
fn dominant_conserves_energy() {
    let map = sky_map(256, 128);
    let total = map_total(&map);
    let ex = extract_dominant(&map, 4, 5.0);
    let res = map_total(&ex.residual);
    let lit = sum_irradiance(&ex.lights);
    let rel = (0..3)
        .map(|c| ((res[c] + lit[c] - total[c]) / total[c]).abs())
        .fold(0.0, f64::max);
    println!(
        "dominant on the procedural sky: {} lights, energy balance {rel:.2e}",
        ex.lights.len()
    );
    for l in &ex.lights {
        println!("  {l:?}");
    }
    assert!(!ex.lights.is_empty() && ex.lights.len() <= 4);
    assert!(rel < 1e-6, "{rel}");
    assert!(ex.residual.pixels.iter().all(|p| p.iter().all(|&x| x >= 0.0)));
    let sun = DVec3::from_array(ProceduralSky::default().sun_direction);
    assert!(
        angle_deg(ex.lights[0].direction, sun) < 0.5,
        "the sun is the strongest light"
    );
}

#[test]
fn dominant_finds_a_small_sun() {
    let (sun, radius, l_sun) = (dir(35.0, 40.0), 0.5f64.to_radians(), 1.0e5f32);
    let map = disc_map(512, 256, 1.0, &[(sun, radius, [l_sun; 3])], 32);
    let ex = extract_dominant(&map, 4, 10.0);
    assert_eq!(ex.lights.len(), 1);
    let l = ex.lights[0];
    let truth = l_sun as f64 * cap_solid_angle(radius);
    let err = angle_deg(l.direction, sun);
    let ratio = l.irradiance[1] / truth;
    let peak = ex.residual.peak();
    println!(
        "small sun: direction error {err:.4}°, irradiance / (1e5 Ω) = {ratio:.5}, solid angle {:.3e} sr (disc {:.3e}), residual peak {peak}",
        l.solid_angle,
        cap_solid_angle(radius)
    );
    assert!(err < 0.3);
    assert!((ratio - 1.0).abs() < 0.01);
    assert!(peak < 1.5);
}

#[test]
fn dominant_nothing_above_threshold() {
    let map = disc_map(128, 64, 1.0, &[(dir(20.0, -30.0), 10f64.to_radians(), [3.0; 3])], 4);
    let ex = extract_dominant(&map, 4, 10.0);
    assert!(ex.lights.is_empty());
    assert_eq!(ex.residual.pixels, map.pixels);
}

#[test]
fn dominant_honours_max_lights_in_power_order() {
    let r = 2f64.to_radians();
    let suns = [
        (dir(30.0, -120.0), r, [2.0e3f32; 3]),
        (dir(50.0, 10.0), r, [8.0e3; 3]),
        (dir(10.0, 100.0), r, [4.0e3; 3]),
    ];
    let map = disc_map(256, 128, 1.0, &suns, 16);
    for (max, want) in [(1, 1), (2, 2), (3, 3), (10, 3)] {
        let ex = extract_dominant(&map, max, 10.0);
        let powers: Vec<f64> = ex.lights.iter().map(|l| luminance(l.irradiance)).collect();
        println!("three suns, max_lights={max}: powers {powers:.3?}");
        assert_eq!(ex.lights.len(), want);
        assert!(powers.windows(2).all(|p| p[0] > p[1]));
        for (l, s) in ex.lights.iter().zip([1, 2, 0]) {
            assert!(angle_deg(l.direction, suns[s].0) < 0.5);
        }
    }
}

#[test]
fn point_lights_match_brute_force() {
    let (d0, radius, l) = (dir(20.0, -60.0), 3f64.to_radians(), [100.0f32, 80.0, 60.0]);
    let map = disc_map(256, 128, 0.0, &[(d0, radius, l)], 16);
    let ex = extract_dominant(&map, 4, 1.0);
    assert_eq!(ex.lights.len(), 1);
    let axis = d0.cross(DVec3::Y).normalize();
    let texels = map.texels();
    for beta in [0.0, 30.0, 60.0, 80.0, 85.0, 88.0, 90.0, 92.0] {
        let n = DQuat::from_axis_angle(axis, f64::to_radians(beta)) * d0;
        let mut truth = [0.0; 3];
        texels.for_each(|t| {
            let c = n.dot(t.dir).max(0.0) * t.solid_angle;
            for ch in 0..3 {
                truth[ch] += t.value[ch] as f64 * c;
            }
        });
        let e = irradiance_from_lights(&ex.lights, n);
        let rel = (0..3).map(|c| ((e[c] - truth[c]) / truth[c]).abs()).fold(0.0, f64::max);
        println!(
            "disc 3°, normal {beta}° from it: E {:.5e}, brute force {:.5e}, rel error {rel:.2e}",
            e[1], truth[1]
        );
        if beta <= 85.0 {
            assert!(rel < 5e-3, "{beta}: {rel}");
        }
    }
}

#[test]
fn light_json_round_trip_and_validation() {
    let l = Light {
        direction: [0.0, 1.0, 0.0],
        irradiance: [1.0, 2.0, 3.0],
        solid_angle: 0.01,
    };
    let s = serde_json::to_string(&l).unwrap();
    assert!(s.contains("\"direction\"") && s.contains("\"irradiance\"") && s.contains("\"solid_angle\""));
    let back: Light = serde_json::from_str(&s).unwrap();
    assert_eq!(back, l);
    assert!(back.validate().is_ok());
    assert!(Light {
        direction: [0.0, 2.0, 0.0],
        ..l
    }
    .validate()
    .is_err());
    assert!(Light { solid_angle: -1.0, ..l }.validate().is_err());
    assert!(Light {
        irradiance: [f64::NAN; 3],
        ..l
    }
    .validate()
    .is_err());
}

#[test]
fn malformed_maps_do_not_panic() {
    let bad = LatLongMap::new(4, 2, vec![[1.0; 3]; 3]);
    assert!(median_cut(&bad, 4).is_empty());
    assert!(extract_dominant(&bad, 4, 2.0).lights.is_empty());
    let mut m = LatLongMap::new(1, 1, vec![[5.0, f32::INFINITY, f32::NAN]]);
    assert_eq!(median_cut(&m, 1 << 40).len(), 1);
    m.pixels[0] = [f32::NAN; 3];
    assert!(median_cut(&m, 8).is_empty());
    assert!(extract_dominant(&m, 2, 0.5).lights.is_empty());
}

/// The point model is wrong across the terminator (the test above stops at
/// 85°); the emitters, the light's own texels, are the brute force over
/// exactly what was taken out, at every angle.
#[test]
fn emitters_match_brute_force_across_the_terminator() {
    let (d0, radius, l) = (dir(20.0, -60.0), 3f64.to_radians(), [100.0f32, 80.0, 60.0]);
    let map = disc_map(256, 128, 0.0, &[(d0, radius, l)], 16);
    let ex = extract_dominant(&map, 4, 1.0);
    assert_eq!(ex.emitters.len(), 1);
    let sum = ex.emitters[0].iter().fold([0.0; 3], |mut s, e| {
        for c in 0..3 {
            s[c] += e.power[c];
        }
        s
    });
    for c in 0..3 {
        assert!((sum[c] - ex.lights[0].irradiance[c]).abs() < 1e-9 * sum[c], "{sum:?}");
    }
    let axis = d0.cross(DVec3::Y).normalize();
    let texels = map.texels();
    let mut point_worst = 0.0f64;
    for beta in [0.0, 60.0, 85.0, 88.0, 90.0, 91.0, 92.0] {
        let n = DQuat::from_axis_angle(axis, f64::to_radians(beta)) * d0;
        let mut truth = [0.0; 3];
        texels.for_each(|t| {
            let c = n.dot(t.dir).max(0.0) * t.solid_angle;
            for ch in 0..3 {
                truth[ch] += t.value[ch] as f64 * c;
            }
        });
        let e = irradiance_from_emitters(&ex.emitters[0], n);
        let p = irradiance_from_lights(&ex.lights, n);
        for c in 0..3 {
            assert!(
                (e[c] - truth[c]).abs() <= 1e-9 * truth[c].max(1e-3),
                "{beta}°: {e:?} vs {truth:?}"
            );
        }
        point_worst = point_worst.max((p[1] - truth[1]).abs() / truth[1]);
    }
    // The point model misses most of it at and past 90°.
    assert!(point_worst > 0.5, "{point_worst}");
}
