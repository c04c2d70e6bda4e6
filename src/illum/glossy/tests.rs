use std::time::Instant;

use glam::DVec3;

use super::*;
use crate::illum::formats::tests::{disc_map, smooth_map, smooth_radiance};
use crate::illum::reference::nrmse;

/// Solid-angle-weighted nrmse of two cubes' texels (as `reference::nrmse`).
fn cube_nrmse(a: &CubeMap, r: &CubeMap) -> f64 {
    let (mut num, mut den) = (0.0, 0.0);
    let n = r.size;
    for f in 0..6 {
        for k in 0..(n * n) as usize {
            let dw = cube_texel_solid_angle(n, k as u32 % n, k as u32 / n);
            for c in 0..3 {
                let (x, y) = (a.faces[f][k][c] as f64, r.faces[f][k][c] as f64);
                num += dw * (x - y).powi(2);
                den += dw * y * y;
            }
        }
    }
    (num / den).sqrt()
}

/// The reference at every texel centre of a `size`² cube, as a cube.
fn brute_cube(map: &LatLongMap, exponent: f64, size: u32) -> CubeMap {
    let probe = CubeMap::from_texels(size, |_, _, _| [0.0; 3]);
    let dirs: Vec<DVec3> = (0..6 * size * size)
        .map(|k| {
            let (f, t) = ((k / (size * size)) as usize, k % (size * size));
            probe.texel_dir(f, t % size, t / size)
        })
        .collect();
    let vals = glossy_brute(&reference_source(map, exponent), exponent, &dirs).unwrap();
    let n = (size * size) as usize;
    CubeMap {
        size,
        faces: std::array::from_fn(|f| vals[f * n..(f + 1) * n].to_vec()),
    }
}

#[test]
fn the_lobe_integrates_to_one() {
    for s in [0.0, 1.0, 10.0, 100.0, 1000.0] {
        // ∫ f(cos θ) dω = 2π ∫₀¹ f(μ) dμ, midpoint rule in μ.
        let n = 200_000;
        let total: f64 = (0..n).map(|k| phong_lobe(s, (k as f64 + 0.5) / n as f64)).sum::<f64>() * TAU / n as f64;
        assert!((total - 1.0).abs() < 1e-4, "s = {s}: {total}");
    }
    assert!((lobe_half_width(1.0) - PI / 3.0).abs() < 1e-12);
    assert!((lobe_half_width(0.0) - PI / 2.0).abs() < 1e-12);
}

#[test]
fn the_pyramid_keeps_energy() {
    let cube = CubeMap::from_latlong(&smooth_map(128, 64), 32).unwrap();
    let energy = |c: &CubeMap| -> f64 {
        (0..6)
            .flat_map(|f| (0..c.size * c.size).map(move |k| (f, k)))
            .map(|(f, k)| c.faces[f][k as usize][0] as f64 * cube_texel_solid_angle(c.size, k % c.size, k / c.size))
            .sum()
    };
    let levels = mip_pyramid(&cube);
    assert_eq!(levels.iter().map(|c| c.size).collect::<Vec<_>>(), [32, 16, 8, 4, 2, 1]);
    let e0 = energy(&levels[0]);
    for l in &levels {
        assert!(
            (energy(l) / e0 - 1.0).abs() < 1e-6,
            "level {}: {}",
            l.size,
            energy(l) / e0
        );
    }
}

#[test]
fn a_uniform_environment_gives_l() {
    let l = [2.0f32, 1.0, 0.5];
    let env = CubeMap::from_texels(64, |_, _, _| l);
    let ll = LatLongMap::new(512, 256, vec![l; 512 * 256]);
    for s in [0.0, 1.0, 10.0, 100.0, 1000.0] {
        let g = glossy_cube(&env, s, 16).unwrap();
        let worst = g
            .faces
            .iter()
            .flatten()
            .map(|p| (0..3).map(|c| (p[c] / l[c] - 1.0).abs()).fold(0.0, f32::max));
        let worst = worst.fold(0.0, f32::max);
        let b = glossy_latlong_brute(&ll, s, 32).unwrap();
        let wb = b.pixels.iter().map(|p| (p[0] / l[0] - 1.0).abs()).fold(0.0, f32::max);
        println!("uniform, s = {s}: glossy_cube worst {worst:.1e}, brute force worst {wb:.1e}");
        assert!(worst < 1e-4, "s = {s}: {worst}");
        assert!(wb < 1e-3, "brute force, s = {s}: {wb}");
    }
}

#[test]
fn glossy_cube_matches_brute_force() {
    let light = DVec3::new(-0.5, 0.6, -0.62);
    let maps = [
        ("smooth", smooth_map(512, 256)),
        (
            "light",
            disc_map(512, 256, light, 1.5f64.to_radians(), [3000.0, 2500.0, 2000.0], |d| {
                smooth_radiance(d).map(|v| 0.2 * v)
            }),
        ),
    ];
    for (name, map) in &maps {
        let env = CubeMap::from_latlong(map, 128).unwrap();
        for s in [1.0, 10.0, 100.0, 1000.0] {
            let t0 = Instant::now();
            let fast = glossy_cube(&env, s, 32).unwrap();
            let t_fast = t0.elapsed();
            let t0 = Instant::now();
            let reference = brute_cube(map, s, 32);
            let t_brute = t0.elapsed();
            let e = cube_nrmse(&fast, &reference);
            println!(
                "glossy {name} s = {s}: nrmse {:.3}% on 6×32² texels; glossy_cube {:.1} ms, brute force {:.1} ms",
                100.0 * e,
                t_fast.as_secs_f64() * 1e3,
                t_brute.as_secs_f64() * 1e3
            );
            if s <= 10.0 {
                // Through the lat-long reference too. Only for wide lobes: to_latlong
                // box-filters the 32² cube, which blurs a narrow lobe's peak.
                let ll = nrmse(
                    &fast.to_latlong(64).unwrap(),
                    &glossy_latlong_brute(map, s, 64).unwrap(),
                );
                println!(
                    "glossy {name} s = {s}: cube → lat-long 64×32 against glossy_latlong_brute: {:.3}%",
                    100.0 * ll
                );
                assert!(ll <= 0.02, "{name}, s = {s}: lat-long nrmse {ll}");
            }
            if s == 10.0 || s == 100.0 {
                assert!(e <= 0.02, "{name}, s = {s}: nrmse {e}");
            }
        }
    }
}

#[test]
fn bad_parameters_are_errors() {
    let env = CubeMap::from_texels(8, |_, _, _| [1.0; 3]);
    assert!(glossy_cube(&env, -1.0, 8).is_err());
    assert!(glossy_cube(&env, f64::NAN, 8).is_err());
    assert!(glossy_cube(&env, 10.0, 0).is_err());
    let mut broken = env.clone();
    broken.faces[0].clear();
    assert!(glossy_cube(&broken, 10.0, 8).is_err());
    let map = smooth_map(16, 8);
    assert!(glossy_latlong_brute(&map, f64::INFINITY, 16).is_err());
    assert!(glossy_latlong_brute(&map, 10.0, 1).is_err());
    // A lobe far narrower than a texel still gives a finite value.
    let g = glossy_cube(&env, 1e7, 4).unwrap();
    assert!(g.faces.iter().flatten().all(|p| (p[0] - 1.0).abs() < 1e-6));
}
