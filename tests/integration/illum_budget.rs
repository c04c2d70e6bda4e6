//! The error budget a user can trust: what `sh.json`
//! reports is the error of the `diffuse.exr` written, recomputed here from
//! the file against a brute force written plainly, on real maps, with an
//! injected firefly, and on extreme maps.

use std::f64::consts::{PI, TAU};

use glam::DVec3;
use lightprobe::envmap::LatLongMap;
use lightprobe::illum::outputs::{write_illumination, IllumOptions};
use lightprobe::io::exr::read_latlong;

use crate::common::test_data;

/// Direction of lat-long (u, v), written out from DESIGN.md's convention
/// (θ = πv from +Y, φ = 2π(u − ½), (sin θ sin φ, cos θ, −sin θ cos φ)),
/// not through the crate's helpers.
fn dir(u: f64, v: f64) -> DVec3 {
    let (t, p) = (PI * v, TAU * (u - 0.5));
    DVec3::new(t.sin() * p.sin(), t.cos(), -t.sin() * p.cos())
}

/// The 64 × 32 normals (texel centres) and their solid angles.
fn normals() -> Vec<(DVec3, f64)> {
    let (w, h) = (64u32, 32u32);
    let mut out = Vec::new();
    for j in 0..h {
        let dw = TAU / w as f64 * ((PI * j as f64 / h as f64).cos() - (PI * (j + 1) as f64 / h as f64).cos());
        for i in 0..w {
            out.push((dir((i as f64 + 0.5) / w as f64, (j as f64 + 0.5) / h as f64), dw));
        }
    }
    out
}

/// Plain brute force: for each normal, Σ over the map's pixels of
/// L(ω)·max(0, n·ω)·dω, with each pixel's exact solid angle.
fn brute_force(map: &LatLongMap) -> Vec<[f64; 3]> {
    use rayon::prelude::*;
    let (w, h) = (map.width as usize, map.height as usize);
    let mut px = Vec::with_capacity(w * h);
    for j in 0..h {
        let dw = TAU / w as f64 * ((PI * j as f64 / h as f64).cos() - (PI * (j + 1) as f64 / h as f64).cos());
        for i in 0..w {
            let l = map.pixels[j * w + i];
            let d = dir((i as f64 + 0.5) / w as f64, (j as f64 + 0.5) / h as f64);
            px.push((d, [l[0] as f64 * dw, l[1] as f64 * dw, l[2] as f64 * dw]));
        }
    }
    normals()
        .par_iter()
        .map(|(n, _)| {
            let mut e = [0.0; 3];
            for (d, l) in &px {
                let c = n.dot(*d);
                if c > 0.0 {
                    for k in 0..3 {
                        e[k] += l[k] * c;
                    }
                }
            }
            e
        })
        .collect()
}

/// (RMS / mean, worst relative to max(E, 0.1 mean)) of `diffuse` (E/π,
/// read as the renderer reads it) against irradiances `truth` (E).
fn figures_of(diffuse: &LatLongMap, truth: &[[f64; 3]]) -> (f64, f64) {
    let ns = normals();
    let area: f64 = ns.iter().map(|n| n.1).sum();
    let mean: Vec<f64> = (0..3)
        .map(|c| ns.iter().zip(truth).map(|(n, t)| n.1 * t[c]).sum::<f64>() / area)
        .collect();
    let (mut sq, mut worst) = (0.0, 0.0f64);
    for ((n, dw), t) in ns.iter().zip(truth) {
        let a = diffuse.sample(*n);
        for c in 0..3 {
            let d = a[c] as f64 * PI - t[c];
            sq += dw * d * d;
            worst = worst.max(d.abs() / t[c].max(0.1 * mean[c]));
        }
    }
    ((sq / (3.0 * area)).sqrt() / (mean.iter().sum::<f64>() / 3.0), worst)
}

fn no_glossy() -> IllumOptions {
    IllumOptions {
        glossy: vec![],
        ..IllumOptions::default()
    }
}

/// Writes the outputs of `map`, recomputes both figures from `diffuse.exr`
/// and checks `sh.json` reports them; returns (sh.json, rms, worst).
fn written_and_recomputed(map: &LatLongMap, o: &IllumOptions, what: &str) -> (serde_json::Value, f64, f64) {
    let dir = tempfile::tempdir().unwrap();
    let r = write_illumination(dir.path(), map, o).unwrap();
    let sh: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.path().join("sh.json")).unwrap()).unwrap();
    let file = read_latlong(&dir.path().join("diffuse.exr")).unwrap();
    assert!(
        file.pixels.iter().flatten().all(|v| v.is_finite() && *v >= 0.0),
        "{what}"
    );
    let (rms, worst) = figures_of(&file, &brute_force(map));
    let e = &sh["error"];
    let (rep_rms, rep_worst) = (
        e["rms_over_mean"].as_f64().unwrap(),
        e["worst_direction"].as_f64().unwrap(),
    );
    println!(
        "{what}: {} | reported RMS/mean {:.3}% worst {:.2}% | recomputed from diffuse.exr {:.3}% {:.2}%",
        r.choice.describe(),
        rep_rms * 100.0,
        rep_worst * 100.0,
        rms * 100.0,
        worst * 100.0
    );
    assert_eq!(sh["estimated_nrmse"].as_f64(), Some(rep_rms));
    assert_eq!((file.width, file.height), (r.choice.size, r.choice.size / 2));
    assert!(
        (rep_rms - rms).abs() <= 0.02 * rms + 1e-5,
        "{what}: RMS reported {rep_rms}, recomputed {rms}"
    );
    assert!(
        (rep_worst - worst).abs() <= 0.05 * worst + 1e-4,
        "{what}: worst reported {rep_worst}, recomputed {worst}"
    );
    (sh, rms, worst)
}

/// Before: the budget reported 0.94% on sunrise (RMS over the RMS of the
/// reference) while the file was 1.30% off the mean and one direction 43%.
#[test]
fn sh_json_reports_the_error_of_the_diffuse_map_written() {
    let map = read_latlong(&test_data("valid/envmaps/sunrise.exr")).unwrap();
    let (sh, rms, worst) = written_and_recomputed(&map, &no_glossy(), "sunrise");
    assert!(rms <= 0.01 && worst <= 0.05, "sunrise: {rms} {worst}");
    assert_eq!(sh["error"]["within_budget"], true);
    assert_eq!(sh["error"]["target_rms_over_mean"].as_f64(), Some(0.01));
    assert_eq!(sh["error"]["target_worst_direction"].as_f64(), Some(0.05));
    // The older fields stay for their readers.
    assert_eq!(sh["basis"], "real-orthonormal-y-polar");
    let order = sh["order"].as_u64().unwrap() as usize;
    assert_eq!(sh["coefficients"].as_array().unwrap().len(), (order + 1) * (order + 1));
}

/// A firefly — one texel 5000 × the mean — on the dark ground of a map
/// without a sun. The reference keeps it at full resolution, so the figures
/// stay those of the file, and the diffuse map does not ring past the
/// targets: measured, plain SH of order 8 carries it within both (RMS 0.25%
/// of the mean, worst 4.5%), so it is not worth a light. A firefly 10⁵ × the
/// mean carries more than the rest of the map and is taken out as a light.
#[test]
fn a_firefly_keeps_the_figures_honest_and_does_not_ring() {
    let full = read_latlong(&test_data("valid/envmaps/courtyard.exr")).unwrap();
    let base = lightprobe::envmap::downsample(&full, 2);
    let mean = {
        let (mut s, mut a) = (0.0, 0.0);
        base.texels().for_each(|t| {
            s += lightprobe::envmap::luminance(t.value) * t.solid_angle;
            a += t.solid_angle;
        });
        s / a
    };
    // Below the horizon, where the ground is dark: the worst place to ring.
    let k = (200 * base.width + 100) as usize;
    for (times, met) in [(5000.0, true), (1e5, false)] {
        let mut map = base.clone();
        map.pixels[k] = [(times * mean) as f32; 3];
        let what = format!("courtyard/2 + a firefly {times} × the mean");
        let (sh, rms, worst) = written_and_recomputed(&map, &no_glossy(), &what);
        if met {
            assert!(rms <= 0.01 && worst <= 0.05, "{what}: {rms} {worst}");
        } else {
            assert_eq!(sh["lights_subtracted"], true, "{what}");
        }
        // Not taken out (no lights allowed), the SH must carry it: whatever
        // the chooser then reaches, the figures it reports are the file's.
        let o = IllumOptions {
            max_lights: 0,
            ..no_glossy()
        };
        let (sh, _, _) = written_and_recomputed(&map, &o, &format!("{what}, no lights"));
        assert_eq!(sh["lights_subtracted"], false);
    }
}

fn uniform(w: u32, h: u32, l: f32) -> LatLongMap {
    LatLongMap::new(w, h, vec![[l; 3]; (w * h) as usize])
}

#[test]
fn extreme_maps_give_finite_honest_figures() {
    // Uniform: E = πL at every normal, analytically, so E/π = L exactly.
    let dir = tempfile::tempdir().unwrap();
    let r = write_illumination(dir.path(), &uniform(256, 128, 2.0), &no_glossy()).unwrap();
    let file = read_latlong(&dir.path().join("diffuse.exr")).unwrap();
    let off = file
        .pixels
        .iter()
        .flatten()
        .map(|v| (*v as f64 - 2.0).abs())
        .fold(0.0, f64::max);
    println!("uniform: {} off by {off:.2e}, {:?}", r.choice.describe(), r.written);
    assert!(off < 1e-5, "{off}");
    // What is left is the brute force's own quadrature error (the clamped
    // cosine summed over 256 × 128 texel centres): 1.6e-5 and 3.3e-5.
    assert!(
        r.written.rms_over_mean < 1e-4 && r.written.worst < 1e-4,
        "{:?}",
        r.written
    );
    assert_eq!((r.choice.sh.order, r.choice.size), (1, 128));
    // One sun texel on black: the light is that texel, added back exactly.
    let mut sun = uniform(256, 128, 0.0);
    sun.pixels[40 * 256 + 77] = [1.0e6, 9.0e5, 8.0e5];
    let (_, rms, worst) = written_and_recomputed(&sun, &no_glossy(), "one sun texel on black");
    assert!(rms.is_finite() && worst.is_finite());
    // A huge dynamic range: ground 1e-8, sky 1e-3, a 2×2 sun at 1e12.
    let mut hdr = LatLongMap::new(
        256,
        128,
        (0..256 * 128)
            .map(|k| if k < 256 * 64 { [1e-3; 3] } else { [1e-8; 3] })
            .collect(),
    );
    for k in [30 * 256 + 10, 30 * 256 + 11, 31 * 256 + 10, 31 * 256 + 11] {
        hdr.pixels[k] = [1e12; 3];
    }
    let (_, rms, worst) = written_and_recomputed(&hdr, &no_glossy(), "huge dynamic range");
    assert!(rms.is_finite() && worst.is_finite());
    // A map that cannot be prefiltered is a typed error, not a panic.
    let mut bad = uniform(16, 8, 1.0);
    bad.pixels[5][1] = f32::NAN;
    let e = write_illumination(dir.path(), &bad, &no_glossy())
        .unwrap_err()
        .to_string();
    assert!(e.contains("non-finite"), "{e}");
    let o = IllumOptions {
        budget_worst: 0.0,
        ..no_glossy()
    };
    let e = write_illumination(dir.path(), &uniform(16, 8, 1.0), &o)
        .unwrap_err()
        .to_string();
    assert!(e.contains("--budget-worst"), "{e}");
}
