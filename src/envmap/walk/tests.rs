//! The walk itself: its geometry against the lat-long convention, its
//! integrals against closed forms, and its serial and parallel forms
//! against each other.

use std::f64::consts::PI;

use glam::DVec3;

use super::*;
use crate::envmap::latlong_uv_to_dir;

/// A W×H map of radiance that varies with direction and texel (no two
/// neighbours alike, so an order or index mistake shows).
fn varied_map(w: u32, h: u32) -> LatLongMap {
    let data = (0..w * h)
        .map(|k| {
            let (u, v) = texel_center_uv(k % w, k / w, w, h);
            let d = latlong_uv_to_dir(u, v);
            let hash = ((k.wrapping_mul(2_654_435_761) >> 7) % 1000) as f64 / 1000.0;
            [
                (1.0 + 0.5 * d.x + hash) as f32,
                (0.3 + d.y * d.y + 0.1 * hash) as f32,
                (2.0 + d.z - 0.7 * hash) as f32,
            ]
        })
        .collect();
    LatLongMap::new(w, h, data)
}

/// Σ over a row, left to right, then over rows top to bottom.
fn row_sum(walk: &Texels<'_>, parallel: bool, f: impl Fn(&Texel) -> f64 + Sync + Send) -> f64 {
    let row = |r: Row<'_>| r.iter().fold(0.0, |a, t| a + f(&t));
    if parallel {
        walk.par_reduce_rows(row, 0.0, |a, s| a + s)
    } else {
        walk.reduce_rows(row, 0.0, |a, s| a + s)
    }
}

#[test]
fn solid_angles_sum_to_the_sphere() {
    for (w, h) in [(1, 1), (2, 1), (7, 3), (64, 32), (256, 128), (1024, 512)] {
        let map = varied_map(w, h);
        let walk = map.texels();
        for parallel in [false, true] {
            let total = row_sum(&walk, parallel, |t| t.solid_angle);
            let rel = (total / (4.0 * PI) - 1.0).abs();
            assert!(rel < 1e-12, "{w}×{h}: Σ Δω = {total} (relative error {rel:.1e})");
        }
        let mut serial = 0.0;
        walk.for_each(|t| serial += t.solid_angle);
        assert!(
            (serial / (4.0 * PI) - 1.0).abs() < 1e-12,
            "{w}×{h}: for_each Σ Δω = {serial}"
        );
    }
}

#[test]
fn a_uniform_map_integrates_to_four_pi_l() {
    let l = [1.5f32, 2.0, 0.25];
    for (w, h) in [(8, 4), (64, 32), (512, 256)] {
        let map = LatLongMap::new(w, h, vec![l; (w * h) as usize]);
        let walk = map.texels();
        for c in 0..3 {
            let e = row_sum(&walk, true, |t| t.value[c] as f64 * t.solid_angle);
            let truth = 4.0 * PI * l[c] as f64;
            assert!((e / truth - 1.0).abs() < 1e-12, "{w}×{h} channel {c}: {e} vs {truth}");
        }
        // The first moment of a uniform map vanishes (to rounding).
        let m = walk.par_reduce_rows(
            |r| r.iter().fold(DVec3::ZERO, |a, t| a + t.dir * t.solid_angle),
            DVec3::ZERO,
            |a, s| a + s,
        );
        assert!(m.length() < 1e-10, "{w}×{h}: Σ ω Δω = {m}");
    }
}

#[test]
fn serial_and_parallel_walks_agree_bit_for_bit() {
    let map = varied_map(512, 256);
    let walk = map.texels();
    let n = DVec3::new(0.3, 0.8, -0.52).normalize();
    // A clamped-cosine irradiance sum and a first moment: the shape of every
    // kernel's inner loop.
    let kernel = |r: Row<'_>| {
        r.iter().fold(([0.0f64; 3], DVec3::ZERO), |(mut e, m), t| {
            let c = n.dot(t.dir).max(0.0) * t.solid_angle;
            for ch in 0..3 {
                e[ch] += t.value[ch] as f64 * c;
            }
            (e, m + t.dir * (t.value[1] as f64 * t.solid_angle))
        })
    };
    let add = |(mut e, m): ([f64; 3], DVec3), (de, dm): ([f64; 3], DVec3)| {
        for ch in 0..3 {
            e[ch] += de[ch];
        }
        (e, m + dm)
    };
    let zero = ([0.0f64; 3], DVec3::ZERO);
    let bits = |(e, m): ([f64; 3], DVec3)| (e.map(f64::to_bits), m.to_array().map(f64::to_bits));
    let serial = bits(walk.reduce_rows(kernel, zero, add));
    assert!(serial.0.iter().all(|&b| f64::from_bits(b) > 0.0));
    for threads in [1, 2, 3, 8] {
        let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build().unwrap();
        let parallel = pool.install(|| bits(walk.par_reduce_rows(kernel, zero, add)));
        assert_eq!(parallel, serial, "{threads} threads");
    }
    // The per-texel forms visit the same texels in the same order.
    let mut seen = Vec::with_capacity(walk.len());
    walk.for_each(|t| seen.push(t));
    assert_eq!(walk.par_map(|t| t), seen);
    assert_eq!(walk.par_iter().collect::<Vec<_>>(), seen);
    assert!(seen.iter().enumerate().all(|(k, t)| t.k == k));
}

#[test]
fn texels_follow_the_lat_long_convention() {
    for (w, h) in [(1, 1), (37, 19), (64, 32), (200, 100)] {
        let map = varied_map(w, h);
        let walk = map.texels();
        let mut k = 0;
        walk.for_each(|t| {
            let (i, j) = (k as u32 % w, k as u32 / w);
            let (u, v) = texel_center_uv(i, j, w, h);
            assert_eq!((t.i, t.j, t.k), (i, j, k), "{w}×{h}: row-major order");
            // Exactly the convention's direction and solid angle, not merely close.
            assert_eq!(t.dir, latlong_uv_to_dir(u, v), "{w}×{h} texel ({i}, {j})");
            assert_eq!(t.solid_angle, map.texel_solid_angle(j));
            assert_eq!(t.value, map.pixels[k]);
            assert!((t.dir.length() - 1.0).abs() < 1e-15);
            assert_eq!(walk.texel(i, j), t);
            assert_eq!(walk.at(k), t);
            k += 1;
        });
        assert_eq!(k, (w * h) as usize);
        for r in walk.rows() {
            assert_eq!(r.theta, (r.j as f64 + 0.5) / h as f64 * PI);
            assert_eq!(r.theta.cos(), walk.texel(0, r.j).dir.y);
            let (a, b) = (w / 3, w - w / 4);
            let span: Vec<Texel> = r.span(a..b).collect();
            assert_eq!(span, (a..b).map(|i| walk.texel(i, r.j)).collect::<Vec<_>>());
        }
    }
    // A map built from the walk puts each value at its own texel.
    let m = LatLongMap::from_texels(16, 8, |t| [t.i as f32, t.j as f32, t.dir.y as f32]);
    for (k, p) in m.pixels.iter().enumerate() {
        let (u, v) = texel_center_uv(k as u32 % 16, k as u32 / 16, 16, 8);
        assert_eq!(*p, [(k % 16) as f32, (k / 16) as f32, latlong_uv_to_dir(u, v).y as f32]);
    }
}

#[test]
#[should_panic(expected = "must hold")]
fn a_map_short_of_texels_is_refused() {
    let bad = LatLongMap::new(4, 2, vec![[1.0; 3]; 3]);
    let _ = bad.texels();
}
